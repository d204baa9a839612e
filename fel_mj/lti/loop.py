r"""The closed FEL loop as matrices: built in one place, stepped by one kernel.

Every FEL simulation of :mod:`fel_mj.lti` (:func:`~fel_mj.lti.simulate.simulate_fel`, CT and DT,
with or without a prefilter; :func:`~fel_mj.lti.anti_fluctuator.simulate_fel_af`, 002 Fig. 4) is
a linear system in feedback with the learned, bilinear block :math:`\Theta`:

.. math::

    \dot z \;(\text{or } z(k+1)) &= A_z z + A_w w + A_p p, \\
    s &= C_z z + C_w w + C_p p, \\
    \phi &= E_z z + E_w w + E_p p, \qquad
    p_b = \hat\Theta\, \phi_b \quad (b = 0, \dots, n_b - 1), \\
    \dot{\hat\Theta} \;(\text{or } \Delta\hat\Theta) &= t\, (\Gamma \phi_0)^T, \qquad t = s[\text{teach}],

with z the linear states (plant x, dynamic K_fb states, prefilter states, xi_1, xi_2, and for
the anti-fluctuator the two filters of its plant inverse), w = [r; d; n] the exogenous inputs
(reference, plant-input disturbance, measurement noise), s the recorded signals
[y, u_ff, u_fb, target, u, a, eta], phi the regressors (block 0 is 001 eq. (4)'s eta, reduced by
the prefilter constraint; block 1 the AF inverse's regressor of y, 002 Fig. 4) and p their
products with Theta. :func:`fel_loop` derives these matrices from the blocks (the algebraic loop
of a biproper plant through D is eliminated here, once); ``E_p != 0`` only for the AF, whose
plant inverse Q_Theta sees y, which depends on Q_Theta's output: there each stage solves the
small (n_b m) system :math:`(I - \Pi_\Theta E_p) p = \Pi_\Theta (E_z z + E_w w)`.

Two steppers walk the same matrices: :func:`run_reference`, plain numpy (the test reference),
and :func:`run`, the same arithmetic as a numba-compiled loop (compiled once, cached on disk outside the checkout,
:func:`numba_cache_dir`; if numba is missing, :func:`run` falls back to the reference). Continuous time is classical
RK4 at the fixed step h (the inputs given at the step start, half step and end; the noise is
held over the step); discrete time is exact.
"""

from __future__ import annotations

import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fel_mj.errors import ConfigError, ReferenceError_

__all__ = ["ClosedLoop", "fel_loop", "run", "run_reference", "use_reference", "sample_signal", "HAVE_NUMBA",
           "numba_cache_dir"]

#: the signals s, in this order, each (m,) except eta (l,)
SIGNALS = ("y", "u_ff", "u_fb", "target", "u", "a", "eta")


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The matrices of one closed FEL loop (see the module docstring for the equations).

    Attributes
    ----------
    Az, Aw, Ap : (nz, nz), (nz, nw), (nz, np) state equation (CT derivative or DT next state)
    Cz, Cw, Cp : (ns, ...) signals s
    Ez, Ew, Ep : (nphi, ...) regressors phi, ``n_blocks`` blocks of ``lh``
    gamma : (lh, lh) ndarray  the adaptation gain (alpha I or Gamma)
    teach : (m,) int ndarray  rows of s that teach Theta (u_fb)
    m, lh, n_blocks : int
    discrete : bool
    states, signals : dict name -> slice  the layout of z and s
    """

    Az: np.ndarray
    Aw: np.ndarray
    Ap: np.ndarray
    Cz: np.ndarray
    Cw: np.ndarray
    Cp: np.ndarray
    Ez: np.ndarray
    Ew: np.ndarray
    Ep: np.ndarray
    gamma: np.ndarray
    teach: np.ndarray
    m: int
    lh: int
    n_blocks: int
    discrete: bool
    states: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict)

    @property
    def nz(self) -> int:
        return self.Az.shape[0]

    @property
    def ns(self) -> int:
        return self.Cz.shape[0]

    @cached_property
    def sparse(self) -> tuple:
        """The kernel's CSR matrices: [Ez Ew], [Cz Cw Cp], [Az Aw Ap], Gamma (12 arrays)."""
        nq_p = self.Ap.shape[1]
        Fz = np.hstack([self.Ez, self.Ew, np.zeros((self.Ez.shape[0], nq_p))])
        return (*_csr(Fz), *_csr(np.hstack([self.Cz, self.Cw, self.Cp])),
                *_csr(np.hstack([self.Az, self.Aw, self.Ap])), *_csr(self.gamma))

    @property
    def has_ep(self) -> bool:
        """Does a regressor see an algebraic signal (the AF)? Then each stage solves for p."""
        return bool(np.any(self.Ep != 0.0))


class _Atoms:
    """Column layout of [z; w; p; g]: linear expressions are rows over these atoms."""

    def __init__(self, groups):
        self.slices, o = {}, 0
        for name, n in groups:
            self.slices[name] = slice(o, o + n)
            o += n
        self.n = o

    def sel(self, name, rows=None) -> np.ndarray:
        """The expression 'group name' itself (optionally a row subset)."""
        s = self.slices[name]
        E = np.zeros((s.stop - s.start, self.n))
        E[:, s] = np.eye(s.stop - s.start)
        return E if rows is None else E[rows]

    def lin(self, *terms) -> np.ndarray:
        """Sum of (matrix, group name) or (matrix, expression) terms."""
        out = None
        for M, x in terms:
            X = self.sel(x) if isinstance(x, str) else x
            v = np.asarray(M, dtype=float) @ X
            out = v if out is None else out + v
        return out


def fel_loop(P, K, ff, *, gain, learn: bool = True, xi2_input: str = "u_ff", constraint=None,
             af=None) -> ClosedLoop:
    r"""Build the closed loop of FEL (000 Figs. 1-2, 001 Fig. 1, 002 Figs. 1, 2 and 4) as matrices.

    The blocks, per channel where they act channel by channel:

    - plant :math:`x' = A x + B(u + d + a)`, :math:`y = C x + D(u + d + a)` (a = 0 without AF);
    - target = W r (prefilter W, per channel; 000 Fig. 2, 002 Fig. 2) or r;
    - feedback :math:`u_{fb} = K_{fb}[\text{target} - y - n]` (K a static gain or a Plant);
    - :math:`\xi_1' = A_f \xi_1 + B_f r`, :math:`\xi_2' = A_f \xi_2 + B_f u_{ff}` (001 footnote 3)
      or :math:`B_f u` (000 eq. (12), 002 eq. (16));
      :math:`\eta = [\xi_1; \xi_2; r]` (001 eq. (4));
    - :math:`u_{ff} = \hat\Theta T \eta + O \eta` (001 eq. (6); with the prefilter constraint
      :math:`\Theta = \hat\Theta T + O`, 000 eq. (35)), :math:`u = u_{ff} + u_{fb}`;
    - the law :math:`\hat\Theta' = u_{fb} (\Gamma T\eta)^T` (001 eq. (7), 000 Section 3.3; in
      discrete time the increment, 002 eq. (23));
    - anti-fluctuator (``af = (beta_u, beta_y)``): :math:`a = \beta_u u - \beta_y Q_\Theta y`, with
      :math:`Q_\Theta y = \Theta[\zeta_1; \zeta_2; y]`, :math:`\zeta_1' = A_f\zeta_1 + B_f y`,
      :math:`\zeta_2' = A_f \zeta_2 + B_f Q_\Theta y` (002 eqs. (67)-(68), Fig. 4: the plant
      inverse is the learning feedforward itself); 002 is (1, 1).

    Parameters
    ----------
    P : Plant  square m x m, continuous or discrete
    K : Plant  the feedback, m x m, same time domain (a static gain is a Plant with no states)
    ff : Feedforward  the parameterization (its A_f, B_f, m, l)
    gain : float or (lh, lh) ndarray  checked alpha or Gamma
    learn : bool  False freezes Theta (Gamma = 0)
    xi2_input : "u_ff" or "u"
    constraint : Constraint or None  the prefilter constraint (carries W)
    af : (beta_u, beta_y) or None

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ConfigError  if the algebraic loop is ill-posed (I + D_K D singular).
    """
    m, l = ff.m, ff.n_params
    T = np.eye(l) if constraint is None else np.asarray(constraint.T, dtype=float)
    O = np.zeros((m, l)) if constraint is None else np.asarray(constraint.O, dtype=float)
    lh = T.shape[0]
    W = None if constraint is None else constraint.W
    if af is not None and constraint is not None:
        raise ConfigError("the anti-fluctuator loop takes no prefilter")
    Af, Bf = np.asarray(ff.A_f, dtype=float), np.asarray(ff.B_f, dtype=float)
    nf = Af.shape[0]
    nW = 0 if W is None else W.n_states
    Ik = np.eye(m)
    # W per channel (block diagonal, one copy of the SISO W per channel)
    if W is not None:
        AW, BW = np.kron(Ik, W.A), np.kron(Ik, W.B)
        CW, DW = np.kron(Ik, W.C), np.kron(Ik, W.D)
    z_groups = [("x", P.n_states), ("xk", K.n_states), ("xw", nW * m), ("x1", nf), ("x2", nf)]
    if af is not None:
        z_groups += [("z1", nf), ("z2", nf)]
    nb = 1 if af is None else 2
    groups = z_groups + [("r", m), ("d", m), ("n", m)] + [(f"p{b}", m) for b in range(nb)] \
        + [("y", m), ("u", m), ("a", m)]
    at = _Atoms(groups)
    nz = sum(n for _, n in z_groups)
    nq = nz + 3 * m + nb * m           # [z; w; p]
    L = at.lin
    # --- signals expressed over the atoms (g = [y; u; a] still unknown)
    tg = at.sel("r") if W is None else L((CW, "xw"), (DW, "r"))               # target W r (000 Fig. 2)
    eta = np.vstack([at.sel("x1"), at.sel("x2"), at.sel("r")])                  # 001 eq. (4)
    etah = T @ eta
    uff = at.sel("p0") + O @ eta                                                # 001 eq. (6), 000 eq. (35)
    e_meas = tg - at.sel("y") - at.sel("n")
    ufb = L((K.C, "xk"), (K.D, e_meas))
    # --- the algebraic unknowns g = [y; u; a] as g = X [atoms]
    Xy = L((P.C, "x"), (P.D, "u"), (P.D, "d"), (P.D, "a"))                      # y = C x + D (u + d + a), 002 eq. (67)
    Xu = uff + ufb                                                               # u = u_ff + u_fb
    if af is None:
        Xa = np.zeros((m, at.n))
    else:
        bu, by = (float(b) for b in af)
        Xa = bu * at.sel("u") - by * at.sel("p1")                               # 002 eq. (68): A = U - P^-1 Y
    X = np.vstack([Xy, Xu, Xa])
    gs = at.slices["y"].start
    Mg = np.eye(3 * m) - X[:, gs:]
    if np.linalg.cond(Mg) > 1e12:
        raise ConfigError("the loop is ill-posed: I + D_K D is singular (instantaneous feedback through a "
                          "biproper plant); change k_fb")
    G = np.linalg.solve(Mg, X[:, :gs])                                           # g = G [z; w; p]

    def q(E):
        """An expression over [z; w; p] with g substituted."""
        return E[:, :gs] + E[:, gs:] @ G

    # --- state equations
    u_plant = at.sel("u") + at.sel("d") + at.sel("a")
    rows = [L((P.A, "x"), (P.B, u_plant))]
    if K.n_states:
        rows.append(L((K.A, "xk"), (K.B, e_meas)))
    if nW:
        rows.append(L((AW, "xw"), (BW, "r")))
    rows.append(L((Af, "x1"), (Bf, "r")))                                        # 000 eq. (11)
    x2_in = uff if xi2_input == "u_ff" else at.sel("u")                          # 001 fn. 3 / 000 eq. (12), 002 eq. (16)
    rows.append(L((Af, "x2"), (Bf, x2_in)))
    if af is not None:
        rows.append(L((Af, "z1"), (Bf, "y")))                                    # Q_Theta y: filters of y ...
        rows.append(L((Af, "z2"), (Bf, "p1")))                                   # ... and of its own output (002 Fig. 4)
    Zq = np.vstack([q(r_) for r_ in rows if r_.shape[0]]) if nz else np.zeros((0, nq))
    # --- recorded signals
    S_rows = {"y": at.sel("y"), "u_ff": uff, "u_fb": ufb, "target": tg, "u": at.sel("u"), "a": at.sel("a"),
              "eta": eta}
    sig, o, Sq = {}, 0, []
    for name in SIGNALS:
        E = q(S_rows[name])
        sig[name] = slice(o, o + E.shape[0])
        o += E.shape[0]
        Sq.append(E)
    Sq = np.vstack(Sq)
    # --- regressors: block 0 the learning regressor eta_hat, block 1 (AF) [z1; z2; y] for Q_Theta y
    phis = [etah]
    if af is not None:
        phis.append(np.vstack([at.sel("z1"), at.sel("z2"), at.sel("y")]))
    Fq = np.vstack([q(E) for E in phis])
    zs, ws, ps = slice(0, nz), slice(nz, nz + 3 * m), slice(nz + 3 * m, nq)
    gam = np.eye(lh) * gain if isinstance(gain, float) else np.asarray(gain, dtype=float)
    if not learn:
        gam = np.zeros((lh, lh))
    states = {name: at.slices[name] for name, _ in z_groups}
    c = np.ascontiguousarray
    return ClosedLoop(Az=c(Zq[:, zs]), Aw=c(Zq[:, ws]), Ap=c(Zq[:, ps]), Cz=c(Sq[:, zs]), Cw=c(Sq[:, ws]),
                      Cp=c(Sq[:, ps]), Ez=c(Fq[:, zs]), Ew=c(Fq[:, ws]), Ep=c(Fq[:, ps]), gamma=c(gam),
                      teach=np.arange(sig["u_fb"].start, sig["u_fb"].stop, dtype=np.int64), m=m, lh=lh,
                      n_blocks=nb, discrete=P.is_discrete, states=states, signals=sig)


# ------------------------------------------------------------------------------ inputs
def sample_signal(sig, times: np.ndarray, m: int, name: str) -> np.ndarray:
    """Evaluate a callable t [s] -> float or (m,) at times: (len(times), m).

    Called once with the whole array of times when the callable accepts it (and returns
    (K, m) or, for m = 1, (K,)), else once per time. Raises ReferenceError_ naming ``name``.
    """
    K = times.size
    try:
        v = np.asarray(sig(times), dtype=float)
        if v.shape == (K, m) or (m == 1 and v.shape == (K,)):
            out = v.reshape(K, m)
            if np.all(np.isfinite(out)):
                return out
    except Exception:  # noqa: BLE001 - not vectorized: fall back to one call per time
        pass
    try:  # one call per time, converted once (a scalar callable costs ~1 us a sample this way)
        v = np.array([sig(t) for t in times.tolist()], dtype=float)
        if v.shape == (K, m) or (m == 1 and v.shape == (K,)) or v.shape == (K, m, 1):
            out = v.reshape(K, m)
            if np.all(np.isfinite(out)):
                return out
    except (TypeError, ValueError):
        pass
    # a wrong value somewhere: find it, and say what was wrong
    out = np.empty((K, m))
    for i, t in enumerate(times):
        try:
            vi = np.asarray(sig(float(t)), dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ReferenceError_(f"{name}({t:g}) must return a float or an ({m},) array, failed: {exc}") from None
        if vi.size != m:
            raise ReferenceError_(f"{name}(t) must return {m} value(s) (one per channel), got {vi.size}")
        out[i] = vi
    if not np.all(np.isfinite(out)):
        raise ReferenceError_(f"{name}(t) returned non-finite values")
    return out


# ------------------------------------------------------------------------------ reference stepper
def _stage_reference(L: ClosedLoop, z, th, w):
    """(dz, dTheta, s) at one stage, plain numpy: the definition the kernel must match."""
    phi0 = L.Ez @ z + L.Ew @ w
    m, lh, nb = L.m, L.lh, L.n_blocks
    Pi = np.kron(np.eye(nb), th)                              # blockdiag(Theta, ..., Theta)
    if L.has_ep:
        p = np.linalg.solve(np.eye(nb * m) - Pi @ L.Ep, Pi @ phi0)
    else:
        p = Pi @ phi0
    phi = phi0 + L.Ep @ p
    s = L.Cz @ z + L.Cw @ w + L.Cp @ p
    dz = L.Az @ z + L.Aw @ w + L.Ap @ p
    dth = np.outer(s[L.teach], L.gamma @ phi[:lh])           # 001 eq. (7) / 000 Sec. 3.3 / 002 eq. (23)
    return dz, dth, s


def run_reference(L: ClosedLoop, z, th, h: float, W0, WH, W1, S, TH, k0: int, k1: int, n_total: int):
    """Step samples k0 <= k < k1 with numpy; z (nz,) and th (m, lh) are updated in place.

    W0, WH, W1 : (N, nw) inputs at t_k, t_k + h/2, t_{k+1} (CT; W0 alone in DT). S (N, ns) and
    TH (N, m, lh) receive the signals and Theta at each sample; the state is not advanced past
    the sample n_total - 1.
    """
    with np.errstate(all="ignore"):
        for k in range(k0, k1):
            k1d, k1t, s = _stage_reference(L, z, th, W0[k])
            S[k] = s
            TH[k] = th
            if k == n_total - 1:
                break
            if L.discrete:
                z[:] = k1d
                th += k1t
                continue
            hh = 0.5 * h
            k2d, k2t, _ = _stage_reference(L, z + hh * k1d, th + hh * k1t, WH[k])
            k3d, k3t, _ = _stage_reference(L, z + hh * k2d, th + hh * k2t, WH[k])
            k4d, k4t, _ = _stage_reference(L, z + h * k3d, th + h * k3t, W1[k])
            z += (h / 6.0) * (k1d + 2.0 * (k2d + k3d) + k4d)
            th += (h / 6.0) * (k1t + 2.0 * (k2t + k3t) + k4t)


# ------------------------------------------------------------------------------ compiled stepper
def _csr(M: np.ndarray):
    """(indptr, indices, values) of M's nonzero entries: the kernel skips the zero terms."""
    M = np.asarray(M, dtype=float)
    rows, cols = np.nonzero(M)
    indptr = np.zeros(M.shape[0] + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    return np.cumsum(indptr), cols.astype(np.int64), np.ascontiguousarray(M[rows, cols])


def _kernel(z, th, h, discrete, W0, WH, W1, nz, nw,
            fp, fi, fv, sp, si, sv, zp, zi, zv, gp_, gi, gv, Ep, has_ep, nb, teach,
            S, TH, k0, k1, n_total):  # pragma: no cover - compiled by numba; the reference is tested against it
    """The arithmetic of :func:`run_reference` on q = [z; w; p], sparse rows, no allocation per step.

    (fp, fi, fv): [Ez Ew] over [z; w] -> phi0; (sp, si, sv): [Cz Cw Cp] -> s;
    (zp, zi, zv): [Az Aw Ap] -> dz; (gp_, gi, gv): Gamma; each as CSR (indptr, indices, values).
    """
    m, lh = th.shape[0], th.shape[1]
    npp = nb * m
    nphi = fp.shape[0] - 1
    ns = sp.shape[0] - 1
    nt = teach.shape[0]
    q = np.empty(nz + nw + npp)
    ths = np.empty((m, lh))
    phi = np.empty(nphi)
    M = np.empty((npp, npp))
    gvec = np.empty(lh)
    tv = np.empty(nt)
    dz = np.empty((4, nz))
    dth = np.empty((4, m, lh))
    for k in range(k0, k1):
        last = k == n_total - 1
        nst = 1 if (discrete or last) else 4
        for st in range(nst):
            # the stage's state and input: q = [z_stage; w_stage; p]
            c = 0.0 if st == 0 else (h if st == 3 else 0.5 * h)
            if st == 0:
                for i in range(nz):
                    q[i] = z[i]
                for i in range(m):
                    for j in range(lh):
                        ths[i, j] = th[i, j]
            else:
                for i in range(nz):
                    q[i] = z[i] + c * dz[st - 1, i]
                for i in range(m):
                    for j in range(lh):
                        ths[i, j] = th[i, j] + c * dth[st - 1, i, j]
            for j in range(nw):
                if st == 0:
                    q[nz + j] = W0[k, j]
                elif st == 3:
                    q[nz + j] = W1[k, j]
                else:
                    q[nz + j] = WH[k, j]
            # phi0 = Ez z + Ew w
            for i in range(nphi):
                acc = 0.0
                for t in range(fp[i], fp[i + 1]):
                    acc += fv[t] * q[fi[t]]
                phi[i] = acc
            # p = blockdiag(Theta) phi0, or the solve of (I - Pi Ep) p = Pi phi0 (the AF)
            o = nz + nw
            for b in range(nb):
                for i in range(m):
                    acc = 0.0
                    for j in range(lh):
                        acc += ths[i, j] * phi[b * lh + j]
                    q[o + b * m + i] = acc
            if has_ep:
                for b in range(nb):
                    for i in range(m):
                        r = b * m + i
                        for c2 in range(npp):
                            acc = 0.0
                            for j in range(lh):
                                acc += ths[i, j] * Ep[b * lh + j, c2]
                            M[r, c2] = (1.0 if r == c2 else 0.0) - acc
                # Gaussian elimination with partial pivoting, in place on M and p = q[o:]
                for c2 in range(npp):
                    piv = c2
                    for r in range(c2 + 1, npp):
                        if abs(M[r, c2]) > abs(M[piv, c2]):
                            piv = r
                    if piv != c2:
                        for j in range(npp):
                            M[c2, j], M[piv, j] = M[piv, j], M[c2, j]
                        q[o + c2], q[o + piv] = q[o + piv], q[o + c2]
                    for r in range(c2 + 1, npp):
                        f = M[r, c2] / M[c2, c2]
                        for j in range(c2, npp):
                            M[r, j] -= f * M[c2, j]
                        q[o + r] -= f * q[o + c2]
                for c2 in range(npp - 1, -1, -1):
                    acc = q[o + c2]
                    for j in range(c2 + 1, npp):
                        acc -= M[c2, j] * q[o + j]
                    q[o + c2] = acc / M[c2, c2]
                for i in range(nphi):
                    acc = phi[i]
                    for j in range(npp):
                        acc += Ep[i, j] * q[o + j]
                    phi[i] = acc
            # signals: all of s at the sample (recorded), only the teaching rows at the other stages
            if st == 0:
                for i in range(ns):
                    acc = 0.0
                    for t in range(sp[i], sp[i + 1]):
                        acc += sv[t] * q[si[t]]
                    S[k, i] = acc
                for i in range(nt):
                    tv[i] = S[k, teach[i]]
                for i in range(m):
                    for j in range(lh):
                        TH[k, i, j] = th[i, j]
                if last:
                    break
            else:
                for i in range(nt):
                    ti = teach[i]
                    acc = 0.0
                    for t in range(sp[ti], sp[ti + 1]):
                        acc += sv[t] * q[si[t]]
                    tv[i] = acc
            # dz = Az z + Aw w + Ap p ; dTheta = t (Gamma phi_0)^T (001 eq. (7), 002 eq. (23))
            for i in range(nz):
                acc = 0.0
                for t in range(zp[i], zp[i + 1]):
                    acc += zv[t] * q[zi[t]]
                dz[st, i] = acc
            for i in range(lh):
                acc = 0.0
                for t in range(gp_[i], gp_[i + 1]):
                    acc += gv[t] * phi[gi[t]]
                gvec[i] = acc
            for i in range(m):
                for j in range(lh):
                    dth[st, i, j] = tv[i] * gvec[j]
        if last:
            break
        if discrete:
            for i in range(nz):
                z[i] = dz[0, i]
            for i in range(m):
                for j in range(lh):
                    th[i, j] += dth[0, i, j]
        else:
            h6 = h / 6.0
            for i in range(nz):
                z[i] += h6 * (dz[0, i] + 2.0 * (dz[1, i] + dz[2, i]) + dz[3, i])
            for i in range(m):
                for j in range(lh):
                    th[i, j] += h6 * (dth[0, i, j] + 2.0 * (dth[1, i, j] + dth[2, i, j]) + dth[3, i, j])


try:
    import importlib.util as _ilu
    HAVE_NUMBA = _ilu.find_spec("numba") is not None
except (ImportError, ValueError):  # pragma: no cover
    HAVE_NUMBA = False
_COMPILED = []   # the numba-compiled kernel, made on the first run() (importing numba costs ~0.3 s)


def numba_cache_dir() -> str:
    """Where numba keeps the compiled kernel: ``$NUMBA_CACHE_DIR`` if set, else the user's cache
    (``$XDG_CACHE_HOME`` or ``~/.cache``) under ``fel_mj/numba``: outside the checkout, so it is
    compiled once per source version and machine, and a read-only checkout still caches."""
    import os

    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "fel_mj", "numba")


def _compiled_kernel():
    """The kernel compiled by numba (cached on disk, :func:`numba_cache_dir`), or None without numba."""
    if not _COMPILED:
        if not HAVE_NUMBA:  # pragma: no cover - numba is a dependency; without it the reference runs
            _COMPILED.append(None)
        else:
            import os
            import sys

            if "numba" not in sys.modules:   # numba reads its cache folder once, when it is imported
                os.environ.setdefault("NUMBA_CACHE_DIR", numba_cache_dir())
            import numba
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # numba's own deprecation notices
                _COMPILED.append(numba.njit(cache=True, nogil=True)(_kernel))
    return _COMPILED[0]


_USE_REFERENCE = [False]


@contextmanager
def use_reference():
    """Within this block every :func:`run` (so every simulate_fel / simulate_fel_af) uses the
    numpy reference stepper: for tests and :mod:`fel_mj.lti.bench`."""
    old = _USE_REFERENCE[0]
    _USE_REFERENCE[0] = True
    try:
        yield
    finally:
        _USE_REFERENCE[0] = old


def run(L: ClosedLoop, z, th, h: float, W0, WH, W1, S, TH, k0: int, k1: int, n_total: int) -> None:
    """Step samples k0 <= k < k1 (see :func:`run_reference`) with the compiled kernel."""
    kernel = None if _USE_REFERENCE[0] else _compiled_kernel()
    if kernel is None:
        run_reference(L, z, th, h, W0, WH, W1, S, TH, k0, k1, n_total)
        return
    f8, i8 = np.float64, np.int64
    kernel(z, th, f8(h), bool(L.discrete), W0, WH, W1, i8(L.nz), i8(L.Aw.shape[1]), *L.sparse,
              L.Ep, L.has_ep, i8(L.n_blocks), L.teach, S, TH, i8(k0), i8(k1), i8(n_total))
