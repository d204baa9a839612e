"""Run a grid of arm-runs (alpha x delay x tool mass x ...) into a Parquet table and heatmaps.

    fel-mj sweep --grid alpha=5,10,20,40 --grid delay_ms=0,5,10,20 --grid trials=10 --out sweeps/a-d
    fel-mj sweep --config grid.toml --out sweeps/tool --cluster local     # a real local Dask cluster
    fel-mj sweep --config grid.toml --out sweeps/tool --resume            # after Ctrl-C or a kill

``scripts/sweep.py`` is the same command. Everything here is callable from Python:
:func:`fel_mj.sweep.run_sweep`.
"""

from __future__ import annotations

import argparse
import datetime as _dt

from fel_mj.cli.common import EXIT_OK, Parser, guarded
from fel_mj.errors import ConfigError
from fel_mj.sweep.grid import MIN_CHUNK, field_names

__all__ = ["main", "parser"]

_EXAMPLES = """\
examples:
  fel-mj sweep --grid controller=mimo-fel,regressor-fel --grid alpha=5,10,20,40 \\
      --grid delay_ms=0,5,10,20 --grid trials=10 --out sweeps/alpha-delay
  fel-mj sweep --grid hardware=desktop --grid hardware.encoder_counts=256,1024,4096 \\
      --grid noise_std=0,1e-4,3e-4 --grid trials=10 --out sweeps/encoder-noise --cluster local
  fel-mj sweep --config grid.toml --out sweeps/tool --resume      # after Ctrl-C or a kill

a grid field is a RunConfig field ({run}), controller_options.KEY, a hardware profile field
hardware.FIELD (on hardware, a preset or a TOML file: {hw}), a supervisor field supervisor.FIELD,
a model factor (mass_scale, damping_scale, armature_scale, tool_mass [kg]) or the task (character,
duration [s], height [m]); one value is a fixed setting. Pairs are a:b (kp=10:2,20:4); none is None.
--list-fields prints them all.
"""


def parser(prog: str = "fel-mj sweep") -> argparse.ArgumentParser:
    from fel_mj.sweep.grid import HARDWARE_FIELDS, RUN_FIELDS

    p = Parser(prog=prog, description="Run a grid of arm-runs; write a Parquet table and heatmaps.",
                epilog=_EXAMPLES.format(run=", ".join(f for f in RUN_FIELDS if f != "supervisor"),
                                        hw=", ".join(HARDWARE_FIELDS)),
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="TOML", default=None, help="grid file: a [grid] table (and [sweep] chunk_size)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="one axis of the grid (repeatable; replaces the file's axis of the same name)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="sweep folder (default logs/sweep-<YYYYmmdd-HHMMSS>); never overwritten without "
                        "--resume or --overwrite")
    p.add_argument("--chunk-size", type=int, default=None,
                   help=f"least arm-runs per chunk (>= {MIN_CHUNK}; default {MIN_CHUNK} or the file's)")
    p.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the chunks on Dask distributed: 'local' starts a local cluster, "
                        "tcp://HOST:PORT connects to a running scheduler")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes, a positive integer (default: every core; one with --runner "
                        "batch, which threads itself); 0 and negatives are refused")
    p.add_argument("--runner", default="batch",
                   help="chunk runner: batch (mujoco.batch.Batch, every core), serial (the single-arm loop), "
                        "or package.module:function")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue an interrupted sweep of the same grid")
    g.add_argument("--overwrite", action="store_true", help="start an existing sweep folder again")
    p.add_argument("--no-maps", action="store_true", help="skip the heatmap PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--list-fields", action="store_true", help="print the accepted grid fields and exit")
    return p


def main(argv=None, prog: str = "fel-mj sweep") -> int:
    """Parse, run, print; 0 on success, 2 on bad input, 4 on a failed write (full disk, file-size limit,
    read-only folder: the finished parts kept), 130 on Ctrl-C, 143 on SIGTERM."""
    from fel_mj.sweep.api import run_sweep
    from fel_mj.sweep.grid import load_grid

    p = parser(prog)
    args = p.parse_args(argv)
    if args.list_fields:
        print("\n".join(field_names()))
        return EXIT_OK

    def body() -> int:
        grid, settings = load_grid(args.config, args.grid)
        if args.chunk_size is not None:
            settings["chunk_size"] = args.chunk_size
        if args.out is not None and not args.out.strip():
            raise ConfigError("--out is empty: give a sweep folder DIR (or leave --out out for "
                              "logs/sweep-<YYYYmmdd-HHMMSS>)")
        out = args.out if args.out is not None else f"logs/sweep-{_dt.datetime.now():%Y%m%d-%H%M%S}"
        r = run_sweep(grid, out, chunk_size=settings.get("chunk_size"), runner=args.runner,
                      cluster=args.cluster, workers=args.workers, resume=args.resume, overwrite=args.overwrite,
                      progress=not args.quiet, maps=not args.no_maps)
        print(f"{r.n_runs} arm-runs in {r.n_chunks} chunk(s) ({r.chunks_run} run now, {r.chunks_skipped} resumed), "
              f"{r.diverged} diverged, {r.wall_time_s:.1f} s")
        print(f"table: {r.table_path}")
        for m in r.maps:
            print(f"map: {m}")
        return EXIT_OK

    return guarded(p.prog, body, kept="finished chunks are kept: rerun with --resume")
