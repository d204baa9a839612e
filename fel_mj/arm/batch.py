"""Many arm-runs of one task, stepped together on the engine (:mod:`fel_mj.arm.engine`).

A batch runs N arm-runs of one task together. Each arm has its own configuration
(a :class:`~fel_mj.arm.api.RunConfig`: learner and its options, alpha, PD gains, sensor
delay told or not, noise and its seed, hardware profile) and its own model (a variant from
:mod:`fel_mj.arm.variants`: masses, damping, a tool). Per control step the engine makes a
few numpy calls over the (N, 2) state and one C call steps every arm on the batch's threads::

    sensing (each arm's delay, noise, encoder, velocity estimate) -> u_fb = K_P e + K_D de
    -> u_ff from each learner group -> learn from u_fb -> drive (each arm's lost frames, jitter,
    current loop, k_t, ripple, limits) -> Batch.step()

Arms with the same learner class, options and told delay form a *group*: one learner
instance with ``n_arms`` rows (each with its own alpha), so the learners' code is the
one the single arm runs (:mod:`fel_mj.arm.learners`), never a second implementation.

The results equal single-arm runs (:func:`fel_mj.arm.loop.run_trials`) on every profile:
the same engine (a single run on a profile with per-step stages is this engine with one
arm), the same draws (one generator per arm, seeded as the single run is), the same
sensors and return paths; ``tests/test_batch.py`` checks per-trial metrics and final
parameters to 1e-9 relative.

The divergence supervisor watches every arm beside the loop (:mod:`fel_mj.arm.supervisor`,
every ``check_ms`` and at each trial's end). An arm that trips, or diverges (a non-finite
torque or parameter, a MuJoCo instability), is stopped: its torque is held at zero, its
learning stops, it gets back its last good parameters, its row says where and why; the
other arms go on. With ``action="freeze"`` a tripped arm goes on with its last good
parameters, learning no more, as a single run does; a second trip stops it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from fel_mj.arm.engine import Engine, Group, ManyArms, Segment
from fel_mj.arm.hardware import ArmStages
from fel_mj.arm.learners import learner_class
from fel_mj.arm.metrics import arms_trial_metrics
from fel_mj.arm.sensors import SensorOptions, check_delay
from fel_mj.arm.types import Reference, TrialMetrics
from fel_mj.errors import ConfigError

__all__ = ["BatchArmResult", "run_batch"]


@dataclass
class BatchArmResult:
    """What one arm of a batch achieved.

    Attributes
    ----------
    trials : list of TrialMetrics
        One per finished scored trial (fewer than asked if the arm was stopped).
    params : dict of str to ndarray
        The arm's learned parameters at the end (no arm axis): its last good ones if it tripped.
    alpha : float or None
        The adaptation gain the learner used.
    diverged : bool
        The arm was stopped, or (``frozen``) the supervisor froze its learning.
    reason : str
        Why ("" when it did not diverge).
    diverged_trial : int or None
        The trial in (or after) which it was stopped or frozen.
    frozen : bool
        The supervisor froze its learning (``action="freeze"``) and it went on to the last trial.
    """

    trials: list[TrialMetrics] = field(default_factory=list)
    params: dict[str, np.ndarray] = field(default_factory=dict)
    alpha: float | None = None
    diverged: bool = False
    reason: str = ""
    diverged_trial: int | None = None
    frozen: bool = False


def _group_key(config) -> tuple:
    from fel_mj.arm.api import _sensor_delay

    cls = learner_class(config.controller)
    opts = tuple(sorted((k, repr(v)) for k, v in config.controller_options.items()))
    # arms of one group share a learner instance: the same class, options and told delay
    return (cls.__module__, cls.__qualname__, opts, _sensor_delay(config))


def run_batch(reference: Reference, configs: Sequence, *, models: Sequence | None = None,
              trials: int | None = None, nthread: int = 0, return_duration: float | None = None,
              learn: bool = True, supervisor=None, params: Sequence | None = None) -> list[BatchArmResult]:
    """Run N arm-runs of one task in one ``mujoco.batch.Batch``.

    Parameters
    ----------
    reference : Reference
        The task, shared by every arm.
    configs : sequence of RunConfig
        One per arm: learner (``controller``, ``controller_options``, ``alpha``), ``kp``,
        ``kd``, ``delay_ms``, ``delay_compensation``, ``noise_std``, ``seed``, ``hardware``.
        Their ``trials``, ``return_duration`` and ``supervisor`` must agree (or are given here).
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
    supervisor : Supervisor or mapping, optional
        The divergence thresholds and action (default: the configs').
    params : sequence of mapping, optional
        One per arm: the parameters its learner starts from (as :meth:`Learner.arm_params`
        gives them, e.g. a BatchArmResult's ``params``), or None for the learner's own start;
        with ``learn=False`` they are replayed frozen.

    Returns
    -------
    list of BatchArmResult, in the order of ``configs``.
    """
    from fel_mj.arm.api import _arm_of, resolve_seed
    from fel_mj.arm.supervisor import Supervisor

    configs = [resolve_seed(c) for c in configs]
    n_arms = len(configs)
    if n_arms == 0:
        raise ConfigError("a batch needs at least one arm")
    sups = {Supervisor.from_option(c.supervisor) for c in configs}
    if supervisor is None and len(sups) > 1:
        raise ConfigError("every arm of a batch needs the same supervisor (give supervisor= to run_batch)")
    sup = Supervisor.from_option(supervisor) if supervisor is not None else sups.pop()
    trials = configs[0].trials if trials is None else trials
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ConfigError(f"trials must be a positive integer, got {trials!r}")
    if return_duration is None:
        return_duration = configs[0].return_duration
        if any(c.return_duration != return_duration for c in configs):
            raise ConfigError("every arm of a batch needs the same return_duration")
    if models is None:  # one ArmModel per distinct file: arms on the same model share it
        by_file: dict = {}
        models = [by_file[c.model] if c.model in by_file else by_file.setdefault(c.model, _arm_of(c))
                  for c in configs]
    arms = list(models)
    if len(arms) != n_arms:
        raise ConfigError(f"a batch of {n_arms} arms needs {n_arms} models, got {len(arms)}")
    for a in arms:
        if abs(a.timestep - reference.dt) > 1e-12:
            raise ConfigError(f"reference dt {reference.dt} s must equal every model's timestep, got {a.timestep} s")
    for c in configs:
        check_delay(c.delay_ms, reference)
    order, groups = _groups(configs, arms)
    if params is not None:
        if len(params) != n_arms:
            raise ConfigError(f"a batch of {n_arms} arms needs {n_arms} parameter sets, got {len(params)}")
        _load(groups, [params[m] for m in order])
    batch = _Batch(reference, [configs[m] for m in order], [arms[m] for m in order], groups, nthread=nthread,
                   supervisor=sup, trials=int(trials), return_duration=float(return_duration))
    results = batch.run(learn)
    out: list[Any] = [None] * n_arms
    for pos, m in enumerate(order):
        out[m] = results[pos]
    return out


def _groups(configs, arms) -> tuple[list[int], list[Group]]:
    """The arms in group order (contiguous slices of one learner class, options and told delay), and the
    groups: one learner each, every arm with its own alpha (given, or the default lowered for its delay)."""
    from fel_mj.arm.api import build_learner

    keys = [_group_key(c) for c in configs]
    order = sorted(range(len(configs)), key=lambda i: (keys.index(keys[i]), i))
    groups: list[Group] = []
    i = 0
    while i < len(order):
        j = i
        while j < len(order) and keys[order[j]] == keys[order[i]]:
            j += 1
        members = order[i:j]
        c0 = configs[members[0]]
        alpha = None
        if build_learner(c0, arms[members[0]]).alpha is not None:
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
        needs_model = learner_class(c0.controller).needs_model
        learner = build_learner(c0, [arms[m] for m in members] if needs_model else arms[members[0]],
                                alpha=alpha, n_arms=len(members))
        groups.append(Group(slice(i, j), learner))
        i = j
    return order, groups


def _load(groups: list[Group], params: Sequence) -> None:
    """Each arm's start parameters into its row of its group's learner (None: the learner's own)."""
    from fel_mj.errors import ParameterError

    for g in groups:
        L = g.learner
        rows = params[g.arms]
        if all(p is None for p in rows):
            continue
        full = L.params()
        given = [p for p in rows if p is not None]
        for name in full:
            for p in given:
                if name not in p:
                    raise ParameterError(f"{L.name} parameters need the key {name!r}, got {sorted(p)}")
            shapes = {np.shape(p[name]) for p in given}
            if len(shapes) > 1:
                raise ParameterError(f"{L.name} parameter {name!r}: the arms of one batch group need one shape, "
                                     f"got {sorted(shapes)}")
            shape = shapes.pop()
            if full[name].shape[1:] != shape:
                # a learner whose parameter shapes follow what it learned (ILC: the trained task's length):
                # every arm's rows in the given shape, an arm given none starting from zeros
                full[name] = np.zeros((L.n_arms, *shape))
            for r, p in enumerate(rows):
                if p is not None:
                    full[name][r] = np.asarray(p[name], dtype=float)
        L.load_params(full)


class _Batch:
    """A batch's run: the engine, the watch beside it, and what each arm achieved (in group order)."""

    def __init__(self, reference: Reference, configs, arms, groups: list[Group], *, nthread: int, supervisor,
                 trials: int, return_duration: float) -> None:
        from fel_mj.arm.api import build_feedback, hardware_profile
        from fel_mj.arm.loop import resolve_hardware
        from fel_mj.arm.references import transfer_reference

        self.reference, self.configs, self.groups, self.trials = reference, configs, groups, trials
        dt = reference.dt
        # each arm's profile and sensors exactly as run_task hands them to run_trials (once per distinct one)
        memo: dict = {}

        def resolved_of(c):
            key = (repr(c.hardware), c.delay_ms, c.noise_std)
            if key not in memo:
                memo[key] = resolve_hardware(hardware_profile(c), SensorOptions(delay_ms=c.delay_ms,
                                                                                noise_std=c.noise_std))
            return memo[key]

        resolved = [resolved_of(c) for c in configs]
        stages = ArmStages([p for p, _ in resolved], [s for _, s in resolved],
                           [np.random.default_rng(c.seed) for c in configs], dt,
                           [a.torque_limits for a in arms], [a.model.dof_frictionloss for a in arms])
        physics = ManyArms(arms, nthread, friction_per_step=stages.stribeck is not None)
        self.engine = Engine(physics, groups, [build_feedback(c) for c in configs], stages)
        self.watch = supervisor.watch(dt, physics.limits, physics.link_lengths, len(configs))
        self.sup = supervisor
        self.link_lengths = physics.link_lengths
        self.return_path = None
        if trials > 1:
            self.return_path = transfer_reference(reference.q[-1], reference.q[0], duration=return_duration, dt=dt)
        self.results = [BatchArmResult() for _ in configs]
        self.good: list[dict[str, np.ndarray]] = []  # the last good parameters, per group (arm axis)

    def run(self, learn: bool) -> list[BatchArmResult]:
        e, ref = self.engine, self.reference
        e.start(ref.q[0], ref.qd[0], ref.dt)
        self.good = [g.learner.params() for g in self.groups]
        for trial in range(self.trials):
            self._snapshot()
            self._segment(ref, "write", trial, learn)
            if trial + 1 < self.trials and e.alive.any():  # learned by a learner that learns_returns
                self._segment(self.return_path, "return", trial, learn)
        for g in self.groups:
            for r, j in enumerate(range(g.arms.start, g.arms.stop)):
                self.results[j].params = g.learner.arm_params(r)
                self.results[j].alpha = None if g.learner.alpha is None else float(g.learner.alpha[r])
        return self.results

    def _segment(self, ref: Reference, phase: str, trial: int, learn: bool) -> None:
        """One segment of every arm, watched every ``check_ms``; then its end-of-segment checks."""
        e, w = self.engine, self.watch
        w.begin(ref, index=trial, phase=phase, t0=0.0, keep_pen_error=phase == "write")

        def block(s: Segment, k0: int, k1: int) -> bool:
            if w.checks:
                for j, trip in w.check_arms(s.QT[k0:k1], s.TAU[k0:k1], k1, alive=e.alive).items():
                    self._trip(j, trip.reason, trial)
            return False  # a batch never ends a segment early: the other arms go on

        seg = e.segment(ref, phase=phase, learn=learn, watch=block, stride=w.stride)
        for st in seg.stops:  # the engine's own: a non-finite torque, MuJoCo stopped the simulation
            self._restore(st.arm)
            self._fail(st.arm, trial, st.reason)
        for j, why in e.physics.diverged():
            self._stop(j, trial, f"{why} in the {phase} segment")
        for g in self.groups:
            ok = g.learner.finite()
            for r, j in enumerate(range(g.arms.start, g.arms.stop)):
                if e.alive[j] and not ok[r]:
                    self._stop(j, trial, f"the learned parameters became non-finite in the {phase} segment")
        if phase == "write":
            self._score(seg, trial, learn)

    def _score(self, seg: Segment, trial: int, learn: bool) -> None:
        """Every arm's metrics of a write segment at once (time-major arrays), and the trial-end checks."""
        e, w, ref, n = self.engine, self.watch, self.reference, seg.m
        QT = seg.QT[:n]
        pen = dist = None
        if w.pen_error is not None and w.k0 == n:  # the supervisor's checks computed every pen error
            dist = w.pen_error[:n]
        else:
            l1, l2 = self.link_lengths[:, 0], self.link_lengths[:, 1]  # each arm its own geometry
            q1 = QT[..., 0]
            q12 = q1 + QT[..., 1]
            pen = np.empty_like(QT)
            pen[..., 0] = l1 * np.cos(q1) + l2 * np.cos(q12)  # forward kinematics (kinematics.forward)
            pen[..., 1] = l1 * np.sin(q1) + l2 * np.sin(q12)
        norms = np.concatenate([g.learner.param_norm() for g in self.groups])
        metrics = arms_trial_metrics(pen=pen, pen_ref=ref.pen[:n], q=QT, q_ref=ref.q[:n], tau_ff=seg.FF[:n],
                                     tau_fb=seg.FB[:n], tau=seg.TAU[:n], param_norm=norms, dist=dist)
        for j, m in enumerate(metrics):
            if not e.alive[j]:
                continue
            res = self.results[j]
            res.trials.append(m)
            if not all(math.isfinite(v) for v in m.as_dict().values()):
                self._stop(j, trial, "non-finite metrics")
                continue
            _, trip = self.watch.end_trial(trial, m, res.trials[:-1], seg.TAU[:n, j],
                                           learning=learn and not e.frozen[j], t=0.0, arm=j)
            if trip is not None:
                self._trip(j, trip.reason, trial)

    # ---------------------------------------------------------------- what a trip does to one arm
    def _snapshot(self) -> None:
        """At a trial's start: every arm that still learns has good parameters (for a later trip)."""
        e = self.engine
        for i, g in enumerate(self.groups):
            rows = e.alive[g.arms] & ~e.frozen[g.arms]
            good = self.good[i]
            if rows.all() or any(good[k].shape != v.shape for k, v in g.learner.p.items()):
                self.good[i] = g.learner.params()
                continue
            for name, v in g.learner.p.items():
                good[name][rows] = v[rows]

    def _restore(self, j: int) -> None:
        for g, good in zip(self.groups, self.good):
            if g.arms.start <= j < g.arms.stop:
                r = j - g.arms.start
                for name, v in g.learner.p.items():
                    v[r] = good[name][r]

    def _trip(self, j: int, reason: str, trial: int) -> None:
        """The supervisor tripped on arm j: freeze it (once, with ``action="freeze"``) or stop it."""
        e, res = self.engine, self.results[j]
        if self.sup.action == "freeze" and not e.frozen[j]:
            self._restore(j)
            e.frozen[j] = True
            res.diverged, res.frozen, res.reason, res.diverged_trial = True, True, reason, int(trial)
            self.watch.sat[j], self.watch.carry[j], self.watch.peak[j] = 0, 0, 0.0  # a fresh count
            return
        self._stop(j, trial, reason)

    def _stop(self, j: int, trial: int, reason: str) -> None:
        """Stop arm j: zero torque and no learning from the next step on, its last good parameters back."""
        if not self.engine.alive[j]:
            return
        self.engine.alive[j] = False
        self._restore(j)
        self._fail(j, trial, reason)

    def _fail(self, j: int, trial: int, reason: str) -> None:
        res = self.results[j]
        res.reason = f"{reason} (learning frozen before by: {res.reason})" if res.frozen else reason
        res.diverged, res.frozen, res.diverged_trial = True, False, int(trial)
