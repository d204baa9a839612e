"""Sweeps that lose nothing, mix nothing and refuse early (issue 18: failures 1, 2, 5, 7, 8, 14, 15).

Every case goes through the command (``fel-mj sweep``: :func:`fel_mj.cli.sweep.main` in process, or the
console command in a subprocess where a limit or a second process is needed) and asserts what a user
would meet: the exit status, one line on stderr, and what is (or is not) on disk.
"""

import errno
import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
import time

import pyarrow.parquet as pq
import pytest

from fel_mj.cli.sweep import main
from fel_mj.sweep import Grid, GridError, engines, run_sweep
from fel_mj.sweep import store as store_mod

SEEDS = ",".join(str(s) for s in range(1, 201))
#: 200 arm-runs (two chunks of 100, the command line's least chunk): a 1 s 8 with PD, no baselines, batched.
BASE = ["--grid", "controller=pd", "--grid", "trials=1", "--grid", "duration=1", "--grid", "baselines=false",
        "--no-maps", "--quiet"]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sweep(out, *extra, seeds=SEEDS, capsys=None):
    rc = main([*BASE, "--grid", f"seed={seeds}", "--out", str(out), *extra])
    err = capsys.readouterr().err if capsys is not None else ""
    return rc, err


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _grid_index(folder):
    return pq.read_table(folder / "results.parquet", columns=["grid_index"]).column("grid_index").to_pylist()


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 200-run sweep (copied by each test that damages it)."""
    out = tmp_path_factory.mktemp("done") / "sw"
    assert main([*BASE, "--grid", f"seed={SEEDS}", "--out", str(out)]) == 0
    other = out.parent / "other"
    assert main([*BASE, "--grid", "seed=" + ",".join(str(s) for s in range(2, 202)), "--out", str(other)]) == 0
    return out, other


# -------------------------------------------------- 1. folders that cannot mix
def test_a_part_of_another_chunk_or_grid_is_refused_on_resume_never_assembled(finished, tmp_path, capsys):
    done, other = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    (out / "results.parquet").unlink()
    # the case: a 100-row part copied in as another chunk
    shutil.copy(out / "parts" / "chunk-000000.parquet", out / "parts" / "chunk-000001.parquet")
    rc, err = _sweep(out, "--resume", capsys=capsys)
    line = _one_line(err)
    assert rc == 2 and "part chunk-000001.parquet" in line and "holds chunk 0 (grid_index 0,100" in line
    assert "is not assembled" in line and not (out / "results.parquet").exists()
    # a part of another grid (same shape, same chunk number)
    shutil.copy(other / "parts" / "chunk-000001.parquet", out / "parts" / "chunk-000001.parquet")
    rc, err = _sweep(out, "--resume", capsys=capsys)
    line = _one_line(err)
    assert rc == 2 and "belongs to another grid" in line and not (out / "results.parquet").exists()
    # a part that is no chunk of this plan
    os.replace(out / "parts" / "chunk-000001.parquet", out / "parts" / "chunk-000007.parquet")
    rc, err = _sweep(out, "--resume", capsys=capsys)
    assert rc == 2 and "chunk-000007.parquet" in _one_line(err) and "no chunk of this sweep" in err
    # removed: the resume runs the missing chunk and the table holds every grid_index once
    (out / "parts" / "chunk-000007.parquet").unlink()
    rc, err = _sweep(out, "--resume", capsys=capsys)
    assert rc == 0, err
    assert _grid_index(out) == list(range(200))
    assert pq.read_table(out / "results.parquet").column("seed").to_pylist() == list(range(1, 201))


def test_assembly_checks_every_part_against_the_grid(finished, tmp_path):
    """finish() reads each part's grid_index: a part whose metadata claims the right range but whose rows are
    another chunk's is refused, never assembled."""
    done, _ = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    part0 = pq.read_table(out / "parts" / "chunk-000000.parquet")
    meta = dict(part0.schema.metadata)
    meta[b"fel_mj.chunk"], meta[b"fel_mj.grid_index_range"] = b"1", b"100,200"
    forged = part0.replace_schema_metadata(meta)
    pq.write_table(forged, out / "parts" / "chunk-000001.parquet")
    grid = Grid({"controller": "pd", "trials": 1, "duration": 1.0, "baselines": False,
                 "seed": list(range(1, 201))})
    folder = store_mod.SweepFolder(out, grid, [(0, 100), (100, 200)])
    with pytest.raises(store_mod.ConfigError, match="grid_index column is not 100..199"):
        folder.finish()
    assert not (out / "results.parquet").exists() or (done / "results.parquet").read_bytes() == \
        (out / "results.parquet").read_bytes()  # the old table, never a mixed one


def test_a_part_without_this_sweeps_columns_is_refused_not_filled_with_nulls(finished, tmp_path, capsys):
    done, _ = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    part = pq.read_table(out / "parts" / "chunk-000001.parquet")
    pq.write_table(part.drop(["rms_last_mm"]).replace_schema_metadata(part.schema.metadata),
                   out / "parts" / "chunk-000001.parquet")
    rc, err = _sweep(out, "--resume", capsys=capsys)
    assert rc == 2 and "does not have this sweep's columns (missing ['rms_last_mm']" in _one_line(err)
    assert (out / "results.parquet").read_bytes() == (done / "results.parquet").read_bytes()  # the old table stays


_HOLDER = textwrap.dedent("""
    import pathlib, sys, time
    from fel_mj.sweep import run_sweep
    from fel_mj.sweep.runner import run_chunk
    go = pathlib.Path(sys.argv[2])
    def slow(runs):  # waits for the test to say go: the sweep stays alive, holding its folder
        while not go.exists():
            time.sleep(0.05)
        return run_chunk(runs)
    grid = {"controller": "pd", "trials": 1, "duration": 1.0, "baselines": False, "seed": [1, 2]}
    run_sweep(grid, sys.argv[1], chunk_size=1, min_chunk=1, runner=slow, workers=1, maps=False)
    print("done")
""")


def test_a_live_sweep_holds_its_folder_against_resume_overwrite_and_a_second_sweep(tmp_path, capsys):
    out, go = tmp_path / "sw", tmp_path / "go"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out), str(go)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": ROOT})
    try:
        deadline = time.monotonic() + 60
        while not (out / "manifest.json").exists():
            assert holder.poll() is None and time.monotonic() < deadline, holder.communicate()
            time.sleep(0.05)
        for extra in (["--resume"], ["--overwrite"], []):
            rc, err = _sweep(out, *extra, capsys=capsys)
            line = _one_line(err)
            assert rc == 2, line
            assert ("in use by another sweep (pid" in line) if extra else ("exists; give --resume" in line)
        assert (out / "manifest.json").is_file()  # the overwrite removed nothing
        go.touch()
        stdout, stderr = holder.communicate(timeout=120)
    finally:
        if holder.poll() is None:
            holder.kill()
    assert holder.returncode == 0 and "done" in stdout, stderr
    assert _grid_index(out) == [0, 1]
    # once it has ended, the folder is free: --overwrite starts it again, a user's notes kept
    (out / "notes.md").write_text("mine")
    rc, err = _sweep(out, "--overwrite", capsys=capsys)
    assert rc == 0, err
    assert _grid_index(out) == list(range(200)) and (out / "notes.md").read_text() == "mine"
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["chunk-000000.parquet", "chunk-000001.parquet"]


# ---------------------------------------------------- 3. --cluster at a non-Dask service
class _Server(threading.Thread):
    """A local TCP service that is not Dask: silent (as an HTTP server waiting for a request) or a banner."""

    def __init__(self, banner: bytes | None) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.banner = banner
        self.stop = False
        self.conns = []

    def run(self) -> None:
        while not self.stop:
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            if self.banner:
                c.sendall(self.banner)


@pytest.mark.parametrize("banner, says", [
    (None, "it sent nothing in 1 s"),
    (b"SSH-2.0-OpenSSH_9.6p1 Ubuntu-3\r\n", "it answered b'SSH-2.0-"),
    (b"HTTP/1.1 400 Bad Request\r\n\r\n", "it answered b'HTTP/1.1 400"),
])
def test_cluster_at_a_service_that_is_not_dask_is_one_line_within_the_timeout(tmp_path, capsys, monkeypatch,
                                                                              banner, says):
    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 1.0)
    server = _Server(banner)
    server.start()
    try:
        t0 = time.monotonic()
        rc, err = _sweep(tmp_path / "sw", "--cluster", f"tcp://127.0.0.1:{server.port}", capsys=capsys)
        took = time.monotonic() - t0
    finally:
        server.stop = True
    line = _one_line(err)
    assert rc == 2 and "is not a Dask scheduler" in line and says in line, line
    assert took < 30, took  # validation plus one connect timeout, not distributed's retries (150 s on main)
    assert not (tmp_path / "sw").exists()


def test_cluster_on_a_scheme_distributed_cannot_use_there_is_one_line(tmp_path, capsys, monkeypatch):
    """ws:// at an HTTP service (distributed's WebSocketError) and tls:// without a TLS context (its TypeError)."""
    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 2.0)
    server = _Server(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
    server.start()
    try:
        for scheme in ("ws", "tls"):
            rc, err = _sweep(tmp_path / "sw", "--cluster", f"{scheme}://127.0.0.1:{server.port}", capsys=capsys)
            line = _one_line(err)
            assert rc == 2 and f"'{scheme}://127.0.0.1:{server.port}'" in line, line
            assert not (tmp_path / "sw").exists()
    finally:
        server.stop = True


def test_a_scheduler_without_workers_is_one_line_not_a_silent_wait(tmp_path, capsys, monkeypatch):
    import dask.distributed as distributed

    monkeypatch.setattr(engines, "CONNECT_TIMEOUT_S", 2.0)
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None, silence_logs=40) as cluster:
        t0 = time.monotonic()
        rc, err = _sweep(tmp_path / "sw", "--cluster", cluster.scheduler_address, capsys=capsys)
        took = time.monotonic() - t0
    line = _one_line(err)
    assert rc == 2 and "has no workers (none came in 2 s)" in line and took < 60
    assert not (tmp_path / "sw").exists()


# ------------------------------------------------------------ 4. disk errors
@pytest.mark.parametrize("code, says", [(errno.ENOSPC, "the disk is full"),
                                        (errno.EROFS, "the file system is read-only"),
                                        (errno.EACCES, "permission denied")])
def test_a_failed_part_write_is_one_line_exit_4_and_keeps_the_finished_parts(tmp_path, capsys, monkeypatch,
                                                                            code, says):
    real = store_mod.write_bytes_atomic
    calls = []

    def failing(path, data):
        if path.name == "chunk-000001.parquet":
            calls.append(path)
            raise OSError(code, os.strerror(code), str(path))
        return real(path, data)

    monkeypatch.setattr(store_mod, "write_bytes_atomic", failing)
    out = tmp_path / "sw"
    rc, err = _sweep(out, capsys=capsys)
    line = _one_line(err)
    assert rc == 4 and calls and says in line and "chunk-000001.parquet" in line and "--resume" in line
    assert [p.name for p in (out / "parts").iterdir()] == ["chunk-000000.parquet"]
    assert not (out / "results.parquet").exists()
    monkeypatch.setattr(store_mod, "write_bytes_atomic", real)
    rc, err = _sweep(out, "--resume", capsys=capsys)
    assert rc == 0 and _grid_index(out) == list(range(200))


def test_a_file_size_limit_is_one_line_exit_4_and_keeps_the_finished_parts(finished, tmp_path):
    """The real limit (RLIMIT_FSIZE, SIGXFSZ ignored so that write() fails with EFBIG) in the console command."""
    done, _ = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    (out / "results.parquet").unlink()
    (out / "parts" / "chunk-000001.parquet").unlink()
    kept = (out / "parts" / "chunk-000000.parquet").read_bytes()
    limit = 8192  # the lock and the manifest fit; a part (tens of KB) does not
    assert (out / "manifest.json").stat().st_size < limit < len(kept)
    code = textwrap.dedent(f"""
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
        from fel_mj.cli.sweep import main
        sys.exit(main(sys.argv[1:], prog="fel-mj sweep"))
    """)
    r = subprocess.run([sys.executable, "-c", code, *BASE, "--grid", f"seed={SEEDS}", "--out", str(out), "--resume"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path, env={**os.environ, "PYTHONPATH": ROOT})
    line = _one_line(r.stderr)
    assert r.returncode == 4 and "a file-size limit was reached" in line and "chunk-000001.parquet" in line
    assert (out / "parts" / "chunk-000000.parquet").read_bytes() == kept
    assert not (out / "parts" / "chunk-000001.parquet").exists() and not (out / "results.parquet").exists()


def test_a_folder_that_cannot_take_a_file_is_found_before_anything(tmp_path, capsys, monkeypatch):
    """The probe (a folder made and removed) on a read-only file system: exit 4, one line, nothing written."""
    import tempfile

    def read_only(*a, **kw):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    rc, err = _sweep(tmp_path / "sw", capsys=capsys)
    line = _one_line(err)
    assert rc == 4 and "the file system is read-only" in line and "nothing was written" in line
    assert not (tmp_path / "sw").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder (the EROFS cases are above)")
def test_a_read_only_folder_is_one_line_exit_4_before_anything(finished, tmp_path, capsys):
    done, _ = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    (out / "parts" / "chunk-000001.parquet").unlink()
    os.chmod(out / "parts", 0o555)
    os.chmod(out, 0o555)
    try:
        rc, err = _sweep(out, "--resume", capsys=capsys)
    finally:
        os.chmod(out, 0o755)
        os.chmod(out / "parts", 0o755)
    assert rc == 4 and "cannot write" in _one_line(err)
    assert (out / "parts" / "chunk-000000.parquet").is_file()


# ----------------------------------------------------- 5. validation before anything exists
@pytest.mark.parametrize("grid, says", [
    (["--grid", "trials=2", "--grid", "return_duration=1e9"], "grid field return_duration: the return path of 1e+09 s"),
    (["--grid", "trials=1e12"], "grid field trials: a run of the sweep keeps about 4 KB per trial until its end: 1000000000000 trials"),
    (["--grid", "trials=2000000"], "grid field trials: a run of the sweep keeps about 4 KB per trial until its end: 2000000 trials"),
    (["--grid", "trials=1", "--grid", "duration=1e9"], "the task of 1e+09 s"),
])
def test_budgets_refuse_in_one_line_before_the_folder(tmp_path, capsys, grid, says):
    t0 = time.monotonic()
    rc = main(["--grid", "controller=pd", *grid, "--out", str(tmp_path / "sw"), "--quiet", "--no-maps"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and says in line and "budget" in line, line
    assert time.monotonic() - t0 < 30 and not (tmp_path / "sw").exists()


@pytest.mark.parametrize("grid, says", [
    ("trials=1e20", "grid field trials: expected an integer below 2**63"),
    ("seed=99999999999999999999", "grid field seed: expected an integer below 2**63"),
])
def test_integers_past_the_tables_64_bits_are_refused_before_the_folder(tmp_path, capsys, grid, says):
    fixed = [] if grid.startswith("trials") else ["--grid", "trials=1"]
    rc = main(["--grid", "controller=pd", *fixed, "--grid", grid, "--out", str(tmp_path / "sw"), "--quiet"])
    assert rc == 2 and says in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "sw").exists()


def test_bad_batch_threads_is_refused_at_validation(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FEL_MJ_BATCH_THREADS", "abc")
    rc, err = _sweep(tmp_path / "sw", capsys=capsys)
    line = _one_line(err)
    assert rc == 2 and "FEL_MJ_BATCH_THREADS must be an integer from 0" in line and "'abc'" in line
    assert not (tmp_path / "sw").exists()


@pytest.mark.parametrize("field, value, says", [
    ("chunks", 5, "chunks must be a list of [start, stop] integer pairs, got 5"),
    ("chunks", [[0, "100"], [100, 200]], "chunks must be a list of [start, stop] integer pairs"),
    ("grid_hash", 7, "grid_hash must be a string, got 7"),
    ("format_version", 1, "has format_version 1"),
    ("chunk_size", "100", "chunk_size must be an integer, got '100'"),
])
def test_a_damaged_manifest_on_resume_is_one_line(finished, tmp_path, capsys, field, value, says):
    done, _ = finished
    out = tmp_path / "sw"
    shutil.copytree(done, out)
    doc = json.loads((out / "manifest.json").read_text())
    doc[field] = value
    (out / "manifest.json").write_text(json.dumps(doc))
    before = sorted(p.name for p in out.rglob("*"))
    rc, err = _sweep(out, "--resume", capsys=capsys)
    assert rc == 2 and says in _one_line(err)
    assert sorted(p.name for p in out.rglob("*")) == before  # nothing written, nothing removed


def test_a_jitter_profile_the_period_cannot_hold_is_refused_before_the_folder(tmp_path, capsys):
    prof = tmp_path / "jit.toml"
    prof.write_text('name = "jit"\njitter_ms = 1.0\n')
    rc = main(["--grid", "controller=pd", "--grid", "trials=1", "--grid", f"hardware={prof}", "--runner", "serial",
               "--out", str(tmp_path / "sw"), "--quiet"])
    assert rc == 2 and "jitter_ms must be below the 1 ms control period" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "sw").exists()


def test_a_million_run_grid_validates_in_seconds():
    """alpha x seed x noise_std = 10^6 arm-runs: seed is checked one value at a time (150 s and more on main)."""
    g = Grid({"controller": "mimo-fel", "alpha": [1.0 + i for i in range(100)], "seed": list(range(100)),
              "noise_std": [1e-5 * (i + 1) for i in range(100)], "trials": 1})
    assert g.n_runs == 10 ** 6
    t0 = time.perf_counter()
    g.validate()
    assert time.perf_counter() - t0 < 30


def test_a_grid_past_the_bounds_is_refused_in_one_line_naming_count_and_bound(tmp_path, capsys):
    alphas = ",".join(str(1 + i) for i in range(100))
    delays = ",".join(str(i) for i in range(100))
    noise = ",".join(f"{1e-5 * (i + 1):g}" for i in range(100))
    t0 = time.monotonic()
    # coupled axes (alpha, delay and noise are checked together): 10^6 checks, over the bound
    rc = main(["--grid", "controller=mimo-fel", "--grid", f"alpha={alphas}", "--grid", f"delay_ms={delays}",
               "--grid", f"noise_std={noise}", "--grid", "trials=1", "--out", str(tmp_path / "a"), "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and "1,000,000 arm-runs need 1,000,00" in line and "over the bound of 50,000" in line
    # 10^7 arm-runs that validate quickly: the table's memory bound
    seeds = ",".join(str(i) for i in range(1000))
    rc = main(["--grid", "controller=mimo-fel", "--grid", f"alpha={alphas}", "--grid", f"seed={seeds}",
               "--grid", f"noise_std={noise}", "--grid", "trials=1", "--out", str(tmp_path / "b"), "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2 and "10,000,000 arm-runs" in line and "MB budget (at most" in line
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# -------------------------------------------------------------- 6. small ones
@pytest.mark.parametrize("args, says", [
    (["--workers", "0"], "--workers must be a positive integer (local worker processes; leave it out for every "
                         "core), got 0"),
    (["--workers", "-1"], "--workers must be a positive integer"),
    (["--workers", "100000"], "--workers 100000 would start 100000 local processes"),
    (["--workers", "100000", "--cluster", "local"], "--workers 100000 would start 100000 local processes"),
    (["--out", ""], "--out is empty"),
    (["--out", "  "], "--out is empty"),
])
def test_workers_and_empty_out_are_refused_in_one_line(tmp_path, capsys, monkeypatch, args, says):
    monkeypatch.chdir(tmp_path)
    out = [] if "--out" in args else ["--out", str(tmp_path / "sw")]
    rc = main(["--grid", "controller=pd", "--grid", "trials=1", "--quiet", *out, *args])
    assert rc == 2 and says in _one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []  # no sweep folder, no logs/


# ------------------------------------------ 2. the serial runner runs what write runs
def test_serial_runner_with_a_hardware_profile_equals_fel_mj_write(tmp_path, capsys):
    """harsh (jitter, lost frames, friction, ripple, current lag, encoders) and the supervisor: the same pen
    error as ``fel-mj write`` with the same seed (0.744 mm against 1.957 mm when run_one dropped the profile)."""
    from fel_mj.cli.write import main as write_main

    assert write_main(["8", "--hardware", "harsh", "--seed", "7", "--trials", "2", "--controller", "mimo-fel",
                       "--duration", "1", "--return-duration", "0.3", "--no-mcap", "--no-views", "--no-figure",
                       "--quiet", "--out-dir", str(tmp_path / "w")]) == 0
    summary = json.loads(next((tmp_path / "w").glob("*/summary.json")).read_text())
    want = [t["pen_error_rms_mm"] for t in summary["trials"]]
    capsys.readouterr()
    for runner in ("serial", "batch"):
        out = tmp_path / runner
        assert main(["--grid", "hardware=harsh", "--grid", "seed=7", "--grid", "trials=2", "--grid",
                     "controller=mimo-fel", "--grid", "duration=1", "--grid", "return_duration=0.3",
                     "--runner", runner, "--out", str(out), "--quiet", "--no-maps"]) == 0
        (row,) = pq.read_table(out / "results.parquet").to_pylist()
        assert row["rms_per_trial_mm"] == pytest.approx(want, rel=1e-9), runner
        assert row["hardware"] == "harsh" and row["hardware.jitter_ms"] > 0
    ideal = tmp_path / "ideal"
    assert main(["--grid", "seed=7", "--grid", "trials=2", "--grid", "controller=mimo-fel", "--grid", "duration=1",
                 "--grid", "return_duration=0.3", "--runner", "serial", "--out", str(ideal), "--quiet",
                 "--no-maps"]) == 0
    (row,) = pq.read_table(ideal / "results.parquet").to_pylist()
    assert abs(row["rms_per_trial_mm"][-1] - want[-1]) > 0.05 * want[-1]  # the profile matters


def test_a_runner_check_refuses_at_validation_before_the_folder(tmp_path):
    """A runner's check(grid) runs before the manifest and parts/: what it cannot do is never found later."""
    def runner(runs):  # pragma: no cover - never called
        raise AssertionError("ran")

    def check(grid):
        if "hardware" in grid.axes:
            raise GridError("this runner cannot apply hardware")

    runner.check = check
    with pytest.raises(GridError, match="cannot apply hardware"):
        run_sweep({"controller": "pd", "trials": 1, "hardware": "harsh"}, tmp_path / "sw", runner=runner,
                  min_chunk=1, chunk_size=1, workers=1)
    assert not (tmp_path / "sw").exists()


# --------------------------------------------- 7. load_params: the project's loader
def test_the_load_params_axis_reads_through_the_project_loader(tmp_path, monkeypatch):
    """The sweep loads a parameter file with fel_mj.arm.params.load_into (the bounded, header-first loader of
    write), at validation and in the runner; no np.load of its own."""
    import pathlib

    import fel_mj.arm.params as params
    from fel_mj.arm.api import RunConfig, character_task, run_task

    cfg = RunConfig(controller="mimo-fel", trials=1, baselines=False, out_dir=str(tmp_path),
                    save_params=str(tmp_path / "p.npz"))
    run_task(character_task("8", duration=1.0), task="digit-8", config=cfg)
    seen = []
    real = params.load_into

    def spy(learner, path, **kw):
        seen.append(str(path))
        return real(learner, path, **kw)

    monkeypatch.setattr(params, "load_into", spy)
    r = run_sweep({"controller": "mimo-fel", "trials": 1, "duration": 1.0, "load_params": str(tmp_path / "p.npz"),
                   "alpha": [5.0, 10.0]}, tmp_path / "sw", min_chunk=1, chunk_size=2, workers=1, runner="serial",
                  maps=False)
    assert r.n_runs == 2 and len(seen) >= 3 and set(seen) == {str(tmp_path / "p.npz")}  # validation + each run
    sources = "".join(p.read_text() for p in (pathlib.Path(ROOT) / "fel_mj" / "sweep").glob("*.py"))
    assert "np.load(" not in sources and "numpy.load(" not in sources
    # a damaged file is one line at validation, before the folder
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(Exception) as info:
        run_sweep({"controller": "mimo-fel", "trials": 1, "load_params": str(tmp_path / "bad.npz")},
                  tmp_path / "sw2", min_chunk=1, chunk_size=1, workers=1)
    assert isinstance(info.value, ValueError) and "\n" not in str(info.value)
    assert not (tmp_path / "sw2").exists()


@pytest.mark.parametrize("rows, says", [
    (lambda runs: [1] * len(runs), "the runner returned a int as a row, expected a dict"),
    (lambda runs: None, "chunk 0: the runner returned a NoneType, expected a list of rows"),
    (lambda runs: [{"grid_index": 5}], "chunk 0 returned rows of grid_index [5]"),
])
def test_a_runner_that_breaks_the_row_contract_is_one_line(tmp_path, rows, says):
    with pytest.raises(store_mod.ConfigError) as info:
        run_sweep({"controller": "pd", "trials": 1}, tmp_path / "sw", runner=rows, min_chunk=1, chunk_size=1,
                  workers=1, maps=False)
    assert says in str(info.value) and "\n" not in str(info.value)
    assert list((tmp_path / "sw" / "parts").iterdir()) == []  # no part of wrong rows
