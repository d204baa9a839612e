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

The loop itself is built as matrices by :func:`fel_mj.lti.loop.fel_loop` (shared with the
anti-fluctuator) and stepped by :func:`fel_mj.lti.loop.run`: a numba-compiled kernel, with the
plain numpy stepper :func:`fel_mj.lti.loop.run_reference` as its test reference.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from fel_mj.errors import ConfigError, ParameterError, PhysicsError, PlantError, ReferenceError_
from fel_mj.lti._check import check_gain, check_horizon, check_positive, check_rng, read_only
from fel_mj.lti.loop import fel_loop, run, sample_signal
from fel_mj.lti.parameterization import Feedforward
from fel_mj.lti.plant import Plant, as_plant
from fel_mj.lti.prefilter import Constraint, default_theta, prefilter_constraint

__all__ = ["FelResult", "simulate_fel", "PeriodSummary", "simulate_fel_periods"]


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
def _reference(reference, t: np.ndarray, dt: float, m: int, ct: bool):
    """(R0 (N, m) at t_k, RH (N, m) at t_k + dt/2 or None)."""
    N = t.size
    if callable(reference):
        R0 = sample_signal(reference, t, m, "reference")
        RH = sample_signal(reference, t + 0.5 * dt, m, "reference") if ct else None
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


def _learned_start(ff: Feedforward, prefilter, alpha, theta0, m: int):
    """(constraint, learned count, checked gain, initial learned Theta (m, lh)) of a run."""
    con = None if prefilter is None else prefilter_constraint(prefilter, ff)  # carries W
    lh = ff.n_params if con is None else con.n_learned
    gain = check_gain(alpha, lh)
    if theta0 is None:
        # zeros; with a prefilter a stable start under the constraint (see prefilter.default_theta)
        return con, lh, gain, (np.zeros((m, lh)) if con is None else con.reduce(default_theta(con, ff)))
    th_full = ff.check_theta(theta0, "theta0")
    if con is None:
        return con, lh, gain, th_full
    if con.residual(th_full) > 1e-9 * max(1.0, float(np.abs(th_full).max())):
        raise ParameterError("theta0 does not satisfy the prefilter constraint d_bar = M d_hat + m "
                             "(000 eq. (35)): build it with constraint.expand(theta_hat)")
    return con, lh, gain, con.reduce(th_full)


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

    con, lh, gain, th_hat0 = _learned_start(ff, prefilter, alpha, theta0, m)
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
        DI0 = sample_signal(disturbance, t, m, "disturbance")
        DIH = sample_signal(disturbance, t + 0.5 * dt, m, "disturbance") if ct else None
    has_noise = output_noise_std > 0
    gen = check_rng(rng)
    NZ = gen.standard_normal((N, m)) * output_noise_std if has_noise else None

    loop = fel_loop(P, K, ff, gain=gain, learn=learn, xi2_input=xi2_input, constraint=con)
    nw = 3 * m
    W0 = np.zeros((N, nw))
    W0[:, :m] = R0
    if has_dist:
        W0[:, m:2 * m] = DI0
    if has_noise:
        W0[:, 2 * m:] = NZ
    if ct:
        # RK4 stage inputs: the half step and the step end; the noise is held over the step
        WH = W0.copy()
        WH[:, :m] = RH
        if has_dist:
            WH[:, m:2 * m] = DIH
        W1 = W0.copy()
        W1[:-1, :2 * m] = W0[1:, :2 * m]
    else:
        WH = W1 = W0
    z = np.zeros(loop.nz)
    z[loop.states["x"]] = x0
    th = np.array(th_hat0, dtype=float).reshape(m, lh)
    S = np.empty((N, loop.ns))
    TH = np.empty((N, m, lh))
    run(loop, z, th, dt, W0, WH, W1, S, TH, 0, N, N)
    sg = loop.signals
    y, uff, ufb, tg = (S[:, sg[name]] for name in ("y", "u_ff", "u_fb", "target"))
    with np.errstate(all="ignore"):  # a divergence is reported below, once
        theta = TH @ loop_T(con, ff) + (0.0 if con is None else con.O)
    eta = S[:, sg["eta"]] if record_eta else None
    bad = ~np.isfinite(y).all(axis=1) | ~np.isfinite(theta.reshape(N, -1)).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise PhysicsError(f"the FEL simulation diverged at t = {t[k]:.6g} s (non-finite output or Theta): "
                           "lower alpha, check the SPR condition (fel_spr_check) or the step dt")
    # copies: each result owns compact arrays (not views into S)
    return FelResult(t=t, r=R0, target=tg.copy(), y=y.copy(), e=tg - y, u_ff=uff.copy(), u_fb=ufb.copy(),
                     theta=theta, eta=None if eta is None else eta.copy(), dt=dt, discrete=not ct, constraint=con)


def loop_T(con, ff) -> np.ndarray:
    """T of Theta = Theta_hat T + O (000 eq. (35)); the identity without a prefilter."""
    return np.eye(ff.n_params) if con is None else con.T


@dataclass(frozen=True, eq=False)
class PeriodSummary:
    """A long FEL run summarised per period (:func:`simulate_fel_periods`): what stays in memory.

    Attributes
    ----------
    t : (K+1,) [s]  period boundaries (0, T, 2T, ...)
    theta : (K+1, m, l)  Theta at the boundaries (the full Theta, prefilter part included)
    error_rms : (K,)  RMS of e = target - y over each period
    tracking_rms : (K,)  RMS of r - y over each period (= error_rms without a prefilter)
    target_rms : (K,)  RMS of the target over each period
    trace_t : (N',)  times [s] sampled every ``trace_every`` steps over the first ``trace_time`` s
    trace_r, trace_target, trace_y, trace_uff, trace_ufb : (N', m)  r, the target, y, u_ff, u_fb at those
        times (``trace_e`` = target - y); trace_theta : (N', m, l) Theta there; :meth:`trace_result` as a FelResult
    eta_last : (n, l) or None  the regressor over the last period (for 000 Section 3.3's M)
    z_end : (nz,)  the loop's state at the end (plant, filters, prefilter): ``z0`` of a continuation
    dt, period : float [s]
    constraint : Constraint or None
    """

    t: np.ndarray
    theta: np.ndarray
    error_rms: np.ndarray
    tracking_rms: np.ndarray
    target_rms: np.ndarray
    trace_t: np.ndarray
    trace_r: np.ndarray
    trace_target: np.ndarray
    trace_y: np.ndarray
    trace_uff: np.ndarray
    trace_ufb: np.ndarray
    trace_theta: np.ndarray
    eta_last: np.ndarray | None
    z_end: np.ndarray
    dt: float
    period: float
    constraint: Constraint | None = field(default=None, repr=False)

    @property
    def trace_e(self) -> np.ndarray:
        return self.trace_target - self.trace_y

    def trace_result(self) -> FelResult:
        """The traced stretch as a :class:`FelResult` (for logs and figures)."""
        return FelResult(t=self.trace_t.copy(), r=self.trace_r.copy(), target=self.trace_target.copy(),
                         y=self.trace_y.copy(), e=self.trace_e, u_ff=self.trace_uff.copy(),
                         u_fb=self.trace_ufb.copy(), theta=self.trace_theta.copy(), eta=None, dt=self.dt,
                         constraint=self.constraint)


def simulate_fel_periods(plant, ff: Feedforward, *, k_fb, reference, periods: int, period: float, dt: float, alpha,
                         theta0=None, prefilter=None, xi2_input: str = "u_ff", trace_time: float = 0.0,
                         trace_every: int = 1, keep_eta: bool = False, learn: bool = True, z0=None,
                         t0: float = 0.0) -> PeriodSummary:
    """The loop of :func:`simulate_fel`, run period by period for long horizons (10^4-10^5 s) in little memory.

    Same matrices and compiled kernel (:func:`fel_mj.lti.loop.fel_loop`, :func:`fel_mj.lti.loop.run`), so
    the trajectory is the one simulate_fel gives (tests/test_lti_simulate.py), but only Theta at each
    period boundary, the RMS error per period, and optionally the first ``trace_time`` seconds of e are kept.
    ``period`` [s] must be a whole number of steps ``dt``; ``reference`` a callable (evaluated per period).
    No noise or disturbance. A continuation: ``z0`` (a previous run's ``z_end``), ``theta0`` (its last
    Theta) and ``t0`` (its end time); ``learn=False`` freezes Theta.
    """
    P = as_plant(plant).require_square("FEL")
    if not isinstance(ff, Feedforward):
        raise ConfigError(f"ff must be a Feedforward, got {type(ff).__name__}")
    m = P.n_inputs
    if P.is_discrete or ff.is_discrete or ff.m != m:
        raise ConfigError("simulate_fel_periods runs a continuous-time plant with a continuous Feedforward of its size")
    if not callable(reference):
        raise ReferenceError_("reference must be a callable t -> float/(m,) for simulate_fel_periods")
    if xi2_input not in ("u_ff", "u"):
        raise ConfigError(f"xi2_input must be 'u_ff' (001) or 'u' (000 eq. (12)), got {xi2_input!r}")
    if isinstance(periods, bool) or not isinstance(periods, numbers.Integral) or periods < 1:
        raise ConfigError(f"periods must be a positive integer, got {periods!r}")
    dt = check_positive(dt, "dt")
    n_per = check_horizon(check_positive(period, "period"), dt) - 1
    K = _gain_plant(k_fb, m, None)
    con, lh, gain, th_hat0 = _learned_start(ff, prefilter, alpha, theta0, m)
    loop = fel_loop(P, K, ff, gain=gain, learn=learn, xi2_input=xi2_input, constraint=con)
    sg = loop.signals
    Tm = loop_T(con, ff)
    O = 0.0 if con is None else con.O
    z = np.zeros(loop.nz)
    if z0 is not None:
        z0 = np.asarray(z0, dtype=float).reshape(-1)
        if z0.shape != z.shape or not np.all(np.isfinite(z0)):
            raise ConfigError(f"z0 must be a finite ({loop.nz},) loop state (a previous run's z_end)")
        z[:] = z0
    th = np.array(th_hat0, dtype=float).reshape(m, lh)
    S = np.empty((n_per, loop.ns))
    TH = np.empty((n_per, m, lh))
    W0 = np.zeros((n_per, 3 * m))
    thetas = [th @ Tm + O]
    e_rms, trk_rms, tg_rms = [], [], []
    tr_t, tr_r, tr_g, tr_y, tr_uf, tr_ub, tr_th = [], [], [], [], [], [], []
    eta_last = None
    n_trace = int(round(trace_time / dt))
    for k in range(periods):
        t = t0 + (k * n_per + np.arange(n_per)) * dt
        W0[:, :m] = sample_signal(reference, t, m, "reference")
        WH = W0.copy()
        WH[:, :m] = sample_signal(reference, t + 0.5 * dt, m, "reference")
        W1 = W0.copy()
        W1[:, :m] = sample_signal(reference, t + dt, m, "reference")
        run(loop, z, th, dt, W0, WH, W1, S, TH, 0, n_per, n_per + 1)
        e = S[:, sg["target"]] - S[:, sg["y"]]
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(th))):
            raise PhysicsError(f"the FEL simulation diverged in period {k + 1} (t <= {t[-1] + dt:.6g} s): lower alpha "
                               "or the step dt")
        e_rms.append(float(np.sqrt(np.mean(e ** 2))))
        trk_rms.append(float(np.sqrt(np.mean((W0[:, :m] - S[:, sg["y"]]) ** 2))))
        tg_rms.append(float(np.sqrt(np.mean(S[:, sg["target"]] ** 2))))
        thetas.append(th @ Tm + O)
        k0 = k * n_per
        if k0 < n_trace:
            sel = np.arange(0, min(n_per, n_trace - k0), trace_every)
            tr_t.append(t[sel])
            tr_r.append(W0[sel, :m].copy())
            tr_g.append(S[sel, sg["target"]])
            tr_y.append(S[sel, sg["y"]])
            tr_uf.append(S[sel, sg["u_ff"]])
            tr_ub.append(S[sel, sg["u_fb"]])
            tr_th.append(TH[sel] @ Tm + O)
        if keep_eta and k == periods - 1:
            eta_last = S[:, sg["eta"]].copy()
    cat = (lambda v, shape: np.concatenate(v) if v else np.zeros(shape))
    return PeriodSummary(t=t0 + np.arange(periods + 1) * n_per * dt, theta=np.array(thetas),
                         error_rms=np.array(e_rms), tracking_rms=np.array(trk_rms), target_rms=np.array(tg_rms),
                         trace_t=cat(tr_t, (0,)), trace_r=cat(tr_r, (0, m)), trace_target=cat(tr_g, (0, m)),
                         trace_y=cat(tr_y, (0, m)), trace_uff=cat(tr_uf, (0, m)), trace_ufb=cat(tr_ub, (0, m)),
                         trace_theta=cat(tr_th, (0, m, ff.n_params)), eta_last=eta_last, z_end=z.copy(), dt=dt, period=n_per * dt,
                         constraint=con)
