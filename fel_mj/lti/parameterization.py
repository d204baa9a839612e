"""The feedforward parameterization Q(theta) of the three papers.

The filter pair (F, g) in controllable canonical form, 000 eq. (9) and 002 eq. (13):

.. math::

    F = \\begin{bmatrix} 0 & 1 & & \\\\ & \\ddots & \\ddots & \\\\ & & 0 & 1 \\\\
        -f_1 & -f_2 & \\cdots & -f_n \\end{bmatrix}, \\quad
    g = \\begin{bmatrix} 0 \\\\ \\vdots \\\\ 0 \\\\ 1 \\end{bmatrix}, \\quad
    (sI - F)^{-1} g = \\frac{1}{d(s)} \\begin{bmatrix} 1 \\\\ s \\\\ \\vdots \\\\ s^{n-1} \\end{bmatrix}

with :math:`d(s) = s^n + f_n s^{n-1} + \\dots + f_1` Hurwitz (continuous time) or
:math:`d(z)` Schur (discrete time, with z in place of s). Its MIMO form is
001 eq. (3): :math:`A_f = I_m \\otimes F`, :math:`B_f = I_m \\otimes g`.
"""

from __future__ import annotations

import numpy as np

from fel_mj.errors import ParameterError

__all__ = ["companion", "mimo_filter"]


def _monic_poly(poly, name: str = "poly") -> np.ndarray:
    p = np.atleast_1d(np.asarray(poly, dtype=float))
    if p.ndim != 1 or p.size < 2:
        raise ParameterError(f"{name} must be polynomial coefficients [1, a1, ..., an] "
                             f"(highest power first, degree >= 1), got {poly!r}")
    if not np.all(np.isfinite(p)):
        raise ParameterError(f"{name} must have finite coefficients, got {poly!r}")
    if p[0] == 0:
        raise ParameterError(f"{name} must have a non-zero leading coefficient, got {poly!r}")
    return p / p[0]


def companion(poly) -> tuple[np.ndarray, np.ndarray]:
    """Controllable canonical pair (F, g) of a monic polynomial, 000 eq. (9).

    Parameters
    ----------
    poly : array_like, (n+1,)
        Coefficients of d(s) (or d(z)), highest power first, as numpy does:
        ``[1, f_n, ..., f_1]``. It is normalized to be monic.

    Returns
    -------
    F : (n, n) ndarray
    g : (n,) ndarray
        With :math:`(sI - F)^{-1} g = [1, s, \\dots, s^{n-1}]^T / d(s)`.

    Notes
    -----
    Stability of d is not checked here: continuous and discrete time need
    different tests; the callers that need a stable filter check it.
    """
    p = _monic_poly(poly)
    n = p.size - 1
    F = np.zeros((n, n))
    F[:-1, 1:] = np.eye(n - 1)
    # last row: -f_1 ... -f_n, i.e. the reversed tail of [1, f_n, ..., f_1]
    F[-1, :] = -p[:0:-1]
    g = np.zeros(n)
    g[-1] = 1.0
    return F, g


def mimo_filter(poly, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The MIMO filter pair (A_f, B_f) of 001 eq. (3).

    Parameters
    ----------
    poly : array_like, (nu+1,)
        Coefficients of d(s), highest power first.
    m : int
        Number of channels (plant inputs = outputs).

    Returns
    -------
    A_f : (nu*m, nu*m) ndarray
    B_f : (nu*m, m) ndarray
        With :math:`(sI - A_f)^{-1} B_f = \\operatorname{blockdiag}(S(s), \\dots, S(s)) / d(s)`,
        :math:`S(s) = [1, s, \\dots, s^{\\nu-1}]^T`; channel i owns rows
        ``i*nu:(i+1)*nu``.
    """
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < 1:
        raise ParameterError(f"m must be a positive integer number of channels, got {m!r}")
    F, g = companion(poly)
    eye = np.eye(int(m))
    return np.kron(eye, F), np.kron(eye, g[:, None])
