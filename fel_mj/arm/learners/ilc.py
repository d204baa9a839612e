"""Iterative learning control: the trajectory-specific baseline.

ILC learns the feedforward *sequence* of one repeated task, sample by sample
(Arimoto, Kawamura & Miyazaki, J. Robotic Systems 1(2), 1984; the survey of
Bristow, Tharayil & Alleyne, IEEE Control Systems Magazine 26(3), 2006). It
learns no model of the arm: what it learned on one path is no use on another,
which is what the generalization study (:mod:`fel_mj.arm.generalize`) shows
next to the FEL learners. It never reads the model.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

from fel_mj._check import finite_number
from fel_mj.arm.learners.base import Learner, TrialSignals, register_learner
from fel_mj.errors import ConfigError

__all__ = ["PdIlc"]


@register_learner
class PdIlc(Learner):
    """PD-type ILC with a zero-phase Q-filter, around the fixed PD feedback.

    .. math::

        u_{j+1}(k) = Q\\big[\\, u_j(k) + \\gamma\\,\\big(L_p\\, e_j(k + \\lambda)
                     + L_d\\, \\dot e_j(k + \\lambda)\\big) \\big]

    (Bristow, Tharayil & Alleyne 2006, eq. (4) with the PD-type learning
    function of their Table 1; Arimoto et al. 1984 for the D-type law). Here

    - j is the trial, k the sample; u_j the stored feedforward sequence, applied
      as the plan u_ff = u_j during trial j, u_0 = 0;
    - e_j the fed-back error of trial j (the feedback's target minus the
      measurement); by default L_p = K_P and L_d = K_D of the feedback itself,
      so L_p e + L_d de/dt is the feedback torque u_fb of the trial (the
      current-cycle-feedback form of ILC: the learner needs no gains of its
      own and, like FEL, is taught by u_fb). ``lp``/``ld`` set other gains
      [N m/rad], [N m s/rad] per joint;
    - gamma the learning gain (``gain``, default 1);
    - lambda = d + ``lead`` samples: the told sensor delay d (u_fb(k) answers
      u_ff(k - d)) plus a phase lead that compensates the lag of the
      closed loop from u_ff to u_fb (Bristow et al. 2006, Section "Design":
      a lead step is the usual cheap approximation of the plant inverse);
    - Q a zero-phase low-pass: a Butterworth filter of order ``q_order`` with
      cutoff ``q_cutoff`` [Hz], run forward and backward (``filtfilt``), so Q
      adds no phase. Monotone convergence in the trial domain needs
      |Q(e^{iw})(1 - gamma L(e^{iw}) T(e^{iw}))| < 1 at every frequency, T the
      closed loop from u_ff to e (Bristow et al. 2006, eq. (12)); Q cuts the
      frequencies where the lead cannot make the bracket small, at the cost of
      not learning above q_cutoff.

    **Trajectory-specific.** The sequence belongs to the reference it was
    learned on, which it stores with it (the parameter ``q_ref``, its joint
    path sample by sample). On any other reference (another character) it
    applies no feedforward (u_ff = 0: the PD alone), because a torque sequence
    of one path means nothing on another (resampling it in time would apply the
    torques of the wrong motion). Asked to *learn* on a different reference, it
    starts a new sequence there, from zero: it keeps one per kind of segment.

    **The return path is learned too** (``learns_returns``): ILC assumes that
    every trial starts from the same state (Arimoto et al. 1984; Bristow et al.
    2006, "the initial conditions are reset"). A character that does not end
    where it starts (a 2, a 7) is brought back by an unscored return path; with
    the PD alone on it, each trial started off its plan by the return's
    tracking error, which no trial-domain update can remove (13.5 % of PD on
    the 2 after 10 trials, flat after 30). So the way back has its own
    sequence (``u_return``, ``q_return``), learned by the same law, and every
    trial starts on its plan.

    Parameters
    ----------
    n_steps : int, optional
        Samples of the sequence. None (default): the length of the task it
        learns on (a new task of another length starts a new sequence, as any new
        task does); given: fixed, and learning on a task of another length
        raises ConfigError.
    gain : float
        gamma, > 0.
    lead : int
        Phase lead [samples] >= 0, added to the told sensor delay.
    q_cutoff : float [Hz]
        Cutoff of Q (applied at each trial end; below the Nyquist frequency).
    q_order : int
        Order of the Butterworth filter (zero-phase: twice that in effect).
    lp, ld : (2,) array_like, optional
        Explicit PD learning gains; default: the feedback torque u_fb itself.
    """

    name = "ilc"
    online = False
    learns_returns = True

    #: The sequence kept per kind of segment: (feedforward, reference path) parameter names.
    SLOTS = {"task": ("u", "q_ref"), "return": ("u_return", "q_return")}

    def __init__(self, *, n_steps: int | None = None, gain: float = 1.0, lead: int = 20, q_cutoff: float = 20.0,
                 q_order: int = 2, lp=None, ld=None, **kw) -> None:
        if n_steps is not None and (isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer))
                                    or n_steps < 2):
            raise ConfigError(f"n_steps must be an integer >= 2 (samples of the sequence) or None, got {n_steps!r}")
        self.fixed_length = n_steps is not None
        self.n_steps = int(n_steps) if n_steps is not None else 2  # None: adopts its task's length
        self.gain = finite_number(gain, "gain", strict=True, must="must be a positive number")
        if isinstance(lead, bool) or not isinstance(lead, (int, np.integer)) or lead < 0:
            raise ConfigError(f"lead must be an integer number of samples >= 0, got {lead!r}")
        self.lead = int(lead)
        self.q_cutoff = finite_number(q_cutoff, "q_cutoff", strict=True, must="must be a positive frequency [Hz]")
        if isinstance(q_order, bool) or not isinstance(q_order, (int, np.integer)) or not 1 <= q_order <= 8:
            raise ConfigError(f"q_order must be an integer from 1 to 8, got {q_order!r}")
        self.q_order = int(q_order)
        if (lp is None) != (ld is None):
            raise ConfigError("give both lp and ld (PD learning gains), or neither (learn from u_fb)")
        self.lp = self.ld = None
        if lp is not None:
            try:
                self.lp = np.broadcast_to(np.asarray(lp, float), (2,)).copy()
                self.ld = np.broadcast_to(np.asarray(ld, float), (2,)).copy()
            except (TypeError, ValueError):
                raise ConfigError(f"lp and ld must be one number or two (per joint), got {lp!r}, {ld!r}") from None
            if not (np.all(np.isfinite(self.lp)) and np.all(np.isfinite(self.ld)) and np.all(self.lp >= 0)
                    and np.all(self.ld >= 0)):
                raise ConfigError(f"lp and ld must be finite and >= 0, got {lp!r}, {ld!r}")
        self._lengths = {"task": self.n_steps, "return": self.n_steps}
        super().__init__(**kw)
        self._slot = "task"
        self._plan = None
        self.applies = False           # whether the current segment gets the stored sequence

    def param_shapes(self):
        # per slot: the feedforward sequence (n, 2) [N m] and the path it belongs to (n, 2) [rad]
        return {name: (self._lengths[slot], 2) for slot, names in self.SLOTS.items() for name in names}

    @property
    def _u(self):
        return self.p[self.SLOTS[self._slot][0]]

    @property
    def _qref(self):
        return self.p[self.SLOTS[self._slot][1]]

    @staticmethod
    def _slot_of(reference) -> str:
        return "return" if dict(getattr(reference, "meta", {}) or {}).get("kind") == "transfer" else "task"

    def options(self):
        return {"n_steps": self.n_steps if self.fixed_length else None, "gain": self.gain, "lead": self.lead,
                "q_cutoff": self.q_cutoff,
                "q_order": self.q_order, "lp": None if self.lp is None else self.lp.tolist(),
                "ld": None if self.ld is None else self.ld.tolist()}

    def structure(self):
        s = super().structure()
        if not self.fixed_length:  # the lengths are the tasks': any file of this learner loads
            s["params"] = {k: ["n_steps", 2] for k in self.param_shapes()}
        return s

    def load_params(self, params):
        if hasattr(params, "keys") and "u" in params and "u_return" not in params:
            # a file of a task sequence alone (written before the return path was learned): no return sequence
            params = {**params, "u_return": np.zeros((2, 2)), "q_return": np.zeros((2, 2))}
        if not self.fixed_length and hasattr(params, "get"):
            for slot, (name, _) in self.SLOTS.items():
                u = params.get(name)
                if u is not None and np.ndim(u) in (2, 3):
                    self._resize(int(np.shape(u)[-2]), slot)  # adopt the file's sequence lengths
        super().load_params(params)

    def _resize(self, n: int, slot: str | None = None) -> None:
        slot = self._slot if slot is None else slot
        self._lengths[slot] = int(n)
        if slot == "task":
            self.n_steps = int(n)
        for name in self.SLOTS[slot]:
            self.p[name] = np.zeros((self.n_arms, int(n), 2))

    def reset(self, dt):
        super().reset(dt)
        nyq = 0.5 / self.dt
        if not self.q_cutoff < nyq:
            raise ConfigError(f"q_cutoff must be below the Nyquist frequency {nyq:g} Hz, got {self.q_cutoff:g}")
        self._q_filter = butter(self.q_order, self.q_cutoff / nyq)  # Q, run zero-phase by filtfilt

    def param_norm(self):
        """Norm of the task's feedforward sequence of each arm [N m] (not of the paths, nor the return's)."""
        return np.sqrt(np.square(self.p["u"]).reshape(self.n_arms, -1).sum(axis=1))

    def owns(self, reference) -> bool:
        """Whether the stored sequence belongs to ``reference`` (same samples of q, to 1e-9 rad)."""
        q = np.asarray(reference.q)
        return q.shape == self._qref.shape[1:] and bool(np.all(np.abs(self._qref - q[None]) <= 1e-9))

    def prepare(self, reference, *, learn):
        target = super().prepare(reference, learn=learn)
        n = reference.n_steps
        self._slot = self._slot_of(reference)
        self.applies = self.owns(reference)
        if self.learning and not self.applies:
            if n != self._lengths[self._slot] and (not self.fixed_length or self._slot == "return"):
                self._resize(n)
            elif n != self._lengths[self._slot]:
                raise ConfigError(f"ilc holds a sequence of {self.n_steps} samples; this reference "
                                  f"({reference.name}) has {n}: give the option n_steps={n}")
            self._u[...] = 0.0  # a new task: ILC starts its (one) sequence from zero here
            self._qref[...] = np.asarray(reference.q)[None]
            self.applies = True
        if self.applies:
            self._plan = np.ascontiguousarray(self._u.transpose(1, 0, 2))  # (N, n_arms, 2)
        else:
            self._plan = np.zeros((n, self.n_arms, 2))  # not its reference: no feedforward (the PD alone)
        return target

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]

    def end_trial(self, signals: TrialSignals) -> None:
        if not self.applies:
            return
        if self.lp is None:
            learn_sig = np.asarray(signals.u_fb)  # = K_P e + K_D de/dt: L_p = K_P, L_d = K_D
        else:
            e = np.asarray(signals.e)
            de = np.gradient(e, self.dt, axis=0)
            learn_sig = self.lp * e + self.ld * de
        s = self.delay + self.lead
        n = learn_sig.shape[0]
        shifted = np.empty_like(learn_sig)  # e_j(k + lambda), the last sample held at the end
        shifted[: n - s] = learn_sig[s:]
        shifted[n - s:] = learn_sig[-1:]
        b, a = self._q_filter
        new = self._u.transpose(1, 0, 2) + self.gain * shifted  # (N, n_arms, 2)
        self._u[...] = filtfilt(b, a, new, axis=0).transpose(1, 0, 2)  # Q: zero-phase (forward-backward)
