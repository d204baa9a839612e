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
    out = _run(*args, "--out", str(tmp_path))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "accepted" in lines[0] and "wongsura_fig8" in lines[0]
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []          # nothing written


def test_one_reproduction_writes_a_fresh_folder_each_time(tmp_path):
    a = _run("wongsura_fig8", "--out", str(tmp_path))
    b = _run("wongsura_fig8", "--out", str(tmp_path))
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    folders = sorted(p for p in tmp_path.iterdir() if p.is_dir())
    assert len(folders) == 2 and all(p.name.split("-", 2)[-1].startswith("reproduce") for p in folders)
    for f in folders:
        assert (f / "wongsura_fig8.png").stat().st_size > 0
        summary = json.loads((f / "summary.json").read_text())
        assert summary["reproductions"][0]["name"] == "wongsura_fig8"
    assert "factor 1/2" in a.stdout and "3/3 claims agree" in a.stdout


def test_all_runs_every_reproduction_and_reports_the_disagreements(tmp_path):
    out = _run("all", "--out", str(tmp_path))
    # two documented disagreements with the papers (001 V-C, 002 Theorem 4's premise): exit 1
    assert out.returncode == 1, out.stderr
    assert "disagreements in: sugimoto_section5, wongsura_fig6" in out.stdout
    (folder,) = list(tmp_path.iterdir())
    summary = json.loads((folder / "summary.json").read_text())
    names = [r["name"] for r in summary["reproductions"]]
    assert len(names) == 7
    for r in summary["reproductions"]:
        assert (folder / r["figure"]).exists() and r["rows"]
    bad = {(r["name"], row["claim"]) for r in summary["reproductions"] for row in r["rows"] if not row["ok"]}
    assert {n for n, _ in bad} == {"sugimoto_section5", "wongsura_fig6"}
