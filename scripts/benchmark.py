#!/usr/bin/env python
"""Speed of the closed loop, as ratios measured side by side in one run.

    python scripts/benchmark.py                 # 5 interleaved repetitions on the default 8
    python scripts/benchmark.py --reps 9 --no-mcap

Rows: a raw ``mj_step`` loop (no controller), then one write trial of each
controller through the real trial loop (sensors, controller.step, apply,
mj_step, per-segment metrics and TrialData), then a 3-trial MIMO-FEL run with
and without the MCAP writer. The cases run interleaved (A B C ... A B C ...)
and the table reports medians, as x-real-time at the model's 1 kHz and as
time per step relative to the raw loop. Wall-clock numbers on a shared
machine move; the ratios measured in one run are what to compare.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time

import mujoco

from fel_mj.arm.api import RunConfig
from fel_mj.arm.controllers import make_controller
from fel_mj.arm.loop import SensorOptions, Sensors, run_segment, run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.arm.references import character_reference


def _raw(arm: ArmModel, n: int) -> float:
    m, d = arm.model, arm.data
    arm.reset((0.3, 1.5))
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return time.perf_counter() - t


def _trial(arm: ArmModel, kind: str, ref, ctrl_cache: dict) -> float:
    ctrl = ctrl_cache.setdefault(kind, make_controller(kind, arm=arm))
    ctrl.reset(ref.dt)
    arm.reset(ref.q[0], ref.qd[0])
    sens = Sensors(SensorOptions(), ref.dt, None)
    sens.start(ref.q[0], ref.qd[0])
    t = time.perf_counter()
    run_segment(arm, ctrl, ref, sens, index=0, phase="write", t0=0.0, learn=kind in ("mimo-fel", "regressor-fel"))
    return time.perf_counter() - t


def _run(arm: ArmModel, ref, mcap: bool, tmp: str, i: int) -> float:
    listeners = []
    info = None
    if mcap:
        from fel_mj.record.mcap_writer import McapRunWriter
        from fel_mj.arm.types import RunInfo

        listeners = [McapRunWriter(f"{tmp}/bench-{i}.mcap")]
        info = RunInfo(run_dir=tmp, task="bench", controller="mimo-fel", config=RunConfig().resolved(),
                       model_xml_path=str(arm.xml_path), joint_names=tuple(arm.joint_names),
                       link_lengths=tuple(arm.link_lengths), dt=ref.dt, seed=None, version="bench",
                       git_commit=None)
    ctrl = make_controller("mimo-fel", arm=arm)
    t = time.perf_counter()
    run_trials(arm, ctrl, ref, trials=3, listeners=listeners, info=info)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=5, help="interleaved repetitions (median reported)")
    p.add_argument("--char", default="8")
    p.add_argument("--no-mcap", action="store_true", help="skip the logging on/off rows")
    args = p.parse_args(argv)
    if args.reps < 1:
        print("benchmark.py: error: --reps must be >= 1", file=sys.stderr)
        return 2
    arm = ArmModel()
    ref = character_reference(args.char)
    n = ref.n_steps
    kinds = ("pd", "mimo-fel", "regressor-fel", "oracle")
    times: dict[str, list[float]] = {k: [] for k in ("raw mj_step", *kinds)}
    cache: dict = {}
    runs: dict[str, list[float]] = {"mcap off": [], "mcap on": []}
    ret_steps = 0
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.reps):
            times["raw mj_step"].append(_raw(arm, n))
            for k in kinds:
                times[k].append(_trial(arm, k, ref, cache))
            if not args.no_mcap:
                for mode in ("mcap off", "mcap on"):
                    runs[mode].append(_run(arm, ref, mode == "mcap on", tmp, rep))
    dt = ref.dt
    raw = statistics.median(times["raw mj_step"]) / n
    print(f"{ref.name}: {n} steps of {dt * 1e3:g} ms, median of {args.reps} interleaved repetitions")
    print(f"{'loop':>16} {'us/step':>9} {'x real time':>12} {'vs raw':>8}")
    for k, v in times.items():
        per = statistics.median(v) / n
        print(f"{k:>16} {per * 1e6:9.2f} {dt / per:12.1f} {per / raw:8.2f}")
    if not args.no_mcap:
        ret_steps = int(round(RunConfig().return_duration / dt)) + 1
        steps = 3 * n + 2 * ret_steps
        off = statistics.median(runs["mcap off"])
        on = statistics.median(runs["mcap on"])
        print(f"3-trial mimo-fel run ({steps} steps incl. returns):")
        print(f"{'mcap off':>16} {off / steps * 1e6:9.2f} {dt * steps / off:12.1f}")
        print(f"{'mcap on':>16} {on / steps * 1e6:9.2f} {dt * steps / on:12.1f}   logging costs {100 * (on / off - 1):+.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
