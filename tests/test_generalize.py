"""The generalization study API (fel_mj.arm.generalize) and scripts/generalize.py, on a tiny set."""

import csv
import json

import pytest

from fel_mj.arm.api import RunConfig
from fel_mj.arm.generalize import (
    StudyTasks,
    format_session,
    format_zero_shot,
    plot_zero_shot,
    save_study,
    writing_session,
    zero_shot_study,
)
from fel_mj.errors import ConfigError, FelValueError

DURATION = 1.5  # s


@pytest.fixture(scope="module")
def tasks():
    return StudyTasks(RunConfig(), DURATION)


@pytest.fixture(scope="module")
def study(tasks):
    return zero_shot_study(("nl-mimo-fel", "ilc"), train=("2",), tests=("2", "7"), trials=2, tasks=tasks)


def test_zero_shot_table(study):
    rows = {r["learner"]: r for r in study["rows"]}
    assert set(rows) == {"nl-mimo-fel", "ilc"}
    nl, ilc = rows["nl-mimo-fel"], rows["ilc"]
    assert nl["zero_shot"]["7"] < 5.0  # % of PD; measured 1.2 (loose: the tight numbers are the study's)
    assert ilc["zero_shot"]["7"] == pytest.approx(100.0, rel=1e-9)  # ILC has nothing for the 7: the PD alone
    assert "no feedforward" in ilc["note"]
    assert ilc["trained_frozen"]["2"] < 50.0  # but it did learn its own task
    assert nl["zero_shot"]["2"] == pytest.approx(nl["trained_frozen"]["2"])  # the same frozen run
    assert 0 < study["oracle"]["7"] < 5.0
    assert study["pd_rms_mm"]["7"] > 0
    ex = nl["excitation"]
    assert 0 < ex["excitation_rank"] < ex["excitation_size"] and set(ex["unexcited_share"]) == {"2", "7"}
    assert ilc["excitation"] is None
    text = format_zero_shot(study)
    assert "2 (trained)" in text and "oracle" in text and "unexcited share" in text


def test_writing_session(tasks):
    s = writing_session(("nl-mimo-fel",), sequence="27", passes=2, tasks=tasks)
    (row,) = s["rows"]
    assert len(row["passes"]) == 2 and set(row["passes"][0]) == {"2", "7"}
    assert row["passes"][0]["2"] == pytest.approx(100.0, rel=1e-9)  # nothing learned before the first trial
    assert row["passes"][1]["2"] < 10.0 and row["pass_max"][1] < row["pass_max"][0]
    assert "pass" in format_session(s)


def test_save_study_never_overwrites_and_plots(tmp_path, tasks, study):
    a = save_study(study, None, out_dir=str(tmp_path), config=RunConfig())
    b = save_study(study, None, out_dir=str(tmp_path))
    assert a != b and a.parent == b.parent == tmp_path
    doc = json.loads((a / "study.json").read_text())
    assert doc["format"] == "fel_mj.generalize" and doc["session"] is None
    rows = list(csv.DictReader((a / "zero_shot.csv").open()))
    assert {"learner", "task", "kind", "pct_of_pd"} <= set(rows[0])
    assert any(r["learner"] == "ilc" and r["task"] == "7" and float(r["pct_of_pd"]) == pytest.approx(100.0)
               for r in rows)
    png = plot_zero_shot(tasks, "7", ("nl-mimo-fel", "ilc"), a / "z.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("kw, match", [
    ({"learners": ("no-such",)}, "controller must be"),
    ({"train": ("22",)}, "one character"),
    ({"train": ()}, "at least one"),
    ({"tests": ("%",)}, "unknown character"),
    ({"trials": 0}, "trials"),
])
def test_zero_shot_bad_input(kw, match):
    # a bad task is a ReferenceError_, a bad setting a ConfigError: both FelValueError (ValueError)
    args = {"learners": ("nl-mimo-fel",), "train": ("2",), "tests": ("7",), "trials": 1, "duration": DURATION}
    args.update(kw)
    with pytest.raises(FelValueError, match=match):
        zero_shot_study(**args)


@pytest.mark.parametrize("kw, match", [({"sequence": ""}, "sequence"), ({"passes": 0}, "passes")])
def test_session_bad_input(kw, match):
    with pytest.raises(ConfigError, match=match):
        writing_session(("ilc",), **kw)


@pytest.mark.parametrize("argv", [["--learners", "nope"], ["--tests", "%"], ["--trials", "x"],
                                  ["--no-session", "--no-zero-shot"], ["--train", "2", "--tests", "7",
                                                                        "--figure-char", "9", "--trials", "1",
                                                                        "--learners", "pd", "--no-session",
                                                                        "--duration", "1.5"]])
def test_script_bad_input_one_line_exit_2(argv, capsys, tmp_path):
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "generalize.py"
    spec = importlib.util.spec_from_file_location("generalize_script", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    try:
        rc = mod.main([*argv, "--out-dir", str(tmp_path)])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "error" in err[0], err


def test_the_study_on_a_hardware_profile_equals_single_runs(tmp_path):
    """The study runs the configuration it is given: on 'desktop' its trained figure is a write run's, to 1e-9."""
    from fel_mj.arm import write_character

    cfg = RunConfig(controller="nl-mimo-fel", hardware="desktop", seed=5, trials=2, out_dir=str(tmp_path))
    res = zero_shot_study(("nl-mimo-fel",), train=("2",), tests=("7",), trials=2, config=cfg, duration=DURATION)
    (run,) = write_character("2", duration=DURATION, config=cfg)
    pd = run.baselines["pd"].pen_error_rms_mm
    single = 100 * run.summary.trials[-1].pen_error_rms_mm / pd
    assert res["pd_rms_mm"]["2"] == pytest.approx(pd, rel=1e-9)
    assert res["rows"][0]["trained"]["2"] == pytest.approx(single, rel=1e-9)
    # and the hardware was really there: the ideal arm's figure differs
    ideal = zero_shot_study(("nl-mimo-fel",), train=("2",), tests=("7",), trials=2,
                            config=RunConfig(controller="nl-mimo-fel", seed=5), duration=DURATION)
    assert abs(ideal["rows"][0]["trained"]["2"] - res["rows"][0]["trained"]["2"]) > 0.1


def test_the_study_predicts_where_zero_shot_fails():
    """Trained on the 2 with angle noise, tested elbow up: the prediction flags what fails (> 3 % of PD)."""
    cfg = RunConfig(noise_std=3e-4, seed=1)
    res = zero_shot_study(("nl-mimo-fel",), train=("2",), tests=("3", "7"), trials=3, config=cfg,
                          duration=DURATION, test_elbow="up")
    row = res["rows"][0]
    pr = row["prediction"]
    assert any(v > 3.0 for v in row["zero_shot"].values())  # measured 16.7 and 12.5 % elbow up: failures to flag
    for c, v in row["zero_shot"].items():
        if v > 3.0:
            assert pr["flag"][c], (c, v, pr["predicted_pct"][c])
    assert all(c.endswith("@elbow up") for c in row["zero_shot"])
    assert pr["train_relative_uncertainty"] < min(pr["relative_uncertainty"].values())


def test_the_generalization_curve_trains_growing_sets():
    from fel_mj.arm.generalize import format_curve, generalization_curve

    res = generalization_curve(("nl-mimo-fel",), sets=("2", "2+3", "all-but-test"), tests="237", trials=3)
    c = res["rows"][0]["curve"]
    assert set(c["2"]["zero_shot"]) == {"3", "7"} and set(c["2+3"]["zero_shot"]) == {"7"}
    assert set(c["all-but-test"]["zero_shot"]) == {"2", "3", "7"}
    # the ideal arm: near the exact inverse (measured at most 0.0011 % of PD)
    assert all(v < 0.05 for s in c.values() for v in s["zero_shot"].values())
    assert "all-but-test" in format_curve(res)


def test_a_learner_that_diverges_in_training_is_a_row_not_a_crash():
    """The supervisor stops a training run (alpha 1e4): the study records it and goes on."""
    from fel_mj.arm.generalize import format_curve, generalization_curve

    cfg = RunConfig(controller="mimo-fel", alpha=1e4)
    res = zero_shot_study(("mimo-fel", "pd"), train=("2",), tests=("7",), trials=3, config=cfg, duration=DURATION)
    bad, pd = res["rows"]
    assert bad["note"].startswith("training diverged") and bad["zero_shot"]["7"] == float("inf")
    assert pd["zero_shot"]["7"] == pytest.approx(100.0)
    assert "training diverged" in format_zero_shot(res)
    curve = generalization_curve(("mimo-fel",), sets=("2",), tests="27", trials=3, config=cfg, duration=DURATION)
    assert curve["rows"][0]["curve"]["2"]["max"] == float("inf") and "diverged" in format_curve(curve)
