"""scripts/reproduce.py: listing, bad names, a run folder per call, tables, exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce.py"


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_list_names_every_reproduction():
    out = _run("--list")
    assert out.returncode == 0
    for name in ("miyamura2002_fig3", "miyamura2002_fig4", "sugimoto_section5", "wongsura_fig5",
                 "wongsura_fig6", "wongsura_fig7", "wongsura_fig8"):
        assert name in out.stdout


@pytest.mark.parametrize("args", [("nosuchfig",), ()])
def test_unknown_or_missing_name_is_one_line_exit_2(args, tmp_path):
    out = _run(*args, "--out-dir", str(tmp_path))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "accepted" in lines[0] and "wongsura_fig8" in lines[0]
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []          # nothing written


def test_one_reproduction_writes_a_fresh_folder_each_time(tmp_path):
    a = _run("wongsura_fig8", "--out-dir", str(tmp_path))
    b = _run("wongsura_fig8", "--out-dir", str(tmp_path))
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    folders = sorted(p for p in tmp_path.iterdir() if p.is_dir())
    assert len(folders) == 2 and all(p.name.split("-", 2)[-1].startswith("reproduce") for p in folders)
    for f in folders:
        assert (f / "wongsura_fig8.png").stat().st_size > 0
        summary = json.loads((f / "summary.json").read_text())
        assert summary["reproductions"][0]["name"] == "wongsura_fig8"
    assert "factor 1/2" in a.stdout and "3/3 claims agree" in a.stdout


def test_all_runs_every_reproduction_and_reports_the_disagreements(tmp_path):
    out = _run("all", "--out-dir", str(tmp_path))
    # two documented findings against the papers (001 V-C, 002 Theorem 4's premise): they are
    # reported as such and do not fail the run; any other disagreement would (exit 1)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr
    assert "documented findings in: sugimoto_section5, wongsura_fig6; no failures" in out.stdout
    assert out.stdout.count("NO (finding)") == 2 and "| NO\n" not in out.stdout
    (folder,) = list(tmp_path.iterdir())
    summary = json.loads((folder / "summary.json").read_text())
    names = [r["name"] for r in summary["reproductions"]]
    assert len(names) == 7
    for r in summary["reproductions"]:
        assert (folder / r["figure"]).exists() and r["rows"]
    bad = {(r["name"], row["claim"]) for r in summary["reproductions"] for row in r["rows"] if not row["ok"]}
    assert {n for n, _ in bad} == {"sugimoto_section5", "wongsura_fig6"}
    assert all(row["finding"] for r in summary["reproductions"] for row in r["rows"] if not row["ok"])


def test_a_disagreement_without_a_finding_is_a_failure():
    from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult
    found = ClaimRow("c", "p", "m", ok=False, finding="premise cannot hold")
    plain = ClaimRow("c", "p", "m", ok=False)
    assert found.status == "NO (finding)" and not found.failed
    assert plain.status == "NO" and plain.failed
    assert ExperimentResult("x", "t", [found]).reproduced
    assert not ExperimentResult("x", "t", [found, plain]).reproduced
    assert ClaimRow("c", "p", "m", ok=True, finding="ignored when it agrees").status == "yes"


@pytest.mark.parametrize("where", ["/proc/fel_mj_no_such_dir", "file"])
def test_an_unusable_out_folder_is_one_line_exit_2(where, tmp_path):
    # /proc refuses mkdir with an OSError (not a FelError); a file is not a folder
    if where == "file":
        where = tmp_path / "a_file"
        where.write_text("keep me")
    out = _run("wongsura_fig5", "--out-dir", str(where))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out-dir" in lines[0] and "Traceback" not in out.stderr
    assert out.stdout == ""
    if isinstance(where, Path):
        assert where.read_text() == "keep me"
