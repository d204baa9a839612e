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

from fel_mj.errors import ParameterError, PlantError
from fel_mj.lti._check import check_poly

__all__ = ["companion", "mimo_filter", "Feedforward", "Regressor"]


def _monic_poly(poly, name: str = "poly") -> np.ndarray:
    p = check_poly(poly, name, error=ParameterError)  # real, finite, 1-D, not zero; leading zeros trimmed
    if p.size != np.size(poly):
        raise ParameterError(f"{name} must have a non-zero leading coefficient, got {poly!r}")
    if p.size < 2:
        raise ParameterError(f"{name} must be polynomial coefficients [1, a1, ..., an] "
                             f"(highest power first, degree >= 1), got {poly!r}")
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


def _is_stable_poly(p: np.ndarray, discrete: bool) -> bool:
    r = np.roots(p)
    if r.size == 0:
        return True
    return bool(np.max(np.abs(r)) < 1.0) if discrete else bool(np.max(r.real) < 0.0)


class Feedforward:
    r"""The adaptive feedforward :math:`Q(\Theta)` of 000 eqs. (6)-(13), 001 eqs. (3)-(6), 002 eqs. (10)-(17).

    .. math::

        \dot\xi_1 = A_f \xi_1 + B_f r, \quad \dot\xi_2 = A_f \xi_2 + B_f \hat u_0, \quad
        \hat u_0 = u_{ff} = \Theta \eta, \quad \eta = [\xi_1;\ \xi_2;\ r] \in \mathbb{R}^{l},
        \; l = 2 \nu m + m

    (discrete time: :math:`\xi(k+1) = A_f \xi(k) + B_f (\cdot)`), so that

    .. math::

        Q(s) = \{I - G (sI - A_f)^{-1} B_f\}^{-1} \{H + F (sI - A_f)^{-1} B_f\},
        \qquad \Theta = [F\ G\ H] \in \mathbb{R}^{m \times l}.

    For m = 1 the row of Theta is 000's :math:`\theta^T = [c^T\ d^T\ k]` and
    :math:`Q = (k\,d(s) + c^T S(s)) / (d(s) - d^T S(s))`, :math:`S = [1, s, \dots, s^{n-1}]^T`
    (000 eq. (10), 002 eq. (14)).

    Parameters
    ----------
    poly : array_like, (nu+1,)
        d(s) (Hurwitz) or d(z) (Schur, when ``dt`` is given), highest power first.
    m : int
        Number of channels.
    dt : float or None [s]
        Sample time of a discrete parameterization; None for continuous time.

    Attributes
    ----------
    A_f : (nu m, nu m) ndarray, B_f : (nu m, m) ndarray
        The filter pair, 001 eq. (3) (channel i owns rows ``i*nu:(i+1)*nu``).
    F, g : the SISO pair (nu, nu), (nu,) of 000 eq. (9).
    nu, m, n_params (= l), dt, poly, f (= [f_1 .. f_nu], 000's f vector).

    Layout of Theta
    ---------------
    ``theta[i, :]`` = ``[F_i (nu m) | G_i (nu m) | H_i (m)]``; inside F_i and G_i the block
    ``j*nu:(j+1)*nu`` holds the coefficients of :math:`1, s, \dots, s^{\nu-1}` acting on channel j.
    A SISO theta may be given as a flat ``(2 nu + 1,)`` vector.
    """

    def __init__(self, poly, m: int = 1, dt=None):
        from fel_mj.lti._check import check_dt
        p = _monic_poly(poly)
        self.dt = None if dt is None else check_dt(dt, error=ParameterError)
        if not _is_stable_poly(p, self.dt is not None):
            kind = "Schur (roots inside the unit circle)" if self.dt is not None else "Hurwitz (roots in Re s < 0)"
            raise ParameterError(f"poly must be {kind}, got roots {np.round(np.roots(p), 4).tolist()}")
        self.poly = p
        self.poly.setflags(write=False)
        self.A_f, self.B_f = mimo_filter(p, m)
        self.F, self.g = companion(p)
        for a in (self.A_f, self.B_f, self.F, self.g):
            a.setflags(write=False)
        self.m = int(m)
        self.nu = p.size - 1
        self.n_params = 2 * self.nu * self.m + self.m
        self.f = p[:0:-1].copy()  # [f_1, ..., f_n]: d = s^n + f_n s^{n-1} + ... + f_1
        self.f.setflags(write=False)

    @property
    def is_discrete(self) -> bool:
        return self.dt is not None

    def __repr__(self) -> str:
        dom = f"dt={self.dt}" if self.is_discrete else "continuous"
        return f"Feedforward(poly={self.poly.tolist()}, m={self.m}, {dom}, l={self.n_params})"

    # ---------------------------------------------------------------- theta handling
    def check_theta(self, theta, name: str = "theta") -> np.ndarray:
        r"""Theta as a float (m, l) array (a SISO flat (l,) vector is accepted)."""
        try:
            t = np.array(theta, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be a real (m, l) = ({self.m}, {self.n_params}) array") from None
        if t.ndim == 1 and self.m == 1:
            t = t[None, :]
        if t.shape != (self.m, self.n_params):
            raise ParameterError(f"{name} must have shape (m, l) = ({self.m}, {self.n_params})"
                                 + (f" or ({self.n_params},)" if self.m == 1 else "") + f", got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ParameterError(f"{name} must be finite")
        return t

    def split(self, theta):
        r"""(F, G, H) blocks of Theta: (m, nu m), (m, nu m), (m, m); 001 eq. (6)."""
        t = self.check_theta(theta)
        k = self.nu * self.m
        return t[:, :k], t[:, k:2 * k], t[:, 2 * k:]

    def as_plant(self, theta):
        r"""Q(Theta) as a :class:`~fel_mj.lti.plant.Plant` (r -> u_ff), states [xi_1; xi_2].

        .. math::
            \dot\xi_1 = A_f \xi_1 + B_f r,\quad
            \dot\xi_2 = B_f F \xi_1 + (A_f + B_f G)\xi_2 + B_f H r,\quad u_{ff} = F\xi_1 + G\xi_2 + H r
        """
        from fel_mj.lti.plant import Plant
        Fm, Gm, Hm = self.split(theta)
        Af, Bf = self.A_f, self.B_f
        k = Af.shape[0]
        A = np.block([[Af, np.zeros((k, k))], [Bf @ Fm, Af + Bf @ Gm]])
        B = np.vstack([Bf, Bf @ Hm])
        C = np.hstack([Fm, Gm])
        return Plant(A, B, C, Hm, self.dt)

    def _S(self, s: np.ndarray) -> np.ndarray:
        r"""(K, nu) powers [1, s, ..., s^{nu-1}]."""
        return s[:, None] ** np.arange(self.nu)[None, :]

    def evalfr(self, theta, s) -> np.ndarray:
        r"""Q(Theta) at complex points s (or z): (K, m, m) complex, via the left fraction D_L^{-1} N_L."""
        Fm, Gm, Hm = self.split(theta)
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        S = self._S(s)  # (K, nu)
        d = np.polyval(self.poly, s)  # (K,)
        m, nu = self.m, self.nu
        Fp = np.einsum("ijk,sk->sij", Fm.reshape(m, m, nu), S)  # (K, m, m) polynomial matrices
        Gp = np.einsum("ijk,sk->sij", Gm.reshape(m, m, nu), S)
        DL = d[:, None, None] * np.eye(m) - Gp
        NL = d[:, None, None] * Hm + Fp
        return np.linalg.solve(DL, NL)

    def freqresp(self, theta, w) -> np.ndarray:
        r"""Q(jw) (continuous) or Q(e^{jw dt}) (discrete) at w [rad/s].

        Returns (K,) complex for m = 1, else (K, m, m).
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))
        s = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        Q = self.evalfr(theta, s)
        return Q[:, 0, 0] if self.m == 1 else Q

    # ---------------------------------------------------------------- theta <-> Q
    def regressor(self, h=None) -> "Regressor":
        """A :class:`Regressor` for this parameterization (h: control period [s] in continuous time)."""
        return Regressor(self, h)

    def theta_to_tf(self, theta):
        r"""Transfer-function coefficients of Q(Theta), highest power first.

        Returns
        -------
        m = 1: ``(num, den)``, each (nu+1,), exactly 000 eq. (10):
        num = k d(s) + c^T S(s), den = d(s) - d^T S(s).
        m > 1: ``(num, den)`` with num (m, m, N) per element and den (N,) a common denominator
        (from the state-space realization of :meth:`as_plant`; not minimal).
        """
        t = self.check_theta(theta)
        if self.m == 1:
            n = self.nu
            c, d, k = t[0, :n], t[0, n:2 * n], t[0, 2 * n]
            num = k * self.poly.copy()
            num[1:] += c[::-1]  # 000 eq. (10): s^{i-1} coefficient f_i k + c_i
            den = self.poly.copy()
            den[1:] -= d[::-1]  # 000 eq. (10): s^{i-1} coefficient f_i - d_i
            return num, den
        return self.as_plant(t).tf_coeffs()

    def tf_to_theta(self, num, den, constraint=None):
        r"""Theta with Q(Theta) = num/den (000 eq. (10) read backwards).

        Parameters
        ----------
        num, den : SISO coefficient arrays (highest power first) with deg num <= deg den <= nu;
            for m > 1 nested lists ``num[i][j], den[i][j]`` of the elements of Q.
        constraint : optional :class:`~fel_mj.lti.prefilter.Constraint` to respect.

        Raises ParameterError if Q is improper or not representable with this nu.
        """
        from fel_mj.lti.plant import Plant
        if self.m == 1 and constraint is None and not _nested(num):
            from fel_mj.lti._check import check_poly
            nq = check_poly(num, "num", error=ParameterError, allow_zero=True)
            dq = check_poly(den, "den", error=ParameterError)
            if nq.size > dq.size:
                raise ParameterError(f"Q = num/den must be proper, got degrees {nq.size - 1} > {dq.size - 1}")
            if dq.size - 1 > self.nu:
                raise ParameterError(f"Q has degree {dq.size - 1} > nu = {self.nu}: raise the order of poly")
            if dq.size - 1 == self.nu:
                nq = np.concatenate([np.zeros(dq.size - nq.size), nq]) / dq[0]
                dq = dq / dq[0]
                k = nq[0]
                c = (nq[1:] - k * self.poly[1:])[::-1]  # 000 eq. (10)
                dv = (self.poly[1:] - dq[1:])[::-1]
                return np.concatenate([c, dv, [k]])[None, :]
        Qp = Plant.tf(num, den, dt=self.dt)
        return self.fit_theta(lambda s: Qp.evalfr(s), constraint=constraint)

    def ideal_theta(self, plant, prefilter=None, constraint=None):
        r"""The ideal Theta_0 with Q(Theta_0) = P^{-1} (000 eq. (15), 001 eq. (5), 002 eq. (19)).

        With a prefilter W (000 Section 4, 002 eq. (29)) the target is P^{-1} W
        (000 eq. (30), 002 eq. (43)); ``constraint`` (from :func:`~fel_mj.lti.prefilter.prefilter_constraint`)
        makes the returned Theta satisfy the affine constraint on d (000 eq. (35)).

        Parameters
        ----------
        plant : Plant (square, m x m, same time domain)
        prefilter : Plant or None; SISO W is applied to every channel.

        Raises
        ------
        ParameterError if P^{-1} (W) is not representable with this nu (raise the order of poly).
        PlantError if the plant is not square, not of this time domain, or (without W) not biproper.
        """
        from fel_mj.lti.plant import as_plant
        P = as_plant(plant).require_square("ideal_theta")
        if P.n_inputs != self.m:
            raise PlantError(f"the plant has {P.n_inputs} channels but the feedforward has m = {self.m}")
        if P.dt != self.dt:
            raise PlantError(f"the plant (dt={P.dt}) and the feedforward (dt={self.dt}) must share the time domain")
        if prefilter is None:
            Pi = P.inverse()
            return self.fit_theta(lambda s: Pi.evalfr(s), constraint=constraint)
        W = as_plant(prefilter, dt=self.dt)
        if W.dt != self.dt:
            raise PlantError(f"the prefilter (dt={W.dt}) must share the plant's time domain (dt={self.dt})")

        def target(s):
            Pv = P.evalfr(s)
            Wv = W.evalfr(s)
            if W.is_siso:
                return np.linalg.solve(Pv, np.broadcast_to(np.eye(self.m), Pv.shape)) * Wv[:, :1, :1]
            return np.linalg.solve(Pv, Wv)
        return self.fit_theta(target, constraint=constraint)

    def _sample_points(self) -> np.ndarray:
        r = np.abs(np.roots(self.poly))
        if self.is_discrete:
            ph = np.linspace(0.05, np.pi - 0.05, 6 * self.n_params + 24)
            return np.concatenate([np.exp(1j * ph), 1.3 * np.exp(1j * ph[::3])])
        scale = float(np.exp(np.mean(np.log(np.maximum(r, 1e-3))))) if r.size else 1.0
        w = scale * np.logspace(-1.5, 1.5, 6 * self.n_params + 24)
        return np.concatenate([1j * w, scale * (0.5 + 1j * w[::3] / scale)])

    def fit_theta(self, Qfun, constraint=None, rtol: float = 1e-8):
        r"""Least-squares Theta with Q(Theta)(s) = Qfun(s) at sample points; exact when representable.

        The parameters enter linearly: Q(Theta) = Qfun for all s iff
        :math:`\Theta\,\Phi(s) = Q(s)`, :math:`\Phi = [S_b/d;\ S_b Q / d;\ I]` (from 001 eqs. (4)-(5)),
        solved row by row (minimum-norm solution when Q has lower degree than nu).
        """
        s = self._sample_points()
        Q = np.asarray(Qfun(s), dtype=complex).reshape(s.size, self.m, self.m)
        m, nu = self.m, self.nu
        d = np.polyval(self.poly, s)
        S = self._S(s)  # (K, nu)
        # S_b / d : (K, nu m, m) block diagonal
        Sb = np.zeros((s.size, nu * m, m), complex)
        for j in range(m):
            Sb[:, j * nu:(j + 1) * nu, j] = S / d[:, None]
        Phi = np.concatenate([Sb, Sb @ Q, np.broadcast_to(np.eye(m), (s.size, m, m))], axis=1)  # (K, l, m)
        # Theta Phi_k = Q_k for every k -> Theta [Phi_1 ... Phi_K] = [Q_1 ... Q_K]
        Pbig = np.concatenate(list(Phi), axis=1)  # (l, K m)
        Qbig = np.concatenate(list(Q), axis=1)    # (m, K m)
        Preal = np.hstack([Pbig.real, Pbig.imag])
        Qreal = np.hstack([Qbig.real, Qbig.imag])
        if constraint is None:
            T = np.eye(self.n_params)
            O = np.zeros((m, self.n_params))
        else:
            T, O = constraint.T, constraint.O
        lhs = T @ Preal                       # (l_hat, 2Km)
        rhs = Qreal - O @ Preal               # (m, 2Km)
        colscale = np.maximum(np.abs(lhs).max(axis=0), 1e-300)
        sol, *_ = np.linalg.lstsq((lhs / colscale).T, (rhs / colscale).T, rcond=None)
        theta_hat = sol.T
        theta = theta_hat @ T + O
        resid = np.abs(theta @ Preal - Qreal) / colscale
        scale = max(1.0, float(np.abs(Qreal / colscale).max()))
        if resid.max() > rtol * scale * 1e3:
            raise ParameterError(
                f"the target is not representable by Q(theta) with nu = {nu}"
                + (" under the prefilter constraint" if constraint is not None else "")
                + f" (relative residual {resid.max() / scale:.2e}): raise the order of poly to at least the plant order")
        return theta


class Regressor:
    r"""The regressor :math:`\eta = [\xi_1;\ \xi_2;\ r]` and its allocation-free update.

    Discrete time (002 eqs. (15)-(16)): :math:`\xi(k+1) = A_f \xi(k) + B_f v(k)`, exact.
    Continuous time (000 eqs. (11)-(12), 001 eq. (4)) sampled at a control period h with the
    input held over the period (zero-order hold, exact for piecewise-constant r and v):
    :math:`A_d = e^{A_f h}`, :math:`B_d = \int_0^h e^{A_f s} ds\, B_f`.

    Typical loop (v = u_ff for 001 footnote 3, or u for 000 eq. (12))::

        reg.set_reference(r_k)           # eta[2 nu m:] = r_k
        u_ff = Theta @ reg.eta           # 001 eq. (6)
        ...                              # u_fb from the measured error
        law.step(Theta, u_fb, reg.eta, h)
        reg.advance(r_k, u_ff)           # xi_1 <- r_k, xi_2 <- v_k

    Attributes
    ----------
    eta : (l,) ndarray  the current regressor (views ``xi1``, ``xi2``, ``r`` into it)
    Ad, Bd : the per-step filter matrices
    """

    def __init__(self, ff: "Feedforward", h=None):
        from fel_mj.lti._check import check_dt
        self.ff = ff
        if ff.is_discrete:
            if h is not None and abs(float(h) - ff.dt) > 1e-12 * ff.dt:
                raise ParameterError(f"a discrete regressor steps at its dt = {ff.dt}, got h = {h}")
            Ad, Bd = ff.A_f.copy(), ff.B_f.copy()
            self.h = ff.dt
        else:
            from scipy.linalg import expm
            self.h = check_dt(h, "h (control period)", error=ParameterError)
            k, m = ff.B_f.shape
            E = expm(np.block([[ff.A_f, ff.B_f], [np.zeros((m, k + m))]]) * self.h)
            Ad, Bd = E[:k, :k], E[:k, k:]
        self.Ad, self.Bd = Ad, Bd
        k = ff.nu * ff.m
        self.eta = np.zeros(ff.n_params)
        self.xi1 = self.eta[:k]
        self.xi2 = self.eta[k:2 * k]
        self.r = self.eta[2 * k:]
        self._a = np.empty(k)
        self._b = np.empty(k)

    def reset(self) -> None:
        """Zero the filter states and the reference."""
        self.eta[:] = 0.0

    def set_reference(self, r) -> np.ndarray:
        """Put the current reference r (m,) into eta; returns eta."""
        self.r[:] = r
        return self.eta

    def advance(self, r, v) -> None:
        """One step of the filters: xi_1 driven by r, xi_2 by v (both (m,), held over the step)."""
        np.dot(self.Ad, self.xi1, out=self._a)
        np.dot(self.Bd, np.atleast_1d(r), out=self._b)
        np.add(self._a, self._b, out=self.xi1)
        np.dot(self.Ad, self.xi2, out=self._a)
        np.dot(self.Bd, np.atleast_1d(v), out=self._b)
        np.add(self._a, self._b, out=self.xi2)


def _nested(x) -> bool:
    return isinstance(x, (list, tuple)) and len(x) > 0 and isinstance(x[0], (list, tuple, np.ndarray)) \
        and len(x[0]) > 0 and isinstance(x[0][0], (list, tuple, np.ndarray))
