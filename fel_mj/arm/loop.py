"""The trial loop: a run is a sequence of trials of one task.

A run::

    write trial 0 -> return 0 -> write trial 1 -> return 1 -> ... -> write trial n-1

Each segment (a scored trial or the unscored return path between two) goes through the
closed loop of :mod:`fel_mj.arm.engine`, in the order the data takes::

    plan       the learner's prepare(reference): what the feedback tracks, a fixed u_ff
    learner    u_ff(k) -> learn(k, u_fb)                      (online: every step, 001 eq. (7))
    feedback   e = delayed target - measured -> u_fb          (the fixed PD)
    drive      u = u_ff + u_fb -> the profile's drive stages -> the motor limits
    physics    mj_step
    sensing    q -> noise -> encoder -> delay; velocity estimate
    watch      the supervisor every check_ms; the listeners once per segment (never per step)

A run on a hardware profile with per-step stages (:mod:`fel_mj.arm.hardware`) steps its
one arm in the engine a batch uses (N = 1). The ideal arm (a delay, white noise, constant
Coulomb friction: everything the model and a ring of floats do exactly) steps on the fast
path of :func:`run_segment`, plain Python floats, which pays: docs/speed.md has the
measurement. After each segment the loop builds one :class:`~fel_mj.arm.types.TrialData`
and hands it to every listener's ``on_segment``; after a scored trial the learner's
``end_trial``. No FEL math and no log format lives here.

Beside the recording, the divergence supervisor (:mod:`fel_mj.arm.supervisor`) checks
what the loop records every ``check_ms`` and can end a segment early: the partial segment
still reaches the listeners.

Between trials the arm goes back to the start along a smooth unscored path
(:func:`fel_mj.arm.references.transfer_reference`). On the way back the loop keeps
running the PD and the learner's feedforward (so the return is accurate), but does not
learn, unless the learner ``learns_returns`` (an ILC that keeps a sequence for the way
back): then the return is prepared to learn and ends with its ``end_trial``.
"""

from __future__ import annotations

import contextlib
import gc
import time
from typing import Mapping, Sequence

import numpy as np

from fel_mj.arm.engine import Engine, Group, OneArm
from fel_mj.arm.feedback import PDFeedback
from fel_mj.arm.hardware import ArmStages, HardwareProfile, load_profile
from fel_mj.arm.kinematics import forward
from fel_mj.arm.learners.base import Learner, TrialSignals
from fel_mj.arm.learners.contract import (annotate, check_plan, check_state, check_targets, first_u_ff,
                                          first_u_ff_learn, mark_step)
from fel_mj.arm.metrics import trial_metrics
from fel_mj.arm.sensors import SensorOptions, check_delay
from fel_mj.arm.supervisor import ROW, Supervisor, SupervisorWatch
from fel_mj.arm.types import Reference, RunInfo, RunListener, RunSummary, TrialData, TrialMetrics
from fel_mj.errors import ConfigError, DiskFullError, DivergedError, LearnerError, PhysicsError
from fel_mj.runs import deferred_signals

__all__ = ["SensorOptions", "run_trials", "run_segment", "Sensors", "check_delay", "resolve_hardware"]

#: Steps between two records of the parameter norm in a segment's TrialData (held in between).
NORM_STRIDE = 10


class Sensors:
    """The fast path's sensing: a preallocated ring of the true state (the delay) and white noise.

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
        """The segment's noise, one (n, 4) draw: rows (q0, q1, qd0, qd1) [rad], [rad/s]; None without."""
        o = self.options
        if not o.noisy:
            return None
        z = self._rng.standard_normal((n, 4))
        z[:, :2] *= o.noise_std
        z[:, 2:] *= o.velocity_noise
        return z.tolist()


def run_segment(arm, learner: Learner, feedback: PDFeedback, reference: Reference, sensors: Sensors, *,
                index: int, phase: str, t0: float, learn: bool, norm_stride: int = NORM_STRIDE,
                watch: SupervisorWatch | None = None) -> TrialData | None:
    """One segment of the ideal arm on the fast path (plain floats), and its arrays.

    Per step the loop reads the (delayed, noisy) sensors, evaluates the fixed
    feedback K_fb itself (:class:`~fel_mj.arm.feedback.PDFeedback`), takes the learner's
    u_ff, applies u = u_ff + u_fb, hands u_fb to an online learner (its teaching signal,
    001 eq. (7)) and steps the physics. It records e, u_ff, u_fb and the applied torque
    itself, and the parameter norm every ``norm_stride`` steps. A trial-wise learner gets
    the whole segment at its end. The arithmetic is the engine's
    (:mod:`fel_mj.arm.engine`) on one arm; ``tests/test_engine.py`` holds the two together.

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
        The delay ring and the noise.
    index : int
        Trial index.
    phase : {"write", "return"}
    t0 : float [s]
        Run time at the start of the segment.
    learn : bool
        Whether the learner updates its parameters during the segment.
    norm_stride : int
        Steps between two records of the parameter norm (held in between).
    watch : SupervisorWatch, optional
        The divergence supervisor. On a trip the segment may end early: the
        TrialData then holds the steps run so far, and ``watch.trip`` says why.

    Returns
    -------
    TrialData or None
        ``metrics`` is set for ``"write"`` segments (over the steps run). None only
        when the supervisor tripped before the first step.
    """
    n = reference.n_steps
    target_q, target_qd = check_targets(learner, learner.prepare(reference, learn=learn), n)
    wq, wqd = feedback.delayed_targets(target_q, target_qd, reference.dt)
    targets = np.hstack([wq, wqd]).tolist()  # rows (w0, w1, v0, v1): what step k's measurement is compared with
    plan = learner.static_plan()
    check_plan(learner, plan, n)
    ff_rows = plan[:, 0].tolist() if plan is not None else None
    online = learner.online and learner.learning
    stride = max(1, int(norm_stride))
    norms = np.zeros((n + stride - 1) // stride)
    norm0 = float(learner.param_norm()[0])
    # per step: Python floats added to one flat list (no tuple, list or array per step;
    # cheaper than numpy row writes), reshaped at the end into rows of
    # (seen q0, q1, seen qd0, qd1, true q0, q1, e0, e1, u_fb0, u_fb1, u_ff0, u_ff1, applied tau0, tau1)
    rows: list = []
    nxt = watch.begin(reference, index=index, phase=phase, t0=t0) if watch is not None else -1
    try:
        _steps_fast(arm, learner, feedback, targets, ff_rows, online, n, rows, norms, stride, sensors, watch, nxt)
    except PhysicsError as exc:  # a non-finite torque or a diverged simulation: keep what was run
        if watch is None or not watch.sup.nonfinite:
            raise
        del rows[ROW * (len(rows) // ROW):]
        watch.physics(len(rows) // ROW, exc)
        _act(watch, learner)  # a non-finite physics state always stops the run
    except BaseException as exc:  # the learner's own error (or a broken contract): say at which step
        mark_step(exc, len(rows) // ROW)
        raise
    m = len(rows) // ROW
    if m == n and watch is not None and watch.trip is None and not watch.stop and watch.checks \
            and watch.check(rows, n, learner) is not None:
        _act(watch, learner)
    if watch is not None and watch.blocks:  # the rows the supervisor has already converted, and the rest
        block = np.concatenate([*watch.blocks, np.array(rows[ROW * watch.k0: ROW * m], dtype=float).reshape(-1, ROW)])
        block = block[:m].reshape(m, 7, 2)
    else:
        block = np.array(rows, dtype=float).reshape(m, 7, 2)
    Q, QD, QT, E, FB, FF, TAU = (np.ascontiguousarray(block[:, j]) for j in range(7))
    check_state(learner, f"after the {phase} segment of trial {index + 1}")
    if learner.learning and (phase == "write" or learner.learns_returns) and not learner.online and m == n:
        learner.end_trial(TrialSignals(reference=reference, target_q=target_q, target_qd=target_qd,
                                       q=Q[:, None], qd=QD[:, None], e=E[:, None], u_ff=FF[:, None],
                                       u_fb=FB[:, None], kp=np.asarray(feedback.kp, float)[None],
                                       kd=np.asarray(feedback.kd, float)[None], phase=phase))
        check_state(learner, f"after its end_trial() of the {phase} segment of trial {index + 1}")
    return _segment_data(arm, learner, reference, watch, index=index, phase=phase, t0=t0, Q=Q, QD=QD, QT=QT, E=E,
                         FB=FB, FF=FF, TAU=TAU, norms=norms if online else None, stride=stride, norm0=norm0)


def _segment_data(arm, learner: Learner, reference: Reference, watch: SupervisorWatch | None, *, index: int,
                  phase: str, t0: float, Q, QD, QT, E, FB, FF, TAU, norms, stride: int,
                  norm0: float) -> TrialData | None:
    """A segment's TrialData from its (m, 2) arrays, after the end-of-segment check of the parameters.

    ``norms`` are the parameter norms every ``stride`` steps of an online learner (None: the
    norm is that of the segment's end while learning, else that of its start).
    """
    m = QT.shape[0]
    if watch is not None and watch.trip is None and not watch.stop and watch.check_params(learner, m) is not None:
        _act(watch, learner)
    if m == 0:
        return None  # tripped before the first step: nothing to log but the trip
    if (watch is None or not watch.sup.nonfinite) and not bool(learner.finite().all()):
        raise PhysicsError(f"the learned parameters of {learner.name} became non-finite in "
                           f"{phase} segment {index}")
    norm_end = float(learner.param_norm()[0])
    if norms is not None:
        param_trace = np.repeat(norms, stride)[:m]
        if m < reference.n_steps:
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
        watch.sat[:], watch.carry[:], watch.peak[:] = 0, 0, 0.0  # the frozen arm gets a fresh count
        watch.events.append((t.t, "error", f"supervisor: {t.reason} ({t.phase} segment of trial {t.trial + 1}, "
                                           f"t = {t.t:.3f} s): learning frozen, the parameters of {src} "
                                           f"restored; the run goes on frozen"))
        watch.trip = None
        watch.tripped.append(t)
        return False
    watch.stop = True
    return True


def _steps_fast(arm, learner, feedback, targets, ff_rows, online, n, rows, norms, stride, sensors, watch,
                nxt) -> None:
    """The ideal arm's steps on plain floats (see :func:`run_segment`): sensing, feedback, learner, drive,
    physics, with the supervisor every ``check_ms``."""
    kp0, kp1 = feedback.kp
    kd0, kd1 = feedback.kd
    u_ff, teach, u_ff_learn, norm = learner.u_ff, learner.learn, learner.u_ff_learn, learner.param_norm
    freeze_sat = online and bool(getattr(learner, "freeze_on_saturation", False))
    fused = online and not freeze_sat  # u_ff and learn in one call (not when saturation must be seen first)
    track = online  # the parameter norm is recorded over the whole segment (also after a freeze)
    (lo0, hi0), (lo1, hi1) = arm.model.actuator_ctrlrange.tolist()
    u_fb = np.zeros((1, 2))  # the teaching signal handed to an online learner, reused
    ring, d, i = sensors.ring, sensors.d, sensors._i
    size = 4 * (d + 1)
    noise = sensors.noise(n)
    # the state and the torques through memoryviews of MjData's own arrays: a float read or write
    # each, cheaper than numpy's item() and item assignment (docs/speed.md)
    qpos, qvel, ctrl = memoryview(arm.data.qpos), memoryview(arm.data.qvel), memoryview(arm.data.ctrl)
    phys = arm.step
    try:
        # the first step through the checked hooks (the learner contract, once a segment), the rest through
        # the learner's own: two passes of the same loop, no check per step
        for ks, u_ff, u_ff_learn in ((range(min(n, 1)), first_u_ff(learner), first_u_ff_learn(learner)),
                                     (range(1, n), u_ff, u_ff_learn)):
            for k in ks:
                if k == nxt:  # the supervisor, every check_ms (never per step)
                    if watch.check(rows, k, learner) is not None and _act(watch, learner):
                        break
                    online = online and learner.learning
                    fused = fused and online
                    nxt = watch.next
                qt0, qt1, qd0, qd1 = qpos[0], qpos[1], qvel[0], qvel[1]
                q0, q1 = qt0, qt1
                if d:  # sensing: the true state into the ring, the controller reads the row d steps old
                    ring[i: i + 4] = q0, q1, qd0, qd1
                    i = i + 4 if i + 4 < size else 0
                    q0, q1, qd0, qd1 = ring[i: i + 4]
                if noise is not None:
                    z0, z1, z2, z3 = noise[k]
                    q0 += z0
                    q1 += z1
                    qd0 += z2
                    qd1 += z3
                w0, w1, v0, v1 = targets[k]
                e0 = w0 - q0
                e1 = w1 - q1
                fb0 = kp0 * e0 + kd0 * (v0 - qd0)  # feedback K_fb: u_fb = K_P e + K_D de/dt
                fb1 = kp1 * e1 + kd1 * (v1 - qd1)
                if ff_rows is not None:  # learner: u_ff(k), then FEL's update from u_fb(k) (001 eq. (7))
                    ff0, ff1 = ff_rows[k]
                    if fused:  # an online learner whose u_ff is fixed within the segment still learns
                        u_ff_learn(k, fb0, fb1)
                elif fused:  # u_fb(k) is known before u_ff(k) is applied, so one call does both
                    ff0, ff1 = u_ff_learn(k, fb0, fb1)
                else:
                    ff = u_ff(k)
                    ff0, ff1 = ff.item(0), ff.item(1)
                u0 = ff0 + fb0
                u1 = ff1 + fb1
                if u0 - u0 != 0.0 or u1 - u1 != 0.0:  # NaN or inf
                    raise PhysicsError(f"non-finite torque ({u0}, {u1}) N m at t = {arm.time:.3f} s")
                if online and freeze_sat and not (abs(u0) >= hi0 or abs(u1) >= hi1):
                    u_fb[0, 0] = fb0
                    u_fb[0, 1] = fb1
                    teach(k, u_fb)  # not while a motor is at its limit
                if track and k % stride == 0:
                    norms[k // stride] = norm()[0]
                c0 = hi0 if u0 > hi0 else (lo0 if u0 < lo0 else u0)  # drive: the motor limits
                c1 = hi1 if u1 > hi1 else (lo1 if u1 < lo1 else u1)
                ctrl[0] = c0
                ctrl[1] = c1
                rows += (q0, q1, qd0, qd1, qt0, qt1, e0, e1, fb0, fb1, ff0, ff1, c0, c1)
                phys()  # physics
            else:
                continue
            break  # the supervisor ended the segment
    finally:
        sensors._i = i


def _raised_by_the_loop(exc: BaseException) -> bool:
    """Whether ``exc`` was raised in the stepping code itself (the loop, the engine, the base class's
    ``u_ff_learn``), not in a learner's own code: then it comes from what a hook returned."""
    import os

    tb = exc.__traceback__
    last = None
    while tb is not None:
        last = tb.tb_frame.f_code
        tb = tb.tb_next
    if last is None:
        return False
    here = os.path.dirname(os.path.abspath(__file__))
    name = os.path.abspath(last.co_filename)
    return ((name in (os.path.join(here, "loop.py"), os.path.join(here, "engine.py")) and last.co_name in
             ("_steps_fast", "_steps"))
            or (name == os.path.join(here, "learners", "base.py") and last.co_name == "u_ff_learn"))


def _stopped(exc: BaseException, learner: Learner, index: int, phase: str, t0: float, dt: float) -> BaseException:
    """``exc``, raised inside a segment, with where the run stopped (for the summary and the traceback).

    A ``SystemExit`` (a learner that called ``sys.exit``, even with status 0) becomes a LearnerError:
    a learner may not end the process, and a run that did not finish must not exit 0.
    """
    step = getattr(exc, "fel_mj_step", None)
    t = None if step is None else t0 + step * dt
    if isinstance(exc, (TypeError, AttributeError, ValueError, IndexError)) and _raised_by_the_loop(exc):
        # the loop's own arithmetic on what u_ff returned on a later step (the first is checked): the contract
        at = f" at step {step}" if step is not None else ""
        err = LearnerError(f"learner {learner.name}: u_ff(k) must return a float array of shape "
                           f"({learner.n_arms}, 2) on every step; in the {phase} segment of trial {index + 1}{at} "
                           f"it returned one the loop cannot use ({type(exc).__name__}: {exc})")
        err.hook = "u_ff"
        annotate(err, learner, trial=index, phase=phase, step=step, t=t)
        return err
    annotate(exc, learner, trial=index, phase=phase, step=step, t=t)
    if isinstance(exc, SystemExit):
        where = getattr(exc, "fel_mj_stopped_at", None) or {}
        hook = f"{where['hook']}()" if where.get("hook") else "a hook"
        at = f" at step {step}" if step is not None else ""
        err = LearnerError(f"learner {learner.name}: {hook} raised SystemExit({exc.code!r}) in the {phase} segment "
                           f"of trial {index + 1}{at}; a learner must return or raise an exception, not end the "
                           f"process")
        err.fel_mj_stopped_at = where or None
        return err
    return exc  # unchanged: the user's own traceback is kept


@contextlib.contextmanager
def _gc_paused():
    """No automatic garbage collection inside a segment (the state as it was after it).

    The fast path keeps its per-step tables as lists of rows (the cheapest to unpack), a
    few thousand small lists a segment, all freed at its end; the cyclic collector, set off
    by their count, otherwise scanned every object of the process several times a segment
    (15 % of a PD run's time on this machine, docs/speed.md). The loop makes no reference
    cycles, and a learner's are collected after the segment.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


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
        file or a profile. None or ideal: the ideal fast path, unchanged. A profile with
        per-step stages runs on the engine (:mod:`fel_mj.arm.engine`, one arm). The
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
    run = _Run(arm, learner, reference, trials=trials, feedback=feedback, return_path=return_path,
               listeners=listeners, info=info, sensors=sensors, rng=rng, return_duration=return_duration,
               hardware=hardware, supervisor=supervisor)
    return run.go(learn=learn, baselines=baselines or {})


class _Run:
    """One run of one arm: its stepping (the fast path or the engine), its watch and its listeners.

    :meth:`go` runs it: the start (listeners, baselines, the arm at rest), each trial (a write
    segment, the supervisor's trial-end checks, the return), the summary, and always the end
    (the model's friction back, every listener's ``on_run_end``).
    """

    def __init__(self, arm, learner: Learner, reference: Reference, *, trials, feedback, return_path, listeners,
                 info, sensors, rng, return_duration, hardware, supervisor) -> None:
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
        self.arm, self.learner, self.reference, self.trials, self.info = arm, learner, reference, int(trials), info
        self.feedback = feedback if feedback is not None else PDFeedback(sensor_delay=learner.sensor_delay)
        self.profile, self.sensors = resolve_hardware(hardware, sensors)
        check_delay(self.sensors.delay_ms, reference)
        if self.profile is not None:
            self.profile.check_period(dt)
        self.sup = Supervisor.from_option(supervisor)
        self.gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        if return_path is None and trials > 1:
            from fel_mj.arm.references import transfer_reference
            return_path = transfer_reference(reference.q[-1], reference.q[0], duration=return_duration, dt=dt)
        self.return_path = return_path
        self.listeners, self.started = list(listeners), []
        self.watch = self.sup.watch(dt, arm.torque_limits, arm.link_lengths)
        self.friction0 = arm.model.dof_frictionloss.copy()
        self.results: list[TrialMetrics] = []
        self.t_run = 0.0
        self.engine: Engine | None = None

    def go(self, *, learn: bool, baselines: Mapping[str, TrialData]) -> RunSummary:
        wall0 = time.perf_counter()
        summary: RunSummary | None = None
        error: BaseException | None = None
        try:
            self._start(baselines, learn)
            for trial in range(self.trials):
                self._trial(trial, learn)
            summary = RunSummary(trials=tuple(self.results), params=self.learner.arm_params(0),
                                 wall_time_s=time.perf_counter() - wall0, sim_time_s=self.t_run)
            if self.watch.tripped:
                first = self.watch.tripped[0]
                error = DivergedError(first.reason, first.trial, phase=first.phase, t=first.t, summary=summary)
                summary = None
                raise error
            return summary
        except BaseException as exc:  # also KeyboardInterrupt / SystemExit: listeners must finish
            error = exc
            raise
        finally:
            late = self._end(summary, error)
            if late is not None:
                raise late

    def _start(self, baselines: Mapping[str, TrialData], learn: bool) -> None:
        """The listeners start, get the baselines; the arm at rest at the first sample; the stepping."""
        for lst in self.listeners:
            lst.on_run_start(self.info)
            self.started.append(lst)
        for kind, seg in baselines.items():
            for lst in self.started:
                hook = getattr(lst, "on_baseline", None)
                if hook is not None:
                    hook(kind, seg)
        arm, ref, p = self.arm, self.reference, self.profile
        if p is not None and p.needs_step_path:  # the engine, one arm: every stage of the profile
            stages = ArmStages([p], [self.sensors], [self.gen], ref.dt, arm.torque_limits[None],
                               self.friction0[None])
            self.engine = Engine(OneArm(arm), [Group(slice(0, 1), self.learner)], [self.feedback], stages,
                                 measured=True, norm_stride=NORM_STRIDE)
            self.engine.start(ref.q[0], ref.qd[0], ref.dt)
        else:  # the fast path: a delay, noise and the model's constant Coulomb friction
            self.learner.reset(ref.dt)
            if p is not None:
                arm.model.dof_frictionloss[:] = self.friction0 + np.asarray(p.coulomb_nm)
            arm.reset(ref.q[0], ref.qd[0])
            self.sens = Sensors(self.sensors, ref.dt, self.gen)
            self.sens.start(ref.q[0], ref.qd[0])
        _emit(self.started, "on_event", 0.0, "info",
              f"run start: {self.learner.name} on {ref.name}, {self.trials} trial(s), "
              f"{'learning' if learn else 'frozen parameters'}" + (f", hardware {p.name}" if p is not None else ""))

    def _trial(self, trial: int, learn: bool) -> None:
        """One scored trial, the supervisor's trial-end checks, and the return path after it."""
        w, sup = self.watch, self.sup
        if not w.frozen:
            w.snapshot(self.learner, trial - 1)  # the parameters after every check so far passed
        seg = self._segment(self.reference, trial, "write", learn and not w.frozen)
        if seg is not None:
            self.results.append(seg.metrics)
        self._report()
        if w.stop:
            self._stop_run(w.trip)
        events, trip = w.end_trial(trial, seg.metrics, self.results[:-1], seg.tau,
                                   learning=learn and not w.frozen, t=self.t_run)
        for level, msg in events:
            _emit(self.started, "on_event", self.t_run, level, msg)
        if trip is not None:
            if sup.action == "freeze" and not w.frozen:
                w.trip = trip
                _act(w, self.learner)
                self._report()
            else:
                self._stop_run(trip)
        if trial + 1 < self.trials:  # a learner with learns_returns learns the way back too
            self._segment(self.return_path, trial, "return", learn and not w.frozen and self.learner.learns_returns)
            self._report()
            if w.stop:
                self._stop_run(w.trip)
            # the return ends at rest at the start: the next trial starts from the true state

    def _segment(self, ref: Reference, index: int, phase: str, learn: bool) -> TrialData | None:
        """One segment on the fast path or the engine; every listener gets it (or none does)."""
        try:
            with _gc_paused():
                if self.engine is None:
                    seg = run_segment(self.arm, self.learner, self.feedback, ref, self.sens, index=index,
                                      phase=phase, t0=self.t_run, learn=learn, watch=self.watch)
                else:
                    seg = self._engine_segment(ref, index, phase, learn)
        except (KeyboardInterrupt, DivergedError):
            raise
        except BaseException as exc:  # the learner's own error, or a broken contract: where the run stopped
            err = _stopped(exc, self.learner, index, phase, self.t_run, ref.dt)
            if err is exc:
                raise
            raise err from exc
        if seg is not None:
            self.t_run = float(seg.t[-1] + ref.dt)
            with deferred_signals():  # every listener gets the trial, or none does
                _emit(self.started, "on_segment", seg)
                if seg.metrics is not None:
                    _emit(self.started, "on_event", self.t_run, "info", seg.metrics.describe(index))
        return seg

    def _engine_segment(self, ref: Reference, index: int, phase: str, learn: bool) -> TrialData | None:
        """One segment of the one arm on the engine, watched every ``check_ms``."""
        w, L = self.watch, self.learner
        w.begin(ref, index=index, phase=phase, t0=self.t_run)
        norm0 = float(L.param_norm()[0])

        def block(s, k0: int, k1: int) -> bool:  # True: the trip ends the segment
            return w.checks and 0 in w.check_arms(s.QT[k0:k1], s.TAU[k0:k1], k1) and _act(w, L)

        s = self.engine.segment(ref, phase=phase, learn=learn, watch=block, stride=w.stride)
        if s.stops:  # a non-finite torque or a diverged simulation: keep what was run
            if not w.sup.nonfinite:
                raise PhysicsError(s.stops[0].reason)
            w.physics(s.stops[0].step, s.stops[0].reason)
            _act(w, L)  # a non-finite physics state always stops the run
        a = {name: np.array(getattr(s, name)[:s.m, 0]) for name in ("QM", "QDM", "QT", "E", "FB", "FF", "TAU")}
        return _segment_data(self.arm, L, ref, w, index=index, phase=phase, t0=self.t_run, Q=a["QM"], QD=a["QDM"],
                             QT=a["QT"], E=a["E"], FB=a["FB"], FF=a["FF"], TAU=a["TAU"],
                             norms=s.NORM[:, 0] if s.online[0] else None, stride=NORM_STRIDE, norm0=norm0)

    def _report(self) -> None:
        for t_ev, level, msg in self.watch.events:
            _emit(self.started, "on_event", t_ev, level, msg)
        self.watch.events.clear()

    def _stop_run(self, trip) -> None:
        src = self.watch.restore(self.learner)
        _emit(self.started, "on_event", trip.t, "error",
              f"supervisor: diverged: {trip.reason} ({trip.phase} segment of trial {trip.trial + 1}, "
              f"t = {trip.t:.3f} s): the run stops; the parameters of {src} restored")
        raise DivergedError(trip.reason, trip.trial, phase=trip.phase, t=trip.t)

    def _end(self, summary: RunSummary | None, error: BaseException | None) -> BaseException | None:
        """The model's friction back; every listener's ``on_run_end``. Returns a DiskFullError raised
        while the listeners finished (the listeners after it are told), else None."""
        self.arm.model.dof_frictionloss[:] = self.friction0
        late: BaseException | None = None
        with deferred_signals():  # a second Ctrl-C does not cut the files short
            for lst in self.started:
                try:
                    lst.on_run_end(summary if error is None else None, error)
                except DiskFullError as exc:
                    # the log filled the disk as it finished: the listeners after it (the summary) say so
                    if error is None:
                        error = late = exc
                except Exception:  # a listener must not raise out of on_run_end; never mask the run's error
                    pass
        return late
