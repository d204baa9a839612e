"""Where the chunks run: in this process, in local worker processes, or on a Dask cluster.

Every engine has one method, ``run(task, chunks) -> iterator of (chunk id, rows)``
in the order chunks finish, and ``close()``. A task is
``_run_chunk(runner, grid, start, stop)``: the worker builds the chunk's arm-runs
from the grid itself (a chunk travels as three numbers and the grid, not as
hundreds of configurations) and returns the rows.

Dask distributed was chosen over Ray (docs/sweep.md has the measured install sizes
and per-task overheads). ``cluster="local"`` starts a real
``dask.distributed.LocalCluster`` of worker processes on this machine; any other
address (``tcp://host:8786``) connects to a running scheduler, whose workers must
import the same fel_mj. A ``tcp://`` address is probed first (:func:`probe_scheduler`):
a Dask scheduler greets a new connection with its handshake message, so a service
that sends nothing within :data:`CONNECT_TIMEOUT_S` (an HTTP server) or sends
something else (an SSH banner) is refused in one line before distributed is handed
the address (it would wait past its timeout, or read a banner as a frame length
of exabytes).
"""

from __future__ import annotations

import os
import socket
import struct
import time
from typing import Any, Iterator, Sequence

from fel_mj.errors import ConfigError

__all__ = ["ClusterError", "InlineEngine", "ProcessEngine", "DaskEngine", "make_engine", "CONNECT_TIMEOUT_S",
           "probe_scheduler", "check_workers"]

#: How long to wait for a scheduler before giving up on it [s].
CONNECT_TIMEOUT_S = 10.0


class ClusterError(ConfigError):
    """A cluster that cannot be reached or used (one line)."""


#: The largest handshake a scheduler sends [bytes] (a few hundred in practice).
_MAX_HANDSHAKE = 1 << 20


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://HOST:PORT`` or ``HOST:PORT`` address; None for another scheme."""
    rest = address
    if "://" in address:
        scheme, _, rest = address.partition("://")
        if scheme != "tcp":
            return None
    host, sep, port = rest.rpartition(":")
    if not sep or (rest.startswith("[") and rest.endswith("]")):  # no port: Dask's default
        host, port = rest, "8786"
    host = host.strip("[]")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterError(f"bad cluster address {address!r} (expected local or tcp://HOST:PORT)")
    return host, int(port)


def _recv_exact(sock: socket.socket, n: int, deadline: float, partial: bool = False) -> bytes:
    """``n`` bytes (fewer if the peer closes); TimeoutError at ``deadline`` (or what came, with ``partial``)."""
    buf = b""
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            if partial:
                return buf
            raise TimeoutError
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(buf))
        except (TimeoutError, socket.timeout):
            if partial:
                return buf
            raise
        if not chunk:
            break
        buf += chunk
    return buf


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Refuse (one-line ClusterError, within ``timeout``) a ``tcp://`` address that is not a Dask scheduler.

    It connects with a plain socket and reads the handshake a scheduler sends first: an
    8-byte length, then that many bytes of frames (a count, then their lengths). Nothing in
    ``timeout`` seconds, a closed connection or bytes of another shape are refused; the
    connection is closed after reading. Other schemes (``tls://``, ...) are left to distributed.
    """
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    hp = _host_port(address)
    if hp is None:
        return
    deadline = time.monotonic() + timeout
    hint = "(start one with `dask scheduler`, or use --cluster local)"
    try:
        sock = socket.create_connection(hp, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        why = "timed out" if isinstance(exc, TimeoutError) else (getattr(exc, "strerror", None) or str(exc))
        raise ClusterError(f"cannot reach the Dask scheduler at {address!r}: {why} {hint}") from None
    try:
        try:
            head = _recv_exact(sock, 8, deadline)
        except (TimeoutError, socket.timeout):
            raise ClusterError(f"{address!r} is not a Dask scheduler: it sent nothing in {timeout:g} s (a scheduler "
                               f"greets first; is this an HTTP or other server?) {hint}") from None
        except OSError as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {address!r}: {exc.strerror or exc} {hint}") \
                from None
        if len(head) < 8:
            raise ClusterError(f"{address!r} is not a Dask scheduler: it closed the connection "
                               f"{'at once' if not head else f'after {head!r}'} {hint}")
        (n,) = struct.unpack("Q", head)
        body = b""
        plausible = 16 <= n <= _MAX_HANDSHAKE
        try:  # a handshake's frame count; else a little more of what it sent, for the message
            body = _recv_exact(sock, 16, deadline if plausible else min(deadline, time.monotonic() + 0.2),
                               partial=True)
        except (OSError, TimeoutError):
            pass
        n_frames = struct.unpack("Q", body[:8])[0] if len(body) >= 8 else 0
        if not (plausible and 1 <= n_frames <= 64):
            shown = (head + body)[:24]
            raise ClusterError(f"{address!r} is not a Dask scheduler: it answered {shown!r}, not a Dask "
                               f"handshake {hint}")
    finally:
        sock.close()


def check_workers(workers) -> int | None:
    """``workers`` checked: None (every core) or a positive integer; one-line ConfigError otherwise."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers must be a positive integer (local worker processes; leave it out for "
                          f"every core), got {workers!r}")
    return workers


def _run_chunk(runner, grid, start: int, stop: int) -> list[dict[str, Any]]:
    """One task: the arm-runs ``start <= i < stop`` of ``grid`` through ``runner``."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    return runner(grid.runs(start, stop))


class InlineEngine:
    """Runs the chunks one after the other in this process (one worker, or a runner that is not picklable)."""

    name = "inline"

    def run(self, runner, grid, chunks: Sequence[tuple[int, tuple[int, int]]]) -> Iterator[tuple[int, list]]:
        for i, (start, stop) in chunks:
            yield i, _run_chunk(runner, grid, start, stop)

    def close(self, abort: bool = False) -> None: ...


def _run_indexed(args) -> tuple[int, list[dict[str, Any]]]:
    i, runner, grid, start, stop = args
    return i, _run_chunk(runner, grid, start, stop)


class ProcessEngine:
    """A pool of local worker processes, one chunk per task (all cores by default).

    On an error or an interrupt the workers are terminated at once (a running chunk is
    lost and run again on resume); otherwise the pool is closed and joined.
    """

    name = "processes"

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.workers = workers
        # spawn, not fork: the parent may hold threads (a progress bar, a BLAS pool)
        self.pool = mp.get_context("spawn").Pool(processes=workers)

    def run(self, runner, grid, chunks):
        args = [(i, runner, grid, start, stop) for i, (start, stop) in chunks]
        yield from self.pool.imap_unordered(_run_indexed, args, chunksize=1)

    def close(self, abort: bool = False) -> None:
        if abort:
            self.pool.terminate()
        else:
            self.pool.close()
        self.pool.join()


class DaskEngine:
    """Chunks as tasks of a Dask distributed cluster.

    Parameters
    ----------
    address : str
        ``"local"`` (a LocalCluster of ``workers`` processes, one thread each, started
        here and closed at the end), or a scheduler address such as ``tcp://host:8786``.
    workers : int
        Worker processes of a local cluster.
    """

    name = "dask"

    def __init__(self, address: str, workers: int) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ClusterError("--cluster needs Dask distributed: pip install 'fel_mj[sweep]' "
                               "(or dask distributed)") from None
        self.cluster = None
        self.address = address
        try:
            if address == "local":
                # each worker's batches thread over its share of the cores (the runner reads the variable)
                share = max(1, (os.cpu_count() or 1) // workers)
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=40,
                                            env={"FEL_MJ_BATCH_THREADS": str(share)})
                self.client = Client(self.cluster)
            else:
                probe_scheduler(address)  # not a scheduler: one line within the timeout, never a hang
                self.client = Client(address, timeout=CONNECT_TIMEOUT_S)
                try:  # a scheduler without workers would take the chunks and never run them: a silent hang
                    self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
                except TimeoutError:
                    raise ClusterError(f"the Dask scheduler at {address!r} has no workers (none came in "
                                       f"{CONNECT_TIMEOUT_S:g} s): start them first (`dask worker {address} "
                                       f"--nworkers 1 --nthreads 1`), or use --cluster local") from None
        except ClusterError:
            self.close()
            raise
        except (OSError, TimeoutError) as exc:
            self.close()
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ClusterError(f"cannot reach the Dask scheduler at {address!r}: {first} "
                               f"(start one with `dask scheduler`, or use --cluster local)") from None
        except ValueError as exc:
            self.close()
            raise ClusterError(f"bad cluster address {address!r}: {str(exc).splitlines()[0]} "
                               f"(expected local or tcp://HOST:PORT)") from None
        except Exception as exc:  # distributed's own errors for a scheme it cannot use (tls without a context, ws)
            self.close()
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ClusterError(f"cannot use the Dask scheduler at {address!r}: {type(exc).__name__}"
                               f"{': ' + first if first else ''} (expected local or tcp://HOST:PORT, or a "
                               f"configured tls:// or ws:// scheduler)") from None

    def run(self, runner, grid, chunks):
        from dask.distributed import as_completed

        grid_f = self.client.scatter(grid, broadcast=True)  # the grid goes to each worker once
        futures = {self.client.submit(_run_chunk, runner, grid_f, start, stop, pure=False,
                                      key=f"fel_mj-chunk-{i}-{grid.hash()[:12]}-{os.getpid()}"): i
                   for i, (start, stop) in chunks}
        try:
            for f in as_completed(list(futures)):
                yield futures[f], f.result()
        finally:
            for f in futures:
                f.cancel()

    def close(self, abort: bool = False) -> None:
        for obj in (getattr(self, "client", None), self.cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:
                    pass


def make_engine(cluster: str | None, workers: int | None, n_chunks: int, *, picklable: bool = True):
    """The engine of a sweep: Dask for ``cluster``, else local processes (inline for one worker).

    ``workers`` None is every core; otherwise a positive integer (0 and negatives are refused)."""
    workers = check_workers(workers) or os.cpu_count() or 1
    most = 8 * (os.cpu_count() or 1)
    if (cluster is None or (isinstance(cluster, str) and cluster.strip() == "local")) and workers > most:
        raise ConfigError(f"--workers {workers} would start {workers} local processes on {os.cpu_count()} cores: "
                          f"give at most {most} (8 per core)")
    if cluster is not None:
        if not isinstance(cluster, str) or not cluster.strip():
            raise ClusterError(f"--cluster expects local or a scheduler address tcp://HOST:PORT, got {cluster!r}")
        return DaskEngine(cluster.strip(), workers)
    n = min(workers, n_chunks)
    if n <= 1 or not picklable:
        return InlineEngine()
    return ProcessEngine(n)
