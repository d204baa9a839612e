"""The trial loop: a run is a sequence of trials of one task.

The loop only calls hooks (DESIGN.md, "The loop"): read the (delayed, noisy)
sensors, evaluate the fixed feedback K_fb, take the learner's ``u_ff``, ``arm.apply``,
hand u_fb to the learner (``learn``), ``arm.step``, and store into preallocated
per-segment arrays; after a scored trial the learner's ``end_trial``. After each segment it builds one
:class:`~fel_mj.arm.types.TrialData` and hands it to every listener's
``on_segment``; it never calls a listener per step. No FEL math and no log
format lives here.

A run::

    write trial 0 -> return 0 -> write trial 1 -> return 1 -> ... -> write trial n-1

Two per-step paths: the ideal fast path (``hardware=None`` or ``"ideal"``: plain floats,
today's speed), and the hardware path of a :class:`~fel_mj.arm.hardware.HardwareProfile`
(encoder, estimated velocity, drive, jitter, dropped cycles). Beside the recording the
divergence supervisor (:mod:`fel_mj.arm.supervisor`) checks what the loop records every
``check_ms`` and can end a segment early: the partial segment still reaches the listeners.

Between trials the arm goes back to the start along a smooth unscored path
(:func:`fel_mj.arm.references.transfer_reference`). On the way back the
loop keeps running the PD and the learner's feedforward (so the return is
accurate), but does not learn: the parameters learned on the task carry over
to the next trial unchanged by the return path.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from fel_mj.arm.feedback import PDFeedback, delay_steps
from fel_mj.arm.hardware import HardwareProfile, HardwareState, load_profile
from fel_mj.arm.learners.base import Learner, TrialSignals
from fel_mj.arm.kinematics import forward
from fel_mj.arm.metrics import trial_metrics
from fel_mj.arm.supervisor import ROW, Supervisor, SupervisorWatch
from fel_mj.arm.types import Reference, RunInfo, RunListener, RunSummary, TrialData, TrialMetrics
from fel_mj.errors import ConfigError, DiskFullError, DivergedError, PhysicsError
from fel_mj.runs import deferred_signals

__all__ = ["SensorOptions", "run_trials", "run_segment", "Sensors", "check_delay", "resolve_hardware"]


@dataclass(frozen=True)
class SensorOptions:
    """What the controller's sensors add to the true state.

    Attributes
    ----------
    delay_ms : float
        Sensor delay in the feedback path [ms]: a whole number of control
        steps, shorter than the trial (checked by :func:`check_delay` when the
        control period is known).
    noise_std : float
        Standard deviation of white noise on the measured angles [rad].
    noise_std_qd : float or None
        On the measured velocities [rad/s]; None means ``10 * noise_std`` per second.
    """

    delay_ms: float = 0.0
    noise_std: float = 0.0
    noise_std_qd: float | None = None

    def __post_init__(self) -> None:
        for name in ("delay_ms", "noise_std"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {v!r}")
        v = self.noise_std_qd
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"noise_std_qd must be a finite number >= 0 or None, got {v!r}")

    def delay_steps(self, dt: float) -> int:
        """The delay in control steps of ``dt`` [s] (ConfigError if not a whole number)."""
        return delay_steps(self.delay_ms * 1e-3, dt, what="delay_ms")

    @property
    def velocity_noise(self) -> float:
        return 10.0 * self.noise_std if self.noise_std_qd is None else float(self.noise_std_qd)


def check_delay(delay_ms: float, reference: Reference) -> int:
    """The one checker of a run's sensor delay against its task: 0 <= delay < trial, whole steps.

    Parameters
    ----------
    delay_ms : float [ms]
    reference : Reference
        The task (its control period and length).

    Returns
    -------
    int
        The delay in control steps.
    """
    dt = reference.dt
    span = f"0 <= delay < {1e3 * reference.duration:g} ms (the trial) in whole {1e3 * dt:g} ms control steps"
    try:
        v = float(delay_ms)
    except (TypeError, ValueError):
        raise ConfigError(f"delay_ms must be a number, {span}; got {delay_ms!r}") from None
    if not (math.isfinite(v) and 0 <= v < 1e3 * reference.duration):
        raise ConfigError(f"delay_ms must be {span}, got {delay_ms!r} ms")
    try:
        return delay_steps(v * 1e-3, dt, what="delay_ms")
    except ConfigError:
        raise ConfigError(f"delay_ms must be {span}, got {delay_ms!r} ms") from None


class Sensors:
    """A preallocated ring buffer of the true state: delay and noise in the feedback path.

    The ring is a flat list of ``4 (d + 1)`` floats, rows (q0, q1, qd0, qd1);
    at step k the controller reads the row written at step k - d. Before the
    first d steps of the run it reads the initial state.
    """

    def __init__(self, options: SensorOptions, dt: float, rng: np.random.Generator | None) -> None:
        self.options = options
        self.d = options.delay_steps(dt)
        self.ring: list[float] = [0.0] * (4 * (self.d + 1))
        self._rng = rng
        self._i = 0

    def start(self, q, qd) -> None:
        self.ring[:] = [float(q[0]), float(q[1]), float(qd[0]), float(qd[1])] * (self.d + 1)
        self._i = 0

    def noise(self, n: int) -> list | None:
        o = self.options
        if o.noise_std == 0 and o.velocity_noise == 0:
            return None
        z = self._rng.standard_normal((n, 4))
        z[:, :2] *= o.noise_std
        z[:, 2:] *= o.velocity_noise
        return z.tolist()


def run_segment(arm, learner: Learner, feedback: PDFeedback, reference: Reference, sensors: Sensors, *,
                index: int, phase: str, t0: float, learn: bool, norm_stride: int = 10,
                hardware: HardwareState | None = None, watch: SupervisorWatch | None = None) -> TrialData:
    """Run one segment (a scored trial or a return path) and return its arrays.

    Per step the loop reads the (delayed, noisy) sensors, evaluates the fixed
    feedback K_fb itself (plain floats: :class:`~fel_mj.arm.feedback.PDFeedback`),
    takes the learner's u_ff, applies u = u_ff + u_fb, hands u_fb to an online
    learner (its teaching signal, 001 eq. (7)) and steps the physics. It records
    e, u_ff, u_fb and the applied torque itself, and the parameter norm every
    ``norm_stride`` steps. A trial-wise learner gets the whole segment at its end.

    A learner with ``freeze_on_saturation`` is not called (``learn``) on a step whose
    command u_ff + u_fb reaches a motor's torque limit.

    Parameters
    ----------
    arm : ArmModel
    learner : Learner
        One arm (``n_arms == 1``).
    feedback : PDFeedback
    reference : Reference
        The segment's intended path; the arm should be at its first sample.
    sensors : Sensors
        The fast path's delay ring and noise (unused with ``hardware``).
    index : int
        Trial index.
    phase : {"write", "return"}
    t0 : float [s]
        Run time at the start of the segment.
    learn : bool
        Whether the learner updates its parameters during the segment.
    norm_stride : int
        Steps between two records of the parameter norm (held in between).
    hardware : HardwareState, optional
        The per-step hardware path (encoder, estimated velocity, drive): see
        :mod:`fel_mj.arm.hardware`. None: the ideal fast path.
    watch : SupervisorWatch, optional
        The divergence supervisor. On a trip the segment may end early: the
        TrialData then holds the steps run so far, and ``watch.trip`` says why.

    Returns
    -------
    TrialData or None
        ``metrics`` is set for ``"write"`` segments (over the steps run). None only
        when the supervisor tripped before the first step.
    """
    target_q, target_qd = learner.prepare(reference, learn=learn)
    wq, wqd = feedback.delayed_targets(target_q, target_qd, reference.dt)
    targets = np.hstack([wq, wqd]).tolist()  # rows (w0, w1, v0, v1): what step k's measurement is compared with
    plan = learner.static_plan()
    ff_rows = plan[:, 0].tolist() if plan is not None else None
    online = learner.online and learner.learning
    n = reference.n_steps
    stride = max(1, int(norm_stride))
    norms = np.empty((n + stride - 1) // stride)
    norm0 = float(learner.param_norm()[0])
    # per step: Python floats appended to one flat list (no tuple, list or array per step;
    # cheaper than numpy row writes), reshaped at the end into rows of
    # (seen q0, q1, seen qd0, qd1, true q0, q1, e0, e1, u_fb0, u_fb1, u_ff0, u_ff1, applied tau0, tau1)
    rows: list = []
    nxt = watch.begin(reference, index=index, phase=phase, t0=t0) if watch is not None else -1
    steps = _steps_hardware if hardware is not None else _steps_fast
    try:
        steps(arm, learner, feedback, targets, ff_rows, online, n, rows, norms, stride, sensors, hardware,
              watch, nxt)
    except PhysicsError as exc:  # a non-finite torque or a diverged simulation: keep what was run
        if watch is None or not watch.sup.nonfinite:
            raise
        del rows[ROW * (len(rows) // ROW):]
        watch.physics(len(rows) // ROW, exc)
        _act(watch, learner)  # a non-finite physics state always stops the run
    m = len(rows) // ROW
    if watch is not None and watch.trip is None and not watch.stop:
        if (m == n and watch.check(rows, n, learner) is not None) or watch.check_params(learner, m) is not None:
            _act(watch, learner)
    if m == 0:
        return None  # tripped before the first step: nothing to log but the trip
    if watch is not None and watch.blocks:  # the rows the supervisor has already converted, and the rest
        block = np.concatenate([*watch.blocks, np.array(rows[ROW * watch.k0: ROW * m], dtype=float).reshape(-1, ROW)])
        block = block[:m].reshape(m, 7, 2)
    else:
        block = np.array(rows, dtype=float).reshape(m, 7, 2)
    Q, QD, QT, E, FB, FF, TAU = (np.ascontiguousarray(block[:, j]) for j in range(7))
    complete = m == n
    if learner.learning and (phase == "write" or learner.learns_returns) and not learner.online and complete:
        learner.end_trial(TrialSignals(reference=reference, target_q=target_q, target_qd=target_qd,
                                       q=Q[:, None], qd=QD[:, None], e=E[:, None], u_ff=FF[:, None],
                                       u_fb=FB[:, None], kp=np.asarray(feedback.kp, float)[None],
                                       kd=np.asarray(feedback.kd, float)[None], phase=phase))
    if (watch is None or not watch.sup.nonfinite) and not bool(learner.finite().all()):
        raise PhysicsError(f"the learned parameters of {learner.name} became non-finite in "
                           f"{phase} segment {index}")
    norm_end = float(learner.param_norm()[0])
    if online:
        param_trace = np.repeat(norms, stride)[:m]
        if not complete:
            param_trace[(m - 1) // stride * stride:] = norm_end if np.isfinite(norm_end) else np.nan
    else:
        param_trace = np.full(m, norm_end if learner.learning else norm0)
    pen = _pen(QT, arm.link_lengths)
    pen_ref = np.asarray(reference.pen)[:m]
    q_ref = np.asarray(reference.q)[:m]
    metrics = None
    if phase == "write":
        metrics = trial_metrics(pen=pen, pen_ref=pen_ref, q=QT, q_ref=q_ref,
                                tau_ff=FF, tau_fb=FB, tau=TAU, param_norm=norm_end)
    return TrialData(
        index=index, phase=phase, t=t0 + reference.t[:m], q=Q, qd=QD,
        q_ref=q_ref, qd_ref=np.asarray(reference.qd)[:m],
        tau=TAU, tau_ff=FF, tau_fb=FB,
        pen=pen, pen_ref=pen_ref, e=E,
        param_norm=param_trace, params=learner.arm_params(0), metrics=metrics,
    )


def _pen(q: np.ndarray, link_lengths) -> np.ndarray:
    """Pen positions (N, 2) [m] of the true angles (N may be 0; a non-finite row stays non-finite)."""
    if q.shape[0] and np.all(np.isfinite(q)):
        return forward(q, link_lengths)
    l1, l2 = link_lengths
    q12 = q[:, 0] + q[:, 1]
    return np.stack([l1 * np.cos(q[:, 0]) + l2 * np.cos(q12), l1 * np.sin(q[:, 0]) + l2 * np.sin(q12)], axis=-1)


def _act(watch: SupervisorWatch, learner: Learner) -> bool:
    """What a trip does inside a segment: True ends the segment (stop), False goes on frozen."""
    t = watch.trip
    if watch.sup.action == "freeze" and not watch.frozen and not t.physics:
        src = watch.restore(learner)
        learner.learning = False
        watch.frozen = True
        watch.sat, watch.carry, watch.peak = 0, 0, 0.0  # the frozen arm gets a fresh count
        watch.events.append((t.t, "error", f"supervisor: {t.reason} ({t.phase} segment of trial {t.trial + 1}, "
                                           f"t = {t.t:.3f} s): learning frozen, the parameters of {src} "
                                           f"restored; the run goes on frozen"))
        watch.trip = None
        watch.tripped.append(t)
        return False
    watch.stop = True
    return True


def _steps_fast(arm, learner, feedback, targets, ff_rows, online, n, rows, norms, stride, sensors, hardware,
                watch, nxt) -> None:
    """The ideal per-step path (plain floats; see :func:`run_segment`)."""
    kp0, kp1 = feedback.kp
    kd0, kd1 = feedback.kd
    u_ff = learner.u_ff
    teach = learner.learn
    u_ff_learn = learner.u_ff_learn  # an online learner, learning: u_ff(k) then learn(k, u_fb), on floats
    norm = learner.param_norm
    freeze_sat = online and bool(getattr(learner, "freeze_on_saturation", False))
    hi0, hi1 = (float(v) for v in arm.torque_limits)
    u_fb = np.zeros((1, 2))  # the teaching signal handed to an online learner, reused
    put = rows.append
    ring = sensors.ring
    d = sensors.d
    size = 4 * (d + 1)
    i = sensors._i
    noise = sensors.noise(n)
    q_at, qd_at, tau_at = arm.q.item, arm.qd.item, arm.data.ctrl.item
    apply = arm.apply
    phys = arm.step
    fused = online and not freeze_sat  # u_ff and learn in one call (not when saturation must be seen first)
    try:
        for k in range(n):
            if k == nxt:  # the supervisor, every check_ms (never per step)
                if watch.check(rows, k, learner) is not None and _act(watch, learner):
                    break
                online = online and learner.learning
                fused = fused and online
                nxt = watch.next
            qt0 = q_at(0)
            qt1 = q_at(1)
            qd0 = qd_at(0)
            qd1 = qd_at(1)
            q0 = qt0
            q1 = qt1
            if d:
                # sensors: the true state into the ring, the controller reads the row d steps old
                ring[i] = q0
                ring[i + 1] = q1
                ring[i + 2] = qd0
                ring[i + 3] = qd1
                i += 4
                if i == size:
                    i = 0
                q0 = ring[i]
                q1 = ring[i + 1]
                qd0 = ring[i + 2]
                qd1 = ring[i + 3]
            if noise is not None:
                z = noise[k]
                q0 += z[0]
                q1 += z[1]
                qd0 += z[2]
                qd1 += z[3]
            w0, w1, v0, v1 = targets[k]
            e0 = w0 - q0
            e1 = w1 - q1
            fb0 = kp0 * e0 + kd0 * (v0 - qd0)  # K_fb: u_fb = K_P e + K_D de/dt
            fb1 = kp1 * e1 + kd1 * (v1 - qd1)
            if ff_rows is not None:
                ff0, ff1 = ff_rows[k]
                if fused:  # an online learner whose u_ff is fixed within the segment still learns
                    u_ff_learn(k, fb0, fb1)
            elif fused:
                # u_ff(k), then FEL's update from u_fb(k), the teaching signal (001 eq. (7)):
                # u_fb(k) is known before u_ff(k) is applied, so one call does both
                ff0, ff1 = u_ff_learn(k, fb0, fb1)
            else:
                ff = u_ff(k)
                ff0 = ff.item(0)
                ff1 = ff.item(1)
            apply((ff0 + fb0, ff1 + fb1))
            if online:
                if freeze_sat and not (abs(ff0 + fb0) >= hi0 or abs(ff1 + fb1) >= hi1):
                    u_fb[0, 0] = fb0
                    u_fb[0, 1] = fb1
                    teach(k, u_fb)  # FEL: u_fb is the teaching signal (001 eq. (7)), not while saturated
                if k % stride == 0:
                    norms[k // stride] = norm()[0]
            put(q0)
            put(q1)
            put(qd0)
            put(qd1)
            put(qt0)
            put(qt1)
            put(e0)
            put(e1)
            put(fb0)
            put(fb1)
            put(ff0)
            put(ff1)
            put(tau_at(0))
            put(tau_at(1))
            phys()
    finally:
        sensors._i = i


def _steps_hardware(arm, learner, feedback, targets, ff_rows, online, n, rows, norms, stride, sensors, hw,
                    watch, nxt) -> None:
    """The per-step hardware path (:mod:`fel_mj.arm.hardware`: the model of each stage is there)."""
    kp0, kp1 = feedback.kp
    kd0, kd1 = feedback.kd
    u_ff = learner.u_ff
    teach = learner.learn
    freeze_sat = online and bool(getattr(learner, "freeze_on_saturation", False))
    hi0, hi1 = hw.limits
    u_fb = np.zeros((1, 2))
    put = rows.append
    ring = hw.ring
    d = hw.d
    size = 4 * (d + 1)
    i = hw.i
    dt = hw.dt
    draws = hw.draws(n)
    prof = hw.profile
    sq = prof.noise_std
    sv = hw.velocity_noise
    count = hw.count
    estimate = hw.estimate
    a = hw.a
    jit = hw.jitter
    z_drop = hw.z_drop
    lag, e_lag, g_lag = hw.lag, hw.e_lag, hw.g_lag
    kt0, kt1 = hw.kt
    rip, rk = prof.ripple, hw.ripple_k
    stribeck = hw.stribeck
    fl = arm.model.dof_frictionloss
    fl0, fl1 = hw.base_friction
    fc0, fc1 = prof.coulomb_nm
    fs0, fs1 = prof.breakaway
    vs = prof.stribeck_velocity
    exp, sin = math.exp, math.sin
    m0, m1, v0h, v1h = hw.held
    t_last = hw.t_last
    c0, c1 = hw.cmd
    i0, i1 = hw.cur
    t_seg = hw.t
    q_at, qd_at, tau_at = arm.q.item, arm.qd.item, arm.data.ctrl.item
    apply = arm.apply
    phys = arm.step
    try:
        for k in range(n):
            if k == nxt:
                if watch.check(rows, k, learner) is not None and _act(watch, learner):
                    break
                online = online and learner.learning
                nxt = watch.next
            qt0 = q_at(0)
            qt1 = q_at(1)
            qdt0 = qd_at(0)
            qdt1 = qd_at(1)
            s0, s1, sd0, sd1 = qt0, qt1, qdt0, qdt1
            if d:  # sensor delay: the controller gets the sample of step k - d
                ring[i] = s0
                ring[i + 1] = s1
                ring[i + 2] = sd0
                ring[i + 3] = sd1
                i += 4
                if i == size:
                    i = 0
                s0 = ring[i]
                s1 = ring[i + 1]
                sd0 = ring[i + 2]
                sd1 = ring[i + 3]
            t_now = t_seg + k * dt
            z = draws[k] if draws is not None else None
            dropped = z is not None and z[5] > z_drop
            if not dropped:
                if sq:
                    s0 += sq * z[0]
                    s1 += sq * z[1]
                if count:  # encoder: the nearest count
                    s0 = count * round(s0 / count)
                    s1 = count * round(s1 / count)
                if estimate:  # backward difference + first-order low-pass
                    h = t_now - t_last
                    v0h += a * ((s0 - m0) / h - v0h)
                    v1h += a * ((s1 - m1) / h - v1h)
                else:
                    v0h = sd0 + (sv * z[2] if sv else 0.0)
                    v1h = sd1 + (sv * z[3] if sv else 0.0)
                m0, m1, t_last = s0, s1, t_now
            q0, q1, qd0, qd1 = m0, m1, v0h, v1h
            w0, w1, vv0, vv1 = targets[k]
            e0 = w0 - q0
            e1 = w1 - q1
            fb0 = kp0 * e0 + kd0 * (vv0 - qd0)  # K_fb: u_fb = K_P e + K_D de/dt
            fb1 = kp1 * e1 + kd1 * (vv1 - qd1)
            if ff_rows is not None:
                ff0, ff1 = ff_rows[k]
            else:
                ff = u_ff(k)
                ff0 = ff.item(0)
                ff1 = ff.item(1)
            u0 = ff0 + fb0
            u1 = ff1 + fb1
            if u0 - u0 != 0.0 or u1 - u1 != 0.0:
                raise PhysicsError(f"non-finite torque command ({u0}, {u1}) N m at t = {arm.time:.3f} s")
            sat = abs(u0) >= hi0 or abs(u1) >= hi1
            if not dropped:  # the drive's current limit, then the command frame reaches the drive
                p0, p1 = c0, c1
                c0 = hi0 if u0 > hi0 else (-hi0 if u0 < -hi0 else u0)
                c1 = hi1 if u1 > hi1 else (-hi1 if u1 < -hi1 else u1)
                if jit:  # the new command arrives delta late: the step's mean command
                    delta = jit * abs(z[4])
                    f = delta / dt if delta < dt else 1.0
                    j0 = c0 + f * (p0 - c0)
                    j1 = c1 + f * (p1 - c1)
                else:
                    j0, j1 = c0, c1
            else:
                j0, j1 = c0, c1
            if lag:  # first-order current loop, exact over the step; the physics gets the step's mean
                a0 = j0 + (i0 - j0) * g_lag
                a1 = j1 + (i1 - j1) * g_lag
                i0 = j0 + (i0 - j0) * e_lag
                i1 = j1 + (i1 - j1) * e_lag
            else:
                a0, a1 = j0, j1
            if rip:  # torque constant error and position-dependent ripple
                a0 *= kt0 * (1.0 + rip * sin(rk * qt0))
                a1 *= kt1 * (1.0 + rip * sin(rk * qt1))
            else:
                a0 *= kt0
                a1 *= kt1
            if stribeck:  # Stribeck dry friction from the true joint speed, in MuJoCo's frictionloss
                fl[0] = fl0 + fc0 + (fs0 - fc0) * exp(-(qdt0 / vs) ** 2)
                fl[1] = fl1 + fc1 + (fs1 - fc1) * exp(-(qdt1 / vs) ** 2)
            apply((a0, a1))
            if online:
                if not dropped and not (freeze_sat and sat):
                    u_fb[0, 0] = fb0
                    u_fb[0, 1] = fb1
                    teach(k, u_fb)  # FEL: u_fb is the teaching signal (001 eq. (7))
                if k % stride == 0:
                    norms[k // stride] = learner.param_norm()[0]
            put(q0)
            put(q1)
            put(qd0)
            put(qd1)
            put(qt0)
            put(qt1)
            put(e0)
            put(e1)
            put(fb0)
            put(fb1)
            put(ff0)
            put(ff1)
            put(tau_at(0))
            put(tau_at(1))
            phys()
    finally:
        hw.i = i
        hw.held = [m0, m1, v0h, v1h]
        hw.t_last = t_last
        hw.cmd = [c0, c1]
        hw.cur = [i0, i1]
        hw.t = t_seg + (len(rows) // ROW) * dt


def _emit(listeners, method: str, *args) -> None:
    for lst in listeners:
        getattr(lst, method)(*args)


def resolve_hardware(hardware, sensors: SensorOptions | None) -> tuple[HardwareProfile | None, SensorOptions]:
    """The run's effective hardware profile and sensor options, from ``hardware=`` and ``sensors=``.

    The delay and noise may be given in either place (not differently in both): a
    profile with none takes those of ``sensors``. What is returned is what the run
    uses; record ``profile.as_dict()``.

    Returns
    -------
    profile : HardwareProfile or None
        None for no profile or the ideal one (the ideal fast path, bit for bit).
    sensors : SensorOptions
    """
    profile = load_profile(hardware)
    if profile is None:
        return None, sensors or SensorOptions()
    if sensors is not None and sensors != SensorOptions():
        mine = (profile.delay_ms, profile.noise_std)
        if mine != (0.0, 0.0) and mine != (float(sensors.delay_ms), float(sensors.noise_std)):
            raise ConfigError(f"give the sensor delay and noise in one place: hardware {profile.name!r} has "
                              f"delay_ms={profile.delay_ms:g}, noise_std={profile.noise_std:g}, the sensor options "
                              f"delay_ms={sensors.delay_ms:g}, noise_std={sensors.noise_std:g}")
        if profile.velocity_filter_hz is not None and sensors.noise_std_qd:
            raise ConfigError(f"hardware {profile.name!r} estimates the velocity from the angle: "
                              f"noise_std_qd must be None or 0, got {sensors.noise_std_qd!r}")
        profile = profile.replace(delay_ms=float(sensors.delay_ms), noise_std=float(sensors.noise_std))
    else:
        sensors = profile.sensor_options()
    if profile.is_ideal:
        return None, sensors
    return profile, sensors


def run_trials(arm, learner: Learner, reference: Reference, *, trials: int, feedback: PDFeedback | None = None,
               return_path: Reference | None = None, listeners: Sequence[RunListener] = (),
               info: RunInfo | None = None, sensors: SensorOptions | None = None,
               rng: np.random.Generator | int | None = None, learn: bool = True,
               return_duration: float = 1.0, baselines: Mapping[str, TrialData] | None = None,
               hardware=None, supervisor: Supervisor | Mapping | None = None) -> RunSummary:
    """Run ``trials`` trials of one task, learning across them.

    Parameters
    ----------
    arm : ArmModel
        It is reset to rest at the reference's first sample.
    learner : Learner
        The feedforward (one arm); it keeps its learned parameters (load them
        before to continue learning).
    reference : Reference
        The task (a digit, an ellipse).
    trials : int
        Number of scored trials (>= 1).
    feedback : PDFeedback, optional
        The fixed K_fb (default gains; told the learner's sensor delay).
    return_path : Reference, optional
        The path from the task's end back to its start; by default
        ``transfer_reference(reference.q[-1], reference.q[0], duration=return_duration)``.
    listeners : sequence of RunListener
        Receive ``on_run_start(info)``, one ``on_segment`` per segment,
        ``on_event`` (trial ends, warnings, supervisor trips) and always ``on_run_end``.
    info : RunInfo, optional
        Required when there are listeners.
    sensors : SensorOptions, optional
        Delay and noise of the feedback path (or give them in ``hardware``).
    rng : numpy Generator, int or None
        Seed of every random draw of the run (sensor noise; the hardware's noise,
        jitter and dropped cycles).
    learn : bool
        False replays the loaded parameters frozen.
    return_duration : float [s]
    baselines : mapping of str to TrialData, optional
        The write segments of the baselines run for scale (``"pd"``, ``"oracle"``):
        listeners with an ``on_baseline(kind, segment)`` method get them after
        ``on_run_start`` and before the first segment.
    hardware : str, path, HardwareProfile or None
        The sensors and drives between the physics and the learner
        (:mod:`fel_mj.arm.hardware`): ``"ideal"``, ``"desktop"``, ``"harsh"``, a TOML
        file or a profile. None or ideal: the ideal fast path, unchanged. The
        profile's friction is set on ``arm.model`` for the run and restored after.
    supervisor : Supervisor or mapping, optional
        The divergence supervisor (:mod:`fel_mj.arm.supervisor`); None: its defaults.
        ``Supervisor.off()`` for none.

    Returns
    -------
    RunSummary

    Raises
    ------
    DivergedError
        The supervisor tripped (status "diverged"); everything up to the trip reached the
        listeners, and the learner holds its last good parameters.
    PhysicsError
        The simulation or the learning diverged with the supervisor's non-finite check off
        (listeners get ``on_run_end(None, error)``).
    """
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ConfigError(f"trials must be a positive integer, got {trials!r}")
    if listeners and info is None:
        raise ConfigError("run_trials needs a RunInfo when it has listeners")
    dt = reference.dt
    if abs(dt - arm.timestep) > 1e-12:
        raise ConfigError(f"reference dt {dt} s must equal the model timestep {arm.timestep} s")
    if learner.n_arms != 1:
        raise ConfigError(f"run_trials runs one arm; the learner has n_arms = {learner.n_arms} "
                          f"(use fel_mj.arm.batch for a batch)")
    if feedback is None:
        feedback = PDFeedback(sensor_delay=learner.sensor_delay)
    profile, sensors = resolve_hardware(hardware, sensors)
    check_delay(sensors.delay_ms, reference)
    sup = Supervisor.from_option(supervisor)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    if return_path is None and trials > 1:
        from fel_mj.arm.references import transfer_reference
        return_path = transfer_reference(reference.q[-1], reference.q[0], duration=return_duration, dt=dt)
    listeners = list(listeners)
    started: list = []
    wall0 = time.perf_counter()
    t_run = 0.0
    results: list[TrialMetrics] = []
    error: BaseException | None = None
    late_error: BaseException | None = None  # a DiskFullError raised while the listeners finish
    summary: RunSummary | None = None
    friction0 = arm.model.dof_frictionloss.copy()
    watch = sup.watch(dt, arm.torque_limits, arm.link_lengths)

    def report() -> None:
        for t_ev, level, msg in watch.events:
            _emit(started, "on_event", t_ev, level, msg)
        watch.events.clear()

    def stop_run(trip) -> None:
        src = watch.restore(learner)
        _emit(started, "on_event", trip.t, "error",
              f"supervisor: diverged: {trip.reason} ({trip.phase} segment of trial {trip.trial + 1}, "
              f"t = {trip.t:.3f} s): the run stops; the parameters of {src} restored")
        raise DivergedError(trip.reason, trip.trial, phase=trip.phase, t=trip.t)

    try:
        for lst in listeners:
            lst.on_run_start(info)
            started.append(lst)
        for kind, seg in (baselines or {}).items():
            for lst in started:
                hook = getattr(lst, "on_baseline", None)
                if hook is not None:
                    hook(kind, seg)
        learner.reset(dt)
        arm.reset(reference.q[0], reference.qd[0])
        hw = None
        if profile is not None:
            arm.model.dof_frictionloss[:] = friction0 + np.asarray(profile.coulomb_nm)
            if profile.needs_step_path:
                hw = profile.state(dt, arm.torque_limits, gen)
                hw.base_friction = tuple(float(v) for v in friction0)
                if not hw.estimate:
                    hw.velocity_noise = sensors.velocity_noise
                hw.start(reference.q[0], reference.qd[0])
        sens = Sensors(sensors, dt, gen)
        sens.start(reference.q[0], reference.qd[0])
        _emit(started, "on_event", 0.0, "info",
              f"run start: {learner.name} on {reference.name}, {trials} trial(s), "
              f"{'learning' if learn else 'frozen parameters'}"
              + (f", hardware {profile.name}" if profile is not None else ""))
        learning = learn
        for trial in range(trials):
            if not watch.frozen:
                watch.snapshot(learner, trial - 1)  # the parameters after every check so far passed
            seg = run_segment(arm, learner, feedback, reference, sens, index=trial, phase="write",
                              t0=t_run, learn=learning and not watch.frozen, hardware=hw, watch=watch)
            if seg is not None:
                t_run = float(seg.t[-1] + dt)
                results.append(seg.metrics)
                with deferred_signals():  # every listener gets the trial, or none does
                    _emit(started, "on_segment", seg)
                    _emit(started, "on_event", t_run, "info", seg.metrics.describe(trial))
            report()
            if watch.stop:
                stop_run(watch.trip)
            events, trip = watch.end_trial(trial, seg.metrics, results[:-1], seg.tau,
                                           learning=learning and not watch.frozen, t=t_run)
            for level, msg in events:
                _emit(started, "on_event", t_run, level, msg)
            if trip is not None:
                if sup.action == "freeze" and not watch.frozen:
                    watch.trip = trip
                    _act(watch, learner)
                    report()
                else:
                    stop_run(trip)
            if trial + 1 < trials:
                seg = run_segment(arm, learner, feedback, return_path, sens, index=trial, phase="return",
                                  t0=t_run, learn=learning and learner.learns_returns and not watch.frozen,
                                  hardware=hw, watch=watch)
                if seg is not None:
                    t_run = float(seg.t[-1] + dt)
                    with deferred_signals():
                        _emit(started, "on_segment", seg)
                report()
                if watch.stop:
                    stop_run(watch.trip)
                # the return ends at rest at the start: the next trial starts from the true state
        summary = RunSummary(trials=tuple(results), params=learner.arm_params(0),
                             wall_time_s=time.perf_counter() - wall0, sim_time_s=t_run)
        if watch.tripped:
            first = watch.tripped[0]
            error = DivergedError(first.reason, first.trial, phase=first.phase, t=first.t, summary=summary)
            summary = None
            raise error
        return summary
    except BaseException as exc:  # also KeyboardInterrupt / SystemExit: listeners must finish
        error = exc
        raise
    finally:
        arm.model.dof_frictionloss[:] = friction0
        with deferred_signals():  # a second Ctrl-C does not cut the files short
            for lst in started:
                try:
                    lst.on_run_end(summary if error is None else None, error)
                except DiskFullError as exc:
                    # the log filled the disk as it finished: the listeners after it (the summary) say so
                    if error is None:
                        error = late_error = exc
                except Exception:  # a listener must not raise out of on_run_end; never mask the run's error
                    pass
        if late_error is not None:
            raise late_error
