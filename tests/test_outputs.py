"""Issue 18, through the console command: no output is ever overwritten without --overwrite, every
entry point has a memory budget, profiles that would overflow are refused at validation, non-UTF-8
files give one line, the Gym env names its option and action spaces, and bench bounds its threads.

Each case runs ``fel-mj SUBCOMMAND ...`` as a user would (a subprocess, the worktree's package).
"""

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
OLD = b"an existing file the user wants to keep\n"
FAST = ["--trials", "1", "--controller", "pd", "--no-baselines", "--quiet"]


def _fel_mj():
    exe = shutil.which("fel-mj", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "fel_mj"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def run(args, cwd, timeout=300):
    return subprocess.run(_fel_mj() + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=_env())


def one_line_error(out, prog, *needles):
    """Exit 2, one stderr line ``fel-mj PROG: error: ...`` holding every needle, no traceback."""
    err = out.stderr.strip()
    assert out.returncode == 2, (out.returncode, out.stdout[-500:], err[-2000:])
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"fel-mj {prog}: error: "), err
    for n in needles:
        assert n in err, (n, err)
    return err


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """One PD trial's run folder (its run.mcap feeds replay and recover)."""
    root = tmp_path_factory.mktemp("log")
    out = run(["write", "8", *FAST, "--no-views", "--no-figure", "--out-dir", root / "logs"], root)
    assert out.returncode == 0, out.stderr
    (log,) = (root / "logs").glob("*/run.mcap")
    return log


# ---------------------------------------------------------------- 1. outputs never overwrite
def _sweep_folder(tmp):
    out = tmp / "sweep"
    r = run(["sweep", "--grid", "trials=1", "--grid", "controller=pd", "--grid", "duration=1", "--out", out,
             "--runner", "serial", "--no-maps", "--quiet"], tmp)
    assert r.returncode == 0, r.stderr
    return out / "results.parquet"


#: subcommand -> (its argv writing onto TARGET, the target's name or a maker, a check of the new content)
CASES = {
    "write --save-summary": ("write", lambda t, log: ["8", *FAST, "--no-mcap", "--no-figure", "--out-dir",
                                                      t / "logs", "--save-summary", t / "s.json"],
                             "s.json", lambda b: json.loads(b)["status"] == "complete"),
    "write --save-params": ("write", lambda t, log: ["8", "--trials", "1", "--controller", "mimo-fel",
                                                     "--no-baselines", "--quiet", "--no-mcap", "--no-figure",
                                                     "--out-dir", t / "logs", "--save-params", t / "p.npz"],
                            "p.npz", lambda b: b[:2] == b"PK"),
    "write --save-rrd": ("write", lambda t, log: ["8", *FAST, "--no-mcap", "--no-figure", "--out-dir", t / "logs",
                                                  "--save-rrd", t / "live.rrd"],
                         "live.rrd", lambda b: b[:4] == b"RRF2"),
    "ellipse --save-summary": ("ellipse", lambda t, log: [*FAST, "--no-mcap", "--no-figure", "--out-dir",
                                                          t / "logs", "--save-summary", t / "s.json"],
                               "s.json", lambda b: json.loads(b)["task"] == "ellipse"),
    "replay --save-rrd": ("replay", lambda t, log: [log, "--save-rrd", t / "out.rrd"],
                          "out.rrd", lambda b: b[:4] == b"RRF2"),
    "recover -o": ("recover", lambda t, log: [log, "-o", t / "rec.mcap"],
                   "rec.mcap", lambda b: b[:8] == b"\x89MCAP0\r\n"),
    "identify-arm --figure": ("identify-arm", lambda t, log: ["--frequencies", "3,12", "--periods", "10",
                                                              "--figure", t / "bode.png"],
                              "bode.png", lambda b: b[:8] == b"\x89PNG\r\n\x1a\n"),
    "bench --figure": ("bench", lambda t, log: ["--char", "1", "--reps", "1", "--trials", "1", "--no-mcap",
                                                "--batch-n", "2", "--batch-reps", "1", "--nthread", "1",
                                                "--figure", t / "speed.png"],
                       "speed.png", lambda b: b[:8] == b"\x89PNG\r\n\x1a\n"),
    "sweep --out": ("sweep", lambda t, log: ["--grid", "trials=1", "--grid", "controller=pd", "--grid", "duration=1",
                                             "--out", t / "sweep", "--runner", "serial", "--no-maps", "--quiet"],
                    _sweep_folder, lambda b: b[:4] == b"PAR1"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_every_subcommand_refuses_an_existing_output_and_replaces_it_with_overwrite(case, tmp_path, run_log):
    prog, argv, target, fresh = CASES[case]
    path = target(tmp_path) if callable(target) else tmp_path / target
    path.write_bytes(OLD)
    args = [prog, *argv(tmp_path, run_log)]
    t0 = time.monotonic()
    out = run(args, tmp_path)
    refused_in = time.monotonic() - t0
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "exist" in out.stderr and ("--overwrite" in out.stderr or prog == "sweep"), out.stderr
    assert path.read_bytes() == OLD  # unchanged
    assert not list(tmp_path.glob("logs/*")), "a run folder was made before the refusal"
    assert "figure:" not in out.stdout and "mjd_transitionFD" not in out.stdout  # nothing was computed
    assert refused_in < 60, refused_in
    out = run(args + ["--overwrite"], tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    new = path.read_bytes()
    assert new != OLD and fresh(new), new[:40]
    # no temporary file is left beside it
    assert not [p.name for p in path.parent.iterdir() if ".tmp" in p.name or ".part" in p.name
                or ".replacing-" in p.name], list(path.parent.iterdir())


@pytest.mark.parametrize("prog, extra", [
    ("reproduce", ["sugimoto_section5", "--no-mcap"]),
    ("generalize", ["--learners", "pd", "--tests", "0", "--trials", "1", "--no-session"]),
    ("identify-arm", []),
])
def test_commands_that_write_a_fresh_run_folder_refuse_a_file_as_out_dir(prog, extra, tmp_path):
    """reproduce, generalize and identify-arm write only into a new run folder: --out-dir naming a file
    is refused before any computation, and the file is untouched."""
    f = tmp_path / "not-a-folder"
    f.write_bytes(OLD)
    out = run([prog, *extra, "--out-dir", f], tmp_path)
    one_line_error(out, prog, "not a folder")
    assert f.read_bytes() == OLD and sorted(p.name for p in tmp_path.iterdir()) == ["not-a-folder"]


def test_identify_arm_writes_into_its_own_run_folder_never_the_current_one(tmp_path):
    out = run(["identify-arm", "--frequencies", "3,12", "--periods", "10", "--out-dir", tmp_path / "logs"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert not (tmp_path / "arm_identification.png").exists()
    (folder,) = (tmp_path / "logs").glob("*-identify-arm")
    assert (folder / "arm_identification.png").read_bytes()[:4] == b"\x89PNG"
    assert "mjd_transitionFD" in (folder / "identification.txt").read_text()
    assert f"figure: {folder / 'arm_identification.png'}" in out.stdout


def test_identify_arm_figure_paths_are_checked_before_the_computation(tmp_path):
    d = tmp_path / "figs"
    d.mkdir()
    for argv, needle in (([tmp_path / "nowhere" / "x.png"], "does not exist"),
                         ([tmp_path / "x.txt"], "figure format"),
                         ([""], "needs a file path")):
        t0 = time.monotonic()
        out = run(["identify-arm", "--figure", *argv], tmp_path)
        one_line_error(out, "identify-arm", needle)
        assert time.monotonic() - t0 < 30 and "mjd_transitionFD" not in out.stdout
    (d / "arm_identification.png").write_bytes(OLD)  # --figure DIR: the default name inside it, checked too
    one_line_error(run(["identify-arm", "--figure", d], tmp_path), "identify-arm",
                   str(d / "arm_identification.png"), "exists")
    assert (d / "arm_identification.png").read_bytes() == OLD
    out = run(["identify-arm", "--frequencies", "3,12", "--periods", "10", "--figure", d, "--overwrite"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert (d / "arm_identification.png").read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "logs").exists()


def test_several_characters_get_one_save_rrd_each_all_checked_first(tmp_path):
    (tmp_path / "live-8.rrd").write_bytes(OLD)
    argv = ["write", "0", "8", *FAST, "--no-mcap", "--no-figure", "--out-dir", tmp_path / "logs",
            "--save-rrd", tmp_path / "live.rrd"]
    one_line_error(run(argv, tmp_path), "write", "live-8.rrd", "--overwrite")
    assert not (tmp_path / "logs").exists() and not (tmp_path / "live-0.rrd").exists()  # the 0 did not run
    (tmp_path / "live-8.rrd").unlink()
    out = run(argv, tmp_path)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "live-0.rrd").read_bytes()[:4] == b"RRF2" and (tmp_path / "live-8.rrd").read_bytes()[:4] == b"RRF2"
    assert not (tmp_path / "live.rrd").exists()


def test_recover_never_writes_onto_the_damaged_log(tmp_path, run_log):
    log = tmp_path / "run.mcap"
    shutil.copyfile(run_log, log)
    before = log.read_bytes()
    one_line_error(run(["recover", log, "-o", log, "--overwrite"], tmp_path), "recover", "damaged log itself")
    assert log.read_bytes() == before


def test_replay_never_writes_onto_the_log_it_replays(tmp_path, run_log):
    log = tmp_path / "run.mcap"
    shutil.copyfile(run_log, log)
    before = log.read_bytes()
    one_line_error(run(["replay", log, "--save-rrd", log, "--overwrite"], tmp_path), "replay",
                   "is the log being replayed")
    assert log.read_bytes() == before


def test_recover_never_inflates_a_chunk_past_its_bound(tmp_path, run_log):
    """A chunk declaring 3 GB uncompressed (a decompression bomb's header) is left out as damaged; the rest
    is recovered."""
    import struct

    b = bytearray(run_log.read_bytes())
    off = 8
    while b[off] != 0x06:  # the first chunk record
        off += 9 + struct.unpack_from("<Q", b, off + 1)[0]
    struct.pack_into("<Q", b, off + 1 + 8 + 16, 3 * 10 ** 9)  # its uncompressed_size
    bomb = tmp_path / "bomb.mcap"
    bomb.write_bytes(bytes(b))
    out = run(["recover", bomb], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "1 damaged chunk left out" in out.stdout and (tmp_path / "bomb.recovered.mcap").is_file()


def test_overwrite_never_replaces_a_device(tmp_path, run_log):
    os.mkfifo(tmp_path / "fifo.rrd")
    one_line_error(run(["replay", run_log, "--save-rrd", tmp_path / "fifo.rrd", "--overwrite"], tmp_path),
                   "replay", "not a regular file")
    assert (tmp_path / "fifo.rrd").is_fifo()


@pytest.mark.parametrize("argv, needle", [
    (["--save-params", "x.npz", "--save-summary", "x.npz"], "name the same file"),
    (["--save-rrd", ""], "--save-rrd needs a file path"),
    (["--out-dir", ""], "needs a folder path"),
])
def test_output_paths_that_would_lose_or_drop_data_are_refused(argv, needle, tmp_path):
    out = run(["write", "8", "--trials", "1", "--controller", "mimo-fel", "--no-baselines", "--quiet", *argv],
              tmp_path)
    one_line_error(out, "write", needle)
    assert not list(tmp_path.iterdir())


def test_compare_refuses_live_options_it_would_ignore(tmp_path):
    one_line_error(run(["write", "8", "--compare", "--save-rrd", tmp_path / "x.rrd", "--out-dir", tmp_path], tmp_path),
                   "write", "--compare", "--save-rrd")


# ---------------------------------------------------------------- 2. budgets
def test_ellipse_with_too_few_samples_per_loop_is_refused(tmp_path):
    err = one_line_error(run(["ellipse", "--period", "1e-6", "--out-dir", tmp_path], tmp_path), "ellipse",
                         "too few samples", "at least 20")
    assert "period >= 0.02 s" in err and not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [
    ["generalize", "--trials", "100000000", "--no-session", "--learners", "pd", "--tests", "0"],
    ["generalize", "--passes", "100000000", "--no-zero-shot", "--learners", "pd"],
    ["write", "8", "--trials", "100000000", "--no-mcap"],
    ["ellipse", "--trials", "100000000", "--no-mcap"],
], ids=["generalize-trials", "generalize-passes", "write", "ellipse"])
def test_unbounded_trials_are_refused_by_the_memory_budget(argv, tmp_path):
    t0 = time.monotonic()
    out = run([*argv, "--out-dir", tmp_path], tmp_path, timeout=60)
    one_line_error(out, argv[0], "memory budget", "at most 1000000")
    assert time.monotonic() - t0 < 30 and not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [
    ["write", "8", "--duration", "1e308"],
    ["write", "8", "--return-duration", "1e308"],
    ["ellipse", "--period", "1e307"],
    ["generalize", "--duration", "1e308"],
])
def test_durations_past_float_range_are_refused_by_the_budget(argv, tmp_path):
    """1e308 s is inf steps: one line from the budget, not an OverflowError traceback (as on main)."""
    one_line_error(run([*argv, "--out-dir", tmp_path], tmp_path, timeout=60), argv[0], "inf control steps",
                   "over the 4096 MB budget", "--memory-budget")
    assert not list(tmp_path.iterdir())


def test_no_log_budget_when_nothing_is_logged(tmp_path):
    """--no-mcap: the log budget does not apply (the memory one does); with the log it does."""
    base = ["write", "8", *FAST, "--no-figure", "--out-dir", tmp_path / "logs", "--log-budget", "0.001"]
    one_line_error(run(base, tmp_path), "write", "log budget")
    out = run(base + ["--no-mcap"], tmp_path)
    assert out.returncode == 0, out.stderr
    one_line_error(run(base + ["--no-mcap", "--memory-budget", "0.001"], tmp_path), "write", "memory")
    # a live view logs too: the budget holds for it
    one_line_error(run(base + ["--no-mcap", "--save-rrd", tmp_path / "x.rrd"], tmp_path), "write", "log budget")


# ---------------------------------------------------------------- 3. profiles that validate but crash
@pytest.mark.parametrize("line, field", [
    ("gear_ratio = 1e308", "gear_ratio"),
    ("gear_ratio = 1e400", "gear_ratio"),            # TOML inf
    ("velocity_filter_hz = 1e308", "velocity_filter_hz"),
    ("coulomb_nm = [1e308, 0]", "coulomb_nm"),
    ("breakaway_nm = 1e308", "breakaway_nm"),
    ("stribeck_velocity = 1e-300", "stribeck_velocity"),
    ("kt_error = 1e308", "kt_error"),
    ("ripple_cycles = 1e300", "ripple_cycles"),
    ("current_tau_ms = 1e308", "current_tau_ms"),
    ("jitter_ms = 1e308", "jitter_ms"),
    ("delay_ms = 1e308", "delay_ms"),
    ("noise_std = 1e300", "noise_std"),
    ("encoder_counts = 99999999999999999", "encoder_counts"),
])
def test_a_profile_value_that_would_overflow_is_refused_at_validation(line, field, tmp_path):
    hw = tmp_path / "hw.toml"
    extra = {"gear_ratio": "encoder_counts = 4096\nvelocity_filter_hz = 250\n",
             "velocity_filter_hz": "encoder_counts = 4096\n",
             "encoder_counts": "velocity_filter_hz = 250\n"}.get(field, "")
    hw.write_text(extra + line + "\n")
    one_line_error(run(["write", "8", *FAST, "--hardware", hw, "--out-dir", tmp_path / "logs"], tmp_path),
                   "write", f"hardware {field} must be", str(hw))
    assert not (tmp_path / "logs").exists()


def test_every_float_field_of_the_profile_has_an_upper_bound():
    """A guard for new fields: each float field refuses 1e308 (a bound or the field's own range)."""
    import dataclasses

    from fel_mj.arm.hardware import HardwareProfile
    from fel_mj.errors import ConfigError

    for f in dataclasses.fields(HardwareProfile):
        if f.name in ("name", "encoder_counts"):
            continue
        kw = {f.name: 1e308}
        if f.name == "velocity_filter_hz":
            kw["encoder_counts"] = 4096
        with pytest.raises(ConfigError, match=f.name):
            HardwareProfile(**kw)
    # the largest accepted values still give finite derived quantities
    p = HardwareProfile(encoder_counts=2 ** 32, gear_ratio=1e5, velocity_filter_hz=1e6)
    assert np.isfinite(p.count_rad) and p.count_rad > 0 and np.isfinite(p.counts_per_joint_rev)


def test_a_profile_at_the_bounds_runs(tmp_path):
    hw = tmp_path / "big.toml"
    hw.write_text("encoder_counts = 4096\ngear_ratio = 1e5\nvelocity_filter_hz = 250\n")
    out = run(["write", "8", *FAST, "--no-mcap", "--no-figure", "--hardware", hw, "--out-dir", tmp_path], tmp_path)
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("prog, argv", [
    ("write", lambda f, t: ["8", "--hardware", f, "--out-dir", t / "logs"]),
    ("generalize", lambda f, t: ["--hardware", f, "--out-dir", t / "logs"]),
    ("sweep", lambda f, t: ["--config", f, "--out", t / "sw"]),
])
def test_a_toml_file_that_is_not_utf8_is_one_line_naming_the_file(prog, argv, tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes("[grid]\nalpha = [1]\n# caf\u00e9\n".encode("latin-1") if prog == "sweep"
                  else 'name = "caf\u00e9"\n'.encode("latin-1"))
    err = one_line_error(run([prog, *argv(f, tmp_path)], tmp_path), prog, str(f.name))
    assert "utf-8" in err.lower()
    assert not (tmp_path / "logs").exists() and not (tmp_path / "sw").exists()


def test_noise_beyond_half_a_turn_is_refused(tmp_path):
    one_line_error(run(["write", "8", "--noise-std", "1e300", "--out-dir", tmp_path], tmp_path), "write",
                   "noise_std must be at most pi")


# ---------------------------------------------------------------- 4. Gym
def test_gym_reset_options_and_actions_are_named():
    from fel_mj.errors import ConfigError
    from fel_mj.gym import TwoLinkWriteEnv

    env = TwoLinkWriteEnv()
    with pytest.raises(ConfigError, match=r"reset options must be None or a dict; accepted keys: none.*got str 'x'"):
        env.reset(options="x")
    env.reset()
    for bad in ("ab", "0.1", ["a", "b"], [1, [2, 3]], np.array([1 + 2j, 0]), None, {"a": 1}):
        with pytest.raises(ValueError, match=r"action must be 2 joint torques .* in the action space Box"):
            env.step(bad)
    env.step(np.zeros(2))  # a good action still steps after the refusals


def test_gym_vector_reset_options_and_actions_are_named():
    from fel_mj.errors import ConfigError
    from fel_mj.gym.vector import TwoLinkWriteVectorEnv

    venv = TwoLinkWriteVectorEnv(2)
    with pytest.raises(ConfigError, match="accepted keys: reset_mask"):
        venv.reset(options="x")
    venv.reset()
    with pytest.raises(ValueError, match=r"actions must be \(2, 2\): two real numbers per copy, in the action space"):
        venv.step([["a", "b"], ["c", "d"]])


@pytest.mark.parametrize("kw, needle", [
    (dict(preview=10 ** 9), "a preview of 1000000000 samples"),
    (dict(preview=1000, preview_stride=10 ** 7), "lower preview or preview_stride"),
    (dict(task_options={"duration": 1e7}), "the task of 1e+07 s"),
    (dict(task="ellipse", task_options={"period": 1e6, "loops": 10}), "over the 4096 MB budget"),
])
def test_gym_preview_and_duration_are_budgeted(kw, needle):
    import tracemalloc

    from fel_mj.errors import ConfigError
    from fel_mj.gym import TwoLinkWriteEnv

    tracemalloc.start()
    with pytest.raises(ConfigError, match="budget") as exc:
        TwoLinkWriteEnv(**kw)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert needle in str(exc.value) and peak < 200e6  # refused before the arrays exist


def test_gym_budget_is_adjustable():
    from fel_mj.arm.budget import Budget
    from fel_mj.errors import ConfigError
    from fel_mj.gym import TwoLinkWriteEnv

    with pytest.raises(ConfigError, match="budget"):
        TwoLinkWriteEnv(budget=Budget(memory_mb=0.01))


# ---------------------------------------------------------------- 5. bench threads and SIGTERM
def test_bench_refuses_an_absurd_thread_count_before_any_thread(tmp_path):
    most = 4 * (os.cpu_count() or 1)
    t0 = time.monotonic()
    out = run(["bench", "--nthread", "100000"], tmp_path)
    one_line_error(out, "bench", f"--nthread must be from 1 to {most}", "got 100000")
    assert time.monotonic() - t0 < 20
    from fel_mj.cli import bench
    from fel_mj.errors import ConfigError

    with pytest.raises(ConfigError, match="nthread must be from 1"):
        bench.measure_batch("1", (2,), 1, nthread=most + 1)


def test_bench_answers_sigterm(tmp_path):
    proc = subprocess.Popen(_fel_mj() + ["bench", "--reps", "50", "--no-batch", "--no-mcap", "--trials", "1"], cwd=tmp_path,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 143, err
    assert "stopped: terminated by signal 15" in err and "Traceback" not in err
