r"""Strict positive realness: the stability condition of FEL (000 Theorem 1, 002 Theorem 2).

Continuous time: L(s) is SPR iff it is stable, :math:`\operatorname{He} L(j\omega) =
(L(j\omega) + L(j\omega)^*)/2 > 0` for all finite :math:`\omega`, and at infinity either
:math:`D + D^T > 0`, or (strictly proper, relative degree one) :math:`CB + (CB)^T > 0` and
:math:`\lim \omega^2 \operatorname{He} L(j\omega) = -\operatorname{He}(CAB) > 0`
(Tao & Ioannou's conditions, 002 ref. 4). The finite-frequency part is decided exactly:
by the real roots of the even polynomial :math:`\operatorname{Re}[N(j\omega)\overline{D(j\omega)}]`
(SISO) or by the imaginary eigenvalues of the Hamiltonian of :math:`L(s) + L(-s)^T` (MIMO with
:math:`D + D^T > 0`); a MIMO strictly proper L falls back to a dense, refined frequency grid.

Discrete time (002 Definitions 2-3, Theorem 1): L(z) is SPR iff its poles are inside the unit
circle and :math:`\operatorname{He} L(e^{j\theta}) > 0` for all :math:`\theta \in [0, 2\pi]`; the circle is
mapped onto the imaginary axis by :math:`z = (1+s)/(1-s)` and decided as above. A strictly proper
L(z) is never SPR (the mean of Re L over the circle equals L(infinity) = 0): 002's "d positive".

:func:`fel_spr_check` builds the FEL error system
:math:`L_0 = K_1 W(\Phi + K_1 W)^{-1}` with :math:`\Phi = H_0 + F_0 (sI - A_f)^{-1} B_f`, which is
000 eq. (25) with G of eq. (22) (W = I) and 000 eq. (41) with a prefilter, and tests it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fel_mj.errors import ConfigError, PlantError
from fel_mj.lti.plant import Plant, as_plant

__all__ = ["SprReport", "FelSprReport", "spr_test", "is_spr", "fel_spr_check"]


@dataclass(frozen=True)
class SprReport:
    """The verdict of :func:`spr_test`.

    Attributes
    ----------
    spr : bool
    stable : bool
    min_re : float  smallest eigenvalue of He L over the frequencies examined
    w_min : float [rad/s]  where it occurs (theta/dt for discrete; theta itself if dt is None)
    reason : str  why it fails, or "SPR"
    """

    spr: bool
    stable: bool
    min_re: float
    w_min: float
    reason: str

    def __bool__(self) -> bool:
        return self.spr


def _he_min(H: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of the Hermitian part of each (K, p, p) matrix."""
    Hh = 0.5 * (H + np.conj(np.swapaxes(H, 1, 2)))
    return np.linalg.eigvalsh(Hh)[:, 0]


def _grid_min(fun, scale: float):
    w = scale * np.logspace(-5, 5, 2001)
    v = fun(w)
    i = int(np.argmin(v))
    lo = w[max(i - 1, 0)]
    hi = w[min(i + 1, w.size - 1)]
    for _ in range(60):  # golden-section refinement on log w
        a = np.exp(np.log(lo) + 0.382 * (np.log(hi) - np.log(lo)))
        b = np.exp(np.log(lo) + 0.618 * (np.log(hi) - np.log(lo)))
        fa, fb = fun(np.array([a]))[0], fun(np.array([b]))[0]
        if fa < fb:
            hi = b
        else:
            lo = a
    wm = np.sqrt(lo * hi)
    vm = min(float(fun(np.array([wm]))[0]), float(v[i]))
    return vm, (wm if vm < v[i] else float(w[i]))


def _siso_axis_positive(num: np.ndarray, den: np.ndarray):
    """Exact: min over w >= 0 of Re N(jw)/D(jw) at the candidate points (0, real roots, between)."""
    pw = lambda p: p * (1j) ** np.arange(p.size - 1, -1, -1)  # noqa: E731  p(jw) as a polynomial in w
    Nw, Dw = pw(num.astype(complex)), pw(den.astype(complex))
    E = np.real(np.polymul(Nw, np.conj(Dw)))
    cand = [0.0]
    if np.any(E != 0):
        Et = np.trim_zeros(E, "f")
        if Et.size > 1:
            rts = np.roots(Et)
            for z in rts:
                if z.real > 0 and abs(z.imag) <= 1e-6 * max(1.0, abs(z)):
                    cand.append(float(z.real))
    cand = np.unique(np.array(cand))
    mids = np.concatenate([cand, 0.5 * (cand[1:] + cand[:-1]), [2 * cand[-1] + 1.0]]) if cand.size > 1 else \
        np.array([0.0, 1.0])
    pts = np.unique(np.concatenate([cand, mids]))
    re = np.real(np.polyval(num, 1j * pts) / np.polyval(den, 1j * pts))
    i = int(np.argmin(re))
    return float(re[i]), float(pts[i])


def _hamiltonian_crossings(A, B, C, D) -> np.ndarray:
    """Frequencies w >= 0 where He L(jw) is singular (R = D + D^T > 0 required)."""
    R = D + D.T
    Ri = np.linalg.inv(R)
    Ah = A - B @ Ri @ C
    H = np.block([[Ah, B @ Ri @ B.T], [-C.T @ Ri @ C, -Ah.T]])
    if H.size == 0:
        return np.zeros(0)
    ev = np.linalg.eigvals(H)
    tol = 1e-7 * max(1.0, float(np.abs(ev).max()))
    return np.sort(np.abs(ev[np.abs(ev.real) <= tol].imag))


def _cayley(L: Plant) -> Plant:
    """Continuous L_c(s) = L((1+s)/(1-s)): the unit circle onto the imaginary axis (z = -1 <-> s = inf)."""
    n = L.n_states
    if n == 0:
        return Plant(L.A, L.B, L.C, L.D, None)
    Api = np.linalg.inv(L.A + np.eye(n))
    Ac = Api @ (L.A - np.eye(n))
    Bc = np.sqrt(2.0) * Api @ L.B
    Cc = np.sqrt(2.0) * L.C @ Api
    Dc = L.D - L.C @ Api @ L.B
    return Plant(Ac, Bc, Cc, Dc, None)


def spr_test(L) -> SprReport:
    """Decide whether a square Plant L (continuous or discrete) is strictly positive real."""
    L = as_plant(L)
    if not L.is_square:
        raise PlantError(f"SPR is defined for square systems, got {L.n_outputs}x{L.n_inputs}")
    L = L.minimal()
    stable = L.is_stable()
    if not stable:
        return SprReport(False, False, float("nan"), float("nan"), "not stable")
    if L.is_discrete:
        if L.n_states and np.any(np.abs(np.linalg.eigvals(L.A) + 1.0) < 1e-12):
            return SprReport(False, True, float("nan"), float("nan"), "pole at z = -1")
        Lc = _cayley(L)
        rep = _ct_test(Lc)
        # report the frequency on the circle: s = j tan(theta/2)
        th = 2.0 * np.arctan(rep.w_min) if np.isfinite(rep.w_min) else rep.w_min
        reason = rep.reason
        if not rep.spr and np.allclose(L.D, 0):
            reason = "strictly proper: a discrete SPR function needs a positive feedthrough (002 eq. (8))"
        w = th / L.dt if np.isfinite(th) else th
        return SprReport(rep.spr, True, rep.min_re, w, reason)
    return _ct_test(L)


def _ct_test(L: Plant) -> SprReport:
    R = L.D + L.D.T
    scale = max(1.0, float(np.abs(L.poles()).max())) if L.n_states else 1.0
    he = lambda w: _he_min(L.evalfr(1j * w))  # noqa: E731
    eR = np.linalg.eigvalsh(R)
    if L.n_states == 0:
        ok = bool(eR.min() > 0)
        return SprReport(ok, True, float(eR.min() / 2), float("inf"), "SPR" if ok else "He D is not positive definite")
    if eR.min() > 1e-12 * max(1.0, np.abs(R).max()):
        if L.is_siso:
            num, den = L.tf_coeffs()
            mre, wm = _siso_axis_positive(np.atleast_1d(num), den)
            ok = mre > 0
            gm, gw = _grid_min(he, scale)  # the infimum for the report (the verdict is exact)
            if gm < mre:
                mre, wm = gm, gw
            if 0.5 * R[0, 0] < mre:
                mre, wm = 0.5 * float(R[0, 0]), float("inf")
        else:
            cr = _hamiltonian_crossings(L.A, L.B, L.C, L.D)
            mre, wm = _grid_min(he, scale)
            if cr.size:
                v = he(cr)
                j = int(np.argmin(v))
                mre, wm = min(mre, float(v[j])), float(cr[j])
            ok = cr.size == 0 and mre > 0
        return SprReport(bool(ok), True, float(mre), float(wm),
                         "SPR" if ok else f"He L(jw) is not positive at w = {wm:.4g} rad/s")
    if eR.min() < -1e-12 * max(1.0, np.abs(R).max()):
        return SprReport(False, True, float(eR.min() / 2), float("inf"),
                         "He L(j inf) = He D is not positive semidefinite")
    if np.abs(L.D).max() > 1e-12 * max(1.0, np.abs(L.C).max() * np.abs(L.B).max()):
        # D + D^T >= 0 singular, D != 0 (e.g. diag(1/(s+1), (s+1)/(s+2))): the directions N in the
        # null space of D + D^T must behave like relative degree one; finite frequencies by the grid.
        ev, V = np.linalg.eigh(R)
        N = V[:, ev <= 1e-12 * max(1.0, np.abs(R).max())]
        CB, CAB = L.C @ L.B, L.C @ L.A @ L.B
        mre, wm = _grid_min(he, scale)
        c1 = np.linalg.eigvalsh(N.T @ (0.5 * (CB + CB.T)) @ N).min()
        c2 = np.linalg.eigvalsh(N.T @ (-0.5 * (CAB + CAB.T)) @ N).min()
        ok = c1 > 0 and c2 > 0 and mre > 0
        why = "SPR (D + D^T singular: finite frequencies by a refined grid)" if ok else \
            "D + D^T singular: null-space directions not of relative degree one, or He L(jw) not positive"
        return SprReport(bool(ok), True, float(mre), float(wm), why)
    CB = L.C @ L.B
    CAB = L.C @ L.A @ L.B
    if np.linalg.eigvalsh(0.5 * (CB + CB.T)).min() <= 1e-10 * max(1e-300, np.abs(L.C).max() * np.abs(L.B).max()):
        mre, wm = _grid_min(he, scale)
        return SprReport(False, True, float(mre), float(wm),
                         "strictly proper with relative degree > 1 or CB not positive definite")
    lim = np.linalg.eigvalsh(-0.5 * (CAB + CAB.T)).min()
    if L.is_siso:
        num, den = L.tf_coeffs()
        mre, wm = _siso_axis_positive(np.atleast_1d(num), den)
    else:
        mre, wm = _grid_min(he, scale)
    if lim <= 0:
        return SprReport(False, True, float(mre), float("inf"),
                         "lim w^2 He L(jw) = -He(CAB) is not positive (Tao-Ioannou condition at infinity)")
    ok = mre > 0
    return SprReport(bool(ok), True, float(mre), float(wm),
                     "SPR" if ok else f"He L(jw) is not positive at w = {wm:.4g} rad/s")


def is_spr(L) -> bool:
    """True when the square Plant L is strictly positive real (see :func:`spr_test`)."""
    return spr_test(L).spr


def _diag_rep(W: Plant, m: int) -> Plant:
    if m == 1:
        return W
    n = W.n_states
    A = np.kron(np.eye(m), W.A)
    B = np.kron(np.eye(m), W.B)
    C = np.kron(np.eye(m), W.C)
    D = np.kron(np.eye(m), W.D)
    return Plant(A.reshape(n * m, n * m), B.reshape(n * m, m), C.reshape(m, n * m), D, W.dt)


@dataclass(frozen=True, eq=False)
class FelSprReport:
    r"""What :func:`fel_spr_check` found.

    Attributes
    ----------
    ok : bool  the condition of 000 Theorem 1/2 (continuous) or 002 Theorem 2 (discrete, with the
        step condition when ``eta_sq_max`` was given) holds.
    spr : SprReport  the test of L0
    L0 : Plant  :math:`K_1 W (\Phi + K_1 W)^{-1}` (000 eqs. (25), (41))
    theta0 : (m, l) the ideal Theta used
    alpha_eta_sq_max : float or None  discrete time: the FEL step is passive iff
        :math:`\alpha \max\|\eta\|^2 <` this value (:math:`2 \min_\theta \lambda_{min} \operatorname{He} L_0^{-1}(e^{j\theta})`)
    alpha_max : float or None  that bound divided by ``eta_sq_max`` (when given)
    """

    ok: bool
    spr: SprReport
    L0: Plant = field(repr=False)
    theta0: np.ndarray = field(repr=False)
    alpha_eta_sq_max: float | None = None
    alpha_max: float | None = None

    def __str__(self) -> str:
        s = f"L0 SPR: {self.spr.spr} ({self.spr.reason}; min He L0 = {self.spr.min_re:.4g})"
        if self.alpha_eta_sq_max is not None:
            s += f"; discrete step condition alpha*max|eta|^2 < {self.alpha_eta_sq_max:.4g}"
        if self.alpha_max is not None:
            s += f" -> alpha < {self.alpha_max:.4g}"
        return s


def fel_spr_check(plant, k_fb, ff, *, prefilter=None, alpha=None, eta_sq_max=None,
                  xi2_input: str = "u_ff") -> FelSprReport:
    r"""Check the SPR condition of FEL for a chosen feedback K_1 before running.

    The error system depends on what xi_2 filters (the same choice as in
    :func:`~fel_mj.lti.simulate.simulate_fel`):

    - ``xi2_input="u"`` (000 eq. (12)): :math:`L_0 = K_1 W(\Phi + K_1 W)^{-1}`, 000 eqs. (25), (41).
    - ``xi2_input="u_ff"`` (001 footnote 3): with :math:`\Psi = I - G_0 (sI - A_f)^{-1} B_f`,
      :math:`u_{ff} - u_0 = \Psi^{-1}[\psi\eta]` and :math:`e = -(I + P K_1)^{-1} P\, \Psi^{-1}[\psi\eta]`, so
      :math:`L_0 = K_1 (I + P K_1)^{-1} P\, \Psi^{-1}`: stable whenever the feedback loop is
      (Psi^{-1} is stable when Q(Theta_0) is).

    Both formulas are exact for a frozen Theta = Theta_0 + delta (u_fb = -L0[delta eta]);
    tests/test_lti_spr.py checks it sample by sample in discrete time.

    Parameters
    ----------
    plant : Plant  the (assumed) plant, square m x m
    k_fb : float, (m, m) array or Plant  K_1
    ff : Feedforward
    prefilter : Plant or None  W (000 Section 4, 002 eq. (28))
    alpha : float or None  the adaptation gain (discrete time: checked against the step condition)
    eta_sq_max : float or None  a bound on :math:`\|\eta(k)\|^2` (e.g. from a run: ``(res.eta**2).sum(1).max()``)

    Notes
    -----
    002 eq. (8) asks for "d positive and large enough" without a number. For the discrete law
    :math:`\psi(k+1) = \psi(k) - \alpha\eta L_0[\eta^T\psi]`, :math:`V = \|\psi\|^2` decreases when
    :math:`\sum (y u - \tfrac{\alpha M}{2} y^2) > 0`, i.e. when :math:`\operatorname{He} L_0^{-1}(e^{j\theta})
    > \alpha M / 2` on the whole circle (M = max ||eta||^2): this is the bound reported.
    """
    from fel_mj.lti.prefilter import prefilter_constraint
    P = as_plant(plant).require_square("fel_spr_check")
    m = P.n_inputs
    if isinstance(k_fb, Plant):
        K = k_fb
    else:
        K = as_plant(np.asarray(k_fb, dtype=float) if not np.isscalar(k_fb) else float(k_fb), dt=P.dt, shape=(m, m))
    if K.D.shape != (m, m):
        raise ConfigError(f"k_fb must be {m}x{m}, got {K.n_outputs}x{K.n_inputs}")
    con = prefilter_constraint(prefilter, ff) if prefilter is not None else None
    th0 = ff.ideal_theta(P, prefilter=prefilter, constraint=con)
    Fm, _Gm, Hm = ff.split(th0)
    if xi2_input == "u":
        Phi = Plant(ff.A_f, ff.B_f, Fm, Hm, ff.dt)  # 000 eq. (22): G = k_0 + c_0^T (sI - F)^{-1} g
        KW = K if prefilter is None else K.series(_diag_rep(as_plant(prefilter, dt=P.dt).minimal(), m))
        S = Phi + KW
        try:
            Si = S.inverse()
        except PlantError:
            raise PlantError("Phi + K_1 W has a singular feedthrough: L0 is not proper for this K_1") from None
        L0 = KW.series(Si).minimal()   # 000 eq. (25) / (41): L0 = K_1 W (G W + K_1 W)^{-1}
    elif xi2_input == "u_ff":
        Psi = Plant(ff.A_f, ff.B_f, -_Gm, np.eye(m), ff.dt)   # I - G_0 (sI - A_f)^{-1} B_f
        PK = P.series(K)
        try:
            S = (as_plant(np.eye(m), dt=P.dt) + PK).inverse()  # (I + P K)^{-1}
        except PlantError:
            raise PlantError("I + P K_1 has a singular feedthrough: the loop is ill-posed") from None
        L0 = K.series(S).series(P).series(Psi.inverse()).minimal()
    else:
        raise ConfigError(f"xi2_input must be 'u_ff' (001) or 'u' (000 eq. (12)), got {xi2_input!r}")
    rep = spr_test(L0)
    aM = amax = None
    ok = rep.spr
    if P.is_discrete and rep.spr:
        th = np.linspace(0.0, np.pi, 4001)
        Lv = L0.evalfr(np.exp(1j * th))
        Li = np.linalg.inv(Lv)
        aM = float(2.0 * _he_min(Li).min())
        if eta_sq_max is not None:
            amax = aM / float(eta_sq_max)
            if alpha is not None:
                ok = ok and float(alpha) < amax
    return FelSprReport(ok=bool(ok), spr=rep, L0=L0, theta0=th0, alpha_eta_sq_max=aM, alpha_max=amax)
