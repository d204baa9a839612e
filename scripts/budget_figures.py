#!/usr/bin/env python
"""The figures behind fel_mj.arm.budget's per-trial and per-arm-step constants, measured with tracemalloc.

    python scripts/budget_figures.py                 # pd, mimo-fel, ilc per trial; run_batch per arm-step

Per trial: the growth of a run's peak traced memory from 10 to 60 trials of the default 8 (no listeners),
divided by 50. Per arm-step: the growth of run_batch's peak from 16 to 64 MIMO-FEL arms (one trial of the 8),
divided by 48 arms and the trial's steps. Compare with MEMORY_PER_TRIAL and MEMORY_PER_ARM_STEP.
"""

import sys
import tempfile
import tracemalloc


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def per_trial(controller: str, out_dir: str) -> float:
    from fel_mj.arm.api import RunConfig, character_task, run_task

    def run(n):
        cfg = RunConfig(controller=controller, trials=n, baselines=False, out_dir=out_dir)
        ref = character_task("8", config=cfg)
        return _peak(lambda: run_task(ref, task="budget", config=cfg, listeners=None))

    run(2)  # warm-up: imports and caches
    return (run(60) - run(10)) / 50


def per_arm_step() -> float:
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.batch import run_batch
    from fel_mj.arm.references import character_reference

    ref = character_reference("8")

    def run(n):
        cfgs = [RunConfig(controller="mimo-fel", trials=1, seed=j) for j in range(n)]
        return _peak(lambda: run_batch(ref, cfgs, nthread=1))

    run(2)
    return (run(64) - run(16)) / 48 / ref.n_steps


def main() -> int:
    from fel_mj.arm.budget import MEMORY_PER_ARM_STEP, MEMORY_PER_TRIAL

    with tempfile.TemporaryDirectory() as tmp:
        for c in ("pd", "mimo-fel", "ilc"):
            print(f"{c:>10}: {per_trial(c, tmp):8.0f} B per trial   (MEMORY_PER_TRIAL = {MEMORY_PER_TRIAL})")
    print(f"{'run_batch':>10}: {per_arm_step():8.0f} B per arm-step (MEMORY_PER_ARM_STEP = {MEMORY_PER_ARM_STEP})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
