"""Sweeps over every RunConfig field, the hardware profile's and the supervisor's (issue 15 items 2 and 4).

Each runner (serial and batched) applies every field it is given: its row equals the same RunConfig run
by run_task (the command line's path, with its files). A grid over hardware.* fields runs on a real
LocalCluster. The table holds the resolved value of every field (no NaN where a field has a value), its
units in the Parquet field metadata.
"""

import dataclasses
import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from fel_mj.arm.api import RunConfig, character_task, run_task
from fel_mj.arm.model import HEAVY_MODEL
from fel_mj.errors import DivergedError
from fel_mj.sweep import Grid, GridError, read_table, run_sweep
from fel_mj.sweep.columns import table_columns
from fel_mj.sweep.runner import RUNNERS as REGISTERED
from fel_mj.sweep.runner import run_chunk, run_chunk_batched

BASE = {"trials": 2, "duration": 1.0, "return_duration": 0.3, "controller": "mimo-fel"}  # a learner with alpha
#: Every registered runner (a new one must be added here, or the test below fails).
RUNNERS = {"serial": run_chunk, "batch": lambda runs: run_chunk_batched(runs, nthread=2)}


def test_every_registered_runner_is_asked_for_every_field():
    import fel_mj.sweep.atlas  # noqa: F401  (registers the zero-shot runner: the registry is complete here)

    assert set(REGISTERED) == set(RUNNERS) | {"zero-shot"}  # zero-shot: test_zero_shot_runner_... below


@pytest.mark.parametrize("field", ["load_params", "freeze", "baselines"])
def test_zero_shot_runner_applies_or_refuses_the_fields_run_batch_does_not_take(field, params_file, tmp_path):
    from fel_mj.errors import ConfigError
    from fel_mj.sweep.runner import get_runner

    import fel_mj.sweep.atlas  # noqa: F401

    grid = Grid({**BASE, **_fields(params_file)[field]}).validate()
    check = getattr(get_runner("zero-shot"), "check", None)
    if callable(check):
        try:
            check(grid)
        except ConfigError:
            return  # refused at validation: fine
    (run,) = grid.runs()
    (row,) = get_runner("zero-shot")([run])
    rms, pd, _ = _reference(run.config, tmp_path)
    np.testing.assert_allclose(row["rms_per_trial_mm"], rms, rtol=1e-9, atol=0)
    assert (row["pd_rms_mm"] is None) == (not run.config.baselines)


def test_every_runconfig_field_is_asked_or_refused_at_validation():
    """Each RunConfig field is in the per-field test below (applied by every runner), or the grid refuses it in
    one line (a per-run file the sweep does not write)."""
    from fel_mj.arm.api import RunConfig
    from fel_mj.sweep.grid import _NOT_SWEPT

    asked = {k.split(".")[0] for grid in _fields("p.npz").values() for k in grid}
    for f in dataclasses.fields(RunConfig):
        if f.name in _NOT_SWEPT:
            with pytest.raises(GridError, match=f"grid field {f.name} is not accepted"):
                Grid({f.name: [None]})
        else:
            assert f.name in asked, f"RunConfig.{f.name} is not asked of the runners"


@pytest.fixture(scope="module")
def params_file(tmp_path_factory):
    """A MIMO-FEL parameter file learned on the same short 8 (for load_params and freeze)."""
    d = tmp_path_factory.mktemp("params")
    cfg = RunConfig(controller="mimo-fel", trials=2, return_duration=0.3, baselines=False, out_dir=str(d),
                    save_params=str(d / "p.npz"))
    run_task(character_task("8", duration=1.0), task="digit-8", config=cfg)
    return str(d / "p.npz")


def _fields(params_file):
    """One grid per field: a value other than the default (with what it needs to matter)."""
    return {
        "controller": {"controller": "nl-mimo-fel"},
        "trials": {"trials": 3},
        "kp": {"kp": [[14.0, 3.0]]},
        "kd": {"kd": [[1.5, 0.3]]},
        "alpha": {"alpha": 7.0},
        "delay_ms": {"delay_ms": 3.0},
        "delay_compensation": {"delay_ms": 3.0, "delay_compensation": False},
        "noise_std": {"noise_std": 1e-4},
        "seed": {"noise_std": 1e-4, "seed": 5},
        "model": {"model": str(HEAVY_MODEL)},
        "load_params": {"load_params": params_file},
        "freeze": {"load_params": params_file, "freeze": True},
        "return_duration": {"return_duration": 0.5},
        "baselines": {"baselines": False},
        "controller_options.time_scale": {"controller_options.time_scale": 0.05},
        "hardware": {"hardware": "desktop"},
        "hardware.current_tau_ms": {"hardware": "desktop", "hardware.current_tau_ms": 0.6},
        "hardware.coulomb_nm": {"hardware.coulomb_nm": 0.03},
        # timing jitter and lost frames draw random numbers: the seed's draws, the same in every runner
        "hardware.jitter_ms": {"hardware.jitter_ms": 0.5, "hardware.drop_rate": 0.01, "seed": 3},
        # PD and the oracle stay below a 30 % share of steps at the torque limit, alpha = 1e4 does not: stopped, or frozen
        "supervisor.saturation_fraction": {"alpha": 1e4, "supervisor.saturation_fraction": 0.3},
        "supervisor.action": {"alpha": 1e4, "supervisor.saturation_fraction": 0.3, "supervisor.action": "freeze"},
    }


def _reference(config: RunConfig, tmp_path):
    """The same RunConfig through run_task (its files in tmp_path): (per-trial RMS [mm], PD's RMS, error)."""
    ref = character_task("8", duration=1.0, config=config)
    cfg = dataclasses.replace(config, out_dir=str(tmp_path))
    try:
        res = run_task(ref, task="digit-8", config=cfg)
        trials, error = list(res.trials), None
        pd = res.baselines.get("pd")
    except DivergedError as exc:
        summary = json.loads(next(tmp_path.glob("*/summary.json")).read_text())
        trials = [t["pen_error_rms_mm"] for t in summary["trials"]]  # the last one may be cut short by the trip
        pd = summary.get("baselines", {}).get("pd")
        return trials, (pd or {}).get("pen_error_rms_mm"), exc
    return [m.pen_error_rms_mm for m in trials], None if pd is None else pd.pen_error_rms_mm, error


@pytest.mark.parametrize("runner", sorted(RUNNERS))
@pytest.mark.parametrize("field", sorted(_fields("p.npz")))
def test_each_runner_applies_each_field(runner, field, params_file, tmp_path):
    grid = Grid({**BASE, **_fields(params_file)[field]}).validate()
    (run,) = grid.runs()
    (row,) = RUNNERS[runner]([run])
    rms, pd, error = _reference(run.config, tmp_path)
    assert row["diverged"] == (error is not None), (row["diverged_reason"], error)
    if error is not None:  # a tripped run: the same trip, the trials before it
        assert error.reason in row["diverged_reason"]
    np.testing.assert_allclose(row["rms_per_trial_mm"], rms[:len(row["rms_per_trial_mm"])], rtol=1e-9, atol=0)
    # every trial; after a trip, every complete one (the row counts no trial the trip cut short)
    assert row["trials_done"] == len(row["rms_per_trial_mm"]) and \
        row["trials_done"] in ((len(rms),) if error is None else (len(rms) - 1, len(rms)))
    if run.config.baselines:
        assert row["pd_rms_mm"] == pytest.approx(pd, rel=1e-9)
    else:
        assert row["pd_rms_mm"] is None and row["pct_of_pd_last"] is None
    # the row names what the run used
    for k, v in _fields(params_file)[field].items():
        if k in ("kp", "kd"):
            assert (row[f"{k}_shoulder"], row[f"{k}_elbow"]) == tuple(v[0])
        elif k == "hardware.coulomb_nm":
            assert row["hardware.coulomb_nm_shoulder"] == row["hardware.coulomb_nm_elbow"] == v
        elif k in ("model", "load_params"):
            assert row[k].endswith(v.split("/")[-1])
        elif k == "hardware":
            assert row[k].startswith(v)
        else:
            assert row[k] == v, k
    assert row["seed"] == run.config.seed and isinstance(row["seed"], int)


def test_each_field_of_the_table_has_its_resolved_value_no_nan(tmp_path):
    """Defaults everywhere (no seed, no duration, no height, default alpha): every row names them."""
    grid = Grid({"trials": 1, "controller": ["mimo-fel", "pd"], "delay_ms": [0, 4]})
    r = run_sweep(grid, tmp_path / "sw", chunk_size=4, min_chunk=1, workers=1, maps=False)
    table = pq.read_table(r.table_path)
    rows = table.to_pylist()
    # null only where a field has no value: alpha for pd, the ideal arm's encoder and filter, no parameter file
    may_be_null = {"hardware.encoder_counts", "hardware.velocity_filter_hz", "load_params"}
    for row in rows:
        assert not row["diverged"], row["diverged_reason"]
        for k, v in row.items():
            if k == "alpha" and row["controller"] == "pd":
                assert v is None
                continue
            if k in may_be_null:
                continue
            assert v is not None, k
            if isinstance(v, float):
                assert math.isfinite(v), k
        assert row["duration"] == 3.0 and row["height"] == 0.08 and isinstance(row["seed"], int)
        assert row["model"] == "models/twolink.xml" and len(row["model_sha256"]) == 64
        assert row["batch_arms"] >= 1 and row["batch_wall_time_s"] >= row["wall_time_s"] > 0
    mimo = [row for row in rows if row["controller"] == "mimo-fel"]
    assert mimo[0]["alpha"] == 20.0 and mimo[1]["alpha"] < 20.0 and not mimo[1]["alpha_given"]  # lowered for 4 ms
    # units in the field metadata, and the grid in the schema's
    unit = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in table.schema}
    assert (unit["tool_mass"], unit["noise_std"], unit["kp_shoulder"], unit["torque_peak_last_nm"]) == \
        ("kg", "rad", "N m/rad", "N m")
    assert unit["delay_ms"] == "ms" and unit["pct_of_pd_last"] == "% of PD" and unit["hardware.coulomb_nm_elbow"] == "N m"
    meta = table.schema.metadata
    assert json.loads(meta[b"fel_mj.grid"]) == grid.canonical() and meta[b"fel_mj.grid_hash"].decode() == grid.hash()
    assert set(json.loads(meta[b"fel_mj.columns"])) == set(table.schema.names) == {c.name for c in table_columns(grid)}


def test_a_sweep_over_hardware_fields_on_a_real_local_dask_cluster(tmp_path):
    import dask.distributed as distributed

    grid = Grid({"trials": 1, "duration": 1.0, "hardware": "desktop", "hardware.encoder_counts": [1024, 65536],
                 "hardware.current_tau_ms": [0.0, 1.0], "controller": "regressor-fel"})
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        r = run_sweep(grid, tmp_path / "dask", chunk_size=2, min_chunk=1, cluster=cluster.scheduler_address,
                      maps=False)
    assert (r.n_chunks, r.chunks_run, r.diverged) == (2, 2, 0)
    rows = read_table(r.path).to_pylist()
    assert [(x["hardware.encoder_counts"], x["hardware.current_tau_ms"]) for x in rows] == \
        [(1024, 0.0), (1024, 1.0), (65536, 0.0), (65536, 1.0)]
    for x in rows:  # the rest of the desktop profile, resolved
        assert x["hardware.gear_ratio"] == 50.0 and x["hardware.velocity_filter_hz"] == 250.0
        assert x["delay_ms"] == 2.0 and x["hardware"].startswith("desktop+encoder_counts=")
    # each stage changes the run, and each row equals its single-arm run (the batch = single)
    assert len({x["rms_last_mm"] for x in rows}) == 4
    single = run_chunk(grid.runs())
    for a, b in zip(rows, single):
        assert a["rms_last_mm"] == pytest.approx(b["rms_last_mm"], rel=1e-9)
        assert a["pd_rms_mm"] == pytest.approx(b["pd_rms_mm"], rel=1e-9)


@pytest.mark.parametrize("axes, match", [
    ({"hardware.encoder_counts": [1024]}, "velocity_filter_hz is needed with an encoder"),
    ({"hardware.jitter_ms": [1.5]}, "jitter_ms must be below the 1 ms control period"),
    ({"hardware.delay_ms": [2.0]}, "hardware.delay_ms is not accepted: the run's sensor delay is delay_ms"),
    ({"hardware.name": ["x"]}, "hardware.name is not accepted"),
    ({"hardware.gear": [2.0]}, "unknown grid field 'hardware.gear'; a hardware field is one of"),
    ({"hardware": ["laptop"]}, "hardware must be one of ideal, desktop, harsh or a .toml file"),
    ({"hardware": "desktop", "hardware.coulomb_nm": [0.1]}, "breakaway_nm must be >= coulomb_nm"),
    ({"hardware.drop_rate": [0.7]}, "drop_rate must be a finite number >= 0 and < 0.5"),
    ({"supervisor": ["x"]}, "give one threshold as supervisor.FIELD"),
    ({"supervisor.action": ["halt"]}, "action must be 'stop' or 'freeze'"),
    ({"supervisor.limit": [1]}, "unknown grid field 'supervisor.limit'"),
])
def test_bad_hardware_and_supervisor_fields_are_refused_before_anything_runs(axes, match, tmp_path):
    with pytest.raises(GridError, match=match) as info:
        run_sweep({"trials": 1, **axes}, tmp_path / "sw", min_chunk=1)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "sw").exists()


def test_the_grid_delay_replaces_the_profiles_own():
    """delay_ms = 0 on the desktop profile is 0 (RunConfig alone would read 0 as "the profile's 2 ms")."""
    g = Grid({"hardware": "desktop", "delay_ms": [0, 4], "noise_std": [0.0]}).validate()
    assert [r.config.delay_ms for r in g.runs()] == [0.0, 4.0]
    assert [r.config.hardware.delay_ms for r in g.runs()] == [0.0, 4.0]
    assert Grid({"hardware": "desktop"}).validate().run(0).config.delay_ms == 2.0


def test_runs_without_a_seed_get_one_from_the_grid():
    g = Grid({"noise_std": 1e-4, "controller": "mimo-fel", "alpha": [5, 10]})
    a, b = g.runs()
    assert a.config.seed != b.config.seed and a.config.seed == Grid(dict(g.canonical())).run(0).config.seed
    assert Grid({"noise_std": 1e-4, "controller": "mimo-fel", "alpha": [5, 10], "seed": 3}).run(1).config.seed == 3


def test_maps_label_their_axes_with_units_and_colour_in_the_cells_units(tmp_path):
    from matplotlib.colors import LogNorm

    from fel_mj.sweep.maps import map_columns, map_figure

    grid = Grid({"trials": 2, "duration": 1.0, "controller": "mimo-fel", "alpha": [5, 10], "delay_ms": [0, 2]})
    r = run_sweep(grid, tmp_path / "sw", chunk_size=4, min_chunk=1, workers=1)
    table = read_table(r.path)
    cols = map_columns(table, grid.axes)
    xs, ys = [0.0, 2.0], [5.0, 10.0]
    acc = map_figure(table, cols, [{}], "accuracy", "delay_ms", "alpha", xs, ys)
    ax, cbar = acc.axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("delay_ms [ms]", "alpha [1/s]")
    assert cbar.get_ylabel() == "median, last trial, % of PD"           # the cells' own unit, not log10
    assert isinstance(ax.images[0].norm, LogNorm)                          # a log scale, ticks in % of PD
    texts = sorted(t.get_text() for t in ax.texts)
    assert all(float(t) > 0 for t in texts) and len(texts) == 4
    stab = map_figure(table, cols, [{}], "stability", "delay_ms", "alpha", xs, ys)
    ax, cbar = stab.axes
    assert ax.get_title() == "" and stab._suptitle.get_text() == "stability: alpha [1/s] x delay_ms [ms]"
    assert cbar.get_ylabel() == "share of the cell's runs that stayed stable"
    # panels are titled only by what tells them apart
    grid2 = Grid({"trials": 1, "duration": 1.0, "alpha": [5, 10], "delay_ms": [0, 2],
                  "controller": ["mimo-fel", "regressor-fel"]})
    r2 = run_sweep(grid2, tmp_path / "sw2", chunk_size=8, min_chunk=1, workers=1, maps=False)
    t2 = read_table(r2.path)
    fig = map_figure(t2, map_columns(t2, grid2.axes), [{"controller": "mimo-fel"}, {"controller": "regressor-fel"}],
                     "stability", "delay_ms", "alpha", xs, ys)
    assert [a.get_title() for a in fig.axes if a.get_label() != "<colorbar>"] == \
        ["controller mimo-fel", "controller regressor-fel"]
