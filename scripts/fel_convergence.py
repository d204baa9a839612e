#!/usr/bin/env python
"""When does the nonlinear MIMO-FEL converge? 000's SPR condition (MIMO) and the trial-domain iteration, on the arm.

    python scripts/fel_convergence.py                      # the ideal arm, the 8
    python scripts/fel_convergence.py --hardware desktop   # the same on the desktop profile

Prints, for the learner trained on the character: the smallest eigenvalue of He L0(jw) frozen
along the plan (000 Theorem 1 in MIMO form), the lifted condition and the spectral radius of the
plain trial-wise FEL law with the sensitivity measured on the arm, and the spectral radius of the
Gauss-Newton law through the learner's own loop model (fel_mj.arm.fel_convergence).
"""

import argparse
import json
import sys

from fel_mj.arm.api import RunConfig
from fel_mj.arm.fel_convergence import convergence_study, format_convergence
from fel_mj.cli.common import EXIT_OK, guarded


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="fel_convergence.py", description=__doc__.splitlines()[0])
    p.add_argument("--char", default="8", help="the training character (default: 8)")
    p.add_argument("--trials", type=int, default=10, help="trials of training (default: 10)")
    p.add_argument("--hardware", default=None, help="hardware profile (default: the ideal arm)")
    p.add_argument("--seed", type=int, default=0, help="seed of the profile's draws (default: 0)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON too")
    args = p.parse_args(argv)

    def body() -> int:
        cfg = RunConfig(controller="nl-mimo-fel", hardware=args.hardware, seed=args.seed)
        res = convergence_study(cfg, char=args.char, trials=args.trials)
        print(format_convergence(res))
        if args.json:
            print(json.dumps(res, indent=1, default=float))
        return EXIT_OK

    return guarded(p.prog, body)


if __name__ == "__main__":
    sys.exit(main())
