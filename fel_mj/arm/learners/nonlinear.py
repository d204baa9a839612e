"""Structure-free nonlinear MIMO-FEL: generic features of the prefiltered reference, a law that converges.

The linear MIMO-FEL (:class:`~fel_mj.arm.learners.fel.MimoFel`, 001) learns
u_ff = Theta eta with eta the derivatives of the prefiltered reference W r. A
linear Q cannot represent an arm whose inertia depends on its configuration.
The learners here widen eta with features that depend only on what any
planar chain of revolute joints with second-order mechanics has in common,
never on this arm's equations or parameters, and learn them with laws chosen
so that the *parameters* converge, not only the tracking.

Two registered learners share the features (:func:`nonlinear_features`):

- ``nl-mimo-fel`` (:class:`NonlinearMimoFel`): trial-wise. During a trial
  u_ff = Theta phi(k) is a fixed plan. After each scored trial the law takes
  a regularised least-squares (Gauss-Newton) step on the teaching signal,
  u_fb referred to the motion the arm really made (the prediction error of
  composite adaptation), with the information matrix accumulated over every
  trial learned so far (recursive least squares in batch form).
- ``nl-mimo-fel-online`` (:class:`OnlineNonlinearMimoFel`): the same features
  under today's online law of 001 eq. (7) with the excitation gain of the
  current reference (what the issue's prototype did), kept to measure the
  difference.

Neither reads the model: this module imports only numpy, scipy, fel_mj.lti and
fel_mj.arm.learners. The measured comparison of the laws is in docs/learners.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fel_mj._check import finite_number
from fel_mj.arm.learners.base import Learner, TrialSignals, register_learner
from fel_mj.arm.learners.fel import Prefilter, _OnlineFel, excitation_gain
from fel_mj.errors import ConfigError
from fel_mj.lti.excitation import DEFAULT_RANK_RTOL, Excitation, correlation_matrix

__all__ = ["nonlinear_features", "feature_names", "NonlinearMimoFel", "OnlineNonlinearMimoFel",
           "NL_LAWS", "NL_PATHS", "NL_SIGNALS", "excitation_of", "unexcited_share"]

#: The trial-wise laws of :class:`NonlinearMimoFel` (``law=``).
NL_LAWS = ("information", "trial-ls")

#: The teaching signals of :class:`NonlinearMimoFel` (``path=``).
NL_PATHS = ("measured", "desired")

#: What the features are computed from (``signals=``).
NL_SIGNALS = ("plan", "prefiltered")

#: The motion block of the features, per sample: accelerations, velocities, velocity products.
_MOTION = ("a1", "a2", "v1", "v2", "v1v1", "v1v2", "v2v2")


def feature_names(harmonics: int = 1, base_angle: bool = False, friction: bool = False) -> list[str]:
    """Names of the columns of :func:`nonlinear_features`, in order."""
    trig = ["1"]
    for h in range(1, harmonics + 1):
        trig += [f"cos{h}q2", f"sin{h}q2"]
    if base_angle:
        trig += ["cos q1", "sin q1"]
    return [f"{t}*{m}" for t in trig for m in _MOTION] + (["tanh(qd1/v0)", "tanh(qd2/v0)"] if friction else [])


def nonlinear_features(states: np.ndarray, *, time_scale: float = 0.1, harmonics: int = 1,
                       base_angle: bool = False, friction_v0: float | None = None) -> np.ndarray:
    """The feature rows phi(k) of the prefiltered reference: a Fourier basis in the angles times the motion.

    .. math::

        \\phi = \\begin{bmatrix}1 \\\\ \\cos h q_2 \\\\ \\sin h q_2\\end{bmatrix}_{h=1..H}
                \\otimes
                \\begin{bmatrix} \\tau_c^2 \\ddot w_1, \\tau_c^2 \\ddot w_2, \\tau_c \\dot w_1, \\tau_c \\dot w_2,
                \\tau_c^2 \\dot w_1^2, \\tau_c^2 \\dot w_1 \\dot w_2, \\tau_c^2 \\dot w_2^2 \\end{bmatrix}

    with w = W r the prefiltered reference and its derivatives (the states of
    001 eq. (3), :meth:`Prefilter.filter_states`), tau_c a fixed time scale
    that brings the columns to comparable size. The "1" row times the
    accelerations and velocities is exactly the linear MIMO-FEL's eta (its
    tau_c s W r and (tau_c s)^2 W r): the linear learner's regressor,
    expanded.

    Why these suffice (without this arm's equations): the inverse dynamics of
    any rigid chain of revolute joints is tau = M(q) qdd + C(q, qd) qd + D qd
    (second-order mechanics), with M built from dot products of link vectors,
    which for revolute joints are trigonometric polynomials in the joint
    angles, and C quadratic in qd with coefficients the derivatives of M.
    In a horizontal plane (no gravity) nothing depends on the base angle q1
    (rotating the whole chain changes no kinetic energy), and for two links
    one harmonic of the relative angle q2 is the highest that a product of
    two link vectors can hold. So tau lies in the span of these 21 columns
    per joint; ``harmonics`` and ``base_angle`` widen the basis for a chain
    for which those two counting arguments do not hold (e.g. a gravity
    plane, or more links), at the cost of columns that the data must pin down.

    Parameters
    ----------
    states : (N, k+1, 2) ndarray
        [W r, s W r, s^2 W r, ...] per joint [rad], [rad/s], [rad/s^2] (k >= 2).
    time_scale : float [s]
    harmonics : int >= 1
    base_angle : bool
        Also cos q1, sin q1 (times the motion block).
    friction_v0 : float [rad/s], optional
        Also dry (Coulomb) friction at each joint, tanh(qd_j / v0): a term of any geared
        revolute joint (the sign of its own velocity, smoothed), not of this arm's equations.
        None: no friction columns (the ideal arm has none).

    Returns
    -------
    (N, 7 (1 + 2 H + 2 base_angle) + 2 friction) ndarray
    """
    w, v, a = states[:, 0], states[:, 1], states[:, 2]
    tc = float(time_scale)
    vs = v * tc
    motion = np.column_stack([a[:, 0] * tc * tc, a[:, 1] * tc * tc, vs[:, 0], vs[:, 1],
                              vs[:, 0] * vs[:, 0], vs[:, 0] * vs[:, 1], vs[:, 1] * vs[:, 1]])
    trig = [np.ones(w.shape[0])]
    for h in range(1, int(harmonics) + 1):
        trig += [np.cos(h * w[:, 1]), np.sin(h * w[:, 1])]
    if base_angle:
        trig += [np.cos(w[:, 0]), np.sin(w[:, 0])]
    T = np.column_stack(trig)
    phi = (T[:, :, None] * motion[:, None, :]).reshape(w.shape[0], -1)
    if friction_v0 is not None:
        phi = np.concatenate([phi, np.tanh(v / float(friction_v0))], axis=1)
    return np.ascontiguousarray(phi)


def excitation_of(M: np.ndarray, rtol: float = DEFAULT_RANK_RTOL) -> Excitation:
    """The :class:`~fel_mj.lti.excitation.Excitation` of a correlation matrix M (001 eqs. (22)-(23))."""
    lam, vec = np.linalg.eigh(M)
    lam, vec = np.clip(lam[::-1], 0.0, None), vec[:, ::-1]
    idx = np.argmax(np.abs(vec), axis=0)
    vec = vec * np.sign(vec[idx, np.arange(vec.shape[1])])
    rank = int(np.count_nonzero(lam > rtol * lam[0])) if lam[0] > 0 else 0
    return Excitation(M=M, eigenvalues=lam, R=vec, rank=rank, rtol=float(rtol))


def unexcited_share(ex: Excitation, phi: np.ndarray) -> float:
    """The share of a path's feature energy in directions a training set did not excite (001 Theorem 1).

    ``sum |phi R_2|^2 / sum |phi|^2`` with R_2 the unexcited eigenvectors of the
    training set's M: the part of the new path's regressor along which the
    learned parameters were never taught (001 eq. (32): Omega_2 stays put).
    """
    _, rho2 = ex.rho(phi)  # 001 eqs. (24)-(25)
    tot = float(np.sum(phi * phi))
    return float(np.sum(rho2 * rho2)) / tot if tot > 0 else 0.0


class _Features:
    """What both nonlinear learners share: the options, the features of a segment, the excitation record."""

    def _init_features(self, prefilter, time_scale, harmonics, base_angle, regularization, signals,
                       friction_v0=None) -> None:
        self.friction_v0 = None if friction_v0 is None else finite_number(
            friction_v0, "friction_v0", strict=True, must="must be a positive velocity [rad/s] or None")
        if signals not in NL_SIGNALS:
            raise ConfigError(f"signals must be one of {', '.join(NL_SIGNALS)}, got {signals!r}")
        self.signals = signals
        self.prefilter = prefilter if prefilter is not None else Prefilter()
        if not isinstance(self.prefilter, Prefilter):
            raise ConfigError(f"prefilter must be a Prefilter, got {type(prefilter).__name__}")
        self.time_scale = finite_number(time_scale, "time_scale", strict=True, must="must be a positive number")
        if isinstance(harmonics, bool) or not isinstance(harmonics, (int, np.integer)) or not 1 <= harmonics <= 4:
            raise ConfigError(f"harmonics must be an integer from 1 to 4, got {harmonics!r}")
        self.harmonics = int(harmonics)
        if not isinstance(base_angle, (bool, np.bool_)):
            raise ConfigError(f"base_angle must be true or false, got {base_angle!r}")
        self.base_angle = bool(base_angle)
        self.regularization = finite_number(regularization, "regularization", strict=True,
                                            must="must be a positive number")
        self.n_features = len(feature_names(self.harmonics, self.base_angle, self.friction_v0 is not None))
        self._info = np.zeros((self.n_features, self.n_features))  # sum of 001 eq. (22) M over learned segments
        self._learned_segments: list[str] = []

    def _feature_options(self) -> dict[str, Any]:
        return {"signals": self.signals, "prefilter": self.prefilter.as_dict(), "time_scale": self.time_scale,
                "harmonics": self.harmonics,
                "base_angle": self.base_angle, "regularization": self.regularization,
                "friction_v0": self.friction_v0, "n_features": self.n_features,
                "features": feature_names(self.harmonics, self.base_angle, self.friction_v0 is not None)}

    def features(self, reference) -> tuple[np.ndarray, np.ndarray]:
        """(phi (N, n_features), prefilter states (N, k+1, 2)) of a reference (the plan alone)."""
        if self.signals == "plan":
            D = np.stack([reference.q, reference.qd, reference.qdd], axis=1)
        else:
            D = self.prefilter.filter_states(np.asarray(reference.q), reference.dt)
        return nonlinear_features(D, time_scale=self.time_scale, harmonics=self.harmonics,
                                  base_angle=self.base_angle, friction_v0=self.friction_v0), D

    def _record_excitation(self, reference, phi) -> None:
        self._info += correlation_matrix(phi, dt=reference.dt)  # 001 eq. (22) over the segment
        self._learned_segments.append(str(reference.name))

    def training_excitation(self, rtol: float = DEFAULT_RANK_RTOL) -> Excitation:
        """001's M over every segment this learner has learned on (features of the plan), eigen-decomposed.

        001 Theorem 1: only the directions with lambda_i > 0 (``excited``) are
        taught; what a frozen learner gives on a new path depends on how much of
        that path's regressor lies in the others (:func:`unexcited_share`).
        """
        return excitation_of(self._info.copy(), rtol)

    def diagnostics(self) -> dict[str, Any]:
        """JSON-serializable: the training set's excitation (eigenvalues, rank, condition)."""
        ex = self.training_excitation()
        lam = ex.eigenvalues
        return {"segments_learned": len(self._learned_segments),
                "segments": sorted(set(self._learned_segments)),
                "excitation_rank": ex.rank, "excitation_size": ex.size,
                "relative_eigenvalues": ex.relative_eigenvalues.tolist(),
                "lambda_min_over_max": float(lam[-1] / lam[0]) if lam[0] > 0 else 0.0}


@register_learner
class NonlinearMimoFel(_Features, Learner):
    """Nonlinear MIMO-FEL with a trial-wise least-squares law: its parameters converge.

    .. math::

        u_{ff}(k) = \\Theta\\, \\phi_d(k), \\qquad
        \\Theta_{j+1} = \\Theta_j + \\gamma\\, \\Big[\\textstyle\\sum_k \\varepsilon_j(k)\\, \\phi(k)^T\\Big]
                        \\big(A_j + \\epsilon \\bar\\lambda I\\big)^{-1},
        \\quad A_j = \\textstyle\\sum_k \\phi(k) \\phi(k)^T

    phi_d: :func:`nonlinear_features` of the plan (the desired path), the
    feedforward of the trial, fixed within it. At the trial's end the law takes a
    regularised Gauss-Newton (least-squares) step, with relaxation gamma
    (``gain``), on a teaching signal eps (``path``):

    - ``"measured"`` (default): eps(k) = u_ff(k) + u_fb(k) - Theta phi_m(k),
      phi_m the features of the motion the arm really made (measured q, qd,
      and the forward difference of qd, the acceleration that step's torque
      gave). This is the *prediction error* of composite adaptation
      (Slotine & Li, "Composite adaptive control of robot manipulators",
      Automatica 25(4), 1989), in batch form over the trial: since
      Theta phi_d = u_ff, eps = u_fb + Theta (phi_d - phi_m), FEL's teaching
      signal u_fb (001 eq. (7)) referred to the path the torque actually
      produced. The regression of the torque that moved the arm on the features
      of that motion is exact whatever the tracking error, so one trial
      pins Theta down in every excited direction, and the next trials refine it.
    - ``"desired"``: eps(k) = u_fb(k + d) against phi_d(k): 001 eq. (7)
      integrated over the trial with a Gauss-Newton gain (the least-squares
      fit of u_ff + u_fb along the desired path). It converges too, but only
      as fast as the closed loop from u_ff to u_fb lets it (that loop's lag
      biases every step), and it stops where u_fb is orthogonal to the
      features, not where Theta is right: measured in docs/learners.md.

    ``law`` (with b_j = sum_k y(k) phi(k)^T the cross term of the target
    y = Theta_j phi + eps, the step is Theta += gamma (b - Theta A) A_reg^{-1}):

    - ``"information"`` (default): A and b summed over every trial learned so
      far (each trial's mean, so every trial weighs the same): the information
      matrix of all the data, and the step goes to the regularised least-squares
      fit of *all* of it. This is recursive least squares in batch form
      (Ljung & Soderstrom, *Theory and Practice of Recursive Identification*,
      1983; the RLS-type gain of composite adaptation, Slotine & Li 1989). With
      ``path="measured"`` every trial's data stay true (the torque and the
      motion it caused), so nothing learned on one character is undone by the
      next: the parameters converge to what the whole training set determines.
    - ``"trial-ls"``: A and b of this trial alone, a regularised projection per
      path (on several paths, the successive projections of Kaczmarz's method);
      a new path may move directions that earlier paths pinned down and it
      weakly excites.

    eps-reg (``regularization``) is relative to the mean eigenvalue
    lambda-bar of A_j: directions a path does not excite get no step (001
    Theorem 1: they stay put). The parameters change only at trial ends
    (``online = False``), so the frozen learner is exactly the learning one.

    ``signals``: the features take the plan's own q_d, qd_d, qdd_d
    (``"plan"``, default: Kawato's nonlinear sub-systems of the desired
    trajectory; the feedback tracks r), or the prefiltered W r and its
    derivatives (``"prefiltered"``: the linear MIMO-FEL's eta, 001 eq. (3);
    the feedback then tracks W r, whose own lag from r costs accuracy).

    Parameters
    ----------
    gain : float in (0, 2)
        gamma, the relaxation of the least-squares step (default 1: the full step).
    law : {"information", "trial-ls"}
    path : {"measured", "desired"}
    signals : {"plan", "prefiltered"}
    prefilter : Prefilter
        W(s) (000 Section 4), with ``signals="prefiltered"``.
    time_scale : float [s]
        tau_c of :func:`nonlinear_features`.
    harmonics : int
        H of :func:`nonlinear_features` (default 1).
    base_angle : bool
        Also features in q1 (default False).
    regularization : float
        eps-reg (default 1e-4).
    measure_cutoff : float [Hz] or None
        With ``path="measured"``: a zero-phase low-pass (Butterworth, order 2,
        forward-backward) applied alike to the measured feature columns and the
        torque before the fit. Being linear and applied to both sides it keeps
        tau = phi Theta, but it cuts the sensor noise that the differentiated
        velocity amplifies (noise in a regressor biases least squares towards
        zero). Default 20 Hz, above what a character's motion holds; None: no filter.

    Notes
    -----
    Sensor noise biases the measured-path fit in a second way that no filter
    removes: the feedback feeds the velocity noise into the applied torque,
    correlated with the measured velocity the fit regresses on (the classic bias
    of closed-loop identification). Measured in docs/learners.md: with 1e-4 rad
    of angle noise the trained task stays near the oracle, but the zero-shot
    error of other characters grows to a few % of their PD.
    """

    name = "nl-mimo-fel"
    online = False

    def __init__(self, *, gain: float = 1.0, law: str = "information", prefilter: Prefilter | None = None,
                 time_scale: float = 0.1, harmonics: int = 1, base_angle: bool = False,
                 regularization: float = 1e-4, path: str = "measured", signals: str = "plan",
                 measure_cutoff: float | None = 20.0, friction_v0: float | None = None, **kw) -> None:
        if path not in NL_PATHS:
            raise ConfigError(f"path must be one of {', '.join(NL_PATHS)}, got {path!r}")
        self.path = path
        self.measure_cutoff = None if measure_cutoff is None else finite_number(
            measure_cutoff, "measure_cutoff", strict=True, must="must be a positive frequency [Hz] or None")
        self.gain = finite_number(gain, "gain", strict=True, must="must be a number in (0, 2)")
        if not self.gain < 2:
            raise ConfigError(f"gain must be a number in (0, 2), got {gain!r}")
        if law not in NL_LAWS:
            raise ConfigError(f"law must be one of {', '.join(NL_LAWS)}, got {law!r}")
        self.law = law
        self._init_features(prefilter, time_scale, harmonics, base_angle, regularization, signals, friction_v0)
        super().__init__(**kw)
        self._Theta = self.p["Theta"]   # (n_arms, 2, n_features)
        self._A_sum = self.p["info_A"]  # (n_arms, l, l): sum over learned trials of mean phi phi^T
        self._b_sum = self.p["info_b"]  # (n_arms, 2, l): sum over learned trials of mean y phi^T

    def param_shapes(self):
        # the information matrix and cross term are learned state too (as RLS keeps its P): a learner
        # loaded from a file continues the same least-squares fit
        l = self.n_features
        return {"Theta": (2, l), "info_A": (l, l), "info_b": (2, l)}

    def param_norm(self):
        """Frobenius norm of each arm's Theta (n_arms,) (the information it holds is not a parameter size)."""
        return np.sqrt(np.square(self._Theta).reshape(self.n_arms, -1).sum(axis=1))

    def options(self):
        return {"gain": self.gain, "law": self.law, "path": self.path, "measure_cutoff": self.measure_cutoff,
                **self._feature_options()}

    def prepare(self, reference, *, learn):
        super().prepare(reference, learn=learn)
        self._phi, D = self.features(reference)
        self._plan = np.einsum("ajl,kl->kaj", self._Theta, self._phi)  # (N, n_arms, 2): u_ff = Theta phi
        return D[:, 0].copy(), D[:, 1].copy()

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]

    def end_trial(self, signals: TrialSignals) -> None:
        phi = self._phi
        n, d = phi.shape[0], self.delay
        self._record_excitation(signals.reference, phi)
        for a in range(self.n_arms):
            if self.path == "measured":
                # the torque that moved the arm, against the features of the motion it produced:
                # the prediction error of composite adaptation (Slotine & Li 1989), = u_fb when q = q_d
                P, y = self._measured_rows(signals, a)
            else:
                # the FEL teaching signal: u_fb(k) answers the feedforward of step k - d, so the torque
                # the arm needed at step k - d was u_ff(k - d) + u_fb(k)
                P = phi[: n - d]
                y = P @ self._Theta[a].T + np.asarray(signals.u_fb)[d:, a]
            m = P.shape[0]
            A = P.T @ P / m
            b = y.T @ P / m  # (2, l)
            self._A_sum[a] += A
            self._b_sum[a] += b
            if self.law == "information":
                # least squares over every trial learned so far (recursive least squares in batch form)
                A, b = self._A_sum[a], self._b_sum[a]
            lam = np.trace(A) / A.shape[0]
            if not lam > 0:
                continue
            A_reg = A + self.regularization * lam * np.eye(A.shape[0])
            # the trial's mean of (teaching signal) phi^T, 001 eq. (7) integrated, with a Gauss-Newton gain:
            # Theta += gamma (b - Theta A) A_reg^-1, i.e. a relaxed step to the regularised least-squares fit
            grad = b - self._Theta[a] @ A
            self._Theta[a] += self.gain * np.linalg.solve(A_reg, grad.T).T  # A_reg symmetric

    def _measured_rows(self, signals, a):
        dt = self.dt
        d = self.delay
        q = np.asarray(signals.q)[:, a]
        qd = np.asarray(signals.qd)[:, a]
        tau = np.asarray(signals.u_ff)[:, a] + np.asarray(signals.u_fb)[:, a]
        # seen q(k) is the true q(k - d); the torque of step k moved the arm from q(k) to q(k + 1)
        tau = tau[: tau.shape[0] - d] if d else tau
        q, qd = q[d:], qd[d:]
        qdd = np.diff(qd, axis=0) / dt  # forward difference: the acceleration the step's torque gave
        S = np.stack([q[:-1], qd[:-1], qdd], axis=1)
        P = nonlinear_features(S, time_scale=self.time_scale, harmonics=self.harmonics, base_angle=self.base_angle,
                               friction_v0=self.friction_v0)
        y = tau[:-1]
        if self.measure_cutoff is not None:
            from scipy.signal import butter, filtfilt   # imported where used (~0.5 s)

            b, aa = butter(2, self.measure_cutoff * 2 * dt)
            P = filtfilt(b, aa, P, axis=0)  # the same linear filter on both sides keeps tau = phi Theta
            y = filtfilt(b, aa, y, axis=0)
        return P, y


@register_learner
class OnlineNonlinearMimoFel(_Features, _OnlineFel):
    """The nonlinear features under the online law of 001 eq. (7), gain from the current reference.

    .. math::

        u_{ff} = \\Theta \\phi, \\qquad
        \\Theta_{k+1} = \\Theta_k + \\alpha \\Delta t\\, u_{fb}(k)\\, (\\Gamma \\phi(k - d))^T,
        \\quad \\Gamma = (R + \\epsilon I)^{-1},\\ R = \\tfrac1N \\textstyle\\sum_k \\phi\\phi^T

    exactly the linear MIMO-FEL's default law (:class:`~fel_mj.arm.learners.fel.MimoFel`)
    on the wider regressor of :func:`nonlinear_features`. It tracks well while it
    learns, but the online adaptation inside each trial does part of the
    tracking: its parameters wander along the directions the path excites only
    weakly, so the frozen learner is worse than the learning one (compare with
    :class:`NonlinearMimoFel` in the generalization study).

    Parameters
    ----------
    alpha : float or (n_arms,), optional
        Rate [1/s] of every excited direction; None: 20, lowered for the sensor delay.
    prefilter, time_scale, harmonics, base_angle, signals : see :class:`NonlinearMimoFel`
    regularization : float
        eps of Gamma (default 1e-3).
    """

    name = "nl-mimo-fel-online"
    default_alpha = 20.0

    def __init__(self, *, alpha=None, prefilter: Prefilter | None = None, time_scale: float = 0.1,
                 harmonics: int = 1, base_angle: bool = False, regularization: float = 1e-3,
                 signals: str = "plan", friction_v0: float | None = None, **kw) -> None:
        self._init_features(prefilter, time_scale, harmonics, base_angle, regularization, signals, friction_v0)
        super().__init__(alpha=alpha, **kw)
        self._Theta = self.p["Theta"]
        self._theta = self._Theta.reshape(self.n_arms, -1)  # the same memory, for the law
        self._ff = np.zeros((self.n_arms, 2))

    def param_shapes(self):
        return {"Theta": (2, self.n_features)}

    def options(self):
        return self._feature_options()

    def prepare(self, reference, *, learn):
        super().prepare(reference, learn=learn)
        phi, D = self.features(reference)
        self._phi = phi
        if self.learning:
            self._record_excitation(reference, phi)
            g = phi @ excitation_gain(phi, self.regularization)
            n, l = phi.shape
            yg = np.zeros((n, 2, 2 * l))  # Y_Gamma(k) = I_2 kron (Gamma phi(k))^T
            yg[:, 0, :l] = g
            yg[:, 1, l:] = g
            self._set_gained_regressor(yg)
        return D[:, 0].copy(), D[:, 1].copy()

    def static_plan(self):
        if self.learning:
            return None
        return np.einsum("ajl,kl->kaj", self._Theta, self._phi)

    def u_ff(self, k):
        np.dot(self._Theta, self._phi[k], out=self._ff)  # u_ff = Theta phi(k)
        return self._ff
