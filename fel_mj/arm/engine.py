"""The closed loop of N >= 1 arms on the arm axis: one step for a single run, a batch and every profile.

Per control step k, for every arm at once ((N, 2) arrays), the data walks one way::

    sensing   the state the physics left, as each arm's sensors see it    (ArmStages.sense)
    feedback  e = delayed target - measured; u_fb = K_P e + K_D de/dt      (the fixed PD)
    learner   u_ff(k) of each group (its plan or its hook), then learn(k, u_fb)  (001 eq. (7))
    drive     u = u_ff + u_fb -> lost frame? jitter -> current loop -> k_t, ripple -> limit
    physics   one C call steps every arm (mujoco.batch.Batch; one ArmModel for N = 1)

Per segment (a scored trial or a return path): the plan (each learner's ``prepare``, the
feedback's delayed targets), the draws of every arm, then steps in blocks of the watch's
``check_ms`` with the watch (the divergence supervisor) beside the loop after each block,
never per step; after a complete scored segment the trial-wise learners' ``end_trial``.

Arms with one learner class, options and told delay form a :class:`Group`: one learner
instance with ``n_arms`` rows, so every learner's own code runs a batch
(:mod:`fel_mj.arm.learners`). An arm whose step must not teach its learner (a lost
cycle, a motor at its limit under ``freeze_on_saturation``, an arm frozen or stopped)
keeps its parameters: the group learns, and that arm's rows are put back.

The single-arm runs of :func:`fel_mj.arm.loop.run_trials` on a profile with per-step
stages use this engine with N = 1; the ideal single arm has a faster path of plain
floats (:func:`fel_mj.arm.loop.run_segment`; docs/speed.md has what it saves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from fel_mj.arm.learners.base import Learner, TrialSignals
from fel_mj.arm.learners.contract import check_ff, check_plan, check_state, check_targets, mark_step
from fel_mj.errors import ConfigError, PhysicsError

__all__ = ["Group", "OneArm", "ManyArms", "Engine", "Segment", "Stop"]


@dataclass
class Group:
    """Arms that share one learner instance: a contiguous slice of the arm axis."""

    arms: slice
    learner: Learner
    plan: np.ndarray | None = None       # this segment's u_ff, (n, n_arms, 2), when fixed within it
    online: bool = False                 # learns every step in this segment
    freeze_sat: bool = False             # no learning on a step where a motor's command is at its limit
    masked: np.ndarray | None = None     # rows that must not learn (frozen or stopped arms), None: none
    targets: tuple = ()                  # (target_q, target_qd) of this segment (the feedback tracks them)
    hook: Callable | None = None         # u_ff of this step: checked on a segment's first, then the learner's


def _first_hook(g: Group) -> Callable:
    """The u_ff of a group's first step in a segment: the learner's, its return checked once; it then puts
    the learner's own hook in its place (no check, and no extra call, on the other steps)."""
    L = g.learner
    hook = L.u_ff

    def first(k: int):
        ff = hook(k)
        check_ff(L, ff)
        g.hook = hook
        return ff

    return first


@dataclass(frozen=True)
class Stop:
    """An arm the engine stopped: where and why (a non-finite torque, MuJoCo's own divergence)."""

    arm: int
    step: int
    reason: str


class OneArm:
    """The physics of one arm: an :class:`~fel_mj.arm.model.ArmModel` stepped by ``mj_step``."""

    def __init__(self, arm) -> None:
        self.arm = arm
        self.n_arms = 1
        d = arm.data
        self.qpos, self.qvel, self.ctrl = d.qpos.reshape(1, 2), d.qvel.reshape(1, 2), d.ctrl.reshape(1, 2)
        self.frictionloss = arm.model.dof_frictionloss.reshape(1, 2)
        self.base_friction = self.frictionloss.copy()
        self.limits = np.asarray(arm.torque_limits, float).reshape(1, 2)
        self.link_lengths = np.asarray(arm.link_lengths, float).reshape(1, 2)

    def start(self, q0, qd0, friction: np.ndarray) -> None:
        self.frictionloss[:] = friction
        self.arm.reset(q0, qd0)

    def only(self, alive: np.ndarray) -> None:
        """Step only the arms that are ``alive`` (one arm: nothing to choose)."""

    def step(self) -> list[tuple[int, str]]:
        try:
            self.arm.step()
        except PhysicsError as exc:
            return [(0, str(exc))]
        return []

    def diverged(self) -> list[tuple[int, str]]:
        return []


class ManyArms:
    """The physics of N arms in one ``mujoco.batch.Batch``, each on its own model (one layout).

    A model field whose values differ between the arms' models becomes a per-simulation
    field of the batch (``Batch.expand``), so each arm steps exactly as its own model
    does alone; ``frictionloss`` is expanded too when the arms' friction differs from
    the first model's or changes per step (stiction).
    """

    def __init__(self, arms: Sequence, nthread: int = 0, *, friction_per_step: bool = False) -> None:
        import mujoco.batch

        self.arms = list(arms)
        self.n_arms = n = len(self.arms)
        base = self.arms[0].model
        # not persistent: the state rows are the batch's truth and each thread steps them in one MjData of
        # its own, which stays in cache; one MjData per arm (persistent) cost 1.5x (N = 256) to 2.7x
        # (N = 1024) the CPU per arm-step here, with equal results (no contacts: no warm start to keep)
        self.batch = b = mujoco.batch.Batch(base, n, nthread, persistent=False)
        models = {id(a.model): a.model for a in self.arms}
        if len(models) > 1:
            for name in _differing_fields(list(models.values())):
                per_sim = b.expand(name)
                for j, a in enumerate(self.arms):
                    per_sim[j] = _model_field(a.model, name)
        self.friction_per_step = friction_per_step
        self.base_friction = np.array([a.model.dof_frictionloss for a in self.arms], dtype=float)
        self.frictionloss = None
        self.qpos, self.qvel, self.ctrl = b.qpos, b.qvel, b.bind("ctrl")
        self.limits = np.array([a.torque_limits for a in self.arms], dtype=float)
        self.link_lengths = np.array([a.link_lengths for a in self.arms], dtype=float)
        self._warned = None
        self._ids = None  # the arms stepped (None: every arm)

    def start(self, q0, qd0, friction: np.ndarray) -> None:
        b = self.batch
        if self.frictionloss is None and (self.friction_per_step or not np.array_equal(friction, self.base_friction)):
            self.frictionloss = b.expand("dof_frictionloss")
        if self.frictionloss is not None:
            self.frictionloss[:] = friction
        b.reset()
        self.qpos[:] = q0
        self.qvel[:] = qd0
        b.forward()
        self._warned = b.warning[:, :, 1].sum(axis=1).copy()

    def only(self, alive: np.ndarray) -> None:
        """Step only the arms that are ``alive``: a stopped arm costs no physics."""
        self._ids = None if alive.all() else np.flatnonzero(alive).astype(np.int32)

    def step(self) -> list[tuple[int, str]]:
        b = self.batch
        b.step(self._ids)
        st = b.status
        if not st.any():
            return []
        bad = st != 0
        if self._ids is not None:  # the status of the arms not stepped is stale
            keep = np.zeros_like(bad)
            keep[self._ids] = True
            bad &= keep
        return [(int(j), f"MuJoCo stopped the simulation: {b.error(int(j))}") for j in np.flatnonzero(bad)]

    def diverged(self) -> list[tuple[int, str]]:
        """Arms whose MuJoCo warning counters rose since the last call (a silent reset of a huge state)."""
        warned = self.batch.warning[:, :, 1].sum(axis=1)
        bad = np.flatnonzero(warned > self._warned)
        self._warned = warned.copy()
        return [(int(j), "the simulation diverged (MuJoCo flagged a non-finite or huge state and reset it)")
                for j in bad]


def _model_field(model, name: str) -> np.ndarray:
    return np.asarray(getattr(model.opt, name[4:])) if name.startswith("opt.") else getattr(model, name)


def _differing_fields(models: list) -> list[str]:
    """The fields of ``mujoco.batch.MODEL_FIELDS`` whose values are not equal in every model."""
    import mujoco.batch

    out = []
    for name in mujoco.batch.MODEL_FIELDS:
        try:
            vals = [_model_field(m, name) for m in models]
        except AttributeError:
            continue
        if not isinstance(vals[0], np.ndarray):
            continue
        if any(v.shape != vals[0].shape for v in vals[1:]):
            raise ConfigError(f"the arms of a batch need one model layout: {name} has shapes "
                              f"{sorted({v.shape for v in vals})}")
        if any(not np.array_equal(v, vals[0]) for v in vals[1:]):
            out.append(name)
    return out


@dataclass
class Segment:
    """One segment of N arms: time-first arrays (n, N, 2), of which the first ``m`` steps were run.

    ``TW``, ``TV`` are what each step's measurement is compared with (the delayed targets);
    ``QT`` the true angles [rad]; ``QM``, ``QDM`` the measured angles and velocities (None
    when nothing needs them); ``E`` the fed-back error [rad]; ``FB``, ``FF``, ``TAU`` u_fb,
    u_ff and the applied torque [N m]; ``NORM`` the parameter norms every ``norm_stride``
    steps, (ceil(n / stride), N) (None unless asked for).
    """

    reference: object
    phase: str
    TW: np.ndarray
    TV: np.ndarray
    QT: np.ndarray
    QM: np.ndarray | None
    QDM: np.ndarray | None
    E: np.ndarray
    FB: np.ndarray
    FF: np.ndarray
    TAU: np.ndarray
    NORM: np.ndarray | None
    m: int
    stops: list[Stop] = field(default_factory=list)
    online: list[bool] = field(default_factory=list)  # per group: learning every step, as the segment began

    @property
    def complete(self) -> bool:
        return self.m == self.QT.shape[0]


#: What the engine hands the watch after each block: ``watch(segment, k0, k1) -> end the segment?``
Watch = Callable[[Segment, int, int], bool]


class Engine:
    """N arms in closed loop, stepped together (module docstring: the step).

    Parameters
    ----------
    physics : OneArm or ManyArms
    groups : sequence of Group
        Contiguous slices covering the arm axis, in order.
    feedbacks : sequence of PDFeedback
        Per arm: the fixed gains and the delay the feedback is told.
    stages : ArmStages
        Per arm: sensing and drive (:mod:`fel_mj.arm.hardware`).
    measured : bool
        Keep the measured state of every step (a single run's TrialData; a batch needs it only
        for a trial-wise learner's ``end_trial``).
    norm_stride : int
        Record the parameter norms every this many steps (0: not at all).
    """

    def __init__(self, physics, groups: Sequence[Group], feedbacks, stages, *, measured: bool = False,
                 norm_stride: int = 0) -> None:
        self.physics, self.groups, self.feedbacks, self.stages = physics, list(groups), list(feedbacks), stages
        n = physics.n_arms
        if len(self.feedbacks) != n or sum(g.arms.stop - g.arms.start for g in self.groups) != n:
            raise ConfigError(f"an engine of {n} arms needs {n} feedbacks and groups that cover them")
        self.kp = np.array([f.kp for f in self.feedbacks], dtype=float)
        self.kd = np.array([f.kd for f in self.feedbacks], dtype=float)
        self.limits = physics.limits
        self.alive = np.ones(n, dtype=bool)
        self.frozen = np.zeros(n, dtype=bool)
        self.measured = measured or any(not g.learner.online for g in self.groups)
        self.norm_stride = int(norm_stride)
        self._u, self._dqd = np.zeros((n, 2)), np.zeros((n, 2))

    # ---------------------------------------------------------------- per run
    def start(self, q0, qd0, dt: float) -> None:
        """Every arm at rest (or moving) at ``q0``, ``qd0``; the learners start their run (``reset``)."""
        for g in self.groups:
            g.learner.reset(dt)
        self.physics.start(q0, qd0, self.stages.coulomb)
        self.stages.start(q0, qd0)

    # ---------------------------------------------------------------- per segment
    def segment(self, reference, *, phase: str, learn: bool, watch: Watch | None = None,
                stride: int | None = None) -> Segment:
        """Run one segment of every arm (``watch`` after every ``stride`` steps); its arrays."""
        seg = self._plan(reference, phase, learn)
        n = reference.n_steps
        stride = n if stride is None or stride < 1 else int(stride)
        k = 0
        while k < n:
            k1 = min(n, k + stride)
            m = self._steps(seg, k, k1)
            seg.m = m
            if m < k1 or (watch is not None and watch(seg, k, m)):  # every arm stopped, or the watch ends it
                break
            k = k1
        where = f"after the {phase} segment"
        for g in self.groups:
            check_state(g.learner, where)
        self._end_trial(seg, reference, phase)
        for g in self.groups:
            check_state(g.learner, f"after its end_trial() of the {phase} segment")
        return seg

    def _plan(self, reference, phase: str, learn: bool) -> Segment:
        """plan: each group's targets, fixed feedforward and learning flags; the segment's arrays."""
        n, n_arms, dt = reference.n_steps, self.physics.n_arms, reference.dt
        e = lambda: np.empty((n, n_arms, 2))  # noqa: E731
        stride = self.norm_stride
        TW, TV, QT, TAU = self._pooled(n)
        seg = Segment(reference=reference, phase=phase, TW=TW, TV=TV, QT=QT,
                      QM=e() if self.measured else None, QDM=e() if self.measured else None,
                      E=e(), FB=e(), FF=e(), TAU=TAU, m=n,
                      NORM=np.empty(((n + stride - 1) // stride, n_arms)) if stride else None)
        for g in self.groups:
            L = g.learner  # a return path is learned only by a learner that learns_returns
            g.targets = check_targets(L, L.prepare(reference, learn=learn and (phase == "write" or L.learns_returns)),
                                      n)
            j = g.arms.start
            while j < g.arms.stop:  # one broadcast per run of arms whose feedback is told the same delay
                j1 = j + 1
                while j1 < g.arms.stop and self.feedbacks[j1].sensor_delay == self.feedbacks[j].sensor_delay:
                    j1 += 1
                wq, wqd = self.feedbacks[j].delayed_targets(*g.targets, dt)
                seg.TW[:, j:j1] = wq[:, None, :]
                seg.TV[:, j:j1] = wqd[:, None, :]
                j = j1
            g.plan = L.static_plan()
            check_plan(L, g.plan, n)
            g.hook = _first_hook(g)
            self._flags(g)
            seg.online.append(g.online)
        return seg

    def _pooled(self, n: int) -> tuple[np.ndarray, ...]:
        """The targets, true angles and torques of a segment of n steps: arrays the engine reuses from
        segment to segment in a batch (hundreds of MB of fresh pages a segment otherwise); a single arm's,
        and what a learner is handed (e, u_ff, u_fb, the measurements), are new each segment."""
        shape = (n, self.physics.n_arms, 2)
        if self.physics.n_arms == 1:
            return tuple(np.empty(shape) for _ in range(4))
        pool = getattr(self, "_pool", {})
        if n not in pool:
            pool[n] = tuple(np.empty(shape) for _ in range(4))
            self._pool = pool
        return pool[n]

    def _flags(self, g: Group) -> None:
        """A group's learning flags and masked rows now (per segment, and after every watch)."""
        L = g.learner
        g.online = L.online and L.learning
        g.freeze_sat = g.online and bool(getattr(L, "freeze_on_saturation", False))
        bad = ~self.alive[g.arms] | self.frozen[g.arms]
        g.masked = bad if bad.any() else None

    def _steps(self, seg: Segment, k0: int, k1: int) -> int:
        """Steps [k0, k1) of every arm (module docstring); the steps run (fewer if every arm stopped)."""
        ph, st, groups = self.physics, self.stages, self.groups
        qt, qdt, ctrl, fl = ph.qpos, ph.qvel, ph.ctrl, ph.frictionloss
        kp, kd, u, dqd = self.kp, self.kd, self._u, self._dqd
        TW, TV, QT, QM, QDM, E, FB, FF, TAU = (seg.TW, seg.TV, seg.QT, seg.QM, seg.QDM, seg.E, seg.FB, seg.FF,
                                               seg.TAU)
        for g in groups:
            self._flags(g)
        st.block(k0, k1)                                       # the block's draws, every arm
        learning = [g for g in groups if g.online]
        dead = ~self.alive if not self.alive.all() else None
        ph.only(self.alive)
        norms, stride = seg.NORM, self.norm_stride
        k = k0
        try:  # (no cost per step) the step a learner's error or a broken contract stopped at
            for k in range(k0, k1):
                QT[k] = qt
                mq, mqd = st.sense(k, qt, qdt)                     # sensing
                if QM is not None:
                    QM[k] = mq
                    QDM[k] = mqd
                e, fb = E[k], FB[k]                                # feedback: u_fb = K_P e + K_D de/dt
                np.subtract(TW[k], mq, out=e)
                np.multiply(kp, e, out=fb)
                np.subtract(TV[k], mqd, out=dqd)
                np.multiply(kd, dqd, out=dqd)
                np.add(fb, dqd, out=fb)
                ff = FF[k]                                         # learner: u_ff(k), the plan's or the hook's
                for g in groups:
                    ff[g.arms] = g.plan[k] if g.plan is not None else g.hook(k)
                np.add(ff, fb, out=u)
                if dead is not None:
                    u[dead] = 0.0
                # one reduction finds a non-finite command (NaN and inf propagate into the sum)
                if not math.isfinite(np.add.reduce(u, axis=None)):
                    if self._nonfinite(seg, k, u):
                        return k
                    dead = ~self.alive
                for g in learning:                                 # the teaching signal u_fb (001 eq. (7))
                    self._learn(g, k, fb, u)
                if norms is not None and k % stride == 0:
                    for g in groups:
                        norms[k // stride, g.arms] = g.learner.param_norm()
                ctrl[:] = st.drive(k, u, qt, TAU[k])               # drive
                st.friction(qdt, fl)
                bad = ph.step()                                    # physics
                if bad and self._stop(seg, k + 1, bad):
                    return k + 1
                if bad:
                    dead = ~self.alive
                    ph.only(self.alive)
            return k1
        except BaseException as exc:
            mark_step(exc, k)
            raise

    def _learn(self, g: Group, k: int, fb: np.ndarray, u: np.ndarray) -> None:
        """learn(k, u_fb) of one group; the rows that must not learn this step keep their parameters."""
        sl, L = g.arms, g.learner
        mask = g.masked
        dropped = self.stages.dropped
        if dropped is not None:
            mask = dropped[sl] if mask is None else (mask | dropped[sl])
        if g.freeze_sat:
            sat = (np.abs(u[sl]) >= self.limits[sl]).any(axis=1)
            mask = sat if mask is None else (mask | sat)
        if mask is None or not mask.any():
            L.learn(k, fb[sl])
        elif not mask.all():
            rows = np.flatnonzero(mask)
            kept = {name: v[rows].copy() for name, v in L.p.items()}
            L.learn(k, fb[sl])
            for name, v in kept.items():
                L.p[name][rows] = v

    def _nonfinite(self, seg: Segment, k: int, u: np.ndarray) -> bool:
        """A non-finite command at step k: those arms stop (torque 0). True: no arm is left."""
        bad = np.flatnonzero(~np.isfinite(u).all(axis=1) & self.alive)
        reasons = [(int(j), f"non-finite torque in the {seg.phase} segment at step {k} "
                            f"(u = {u[j].tolist()} N m)") for j in bad]
        if self._stop(seg, k, reasons):
            return True
        u[~self.alive] = 0.0
        self.physics.only(self.alive)
        return False

    def _stop(self, seg: Segment, k: int, reasons) -> bool:
        """Stop arms (their torque is 0 from now on, their learning too). True: no arm is left."""
        for j, why in reasons:
            if self.alive[j]:
                self.alive[j] = False
                seg.stops.append(Stop(arm=j, step=k, reason=why))
        for g in self.groups:
            self._flags(g)
        return not self.alive.any()

    def _end_trial(self, seg: Segment, reference, phase: str) -> None:
        """After a complete scored segment (or return, for a learner that learns_returns): the trial-wise
        learners learn from it (``end_trial``)."""
        if not seg.complete:
            return
        for g in self.groups:
            L, sl = g.learner, g.arms
            if not (L.learning and not L.online and (phase == "write" or L.learns_returns)):
                continue
            self._flags(g)
            if g.masked is not None and g.masked.all():
                continue
            fb = seg.FB[:, sl] if g.masked is None else np.where(g.masked[None, :, None], 0.0, seg.FB[:, sl])
            kept = None if g.masked is None else {k: v[g.masked].copy() for k, v in L.p.items()}
            tq, tqd = g.targets
            L.end_trial(TrialSignals(reference=reference, target_q=tq, target_qd=tqd, q=seg.QM[:, sl],
                                     qd=seg.QDM[:, sl], e=seg.E[:, sl], u_ff=seg.FF[:, sl], u_fb=fb,
                                     kp=self.kp[sl], kd=self.kd[sl], phase=phase))
            for name, v in (kept or {}).items():
                L.p[name][g.masked] = v
