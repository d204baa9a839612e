r"""The arm identified by FEL frequency response around a posture (001 Section IV, MIMO).

001 Section V-D leaves the identification of its two-link arm unfinished; this module
finishes it on the MuJoCo arm. Around a posture :math:`q_0` the arm is held by its PD
feedback :math:`K_{fb}` (``DEFAULT_KP``/``DEFAULT_KD`` of :mod:`fel_mj.arm.feedback`)
while a linear MIMO feedforward :math:`Q_\Theta` learns by 001 eq. (7) to track small
sinusoids :math:`r = q_0 + a\,\gamma^k \sin(\omega_i t)` (001 eq. (35)), one joint direction
:math:`\gamma^k` and one frequency at a time (step 3 of 001's algorithm). After convergence
:math:`P(\omega_i) Q_{\Theta_i^k}(\omega_i)\gamma^k = \gamma^k` (eq. (36)) and eq. (37) is
solved for a left factorization of the arm's transfer matrix from torque to joint angle.

The loop (:func:`fel_frequency_run`) reads only the measured q, qd of
:class:`~fel_mj.arm.model.ArmModel` (``reset``/``apply``/``step``/``q``/``qd``); only the
comparison (:func:`linearize`) reads the model, through ``mujoco.mjd_transitionFD``.

Sampled-data details, each exact rather than approximate:

* The controller runs at the physics step h. The reference velocity is the backward
  difference of the reference samples, :math:`\dot r_k = (r_k - r_{k-1})/h`, the same operator
  MuJoCo's semi-implicit integrator puts between qpos and qvel (:math:`\dot q_k = (q_k -
  q_{k-1})/h`), so :math:`u_{fb} = (K_p + K_d\,\delta)(r - q)` and a vanishing u_fb at
  :math:`\omega_i` means a vanishing error there.
* The filters of 001 eq. (3) are discretized exactly for a held input (ZOH),
  :math:`\xi(k+1) = A_d \xi(k) + B_d\,(\cdot)(k)`, and the learned Q is that discrete filter,
  :math:`Q_\Theta(z) = (I - G\Phi(z))^{-1}(H + F\Phi(z))`, :math:`\Phi = (zI - A_d)^{-1}B_d`,
  evaluated at :math:`z = e^{j\omega h}` (:func:`learned_response`).
* So the identified object is the sampled plant :math:`P_d(z)` (torque held over a step, angle
  sampled), which is also what ``mjd_transitionFD`` linearizes. Eq. (37) is solved in the
  Tustin variable :math:`\varsigma = (2/h)(z-1)/(z+1)`, which is :math:`j\omega' = j(2/h)
  \tan(\omega h/2)` on the unit circle: the fit is then as well conditioned as in continuous
  time (powers of z near z = 1 are not), and the estimate is a continuous-time model
  :math:`\hat P(s)` with :math:`\hat P(j\omega') = P_d(e^{j\omega h})` (it differs from the
  continuous arm by the half-step delay of the hold, 0.6 deg at 20 rad/s). It is taken
  strictly proper (N_0 = 0): the sampled arm has :math:`P_d(-1) \ne 0`, but of relative size
  below 1e-4 in the band (``compare(...)["n0_ratio"]``).

Then :func:`spr_of_feedback` applies 000's SPR test to the error system of the learning,
:math:`L = K_{fb}(I + P K_{fb})^{-1} P` (000 Theorem 1's :math:`L_0` for a feedforward
learned on the reference-filter regressor), once with the identified model and once with
the linearization, to choose and check K_fb.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from fel_mj.errors import ConfigError
from fel_mj.lti.identification import FrequencyPoint, LeftFactorization, fit_left_factorization, normalized_gain
from fel_mj.lti.laws import FelLaw
from fel_mj.lti.parameterization import Feedforward, mimo_filter

__all__ = ["DEFAULT_POSTURE", "DEFAULT_FREQUENCIES", "ArmFrequencyRun", "ArmIdentification", "Linearization",
           "fel_frequency_run", "identify_arm", "learned_response", "linearize", "spr_of_feedback",
           "smallest_spr_kd_scale", "model_based_pd", "spr_margins",
           "compare", "bode_figure", "sugimoto_arm", "REPRO_FREQUENCIES", "REPRO_PERIODS"]

#: Posture of the study [rad]: shoulder 0.5, elbow 1.2 (the elbow bent: the joints are coupled).
DEFAULT_POSTURE = (0.5, 1.2)
#: Test frequencies [rad/s] across the band of the PD loop (closed-loop corners ~10-13 rad/s).
DEFAULT_FREQUENCIES = (2.0, 4.0, 8.0, 16.0)


def _check_posture(q0) -> np.ndarray:
    try:
        q = np.asarray(q0, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"posture must be 2 joint angles [rad], got {q0!r}") from None
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise ConfigError(f"posture must be 2 finite joint angles (shoulder, elbow) [rad], got {q0!r}")
    return q


def _check_positive(name: str, v) -> float:
    if isinstance(v, bool) or not (np.isscalar(v) and np.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a positive number, got {v!r}")
    return float(v)


def _gain_matrix(k, name: str) -> np.ndarray:
    """A PD gain as a (2, 2) matrix: (2,) positive numbers (diagonal) or a (2, 2) matrix."""
    try:
        a = np.asarray(k, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be 2 positive gains or a (2, 2) matrix, got {k!r}") from None
    if a.shape == (2,) and np.all(a > 0):
        a = np.diag(a)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be 2 positive gains or a finite (2, 2) matrix, got {k!r}")
    return a


def model_based_pd(ident, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    r"""K_fb = \hat M (\omega^2 + 2\zeta\omega s) from the identified inertia \hat M = N_2^{-1}.

    The identified factorization is :math:`P = (s^2 I + D_1 s + D_2)^{-1}(N_1 s + N_2)`; for
    the arm :math:`M s^2 + D s = N_2^{-1}(s^2 I + D_1 s)`, so :math:`\hat M = N_2^{-1}`. With
    gains proportional to M the loop decouples, and L is SPR when
    :math:`2\zeta\omega(2\zeta\omega + d) \ge \omega^2`, e.g. zeta >= 0.5.

    Returns
    -------
    Kp, Kd : (2, 2) ndarray  [N m/rad], [N m s/rad] (symmetrized)
    """
    Mh = np.linalg.inv(ident.estimate.N[2])
    Mh = 0.5 * (Mh + Mh.T)
    return Mh * float(omega) ** 2, Mh * 2.0 * float(zeta) * float(omega)


def _check_frequencies(frequencies, h: float) -> np.ndarray:
    try:
        w = np.atleast_1d(np.asarray(frequencies, dtype=float))
    except (TypeError, ValueError):
        raise ConfigError(f"frequencies must be positive numbers [rad/s], got {frequencies!r}") from None
    if w.ndim != 1 or w.size < 1 or not np.all(np.isfinite(w)) or np.any(w <= 0) or np.any(w * h >= np.pi):
        raise ConfigError(f"frequencies must be positive and below the Nyquist frequency pi/h = {np.pi / h:.4g} "
                          f"rad/s, got {frequencies!r}")
    return w


def _expm(M: np.ndarray) -> np.ndarray:
    """exp(M) of a small matrix by scaling and squaring a Taylor series (to round-off for the filters here);
    numpy only: scipy.linalg would cost ``reproduce`` 0.1-0.4 s to import for this one 4 x 4 exponential."""
    M = np.asarray(M, dtype=float)
    norm = float(np.abs(M).sum(axis=1).max())
    s = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    A = M / 2.0 ** s
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 20):       # ||A|| <= 1/4: the remainder of 20 terms is below 1e-24
        term = term @ A / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


class _DiscreteFilter:
    """001 eq. (3)'s A_f, B_f (m = 2) discretized for a held input: xi(k+1) = Ad xi(k) + Bd v(k)."""

    def __init__(self, poly, h: float):
        Af, Bf = mimo_filter(poly, 2)
        n = Af.shape[0]
        aug = np.zeros((n + 2, n + 2))
        aug[:n, :n] = Af * h
        aug[:n, n:] = Bf * h
        E = _expm(aug)
        self.Ad, self.Bd = E[:n, :n].copy(), E[:n, n:].copy()
        self.n = n

    def phi(self, z: complex) -> np.ndarray:
        """Phi(z) = (zI - Ad)^-1 Bd, (n, 2) complex."""
        return np.linalg.solve(z * np.eye(self.n) - self.Ad, self.Bd)


def learned_response(theta, filt: _DiscreteFilter, w: float, h: float) -> np.ndarray:
    r"""The implemented Q_Theta at z = e^{j w h}: (I - G Phi)^-1 (H + F Phi), (2, 2) complex (001 eq. (6))."""
    n = filt.n
    F, G, H = theta[:, :n], theta[:, n:2 * n], theta[:, 2 * n:]
    Phi = filt.phi(np.exp(1j * w * h))
    return np.linalg.solve(np.eye(2) - G @ Phi, H + F @ Phi)


@dataclass(frozen=True)
class ArmFrequencyRun:
    """One run of step 3 of 001's algorithm on the arm: one frequency, one direction.

    Attributes
    ----------
    w : float [rad/s]
    gamma : (2,) ndarray  direction (unit)
    theta : (2, l) ndarray  the learned Theta at the end
    xi : (2,) complex ndarray
        The learned feedforward's response at w applied to gamma (001 eq. (37)): the phasor of
        the applied u_ff over the last ``periods_lockin`` periods, divided by a.
    xi_theta : (2,) complex ndarray
        Q_Theta(e^{j w h}) gamma from the final Theta alone. On the arm the two differ: the small
        harmonics the arm's nonlinearity leaves in u_fb make Theta ripple at 2 w (Gamma is large
        in the weak directions of eta), and the ripple times eta adds to u_ff at w, so the
        feedforward that P inverts is the applied one, not Q(Theta(t_end)) (measured at 16 rad/s:
        6-16 % apart, while the applied one matches the linearization's P^-1 to 2e-4).
    q_change : float  relative change of xi_theta over the last period (convergence indicator)
    error_ratio : float  |E(w)| / |R(w)| over the last period (lock-in, 001 Fig. 4)
    max_torque : (2,) ndarray [N m]  largest |tau| per joint (must stay inside the limits)
    t : (N,) ndarray [s], e : (N, 2) ndarray [rad]  the tracking error (for plots)
    """

    w: float
    gamma: np.ndarray
    theta: np.ndarray
    xi: np.ndarray
    xi_theta: np.ndarray
    q_change: float
    error_ratio: float
    max_torque: np.ndarray
    t: np.ndarray = field(repr=False)
    e: np.ndarray = field(repr=False)


def fel_frequency_run(arm, posture, w: float, gamma, *, amplitude: float, duration: float, kp, kd,
                      filt: _DiscreteFilter, ff: Feedforward, rate: float, xi2_weight: float = 0.1,
                      record_every: int = 10, periods_lockin: int = 2) -> ArmFrequencyRun:
    r"""FEL on the arm with r = q0 + a gamma sin(w t): 001 eqs. (3)-(7), the lean 1 kHz loop.

    Per step k (h = the physics step): read q, qd; :math:`\tilde r = a\gamma\sin(\omega t_k)`,
    :math:`u_{fb} = K_p (r - q) + K_d (\dot r - \dot q)`; :math:`\eta = [\xi_1; \xi_2; \tilde r]`
    (001 eq. (4), xi_2 filtering u_ff as 001's footnote 3 says); :math:`u_{ff} = \Theta\eta`
    (eq. (6)); apply :math:`\tau = u_{ff} + u_{fb}`, step; :math:`\Theta \mathrel{+}= h\,u_{fb}
    (\Gamma\eta)^T` (eq. (7) with the Gamma of 000 Section 3.3, here
    :func:`~fel_mj.lti.identification.normalized_gain` at w); advance the filters. The
    reference velocity is the backward difference of the reference samples (module docstring).

    Parameters
    ----------
    arm : ArmModel or anything with ``reset``, ``apply``, ``step``, ``q``, ``qd``, ``timestep``
    posture : (2,) [rad]
    w : float [rad/s]
    gamma : (2,)  the direction (unit)
    amplitude : float [rad]
    duration : float [s]
    kp, kd : (2,) or (2, 2)  [N m/rad], [N m s/rad]
    filt : the discretized filter of 001 eq. (3); ff : Feedforward of the same poly, m = 2
    rate : float  c of :func:`~fel_mj.lti.identification.normalized_gain`
    xi2_weight : float  its epsilon
    record_every : int  steps between recorded error samples
    periods_lockin : int  periods of the u_ff lock-in that gives xi

    Returns
    -------
    ArmFrequencyRun
    """
    h = float(arm.timestep)
    q0 = np.asarray(posture, dtype=float)
    g = np.asarray(gamma, dtype=float)
    N = int(round(duration / h))
    Kp, Kd = _gain_matrix(kp, "kp"), _gain_matrix(kd, "kd")
    kp00, kp01, kp10, kp11 = Kp.ravel().tolist()
    kd00, kd01, kd10, kd11 = Kd.ravel().tolist()
    law = FelLaw(normalized_gain(ff, w, amplitude * g, rate, xi2_weight), 2, ff.n_params)  # r = a gamma sin
    l, n = ff.n_params, filt.n
    theta = np.zeros((2, l))
    eta = np.zeros(l)
    xi1, xi2 = eta[:n], eta[n:2 * n]          # views: the filters write into eta
    x1n, x2n = np.zeros(n), np.zeros(n)
    ufb = np.zeros(2)
    uff = np.zeros(2)
    tau = np.zeros(2)
    Ad, Bd = filt.Ad, filt.Bd
    a0, a1 = amplitude * g[0], amplitude * g[1]
    period_steps = int(round(2 * np.pi / w / h))
    n_rec = N // record_every + 1
    t_rec = np.empty(n_rec)
    e_rec = np.empty((n_rec, 2))
    s_buf = np.sin(w * h * np.arange(N + 1))  # the reference, precomputed
    taumax0 = taumax1 = 0.0
    theta_prev = None
    arm.reset(q0)
    qv, qdv = arm.q, arm.qd                     # read-only views of the measurement
    r_prev0, r_prev1 = 0.0, 0.0
    j = 0
    n_last = period_steps * max(1, int(round(periods_lockin)))
    k_last = N - n_last
    uff_last = np.empty((n_last, 2))
    for k in range(N):
        s = s_buf[k]
        rt0, rt1 = a0 * s, a1 * s
        rd0, rd1 = (rt0 - r_prev0) / h, (rt1 - r_prev1) / h   # backward difference, as MuJoCo's qvel
        if k == 0:
            rd0, rd1 = a0 * w, a1 * w
        r_prev0, r_prev1 = rt0, rt1
        e0, e1 = q0[0] + rt0 - qv[0], q0[1] + rt1 - qv[1]
        v0, v1 = rd0 - qdv[0], rd1 - qdv[1]
        ufb[0] = kp00 * e0 + kp01 * e1 + kd00 * v0 + kd01 * v1     # K_fb = Kp + Kd s (PD)
        ufb[1] = kp10 * e0 + kp11 * e1 + kd10 * v0 + kd11 * v1
        eta[2 * n] = rt0
        eta[2 * n + 1] = rt1
        np.dot(theta, eta, out=uff)                           # 001 eq. (6): u_ff = Theta eta
        tau[0] = uff[0] + ufb[0]
        tau[1] = uff[1] + ufb[1]
        if abs(tau[0]) > taumax0:
            taumax0 = abs(tau[0])
        if abs(tau[1]) > taumax1:
            taumax1 = abs(tau[1])
        arm.apply(tau)
        arm.step()
        law.step(theta, ufb, eta, h)                          # 001 eq. (7), Gamma of 000 Sec. 3.3
        np.dot(Ad, xi1, out=x1n)                              # 001 eq. (3), exact for a held input
        x1n += Bd[:, 0] * rt0 + Bd[:, 1] * rt1
        np.dot(Ad, xi2, out=x2n)
        x2n += Bd[:, 0] * uff[0] + Bd[:, 1] * uff[1]
        xi1[:] = x1n
        xi2[:] = x2n
        if k % record_every == 0:
            t_rec[j] = k * h
            e_rec[j, 0], e_rec[j, 1] = e0, e1
            j += 1
        if k == N - 1 - period_steps:
            theta_prev = theta.copy()
        if k >= k_last:
            uff_last[k - k_last] = uff
    t_rec, e_rec = t_rec[:j], e_rec[:j]
    xi_theta = learned_response(theta, filt, w, h) @ g
    q_change = float(np.linalg.norm(xi_theta - learned_response(theta_prev, filt, w, h) @ g)
                     / np.linalg.norm(xi_theta)) if theta_prev is not None else float("inf")
    # lock-in of the error over the last whole period of the record (001 Fig. 4)
    per = 2 * np.pi / w
    sel = t_rec >= t_rec[-1] - per
    tt = t_rec[sel]
    basis = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
    coef, *_ = np.linalg.lstsq(basis, e_rec[sel], rcond=None)
    E = np.linalg.norm(coef[0] + 1j * coef[1])
    tl = h * np.arange(k_last, N)
    basis = np.column_stack([np.sin(w * tl), np.cos(w * tl), np.ones_like(tl)])
    cu, *_ = np.linalg.lstsq(basis, uff_last, rcond=None)
    xi = (cu[0] + 1j * cu[1]) / amplitude          # 001 eq. (37): xi = Q gamma, as applied
    return ArmFrequencyRun(w=float(w), gamma=g.copy(), theta=theta, xi=xi, xi_theta=xi_theta, q_change=q_change,
                           error_ratio=float(E / amplitude), max_torque=np.array([taumax0, taumax1]),
                           t=t_rec, e=e_rec)


@dataclass(frozen=True)
class Linearization:
    """MuJoCo's linearization of the arm at a posture (qd = 0, tau = 0), torque -> joint angle.

    Attributes
    ----------
    A_d, B_d, C : (4, 4), (4, 2), (2, 4) ndarray  x(k+1) = A_d x(k) + B_d tau(k), q = C x
        (``mujoco.mjd_transitionFD``, state [q; qd]).
    A_c, B_c : (4, 4), (4, 2) ndarray  the continuous system whose MuJoCo step is (A_d, B_d):
        the step is semi-implicit, :math:`\\dot q_{k+1} = A_{vq} q_k + A_{vv}\\dot q_k + B_v\\tau_k`,
        :math:`q_{k+1} = q_k + h\\dot q_{k+1}`, so the velocity rows give
        :math:`\\ddot q = (A_{vq} q + (A_{vv} - I)\\dot q + B_v\\tau)/h` and
        :math:`A_c = [0\\ I; A_{vq}/h\\ (A_{vv}-I)/h]`, :math:`B_c = [0; B_v/h]`: relative degree 2, as a
        mechanical system is. (The matrix logarithm of the hold-equivalent is not the right inverse
        here: it reads MuJoCo's half-step phase lead as dynamics, 0.8 % off at 16 rad/s, 3 % at 64.)
    h : float [s]
    """

    A_d: np.ndarray
    B_d: np.ndarray
    C: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    h: float

    def sampled(self, w) -> np.ndarray:
        """P_d(e^{j w h}) = C (zI - A_d)^-1 B_d, (K, 2, 2) complex, w (K,) [rad/s]."""
        z = np.exp(1j * np.atleast_1d(np.asarray(w, float)) * self.h)
        return np.array([self.C @ np.linalg.solve(zi * np.eye(4) - self.A_d, self.B_d) for zi in z])

    def continuous(self, w) -> np.ndarray:
        """P_c(j w) = C (jwI - A_c)^-1 B_c, (K, 2, 2) complex."""
        ww = np.atleast_1d(np.asarray(w, float))
        return np.array([self.C @ np.linalg.solve(1j * wi * np.eye(4) - self.A_c, self.B_c) for wi in ww])


def linearize(arm, posture, eps: float = 1e-6) -> Linearization:
    """``mujoco.mjd_transitionFD`` at (posture, qd = 0, ctrl = 0), and its continuous-time form (see Linearization).

    Reads the model (the comparison only, never the identification loop); leaves the arm reset at the posture.
    """
    q0 = _check_posture(posture)
    m, d = arm.model, arm.data
    arm.reset(q0)
    nx = 2 * m.nv
    A = np.zeros((nx, nx))
    B = np.zeros((nx, m.nu))
    mujoco.mjd_transitionFD(m, d, eps, True, A, B, None, None)
    C = np.zeros((2, nx))
    C[0, 0] = C[1, 1] = 1.0
    h = float(m.opt.timestep)
    nv = m.nv
    Ac = np.zeros((nx, nx))
    Ac[:nv, nv:] = np.eye(nv)
    Ac[nv:, :nv] = A[nv:, :nv] / h                      # velocity rows of the step, per second
    Ac[nv:, nv:] = (A[nv:, nv:] - np.eye(nv)) / h
    Bc = np.zeros((nx, m.nu))
    Bc[nv:] = B[nv:] / h
    arm.reset(q0)
    return Linearization(A_d=A, B_d=B, C=C, A_c=Ac, B_c=Bc, h=h)


@dataclass(frozen=True)
class ArmIdentification:
    """Outcome of :func:`identify_arm`.

    Attributes
    ----------
    posture : (2,) ndarray [rad]
    frequencies : (K,) ndarray [rad/s]
    runs : tuple of ArmFrequencyRun  (K x 2, frequency-major)
    P_points : (K, 2, 2) complex ndarray  the identified sampled plant at the test frequencies,
        :math:`P = \\Gamma\\,[\\xi^1\\ \\xi^2]^{-1}` (eq. (36), Gamma = the directions)
    estimate : LeftFactorization  eq. (37) solved in the Tustin variable (continuous-time form)
    h : float [s]
    settings : dict
    """

    posture: np.ndarray
    frequencies: np.ndarray
    runs: tuple
    P_points: np.ndarray
    estimate: LeftFactorization
    h: float
    settings: dict = field(default_factory=dict)

    def warped(self, w) -> np.ndarray:
        """w' = (2/h) tan(w h / 2) [rad/s]: where the Tustin-domain estimate is evaluated for w."""
        return 2.0 / self.h * np.tan(np.asarray(w, float) * self.h / 2)

    def response(self, w) -> np.ndarray:
        """The identified model's sampled response P_d(e^{j w h}) = P_hat(j w'), (K, 2, 2) complex."""
        return self.estimate.freqresp(self.warped(w))


#: The largest sinusoid amplitude [rad] of an identification run (a quarter turn; 0.02 by default).
MAX_AMPLITUDE = 1.5


def _check_memory(durations, h: float, budget=None, record_every: int = 10) -> None:
    """The memory budget of the identification's runs, before the first: every run keeps its record
    (24 B per ``record_every`` steps), the running one also its reference (8 B per step)."""
    from fel_mj.arm.budget import Budget

    budget = Budget() if budget is None else budget
    steps = [d / h for d in durations]
    need = sum(2 * 24.0 * n / record_every for n in steps) + 8.0 * max(steps) + 4096
    budget.check_bytes(need, f"the identification's {2 * len(steps)} runs (the longest {max(durations):g} s)",
                       "fewer --periods, higher --frequencies, or fewer of them")


def identify_arm(arm=None, *, posture=DEFAULT_POSTURE, frequencies=DEFAULT_FREQUENCIES, amplitude: float = 0.02,
                 duration: float | None = None, periods: int = 40, min_duration: float = 10.0, kp=None, kd=None,
                 rate: float = 3.0, filter_omega: float | None = None,
                 xi2_weight: float = 0.1, budget=None) -> ArmIdentification:
    """The 6-step algorithm of 001 Section IV on the arm, around ``posture``.

    Parameters
    ----------
    arm : ArmModel, optional  (default: the default model)
    posture : (2,) [rad]
    frequencies : (K,) [rad/s]  K >= 2 (eq. (37): 2 m^2 = 8 real equations per frequency,
        16 unknowns for mu = 2 with N_0 = 0)
    amplitude : float [rad]  of each sinusoid (small: the linear regime)
    duration : float [s], optional  per run; default max(min_duration, periods * 2 pi / w)
    kp, kd : (2,) or (2, 2)  the PD K_fb (default ``DEFAULT_KP``, ``DEFAULT_KD``)
    rate : float  c of :func:`~fel_mj.lti.identification.normalized_gain`
    filter_omega : float [rad/s], optional  the filter d(s) = (s + omega)^2 (default: the
        geometric mean of the frequencies)
    """
    from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP
    from fel_mj.arm.model import ArmModel

    arm = ArmModel() if arm is None else arm
    q0 = _check_posture(posture)
    h = float(arm.timestep)
    w = _check_frequencies(frequencies, h)
    if w.size < 2:
        raise ConfigError(f"frequencies must hold at least 2 frequencies (16 unknowns, 8 equations each), got {w.size}")
    amplitude = _check_positive("amplitude", amplitude)
    if amplitude > MAX_AMPLITUDE:  # far outside the linear regime (1e308 overflowed the gain)
        raise ConfigError(f"amplitude must be at most {MAX_AMPLITUDE:g} rad (a small sinusoid: the linear regime), "
                          f"got {amplitude:g}")
    rate = _check_positive("rate", rate)
    kp = _gain_matrix(DEFAULT_KP if kp is None else kp, "kp")
    kd = _gain_matrix(DEFAULT_KD if kd is None else kd, "kd")
    wc = float(np.exp(np.mean(np.log(w)))) if filter_omega is None else _check_positive("filter_omega", filter_omega)
    poly = np.real(np.poly([-wc, -wc]))
    ff = Feedforward(poly, m=2)
    filt = _DiscreteFilter(poly, h)
    G = np.eye(2)
    runs, pts, P_pts = [], [], []
    durations = [max(min_duration, periods * 2 * np.pi / wi) if duration is None else
                 _check_positive("duration", duration) for wi in w]
    _check_memory(durations, h, budget)
    for wi, T in zip(w, durations):
        xis = []
        for k in range(2):
            run = fel_frequency_run(arm, q0, wi, G[:, k], amplitude=amplitude, duration=T, kp=kp, kd=kd,
                                    filt=filt, ff=ff, rate=rate, xi2_weight=xi2_weight)
            runs.append(run)
            xis.append(run.xi)
        Xi = np.column_stack(xis)
        P_pts.append(G @ np.linalg.inv(Xi))                               # eq. (36)
        wp = 2.0 / h * np.tan(wi * h / 2)                                  # Tustin: z = e^{jwh} <-> s = j w'
        pts.append(FrequencyPoint(wp, Xi, G))
    est = fit_left_factorization(pts, 2, n0=np.zeros((2, 2)), weights="equilibrate")   # 001 eq. (37)
    return ArmIdentification(posture=q0, frequencies=w, runs=tuple(runs), P_points=np.array(P_pts), estimate=est,
                             h=h, settings=dict(amplitude=amplitude, rate=rate, kp=kp.tolist(), kd=kd.tolist(),
                                                filter_poly=poly.tolist(), xi2_weight=xi2_weight))


def compare(ident: ArmIdentification, lin: Linearization, n_grid: int = 60) -> dict:
    """Relative errors of the identification against the linearization, per channel.

    Returns
    -------
    dict with
        ``points_mag`` (K, 2, 2): | |P_id| / |P_lin| - 1 | at the test frequencies (the raw eq. (36) points),
        ``points_phase_deg`` (K, 2, 2): phase difference [deg] there,
        ``grid_w`` (n_grid,), ``model_mag`` (n_grid, 2, 2), ``model_phase_deg``: the fitted
        model over the identified band [w_min, w_max] (log grid),
        ``max_points_mag``, ``max_model_mag``, ``max_points_phase_deg``, ``max_model_phase_deg``,
        ``n0_ratio``: max |P_d(-1)| over the smallest max |P_d| in the band (what N_0 = 0 neglects).
    """
    w = ident.frequencies
    Pl = lin.sampled(w)
    pm = np.abs(np.abs(ident.P_points) / np.abs(Pl) - 1)
    pp = np.degrees(np.abs(np.angle(ident.P_points / Pl)))
    grid = np.geomspace(w.min(), w.max(), n_grid)
    Pm, Pg = ident.response(grid), lin.sampled(grid)
    mm = np.abs(np.abs(Pm) / np.abs(Pg) - 1)
    mp = np.degrees(np.abs(np.angle(Pm / Pg)))
    n0 = lin.C @ np.linalg.solve(-np.eye(4) - lin.A_d, lin.B_d)        # P_d(z = -1), dropped by the fit
    n0_ratio = float(np.abs(n0).max() / np.abs(Pg).max(axis=(1, 2)).min())
    return dict(points_mag=pm, points_phase_deg=pp, grid_w=grid, model_mag=mm, model_phase_deg=mp, n0_ratio=n0_ratio,
                max_points_mag=float(pm.max()), max_model_mag=float(mm.max()),
                max_points_phase_deg=float(pp.max()), max_model_phase_deg=float(mp.max()))


def _loop_L(A, B, C, kp, kd):
    r"""L = K (I + P K)^-1 P = (I + K P)^-1 K P for P = (A, B, C, 0) and K = Kp + Kd s (s P = (A, B, CA, CB))."""
    from fel_mj.lti.plant import Plant

    Kp, Kd = _gain_matrix(kp, "kp"), _gain_matrix(kd, "kd")
    Cg, Dg = Kp @ C + Kd @ C @ A, Kd @ C @ B        # K P, proper: P has relative degree >= 1 per channel
    if np.abs(Dg).max() == 0.0:
        # y = G (v - y): the unity-feedback loop in G's own coordinates (no inverse, no reduction)
        return Plant(A - B @ Cg, B, Cg, np.zeros((2, 2)))
    G = Plant(A, B, Cg, Dg)
    eye = Plant(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.eye(2))
    return (eye + G).inverse().series(G).minimal()


def spr_of_feedback(model, kp, kd, *, relative_degree_2: bool = True):
    """000's SPR test (:func:`fel_mj.lti.spr.spr_test`) of L = K_fb (I + P K_fb)^-1 P, K_fb = Kp + Kd s.

    Parameters
    ----------
    model : ArmIdentification or Linearization  (the identified model, or the continuous-time linearization)
    kp, kd : (2,)
    relative_degree_2 : bool
        Impose the mechanical structure, torque -> angle of relative degree 2 (C B = 0), before
        the test: N_1 = 0 in the identified left factorization (the linearization's continuous
        form has it already). The fit carries a small N_1, the hold's half step in the
        Tustin-domain fit, not a property of the arm; with it K P has a feedthrough Kd C B and
        He L(j inf) = He (I + Kd C B)^-1 Kd C B, not positive semidefinite for an asymmetric C B,
        so the test would fail at w -> inf only.

    Returns
    -------
    SprReport
    """
    from fel_mj.lti.spr import spr_test

    A, B, C = _model_abc(model, relative_degree_2)
    return spr_test(_loop_L(A, B, C, kp, kd))


def spr_margins(model, kp, kd, w_max: float = 1e4, n: int = 2000) -> dict:
    """He L on a log grid up to ``w_max`` and the two conditions of SPR at infinity (Tao-Ioannou).

    For L strictly proper of relative degree one (as here), SPR is: L stable, He L(jw) > 0 for
    all finite w, C_L B_L + (C_L B_L)^T > 0 and lim w^2 He L(jw) = -He(C_L A_L B_L) > 0. The
    grid of :func:`fel_mj.lti.spr.spr_test` reaches w ~ 1e5 rad/s, where He L ~ -He(CAB)/w^2 is
    ~1e-8 against |L| ~ 1e-4 and its evaluation can come out at -1e-8; this reports the finite
    band and the limit separately, so that a rejection there can be read for what it is.

    Returns
    -------
    dict: ``he_min`` (min over the grid), ``w_at`` [rad/s], ``cb_min``, ``cab_limit``,
    ``ok`` (all three positive and L stable).
    """
    A, B, C = _model_abc(model)
    L = _loop_L(A, B, C, kp, kd)
    w = np.geomspace(1e-3, w_max, n)
    v = L.evalfr(1j * w)
    he = np.linalg.eigvalsh(0.5 * (v + np.conj(np.transpose(v, (0, 2, 1)))))[:, 0]
    CB, CAB = L.C @ L.B, L.C @ L.A @ L.B
    cb = float(np.linalg.eigvalsh(0.5 * (CB + CB.T)).min())
    cab = float(np.linalg.eigvalsh(-0.5 * (CAB + CAB.T)).min())
    stable = bool(np.all(np.linalg.eigvals(L.A).real < 0))
    i = int(np.argmin(he))
    return dict(he_min=float(he[i]), w_at=float(w[i]), cb_min=cb, cab_limit=cab,
                ok=bool(stable and he[i] > 0 and cb > 0 and cab > 0))


def _model_abc(model, relative_degree_2: bool = True):
    if isinstance(model, ArmIdentification):
        est = model.estimate
        if relative_degree_2:
            N = est.N.copy()
            N[1] = 0.0
            est = LeftFactorization(D=est.D, N=N)
        A, B, C, D = est.state_space()
        if np.abs(D).max() > 0:
            raise ConfigError("the identified model must be strictly proper (N_0 = 0) for a PD K_fb")
        return A, B, C
    if isinstance(model, Linearization):
        return model.A_c, model.B_c, model.C
    raise ConfigError(f"model must be an ArmIdentification or a Linearization, got {type(model).__name__}")


def smallest_spr_kd_scale(model, kp, kd, scales=None) -> float | None:
    """The smallest factor lambda (on a log grid) such that K_fb = Kp + lambda Kd s passes :func:`spr_of_feedback`.

    Choosing K_fb from a model by 000's test: the damping the learning needs for SPR
    (for a decoupled joint H q'' = u the condition is Kd (Kd + d) >= H Kp). None if no
    factor on the grid passes.
    """
    grid = np.geomspace(0.02, 4.0, 41) if scales is None else np.asarray(scales, dtype=float)
    ok = [float(lam) for lam in grid if spr_margins(model, kp, lam * _gain_matrix(kd, "kd"))["ok"]]
    return min(ok) if ok else None


def bode_figure(ident: ArmIdentification, lin: Linearization, path, n_grid: int = 300) -> None:
    """2 x 2 Bode plots (magnitude and phase per channel): linearization vs FEL identification, saved to ``path``
    (atomically: a replaced file is the old one or the whole new one)."""
    from fel_mj.outfiles import save_figure

    save_figure(_bode(ident, lin, n_grid), path, dpi=70)


def bode_figure_object(ident: ArmIdentification, lin: Linearization, n_grid: int = 300):
    """The figure of :func:`bode_figure`, not saved (a matplotlib Figure)."""
    return _bode(ident, lin, n_grid)


def _bode(ident: ArmIdentification, lin: Linearization, n_grid: int = 300):
    """The figure of :func:`bode_figure` (a matplotlib Figure, made without pyplot)."""
    from fel_mj.lti.experiments._result import lean, new_figure

    w = np.geomspace(ident.frequencies.min() / 4, ident.frequencies.max() * 4, n_grid)
    Pl, Pc, Pm = lin.sampled(w), lin.continuous(w), ident.response(w)
    names = ("shoulder", "elbow")
    fig, ax = new_figure(4, 2, (10, 10), sharex=True)
    for i in range(2):
        for j in range(2):
            am, ap = ax[2 * i, j], ax[2 * i + 1, j]
            for val, st, lab in ((Pl, "k-", "MuJoCo linearization (sampled)"),
                                 (Pc, "0.6", "linearization, continuous"),
                                 (Pm, "b--", "FEL identification (fitted)")):
                kw = dict(color="0.6") if st == "0.6" else {}
                fmt = "-" if st == "0.6" else st
                am.semilogx(w, 20 * np.log10(np.abs(val[:, i, j])), fmt, lw=1, label=lab, **kw)
                ap.semilogx(w, np.degrees(np.unwrap(np.angle(val[:, i, j]))), fmt, lw=1, **kw)
            am.plot(ident.frequencies, 20 * np.log10(np.abs(ident.P_points[:, i, j])), "ro", ms=4,
                    label="FEL points, eq. (36)")
            ph_ref = np.degrees(np.unwrap(np.angle(Pl[:, i, j])))
            pts = np.degrees(np.angle(ident.P_points[:, i, j]))
            near = np.interp(ident.frequencies, w, ph_ref)
            ap.plot(ident.frequencies, pts + 360 * np.round((near - pts) / 360), "ro", ms=4)
            for a in (am, ap):
                a.axvspan(ident.frequencies.min(), ident.frequencies.max(), color="0.93", zorder=0)
            am.set(title=f"{names[j]} torque -> {names[i]} angle", ylabel="|P| [dB rad/(N m)]")
            ap.set(ylabel="phase [deg]")
    for j in range(2):
        ax[3, j].set(xlabel="w [rad/s]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(f"Arm at q0 = ({ident.posture[0]:g}, {ident.posture[1]:g}) rad: identified by FEL "
                 f"(001 Section IV) vs mjd_transitionFD (grey band: identified)")
    lean(*ax.ravel())
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.05, top=0.94, hspace=0.3, wspace=0.22)
    return fig


#: The reproduction's shorter experiment (``fel-mj reproduce sugimoto_arm``): three frequencies, six
#: periods (at least 1 s) per run; ``fel-mj identify-arm`` runs the full study (four, forty, 10 s).
REPRO_FREQUENCIES = (4.0, 8.0, 16.0)
REPRO_PERIODS = 6


def sugimoto_arm(*, frequencies=REPRO_FREQUENCIES, periods: int = REPRO_PERIODS, min_duration: float = 1.0):
    """001 Section V-D, finished on the MuJoCo arm: FEL frequency-response identification and 000's SPR test.

    001: "It is also possible to verify the proposed method by experiment with the two-link manipulator
    ... The authors are currently analyzing the data, but have not finished identification of the
    manipulator". Here :func:`identify_arm` (default posture and PD, ``frequencies``, ``periods`` per
    run) against :func:`linearize` (``mujoco.mjd_transitionFD``, the comparison's only model access),
    then :func:`spr_margins` of the default diagonal PD and of :func:`model_based_pd` on both models.

    Returns
    -------
    ExperimentResult with ``rows``, ``plot(path)`` (the 2 x 2 Bode figure), ``ident``, ``lin``, ``cmp``.
    """
    from dataclasses import dataclass as _dc, field as _field

    from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP
    from fel_mj.arm.model import ArmModel
    from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult

    @_dc(frozen=True, eq=False)
    class ArmReproduction(ExperimentResult):
        ident: object = _field(default=None, repr=False)
        lin: object = _field(default=None, repr=False)
        cmp: dict = _field(default_factory=dict, repr=False)

        def _draw(self):
            return _bode(self.ident, self.lin, 200)

    arm = ArmModel()
    ident = identify_arm(arm, frequencies=frequencies, periods=periods, min_duration=min_duration)
    lin = linearize(arm, ident.posture)
    c = compare(ident, lin)
    Kp, Kd = model_based_pd(ident, 11.5, 0.7)
    verdict = {(k, m): spr_margins(model, kp, kd)["ok"]
               for k, kp, kd in (("default", DEFAULT_KP, DEFAULT_KD), ("model-based", Kp, Kd))
               for m, model in (("identified", ident), ("linearization", lin))}
    longest = max(r.t[-1] for r in ident.runs)
    rows = [
        ClaimRow("001 V-D: the two-link manipulator identified by FEL frequency response (001 eqs. (35)-(37), MIMO)",
                 "not finished in 001",
                 f"around q0 = ({ident.posture[0]:g}, {ident.posture[1]:g}) rad, {len(ident.runs)} runs at "
                 f"{', '.join(f'{w:g}' for w in ident.frequencies)} rad/s ({periods} periods, longest "
                 f"{longest:.3g} s): the 2x2 torque -> angle response within {100 * c['max_points_mag']:.2g} % in "
                 f"magnitude ({c['max_points_phase_deg']:.2g} deg) of mujoco.mjd_transitionFD at the test "
                 f"frequencies, the fitted model within {100 * c['max_model_mag']:.2g} % over the band; the "
                 f"loop read only measured q, qd; largest |E|/|R| {max(r.error_ratio for r in ident.runs):.1e}",
                 bool(c["max_points_mag"] < 0.01 and c["max_model_mag"] < 0.01)),
        ClaimRow("000's SPR test of L = K_fb (I + P K_fb)^-1 P on the identified model agrees with the linearization",
                 "(000 Theorem 1 applied to the identified arm)",
                 "default diagonal PD: SPR " + ("yes" if verdict[("default", "identified")] else "no")
                 + " (identified), " + ("yes" if verdict[("default", "linearization")] else "no")
                 + " (linearization); PD proportional to the identified inertia, M_hat (11.5^2 + 2 0.7 11.5 s): "
                 + ("yes" if verdict[("model-based", "identified")] else "no") + " / "
                 + ("yes" if verdict[("model-based", "linearization")] else "no"),
                 bool(verdict[("default", "identified")] == verdict[("default", "linearization")]
                      and verdict[("model-based", "identified")] == verdict[("model-based", "linearization")]
                      and verdict[("model-based", "identified")])),
    ]
    return ArmReproduction(name="sugimoto_arm", title="001 Section V-D on the MuJoCo arm: identification by FEL "
                           "frequency response", rows=rows, ident=ident, lin=lin, cmp=c)


def arm_study(arm=None, *, posture=DEFAULT_POSTURE, frequencies=DEFAULT_FREQUENCIES, amplitude: float = 0.02,
              periods: int = 40, min_duration: float = 10.0, rate: float = 3.0, omega: float = 11.5,
              zeta: float = 0.7) -> dict:
    """The whole arm study: identify with the default PD, compare, choose K_fb by SPR, check it on the arm.

    1. :func:`identify_arm` with ``DEFAULT_KP``/``DEFAULT_KD``, and :func:`compare` with
       :func:`linearize` (the only model access).
    2. 000's SPR test of the default PD on the identified model and on the linearization
       (:func:`spr_of_feedback`, :func:`spr_margins`), the smallest Kd scale that would pass
       (:func:`smallest_spr_kd_scale`), and the model-based PD of :func:`model_based_pd`
       (``omega``, ``zeta``) chosen from the identified inertia, tested the same way.
    3. On the arm: the identification run again under the chosen K_fb (the learning converges,
       and its estimate agrees with the first).

    Returns
    -------
    dict with ``ident``, ``lin``, ``cmp``, ``spr`` (rows), ``chosen`` (Kp, Kd), ``ident_chosen``, ``cmp_chosen``.
    """
    from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP
    from fel_mj.arm.model import ArmModel

    arm = ArmModel() if arm is None else arm
    kw = dict(posture=posture, frequencies=frequencies, amplitude=amplitude, periods=periods,
              min_duration=min_duration, rate=rate)
    ident = identify_arm(arm, **kw)
    lin = linearize(arm, posture)
    cmp_ = compare(ident, lin)
    Kp, Kd = model_based_pd(ident, omega, zeta)
    rows = []
    for name, kp, kd in (("default PD (DEFAULT_KP, DEFAULT_KD)", DEFAULT_KP, DEFAULT_KD),
                         (f"model-based PD M_hat ({omega:g}^2 + 2 {zeta:g} {omega:g} s)", Kp, Kd)):
        for mname, model in (("identified", ident), ("linearization", lin)):
            rep = spr_of_feedback(model, kp, kd)
            mar = spr_margins(model, kp, kd)
            rows.append(dict(k_fb=name, model=mname, spr_test=rep.spr, spr_min=rep.min_re, spr_w=rep.w_min,
                             reason=rep.reason, **mar))
    kd_scale = {mname: smallest_spr_kd_scale(model, DEFAULT_KP, DEFAULT_KD)
                for mname, model in (("identified", ident), ("linearization", lin))}
    ident2 = identify_arm(arm, kp=Kp, kd=Kd, **kw)
    return dict(ident=ident, lin=lin, cmp=cmp_, spr=rows, kd_scale=kd_scale, chosen=(Kp, Kd),
                ident_chosen=ident2, cmp_chosen=compare(ident2, lin))


def format_study(res: dict) -> str:
    """Markdown tables of :func:`arm_study`."""
    ident, c = res["ident"], res["cmp"]
    names = ("shoulder", "elbow")
    L = [f"Posture q0 = ({ident.posture[0]:g}, {ident.posture[1]:g}) rad, amplitude {ident.settings['amplitude']:g} "
         f"rad, K_fb = PD {ident.settings['kp']} / {ident.settings['kd']}, filter poly "
         f"{[round(v, 3) for v in ident.settings['filter_poly']]}, rate c = {ident.settings['rate']:g}", "",
         "| w [rad/s] | direction | run [s] | abs(E)/abs(R) | max abs(tau) [N m] |", "|---|---|---|---|---|"]
    for r in ident.runs:
        L.append(f"| {r.w:g} | {names[int(np.argmax(r.gamma))]} | {r.t[-1]:.1f} | {r.error_ratio:.1e} | "
                 f"{r.max_torque[0]:.3f}, {r.max_torque[1]:.3f} |")
    L += ["", "Identified vs `mjd_transitionFD` (sampled, like for like), relative magnitude error "
          "and phase error per channel (output <- input):", "",
          "| w [rad/s] | " + " | ".join(f"{names[i]} <- {names[j]}" for i in range(2) for j in range(2)) + " |",
          "|---|---|---|---|---|"]
    for k, w in enumerate(ident.frequencies):
        L.append(f"| {w:g} | " + " | ".join(f"{c['points_mag'][k, i, j]:.1e}, {c['points_phase_deg'][k, i, j]:.3f} deg"
                                             for i in range(2) for j in range(2)) + " |")
    L += ["", f"Worst over the band [{ident.frequencies.min():g}, {ident.frequencies.max():g}] rad/s: points "
          f"{100 * c['max_points_mag']:.3g} % in magnitude, {c['max_points_phase_deg']:.3g} deg; fitted model on a "
          f"60-point grid {100 * c['max_model_mag']:.3g} %, {c['max_model_phase_deg']:.3g} deg (N_0 = 0 neglects "
          f"{c['n0_ratio']:.1e} of abs(P)).", "",
          "000's SPR test of L = K_fb (I + P K_fb)^-1 P:", "",
          "| K_fb | model | spr_test | its min He L (at w) | He L min on [1e-3, 1e4] rad/s | CB | -He CAB | SPR |",
          "|---|---|---|---|---|---|---|---|"]
    for r in res["spr"]:
        L.append(f"| {r['k_fb']} | {r['model']} | {r['spr_test']} | {r['spr_min']:.2g} ({r['spr_w']:.3g}) | "
                 f"{r['he_min']:.2g} ({r['w_at']:.3g}) | {r['cb_min']:.3g} | {r['cab_limit']:.3g} | {r['ok']} |")
    Kp, Kd = res["chosen"]
    c2 = res["cmp_chosen"]
    L += ["", "Smallest factor on DEFAULT_KD (grid 0.02-4) that makes the diagonal PD SPR: "
          + ", ".join(f"{k}: {v}" for k, v in res["kd_scale"].items()) + ".", "",
          f"Chosen K_fb: Kp = {np.round(Kp, 3).tolist()}, Kd = {np.round(Kd, 3).tolist()}. On the arm under it: "
          f"largest abs(E)/abs(R) {max(r.error_ratio for r in res['ident_chosen'].runs):.1e}, max abs(tau) "
          f"{max(r.max_torque.max() for r in res['ident_chosen'].runs):.3f} N m; its identification vs the "
          f"linearization {100 * c2['max_points_mag']:.3g} % (points), {100 * c2['max_model_mag']:.3g} % (model)."]
    return "\n".join(L) + "\n"
