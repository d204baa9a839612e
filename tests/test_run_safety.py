"""What a run never loses, and never takes: no overwritten file, a budget checked before allocating,
a seed recorded whenever noise is on, a warning for parameters of another model, a consistent log and
summary after a double Ctrl-C (issue 9's defects, each a regression test through the command)."""

import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
WRITE = [sys.executable, str(REPO / "scripts" / "write_char.py")]
ELLIPSE = [sys.executable, str(REPO / "scripts" / "ellipse.py")]
FAST = ["1", "--duration", "1", "--trials", "1", "--no-baselines", "--quiet"]


def _run(cmd, tmp_path, *extra, timeout=120):
    return subprocess.run(cmd + list(extra) + ["--out-dir", str(tmp_path / "logs")], capture_output=True,
                          text=True, timeout=timeout, cwd=tmp_path)


def _runs(tmp_path):
    d = tmp_path / "logs"
    return sorted(p for p in d.iterdir() if p.is_dir()) if d.is_dir() else []


@pytest.mark.parametrize("flag, name", [("--save-params", "p.npz"), ("--save-summary", "s.json")])
def test_an_existing_file_is_refused_unless_overwrite(tmp_path, flag, name):
    target = tmp_path / name
    target.write_text("mine")
    out = _run(WRITE + FAST + ["--controller", "regressor-fel", flag, str(target)], tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "exists: choose another file, or give --overwrite" in out.stderr
    assert target.read_text() == "mine" and _runs(tmp_path) == []
    out = _run(WRITE + FAST + ["--controller", "regressor-fel", flag, str(target), "--overwrite"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert target.read_bytes() != b"mine"


@pytest.mark.parametrize("cmd, args, what", [
    (WRITE, ["8", "--duration", "100000"], "the task of 100000 s"),
    (WRITE, ["8", "--return-duration", "100000"], "the return path of 100000 s"),
    (ELLIPSE, ["--period", "10000"], "the task of 15000 s"),
    (ELLIPSE, ["--loops", "1000000"], "the task of 1.5e+06 s"),
    (WRITE, ["8", "--duration", "20", "--memory-budget", "10"], "over the 10 MB budget"),
    (WRITE, ["8", "--trials", "2000", "--log-budget", "100"], "over the 100 MB log budget"),
])
def test_the_budget_is_checked_before_anything_is_allocated(tmp_path, cmd, args, what):
    """write_char.py 8 --duration 100000 once reached 7.8 GB of RSS before printing anything."""
    t = time.perf_counter()
    out = _run(cmd, tmp_path, *args, "--quiet")
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and what in lines[0] and "budget" in lines[0]
    assert time.perf_counter() - t < 60 and _runs(tmp_path) == []


def test_a_raised_budget_lets_the_task_run(tmp_path):
    out = _run(WRITE, tmp_path, "1", "--duration", "1", "--trials", "1", "--no-baselines", "--quiet",
               "--memory-budget", "8")
    assert out.returncode == 0, out.stderr


def test_noise_without_a_seed_records_a_drawn_seed_that_repeats_the_run(tmp_path):
    out = _run(WRITE + FAST + ["--noise-std", "1e-4"], tmp_path)
    assert out.returncode == 0, out.stderr
    (run,) = _runs(tmp_path)
    doc = json.loads((run / "summary.json").read_text())
    seed = doc["seed"]
    assert isinstance(seed, int) and doc["config"]["run"]["seed"] == seed
    out = _run(WRITE + FAST + ["--noise-std", "1e-4", "--seed", str(seed)], tmp_path)
    again = json.loads((_runs(tmp_path)[-1] / "summary.json").read_text())
    assert again["trials"] == doc["trials"]


def test_parameters_of_another_model_give_a_console_warning(tmp_path):
    out = _run(WRITE + FAST + ["--controller", "regressor-fel"], tmp_path)
    (run,) = _runs(tmp_path)
    out = _run(WRITE + FAST + ["--controller", "regressor-fel", "--load-params", str(run / "params.npz"),
                               "--model", str(REPO / "models" / "twolink_heavy.xml")], tmp_path)
    assert out.returncode == 0, out.stderr
    warn = [l for l in out.stderr.splitlines() if "warning:" in l]
    assert len(warn) == 1 and "was learned on another model" in warn[0] and "twolink.xml" in warn[0]


def test_a_double_ctrl_c_leaves_a_log_and_summary_that_agree(tmp_path):
    """Once, summary and params said 6 trials while the log held 5."""
    from fel_mj.record import read_run

    proc = subprocess.Popen(WRITE + ["8", "--trials", "200", "--no-baselines", "--quiet", "--controller",
                                     "regressor-fel", "--out-dir", str(tmp_path / "logs")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.time() + 90
        while time.time() < deadline and not (_runs(tmp_path) and (_runs(tmp_path)[0] / "run.mcap").exists()):
            time.sleep(0.1)
        time.sleep(4.0)  # a trial or two
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    (run,) = _runs(tmp_path)
    doc = json.loads((run / "summary.json").read_text())
    log = read_run(run / "run.mcap")
    logged = [s for s in log.segments if s.phase == "write"]
    assert doc["status"].startswith("stopped: KeyboardInterrupt")
    assert len(doc["trials"]) == len(logged) >= 1
    from fel_mj.arm.params import read_params

    assert read_params(run / "params.npz")[1]["trials_learned"] == len(logged)


def test_a_full_disk_is_one_line_exit_4_and_a_summary_that_says_so(tmp_path):
    """A file-size limit (as a full disk): once, two chained ENOSPC tracebacks, exit 1, summary and params lost."""
    import resource

    from fel_mj.record.recover import recover

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG instead of killing us
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000_000, 2_000_000))  # about 3 of the 6 trials

    out = subprocess.run(WRITE + ["8", "--trials", "6", "--no-baselines", "--quiet", "--controller", "regressor-fel",
                                  "--no-figure", "--out-dir", str(tmp_path / "logs")],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path, preexec_fn=limit)
    assert out.returncode == 4, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "disk is full" in lines[0] and "Traceback" not in out.stderr
    (run,) = _runs(tmp_path)
    doc = json.loads((run / "summary.json").read_text())
    assert doc["status"] == "stopped: disk full"
    assert 1 <= len(doc["trials"]) < 6
    assert (run / "params.npz").is_file()
    rep = recover(run / "run.mcap", tmp_path / "rec.mcap")
    assert rep.truncated and rep.chunks >= 1
    from fel_mj.record import read_run

    logged = [s for s in read_run(tmp_path / "rec.mcap").segments if s.phase == "write"]
    assert 1 <= len(logged) <= len(doc["trials"])  # every trial the log kept is in the summary


def test_divergence_is_its_own_exit_code_with_status_diverged(tmp_path):
    """--alpha 1e4 saturated the motors for most steps and still exited 0 with status complete."""
    out = _run(WRITE + ["8", "--controller", "mimo-fel", "--alpha", "1e4", "--trials", "3", "--no-baselines",
                        "--quiet", "--no-figure"], tmp_path)
    assert out.returncode == 3, out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("write_char.py: diverged:")
    (run,) = _runs(tmp_path)
    doc = json.loads((run / "summary.json").read_text())
    assert doc["status"].startswith("diverged:") and len(doc["trials"]) >= 1
    from fel_mj.record import read_run

    log = read_run(run / "run.mcap")
    assert any("supervisor" in e.message for e in log.events)


def test_hardware_profiles_through_the_command(tmp_path):
    out = _run(WRITE + FAST + ["--hardware", "harsh", "--controller", "regressor-fel",
                               "--controller-option", 'robust={"sigma": 0.01, "dead_zone": 0.001}'], tmp_path)
    assert out.returncode == 0, out.stderr
    (run,) = _runs(tmp_path)
    doc = json.loads((run / "summary.json").read_text())
    hw = doc["config"]["run"]["hardware"]
    assert hw["name"] == "harsh" and hw["encoder_counts"] == 2000
    assert doc["config"]["run"]["delay_ms"] == hw["delay_ms"] == 4.0  # the profile's delay, told to the learner
    assert doc["config"]["controller_structure"]["sensor_delay"] == 0.004
    assert isinstance(doc["seed"], int)  # jitter, drops and noise: a seed drawn and recorded
    assert doc["config"]["controller_structure"]["robust"]["sigma"] == 0.01
    from fel_mj.record import read_run

    assert read_run(run / "run.mcap").config["run"]["hardware"]["name"] == "harsh"  # in the MCAP metadata


@pytest.mark.parametrize("args, match", [
    (["--hardware", "sloppy"], "sloppy"),
    (["--hardware", "nowhere.toml"], "hardware profile file not found"),
    (["--supervisor", "action=explode"], "supervisor action must be 'stop' or 'freeze'"),
    (["--no-supervisor", "--supervisor", "action=stop"], "--no-supervisor contradicts"),
    (["--controller", "regressor-fel", "--controller-option", "robust={oops"], "not valid JSON"),
])
def test_bad_hardware_and_supervisor_options(tmp_path, args, match):
    out = _run(WRITE + FAST + args, tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], out.stderr
    assert _runs(tmp_path) == []
