"""The anti-fluctuator (AF) of 002 (eqs. (67)-(68), Figs. 3-4) around a discrete-time FEL loop.

A disturbance d enters at the plant input. The AF estimates it from the plant
output through a plant inverse and subtracts it, 002 eqs. (67)-(68):

.. math::

    Y = P\\,(U + D + A), \\qquad A = U - P^{-1} Y
    \\quad\\Longrightarrow\\quad Y = P\\,\\bigl(U + \\tfrac12 D\\bigr),

so the disturbance reaches the output with half its weight (without AF, Y = P(U + D)).
(The extracted 002 text prints eq. (68) as ``A = -P^{-1} Y + U A``; the derivation right
below it substitutes ``A = -P^{-1} Y + U``, which is what is implemented.) The paper's
closing remark, "AF can be modified by increasing the gain of the signal passing through
the inverse of the plant", is the ``af_gain`` beta here, read as

.. math:: A = \\beta\\,(U - \\hat P^{-1} Y) \\;\\Rightarrow\\; Y = P\\,(U + D / (1 + \\beta)),

beta = 1 being eqs. (67)-(68). The factor holds in closed loop as well: with U = u_ff +
K(r - y) the disturbance-to-output transfer becomes P / ((1 + beta)(1 + P K)).

As in 002 Fig. 4, the AF's plant inverse is the DTFEL feedforward itself:
:math:`\\hat P^{-1} = Q_{\\Theta(k)}`, a second copy of the regressor filters driven by y
with the *same*, still learning, Theta. Both relations hold at the same sample, as the
paper writes them; with a biproper plant y(k) depends on the plant input at k, so each
step solves the small linear system of u, y, a (the feedback loop u = u_ff + K(r - y)
has the same algebraic loop). The loop is exact discrete time; the tuning law is
001 eq. (7) / 002 eq. (23) as in :mod:`fel_mj.lti.laws`.

Speed: for m = 1 the per-sample arithmetic is generated once per call as straight-line
plain-float Python (the approach of :func:`fel_mj.lti.simulate.simulate_fel`), with no numpy
call in the loop; m > 1 runs a numpy loop (a small m x m solve per sample). Measured on the
002 plant over 10 001 samples (CPU time, shared machine, ratios only): the numpy loop took
29 us/sample, 40x simulate_fel; the generated one takes about as long as simulate_fel
(0.7-1.7 us/sample on either, run to run).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from fel_mj.errors import ConfigError, FelValueError, PhysicsError, PlantError
from fel_mj.lti._check import check_horizon, check_positive, read_only

__all__ = ["AfResult", "simulate_fel_af", "disturbance_gain"]


@dataclass(frozen=True, eq=False)
class AfResult:
    """Trajectories of a DTFEL run with (or without) the anti-fluctuator.

    Attributes
    ----------
    t : (N,) ndarray [s]
        Sample times k dt.
    r, y, e, u_ff, u_fb, u, a, d : (N, m) ndarray
        Reference, plant output, error r - y, feedforward, feedback, controller command
        u = u_ff + u_fb, AF signal a (zero where the AF is off), disturbance d; the plant input
        is u + d + a.
    theta : (N, m, l) ndarray
        Theta(k) used at sample k (layout of :class:`fel_mj.lti.parameterization.Feedforward`).
    af_on : (N,) bool ndarray
        Where the AF acted.
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    e: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray
    u: np.ndarray
    a: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    af_on: np.ndarray

    def __post_init__(self):
        for name in ("t", "r", "y", "e", "u_ff", "u_fb", "u", "a", "d", "theta", "af_on"):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray):
                raise ConfigError(f"AfResult.{name} must be a numpy array, got {type(a).__name__}")
            object.__setattr__(self, name, read_only(a))
        n = self.t.shape[0]
        for name in ("r", "y", "e", "u_ff", "u_fb", "u", "a", "d"):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[0] != n:
                raise ConfigError(f"AfResult.{name} must be (N, m) with N = {n}, got {a.shape}")
        if self.theta.ndim != 3 or self.theta.shape[0] != n:
            raise ConfigError(f"AfResult.theta must be (N, m, l) with N = {n}, got {self.theta.shape}")
        if self.af_on.shape != (n,):
            raise ConfigError(f"AfResult.af_on must be (N,) with N = {n}, got {self.af_on.shape}")


def _sampled(x, n: int, m: int, dt: float, name: str) -> np.ndarray:
    """A signal given as None, a callable t -> (m,), or samples (N,) / (N, m): to (N, m)."""
    if x is None:
        return np.zeros((n, m))
    if callable(x):
        from fel_mj.lti.simulate import _signal

        try:  # vectorized when the callable takes an array of times, else one call per sample
            return _signal(x, np.arange(n) * dt, m, name)
        except FelValueError as exc:
            raise ConfigError(str(exc)) from None
    else:
        out = np.array(x, dtype=float)  # a copy: the result must not alias the caller's samples
        if out.ndim == 1 and m == 1:
            out = out[:, None]
        if out.shape != (n, m):
            raise ConfigError(f"{name} samples must have shape ({n},) or ({n}, {m}) for {n} samples, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ConfigError(f"{name} must be finite")
    return out


def _siso_source(A, B, C, D: float, K: float, Af, Bf, gain, learn: bool) -> str:
    """Straight-line plain-float code of one SISO AF loop (as :mod:`fel_mj.lti.simulate` does).

    The loop body is the numpy loop of the MIMO case below with m = 1, unrolled: plant
    states ``x*``, the four regressor filters ``s*`` (xi_1 of r), ``p*`` (xi_2 of u_ff),
    ``z*`` (of y), ``w*`` (of v = Q_Theta y), Theta ``t*``; constants folded in, zero terms
    dropped, every update a simultaneous tuple assignment from the old values.
    """
    from fel_mj.lti.simulate import _lin, _num

    n, k = A.shape[0], Af.shape[0]
    l = 2 * k + 1
    X = [f"x{i}" for i in range(n)]
    S1, S2, Z1, Z2 = ([f"{c}{i}" for i in range(k)] for c in "spzw")
    T = [f"t{q}" for q in range(l)]
    state = X + S1 + S2 + Z1 + Z2 + T
    I, J = "    ", "        "
    L = ["def _run(nn, R, DD, BETA, Y, E, UF, UB, U, AA, TH, state):",
         I + (", ".join(state) + ("," if len(state) == 1 else "")) + " = state"]
    for q in range(l):
        L.append(I + f"TH{q} = TH[{q}]")
    L.append(I + "for i in range(nn):")
    L.append(J + "r = R[i]; d = DD[i]; beta = BETA[i]")
    eta = S1 + S2 + ["r"]
    L.append(J + "uff = " + " + ".join(f"{T[q]}*{eta[q]}" for q in range(l)))         # 001 eq. (6)
    L.append(J + "sv = " + " + ".join(f"{T[q]}*{(Z1 + Z2)[q]}" for q in range(2 * k)))  # Q_Theta y, state part
    L.append(J + f"H = {T[2 * k]}")
    L.append(J + f"b = uff + {_num(K)}*r")
    L.append(J + f"cx = {_lin(C[0], X)}")
    # (1 + D ((1 + beta) K + beta H)) y = C x + D ((1 + beta) b + d - beta sv): 002 eqs. (67)-(68)
    if D == 0.0:
        L.append(J + "y = cx")
    else:
        L.append(J + f"y = (cx + {_num(D)}*((1.0 + beta)*b + d - beta*sv)) / "
                     f"(1.0 + {_num(D)}*((1.0 + beta)*{_num(K)} + beta*H))")
    L.append(J + "Hy = H*y")
    L.append(J + f"u = b - {_num(K)}*y")
    L.append(J + "a = beta*(u - sv - Hy)")                                        # 002 eq. (68)
    L.append(J + "v = sv + Hy")
    L.append(J + "ufb = u - uff")
    L.append(J + "Y[i] = y; E[i] = r - y; UF[i] = uff; UB[i] = ufb; U[i] = u; AA[i] = a")
    L.append(J + "; ".join(f"TH{q}[i] = {T[q]}" for q in range(l)))
    L.append(J + "ui = u + d + a")                                                # 002 eq. (67)
    new = [_lin(list(A[j]) + [B[j, 0]], X + ["ui"]) for j in range(n)]
    for V, src in ((S1, "r"), (S2, "uff"), (Z1, "y"), (Z2, "v")):
        new += [_lin(list(Af[j]) + [Bf[j, 0]], V + [src]) for j in range(k)]
    lhs = X + S1 + S2 + Z1 + Z2
    if learn:
        if isinstance(gain, float):
            L.append(J + f"g = {_num(gain)}*ufb")
            new += [f"{T[q]} + g*{eta[q]}" for q in range(l)]                      # 001 eq. (7) / 002 eq. (23)
        else:
            new += [f"{T[q]} + ufb*({_lin(gain[q], eta)})" for q in range(l)]     # 000 Section 3.3: Gamma eta
        lhs = lhs + T
    if lhs:
        L.append(J + ", ".join(lhs) + ("," if len(lhs) == 1 else "") + " = " + ", ".join(new))
    L.append(I + "return [" + ", ".join(state) + "]")
    return "\n".join(L) + "\n"


def simulate_fel_af(plant, ff, *, k_fb, reference, t_final: float, alpha, theta0=None, disturbance=None,
                    af: bool = True, af_start: float = 0.0, af_gain: float = 1.0,
                    learn: bool = True) -> AfResult:
    """Discrete-time FEL with a plant-input disturbance, with or without the anti-fluctuator.

    .. math::

        u = u_{ff} + K(r - y),\\quad y = P(u + d + a),\\quad
        a = \\beta\\,(u - Q_{\\Theta} y) \\;(\\text{AF on}), \\quad
        \\Theta(k+1) = \\Theta(k) + \\alpha\\, u_{fb}(k)\\, \\eta^T(k)

    (002 eqs. (67)-(68) for the AF; the law is 001 eq. (7) in discrete time, 002 eq. (23)
    with u_fb = K1 e).

    Parameters
    ----------
    plant : Plant
        Discrete-time (dt), square m x m.
    ff : Feedforward
        Discrete-time with the plant's dt.
    k_fb : float or (m, m) array_like
        Static feedback gain K.
    reference : callable t -> float or (m,), or (N,) / (N, m) samples
    t_final : float [s]
        The last sample time, a whole number of samples dt (else ConfigError): N = t_final / dt + 1
        samples, as in :func:`fel_mj.lti.simulate.simulate_fel`.
    alpha : float or (l, l) array_like
        Adaptation gain.
    theta0 : (m, l) array_like, optional
    disturbance : callable or samples, optional
        d, added to the plant input.
    af : bool
        Use the AF.
    af_start : float [s]
        The AF acts from this time on (e.g. once the feedforward has learned).
    af_gain : float
        beta >= 0 (1 = 002 eqs. (67)-(68)).
    learn : bool
        False freezes Theta.

    Returns
    -------
    AfResult
    """
    from fel_mj.lti._check import check_gain
    from fel_mj.lti.plant import as_plant

    P = as_plant(plant)
    if not P.is_discrete:
        raise PlantError("the anti-fluctuator loop is discrete time (002): give a plant with a sample time dt")
    P.require_square("the anti-fluctuator loop")
    m = P.n_inputs
    if not getattr(ff, "is_discrete", False) or ff.dt != P.dt or ff.m != m:
        raise ConfigError(f"ff must be a discrete Feedforward with the plant's dt={P.dt} and m={m}, got {ff!r}")
    dt = P.dt
    t_final = check_positive(t_final, "t_final")
    n = check_horizon(t_final, dt)  # the same samples as simulate_fel: t_final a whole number of steps
    if isinstance(af_gain, bool) or not isinstance(af_gain, numbers.Real) or not np.isfinite(af_gain) \
            or af_gain < 0:
        raise ConfigError(f"af_gain must be a finite number >= 0 (1 = 002 eqs. (67)-(68)), got {af_gain!r}")
    if isinstance(af_start, bool) or not isinstance(af_start, numbers.Real) or not np.isfinite(af_start):
        raise ConfigError(f"af_start must be a finite time [s] (the AF acts from then on), got {af_start!r}")
    try:
        K = np.asarray(k_fb, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"k_fb must be a scalar or an ({m}, {m}) static gain for the AF loop, "
                          f"got {type(k_fb).__name__}") from None
    K = np.eye(m) * float(K) if K.ndim == 0 else K
    if K.shape != (m, m) or not np.all(np.isfinite(K)):
        raise ConfigError(f"k_fb must be a scalar or an ({m}, {m}) static gain for the AF loop, got shape {K.shape}")
    l = ff.n_params
    gain = check_gain(alpha, l)
    r = _sampled(reference, n, m, dt, "reference")
    d = _sampled(disturbance, n, m, dt, "disturbance")
    theta = np.zeros((m, l)) if theta0 is None else ff.check_theta(theta0).copy()
    t = np.arange(n) * dt
    af_on = np.zeros(n, dtype=bool)
    if af:
        af_on[t >= af_start - 1e-12] = True

    if m == 1:  # generated plain-float code, ~30x faster than the numpy loop below (see the module doc)
        return _simulate_siso(P, ff, float(K[0, 0]), gain, learn, theta, r, d, t, af_on, float(af_gain))
    return _simulate_numpy(P, ff, K, gain, learn, theta, r, d, t, af_on, float(af_gain))


def _simulate_numpy(P, ff, K, gain, learn: bool, theta, r, d, t, af_on, af_gain: float) -> AfResult:
    """The loop with numpy arrays, any m (used for m > 1; for m = 1 a cross-check of the generated code)."""
    from fel_mj.lti.laws import FelLaw

    n, m, l = t.size, P.n_inputs, ff.n_params
    theta = theta.copy()
    A, B, C, Dp = P.A, P.B, P.C, P.D
    k = ff.A_f.shape[0]
    law = FelLaw(gain if isinstance(gain, float) else np.asarray(gain), m, l)
    # the four regressor filters [xi_1 (of r), xi_2 (of u_ff, 001 footnote 3), z_1 (of y), z_2 (of
    # the AF inverse's own output)] advance together: S <- A4 S + B4 [r; u_ff; y; v]
    A4 = np.kron(np.eye(4), ff.A_f)
    B4 = np.kron(np.eye(4), ff.B_f)
    S = np.zeros(4 * k)
    S_in = np.zeros(4 * m)
    x = np.zeros(A.shape[0])
    eta = np.zeros(l)
    eye = np.eye(m)
    siso = m == 1
    out = {name: np.zeros((n, m)) for name in ("y", "e", "u_ff", "u_fb", "u", "a")}
    Y, E, UFF, UFB, U, AA = (out[name] for name in ("y", "e", "u_ff", "u_fb", "u", "a"))
    theta_hist = np.zeros((n, m, l))
    Dp00 = float(Dp[0, 0])
    with np.errstate(over="ignore", invalid="ignore"):  # a divergence is reported below, once
        for i in range(n):
            eta[:2 * k] = S[:2 * k]
            eta[2 * k:] = r[i]
            u_ff = theta @ eta                               # 001 eq. (6)
            s_v = theta[:, :2 * k] @ S[2 * k:]               # state part of Q_Theta y (the AF's inverse)
            H = theta[:, 2 * k:]
            beta = af_gain if af_on[i] else 0.0
            b = u_ff + K @ r[i]
            # u = b - K y (feedback), y = C x + Dp (u + d + a) (002 eq. (67)), a = beta (u - s_v - H y)
            # (002 eq. (68)); eliminating u and a leaves one m x m system for y:
            # (I + Dp ((1 + beta) K + beta H)) y = C x + Dp ((1 + beta) b + d - beta s_v)
            rhs = C @ x + Dp @ ((1.0 + beta) * b + d[i] - beta * s_v)
            Mat = (1.0 + beta) * K + beta * H
            if siso:
                y = rhs / (1.0 + Dp00 * Mat[0, 0])
            else:
                y = np.linalg.solve(eye + Dp @ Mat, rhs)
            Hy = H @ y
            u = b - K @ y
            a = beta * (u - s_v - Hy)
            v = s_v + Hy                                     # Q_Theta y (002 Fig. 4)
            u_fb = u - u_ff
            Y[i], E[i], UFF[i], UFB[i], U[i], AA[i] = y, r[i] - y, u_ff, u_fb, u, a
            theta_hist[i] = theta
            # advance one sample
            x = A @ x + B @ (u + d[i] + a)
            S_in[:m], S_in[m:2 * m], S_in[2 * m:3 * m], S_in[3 * m:] = r[i], u_ff, y, v
            S = A4 @ S + B4 @ S_in
            if learn:
                law.step(theta, u_fb, eta)  # 001 eq. (7) / 002 eq. (23), in place, buffers preallocated
    _check_finite(Y, theta_hist, t)
    return AfResult(t=t, r=r, d=d, theta=theta_hist, af_on=af_on, **out)


def _simulate_siso(P, ff, K: float, gain, learn: bool, theta, r, d, t, af_on, af_gain: float) -> AfResult:
    """The m = 1 loop as generated plain-float code: no numpy call per sample."""
    n, l = t.size, ff.n_params
    src = _siso_source(P.A, P.B, P.C, float(P.D[0, 0]), K, ff.A_f, ff.B_f, gain, learn)
    ns_ = {}
    exec(compile(src, "<fel_mj.simulate_fel_af>", "exec"), ns_)  # noqa: S102 - generated from our own matrices
    lists = [[0.0] * n for _ in range(6)]
    TH = [[0.0] * n for _ in range(l)]
    beta = np.where(af_on, af_gain, 0.0).tolist()
    state = [0.0] * (P.n_states + 4 * ff.A_f.shape[0]) + theta[0].tolist()
    try:
        ns_["_run"](n, r[:, 0].tolist(), d[:, 0].tolist(), beta, *lists, TH, state)
    except ZeroDivisionError:
        raise PhysicsError("the AF loop's algebraic equation for y became singular "
                           "(1 + D ((1 + beta) K + beta H) = 0): change k_fb or af_gain") from None
    out = {name: np.array(v, dtype=float)[:, None] for name, v in zip(("y", "e", "u_ff", "u_fb", "u", "a"), lists)}
    theta_hist = np.array(TH, dtype=float).T[:, None, :]
    _check_finite(out["y"], theta_hist, t)
    return AfResult(t=t, r=r, d=d, theta=theta_hist, af_on=af_on, **out)


def _check_finite(Y, theta_hist, t) -> None:
    """One check after the loop (NaN and inf propagate), not one per sample."""
    bad = ~(np.isfinite(Y).all(axis=1) & np.isfinite(theta_hist).all(axis=(1, 2)))
    if bad.any():
        raise PhysicsError(f"the AF loop diverged at t = {t[np.argmax(bad)]:.4g} s (non-finite output or "
                           "Theta): lower alpha or check the feedback gain")


def disturbance_gain(y_disturbed, y_clean, d, mask=None) -> float:
    """RMS of the output deviation a disturbance causes, per RMS of the disturbance.

    Parameters
    ----------
    y_disturbed, y_clean : (N,) or (N, m) array_like
        Outputs of two runs that differ only by the disturbance.
    d : (N,) or (N, m) array_like
        The disturbance.
    mask : (N,) bool array_like, optional
        Samples to use.

    Returns
    -------
    float
        rms(y_disturbed - y_clean) / rms(d).
    """
    yd = np.asarray(y_disturbed, dtype=float)
    y0 = np.asarray(y_clean, dtype=float)
    dd = np.asarray(d, dtype=float)
    if yd.shape != y0.shape or yd.shape[0] != dd.shape[0]:
        raise FelValueError(f"y_disturbed, y_clean and d must have matching lengths, got {yd.shape}, "
                            f"{y0.shape}, {dd.shape}")
    sel = slice(None) if mask is None else np.asarray(mask, dtype=bool)
    rd = float(np.sqrt(np.mean(dd[sel] ** 2)))
    if rd == 0:
        raise FelValueError("the disturbance is zero on the chosen samples: no gain to measure")
    return float(np.sqrt(np.mean((yd[sel] - y0[sel]) ** 2))) / rd
