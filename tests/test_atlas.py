"""The robustness atlas's infrastructure (issue 15 item 3): its maps, the zero-shot runner, the envelope,
and the command. The atlas's results are run later, by scripts/atlas.py; here, small maps."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest

from fel_mj.arm.api import RunConfig, build_feedback, character_task, hardware_profile, supervisor_of
from fel_mj.arm.learners import make_learner
from fel_mj.arm.loop import run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.arm.sensors import SensorOptions
from fel_mj.errors import ConfigError
from fel_mj.sweep import read_table
from fel_mj.sweep.atlas import (MAPS, TEST_CHARACTERS, atlas_grid, envelope, envelope_markdown, run_atlas_map,
                                run_zero_shot)

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(MAPS))
@pytest.mark.parametrize("learner", ["mimo-fel", "nl-mimo-fel"])
def test_every_map_validates_for_learners_with_and_without_alpha(name, learner):
    for size in ("small", "full"):
        grid, [(x, y)] = atlas_grid(name, learner, size)
        assert x in grid.axes and grid.axes["controller"] == (learner,) and grid.axes["trials"] == (10,)
        if MAPS[name].y == "alpha" and learner == "nl-mimo-fel":  # a trial-wise learner takes no alpha
            assert y is None and "alpha" not in grid.axes
        else:
            assert y == MAPS[name].y and y in grid.axes


def test_the_full_atlas_has_its_axes():
    m = MAPS["delay-alpha"].axes["full"]
    assert m["delay_compensation"] == [True, False] and len(m["delay_ms"]) == 11  # the delay told and untold
    assert MAPS["encoder-noise"].fixed == {"hardware": "desktop"} and len(MAPS["encoder-noise"].axes["full"]["seed"]) > 1
    total = sum(atlas_grid(n, L, "full")[0].n_runs for n in MAPS for L in ("mimo-fel", "regressor-fel",
                                                                          "nl-mimo-fel", "ilc"))
    assert total == 8680


def test_unknown_maps_and_sizes_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown atlas map 'friction'; the maps: encoder-noise"):
        atlas_grid("friction", "mimo-fel")
    with pytest.raises(ConfigError, match="atlas size must be one of small, full"):
        atlas_grid("tool-alpha", "mimo-fel", "huge")


def test_a_small_map_and_its_envelope(tmp_path):
    r = run_atlas_map("coulomb-alpha", tmp_path / "coulomb-alpha", learners=["mimo-fel", "ilc"], size="small",
                      trials=2, cluster=None, workers=1)
    assert r["runs"] == 6 and r["per_run_s"] > 0
    mimo = read_table(r["results"]["mimo-fel"].path).to_pylist()
    assert [(x["hardware.coulomb_nm_shoulder"], x["alpha"]) for x in mimo] == \
        [(0.0, 5.0), (0.0, 20.0), (0.05, 5.0), (0.05, 20.0)]
    assert all(not x["diverged"] for x in mimo)
    assert [p.name for p in r["results"]["mimo-fel"].maps] == ["stability_alpha_x_hardware.coulomb_nm.png",
                                                                 "accuracy_alpha_x_hardware.coulomb_nm.png"]
    rows = envelope([tmp_path / "coulomb-alpha" / "mimo-fel", tmp_path / "coulomb-alpha" / "ilc"], bound=5.0)
    by = {r["learner"]: r for r in rows}
    # the cells that hold are those whose last trial is at most 5 % of PD
    want = {(x["hardware.coulomb_nm_shoulder"], x["alpha"]) for x in mimo if x["pct_of_pd_last"] <= 5.0
            and x["rms_last_mm"] <= x["rms_first_mm"]}
    got = {(xv, yv) for xv, ys in by["mimo-fel"]["by_x"].items() for yv in ys}
    assert got == want and by["mimo-fel"]["holding"] == len(want)
    assert by["ilc"]["y"] is None and by["ilc"]["cells"] == 2
    text = envelope_markdown(rows)
    assert text.splitlines()[0].startswith("| learner | map |") and "| mimo-fel | coulomb-alpha |" in text
    manifest = json.loads((tmp_path / "coulomb-alpha" / "ilc" / "manifest.json").read_text())
    assert manifest["tags"] == {"atlas_map": "coulomb-alpha", "atlas_size": "small"}


def test_the_zero_shot_runner_equals_single_arm_training_then_frozen_runs():
    grid, _ = atlas_grid("zero-shot-coulomb-alpha", "mimo-fel", "small", trials=1)
    runs = grid.runs()
    rows = run_zero_shot(runs, nthread=2)
    assert len(rows) == 4 and all(len(x["zero_shot_pct"]) == len(TEST_CHARACTERS) for x in rows)
    row, run = rows[3], runs[3]  # 0.05 N m of Coulomb friction, alpha 20
    c = run.config
    arm = ArmModel()

    def single(ref, learner, trials, learn):
        return run_trials(arm, learner, ref, trials=trials, feedback=build_feedback(c), rng=c.seed, learn=learn,
                          sensors=SensorOptions(delay_ms=c.delay_ms, noise_std=c.noise_std),
                          return_duration=c.return_duration, hardware=hardware_profile(c),
                          supervisor=supervisor_of(c))

    L = make_learner("mimo-fel", alpha=c.alpha)
    train = single(character_task("8", config=c), L, 1, True)
    assert row["rms_per_trial_mm"] == pytest.approx([m.pen_error_rms_mm for m in train.trials], rel=1e-9)
    pct = []
    for ch in TEST_CHARACTERS:
        ref = character_task(ch, config=c)
        frozen = make_learner("mimo-fel", alpha=c.alpha)
        frozen.load_params(train.params)
        f = single(ref, frozen, 1, False).trials[0].pen_error_rms_mm
        pd = single(ref, make_learner("pd"), 1, False).trials[0].pen_error_rms_mm
        pct.append(100 * f / pd)
    np.testing.assert_allclose(row["zero_shot_pct"], pct, rtol=1e-9)
    assert row["zero_shot_max_pct"] == pytest.approx(max(pct), rel=1e-9)
    assert row["zero_shot_worst"] == TEST_CHARACTERS[int(np.argmax(pct))]
    assert row["zero_shot_mean_pct"] == pytest.approx(np.mean(pct), rel=1e-9)


def _script():
    spec = importlib.util.spec_from_file_location("atlas_script", ROOT / "scripts" / "atlas.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_command_lists_runs_and_reads_the_envelope(tmp_path, capsys):
    atlas = _script()
    assert atlas.main(["list", "--learners", "mimo-fel"]) == 0
    out = capsys.readouterr().out
    assert "coulomb-alpha: Coulomb friction x alpha" in out and "small 4, full 72" in out
    assert atlas.main(["tool-alpha", "--size", "small", "--learners", "ilc", "--trials", "1", "--cluster", "none",
                       "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "tool-alpha: 2 arm-runs in" in out and "10,000 would take" in out
    assert atlas.main(["envelope", str(tmp_path)]) == 0
    assert "| ilc | tool-alpha |" in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["nomap"], "unknown atlas map 'nomap'"),
    (["tool-alpha", "--learners", "nobody"], "controller must be one of"),
    (["envelope", "/no/such/atlas"], "no sweep folder under /no/such/atlas"),
    (["tool-alpha", "--trials", "0"], "--trials must be >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(argv, match, capsys, tmp_path):
    atlas = _script()
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(atlas.main([*argv, "--out", str(tmp_path / "a")]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / "a").exists()
