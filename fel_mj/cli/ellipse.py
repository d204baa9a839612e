"""Draw ellipses with the two-link arm, learning over trials (001 Section V-D, Fig. 8).

    fel-mj ellipse                            # 10 trials of MIMO-FEL, table, logs/<run>/
    fel-mj ellipse --axes 0.05,0.03 --rotation 30 --period 1.5 --loops 3
    fel-mj ellipse --compare
    fel-mj ellipse --loops 2 --compare --trials 40   # robustness of the learners, MIMO variants

A sinusoidal reference excites too few directions for the parameters to
converge (001 Theorem 1); the tracking error converges all the same.
Everything here is callable from Python: :func:`fel_mj.arm.draw_ellipse`.
"""

from __future__ import annotations

import math

from fel_mj.cli.common import pair, run_main, run_parser


def main(argv=None, prog: str = "fel-mj ellipse") -> int:
    import fel_mj.arm.references as refs
    from fel_mj.arm.api import ellipse_task, run_task

    parser = run_parser(__doc__.splitlines()[0], prog=prog)
    t = parser.add_argument_group("the ellipse")
    t.add_argument("--center", type=pair, default=None, metavar="X,Y",
                   help=f"centre relative to the shoulder [m] (default: {refs.CENTER[0]:g},{refs.CENTER[1]:g})")
    t.add_argument("--axes", type=pair, default=None, metavar="A,B",
                   help=f"semi-axes [m] (default: {refs.ELLIPSE_SEMI_AXES[0]:g},{refs.ELLIPSE_SEMI_AXES[1]:g})")
    t.add_argument("--rotation", type=float, default=None, help="rotation of the first axis from +x [deg] (default: 0)")
    t.add_argument("--period", type=float, default=None, help=f"time of one loop [s] (default: {refs.ELLIPSE_PERIOD:g})")
    t.add_argument("--loops", type=int, default=None, help="loops per trial (ellipse_reference's default)")
    t.add_argument("--elbow", choices=("down", "up"), default=None, help=f"elbow configuration (default: {refs.ELBOW})")

    def build(args, config):
        rot = None if args.rotation is None else math.radians(args.rotation)
        ref = ellipse_task(center=args.center, semi_axes=args.axes, rotation=rot, period=args.period,
                           loops=args.loops, elbow=args.elbow, config=config)

        def runner(config, listeners, progress):
            return [run_task(ref, task="ellipse", config=config, listeners=listeners, progress=progress)]

        return [ref], runner

    return run_main(parser, build, argv)
