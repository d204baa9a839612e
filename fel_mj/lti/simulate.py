r"""Deterministic fixed-step closed-loop simulation of FEL on an LTI plant.

The loop of 000 Fig. 1/Fig. 2, 001 Fig. 1 and 002 Figs. 1-2:

.. math::

    u = u_{ff} + u_{fb},\quad u_{ff} = \Theta\eta\ (+\,O\eta\ \text{with a prefilter}),\quad
    u_{fb} = K_{fb}(\text{target} - y_{meas}),\quad \text{target} = W r \text{ (or } r),

    \dot\Theta = \alpha\, u_{fb}\, \hat\eta^T \ \text{(001 eq. (7), 000 eq. (17)/(36))}, \qquad
    \Theta(k+1) = \Theta(k) + \alpha\, u_{fb}(k)\, \hat\eta(k)^T \ \text{(002 eq. (23)/(51))}.

Continuous time: the augmented state (plant x, dynamic K_fb states, prefilter states,
xi_1, xi_2, Theta) is integrated with classical RK4 at the fixed step ``dt``, the reference
and disturbance evaluated at the stage times (an array reference is interpolated at the
half steps by a cubic spline). Measurement noise is held constant over each step. The
algebraic loop of a biproper plant (y depends on u through D) is solved exactly:
:math:`u = (I + D_K D)^{-1}(u_{ff} + C_K x_K + D_K(\text{target} - n - C x - D d))`.
Discrete time: the recursions are exact.

Speed: the per-step arithmetic is generated once per call as straight-line plain-float
Python (constants folded in, zero entries skipped), so there is no numpy call in the loop.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from fel_mj.errors import ConfigError, ParameterError, PhysicsError, PlantError, ReferenceError_
from fel_mj.lti._check import check_gain, check_horizon, check_positive, check_rng, read_only
from fel_mj.lti.parameterization import Feedforward
from fel_mj.lti.plant import Plant, as_plant
from fel_mj.lti.prefilter import Constraint, default_theta, prefilter_constraint

__all__ = ["FelResult", "simulate_fel"]

_CHUNK = 16384  # samples per chunk of the generated loop


@dataclass(frozen=True, eq=False)
class FelResult:
    """The trajectories of one FEL simulation, sampled at t.

    Attributes
    ----------
    t : (N,) [s]
    r, target, y, e, u_ff, u_fb : (N, m)
        Reference, target (W r with a prefilter, else r), plant output, tracking error
        target - y (true output, without measurement noise), feedforward and feedback commands.
    theta : (N, m, l)
        The full Theta(t_k) = [F G H] of 001 eq. (6), row i = channel i; for m = 1 row 0 is
        000's theta^T = [c^T d^T k]. With a prefilter, the learned part is theta[:, :, constraint.free].
    eta : (N, l) or None
        The regressor [xi_1; xi_2; r] (001 eq. (4)) when ``record_eta`` was set.
    dt : float [s]  the step.
    discrete : bool
    constraint : Constraint or None  the prefilter constraint used.
    """

    t: np.ndarray
    r: np.ndarray
    target: np.ndarray
    y: np.ndarray
    e: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray
    theta: np.ndarray
    eta: np.ndarray | None
    dt: float = 0.0
    discrete: bool = False
    constraint: Constraint | None = field(default=None, repr=False)

    def __post_init__(self):
        for name in ("t", "r", "target", "y", "e", "u_ff", "u_fb", "theta", "eta"):
            a = getattr(self, name)
            if a is None and name == "eta":
                continue
            if not isinstance(a, np.ndarray):
                raise ConfigError(f"FelResult.{name} must be a numpy array, got {type(a).__name__}")
            object.__setattr__(self, name, read_only(a))
        N = self.t.shape[0]
        if self.t.ndim != 1:
            raise ConfigError(f"FelResult.t must be (N,), got {self.t.shape}")
        for name in ("r", "target", "y", "e", "u_ff", "u_fb"):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[0] != N:
                raise ConfigError(f"FelResult.{name} must be (N, m) with N = {N}, got {a.shape}")
        if self.theta.ndim != 3 or self.theta.shape[0] != N:
            raise ConfigError(f"FelResult.theta must be (N, m, l) with N = {N}, got {self.theta.shape}")
        if self.eta is not None and (self.eta.ndim != 2 or self.eta.shape[0] != N):
            raise ConfigError(f"FelResult.eta must be (N, l) with N = {N}, got {self.eta.shape}")

    @property
    def theta_final(self) -> np.ndarray:
        """Theta at the last sample, (m, l)."""
        return self.theta[-1]

    def window(self, t_start: float = -np.inf, t_end: float = np.inf) -> np.ndarray:
        """Boolean mask of samples with t_start <= t <= t_end."""
        return (self.t >= t_start - 1e-12) & (self.t <= t_end + 1e-12)

    def error_rms(self, t_start: float = -np.inf, t_end: float = np.inf) -> float:
        """RMS of e over a time window (all channels together)."""
        e = self.e[self.window(t_start, t_end)]
        return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")

    def error_max(self, t_start: float = -np.inf, t_end: float = np.inf) -> float:
        """max |e| over a time window."""
        e = self.e[self.window(t_start, t_end)]
        return float(np.abs(e).max()) if e.size else float("nan")


# ------------------------------------------------------------------------------- inputs
def _signal(sig, times: np.ndarray, m: int, name: str) -> np.ndarray:
    """Evaluate a callable t -> float or (m,) at times: (len(times), m)."""
    K = times.size
    try:
        v = np.asarray(sig(times), dtype=float)
        if v.shape == (K, m) or (m == 1 and v.shape == (K,)):
            out = v.reshape(K, m)
            if np.all(np.isfinite(out)):
                return out
    except Exception:  # noqa: BLE001 - not vectorized: fall back to one call per time
        pass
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


def _reference(reference, t: np.ndarray, dt: float, m: int, ct: bool):
    """(R0 (N, m) at t_k, RH (N, m) at t_k + dt/2 or None)."""
    N = t.size
    if callable(reference):
        R0 = _signal(reference, t, m, "reference")
        RH = _signal(reference, t + 0.5 * dt, m, "reference") if ct else None
        return R0, RH
    try:
        a = np.array(reference, dtype=float)  # a copy: the result's r must not alias the caller's array
    except (TypeError, ValueError):
        raise ReferenceError_("reference must be a callable t -> float/(m,) or an array (N,)/(N, m) "
                              "sampled at dt") from None
    if a.ndim == 1 and m == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape != (N, m):
        raise ReferenceError_(f"a reference array must have shape (N, m) = ({N}, {m}) (N = round(t_final/dt) + 1"
                              + (f", or ({N},)" if m == 1 else "") + f"), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ReferenceError_("the reference array must be finite")
    RH = None
    if ct:
        from scipy.interpolate import CubicSpline
        RH = CubicSpline(t, a, axis=0)(t + 0.5 * dt) if N >= 4 else np.vstack([0.5 * (a[1:] + a[:-1]), a[-1:]])
    return a, RH


def _gain_plant(k_fb, m: int, dt) -> Plant:
    if isinstance(k_fb, Plant):
        K = k_fb
    elif isinstance(k_fb, numbers.Real) and not isinstance(k_fb, bool):
        K = as_plant(float(k_fb), dt=dt, shape=(m, m))
    else:
        try:
            K = as_plant(k_fb, dt=dt)
        except PlantError as exc:
            raise ConfigError(f"k_fb must be a scalar, an (m, m) gain or a Plant: {exc}") from None
    if K.D.shape != (m, m):
        raise ConfigError(f"k_fb must map the {m} error channels to {m} commands, got {K.n_outputs}x{K.n_inputs}")
    if K.dt != dt:
        raise ConfigError(f"a dynamic k_fb must share the plant's time domain (dt={dt}), got dt={K.dt}")
    return K


# ------------------------------------------------------------------------------- codegen
def _num(c: float) -> str:
    return repr(float(c))


def _lin(coeffs, names, const: float = 0.0) -> str:
    terms = []
    for c, nme in zip(coeffs, names):
        c = float(c)
        if c == 0.0:
            continue
        if c == 1.0:
            terms.append(f"+ {nme}")
        elif c == -1.0:
            terms.append(f"- {nme}")
        elif c < 0:
            terms.append(f"- {_num(-c)}*{nme}")
        else:
            terms.append(f"+ {_num(c)}*{nme}")
    if const != 0.0:
        terms.append(f"+ {_num(const)}" if const > 0 else f"- {_num(-const)}")
    if not terms:
        return "0.0"
    s = " ".join(terms)
    return s[2:] if s.startswith("+ ") else "-" + s[2:]


class _Model:
    """Everything the generated code needs: matrices, layout, names."""

    def __init__(self, P, K, ff, con, Wp, gain, learn, theta_hat0, xi2_input, has_dist, has_noise, record_eta):
        self.P, self.K, self.ff, self.con, self.Wp = P, K, ff, con, Wp
        self.gain, self.learn, self.th0 = gain, learn, theta_hat0
        self.xi2_input, self.has_dist, self.has_noise, self.record_eta = xi2_input, has_dist, has_noise, record_eta
        m = ff.m
        self.m = m
        self.l = ff.n_params
        self.lh = theta_hat0.shape[1]
        self.T = np.eye(self.l) if con is None else con.T
        self.O = np.zeros((m, self.l)) if con is None else con.O
        nW = 0 if Wp is None else Wp.n_states
        sizes = [("x", P.n_states), ("xk", K.n_states), ("w", nW * m), ("x1", ff.nu * m), ("x2", ff.nu * m),
                 ("th", m * self.lh if learn else 0)]
        self.slices = {}
        o = 0
        for nm, n in sizes:
            self.slices[nm] = (o, o + n)
            o += n
        self.ns = o
        M = np.eye(m) + K.D @ P.D
        if np.linalg.cond(M) > 1e12:
            raise ConfigError("the loop is ill-posed: I + D_K D is singular (instantaneous feedback through a "
                              "biproper plant); change k_fb")
        self.Minv = np.linalg.inv(M)

    def state_names(self, S: str):
        return [f"{S}{i}" for i in range(self.ns)]

    def part(self, names, key):
        a, b = self.slices[key]
        return names[a:b]

    def stage(self, S: list[str], r: list[str], dist: list[str], noise: list[str], tag: str, want_out: bool):
        """Lines computing derivatives (or next states) D{tag}_i and, if want_out, outputs."""
        L = []
        m, P, K, ff = self.m, self.P, self.K, self.ff
        x, xk, w, x1, x2, th = (self.part(S, k) for k in ("x", "xk", "w", "x1", "x2", "th"))
        # target = W r per channel (or r)
        tg = []
        if self.Wp is None:
            tg = r
        else:
            nW = self.Wp.n_states
            for j in range(m):
                wj = w[j * nW:(j + 1) * nW]
                L.append(f"tg{tag}_{j} = {_lin(list(self.Wp.C[0]) + [self.Wp.D[0, 0]], wj + [r[j]])}")
                tg.append(f"tg{tag}_{j}")
        eta = x1 + x2 + r
        # eta_hat = T eta
        if self.con is None:
            etah = eta
        else:
            etah = []
            for q in range(self.lh):
                L.append(f"eh{tag}_{q} = {_lin(self.T[q], eta)}")
                etah.append(f"eh{tag}_{q}")
        # u_ff = Theta_hat eta_hat + O eta
        uff = []
        for i in range(m):
            if self.learn:
                terms = [f"{th[i * self.lh + q]}*{etah[q]}" for q in range(self.lh)]
            else:
                terms = [f"{_num(c)}*{etah[q]}" for q, c in enumerate(self.th0[i]) if c != 0.0]
            extra = _lin(self.O[i], eta)
            if extra != "0.0":
                terms.append(f"({extra})")
            L.append(f"uf{tag}_{i} = {' + '.join(terms) if terms else '0.0'}")
            uff.append(f"uf{tag}_{i}")
        # measured error without the D u term
        for j in range(m):
            cx = _lin(P.C[j], x)
            if self.has_dist:
                dd = _lin(P.D[j], dist)
                if dd != "0.0":
                    cx = f"{cx} + ({dd})" if cx != "0.0" else dd
            L.append(f"yp{tag}_{j} = {cx}")
            em0 = f"{tg[j]} - yp{tag}_{j}" + (f" - {noise[j]}" if self.has_noise else "")
            L.append(f"e0{tag}_{j} = {em0}")
        e0 = [f"e0{tag}_{j}" for j in range(m)]
        # v = u_ff + Ck xk + Dk e0 ; u = Minv v
        for i in range(m):
            L.append(f"v{tag}_{i} = {uff[i]} + ({_lin(list(K.C[i]) + list(K.D[i]), xk + e0)})")
        v = [f"v{tag}_{i}" for i in range(m)]
        for i in range(m):
            L.append(f"u{tag}_{i} = {_lin(self.Minv[i], v)}")
        u = [f"u{tag}_{i}" for i in range(m)]
        for j in range(m):
            du = _lin(P.D[j], u)
            L.append(f"em{tag}_{j} = {e0[j]}" + (f" - ({du})" if du != "0.0" else ""))
        em = [f"em{tag}_{j}" for j in range(m)]
        for i in range(m):
            L.append(f"ub{tag}_{i} = {u[i]} - {uff[i]}")
        ub = [f"ub{tag}_{i}" for i in range(m)]
        # plant input including the disturbance
        if self.has_dist:
            for i in range(m):
                L.append(f"ui{tag}_{i} = {u[i]} + {dist[i]}")
            ui = [f"ui{tag}_{i}" for i in range(m)]
        else:
            ui = u
        D = []
        for i in range(P.n_states):
            D.append(_lin(list(P.A[i]) + list(P.B[i]), x + ui))
        for i in range(K.n_states):
            D.append(_lin(list(K.A[i]) + list(K.B[i]), xk + em))
        if self.Wp is not None:
            nW = self.Wp.n_states
            for j in range(m):
                wj = w[j * nW:(j + 1) * nW]
                for i in range(nW):
                    D.append(_lin(list(self.Wp.A[i]) + [self.Wp.B[i, 0]], wj + [r[j]]))
        Af, Bf = ff.A_f, ff.B_f
        for i in range(Af.shape[0]):
            D.append(_lin(list(Af[i]) + list(Bf[i]), x1 + r))
        src = uff if self.xi2_input == "u_ff" else u
        for i in range(Af.shape[0]):
            D.append(_lin(list(Af[i]) + list(Bf[i]), x2 + src))
        if self.learn:
            if isinstance(self.gain, float):
                a = _num(self.gain)
                for i in range(m):
                    L.append(f"ga{tag}_{i} = {a}*{ub[i]}")
                    for q in range(self.lh):
                        D.append(f"ga{tag}_{i}*{etah[q]}")
            else:
                for q in range(self.lh):
                    L.append(f"gq{tag}_{q} = {_lin(self.gain[q], etah)}")
                for i in range(m):
                    for q in range(self.lh):
                        D.append(f"{ub[i]}*gq{tag}_{q}")
        for i, expr in enumerate(D):
            L.append(f"D{tag}_{i} = {expr}")
        out = None
        if want_out:
            y = []
            for j in range(m):
                du = _lin(P.D[j], u)
                L.append(f"yo{tag}_{j} = yp{tag}_{j}" + (f" + ({du})" if du != "0.0" else ""))
                y.append(f"yo{tag}_{j}")
            out = {"y": y, "uff": uff, "ufb": ub, "tg": tg, "eta": eta}
        return L, [f"D{tag}_{i}" for i in range(len(D))], out

    def source(self, ct: bool) -> str:
        m, ns = self.m, self.ns
        S = self.state_names("s")
        r0 = [f"r0_{j}" for j in range(m)]
        rh = [f"rh_{j}" for j in range(m)]
        r1 = [f"r1_{j}" for j in range(m)]
        d0 = [f"d0_{j}" for j in range(m)]
        dh = [f"dh_{j}" for j in range(m)]
        d1 = [f"d1_{j}" for j in range(m)]
        nz = [f"nz_{j}" for j in range(m)]
        args = ["n", "h", "S0", "R0", "RH", "DI0", "DIH", "NZ", "OUT", "last"]
        B = [f"def _run({', '.join(args)}):"]
        I = "    "
        if ns:
            B.append(I + ", ".join(S) + (", = S0" if ns == 1 else " = S0"))
        B.append(I + "hh = 0.5*h; h6 = h/6.0")
        for j in range(m):
            B.append(I + f"R0_{j} = R0[{j}]; RH_{j} = RH[{j}]; DI0_{j} = DI0[{j}]; DIH_{j} = DIH[{j}]; NZ_{j} = NZ[{j}]")
        names = ["Y", "UF", "UB", "TG"]
        for nm in names:
            for j in range(m):
                B.append(I + f"{nm}_{j} = OUT['{nm}'][{j}]")
        if self.learn:
            for q in range(m * self.lh):
                B.append(I + f"TH_{q} = OUT['TH'][{q}]")
        if self.record_eta:
            for q in range(self.l):
                B.append(I + f"ET_{q} = OUT['ET'][{q}]")
        B.append(I + "for k in range(n):")
        J = I * 2
        for j in range(m):
            B.append(J + f"r0_{j} = R0_{j}[k]")
            if self.has_dist:
                B.append(J + f"d0_{j} = DI0_{j}[k]")
            if self.has_noise:
                B.append(J + f"nz_{j} = NZ_{j}[k]")
        L1, K1, out = self.stage(S, r0, d0, nz, "a", True)
        B += [J + ln for ln in L1]
        for j in range(m):
            B.append(J + f"Y_{j}[k] = {out['y'][j]}; UF_{j}[k] = {out['uff'][j]}; UB_{j}[k] = {out['ufb'][j]}; "
                     f"TG_{j}[k] = {out['tg'][j]}")
        if self.learn:
            th = self.part(S, "th")
            for q in range(m * self.lh):
                B.append(J + f"TH_{q}[k] = {th[q]}")
        if self.record_eta:
            for q in range(self.l):
                B.append(J + f"ET_{q}[k] = {out['eta'][q]}")
        if ct:
            B.append(J + "if last and k == n - 1:")
            B.append(J + I + "break")
            for j in range(m):
                B.append(J + f"rh_{j} = RH_{j}[k]; r1_{j} = R0_{j}[k + 1]")
                if self.has_dist:
                    B.append(J + f"dh_{j} = DIH_{j}[k]; d1_{j} = DI0_{j}[k + 1]")
            Sb = self.state_names("b")
            for i in range(ns):
                B.append(J + f"{Sb[i]} = {S[i]} + hh*{K1[i]}")
            L2, K2, _ = self.stage(Sb, rh, dh, nz, "b", False)
            B += [J + ln for ln in L2]
            Sc = self.state_names("c")
            for i in range(ns):
                B.append(J + f"{Sc[i]} = {S[i]} + hh*{K2[i]}")
            L3, K3, _ = self.stage(Sc, rh, dh, nz, "c", False)
            B += [J + ln for ln in L3]
            Sd = self.state_names("q")
            for i in range(ns):
                B.append(J + f"{Sd[i]} = {S[i]} + h*{K3[i]}")
            L4, K4, _ = self.stage(Sd, r1, d1, nz, "d", False)
            B += [J + ln for ln in L4]
            for i in range(ns):
                B.append(J + f"{S[i]} = {S[i]} + h6*({K1[i]} + 2.0*({K2[i]} + {K3[i]}) + {K4[i]})")
        else:
            th0 = self.slices["th"][0]
            for i in range(ns):
                if self.learn and i >= th0:
                    B.append(J + f"{S[i]} = {S[i]} + {K1[i]}")  # 002 eq. (23)/(51): Theta(k+1) = Theta(k) + ...
                else:
                    B.append(J + f"{S[i]} = {K1[i]}")
        B.append(I + "return [" + ", ".join(S) + "]")
        return "\n".join(B) + "\n"


def simulate_fel(plant, ff: Feedforward, *, k_fb, reference, t_final: float, dt: float, alpha,
                 theta0=None, prefilter=None, learn: bool = True, disturbance=None,
                 output_noise_std: float = 0.0, rng=None, record_eta: bool = False,
                 xi2_input: str = "u_ff", x0=None) -> FelResult:
    r"""Simulate the FEL loop on an LTI plant at a fixed step.

    Parameters
    ----------
    plant : Plant (or anything :func:`~fel_mj.lti.plant.as_plant` accepts), square m x m,
        continuous or discrete.
    ff : Feedforward  of the same time domain and m.
    k_fb : float, (m, m) array_like, or Plant  the fixed feedback K_fb (dynamic: input the
        measured error, output u_fb; same time domain).
    reference : callable t [s] -> float or (m,), or array (N,)/(N, m) sampled at dt.
    t_final : float [s]  the last sample time, a whole number of steps dt (else ConfigError);
        N = t_final/dt + 1 samples.
    dt : float [s]  the step (must equal plant.dt for a discrete plant).
    alpha : float > 0 or (l_hat, l_hat) SPD Gamma  (l_hat = l, or the constrained count with W).
    theta0 : (m, l) initial Theta (default zeros; with W, :func:`~fel_mj.lti.prefilter.default_theta`:
        F = H = 0 and d giving Q a stable denominator omega(s) beta(s), since zeros of the learned
        part can make Q unstable, e.g. 000 Fig. 4).
    prefilter : Plant or None  W: target = W r per channel, and the constrained
        parameterization of 000 Section 4 / 002 eqs. (28)-(51).
    learn : bool  False freezes Theta at theta0.
    disturbance : callable t -> (m,) or None  added to the plant input.
    output_noise_std : float >= 0  std of the Gaussian measurement noise on y as seen by the controller.
    rng : np.random.Generator | int | None  the noise source.
    record_eta : bool  keep the regressor (N, l).
    xi2_input : "u_ff" (001 footnote 3: xi_2 filters u0-hat = u_ff; the default) or "u"
        (000 eq. (12): xi_2 filters the plant input u = u_ff + u_fb).
    x0 : (n,) initial plant state (default zeros).

    Returns
    -------
    FelResult
    """
    P = as_plant(plant).require_square("FEL")
    if not isinstance(ff, Feedforward):
        raise ConfigError(f"ff must be a Feedforward, got {type(ff).__name__}")
    m = P.n_inputs
    if ff.m != m:
        raise ConfigError(f"the feedforward has m = {ff.m} channels but the plant has {m}")
    dt = check_positive(dt, "dt")
    t_final = check_positive(t_final, "t_final")
    ct = not P.is_discrete
    if ct and ff.is_discrete:
        raise ConfigError("a continuous plant needs a continuous Feedforward (dt=None)")
    if not ct:
        if not ff.is_discrete or abs(ff.dt - P.dt) > 1e-12 * P.dt:
            raise ConfigError(f"a discrete plant (dt={P.dt}) needs a Feedforward with the same dt, got {ff.dt}")
        if abs(dt - P.dt) > 1e-12 * P.dt:
            raise ConfigError(f"dt must equal the discrete plant's sample time {P.dt}, got {dt}")
    if xi2_input not in ("u_ff", "u"):
        raise ConfigError(f"xi2_input must be 'u_ff' (001) or 'u' (000 eq. (12)), got {xi2_input!r}")
    if isinstance(output_noise_std, bool) or not isinstance(output_noise_std, numbers.Real) \
            or not np.isfinite(output_noise_std) or output_noise_std < 0:
        raise ConfigError(f"output_noise_std must be a finite number >= 0, got {output_noise_std!r}")
    K = _gain_plant(k_fb, m, P.dt)
    N = check_horizon(t_final, dt)  # t_final a whole number of steps: the run ends exactly there
    t = np.arange(N) * dt

    con = None
    Wp = None
    if prefilter is not None:
        con = prefilter_constraint(prefilter, ff)
        Wp = con.W
    lh = ff.n_params if con is None else con.n_learned
    gain = check_gain(alpha, lh)
    if theta0 is None:
        # zeros; with a prefilter a stable start under the constraint (see prefilter.default_theta)
        th_hat0 = np.zeros((m, lh)) if con is None else con.reduce(default_theta(con, ff))
    else:
        th_full = ff.check_theta(theta0, "theta0")
        if con is None:
            th_hat0 = th_full
        else:
            if con.residual(th_full) > 1e-9 * max(1.0, float(np.abs(th_full).max())):
                raise ParameterError("theta0 does not satisfy the prefilter constraint d_bar = M d_hat + m "
                                     "(000 eq. (35)): build it with constraint.expand(theta_hat)")
            th_hat0 = con.reduce(th_full)
    if x0 is None:
        x0 = np.zeros(P.n_states)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if x0.size != P.n_states or not np.all(np.isfinite(x0)):
        raise ConfigError(f"x0 must be a finite ({P.n_states},) plant state")

    R0, RH = _reference(reference, t, dt, m, ct)
    has_dist = disturbance is not None
    if has_dist:
        if not callable(disturbance):
            raise ConfigError("disturbance must be a callable t -> (m,) or None")
        DI0 = _signal(disturbance, t, m, "disturbance")
        DIH = _signal(disturbance, t + 0.5 * dt, m, "disturbance") if ct else None
    has_noise = output_noise_std > 0
    gen = check_rng(rng)
    NZ = gen.standard_normal((N, m)) * output_noise_std if has_noise else None

    model = _Model(P, K, ff, con, Wp, gain, learn, th_hat0, xi2_input, has_dist, has_noise, record_eta)
    src = model.source(ct)
    ns_ = {}
    exec(compile(src, "<fel_mj.simulate_fel>", "exec"), ns_)  # noqa: S102 - generated from our own matrices
    S0 = np.zeros(model.ns)
    a, b = model.slices["x"]
    S0[a:b] = x0
    if learn:
        a, b = model.slices["th"]
        S0[a:b] = th_hat0.reshape(-1)
    # the loop runs in chunks: Python lists (fast to write from plain floats) live only per chunk,
    # the trajectories are kept in numpy arrays (8 bytes per value)
    C = _CHUNK
    OUTc = {nm: [[0.0] * C for _ in range(m)] for nm in ("Y", "UF", "UB", "TG")}
    if learn:
        OUTc["TH"] = [[0.0] * C for _ in range(m * lh)]
    if record_eta:
        OUTc["ET"] = [[0.0] * C for _ in range(ff.n_params)]
    store = {nm: np.empty((N, len(v))) for nm, v in OUTc.items()}
    none = [None] * m

    def cols(A, a, b):
        return [A[a:b, j].tolist() for j in range(m)]
    S = S0.tolist()
    run = ns_["_run"]
    for k0 in range(0, N, C):
        k1 = min(k0 + C, N)
        n = k1 - k0
        e1 = min(k1 + 1, N)
        S = run(n, dt, S, cols(R0, k0, e1), cols(RH, k0, k1) if ct else none,
                cols(DI0, k0, e1) if has_dist else none, cols(DIH, k0, k1) if has_dist and ct else none,
                cols(NZ, k0, k1) if has_noise else none, OUTc, k1 == N)
        for nm, lists in OUTc.items():
            store[nm][k0:k1] = np.array(lists, dtype=float)[:, :n].T

    y, uff, ufb, tg = store["Y"], store["UF"], store["UB"], store["TG"]
    if learn:
        th_hat = store["TH"].reshape(N, m, lh)
    else:
        th_hat = np.broadcast_to(th_hat0, (N, m, lh))
    theta = th_hat @ model.T + model.O
    eta = store["ET"] if record_eta else None
    bad = ~np.isfinite(y).all(axis=1) | ~np.isfinite(theta.reshape(N, -1)).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise PhysicsError(f"the FEL simulation diverged at t = {t[k]:.6g} s (non-finite output or Theta): "
                           "lower alpha, check the SPR condition (fel_spr_check) or the step dt")
    return FelResult(t=t, r=R0, target=tg, y=y, e=tg - y, u_ff=uff, u_fb=ufb, theta=theta, eta=eta,
                     dt=dt, discrete=not ct, constraint=con)
