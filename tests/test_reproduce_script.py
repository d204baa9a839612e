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
    names = ("miyamura2002_fig3", "miyamura2002_fig4", "sugimoto_section5", "sugimoto_arm", "wongsura_fig5",
             "wongsura_fig6", "wongsura_fig7", "wongsura_fig8")
    for name in names:
        assert name in out.stdout
    # in the papers' order: 001 V-D (the arm) right after 001 Section V
    listed = [line.split()[0] for line in out.stdout.splitlines() if line.strip()]
    assert listed == list(names)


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
    assert len(names) == 8 and "sugimoto_arm" in names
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


def test_reproduce_imports_only_what_it_uses(tmp_path):
    # issue 17: lazy imports. --list needs none of matplotlib, numba, mujoco, scipy; a reproduction
    # that draws a figure needs matplotlib but never pyplot, scipy.signal or scipy.stats
    code = ("import sys; from fel_mj.cli.reproduce import main; rc = main(sys.argv[1:]); "
            "print('MODULES', *sorted(m for m in ('matplotlib', 'matplotlib.pyplot', 'numba', 'mujoco', 'scipy', "
            "'scipy.signal', 'scipy.stats', 'rerun') if m in sys.modules))")
    from fel_mj.lti.loop import numba_cache_dir

    env = {**__import__("os").environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": numba_cache_dir()}
    lst = subprocess.run([sys.executable, "-c", code, "--list"], capture_output=True, text=True, env=env, timeout=120)
    mods = lst.stdout.split("MODULES", 1)[1].split()
    assert lst.returncode == 0 and mods == [], mods
    one = subprocess.run([sys.executable, "-c", code, "wongsura_fig5", "--out", str(tmp_path)], capture_output=True,
                         text=True, env=env, timeout=300)
    mods = one.stdout.split("MODULES", 1)[1].split()
    assert "matplotlib" in mods and "numba" in mods
    assert not {"matplotlib.pyplot", "scipy.signal", "scipy.stats", "mujoco"} & set(mods), mods


def test_the_rerun_blueprint_is_built_once_and_then_copied_from_the_user_cache(tmp_path):
    # importing rerun to build reproduce.rbl costs ~0.5 s; the blueprint depends only on the channels and
    # rerun's version, so a second run copies it from $XDG_CACHE_HOME/fel_mj/rerun (and never imports rerun)
    import os

    from fel_mj.lti.loop import numba_cache_dir

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "NUMBA_CACHE_DIR": numba_cache_dir()}
    code = ("import sys; from fel_mj.cli.reproduce import main; rc = main(sys.argv[1:]); "
            "print('RERUN', 'rerun' in sys.modules)")
    runs = [subprocess.run([sys.executable, "-c", code, "wongsura_fig7", "--out", str(tmp_path / "out")],
                           capture_output=True, text=True, env=env, timeout=300) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    assert "RERUN True" in runs[0].stdout and "RERUN False" in runs[1].stdout
    cached = list((tmp_path / "cache" / "fel_mj" / "rerun").glob("*.rbl"))
    assert len(cached) == 1
    folders = sorted((tmp_path / "out").iterdir())
    blue = [(f / "reproduce.rbl").read_bytes() for f in folders]
    assert blue[0] == blue[1] == cached[0].read_bytes() and len(blue[0]) > 100


def test_numba_caches_the_kernel_outside_the_checkout(tmp_path):
    from fel_mj.lti.loop import numba_cache_dir

    repo = Path(__file__).resolve().parents[1]
    code = "from fel_mj.lti.loop import numba_cache_dir; print(numba_cache_dir())"
    import os
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**env, "XDG_CACHE_HOME": str(tmp_path)}, timeout=60).stdout.strip()
    assert out == str(tmp_path / "fel_mj" / "numba")
    assert repo not in Path(numba_cache_dir()).resolve().parents
