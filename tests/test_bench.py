"""fel-mj bench (scripts/benchmark.py): its rows and figure, and one-line exit-2 errors on bad input.

Speed itself is never asserted here (a shared machine): only that every row is measured and printed.
"""

import pytest

from fel_mj.cli import bench


@pytest.mark.parametrize("argv, match", [
    (["--reps", "0"], "--reps must be >= 1"),
    (["--batch-reps", "0"], "--batch-reps must be >= 1"),
    (["--batch-n", "0,16"], "arm counts must be >= 1"),
    (["--batch-n", "16,x"], "expected comma-separated arm counts"),
    (["--nthread", "0"], "--nthread must be from 1 to"),
    (["--trials", "0"], "--trials must be >= 1"),
    (["--figure", "f.png", "--no-batch"], "drop --no-batch"),
    (["--figure", "f.png", "--paths"], "drop --paths"),  # it would silently write no figure
    (["--nthread", "100000"], "--nthread must be from 1 to"),
    (["--batch-n", "100000000"], "a batch of 100000000 arms (--batch-n) needs about"),
    (["--trials", "100000000"], "memory budget"),
    (["--figure", "/no/such/dir/f.png"], "does not exist"),
    (["--char", "@", "--no-batch"], "@"),
])
def test_bad_input_is_one_line_and_exit_2(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        rc = bench.main(argv, prog="fel-mj bench")
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and err.startswith("fel-mj bench: ")


def test_every_row_is_measured_and_the_figure_written(tmp_path, capsys):
    fig = tmp_path / "speed.png"
    rc = bench.main(["--char", "1", "--reps", "1", "--trials", "1", "--no-mcap", "--batch-n", "2,3",
                     "--batch-reps", "1", "--figure", str(fig)])
    assert rc == 0
    out = capsys.readouterr().out
    for row in ("raw mj_step", *(r.label for r in bench.LEARNER_ROWS)):
        assert f" {row} " in out, row
    assert "a whole run of 1 trials with their returns" in out  # the rows time whole runs, end_trial included
    assert "run_batch" in out and "(the single-arm MIMO-FEL run)" in out and "desktop" in out
    batch_rows = [ln.split() for ln in out.splitlines() if ln.split()[:1] in (["2"], ["3"])]
    # per N, wall and cpu: run_batch ideal and desktop, bare Batch, rollout, rollout with friction, 3 ratios
    assert len(batch_rows) == 4 and all(len(r) == 9 and all(float(x) > 0 for x in r[1:]) for r in batch_rows)
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_learner_rows_are_registered_learners():
    """A row names a registered learner and options it accepts (the rows are the extension point)."""
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.model import ArmModel

    arm = ArmModel()
    labels = [r.label for r in bench.LEARNER_ROWS]
    assert len(set(labels)) == len(labels)
    for r in bench.LEARNER_ROWS:
        make_learner(r.kind, model=arm, **r.options)


def test_the_paths_rows_compare_the_fast_path_with_the_engine(capsys):
    assert bench.main(["--paths", "--char", "1", "--reps", "1", "--trials", "1"]) == 0
    out = capsys.readouterr().out
    assert "the fast path against the engine with one arm" in out
    rows = [ln.split() for ln in out.splitlines()[2:]]
    assert [r[0] for r in rows] == list(bench.PATH_ROWS) and all(float(x) > 0 for r in rows for x in r[1:])
