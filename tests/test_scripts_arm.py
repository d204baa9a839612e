"""scripts/write_char.py and scripts/ellipse.py end to end: files, bad input, SIGTERM."""

import importlib.util
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "scripts"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def write_char():
    return _load("write_char")


@pytest.fixture(scope="module")
def ellipse():
    return _load("ellipse")


def _runs(out):
    return sorted(p for p in pathlib.Path(out).iterdir() if p.is_dir()) if pathlib.Path(out).exists() else []


def test_write_char_end_to_end(write_char, tmp_path, capsys):
    out = tmp_path / "logs"
    rc = write_char.main(["8", "--trials", "2", "--duration", "1.5", "--out-dir", str(out), "--quiet",
                          "--save-summary", str(tmp_path / "s.json")])
    assert rc == 0
    (run,) = _runs(out)
    assert run.name.endswith("-digit-8")
    assert {p.name for p in run.iterdir()} == {"summary.json", "params.npz", "run.mcap", "run.views.rrd", "run.png"}
    doc = json.loads((run / "summary.json").read_text())
    assert doc["status"] == "complete" and doc["controller"] == "nl-mimo-fel"  # the default learner
    assert len(doc["trials"]) == 2 and set(doc["baselines"]) == {"pd", "oracle"}
    assert doc["trials"][1]["pen_error_rms_mm"] < doc["baselines"]["pd"]["pen_error_rms_mm"]
    assert json.loads((tmp_path / "s.json").read_text()) == doc
    text = capsys.readouterr().out
    assert "pd (1)" in text and "oracle (1)" in text and "mimo-fel 1" in text and "mimo-fel 2" in text  # trials from 1


def test_two_characters_two_runs_and_params_round_trip(write_char, tmp_path):
    out = tmp_path / "logs"
    p = tmp_path / "learned.npz"
    rc = write_char.main(["0", "8", "--controller", "regressor-fel", "--trials", "3", "--no-baselines",
                          "--no-mcap", "--out-dir", str(out), "--quiet", "--save-params", str(p)])
    assert rc == 0
    runs = _runs(out)
    assert [r.name.split("-", 2)[-1] for r in runs] == ["digit-0", "digit-8"]
    p8 = tmp_path / "learned-8.npz"
    assert p8.is_file() and (tmp_path / "learned-0.npz").is_file()
    learned = json.loads((runs[1] / "summary.json").read_text())["trials"][-1]
    # frozen replay of the saved parameters: nothing is learned, the last learned trial is reproduced
    rc = write_char.main(["8", "--controller", "regressor-fel", "--trials", "2", "--load-params", str(p8),
                          "--freeze", "--no-mcap", "--out-dir", str(out), "--quiet"])
    assert rc == 0
    last = _runs(out)[-1]
    doc = json.loads((last / "summary.json").read_text())
    t = doc["trials"]
    assert t[0]["param_norm"] == t[1]["param_norm"] == pytest.approx(learned["param_norm"], rel=1e-12)
    # the final parameters track at least as well as the last learning trial, which used them
    # only at its end (measured 0.041 mm replayed against 0.043 mm learning)
    assert t[0]["pen_error_rms_mm"] <= 1.02 * learned["pen_error_rms_mm"]
    assert t[1]["pen_error_rms_mm"] == pytest.approx(t[0]["pen_error_rms_mm"], rel=1e-3)
    assert t[0]["pen_error_rms_mm"] < 0.05 * doc["baselines"]["pd"]["pen_error_rms_mm"]
    from fel_mj.arm.params import read_params

    saved, _ = read_params(p8)
    replayed, meta = read_params(last / "params.npz")
    np.testing.assert_array_equal(saved["theta"], replayed["theta"])
    assert meta["trials_learned"] == 3  # frozen trials do not count


def test_ellipse_end_to_end(ellipse, tmp_path):
    out = tmp_path / "logs"
    rc = ellipse.main(["--trials", "1", "--loops", "1", "--period", "1.5", "--axes", "0.05,0.03",
                       "--rotation", "20", "--out-dir", str(out), "--quiet", "--no-mcap"])
    assert rc == 0
    (run,) = _runs(out)
    doc = json.loads((run / "summary.json").read_text())
    ref = doc["config"]["reference"]
    assert ref["semi_axes_m"] == [0.05, 0.03] and ref["rotation_rad"] == pytest.approx(np.radians(20))


BAD = [
    (["@"], "write_char", "character"),
    (["8", "--height", "-1"], "write_char", "height"),
    (["8", "--center", "0.9,0.9"], "write_char", "reach"),
    (["8", "--trials", "0"], "write_char", "trials must be a positive integer"),
    (["8", "--kp=-1,2"], "write_char", "kp must be finite and > 0"),
    (["8", "--freeze"], "write_char", "freeze replays loaded parameters"),
    (["8", "--load-params", "/nonexistent/p.npz"], "write_char", "parameter file not found"),
    (["8", "--model", "/nonexistent/arm.xml"], "write_char", "model file not found"),
    (["8", "--delay-ms", "-3"], "write_char", "delay_ms must be a finite number >= 0"),
    (["8", "--controller", "pd", "--save-params", "x.npz"], "write_char", "no parameters to load or save"),
    (["8", "--view-rate", "-1"], "write_char", "view-rate"),
    (["8", "--delay-ms", "1e15"], "write_char", "0 <= delay < 3000 ms (the trial) in whole 1 ms control steps"),
    (["8", "--delay-ms", "1e9"], "write_char", "0 <= delay < 3000 ms"),
    (["8", "--delay-ms", "0.4"], "write_char", "in whole 1 ms control steps"),
    (["0", "8", "--delay-ms", "2900", "--duration", "2"], "write_char", "0 <= delay < 2000 ms"),
    (["8", "--controller", "pd", "--alpha", "5"], "write_char", "alpha applies to a learning controller"),
    (["8", "--alpha", "0"], "write_char", "alpha must be a finite number > 0"),
    (["8", "--compare", "--load-params", "p.npz"], "write_char", "--compare runs every controller"),
    (["8", "--controller", "regressor-fel", "--mimo-variant", "001"], "write_char", "--mimo-variant is an option"),
    (["8", "--controller", "mimo-fel", "--controller-option", "variant=002"], "write_char",
     "variant must be one of default, 001"),
    (["8", "--controller-option", "nope=1"], "write_char", "bad option for controller nl-mimo-fel"),
    (["8", "--controller", "oracle", "--controller-option", "u_filter=true"], "write_char", "bad option for controller oracle"),
    (["8", "--controller", "mimo-fel", "--controller-option", "u_filter=no"], "write_char",
     "u_filter must be true or false, got 'no'"),
    (["8", "--controller", "lqr"], "write_char", "controller must be one of pd, oracle, mimo-fel"),
    (["8", "--controller", "nowhere.py:X"], "write_char", "controller file nowhere.py not found"),
    (["8", "--controller", "mimo-fel", "--mimo-variant", "001", "--delay-ms", "5"], "write_char",
     "no safe default alpha"),
    (["--axes", "0,0.03"], "ellipse", "semi"),
    (["--period", "0"], "ellipse", "period"),
]


@pytest.mark.parametrize("argv, script, match", BAD)
def test_bad_input_one_line_exit_2_nothing_written(argv, script, match, tmp_path, capsys, write_char, ellipse):
    mod = write_char if script == "write_char" else ellipse
    out = tmp_path / "logs"
    rc = mod.main(argv + ["--out-dir", str(out), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert match.lower() in err.lower(), err
    assert _runs(out) == []


def test_argparse_errors_are_one_line_exit_2(write_char, capsys):
    with pytest.raises(SystemExit) as exc:
        write_char.main(["8", "--elbow", "sideways"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0]


def test_sigterm_finishes_the_logs(tmp_path):
    """SIGTERM mid-run: exit 143, one line, a complete summary of the trials done, a readable MCAP."""
    out = tmp_path / "logs"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, str(SCRIPTS / "write_char.py"), "8", "--trials", "200",
                             "--no-baselines", "--out-dir", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not (_runs(out) and any(_runs(out)[0].iterdir())):
            time.sleep(0.2)
        time.sleep(1.5)  # a few trials
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "stopped" in lines[0] and "Traceback" not in err
    (run,) = _runs(out)
    doc = json.loads((run / "summary.json").read_text())
    assert doc["status"].startswith("stopped: Terminated")
    assert 0 < len(doc["trials"]) < 200
    from mcap.reader import make_reader

    with open(run / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0


def test_run_folders_never_reuse_a_name(tmp_path):
    import datetime as dt

    from fel_mj.errors import ConfigError
    from fel_mj.runs import git_commit, make_run_dir, task_slug, write_json_atomic

    now = dt.datetime(2026, 12, 12, 9, 0, 0)
    a = make_run_dir("digit 8", tmp_path, now=now)
    b = make_run_dir("digit 8", tmp_path, now=now)
    c = make_run_dir("digit 8", tmp_path, now=now)
    assert [p.name for p in (a, b, c)] == ["20261212-090000-digit-8", "20261212-090000-digit-8-2",
                                          "20261212-090000-digit-8-3"]
    with pytest.raises(ConfigError, match="task name"):
        task_slug("///")
    f = tmp_path / "x.json"
    write_json_atomic(f, {"a": np.float64(1.5), "b": np.arange(2)})
    assert json.loads(f.read_text()) == {"a": 1.5, "b": [0, 1]}
    with pytest.raises(TypeError):  # a value JSON cannot hold: the old file stays whole
        write_json_atomic(f, {"a": object()})
    assert json.loads(f.read_text()) == {"a": 1.5, "b": [0, 1]}
    write_json_atomic(f, {"a": float("nan"), "b": [1.0, float("inf")]})  # strict JSON, the places named
    assert json.loads(f.read_text()) == {"a": None, "b": [1.0, None], "non_finite": ["a", "b[1]"]}
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["x.json"]
    commit = git_commit(REPO)
    assert commit is None or len(commit.split("+")[0]) == 40


def test_python_api_does_what_the_scripts_do(tmp_path):
    from fel_mj.arm import RunConfig, draw_ellipse, write_character

    cfg = RunConfig(controller="regressor-fel", trials=2, out_dir=str(tmp_path), baselines=False)
    (res,) = write_character("8", duration=1.5, config=cfg)
    assert res.summary_path.is_file() and res.params_path.is_file()
    assert len(res.trials) == 2 and res.trials[1].pen_error_rms_mm < res.trials[0].pen_error_rms_mm
    assert "regressor-fel 1" in res.table()
    res2 = draw_ellipse(loops=1, config=RunConfig(trials=1, out_dir=str(tmp_path)))
    assert res2.run_dir.name.endswith("-ellipse") and set(res2.baselines) == {"pd", "oracle"}
    # no listeners given: no MCAP (the recorders are the scripts' choice)
    assert not (res2.run_dir / "run.mcap").exists()


@pytest.mark.parametrize("make_bad", [
    lambda tmp: "/proc/nope",                       # root passes os.access there; mkdir fails
    lambda tmp: str(tmp / "a-file" / "logs"),       # a file where a folder must be
])
def test_unusable_out_dir_is_one_line_and_leaves_nothing(write_char, tmp_path, capsys, make_bad):
    (tmp_path / "a-file").write_text("x")
    bad = make_bad(tmp_path)
    if bad.startswith("/proc") and not pathlib.Path("/proc").is_dir():
        pytest.skip("no /proc")
    before = sorted(tmp_path.rglob("*"))
    rc = write_char.main(["8", "--trials", "1", "--no-baselines", "--quiet", "--no-mcap", "--out-dir", bad])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"out-dir {bad}:" in err
    assert sorted(tmp_path.rglob("*")) == before


def test_make_run_dir_turns_os_errors_into_config_errors(tmp_path, monkeypatch):
    import fel_mj.runs as runs
    from fel_mj.errors import ConfigError

    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match=r"out-dir .*f/sub: .*f is not a folder"):
        runs.make_run_dir("digit 8", tmp_path / "f" / "sub")
    # the mkdir itself is guarded too (a check that passes, a folder that cannot be made)
    monkeypatch.setattr(runs, "check_writable_dir", lambda p, what="out-dir": pathlib.Path(p))
    with pytest.raises(ConfigError, match=r"out-dir .*f/sub: Not a directory"):
        runs.make_run_dir("digit 8", tmp_path / "f" / "sub")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_api_names_one_params_and_summary_file_per_character(tmp_path):
    """write_character(["0", "8"]) with save_params p.npz writes p-0.npz and p-8.npz (no overwrite)."""
    from fel_mj.arm import RunConfig, write_character
    from fel_mj.arm.params import read_params

    cfg = RunConfig(controller="regressor-fel", trials=1, baselines=False, out_dir=str(tmp_path / "logs"),
                    save_params=str(tmp_path / "p.npz"), summary=str(tmp_path / "s.json"))
    res = write_character(["0", "8"], duration=1.5, config=cfg)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["p-0.npz", "p-8.npz", "s-0.json", "s-8.json"]
    for c, r in zip("08", res):
        assert json.loads((tmp_path / f"s-{c}.json").read_text())["task"] == f"digit-{c}"
        saved, _ = read_params(tmp_path / f"p-{c}.npz")
        np.testing.assert_array_equal(saved["theta"], r.summary.params["theta"])
    # one character: the names are used as given
    (one,) = write_character("8", duration=1.5, config=cfg)
    assert (tmp_path / "p.npz").is_file() and (tmp_path / "s.json").is_file()


def test_mimo_variant_from_the_command_line_is_recorded(write_char, tmp_path, capsys):
    out = tmp_path / "logs"
    rc = write_char.main(["8", "--controller", "mimo-fel", "--mimo-variant", "001", "--trials", "1", "--no-baselines",
                          "--no-mcap", "--quiet", "--out-dir", str(out), "--controller-option", "time_scale=0.1"])
    assert rc == 0
    (run,) = _runs(out)
    doc = json.loads((run / "summary.json").read_text())
    assert doc["config"]["run"]["controller_options"] == {"variant": "001", "time_scale": 0.1}
    st = doc["config"]["controller_structure"]
    assert (st["variant"], st["u_filter"], st["position_term"], st["preconditioner"], st["alpha"]) == \
        ("001", True, True, "none", 800.0)
    assert "(variant 001)" in capsys.readouterr().out


def test_controller_option_values_are_parsed():
    from fel_mj.cli.common import controller_option

    assert controller_option("u_filter=true") == ("u_filter", True)
    assert controller_option("time_scale=0.05") == ("time_scale", 0.05)
    assert controller_option("variant=001") == ("variant", "001")
    assert controller_option("regularization=1e-4") == ("regularization", 1e-4)
    import argparse

    with pytest.raises(argparse.ArgumentTypeError, match="KEY=VALUE"):
        controller_option("u_filter")


def test_default_alpha_is_lowered_for_the_delay_told_or_not(tmp_path):
    """The delay is in the loop whether or not the controller is told: 5 at 10 ms -> 5/(1 + 5*0.01/0.05) = 2.5."""
    from fel_mj.arm import RunConfig, write_character
    from fel_mj.arm.api import format_stability

    for told in (True, False):
        cfg = RunConfig(controller="regressor-fel", trials=1, baselines=False, delay_ms=10.0,
                        delay_compensation=told, out_dir=str(tmp_path))
        (res,) = write_character("8", duration=1.5, config=cfg)
        st = res.config["controller_structure"]
        assert st["alpha"] == pytest.approx(2.5) and st["sensor_delay"] == (0.01 if told else 0.0)
        assert ("not told" in st["alpha_source"]) is (not told)
        assert "ignores the 10 ms sensor delay" in format_stability(res.config["stability"])
