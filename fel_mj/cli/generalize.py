#!/usr/bin/env python
"""The generalization study: learn on a training set, freeze, write other characters; and a writing session.

    fel-mj generalize                          # train on the 8, test 0-9 and S a e; session 0-9 x 2
    fel-mj generalize --train curriculum       # 8, 0, ellipse
    fel-mj generalize --learners nl-mimo-fel,ilc --tests 0123 --no-session
    fel-mj generalize --hardware desktop --seed 1 --no-session     # the same study on a hardware profile
    fel-mj generalize --test-elbow up --no-session                 # test with the other elbow
    fel-mj generalize --curve --no-session                         # zero-shot as the training set grows

Prints the zero-shot table (learner x test character, % of that character's PD
RMS, with the trained task and the oracle) and the writing-session table, and
writes them (study.json, zero_shot.csv, session.csv, zero_shot_<c>.png) into a
new folder under --out-dir. Bad input: one line, exit 2.
"""

from __future__ import annotations

import sys

from fel_mj.arm.api import RunConfig
from fel_mj.arm.generalize import (
    CURRICULUM,
    format_curve,
    generalization_curve,
    DEFAULT_LEARNERS,
    DEFAULT_TESTS,
    StudyTasks,
    format_session,
    format_zero_shot,
    plot_zero_shot,
    save_study,
    writing_session,
    zero_shot_study,
)
from fel_mj.cli.common import EXIT_OK, HelpFormatter, Parser, guarded
from fel_mj.errors import ConfigError


def _list(text: str) -> list[str]:
    return [p for p in text.replace(" ", ",").split(",") if p]


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--test-center takes X,Y in metres (e.g. 0,0.38), got {text!r}") from None
    return x, y


def _learners(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def _chars(text: str) -> list[str]:
    parts = _list(text)
    return parts if any(len(p) > 1 for p in parts) and "," in text else [c for p in parts for c in
                                                                         ([p] if p == "ellipse" else p)]


def main(argv=None, prog: str = "fel-mj generalize") -> int:
    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("--learners", type=_learners, default=list(DEFAULT_LEARNERS), metavar="NAME,NAME,...",
                   help="comma-separated learner names, each optionally with options "
                        "('nl-mimo-fel law=information,ilc')")
    p.add_argument("--train", default="8", help="training tasks: characters (e.g. 80), 'ellipse', comma-separated, "
                                                "or 'curriculum' (8,0,ellipse)")
    p.add_argument("--tests", default="".join(DEFAULT_TESTS), help="test characters, one string (e.g. 08S)")
    p.add_argument("--trials", type=int, default=10, help="trials per training task")
    p.add_argument("--sequence", default="0123456789", help="the writing session's characters")
    p.add_argument("--passes", type=int, default=2, help="passes of the writing session")
    p.add_argument("--no-session", action="store_true", help="skip the writing session")
    p.add_argument("--no-zero-shot", action="store_true", help="skip the zero-shot study")
    p.add_argument("--figure-char", default=None, help="zero-shot character to plot (default: the first test "
                                                       "character not trained on)")
    p.add_argument("--duration", type=float, default=None, help="writing time of every character [s]")
    p.add_argument("--delay-ms", type=float, default=None,
                   help="sensor delay [ms] (told to the learners; default: the --hardware profile's, else 0)")
    p.add_argument("--noise-std", type=float, default=None,
                   help="sensor noise on the angles [rad] (default: the --hardware profile's, else 0)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw (noise, jitter, drops)")
    p.add_argument("--hardware", default=None, help="hardware profile: ideal, desktop, harsh or a .toml file "
                                                    "(default: the ideal arm)")
    p.add_argument("--test-elbow", choices=("up", "down"), default=None,
                   help="write the test characters with this elbow (training keeps the default)")
    p.add_argument("--test-center", type=_point, default=None, metavar="X,Y",
                   help="write the test characters centred here [m] (training keeps the default)")
    p.add_argument("--curve", action="store_true",
                   help="also the generalization curve: zero-shot over the digits after training on the 8, "
                        "on 8+0+3, and on all but the test digit")
    p.add_argument("--out-dir", default="logs", metavar="DIR", help="parent folder of the run folder")
    p.add_argument("--memory-budget", type=float, default=None, metavar="MB",
                   help="refuse a study whose runs would need more memory (default: 4096 MB)")
    args = p.parse_args(argv)

    def body() -> int:
        train = list(CURRICULUM) if args.train == "curriculum" else _chars(args.train)
        tests = _chars(args.tests)
        if args.figure_char is not None and args.figure_char not in tests:
            raise ConfigError(f"--figure-char {args.figure_char!r} is not one of the test characters {''.join(tests)}")
        if args.no_zero_shot and args.no_session:
            raise ConfigError("nothing to do: --no-zero-shot and --no-session together")
        from fel_mj.arm.budget import Budget

        budget = Budget() if args.memory_budget is None else Budget(memory_mb=args.memory_budget)
        config = RunConfig(delay_ms=args.delay_ms, noise_std=args.noise_std, seed=args.seed,
                           hardware=args.hardware, budget=budget)
        # every study's options and size before the first of them runs (each also checks its own)
        for flag, v in (("--trials", args.trials), ("--passes", args.passes)):
            if v < 1:
                raise ConfigError(f"{flag} must be a positive integer, got {v}")
        if not args.no_session and not args.sequence:
            raise ConfigError("--sequence must name at least one character")
        if not (args.no_zero_shot and not args.curve):
            config.budget.check_trials(args.trials, "a training run (--trials)")
        if not args.no_session:
            config.budget.check_trials(args.passes * len(args.sequence), "the writing session (--passes x --sequence)")
        from fel_mj.runs import check_writable_dir

        check_writable_dir(args.out_dir)
        tasks = StudyTasks(config, args.duration)
        zs = ss = curve = None
        if not args.no_zero_shot:
            zs = zero_shot_study(args.learners, train=train, tests=tests, trials=args.trials, config=config,
                                 tasks=tasks, progress=lambda m: print(m, file=sys.stderr),
                                 test_elbow=args.test_elbow, test_center=args.test_center)
            print(format_zero_shot(zs))
        if args.curve:
            curve = generalization_curve(args.learners, tests="".join(c for c in tests if c.isdigit()) or
                                         "0123456789", trials=args.trials, config=config, tasks=tasks,
                                         progress=lambda m: print(m, file=sys.stderr))
            print(format_curve(curve))
        if not args.no_session:
            ss = writing_session(args.learners, sequence=args.sequence, passes=args.passes, config=config,
                                 tasks=tasks, progress=lambda m: print(m, file=sys.stderr))
            print(format_session(ss))
        run_dir = save_study(zs, ss, out_dir=args.out_dir, task="generalize", config=config, curve=curve)
        if zs is not None:
            names = zs["tests"]  # "<char>" or "<char>@<variant>" with --test-elbow / --test-center
            char = next((c for c in names if c.split("@")[0] == args.figure_char), None) if args.figure_char else \
                next((c for c in names if c.split("@")[0] not in train), names[0])
            fname = "zero_shot_" + char.split("@")[0] + ("_variant" if "@" in char else "") + ".png"
            fig = plot_zero_shot(tasks, char, [r["learner"] for r in zs["rows"]], run_dir / fname)
            print(f"figure: {fig}")
        print(f"run folder: {run_dir}")
        return EXIT_OK

    return guarded(p.prog, body)

