"""The divergence supervisor: it watches every run beside the recording, for every learner.

The loop (:mod:`fel_mj.arm.loop`) hands the supervisor what it records anyway. The
supervisor checks it in chunks of ``check_ms`` of simulated time (never per step),
and once more at each trial's end. It trips on any of:

- **non-finite values**: a torque, a state or a learned parameter that is NaN or inf
  (also when MuJoCo itself reports a diverged simulation);
- **a large pen error that lasts**: the pen more than ``pen_error_mm`` from the intended
  path for ``pen_error_ms`` in a row;
- **time at the torque limit**: more than ``saturation_fraction`` of a segment's steps
  with a motor at its limit (tripped as soon as the count passes it);
- **error growth trial over trial** (learning runs): a trial's RMS pen error above
  ``rms_growth`` times the previous trial's and above the first trial's.

On a trip, with ``action="stop"``, the segment ends at the check that tripped; its
arrays so far reach the listeners as a (shorter) TrialData, then an ``error`` event
names the trip, the learner gets back its **last good parameters** (those at the start
of the last trial that passed every check, the return after it included), and the
run raises :class:`~fel_mj.errors.DivergedError` (status ``"diverged"``). With
``action="freeze"`` the last good parameters are restored at once, learning stops for
the rest of the run, the run goes on frozen to its last trial (a second trip stops
it), and then raises DivergedError with the summary of every trial. A non-finite
physics state always stops the run.

It also gives the run's two warnings (below the trip levels): the pen error growing
by ``warn_rms_growth`` trial over trial, and time at the torque limit above
``warn_saturation_fraction``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from fel_mj.errors import ConfigError

__all__ = ["Supervisor", "SupervisorWatch", "Trip", "ROW"]

#: The loop's per-step record: 14 floats per step in this order (see loop.run_segment).
ROW = 14
_QT, _TAU = 4, 12  # offsets of the true angles and of the applied torques in a row


def _opt_positive(name: str, v, *, upper: float | None = None) -> float | None:
    if v is None:
        return None
    ok = not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v) \
        and v > 0 and (upper is None or v <= upper)
    if not ok:
        span = f"in (0, {upper:g}]" if upper is not None else "> 0"
        raise ConfigError(f"supervisor {name} must be a number {span} or None (off), got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Supervisor:
    """Thresholds of the divergence supervisor (module docstring: what each does). None turns a check off.

    Attributes
    ----------
    pen_error_mm : float or None [mm]
        Trip when the pen stays farther than this from the intended path ...
    pen_error_ms : float [ms]
        ... for this long in a row.
    saturation_fraction : float or None
        Trip when more than this fraction of a segment's steps has a motor at its limit.
    rms_growth : float or None
        Trip when a learning trial's RMS pen error exceeds this factor times the previous
        trial's (and the first trial's, and ``rms_floor_mm``).
    rms_floor_mm : float [mm]
        A trial whose RMS pen error stays below this neither trips nor warns for growth: a
        learner near the exact inverse tracks to micrometres, where a ratio of two tiny errors
        says nothing (default 1 um, well below an encoder count at the pen).
    nonfinite : bool
        Trip (instead of raising PhysicsError with nothing logged) on non-finite values.
    action : {"stop", "freeze"}
        What a trip does (module docstring).
    check_ms : float [ms]
        Simulated time between two in-segment checks: the latest a trip is seen (a check
        costs about as much as ten control steps, so it is not done every step).
    warn_rms_growth : float or None
        The warning's growth factor.
    warn_saturation_fraction : float or None
        The warning's fraction of steps at the torque limit.
    """

    pen_error_mm: float | None = 50.0
    pen_error_ms: float = 100.0
    saturation_fraction: float | None = 0.25
    rms_growth: float | None = 4.0
    rms_floor_mm: float = 1e-3
    nonfinite: bool = True
    action: str = "stop"
    check_ms: float = 500.0
    warn_rms_growth: float | None = 2.0
    warn_saturation_fraction: float | None = 0.01

    def __post_init__(self) -> None:
        put = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        put("pen_error_mm", _opt_positive("pen_error_mm", self.pen_error_mm))
        put("pen_error_ms", _opt_positive("pen_error_ms", self.pen_error_ms))
        if self.pen_error_ms is None:
            raise ConfigError("supervisor pen_error_ms must be a number > 0 (turn the check off with "
                              "pen_error_mm=None)")
        put("saturation_fraction", _opt_positive("saturation_fraction", self.saturation_fraction, upper=1.0))
        put("rms_growth", _opt_positive("rms_growth", self.rms_growth))
        floor = self.rms_floor_mm
        if floor is not None and floor != 0:
            floor = _opt_positive("rms_floor_mm", floor)
        put("rms_floor_mm", float(floor or 0.0))
        put("warn_rms_growth", _opt_positive("warn_rms_growth", self.warn_rms_growth))
        put("warn_saturation_fraction", _opt_positive("warn_saturation_fraction", self.warn_saturation_fraction,
                                                      upper=1.0))
        c = _opt_positive("check_ms", self.check_ms)
        if c is None:
            raise ConfigError("supervisor check_ms must be a number of milliseconds > 0")
        put("check_ms", c)
        if not isinstance(self.nonfinite, (bool, np.bool_)):
            raise ConfigError(f"supervisor nonfinite must be true or false, got {self.nonfinite!r}")
        put("nonfinite", bool(self.nonfinite))
        if self.action not in ("stop", "freeze"):
            raise ConfigError(f"supervisor action must be 'stop' or 'freeze', got {self.action!r}")

    @classmethod
    def off(cls) -> "Supervisor":
        """No trip at all (the warnings stay): the loop as it was before the supervisor."""
        return cls(pen_error_mm=None, saturation_fraction=None, rms_growth=None, nonfinite=False)

    @classmethod
    def from_option(cls, x: Any) -> "Supervisor":
        """None (the defaults), a Supervisor, or a mapping of its fields."""
        if x is None:
            return cls()
        if isinstance(x, cls):
            return x
        if not isinstance(x, Mapping):
            raise ConfigError(f"supervisor must be a Supervisor or a mapping of its fields, got {x!r}")
        known = [f.name for f in fields(cls)]
        bad = sorted(set(x) - set(known))
        if bad:
            raise ConfigError(f"supervisor has no option {', '.join(map(str, bad))} (accepted: {', '.join(known)})")
        return cls(**dict(x))

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def watch(self, dt: float, torque_limits, link_lengths, n_arms: int = 1) -> "SupervisorWatch":
        """The state of a run of ``n_arms`` arms (per-arm limits and link lengths, (N, 2) or (2,))."""
        return SupervisorWatch(self, dt, torque_limits, link_lengths, n_arms)


@dataclass(frozen=True)
class Trip:
    """One trip: what, where and when."""

    reason: str
    trial: int
    phase: str
    step: int
    t: float
    physics: bool = False  # a non-finite physics state (the run cannot go on)


class SupervisorWatch:
    """The supervisor's state over one run of N >= 1 arms (built by :meth:`Supervisor.watch`).

    The in-segment checks act on the arm axis (:meth:`check_arms`: (m, N, 2) arrays of the
    true angles and the applied torques of the steps since the last check), so a single run
    and a batch are watched by the same code. What a trip does is the caller's: a single run
    stops or freezes (the state below: last good parameters, events, trips), a batch stops
    or freezes that arm alone.
    """

    def __init__(self, sup: Supervisor, dt: float, torque_limits, link_lengths, n_arms: int = 1) -> None:
        self.sup = sup
        self.dt = float(dt)
        self.n_arms = int(n_arms)
        self.stride = max(1, int(round(sup.check_ms * 1e-3 / dt)))
        self.limits = np.broadcast_to(np.asarray(torque_limits, float), (self.n_arms, 2)) * (1.0 - 1e-9)
        ll = np.broadcast_to(np.asarray(link_lengths, float), (self.n_arms, 2))
        self.l1, self.l2 = ll[:, 0].copy(), ll[:, 1].copy()
        self.over_steps = None if sup.pen_error_mm is None else max(1, int(round(sup.pen_error_ms * 1e-3 / dt)))
        self.trip: Trip | None = None
        self.frozen = False
        self.good: dict[str, np.ndarray] | None = None
        self.good_trial = -1  # the parameters of self.good are those after trial good_trial (-1: the start)
        self.events: list[tuple[float, str, str]] = []  # (t, level, message) for the loop to emit
        self.tripped: list[Trip] = []  # trips that froze the learning (the run went on)
        self.stop = False  # a trip that ends the run

    # ---------------------------------------------------------------- per segment
    def begin(self, reference, *, index: int, phase: str, t0: float, keep_pen_error: bool = False) -> int:
        """Start a segment; returns the step of the first in-segment check (-1: none).

        ``keep_pen_error``: keep the pen error [m] the checks compute, (n, N) in :attr:`pen_error`
        (the batch's metrics reuse it rather than computing the arms' pens twice)."""
        pen = np.asarray(reference.pen)
        self.ref_x, self.ref_y = np.ascontiguousarray(pen[:, 0]), np.ascontiguousarray(pen[:, 1])
        self.n = reference.n_steps
        self.index, self.phase, self.t0 = index, phase, t0
        self.k0 = 0
        self.blocks: list[np.ndarray] = []  # the checked rows, converted once: the fast path reuses them
        self.sat = np.zeros(self.n_arms, dtype=np.int64)
        self.carry = np.zeros(self.n_arms, dtype=np.int64)
        self.peak = np.zeros(self.n_arms)
        self.sat_max = None if self.sup.saturation_fraction is None else self.sup.saturation_fraction * self.n
        self.next = self.stride if self.checks else -1
        keep = keep_pen_error and self.sup.pen_error_mm is not None
        self.pen_error = np.empty((self.n, self.n_arms)) if keep else None
        return self.next

    @property
    def checks(self) -> bool:
        """Whether any in-segment check is on (pen error or time at the torque limit)."""
        return self.sup.pen_error_mm is not None or self.sup.saturation_fraction is not None

    def check(self, rows: list, k: int, learner=None) -> Trip | None:
        """One arm's steps [k0, k) recorded in ``rows`` (the single-arm fast path's flat list,
        :data:`ROW` floats per step): :meth:`check_arms` of them.

        The converted rows are kept (:attr:`blocks`): the loop builds the segment's arrays
        from them, so a check converts nothing the loop would not convert anyway.
        A non-finite torque or state needs no check here: the arm raises on it (and the loop
        reports it through :meth:`physics`); the learned parameters are checked at the segment's
        end (:meth:`check_params`).
        """
        k0 = self.k0
        if k <= k0:
            self.next = k + self.stride
            return None
        a = np.array(rows[ROW * k0: ROW * k])
        a.shape = (k - k0, ROW)
        self.blocks.append(a)
        trips = self.check_arms(a[:, None, _QT:_QT + 2], a[:, None, _TAU:_TAU + 2], k)
        return trips.get(0)

    def check_arms(self, QT: np.ndarray, TAU: np.ndarray, k: int, alive: np.ndarray | None = None) -> dict[int, Trip]:
        """Check the steps [k0, k) of every arm: ``QT``, ``TAU`` are (k - k0, N, 2) [rad], [N m].

        Returns the trips, by arm (empty: none). An arm that is not ``alive`` is not checked.
        For a single arm the trip is also :attr:`trip`.
        """
        k0, sup = self.k0, self.sup
        self.k0 = k
        self.next = k + self.stride
        trips: dict[int, Trip] = {}
        if k <= k0:
            return trips
        if self.sat_max is not None:
            hit = np.abs(TAU[..., 0]) >= self.limits[:, 0]
            hit |= np.abs(TAU[..., 1]) >= self.limits[:, 1]
            self.sat += np.count_nonzero(hit, axis=0)
            for j in np.flatnonzero(self.sat > self.sat_max):
                if alive is None or alive[j]:
                    trips[int(j)] = self._trip(k, f"a motor at its torque limit during more than "
                                                  f"{100 * sup.saturation_fraction:g} % of the segment's steps")
        if sup.pen_error_mm is not None:
            q1 = QT[..., 0]
            q12 = q1 + QT[..., 1]
            x = self.l1 * np.cos(q1) + self.l2 * np.cos(q12) - self.ref_x[k0:k, None]
            y = self.l1 * np.sin(q1) + self.l2 * np.sin(q12) - self.ref_y[k0:k, None]
            err = np.hypot(x, y)  # pen error [m], (m, N)
            if self.pen_error is not None:
                self.pen_error[k0:k] = err
            over = err > sup.pen_error_mm * 1e-3
            hit = over.any(axis=0)
            self.carry[~hit] = 0
            for j in np.flatnonzero(hit):
                self.peak[j] = max(self.peak[j], float(np.max(err[:, j])))
                longest, self.carry[j] = _longest_run(over[:, j], int(self.carry[j]))
                if longest >= self.over_steps and j not in trips and (alive is None or alive[j]):
                    trips[int(j)] = self._trip(k, f"pen error above {sup.pen_error_mm:g} mm for "
                                                  f"{sup.pen_error_ms:g} ms (peak {1e3 * self.peak[j]:.1f} mm)")
        if self.n_arms > 1:
            self.trip = None
        return trips

    def check_params(self, learner, k: int) -> Trip | None:
        """At a segment's end: trip if the learned parameters are non-finite."""
        if self.sup.nonfinite and not bool(learner.finite().all()):
            return self._trip(k, f"the learned parameters of {learner.name} became non-finite")
        return None

    def physics(self, k: int, exc: BaseException | str) -> Trip:
        """A PhysicsError from the arm at step k (non-finite torque, MuJoCo divergence)."""
        return self._trip(k, f"non-finite physics: {exc}", physics=True)

    def _trip(self, k: int, reason: str, physics: bool = False) -> Trip:
        t = Trip(reason=reason, trial=self.index, phase=self.phase, step=k, t=self.t0 + k * self.dt,
                 physics=physics)
        self.trip = t
        return t

    # ---------------------------------------------------------------- per trial
    def end_trial(self, trial: int, metrics, history, seg_tau, *, learning: bool, t: float, arm: int = 0):
        """Trial-end checks of one arm: returns ``(events, trip)``; ``events`` are (level, message) warnings.

        ``metrics`` is the trial's, ``history`` the arm's earlier trials, ``seg_tau`` its applied
        torques (n, 2) [N m]."""
        sup = self.sup
        events: list[tuple[str, str]] = []
        trip = None
        if learning and trial > 0 and history:
            prev, first = history[-1].pen_error_rms_mm, history[0].pen_error_rms_mm
            now = metrics.pen_error_rms_mm
            if not now > sup.rms_floor_mm:
                pass  # micrometre tracking: no ratio of two tiny errors is a divergence
            elif sup.rms_growth is not None and now > sup.rms_growth * prev and now > first:
                trip = Trip(reason=f"the RMS pen error grew {now / prev:.1f}x trial over trial "
                                   f"({prev:.3f} -> {now:.3f} mm; limit {sup.rms_growth:g}x)",
                            trial=trial, phase="write", step=int(np.shape(seg_tau)[0]), t=t)
                self.trip = trip
            elif sup.warn_rms_growth is not None and now > sup.warn_rms_growth * prev and now > first:
                events.append(("warning", f"trial {trial + 1}: the pen error grew {now / prev:.1f}x "
                                          f"({prev:.3f} -> {now:.3f} mm): the learning diverges; lower alpha"))
        if sup.warn_saturation_fraction is not None:
            sat = float(np.mean(np.any(np.abs(seg_tau) >= self.limits[arm], axis=1)))
            if sat > sup.warn_saturation_fraction:
                events.append(("warning", f"trial {trial + 1}: torque at the motor limit during {100 * sat:.1f}% "
                                          f"of the steps"))
        return events, trip

    def snapshot(self, learner, trial: int) -> None:
        """Remember the learner's parameters as the last good ones (after trial ``trial``)."""
        self.good = learner.params()
        self.good_trial = trial

    def restore(self, learner) -> str:
        """Give the learner its last good parameters; returns where they come from (for the event)."""
        if self.good is not None and learner.p:
            learner.load_params(self.good)
        return "the start of the run" if self.good_trial < 0 else f"the end of trial {self.good_trial + 1}"


def _longest_run(over: np.ndarray, carry: int) -> tuple[int, int]:
    """(longest run of True, counting ``carry`` Trues before the array; the run still open at its end)."""
    n = over.size
    idx = np.flatnonzero(~over)
    if idx.size == 0:
        return carry + n, carry + n
    runs = [carry + int(idx[0])]
    if idx.size > 1:
        runs.append(int(np.max(np.diff(idx))) - 1)
    last = n - 1 - int(idx[-1])
    runs.append(last)
    return max(runs), last
