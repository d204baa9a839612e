"""A sweep's folder: its manifest, one Parquet part per finished chunk, the table.

::

    <out>/manifest.json          the grid, its hash, the chunk plan, versions (written first)
    <out>/parts/chunk-000003.parquet   one per finished chunk (atomic: complete or absent)
    <out>/results.parquet        every row, sorted by grid_index (atomic; written when every chunk is done)
    <out>/*.png                  the maps (fel_mj.sweep.maps)

    <out>/.sweep.lock            held (fcntl.flock) by the sweep that runs in the folder, for its lifetime

Folders cannot mix. A sweep holds the folder's lock from the moment it creates
(or reopens) the folder until its table and maps are written: a second sweep into
the same folder, a ``--resume`` of it or an ``--overwrite`` of it is refused in one
line while the first one lives. Each part carries its grid's hash, its chunk and
its grid-index range in its Parquet metadata; a resumed sweep and the assembly of
the table check every part against the manifest (the hash, the range, and the
``grid_index`` column itself) and refuse a part copied in from another grid or
another chunk, never assembling it: no ``grid_index`` is doubled or missing.

A resumed sweep (``resume=True``) reads the manifest (its fields checked for type),
refuses a different grid or chunk plan, and runs only the chunks without a part
file (an unreadable part, e.g. cut short by a crash of the disk, is run again).
A folder is never overwritten unless ``overwrite=True``, and then only a sweep
folder (one with a manifest) or an empty one, and never one another sweep holds;
the overwrite removes the sweep's own files (manifest, parts, table, maps) and keeps
any other file in the folder.

A write that fails (a full disk, a file-size limit, a read-only folder) is one
:class:`~fel_mj.errors.DiskFullError` line (exit 4 on the command line); the
finished parts stay, and ``--resume`` goes on from them.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import pathlib
import shutil
from typing import Any, Mapping, Sequence

import pyarrow as pa
import pyarrow.parquet as pq

from fel_mj._io import write_bytes_atomic, write_text_atomic
from fel_mj.errors import ConfigError, DiskFullError
from fel_mj.sweep.columns import table_schema
from fel_mj.sweep.grid import Grid

__all__ = ["SweepFolder", "row_schema", "rows_to_table", "read_table", "MANIFEST", "TABLE"]

MANIFEST = "manifest.json"
TABLE = "results.parquet"
LOCK = ".sweep.lock"
_FORMAT = "fel_mj.sweep"
#: Manifest format: 2 since parts carry their grid's hash and range (a folder of format 1 cannot be resumed).
FORMAT_VERSION = 2
#: Parquet metadata keys of a part.
_META_HASH, _META_CHUNK, _META_RANGE = b"fel_mj.grid_hash", b"fel_mj.chunk", b"fel_mj.grid_index_range"


def write_error(exc: OSError, path, kept: str = "the finished parts are kept: free space (or make the folder "
                                                  "writable) and rerun with --resume") -> DiskFullError:
    """A failed write as one line (exit 4): what could not be written, why, and what was kept."""
    why = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
           errno.EFBIG: "a file-size limit was reached", errno.EROFS: "the file system is read-only",
           errno.EACCES: "permission denied", errno.EPERM: "permission denied"}.get(exc.errno)
    why = why or (exc.strerror or type(exc).__name__)
    return DiskFullError(f"cannot write {path}: {why}; {kept}")

def row_schema(grid: Grid, extra=()) -> pa.Schema:
    """The table's columns: every input (resolved), then the metrics (and a runner's ``extra``), units in
    each field's metadata (:mod:`fel_mj.sweep.columns`)."""
    return table_schema(grid, extra)


def rows_to_table(rows: Sequence[Mapping[str, Any]], schema: pa.Schema) -> pa.Table:
    """Rows (dicts) -> an Arrow table of ``schema`` (missing columns are null; strings stringified)."""
    names = schema.names
    bad = next((r for r in rows if not isinstance(r, Mapping)), None)
    if bad is not None:
        raise ConfigError(f"the runner returned a {type(bad).__name__} as a row, expected a dict of column -> value")
    extra = sorted(set().union(*(r.keys() for r in rows)) - set(names)) if rows else []
    if extra:
        raise ConfigError(f"the runner returned columns the table does not have: {', '.join(extra)}")
    cols = {}
    for f in schema:
        vals = [r.get(f.name) for r in rows]
        if f.type == pa.string():
            vals = [v if (v is None or isinstance(v, str)) else str(v) for v in vals]
        cols[f.name] = pa.array(vals, type=f.type)
    return pa.table(cols, schema=schema)


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def read_table(path: str | pathlib.Path) -> pa.Table:
    """A sweep's table (``results.parquet``, or the folder that holds it)."""
    p = pathlib.Path(path)
    if p.is_dir():
        p = p / TABLE
    return pq.read_table(p)


class SweepFolder:
    """The files of one sweep (see the module docstring).

    Parameters
    ----------
    path : path-like
    grid : Grid
    chunks : list of (start, stop)
    """

    def __init__(self, path, grid: Grid, chunks: Sequence[tuple[int, int]], columns=(),
                 tags: Mapping[str, Any] | None = None) -> None:
        self.path = pathlib.Path(path).expanduser()
        self.grid = grid
        self.chunks = [tuple(c) for c in chunks]
        self.schema = row_schema(grid, columns)
        self.tags = dict(tags or {})
        self.parts = self.path / "parts"
        self._lock_fd: int | None = None

    # ------------------------------------------------------------- the lock
    def _holder(self) -> str:
        try:
            text = (self.path / LOCK).read_text().strip()
        except (OSError, UnicodeDecodeError):
            text = ""
        return f" (pid {text})" if text.isdigit() else ""

    def _probe_lock(self) -> None:
        """Refuse a folder another live sweep holds (without taking its lock)."""
        if self._lock_fd is not None:
            return
        try:
            fd = os.open(self.path / LOCK, os.O_RDONLY)
        except OSError:
            return  # no lock file: no sweep holds the folder
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError(f"sweep folder {self.path} is in use by another sweep{self._holder()}: wait for it "
                              f"to end, or give a new --out") from None
        finally:
            os.close(fd)  # closing releases a lock taken here

    def lock(self) -> None:
        """Take the folder's lock (it exists), held until :meth:`close`; refused if another sweep holds it."""
        if self._lock_fd is not None:
            return
        path = self.path / LOCK
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise write_error(exc, path, kept="nothing was written") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise ConfigError(f"sweep folder {self.path} is in use by another sweep{self._holder()}: wait for it "
                              f"to end, or give a new --out") from None
        self._lock_fd = fd
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError:
            pass  # the pid is a courtesy for the message; the lock is what counts

    def close(self) -> None:
        """Release the folder's lock."""
        if self._lock_fd is not None:
            try:
                os.close(self._lock_fd)
            finally:
                self._lock_fd = None

    def __del__(self) -> None:  # pragma: no cover - a safety net; run_sweep closes it
        try:
            self.close()
        except Exception:
            pass

    # --------------------------------------------------------------- checks
    def _entries(self) -> list[pathlib.Path]:
        return [q for q in self.path.iterdir() if q.name != LOCK]

    def check(self, *, resume: bool, overwrite: bool) -> None:
        """Refuse what must not happen, before anything is written (one-line ConfigError)."""
        if resume and overwrite:
            raise ConfigError("give --resume or --overwrite, not both")
        p = self.path
        if not str(p).strip():
            raise ConfigError("sweep folder: an empty path; give --out DIR")
        if p.exists() and not p.is_dir():
            raise ConfigError(f"sweep folder {p} is a file")
        if not p.exists():
            parent = p.parent if str(p.parent) else pathlib.Path(".")
            if not parent.is_dir():
                raise ConfigError(f"sweep folder {p}: parent folder {parent} does not exist")
            _check_writable(parent, p)
            return
        _check_writable(p, p)
        manifest = p / MANIFEST
        empty = not self._entries()
        if overwrite:
            if not (empty or manifest.is_file()):
                raise ConfigError(f"--overwrite removes only a sweep folder (with {MANIFEST}); {p} is not one")
            self._probe_lock()
            return
        if resume:
            self._probe_lock()
            if empty:
                return
            if not manifest.is_file():
                raise ConfigError(f"cannot resume {p}: it has no {MANIFEST} (not a sweep folder)")
            old = self.read_manifest()
            if old["grid_hash"] != self.grid.hash():
                raise ConfigError(f"cannot resume {p}: it holds a different grid (hash "
                                  f"{old['grid_hash'][:12]}, this grid {self.grid.hash()[:12]}); "
                                  f"use a new --out or --overwrite")
            if [tuple(c) for c in old["chunks"]] != self.chunks:
                raise ConfigError(f"cannot resume {p}: it was cut into {len(old['chunks'])} chunks of other "
                                  f"sizes; resume with the chunk size it was started with "
                                  f"({old.get('chunk_size')})")
            if self.parts.exists() and not self.parts.is_dir():
                raise ConfigError(f"cannot resume {p}: {self.parts} is not a folder")
            self.scan()  # a foreign or misplaced part is refused here, before anything is written
            return
        if not empty:
            raise ConfigError(f"sweep folder {p} exists; give --resume to continue it, --overwrite to start "
                              f"it again, or a new --out")

    def read_manifest(self) -> dict[str, Any]:
        """The manifest, its fields checked (one-line ConfigError for a damaged or foreign one)."""
        where = self.path / MANIFEST
        try:
            doc = json.loads(where.read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            raise ConfigError(f"cannot read {where}: it is not UTF-8 text (not a fel_mj sweep manifest)") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {where}: {str(exc).splitlines()[0] if str(exc) else exc!r}") from None
        if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
            raise ConfigError(f"{where} is not a fel_mj sweep manifest")
        version = doc.get("format_version")
        if version != FORMAT_VERSION:
            raise ConfigError(f"{where} has format_version {version!r}; this fel_mj resumes only format "
                              f"{FORMAT_VERSION} (parts that carry their grid's hash): start the sweep again in "
                              f"a new --out")
        if not isinstance(doc.get("grid_hash"), str):
            raise ConfigError(f"{where}: grid_hash must be a string, got {doc.get('grid_hash')!r}")
        chunks = doc.get("chunks")
        ok = isinstance(chunks, list) and all(
            isinstance(c, list) and len(c) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in c)
            for c in chunks)
        if not ok:
            shown = repr(chunks) if len(repr(chunks)) < 60 else repr(chunks)[:57] + "..."
            raise ConfigError(f"{where}: chunks must be a list of [start, stop] integer pairs, got {shown}")
        cs = doc.get("chunk_size")
        if cs is not None and (isinstance(cs, bool) or not isinstance(cs, int)):
            raise ConfigError(f"{where}: chunk_size must be an integer, got {cs!r}")
        return doc

    # ------------------------------------------------------------- the parts
    def part_path(self, i: int) -> pathlib.Path:
        return self.parts / f"chunk-{i:06d}.parquet"

    def _part_state(self, i: int, *, full: bool = False) -> str | None:
        """None if part ``i`` is absent or unreadable (to run again), "ok" if it is this grid's chunk ``i``;
        ConfigError (one line) if it is a readable part of another grid, chunk or range."""
        p = self.part_path(i)
        if not p.is_file():
            return None
        try:
            f = pq.ParquetFile(p)
            meta = f.schema_arrow.metadata or {}
            n = f.metadata.num_rows
        except Exception:
            return None  # unreadable: run the chunk again
        start, stop = self.chunks[i]
        where = f"part {p.name} in {self.path}"
        h = meta.get(_META_HASH, b"").decode(errors="replace")
        if h != self.grid.hash():
            raise ConfigError(f"{where} belongs to another grid (hash {h[:12] or 'none'}, this sweep's "
                              f"{self.grid.hash()[:12]}): it is not assembled; remove it and rerun with --resume")
        rng = meta.get(_META_RANGE, b"").decode(errors="replace")
        chunk = meta.get(_META_CHUNK, b"").decode(errors="replace")
        if rng != f"{start},{stop}" or chunk != str(i) or n != stop - start:
            raise ConfigError(f"{where} holds chunk {chunk or '?'} (grid_index {rng or '?'}, {n} rows), expected "
                              f"chunk {i} (grid_index {start},{stop}): it is not assembled; remove it and rerun "
                              f"with --resume")
        names = f.schema_arrow.names
        if names != self.schema.names:
            missing = [c for c in self.schema.names if c not in names]
            extra = [c for c in names if c not in self.schema.names]
            raise ConfigError(f"{where} does not have this sweep's columns (missing {missing[:3]}, extra {extra[:3]}): "
                              f"it is not assembled; remove it and rerun with --resume")
        if full:
            idx = pq.read_table(p, columns=["grid_index"]).column("grid_index").to_pylist()
            if idx != list(range(start, stop)):
                raise ConfigError(f"{where}: its grid_index column is not {start}..{stop - 1} in order: it is not "
                                  f"assembled; remove it and rerun with --resume")
        return "ok"

    def scan(self, *, full: bool = True) -> list[int]:
        """The chunks still to run; refuses a part that does not belong (another grid, chunk or range) and a
        file in parts/ that is no chunk of this plan."""
        if not self.parts.is_dir():
            return list(range(len(self.chunks)))
        names = {self.part_path(i).name for i in range(len(self.chunks))}
        for q in self.parts.iterdir():
            if q.name.endswith(".parquet") and not q.name.startswith(".") and q.name not in names:
                raise ConfigError(f"part {q.name} in {self.path} is no chunk of this sweep's {len(self.chunks)}: "
                                  f"it is not assembled; remove it and rerun with --resume")
        return [i for i in range(len(self.chunks)) if self._part_state(i, full=full) is None]

    def pending(self, *, resume: bool) -> list[int]:
        """The chunks still to run (without writing anything): all of them unless resumed."""
        if resume:
            return self.scan()
        return list(range(len(self.chunks)))

    # -------------------------------------------------------------- writing
    def start(self, *, resume: bool, overwrite: bool, chunk_size: int, runner: str, engine: str) -> list[int]:
        """Create (or reopen) the folder, take its lock, write the manifest; returns the chunks still to run."""
        from fel_mj import __version__
        from fel_mj.runs import git_commit

        try:
            self.path.mkdir(exist_ok=True)
        except OSError as exc:
            raise write_error(exc, self.path, kept="nothing was written") from None
        self.lock()
        self.check(resume=resume, overwrite=overwrite)  # again, under the lock: what another sweep did meanwhile
        try:
            if overwrite:  # the sweep's own files only (a user's notes in the folder stay); the lock stays held
                for q in self._entries():
                    if q.name in (MANIFEST, TABLE) or (q.name.startswith(("stability_", "accuracy_")) and
                                                       q.suffix == ".png") or (q.name.startswith(".") and
                                                                               q.name.endswith(".tmp")):
                        q.unlink()
                    elif q == self.parts:
                        shutil.rmtree(q) if q.is_dir() and not q.is_symlink() else q.unlink()
            self.parts.mkdir(exist_ok=True)
            if not (resume and (self.path / MANIFEST).is_file()):
                doc = {"format": _FORMAT, "format_version": FORMAT_VERSION, "grid": self.grid.canonical(),
                       "grid_hash": self.grid.hash(), "n_runs": self.grid.n_runs, "chunk_size": chunk_size,
                       "chunks": [list(c) for c in self.chunks], "runner": runner, "engine": engine,
                       "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                       "fel_mj_version": __version__, "git_commit": git_commit(), "tags": self.tags}
                write_text_atomic(self.path / MANIFEST, json.dumps(doc, indent=2) + "\n")
            (self.path / TABLE).unlink(missing_ok=True)  # a table is only ever the complete one
        except OSError as exc:
            raise write_error(exc, getattr(exc, "filename", None) or self.path) from None
        return self.scan()

    def write_part(self, i: int, rows: Sequence[Mapping[str, Any]]) -> pa.Table:
        """The rows of finished chunk ``i``, atomically, as its part file (with its grid's hash and range)."""
        start, stop = self.chunks[i]
        if not isinstance(rows, Sequence) or isinstance(rows, (str, bytes)):
            raise ConfigError(f"chunk {i}: the runner returned a {type(rows).__name__}, expected a list of rows")
        if len(rows) != stop - start:
            raise ConfigError(f"chunk {i} returned {len(rows)} rows for {stop - start} arm-runs")
        table = rows_to_table(rows, self.schema)
        idx = table.column("grid_index").to_pylist()
        if idx != list(range(start, stop)):
            raise ConfigError(f"chunk {i} returned rows of grid_index {idx[:3]}..., expected {start}..{stop - 1} "
                              f"in order")
        meta = dict(table.schema.metadata or {})
        meta.update({_META_HASH: self.grid.hash().encode(), _META_CHUNK: str(i).encode(),
                     _META_RANGE: f"{start},{stop}".encode()})
        table = table.replace_schema_metadata(meta)
        try:
            write_bytes_atomic(self.part_path(i), _parquet_bytes(table))
        except OSError as exc:
            raise write_error(exc, self.part_path(i)) from None
        return table

    def finish(self) -> pathlib.Path:
        """Every part, checked against the manifest, into ``results.parquet`` (sorted by grid_index),
        atomically; its path."""
        missing = self.scan(full=True)
        if missing:
            raise ConfigError(f"chunks {missing[:5]} have no part file: the sweep is not complete")
        tables = []
        for i in range(len(self.chunks)):
            try:
                tables.append(pq.read_table(self.part_path(i), schema=self.schema))
            except (pa.ArrowException, OSError, ValueError) as exc:
                raise ConfigError(f"part {self.part_path(i).name} in {self.path} does not have this sweep's columns "
                                  f"({str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__}): it is not "
                                  f"assembled; remove it and rerun with --resume") from None
        table = pa.concat_tables(tables).sort_by("grid_index")
        if table.column("grid_index").to_pylist() != list(range(self.grid.n_runs)):  # pragma: no cover - scan holds it
            raise ConfigError(f"the parts of {self.path} do not hold grid_index 0..{self.grid.n_runs - 1} once each")
        try:
            return write_bytes_atomic(self.path / TABLE, _parquet_bytes(table))
        except OSError as exc:
            raise write_error(exc, self.path / TABLE) from None


def _check_writable(folder: pathlib.Path, what: pathlib.Path) -> None:
    """A folder can take new files (a probe made and removed: os.access says yes to root everywhere);
    :class:`~fel_mj.errors.DiskFullError` (exit 4) if not."""
    import tempfile

    try:
        probe = tempfile.mkdtemp(prefix=".fel_mj-probe-", dir=folder)
        os.rmdir(probe)
    except OSError as exc:
        raise write_error(exc, what, kept="nothing was written") from None  # unwritable: exit 4, as a full disk
