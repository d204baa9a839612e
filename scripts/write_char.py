#!/usr/bin/env python
"""Write one-stroke characters with the two-link arm, learning over trials (001 Fig. 3).

    python scripts/write_char.py 8                      # 10 trials of MIMO-FEL, table, logs/<run>/
    python scripts/write_char.py 0 8 --controller regressor-fel --trials 5   # one run per character
    python scripts/write_char.py 8 --compare            # every controller, the target table
    python scripts/write_char.py 8 --mimo-variant 001   # 001 eqs. (4), (6), (7) as printed
    python scripts/write_char.py 8 --delay-ms 10        # a sensor delay: the default alpha is lowered for it
    python scripts/write_char.py 8 --save-params p.npz; python scripts/write_char.py 8 --load-params p.npz --freeze

Everything here is callable from Python: :func:`fel_mj.arm.write_character`.
"""

from __future__ import annotations

import os

# The control loop's matrices are tiny: BLAS worker threads only compete with it for the
# cores (measured with scripts/benchmark.py: regressor-FEL 17.7 -> 9.4 us per step with one
# thread). Set before numpy loads; export OPENBLAS_NUM_THREADS to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys

import fel_mj.arm.references as refs
from fel_mj.arm.api import character_task, cli_main, cli_parser, pair, write_character


def main(argv=None) -> int:
    parser = cli_parser(__doc__.splitlines()[0], prog="write_char.py")
    t = parser.add_argument_group("the characters")
    t.add_argument("chars", nargs="+", metavar="CHAR", help="one or more characters, e.g. 0 8")
    t.add_argument("--height", type=float, default=None, help=f"cap height [m] (default {refs.HEIGHT:g})")
    t.add_argument("--duration", type=float, default=None,
                   help=f"writing time of one character [s] (default {refs.CHAR_DURATION:g})")
    t.add_argument("--center", type=pair, default=None, metavar="X,Y",
                   help="centre of the character relative to the shoulder [m] "
                        f"(default {refs.CENTER[0]:g},{refs.CENTER[1]:g}; write --center=-0.05,0.3 for x < 0)")
    t.add_argument("--elbow", choices=("down", "up"), default=None, help=f"elbow configuration (default {refs.ELBOW})")
    try:
        import fel_mj.record.cli as recording
    except ImportError as exc:
        print(f"write_char.py: error: the recorders cannot be imported ({exc})", file=sys.stderr)
        return 2

    def build(args, config):
        chars = [c for arg in args.chars for c in (arg if len(arg) > 1 and arg.isdigit() else [arg])]
        refs = [character_task(c, height=args.height, center=args.center, duration=args.duration,
                               elbow=args.elbow, config=config) for c in chars]

        def runner(config, listeners, progress):
            # write_character names one parameter / summary file per character (p.npz -> p-8.npz)
            return write_character(chars, height=args.height, center=args.center, duration=args.duration,
                                   elbow=args.elbow, config=config, listeners=listeners, progress=progress)

        return refs, runner

    return cli_main(parser, build, recording, argv)


if __name__ == "__main__":
    sys.exit(main())
