"""Many arms in one loop: N simulations stepped by ``mujoco.batch.Batch``, the same learner classes.

A batch runs N arm-runs of one task together. Each arm has its own configuration
(a :class:`~fel_mj.arm.api.RunConfig`: learner and its options, alpha, PD gains, sensor
delay told or not, noise and its seed) and its own model (a variant from
:mod:`fel_mj.arm.variants`: masses, damping, a tool), through the batch's
per-simulation models. Per control step the loop makes a few numpy calls over the
(N, 2) state and one C call steps every arm on the batch's threads:

    read the (N, 2) state -> sensors (per-arm delay ring, per-arm noise) -> u_fb = K_P e + K_D de
    -> u_ff from each learner group -> clip, ctrl -> learners learn from u_fb -> Batch.step()

Arms with the same learner class, options and told delay form a *group*: one learner
instance with ``n_arms`` rows (each with its own alpha), so the learners' code is the
one the single arm runs (:mod:`fel_mj.arm.learners`), never a second implementation.

The results equal single-arm runs (:func:`fel_mj.arm.loop.run_trials`): the same
feedback arithmetic, the same noise streams (one generator per arm, seeded as the single
run is), the same sensors and return paths; ``tests/test_batch.py`` checks per-trial
metrics and final parameters to 1e-9 relative.

An arm that diverges (a non-finite torque or parameter, a MuJoCo instability) is
stopped: its torque is held at zero, its learning stops, its row says where and why;
the other arms go on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from fel_mj.arm.kinematics import forward
from fel_mj.arm.learners import learner_class
from fel_mj.arm.learners.base import TrialSignals
from fel_mj.arm.loop import SensorOptions, check_delay
from fel_mj.arm.metrics import arms_trial_metrics
from fel_mj.arm.types import Reference, TrialMetrics
from fel_mj.errors import ConfigError

__all__ = ["BatchArmResult", "run_batch"]


@dataclass
class BatchArmResult:
    """What one arm of a batch achieved.

    Attributes
    ----------
    trials : list of TrialMetrics
        One per finished scored trial (fewer than asked if the arm diverged).
    params : dict of str to ndarray
        The arm's learned parameters at the end (no arm axis).
    alpha : float or None
        The adaptation gain the learner used.
    diverged : bool
    reason : str
        Why it was stopped ("" when it was not).
    diverged_trial : int or None
        The trial in (or after) which it was stopped.
    """

    trials: list[TrialMetrics] = field(default_factory=list)
    params: dict[str, np.ndarray] = field(default_factory=dict)
    alpha: float | None = None
    diverged: bool = False
    reason: str = ""
    diverged_trial: int | None = None


def _group_key(config) -> tuple:
    from fel_mj.arm.api import _sensor_delay

    cls = learner_class(config.controller)
    opts = tuple(sorted((k, repr(v)) for k, v in config.controller_options.items()))
    # arms of one group share a learner instance: the same class, options and told delay
    return (cls.__module__, cls.__qualname__, opts, _sensor_delay(config))


def run_batch(reference: Reference, configs: Sequence, *, models: Sequence | None = None,
              trials: int | None = None, nthread: int = 0, return_duration: float | None = None,
              learn: bool = True, supervisor=None) -> list[BatchArmResult]:
    """Run N arm-runs of one task in one ``mujoco.batch.Batch``.

    Parameters
    ----------
    reference : Reference
        The task, shared by every arm.
    configs : sequence of RunConfig
        One per arm: learner (``controller``, ``controller_options``, ``alpha``), ``kp``,
        ``kd``, ``delay_ms``, ``delay_compensation``, ``noise_std``, ``seed``. Their
        ``trials`` and ``return_duration`` must agree (or are given here).
    models : sequence of ArmModel, optional
        One per arm (a variant each), of the same layout; default: each config's ``model``.
    trials : int, optional
        Scored trials of every arm (default: the configs').
    nthread : int
        Threads of the batch (0: all cores).
    return_duration : float [s], optional
        The unscored return path between trials (default: the configs').
    learn : bool
        False replays the learners' (loaded) parameters frozen.
    supervisor : Supervisor, optional
        The divergence thresholds (default: :class:`~fel_mj.arm.supervisor.Supervisor`'s). In a
        batch they are checked per arm at the end of each segment (non-finite values every
        step); a tripped arm is stopped, the others go on.

    Returns
    -------
    list of BatchArmResult, in the order of ``configs``.
    """
    import mujoco
    import mujoco.batch

    from fel_mj.arm.api import _arm_of, build_feedback, build_learner, resolve_seed
    from fel_mj.arm.references import transfer_reference

    from fel_mj.arm.supervisor import Supervisor

    configs = [resolve_seed(c) for c in configs]
    n_arms = len(configs)
    if n_arms == 0:
        raise ConfigError("a batch needs at least one arm")
    sup = Supervisor.from_option(configs[0].supervisor if supervisor is None else supervisor)
    from fel_mj.arm.api import hardware_profile

    for c in configs:
        p = hardware_profile(c)
        if p is not None and not p.is_ideal:
            raise ConfigError(f"the batched engine runs ideal sensors and drives; hardware {p.name!r} runs "
                              f"single-arm (fel_mj.arm.loop.run_trials)")
    trials = configs[0].trials if trials is None else trials
    if return_duration is None:
        return_duration = configs[0].return_duration
        if any(c.return_duration != return_duration for c in configs):
            raise ConfigError("every arm of a batch needs the same return_duration")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ConfigError(f"trials must be a positive integer, got {trials!r}")
    if models is None:  # one ArmModel per distinct file: arms on the same model share it (no per-sim copy)
        by_file: dict = {}
        models = [by_file.setdefault(c.model, _arm_of(c)) if c.model not in by_file else by_file[c.model]
                  for c in configs]
    arms = list(models)
    if len(arms) != n_arms:
        raise ConfigError(f"a batch of {n_arms} arms needs {n_arms} models, got {len(arms)}")
    dt = reference.dt
    for a in arms:
        if abs(a.timestep - dt) > 1e-12:
            raise ConfigError(f"reference dt {dt} s must equal every model's timestep, got {a.timestep} s")
    delays = np.array([check_delay(c.delay_ms, reference) for c in configs])
    sensors = [SensorOptions(delay_ms=c.delay_ms, noise_std=c.noise_std) for c in configs]
    rngs = [np.random.default_rng(c.seed) for c in configs]

    # ---- groups: arms of one learner class/options/told delay share an instance, in contiguous slices
    keys = [_group_key(c) for c in configs]
    order = sorted(range(n_arms), key=lambda i: (keys.index(keys[i]), i))
    groups: list[tuple[slice, Any]] = []
    i = 0
    while i < n_arms:
        j = i
        while j < n_arms and keys[order[j]] == keys[order[i]]:
            j += 1
        members = order[i:j]
        c0 = configs[members[0]]
        needs_model = learner_class(c0.controller).needs_model
        alpha = None
        if build_learner(c0, arms[members[0]]).alpha is not None:
            # each arm its own alpha: the given one, or the learner's default lowered for that arm's delay
            defaults: dict = {}
            alpha = []
            for m in members:
                c = configs[m]
                if c.alpha is None:
                    key = (c.delay_ms, c.delay_compensation)
                    if key not in defaults:
                        defaults[key] = float(build_learner(c, arms[m]).alpha[0])
                    alpha.append(defaults[key])
                else:
                    alpha.append(c.alpha)
        learner = build_learner(c0, [arms[m] for m in members] if needs_model else arms[members[0]],
                                alpha=alpha, n_arms=len(members))
        groups.append((slice(i, j), learner))
        i = j
    # everything below is in group order; results are mapped back at the end
    arms = [arms[m] for m in order]
    configs_o = [configs[m] for m in order]
    delays = delays[order]
    sensors = [sensors[m] for m in order]
    rngs = [rngs[m] for m in order]
    feedbacks = [build_feedback(c) for c in configs_o]
    kp = np.array([f.kp for f in feedbacks])
    kd = np.array([f.kd for f in feedbacks])
    lim = np.array([a.torque_limits for a in arms], dtype=float)

    # not persistent: the state rows are the batch's truth and each thread steps them in one MjData of
    # its own, which stays in cache; one MjData per arm (persistent) cost 1.5x (N = 256) to 2.7x
    # (N = 1024) the CPU per arm-step here, with equal results (no contacts: no warm start to keep)
    batch = mujoco.batch.Batch(arms[0].model, n_arms, nthread, persistent=False)
    if any(a.model is not arms[0].model for a in arms):
        batch.set_models([a.model for a in arms])
    qpos, qvel = batch.qpos, batch.qvel
    ctrl = batch.bind("ctrl")

    return_path = None
    if trials > 1:
        return_path = transfer_reference(reference.q[-1], reference.q[0], duration=return_duration, dt=dt)
    results = [BatchArmResult() for _ in range(n_arms)]
    alive = np.ones(n_arms, dtype=bool)
    dmax = int(delays.max())
    ring = np.empty((dmax + 1, n_arms, 4))
    state = {"i": 0}

    def start(q0, qd0):
        batch.reset()
        qpos[:] = q0
        qvel[:] = qd0
        batch.forward()
        ring[:] = np.concatenate([np.broadcast_to(q0, (n_arms, 2)), np.broadcast_to(qd0, (n_arms, 2))], axis=1)
        state["i"] = 0

    for _, learner in groups:
        learner.reset(dt)
    start(reference.q[0], reference.qd[0])
    for trial in range(trials):
        _segment(reference, "write", trial, learn, groups, arms, feedbacks, kp, kd, lim, delays, sensors, rngs,
                 batch, qpos, qvel, ctrl, ring, state, alive, results, dt, sup)
        if trial + 1 < trials:
            _segment(return_path, "return", trial, learn, groups, arms, feedbacks, kp, kd, lim, delays, sensors,
                     rngs, batch, qpos, qvel, ctrl, ring, state, alive, results, dt, sup)
    for sl, learner in groups:
        for r, j in enumerate(range(sl.start, sl.stop)):
            results[j].params = learner.arm_params(r)
            results[j].alpha = None if learner.alpha is None else float(learner.alpha[r])
    out = [None] * n_arms
    for pos, m in enumerate(order):
        out[m] = results[pos]
    return out


def _segment(ref, phase, trial, learn, groups, arms, feedbacks, kp, kd, lim, delays, sensors, rngs, batch,
             qpos, qvel, ctrl, ring, state, alive, results, dt, sup) -> None:
    """One segment of every arm (the batched twin of :func:`fel_mj.arm.loop.run_segment`)."""
    n = ref.n_steps
    n_arms = len(arms)
    # what step k's measurement is compared with, per arm: target angles TW and velocities TV
    TW = np.empty((n, n_arms, 2))
    TV = np.empty((n, n_arms, 2))
    plans, online, tgts = [], [], []
    for sl, learner in groups:
        tq, tqd = learner.prepare(ref, learn=learn and (phase == "write" or learner.learns_returns))
        tgts.append((tq, tqd))
        j = sl.start
        while j < sl.stop:  # one broadcast per run of arms whose feedback is told the same delay
            j1 = j + 1
            while j1 < sl.stop and feedbacks[j1].sensor_delay == feedbacks[j].sensor_delay:
                j1 += 1
            wq, wqd = feedbacks[j].delayed_targets(tq, tqd, dt)
            TW[:, j:j1] = wq[:, None, :]
            TV[:, j:j1] = wqd[:, None, :]
            j = j1
        plans.append(learner.static_plan())
        online.append(learner.online and learner.learning)
    # noise: each arm's generator draws its (n, 4) block, as the single loop does per segment
    noise = None
    if any(s.noise_std > 0 or s.velocity_noise > 0 for s in sensors):
        noise = np.zeros((n, n_arms, 4))
        for j, (s, g) in enumerate(zip(sensors, rngs)):
            if s.noise_std == 0 and s.velocity_noise == 0:
                continue
            z = g.standard_normal((n, 4))
            z[:, :2] *= s.noise_std
            z[:, 2:] *= s.velocity_noise
            noise[:, j] = z
    # the measured state is kept only for a trial-wise learner's end_trial (an online one has used it)
    keep_meas = any(learner.learning and not learner.online and (phase == "write" or learner.learns_returns)
                    for _, learner in groups)
    Q = np.empty((n, n_arms, 4)) if keep_meas else None    # measured q, qd
    QT = np.empty((n, n_arms, 2))   # true q
    E = np.empty((n, n_arms, 2))
    FB = np.empty((n, n_arms, 2))
    FF = np.empty((n, n_arms, 2))
    TAU = np.empty((n, n_arms, 2))
    size = ring.shape[0]
    arange = np.arange(n_arms)
    i = state["i"]
    dead = ~alive
    any_dead = bool(dead.any())
    any_delay = bool(delays.any())
    meas = np.empty((n_arms, 4))
    # what the feedback compares with the targets: the live state itself when there is neither
    # delay nor noise (no copy per step), else the (delayed, noisy) measurement buffer
    plain = not any_delay and noise is None
    mq, mqd = (qpos, qvel) if plain else (meas[:, :2], meas[:, 2:])
    dqd = np.empty((n_arms, 2))  # work buffer of the velocity error
    nlim = -lim
    steps = list(zip(groups, plans, online))
    for k in range(n):
        QT[k] = qpos
        if any_delay:
            ring[i, :, :2] = qpos
            ring[i, :, 2:] = qvel
            meas[:] = ring[(i - delays) % size, arange]
            i = (i + 1) % size
        elif not plain:
            meas[:, :2] = qpos
            meas[:, 2:] = qvel
        if noise is not None:
            meas += noise[k]
        if keep_meas:
            if plain:
                Q[k, :, :2] = qpos
                Q[k, :, 2:] = qvel
            else:
                Q[k] = meas
        e = E[k]
        np.subtract(TW[k], mq, out=e)
        fb = FB[k]
        np.multiply(kp, e, out=fb)
        np.subtract(TV[k], mqd, out=dqd)
        np.multiply(kd, dqd, out=dqd)
        np.add(fb, dqd, out=fb)  # K_fb: u_fb = K_P e + K_D de/dt
        ff = FF[k]
        for (sl, learner), plan, _ in steps:
            ff[sl] = plan[k] if plan is not None else learner.u_ff(k)
        tau = TAU[k]
        np.add(ff, fb, out=tau)
        if any_dead:
            tau[dead] = 0.0
        # one reduction finds a non-finite torque (NaN and inf propagate into the sum); then the exact mask
        if not math.isfinite(np.add.reduce(tau, axis=None)):
            bad = ~np.isfinite(tau).all(axis=1) & alive
            if bad.any():
                _stop(bad, alive, results, trial, f"non-finite torque in the {phase} segment at step {k}")
                dead = ~alive
                any_dead = True
                tau[dead] = 0.0
        np.minimum(tau, lim, out=tau)  # clip to the motor limits
        np.maximum(tau, nlim, out=tau)
        ctrl[:] = tau
        for (sl, learner), _, on in steps:
            if on:
                learner.learn(k, fb[sl] if not any_dead else np.where(dead[sl, None], 0.0, fb[sl]))
        batch.step()
        st = batch.status
        if st.any():
            bad = (st != 0) & alive
            if bad.any():
                _stop(bad, alive, results, trial, f"MuJoCo stopped the simulation in the {phase} segment at "
                                                   f"step {k}: {batch.error(int(np.flatnonzero(bad)[0]))}")
                dead = ~alive
                any_dead = True
    state["i"] = i
    for (sl, learner), (tq, tqd) in zip(groups, tgts):
        if learner.learning and (phase == "write" or learner.learns_returns) and not learner.online:
            learner.end_trial(TrialSignals(reference=ref, target_q=tq, target_qd=tqd, q=Q[:, sl, :2],
                                           qd=Q[:, sl, 2:], e=E[:, sl], u_ff=FF[:, sl], u_fb=np.where(
                                               dead[sl][None, :, None], 0.0, FB[:, sl]),
                                           kp=kp[sl], kd=kd[sl], phase=phase))
        ok = learner.finite()
        for r, j in enumerate(range(sl.start, sl.stop)):
            if alive[j] and not ok[r]:
                _stop(np.eye(1, n_arms, j, dtype=bool)[0], alive, results, trial,
                      f"the learned parameters became non-finite in the {phase} segment")
    warned = batch.warning[:, :, 1].sum(axis=1)  # MuJoCo's warning counters: a silent state reset counts here
    for j in np.flatnonzero(alive & (warned > state.get("warned", 0))):
        _stop(np.eye(1, n_arms, j, dtype=bool)[0], alive, results, trial,
              f"the simulation diverged (MuJoCo flagged a non-finite or huge state and reset it) in the {phase} segment")
    state["warned"] = warned
    _supervise(sup, ref, phase, trial, QT, TAU, lim, arms, alive, results, dt, learn)
    if phase != "write":
        return
    # every arm's metrics at once from the time-major arrays (no per-arm copies); the pen per geometry
    geoms: dict = {}
    for j, a in enumerate(arms):
        geoms.setdefault(tuple(a.link_lengths), []).append(j)
    if len(geoms) == 1:
        (L,) = geoms
        pen = forward(QT.reshape(-1, 2), L).reshape(n, n_arms, 2)
    else:
        pen = np.empty_like(QT)
        for L, idx in geoms.items():
            pen[:, idx] = forward(QT[:, idx].reshape(-1, 2), L).reshape(n, len(idx), 2)
    norms = np.concatenate([learner.param_norm() for _, learner in groups])
    metrics = arms_trial_metrics(pen=pen, pen_ref=ref.pen, q=QT, q_ref=ref.q, tau_ff=FF, tau_fb=FB, tau=TAU,
                                 param_norm=norms)
    for j, m in enumerate(metrics):
        if not alive[j]:
            continue
        results[j].trials.append(m)
        if not all(math.isfinite(v) for v in m.as_dict().values()):
            _stop(np.eye(1, n_arms, j, dtype=bool)[0], alive, results, trial, "non-finite metrics")


def _supervise(sup, ref, phase, trial, QT, TAU, lim, arms, alive, results, dt, learn) -> None:
    """The supervisor's thresholds per arm at the end of a segment (fel_mj.arm.supervisor.Supervisor)."""
    n_arms = len(arms)
    one = lambda j: np.eye(1, n_arms, j, dtype=bool)[0]  # noqa: E731
    if sup.saturation_fraction is not None:
        sat = np.mean(np.any(np.abs(TAU) >= lim[None] * (1 - 1e-9), axis=2), axis=0)  # (n_arms,)
        for j in np.flatnonzero(alive & (sat > sup.saturation_fraction)):
            _stop(one(j), alive, results, trial, f"torque at the motor limit during {100 * sat[j]:.1f}% of the "
                                                 f"{phase} segment (over {100 * sup.saturation_fraction:g}%)")
    if sup.pen_error_mm is not None:
        need = max(1, int(round(sup.pen_error_ms * 1e-3 / dt)))
        for j in np.flatnonzero(alive):
            d = np.hypot(*(forward(QT[:, j], arms[j].link_lengths) - ref.pen).T) * 1e3
            over = np.concatenate([[0], (d > sup.pen_error_mm).astype(np.int8), [0]])
            edges = np.flatnonzero(np.diff(over))
            longest = int((edges[1::2] - edges[::2]).max()) if edges.size else 0
            if longest >= need:
                _stop(one(j), alive, results, trial, f"pen error above {sup.pen_error_mm:g} mm for "
                                                     f"{sup.pen_error_ms:g} ms (peak {d.max():.1f} mm) in the {phase} segment")
    if sup.rms_growth is not None and phase == "write" and learn and trial > 0:
        for j in np.flatnonzero(alive):
            done = results[j].trials
            if len(done) < 1:
                continue
            pen = forward(QT[:, j], arms[j].link_lengths)
            rms = float(np.sqrt(np.mean(np.sum((pen - ref.pen) ** 2, axis=1)))) * 1e3
            prev, first = done[-1].pen_error_rms_mm, done[0].pen_error_rms_mm
            if rms > sup.rms_growth * prev and rms > first and rms > sup.rms_floor_mm:
                _stop(one(j), alive, results, trial, f"pen error grew {rms / prev:.1f}x in trial {trial + 1} "
                                                     f"(over {sup.rms_growth:g}x)")


def _stop(mask, alive, results, trial, reason) -> None:
    for j in np.flatnonzero(mask):
        if alive[j]:
            alive[j] = False
            results[j].diverged = True
            results[j].reason = reason
            results[j].diverged_trial = int(trial)
