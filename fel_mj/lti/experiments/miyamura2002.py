r"""Reproductions of Miyamura & Kimura (2002), 000 Section 5: Figs. 3 and 4, with the paper's own laws.

The pass criteria use 000's tuning laws as printed: eq. (17), :math:`\dot\theta = \alpha K_1 e\,\xi`
(Fig. 3), and eq. (36), the same with the reduced regressor of the prefilter constraint (Fig. 4),
each with a scalar alpha. 000 Section 3.3's matrix form :math:`\dot\theta = \Gamma\xi e` with
:math:`\Gamma = 10 M^{-1}` (M measured on the last period of the paper's-law run: a gain taken from
an earlier run, which the paper does not have) is kept as a labelled **second experiment**; no claim
of the paper is passed through it.

Choices the paper leaves open, stated once (the factories take them as keywords):

- d(s) = s^2 + 5 s + 5 (F of 000 eq. (9)): the polynomial of 000 eq. (44)'s denominator, the only
  one consistent with the printed constraint (47) (see :func:`miyamura2002_fig4`), used for Fig. 3 too.
- K_1 = 5 (static), checked SPR by :func:`~fel_mj.lti.spr.fel_spr_check` (000 Theorems 1, 2).
- xi_2 filters the plant input u (000 eq. (12)).
- alpha = 20, the largest round value at which the parameter convergence rate of eq. (17) has stopped
  growing with alpha (10: 9.6e-5/s, 20: 1.06e-4/s, 30: 1.09e-4/s on Fig. 3) with a margin to where RK4
  at dt = 5 ms diverges (alpha = 50).
- The reference r(t) = sin(0.3 t) + sin(t) + sin(3 t) + sin(10 t): periodic (20 pi s), persistently
  exciting for Fig. 3's 5 parameters and Fig. 4's 4. Why these frequencies: under the scalar law (17)
  the parameter error decays at a rate bounded by the weakest direction of the regressor's
  correlation M, and for d = s^2 + 5s + 5 and this plant M is badly conditioned for *every*
  sinusoidal reference: a numerical search over 3-5 sinusoids and their amplitudes finds no
  lambda_max/lambda_min below 2.1e4 (:func:`conditioning_search`; 7.5e3 over every second-order d).
  The weak direction is 0.99 c_1: over 0.5-4.5 rad/s P^{-1} = (s+3)(s+4)/(s+1)^2 is close to a
  first-order 1/(0.083 + 0.141 s), which makes c_1 nearly a combination of d_1, d_2. Within that
  bound the rate still varies tenfold between references of similar condition, which we measured by
  simulation (not predicted): sin 0.5t + sin 1.5t + sin 4.5t (M's condition 2.7e4) learns at 1e-5/s,
  this one (3.0e4) at 1.07e-4/s on Fig. 3 and 3.4e-4/s on Fig. 4, the fastest of the references tried.
- RK4 at dt = 20 pi / 12566 s (about 5 ms; a whole number of steps per period; halving it changes
  theta by < 1e-6). The paper's "before adaptation from step 0 to 50, after from 50 to 100" is drawn
  as the loop with theta(0) on [0, 50] ("before" is feedback only: u_ff = 0) and the adapted loop on
  [50, 100]: the paper's-law run continued after :data:`T_LONG` s, learning on as in 000 (frozen there,
  theta tracks ten times worse: it has not converged, and at this alpha Theta ripples within a period).
- With W, learning starts from :func:`~fel_mj.lti.prefilter.default_theta` (c = k = 0 and a stable
  denominator (s+10)(s+2.5) for Q): the constrained theta_hat = 0 would give Q the unstable denominator
  s^2 + 5s - 50.
- The paper's-law run lasts :data:`T_LONG` s (16 reference periods); the parameter error decays
  exponentially there (log-linear to R^2 > 0.999), and the time it reaches :data:`PARAM_TOL` is given from
  the measured rate. ``t_long`` runs longer; tests/test_repro_miyamura2002.py runs both figures until
  the error is below PARAM_TOL (Fig. 3: about 4e4 s, Fig. 4: 1.3e4 s) and checks the predicted time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult, envelope, lean, new_figure

__all__ = ["Miyamura2002Result", "miyamura2002_fig3", "miyamura2002_fig4", "reference_000", "parameter_rate",
           "steady_state_m", "conditioning_search"]

POLY = (1.0, 5.0, 5.0)
K1 = 5.0
ALPHA = 20.0
REF_FREQS = (0.3, 1.0, 3.0, 10.0)    # [rad/s] of reference_000, unit amplitudes
PERIOD = 20 * np.pi                  # [s] the period of reference_000
DT = PERIOD / 12566                  # [s] ~5 ms, a whole number of steps per period
T_FIG = DT * round(100.0 / DT)       # [s] the paper's figures: "step 0 to 100" (a whole number of steps)
T_LONG = 16 * PERIOD                 # [s] the paper's-law run (about 1005 s)
PARAM_TOL = 1e-2                     # the stated parameter error |theta - theta_0| / |theta_0|
GAMMA_SCALE = 10.0                   # second experiment: Gamma = GAMMA_SCALE M^-1 (000 Section 3.3)
T_GAMMA = 4 * PERIOD                 # [s] second experiment's run


def reference_000(t):
    """The persistently exciting reference of Figs. 3 and 4 [same units as y]."""
    t = np.asarray(t, dtype=float)
    return np.sin(0.3 * t) + np.sin(t) + np.sin(3 * t) + np.sin(10 * t)


def parameter_rate(t, err, t_from: float):
    """Exponential rate [1/s] of a parameter error err(t) > 0 fitted over t >= t_from: (rate, R^2).

    log err = a - rate t by least squares; R^2 of that line (1: exactly exponential).
    """
    t = np.asarray(t, float)
    y = np.log(np.asarray(err, float))
    sel = t >= t_from - 1e-9
    A = np.polyfit(t[sel], y[sel], 1)
    fit = np.polyval(A, t[sel])
    ss = np.sum((y[sel] - y[sel].mean()) ** 2)
    r2 = 1.0 - np.sum((y[sel] - fit) ** 2) / ss if ss > 0 else 1.0
    return float(-A[0]), float(r2)


def steady_state_m(freqs, amps, poly=POLY) -> np.ndarray:
    """000's regressor correlation M = mean xi xi^T for r = sum a_k sin(w_k t), Fig. 3's plant, in steady
    state at theta = theta_0 (xi_2 filters u = P^-1 r): (5, 5).

    xi = [S/d r; S/d u; r], S = [1, s], d = ``poly`` (000 eqs. (11)-(13)); a sinusoid of phasor x gives
    (1/2) Re(conj(x) x^T).
    """
    M = np.zeros((5, 5))
    for w, a in zip(freqs, amps):
        s = 1j * w
        S = np.array([1.0, s]) / np.polyval(poly, s)
        pinv = (s * s + 7 * s + 12) / (s * s + 2 * s + 1)          # 000 eq. (42) inverted
        x = a * np.concatenate([S, S * pinv, [1.0]])
        M += 0.5 * np.real(np.outer(np.conj(x), x))
    return M


def conditioning_search(n_sinusoids: int = 3, starts: int = 40, seed: int = 0, free_filter: bool = False) -> dict:
    """The smallest condition number lambda_max/lambda_min of :func:`steady_state_m` over references of
    ``n_sinusoids`` sinusoids (frequencies 0.1-50 rad/s, amplitudes 0.05-1), and, with ``free_filter``,
    over second-order filters d(s) = s^2 + f1 s + f0 as well: Nelder-Mead from ``starts`` seeded starts.

    Measured: 2.08e4 with d = s^2 + 5s + 5 (3 or 4 sinusoids), 7.47e3 over every d (3-5 sinusoids): under
    the scalar law (17) the weakest direction learns at least 1e4 times slower than the strongest.

    Returns
    -------
    dict: ``cond``, ``freqs``, ``amps``, ``poly``.
    """
    from scipy.optimize import minimize

    gen = np.random.default_rng(seed)
    nf = int(n_sinusoids)

    def unpack(x):
        k = 2 if free_filter else 0
        poly = (1.0, float(np.exp(x[0])), float(np.exp(x[1]))) if free_filter else POLY
        ws = 0.1 * 500 ** (1 / (1 + np.exp(-x[k:k + nf])))
        amps = 0.05 + 0.95 / (1 + np.exp(-x[k + nf:]))
        return poly, ws, amps

    def cost(x):
        poly, ws, amps = unpack(x)
        ev = np.linalg.eigvalsh(steady_state_m(ws, amps, poly))
        return float(np.log(ev[-1] / max(ev[0], 1e-300)))

    best = None
    with np.errstate(over="ignore"):
        for _ in range(int(starts)):
            r = minimize(cost, gen.normal(0, 1.5, 2 * nf + (2 if free_filter else 0)), method="Nelder-Mead",
                         options=dict(maxiter=8000, xatol=1e-7, fatol=1e-10))
            if best is None or r.fun < best.fun:
                best = r
    poly, ws, amps = unpack(best.x)
    return dict(cond=float(np.exp(best.fun)), freqs=ws, amps=amps / amps.max(), poly=poly)


@dataclass(frozen=True, eq=False)
class Miyamura2002Result(ExperimentResult):
    """A Fig. 3 or Fig. 4 reproduction: the runs, the claim rows, the figure.

    Attributes
    ----------
    learning : PeriodSummary  the paper's-law run (000 eq. (17) / (36)) over t_long
    learning_trace : FelResult  its first 100 s, every sample (the upper plot; the MCAP log)
    before : FelResult  the loop with theta(0), learning off (feedback only), from rest
    after : PeriodSummary  the adapted loop continued from the learning run's end (learning on)
    whitened : PeriodSummary  the second experiment (Gamma = 10 M^-1), not a pass criterion
    comparison : PeriodSummary or None  Fig. 4's fourth simulation: Fig. 3's plant, same r, K1, alpha
    theta_ideal : (1, l)  000 eq. (15) (with W, eq. (30) under the constraint)
    rates : dict  the measured rates and times
    """

    learning: object = field(default=None, repr=False)
    learning_trace: object = field(default=None, repr=False)
    before: object = field(default=None, repr=False)
    after: object = field(default=None, repr=False)
    whitened: object = field(default=None, repr=False)
    comparison: object = field(default=None, repr=False)
    theta_ideal: np.ndarray | None = field(default=None, repr=False)
    rates: dict = field(default_factory=dict, repr=False)

    def _param_error(self, run):
        th0 = self.theta_ideal.reshape(-1)
        return np.linalg.norm(run.theta[:, 0, :] - th0, axis=1) / np.linalg.norm(th0)

    def _draw(self):
        four = self.name == "miyamura2002_fig4"
        L, b, a = self.learning, self.before, self.after
        if four:
            fig, ax = new_figure(2, 2, (11, 6.5))
            a1, a2, a3, a4 = ax[0, 0], ax[0, 1], ax[1, 0], ax[1, 1]
        else:
            fig, (a1, a2, a5) = new_figure(3, 1, (8, 8))
        a1.plot(*envelope(L.trace_t, L.trace_e[:, 0], 1000), lw=0.8, label="e(t) = target - y")
        a1.set(xlabel="t [s]", ylabel="e", title="(1) learning with the paper's law " + ("(36)" if four else "(17)"))
        half = b.t <= 0.5 * T_FIG
        ah = slice(None)
        at = a.trace_t - a.trace_t[0] + 0.5 * T_FIG     # drawn on [50, 100], as the paper's lower plot
        a2.plot(*envelope(b.t[half], b.r[half, 0], 500), "k", lw=0.8, label="r")
        if four:
            a2.plot(*envelope(b.t[half], b.target[half, 0], 500), "k:", lw=0.8, label="W r")
        a2.plot(*envelope(b.t[half], b.y[half, 0], 500), "C3", lw=1.0, label="y before adaptation (feedback only)")
        if four:   # the paper's four simulations, one panel each
            a2.set(xlim=(0, 0.5 * T_FIG), title="(2) before adaptation, 0-50 s")
            a3.plot(*envelope(at, a.trace_r[ah, 0], 500), "k", lw=0.8, label="r")
            a3.plot(*envelope(at, a.trace_target[ah, 0], 500), "k:", lw=0.8, label="W r")
            a3.plot(*envelope(at, a.trace_y[ah, 0], 500), "C2", lw=1.0, label="y after adaptation")
            a3.set(xlim=(0.5 * T_FIG, T_FIG), xlabel="t [s]",
                   title=f"(3) after adaptation ({L.t[-1]:.0f} s of (36)), drawn at 50-100 s")
            c = self.comparison
            a4.semilogy(L.t[1:] / PERIOD, L.tracking_rms, "C0", label="plant (43) with W: RMS(r - y)")
            a4.semilogy(L.t[1:] / PERIOD, L.error_rms, "C0:", label="plant (43): RMS(W r - y)")
            a4.semilogy(c.t[1:] / PERIOD, c.tracking_rms, "C1", label="Fig. 3's plant (42): RMS(r - y)")
            lean(a4)
            a4.set(xlabel="reference period", ylabel="RMS per period",
                   title="(4) the same r, K1, alpha on Fig. 3's plant")
            for x in (a2, a3, a4):
                x.legend(fontsize=7, loc="upper right")
        else:
            a2.plot(*envelope(at, a.trace_r[ah, 0], 500), "k", lw=0.8)
            a2.plot(*envelope(at, a.trace_y[ah, 0], 500), "C2", lw=1.0,
                    label=f"y after adaptation ({L.t[-1]:.0f} s of eq. (17))")
            a2.axvline(0.5 * T_FIG, color="0.5", lw=0.8)
            a2.set(xlim=(0, T_FIG), xlabel="t [s]", ylabel="r, y",
                   title="before adaptation (0-50 s) / after adaptation (50-100 s)")
            a2.legend(fontsize=7, loc="upper right")
            a5.semilogy(L.t, self._param_error(L), label=f"eq. (17), alpha = {ALPHA:g}: "
                        f"{self.rates['theta_rate']:.3g}/s")
            W = self.whitened
            a5.semilogy(W.t, self._param_error(W), "--", label="second experiment: Gamma = 10 M^-1")
            a5.axhline(PARAM_TOL, color="0.6", lw=0.8)
            lean(a5)
            a5.set(xlabel="t [s]", ylabel="|theta - theta_0| / |theta_0|", title="Q -> P^-1 (Theorem 1)")
            a5.legend(fontsize=7)
        fig.suptitle(self.title, fontsize=10)
        if four:
            fig.subplots_adjust(left=0.06, right=0.985, bottom=0.08, top=0.9, hspace=0.38, wspace=0.18)
        else:
            fig.subplots_adjust(left=0.11, right=0.98, bottom=0.06, top=0.93, hspace=0.5)
        return fig


def _strictly_proper_spr_text(spr) -> str:
    """What the SPR test of a strictly proper, relative-degree-one L1 shows (000 Theorem 2).

    Re L1(jw) -> 0 as w -> inf, so there is no positive minimum: SPR means Re L1(jw) > 0 at
    every finite w, CB > 0, and lim w^2 Re L1(jw) = -CAB > 0 (Tao-Ioannou, see fel_mj.lti.spr).
    """
    L = spr.L0
    if not np.allclose(L.D, 0.0):
        return f"SPR = {spr.spr.spr}, min Re L1(jw) = {spr.spr.min_re:.3g}"
    re = {w: float(np.real(L.evalfr(np.array([1j * w])).ravel()[0])) for w in (0.0, 100.0)}
    cb = float((L.C @ L.B)[0, 0])
    lim = float(-(L.C @ L.A @ L.B)[0, 0])
    return (f"SPR = {spr.spr.spr}: L1 strictly proper (relative degree 1), Re L1(jw) > 0 at every finite w "
            f"({re[0.0]:.3g} at w = 0, {re[100.0]:.2g} at 100 rad/s, -> 0 as w -> inf: no positive minimum), "
            f"CB = {cb:.3g} > 0, lim w^2 Re L1 = -CAB = {lim:.3g} > 0")


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


@functools.lru_cache(maxsize=4)
def _paper_law_run(fig: int, alpha: float, periods: int):
    """The paper's-law run of Fig. 3 or 4 (cached: Fig. 4's fourth simulation is Fig. 3's run)."""
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.simulate import simulate_fel_periods

    P = Plant.tf([1, 2, 1], [1, 7, 12]) if fig == 3 else Plant.tf([1, 1], [1, 7, 12])
    W = None if fig == 3 else Plant.tf([10], [1, 10])
    return simulate_fel_periods(P, Feedforward(POLY), alpha=alpha, periods=periods, period=PERIOD,
                                trace_time=T_FIG, keep_eta=True, k_fb=K1, reference=reference_000, dt=DT,
                                xi2_input="u", prefilter=W)


def _runs(P, ff, W, alpha, t_long):
    """The paper's-law run, before/after, and the second experiment (Gamma from the first run's last period)."""
    from fel_mj.lti.simulate import simulate_fel, simulate_fel_periods

    periods = max(2, int(round(t_long / PERIOD)))
    kw = dict(k_fb=K1, reference=reference_000, dt=DT, xi2_input="u", prefilter=W)
    learning = _paper_law_run(3 if W is None else 4, float(alpha), periods)
    con = learning.constraint
    eta = learning.eta_last if con is None else learning.eta_last @ con.T.T
    M = eta.T @ eta / eta.shape[0]
    G = GAMMA_SCALE * np.linalg.inv(M)
    # 000 Section 3.3: dtheta/dt = Gamma xi e; the simulator's law is written in u_fb = K1 e (static K1,
    # noise-free), so Gamma xi e = (Gamma / K1) xi u_fb
    whitened = simulate_fel_periods(P, ff, alpha=0.5 * (G + G.T) / K1, periods=int(round(T_GAMMA / PERIOD)),
                                    period=PERIOD, **kw)
    th0 = learning.theta[0]
    # before adaptation = feedback only: with xi_2 <- u_ff and F = H = 0, u_ff stays exactly 0
    before = simulate_fel(P, ff, theta0=th0, xi2_input="u_ff", k_fb=K1, reference=reference_000, t_final=T_FIG,
                          dt=DT, prefilter=W, learn=False, alpha=1.0)
    # after adaptation: the adapted loop goes on from where the paper's-law run left it (000's FEL never
    # stops learning); and, for the record, the same with theta frozen there
    cont = dict(alpha=alpha, periods=1, period=PERIOD, theta0=learning.theta[-1], z0=learning.z_end,
                t0=learning.t[-1], trace_time=0.5 * T_FIG, **kw)
    after = simulate_fel_periods(P, ff, **cont)
    frozen = simulate_fel_periods(P, ff, learn=False, **cont)
    return learning, before, after, frozen, whitened, np.linalg.cond(M)


def _convergence_rows(name, law, learning, whitened, theta_ideal, cond_m, rates):
    """The e and theta rows of the paper's law, and the labelled second experiment."""
    th0 = theta_ideal.reshape(-1)
    err = np.linalg.norm(learning.theta[:, 0, :] - th0, axis=1) / np.linalg.norm(th0)
    t = learning.t
    rate, r2 = parameter_rate(t, err, 0.5 * t[-1])
    t_tol = float(t[-1] + np.log(err[-1] / PARAM_TOL) / rate) if rate > 0 and err[-1] > PARAM_TOL else \
        float(t[np.argmax(err <= PARAM_TOL)]) if np.any(err <= PARAM_TOL) else float("inf")
    e = learning.error_rms
    per_t = t[1:]
    e_rate, _ = parameter_rate(per_t, e, 0.5 * per_t[-1])
    rates.update(theta_rate=rate, theta_r2=r2, t_to_tol=t_tol, theta_end=float(err[-1]), e_rate=e_rate,
                 e_first=float(e[0]), e_last=float(e[-1]), cond_m=float(cond_m))
    rows = [ClaimRow(
        f"{name}: the error e(t) converges under the paper's law {law} (first vs last reference period)",
        "e -> 0 (upper plot)",
        f"RMS e {e[0]:.3g} -> {e[-1]:.3g} over {t[-1]:.0f} s (alpha = {ALPHA:g}), decaying at {e_rate:.2g}/s "
        f"over the second half",
        bool(e[-1] < 0.5 * e[0] and e_rate > 0 and np.all(e[1:] < e[0])))]
    rows.append(ClaimRow(
        f"{name}: with a PE reference Q(theta) -> the ideal Q (Theorem {1 if law == '(17)' else 2}), "
        f"paper's law {law}",
        "theta -> theta_0",
        f"|theta - theta_0|/|theta_0| = {err[-1]:.3g} at {t[-1]:.0f} s, exponential at {rate:.3g}/s "
        f"(R^2 {r2:.5f} over the second half): {PARAM_TOL:g} at t = {t_tol:.3g} s. Slow because the regressor's "
        f"correlation M has condition {cond_m:.2g} (no sinusoidal reference gives less than 2.1e4 with this d)",
        bool(rate > 0 and r2 > 0.999 and err[-1] < err[len(err) // 2])))
    g_err = float(np.linalg.norm(whitened.theta[-1, 0] - th0) / np.linalg.norm(th0))
    rates["gamma_end"] = g_err
    rows.append(ClaimRow(
        f"{name}, second experiment (not the paper's law): 000 Section 3.3's dtheta/dt = Gamma xi e, "
        f"Gamma = {GAMMA_SCALE:g} M^-1 with M from the first run's last period",
        "(no such run in 000)",
        f"|theta - theta_0|/|theta_0| = {g_err:.2g} after {whitened.t[-1]:.0f} s; RMS e last period "
        f"{whitened.error_rms[-1]:.2g}",
        bool(g_err < 1e-6)))
    return rows


def miyamura2002_fig3(*, alpha: float = ALPHA, t_long: float = T_LONG) -> Miyamura2002Result:
    r"""000 Fig. 3: invertible plant :math:`P(s) = (s^2+2s+1)/(s^2+7s+12)` (000 eq. (42)).

    The paper: "In Fig. 3, the upper figure shows the convergence of error signal e(t) and the lower
    one shows the comparison of tracking performances before adaptation from step 0 to step 50, with
    after adaptation from step 50 to step 100. We observe that the tracking is almost perfect."

    Claims: L0 of 000 eq. (25) is SPR for K_1 = 5; e(t) converges under eq. (17); tracking is almost
    perfect after adaptation; with a PE reference Q converges to P^{-1} (Theorem 1, theta -> theta_0 of
    000 eq. (15)): the rate of eq. (17) and the time to :data:`PARAM_TOL`. The Gamma = 10 M^-1 run
    is a labelled second experiment.
    """
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.spr import fel_spr_check

    P = Plant.tf([1, 2, 1], [1, 7, 12])
    ff = Feedforward(POLY)
    theta0 = ff.ideal_theta(P)  # 000 eq. (15): [c0, d0, k0] = [7, 2, 4, 3, 1]
    spr = fel_spr_check(P, K1, ff, xi2_input="u")
    learning, before, after, frozen, whitened, cond_m = _runs(P, ff, None, alpha, t_long)
    rates: dict = {}
    rows = [ClaimRow("Fig. 3: L0 = K1 (G + K1)^-1 (000 eq. (25)) is SPR for K1 = 5",
                     "SPR for K1 large enough (Theorem 1)",
                     f"SPR = {spr.spr.spr}, min Re L0(jw) = {spr.spr.min_re:.3g}", spr.ok)]
    conv = _convergence_rows("Fig. 3", "(17)", learning, whitened, theta0, cond_m, rates)
    h = before.window(0.5 * T_FIG, T_FIG)
    rel_before = _rms((before.r - before.y)[h]) / _rms(before.r[h])
    rel_after = _rms(after.trace_r - after.trace_y) / _rms(after.trace_r)
    rel_frozen = float(frozen.tracking_rms[0] / _rms(after.trace_r))
    rows += conv[:1]
    rows.append(ClaimRow("Fig. 3: tracking is almost perfect after adaptation (theta of eq. (17))",
                         "almost perfect (lower plot)",
                         f"RMS(r - y)/RMS(r) over 50 s: {rel_before:.3g} before (feedback only) -> {rel_after:.2g} "
                         f"after {learning.t[-1]:.0f} s of eq. (17) (learning on; with theta frozen there: "
                         f"{rel_frozen:.2g}, as theta has not converged)",
                         rel_after < 1e-2 and rel_after < 0.1 * rel_before))
    rows += conv[1:]
    return Miyamura2002Result(
        name="miyamura2002_fig3",
        title="000 Fig. 3: FEL on P = (s^2+2s+1)/(s^2+7s+12), K1 = 5, d(s) = s^2+5s+5, eq. (17)",
        rows=rows, learning=learning, learning_trace=learning.trace_result(), before=before, after=after,
        whitened=whitened, theta_ideal=theta0, rates=rates)


def miyamura2002_fig4(*, alpha: float = ALPHA, t_long: float = T_LONG) -> Miyamura2002Result:
    r"""000 Fig. 4: non-invertible :math:`P(s) = (s+1)/(s^2+7s+12)` (000 eq. (43)), W = 10/(s+10).

    The paper: "Next, in Fig. 4 we show four simulation result for a plant (43)". The four, each in the
    paper's words (and one panel each):

    1. "the feedforward controller Q is parameterized as (44)", "choosing W(s) = 10/(s+10)", "d1(t) is
       determined by (47), and d2(t) is adaptively estimated": FEL with the law (36) (Theorem 2) on
       the plant (43), e = W r - y;
    2. "before adaptation from step 0 to step 50" (Fig. 3's wording): the loop with Q at theta(0),
       learning off (feedback only);
    3. "after adaptation from step 50 to step 100": the loop with the Q learned in 1, learning off;
    4. "the FEL method gives a relatively poor tracking performance than Fig. 3 where the stable inverse
       exists": Fig. 3's plant (42) under the same r, K1 and alpha.

    The target is :math:`P^{-1}W = (10s^2+70s+120)/(s^2+11s+10)` (000 eq. (46) with
    a0 = 1, a1 = 7, a2 = 12, b1 = b2 = 1). The constraint derived in general by
    :func:`~fel_mj.lti.prefilter.prefilter_constraint` (000 eqs. (31)-(35)) for d(s) = s^2+5s+5 is
    d1 = 55 + 10 d2, **which agrees with the printed 000 eq. (47)**. 000 eq. (44) prints the
    numerator of Q as "k s^2 + (5k + c2) s + (2k + c1)": with the denominator
    "s^2 + (5 - d2) s + (5 - d1)" of the same equation, 000 eq. (10) requires 5k + c1, not 2k + c1
    (with f1 = 2 the constraint would read d1 = 52 + 10 d2, contradicting (47)): "2k" is the typo.

    Claims: L1 of 000 eq. (41) is SPR for K_1 = 5 (strictly proper: Re L1(jw) > 0 at every finite
    w, tending to 0, with the Tao-Ioannou conditions at infinity); the constraint (47); e = W r - y
    converges under (36); theta_hat -> theta_hat_w (Theorem 2): rate and time to :data:`PARAM_TOL`;
    tracking of r poorer than Fig. 3's plant under the same settings, by the amount W's lag predicts
    (y follows W r, not r: r - y = (r - W r) + (W r - y)). The Gamma = 10 M^-1 run is a labelled
    second experiment.
    """
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.prefilter import prefilter_constraint
    from fel_mj.lti.spr import fel_spr_check

    P = Plant.tf([1, 1], [1, 7, 12])
    W = Plant.tf([10], [1, 10])
    ff = Feedforward(POLY)
    con = prefilter_constraint(W, ff)
    theta_w = ff.ideal_theta(P, prefilter=W, constraint=con)  # 000 eq. (30) under (35)
    spr = fel_spr_check(P, K1, ff, prefilter=W, xi2_input="u")
    learning, before, after, frozen, whitened, cond_m = _runs(P, ff, W, alpha, t_long)
    m0, M0 = float(con.mvec[0]), float(con.M[0, 0])
    n = ff.nu
    d_traj = learning.theta[:, 0, n:2 * n]
    viol = float(np.abs(d_traj[:, 0] - (m0 + M0 * d_traj[:, 1])).max())
    rates: dict = {}
    rows = [
        ClaimRow("Fig. 4: L1 = K1 W (k_w + c_w^T (sI-F)^-1 g + K1 W)^-1 (000 eq. (41)) is SPR for K1 = 5",
                 "SPR (Theorem 2)", _strictly_proper_spr_text(spr), spr.ok),
        ClaimRow("Fig. 4: the affine constraint on d (000 eq. (47))", "d1 = 55 + 10 d2",
                 f"derived d1 = {m0:.6g} + {M0:.6g} d2; max violation along the run of (36) {viol:.1e}",
                 abs(m0 - 55) < 1e-9 and abs(M0 - 10) < 1e-9 and viol < 1e-9),
    ]
    num_w, den_w = ff.theta_to_tf(theta_w)
    rows.append(ClaimRow("Fig. 4: target P^-1 W (000 eq. (46))", "(10s^2+70s+120)/(s^2+11s+10)",
                         f"Q(theta_w) = {np.round(num_w, 6).tolist()}/{np.round(den_w, 6).tolist()}",
                         bool(np.allclose(num_w, [10, 70, 120]) and np.allclose(den_w, [1, 11, 10]))))
    rows += _convergence_rows("Fig. 4", "(36)", learning, whitened, theta_w, cond_m, rates)
    # simulation 4: Fig. 3's plant with the same r, K1, alpha (the comparison the paper draws);
    # r - y = (r - W r) + (W r - y): the first part is W's lag and attenuation, fixed by W and r alone,
    # RMS^2 = sum_k |1 - W(j w_k)|^2 / 2 over a period of r = sum_k sin(w_k t); the second is learning's
    cmp_ = _paper_law_run(3, float(alpha), learning.error_rms.size)
    Wjw = W.freqresp(np.asarray(REF_FREQS)).reshape(-1)
    lag = float(np.sqrt(np.sum(np.abs(1 - Wjw) ** 2) / 2))
    tr4, tr3, e4 = float(learning.tracking_rms[-1]), float(cmp_.tracking_rms[-1]), float(learning.error_rms[-1])
    rates["tracking"] = dict(fig4=tr4, fig3=tr3, lag=lag, learning=e4)
    rows.append(ClaimRow(
        "Fig. 4: tracking of r poorer than Fig. 3 (simulation 4: Fig. 3's plant, the same r, K1, alpha), "
        "because y follows W r",
        "relatively poor tracking",
        f"RMS(r - y) over the last reference period: {tr4:.3g} (Fig. 4) vs {tr3:.2g} (Fig. 3's plant); of it, W's "
        f"lag RMS(r - W r) = {lag:.3g} (predicted from |1 - W(jw)| at {', '.join(f'{x:g}' for x in REF_FREQS)} "
        f"rad/s), the learning error RMS(W r - y) = {e4:.2g}",
        bool(tr4 > 3 * tr3 and abs(tr4 / lag - 1) < 0.1 and e4 < 0.1 * lag)))
    return Miyamura2002Result(
        name="miyamura2002_fig4",
        title="000 Fig. 4: FEL on P = (s+1)/(s^2+7s+12) with W = 10/(s+10), K1 = 5, eq. (36): four simulations",
        rows=rows, learning=learning, learning_trace=learning.trace_result(), before=before, after=after,
        whitened=whitened, comparison=cmp_, theta_ideal=theta_w, rates=rates)
