"""Run a sweep from Python: :func:`run_sweep`.

>>> from fel_mj.sweep import run_sweep
>>> r = run_sweep({"alpha": [10, 20, 40], "delay_ms": [0, 5, 10], "trials": 5}, "sweeps/a-x-d")  # doctest: +SKIP
>>> r.table_path, r.maps                                                                      # doctest: +SKIP

Order of work: validate the whole grid (and its memory: the return path, the trials,
the table); cut it into chunks; ask the runner what it cannot run; check the output
folder (never overwritten without ``overwrite``; ``resume`` continues it, its manifest
and parts checked; never one another sweep holds); reach the engine (a cluster that
cannot be reached, or is not Dask, fails here, before any file is written); create the
folder and take its lock; write the manifest; run the chunks, each finished chunk
written as its own Parquet part at once; then the table and the maps; release the lock.
"""

from __future__ import annotations

import pathlib
import pickle
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence, TextIO

from fel_mj.errors import ConfigError
from fel_mj.sweep.engines import check_workers, make_engine
from fel_mj.sweep.grid import MIN_CHUNK, Grid, check_sweep_memory, load_grid, plan_chunks
from fel_mj.sweep.runner import Runner, get_runner
from fel_mj.sweep.store import SweepFolder, write_error

__all__ = ["run_sweep", "SweepResult", "SweepProgress"]


@dataclass(frozen=True)
class SweepResult:
    """What a sweep left.

    Attributes
    ----------
    path : pathlib.Path
        The sweep folder.
    table_path : pathlib.Path
        ``results.parquet``: one row per arm-run.
    n_runs, n_chunks : int
    chunks_run, chunks_skipped : int
        Chunks run now, and chunks a resumed sweep found finished.
    diverged : int
        Arm-runs marked diverged.
    maps : tuple of pathlib.Path
        The heatmap PNGs.
    wall_time_s : float
    """

    path: pathlib.Path
    table_path: pathlib.Path
    n_runs: int
    n_chunks: int
    chunks_run: int
    chunks_skipped: int
    diverged: int
    maps: tuple[pathlib.Path, ...] = field(default_factory=tuple)
    wall_time_s: float = 0.0


class SweepProgress:
    """A progress bar over arm-runs: tqdm on a terminal, one plain line per finished chunk otherwise."""

    def __init__(self, total: int, done: int, n_chunks: int, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total, self.done, self.n_chunks = total, done, n_chunks
        self.chunks_done = 0
        self.diverged = 0
        self.t0 = time.perf_counter()
        self.bar = None
        isatty = getattr(self.stream, "isatty", None)
        if callable(isatty) and isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="run", file=self.stream, desc="sweep",
                            dynamic_ncols=True)
        elif done:
            self._line(f"resumed: {done}/{total} arm-runs already done")

    def _line(self, text: str) -> None:
        self.stream.write(f"sweep: {text}\n")
        self.stream.flush()

    def chunk(self, i: int, rows) -> None:
        n = len(rows)
        self.done += n
        self.chunks_done += 1
        self.diverged += sum(1 for r in rows if r.get("diverged"))
        if self.bar is not None:
            self.bar.update(n)
            self.bar.set_postfix(diverged=self.diverged)
        else:
            self._line(f"chunk {i} done ({self.chunks_done} this session): {self.done}/{self.total} arm-runs, "
                       f"{self.diverged} diverged, {time.perf_counter() - self.t0:.1f} s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _as_grid(grid) -> tuple[Grid, dict]:
    if isinstance(grid, Grid):
        return grid, {}
    if isinstance(grid, Mapping):
        return Grid(grid), {}
    if isinstance(grid, (str, pathlib.Path)):
        return load_grid(grid)
    raise ConfigError(f"grid must be a Grid, a mapping of field -> values, or a TOML file, got {type(grid).__name__}")


def _picklable(fn) -> bool:
    try:
        pickle.dumps(fn)
        return True
    except Exception:
        return False


def run_sweep(grid: Grid | Mapping[str, Any] | str | pathlib.Path, out: str | pathlib.Path, *,
              chunk_size: int | None = None, min_chunk: int = MIN_CHUNK, runner: str | Runner = "batch",
              cluster: str | None = None, workers: int | None = None, resume: bool = False,
              overwrite: bool = False, progress: bool | TextIO = False, maps: bool = True,
              pairs: Sequence[tuple[str, str | None]] | None = None,
              tags: Mapping[str, Any] | None = None) -> SweepResult:
    """Run every arm-run of a grid; write the table and the maps into ``out``.

    Parameters
    ----------
    grid : Grid, mapping or path
        Field -> values (:mod:`fel_mj.sweep.grid`), or a TOML file.
    out : path-like
        The sweep folder (created; an existing one only with ``resume`` or ``overwrite``).
    chunk_size : int, optional
        Least arm-runs per chunk (default: the file's ``[sweep] chunk_size``, else
        :data:`~fel_mj.sweep.grid.MIN_CHUNK`); at least ``min_chunk``.
    min_chunk : int
        The floor of ``chunk_size`` (100; tests pass a smaller one).
    runner : str or callable
        A name in :data:`~fel_mj.sweep.runner.RUNNERS` (``"batch"``: ``mujoco.batch.Batch``,
        ``"serial"``: the single-arm loop), ``"package.module:function"``, or ``runner(runs) -> rows``.
    cluster : str, optional
        ``"local"`` (a real local Dask cluster) or a Dask scheduler address; None runs
        on local worker processes (all cores, ``workers`` to limit them).
    workers : int, optional
        Local worker processes, a positive integer (default None: every core; one for a runner
        that fills the cores itself, as ``"batch"`` does). 0 and negatives are refused.
    resume, overwrite : bool
        Continue an interrupted sweep of the same grid / start the folder again.
    progress : bool or stream
        A progress bar on stderr (or the stream).
    maps : bool
        Draw the heatmaps.
    pairs : sequence of (x, y), optional
        The axes of the maps (y None: one row); default: the preferred pairs of the swept axes
        (:func:`fel_mj.sweep.maps.map_pairs`).
    tags : mapping, optional
        JSON-serializable labels kept in the manifest (e.g. the atlas map it belongs to).

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        Bad grid, chunk size, folder, runner or cluster, before anything is written; a part of
        another grid or range in a resumed folder; a folder another live sweep holds.
    DiskFullError
        A write failed (full disk, file-size limit, read-only folder): the finished parts are kept.
    """
    t0 = time.perf_counter()
    # ---- every check before the folder exists
    if out is None or not str(out).strip():
        raise ConfigError("the sweep folder is an empty path: give --out DIR")
    workers = check_workers(workers)
    g, settings = _as_grid(grid)
    g.validate()
    size = chunk_size if chunk_size is not None else settings.get("chunk_size", MIN_CHUNK)
    chunks = plan_chunks(g.n_runs, size, min_chunk=min_chunk)
    check_sweep_memory(g, chunks)
    fn = get_runner(runner)
    check = getattr(fn, "check", None)
    if callable(check):
        check(g)  # what this runner cannot run is refused here, before the manifest and parts/
    folder = SweepFolder(out, g, chunks, columns=getattr(fn, "columns", ()), tags=tags)
    folder.check(resume=resume, overwrite=overwrite)
    runner_name = (runner if isinstance(runner, str)
                   else f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', fn)}")
    if workers is None and cluster is None and getattr(fn, "uses_all_cores", False):
        workers = 1  # the batch steps its arms on every core: one chunk at a time
    pending = folder.pending(resume=resume)  # reads, writes nothing
    engine = make_engine(cluster, workers, len(pending), picklable=_picklable(fn))  # a bad cluster fails here
    bar = None
    ran = 0
    abort = True  # until every chunk is back: an error or an interrupt stops the workers at once
    try:
        try:
            todo = folder.start(resume=resume, overwrite=overwrite, chunk_size=size, runner=runner_name,
                                engine=engine.name)  # takes the folder's lock, held to the end
            skipped = len(chunks) - len(todo)
            todo_set = set(todo)
            done_runs = sum(stop - start for i, (start, stop) in enumerate(chunks) if i not in todo_set)
            if progress:
                bar = SweepProgress(g.n_runs, done_runs, len(chunks),
                                    stream=None if progress is True else progress)
            for i, rows in engine.run(fn, g, [(i, chunks[i]) for i in todo]):
                folder.write_part(i, rows)
                ran += 1
                if bar is not None:
                    bar.chunk(i, rows)
            abort = False
        finally:
            engine.close(abort=abort)
            if bar is not None:
                bar.close()
        table_path = folder.finish()
        from fel_mj.sweep.store import read_table

        table = read_table(table_path)
        pngs: tuple[pathlib.Path, ...] = ()
        if maps:
            from fel_mj.sweep.maps import draw_maps

            try:
                pngs = tuple(draw_maps(table, folder.path, g.axes, pairs))
            except OSError as exc:
                raise write_error(exc, getattr(exc, "filename", None) or folder.path,
                                  kept=f"the table {table_path} is complete; rerun with --resume for the maps") \
                    from None
    finally:
        folder.close()
    diverged = int(sum(table.column("diverged").to_pylist()))
    return SweepResult(path=folder.path, table_path=table_path, n_runs=g.n_runs, n_chunks=len(chunks),
                       chunks_run=ran, chunks_skipped=skipped, diverged=diverged, maps=pngs,
                       wall_time_s=time.perf_counter() - t0)
