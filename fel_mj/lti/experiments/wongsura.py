"""Reproductions of 002 Figs. 5-8: discrete-time FEL, its prefilter, and the anti-fluctuator.

S. Wongsura, W. Kongprawechnon, "Robust Discrete-Time Feedback Error Learning".

002 prints neither the sample time, the reference, the gains nor the disturbance. The
choices here, common to all four figures (stated in every result's ``settings``):

* sample time T = 0.05 s over the paper's 10 s (201 samples);
* reference r(t) = sin(2 pi 0.5 t) + 0.5 sin(2 pi 6 t): two sinusoids, persistently exciting
  for the l = 3 parameters of n = 1 (assumption (A4)); the second at 1.9 rad/sample reaches
  the band where P(z)'s pole at z = -0.3 matters;
* filter d(z) = z - 0.5 (F = 0.5, g = 1, 002 eq. (13) with n = 1);
* feedback K_1 = 0.5: the 1DOF loop of P = 1/(z+0.3) has its pole at -(0.3 + K_1), so
  K_1 < 0.7 is needed there; the same K_1 everywhere ("each simulation has the same input
  and the same constant");
* adaptation gain alpha = 0.2 in Theta(k+1) = Theta(k) + alpha u_fb(k) eta(k)^T, which is
  002 eq. (23) with u_fb = K_1 e and 002's own gain alpha_002 = alpha K_1^2 = 0.05
  (:mod:`fel_mj.lti.laws`); inside the step bound of 002 Theorem 2 that
  :func:`fel_mj.lti.spr.fel_spr_check` computes;
* the split at 5.7 s between "before" and "after adaptation" is the paper's (Figs. 5-6);
* Theorems 3-4 (K2 -> P^-1, P^-1 W) are asymptotic: Figs. 5-6 also run 2000 s (40 000
  samples, a fraction of a second). For P = (z+0.2)/(z+0.3) the inverse has its pole (-0.2)
  and zero (-0.3) close together; moving both together barely changes Q, so that direction
  of Theta is weakly excited by any reference and converges over ~10^4 samples although the
  tracking error is small after ~100;
* Fig. 5's input carries two short pulses between 7 and 8 s ("the pulses in the error between 7
  seconds and 8 seconds can be considered as the unusual performance of the input", 002 Fig. 5):
  r + 1.5 on [7.2, 7.3) s and r - 1.5 on [7.6, 7.7) s (two samples each); the before/after comparison
  is made with and without that second. The pulses take alpha max |eta|^2 past 002 Theorem 2's
  step bound, a sufficient condition: the SPR row checks it on the rest of the input;
* disturbance (Figs. 7-8): seeded white Gaussian noise of std 1.0 at the plant input, from 5 s on,
  after a clean learning phase; the AF acts from the same instant. 002 prints no size; "the fluctuated
  disturbance perturbs the input to the extent that the input is indistinguishable" (Fig. 7; "the
  input" is r(k), 002's name for the reference) is met from about this size on: the disturbance's part
  of y is 0.8-1.0 times r in rms over seeds 0-7, and r explains at most 60 % of y's variance. Twice as
  large and the learning loop without AF diverges for some seeds ("DTFEL alone is very sensitive to
  the system disturbance and it may cause the system to be unstable", 002's abstract). The figure
  shows seed 0; the claim rows give the spread over seeds 0-7 (``N_SEEDS``);
* xi_2 filters the plant input u in every figure, as 002 eq. (16) writes. With the prefilter (Fig. 6)
  002's own error system L1 (eq. (66)) is strictly proper for every K_1, so never SPR (Theorem 4's
  premise fails), and at K_1 = 0.5 it is even unstable: the loop with Theta frozen off Theta_w
  diverges. The learning loop converges all the same, from every start tried, at K_1 = 0.5 and 0.3
  (tests/test_repro_wongsura.py);
* the anti-fluctuator's raised gain beta acts on the inverse path only (A = U - beta P^-1 Y),
  as 002's closing remark says (see :mod:`fel_mj.lti.anti_fluctuator`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult

__all__ = ["WongsuraResult", "wongsura_fig5", "wongsura_fig6", "wongsura_fig7", "wongsura_fig8"]

DT = 0.05                   # [s]
T_FINAL = 10.0              # [s]
T_SPLIT = 5.7               # [s] "before adaptation ... to about 5.7 seconds" (002 Figs. 5-6)
K1 = 0.5
ALPHA = 0.2
FILTER_POLY = (1.0, -0.5)   # d(z) = z - 0.5
FREQS_HZ = (0.5, 6.0)
AMPS = (1.0, 0.5)
D_STD = 1.0                 # disturbance std (Figs. 7-8): "the input is indistinguishable" (module docstring)
T_DIST = 5.0                # [s] disturbance and AF start
T_LONG = 2000.0             # [s] horizon of the parameter-convergence check (Theorems 3-4 are asymptotic)
XI2 = "u"                   # 002 eq. (16): xi_2(k+1) = F xi_2(k) + g u(k), every figure
PULSES = ((7.2, 7.3, 1.5), (7.6, 7.7, -1.5))   # [s], [s], height: Fig. 5's "unusual performance of the input"
N_SEEDS = 8                 # disturbance seeds for the spread of Figs. 7-8


def reference(t):
    """r(t) [-] of every 002 reproduction here."""
    return sum(a * np.sin(2 * np.pi * f * t) for a, f in zip(AMPS, FREQS_HZ))


def reference_fig5(t):
    """Fig. 5's r(t): :func:`reference` with the two pulses of :data:`PULSES` between 7 and 8 s."""
    t = np.asarray(t, dtype=float)
    r = reference(t)
    for t0, t1, h in PULSES:
        r = r + h * ((t >= t0 - 1e-9) & (t < t1 - 1e-9))
    return r


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


@dataclass(frozen=True, eq=False)
class WongsuraResult(ExperimentResult):
    """Outcome of one 002 reproduction (``name``, ``title``, ``rows``, ``plot(path)``).

    Attributes
    ----------
    runs : dict of str -> FelResult or AfResult
        The simulations behind the figure, by role ("fel", "clean", "disturbed", ...).
    settings : dict
        The resolved choices.
    """

    runs: dict = field(default_factory=dict, repr=False)
    settings: dict = field(default_factory=dict, repr=False)
    figure: str = ""

    def _draw(self):
        from fel_mj.lti.experiments._result import new_figure

        fig, ax = new_figure(2, 1, (9, 6.5), sharex=True)
        if "fel" in self.runs:
            res = self.runs["fel"]
            target = np.asarray(res.target)[:, 0]
            ax[0].plot(res.t, target, "k-", lw=1, label="target W r" if self.figure == "6" else "r")
            ax[0].plot(res.t, np.asarray(res.y)[:, 0], "r--", lw=1, label="y")
            ax[1].plot(res.t, np.asarray(res.e)[:, 0], "b-", lw=0.8, label="e")
            for a in ax:
                a.axvline(T_SPLIT, color="gray", lw=0.6, ls=":")
            ax[0].set(ylabel="[-]", title=f"002 Fig. {self.figure}: before / after adaptation (split {T_SPLIT} s)")
        else:
            key = "af_disturbed" if self.figure == "8" else "disturbed"
            res = self.runs[key]
            ax[0].plot(res.t, res.r[:, 0], "k-", lw=1, label="r")
            ax[0].plot(res.t, res.y[:, 0], "r--", lw=1, label="y (disturbed)")
            ax[0].plot(res.t, res.d[:, 0], color="0.7", lw=0.6, label="d (plant input)")
            ax[1].plot(res.t, res.e[:, 0], "b-", lw=0.8, label="e, " + ("with AF" if self.figure == "8" else "no AF"))
            if self.figure == "8":
                other = self.runs["disturbed"]
                ax[1].plot(other.t, other.e[:, 0], color="0.6", lw=0.6, label="e, no AF (Fig. 7)")
            for a in ax:
                a.axvline(T_DIST, color="gray", lw=0.6, ls=":")
            ax[0].set(ylabel="[-]", title=f"002 Fig. {self.figure}: "
                      + ("robust DTFEL (anti-fluctuator)" if self.figure == "8" else "DTFEL")
                      + f" with a disturbance from {T_DIST:g} s")
        ax[1].set(xlabel="t [s]", ylabel="e [-]")
        ax[0].legend(fontsize=8, loc="upper right")
        ax[1].legend(fontsize=8, loc="upper right")
        fig.suptitle(self.title, fontsize=10)
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.9, hspace=0.15)
        return fig


def _setup():
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant

    ff = Feedforward(FILTER_POLY, dt=DT)
    return Plant, ff


def _settings(**extra) -> dict:
    s = dict(dt=DT, t_final=T_FINAL, k1=K1, alpha=ALPHA, filter_poly=FILTER_POLY, ref_freqs_hz=FREQS_HZ,
             ref_amps=AMPS, t_split=T_SPLIT, xi2_input=XI2)
    s.update(extra)
    return s


def _tracking_rows(res, long_res, ff, plant, prefilter, target_name: str, spr, pulses: bool = False):
    t = res.t
    e = np.asarray(res.e)[:, 0]
    calm = ~((t >= 7.0 - 1e-9) & (t < 8.0 - 1e-9)) if pulses else np.ones(t.size, bool)
    before, after = _rms(e[t < T_SPLIT]), _rms(e[(t >= T_SPLIT) & calm])
    after_all = _rms(e[t >= T_SPLIT])
    rows = [ClaimRow(
        claim="tracking after adaptation much better than before",
        paper=f"adaptation done at about {T_SPLIT} s",
        measured=f"rms e: {before:.3g} on [0, {T_SPLIT}) s, {after:.3g} on [{T_SPLIT}, {T_FINAL:g}] s "
                 + ("without the unusual input's second [7, 8) s " if pulses else "")
                 + f"(ratio {after / before:.2f})" + (f"; {after_all:.3g} with it" if pulses else ""),
        ok=bool(after < 0.25 * before))]
    if pulses:
        quiet = (t >= T_SPLIT) & calm
        pulse_max = float(np.abs(e[~calm]).max())
        quiet_max = float(np.abs(e[quiet]).max())
        late = _rms(e[t >= 8.5 - 1e-9])
        rows.append(ClaimRow(
            claim="error pulses between 7 and 8 s from the unusual input; the system stays stable",
            paper="pulses at 7-8 s; 'the system still be stable'",
            measured=f"max |e| {pulse_max:.3g} on [7, 8) s against {quiet_max:.3g} elsewhere after {T_SPLIT} s; "
                     f"rms e on [8.5, 10] s {late:.3g} (on [{T_SPLIT}, 7) s {_rms(e[(t >= T_SPLIT) & (t < 7.0)]):.3g})",
            ok=bool(pulse_max > 2 * quiet_max and late < 2 * _rms(e[(t >= T_SPLIT) & (t < 7.0)]))))
    theta0 = ff.ideal_theta(plant, prefilter=prefilter)
    w = 2 * np.pi * np.asarray(FREQS_HZ)
    q0 = ff.freqresp(theta0, w)
    rel = np.abs(ff.freqresp(res.theta[-1], w) / q0 - 1)
    rel_long = np.abs(ff.freqresp(long_res.theta[-1], w) / q0 - 1)
    gap = float(np.linalg.norm(res.theta[-1] - theta0) / np.linalg.norm(theta0))
    gap_long = float(np.linalg.norm(long_res.theta[-1] - theta0) / np.linalg.norm(theta0))
    rows.append(ClaimRow(
        claim=f"K2 -> {target_name} (Theorem " + ("4" if prefilter is not None else "3") + ", PE reference)",
        paper="K2 converges",
        measured=f"|Q/({target_name}) - 1| at the reference frequencies: "
                 + ", ".join(f"{v:.1e}" for v in rel) + f" at {T_FINAL:g} s, "
                 + ", ".join(f"{v:.1e}" for v in rel_long) + f" at {T_LONG:g} s; |Theta-Theta_0|/|Theta_0| = "
                 f"{gap:.2f} at {T_FINAL:g} s, {gap_long:.2g} at {T_LONG:g} s",
        ok=bool(gap_long < 0.1 and gap_long <= gap + 1e-12 and np.all(rel_long < 0.05))))
    if prefilter is None:
        rows.append(ClaimRow(
            claim="SPR condition (002 Theorem 2, step bound of eq. (8))",
            paper="K1 can be chosen so that it holds",
            measured=str(spr), ok=bool(spr.ok)))
    else:
        # A strictly proper L(z) analytic in |z| >= 1 has mean of Re L(e^{j theta}) over the
        # circle equal to L(inf) = 0, so it cannot be positive everywhere: no K1 makes it SPR.
        spr_002, k_stable, starts = spr

        def proper(rep):
            return "strictly proper" if np.allclose(rep.L0.D, 0.0) else "biproper"

        def poles(rep):
            return ", ".join(f"{p.real:.3g}" if abs(p.imag) < 1e-12 else f"{p:.3g}" for p in rep.L0.poles())
        unstable = not spr_002.L0.is_stable()
        rows.append(ClaimRow(
            claim="Theorem 4's premise: L1 = (G + K1)^-1 alpha/K1 (002 eq. (66), xi_2 of u, eq. (16)) is SPR "
                  "for some K1",
            paper="such K1 always exists",
            measured=f"no: G has W^-1, so L1 is {proper(spr_002)} for every K1 and Re L1(e^jw) averages to "
                     f"L1(inf) = 0" + (f"; at the K1 = {K1:g} chosen here it is also unstable (poles "
                                       f"{poles(spr_002)}; stable for K1 <= {k_stable:.3f}, and still not SPR "
                                       "there): the loop with Theta frozen off Theta_w diverges" if unstable else "")
                     + f". The learning loop converges anyway: max |Theta - Theta_w| at {T_LONG:g} s from "
                     + ", ".join(f"{name}: {v:.1e}" for name, v in starts),
            ok=bool(spr_002.ok),
            finding="with W of relative degree >= 1, G contains W^-1, so L1 is strictly proper for every "
                    "K1; the mean of Re L1 over the unit circle is L1(inf) = 0, so no K1 makes it SPR: "
                    "Theorem 4's sufficient condition is void here, yet the learning loop converges"))
    return rows


def wongsura_fig5() -> WongsuraResult:
    """002 Fig. 5: DTFEL on the stable, stably invertible P(z) = (z + 0.2)/(z + 0.3).

    The loop of 002 Fig. 1 with the parameterization (15)-(17) (xi_2 of u, eq. (16)) and the law (23)/(27)
    (generalised to u_fb, :mod:`fel_mj.lti.laws`); the input carries the pulses between 7 and 8 s
    (:func:`reference_fig5`). Claims: tracking after adaptation (5.7-10 s) far better than before;
    the error pulses at 7-8 s come from the input and the system stays stable ("It is interested
    that the system still be stable"); K2 approaches P^-1 (Theorem 3) where the reference excites it;
    the SPR/step condition of Theorem 2 holds for the chosen K1, alpha.
    """
    from fel_mj.lti.simulate import simulate_fel
    from fel_mj.lti.spr import fel_spr_check

    Plant, ff = _setup()
    plant = Plant.tf([1.0, 0.2], [1.0, 0.3], dt=DT)
    res = simulate_fel(plant, ff, k_fb=K1, reference=reference_fig5, t_final=T_FINAL, dt=DT, alpha=ALPHA,
                       record_eta=True, xi2_input=XI2)                                   # 002 eq. (16)
    eta_sq = (res.eta ** 2).sum(axis=1)
    calm = ~((res.t >= 7.0 - 1e-9) & (res.t < 8.0 + 1e-9))
    # Theorem 2's step bound (eq. (8)) on the input without its unusual second; with it, see the pulse row
    spr = fel_spr_check(plant, K1, ff, alpha=ALPHA, eta_sq_max=float(eta_sq[calm].max()), xi2_input=XI2)
    long_res = simulate_fel(plant, ff, k_fb=K1, reference=reference_fig5, t_final=T_LONG, dt=DT, alpha=ALPHA,
                            xi2_input=XI2)
    rows = _tracking_rows(res, long_res, ff, plant, None, "P^-1", spr, pulses=True)
    pulse = rows[1]
    rows[1] = ClaimRow(pulse.claim, pulse.paper, pulse.measured + f"; alpha max |eta|^2 = {ALPHA * eta_sq.max():.3g} in "
                       f"the pulses against {ALPHA * eta_sq[calm].max():.3g} elsewhere (Theorem 2's step bound is "
                       "sufficient only)", pulse.ok)
    return WongsuraResult(name="wongsura_fig5", title="002 Fig. 5: DTFEL, P(z) = (z+0.2)/(z+0.3)", rows=rows,
                          runs={"fel": res}, settings=_settings(plant="(z+0.2)/(z+0.3)", pulses=PULSES), figure="5")


def fig6_starts(con, theta_w):
    """The three starts of Fig. 6's convergence check: Theta_hat = 0 (the default), Theta_w + 0.5, Theta_w - 1."""
    th = con.reduce(theta_w)
    return {"Theta_hat = 0": con.expand(np.zeros_like(th)), "Theta_w + 0.5": con.expand(th + 0.5),
            "Theta_w - 1": con.expand(th - 1.0)}


def wongsura_fig6(*, k1: float = K1) -> WongsuraResult:
    """002 Fig. 6: DTFEL on the strictly proper P(z) = 1/(z + 0.3) with the prefilter W(z) = 1/(z + 0.2).

    As printed: target W r (002 Fig. 2), feedforward K2 -> P^-1 W = (z + 0.3)/(z + 0.2) (eq. (29)), the
    constrained parameterization of eqs. (34)-(37)/(50)-(51) (here n = k = 1, so the constraint fixes d
    completely), xi_2 of the plant input u (eq. (16) with u = u_ff + K1 e, eq. (18)), the learning law
    (51). Claims: tracking after adaptation far better; K2 approaches P^-1 W (Theorem 4); and what the SPR
    check says of Theorem 4's premise (strictly proper for every K1, unstable at this K1, yet the learning
    loop converges from three starts, :func:`fig6_starts`).
    """
    from fel_mj.lti.prefilter import prefilter_constraint
    from fel_mj.lti.simulate import simulate_fel
    from fel_mj.lti.spr import fel_spr_check

    Plant, ff = _setup()
    plant = Plant.tf([1.0], [1.0, 0.3], dt=DT)
    W = Plant.tf([1.0], [1.0, 0.2], dt=DT)
    kw = dict(k_fb=k1, reference=reference, dt=DT, alpha=ALPHA, prefilter=W, xi2_input=XI2)   # 002 eq. (16)
    res = simulate_fel(plant, ff, t_final=T_FINAL, record_eta=True, **kw)
    spr_002 = fel_spr_check(plant, k1, ff, prefilter=W, xi2_input="u")       # 002 eq. (66)'s L1
    con = prefilter_constraint(W, ff)
    theta_w = ff.ideal_theta(plant, prefilter=W, constraint=con)
    long_runs = {name: simulate_fel(plant, ff, t_final=T_LONG, theta0=th, **kw)
                 for name, th in fig6_starts(con, theta_w).items()}
    long_res = long_runs["Theta_hat = 0"]
    starts = [(name, float(np.abs(r.theta[-1] - theta_w).max())) for name, r in long_runs.items()]
    k_stable = _largest_stable_k1(plant, ff, W)
    rows = _tracking_rows(res, long_res, ff, plant, W, "P^-1 W", (spr_002, k_stable, starts))
    return WongsuraResult(name="wongsura_fig6", title="002 Fig. 6: DTFEL, P(z) = 1/(z+0.3), W(z) = 1/(z+0.2)",
                          rows=rows, runs={"fel": res},
                          settings=_settings(plant="1/(z+0.3)", prefilter="1/(z+0.2)", k1=k1, spr_l1_002=spr_002,
                                             starts=dict(starts)), figure="6")


def _largest_stable_k1(plant, ff, W, lo: float = 0.01, hi: float = K1) -> float:
    """The K1 (bisection on [lo, hi]) below which 002 eq. (66)'s L1 (xi_2 of u) is stable."""
    from fel_mj.lti.spr import fel_spr_check

    def stable(k):
        return fel_spr_check(plant, k, ff, prefilter=W, xi2_input="u").L0.is_stable()
    if not stable(lo) or stable(hi):
        return float("nan")
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def _disturbance(seed: int) -> np.ndarray:
    n = int(round(T_FINAL / DT)) + 1
    t = np.arange(n) * DT
    d = np.zeros(n)
    on = t >= T_DIST - 1e-12
    d[on] = D_STD * np.random.default_rng(seed).standard_normal(int(on.sum()))
    return d


def _lfilter(b, a, x) -> np.ndarray:
    """y = (b(z)/a(z)) x from rest, coefficients in powers of z^-1 (scipy.signal.lfilter's convention).

    A plain loop: the signals here have a few thousand samples, and it spares the import of
    scipy.signal (half a second) in ``reproduce``.
    """
    b = np.asarray(b, dtype=float) / a[0]
    a = np.asarray(a, dtype=float) / a[0]
    n = max(a.size, b.size)
    b = np.concatenate([b, np.zeros(n - b.size)])
    a = np.concatenate([a, np.zeros(n - a.size)])
    x = np.asarray(x, dtype=float)
    y = np.zeros_like(x)
    for k in range(x.size):
        acc = 0.0
        for i in range(n):
            if k - i < 0:
                break
            acc += b[i] * x[k - i] - (a[i] * y[k - i] if i else 0.0)
        y[k] = acc
    return y


def _predicted_gain(plant, k: float, af_factor: float = 1.0) -> float:
    """H2 norm of af_factor * P/(1 + P K): rms(y) per rms(d) for white d (long-run)."""
    num, den = (np.asarray(c, dtype=float).ravel() for c in plant.tf_coeffs())
    num = np.concatenate([np.zeros(den.size - num.size), num])
    cl_den = np.polyadd(den, k * num)
    impulse = np.zeros(2000)
    impulse[0] = 1.0
    h = _lfilter(num, cl_den, impulse)       # the same degree for num and den: powers of z^-1 as given
    return af_factor * float(np.sqrt(np.sum(h ** 2)))


def _disturbance_study(seed: int):
    from fel_mj.lti.anti_fluctuator import disturbance_gain, simulate_fel_af

    Plant, ff = _setup()
    plant = Plant.tf([1.0, 0.2], [1.0, 0.3], dt=DT)
    d = _disturbance(seed)
    kw = dict(k_fb=K1, reference=reference, t_final=T_FINAL, alpha=ALPHA, af_start=T_DIST, xi2_input=XI2)
    runs = {
        "clean": simulate_fel_af(plant, ff, af=False, **kw),
        "disturbed": simulate_fel_af(plant, ff, af=False, disturbance=d, **kw),
        "af_clean": simulate_fel_af(plant, ff, af=True, **kw),
        "af_disturbed": simulate_fel_af(plant, ff, af=True, disturbance=d, **kw),
    }
    mask = runs["clean"].t >= T_DIST - 1e-12
    gains = {
        "no_af": disturbance_gain(runs["disturbed"].y, runs["clean"].y, d[:, None], mask),
        "af": disturbance_gain(runs["af_disturbed"].y, runs["af_clean"].y, d[:, None], mask),
    }
    return plant, ff, d, runs, mask, gains


def _lti_gain(plant, ff, d, mask, k: float, beta: float | None = None) -> float:
    """rms(dy)/rms(d) of the frozen, exact-inverse loop (Theta = Theta_0) on this very d, by filtering it.

    With xi_2 of u (002 eq. (16)) the feedforward sees u_fb too: u = Q r + K_eff (r - y) with
    K_eff = K d(z) / (d(z) - g(z)), g(z) the xi_2 part of Q(Theta_0)'s numerator (K_eff = K for xi_2
    of u_ff). Then dY = P/(1 + P K_eff) D without AF, and P/(1 + beta + 2 P K_eff) D with the AF's
    gain beta on P^-1 Y (002 eqs. (67)-(68): (1 + beta) Y = P (2U + D)).
    """
    num, den = (np.asarray(c, dtype=float).ravel() for c in plant.tf_coeffs())
    num = np.concatenate([np.zeros(den.size - num.size), num])
    dz = np.asarray(FILTER_POLY, dtype=float)
    if XI2 == "u":
        _F, G, _H = ff.split(ff.ideal_theta(plant))
        kn, kd = k * dz, np.polysub(dz, np.asarray(G, dtype=float).ravel()[::-1])   # K_eff = kn / kd
    else:
        kn, kd = np.array([k]), np.array([1.0])
    # P / (c + P K_eff c') = num kd / (c den kd + c' num kn)
    c, c2 = (1.0, 1.0) if beta is None else (1.0 + beta, 2.0)
    cl_num = np.polymul(num, kd)
    cl_den = np.polyadd(c * np.polymul(den, kd), c2 * np.polymul(num, kn))
    dy = _lfilter(cl_num, cl_den, d)
    return _rms(dy[mask]) / _rms(d[mask])


def _r2(y, r) -> float:
    """The share of y's variance the reference explains (squared correlation)."""
    return float(np.corrcoef(np.asarray(y, float).ravel(), np.asarray(r, float).ravel())[0, 1] ** 2)


@functools.lru_cache(maxsize=2)
def _seed_spread_cached(d_std: float):
    out = []
    for seed in range(N_SEEDS):
        plant, _ff, d, runs, mask, gains = _disturbance_study(seed)
        dy = runs["disturbed"].y[mask] - runs["clean"].y[mask]
        out.append((gains["no_af"], gains["af"], _lti_gain(plant, _ff, d, mask, K1), _rms(runs["clean"].e[mask]),
                    _rms(runs["disturbed"].e[mask]), _rms(runs["af_disturbed"].e[mask]),
                    _r2(runs["disturbed"].y[mask], runs["disturbed"].r[mask]),
                    _r2(runs["af_disturbed"].y[mask], runs["af_disturbed"].r[mask]),
                    _rms(dy) / _rms(runs["clean"].r[mask])))
    a = np.array(out)
    a.setflags(write=False)
    return a


def _seed_spread():
    """Per seed 0..N_SEEDS-1, the columns: gain without AF, gain with AF, LTI prediction without AF,
    rms e after T_DIST clean, disturbed without AF, disturbed with AF, R^2 of y on r without AF, with AF,
    rms(dy)/rms(r) without AF. Computed once per disturbance size (Figs. 7 and 8 share it)."""
    return _seed_spread_cached(float(D_STD))


def _spread(v) -> str:
    v = np.asarray(v)
    return f"{v.mean():.3f} +- {v.std(ddof=1):.3f} (min {v.min():.3f}, max {v.max():.3f})"


def wongsura_fig7(*, seed: int = 0) -> WongsuraResult:
    """002 Fig. 7: DTFEL on P(z) = (z + 0.2)/(z + 0.3) with a disturbance at the plant input, no AF.

    Y = P (U + D) (002, below eq. (68)); in closed loop the disturbance reaches y through
    P / (1 + P K_1). Claims: the disturbance spoils the tracking ("DTFEL performs poorly
    under disturbance"); its measured gain rms(delta y)/rms(d) matches P/(1 + P K_1) applied to
    the same disturbance, over seeds 0-7 (the H2 norm is the long-run value).
    """
    plant, _ff, _d, runs, mask, gains = _disturbance_study(seed)
    spread = _seed_spread()
    e_clean, e_dist = _rms(runs["clean"].e[mask]), _rms(runs["disturbed"].e[mask])
    pred = _predicted_gain(plant, K1)
    rows = [
        ClaimRow(claim="DTFEL performs poorly under the disturbance",
                 paper="input indistinguishable in the output (Fig. 7)",
                 measured=f"rms e after {T_DIST:g} s: {e_clean:.3g} clean, {e_dist:.3g} disturbed "
                          f"(x{e_dist / e_clean:.1f}, seed {seed}; d std {D_STD:g}); disturbed/clean over seeds "
                          f"0-{N_SEEDS - 1}: {_spread(spread[:, 4] / spread[:, 3])}",
                 ok=bool(e_dist > 2 * e_clean and np.all(spread[:, 4] > 2 * spread[:, 3]))),
        ClaimRow(claim="without AF the disturbance enters fully: Y = P(U + D)",
                 paper="Y/D = P (open loop); P/(1+PK) in the loop",
                 measured=f"rms(dy)/rms(d) = {gains['no_af']:.3f} (seed {seed}); over seeds 0-{N_SEEDS - 1}: "
                          f"{_spread(spread[:, 0])}; P/(1+PK_eff) (Theta_0 frozen) applied to each seed's d: "
                          f"{_spread(spread[:, 2])}, measured/predicted {_spread(spread[:, 0] / spread[:, 2])}; "
                          f"its H2 norm (long-run) {pred:.3f}. Nothing is attenuated (ratio >= 1 for every seed); the "
                          "excess is Theta's own reaction to d (learning stays on)",
                 ok=bool(np.all(spread[:, 0] / spread[:, 2] > 0.95))),
        ClaimRow(claim="the disturbance makes the input indistinguishable in the output",
                 paper="'the input is indistinguishable' (Fig. 7; the input is r(k))",
                 measured=f"after {T_DIST:g} s, over seeds 0-{N_SEEDS - 1}: the disturbance's part of y is "
                          f"{_spread(spread[:, 8])} times r in rms, and r explains {_spread(spread[:, 6])} of y's "
                          f"variance (R^2; clean: {_r2(runs['clean'].y[mask], runs['clean'].r[mask]):.3f})",
                 ok=bool(np.all(spread[:, 8] >= 0.75) and np.all(spread[:, 6] <= 0.65))),
    ]
    return WongsuraResult(name="wongsura_fig7", title="002 Fig. 7: DTFEL with a disturbance, no anti-fluctuator",
                          rows=rows, runs={"clean": runs["clean"], "disturbed": runs["disturbed"]},
                          settings=_settings(plant="(z+0.2)/(z+0.3)", d_std=D_STD, t_dist=T_DIST, seed=seed,
                                             gains=gains), figure="7")


def wongsura_fig8(*, seed: int = 0) -> WongsuraResult:
    """002 Fig. 8: robust DTFEL, the anti-fluctuator of eqs. (67)-(68) with the learned inverse (Fig. 4).

    Same run as :func:`wongsura_fig7` with the AF switched on at the disturbance's onset;
    its plant inverse is the learning feedforward Q_Theta(k). Claims: the disturbance's
    gain to the output is halved (Y = P(U + D/2)), for every seed 0-7; the tracking under
    disturbance improves; with the exact inverse the factor is 1/2 to rounding, and with the
    raised gain beta on the inverse path (the paper's closing remark) the disturbance reaches y
    through P/(1 + beta + 2 P K_1), checked on the same disturbance.
    """
    from fel_mj.lti.anti_fluctuator import disturbance_gain, simulate_fel_af

    plant, ff, d, runs, mask, gains = _disturbance_study(seed)
    ratio = gains["af"] / gains["no_af"]
    spread = _seed_spread()
    ratios = spread[:, 1] / spread[:, 0]
    e_no, e_af = _rms(runs["disturbed"].e[mask]), _rms(runs["af_disturbed"].e[mask])
    # the exact inverse, Theta frozen at Theta_0: the factor of eqs. (67)-(68) without learning effects
    theta0 = ff.ideal_theta(plant)
    exact = {}
    for beta in (0.0, 1.0, 3.0):
        kw = dict(k_fb=K1, reference=reference, t_final=T_FINAL, alpha=ALPHA, theta0=theta0, learn=False,
                  af=beta > 0, af_gain=beta if beta > 0 else 1.0, af_start=T_DIST, xi2_input=XI2)
        clean = simulate_fel_af(plant, ff, **kw)
        dist = simulate_fel_af(plant, ff, disturbance=d, **kw)
        exact[beta] = disturbance_gain(dist.y, clean.y, d[:, None], mask)
    # 002's closing remark: the gain beta on P^-1 Y only gives (1 + beta) Y = P (2U + D), so in the loop
    # dY = P / (1 + beta + 2 P K_eff) D (see _lti_gain): predicted by filtering this d
    pred3 = _lti_gain(plant, ff, d, mask, K1, beta=3.0) / _lti_gain(plant, ff, d, mask, K1)
    rows = [
        ClaimRow(claim="the AF halves the disturbance's effect: Y = P(U + D/2)",
                 paper="factor 1/2 (eqs. (67)-(68))",
                 measured=f"rms(dy)/rms(d): {gains['af']:.3f} with AF, {gains['no_af']:.3f} without: "
                          f"factor {ratio:.3f} (seed {seed}, learned inverse, learning on); over seeds "
                          f"0-{N_SEEDS - 1}: {_spread(ratios)}",
                 ok=bool(np.all(np.abs(ratios - 0.5) < 0.05))),
        ClaimRow(claim="robust DTFEL tracks better under the disturbance",
                 paper="significant improvement (Fig. 8 vs Fig. 7)",
                 measured=f"rms e after {T_DIST:g} s: {e_af:.3g} with AF, {e_no:.3g} without (seed {seed}); "
                          f"with/without over seeds 0-{N_SEEDS - 1}: {_spread(spread[:, 5] / spread[:, 4])}; r explains "
                          f"{_spread(spread[:, 7])} of y's variance with AF, {_spread(spread[:, 6])} without "
                          "(the fluctuation is still obvious)",
                 ok=bool(e_af < 0.75 * e_no and np.all(spread[:, 5] < 0.75 * spread[:, 4])
                         and np.all(spread[:, 7] > spread[:, 6]))),
        ClaimRow(claim="with the exact inverse: factor 1/2; raising the gain on P^-1 Y suppresses more",
                 paper="1/2 for beta = 1; 'increase the gain of the signal passing through the inverse'",
                 measured=f"beta = 1: {exact[1.0] / exact[0.0]:.6f}; beta = 3 on P^-1 Y only: "
                          f"{exact[3.0] / exact[0.0]:.6f} = P/(1+beta+2PK_eff) against P/(1+PK_eff) on this d "
                          f"({pred3:.6f}; not 1/(1+beta) = 0.25, which needs beta on all of A, not 002's reading)",
                 ok=bool(abs(exact[1.0] / exact[0.0] - 0.5) < 1e-9 and abs(exact[3.0] / exact[0.0] - pred3) < 1e-9
                         and exact[3.0] < exact[1.0])),
    ]
    return WongsuraResult(name="wongsura_fig8",
                          title="002 Fig. 8: robust DTFEL, the anti-fluctuator with the learned inverse",
                          rows=rows, runs={"disturbed": runs["disturbed"], "af_disturbed": runs["af_disturbed"]},
                          settings=_settings(plant="(z+0.2)/(z+0.3)", d_std=D_STD, t_dist=T_DIST, seed=seed,
                                             gains=gains, exact_gains=exact, seed_ratios=ratios), figure="8")
