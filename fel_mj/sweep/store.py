"""A sweep's folder: its manifest, one Parquet part per finished chunk, the table.

::

    <out>/manifest.json          the grid, its hash, the chunk plan, versions (written first)
    <out>/parts/chunk-000003.parquet   one per finished chunk (atomic: complete or absent)
    <out>/results.parquet        every row, sorted by grid_index (atomic; written when every chunk is done)
    <out>/*.png                  the maps (fel_mj.sweep.maps)

A resumed sweep (``resume=True``) reads the manifest, refuses a different grid or
chunk plan, and runs only the chunks without a readable part file. A folder is
never overwritten unless ``overwrite=True``, and then only a sweep folder (one
with a manifest) or an empty one is removed.
"""

from __future__ import annotations

import datetime as _dt
import json
import pathlib
import shutil
from typing import Any, Mapping, Sequence

import pyarrow as pa
import pyarrow.parquet as pq

from fel_mj._io import write_bytes_atomic, write_text_atomic
from fel_mj.errors import ConfigError
from fel_mj.sweep.columns import table_schema
from fel_mj.sweep.grid import Grid

__all__ = ["SweepFolder", "row_schema", "rows_to_table", "read_table", "MANIFEST", "TABLE"]

MANIFEST = "manifest.json"
TABLE = "results.parquet"
_FORMAT = "fel_mj.sweep"

def row_schema(grid: Grid, extra=()) -> pa.Schema:
    """The table's columns: every input (resolved), then the metrics (and a runner's ``extra``), units in
    each field's metadata (:mod:`fel_mj.sweep.columns`)."""
    return table_schema(grid, extra)


def rows_to_table(rows: Sequence[Mapping[str, Any]], schema: pa.Schema) -> pa.Table:
    """Rows (dicts) -> an Arrow table of ``schema`` (missing columns are null; strings stringified)."""
    names = schema.names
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

    # --------------------------------------------------------------- checks
    def check(self, *, resume: bool, overwrite: bool) -> None:
        """Refuse what must not happen, before anything is written (one-line ConfigError)."""
        if resume and overwrite:
            raise ConfigError("give --resume or --overwrite, not both")
        p = self.path
        if p.exists() and not p.is_dir():
            raise ConfigError(f"sweep folder {p} is a file")
        if not p.exists():
            parent = p.parent if str(p.parent) else pathlib.Path(".")
            if not parent.is_dir():
                raise ConfigError(f"sweep folder {p}: parent folder {parent} does not exist")
            return
        manifest = p / MANIFEST
        empty = not any(p.iterdir())
        if overwrite:
            if not (empty or manifest.is_file()):
                raise ConfigError(f"--overwrite removes only a sweep folder (with {MANIFEST}); {p} is not one")
            return
        if resume:
            if empty:
                return
            if not manifest.is_file():
                raise ConfigError(f"cannot resume {p}: it has no {MANIFEST} (not a sweep folder)")
            old = self.read_manifest()
            if old.get("grid_hash") != self.grid.hash():
                raise ConfigError(f"cannot resume {p}: it holds a different grid (hash "
                                  f"{str(old.get('grid_hash'))[:12]}, this grid {self.grid.hash()[:12]}); "
                                  f"use a new --out or --overwrite")
            if [tuple(c) for c in old.get("chunks", [])] != self.chunks:
                raise ConfigError(f"cannot resume {p}: it was cut into {len(old.get('chunks', []))} chunks of other "
                                  f"sizes; resume with the chunk size it was started with "
                                  f"({old.get('chunk_size')})")
            return
        if not empty:
            raise ConfigError(f"sweep folder {p} exists; give --resume to continue it, --overwrite to start "
                              f"it again, or a new --out")

    def read_manifest(self) -> dict[str, Any]:
        try:
            doc = json.loads((self.path / MANIFEST).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {self.path / MANIFEST}: {exc}") from None
        if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
            raise ConfigError(f"{self.path / MANIFEST} is not a fel_mj sweep manifest")
        return doc

    # -------------------------------------------------------------- writing
    def start(self, *, resume: bool, overwrite: bool, chunk_size: int, runner: str, engine: str) -> list[int]:
        """Create (or reopen) the folder and write the manifest; returns the chunks still to run."""
        from fel_mj import __version__
        from fel_mj.runs import git_commit

        if overwrite and self.path.exists():
            shutil.rmtree(self.path)
        self.parts.mkdir(parents=True, exist_ok=True)
        if not (resume and (self.path / MANIFEST).is_file()):
            doc = {"format": _FORMAT, "format_version": 1, "grid": self.grid.canonical(),
                   "grid_hash": self.grid.hash(), "n_runs": self.grid.n_runs, "chunk_size": chunk_size,
                   "chunks": [list(c) for c in self.chunks], "runner": runner, "engine": engine,
                   "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                   "fel_mj_version": __version__, "git_commit": git_commit(), "tags": self.tags}
            write_text_atomic(self.path / MANIFEST, json.dumps(doc, indent=2) + "\n")
        (self.path / TABLE).unlink(missing_ok=True)  # a table is only ever the complete one
        return [i for i in range(len(self.chunks)) if not self._part_ok(i)]

    def pending(self, *, resume: bool) -> list[int]:
        """The chunks still to run (without writing anything): all of them unless resumed."""
        if resume and self.parts.is_dir():
            return [i for i in range(len(self.chunks)) if not self._part_ok(i)]
        return list(range(len(self.chunks)))

    def part_path(self, i: int) -> pathlib.Path:
        return self.parts / f"chunk-{i:06d}.parquet"

    def _part_ok(self, i: int) -> bool:
        p = self.part_path(i)
        if not p.is_file():
            return False
        try:
            n = pq.ParquetFile(p).metadata.num_rows
        except Exception:
            return False  # unreadable: run the chunk again
        start, stop = self.chunks[i]
        return n == stop - start

    def write_part(self, i: int, rows: Sequence[Mapping[str, Any]]) -> pa.Table:
        """The rows of finished chunk ``i``, atomically, as its part file."""
        start, stop = self.chunks[i]
        if len(rows) != stop - start:
            raise ConfigError(f"chunk {i} returned {len(rows)} rows for {stop - start} arm-runs")
        table = rows_to_table(rows, self.schema)
        write_bytes_atomic(self.part_path(i), _parquet_bytes(table))
        return table

    def finish(self) -> pathlib.Path:
        """Every part into ``results.parquet`` (sorted by grid_index), atomically; its path."""
        missing = [i for i in range(len(self.chunks)) if not self._part_ok(i)]
        if missing:
            raise ConfigError(f"chunks {missing[:5]} have no part file: the sweep is not complete")
        table = pa.concat_tables([pq.read_table(self.part_path(i), schema=self.schema)
                                  for i in range(len(self.chunks))])
        table = table.sort_by("grid_index")
        return write_bytes_atomic(self.path / TABLE, _parquet_bytes(table))
