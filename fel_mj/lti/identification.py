"""Closed-loop plant identification by frequency response, 001 Sections IV and V-B.

Two ways to the plant's coefficients from closed-loop experiments with
sinusoidal references, both ending in the same linear least-squares fit:

* **FEL** (001 Section IV). Run FEL with :math:`r_i^k(t) = \\gamma_i^k \\sin(\\omega_i t)`
  (001 eq. (35)). Once the error has vanished, :math:`P(j\\omega_i) Q_{\\Theta_i^k}(j\\omega_i)
  \\gamma_i^k = \\gamma_i^k` (eq. (36)): the learned feedforward is the plant inverse *at
  that frequency*, although :math:`\\Theta` need not reach :math:`\\Theta_0`. No knowledge of
  :math:`K_{fb}` is used. :func:`identify_by_fel` runs the 6-step algorithm of
  Section IV and stops each run when it has converged: by default when the error at
  omega_i has vanished and the learned Q(j omega_i) has stopped changing from one period
  to the next (:func:`detect_fel_convergence`), or on either test alone
  (:func:`detect_convergence`, :func:`detect_q_convergence`).
* **Conventional, one degree of freedom** (001 Section V-B). No feedforward: measure the
  closed-loop response :math:`T(j\\omega) = Y/R` by correlation over whole periods after
  the transients, recover :math:`P = T (I - T)^{-1} K^{-1}` (SISO :math:`T / (K(1-T))`)
  with knowledge of :math:`K_{fb}`. :func:`identify_by_closed_loop_response`.

The fit (:func:`fit_left_factorization`) solves 001 eq. (37) for the left factorization
:math:`P = \\mathcal D^{-1}\\mathcal N` of eqs. (33)-(34),

.. math::

    \\mathcal N(j\\omega_i)[\\xi_i^1 \\cdots \\xi_i^m] = \\mathcal D(j\\omega_i)[\\gamma_i^1 \\cdots \\gamma_i^m],
    \\quad \\mathcal D(s) = s^\\mu I + \\dots + D_\\mu,\\;
    \\mathcal N(s) = s^\\mu N_0 + \\dots + N_\\mu,

real and imaginary parts stacked, by least squares when more frequencies are given
than needed. Counting: :math:`(2\\mu+1)m^2` unknowns, :math:`2m^2` real equations per
frequency (:math:`m^2` at :math:`\\omega = 0`), so :math:`\\mu` frequencies determine
everything but :math:`N_0`; 001's example (eq. (38)-(39)) takes :math:`N_0 = 1` as known,
which is what ``n0=`` does here; without it one more frequency is needed.

Discrete time: a plant with a sample time (002's DTFEL) is identified the same way, with
z = e^{j omega dt} in place of s in eqs. (33)-(37) (``dt=`` of :func:`fit_left_factorization`;
the experiment functions take it from the plant).

Printed-number note: 001 Section IV's 4x4 system below eq. (39) is the same as eq. (39)
reordered, with the unknowns ordered (d1, d2, n1, n2); the implementation builds the
general eq. (37) instead and the tests check it reproduces that special case.

Conditioning: for 001's example the 4x4 system has condition number ~400, so an error of
1e-4 in Q(j omega_i) moves the coefficients by up to ~0.05. This is why the stopping
test also watches Q itself, not the error alone, and why 001's printed Q_Theta1, Q_Theta2
(four significant digits) determine its printed P_FEL only up to rounding (half a unit of
their last digits moves the error over [0.002, 2.4]; see
:func:`fel_mj.lti.experiments.sugimoto.printed_q_rounding`).

Accuracy on an arbitrary plant (issue 11; docs/identification.md): with 001 eq. (7)'s scalar
alpha the quadrature part of P Q - 1 learns slowly wherever r dominates the regressor, so
Theta has not converged in a 60 s budget; :func:`normalized_gain` (a constant Gamma scaled to
the regressor at each test frequency), the extrapolated-Q stop :func:`detect_q_limit` and the
equilibrated fit together (:data:`ACCURATE`) give <= 0.1 % worst coefficient error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from fel_mj.errors import ConfigError, FelValueError, ParameterError
from fel_mj.lti._check import check_rng

__all__ = [
    "FrequencyPoint",
    "LeftFactorization",
    "fit_left_factorization",
    "points_from_inverse",
    "points_from_response",
    "phasor",
    "whole_period_window",
    "plant_from_closed_loop",
    "detect_convergence",
    "detect_q_convergence",
    "detect_fel_convergence",
    "detect_q_limit",
    "normalized_gain",
    "ACCURATE",
    "FelRun",
    "FelIdentification",
    "ConventionalRun",
    "ConventionalIdentification",
    "identify_by_fel",
    "identify_by_closed_loop_response",
    "siso_coefficient_errors",
]


#: Settings of :func:`identify_by_fel` for accuracy on an arbitrary stable biproper SISO plant
#: (docs/identification.md): per-frequency normalized gain with rate c = 3, the
#: extrapolated-Q stop at 1e-9, the equilibrated fit. Calibrated on SISO plants: on the 2 x 2
#: plant of tests/test_lti_identification.py it learns slower than a fixed alpha = 30 (docs).
ACCURATE = dict(gain="normalized", alpha=3.0, criterion="q_limit", tol=1e-9, weights="equilibrate")


# --------------------------------------------------------------------------- data

def _check_square(a, m: int | None, name: str, dtype=complex) -> np.ndarray:
    """The one checker of an (m, m) matrix (scalars read as 1 x 1)."""
    x = np.asarray(a, dtype=dtype)
    if x.ndim == 0:
        x = x.reshape(1, 1)
    if x.ndim != 2 or x.shape[0] != x.shape[1] or (m is not None and x.shape[0] != m):
        want = "(m, m)" if m is None else f"({m}, {m})"
        raise FelValueError(f"{name} must be a square matrix {want} (or a scalar for SISO), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise FelValueError(f"{name} must be finite, got NaN or inf")
    return x


@dataclass(frozen=True)
class FrequencyPoint:
    """The data of 001 eq. (37) at one frequency.

    Attributes
    ----------
    w : float [rad/s]
        omega_i >= 0.
    xi : (m, m) complex ndarray
        Columns xi_i^k = Q_Theta(j omega_i) gamma_i^k, estimates of P(j omega_i)^-1 gamma_i^k.
    gamma : (m, m) complex ndarray
        Columns gamma_i^k, linearly independent (001 eq. (35)).
    """

    w: float
    xi: np.ndarray
    gamma: np.ndarray

    def __post_init__(self):
        if not (np.isscalar(self.w) and np.isfinite(self.w) and self.w >= 0):
            raise FelValueError(f"w must be a non-negative frequency [rad/s], got {self.w!r}")
        xi = _check_square(self.xi, None, "xi")
        gamma = _check_square(self.gamma, xi.shape[0], "gamma")
        if abs(np.linalg.det(gamma)) < 1e-12 * max(1.0, np.abs(gamma).max()) ** gamma.shape[0]:
            raise FelValueError("gamma's columns (the directions gamma_i^k) must be linearly independent")
        object.__setattr__(self, "w", float(self.w))
        object.__setattr__(self, "xi", xi)
        object.__setattr__(self, "gamma", gamma)

    @property
    def m(self) -> int:
        return self.xi.shape[0]


def points_from_inverse(w, q_inv) -> list[FrequencyPoint]:
    """Frequency points from estimates of the plant inverse P(j w)^-1 (gamma = I).

    Parameters
    ----------
    w : (K,) array_like [rad/s]
    q_inv : (K,) or (K, m, m) array_like, complex
        Q(j w_i), e.g. the learned feedforward's frequency response.
    """
    ww = np.atleast_1d(np.asarray(w, dtype=float))
    q = np.asarray(q_inv, dtype=complex)
    if q.ndim == 1:
        q = q[:, None, None]
    if q.shape[0] != ww.size:
        raise FelValueError(f"q_inv must have one entry per frequency ({ww.size}), got shape {q.shape}")
    return [FrequencyPoint(wi, qi, np.eye(qi.shape[0])) for wi, qi in zip(ww, q)]


def points_from_response(w, p_hat) -> list[FrequencyPoint]:
    """Frequency points from estimates of the plant response P(j w) (xi = I, gamma = P).

    ``N(jw) I = D(jw) P(jw)`` is 001 eq. (37) with these points, so a measured P feeds
    the same fit as a learned inverse.
    """
    ww = np.atleast_1d(np.asarray(w, dtype=float))
    p = np.asarray(p_hat, dtype=complex)
    if p.ndim == 1:
        p = p[:, None, None]
    if p.shape[0] != ww.size:
        raise FelValueError(f"p_hat must have one entry per frequency ({ww.size}), got shape {p.shape}")
    return [FrequencyPoint(wi, np.eye(pi.shape[0]), pi) for wi, pi in zip(ww, p)]


@dataclass(frozen=True)
class LeftFactorization:
    """A plant as a left polynomial fraction P(s) = D(s)^-1 N(s), 001 eqs. (33)-(34).

    Continuous time (``dt=None``), or discrete time with z in place of s (``dt`` [s]).

    Attributes
    ----------
    D : (mu+1, m, m) ndarray
        D[0] = I, D[k] = D_k: :math:`\\mathcal D(s) = \\sum_k D_k s^{\\mu-k}`.
    N : (mu+1, m, m) ndarray
        N[k] = N_k: :math:`\\mathcal N(s) = \\sum_k N_k s^{\\mu-k}`; N_0 nonsingular (biproper).
    residual : float
        Norm of the least-squares residual of eq. (37) (0 when exactly determined).
    dt : float or None [s]
        Sample time of a discrete-time factorization in z.
    """

    D: np.ndarray
    N: np.ndarray
    residual: float = 0.0
    dt: float | None = None

    def __post_init__(self):
        D = np.asarray(self.D, dtype=float)
        N = np.asarray(self.N, dtype=float)
        if D.ndim != 3 or D.shape != N.shape or D.shape[1] != D.shape[2] or D.shape[0] < 2:
            raise ParameterError(f"D and N must both have shape (mu+1, m, m) with mu >= 1, got {D.shape}, {N.shape}")
        if not np.allclose(D[0], np.eye(D.shape[1])):
            raise ParameterError("D must be monic: D[0] = I")
        if self.dt is not None and not (np.isscalar(self.dt) and np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"dt must be None (continuous) or a positive sample time [s], got {self.dt!r}")
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "N", N)

    @property
    def mu(self) -> int:
        return self.D.shape[0] - 1

    @property
    def m(self) -> int:
        return self.D.shape[1]

    @property
    def num(self) -> np.ndarray:
        """SISO numerator coefficients (mu+1,), highest power first."""
        self._need_siso()
        return self.N[:, 0, 0].copy()

    @property
    def den(self) -> np.ndarray:
        """SISO monic denominator coefficients (mu+1,), highest power first."""
        self._need_siso()
        return self.D[:, 0, 0].copy()

    def _need_siso(self):
        if self.m != 1:
            raise FelValueError(f"num/den are for SISO factorizations, this one has m = {self.m}")

    def freqresp(self, w) -> np.ndarray:
        """P(j w) = D(jw)^-1 N(jw) (or at z = e^{j w dt}), (K, m, m) complex for w (K,) [rad/s]."""
        s = _frequency_variable(w, self.dt)
        powers = s[:, None] ** np.arange(self.mu, -1, -1)[None, :]  # (K, mu+1)
        Dw = np.einsum("kp,pij->kij", powers, self.D)
        Nw = np.einsum("kp,pij->kij", powers, self.N)
        return np.linalg.solve(Dw, Nw)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Block observer-form realization (A, B, C, D) of D^-1 N.

        With :math:`\\mathcal N = N_0 \\mathcal D + \\tilde{\\mathcal N}`,
        :math:`\\tilde N_k = N_k - N_0 D_k`, the realization has A with first block
        column :math:`-D_1, \\dots, -D_\\mu` and identities above the diagonal,
        :math:`B = [\\tilde N_1; \\dots; \\tilde N_\\mu]`, :math:`C = [I\\; 0 \\cdots 0]`,
        feedthrough :math:`N_0`.
        """
        mu, m = self.mu, self.m
        A = np.zeros((mu * m, mu * m))
        B = np.zeros((mu * m, m))
        for k in range(1, mu + 1):
            A[(k - 1) * m:k * m, :m] = -self.D[k]
            if k < mu:
                A[(k - 1) * m:k * m, k * m:(k + 1) * m] = np.eye(m)
            B[(k - 1) * m:k * m] = self.N[k] - self.D[k] @ self.N[0]
        C = np.zeros((m, mu * m))
        C[:, :m] = np.eye(m)
        return A, B, C, self.N[0].copy()

    def to_plant(self):
        """The estimate as a :class:`fel_mj.lti.plant.Plant` (discrete when ``dt`` is set)."""
        from fel_mj.lti.plant import Plant

        if self.m == 1:
            return Plant.tf(self.num, self.den, dt=self.dt)
        A, B, C, D = self.state_space()
        return Plant(A, B, C, D, self.dt)


def _frequency_variable(w, dt) -> np.ndarray:
    """s = j w, or z = e^{j w dt} in discrete time, for w (K,) [rad/s]."""
    ww = np.atleast_1d(np.asarray(w, dtype=float))
    return 1j * ww if dt is None else np.exp(1j * ww * float(dt))


def fit_left_factorization(points: Sequence[FrequencyPoint], mu: int, *, n0=None,
                           dt: float | None = None, weights: str = "none") -> LeftFactorization:
    """Solve 001 eq. (37) for the coefficient matrices of eq. (34), by least squares.

    Parameters
    ----------
    points : sequence of FrequencyPoint
        One per frequency, all of the same size m.
    mu : int
        Degree of D(s) and N(s) (the plant's McMillan degree per channel for SISO).
    n0 : (m, m) array_like or float, optional
        Known high-frequency gain N_0 = P(inf) (001's example takes N_0 = 1). If None it is
        estimated, which needs one more frequency.
    dt : float or None [s]
        None: continuous time, eq. (37) at s = j omega_i. A sample time: the same equation in
        z at z = e^{j omega_i dt} (a discrete plant, e.g. 002's); then omega_i < pi / dt.
    weights : {"none", "equilibrate"}
        ``"none"``: eq. (37) as written, whose rows at omega_i scale like omega_i^mu, so the
        highest frequency dominates an over-determined fit. ``"equilibrate"``: the unknowns
        of s^j scaled by omega_c^j, omega_c the geometric mean of the frequencies (column
        scaling), then every frequency's equations divided by the norm of their
        coefficients (row equilibration): an exactly determined system keeps its solution,
        an over-determined one weighs every frequency alike.

    Returns
    -------
    LeftFactorization

    Raises
    ------
    FelValueError
        When the data do not determine the unknowns (too few frequencies/directions).
    """
    if isinstance(mu, bool) or not isinstance(mu, (int, np.integer)) or mu < 1:
        raise FelValueError(f"mu must be a positive integer degree, got {mu!r}")
    pts = list(points)
    if not pts or not all(isinstance(p, FrequencyPoint) for p in pts):
        raise FelValueError("points must be a non-empty sequence of FrequencyPoint")
    m = pts[0].m
    if any(p.m != m for p in pts):
        raise FelValueError(f"all points must have the same size m, got {[p.m for p in pts]}")
    if dt is not None:
        if not (np.isscalar(dt) and np.isfinite(dt) and dt > 0):
            raise FelValueError(f"dt must be None (continuous) or a positive sample time [s], got {dt!r}")
        fast = [p.w for p in pts if p.w * dt >= np.pi]
        if fast:
            raise FelValueError(f"frequencies must lie below the Nyquist frequency pi/dt = {np.pi / dt:.4g} "
                                f"rad/s, got {fast[0]:g}")
    if weights not in ("none", "equilibrate"):
        raise FelValueError(f"weights must be 'none' or 'equilibrate', got {weights!r}")
    N0 = None if n0 is None else _check_square(n0, m, "n0", dtype=float)
    n_unknown_blocks = 2 * mu + (1 if N0 is None else 0)
    eq = weights == "equilibrate"
    wc = 1.0
    if eq and dt is None:   # (z = e^{j w dt} has modulus 1: no column scale in discrete time)
        pos = np.array([p.w for p in pts if p.w > 0])
        wc = float(np.exp(np.mean(np.log(pos)))) if pos.size else 1.0
    # the unknown multiplying s^j is solved for as wc^j times itself
    col_scale = ([wc ** mu] if N0 is None else []) + [wc ** (mu - k) for k in range(1, mu + 1)] * 2
    cols, rhs = [], []
    for p in pts:
        s = complex(_frequency_variable(p.w, dt)[0])
        blocks = []
        if N0 is None:
            blocks.append(s ** mu * p.xi)
        blocks += [s ** (mu - k) * p.xi for k in range(1, mu + 1)]          # N_1 .. N_mu
        blocks += [-(s ** (mu - k)) * p.gamma for k in range(1, mu + 1)]    # D_1 .. D_mu
        phi = np.vstack([bk / cs for bk, cs in zip(blocks, col_scale)])    # 001 eq. (37)
        b = s ** mu * p.gamma
        if N0 is not None:
            b = b - N0 @ (s ** mu * p.xi)
        if eq:                                                              # row equilibration
            row = float(np.sqrt(np.sum(np.abs(phi) ** 2) + np.sum(np.abs(b) ** 2)))
            phi, b = phi / row, b / row
        cols += [phi.real, phi.imag]
        rhs += [b.real, b.imag]
    Phi = np.hstack(cols)          # (n_unknown_blocks*m, ncols)
    Bm = np.hstack(rhs)            # (m, ncols)
    need = n_unknown_blocks * m
    rank = np.linalg.matrix_rank(Phi)
    if rank < need:
        raise FelValueError(
            f"{len(pts)} frequency point(s) give rank {rank} < {need} unknown rows for mu={mu}, m={m}"
            f"{'' if N0 is not None else ' with N_0 unknown'}: give more frequencies"
            f"{' or the known high-frequency gain n0' if N0 is None else ''}")
    Xt, *_ = np.linalg.lstsq(Phi.T, Bm.T, rcond=None)
    X = Xt.T                       # (m, n_unknown_blocks*m)
    resid = float(np.linalg.norm(Phi.T @ Xt - Bm.T))
    blocks = [X[:, i * m:(i + 1) * m] / col_scale[i] for i in range(n_unknown_blocks)]
    if N0 is None:
        N0 = blocks.pop(0)
    Nk = [N0] + blocks[:mu]
    Dk = [np.eye(m)] + blocks[mu:]
    return LeftFactorization(D=np.array(Dk), N=np.array(Nk), residual=resid, dt=dt)


def siso_coefficient_errors(est: LeftFactorization, num, den) -> dict[str, float]:
    """Coefficient errors of a SISO estimate against a true num/den (den made monic).

    Returns
    -------
    dict
        ``"n1".. "n_mu"``, ``"d1".. "d_mu"`` (estimate minus true), ``"max_abs"``, and
        ``"max_rel"`` (largest |error| / |true| over the non-zero true coefficients).
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if den.size != est.mu + 1 or num.size > den.size:
        raise FelValueError(f"true den must have degree mu={est.mu} and num degree <= mu, got {den}, {num}")
    num = np.concatenate([np.zeros(den.size - num.size), num]) / den[0]
    den = den / den[0]
    out: dict[str, float] = {}
    errs, rels = [], []
    for name, e_coef, t_coef in (("n", est.num, num), ("d", est.den, den)):
        for k in range(1, est.mu + 1):
            err = float(e_coef[k] - t_coef[k])
            out[f"{name}{k}"] = err
            errs.append(abs(err))
            if t_coef[k] != 0:
                rels.append(abs(err) / abs(t_coef[k]))
    if est.num[0] != num[0]:
        out["n0"] = float(est.num[0] - num[0])
        errs.append(abs(out["n0"]))
    out["max_abs"] = max(errs)
    out["max_rel"] = max(rels) if rels else float("nan")
    return out


# --------------------------------------------------------------------------- measurement

def whole_period_window(t, w: float, *, t_start: float | None = None, t_end: float | None = None,
                        periods: int | None = None) -> np.ndarray:
    """Boolean mask of the last whole number of periods 2 pi / w inside [t_start, t_end].

    Parameters
    ----------
    t : (N,) ndarray [s]
    w : float [rad/s], positive
    t_start, t_end : float [s], optional
        Default the record's ends.
    periods : int, optional
        Use exactly this many periods ending at t_end (default: as many as fit).
    """
    tt = np.asarray(t, dtype=float)
    if not (np.isscalar(w) and w > 0 and np.isfinite(w)):
        raise FelValueError(f"w must be a positive frequency [rad/s], got {w!r}")
    lo = tt[0] if t_start is None else float(t_start)
    hi = tt[-1] if t_end is None else float(t_end)
    period = 2 * np.pi / w
    fit = int(np.floor((hi - lo) / period + 1e-9))
    n = fit if periods is None else int(periods)
    if n < 1 or n > fit:
        raise FelValueError(f"[{lo:g}, {hi:g}] s holds {fit} whole period(s) of {period:.4g} s, "
                            f"need at least {max(n, 1)}")
    start = hi - n * period
    return (tt >= start - 1e-12) & (tt <= hi + 1e-12)


def phasor(x, t, w: float, mask=None) -> np.ndarray:
    """Complex amplitude X of x(t) ~ Im(X e^{j w t}) + c by least squares (a lock-in).

    With x = a sin(w t) + b cos(w t) + c, X = a + j b; so for r = gamma sin(w t) the
    phasor is gamma and Y/R is the frequency response. Over whole periods this is the
    single-bin DFT; the least-squares form also stays exact when the window's ends fall
    between samples.

    Parameters
    ----------
    x : (N,) or (N, m) array_like
    t : (N,) array_like [s]
    w : float [rad/s]
    mask : (N,) bool array_like, optional
        Samples to use (e.g. :func:`whole_period_window`).

    Returns
    -------
    X : complex or (m,) complex ndarray
    """
    xx = np.asarray(x, dtype=float)
    tt = np.asarray(t, dtype=float)
    squeeze = xx.ndim == 1
    if squeeze:
        xx = xx[:, None]
    if xx.shape[0] != tt.shape[0]:
        raise FelValueError(f"x and t must have the same length, got {xx.shape[0]} and {tt.shape[0]}")
    if mask is not None:
        xx, tt = xx[mask], tt[mask]
    if tt.size < 4:
        raise FelValueError(f"phasor needs at least 4 samples, got {tt.size}")
    basis = np.column_stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)])
    coef, *_ = np.linalg.lstsq(basis, xx, rcond=None)
    X = coef[0] + 1j * coef[1]
    return complex(X[0]) if squeeze else X


def plant_from_closed_loop(T, K) -> np.ndarray:
    """Plant response from the 1DOF closed-loop response T = (I + P K)^-1 P K, 001 Section V-B.

    .. math:: P = T (I - T)^{-1} K^{-1}   \\quad (\\text{SISO: } T / (K (1 - T)))

    Parameters
    ----------
    T : (m, m) complex array_like or complex
        Measured response from r to y at one frequency.
    K : (m, m) array_like or float
        The feedback controller's response K(j w) at that frequency (known to this method).
    """
    Tm = _check_square(T, None, "T")
    Km = _check_square(K, Tm.shape[0], "K")
    eye = np.eye(Tm.shape[0])
    return Tm @ np.linalg.solve(eye - Tm, np.linalg.inv(Km))


def detect_convergence(t, e, r, w: float, *, tol: float, t_end: float | None = None,
                       periods: int = 1) -> tuple[bool, float]:
    """First time the tracking error at the test frequency has vanished.

    The criterion: the error's lock-in amplitude over the last ``periods`` whole periods is
    below ``tol`` times the reference's, :math:`|E(j\\omega)| \\le tol\\,|R(j\\omega)|`
    (vector norms over the channels). A lock-in rather than a plain RMS, so that sensor
    noise, which has little power at one frequency, does not hide convergence. Checked at
    every period boundary.

    Returns
    -------
    converged : bool
    t_c : float [s]
        First time the criterion holds, or ``t_end`` (default the record's end) if never.
    """
    tt = np.asarray(t, dtype=float)
    if not (np.isscalar(tol) and tol > 0):
        raise FelValueError(f"tol must be a positive relative error, got {tol!r}")
    period = 2 * np.pi / w
    hi = tt[-1] if t_end is None else float(t_end)
    k = periods
    while tt[0] + k * period <= hi + 1e-9:
        tc = tt[0] + k * period
        mask = (tt >= tc - periods * period - 1e-12) & (tt <= tc + 1e-12)
        E = np.linalg.norm(np.atleast_1d(phasor(e, tt, w, mask)))
        R = np.linalg.norm(np.atleast_1d(phasor(r, tt, w, mask)))
        if R > 0 and E <= tol * R:
            return True, float(tt[mask][-1])
        k += 1
    return False, float(hi)


def detect_q_convergence(t, theta, ff, w: float, gamma=None, *, tol: float,
                         t_end: float | None = None) -> tuple[bool, float]:
    """First period boundary where the learned Q_Theta(j w) gamma has stopped changing.

    At the period boundaries t_k = t_0 + k 2 pi / w the learned response
    xi_k = Q_{Theta(t_k)}(j w) gamma is compared with the previous one; converged when
    :math:`|\\xi_k - \\xi_{k-1}| \\le tol\\,|\\xi_k|`. A still Q(j w) means the learning
    integral of one period, :math:`\\int u_{fb}\\eta^T dt`, has vanished, hence the error has
    no component at w; the converse does not hold when Theta keeps drifting along directions
    that a small error still drives, which is why identification stops on this test, not
    on the error alone. Sampling at the same phase skips the 2w ripple of Theta.

    Parameters
    ----------
    t : (N,) ndarray [s]
    theta : (N, m, l) ndarray
    ff : Feedforward
    w : float [rad/s]
    gamma : (m,) array_like, optional (default the first unit vector)
    tol : float
        Relative change per period.

    Returns
    -------
    converged : bool
    t_c : float [s]
    """
    tt = np.asarray(t, dtype=float)
    th = np.asarray(theta, dtype=float)
    if not (np.isscalar(tol) and tol > 0):
        raise FelValueError(f"tol must be a positive relative change, got {tol!r}")
    m = th.shape[1]
    g = np.eye(m)[:, 0] if gamma is None else np.asarray(gamma, dtype=float).reshape(m)
    period = 2 * np.pi / w
    hi = tt[-1] if t_end is None else float(t_end)
    nb = int(np.floor((hi - tt[0]) / period + 1e-9))
    if nb < 2:
        return False, float(hi)
    idx = np.minimum(np.searchsorted(tt, tt[0] + period * np.arange(1, nb + 1) - 1e-9), tt.size - 1)
    prev = None
    for i in idx:
        xi = np.asarray(ff.freqresp(th[i], np.array([w]))).reshape(m, m) @ g
        if prev is not None and np.linalg.norm(xi - prev) <= tol * np.linalg.norm(xi):
            return True, float(tt[i])
        prev = xi
    return False, float(hi)


def _boundaries(t, e, r, theta, w: float, gamma, t_end, periods, **tols):
    """The checked inputs of the period-boundary detectors, and their boundaries.

    Returns ``(t, theta, e, r, gamma, m, period, t_end, n_boundaries)`` as arrays and numbers;
    each of ``tols`` must be a positive relative tolerance, ``periods`` a positive integer.
    """
    for name, v in tols.items():
        if isinstance(v, bool) or not (np.isscalar(v) and np.isfinite(v) and v > 0):
            raise FelValueError(f"{name} must be a positive relative tolerance, got {v!r}")
    if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or periods < 1:
        raise FelValueError(f"periods must be a positive integer, got {periods!r}")
    tt = np.asarray(t, dtype=float)
    th = np.asarray(theta, dtype=float)
    m = th.shape[1]
    g = np.eye(m)[:, 0] if gamma is None else np.asarray(gamma, dtype=float).reshape(m)
    period = 2 * np.pi / w
    hi = tt[-1] if t_end is None else float(t_end)
    nb = int(np.floor((hi - tt[0]) / period + 1e-9))
    return tt, th, np.asarray(e, dtype=float), np.asarray(r, dtype=float), g, m, period, hi, nb


def detect_fel_convergence(t, e, r, theta, ff, w: float, gamma=None, *, tol: float, tol_q: float | None = None,
                           periods: int = 1, t_end: float | None = None) -> tuple[bool, float]:
    """First period boundary where the error at w has vanished *and* Q_Theta(j w) is stationary.

    The two tests of :func:`detect_convergence` (error signal) and :func:`detect_q_convergence`
    (learned response), evaluated at the same period boundaries t_k = t_0 + k 2 pi / w:

    .. math::

        |E(j\\omega)| \\le tol\\,|R(j\\omega)| \\ \\text{(last ``periods`` periods)}
        \\quad\\text{and}\\quad |\\xi_k - \\xi_{k-1}| \\le tol_q\\,|\\xi_k|,
        \\quad \\xi_k = Q_{\\Theta(t_k)}(j\\omega)\\gamma.

    Why both. Convergence *is* the error at w vanishing (001 eq. (36): P Q_Theta(j w) gamma =
    gamma exactly when it does), so the error test is the criterion the method states. But the
    error measures the remaining mismatch only through the loop: with Theta frozen,
    e = (1 - P Q)(1 + P K)^{-1} r at w, so |P Q - 1| = |1 + P K| |E|/|R| in steady state; while
    Theta still moves the ratio is another (measured on 001's example, alpha = 3.5, at period
    boundaries: |P Q - 1| / (|E|/|R|) = 7.6-10.6 at omega = 1, 1.7 at omega = 2, against
    |1 + P K| = 2.09 and 2.73). So |P Q - 1| can be 10 times the relative error when the error
    test passes, and 001's eq. (37) fit has condition ~400. Requiring Q(j w) to be still as well
    removes the early stop without a K_fb-dependent tolerance.

    Parameters
    ----------
    t : (N,) ndarray [s]
    e, r : (N, m) ndarray
        The measured error and the reference.
    theta : (N, m, l) ndarray
    ff : Feedforward
    w : float [rad/s]
    gamma : (m,) array_like, optional
    tol : float
        Relative error amplitude at w.
    tol_q : float, optional
        Relative change of Q_Theta(j w) gamma per period (default ``tol``).
    periods : int
        Periods of the error's lock-in window.

    Returns
    -------
    converged : bool
    t_c : float [s]
        The first boundary where both hold, or ``t_end`` (default the record's end).
    """
    tol_q = tol if tol_q is None else tol_q
    tt, th, ea, ra, g, m, period, hi, nb = _boundaries(t, e, r, theta, w, gamma, t_end, periods,
                                                        tol=tol, tol_q=tol_q)
    prev = None
    for kb in range(1, nb + 1):
        tc = tt[0] + kb * period
        i = min(int(np.searchsorted(tt, tc - 1e-9)), tt.size - 1)
        xi = np.asarray(ff.freqresp(th[i], np.array([w]))).reshape(m, m) @ g
        still = prev is not None and np.linalg.norm(xi - prev) <= tol_q * np.linalg.norm(xi)
        prev = xi
        if not still or kb < periods:
            continue
        mask = (tt >= tc - periods * period - 1e-12) & (tt <= tc + 1e-12)
        E = np.linalg.norm(np.atleast_1d(phasor(ea, tt, w, mask)))
        R = np.linalg.norm(np.atleast_1d(phasor(ra, tt, w, mask)))
        if R > 0 and E <= tol * R:
            return True, float(tt[i])
    return False, float(hi)


def detect_q_limit(t, e, r, theta, ff, w: float, gamma=None, *, tol: float, periods: int = 1,
                   t_end: float | None = None) -> tuple[bool, float]:
    """First period boundary where the error at w has vanished and Q_Theta(j w) is within tol of its limit.

    At the boundaries t_k = t_0 + k 2 pi / w (same phase, so the 2w ripple of Theta is
    skipped) take xi_k = Q_{Theta(t_k)}(j w) gamma and its changes Delta_k = |xi_k - xi_{k-1}|.
    Near convergence Q approaches its limit geometrically, Delta_{k+1} ~ rho Delta_k, so the
    distance still to go is the tail of a geometric series,

    .. math:: |\\xi_\\infty - \\xi_k| \\approx \\Delta_k \\frac{\\rho}{1 - \\rho},
        \\qquad \\rho = \\max(\\Delta_k / \\Delta_{k-1},\\ \\Delta_{k-1} / \\Delta_{k-2}),

    and the test is that bound <= ``tol`` |xi_k| (rho >= 1: not converging, no stop), together
    with the error test of :func:`detect_convergence`. A change below 1e-2 tol |xi_k| counts as
    converged whatever rho (round-off makes rho meaningless there). Compared with
    :func:`detect_q_convergence`, which stops when Delta_k <= tol |xi_k|, a slow learner
    (rho near 1) is not stopped at a distance Delta_k / (1 - rho) from its limit.

    Parameters and returns as :func:`detect_fel_convergence` (one ``tol`` for both tests).
    """
    tt, th, ea, ra, g, m, period, hi, nb = _boundaries(t, e, r, theta, w, gamma, t_end, periods, tol=tol)
    if nb < 1:
        return False, float(hi)
    idx = np.minimum(np.searchsorted(tt, tt[0] + period * np.arange(1, nb + 1) - 1e-9), tt.size - 1)
    xis = np.array([np.asarray(ff.freqresp(th[i], np.array([w]))).reshape(m, m) @ g for i in idx])
    deltas = np.r_[np.inf, np.linalg.norm(np.diff(xis, axis=0), axis=1)]
    for j in range(periods - 1, nb):
        size = np.linalg.norm(xis[j])
        d = deltas[j]
        if not np.isfinite(d):
            continue
        if d <= 1e-2 * tol * size:
            still = True
        elif j >= 3:
            rho = max(d / deltas[j - 1], deltas[j - 1] / deltas[j - 2])
            still = bool(rho < 1 and d * rho / (1 - rho) <= tol * size)
        else:
            still = False
        if not still:
            continue
        tc = tt[idx[j]]
        mask = (tt >= tc - periods * period - 1e-12) & (tt <= tc + 1e-12)
        E = np.linalg.norm(np.atleast_1d(phasor(ea, tt, w, mask)))
        R = np.linalg.norm(np.atleast_1d(phasor(ra, tt, w, mask)))
        if R > 0 and E <= tol * R:
            return True, float(tc)
    return False, float(hi)


# --------------------------------------------------------------------------- experiments

def _directions(m: int, directions) -> np.ndarray:
    if directions is None:
        return np.eye(m)
    g = np.asarray(directions, dtype=float)
    if g.ndim == 1 and m == 1:
        g = g.reshape(1, -1)
    if g.shape != (m, m) or abs(np.linalg.det(g)) < 1e-12:
        raise FelValueError(f"directions must be an ({m}, {m}) matrix of linearly independent columns "
                            f"gamma^k, got shape {g.shape}")
    return g


def _budgets(frequencies, budget) -> tuple[np.ndarray, np.ndarray]:
    w = np.atleast_1d(np.asarray(frequencies, dtype=float))
    if w.ndim != 1 or w.size < 1 or np.any(~np.isfinite(w)) or np.any(w <= 0):
        raise FelValueError(f"frequencies must be positive [rad/s], got {frequencies!r}")
    b = np.broadcast_to(np.asarray(budget, dtype=float), w.shape).copy() if np.ndim(budget) == 0 \
        else np.asarray(budget, dtype=float)
    if b.shape != w.shape or np.any(~np.isfinite(b)) or np.any(b <= 0):
        raise FelValueError(f"budget must be a positive time [s] or one per frequency ({w.size}), got {budget!r}")
    return w, b


@dataclass(frozen=True)
class FelRun:
    """One FEL run of step 3 of 001's algorithm (one frequency, one direction).

    Attributes
    ----------
    w : float [rad/s]
    gamma : (m,) ndarray
    converged : bool
        Whether the stopping test (Q change or error, see :func:`identify_by_fel`) was met
        within the budget.
    t_converged : float [s]
        When it was met (or the budget's end).
    theta : (m, l) ndarray
        The learned Theta taken at t_converged (averaged over the last period if asked).
    xi : (m,) complex ndarray
        Q_Theta(j w) gamma, 001 eq. (37).
    result : object
        The simulation's FelResult.
    """

    w: float
    gamma: np.ndarray
    converged: bool
    t_converged: float
    theta: np.ndarray
    xi: np.ndarray
    result: object = field(repr=False)


@dataclass(frozen=True)
class FelIdentification:
    """Outcome of :func:`identify_by_fel`: the estimate and every run behind it."""

    estimate: LeftFactorization
    runs: tuple
    points: tuple

    @property
    def time_used(self) -> float:
        """Sum of the runs' convergence times [s]: the experiment time the estimate needed."""
        return float(sum(r.t_converged for r in self.runs))


def normalized_gain(ff, w: float, gamma, rate: float, xi2_weight: float = 0.1) -> np.ndarray:
    r"""The adaptation gain Gamma of 000 Section 3.3 scaled to the regressor at one test frequency.

    With r = gamma sin(w t), the filter states xi_1 = S(s)/d(s) r have the steady-state mean
    squares :math:`p_k = |\gamma|^2 |(j\omega)^{k}/d(j\omega)|^2 / 2` (k = 0..nu-1), r itself
    :math:`|\gamma|^2/2`. xi_2 filters u_ff, whose scale |Q(jw)| ~ |P^-1(jw)| is not known before
    the run: it gets the powers of xi_1 and the extra weight ``xi2_weight`` = epsilon. The gain is

    .. math:: \Gamma = \frac{c\,\omega}{l}\,
        \operatorname{diag}(1/p_{\xi_1},\ \epsilon/p_{\xi_1},\ 2/|\gamma|^2),

    a constant symmetric positive definite matrix, so the Lyapunov argument of 000 Theorem 1 /
    001 Theorem 1 (V = tr psi Gamma^-1 psi^T) is unchanged. Why: with a scalar alpha the excited
    2-dimensional subspace of eta learns at rates in the ratio of the components' powers. At
    w above the filter's poles, r (in phase with itself) dominates eta by |d(jw)|^2, so the
    quadrature part of the mismatch P Q - 1 is driven only through the small xi components and
    decays 10^2-10^4 times slower than the in-phase part (docs/identification.md). Scaling each
    component to unit power makes both directions learn at the same rate, about c w / 4 per
    second, i.e. a fixed number of e-folds per period (``c`` ~ 3 converges to 1e-8 in ~ 10
    periods on the plants of the study).

    Why epsilon < 1: xi_2 is u_ff filtered, |Q| times xi_1 in steady state, and it is fed back
    through the learned denominator (the part of Q that is nonlinear in Theta). With epsilon = 1,
    001's plant (|P^-1(j1)|^2 = 17) learns too fast along those directions and still has
    |PQ - 1| = 0.2 after 60 s at w = 1.05 rad/s; epsilon = 0.1 gives 1e-11 there and is no worse
    on the other plants tried (0.01 and 0.001 are slightly slower). One frequency needs only two
    real degrees of freedom of Q(jw), which the numerator part (xi_1, r) already has.

    Parameters
    ----------
    ff : Feedforward  (continuous or discrete: z = e^{j w dt} in place of s)
    w : float [rad/s]
    gamma : (m,) array_like  the direction of r
    rate : float  c, the dimensionless learning rate per radian of the test sinusoid.
    xi2_weight : float  epsilon, the relative weight of the xi_2 components.

    Returns
    -------
    (l, l) ndarray
    """
    for name, v in (("the normalized learning rate", rate), ("xi2_weight", xi2_weight)):
        if isinstance(v, bool) or not (np.isscalar(v) and np.isfinite(v) and v > 0):
            raise FelValueError(f"{name} must be a positive number, got {v!r}")
    s = complex(_frequency_variable(w, ff.dt)[0])
    g2 = float(np.sum(np.asarray(gamma, dtype=float) ** 2))
    S = s ** np.arange(ff.nu) / np.polyval(ff.poly, s)
    p_xi = np.tile(np.abs(S) ** 2 * g2 / 2, ff.m)                        # xi_1, per channel block
    p = np.concatenate([p_xi, p_xi / xi2_weight, np.full(ff.m, g2 / 2)])  # [xi_1; xi_2; r], 001 eq. (4)
    return np.diag(rate * float(w) / ff.n_params / p)                    # Gamma of 000 Section 3.3


def identify_by_fel(plant, ff=None, *, k_fb, mu: int, frequencies=None, alpha=None, budget=None,
                    dt: float | None = None, tol: float | None = None, band=None, max_time: float = 3000.0,
                    n_extra=None, accuracy: float = 1e-3, directions=None, n0=None, theta0=None, warm_start: bool = False,
                    theta_window: str = "instant", output_noise_std: float = 0.0, rng=None,
                    periods: int = 1, criterion: str = "error_and_q", gain: str = "fixed",
                    weights: str = "none"):
    """Closed-loop identification by FEL frequency response, the 6-step algorithm of 001 Section IV.

    **A plant you do not know** (``frequencies`` not given): give the plant, ``k_fb``, its order
    ``mu`` and, if you like, a ``band``; the tool probes the 1DOF loop, checks each candidate
    frequency's convergence condition (Re T(j w) > 0 and a rate bound), scales K_fb or lowers the
    rate where it fails, refuses in one line what the method cannot reach (before any FEL run),
    then runs and fits: :func:`fel_mj.lti.identification_plan.identify_unknown` (SISO, continuous
    time; ``dt`` default 1 ms, ``tol`` 1e-9, ``max_time`` per frequency, ``n_extra`` frequencies
    beyond mu + 1, ``accuracy`` the coefficient accuracy the averaging is lengthened for under noise,
    noise and rng as below). Returns an
    :class:`~fel_mj.lti.identification_plan.UnknownPlantIdentification`.

    **Your own settings** (``frequencies``, ``ff``, ``alpha``, ``budget`` and ``dt`` given):

    For every frequency omega_i and direction gamma^k: run FEL with
    r = gamma^k sin(omega_i t) (001 eq. (35)) under the learning law (7) for at most
    ``budget`` seconds; stop at the first period boundary where the error at omega_i has
    vanished and the learned Q(j omega_i) has stopped changing (``criterion="error_and_q"``,
    the default, :func:`detect_fel_convergence`), or on one of the two alone (``"error"``,
    :func:`detect_convergence`; ``"q_change"``, :func:`detect_q_convergence`), or when the error
    has vanished and the *remaining* change of Q, extrapolated from the geometric decay of its
    per-period changes, is below ``tol`` (``"q_limit"``, :func:`detect_q_limit`), all with
    ``tol``; take Theta there (at the budget's end if never: ``FelRun.converged`` says which); compute
    xi_i^k = Q_Theta(j omega_i) gamma^k. Then solve eq. (37) (:func:`fit_left_factorization`).
    K_fb is used only to run the loop, never in the estimate.

    For accuracy on an arbitrary plant use ``gain="normalized"`` (alpha is then the rate c of
    :func:`normalized_gain`, e.g. 3), ``criterion="q_limit"`` with a small ``tol`` (1e-9),
    ``weights="equilibrate"``, and frequencies spread over the plant's band with at least ~10
    periods in the budget: :data:`ACCURATE` holds these settings, and docs/identification.md
    the study behind them (worst coefficient error <= 0.1 % on random stable biproper plants).

    Parameters
    ----------
    plant : Plant
        m x m, biproper; continuous time, or discrete time (then eq. (37) is solved in z).
    ff : Feedforward
        The parameterization Q(Theta) (001 eqs. (3)-(6)), of the plant's time domain.
    k_fb : float or (m, m) array_like or Plant
        The fixed feedback controller.
    frequencies : (K,) array_like [rad/s]
    mu : int
        Degree of the left factorization (eq. (34)).
    alpha : float or (l, l) array_like
        Adaptation gain of eq. (7) (``gain="fixed"``), or the rate c of :func:`normalized_gain`
        (``gain="normalized"``, a float).
    budget : float or (K,) array_like [s]
        Longest run per frequency (the paper's t_1, t_2).
    dt : float [s]
        Simulation step.
    tol : float
        Relative error amplitude |E(j omega_i)| / |R| and relative change of Q(j omega_i)
        per period that count as converged.
    criterion : {"error_and_q", "error", "q_change", "q_limit", "budget"}
        The stopping test. The default stops on the error signal (the error at omega_i has
        vanished, which is what 001 eq. (36) needs) once Q(j omega_i) is also stationary: see
        :func:`detect_fel_convergence` for why the error alone is not enough, and
        docs/identification.md for the stop times and errors each test gives on 001's example.
        A change per period below tol still leaves a remaining distance of about
        change / (1 - rho) when Q converges by a factor rho per period, so a slow learner stops
        far from its limit: ``"q_limit"`` bounds that remainder instead. ``"budget"``: no
        stop, Theta at the budget's end.
    directions : (m, m) array_like, optional
        Columns gamma^k (default the unit vectors).
    n0 : optional
        Known high-frequency gain N_0 (see :func:`fit_left_factorization`).
    theta0 : (m, l) array_like, optional
        Initial Theta of every run (default zeros).
    warm_start : bool
        Start each run from the previous run's Theta instead of theta0 (measured on 001's
        example it hurts: docs/identification.md).
    theta_window : {"instant", "period"}
        Take Theta at t_c, or average it over the last ``periods`` periods before t_c
        (smooths the jitter sensor noise puts on Theta).
    output_noise_std : float
        Standard deviation of the seeded sensor noise on y.
    rng : numpy Generator, int or None
        Seed of the noise; each run draws from one generator in turn.
    periods : int
        Periods in the convergence window.
    gain : {"fixed", "normalized"}
        ``alpha`` as the gain of 001 eq. (7), or scaled per frequency by :func:`normalized_gain`.
    weights : {"none", "equilibrate"}
        The fit of eq. (37) (:func:`fit_left_factorization`).
    """
    from fel_mj.lti.simulate import simulate_fel

    if frequencies is None:
        from fel_mj.lti.identification_plan import IdentificationRefused, identify_unknown

        given = [name for name, v in (("ff", ff), ("alpha", alpha), ("budget", budget)) if v is not None]
        if given:
            raise IdentificationRefused("input", f"{', '.join(given)} given without frequencies: give frequencies, "
                                        "ff, alpha, budget and dt together, or none of them (the tool chooses)")
        return identify_unknown(plant, k_fb=k_fb, mu=mu, band=band, dt=1e-3 if dt is None else dt,
                                tol=1e-9 if tol is None else tol, n_extra=n_extra, max_time=max_time,
                                output_noise_std=output_noise_std, rng=rng, accuracy=accuracy)
    missing = [name for name, v in (("ff", ff), ("alpha", alpha), ("budget", budget), ("dt", dt)) if v is None]
    if missing:
        raise FelValueError(f"with frequencies given, {', '.join(missing)} must be given too (or give no frequencies "
                            "and let the tool choose)")
    if band is not None:
        raise FelValueError("band is for the automatic plan (no frequencies given); with frequencies, leave it out")
    tol = 1e-3 if tol is None else tol
    if criterion not in ("error_and_q", "q_change", "error", "q_limit", "budget"):
        raise FelValueError(f"criterion must be 'error_and_q', 'q_change', 'error', 'q_limit' or 'budget', "
                            f"got {criterion!r}")
    if theta_window not in ("instant", "period"):
        raise FelValueError(f"theta_window must be 'instant' or 'period', got {theta_window!r}")
    if gain not in ("fixed", "normalized"):
        raise FelValueError(f"gain must be 'fixed' (001 eq. (7)) or 'normalized', got {gain!r}")
    w_all, b_all = _budgets(frequencies, budget)
    m = int(ff.m)
    G = _directions(m, directions)
    gen = check_rng(rng)
    theta_start = None if theta0 is None else np.asarray(theta0, dtype=float)
    specs = [(float(wi), float(bi), G[:, k].copy()) for wi, bi in zip(w_all, b_all) for k in range(m)]
    gains = [normalized_gain(ff, wi, g, alpha) if gain == "normalized" else alpha for wi, _, g in specs]
    noisy = output_noise_std > 0
    runs, points, xis = [], [], []
    for (wi, bi, gamma), gj in zip(specs, gains):
        res = simulate_fel(plant, ff, k_fb=k_fb, reference=_sine_reference(gamma, wi), t_final=bi, dt=dt,
                           alpha=gj, theta0=theta_start, output_noise_std=output_noise_std,
                           rng=gen if noisy else None)
        t = np.asarray(res.t)
        e_meas = _measured_error(res, k_fb, m, noisy)  # r - y_measured
        if criterion == "error_and_q":
            ok, tc = detect_fel_convergence(t, e_meas, res.r, res.theta, ff, wi, gamma, tol=tol, periods=periods)
        elif criterion == "error":
            ok, tc = detect_convergence(t, e_meas, res.r, wi, tol=tol, periods=periods)
        elif criterion == "budget":
            ok, tc = False, float(t[-1])
        elif criterion == "q_limit":
            ok, tc = detect_q_limit(t, e_meas, res.r, res.theta, ff, wi, gamma, tol=tol, periods=periods)
        else:
            ok, tc = detect_q_convergence(t, res.theta, ff, wi, gamma, tol=tol)
        ic = min(int(np.searchsorted(t, tc - 1e-12)), t.size - 1)
        th = np.asarray(res.theta)
        if theta_window == "instant":
            theta = th[ic].copy()
        else:
            enough = t[ic] - t[0] >= periods * 2 * np.pi / wi
            mask = whole_period_window(t, wi, t_end=t[ic], periods=periods) if enough else slice(0, ic + 1)
            theta = th[mask].mean(axis=0)
        q = np.asarray(ff.freqresp(theta, np.array([wi]))).reshape(m, m)
        xi = q @ gamma  # 001 eq. (37): xi = Q_Theta(j w) gamma
        xis.append(xi)
        runs.append(FelRun(w=wi, gamma=gamma, converged=ok, t_converged=float(t[ic] - t[0]),
                           theta=theta, xi=xi, result=res))
        if warm_start:
            theta_start = theta
        if len(xis) == m:
            points.append(FrequencyPoint(wi, np.column_stack(xis), G))
            xis = []
    est = fit_left_factorization(points, mu, n0=n0, dt=getattr(plant, "dt", None), weights=weights)  # step 6
    return FelIdentification(estimate=est, runs=tuple(runs), points=tuple(points))


def _measured_error(res, k_fb, m: int, noisy: bool) -> np.ndarray:
    """The error the sensor shows, target - (y + noise), (N, m).

    ``FelResult.e`` is the true error; with a static gain u_fb = K e_meas, so the
    measured error is K^-1 u_fb. A dynamic K_fb has no such inverse: without sensor noise
    the true error is the measured one; with noise it is refused rather than faked.
    """
    if hasattr(k_fb, "freqresp"):
        if noisy:
            raise ConfigError("with sensor noise the measured error is recovered from u_fb = K_fb e, "
                              "which needs a static K_fb (scalar or matrix), got a dynamic one")
        return np.asarray(res.e)
    K = np.asarray(k_fb, dtype=float)
    u_fb = np.asarray(res.u_fb)
    if K.ndim == 0:
        return u_fb / float(K)
    return np.linalg.solve(K, u_fb.T).T


class _SineReference:
    """r(t) = gamma sin(w t) as a picklable callable (001 eq. (35))."""

    def __init__(self, gamma: np.ndarray, w: float):
        self.gamma = np.asarray(gamma, dtype=float)
        self.w = float(w)

    def __call__(self, t):
        # vectorised: simulate_fel evaluates a callable reference on the whole time grid in one call
        if np.ndim(t):
            tt = np.asarray(t, dtype=float)
            return np.sin(self.w * tt)[..., None] * self.gamma if self.gamma.size > 1 \
                else self.gamma[0] * np.sin(self.w * tt)
        return self.gamma * np.sin(self.w * t) if self.gamma.size > 1 else float(self.gamma[0] * np.sin(self.w * t))


def _sine_reference(gamma, w):
    return _SineReference(gamma, w)


@dataclass(frozen=True)
class ConventionalRun:
    """One 1DOF run of 001 Section V-B: the measured closed-loop response at one frequency."""

    w: float
    window: tuple
    T: np.ndarray
    P: np.ndarray
    result: object = field(repr=False)


@dataclass(frozen=True)
class ConventionalIdentification:
    """Outcome of :func:`identify_by_closed_loop_response`."""

    estimate: LeftFactorization
    runs: tuple
    points: tuple


def _k_response(k_fb, w: float, m: int) -> np.ndarray:
    if hasattr(k_fb, "freqresp"):
        kr = np.asarray(k_fb.freqresp(np.array([w])))
        return kr.reshape(m, m) if kr.size == m * m else kr[0]
    return _check_square(k_fb, m, "k_fb", dtype=float).astype(complex) if np.ndim(k_fb) else \
        np.eye(m) * float(k_fb)


def identify_by_closed_loop_response(plant, ff, *, k_fb, frequencies, mu: int, budget, dt: float,
                                     settle: float | None = None, directions=None, n0=None,
                                     output_noise_std: float = 0.0, rng=None) -> ConventionalIdentification:
    """The conventional one-degree-of-freedom method of 001 Section V-B.

    No feedforward (the loop is run with Theta = 0 frozen). For every frequency and
    direction gamma^k, r = gamma^k sin(w t) for ``budget`` seconds; the measured output
    (what the sensor gives, noise included) and the reference are correlated with
    sin/cos over the last whole periods after ``settle`` (:func:`phasor`); the columns
    Y_k / R_k give T(jw); then P(jw) = T (I - T)^-1 K^-1 with the known K_fb, and the same
    coefficient fit as the FEL method.

    Parameters
    ----------
    settle : float [s], optional
        Transient to discard (default half the budget).
    Other parameters as in :func:`identify_by_fel`.
    """
    from fel_mj.lti.simulate import simulate_fel

    w_all, b_all = _budgets(frequencies, budget)
    m = int(ff.m)
    G = _directions(m, directions)
    gen = check_rng(rng)
    runs, pts = [], []
    zero = np.zeros((m, int(ff.n_params)))
    for wi, bi in zip(w_all, b_all):
        s_time = 0.5 * bi if settle is None else float(settle)
        if not 0 <= s_time < bi:
            raise FelValueError(f"settle must be in [0, budget={bi:g}) s, got {settle!r}")
        Y = np.zeros((m, m), dtype=complex)
        R = np.zeros((m, m), dtype=complex)
        res = None
        for k in range(m):
            ref = _sine_reference(G[:, k], wi)
            res = simulate_fel(plant, ff, k_fb=k_fb, reference=ref, t_final=float(bi), dt=dt, alpha=1.0,
                               theta0=zero, learn=False, output_noise_std=output_noise_std,
                               rng=gen if output_noise_std > 0 else None)
            t = np.asarray(res.t)
            mask = whole_period_window(t, wi, t_start=t[0] + s_time)
            y_meas = np.asarray(res.target) - _measured_error(res, k_fb, m, output_noise_std > 0)  # sensor y, noise in
            Y[:, k] = np.atleast_1d(phasor(y_meas, t, wi, mask))
            R[:, k] = np.atleast_1d(phasor(res.r, t, wi, mask))
        T = Y @ np.linalg.inv(R)
        P = plant_from_closed_loop(T, _k_response(k_fb, wi, m))
        tm = t[mask]
        runs.append(ConventionalRun(w=float(wi), window=(float(tm[0]), float(tm[-1])), T=T, P=P, result=res))
        pts += points_from_response([wi], P[None])
    est = fit_left_factorization(pts, mu, n0=n0, dt=getattr(plant, "dt", None))
    return ConventionalIdentification(estimate=est, runs=tuple(runs), points=tuple(pts))
