"""The ``fel-mj`` command (also ``python -m fel_mj``): one entry point, a subcommand per job.

    fel-mj write 8                  # the arm writes an 8, learning over 10 trials
    fel-mj ellipse --compare        # every learner on an ellipse
    fel-mj replay logs/<run>/run.mcap --save-rrd run.rrd
    fel-mj recover logs/<run>/run.mcap
    fel-mj reproduce all            # the three papers' simulations and claims
    fel-mj --version

``scripts/*.py`` are thin wrappers over these, so ``python scripts/write_char.py 8`` is
``fel-mj write 8``. This room sits above the others (it imports fel_mj.arm, .record, .lti);
nothing imports it.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

# The control loop's matrices are tiny: BLAS worker threads only compete with it for the
# cores (measured with scripts/benchmark.py: regressor-FEL 17.7 -> 9.4 us per step with one
# thread). Set before numpy loads (every command imports this package first); export
# OPENBLAS_NUM_THREADS to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__all__ = ["COMMANDS", "main"]

#: Subcommand -> (module under fel_mj.cli, one line of help).
COMMANDS: dict[str, tuple[str, str]] = {
    "write": ("write", "write characters with the arm, learning over trials"),
    "ellipse": ("ellipse", "draw ellipses with the arm, learning over trials"),
    "replay": ("replay", "replay a run's MCAP log in Rerun with the prepared views"),
    "recover": ("recover", "recover the complete chunks of a truncated MCAP log"),
    "reproduce": ("reproduce", "reproduce the papers' simulations and check their claims"),
    "generalize": ("generalize", "learn on some characters, freeze, write others (zero-shot table)"),
    "sweep": ("sweep", "run a grid of arm-runs (alpha x delay x ...) on the batched engine or a cluster"),
    "bench": ("bench", "speed of the loop, as ratios measured side by side"),
    "identify-arm": ("identify_arm", "identify the arm by FEL frequency response (001 Section IV)"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {k: v for k, v in COMMANDS.items() if importlib.util.find_spec(f"fel_mj.cli.{v[0]}") is not None}


def _usage() -> str:
    lines = ["usage: fel-mj [--version] COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<13} {text}" for name, (_mod, text) in _available().items()]
    lines += ["", "fel-mj COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``fel-mj COMMAND ARGS...``; returns the exit status (2 for an unknown command)."""
    from fel_mj import __version__

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0 if args else 2
    if args[0] in ("-V", "--version"):
        print(f"fel-mj {__version__}")
        return 0
    name, rest = args[0], args[1:]
    commands = _available()
    if name not in commands:
        print(f"fel-mj: error: unknown command {name!r}; expected one of {', '.join(commands)}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"fel_mj.cli.{commands[name][0]}")
    return int(module.main(rest, prog=f"fel-mj {name}") or 0)
