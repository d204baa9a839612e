#!/usr/bin/env python
"""The learners on real sensors: issue 14's target table, measured through the generalization study.

    python scripts/learner_targets.py                                  # nl-mimo-fel, every case
    python scripts/learner_targets.py --learner direct-inverse --learner "nl-mimo-fel basis=rff"
    python scripts/learner_targets.py --cases ideal,desktop --json out.json

For each case (a sensor or hardware profile, and seeds), each learner learns the 8 for 10 trials and
is frozen (fel_mj.arm.generalize.zero_shot_study, which runs the full RunConfig: hardware profile,
noise, seed, supervisor), then writes every other digit once; a second learner learns 8, 0 and 3 the
same way. Printed per case: the trained 8 (last learning trial), the zero-shot max over the digits
it did not learn, from the 8 alone and after 8 + 0 + 3 (% of each digit's PD RMS pen error), and the
parameter convergence |theta_20 - theta_10| / |theta_20| on the 8. The cases:

- ideal: MuJoCo's exact angles and velocities;
- noise-3e-4: 3e-4 rad of white angle noise (and 3e-3 rad/s on the velocity), seeds 0, 1, 2;
- encoder: the desktop's encoder (204,800 counts per joint turn) and velocity estimate, nothing else;
- desktop, harsh: the hardware presets (fel_mj.arm.hardware.PRESETS), seed 0.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from fel_mj.arm.api import RunConfig
from fel_mj.arm.generalize import StudyTasks, zero_shot_study
from fel_mj.arm.hardware import HardwareProfile
from fel_mj.cli.common import EXIT_OK, guarded

ENCODER_ONLY = HardwareProfile(name="desktop-encoder", encoder_counts=4096, gear_ratio=50.0, velocity_filter_hz=250.0)

#: case -> [(label, RunConfig keyword arguments)]
CASES = {
    "ideal": [("ideal", {})],
    "noise-3e-4": [(f"noise 3e-4 rad, seed {s}", {"noise_std": 3e-4, "seed": s}) for s in (0, 1, 2)],
    "encoder": [("desktop encoder + velocity estimate", {"hardware": ENCODER_ONLY, "seed": 0})],
    "desktop": [("desktop", {"hardware": "desktop", "seed": 0})],
    "harsh": [("harsh", {"hardware": "harsh", "seed": 0})],
}
DIGITS = tuple("0123456789")


def measure(learner: str, kw: dict, trials: int = 10) -> dict:
    cfg = RunConfig(**kw)
    tasks = StudyTasks(cfg)
    one = zero_shot_study((learner,), train=("8",), tests=DIGITS, trials=trials, config=cfg, tasks=tasks)
    three = zero_shot_study((learner,), train=("8", "0", "3"), tests=DIGITS, trials=trials, config=cfg, tasks=tasks)
    r1, r3 = one["rows"][0], three["rows"][0]
    out = {"trained_8": r1["trained"]["8"], "frozen_8": r1["trained_frozen"]["8"],
           "zero_shot_max_8": r1["zero_shot_max_digits"], "zero_shot_mean_8": r1["zero_shot_mean_digits"],
           "zero_shot_max_803": r3["zero_shot_max_digits"], "zero_shot_mean_803": r3["zero_shot_mean_digits"],
           "diverged": {**r1["diverged"], **r3["diverged"]}}
    # parameter convergence on the 8: 10 trials, then 10 more
    from fel_mj.arm.api import build_learner
    from fel_mj.arm.learners.base import parse_learner_entry

    name, opts = parse_learner_entry(learner)
    lr = build_learner(cfg, tasks.arm, spec=name, options=opts)
    if "theta" in lr.param_shapes():
        tasks.run(lr, "8", trials=trials, learn=True)
        t10 = lr.params()["theta"][0].copy()
        tasks.run(lr, "8", trials=trials, learn=True)
        t20 = lr.params()["theta"][0]
        out["convergence"] = float(np.linalg.norm(t20 - t10) / np.linalg.norm(t20))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="learner_targets.py", description=__doc__.splitlines()[0])
    p.add_argument("--learner", action="append", default=None,
                   help="a learner with options, e.g. 'nl-mimo-fel basis=rff' (repeatable; default nl-mimo-fel)")
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    p.add_argument("--trials", type=int, default=10, help="trials per training character (default: 10)")
    p.add_argument("--json", default=None, help="also write the results to this JSON file (must not exist)")
    args = p.parse_args(argv)

    def body() -> int:
        import pathlib

        from fel_mj.errors import ConfigError

        cases = [c for c in args.cases.split(",") if c]
        bad = [c for c in cases if c not in CASES]
        if bad:
            raise ConfigError(f"unknown case {', '.join(bad)}; accepted: {', '.join(CASES)}")
        if args.json and pathlib.Path(args.json).exists():
            raise ConfigError(f"--json {args.json} exists: choose another file")
        learners = args.learner or ["nl-mimo-fel"]
        results = {}
        head = (f"{'learner':<34}{'case':<38}{'trained 8':>10}{'zs max (8)':>12}{'zs max (8+0+3)':>16}"
                f"{'|dtheta|/|theta|':>18}")
        print(head)
        print("-" * len(head))
        for lname in learners:
            for case in cases:
                for label, kw in CASES[case]:
                    r = measure(lname, kw, args.trials)
                    results[f"{lname} | {label}"] = r
                    conv = f"{100 * r['convergence']:.2f} %" if "convergence" in r else "-"
                    print(f"{lname:<34}{label:<38}{r['trained_8']:>10.2f}{r['zero_shot_max_8']:>12.2f}"
                          f"{r['zero_shot_max_803']:>16.2f}{conv:>18}", flush=True)
        if args.json:
            from fel_mj.runs import write_json_atomic

            write_json_atomic(pathlib.Path(args.json), {k: {kk: (vv if not isinstance(vv, float) or np.isfinite(vv)
                                                                 else None) for kk, vv in v.items()}
                                                        for k, v in results.items()})
        return EXIT_OK

    return guarded(p.prog, body)


if __name__ == "__main__":
    sys.exit(main())
