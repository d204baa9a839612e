#!/usr/bin/env python
"""The robustness atlas, one command per map (:mod:`fel_mj.sweep.atlas`), on a real local Dask cluster.

    python scripts/atlas.py list                                   # the maps, their axes and sizes
    python scripts/atlas.py coulomb-alpha --out logs/atlas         # one map, every default learner
    python scripts/atlas.py encoder-noise --size small --learners mimo-fel,ilc --out logs/atlas-small
    python scripts/atlas.py all --out logs/atlas                   # every map, one after the other
    python scripts/atlas.py envelope logs/atlas                    # where each learner stays <= 5 % of PD
    python scripts/atlas.py figure logs/atlas                      # (re)draw each map's figure
    python scripts/atlas.py timing logs/atlas                      # the maps' timing records, and in all

Each map writes ``<out>/<map>/<learner>/`` (a sweep folder: manifest, Parquet table, maps); a map
that was interrupted goes on with ``--resume`` (the rate printed counts only the arm-runs run then).
Each map also writes ``<out>/<map>/atlas_<map>.png`` (a panel per learner, the envelope outlined)
and ``<out>/<map>/timing-<UTC time>.json`` (arm-runs, wall time, load average). ``--cluster local`` (the default) starts a real
``dask.distributed.LocalCluster``; ``--cluster tcp://HOST:8786`` uses a running scheduler;
``--cluster none`` runs in this process.
"""

import argparse
import sys

from fel_mj.cli.common import EXIT_OK, Parser, guarded


def parser() -> argparse.ArgumentParser:
    from fel_mj.sweep.atlas import DEFAULT_LEARNERS, ENVELOPE_PCT, MAPS, SIZES

    p = Parser(prog="atlas.py", description=__doc__.splitlines()[0],
               epilog="maps: " + ", ".join(MAPS) + "; 'all' runs every map", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("map", help="a map (see 'list'), 'all', 'list', 'envelope', 'figure' or 'timing'")
    p.add_argument("folders", nargs="*", help="with 'envelope', 'figure' or 'timing': atlas folders to read (default: --out)")
    p.add_argument("--out", default="logs/atlas", help="the atlas folder (default logs/atlas)")
    p.add_argument("--size", default="full", choices=SIZES, help="the map's size: small proves the command")
    p.add_argument("--learners", default=",".join(DEFAULT_LEARNERS),
                   help=f"comma-separated learners (default {','.join(DEFAULT_LEARNERS)})")
    p.add_argument("--trials", type=int, default=10, help="trials of every arm-run (default 10)")
    p.add_argument("--seeds", type=int, default=None,
                   help="the first N seeds of a noisy map's cells (default: the size's: 10 full, 3 medium)")
    p.add_argument("--cluster", default="local",
                   help="local (a LocalCluster, default), tcp://HOST:PORT (a running scheduler) or none")
    p.add_argument("--workers", type=int, default=None, help="worker processes of a local cluster (default: 1, "
                   "the batched engine threads itself)")
    p.add_argument("--resume", action="store_true", help="go on with an interrupted map")
    p.add_argument("--bound", type=float, default=ENVELOPE_PCT, help="with 'envelope': the bound [%% of PD]")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def timing_markdown(records) -> str:
    """The timing records of atlas maps as a Markdown table, and their sum."""
    lines = ["| map | size | started (UTC) | arm-runs run | wall [s] | per arm-run [ms] | CPU [s] | per learner: runs, "
             "wall [s] | load average at start, end (1 min) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        per = "; ".join(f"{L} {v['runs']}, {v['wall_time_s']:.0f}" for L, v in r["learners"].items())
        size = r["size"] + (f", {r['seeds']} seed(s)" if r.get("seeds") else "")
        ms = "-" if not r["runs"] else f"{1e3 * r['wall_time_s'] / r['runs']:.0f}"
        cpu = f"{r['cpu_s']:.0f}" if r.get("cpu_s") is not None else "-"
        lines.append(f"| {r['map']} | {size} | {r['started_utc']} | {r['runs']} | {r['wall_time_s']:.1f} | {ms} | {cpu} | "
                     f"{per} | {r['loadavg_start'][0]:.1f}, {r['loadavg_end'][0]:.1f} |")
    runs = sum(r["runs"] for r in records)
    wall = sum(r["wall_time_s"] for r in records)
    if runs:
        lines.append(f"| **all** | | | **{runs}** | **{wall:.1f}** | **{1e3 * wall / runs:.0f}** | | "
                     f"10,000 arm-runs at this rate: {wall / runs * 1e4 / 60:.1f} min | |")
    return "\n".join(lines)


def main(argv=None) -> int:
    import json
    import pathlib

    from fel_mj.sweep.atlas import (DEFAULT_LEARNERS, MAPS, atlas_figure, atlas_grid, envelope, envelope_markdown,
                                    run_atlas_map)

    p = parser()
    args = p.parse_args(argv)
    if args.trials < 1:
        p.error(f"--trials must be >= 1, got {args.trials}")
    if args.seeds is not None and args.seeds < 1:
        p.error(f"--seeds must be >= 1, got {args.seeds}")
    learners = [s.strip() for s in args.learners.split(",") if s.strip()]

    def body() -> int:
        if args.map == "list":
            for name, m in MAPS.items():
                counts = {s: sum(atlas_grid(name, L, s, trials=args.trials, seeds=args.seeds)[0].n_runs for L in learners)
                          for s in m.axes}
                print(f"{name:>26}: {m.title}; y = {m.y}, x = {m.x}; arm-runs for {','.join(learners)}: "
                      + ", ".join(f"{s} {n}" for s, n in counts.items()))
            return EXIT_OK
        if args.map == "envelope":
            roots = [pathlib.Path(f) for f in (args.folders or [args.out])]
            folders = sorted({m.parent for r in roots for m in r.rglob("manifest.json")})
            found = [f for f in folders if (f / "results.parquet").is_file()]
            if not found:
                raise FileNotFoundError(f"no finished sweep folder under {', '.join(map(str, roots))}")
            unfinished = [str(f) for f in folders if f not in found]
            if unfinished:  # a map still running (or interrupted: --resume): said, not read
                print(f"atlas.py: note: {len(unfinished)} unfinished sweep folder(s) left out: {', '.join(unfinished)}",
                      file=sys.stderr)
            rows = envelope(found, args.bound)
            order, rank = list(MAPS), {L: i for i, L in enumerate(DEFAULT_LEARNERS)}  # map by map, as listed
            rows.sort(key=lambda r: (order.index(r["map"]), rank.get(r["learner"], len(rank)), r["learner"]))
            print(envelope_markdown(rows, args.bound))
            return EXIT_OK
        if args.map == "timing":
            roots = [pathlib.Path(f) for f in (args.folders or [args.out])]
            records = sorted((json.loads(t.read_text()) for r in roots for t in r.rglob("timing-*.json")),
                             key=lambda x: x["started_utc"])
            if not records:
                raise FileNotFoundError(f"no timing record under {', '.join(map(str, roots))}")
            print(timing_markdown(records))
            return EXIT_OK
        if args.map == "figure":
            roots = [pathlib.Path(f) for f in (args.folders or [args.out])]
            found = sorted({m.parent.parent for r in roots for m in r.rglob("manifest.json")})
            drawn = [p for p in (atlas_figure(d, args.bound) for d in found) if p is not None]
            if not drawn:
                raise FileNotFoundError(f"no finished atlas map under {', '.join(map(str, roots))}")
            for p_ in drawn:
                print(p_)
            return EXIT_OK
        names = list(MAPS) if args.map == "all" else [args.map]
        for name in names:  # an unknown map or learner fails here, before anything runs
            for L in learners:
                atlas_grid(name, L, args.size, trials=args.trials, seeds=args.seeds)
        cluster = None if args.cluster == "none" else args.cluster
        for name in names:
            r = run_atlas_map(name, pathlib.Path(args.out) / name, learners=learners, size=args.size,
                              trials=args.trials, cluster=cluster, workers=args.workers, resume=args.resume,
                              progress=not args.quiet, seeds=args.seeds)
            done = r["runs_total"] - r["runs"]
            rate = ("nothing left to run" if not r["runs"] else
                    f"{r['per_run_s'] * 1e3:.0f} ms per arm-run; 10,000 would take "
                    f"{r['per_run_s'] * 1e4 / 60:.1f} min at this rate")
            print(f"{name}: {r['runs']} arm-runs in {r['wall_time_s']:.1f} s ({rate})"
                  + (f"; {done} more were done before" if done else ""))
            for L, res in r["results"].items():
                t = r["learners"][L]
                print(f"  {L}: {t['runs']} runs now ({res.n_runs} in all) in {t['wall_time_s']:.1f} s, "
                      f"{res.diverged} diverged, table {res.table_path}")
                for m in res.maps:
                    print(f"    map: {m}")
            print(f"  figure: {r['figure']}")
        return EXIT_OK

    try:
        return guarded("atlas.py", body, kept="finished chunks are kept: rerun with --resume")
    except FileNotFoundError as exc:
        print(f"atlas.py: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # the guard a LocalCluster's worker processes need
    sys.exit(main())
