#!/usr/bin/env python
"""The learners on the hardware profiles (issue 9 targets), and what the new loop paths cost.

    python scripts/hardware_study.py table                 # PD and the learners, 10 trials of the 8, desktop
    python scripts/hardware_study.py table --hardware harsh
    python scripts/hardware_study.py drift                 # slow: 200 trials with noise, robust vs plain
    python scripts/hardware_study.py speed                 # CPU time per step of the loop paths, side by side

Exit status: 0 done, 1 a target missed (``table`` on desktop: regressor FEL <= 3 % of PD;
``drift``: |Theta| drifts < 1 % between trials 100 and 200 with robust adaptation), 2 bad input.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # tiny matrices: BLAS threads only compete (benchmark.py)

import argparse
import json
import statistics
import sys
import time

from fel_mj.errors import FelValueError


def _table(args) -> int:
    from fel_mj.arm.hardware_study import profile_table
    from fel_mj.arm.references import character_reference

    ref = character_reference(args.char)
    rows = profile_table(ref, args.hardware, trials=args.trials, seed=args.seed)
    print(f"digit {args.char}, hardware {args.hardware}, {args.trials} trials, seed {args.seed}")
    print(f"{'learner':42s} {'first [mm]':>10s} {'last [mm]':>10s} {'% of PD':>8s} {'best %':>8s}")
    for r in rows:
        print(f"{r['label']:42s} {r['first_mm']:10.4f} {r['last_mm']:10.4f} {r['last_pct_of_pd']:8.2f} "
              f"{r['best_pct_of_pd']:8.2f}")
    if args.json:
        print(json.dumps(rows))
    if args.hardware == "desktop":
        ok = rows[1]["last_pct_of_pd"] <= 3.0
        print(f"target: regressor FEL <= 3 % of PD after {args.trials} trials: "
              f"{rows[1]['last_pct_of_pd']:.2f} % {'met' if ok else 'MISSED'}")
        return 0 if ok else 1
    return 0


def _drift(args) -> int:
    from fel_mj.arm.hardware import load_profile
    from fel_mj.arm.hardware_study import drift_study
    from fel_mj.arm.references import character_reference

    ref = character_reference(args.char)
    profile = load_profile(args.hardware)
    profile = profile.replace(name=f"{profile.name}+noise", noise_std=args.noise)
    robust = {"sigma": args.sigma, "dead_zone": args.dead_zone, "freeze_on_saturation": True}
    if args.robust is not None:
        try:
            robust = json.loads(args.robust)
        except json.JSONDecodeError as exc:
            raise FelValueError(f"--robust must be a JSON object of RobustAdaptation fields, got {args.robust!r} "
                                f"({exc.msg})") from None
    from fel_mj.lti.laws import RobustAdaptation
    RobustAdaptation.from_option(robust)  # checked before anything runs
    options = {"coulomb": True, "friction_v0": 0.002}
    status = 0
    print(f"digit {args.char}, hardware {profile.name} (angle noise {args.noise:g} rad), regressor FEL "
          f"{options}, {args.trials} trials, returns {args.return_duration:g} s, seed {args.seed}")
    runs = [("robust " + json.dumps(robust), robust)] + ([("plain law", None)] if args.plain else [])
    for label, rob in runs:
        r = drift_study(ref, profile, options=options, robust=rob, trials=args.trials,
                        marks=(args.trials // 2, args.trials), seed=args.seed, return_duration=args.return_duration)
        a, b = r["marks"]
        print(f"{label}: |Theta| {r['norm_a']:.6g} (trial {a}) -> {r['norm_b']:.6g} (trial {b}): drift "
              f"{r['drift_pct']:.3f} % (trial-to-trial spread over {a}-{b}: {r['window_std_pct']:.3f} %), "
              f"vector change {r['change_pct']:.3f} %; RMS pen error trial {a} "
              f"{r['rms_mm'][a - 1]:.4f} mm, trial {b} {r['rms_mm'][b - 1]:.4f} mm; {r['wall_s']:.0f} s")
        if rob is not None and not r["drift_pct"] < 1.0:
            status = 1
    print(f"target: with noise and robust adaptation |Theta| drifts < 1 %: {'met' if status == 0 else 'MISSED'}")
    return status


def _speed(args) -> int:
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials
    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference
    from fel_mj.arm.supervisor import Supervisor

    arm = ArmModel()
    ref = character_reference("8")
    cases = {
        "hardware=None, supervisor off": dict(hardware=None, supervisor=Supervisor.off()),
        "hardware=None, supervisor on (default)": dict(hardware=None),
        "hardware='ideal', supervisor on": dict(hardware="ideal"),
        "hardware='desktop' (the engine, one arm)": dict(hardware="desktop"),
    }
    kinds = ("pd", "regressor-fel")
    res: dict = {(k, c): [] for k in kinds for c in cases}
    steps = 2 * ref.n_steps + 301
    order = [(kind, name) for kind in kinds for name in cases]
    for rep in range(args.reps):  # interleaved, the order rotated each repetition (no position bias)
        r = rep % len(order)
        for kind, name in order[r:] + order[:r]:
            L = make_learner(kind, sensor_delay=0.002 if "desktop" in name else 0.0)
            t = time.process_time()
            run_trials(arm, L, ref, trials=2, return_duration=0.3, rng=0, **cases[name])
            res[(kind, name)].append((time.process_time() - t) / steps * 1e6)
    print(f"CPU time per control step, median of {args.reps} interleaved repetitions in rotated order "
          f"(2 trials of the 8 + a return)")
    for kind in kinds:
        base = statistics.median(res[(kind, next(iter(cases)))])
        for name in cases:
            m = statistics.median(res[(kind, name)])
            print(f"  {kind:14s} {name:40s} {m:7.2f} us/step   x{m / base:.3f}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table", help="PD and the learners on a hardware profile")
    t.add_argument("--hardware", default="desktop", help="ideal | desktop | harsh | FILE.toml")
    t.add_argument("--char", default="8")
    t.add_argument("--trials", type=int, default=10)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--json", action="store_true", help="also print the rows as JSON")
    d = sub.add_parser("drift", help="slow: the parameter drift over many trials with noise")
    d.add_argument("--hardware", default="desktop")
    d.add_argument("--char", default="8")
    d.add_argument("--trials", type=int, default=200)
    d.add_argument("--noise", type=float, default=5e-5, help="angle noise std before the encoder [rad]")
    d.add_argument("--sigma", type=float, default=0.01, help="sigma-modification [1/s]")
    d.add_argument("--dead-zone", type=float, default=1e-3, help="dead zone on |u_fb| [N m]")
    d.add_argument("--robust", default=None,
                   help='the robust option as JSON, replacing --sigma/--dead-zone, e.g. \'{"e_modification": 0.5}\'')
    d.add_argument("--plain", action=argparse.BooleanOptionalAction, default=True,
                   help="also run the plain law for comparison (default: yes)")
    d.add_argument("--return-duration", type=float, default=0.3)
    d.add_argument("--seed", type=int, default=0)
    s = sub.add_parser("speed", help="CPU time per step of the loop paths")
    s.add_argument("--reps", type=int, default=7)
    args = p.parse_args(argv)
    try:
        low = {"table": 1, "drift": 2}.get(args.cmd)
        if low is not None and args.trials < low:
            raise FelValueError(f"--trials must be an integer >= {low}, got {args.trials}")
        return {"table": _table, "drift": _drift, "speed": _speed}[args.cmd](args)
    except FelValueError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
