#!/usr/bin/env python
"""Draw ellipses with the two-link arm, learning over trials (001 Section V-D, Fig. 8).

    python scripts/ellipse.py                            # 10 trials of MIMO-FEL, table, logs/<run>/
    python scripts/ellipse.py --axes 0.05,0.03 --rotation 30 --period 1.5 --loops 3
    python scripts/ellipse.py --compare
    python scripts/ellipse.py --loops 2 --compare --trials 40   # robustness of the learners, MIMO variants

A sinusoidal reference excites too few directions for the parameters to
converge (001 Theorem 1); the tracking error converges all the same.
Everything here is callable from Python: :func:`fel_mj.arm.draw_ellipse`.
"""

from __future__ import annotations

import os

# The control loop's matrices are tiny: BLAS worker threads only compete with it for the
# cores (measured with scripts/benchmark.py: regressor-FEL 17.7 -> 9.4 us per step with one
# thread). Set before numpy loads; export OPENBLAS_NUM_THREADS to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import math
import sys

import fel_mj.arm.references as refs
from fel_mj.arm.api import cli_main, cli_parser, ellipse_task, pair, run_task


def main(argv=None) -> int:
    parser = cli_parser(__doc__.splitlines()[0], prog="ellipse.py")
    t = parser.add_argument_group("the ellipse")
    t.add_argument("--center", type=pair, default=None, metavar="X,Y",
                   help=f"centre relative to the shoulder [m] (default {refs.CENTER[0]:g},{refs.CENTER[1]:g})")
    t.add_argument("--axes", type=pair, default=None, metavar="A,B",
                   help=f"semi-axes [m] (default {refs.ELLIPSE_SEMI_AXES[0]:g},{refs.ELLIPSE_SEMI_AXES[1]:g})")
    t.add_argument("--rotation", type=float, default=None, help="rotation of the first axis from +x [deg] (default 0)")
    t.add_argument("--period", type=float, default=None, help=f"time of one loop [s] (default {refs.ELLIPSE_PERIOD:g})")
    t.add_argument("--loops", type=int, default=None, help="loops per trial (ellipse_reference's default)")
    t.add_argument("--elbow", choices=("down", "up"), default=None, help=f"elbow configuration (default {refs.ELBOW})")
    try:
        import fel_mj.record.cli as recording
    except ImportError as exc:
        print(f"ellipse.py: error: the recorders cannot be imported ({exc})", file=sys.stderr)
        return 2

    def build(args, config):
        rot = None if args.rotation is None else math.radians(args.rotation)
        ref = ellipse_task(center=args.center, semi_axes=args.axes, rotation=rot, period=args.period,
                           loops=args.loops, elbow=args.elbow, config=config)

        def runner(config, listeners, progress):
            return [run_task(ref, task="ellipse", config=config, listeners=listeners, progress=progress)]

        return [ref], runner

    return cli_main(parser, build, recording, argv)


if __name__ == "__main__":
    sys.exit(main())
