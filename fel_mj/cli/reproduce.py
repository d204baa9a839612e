"""Reproduce the papers' figures: print each claim next to the measured value, save the PNGs.

    fel-mj reproduce all                 # every reproduction
    fel-mj reproduce sugimoto_section5   # one (several names are fine)
    fel-mj reproduce --list              # the names
    fel-mj reproduce all --out-dir /tmp/rep  # run folder under /tmp/rep instead of logs/

Each call writes a fresh run folder ``<out>/<YYYYmmdd-HHMMSS>-reproduce[-n]/`` holding
``NAME.png`` per reproduction, ``summary.json`` (rows, run times, commit) and
``reproduce.mcap`` (every simulation's signals at ``--view-rate`` Hz, the claims as log
messages, the figures; see :mod:`fel_mj.record.lti_log`) with ``reproduce.rbl``, a Rerun
blueprint that plots them (``rerun reproduce.rbl reproduce.mcap``); ``--no-mcap`` skips both. An existing
folder is never reused. A problem with the MCAP log is reported as a warning and never
changes the exit status. A claim we found not to hold as printed is shown as
``NO (finding)`` with the reason. Exit status: 0 when every claim agrees or disagrees
with a documented finding, 1 when a claim disagrees without one (or a reproduction
raised), 2 for a bad command line.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


#: The command's name in messages (``fel-mj reproduce`` or ``reproduce.py``), set by :func:`main`.
PROG = ["fel-mj reproduce"]


def _parser() -> argparse.ArgumentParser:
    from fel_mj._argparse import deprecated_alias
    from fel_mj.cli.common import HelpFormatter, Parser
    from fel_mj.record.checks import DEFAULT_LTI_RATE_HZ

    p = Parser(prog=PROG[0], formatter_class=HelpFormatter,
               description="Reproduce the figures of the three FEL papers and check their claims.")
    p.add_argument("names", nargs="*", metavar="NAME", help="reproduction names, or 'all' (see --list)")
    p.add_argument("--list", action="store_true", help="list the reproductions and exit")
    p.add_argument("--out-dir", default="logs", metavar="DIR", help="parent folder of the run folder")
    p.add_argument("--no-mcap", action="store_true", help="do not write reproduce.mcap")
    p.add_argument("--view-rate", default=DEFAULT_LTI_RATE_HZ, metavar="HZ",
                   help="rate of the logged samples in reproduce.mcap [Hz of simulation time], 0 = every sample")
    deprecated_alias(p, "--out", "--out-dir", dest="out_dir", metavar="DIR")
    deprecated_alias(p, "--mcap-rate", "--view-rate", dest="view_rate", metavar="HZ")
    return p


class _McapLog:
    """reproduce.mcap, written as each reproduction finishes; a failure turns it off with a warning."""

    def __init__(self, path, names, rate_hz, commit):
        self.writer = None
        self.path = path
        try:
            from fel_mj.record.lti_log import LtiLogWriter

            self.writer = LtiLogWriter(path, names=names, rate_hz=rate_hz,
                                       metadata={"git_commit": commit} if commit else None)
        except Exception as exc:
            self._warn(exc)

    def _warn(self, exc):
        print(f"{PROG[0]}: warning: MCAP log {self.path} not written: {type(exc).__name__}: {exc}",
              file=sys.stderr, flush=True)

    def call(self, method, *args, **kwargs):
        if self.writer is None:
            return
        try:
            getattr(self.writer, method)(*args, **kwargs)
        except Exception as exc:
            self._warn(exc)
            w, self.writer = self.writer, None
            try:  # keep what was written: a finished file with the reproductions before the failure
                w.close(error=exc)
            except Exception:
                pass

    def close(self, error=None):
        if self.writer is None:
            return False
        self.call("close", error=error)
        ok, self.writer = self.writer is not None, None
        return ok

    def blueprint(self, channels):
        """reproduce.rbl next to the log (Rerun plots the signals with it); None if it failed.

        The blueprint depends only on the channels, the application id and the rerun-sdk version;
        it is built once (importing rerun costs ~0.5 s) and kept in the user's cache
        (:func:`blueprint_cache_path`), then copied.
        """
        import shutil

        rbl = self.path.with_suffix(".rbl")
        try:
            cached = blueprint_cache_path(channels, self.path.stem)
            if cached is not None and cached.is_file():
                shutil.copyfile(cached, rbl)
                return str(rbl)
            from fel_mj.record.lti_log import write_rerun_blueprint

            out = write_rerun_blueprint(rbl, channels, application_id=self.path.stem)
            if cached is not None:
                try:
                    cached.parent.mkdir(parents=True, exist_ok=True)
                    tmp = cached.with_suffix(f".tmp{os.getpid()}")
                    shutil.copyfile(rbl, tmp)
                    os.replace(tmp, cached)
                except OSError:
                    pass   # no cache: the next run builds it again
            return out
        except Exception as exc:
            print(f"{PROG[0]}: warning: Rerun blueprint {rbl} not written: {type(exc).__name__}: {exc}",
                  file=sys.stderr, flush=True)
            return None


#: Reproductions outside the LTI core (the arm room), listed with the LTI ones: name -> (module, factory, text).
EXTRA = {"sugimoto_arm": ("fel_mj.arm.identify", "sugimoto_arm",
                          "001 Section V-D on the MuJoCo arm: identification by FEL frequency response")}


def _registry() -> dict:
    """Every reproduction, in the papers' order (001 V-D after 001 Section V)."""
    from fel_mj.lti import experiments

    out = {}
    for name, entry in experiments.EXPERIMENTS.items():
        out[name] = entry
        if name == "sugimoto_section5":
            out.update(EXTRA)
    return out


def _factory(name: str):
    import importlib

    module, factory, _ = _registry()[name]
    return getattr(importlib.import_module(module), factory)


def blueprint_cache_path(channels, application_id: str):
    """The cached blueprint for these channels: ``<user cache>/fel_mj/rerun/<sha256>.rbl``, or None
    (no rerun-sdk installed). Keyed by the channels, the application id and the rerun-sdk version."""
    import hashlib
    import json
    import pathlib
    from importlib import metadata

    try:
        version = metadata.version("rerun-sdk")
    except metadata.PackageNotFoundError:
        return None
    key = json.dumps({"channels": {k: [list(map(str, c)) for c in v] for k, v in sorted(channels.items())},
                      "app": application_id, "rerun": version}, sort_keys=True)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "fel_mj" / "rerun" / (hashlib.sha256(key.encode()).hexdigest()[:32] + ".rbl")


def _table(result) -> str:
    if hasattr(result, "table"):
        return result.table()
    lines = [result.title]
    for r in result.rows:
        lines.append(f"{r.claim} | {r.paper} | {r.measured} | {r.status}")
    return "\n".join(lines)


def main(argv=None, prog: str = "fel-mj reproduce") -> int:
    PROG[0] = prog
    args = _parser().parse_args(argv)
    from fel_mj.errors import FelError

    registry = _registry()
    if args.list:
        for name, entry in registry.items():
            print(f"{name:<20} {entry[2]}")
        return 0
    if not args.names:
        print(f"{PROG[0]}: error: give a reproduction NAME or 'all' (see --list); accepted: "
              + ", ".join(registry), file=sys.stderr)
        return 2
    wanted = list(registry) if "all" in args.names else list(dict.fromkeys(args.names))
    unknown = [n for n in wanted if n not in registry]
    if unknown:
        print(f"{PROG[0]}: error: unknown reproduction {unknown[0]!r}; accepted: all, "
              + ", ".join(registry), file=sys.stderr)
        return 2

    from fel_mj.runs import check_writable_dir, git_commit, make_run_dir, write_json_atomic

    try:
        rate_hz = None
        if not args.no_mcap:
            try:
                from fel_mj.record.checks import check_view_rate
            except ImportError as exc:  # the recording room is broken: run without the log
                print(f"{PROG[0]}: warning: no MCAP log: {exc}", file=sys.stderr)
                args.no_mcap = True
            else:
                rate_hz = check_view_rate(args.view_rate, "--view-rate")
        check_writable_dir(args.out_dir, what="--out-dir")
        run_dir = make_run_dir("reproduce", args.out_dir)
    except FelError as exc:
        print(f"{PROG[0]}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out under /proc, or a read-only file system
        print(f"{PROG[0]}: error: --out-dir {args.out_dir}: cannot create the run folder there "
              f"({exc.strerror or exc}); give a writable folder", file=sys.stderr)
        return 2
    summary = {"commit": git_commit(), "run_dir": str(run_dir), "reproductions": []}
    mcap = None if args.no_mcap else _McapLog(run_dir / "reproduce.mcap", wanted, rate_hz, summary["commit"])
    try:
        failed, findings = _run_all(wanted, run_dir, summary, mcap)
    except BaseException as exc:
        if mcap is not None:
            mcap.close(error=exc)
        raise
    write_json_atomic(run_dir / "summary.json", summary)
    channels = dict(mcap.writer.channels) if mcap is not None and mcap.writer is not None else {}
    if mcap is not None and mcap.close():
        print(f"MCAP log: {mcap.path}")
        rbl = mcap.blueprint(channels)
        if rbl:
            print(f"  view it: rerun {rbl} {mcap.path}")
    n_rows = sum(len(r.get("rows", [])) for r in summary["reproductions"])
    n_bad = sum(not row["ok"] for r in summary["reproductions"] for row in r.get("rows", []))
    print(f"{len(wanted)} reproduction(s), {n_rows - n_bad}/{n_rows} claims agree; "
          + (f"documented findings in: {', '.join(findings)}; " if findings else "")
          + (f"FAILED: {', '.join(failed)}" if failed else "no failures") + f"; figures in {run_dir}")
    return 1 if failed else 0


def _run_all(wanted, run_dir, summary, mcap):
    """Run the reproductions in order; returns (failed names, names with findings)."""
    from fel_mj.errors import FelError
    from fel_mj.lti import experiments

    failed, findings = [], []
    for name in wanted:
        t0 = time.perf_counter()
        try:
            result = experiments.run(name) if name in experiments.EXPERIMENTS else _factory(name)()
        except FelError as exc:
            print(f"== {name}: error: {exc}\n", flush=True)
            summary["reproductions"].append({"name": name, "error": str(exc)})
            failed.append(name)
            if mcap is not None:
                mcap.call("add_error", name, str(exc))
            continue
        elapsed = time.perf_counter() - t0
        png = run_dir / f"{name}.png"
        result.plot(png)
        bad = [r for r in result.rows if not r.ok]
        n_found = sum(bool(r.finding) for r in bad)
        print(f"== {name} ({elapsed:.2f} s) -> {png}")
        print(_table(result))
        print(f"-- {len(result.rows) - len(bad)}/{len(result.rows)} claims agree"
              + (f", {n_found} documented finding(s)" if n_found else "") + "\n", flush=True)
        if any(r.failed for r in bad):
            failed.append(name)
        if n_found:
            findings.append(name)
        summary["reproductions"].append({
            "name": name, "title": result.title, "seconds": round(elapsed, 3), "figure": png.name,
            "rows": [{"claim": r.claim, "paper": r.paper, "measured": r.measured, "ok": r.ok,
                      "finding": r.finding} for r in result.rows],
        })
        if mcap is not None:
            mcap.call("add", name, result, figure=png, seconds=elapsed)
    return failed, findings

