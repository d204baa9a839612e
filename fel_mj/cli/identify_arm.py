"""Identify the arm by FEL frequency response around a posture (001 Section IV) and compare with MuJoCo.

    fel-mj identify-arm                                  # default posture and band, table + figure
    fel-mj identify-arm --posture 0.3,1.8 --frequencies 1,3,9,27 --figure arm_bode.png

Prints the runs, the error against mujoco.mjd_transitionFD per channel, and 000's SPR test of
K_fb on the identified model and on the linearization; writes 2x2 Bode plots (magnitude and
phase). Everything is callable from Python: :func:`fel_mj.arm.identify.arm_study`.
"""

from __future__ import annotations

import argparse
import sys

from fel_mj.cli.common import HelpFormatter, Parser


def _floats(n: int | None):
    def parse(text: str):
        try:
            v = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
        if n is not None and len(v) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return v
    return parse


def main(argv=None, prog: str = "fel-mj identify-arm") -> int:
    from fel_mj.arm import identify as ai

    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("--posture", type=_floats(2), default=list(ai.DEFAULT_POSTURE), metavar="Q1,Q2",
                   help="joint angles [rad]")
    p.add_argument("--frequencies", type=_floats(None), default=list(ai.DEFAULT_FREQUENCIES), metavar="W1,W2,...",
                   help="test frequencies [rad/s]")
    p.add_argument("--amplitude", type=float, default=0.02, help="sinusoid amplitude [rad]")
    p.add_argument("--periods", type=int, default=40, help="periods per run (at least 10 s)")
    p.add_argument("--rate", type=float, default=3.0, help="normalized learning rate c")
    p.add_argument("--figure", default="arm_identification.png", metavar="PNG", help="Bode figure")
    args = p.parse_args(argv)
    from fel_mj.errors import FelError
    try:
        if args.periods < 1:
            raise ValueError(f"--periods must be a positive integer, got {args.periods}")
        res = ai.arm_study(posture=args.posture, frequencies=args.frequencies, amplitude=args.amplitude,
                           periods=args.periods, rate=args.rate)
    except (FelError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(ai.format_study(res))
    try:
        ai.bode_figure(res["ident"], res["lin"], args.figure)
    except OSError as exc:
        print(f"{prog}: error: --figure {args.figure}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"figure: {args.figure}")
    return 0

