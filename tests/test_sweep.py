"""Sweeps (fel_mj.sweep): the grid and its bad inputs, chunks, a tiny sweep end to end, resume, a real Dask cluster.

The tasks are short (an 8 written in 1 s, 1-2 trials) so that every sweep here runs in seconds.
"""

import io
import json
import math
import socket

import numpy as np
import pyarrow.parquet as pq
import pytest

from fel_mj.arm.api import RunConfig, character_task, compare_controllers
from fel_mj.arm.variants import model_variant_xml
from fel_mj.arm.model import DEFAULT_MODEL
from fel_mj.errors import ConfigError
from fel_mj.sweep import Grid, GridError, load_grid, plan_chunks, read_table, run_chunk, run_sweep
from fel_mj.sweep import engines
from fel_mj.sweep.api import SweepProgress
from fel_mj.cli.sweep import main
from fel_mj.sweep.maps import cell_values, stable_mask
from fel_mj.sweep.runner import METRIC_COLUMNS, metric_row, run_chunk_batched
from fel_mj.sweep.store import row_schema, rows_to_table

SHORT = {"trials": 2, "duration": 1.0, "controller": "mimo-fel"}  # a 1 s 8, two trials, a learner that has an alpha


def _grid(**axes):
    return Grid({**SHORT, **axes})


# ------------------------------------------------------------------ the grid
def test_grid_arg_and_toml_forms(tmp_path):
    toml = tmp_path / "g.toml"
    toml.write_text('[grid]\ncontroller = "mimo-fel"\nalpha = [10, 20]\ncharacter = [8, "3"]\nkp = [[10, 2], [20, 4]]\ntrials = 3\n'
                    '[grid.controller_options]\nvariant = ["default", "001"]\n[sweep]\nchunk_size = 150\n')
    g, settings = load_grid(toml, ["delay_ms=0,5", "seed=none,1", "kd=1.2:0.25"])
    assert settings == {"chunk_size": 150}
    assert g.axes == {"controller": ("mimo-fel",), "alpha": (10.0, 20.0), "character": ("8", "3"),
                      "kp": ((10.0, 2.0), (20.0, 4.0)),
                      "trials": (3,), "controller_options.variant": ("default", "001"),
                      "delay_ms": (0.0, 5.0), "seed": (None, 1), "kd": ((1.2, 0.25),)}
    assert g.n_runs == 2 * 2 * 2 * 2 * 2 * 2
    assert g.swept() == ["alpha", "character", "kp", "controller_options.variant", "delay_ms", "seed"]
    # the last axis varies fastest; a point is every field's value
    assert g.point(0)["seed"] is None and g.point(1)["seed"] == 1 and g.point(1)["alpha"] == 10.0
    assert g.point(g.n_runs - 1)["alpha"] == 20.0
    r = g.run(1)
    assert r.config.kp == (10.0, 2.0) and r.config.controller_options == {"variant": "default"}
    assert r.task.character == "8" and r.config.trials == 3
    # --grid replaces the file's axis of the same name
    g2, _ = load_grid(toml, ["alpha=5"])
    assert g2.axes["alpha"] == (5.0,)
    assert g.hash() == load_grid(toml, ["delay_ms=0,5", "seed=none,1", "kd=1.2:0.25"])[0].hash()
    assert g.hash() != g2.hash()
    # command-line values in their types: options parsed, strings kept, none is None
    g3, _ = load_grid(None, ["controller=mimo-fel", "controller_options.u_filter=true,false",
                             "controller_options.variant=001", "model=none", "character=8,3", "load_params=none"])
    assert g3.axes == {"controller": ("mimo-fel",), "controller_options.u_filter": (True, False),
                       "controller_options.variant": ("001",),
                       "model": (None,), "character": ("8", "3"), "load_params": (None,)}


def test_the_grid_file_in_docs_validates(tmp_path):
    import pathlib
    import re

    doc = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "sweep.md").read_text()
    (tmp_path / "g.toml").write_text(re.search(r"```toml\n(.*?)```", doc, re.S).group(1))
    g, settings = load_grid(tmp_path / "g.toml")
    assert g.validate().n_runs == 60 and settings == {"chunk_size": 100}


BAD_GRIDS = [
    ({"alhpa": [1, 2]}, "unknown grid field 'alhpa'; accepted: controller, trials"),
    ({"alpha": []}, "grid field alpha: empty range"),
    ({"alpha": [10, 10]}, "grid field alpha: value 10.0 given twice"),
    ({"alpha": ["abc"]}, "grid field alpha: expected a float or none, got 'abc'"),
    ({"alpha": [-1]}, r"grid point \{trials=2, controller='mimo-fel', alpha=-1.0\}: alpha must be a finite number > 0, got -1.0"),
    ({"trials": [0]}, "trials must be a positive integer, got 0"),
    ({"trials": [1.5]}, "grid field trials: expected a int, got 1.5"),
    ({"controller": ["mimo-fel", "magic"]},
     "controller must be one of pd, oracle, mimo-fel, regressor-fel.*got .magic."),
    ({"controller": ["pd"], "alpha": [10]}, "alpha applies to a learning controller"),
    ({"delay_ms": [0.5]}, "delay_ms must be 0 <= delay < .* in whole 1 ms control steps, got 0.5 ms"),
    ({"delay_ms": [5000]}, "delay_ms must be 0 <= delay < 1000 ms"),
    ({"noise_std": [float("nan")]}, "grid field noise_std: expected a finite number, got nan"),
    ({"tool_mass": [-1]}, r"tool_mass must be a finite number >= 0 \[kg\], got -1"),
    ({"mass_scale": [0]}, "mass_scale must be a finite number > 0, got 0"),
    ({"damping_scale": ["nan"]}, "grid field damping_scale: expected a finite number, got nan"),
    ({"character": ["#"]}, "grid task '#'"),
    ({"kp": ["1:2:3"]}, "grid field kp: expected a number or a pair 'a:b'"),
    ({"kp": [[-1, 2]]}, "kp must be finite and > 0 per joint, got .-1.0, 2.0."),
    ({"controller_options.bogus": [1]}, "bad option for controller mimo-fel: .* unexpected keyword argument 'bogus'"),
    ({"controller": "nl-mimo-fel", "alpha": [10]}, "nl-mimo-fel takes none"),
    ({"controller_options.variant": ["002"]}, "MIMO-FEL variant must be one of default, 001"),
    ({"controller_options": [{"variant": "001"}]}, "give one option as controller_options.KEY"),
    ({"out_dir": ["x"]}, "grid field out_dir is not accepted"),
    ({"save_params": ["p.npz"]}, "grid field save_params is not accepted"),
    ({"load_params": ["/nonexistent.npz"]}, "parameter file not found: /nonexistent.npz"),
    ({"model": ["/nonexistent.xml"]}, "model file not found"),
]


@pytest.mark.parametrize("axes, match", BAD_GRIDS, ids=[m[:30] for _, m in BAD_GRIDS])
def test_bad_grids_are_refused_in_one_line(axes, match):
    with pytest.raises(GridError, match=match) as e:
        Grid({**SHORT, **axes}).validate()
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("args, match", [
    (["alpha="], "--grid alpha: empty range"),
    (["alpha=1,,2"], "--grid alpha: empty range or empty value"),
    (["alpha"], "--grid expects KEY=V1,V2"),
    (["alpha=1", "alpha=2"], "--grid alpha given twice"),
    ([], "empty grid"),
])
def test_bad_grid_args(args, match):
    with pytest.raises(GridError, match=match):
        load_grid(None, args)


@pytest.mark.parametrize("text, match", [
    ("[grid\nalpha = 1", "is not valid TOML"),
    ("[grids]\nalpha = [1]", r"unknown table\(s\) grids"),
    ("[sweep]\nchunk_size = 100", r"has no \[grid\] table"),
    ("[grid]\nalpha = [1]\n[sweep]\nchunks = 3", r"unknown \[sweep\] setting\(s\) chunks"),
])
def test_bad_grid_files(tmp_path, text, match):
    p = tmp_path / "g.toml"
    p.write_text(text)
    with pytest.raises(GridError, match=match):
        load_grid(p)
    with pytest.raises(GridError, match="grid file not found"):
        load_grid(tmp_path / "missing.toml")


def test_cli_bad_grid_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["--grid", "controller=mimo-fel", "--grid", "alpha=10,-5", "--grid", "trials=1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "alpha must be a finite number > 0, got -5.0" in err
    assert not out.exists()
    assert main(["--grid", "controller=mimo-fel", "--grid", "alpha=10", "--chunk-size", "10", "--out", str(out), "--quiet"]) == 2
    assert "chunk_size must be an integer >= 100" in capsys.readouterr().err
    assert not out.exists()


def test_fel_mj_sweep_command_refuses_bad_input_in_one_line(tmp_path):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "fel_mj", "sweep", "--grid", "controller=mimo-fel", "--grid", "alpha=10,-5", "--grid", "trials=1",
                          "--out", str(tmp_path / "sw"), "--quiet"], capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("fel-mj sweep: error: grid point")
    assert not (tmp_path / "sw").exists()


# ----------------------------------------------------------------- chunking
@pytest.mark.parametrize("n, size, want", [
    (1000, 100, [100] * 10),
    (250, 100, [125, 125]),
    (99, 100, [99]),
    (100, 100, [100]),
    (1050, 100, [105] * 10),
    (7, 2, [3, 2, 2]),
])
def test_chunks_cover_the_grid_and_hold_at_least_chunk_size(n, size, want):
    chunks = plan_chunks(n, size, min_chunk=1)
    assert [b - a for a, b in chunks] == want
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(chunks[i][1] == chunks[i + 1][0] for i in range(len(chunks) - 1))


def test_chunk_size_below_the_floor_is_refused():
    with pytest.raises(ConfigError, match="chunk_size must be an integer >= 100"):
        plan_chunks(1000, 50)
    with pytest.raises(ConfigError, match="chunk_size must be an integer >= 1"):
        plan_chunks(10, 0, min_chunk=1)
    plan_chunks(1000, 50, min_chunk=10)  # a lower floor is the caller's explicit choice


# ------------------------------------------------------------- end to end
def _direct(config: RunConfig, duration: float):
    """The same arm-run through the single-arm API, in memory: PD trial and the learner's trials."""
    ref = character_task("8", duration=duration, config=config)
    res = compare_controllers(ref, trials=config.trials, config=config, kinds=("pd", config.controller))
    return res["pd"][0], res[config.controller]


def test_tiny_sweep_end_to_end(tmp_path):
    variant_file = tmp_path / "tool.xml"
    variant_file.write_text(model_variant_xml(DEFAULT_MODEL, tool_mass=0.1))
    # a 2 s 8 at moderate alpha: no run trips the divergence supervisor
    grid = Grid({"controller": "mimo-fel", "trials": 2, "duration": 2.0, "alpha": [5, 10], "delay_ms": [0, 4], "tool_mass": [0.0, 0.1],
                 "seed": 3, "noise_std": 1e-4})
    r = run_sweep(grid, tmp_path / "sw", chunk_size=3, min_chunk=1, workers=1, runner="serial")
    assert (r.n_runs, r.n_chunks, r.chunks_run, r.chunks_skipped) == (8, 2, 2, 0)
    table = read_table(r.path)
    assert table.equals(pq.read_table(r.table_path))
    assert table.num_rows == 8 and table.column("grid_index").to_pylist() == list(range(8))
    assert table.schema == row_schema(grid)
    rows = table.to_pylist()
    for row in rows:  # every input is in its row
        p = grid.point(row["grid_index"])
        assert (row["alpha"], row["delay_ms"], row["tool_mass"]) == (p["alpha"], p["delay_ms"], p["tool_mass"])
        assert row["trials"] == 2 and row["seed"] == 3 and row["character"] == "8" and row["duration"] == 2.0
        assert row["trials_done"] == 2 and not row["diverged"]
        assert {c.name for c in METRIC_COLUMNS} <= set(row)
    # metrics equal a direct single run of the same configuration: bit for bit on the shipped arm;
    # with the tool through the variant's MJCF file, whose text holds numbers to about 6 digits
    # (MjSpec.to_xml), so the two arms differ in the last bits: 1e-9 relative
    for row in rows:
        model = str(variant_file) if row["tool_mass"] else None
        cfg = RunConfig(controller="mimo-fel", alpha=row["alpha"], delay_ms=row["delay_ms"], trials=2, seed=3,
                        noise_std=1e-4, model=model)
        pd, trials = _direct(cfg, 2.0)
        rtol = 1e-9 if row["tool_mass"] else 0.0
        got = [row[k] for k in ("rms_first_mm", "rms_last_mm", "max_last_mm", "feedback_share_last",
                                "param_norm_last", "pd_rms_mm", "pct_of_pd_last")]
        want = [trials[0].pen_error_rms_mm, trials[-1].pen_error_rms_mm, trials[-1].pen_error_max_mm,
                trials[-1].feedback_share, trials[-1].param_norm, pd.pen_error_rms_mm,
                100 * trials[-1].pen_error_rms_mm / pd.pen_error_rms_mm]
        np.testing.assert_allclose(got, want, rtol=rtol, atol=0)
        np.testing.assert_allclose(row["rms_per_trial_mm"], [m.pen_error_rms_mm for m in trials], rtol=rtol, atol=0)
        if not row["tool_mass"]:
            assert got == want  # exactly
    # the tool changes the arm: the rows with and without it differ
    assert rows[0]["rms_first_mm"] != rows[1]["rms_first_mm"]
    # maps: stability and accuracy of alpha x delay and of alpha x tool mass, real PNGs
    names = sorted(p.name for p in r.maps)
    assert names == ["accuracy_alpha_x_delay_ms.png", "accuracy_alpha_x_tool_mass.png",
                     "stability_alpha_x_delay_ms.png", "stability_alpha_x_tool_mass.png"]
    import matplotlib.image as mpimg

    for p in r.maps:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(p)
        assert img.shape[0] > 200 and img.shape[1] > 300 and img[..., :3].std() > 0.05  # not blank
    # the accuracy map's cells are the medians of the rows they cover
    cols = {n: np.asarray(table.column(n).to_numpy(zero_copy_only=False)) for n in ("alpha", "delay_ms",
            "tool_mass", "diverged", "rms_first_mm", "rms_last_mm", "pct_of_pd_last")}
    S, A, N, _ = cell_values(cols, np.ones(8, bool), "delay_ms", "alpha", [0.0, 4.0], [5.0, 10.0])
    assert N.tolist() == [[2, 2], [2, 2]]
    sel = (cols["alpha"] == 10.0) & (cols["delay_ms"] == 4.0)
    assert A[1, 1] == np.median(cols["pct_of_pd_last"][sel])
    assert S[1, 1] == stable_mask(cols)[sel].mean()
    manifest = json.loads((r.path / "manifest.json").read_text())
    assert manifest["grid_hash"] == grid.hash() and manifest["chunks"] == [[0, 4], [4, 8]]


def test_a_diverging_arm_is_a_row_and_does_not_stop_the_chunk():
    # masses, rotor inertias and damping at 1e-6 of the arm's: MuJoCo flags a huge acceleration
    # in the first step (the supervisor's non-finite physics); alpha 1e300: the learner saturates
    # the motors at once (the supervisor's torque limit)
    g = Grid({"controller": "mimo-fel", "trials": 2, "duration": 1.0, "baselines": False, "armature_scale": 1e-6, "damping_scale": 1e-6,
              "mass_scale": [1.0, 1e-6], "alpha": [10.0, 1e300]}).validate()
    rows = run_chunk(g.runs())
    by = {(r["mass_scale"], r["alpha"]): r for r in rows}
    ok = by[(1.0, 10.0)]
    assert not ok["diverged"] and ok["trials_done"] == 2 and math.isfinite(ok["rms_last_mm"])
    phys = by[(1e-6, 10.0)]
    assert phys["diverged"] and "non-finite physics" in phys["diverged_reason"]
    assert phys["diverged_reason"].startswith("DivergedError: diverged in write segment of trial 1")
    over = by[(1.0, 1e300)]
    assert over["diverged"] and "torque limit" in over["diverged_reason"]
    assert [r["grid_index"] for r in rows] == list(range(4))


#: The wall-time columns (they differ from run to run)
WALL = ["wall_time_s", "batch_wall_time_s"]


def _same_rows(a, b, rtol=1e-9):
    """The same inputs, verdicts and counts; floats to rtol on the runs that did not diverge (the batch
    sums over its arms, so another process or chunk changes the last bits)."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert {k: v for k, v in x.items() if not isinstance(v, (float, list))} == \
            {k: v for k, v in y.items() if not isinstance(v, (float, list))}
        if not x["diverged"]:
            for k, v in x.items():
                if isinstance(v, (float, list)) and k not in WALL:
                    np.testing.assert_allclose(y[k], v, rtol=rtol, atol=0, err_msg=k)


def _stable(row):
    return not row["diverged"] and row["rms_last_mm"] <= row["rms_first_mm"]


def test_batched_runner_rows_equal_the_serial_runner():
    # one batch per task and model layout (the tool adds a body), each arm its own variant,
    # learner, gains, delay, noise and seed; PD baselines batched too
    g = Grid({"trials": 2, "duration": 2.0, "seed": 3, "noise_std": 1e-4, "controller": ["mimo-fel", "regressor-fel"],
              "alpha": [2.5, 10], "delay_ms": [0, 3], "tool_mass": [0.0, 0.1], "mass_scale": 1.3}).validate()
    serial, batched = run_chunk(g.runs()), run_chunk_batched(g.runs())
    assert [r["grid_index"] for r in batched] == list(range(g.n_runs))
    assert [_stable(r) for r in batched] == [_stable(r) for r in serial]
    assert sum(map(_stable, serial)) == g.n_runs  # every run stable: the comparison covers them all
    def exact(row):  # inputs, counts and flags
        return {k: v for k, v in row.items() if not isinstance(v, float) and k not in ("rms_per_trial_mm",
                                                                                     "diverged_reason", "batch_arms")}

    for a, b in zip(serial, batched):
        assert exact(a) == exact(b)
        if _stable(a):  # an unstable run is chaotic: last-bit differences grow (docs/sweep.md)
            for k in (c.name for c in METRIC_COLUMNS):
                if isinstance(a[k], float) and k not in WALL:
                    np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=0, err_msg=k)
            np.testing.assert_allclose(b["rms_per_trial_mm"], a["rms_per_trial_mm"], rtol=1e-9, atol=0)


def test_batched_runner_reports_diverged_arms_and_goes_on():
    # alpha 1e300: the learner saturates the motors at once; the batch's supervisor stops that arm only
    g = Grid({"controller": "mimo-fel", "trials": 2, "duration": 1.0, "alpha": [10.0, 1e300]}).validate()
    ok, bad = run_chunk_batched(g.runs())
    assert not ok["diverged"] and ok["trials_done"] == 2 and math.isfinite(ok["pct_of_pd_last"])
    assert bad["diverged"] and "at its torque limit" in bad["diverged_reason"]


def test_metric_row_marks_non_finite_results_diverged():
    from fel_mj.arm.types import TrialMetrics

    good = TrialMetrics(1.0, 2.0, 0.01, 0.5, 3.0, 1.0)
    bad = TrialMetrics(float("nan"), 2.0, 0.01, 0.5, 3.0, 1.0)
    assert not metric_row([good], pd=good, error=None, wall_time_s=0.0)["diverged"]
    row = metric_row([good, bad], pd=None, error=None, wall_time_s=0.0)
    # the second trial, numbered from 1 as everywhere
    assert row["diverged"] and row["diverged_reason"] == "non-finite result: pen_error_rms_mm of trial 2"
    assert row["pct_of_pd_last"] is None and row["pd_rms_mm"] is None  # no baseline: null, not NaN
    none = metric_row([], pd=None, error=None, wall_time_s=0.0)
    assert none["diverged"] and none["rms_last_mm"] is None and none["diverged_reason"] == "no trial finished"


def test_runners_by_name_and_by_import_path():
    from fel_mj.sweep import get_runner

    assert get_runner("serial") is run_chunk and get_runner("batch") is run_chunk_batched
    assert get_runner("fel_mj.sweep.runner:run_chunk") is run_chunk
    with pytest.raises(ConfigError, match="unknown runner 'batchy'; registered: batch, serial"):
        get_runner("batchy")
    with pytest.raises(ConfigError, match="cannot import runner fel_mj.nope:run"):
        get_runner("fel_mj.nope:run")


def test_rows_with_unknown_columns_are_refused():
    g = _grid(alpha=[10])
    with pytest.raises(ConfigError, match="columns the table does not have: surprise"):
        rows_to_table([{"grid_index": 0, "surprise": 1}], row_schema(g))


# ------------------------------------------------------- folders and resume
class _Counting:
    """A runner that counts its calls and can stop the sweep (Ctrl-C) at call ``stop_at``."""

    def __init__(self, stop_at=None):
        self.calls, self.stop_at = [], stop_at

    def __call__(self, runs):
        self.calls.append([r.index for r in runs])
        if self.stop_at is not None and len(self.calls) == self.stop_at:
            raise KeyboardInterrupt
        return run_chunk(runs)


def test_interrupted_sweep_resumes_without_redoing_finished_chunks(tmp_path):
    grid = Grid({"controller": "mimo-fel", "trials": 1, "duration": 1.0, "alpha": [5, 10, 20, 40, 80, 160]})
    out = tmp_path / "sw"
    first = _Counting(stop_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(grid, out, chunk_size=2, min_chunk=1, runner=first, workers=1)
    assert first.calls == [[0, 1], [2, 3]]
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["chunk-000000.parquet"]
    assert not (out / "results.parquet").exists()  # no partial table
    with pytest.raises(ConfigError, match="exists; give --resume to continue it"):
        run_sweep(grid, out, chunk_size=2, min_chunk=1, workers=1)
    again = _Counting()
    r = run_sweep(grid, out, chunk_size=2, min_chunk=1, runner=again, workers=1, resume=True, maps=False)
    assert again.calls == [[2, 3], [4, 5]]  # chunk 0 was not run again
    assert (r.chunks_run, r.chunks_skipped) == (2, 1)
    fresh = run_sweep(grid, tmp_path / "fresh", chunk_size=2, min_chunk=1, workers=1, maps=False, runner="serial")
    assert read_table(r.path).drop(WALL).equals(read_table(fresh.path).drop(WALL))
    # resuming a finished sweep runs nothing and rewrites the same table
    none = _Counting()
    assert run_sweep(grid, out, chunk_size=2, min_chunk=1, runner=none, workers=1, resume=True,
                     maps=False).chunks_run == 0 and none.calls == []


def test_resume_refuses_another_grid_or_chunking_and_overwrite_only_a_sweep_folder(tmp_path):
    grid = Grid({"controller": "mimo-fel", "trials": 1, "duration": 1.0, "alpha": [5, 10]})
    out = tmp_path / "sw"
    run_sweep(grid, out, chunk_size=1, min_chunk=1, workers=1, maps=False)
    other = Grid({"controller": "mimo-fel", "trials": 1, "duration": 1.0, "alpha": [5, 20]})
    with pytest.raises(ConfigError, match="cannot resume .* it holds a different grid"):
        run_sweep(other, out, chunk_size=1, min_chunk=1, resume=True)
    with pytest.raises(ConfigError, match="resume with the chunk size it was started with"):
        run_sweep(grid, out, chunk_size=2, min_chunk=1, resume=True)
    with pytest.raises(ConfigError, match="give --resume or --overwrite, not both"):
        run_sweep(grid, out, chunk_size=1, min_chunk=1, resume=True, overwrite=True)
    r = run_sweep(other, out, chunk_size=1, min_chunk=1, workers=1, overwrite=True, maps=False)
    assert read_table(r.path).column("alpha").to_pylist() == [5.0, 20.0]
    stranger = tmp_path / "not-a-sweep"
    stranger.mkdir()
    (stranger / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="--overwrite removes only a sweep folder"):
        run_sweep(grid, stranger, chunk_size=1, min_chunk=1, overwrite=True)
    assert (stranger / "keep.txt").read_text() == "mine"


def test_progress_is_plain_lines_off_a_terminal():
    s = io.StringIO()
    bar = SweepProgress(total=6, done=2, n_chunks=3, stream=s)
    bar.chunk(1, [{"diverged": False}, {"diverged": True}])
    bar.close()
    lines = s.getvalue().splitlines()
    assert "\r" not in s.getvalue()
    assert lines[0] == "sweep: resumed: 2/6 arm-runs already done"
    assert lines[1].startswith("sweep: chunk 1 done (1 this session): 4/6 arm-runs, 1 diverged")


def test_progress_is_a_tqdm_bar_on_a_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    s = Tty()
    bar = SweepProgress(total=6, done=2, n_chunks=3, stream=s)
    bar.chunk(1, [{"diverged": False}, {"diverged": True}])
    bar.close()
    assert bar.bar is not None and "\r" in s.getvalue() and "4/6" in s.getvalue() and "diverged=1" in s.getvalue()


def test_cli_runs_a_sweep(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["--grid", "controller=mimo-fel", "--grid", "alpha=10,20", "--grid", "trials=1", "--grid", "duration=1.0", "--out", str(out),
                 "--quiet", "--workers", "1", "--no-maps"]) == 0
    text = capsys.readouterr().out
    assert "2 arm-runs in 1 chunk(s) (1 run now, 0 resumed), 0 diverged" in text
    assert read_table(out).num_rows == 2
    assert main(["--grid", "controller=mimo-fel", "--grid", "alpha=10,20", "--grid", "trials=1", "--out", str(out), "--quiet"]) == 2
    assert "exists; give --resume" in capsys.readouterr().err


def test_local_worker_processes_give_the_same_rows(tmp_path):
    # the default local engine: a pool of spawned worker processes, one chunk per task
    grid = Grid({"controller": "mimo-fel", "trials": 1, "duration": 1.0, "alpha": [5, 10, 20, 40]})
    r = run_sweep(grid, tmp_path / "pool", chunk_size=2, min_chunk=1, workers=2, maps=False)
    manifest = json.loads((r.path / "manifest.json").read_text())
    assert manifest["engine"] == "processes" and r.chunks_run == 2
    inline = run_sweep(grid, tmp_path / "inline", chunk_size=2, min_chunk=1, workers=1, maps=False)
    assert json.loads((inline.path / "manifest.json").read_text())["engine"] == "inline"
    assert read_table(r.path).drop(WALL).equals(read_table(inline.path).drop(WALL))


# -------------------------------------------------------------- the cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_cluster_is_one_line_nonzero_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "sw"
    rc = main(["--grid", "controller=mimo-fel", "--grid", "alpha=10,20", "--grid", "trials=1", "--out", str(out), "--quiet",
               "--cluster", f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert rc != 0 and err.count("\n") == 1 and "cannot reach the Dask scheduler at 'tcp://127.0.0.1:" in err
    assert not out.exists()


def test_sweep_on_a_real_local_dask_cluster(tmp_path):
    import dask.distributed as distributed  # in the test extra: CI must run this, not skip it

    grid = Grid({"trials": 1, "duration": 1.0, "alpha": [5, 10, 20, 40], "controller": ["mimo-fel", "regressor-fel"]})
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        r = run_sweep(grid, tmp_path / "dask", chunk_size=2, min_chunk=1, cluster=cluster.scheduler_address,
                      maps=False)
        with distributed.Client(cluster) as client:  # the chunks ran on the cluster's worker processes
            workers = client.scheduler_info()["workers"]
            assert len(workers) == 2
    assert (r.n_chunks, r.chunks_run) == (4, 4)
    local = run_sweep(grid, tmp_path / "local", chunk_size=2, min_chunk=1, workers=1, maps=False)
    _same_rows(read_table(r.path).to_pylist(), read_table(local.path).to_pylist())
