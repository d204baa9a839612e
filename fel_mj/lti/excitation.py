"""Excitation analysis of a FEL run: the correlation matrix of eta, 001 Section III.

The tracking error of MIMO-FEL converges exponentially even when the regressor
:math:`\\eta(t)` is not persistently exciting (001 Theorem 1). What decides it is
the correlation matrix over the run, 001 eq. (22),

.. math::

    M = \\int_{t_0}^{t_1} \\eta(t)\\,\\eta^T(t)\\,dt \\;\\ge\\; 0,

its eigen-decomposition, 001 eq. (23),

.. math::

    M = R \\begin{bmatrix} \\Lambda & 0 \\\\ 0 & 0 \\end{bmatrix} R^T,
    \\quad \\Lambda = \\operatorname{diag}(\\lambda_1, \\dots, \\lambda_p),

and the rotated regressor and parameter error of 001 eq. (24)-(25),
:math:`\\rho = R^T \\eta = [\\rho_1; \\rho_2]`, :math:`\\Omega = \\Psi R = [\\Omega_1\\; \\Omega_2]`:
only :math:`\\Omega_1` (the excited directions) is learned, :math:`\\Omega_2` stays put
(001 eq. (32)).

On a finite window the integral is a sum, so exact zeros become small numbers:
the *numerical* rank here is the number of eigenvalues above ``rtol * lambda_1``
(:data:`DEFAULT_RANK_RTOL` unless told otherwise), and the report keeps every
eigenvalue so a reader can judge the gap.

A single sinusoid :math:`r = \\sin(\\omega t)` lies, after transients, in the
two-dimensional span of :math:`\\sin\\omega t, \\cos\\omega t`; every filtered copy of
it does too, so in steady state each sinusoid contributes rank 2 to the whole of
:math:`\\eta`, whatever its length. The remaining eigenvalues of a finite-window M
come from transients (filter start-up, the learning of :math:`\\hat u_0`) and are
orders of magnitude smaller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fel_mj.errors import FelValueError

__all__ = [
    "DEFAULT_RANK_RTOL",
    "Excitation",
    "correlation_matrix",
    "excitation",
    "pe_level",
]

#: Relative eigenvalue threshold of the numerical rank: lambda_i counts when
#: lambda_i > DEFAULT_RANK_RTOL * lambda_1. 1e-4 is four decades below the
#: strongest direction: far above the rounding of the sum (~1e-12) and below
#: what any reference of practical richness gives along a real direction.
DEFAULT_RANK_RTOL = 1e-4

_RULES = ("trapezoid", "rectangle")


def _check_signal(eta, name: str = "eta") -> np.ndarray:
    """The one checker of a sampled vector signal: (N,) or (N, l) finite floats."""
    a = np.asarray(eta, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 1:
        raise FelValueError(f"{name} must be a sampled signal of shape (N,) or (N, l) with N >= 2, "
                            f"got shape {np.shape(eta)}")
    if not np.all(np.isfinite(a)):
        raise FelValueError(f"{name} must be finite, got NaN or inf")
    return a


def _check_time(t, dt, n: int) -> np.ndarray:
    """Sample times (N,) from either ``t`` (increasing) or a positive step ``dt``."""
    if (t is None) == (dt is None):
        raise FelValueError("give exactly one of t (sample times [s]) or dt (sample step [s]), "
                            f"got t={'None' if t is None else 'array'} and dt={dt!r}")
    if t is None:
        if not np.isscalar(dt) or not np.isfinite(dt) or dt <= 0:
            raise FelValueError(f"dt must be a positive finite sample step [s], got {dt!r}")
        return np.arange(n) * float(dt)
    tt = np.asarray(t, dtype=float)
    if tt.shape != (n,):
        raise FelValueError(f"t must have shape ({n},) to match eta, got {tt.shape}")
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0):
        raise FelValueError("t must be finite and strictly increasing [s]")
    return tt


def _window(tt: np.ndarray, t0, t1) -> np.ndarray:
    lo = tt[0] if t0 is None else float(t0)
    hi = tt[-1] if t1 is None else float(t1)
    if not hi > lo:
        raise FelValueError(f"window must have t1 > t0, got t0={lo!r}, t1={hi!r}")
    sel = (tt >= lo - 1e-12) & (tt <= hi + 1e-12)
    if np.count_nonzero(sel) < 2:
        raise FelValueError(f"window [{lo}, {hi}] s holds fewer than 2 samples of t in "
                            f"[{tt[0]}, {tt[-1]}] s")
    return sel


def correlation_matrix(eta, t=None, *, dt=None, t0=None, t1=None, rule: str = "trapezoid") -> np.ndarray:
    """The correlation matrix M of 001 eq. (22) on a finite window.

    Parameters
    ----------
    eta : (N, l) or (N,) array_like
        Sampled regressor (001 eq. (4)).
    t : (N,) array_like [s], optional
        Sample times, strictly increasing. Give ``t`` or ``dt``.
    dt : float [s], optional
        Uniform sample step (times ``k * dt``).
    t0, t1 : float [s], optional
        Window; default the whole record.
    rule : {"trapezoid", "rectangle"}
        Quadrature: trapezoid (second order) or left rectangles, :math:`\\sum_k \\eta_k\\eta_k^T
        \\Delta t_k` (what a discrete-time learner accumulates).

    Returns
    -------
    M : (l, l) ndarray
        Symmetric positive semidefinite, units of eta^2 * s.
    """
    a = _check_signal(eta)
    tt = _check_time(t, dt, a.shape[0])
    if rule not in _RULES:
        raise FelValueError(f"rule must be one of {_RULES}, got {rule!r}")
    sel = _window(tt, t0, t1)
    a, tt = a[sel], tt[sel]
    h = np.diff(tt)
    if rule == "trapezoid":
        w = np.zeros(a.shape[0])
        w[:-1] += 0.5 * h
        w[1:] += 0.5 * h
    else:
        w = np.append(h, 0.0)
    M = (a * w[:, None]).T @ a  # 001 eq. (22)
    return 0.5 * (M + M.T)


@dataclass(frozen=True)
class Excitation:
    """Eigen-structure of a correlation matrix, 001 eqs. (22)-(25).

    Attributes
    ----------
    M : (l, l) ndarray
        The correlation matrix, 001 eq. (22).
    eigenvalues : (l,) ndarray
        lambda_1 >= ... >= lambda_l (negative rounding clipped to 0), 001 eq. (23).
    R : (l, l) ndarray
        Orthogonal; column i is the eigenvector of ``eigenvalues[i]``.
    rank : int
        Number p of eigenvalues above ``rtol * lambda_1``.
    rtol : float
        The relative threshold used.
    """

    M: np.ndarray
    eigenvalues: np.ndarray
    R: np.ndarray
    rank: int
    rtol: float

    def __post_init__(self):
        l = self.M.shape[0]
        if self.M.shape != (l, l) or self.R.shape != (l, l) or self.eigenvalues.shape != (l,):
            raise FelValueError(f"Excitation needs M, R of shape (l, l) and eigenvalues (l,), got "
                                f"{self.M.shape}, {self.R.shape}, {self.eigenvalues.shape}")
        if not 0 <= self.rank <= l:
            raise FelValueError(f"rank must be in [0, {l}], got {self.rank}")
        if not 0 < self.rtol < 1:
            raise FelValueError(f"rtol must be in (0, 1), got {self.rtol!r}")

    @property
    def size(self) -> int:
        """Length l of eta."""
        return self.M.shape[0]

    @property
    def relative_eigenvalues(self) -> np.ndarray:
        """lambda_i / lambda_1, (l,) (zeros when M = 0)."""
        top = self.eigenvalues[0]
        return self.eigenvalues / top if top > 0 else np.zeros_like(self.eigenvalues)

    @property
    def excited(self) -> np.ndarray:
        """R_1: (l, p) orthonormal basis of the excited directions, 001 eq. (23)."""
        return self.R[:, : self.rank]

    @property
    def unexcited(self) -> np.ndarray:
        """R_2: (l, l-p) orthonormal basis of the directions eta does not visit."""
        return self.R[:, self.rank:]

    def rank_at(self, rtol: float) -> int:
        """Numerical rank at another relative threshold."""
        if not 0 < rtol < 1:
            raise FelValueError(f"rtol must be in (0, 1), got {rtol!r}")
        return int(np.count_nonzero(self.relative_eigenvalues > rtol))

    def rho(self, eta) -> tuple[np.ndarray, np.ndarray]:
        """Rotated regressor rho = R^T eta split as (rho_1, rho_2), 001 eqs. (24)-(25).

        Parameters
        ----------
        eta : (N, l) or (l,) array_like

        Returns
        -------
        rho_1 : (N, p) or (p,) ndarray
        rho_2 : (N, l-p) or (l-p,) ndarray
        """
        e = np.asarray(eta, dtype=float)
        if e.shape[-1] != self.size:
            raise FelValueError(f"eta must have last dimension {self.size}, got shape {e.shape}")
        r = e @ self.R  # 001 eq. (24), row form
        return r[..., : self.rank], r[..., self.rank:]

    def omega(self, psi) -> tuple[np.ndarray, np.ndarray]:
        """Rotated parameter error Omega = Psi R split as (Omega_1, Omega_2), 001 eqs. (24)-(25).

        Parameters
        ----------
        psi : (..., m, l) array_like
            Parameter error Theta_0 - Theta (001 eq. (8)), or any Theta: Omega_2 of
            Theta(t) stays constant when eta does not visit R_2 (001 eq. (32)).

        Returns
        -------
        omega_1 : (..., m, p) ndarray
        omega_2 : (..., m, l-p) ndarray
        """
        p = np.asarray(psi, dtype=float)
        if p.shape[-1] != self.size:
            raise FelValueError(f"psi must have last dimension {self.size}, got shape {p.shape}")
        o = p @ self.R  # 001 eq. (24)
        return o[..., : self.rank], o[..., self.rank:]

    def kron(self, m: int) -> np.ndarray:
        """M kron I_m, the matrix of the vectorized error system, 001 eqs. (20)-(21).

        Its eigenvalues are those of M, each m times (001 Appendix B).
        """
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
            raise FelValueError(f"m must be a positive integer, got {m!r}")
        return np.kron(self.M, np.eye(int(m)))  # 001 eq. (21)


def excitation(eta, t=None, *, dt=None, t0=None, t1=None, rule: str = "trapezoid",
               rtol: float = DEFAULT_RANK_RTOL) -> Excitation:
    """Correlation matrix, eigenvalues, numerical rank and excited directions of a run.

    Parameters
    ----------
    eta : (N, l) or (N,) array_like
        Sampled regressor of 001 eq. (4) (``FelResult.eta`` with ``record_eta=True``).
    t, dt, t0, t1, rule
        As in :func:`correlation_matrix`.
    rtol : float
        Relative eigenvalue threshold of the numerical rank, in (0, 1).

    Returns
    -------
    Excitation

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 20, 1e-3)
    >>> eta = np.column_stack([np.sin(t), np.cos(t), np.sin(t + 1)])
    >>> excitation(eta, t).rank
    2
    """
    if not (np.isscalar(rtol) and 0 < rtol < 1):
        raise FelValueError(f"rtol must be a number in (0, 1), got {rtol!r}")
    M = correlation_matrix(eta, t, dt=dt, t0=t0, t1=t1, rule=rule)
    lam, vec = np.linalg.eigh(M)  # ascending
    lam, vec = lam[::-1], vec[:, ::-1]
    lam = np.clip(lam, 0.0, None)
    # a sign convention makes R reproducible: the largest entry of each column is positive
    idx = np.argmax(np.abs(vec), axis=0)
    vec = vec * np.sign(vec[idx, np.arange(vec.shape[1])])
    rank = int(np.count_nonzero(lam > rtol * lam[0])) if lam[0] > 0 else 0  # 001 eq. (23)
    return Excitation(M=M, eigenvalues=lam, R=vec, rank=rank, rtol=float(rtol))


def pe_level(eta, t=None, *, dt=None, window: float, step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smallest eigenvalue of the PE integral over sliding windows, 001 eq. (16).

    eta is persistently exciting with window delta when
    :math:`\\Xi(t_0, \\delta) = \\int_{t_0}^{t_0+\\delta} \\eta\\eta^T dt > 0` for every t_0;
    this returns :math:`\\lambda_{\\min}(\\Xi(t_0, \\delta))` on a grid of t_0.

    Parameters
    ----------
    eta : (N, l) array_like
    t : (N,) array_like [s], optional
    dt : float [s], optional
    window : float [s]
        delta, positive and shorter than the record.
    step : float [s], optional
        Spacing of t_0 (default window / 4).

    Returns
    -------
    t0 : (K,) ndarray [s]
    lambda_min : (K,) ndarray
        Trapezoid-rule window integrals.
    """
    a = _check_signal(eta)
    tt = _check_time(t, dt, a.shape[0])
    if not (np.isscalar(window) and 0 < window < tt[-1] - tt[0]):
        raise FelValueError(f"window must be in (0, {tt[-1] - tt[0]}) s, got {window!r}")
    step = window / 4 if step is None else step
    if not (np.isscalar(step) and step > 0):
        raise FelValueError(f"step must be a positive time [s], got {step!r}")
    starts = np.arange(tt[0], tt[-1] - window + 1e-12, step)
    i0 = np.searchsorted(tt, starts)
    i1 = np.minimum(np.searchsorted(tt, starts + window), tt.size - 1)
    lam_min = np.empty(starts.size)
    h = np.diff(tt)
    for j, (a0, a1) in enumerate(zip(i0, i1)):
        seg = a[a0:a1 + 1]
        w = np.zeros(seg.shape[0])                     # trapezoid weights on the window
        w[:-1] += 0.5 * h[a0:a1]
        w[1:] += 0.5 * h[a0:a1]
        xi = (seg * w[:, None]).T @ seg                 # 001 eq. (16): Xi(t0, delta)
        lam_min[j] = np.linalg.eigvalsh(xi)[0]
    return tt[i0], np.clip(lam_min, 0.0, None)
