r"""Identification by FEL of a plant the user does not know: a probe, a checked plan, the FEL runs.

001 Section IV identifies a plant from the feedforward FEL learns at one frequency at a time
(eqs. (35)-(37)). Run on a plant nobody has modelled, that algorithm needs three things 001
takes from the example: test frequencies, a filter and a learning rate that converges at each of
them. This module chooses them from a measurement, checks each frequency's convergence condition
before any FEL run, and refuses in one line what lies outside the method.

The steps of :func:`identify_unknown` (``identify_by_fel(plant, k_fb=..., mu=...)`` without
frequencies calls it):

1. **Probe** (:func:`probe_closed_loop`). The one-degree-of-freedom loop (u_ff = 0, the user's
   K_fb) is run with a multisine reference over a grid of frequencies in the band, all integer
   multiples of a base frequency whose period is a whole number of steps, until two successive base
   periods give the same response. It measures :math:`T(j\omega_k) = Y/R` (the closed-loop response
   from r to the measured y; no knowledge of K_fb is needed for it), the noise level, and whether the
   loop settles at all. A rational fit of T of order mu + (states of K_fb) gives its poles (the
   slowest closed-loop decay rate sigma_cl) and its values between the grid points.
2. **Plan** (:func:`plan_identification`). Per candidate frequency w:

   * the learned feedforward is :math:`Q_\Theta(s) = k + c/(s + \omega)`, i.e. 000/001's Q(Theta) with
     nu = 1, the filter d(s) = s + w and the xi_2 block not learned: at one frequency
     :math:`Q_\Theta(j\omega)` needs two real parameters, and this Q is stable for every Theta (the
     learned denominator of 001 eq. (6) is what made some plants diverge). The filter state starts at
     its periodic steady state, so no filter transient excites the learning;
   * the gain is 000 Section 3.3's constant matrix Gamma, here :math:`\Gamma = \lambda_0 M^{-1}` with M
     the steady-state correlation of :math:`[\xi_1; r]` (known from r and the filter alone). With the
     plant-input mismatch :math:`\delta = -\Psi\eta` and :math:`u_{fb} = T\delta`, the averaged
     learning of the complex amplitude c of :math:`\Psi\eta` is

     .. math:: \dot c = -\lambda_0\, T(j\omega)\, c,

     so the **convergence condition** at w is :math:`\operatorname{Re} T(j\omega) > 0` (000 Theorem 1's
     positive realness of :math:`L_0 = K_1 (G + K_1)^{-1}`, here at the one frequency excited; checked
     with a margin, :data:`PHASE_MARGIN`), and the rate is :math:`\lambda_0 \operatorname{Re} T(j\omega)`;
   * the **rate bound**: the learning itself is a loop, :math:`\dot c = -\lambda_0 T(j\omega + d/dt)\,c`
     in the baseband; by the small-gain theorem around its nominal part it stays stable when

     .. math:: \lambda_0 \sup_\Omega \frac{|T(j(\omega + \Omega)) - T(j\omega)|}
               {|j\Omega + \lambda_0 T(j\omega)|} \le \tfrac12 ,

     evaluated on the probe's fit of T (a lightly damped closed loop bounds lambda_0 hard); lambda_0
     is also at most :data:`RATE_PER_RAD` w;
   * where Re T(j w) fails, the plan tries K_fb scaled by :data:`K_SCALES` (the scaled loop's response
     :math:`T_\kappa = \kappa G/(1 + \kappa G)`, :math:`G = T/(1 - T)`, and its poles follow from the
     probe's T without knowing K_fb), and verifies any scaled K_fb by a probe of its own;
   * the time: the error at w decays at min(rate, sigma_cl) (a sudden sinusoid excites the closed
     loop's own transient, which FEL at w does not cancel), so the run needs
     ln(1/tol) / min(rate, sigma_cl) plus a few periods; with noise, a second phase at a tenth of the rate
     averages Theta.

   The test band is the user's, or a decade beyond the corners of the probe's model of the plant
   (P = G / K_fb, used for the design only, never in the estimate); of its valid candidates, mu + 2
   (2 mu + 2 under noise) are kept by backward elimination of the one whose removal worsens eq. (37)'s
   conditioning least (:func:`fit_sensitivity` on that model). A condition that leaves fewer
   frequencies than eq. (37) needs is refused (:class:`IdentificationRefused`, one line naming it),
   before any FEL run.
3. **FEL runs** (:func:`run_frequency`): 001 eq. (7) with the planned Gamma, stepped in chunks of one
   period; a run stops at the first period boundary where the error at w has vanished and the
   extrapolated remaining change of Q(j w) is below tol (the test of
   :func:`~fel_mj.lti.identification.detect_q_limit`), and is stopped early when its error grows
   (then retried at a quarter of the rate, :data:`MAX_RETRIES` times).
4. **Fit**: eq. (37) with N_0 unknown, equilibrated
   (:func:`~fel_mj.lti.identification.fit_left_factorization`). K_fb is never used in the estimate.

Scope: SISO, continuous time (a discrete or MIMO plant is refused in one line: give the frequencies,
the filter and alpha to :func:`~fel_mj.lti.identification.identify_by_fel` yourself).
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from fel_mj.errors import ConfigError, FelValueError
from fel_mj.lti._check import check_rng
from fel_mj.lti.identification import FelRun

__all__ = ["IdentificationRefused", "ProbeResult", "FrequencyPlan", "IdentificationPlan", "UnknownPlantRun",
           "UnknownPlantIdentification", "probe_closed_loop", "plan_identification", "run_frequency",
           "identify_unknown", "whitened_gain", "rate_bound", "fit_sensitivity", "DEFAULT_BAND", "K_SCALES", "PHASE_MARGIN",
           "RATE_PER_RAD", "MAX_RETRIES"]

#: Probe band [rad/s] when the user gives none.
DEFAULT_BAND = (0.1, 100.0)
#: Scalings of K_fb tried, in this order, where Re T(j w) fails with the user's K_fb.
K_SCALES = (1.0, 2.0, 0.5, 4.0, 0.25)
#: Re T(j w) >= PHASE_MARGIN |T(j w)|: |arg T| <= 78.5 deg (the averaged analysis needs a margin).
PHASE_MARGIN = 0.2
#: lambda_0 <= RATE_PER_RAD * w: at most ~1.3 e-folds of the mismatch per period.
RATE_PER_RAD = 0.2
#: The small-gain level of the rate bound (0.5 guarantees stability; a quarter keeps the learning well damped).
RATE_LEVEL = 0.25
#: Retries of a run stopped for divergence, each at a quarter of the rate.
MAX_RETRIES = 2
#: Grid points per octave of the probe.
PROBE_PER_OCTAVE = 3
#: Sensor noise std (estimated by the probe) above which the runs average in a second phase.
NOISE_FLOOR = 1e-5


class IdentificationRefused(FelValueError):
    """The identification cannot be done by this method: one line naming the condition that fails.

    Raised before any FEL run (input checks before any simulation at all; conditions that need
    the plant's response after the short 1DOF probe that measures it).

    Attributes
    ----------
    condition : str
        ``"input"``, ``"scope"`` (MIMO or discrete time), ``"closed_loop_unstable"``,
        ``"not_settled"``, ``"order"`` (the probe's response is not of order mu),
        ``"positive_real"`` (Re T(j w) > 0 fails at too many frequencies), ``"time"`` (the runs
        need more than the allowed time).
    """

    def __init__(self, condition: str, message: str):
        super().__init__(message)
        self.condition = condition


# --------------------------------------------------------------------------- small pieces

def _positive(x, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real) or not np.isfinite(x) or x <= 0:
        raise IdentificationRefused("input", f"{name} must be a positive finite number, got {x!r}")
    return float(x)


def _k_plant(k_fb, scale: float = 1.0):
    from fel_mj.lti.simulate import _gain_plant

    K = _gain_plant(k_fb, 1, None)
    return K if scale == 1.0 else K.scaled(scale)


def _k_response(K, w) -> np.ndarray:
    return np.asarray(K.freqresp(np.atleast_1d(np.asarray(w, float)))).reshape(-1)


def whitened_gain(w: float, amplitude: float, lambda0: float) -> np.ndarray:
    r"""Gamma = lambda_0 M^{-1} on [xi_1; r] of Q = k + c/(s + w) (000 Section 3.3's Gamma form).

    For r = a sin(w t) and xi_1 = r/(s + w) in steady state, M = mean [xi_1; r][xi_1; r]^T =
    (1/2) Re(eta_hat eta_hat^H), eta_hat = a [1/(j w + w); 1]. Then
    :math:`\hat\eta^H \Gamma \hat\eta = 4\lambda_0` and :math:`\hat\eta^T \Gamma \hat\eta = 0`, so the
    averaged mismatch obeys :math:`\dot c = -\lambda_0 T(j\omega) c` (module docstring).

    Returns
    -------
    (3, 3) ndarray  over Theta = [c, d, k] (001 eq. (6) with nu = 1); the d (xi_2) row and column are 0.
    """
    eh = amplitude * np.array([1.0 / (1j * w + w), 1.0])
    M = 0.5 * np.real(np.outer(eh, eh.conj()))
    G = np.zeros((3, 3))
    G[np.ix_([0, 2], [0, 2])] = lambda0 * np.linalg.inv(M)
    return G


def _omega_grid(w: float, poles) -> np.ndarray:
    """Offsets Omega [rad/s] for the rate bound: log-spaced both ways, denser near the poles' frequencies."""
    base = np.geomspace(1e-4 * w, 1e3 * max(w, 1.0), 1200)
    extra = []
    for p in np.atleast_1d(poles):
        wp = abs(p.imag)
        if wp > 0:
            d = max(abs(p.real), 1e-6)
            for x in (wp, -wp):
                extra.append(x - w + np.linspace(-5 * d, 5 * d, 41))
    om = np.concatenate([base, -base] + extra)
    return np.unique(om[np.abs(om) > 0])


def rate_bound(T_of, w: float, poles=(), level: float = 0.5) -> float:
    r"""The largest lambda_0 with :math:`\lambda_0 \sup_\Omega |T(j(\omega+\Omega)) - T(j\omega)| /
    |j\Omega + \lambda_0 T(j\omega)| \le` level (the small-gain bound of the module docstring).

    Parameters
    ----------
    T_of : callable w (K,) [rad/s, any sign] -> T(j w) (K,) complex
    w : float [rad/s]
    poles : the closed loop's poles (for a denser grid near resonances)
    """
    om = _omega_grid(w, poles)
    T0 = complex(T_of(np.array([w]))[0])
    dT = np.abs(T_of(w + om) - T0)

    def g(lam):
        return float(np.max(lam * dT / np.abs(1j * om + lam * T0)))

    lo, hi = 1e-9 * w, 1e3 * w
    if g(hi) <= level:
        return hi
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if g(mid) <= level else (lo, mid)
    return lo


class _RationalT:
    """T(s) = num(s)/den(s) from the probe's fit, with the scaled loops T_kappa = kappa G/(1 + kappa G)."""

    def __init__(self, num, den):
        self.num = np.asarray(num, float)
        self.den = np.asarray(den, float)

    def den_kappa(self, kappa: float) -> np.ndarray:
        # 1 + kappa G = (den - num + kappa num)/(den - num): closed-loop poles of kappa K_fb
        return np.polyadd(self.den, (kappa - 1.0) * self.num)

    def poles(self, kappa: float = 1.0) -> np.ndarray:
        return np.roots(self.den_kappa(kappa))

    def response(self, kappa: float = 1.0):
        dk = self.den_kappa(kappa)

        def T(w):
            s = 1j * np.asarray(w, float)
            return kappa * np.polyval(self.num, s) / np.polyval(dk, s)
        return T


# --------------------------------------------------------------------------- the loop, in chunks

class _Chunked:
    """The closed FEL loop of :func:`fel_mj.lti.loop.fel_loop`, stepped chunk by chunk.

    The reference is a sum of sinusoids evaluated per chunk (nothing of the horizon is allocated);
    measurement noise, seeded, is drawn per chunk and held over each step, as in simulate_fel.
    """

    def __init__(self, P, K, ff, gain, *, learn: bool, amps, freqs, phases, dt: float, noise_std: float, gen,
                 x1_0=None):
        self._build = (P, K, ff, learn)
        self.set_gain(gain)
        self.amps, self.freqs, self.phases = (np.asarray(v, float) for v in (amps, freqs, phases))
        self.dt = float(dt)
        self.noise_std = float(noise_std)
        self.gen = gen
        self.z = np.zeros(self.L.nz)
        if x1_0 is not None:
            self.z[self.L.states["x1"]] = x1_0
        self.th = np.zeros((1, self.L.lh))
        self.k = 0

    def set_gain(self, gain) -> None:
        """Another Gamma from the next step on (the state and Theta carry over)."""
        from fel_mj.lti.loop import fel_loop

        P, K, ff, learn = self._build
        self.L = fel_loop(P, K, ff, gain=gain, learn=learn, xi2_input="u_ff")
        sg = self.L.signals
        self._sl = {name: sg[name].start for name in ("y", "u_ff", "u_fb", "target")}

    def reference(self, t) -> np.ndarray:
        return np.sin(np.multiply.outer(t, self.freqs) + self.phases) @ self.amps

    def step(self, n: int):
        """Advance n steps; returns (t, r, y_measured, e_measured, u_ff, u_fb, theta) of those samples."""
        from fel_mj.lti.loop import run

        dt, k0 = self.dt, self.k
        t = (k0 + np.arange(n)) * dt
        W0 = np.zeros((n, 3))
        W0[:, 0] = self.reference(t)
        WH = W0.copy()
        WH[:, 0] = self.reference(t + 0.5 * dt)
        W1 = W0.copy()
        W1[:, 0] = self.reference(t + dt)
        if self.noise_std > 0:
            W0[:, 2] = self.gen.standard_normal(n) * self.noise_std
            WH[:, 2] = W1[:, 2] = W0[:, 2]
        S = np.empty((n, self.L.ns))
        TH = np.empty((n, 1, self.L.lh))
        run(self.L, self.z, self.th, dt, W0, WH, W1, S, TH, 0, n, n + 1)
        self.k += n
        i = self._sl
        y = S[:, i["y"]]
        y_meas = y + W0[:, 2]
        e_meas = S[:, i["target"]] - y_meas
        return t, W0[:, 0], y_meas, e_meas, S[:, i["u_ff"]], S[:, i["u_fb"]], TH[:, 0, :]


# --------------------------------------------------------------------------- 1. the probe

@dataclass(frozen=True)
class ProbeResult:
    """The 1DOF probe (:func:`probe_closed_loop`).

    Attributes
    ----------
    w : (K,) ndarray [rad/s]  the grid, integer multiples of ``w0``
    T : (K,) complex ndarray  measured closed-loop response Y/R (y as the sensor gives it)
    noise_std : float  the sensor noise std on y, from the DFT bins next to the grid's, divided by |1 - T|
    duration : float [s]  simulated time of the probe
    periods : int  base periods run
    settle_change : float  max relative change of T between the last two base periods
    fit : _RationalT  rational fit of T (order mu + states of K_fb)
    fit_error : float  max |T_fit - T| / |T| over the grid
    k_scale : float  the scaling of K_fb it was run with
    """

    w: np.ndarray
    T: np.ndarray
    noise_std: float
    duration: float
    periods: int
    settle_change: float
    fit: object = field(repr=False)
    fit_error: float = 0.0
    k_scale: float = 1.0

    @property
    def sigma_cl(self) -> float:
        """Slowest decay rate of the closed loop [1/s], from the fit's poles."""
        p = self.fit.poles(1.0)
        return float(-np.max(p.real)) if p.size else float("inf")


def _probe_grid(band, dt: float):
    lo, hi = band
    n0 = max(8, int(round(2 * np.pi / (lo * dt))))        # steps per base period (whole)
    w0 = 2 * np.pi / (n0 * dt)
    octaves = max(1.0, np.log2(hi / w0))
    mult = np.unique(np.round(np.geomspace(1, hi / w0, int(np.ceil(octaves * PROBE_PER_OCTAVE)) + 1)).astype(int))
    mult = mult[mult * w0 <= hi * (1 + 1e-9)]
    return w0, n0, mult


def probe_closed_loop(plant, k_fb, *, band, mu: int, dt: float, k_scale: float = 1.0, amplitude: float = 1.0,
                      noise_std: float = 0.0, rng=None, settle_tol: float = 1e-6, max_periods: int | None = None,
                      min_periods: int = 3, max_duration: float = 1500.0) -> ProbeResult:
    r"""Measure the 1DOF closed-loop response T(j w) = Y/R on a grid over the band (no learning).

    r is a multisine :math:`\sum_k a_k \sin(n_k \omega_0 t + \phi_k)` (Schroeder phases, equal
    amplitudes, rms ``amplitude``/sqrt 2), :math:`\omega_0` the band's low end rounded so its period
    is a whole number N_0 of steps: over each base period the n_k are exact DFT bins. Run base
    period by base period until T changes by less than ``settle_tol`` (relative, or the noise floor)
    from one to the next; T is then the mean over the last two.

    Raises
    ------
    IdentificationRefused
        ``closed_loop_unstable`` (the output grows), ``not_settled`` (no settling in ``max_periods``
        base periods), ``order`` (the response is not of order mu + the states of K_fb).
    """
    from fel_mj.lti.identification import fit_left_factorization, points_from_response
    from fel_mj.lti.parameterization import Feedforward

    gen = check_rng(rng)
    w0, n0, mult = _probe_grid(band, dt)
    if max_periods is None:   # 16 base periods, or as many as fit in max_duration
        max_periods = max(16, int(max_duration / (n0 * dt)))
    nk = mult.size
    K = _k_plant(k_fb, k_scale)
    amps = np.full(nk, amplitude / np.sqrt(nk))                                      # rms = amplitude / sqrt 2
    phases = -np.pi * np.arange(nk) * (np.arange(nk) + 1) / nk                      # Schroeder
    ff = Feedforward([1.0, 1.0])
    loop = _Chunked(plant, K, ff, 1.0, learn=False, amps=amps, freqs=mult * w0, phases=phases, dt=dt,
                    noise_std=noise_std, gen=gen)
    Ts, rms_y, noise, local = [], [], [], []
    r_rms = amplitude / np.sqrt(2.0)
    change = np.inf
    periods = 0
    # neighbours of each grid bin that are not grid bins: their power is the noise (colored by the loop)
    # at that frequency once the transient has gone
    grid = set(mult.tolist())
    noise_limited = False
    nb = [[b for b in (n - 2, n - 1, n + 1, n + 2) if 0 < b <= n0 // 2 and b not in grid] for n in mult]
    for periods in range(1, max_periods + 1):
        _t, r, y, *_ = loop.step(n0)
        if not np.all(np.isfinite(y)) or np.sqrt(np.mean(y ** 2)) > 1e6 * r_rms:
            raise IdentificationRefused(
                "closed_loop_unstable",
                f"the 1DOF loop with K_fb (x{k_scale:g}) diverged during the probe ({periods} base period(s) of "
                f"{n0 * dt:.4g} s): K_fb does not stabilize the plant, and FEL needs a stable loop (001 Section II)")
        Y, R = np.fft.rfft(y), np.fft.rfft(r)
        Ts.append(Y[mult] / R[mult])
        rms_y.append(float(np.sqrt(np.mean(y ** 2))))
        # white sensor noise of std s gives E|Y_b|^2 = N0 s^2 in every DFT bin; the bins above twice the
        # grid's top hold no reference and (after the first periods) little transient
        hf = Y[min(2 * int(mult[-1]) + 1, Y.size - 1):]
        noise.append(float(np.sqrt(np.mean(np.abs(hf) ** 2) / n0)) if hf.size else 0.0)
        local.append(np.array([np.sqrt(np.mean(np.abs(Y[b]) ** 2)) if b else 0.0 for b in nb]))
        if periods >= 2:
            change = float(np.max(np.abs(Ts[-1] - Ts[-2]) / np.abs(Ts[-1])))
            # the scatter of T_k from one period to the next, from the neighbours' power; counted only
            # when that power is stationary (noise), not decaying (the transient's leakage)
            floor = 0.0
            pooled = [float(np.mean(v ** 2)) for v in local[-3:]]
            if periods >= 3 and all(1 / 1.5 <= a / b <= 1.5 for a, b in zip(pooled[1:], pooled[:-1]) if b > 0) \
                    and min(pooled) > 0:
                lev = np.sqrt(0.5 * (local[-1] ** 2 + local[-2] ** 2))
                floor = float(np.max(6.0 * np.sqrt(2.0) * lev / (np.abs(R[mult]) * np.abs(Ts[-1]))))
            if periods >= min_periods and change <= max(settle_tol, floor):
                noise_limited = floor > settle_tol
                break
            if periods >= 4 and rms_y[-1] > 3 * rms_y[-2] > 9 * rms_y[-3]:
                raise IdentificationRefused(
                    "closed_loop_unstable",
                    f"the 1DOF loop with K_fb (x{k_scale:g}) grows during the probe (rms y x{rms_y[-1] / rms_y[-3]:.3g} "
                    "over 2 base periods): K_fb does not stabilize the plant, and FEL needs a stable loop")
    else:
        raise IdentificationRefused(
            "not_settled",
            f"the 1DOF loop with K_fb (x{k_scale:g}) did not settle in {max_periods} base periods "
            f"({max_periods * n0 * dt:.4g} s; T still changes by {change:.2g} per period): it is unstable or "
            "too lightly damped for this band; give a higher band or a K_fb with more damping")
    first = len(Ts) - 2                       # the settled periods: from the last two on
    if noise_limited:
        # under noise, average further base periods until the mean T is known to ~1e-3 (the plan's
        # design needs it: the conditioning of eq. (37) on the probe's model), within max_duration
        per_std = float(np.max(6.0 * np.sqrt(0.5 * (local[-1] ** 2 + local[-2] ** 2))
                               / (np.abs(R[mult]) * np.abs(Ts[-1])))) / 6.0
        need = int(np.ceil((per_std / 1e-3) ** 2))
        while len(Ts) - first < need and (periods + 1) * n0 * dt <= max_duration:
            _t, r, y, *_ = loop.step(n0)
            if not np.all(np.isfinite(y)):
                raise IdentificationRefused("closed_loop_unstable", "the 1DOF loop diverged during the probe")
            Y, R = np.fft.rfft(y), np.fft.rfft(r)
            Ts.append(Y[mult] / R[mult])
            local.append(np.array([np.sqrt(np.mean(np.abs(Y[b]) ** 2)) if b else 0.0 for b in nb]))
            periods += 1
    T = np.mean(Ts[first:], axis=0)
    w = mult * w0
    # the sensor noise itself: y_meas = y + n carries n through the loop's sensitivity 1 - T, so the
    # neighbours' level over |1 - T(jw)| estimates std(n) (white: E|Y_b|^2 = N0 std^2) at every grid point
    lev = np.sqrt(np.mean(np.array(local[first:]) ** 2, axis=0))
    raw = lev / np.sqrt(n0) / np.maximum(np.abs(1.0 - T), 1e-9)
    mu_T = int(mu) + K.n_states
    fit = fit_left_factorization(points_from_response(w, T), mu_T, weights="equilibrate")
    model = _RationalT(fit.num, fit.den)
    fit_err = float(np.max(np.abs(model.response(1.0)(w) - T) / np.abs(T)))
    noise_std_est = float(np.median(raw))
    # T's own precision: the scatter of the mean of the settled periods, from the neighbours' power
    floor = float(np.max(6.0 * lev / (np.abs(np.fft.rfft(r)[mult]) * np.abs(T)))) / np.sqrt(len(Ts) - first)
    # the fit of the right order matches to the precision of T (its change per period, the noise floor)
    if fit_err > max(1e-4, 30 * change, 10 * floor):
        raise IdentificationRefused(
            "order",
            f"the probe's response T(jw) is not of order mu + {K.n_states} = {mu_T} (a rational fit misses it by "
            f"{100 * fit_err:.3g} %): give the plant's order as mu")
    return ProbeResult(w=w, T=T, noise_std=noise_std_est, duration=periods * n0 * dt, periods=periods,
                       settle_change=change, fit=model, fit_error=fit_err, k_scale=float(k_scale))


# --------------------------------------------------------------------------- 2. the plan

@dataclass(frozen=True)
class FrequencyPlan:
    """One planned FEL run (a test frequency) and the checks behind it.

    Attributes
    ----------
    w : float [rad/s]
    k_scale : float  K_fb is scaled by this for the run (1: the user's)
    T : complex  the loop's T(j w) (measured, or predicted from the probe for a scaled K_fb)
    lambda0 : float [1/s]  the gain scale of :func:`whitened_gain`
    lambda_bound : float [1/s]  the rate bound (:func:`rate_bound`)
    rate : float [1/s]  predicted decay rate of the mismatch, lambda0 Re T
    sigma_cl : float [1/s]  slowest closed-loop decay rate for this K_fb
    time : float [s]  planned longest run (phases 1 and 2)
    phase1 : float [s]  planned learning phase (the rest averages under noise)
    """

    w: float
    k_scale: float
    T: complex
    lambda0: float
    lambda_bound: float
    rate: float
    sigma_cl: float
    time: float
    phase1: float


@dataclass(frozen=True)
class IdentificationPlan:
    """What :func:`plan_identification` chose and why (every number measured by the probe or derived).

    Attributes
    ----------
    mu : int
    dt : float [s]
    tol : float  relative accuracy of Q(j w) each run aims at
    band : (lo, hi) [rad/s]  the test band
    probe : ProbeResult  (with the user's K_fb)
    extra_probes : dict k_scale -> ProbeResult  (probes of scaled K_fb used by the plan)
    frequencies : tuple of FrequencyPlan
    candidates : list of dict  every candidate frequency, with the reason it was kept or dropped
    noisy : bool  noise detected by the probe: the runs average in a second phase
    plant_model : LeftFactorization  the probe's model of P (design only, never the estimate)
    kappa : float  eq. (37)'s conditioning at the chosen frequencies, on that model (:func:`fit_sensitivity`)
    predicted_error : float  the worst relative coefficient error the plan expects under the measured
        noise (0 noise-free): kappa x the error of a lock-in of the averaging phase's second half,
        3 sigma sqrt(2 dt / T) (3: the loop colours the noise; measured 1.3-2.8 on the study's plants)
    accuracy : float  the coefficient accuracy asked; the averaging phases were lengthened for it,
        within max_time
    """

    mu: int
    dt: float
    tol: float
    band: tuple
    probe: ProbeResult
    extra_probes: dict
    frequencies: tuple
    candidates: list
    noisy: bool
    plant_model: object = field(repr=False)
    kappa: float = 0.0
    predicted_error: float = 0.0
    accuracy: float = 1e-3

    @property
    def probe_time(self) -> float:
        return self.probe.duration + sum(p.duration for p in self.extra_probes.values())

    def table(self) -> str:
        """The plan as text: one line per test frequency."""
        L = [f"probe: {self.probe.w.size} frequencies over [{self.probe.w[0]:.3g}, {self.probe.w[-1]:.3g}] rad/s, "
             f"{self.probe.duration:.4g} s; sigma_cl = {self.probe.sigma_cl:.3g}/s; noise std ~ "
             f"{self.probe.noise_std:.2g}; test band [{self.band[0]:.3g}, {self.band[1]:.3g}] rad/s; eq. (37)'s "
             f"kappa {self.kappa:.3g}" + (f"; expected coefficient error under this noise {self.predicted_error:.2g} "
                                         f"(asked {self.accuracy:g})" if self.noisy else ""),
             "   w [rad/s]  K x   Re T/|T|   lambda0   bound    rate [1/s]  sigma_cl  time [s]"]
        for f in self.frequencies:
            L.append(f"  {f.w:9.4g}  {f.k_scale:4g}  {f.T.real / abs(f.T):8.3f}  {f.lambda0:8.3g}  "
                     f"{f.lambda_bound:8.3g}  {f.rate:10.3g}  {f.sigma_cl:8.3g}  {f.time:8.4g}")
        return "\n".join(L)


def _check_inputs(plant, k_fb, mu, band, dt, tol, n_extra, max_time, noise_std):
    """Every check that needs no simulation: raises IdentificationRefused before anything runs."""
    from fel_mj.errors import PlantError
    from fel_mj.lti.plant import as_plant

    try:
        P = as_plant(plant)
    except PlantError as exc:
        raise IdentificationRefused("input", f"plant: {exc}") from None
    if P.is_discrete:
        raise IdentificationRefused("scope", "the automatic plan identifies continuous-time plants; for a discrete "
                                    "one give frequencies, ff, alpha and budget to identify_by_fel")
    if not (P.n_inputs == P.n_outputs == 1):
        raise IdentificationRefused("scope", f"the automatic plan identifies SISO plants, got {P.n_outputs}x"
                                    f"{P.n_inputs}; for MIMO give frequencies, ff, alpha and budget to identify_by_fel")
    try:
        K = _k_plant(k_fb)
    except (ConfigError, FelValueError) as exc:
        raise IdentificationRefused("input", f"k_fb: {exc}") from None
    if K.is_discrete:
        raise IdentificationRefused("input", "k_fb must be continuous time like the plant")
    if isinstance(mu, bool) or not isinstance(mu, (int, np.integer)) or mu < 1:
        raise IdentificationRefused("input", f"mu must be the plant's order, a positive integer, got {mu!r}")
    dt = _positive(dt, "dt")
    tol = _positive(tol, "tol")
    if tol >= 0.1:
        raise IdentificationRefused("input", f"tol must be a small relative accuracy (< 0.1), got {tol:g}")
    max_time = _positive(max_time, "max_time")
    if n_extra is not None and (isinstance(n_extra, bool) or not isinstance(n_extra, (int, np.integer))
                                or n_extra < 0):
        raise IdentificationRefused("input", f"n_extra must be None or a non-negative integer, got {n_extra!r}")
    if isinstance(noise_std, bool) or not isinstance(noise_std, numbers.Real) or not np.isfinite(noise_std) \
            or noise_std < 0:
        raise IdentificationRefused("input", f"output_noise_std must be a finite number >= 0, got {noise_std!r}")
    user_band = band is not None
    if band is None:
        band = DEFAULT_BAND
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise IdentificationRefused("input", f"band must be (low, high) [rad/s], got {band!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo and hi >= 2 * lo):
        raise IdentificationRefused("input", f"band must be 0 < low and high >= 2 low [rad/s], got ({lo:g}, {hi:g})")
    if hi * dt > 0.2:
        raise IdentificationRefused("input", f"band's high end {hi:g} rad/s needs dt <= {0.2 / hi:.3g} s "
                                    f"(w dt <= 0.2 for RK4), got dt = {dt:g} s")
    base = 2 * np.pi / lo
    if 8 * base > max_time:
        raise IdentificationRefused("time", f"the band's low end {lo:g} rad/s needs runs of at least 8 periods "
                                    f"({8 * base:.4g} s) > max_time = {max_time:g} s: raise the band or max_time")
    return P, K, int(mu), (lo, hi), user_band, dt, tol, n_extra, max_time


def _candidate(w, T, probe_fit, K_scales, tol, max_time, noisy, avg_time):
    """The best K scaling and rate at one candidate frequency, or the reason there is none."""
    G = T / (1.0 - T)
    tries = []
    for kappa in K_scales:
        Tk = kappa * G / (1.0 + kappa * G)
        if not np.isfinite(Tk) or Tk.real < PHASE_MARGIN * abs(Tk):
            tries.append((kappa, f"Re T = {Tk.real / abs(Tk):.2f}|T| < {PHASE_MARGIN:g}|T|"))
            continue
        poles = probe_fit.poles(kappa)
        if poles.size and np.max(poles.real) >= 0:
            tries.append((kappa, "the scaled loop is predicted unstable"))
            continue
        sigma = float(-np.max(poles.real)) if poles.size else np.inf
        bound = rate_bound(probe_fit.response(kappa), w, poles, level=RATE_LEVEL)
        lam0 = min(bound, RATE_PER_RAD * w)
        rate = lam0 * Tk.real
        decay = min(rate, sigma)
        per = 2 * np.pi / w
        phase1 = per * np.ceil(max(8.0, (np.log(1.0 / tol) + np.log(10.0)) / decay / per))
        # under noise a second phase at a tenth of the rate; Theta is averaged over its second half
        total = phase1 + (per * np.ceil(max(avg_time, 20 * per, 2 * 5.0 / (0.1 * rate)) / per) if noisy else 0.0)
        if total > max_time:
            tries.append((kappa, f"needs {total:.4g} s > max_time (rate {rate:.3g}/s, sigma_cl {sigma:.3g}/s)"))
            continue
        return FrequencyPlan(w=float(w), k_scale=float(kappa), T=complex(Tk), lambda0=float(lam0),
                             lambda_bound=float(bound), rate=float(rate), sigma_cl=sigma, time=float(total),
                             phase1=float(phase1)), tries
    return None, tries


def fit_sensitivity(num, den, w) -> float:
    r"""The worst relative coefficient error of eq. (37)'s fit per unit relative error of each xi_i (rms over i).

    For a SISO plant N/D (N_0 estimated) and frequencies w, the equilibrated fit of
    :func:`~fel_mj.lti.identification.fit_left_factorization` solves A x = b; a relative error
    epsilon_i of xi_i = 1/P(j w_i) changes the residual of frequency i by N(j w_i) xi_i epsilon_i, so
    to first order dx = -A^+ E epsilon. Returned: max_j sqrt(sum_i |dx_j / d epsilon_i|^2) / |x_j| over
    the coefficients not ~0 (the conditioning the plan minimizes when it picks frequencies).
    """
    num = np.asarray(num, float)
    den = np.asarray(den, float)
    mu = den.size - 1
    num = np.concatenate([np.zeros(den.size - num.size), num]) / den[0]
    den = den / den[0]
    w = np.asarray(w, float)
    wc = float(np.exp(np.mean(np.log(w))))
    s = 1j * w
    xi = np.polyval(den, s) / np.polyval(num, s)
    pw = s[:, None] ** np.arange(mu, -1, -1)[None, :]                       # s^mu .. s^0
    cs = np.r_[wc ** np.arange(mu, -1, -1), wc ** np.arange(mu - 1, -1, -1)]
    A = np.hstack([pw * xi[:, None], -pw[:, 1:]]) / cs                       # [N0..Nmu, D1..Dmu], scaled
    b = pw[:, 0]
    row = np.sqrt(np.sum(np.abs(A) ** 2, axis=1) + np.abs(b) ** 2)
    A, b = A / row[:, None], b / row
    Ar = np.vstack([A.real, A.imag])
    x = np.r_[num, den[1:]] * cs
    Nxi = (pw @ num) * xi / row                                              # residual change per epsilon_i
    K = w.size
    E = np.zeros((2 * K, 2 * K))
    E[np.arange(K), np.arange(K)] = Nxi.real                                 # epsilon real part
    E[K + np.arange(K), np.arange(K)] = Nxi.imag
    E[np.arange(K), K + np.arange(K)] = -Nxi.imag                            # epsilon imaginary part
    E[K + np.arange(K), K + np.arange(K)] = Nxi.real
    J = np.linalg.pinv(Ar) @ E
    sizes = np.abs(x)
    keep = sizes > 1e-6 * sizes.max()
    return float(np.max(np.sqrt(np.sum(J[keep] ** 2, axis=1)) / sizes[keep]))


def _select(plans, n: int, pmodel) -> list:
    """n of the valid plans: backward elimination of the frequency whose removal worsens eq. (37)'s
    conditioning (:func:`fit_sensitivity` on the probe's model of P) the least; ties: the longer run goes."""
    cur = list(plans)
    num, den = pmodel.num, pmodel.den
    while len(cur) > n:
        best = None
        for i in range(len(cur)):
            rest = cur[:i] + cur[i + 1:]
            k = fit_sensitivity(num, den, [p.w for p in rest])
            key = (k, -cur[i].time)
            if best is None or key < best[0]:
                best = (key, i)
        cur.pop(best[1])
    return sorted(cur, key=lambda p: p.w)


def plan_identification(plant, *, k_fb, mu: int, band=None, dt: float = 1e-3, tol: float = 1e-9, n_extra=None,
                        max_time: float = 3000.0, output_noise_std: float = 0.0, rng=None,
                        avg_time: float = 600.0, accuracy: float = 1e-3) -> IdentificationPlan:
    r"""Choose and check the experiment for an unknown SISO plant: probe, frequencies, K_fb scalings, rates.

    Parameters
    ----------
    plant : Plant  (simulated here; the plan reads nothing of it but the probe's measurements)
    k_fb : float or Plant  the user's stabilizing feedback
    mu : int  the plant's order (001 (A2): an upper bound of the order is known)
    band : (lo, hi) [rad/s] or None  where to test; None: probe :data:`DEFAULT_BAND` and test where the
        probe's model of the plant has its corners (a decade each side, inside the probe band)
    dt : float [s]  simulation step
    tol : float  relative accuracy of each learned Q(j w) (noise-free)
    n_extra : int or None  frequencies beyond the mu + 1 eq. (37) needs with N_0 unknown (least squares);
        None: 1 noise-free, mu + 1 when the probe finds sensor noise (twice the data, better conditioned)
    max_time : float [s]  longest allowed run per frequency
    output_noise_std : float  sensor noise std on y (the probe detects it as well)
    rng : Generator | int | None  seed of the noise
    avg_time : float [s]  the averaging phase under noise (at least; 20 periods at the least)
    accuracy : float  under noise, the relative coefficient accuracy the averaging phases are lengthened
        for (within max_time): T = 4 dt (3 sigma kappa / accuracy)^2; the plan states what it expects

    Raises
    ------
    IdentificationRefused
        Before any FEL run: bad input or scope (before any simulation), or a condition the probe
        shows the method cannot meet (closed loop unstable or unsettled, Re T(jw) > 0 at too few
        frequencies even with K_fb scaled, runs longer than max_time).
    """
    from fel_mj.lti.identification import fit_left_factorization, points_from_response

    P, K, mu, band, user_band, dt, tol, n_extra, max_time = _check_inputs(
        plant, k_fb, mu, band, dt, tol, n_extra, max_time, output_noise_std)
    accuracy = _positive(accuracy, "accuracy")
    gen = check_rng(rng)
    probe = probe_closed_loop(P, K, band=band, mu=mu, dt=dt, noise_std=output_noise_std, rng=gen)
    noisy = probe.noise_std > NOISE_FLOOR
    # the probe's model of the plant, P = G / K, G = T / (1 - T): for choosing the band only
    Pk = probe.T / ((1.0 - probe.T) * _k_response(K, probe.w))
    pmodel = fit_left_factorization(points_from_response(probe.w, Pk), mu, weights="equilibrate")
    if user_band:
        test_band = band
    else:
        corners = np.abs(np.r_[np.roots(pmodel.num), np.roots(pmodel.den)])
        corners = corners[(corners > 0) & np.isfinite(corners)]
        if corners.size:
            test_band = (max(band[0], corners.min() / 10), min(band[1], corners.max() * 10))
        else:
            test_band = band
        if test_band[1] < 2 * test_band[0]:
            mid = math.sqrt(test_band[0] * test_band[1])
            test_band = (max(band[0], mid / 2), min(band[1], 2 * mid))
    need = mu + 1 + ((mu + 1 if noisy else 1) if n_extra is None else n_extra)
    cands, plans = [], []
    for wk, Tk in zip(probe.w, probe.T):
        if not (test_band[0] * (1 - 1e-9) <= wk <= test_band[1] * (1 + 1e-9)):
            continue
        fp, tries = _candidate(wk, Tk, probe.fit, K_SCALES, tol, max_time, noisy, avg_time)
        cands.append(dict(w=float(wk), T=complex(Tk), kept=fp is not None, tries=tries, plan=fp))
        if fp is not None:
            plans.append(fp)
    if len(plans) < need:
        reasons = {}
        for c in cands:
            if not c["kept"]:
                why = c["tries"][0][1] if c["tries"] else "?"
                key = "time" if "max_time" in why else "positive_real"
                reasons.setdefault(key, []).append(c["w"])
        key = "time" if reasons.get("time") and len(reasons.get("time")) >= len(reasons.get("positive_real", [])) \
            else "positive_real"
        what = ("Re T(jw) > 0 (000 Theorem 1's condition at the test frequency), with K_fb scaled by "
                + ", ".join(f"{k:g}" for k in K_SCALES)) if key == "positive_real" else \
            f"the run time within max_time = {max_time:g} s"
        raise IdentificationRefused(
            key, f"only {len(plans)} of {len(cands)} probed frequencies in [{test_band[0]:.3g}, {test_band[1]:.3g}] "
                 f"rad/s meet {what}; eq. (37) needs {mu + 1} (mu + 1, N_0 unknown): give another band"
                 + (" or a longer max_time" if key == "time" else " or another K_fb"))
    chosen = _select(plans, need, pmodel)
    kappa = fit_sensitivity(pmodel.num, pmodel.den, [p.w for p in chosen])
    predicted = 0.0
    if noisy:
        sig = 3.0 * probe.noise_std
        t_need = 4.0 * dt * (sig * kappa / accuracy) ** 2          # the second half's lock-in meets it
        longer = []
        for p in chosen:
            per = 2 * np.pi / p.w
            avg = p.time - p.phase1
            avg = max(avg, min(per * np.ceil(t_need / per), per * np.floor((max_time - p.phase1) / per)))
            longer.append(FrequencyPlan(**{**p.__dict__, "time": float(p.phase1 + avg)}))
            predicted = max(predicted, kappa * sig * np.sqrt(2 * dt / (0.5 * avg)))
        chosen = longer
    extra = {}
    for kappa in sorted({p.k_scale for p in chosen} - {1.0}):
        # a scaled K_fb is verified by a probe of its own before any FEL run with it
        pr = probe_closed_loop(P, K, band=band, mu=mu, dt=dt, k_scale=kappa, noise_std=output_noise_std, rng=gen)
        extra[kappa] = pr
    verified = []
    for p in chosen:
        if p.k_scale != 1.0:
            pr = extra[p.k_scale]
            Tm = complex(pr.T[np.argmin(np.abs(pr.w - p.w))])
            if Tm.real < PHASE_MARGIN * abs(Tm):
                raise IdentificationRefused(
                    "positive_real", f"at w = {p.w:.4g} rad/s K_fb x{p.k_scale:g} was predicted to meet Re T > 0 but "
                                     f"its probe measures Re T = {Tm.real / abs(Tm):.2f}|T|: give another K_fb")
            p = FrequencyPlan(**{**p.__dict__, "T": Tm})
        verified.append(p)
    return IdentificationPlan(mu=mu, dt=dt, tol=tol, band=tuple(float(b) for b in test_band), probe=probe,
                              extra_probes=extra, frequencies=tuple(verified), candidates=cands, noisy=noisy,
                              plant_model=pmodel, kappa=float(kappa), predicted_error=float(predicted),
                              accuracy=float(accuracy))


# --------------------------------------------------------------------------- 3. the runs

@dataclass(frozen=True)
class UnknownPlantRun(FelRun):
    """One planned FEL run, as run: a :class:`~fel_mj.lti.identification.FelRun` with its plan and attempts.

    Attributes (beyond FelRun's)
    ----------------------------
    plan : FrequencyPlan
    attempts : tuple of (lambda0, outcome, t_used)  every attempt: "converged", "budget", "diverged at t = ..."
    theta : (1, 3) ndarray  [c, d, k] of Q = k + c/(s + w) (d = 0, not learned)
    result : FelResult  decimated trajectories of the last attempt (for figures)
    """

    plan: object = None
    attempts: tuple = ()

    @property
    def time_used(self) -> float:
        """Simulated time of every attempt [s]."""
        return float(sum(a[2] for a in self.attempts))


def _phasor_1(x, t, w):
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    c, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return complex(c[0] + 1j * c[1])


def run_frequency(plant, k_fb, fp: FrequencyPlan, *, dt: float, tol: float, noisy: bool, noise_std: float = 0.0,
                  rng=None, amplitude: float = 1.0, max_time: float | None = None, lambda0: float | None = None,
                  record: int = 4000):
    """One FEL run of the plan (001 eq. (7), Gamma of :func:`whitened_gain`), period by period.

    Returns
    -------
    (outcome, t_used, theta, xi, FelResult) with outcome "converged", "budget" or "diverged at t = ... s".
    """
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.simulate import FelResult

    gen = check_rng(rng)
    w = fp.w
    lam0 = fp.lambda0 if lambda0 is None else float(lambda0)
    K = _k_plant(k_fb, fp.k_scale)
    ff = Feedforward([1.0, w])
    H = 1.0 / (1j * w + w)
    gain = whitened_gain(w, amplitude, lam0)
    loop = _Chunked(plant, K, ff, gain, learn=True, amps=[amplitude], freqs=[w], phases=[0.0], dt=dt,
                    noise_std=noise_std, gen=gen, x1_0=amplitude * H.imag)   # xi_1 at its periodic steady state
    per = 2 * np.pi / w
    t_max = fp.time if max_time is None else float(max_time)
    n_per = int(np.floor(t_max / per + 1e-9))
    every = max(1, int(np.ceil(t_max / dt / record)))
    rec = {k: [] for k in ("t", "r", "y", "e", "uff", "ufb", "th")}
    qs, deltas, amp_e = [], [np.inf], []
    outcome, theta_out = "budget", None
    phase2_start, th_sum, th_n = None, np.zeros(3), 0
    q_of = (lambda th: th[2] + th[0] * H)                                  # Q(jw) = k + c/(jw + w)
    kb_prev = 0
    for j in range(1, n_per + 1):
        kb = int(round(j * per / dt))
        t, r, y, e, uff, ufb, th = loop.step(kb - kb_prev)
        kb_prev = kb
        sl = slice(None, None, every)
        for key, v in (("t", t), ("r", r), ("y", y), ("e", e), ("uff", uff), ("ufb", ufb), ("th", th)):
            rec[key].append(v[sl])
        th_end = loop.th[0].copy()
        if not (np.all(np.isfinite(th_end)) and np.all(np.isfinite(e))):
            outcome = f"diverged at t = {t[-1]:.4g} s"
            break
        E = abs(_phasor_1(e, t, w))
        amp_e.append(E)
        # early stop of a diverging run: the error at w grows well past where it started
        if j >= 3 and E > 3 * max(amp_e[:2]) and E > amp_e[-2] > amp_e[-3]:
            outcome = f"diverged at t = {t[-1]:.4g} s"
            break
        q = complex(q_of(th_end))
        qs.append(q)
        if len(qs) > 1:
            deltas.append(abs(qs[-1] - qs[-2]))
        t_now = kb * dt
        if not noisy:
            d = deltas[-1]
            if len(qs) >= 4 and E <= tol * amplitude:
                if d <= 1e-2 * tol * abs(q):
                    outcome = "converged"
                    theta_out = th_end
                    break
                rho = max(d / deltas[-2], deltas[-2] / deltas[-3]) if deltas[-2] > 0 and deltas[-3] > 0 else 1.0
                if rho < 1 and d * rho / (1 - rho) <= tol * abs(q):      # the geometric tail (detect_q_limit)
                    outcome = "converged"
                    theta_out = th_end
                    break
        else:
            if phase2_start is None and t_now >= fp.phase1 - 1e-9:
                phase2_start = t_now
                # second phase: a tenth of the rate, Theta averaged over its second half
                loop.set_gain(0.1 * gain)
            if phase2_start is not None and t_now - phase2_start >= 0.5 * (t_max - fp.phase1) - 1e-9:
                th_sum += th_end
                th_n += 1
    t_used = kb_prev * dt
    if theta_out is None:
        theta_out = th_sum / th_n if (noisy and th_n) else loop.th[0].copy()
        if noisy and th_n and outcome == "budget":
            outcome = "converged"
    cat = {k: np.concatenate(v) if v else np.zeros((0,) if k != "th" else (0, 3)) for k, v in rec.items()}
    col = (lambda a: a.reshape(-1, 1))
    res = FelResult(t=cat["t"], r=col(cat["r"]), target=col(cat["r"]), y=col(cat["y"]), e=col(cat["e"]),
                    u_ff=col(cat["uff"]), u_fb=col(cat["ufb"]), theta=cat["th"].reshape(-1, 1, 3), eta=None, dt=dt)
    xi = np.array([q_of(theta_out) * amplitude]) if np.all(np.isfinite(theta_out)) else np.array([np.nan])
    return outcome, t_used, theta_out.reshape(1, 3), xi, res


# --------------------------------------------------------------------------- 4. all together

@dataclass(frozen=True)
class UnknownPlantIdentification:
    """Outcome of :func:`identify_unknown`.

    Attributes
    ----------
    estimate : LeftFactorization  eq. (37) over the runs' xi (N_0 estimated)
    runs : tuple of UnknownPlantRun
    points : tuple of FrequencyPoint
    plan : IdentificationPlan
    cpu_time : float [s]  process time of the whole identification (probe, plan, runs, fit)
    """

    estimate: object
    runs: tuple
    points: tuple
    plan: IdentificationPlan
    cpu_time: float = 0.0

    @property
    def experiment_time(self) -> float:
        """Simulated experiment time [s]: the probes and every run attempt."""
        return float(self.plan.probe_time + sum(r.time_used for r in self.runs))

    @property
    def time_used(self) -> float:
        """Sum of the runs' times [s] (as :attr:`FelIdentification.time_used`)."""
        return float(sum(r.t_converged for r in self.runs))


def identify_unknown(plant, *, k_fb, mu: int, band=None, dt: float = 1e-3, tol: float = 1e-9, n_extra=None,
                     max_time: float = 3000.0, output_noise_std: float = 0.0, rng=None,
                     amplitude: float = 1.0, avg_time: float = 600.0,
                     accuracy: float = 1e-3) -> UnknownPlantIdentification:
    """Identify an unknown SISO plant by FEL: the probe and plan of :func:`plan_identification`, then the runs.

    Parameters as :func:`plan_identification`; ``amplitude`` is that of each test sinusoid.

    Raises
    ------
    IdentificationRefused  (from the plan, before any FEL run)
    fel_mj.errors.PhysicsError  if a frequency still diverges after :data:`MAX_RETRIES` retries
    """
    from fel_mj.errors import PhysicsError
    from fel_mj.lti.identification import FrequencyPoint, fit_left_factorization

    c0 = time.process_time()
    gen = check_rng(rng)
    plan = plan_identification(plant, k_fb=k_fb, mu=mu, band=band, dt=dt, tol=tol, n_extra=n_extra,
                               max_time=max_time, output_noise_std=output_noise_std, rng=gen,
                               avg_time=avg_time, accuracy=accuracy)
    runs, points = [], []
    for fp in plan.frequencies:
        lam0, attempts = fp.lambda0, []
        for attempt in range(MAX_RETRIES + 1):
            outcome, t_used, theta, xi, res = run_frequency(plant, k_fb, fp, dt=plan.dt, tol=plan.tol,
                                                            noisy=plan.noisy, noise_std=output_noise_std, rng=gen,
                                                            amplitude=amplitude, lambda0=lam0,
                                                            max_time=fp.time if plan.noisy else
                                                            min(2.0 * fp.time, max_time))
            attempts.append((lam0, outcome, t_used))
            if not outcome.startswith("diverged"):
                break
            lam0 *= 0.25
        else:
            raise PhysicsError(f"FEL at w = {fp.w:.4g} rad/s diverged {MAX_RETRIES + 1} times (last lambda0 "
                               f"{lam0 * 4:.3g}): the plan's checks did not hold on this plant")
        runs.append(UnknownPlantRun(w=fp.w, gamma=np.array([amplitude]), converged=outcome == "converged",
                                    t_converged=t_used, theta=theta, xi=xi, result=res, plan=fp,
                                    attempts=tuple(attempts)))
        points.append(FrequencyPoint(fp.w, xi.reshape(1, 1), np.array([[amplitude]])))
    est = fit_left_factorization(points, plan.mu, weights="equilibrate")    # 001 eq. (37), step 6
    return UnknownPlantIdentification(estimate=est, runs=tuple(runs), points=tuple(points), plan=plan,
                                      cpu_time=time.process_time() - c0)
