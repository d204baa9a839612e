"""The data that flows out of the arm's trial loop, and the listener protocol.

This module is the contract between :mod:`fel_mj.arm` (which produces these
objects) and :mod:`fel_mj.record` (which subscribes to them). It imports only
numpy. Listeners receive whole trials as arrays, never one call per control
step (DESIGN.md, "The loop").

Conventions: SI units inside (m, rad, s, N m); ``N`` is the number of control
steps of a segment; joint arrays are ``(N, 2)`` with column 0 the shoulder and
column 1 the elbow; Cartesian arrays are ``(N, 2)`` with columns (x, y) in the
arm's base frame (x to the right, y away from the writer, z up: a top view
looks down -z with x right and y up).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Reference",
    "SampledPlan",
    "TrialMetrics",
    "TrialData",
    "RunInfo",
    "RunSummary",
    "RunListener",
]

Phase = Literal["write", "return"]


def _frozen_array(x: Any, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    a = np.array(x, dtype=float, copy=True)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (N, {', '.join(map(str, shape_tail))}) "
                         f"instead of {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Reference:
    """A task for the arm, sampled at the control rate.

    Attributes
    ----------
    name : str
        What it is, e.g. ``"digit 8"`` or ``"ellipse"``.
    dt : float
        Control period [s].
    t : (N,) ndarray
        Time from the start of the segment [s], ``t[i] = i * dt``.
    pen : (N, 2) ndarray
        The intended pen path (x, y) [m] in the base frame (not prefiltered).
    q, qd, qdd : (N, 2) ndarray
        Joint angles [rad], velocities [rad/s], accelerations [rad/s^2] of the
        path from analytic inverse kinematics.
    meta : mapping
        The parameters that made it (size, position, writing time, elbow, ...),
        JSON-serializable.
    """

    name: str
    dt: float
    t: np.ndarray
    pen: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        t = np.array(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
        t.setflags(write=False)
        object.__setattr__(self, "t", t)
        for name in ("pen", "q", "qd", "qdd"):
            a = _frozen_array(getattr(self, name), (2,), name)
            if a.shape[0] != t.size:
                raise ValueError(f"{name} has {a.shape[0]} samples but t has {t.size}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} has non-finite entries")
            object.__setattr__(self, name, a)

    @property
    def n_steps(self) -> int:
        return int(self.t.size)

    @cached_property
    def sampled(self) -> "SampledPlan":
        """The plan on the control grid: what the sampled arm does when it follows ``q`` exactly.

        See :class:`SampledPlan`. Computed once per reference (read-only arrays).
        """
        return SampledPlan.of(self.q, self.qd, self.qdd, self.dt)

    @property
    def duration(self) -> float:
        """Duration of the segment [s]."""
        return float(self.t[-1] - self.t[0])


@dataclass(frozen=True)
class SampledPlan:
    r"""The plan as the sampled loop sees it: velocities and accelerations on the control grid.

    A digital controller holds its torque over each control period dt, and measures the velocity
    as a backward difference of the angle (an encoder), or as MuJoCo's ``qvel``, which its
    semi-implicit integrator (q(k+1) = q(k) + dt v(k+1)) makes exactly that difference. An arm that
    follows the plan q(k) exactly therefore has, at sample k,

    .. math::

        v(k) = \frac{q(k) - q(k-1)}{\Delta t}, \qquad
        a(k) = \frac{v(k+1) - v(k)}{\Delta t} = \frac{q(k+1) - 2 q(k) + q(k-1)}{\Delta t^2},

    v(k) lagging the continuous q_d'(k) by dt/2 and a(k) the acceleration over the step the torque
    of sample k must produce. A feedback that compares the measured velocity with q_d'(k) fights
    that half-sample lag at every step (on the 8: about 0.8 % of the PD error, the floor of an
    exact continuous-time inverse model); compared with v(k) it sees zero at exact tracking.
    The first and last samples are extended with the continuous derivatives (q(-1) = q(0) - dt
    q_d'(0), v(N) = v(N-1) + dt q_d''(N-1)), so a plan that starts or ends at rest stays at rest.

    Attributes
    ----------
    qd : (N, 2) ndarray [rad/s]
        v(k), the backward difference.
    qdd : (N, 2) ndarray [rad/s^2]
        a(k), the central second difference.
    qd_next : (N, 2) ndarray [rad/s]
        v(k+1) = v(k) + dt a(k): the velocity at the end of step k.
    """

    qd: np.ndarray
    qdd: np.ndarray
    qd_next: np.ndarray

    @classmethod
    def of(cls, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, dt: float) -> "SampledPlan":
        q = np.asarray(q, dtype=float)
        prev = q[0] - dt * np.asarray(qd, dtype=float)[0]
        v = np.diff(q, axis=0, prepend=prev[None]) / dt          # v(k), k = 0..N-1
        v_end = v[-1] + dt * np.asarray(qdd, dtype=float)[-1]
        vn = np.concatenate([v[1:], v_end[None]])                # v(k + 1)
        a = (vn - v) / dt
        for x in (v, a, vn):
            x.setflags(write=False)
        return cls(qd=v, qdd=a, qd_next=vn)


@dataclass(frozen=True)
class TrialMetrics:
    """What one writing trial achieved (computed after the trial, never per step).

    Attributes
    ----------
    pen_error_rms_mm, pen_error_max_mm : float
        RMS and max Cartesian distance between the pen and the intended path [mm].
    joint_error_rms_rad : float
        RMS over time and joints of ``q_ref - q`` [rad].
    feedback_share : float
        ``||u_fb|| / (||u_ff|| + ||u_fb||)`` with 2-norms over the whole trial:
        1 for feedback alone; it falls as the feedforward takes over.
    param_norm : float
        Frobenius norm of the learned parameters at the end of the trial (0 if none).
    torque_peak : float
        Largest absolute joint torque applied [N m].
    """

    pen_error_rms_mm: float
    pen_error_max_mm: float
    joint_error_rms_rad: float
    feedback_share: float
    param_norm: float
    torque_peak: float

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}

    def describe(self, index: int) -> str:
        """The one-line trial-end event every listener receives (``"trial 3 done: ..."``).

        ``index`` is the trial's 0-based index; the text numbers trials from 1, as every table,
        log and figure does.
        """
        return (f"trial {index + 1} done: pen error rms {self.pen_error_rms_mm:.3f} mm, "
                f"max {self.pen_error_max_mm:.3f} mm, joint error rms {self.joint_error_rms_rad:.2e} rad, "
                f"feedback share {self.feedback_share:.3f}, param norm {self.param_norm:.4g}, "
                f"torque peak {self.torque_peak:.3f} N m")


@dataclass(frozen=True)
class TrialData:
    """Every signal of one segment of a run, in one batch.

    A run alternates ``"write"`` segments (scored trials) and ``"return"``
    segments (the unscored smooth path back to the start).

    Attributes
    ----------
    index : int
        Trial index, 0-based; a return segment carries the index of the trial it follows.
    phase : {"write", "return"}
    t : (N,) ndarray
        Simulation time since the start of the run [s] (monotonic over the run).
    q, qd : (N, 2) ndarray
        Measured joint angles [rad] and velocities [rad/s] (what the controller saw).
    q_ref, qd_ref : (N, 2) ndarray
        The joint reference [rad], [rad/s] (the intended path, not prefiltered).
    tau, tau_ff, tau_fb : (N, 2) ndarray
        Applied torque (after the motor limits), feedforward and feedback parts [N m].
    pen, pen_ref : (N, 2) ndarray
        Pen position and intended pen position (x, y) [m].
    e : (N, 2) ndarray
        The error the controller fed back (target minus measurement) [rad].
    param_norm : (N,) ndarray
        Norm of the learned parameters at each step (0 for a controller that does not learn).
    params : mapping of str to ndarray
        Snapshot of the learned parameters at the end of the segment.
    metrics : TrialMetrics or None
        Set for ``"write"`` segments, None for ``"return"`` ones.
    """

    index: int
    phase: Phase
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    tau: np.ndarray
    tau_ff: np.ndarray
    tau_fb: np.ndarray
    pen: np.ndarray
    pen_ref: np.ndarray
    e: np.ndarray
    param_norm: np.ndarray
    params: Mapping[str, np.ndarray] = field(default_factory=dict)
    metrics: TrialMetrics | None = None

    @property
    def n_steps(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class RunInfo:
    """What a listener needs to know before the first trial.

    Attributes
    ----------
    run_dir : str
        The run's folder under ``logs/`` (created by the caller, never reused).
    task : str
        Short task name, e.g. ``"digit-8"`` or ``"ellipse"``.
    controller : str
        Controller name, e.g. ``"mimo-fel"``.
    config : mapping
        The full resolved configuration (JSON-serializable).
    model_xml_path : str
        The MJCF file the run used (attached to the log, source of the URDF).
    joint_names : tuple of str
        MuJoCo joint names, in controller order.
    link_lengths : (2,) tuple of float
        Upper arm and forearm lengths [m] (shoulder to elbow, elbow to pen).
    dt : float
        Control period [s].
    seed : int or None
    version : str
        fel_mj version.
    git_commit : str or None
    """

    run_dir: str
    task: str
    controller: str
    config: Mapping[str, Any]
    model_xml_path: str
    joint_names: tuple[str, ...]
    link_lengths: tuple[float, float]
    dt: float
    seed: int | None
    version: str
    git_commit: str | None


@dataclass(frozen=True)
class RunSummary:
    """The end of a run: per-trial metrics, and the learned parameters."""

    trials: tuple[TrialMetrics, ...]
    params: Mapping[str, np.ndarray]
    wall_time_s: float
    sim_time_s: float


@runtime_checkable
class RunListener(Protocol):
    """Subscribes to a run. All calls come from the loop's thread, in this order:

    ``on_run_start`` once; then per segment ``on_segment`` (write, return, write,
    ...), with ``on_event`` anywhere between; ``on_run_end`` once, also when the
    run fails (then ``error`` is the exception and ``summary`` is None).
    A listener must not raise out of ``on_run_end``.
    """

    def on_run_start(self, info: RunInfo) -> None: ...

    def on_segment(self, segment: TrialData) -> None: ...

    def on_event(self, t: float, level: str, message: str) -> None: ...

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None: ...
