"""Steps per second of the native vector env (one mujoco.batch.Batch) against SyncVectorEnv, side by side.

    python examples/gym_vector_speed.py [--envs 1,8,32,128] [--steps 500] [--reps 5] [--frame-skip 1]

For each number of copies N, both vector envs of fel_mj/TwoLinkWrite-v0 (the digit 8) take the
same pre-drawn random actions for ``--steps`` vector steps, after a reset and a warm-up; the
repetitions interleave the two, and the table gives the median env-steps per second (N copies
x vector steps / wall time) and their ratio. Only the ratio carries over between machines.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium
import numpy as np

import fel_mj.gym  # noqa: F401  (registers fel_mj/TwoLinkWrite-v0)
from fel_mj.gym import ENV_ID


def _sizes(text: str) -> list[int]:
    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers of copies, got {text!r}") from None
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"expected positive numbers of copies, got {text!r}")
    return out


def _rate(env, actions) -> float:
    """Env-steps per second of ``len(actions)`` vector steps (after a reset)."""
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return actions.shape[0] * actions.shape[1] / (time.perf_counter() - t)


def measure(sizes, steps: int, reps: int, frame_skip: int) -> list[tuple[int, float, float]]:
    """[(N, native env-steps/s, SyncVectorEnv env-steps/s)], medians of ``reps`` interleaved runs."""
    rows = []
    for n in sizes:
        native = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", frame_skip=frame_skip)
        sync = gymnasium.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", frame_skip=frame_skip)
        lim = native.unwrapped.env.torque_limits
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 2)) * lim
        for env in (native, sync):  # warm-up: first calls, caches
            _rate(env, actions[:20])
        a, b = [], []
        for _ in range(reps):
            a.append(_rate(native, actions))
            b.append(_rate(sync, actions))
        rows.append((n, statistics.median(a), statistics.median(b)))
        native.close()
        sync.close()
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=_sizes, default=[1, 8, 32, 128], metavar="N,N,...", help="numbers of copies")
    p.add_argument("--steps", type=int, default=500, help="vector steps per timed run")
    p.add_argument("--reps", type=int, default=5, help="interleaved repetitions (median)")
    p.add_argument("--frame-skip", type=int, default=1, help="physics steps per env step")
    a = p.parse_args(argv)
    if a.steps < 1 or a.reps < 1 or a.frame_skip < 1:
        print("error: --steps, --reps and --frame-skip must be positive", file=sys.stderr)
        return 2
    rows = measure(a.envs, a.steps, a.reps, a.frame_skip)
    print(f"fel_mj/TwoLinkWrite-v0 (digit 8), frame_skip {a.frame_skip}, {a.steps} vector steps, "
          f"median of {a.reps} interleaved runs")
    print("| copies N | native (mujoco.batch.Batch) env-steps/s | SyncVectorEnv env-steps/s | native / sync |")
    print("|---|---|---|---|")
    for n, x, y in rows:
        print(f"| {n} | {x:.3g} | {y:.3g} | {x / y:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
