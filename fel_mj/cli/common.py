"""What every command of ``fel-mj`` shares: the house rules for errors and exit codes, the option types,
and the options of an arm run (``write``, ``ellipse``).

Every input is checked once, where it enters: argparse types check the shape of a value
(two numbers, ``KEY=VALUE``), :class:`~fel_mj.arm.api.RunConfig` and the learner check
what the values mean, the recorders check their own options. Bad input prints one line
``PROG: error: ...`` and exits 2 before any file is written.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import warnings
from typing import Any, Callable

from fel_mj._argparse import deprecated_alias
from fel_mj.errors import ConfigError, DiskFullError, DivergedError, FelError, LearnerError

# The arm room is imported where a function needs it, not here: commands that only parse options
# (reproduce, replay, recover) would otherwise pay for mujoco, the learners and scipy.signal.

__all__ = ["EXIT_OK", "EXIT_BAD_INPUT", "EXIT_DIVERGED", "EXIT_DISK_FULL", "EXIT_LEARNER", "EXIT_INTERRUPTED", "EXIT_TERMINATED",
           "Parser", "HelpFormatter", "pair", "controller_option", "run_parser",
           "config_from_args", "run_main", "guarded"]

EXIT_OK = 0
#: Bad input: one line on stderr, nothing written.
EXIT_BAD_INPUT = 2
#: The divergence supervisor stopped the run (summary status "diverged").
EXIT_DIVERGED = 3
#: The disk filled or a file-size limit was reached (summary status "stopped: disk full" where it fit).
EXIT_DISK_FULL = 4
#: A learner broke its contract (a hook returned the wrong type, shape or dtype, or ended the process):
#: one line naming the learner, the hook and what was expected; the summary says where the run stopped.
EXIT_LEARNER = 5
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


def parse_option_value(text: str):
    """:func:`fel_mj.arm.learners.base.parse_option_value` (imported when first used)."""
    from fel_mj.arm.learners.base import parse_option_value as parse

    return parse(text)


def controller_option(text: str) -> tuple[str, Any]:
    """argparse type: ``KEY=VALUE`` -> (key, parsed value)."""
    from fel_mj.arm.learners.base import parse_option

    try:
        return parse_option(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def pair(text: str) -> tuple[float, float]:
    """argparse type: ``"x,y"`` (or one number for both) -> (float, float)."""
    parts = [p for p in text.replace(" ", ",").split(",") if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers 'a,b' (or one), got {text!r}") from None
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2:
        raise argparse.ArgumentTypeError(f"expected two numbers 'a,b' (or one), got {text!r}")
    return vals[0], vals[1]


class HelpFormatter(argparse.HelpFormatter):
    """Shows each default once, as a value (``(default: 10,2)``): only when there is one (None and
    False say nothing) and the help does not already name it."""

    def _get_help_string(self, action):
        from fel_mj._argparse import format_default

        text = action.help or ""
        if (action.default in (None, False) or action.default is argparse.SUPPRESS or "default" in text
                or not action.option_strings or text is argparse.SUPPRESS):
            return text
        return f"{text} (default: {format_default(action.default).replace('%', '%%')})"


class Parser(argparse.ArgumentParser):
    """argparse with the house rule for errors: one line, exit 2."""

    def error(self, message: str):  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _one_line_warnings(prog: str) -> None:
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{prog}: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


def guarded(prog: str, body: Callable[[], int], *, kept: str = "the logs written so far are complete") -> int:
    """Run a command's body under the house rules: bad input 2, diverged 3, disk full 4, a learner's broken
    contract 5, Ctrl-C 130, SIGTERM 143.

    ``kept`` says, after an interrupt, what was kept (and how to go on).
    """
    from fel_mj.runs import Terminated, sigterm_as_exception

    sigterm_as_exception()
    _one_line_warnings(prog)
    try:
        return body()
    except DivergedError as exc:
        kept = ("the log and summary hold everything up to the trip" if getattr(exc, "fel_mj_summary_written", True)
                else "the log holds everything up to the trip (the summary could not be written: see above)")
        print(f"{prog}: diverged: {exc}; {kept}", file=sys.stderr)
        return EXIT_DIVERGED
    except LearnerError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_LEARNER
    except DiskFullError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_DISK_FULL
    except FelError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated as exc:
        print(f"\n{prog}: stopped: {exc}; {kept}", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted; {kept}", file=sys.stderr)
        return EXIT_INTERRUPTED


def _default_controller() -> str:
    from fel_mj.arm.api import RunConfig

    return RunConfig.__dataclass_fields__["controller"].default  # one place holds the default


def run_parser(description: str, prog: str | None = None) -> argparse.ArgumentParser:
    """The options every arm task command shares."""
    from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP
    from fel_mj.arm.learners import MIMO_VARIANTS, learner_names

    p = Parser(prog=prog, description=description, formatter_class=HelpFormatter)
    g = p.add_argument_group("controller and run")
    g.add_argument("--controller", default=_default_controller(), metavar="NAME",
                   help=f"the feedforward learner: {', '.join(learner_names())}, or your own as "
                        f"package.module:Class or path/to/file.py:Class")
    g.add_argument("--trials", type=int, default=10, help="scored trials")
    g.add_argument("--kp", type=pair, default=DEFAULT_KP, metavar="KP1,KP2", help="PD gains [N m/rad]")
    g.add_argument("--kd", type=pair, default=DEFAULT_KD, metavar="KD1,KD2", help="PD gains [N m s/rad]")
    g.add_argument("--alpha", type=float, default=None,
                   help="adaptation gain of a learning controller (its own by default, lowered for a sensor delay)")
    g.add_argument("--mimo-variant", choices=tuple(MIMO_VARIANTS), default=None,
                   help="the linear MIMO-FEL (001) with this preset: 'default' (eta = s W r, s^2 W r, excitation "
                        "preconditioner) or '001' (001 eqs. (4), (6), (7) as printed); selects --controller "
                        "mimo-fel, and is the same as --controller-option variant=...")
    g.add_argument("--controller-option", type=controller_option, action="append", default=None, metavar="KEY=VALUE",
                   help="a keyword argument of the controller (repeatable), e.g. u_filter=true, time_scale=0.05")
    g.add_argument("--delay-ms", type=float, default=None,
                   help="sensor delay in the feedback path [ms]: whole control steps, shorter than a trial "
                        "(default: the --hardware profile's, else 0)")
    g.add_argument("--no-delay-compensation", action="store_true",
                   help="do not tell the controllers the sensor delay (shows what it costs)")
    g.add_argument("--noise-std", type=float, default=None,
                   help="sensor noise on the angles [rad] (default: the --hardware profile's, else 0)")
    g.add_argument("--seed", type=int, default=None,
                   help="seed of the sensor noise (drawn and recorded when noise is on and none is given)")
    g.add_argument("--model", default=None, help="MJCF file (models/twolink.xml by default)")
    g.add_argument("--load-params", default=None, metavar="NPZ", help="start from these learned parameters")
    g.add_argument("--save-params", default=None, metavar="NPZ",
                   help="also write the learned parameters here (always written to the run folder)")
    g.add_argument("--freeze", action="store_true", help="replay --load-params without learning")
    g.add_argument("--return-duration", type=float, default=1.0, help="unscored return path [s]")
    g.add_argument("--no-baselines", action="store_true", help="skip the PD and oracle rows")
    g.add_argument("--out-dir", default="logs", metavar="DIR", help="parent folder of the run folders")
    g.add_argument("--save-summary", default=None, metavar="JSON", help="also write summary.json here")
    g.add_argument("--overwrite", action="store_true",
                   help="let --save-params, --save-summary and --save-rrd replace existing files (each is "
                        "checked before the run; without it an existing file is refused)")
    g.add_argument("--memory-budget", type=float, default=None, metavar="MB",
                   help="refuse a task whose segment would need more memory (default: 4096 MB)")
    g.add_argument("--log-budget", type=float, default=None, metavar="MB",
                   help="refuse a run whose MCAP log would be larger (default: 4096 MB)")
    g.add_argument("--hardware", default=None, metavar="PROFILE",
                   help="a hardware stand-in between physics and learner: ideal, desktop, harsh, or a TOML file "
                        "(encoders, estimated velocity, friction, torque ripple, current lag, jitter, delay)")
    g.add_argument("--supervisor", type=controller_option, action="append", default=None, metavar="KEY=VALUE",
                   help="a divergence-supervisor setting (repeatable), e.g. action=freeze, pen_error_mm=30")
    g.add_argument("--no-supervisor", action="store_true", help="no divergence supervisor (the warnings stay)")
    g.add_argument("--compare", action="store_true",
                   help="run every controller on the task in memory, print the table and save it as a figure "
                        "(OUT-DIR/<stamp>-compare-<task>/compare.png; --no-figure: no files)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    deprecated_alias(g, "--summary", "--save-summary", dest="save_summary", metavar="JSON")
    return p


def config_from_args(args: argparse.Namespace):
    """The RunConfig of parsed :func:`run_parser` options."""
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.budget import Budget

    opts = dict(getattr(args, "controller_option", None) or [])
    variant = getattr(args, "mimo_variant", None)
    if variant is not None:
        if args.controller == _default_controller():  # --mimo-variant alone selects 001's linear MIMO-FEL
            args.controller = "mimo-fel"
        if args.controller != "mimo-fel":
            raise ConfigError(f"--mimo-variant is an option of --controller mimo-fel, not {args.controller}")
        if opts.get("variant", variant) != variant:
            raise ConfigError(f"--mimo-variant {variant} contradicts --controller-option variant={opts['variant']}")
        opts["variant"] = variant
    if args.compare:
        given = [flag for flag, v in (("--load-params", args.load_params), ("--save-params", args.save_params),
                                      ("--freeze", args.freeze), ("--save-summary", args.save_summary)) if v]
        if given:
            raise ConfigError(f"--compare runs every controller from zero parameters in memory and writes no "
                              f"file: it does not take {', '.join(given)}")
    budget = Budget(**{k: v for k, v in (("memory_mb", args.memory_budget), ("log_mb", args.log_budget))
                       if v is not None})
    supervisor = dict(args.supervisor or [])
    if args.no_supervisor:
        if supervisor:
            raise ConfigError("--no-supervisor contradicts --supervisor settings")
        from fel_mj.arm.supervisor import Supervisor

        supervisor = Supervisor.off().as_dict()
    return RunConfig(controller=args.controller, trials=args.trials, kp=args.kp, kd=args.kd, alpha=args.alpha,
                     delay_ms=args.delay_ms, delay_compensation=not args.no_delay_compensation,
                     noise_std=args.noise_std, seed=args.seed, model=args.model,
                     freeze=args.freeze, load_params=args.load_params, save_params=args.save_params,
                     return_duration=args.return_duration, baselines=not args.no_baselines,
                     out_dir=args.out_dir, summary=args.save_summary, controller_options=opts,
                     overwrite=args.overwrite, budget=budget, hardware=args.hardware,
                     supervisor=supervisor or None)


def run_main(parser: argparse.ArgumentParser, build: Callable, argv=None) -> int:
    """The body of an arm task command: parse, validate, run, print; returns the exit status.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        From :func:`run_parser`, with the command's task options added.
    build : callable
        ``build(args, config) -> (references, runner)``; it builds and checks
        every reference (reach, budget) before anything is written, and
        ``runner(config, listeners, progress)`` runs them, returning a list of RunResult.
    """
    try:
        import fel_mj.record.cli as recording
    except ImportError as exc:  # a broken recording room: one line, not a traceback
        print(f"{parser.prog}: error: the recorders cannot be imported ({exc})", file=sys.stderr)
        return EXIT_BAD_INPUT
    from fel_mj.arm.api import compare_table, format_stability

    recording.add_arguments(parser)
    args = parser.parse_args(argv)

    def body() -> int:
        config = config_from_args(args)
        if args.compare and recording.live_requested(args):
            raise ConfigError("--compare runs every controller in memory and streams nothing: it does not take "
                              "--save-rrd, --connect, --serve, --stdout or --spawn")
        refs, runner = build(args, config)  # every reference, its reach and budget, and per-run file names
        recording.check_args(args)  # bad recording options fail before any run folder exists
        if args.compare:
            from fel_mj.record.figure import compare_figure
            from fel_mj.runs import check_writable_dir, make_run_dir, task_slug, write_text_atomic

            check_writable_dir(config.out_dir)
            for ref in refs:
                text, rows = compare_table(ref, config, args.trials)
                print(text)
                if not getattr(args, "no_figure", False):
                    folder = make_run_dir(f"compare-{task_slug(ref.name)}", config.out_dir)
                    write_text_atomic(folder / "compare.txt", text + "\n")
                    pd = rows["pd"][0].pen_error_rms_mm if rows.get("pd") else None
                    fig = compare_figure(rows, folder / "compare.png", pd, title=f"{ref.name}: {args.trials} trials")
                    print(f"figure: {fig}")
            return EXIT_OK
        def listeners(run_dir, **per_run):
            return recording.make_listeners(argparse.Namespace(**{**vars(args), **per_run}), run_dir)

        # nothing is logged without the MCAP log and a live view: no log budget then (the memory one holds)
        listeners.writes_log = not args.no_mcap or recording.live_requested(args)
        results = runner(config, listeners, not args.quiet)
        for r in results:
            print(r.table())
            print(format_stability(r.config["stability"]))
            print(f"run folder: {r.run_dir}")
            print(f"summary: {r.summary_path}" + (f"   params: {r.params_path}" if r.params_path else ""))
            log = pathlib.Path(r.run_dir) / "run.mcap"
            if log.is_file():
                print(f"log: {log}   (open: rerun {log}   or: fel-mj replay {log})")
        return EXIT_OK

    return guarded(parser.prog, body)
