"""The fel-mj command (console script and python -m fel_mj): subcommands, --version, and bad input
as one line with exit 2 through every subcommand, as the scripts give it."""

import pathlib
import shutil
import subprocess
import sys

import pytest

from fel_mj import __version__

REPO = pathlib.Path(__file__).resolve().parents[1]


def _fel_mj():
    exe = shutil.which("fel-mj", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "fel_mj"]


def _run(args, cwd, cmd=None):
    return subprocess.run((cmd or _fel_mj()) + args, capture_output=True, text=True, timeout=120, cwd=cwd)


@pytest.mark.parametrize("cmd", [None, [sys.executable, "-m", "fel_mj"]], ids=["console-script", "python-m"])
def test_version_and_usage(tmp_path, cmd):
    out = _run(["--version"], tmp_path, cmd)
    assert out.returncode == 0 and out.stdout.strip() == f"fel-mj {__version__}"
    out = _run([], tmp_path, cmd)
    assert out.returncode == 2 and "commands:" in out.stdout and "write" in out.stdout
    out = _run(["--help"], tmp_path, cmd)
    assert out.returncode == 0 and "replay" in out.stdout


@pytest.mark.parametrize("args, match", [
    (["paint"], "unknown command 'paint'; expected one of write, ellipse"),
    (["write", "8", "--controller", "lqr"], "controller must be one of pd, oracle"),
    (["write", "%"], "character"),
    (["write", "8", "--trials", "0"], "trials must be a positive integer"),
    (["write", "8", "--kp", "x"], "expected two numbers"),
    (["write", "8", "--duration", "100000"], "budget"),
    (["ellipse", "--period", "0"], "period"),
    (["ellipse", "--axes", "0,0.03"], "semi"),
    (["replay", "missing.mcap"], "missing.mcap"),
    (["recover", "missing.mcap"], "missing.mcap"),
    (["reproduce", "nope"], "unknown reproduction 'nope'"),
    (["identify-arm", "--posture", "x"], "expected comma-separated numbers"),
    (["generalize", "--trials", "0"], "trials"),
])
def test_bad_input_is_one_line_and_exit_2_through_the_command(tmp_path, args, match):
    out = _run(args + (["--out-dir", str(tmp_path / "logs")] if args[0] in ("write", "ellipse") else []), tmp_path)
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert match.lower() in lines[0].lower()
    assert lines[0].startswith("fel-mj")
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_write_runs_through_the_command(tmp_path):
    out = _run(["write", "1", "--duration", "1", "--trials", "2", "--no-baselines", "--quiet",
                "--out-dir", str(tmp_path / "logs")], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "mimo-fel 1" in out.stdout and "run folder:" in out.stdout
    (run,) = (tmp_path / "logs").iterdir()
    assert {"run.mcap", "summary.json", "params.npz"} <= {p.name for p in run.iterdir()}


def test_compare_prints_the_table_and_saves_its_figure(tmp_path):
    out = _run(["write", "1", "--duration", "1", "--trials", "1", "--compare", "--out-dir", str(tmp_path / "logs")],
               tmp_path)
    assert out.returncode == 0, out.stderr
    assert "nl-mimo-fel" in out.stdout and "ilc" in out.stdout
    fig = pathlib.Path(out.stdout.split("figure: ")[1].split()[0])
    assert fig.is_file() and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (fig.parent / "compare.txt").read_text().splitlines()[0].startswith("digit 1")


def _help_of(name):
    """The --help text of one subcommand, rendered in-process (every subcommand's parser)."""
    import contextlib
    import io

    from fel_mj.cli import COMMANDS, main

    assert name in COMMANDS
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), pytest.raises(SystemExit) as ei:
        main([name, "--help"])
    assert ei.value.code == 0
    return buf.getvalue()


def _options(text):
    """{option: its help paragraph} of an argparse help text."""
    import re

    out, cur = {}, None
    for line in text.splitlines():
        m = re.match(r"^  (-{1,2}[\w-]+)", line)
        if m:
            cur = m.group(1)
            out[cur] = line
        elif cur is not None and line.startswith("    "):
            out[cur] += " " + line.strip()
        else:
            cur = None
    return out


@pytest.mark.parametrize("name", ["write", "ellipse", "replay", "recover", "reproduce", "generalize", "sweep",
                                  "bench", "identify-arm"])
def test_no_help_shows_a_default_twice_and_every_default_is_a_value(name):
    import re

    text = _help_of(name)
    opts = _options(text)
    assert opts, text
    for opt, para in opts.items():
        assert para.count("(default") + para.count("by default") <= 1, (opt, para)
        for d in re.findall(r"\(default:? ([^)]*)\)?", para):
            # a value as one types it: no Python list or tuple, no name of a constant or a call
            assert not re.search(r"[\[\]]|fel_mj\.|\w+\.\w+\(|DEFAULT_", d), (opt, para)
            # nor the value said again as an example ("e.g. X (default: X)")
            rest = re.sub(r"\(default:? [^)]*\)?", "", para, count=1)
            said = re.search(r"e\.g\.[^()]*(?<![\w.])" + re.escape(d.strip()) + r"(?![\w.])", rest)
            assert len(d.strip()) < 3 or not said, (opt, para)


def test_one_name_per_concept_across_the_subcommands():
    """The parent folder of run folders is --out-dir, a Rerun recording file --save-rrd, a running viewer
    --connect [URL], the rate of the logged per-step samples --view-rate; no option that does nothing."""
    helps = {n: _options(_help_of(n)) for n in ("write", "ellipse", "replay", "reproduce", "generalize")}
    for n in ("write", "ellipse", "reproduce", "generalize"):
        assert "--out-dir" in helps[n] and "--out" not in helps[n], n
    for n in ("write", "ellipse", "replay"):
        assert {"--save-rrd", "--connect", "--spawn", "--view-rate"} <= set(helps[n]), n
        assert not {"--save", "--url", "--headless"} & set(helps[n]), n
        assert "[URL]" in helps[n]["--connect"], n
    assert "--view-rate" in helps["reproduce"] and "--mcap-rate" not in helps["reproduce"]
    assert "--save-summary" in helps["write"] and "--summary" not in helps["write"]
    assert "--out" in _options(_help_of("sweep"))  # the sweep folder itself (resumed in place), not a parent


def test_old_spellings_still_work_with_one_warning(tmp_path):
    """--save, --url, --headless (write), --save (replay), --out and --mcap-rate (reproduce): one warning
    line naming the new spelling; the value reaches the new option."""
    import argparse

    from fel_mj.record import cli

    p = argparse.ArgumentParser(prog="fel-mj write")
    cli.add_arguments(p)
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        a = p.parse_args(["--save", str(tmp_path / "x.rrd"), "--url", "rerun+http://127.0.0.1:1/proxy", "--headless"])
    assert a.save_rrd == str(tmp_path / "x.rrd") and a.connect == "rerun+http://127.0.0.1:1/proxy"
    lines = err.getvalue().strip().splitlines()
    assert lines == ["fel-mj write: warning: --save is deprecated; use --save-rrd",
                     "fel-mj write: warning: --url is deprecated; use --connect URL",
                     "fel-mj write: warning: --headless does nothing and is ignored (nothing is spawned unless --spawn)"]
    assert not hasattr(a, "headless") and cli.live_requested(a)
    out = _run(["reproduce", "wongsura_fig5", "--out", str(tmp_path), "--mcap-rate", "5", "--no-mcap"], tmp_path)
    assert out.returncode == 0, out.stderr
    warns = [ln for ln in out.stderr.splitlines() if "warning" in ln]
    assert warns == ["fel-mj reproduce: warning: --out is deprecated; use --out-dir",
                     "fel-mj reproduce: warning: --mcap-rate is deprecated; use --view-rate"]
    assert any(p.name.endswith("reproduce") for p in tmp_path.iterdir())
