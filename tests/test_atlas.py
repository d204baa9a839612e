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


def test_the_medium_size_is_the_full_axes_with_three_seeds():
    for name, m in MAPS.items():
        full, med = m.axes["full"], m.axes["medium"]
        assert set(full) == set(med)
        for k in full:
            assert med[k] == (full[k][:3] if k == "seed" else full[k])
    assert atlas_grid("encoder-noise", "nl-mimo-fel", "medium")[0].n_runs == 8 * 6 * 3
    one, _ = atlas_grid("zero-shot-lag-jitter", "nl-mimo-fel", "full", seeds=1)  # --seeds 1
    assert one.axes["seed"] == (0,) and one.n_runs == 6 * 7
    assert atlas_grid("tool-alpha", "mimo-fel", "full", seeds=1)[0].n_runs == 63  # no seed axis: unchanged
    with pytest.raises(ConfigError, match="seeds must be a positive integer"):
        atlas_grid("lag-jitter", "mimo-fel", seeds=0)


def test_unknown_maps_and_sizes_are_one_line_errors():
    with pytest.raises(ConfigError, match="unknown atlas map 'friction'; the maps: encoder-noise"):
        atlas_grid("friction", "mimo-fel")
    with pytest.raises(ConfigError, match="atlas size must be one of small, medium, full"):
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
    assert "coulomb-alpha: Coulomb friction x alpha" in out and "small 4, medium 72, full 72" in out
    assert atlas.main(["tool-alpha", "--size", "small", "--learners", "ilc", "--trials", "1", "--cluster", "none",
                       "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "tool-alpha: 2 arm-runs in" in out and "10,000 would take" in out
    assert atlas.main(["envelope", str(tmp_path)]) == 0
    assert "| ilc | tool-alpha |" in capsys.readouterr().out
    assert atlas.main(["timing", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| tool-alpha | small |" in out and "| **all** | | | **2** |" in out
    (tmp_path / "tool-alpha" / "atlas_tool-alpha.png").unlink()
    assert atlas.main(["figure", str(tmp_path)]) == 0
    assert (tmp_path / "tool-alpha" / "atlas_tool-alpha.png").is_file()


@pytest.mark.parametrize("argv, match", [
    (["nomap"], "unknown atlas map 'nomap'"),
    (["tool-alpha", "--learners", "nobody"], "controller must be one of"),
    (["envelope", "/no/such/atlas"], "no finished sweep folder under /no/such/atlas"),
    (["tool-alpha", "--trials", "0"], "--trials must be >= 1"),
    (["tool-alpha", "--seeds", "0"], "--seeds must be >= 1"),
])
def test_bad_input_is_one_line_and_exit_2(argv, match, capsys, tmp_path):
    atlas = _script()
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(atlas.main([*argv, "--out", str(tmp_path / "a")]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    assert not (tmp_path / "a").exists()


def _single(c, ref, learner, trials, learn, arm=None):
    """The single-arm run of config ``c`` on ``ref`` (what a batch row must equal)."""
    return run_trials(arm or ArmModel(), learner, ref, trials=trials, feedback=build_feedback(c), rng=c.seed,
                      learn=learn, sensors=SensorOptions(delay_ms=c.delay_ms, noise_std=c.noise_std),
                      return_duration=c.return_duration, hardware=hardware_profile(c), supervisor=supervisor_of(c))


def test_ilc_parameters_are_loaded_per_arm_in_a_batch():
    """(a) A batch of ILC arms started from each arm's own trained sequence (as the zero-shot runner and
    a resumed training hand them) equals the single-arm runs started from that sequence, to 1e-9."""
    from fel_mj.arm.batch import run_batch

    configs = [RunConfig(controller="ilc", trials=1, noise_std=1e-4, seed=s) for s in (1, 2)]
    ref = character_task("8", config=configs[0])
    trained = run_batch(ref, configs, nthread=1)
    assert not np.allclose(trained[0].params["u"], trained[1].params["u"])  # two different sequences
    again = run_batch(ref, configs, nthread=1, params=[t.params for t in trained])  # failed to broadcast before
    for c, t, b in zip(configs, trained, again):
        L = make_learner("ilc")
        L.load_params(t.params)
        single = _single(c, ref, L, 1, True)
        assert b.trials[0].pen_error_rms_mm == pytest.approx(single.trials[0].pen_error_rms_mm, rel=1e-9)
        np.testing.assert_allclose(b.params["u"], single.params["u"], rtol=1e-9, atol=1e-12)
    # off its path ILC applies nothing: its zero-shot error is the PD's on every digit
    grid, _ = atlas_grid("zero-shot-tool-alpha", "ilc", "small", trials=1)
    rows = run_zero_shot(grid.runs(), nthread=1)
    assert all(r["zero_shot_pct"] == pytest.approx([100.0] * len(TEST_CHARACTERS), rel=1e-9) for r in rows)


def test_a_hardware_profile_gives_its_delay_and_noise_unless_each_is_given():
    """(b) The profile's sensor delay and noise, each replaced only when given (0 given is 0)."""
    desktop = hardware_profile(RunConfig(hardware="desktop"))
    assert desktop.delay_ms == 2.0 and RunConfig(hardware="desktop").delay_ms == 2.0
    c = RunConfig(hardware="desktop", noise_std=1e-5)  # a noise given kept the delay at 0 before
    assert (c.delay_ms, c.noise_std, hardware_profile(c).delay_ms) == (2.0, 1e-5, 2.0)
    assert RunConfig(hardware="desktop", delay_ms=0.0).delay_ms == 0.0
    h = RunConfig(hardware="harsh", delay_ms=1.0)
    assert (h.delay_ms, h.noise_std) == (1.0, 2e-4)
    assert (RunConfig().delay_ms, RunConfig().noise_std) == (0.0, 0.0)
    # every cell of the encoder x noise map runs on the desktop's 2 ms, whatever its noise
    grid, _ = atlas_grid("encoder-noise", "mimo-fel", "full")
    runs = list(grid.runs())
    assert {r.config.delay_ms for r in runs} == {2.0}
    assert {r.config.noise_std for r in runs} == set(MAPS["encoder-noise"].axes["full"]["noise_std"])
    # and on the command line: --noise-std alone keeps the profile's delay
    from fel_mj.cli.common import config_from_args, run_parser

    args = run_parser("x", prog="x").parse_args(["--hardware", "desktop", "--noise-std", "1e-5"])
    cli = config_from_args(args)
    assert (cli.delay_ms, cli.noise_std) == (2.0, 1e-5)


def test_a_resumed_map_counts_only_the_runs_it_ran_and_draws_one_figure(tmp_path):
    """(c) The rate of a resumed map counts the arm-runs run then, not those found done; (d) one figure."""
    out = tmp_path / "tool-alpha"
    first = run_atlas_map("tool-alpha", out, learners=["ilc"], size="small", trials=1, cluster=None, workers=1)
    assert (first["runs"], first["runs_total"]) == (2, 2)
    parts = sorted((out / "ilc" / "parts").glob("chunk-*.parquet"))
    assert len(parts) == 2
    parts[1].unlink()  # as if interrupted in its second chunk
    (out / "ilc" / "results.parquet").unlink()
    again = run_atlas_map("tool-alpha", out, learners=["ilc"], size="small", trials=1, cluster=None, workers=1,
                          resume=True)
    assert (again["runs"], again["runs_total"]) == (1, 2) and again["learners"]["ilc"]["runs"] == 1
    assert again["per_run_s"] == pytest.approx(again["wall_time_s"] / 1)
    records = [json.loads(p.read_text()) for p in sorted(out.glob("timing-*.json"))]
    assert records and records[-1]["runs"] == 1 and records[-1]["map"] == "tool-alpha"
    assert 0 < records[-1]["cpu_s"] < 10 * records[-1]["wall_time_s"] + 10
    assert [p.name for p in out.glob("atlas_*.png")] == ["atlas_tool-alpha.png"] == [again["figure"].name]
    assert again["figure"].stat().st_size > 1000


def test_the_map_figure_outlines_exactly_the_holding_cells():
    """(d) The outline is the border of the cells the envelope counts: each outer edge once (white, then black)."""
    from fel_mj.sweep.atlas import _outline

    class Ax:
        def __init__(self):
            self.lines = []

        def plot(self, xs, ys, **kw):
            self.lines.append((tuple(xs), tuple(ys), kw["color"]))

    ax = Ax()
    _outline(ax, np.array([[True, True], [False, True]]))  # an L of three cells: 8 outer edges
    black = {(x, y) for x, y, c in ax.lines if c == "black"}
    assert len(ax.lines) == 16 and len(black) == 8
    assert ((-0.5, 0.5), (0.5, 0.5)) in black      # (xs, ys): the top of cell (0, 0), under the empty cell (1, 0)
    assert ((0.5, 0.5), (-0.5, 0.5)) not in black  # between the holding cells (0, 0) and (0, 1): no line
    assert ((0.5, 1.5), (0.5, 0.5)) not in black   # between (0, 1) and (1, 1): no line


def test_zero_shot_maps_hold_on_the_worst_unseen_digit(tmp_path):
    """(e) A zero-shot map's envelope and figure read the worst unseen digit (% of that digit's PD)."""
    r = run_atlas_map("zero-shot-tool-alpha", tmp_path / "zs", learners=["ilc"], size="small", trials=1,
                      cluster=None, workers=1)
    rows = envelope([tmp_path / "zs" / "ilc"], bound=150.0)
    assert rows[0]["metric"] == "zero_shot_max_pct"
    table = read_table(r["results"]["ilc"].path).to_pylist()
    assert all(x["zero_shot_max_pct"] == pytest.approx(max(x["zero_shot_pct"]), rel=1e-12) for x in table)
    assert rows[0]["holding"] == 2  # ILC gives the PD alone off its path: 100 % <= 150 %
    assert envelope([tmp_path / "zs" / "ilc"], bound=99.0)[0]["holding"] == 0
    assert r["figure"].name == "atlas_zero-shot-tool-alpha.png"
