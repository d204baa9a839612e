"""The logging bench (python -m fel_mj.record.bench) runs and reports what it says, on the smallest run.

Its figures are measured by running it, never here; these only check that each mode runs
its runs and returns well-formed results.
"""

import math

import pytest

from fel_mj.record import bench


def test_measure_pairs_runs_with_and_without_logging(tmp_path):
    r = bench.measure(trials=1, repeats=2, out_dir=str(tmp_path), inline=True)
    for mode in ("on", "inline"):
        for key in ("cpu_proc", "cpu_main", "wall"):
            lo, hi = r[f"{key}_{mode}_range"]
            assert lo <= r[f"{key}_{mode}"] <= hi and math.isfinite(r[f"{key}_{mode}_least"])
    assert r["cpu_off_s"] > 0 and r["mcap_bytes"] > 1e4 and r["sim_time_s"] == pytest.approx(3.0, abs=0.1)
    assert 0 < r["overhead_in_run"] < 5 and r["thread_cpu_share"] > 0


def test_parts_add_up_to_the_writer(tmp_path):
    r = bench.measure_parts(trials=1, repeats=1, out_dir=str(tmp_path))
    parts = [r[k] for k in ("start_s", "encode_s", "write_s", "end_s")]
    assert r["segments"] == 1 and all(p >= 0 for p in parts) and r["writer_s"] == pytest.approx(sum(parts))
    assert r["loop_s"] > 0


def test_once_runs_one_logged_run(capsys):
    assert bench.main(["--once", "inline", "--trials", "1"]) == 0
    assert capsys.readouterr().out == ""
