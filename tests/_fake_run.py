"""Synthetic runs for the recording tests: realistic TrialData without physics.

``make_info(run_dir)`` and ``make_segments(n_trials, n_steps, rng)`` give a
RunInfo and alternating write/return TrialData segments of a two-link arm
(links 0.25 m and 0.22 m) tracing a digit-like loop, with a feedback share that
falls trial by trial as a learned feedforward takes over.

Run as a script it plays a run into an McapRunWriter (the SIGKILL / SIGTERM
tests)::

    python tests/_fake_run.py RUN_DIR --trials 3 --steps 2000 [--hang-after K]

printing ``SEGMENT k`` after each segment is flushed and, with
``--hang-after K``, ``HANGING`` after K segments, then waiting (as if segment K
were under way) for the test to kill it. SIGTERM becomes an
exception, as in the project's run scripts.

``real_run(out_dir)`` is the other kind: a short run of the real arm
(:func:`fel_mj.arm.write_character`, MuJoCo physics) into an McapRunWriter.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

import numpy as np

from fel_mj.arm.types import RunInfo, RunSummary, TrialData, TrialMetrics

L1, L2 = 0.25, 0.22
DT = 0.001

#: A small two-link arm with the project's names (joints shoulder/elbow, bodies
#: upper_arm/forearm, site pen): the tests need no model file of another helper.
MJCF = """<mujoco model="fake_twolink">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001"/>
  <default><geom contype="0" conaffinity="0"/><joint type="hinge" axis="0 0 1"/></default>
  <worldbody>
    <geom name="base" type="cylinder" pos="0 0 -0.005" size="0.035 0.03" rgba="0.2 0.2 0.25 1"/>
    <body name="upper_arm" pos="0 0 0.04">
      <joint name="shoulder" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.012" mass="0.5"/>
      <body name="forearm" pos="0.25 0 0">
        <joint name="elbow" range="-2.97 2.97" damping="0.03"/>
        <geom type="capsule" fromto="0 0 0 0.22 0 0" size="0.01" mass="0.25"/>
        <site name="pen" pos="0.22 0 -0.032" size="0.004"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" ctrlrange="-3 3"/>
    <motor name="elbow_motor" joint="elbow" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
"""


def write_model(folder: str) -> str:
    path = os.path.join(folder, "fake_twolink.xml")
    if not os.path.exists(path):
        with open(path, "w") as f:
            f.write(MJCF)
    return path


def make_info(run_dir: str, model_xml_path: str | None = None, seed: int | None = 7) -> RunInfo:
    model = model_xml_path or write_model(run_dir)
    return RunInfo(run_dir=run_dir, task="digit-8", controller="mimo-fel",
                   config={"task": "digit-8", "alpha": 2.5, "trials": 3, "kp": [40.0, 20.0],
                           "nested": {"dt": DT, "seed": seed}},
                   model_xml_path=model, joint_names=("shoulder", "elbow"), link_lengths=(L1, L2),
                   dt=DT, seed=seed, version="0.1.0", git_commit="abc1234")


def real_run(out_dir, *, seed: int | None = 3, noise_std: float = 1e-4, trials: int = 2,
             view_rate_hz: float | None = None):
    """A short real run (digit 8, MIMO-FEL, sensor noise, no baselines) logged by an McapRunWriter.

    Returns
    -------
    pathlib.Path
        Its ``run.mcap``.
    """
    from fel_mj.arm import write_character
    from fel_mj.arm.api import RunConfig
    from fel_mj.record.mcap_writer import McapRunWriter

    res = write_character("8", config=RunConfig(trials=trials, out_dir=str(out_dir), baselines=False, seed=seed,
                                                noise_std=noise_std),
                          listeners=lambda d: [McapRunWriter(d / "run.mcap", **({} if view_rate_hz is None else {"view_rate_hz": view_rate_hz}))])
    return res[0].run_dir / "run.mcap"


def _fk(q: np.ndarray) -> np.ndarray:
    x = L1 * np.cos(q[:, 0]) + L2 * np.cos(q[:, 0] + q[:, 1])
    y = L1 * np.sin(q[:, 0]) + L2 * np.sin(q[:, 0] + q[:, 1])
    return np.stack([x, y], axis=1)


def make_segment(index: int, phase: str, t0: float, n_steps: int, rng: np.random.Generator) -> TrialData:
    t = t0 + DT * np.arange(n_steps)
    s = (t - t0) / (DT * n_steps)
    q_ref = np.stack([0.9 + 0.25 * np.sin(2 * np.pi * s), 1.3 + 0.3 * np.sin(4 * np.pi * s)], axis=1)
    if phase == "return":
        q_ref = q_ref * 0.0 + np.array([0.9, 1.3])
    qd_ref = np.gradient(q_ref, DT, axis=0)
    learn = 1.0 / (1.0 + index)  # the tracking error shrinks as the feedforward learns
    q = q_ref + learn * 0.02 * np.sin(2 * np.pi * 3 * s)[:, None] + 1e-4 * rng.standard_normal((n_steps, 2))
    qd = np.gradient(q, DT, axis=0)
    e = q_ref - q
    tau_fb = np.array([40.0, 20.0]) * e
    tau_ff = (1 - learn) * np.stack([0.4 * np.cos(2 * np.pi * s), 0.15 * np.cos(4 * np.pi * s)], axis=1)
    tau = np.clip(tau_ff + tau_fb, [-3, -1.5], [3, 1.5])
    pen, pen_ref = _fk(q), _fk(q_ref)
    theta0 = np.array([[0.5, -0.2, 0.1], [0.05, 0.3, -0.1]])
    theta = (1 - learn) * theta0
    norm_before = (1 - 1.0 / max(index, 1)) * np.linalg.norm(theta0) if index else 0.0
    param_norm = np.linspace(norm_before, np.linalg.norm(theta), n_steps)
    metrics = None
    if phase == "write":
        err = np.linalg.norm(pen - pen_ref, axis=1)
        fb, ff = np.linalg.norm(tau_fb), np.linalg.norm(tau_ff)
        metrics = TrialMetrics(pen_error_rms_mm=1e3 * float(np.sqrt(np.mean(err ** 2))),
                               pen_error_max_mm=1e3 * float(err.max()),
                               joint_error_rms_rad=float(np.sqrt(np.mean(e ** 2))),
                               feedback_share=float(fb / (fb + ff)), param_norm=float(param_norm[-1]),
                               torque_peak=float(np.abs(tau).max()))
    return TrialData(index=index, phase=phase, t=t, q=q, qd=qd, q_ref=q_ref, qd_ref=qd_ref, tau=tau,
                     tau_ff=tau_ff, tau_fb=tau_fb, pen=pen, pen_ref=pen_ref, e=e, param_norm=param_norm,
                     params={"theta": theta, "bias": np.array([0.01 * index, -0.02])}, metrics=metrics)


def make_segments(n_trials: int = 3, n_steps: int = 1500, rng: np.random.Generator | int | None = 0,
                  return_steps: int | None = None) -> list[TrialData]:
    """``n_trials`` write segments each followed by a return segment (``return_steps`` long)."""
    rng = np.random.default_rng(rng)
    out: list[TrialData] = []
    t0 = 0.0
    for k in range(n_trials):
        for phase, n in (("write", n_steps), ("return", return_steps or max(n_steps // 3, 2))):
            seg = make_segment(k, phase, t0, n, rng)
            out.append(seg)
            t0 = float(seg.t[-1]) + DT
    return out


def summary_of(segments: list[TrialData]) -> RunSummary:
    trials = tuple(s.metrics for s in segments if s.metrics is not None)
    return RunSummary(trials=trials, params=dict(segments[-1].params), wall_time_s=1.0,
                      sim_time_s=float(segments[-1].t[-1]))


def make_baselines(n_steps: int = 1500, rng: np.random.Generator | int | None = 5) -> dict[str, TrialData]:
    """The PD and oracle trials a run logs for scale (``on_baseline``): one write segment each."""
    rng = np.random.default_rng(rng)
    return {"pd": make_segment(0, "write", 0.0, n_steps, rng), "oracle": make_segment(8, "write", 0.0, n_steps, rng)}


def play(listeners, info: RunInfo, segments: list[TrialData], fail_at: int | None = None,
         baselines: dict[str, TrialData] | None = None) -> None:
    """Drive listeners like the arm loop does (on_run_end also on an exception)."""
    for li in listeners:
        li.on_run_start(info)
    for kind, seg in (baselines or {}).items():  # after on_run_start, before the first segment
        for li in listeners:
            if hasattr(li, "on_baseline"):
                li.on_baseline(kind, seg)
    for li in listeners:  # the loop's run-start event (fel_mj.arm.loop.run_trials)
        li.on_event(0.0, "info", f"run start: {info.controller} on fake, {len(segments)} segment(s), learning")
    try:
        for k, seg in enumerate(segments):
            if fail_at is not None and k == fail_at:
                raise RuntimeError("simulated failure")
            for li in listeners:
                li.on_segment(seg)
            if seg.metrics is not None:  # the loop's trial-end event (fel_mj.arm.loop.run_trials)
                for li in listeners:
                    li.on_event(float(seg.t[-1]), "info", seg.metrics.describe(seg.index))
            if seg.metrics is not None and seg.metrics.feedback_share > 0.9:
                for li in listeners:
                    li.on_event(float(seg.t[-1]), "warning", f"trial {seg.index + 1}: feedback still dominates")
    except BaseException as exc:
        for li in listeners:
            li.on_run_end(None, exc)
        raise
    for li in listeners:
        li.on_run_end(summary_of(segments), None)


class _Terminated(Exception):
    pass


def main(argv: list[str] | None = None) -> int:
    from fel_mj.record.mcap_writer import McapRunWriter

    p = argparse.ArgumentParser()
    p.add_argument("run_dir")
    p.add_argument("--trials", type=int, default=3)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--hang-after", type=int, default=None, metavar="K",
                   help="after K segments, wait (as if the next segment were under way) for a signal")
    a = p.parse_args(argv)

    def on_term(signum, frame):
        raise _Terminated(f"terminated by signal {signum}")

    signal.signal(signal.SIGTERM, on_term)
    os.makedirs(a.run_dir, exist_ok=True)
    info = make_info(a.run_dir)
    segs = make_segments(a.trials, a.steps, rng=0)
    w = McapRunWriter(os.path.join(a.run_dir, "run.mcap"))
    w.on_run_start(info)
    try:
        for k, seg in enumerate(segs):
            if a.hang_after is not None and k == a.hang_after:
                print("HANGING", flush=True)
                while True:
                    time.sleep(0.05)
            w.on_segment(seg)
            if seg.metrics is not None:  # the loop's trial-end event
                w.on_event(float(seg.t[-1]), "info", seg.metrics.describe(seg.index))
            # the writer thread writes a segment in milliseconds while the real loop runs the next
            # one for seconds; here the next comes at once, so wait for the thread before saying so
            w.sync()
            print(f"SEGMENT {k}", flush=True)
    except BaseException as exc:
        w.on_run_end(None, exc)
        print("FINISHED WITH ERROR", flush=True)
        return 1
    w.on_run_end(summary_of(segs), None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
