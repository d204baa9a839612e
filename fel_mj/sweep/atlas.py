"""The robustness atlas: where each learner holds, over the hardware a real arm brings.

One map is one sweep (:func:`fel_mj.sweep.run_sweep`) per learner, over two axes of
:data:`MAPS`, on the batched engine, locally or on Dask distributed:

- ``encoder-noise``: encoder counts per motor turn x angle noise, on the desktop profile;
- ``coulomb-alpha``: Coulomb friction x alpha (pure Coulomb: no stiction);
- ``delay-alpha``: sensor delay x alpha, the delay told and untold;
- ``tool-alpha``: tool mass at the pen x alpha;
- ``lag-jitter``: current-loop time constant x control-period jitter, on the desktop profile;
- ``zero-shot-<map>``: the same axes, each learner trained on the 8 for its trials, then
  frozen, writing every other digit once (the zero-shot runner, :func:`run_zero_shot`).

A learner that takes no alpha (trial-wise learners) gets the map without its alpha axis.
Noisy maps repeat every cell over seeds; a cell is the median of its runs. :func:`envelope`
reads the maps back and states, per learner and map, the region in which the learner stays
at most 5 % of PD (``scripts/atlas.py`` is the command line; docs/sweep.md the sizes).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from fel_mj.errors import ConfigError
from fel_mj.sweep.columns import Column
from fel_mj.sweep.grid import ArmRun, Grid
from fel_mj.sweep.runner import _batch_key, _Cache, _pd_config, _pd_key, _task_reference, input_row, metric_row, \
    register_runner

__all__ = ["AtlasMap", "MAPS", "SIZES", "DEFAULT_LEARNERS", "atlas_grid", "run_atlas_map", "run_zero_shot",
           "envelope", "envelope_markdown", "atlas_figure", "ENVELOPE_PCT", "ZERO_SHOT_COLUMNS", "TEST_CHARACTERS"]

#: The learners of an atlas unless told otherwise (each gets its own sweep per map): every learning one.
DEFAULT_LEARNERS: tuple[str, ...] = ("nl-mimo-fel", "mimo-fel", "regressor-fel", "nl-mimo-fel-online", "ilc",
                                     "direct-inverse")
#: The sizes of a map: ``small`` proves the command, ``full`` is the atlas (10 seeds a noisy cell),
#: ``medium`` the full axes with 3 seeds a noisy cell (what a loaded 2-core machine finishes in an hour).
SIZES: tuple[str, ...] = ("small", "medium", "full")
#: Seeds of a noisy map's cell at the ``medium`` size.
MEDIUM_SEEDS: int = 3
#: The envelope's bound: the region where a learner's error stays at most this [% of PD].
ENVELOPE_PCT = 5.0
#: The digits a zero-shot map writes after training on the 8.
TEST_CHARACTERS: str = "012345679"

_ALPHA_FULL = [0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0, 160.0]
_SEEDS_FULL = list(range(10))


@dataclass(frozen=True)
class AtlasMap:
    """One map of the atlas: its two axes (x, y), their values per size, the settings it fixes.

    Attributes
    ----------
    name : str
    title : str
    x, y : str
        Grid fields of the map's axes (y may be ``alpha``: dropped for a learner without one).
    axes : mapping of size to mapping of field to values
        Every swept field per size (``seed`` repeats a cell; ``delay_compensation`` splits panels).
    fixed : mapping
        Fields every run of the map has (besides ``controller``, the learner).
    """

    name: str
    title: str
    x: str
    y: str
    axes: Mapping[str, Mapping[str, Sequence[Any]]]
    fixed: Mapping[str, Any] = field(default_factory=dict)


MAPS: dict[str, AtlasMap] = {m.name: m for m in (
    AtlasMap("encoder-noise", "encoder counts x angle noise (desktop profile)", "hardware.encoder_counts",
             "noise_std",
             {"small": {"hardware.encoder_counts": [256, 4096], "noise_std": [0.0, 3e-4], "seed": [0]},
              "full": {"hardware.encoder_counts": [128, 256, 512, 1024, 2048, 4096, 16384, 65536],
                       "noise_std": [0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3], "seed": _SEEDS_FULL}},
             {"hardware": "desktop"}),
    AtlasMap("coulomb-alpha", "Coulomb friction x alpha (no stiction)", "hardware.coulomb_nm", "alpha",
             {"small": {"hardware.coulomb_nm": [0.0, 0.05], "alpha": [5.0, 20.0]},
              "full": {"hardware.coulomb_nm": [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2], "alpha": _ALPHA_FULL}}),
    AtlasMap("delay-alpha", "sensor delay x alpha, the delay told and untold", "delay_ms", "alpha",
             {"small": {"delay_compensation": [True, False], "delay_ms": [0.0, 10.0], "alpha": [5.0, 20.0]},
              "full": {"delay_compensation": [True, False], "delay_ms": [float(d) for d in range(0, 21, 2)],
                       "alpha": _ALPHA_FULL}}),
    AtlasMap("tool-alpha", "tool mass x alpha", "tool_mass", "alpha",
             {"small": {"tool_mass": [0.0, 0.2], "alpha": [5.0, 20.0]},
              "full": {"tool_mass": [0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4], "alpha": _ALPHA_FULL}}),
    AtlasMap("lag-jitter", "current-loop lag x jitter (desktop profile)", "hardware.jitter_ms",
             "hardware.current_tau_ms",
             {"small": {"hardware.current_tau_ms": [0.0, 2.0], "hardware.jitter_ms": [0.0, 0.5], "seed": [0]},
              "full": {"hardware.current_tau_ms": [0.0, 0.2, 0.5, 1.0, 2.0, 5.0],
                       "hardware.jitter_ms": [0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 0.9], "seed": _SEEDS_FULL}},
             {"hardware": "desktop"}),
)}
for _m in list(MAPS.values()):  # medium: the full axes, fewer seeds
    _med = {k: (list(v)[:MEDIUM_SEEDS] if k == "seed" else v) for k, v in _m.axes["full"].items()}
    MAPS[_m.name] = dataclasses.replace(_m, axes={"small": _m.axes["small"], "medium": _med, "full": _m.axes["full"]})
for _m in list(MAPS.values()):  # the zero-shot error of the 8-trained learners over the same axes
    MAPS[f"zero-shot-{_m.name}"] = dataclasses.replace(_m, name=f"zero-shot-{_m.name}",
                                                       title=f"zero-shot after the 8: {_m.title}")


def _takes_alpha(learner: str) -> bool:
    """Whether the learner has an adaptation gain (a trial-wise learner has none)."""
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.model import ArmModel

    return make_learner(learner, model=ArmModel()).alpha is not None


def atlas_grid(name: str, learner: str, size: str = "full", *, trials: int = 10,
               seeds: int | None = None) -> tuple[Grid, list]:
    """The grid of one map for one learner, and the map's (x, y) pair (y None: a learner without alpha).

    ``seeds`` keeps the first that many seeds of a noisy map's cells (None: the size's own).

    Raises
    ------
    ConfigError
        An unknown map or size, or a bad ``seeds`` (one line).
    """
    if name not in MAPS:
        raise ConfigError(f"unknown atlas map {name!r}; the maps: {', '.join(MAPS)}")
    if size not in SIZES:
        raise ConfigError(f"atlas size must be one of {', '.join(SIZES)}, got {size!r}")
    m = MAPS[name]
    axes = {k: list(v) for k, v in m.axes[size].items()}
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise ConfigError(f"seeds must be a positive integer (seeds a noisy cell), got {seeds!r}")
        if "seed" in axes:
            axes["seed"] = axes["seed"][:seeds]
    y: str | None = m.y
    if m.y == "alpha" and not _takes_alpha(learner):
        del axes["alpha"]  # a trial-wise learner takes no alpha: its map is one row over x
        y = None
    grid = Grid({"controller": learner, "trials": trials, **m.fixed, **axes})
    return grid.validate(), [(m.x, y)]


def run_atlas_map(name: str, out: str | pathlib.Path, *, learners: Sequence[str] = DEFAULT_LEARNERS,
                  size: str = "full", trials: int = 10, cluster: str | None = "local", workers: int | None = None,
                  chunk_size: int | None = None, resume: bool = False, progress=False,
                  seeds: int | None = None) -> dict[str, Any]:
    """Run one atlas map: a sweep per learner into ``out/<learner>/``, on Dask distributed by default.

    Every learner's grid is validated before the first sweep starts. ``cluster="local"`` starts one
    real ``LocalCluster`` for the whole map (``workers`` processes, default one per core, each
    batch threading over its share of the cores); an address uses a running scheduler; None runs
    in this process. Chunks hold at most 100 arm-runs, and at least two chunks keep two workers busy.

    The rate counts only the arm-runs run now: a resumed map's finished chunks are not in it.
    At the end the map's figure (:func:`atlas_figure`) and a timing record
    ``timing-<UTC time>.json`` (runs, wall time, CPU time of this process and of the local
    cluster's workers once closed, the load average) are written into ``out``.

    Returns
    -------
    dict
        ``results``: learner -> SweepResult; ``runs``: arm-runs run now; ``runs_total``: the map's
        arm-runs (with those a resumed map found done); ``wall_time_s`` (cluster start and figures
        included); ``per_run_s`` (None when nothing was left to run); ``learners``: learner -> runs
        and wall time; ``figure``: the map's PNG.
    """
    import json
    import os

    from fel_mj._io import write_text_atomic
    from fel_mj.sweep.api import run_sweep
    from fel_mj.sweep.engines import ClusterError
    from fel_mj.sweep.grid import plan_chunks
    from fel_mj.sweep.store import SweepFolder

    grids = {L: atlas_grid(name, L, size, trials=trials, seeds=seeds) for L in learners}  # every grid before any runs
    runner = "zero-shot" if name.startswith("zero-shot-") else "batch"
    out = pathlib.Path(out)
    local = None
    load0 = os.getloadavg()
    cpu0 = _cpu_s()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    t0 = time.perf_counter()
    per: dict[str, dict[str, Any]] = {}
    try:
        if cluster == "local":
            try:
                from dask.distributed import LocalCluster
            except ImportError:
                raise ClusterError("the atlas runs on Dask distributed: pip install 'fel_mj[sweep]'") from None
            n = workers or os.cpu_count() or 1
            local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                 silence_logs=40, env={"FEL_MJ_BATCH_THREADS": str(max(1, (os.cpu_count() or 1) // n))})
            cluster = local.scheduler_address
        out.mkdir(parents=True, exist_ok=True)
        results = {}
        for L, (grid, pairs) in grids.items():
            size_ = chunk_size or max(1, min(100, math.ceil(grid.n_runs / 2)))
            chunks = plan_chunks(grid.n_runs, size_, min_chunk=1)
            pending = SweepFolder(out / L, grid, chunks).pending(resume=resume)  # reads only
            t1 = time.perf_counter()
            results[L] = run_sweep(grid, out / L, chunk_size=size_, min_chunk=1, runner=runner, cluster=cluster,
                                   workers=workers, resume=resume, progress=progress, pairs=pairs,
                                   tags={"atlas_map": name, "atlas_size": size,
                                         **({} if seeds is None else {"atlas_seeds": seeds})})
            per[L] = {"runs": sum(chunks[i][1] - chunks[i][0] for i in pending), "runs_total": grid.n_runs,
                      "wall_time_s": time.perf_counter() - t1}
    finally:
        if local is not None:
            local.close()
    figure = atlas_figure(out)
    wall = time.perf_counter() - t0
    runs = sum(v["runs"] for v in per.values())
    record = {"map": name, "size": size, "seeds": seeds, "trials": trials, "runner": runner, "learners": per, "runs": runs,
              "runs_total": sum(v["runs_total"] for v in per.values()), "wall_time_s": wall,
              "per_run_s": wall / runs if runs else None, "cpu_s": _cpu_s() - cpu0, "started_utc": started, "cpu_count": os.cpu_count(),
              "loadavg_start": list(load0), "loadavg_end": list(os.getloadavg()), "workers": workers,
              "cluster": "local" if local is not None else (cluster or "in-process")}
    stamp = started.replace(":", "").replace("-", "")
    write_text_atomic(out / f"timing-{stamp}.json", json.dumps(record, indent=2) + "\n")
    return {"results": results, "runs": runs, "runs_total": record["runs_total"], "wall_time_s": wall,
            "per_run_s": record["per_run_s"], "learners": per, "figure": figure}


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished children (a closed local cluster's workers)."""
    import resource

    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


# ---------------------------------------------------------------- the zero-shot runner
#: The columns the zero-shot runner adds to the table.
ZERO_SHOT_COLUMNS: tuple[Column, ...] = (
    Column("zero_shot_mean_pct", "float64", "% of PD", "mean over the test digits of the frozen learner's RMS "
           "pen error in % of that digit's PD"),
    Column("zero_shot_max_pct", "float64", "% of PD", "the worst test digit's, likewise"),
    Column("zero_shot_worst", "string", "", "the worst test digit"),
    Column("zero_shot_pct", "list<float64>", "% of PD", f"every test digit's, in the order {TEST_CHARACTERS}"),
)


@register_runner("zero-shot")
def run_zero_shot(runs: Sequence[ArmRun], *, nthread: int | None = None) -> list[dict[str, Any]]:
    """Each arm-run trains on its task (the 8), is frozen, then writes every test digit once, batched.

    The training is the batched runner's (its row's metrics are the training's); each test digit
    is one frozen trial of the trained parameters (``run_batch(..., params=, learn=False)``) beside
    the PD trial of that digit on the same arm, gains, sensors and hardware.
    """
    import os

    from fel_mj.arm.api import resolve_seed
    from fel_mj.arm.batch import run_batch

    if nthread is None:
        nthread = int(os.environ.get("FEL_MJ_BATCH_THREADS", "0") or 0)
    cache = _Cache()
    runs = [r if resolve_seed(r.config) is r.config else dataclasses.replace(r, config=resolve_seed(r.config))
            for r in runs]
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(_batch_key(r), []).append(i)
    rows: list[Any] = [None] * len(runs)
    for members in groups.values():
        group = [runs[i] for i in members]
        arms = [cache.arm(r) for r in group]
        t0 = time.perf_counter()
        ref = _task_reference(group[0].config.model, group[0].task)
        pd = _pd_trials(run_batch, ref, group, arms, nthread)
        trained = run_batch(ref, [r.config for r in group], models=arms, nthread=nthread)
        tests: list[list[float]] = [[] for _ in group]
        for ch in TEST_CHARACTERS:
            task = dataclasses.replace(group[0].task, character=ch)
            ref_c = _task_reference(group[0].config.model, task)
            pd_c = _pd_trials(run_batch, ref_c, group, arms, nthread)
            frozen = run_batch(ref_c, [dataclasses.replace(r.config, trials=1) for r in group], models=arms,
                               nthread=nthread, learn=False, params=[t.params for t in trained])
            for j, (f, p) in enumerate(zip(frozen, pd_c)):
                ok = not f.diverged and f.trials and p is not None
                tests[j].append(100 * f.trials[0].pen_error_rms_mm / p.pen_error_rms_mm if ok else math.nan)
        wall = time.perf_counter() - t0
        for i, r, res, p, zs in zip(members, group, trained, pd, tests):
            error = None if p is not None else "the PD baseline diverged"
            if error is None and res.diverged:
                error = res.reason or "diverged"
            z = np.asarray(zs, dtype=float)
            bad = not np.isfinite(z).all() or error is not None
            rows[i] = {**input_row(r, alpha=res.alpha, reference=ref),
                       **metric_row(res.trials if error is None else [], pd=p, error=error,
                                    wall_time_s=wall / len(group), batch_arms=len(group), batch_wall_time_s=wall),
                       "zero_shot_mean_pct": None if bad else float(z.mean()),
                       "zero_shot_max_pct": None if bad else float(z.max()),
                       "zero_shot_worst": None if bad else TEST_CHARACTERS[int(np.argmax(z))],
                       "zero_shot_pct": [None if not math.isfinite(v) else float(v) for v in zs]}
    return rows


def _check_zero_shot(grid) -> None:
    """What the zero-shot runner cannot do, refused at validation (before the sweep folder exists): it trains
    from zero, learning, beside the PD baselines (no load_params, freeze or baselines=false)."""
    from fel_mj.sweep.runner import batch_threads, refuse_fields

    batch_threads()
    refuse_fields(grid, ("load_params", "freeze", "baselines"), "zero-shot")


run_zero_shot.uses_all_cores = True  # type: ignore[attr-defined]
run_zero_shot.check = _check_zero_shot  # type: ignore[attr-defined]
run_zero_shot.columns = ZERO_SHOT_COLUMNS  # type: ignore[attr-defined]


def _pd_trials(run_batch, ref, group, arms, nthread) -> list:
    """The PD trial of each arm-run on ``ref`` (one batch arm per distinct PD key); None where it diverged."""
    firsts: dict[tuple, int] = {}
    for j, r in enumerate(group):
        firsts.setdefault(_pd_key(r), j)
    order = list(firsts.values())
    res = run_batch(ref, [_pd_config(group[j].config) for j in order], models=[arms[j] for j in order],
                    nthread=nthread)
    by_key = {_pd_key(group[j]): (None if (x.diverged or not x.trials) else x.trials[0]) for j, x in zip(order, res)}
    return [by_key[_pd_key(r)] for r in group]


# ---------------------------------------------------------------- the envelope
def _cells(table, grid: Grid, x: str, y: str | None, metric: str):
    """Median of ``metric`` per (x, y) cell over its runs, the share of them stable, the axis values."""
    from fel_mj.sweep.maps import map_columns, stable_mask

    cols = map_columns(table, grid.axes)
    vals = np.array([np.nan if v is None else v for v in table.column(metric).to_pylist()], dtype=float)
    xs = sorted(grid.axes[x])
    ys = sorted(grid.axes[y]) if y is not None else [None]
    stable = stable_mask(cols)
    panels = {}
    split = [k for k in grid.axes if k not in (x, y, "seed") and len(grid.axes[k]) > 1]
    keys = [dict(zip(split, v)) for v in _product([grid.axes[k] for k in split])]
    for key in keys:
        rows = np.ones(table.num_rows, dtype=bool)
        for k, v in key.items():
            rows &= cols[k] == v
        M = np.full((len(ys), len(xs)), np.nan)
        S = np.zeros_like(M)
        for j, yv in enumerate(ys):
            for i, xv in enumerate(xs):
                sel = rows & (cols[x] == xv)
                if y is not None:
                    sel &= cols[y] == yv
                if sel.any():
                    S[j, i] = stable[sel].mean()
                    ok = sel & np.isfinite(vals)
                    M[j, i] = np.median(vals[ok]) if ok.any() else np.nan
        panels[tuple(key.items())] = (M, S)
    return panels, xs, ys


def _product(lists):
    import itertools

    return list(itertools.product(*lists))


def envelope(folders: Sequence[str | pathlib.Path], bound: float = ENVELOPE_PCT) -> list[dict[str, Any]]:
    """Per sweep folder of an atlas map (one learner): the cells where it stays at most ``bound`` % of PD.

    A cell holds when its runs' median error (the last trial's, or the worst unseen digit's on a
    zero-shot map) is at most ``bound`` and every run of it stayed stable. For each value of the
    map's x axis the y values that hold are listed, and the largest x at which any cell holds.

    Returns
    -------
    list of dict
        ``learner``, ``map``, ``panel`` (the split, e.g. the delay told or untold), ``metric``, ``x``,
        ``y``, ``cells``, ``holding``, ``by_x`` (x -> list of y that hold), ``x_max`` (or None).
    """
    import json

    from fel_mj.sweep.store import read_table

    out = []
    for folder in folders:
        folder = pathlib.Path(folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        grid = Grid(manifest["grid"])
        table = read_table(folder)
        learner = grid.axes["controller"][0]
        name = (manifest.get("tags") or {}).get("atlas_map")
        m = MAPS.get(name)
        if m is None:
            raise ConfigError(f"{folder}: not the sweep folder of an atlas map (its manifest names none)")
        y = m.y if m.y in grid.axes else None
        metric = "zero_shot_max_pct" if name.startswith("zero-shot-") else "pct_of_pd_last"
        panels, xs, ys = _cells(table, grid, m.x, y, metric)
        for key, (M, S) in panels.items():
            hold = (M <= bound) & (S == 1.0)
            by_x = {xv: [ys[j] for j in range(len(ys)) if hold[j, i]] for i, xv in enumerate(xs)}
            passing = [xv for xv, yl in by_x.items() if yl]
            out.append({"learner": learner, "map": name, "panel": dict(key), "metric": metric, "x": m.x, "y": y,
                        "cells": int(M.size), "holding": int(hold.sum()), "by_x": by_x,
                        "x_max": max(passing) if passing else None})
    return out


def envelope_markdown(rows: Sequence[Mapping[str, Any]], bound: float = ENVELOPE_PCT) -> str:
    """The envelope as a Markdown table: per learner and map, where the learner stays <= ``bound`` % of PD."""
    lines = [f"| learner | map | panel | cells at most {bound:g} % of PD | x at which a cell holds | "
             f"largest x that holds | y that hold there |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        panel = ", ".join(f"{k}={v}" for k, v in r["panel"].items()) or "-"
        if r["x_max"] is None:
            there = "none"
        else:
            yl = r["by_x"][r["x_max"]]
            there = "-" if r["y"] is None else f"{r['y']} in [{min(yl):g}, {max(yl):g}]"
        xm = "none" if r["x_max"] is None else f"{r['x']} = {r['x_max']:g}"
        xs = ", ".join(f"{xv:g}" for xv, yl in r["by_x"].items() if yl) or "none"
        lines.append(f"| {r['learner']} | {r['map']} | {panel} | {r['holding']} / {r['cells']} | {xs} | {xm} | "
                     f"{there} |")
    return "\n".join(lines)


# ---------------------------------------------------------------- one figure per map
_METRIC_LABEL = {"pct_of_pd_last": "last trial, % of PD", "zero_shot_max_pct": "worst unseen digit, % of its PD"}


def _map_folders(map_dir: pathlib.Path) -> list[pathlib.Path]:
    """The finished sweep folders (one per learner) of a map folder, in the default learners' order."""
    found = [p.parent for p in sorted(map_dir.glob("*/manifest.json")) if (p.parent / "results.parquet").is_file()]
    rank = {L: i for i, L in enumerate(DEFAULT_LEARNERS)}
    return sorted(found, key=lambda p: (rank.get(p.name, len(rank)), p.name))


def _outline(ax, hold: np.ndarray) -> None:
    """Draw the border of the holding cells (True) of an imshow grid: white under black, cell edges only."""
    segs = []
    nj, ni = hold.shape
    for j in range(nj):
        for i in range(ni):
            if not hold[j, i]:
                continue
            for dj, di, seg in ((-1, 0, ((i - .5, i + .5), (j - .5, j - .5))), (1, 0, ((i - .5, i + .5), (j + .5, j + .5))),
                                (0, -1, ((i - .5, i - .5), (j - .5, j + .5))), (0, 1, ((i + .5, i + .5), (j - .5, j + .5)))):
                jj, ii = j + dj, i + di
                if not (0 <= jj < nj and 0 <= ii < ni and hold[jj, ii]):
                    segs.append(seg)
    for xs_, ys_ in segs:
        ax.plot(xs_, ys_, color="white", lw=3.2, solid_capstyle="round")
    for xs_, ys_ in segs:
        ax.plot(xs_, ys_, color="black", lw=1.6, solid_capstyle="round")


def atlas_figure(map_dir: str | pathlib.Path, bound: float = ENVELOPE_PCT) -> pathlib.Path | None:
    """One figure of an atlas map: a panel per learner (and per split, e.g. the delay told or untold), the
    cells' median error (the envelope's metric) on one colour scale, the envelope outlined.

    The outlined cells are those :func:`envelope` counts as holding: median at most ``bound`` % of PD,
    every run stable. Written as ``<map_dir>/atlas_<map>.png``; None when no learner's sweep has finished.
    """
    import io
    import json

    import matplotlib
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    from fel_mj._io import write_bytes_atomic
    from fel_mj.sweep.maps import _label, _short
    from fel_mj.sweep.store import read_table

    map_dir = pathlib.Path(map_dir)
    rows = []
    name = None
    for folder in _map_folders(map_dir):
        manifest = json.loads((folder / "manifest.json").read_text())
        name = (manifest.get("tags") or {}).get("atlas_map")
        m = MAPS.get(name)
        if m is None:
            continue
        grid = Grid(manifest["grid"])
        table = read_table(folder)
        y = m.y if m.y in grid.axes else None
        metric = "zero_shot_max_pct" if name.startswith("zero-shot-") else "pct_of_pd_last"
        panels, xs, ys = _cells(table, grid, m.x, y, metric)
        for key, (M, S) in panels.items():
            rows.append((grid.axes["controller"][0], dict(key), M, S, xs, ys, y, table, metric, m))
    if not rows:
        return None
    m, metric = rows[0][9], rows[0][8]
    learners = list(dict.fromkeys(r[0] for r in rows))
    ncol = max(sum(1 for r in rows if r[0] == L) for L in learners)
    finite = np.concatenate([r[2][np.isfinite(r[2]) & (r[2] > 0)] for r in rows])
    lo = float(finite.min()) if finite.size else 1.0
    hi = float(finite.max()) if finite.size else 10.0
    # the scale spans the bound; below 0.05 % of PD (an exact fit on the ideal arm) cells share one colour
    lo = max(min(lo, bound / 2), 0.05)
    hi = max(hi, bound * 2, lo * 10)
    norm = LogNorm(vmin=lo, vmax=hi)
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="0.75")
    heights = [max(1.4, 0.28 * max(len(r[5]) for r in rows if r[0] == L) + 1.0) for L in learners]
    fig = Figure(figsize=(5.2 * ncol + 1.2, sum(heights) + 0.8), dpi=90, layout="constrained")
    gs = fig.add_gridspec(len(learners), ncol, height_ratios=heights)
    axes, im = [], None
    for li, L in enumerate(learners):
        for k, (_, panel, M, S, xs, ys, y, table, _, _) in enumerate(r for r in rows if r[0] == L):
            ax = fig.add_subplot(gs[li, k])
            axes.append(ax)
            im = ax.imshow(np.ma.masked_invalid(M), origin="lower", aspect="auto", cmap=cmap, norm=norm,
                           interpolation="nearest")
            for j in range(M.shape[0]):
                for i in range(M.shape[1]):
                    dark = np.isfinite(M[j, i]) and norm(M[j, i]) > 0.6
                    ax.text(i, j, _short(M[j, i]), ha="center", va="center", fontsize=5.5,
                            color="white" if dark else "black")
            _outline(ax, (M <= bound) & (S == 1.0))
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=6)
            ax.set_xlabel(_label(table, m.x), fontsize=7)
            if y is not None:
                ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=6)
                ax.set_ylabel(_label(table, y), fontsize=7)
            else:
                ax.set_yticks([])
            extra = ", ".join(f"{pk} {pv}" for pk, pv in panel.items())
            ax.set_title(L + (f" ({extra})" if extra else ""), fontsize=8)
    cbar = fig.colorbar(im, ax=axes, label=f"median, {_METRIC_LABEL[metric]}", shrink=0.8)
    from matplotlib.ticker import FuncFormatter

    from matplotlib.ticker import NullFormatter

    cbar.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
    cbar.ax.yaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f"{m.title}\noutlined: the envelope (median <= {bound:g} % of PD, every run stable); "
                 f"grey: no run stayed finite", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_bytes_atomic(map_dir / f"atlas_{name}.png", buf.getvalue())
