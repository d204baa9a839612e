"""Why FEL frequency-response identification (001 Section IV) was 2.5 % off, and what fixes it.

The study behind docs/identification.md (``python scripts/identification_study.py``). Plants
are drawn at random (seeded): stable, minimum-phase (001 Section II assumes it: Q = P^-1 must
be stable), biproper, of order 1-3, with a high-frequency gain in [0.5, 3] (non-monic
numerators), poles and zeros between 0.3 and 10 rad/s, complex pole pairs included; 001's
own example and the issue's plant (second order, high-frequency gain 2, a complex pole pair,
two real zeros) are always among them. Each is identified four ways, which isolate the
three causes:

=================  ==============================================================
``paper``          001 eq. (7) with a fixed alpha, the default stop (error and Q change < 1e-3)
``full budget``    the same gain, no stop: Theta at the end of the 60 s budget
``normalized``     the per-frequency gain of :func:`~fel_mj.lti.identification.normalized_gain`, old stop
``accurate``       :data:`~fel_mj.lti.identification.ACCURATE`: normalized gain, the extrapolated-Q
                   stop at 1e-9, the equilibrated fit
=================  ==============================================================

and the conditioning of eq. (37) is measured directly: the worst relative coefficient error
per unit relative error in xi = Q(j w), from random perturbations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fel_mj.lti._check import check_rng
from fel_mj.lti.identification import (
    ACCURATE,
    fit_left_factorization,
    identify_by_fel,
    points_from_inverse,
    siso_coefficient_errors,
)

__all__ = ["ISSUE_PLANT", "SUGIMOTO_PLANT", "StudyPlant", "random_biproper_plant", "band_frequencies",
           "filter_for_band", "coefficient_sensitivity", "accuracy_study", "stop_rule_study", "noise_study",
           "format_accuracy", "format_stops", "format_noise", "bode_figure", "UnknownCase", "AUDIT_PLANTS",
           "CATEGORIES", "unknown_plant_cases", "run_unknown_case", "unknown_plant_study", "format_unknown"]

#: The issue's plant: 2 (s + 1)(s + 4) / (s^2 + 2 s + 10), high-frequency gain 2, poles -1 +- 3j
ISSUE_PLANT = ((2.0, 10.0, 8.0), (1.0, 2.0, 10.0))
#: 001 Section V: (s^2 + 3 s + 2) / (s^2 + 7 s + 12)
SUGIMOTO_PLANT = ((1.0, 3.0, 2.0), (1.0, 7.0, 12.0))
BUDGET = 60.0           # [s] per frequency
K_FB = 5.0
PAPER_ALPHA = 3.5       # 001's example (see fel_mj.lti.experiments.sugimoto)
MIN_PERIODS = 10        # periods of the lowest test frequency inside the budget


@dataclass(frozen=True)
class StudyPlant:
    """A plant of the study: num, den (highest power first), its corner band [rad/s], a label."""

    label: str
    num: np.ndarray
    den: np.ndarray
    band: tuple = field(default=(1.0, 1.0))

    @property
    def order(self) -> int:
        return len(self.den) - 1


def _band(num, den) -> tuple[float, float]:
    mags = np.abs(np.r_[np.roots(num), np.roots(den)])
    return float(mags.min()), float(mags.max())


def random_biproper_plant(rng, order: int, label: str = "") -> StudyPlant:
    """A random stable, minimum-phase, biproper plant of the given order (see the module docstring)."""
    gen = check_rng(rng)
    n0 = gen.uniform(0.5, 3.0)
    zeros = -10 ** gen.uniform(-0.5, 1.0, order)
    if order >= 2 and gen.random() < 0.6:
        wn, zeta = 10 ** gen.uniform(-0.3, 1.0), gen.uniform(0.1, 0.9)
        pair = wn * (-zeta + 1j * np.sqrt(1 - zeta ** 2))
        poles = np.r_[pair, np.conj(pair), -10 ** gen.uniform(-0.5, 1.0, order - 2)]
    else:
        poles = -10 ** gen.uniform(-0.5, 1.0, order)
    num, den = n0 * np.real(np.poly(zeros)), np.real(np.poly(poles))
    return StudyPlant(label or f"random order {order}", num, den, _band(num, den))


def band_frequencies(band, n: int, budget: float = BUDGET, min_periods: int = MIN_PERIODS) -> np.ndarray:
    """n test frequencies [rad/s] spread geometrically over the plant's corner band.

    The band [lo, hi] is raised at its low end to the slowest frequency that still fits
    ``min_periods`` periods in the budget (2 pi min_periods / budget), and is at least an
    octave wide.
    """
    lo, hi = float(band[0]), float(band[1])
    lo = max(lo, 2 * np.pi * min_periods / budget)
    hi = max(hi, 2 * lo)
    return np.geomspace(lo, hi, n)


def filter_for_band(frequencies, order: int) -> np.ndarray:
    """d(s) = (s + w_c)^order, w_c the geometric mean of the test frequencies (001 eq. (3)'s A_f)."""
    wc = float(np.exp(np.mean(np.log(frequencies))))
    return np.real(np.poly([-wc] * order))


def coefficient_sensitivity(num, den, frequencies, *, weights: str = "none", n0_known: bool = False,
                            delta: float = 1e-7, samples: int = 24, rng=0) -> float:
    """Worst relative coefficient error per relative error of xi = P^-1(j w), eq. (37).

    xi_i is perturbed to xi_i (1 + delta z_i), z_i random complex of modulus 1, and the largest
    ``max_rel`` coefficient error over ``samples`` draws is divided by delta: the factor by
    which the fit amplifies the error left in the learned Q (the conditioning the issue asks about).
    """
    gen = check_rng(rng)
    w = np.asarray(frequencies, dtype=float)
    s = 1j * w
    xi = np.polyval(den, s) / np.polyval(num, s)
    worst = 0.0
    mu = len(den) - 1
    for _ in range(samples):
        z = np.exp(2j * np.pi * gen.random(w.size))
        est = fit_left_factorization(points_from_inverse(w, xi * (1 + delta * z)), mu,
                                     n0=num[0] / den[0] if n0_known else None, weights=weights)
        worst = max(worst, siso_coefficient_errors(est, num, den)["max_rel"] / delta)
    return float(worst)


def _methods():
    return {
        "paper": dict(gain="fixed", alpha=PAPER_ALPHA, criterion="error_and_q", tol=1e-3, weights="none"),
        "full budget": dict(gain="fixed", alpha=PAPER_ALPHA, criterion="budget", weights="none"),
        "normalized": dict(gain="normalized", alpha=ACCURATE["alpha"], criterion="error_and_q", tol=1e-3,
                           weights="none"),
        "accurate": dict(ACCURATE),
    }


def study_plants(n_random: int = 12, seed: int = 0) -> list[StudyPlant]:
    """001's example, the issue's plant, and ``n_random`` seeded random plants (orders 1, 2, 2, 3, ...)."""
    gen = np.random.default_rng(seed)
    plants = [StudyPlant("001 Section V", np.array(SUGIMOTO_PLANT[0]), np.array(SUGIMOTO_PLANT[1]),
                         _band(*SUGIMOTO_PLANT)),
              StudyPlant("issue 11", np.array(ISSUE_PLANT[0]), np.array(ISSUE_PLANT[1]), _band(*ISSUE_PLANT))]
    orders = (1, 2, 2, 3)
    plants += [random_biproper_plant(gen, orders[i % 4], f"random #{i} (order {orders[i % 4]})")
               for i in range(n_random)]
    return plants


def identify_study_plant(sp: StudyPlant, method: dict, *, dt: float = 1e-3, budget: float = BUDGET,
                         frequencies=None, **extra):
    """Identify one study plant with n0 unknown (mu + 1 frequencies over its band)."""
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant

    w = band_frequencies(sp.band, sp.order + 1, budget) if frequencies is None else np.asarray(frequencies)
    ff = Feedforward(filter_for_band(w, sp.order))
    return identify_by_fel(Plant.tf(sp.num, sp.den), ff, k_fb=K_FB, frequencies=w, mu=sp.order, budget=budget,
                           dt=dt, **method, **extra), w


def accuracy_study(n_random: int = 12, seed: int = 0, dt: float = 1e-3) -> list[dict]:
    """Noise-free: every study plant by the four methods; one row per plant.

    Returns
    -------
    list of dict with ``label``, ``num``, ``den``, ``frequencies``, per method the worst relative
    coefficient error ``err[method]`` and the largest |P Q - 1| at the test frequencies
    ``pq[method]``, the stop times of the accurate method, and the sensitivities of eq. (37)
    (``kappa_none``, ``kappa_eq``).
    """
    from fel_mj.lti.plant import Plant

    rows = []
    for sp in study_plants(n_random, seed):
        P = Plant.tf(sp.num, sp.den)
        row = dict(label=sp.label, num=sp.num, den=sp.den, err={}, pq={})
        for name, meth in _methods().items():
            ident, w = identify_study_plant(sp, meth, dt=dt)
            row["frequencies"] = w
            row["err"][name] = siso_coefficient_errors(ident.estimate, sp.num, sp.den)["max_rel"]
            row["pq"][name] = max(abs(r.xi[0] * P.freqresp([r.w])[0] - 1) for r in ident.runs)
            if name == "accurate":
                row["stops"] = [r.t_converged if r.converged else None for r in ident.runs]
        row["kappa_none"] = coefficient_sensitivity(sp.num, sp.den, row["frequencies"])
        row["kappa_eq"] = coefficient_sensitivity(sp.num, sp.den, row["frequencies"], weights="equilibrate")
        rows.append(row)
    return rows


def stop_rule_study(dt: float = 1e-3) -> list[dict]:
    """001's example at w = 1, 2 rad/s, 60 s, n0 = 1 known (as in 001): each stop rule of identify_by_fel.

    Returns rows with the criterion, tol, stop times, max |PQ - 1| and the coefficient error
    (absolute, as 001 reports it).
    """
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant

    P = Plant.tf(*SUGIMOTO_PLANT)
    ff = Feedforward((1.0, 5.0, 5.0))
    rows = []
    cases = [("fixed", PAPER_ALPHA, "error", 1e-3), ("fixed", PAPER_ALPHA, "q_change", 1e-3),
             ("fixed", PAPER_ALPHA, "error_and_q", 1e-3), ("fixed", PAPER_ALPHA, "q_limit", 1e-3),
             ("fixed", PAPER_ALPHA, "q_limit", 1e-9), ("normalized", 3.0, "error_and_q", 1e-3),
             ("normalized", 3.0, "q_limit", 1e-9)]
    for gain, alpha, crit, tol in cases:
        ident = identify_by_fel(P, ff, k_fb=K_FB, frequencies=(1.0, 2.0), mu=2, budget=BUDGET, dt=dt, n0=1.0,
                                alpha=alpha, gain=gain, criterion=crit, tol=tol)
        rows.append(dict(gain=gain, alpha=alpha, criterion=crit, tol=tol,
                         stops=[r.t_converged if r.converged else None for r in ident.runs],
                         pq=max(abs(r.xi[0] * P.freqresp([r.w])[0] - 1) for r in ident.runs),
                         err=siso_coefficient_errors(ident.estimate, *SUGIMOTO_PLANT)["max_abs"]))
    return rows


def learning_rate_ratio(sp: StudyPlant, frequencies, poly) -> list[float]:
    """Power of r over the power of the weakest filter component at each w: |d(jw)|^2 / max(1, w^2(nu-1)).

    With a scalar alpha the quadrature part of the mismatch learns this many times slower
    than the in-phase part (the regressor's r component, in phase with r, dominates).
    """
    out = []
    nu = len(poly) - 1
    for w in frequencies:
        s = 1j * w
        comp = np.abs(s ** np.arange(nu) / np.polyval(poly, s)) ** 2
        out.append(float(1.0 / comp.max()))
    return out


def noise_study(plant=ISSUE_PLANT, *, seeds: int = 10, noise_std: float = 0.01, rates=(3.0, 0.5), dt: float = 1e-3,
                budget: float = BUDGET) -> dict:
    """Sensor noise (std ``noise_std`` on y): the worst relative coefficient error over ``seeds`` seeds.

    The accurate settings, Theta averaged over the last period (``theta_window="period"``), n0
    unknown, for each normalized rate c in ``rates`` (a slower rate jitters less). Seeds
    0 .. seeds-1.

    Returns
    -------
    dict rate -> (seeds,) array of max_rel errors.
    """
    num, den = np.asarray(plant[0], float), np.asarray(plant[1], float)
    sp = StudyPlant("noise", num, den, _band(num, den))
    out = {}
    for c in rates:
        errs = []
        for seed in range(seeds):
            ident, _ = identify_study_plant(sp, {**ACCURATE, "alpha": float(c)}, dt=dt, budget=budget,
                                            output_noise_std=noise_std, rng=np.random.default_rng(seed),
                                            theta_window="period")
            errs.append(siso_coefficient_errors(ident.estimate, num, den)["max_rel"])
        out[float(c)] = np.array(errs)
    return out


def _tf(num, den) -> str:
    def poly(c):
        return " ".join(f"{v:+.3g}" for v in c)
    return f"[{poly(num)}] / [{poly(den)}]"


def format_accuracy(acc: list[dict]) -> str:
    """Markdown table of :func:`accuracy_study`."""
    methods = ("paper", "full budget", "normalized", "accurate")
    L = ["| plant | num / den | w [rad/s] | paper | full budget | normalized | accurate | accurate stops [s] "
         "| kappa (37) | kappa equilibrated |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in acc:
        st = ", ".join("-" if t is None else f"{t:.0f}" for t in r["stops"])
        L.append(f"| {r['label']} | {_tf(r['num'], r['den'])} | {', '.join(f'{w:.2f}' for w in r['frequencies'])} | "
                 + " | ".join(f"{r['err'][k]:.1e}" for k in methods)
                 + f" | {st} | {r['kappa_none']:.0f} | {r['kappa_eq']:.0f} |")
    L += ["", "Worst over the plants: " + ", ".join(f"{k} {max(r['err'][k] for r in acc):.1e}" for k in methods)
          + ". Largest abs(P Q - 1) at the test frequencies: "
          + ", ".join(f"{k} {max(r['pq'][k] for r in acc):.1e}" for k in methods) + "."]
    return "\n".join(L) + "\n"


def format_stops(stops: list[dict]) -> str:
    """Markdown table of :func:`stop_rule_study`."""
    L = ["| gain | alpha / c | criterion | tol | stops [s] | max abs(PQ-1) | coefficient error (abs) |",
         "|---|---|---|---|---|---|---|"]
    for r in stops:
        st = ", ".join("not met" if t is None else f"{t:.1f}" for t in r["stops"])
        L.append(f"| {r['gain']} | {r['alpha']:g} | {r['criterion']} | {r['tol']:g} | {st} | {r['pq']:.1e} "
                 f"| {r['err']:.1e} |")
    return "\n".join(L) + "\n"


def format_noise(noise: dict) -> str:
    """Markdown table of :func:`noise_study`."""
    L = ["| rate c | seeds | min | median | max | every seed |", "|---|---|---|---|---|---|"]
    for c, e in noise.items():
        L.append(f"| {c:g} | {e.size} | {e.min():.1e} | {np.median(e):.1e} | {e.max():.1e} | "
                 + ", ".join(f"{v:.1e}" for v in e) + " |")
    return "\n".join(L) + "\n"


def bode_figure(path, plant=ISSUE_PLANT, dt: float = 1e-3) -> None:
    """Bode magnitude and phase of the issue's plant and its estimates by the paper's and the accurate settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    num, den = np.asarray(plant[0], float), np.asarray(plant[1], float)
    sp = StudyPlant("issue 11", num, den, _band(num, den))
    w = np.logspace(-1, 2, 300)
    s = 1j * w
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    curves = [(np.polyval(num, s) / np.polyval(den, s), "k-", "P (true)", None)]
    for name, st_ in (("paper", "r--"), ("accurate", "b:")):
        ident, wt = identify_study_plant(sp, _methods()[name], dt=dt)
        e = siso_coefficient_errors(ident.estimate, num, den)["max_rel"]
        curves.append((ident.estimate.freqresp(w)[:, 0, 0], st_, f"{name} (worst coef. error {e:.1e})", wt))
    for val, st_, lab, wt in curves:
        ax[0].semilogx(w, 20 * np.log10(np.abs(val)), st_, label=lab)
        ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(val))), st_, label=lab)
    for wi in curves[-1][3]:
        for a in ax:
            a.axvline(wi, color="0.8", lw=0.8, zorder=0)
    ax[0].set(ylabel="|P| [dB]", title="Issue 11's plant identified by FEL (grey: test frequencies)")
    ax[1].set(xlabel="w [rad/s]", ylabel="phase [deg]")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# =========================================================================== the unknown-plant study (issue 17)
#
# The study above picks its test frequencies and filter from the plant's own poles and zeros
# (band_frequencies(_band(num, den))), which a user identifying an unknown plant does not have.
# Below, every plant is identified by identify_by_fel(plant, k_fb=..., mu=...) with no other
# setting: the probe, the plan and its checks (fel_mj.lti.identification_plan) choose the
# frequencies, the filter and the rates. The set is drawn here (seeded) in the categories an
# auditor would try, plus the audit's own plants and cases the method cannot reach (each must be
# refused in one line before any FEL run).


@dataclass(frozen=True)
class UnknownCase:
    """One case of the unknown-plant study.

    Attributes
    ----------
    label, category : str
    num, den : ndarray  the plant (highest power first); for a MIMO/discrete scope case see ``plant``
    k_fb : float  the user's stabilizing gain
    mu : int  the order given to the tool (a wrong one on purpose in an "order" case)
    band : (lo, hi) or None  the band given to the tool
    noise : float  sensor noise std on y
    seed : int  noise seed
    expect : str  "identify", or the refusal condition expected
    max_time : float [s]  per frequency
    plant : Plant or None  overrides num/den (scope cases)
    """

    label: str
    category: str
    num: np.ndarray
    den: np.ndarray
    k_fb: float
    mu: int
    band: tuple | None = None
    noise: float = 0.0
    seed: int = 0
    expect: str = "identify"
    max_time: float = 3000.0
    plant: object = None


#: The audit's plants (issue 17) and the two of the earlier study, with the audit's gains.
AUDIT_PLANTS = (
    ("audit wide band", "wide band", np.polymul([1, 0.2], [1, 20]), np.polymul([1, 0.1], [1, 50]), 5.0),
    ("audit third order", "third order", np.array([1.5, 4, 7, 3.0]), np.array([1, 3, 5, 2.5]), 3.0),
    ("audit non-minimum phase", "non-minimum phase", np.array([1, 2, -3.0]), np.array([1, 3, 2.0]), 0.5),
    ("audit lightly damped", "lightly damped", np.array([4.0]), np.array([1, 0.2, 4.0]), 5.0),
    ("001 Section V", "biproper", np.array(SUGIMOTO_PLANT[0]), np.array(SUGIMOTO_PLANT[1]), 5.0),
    ("issue 11", "biproper", np.array(ISSUE_PLANT[0]), np.array(ISSUE_PLANT[1]), 5.0),
)

_GAINS = (5.0, 2.0, 1.0, 0.5, 0.2)


def _stabilizing_gain(num, den) -> float:
    """The first of 5, 2, 1, 0.5, 0.2 that stabilizes the loop (drawing the set may use the plant)."""
    for k in _GAINS:
        if np.max(np.roots(np.polyadd(den, k * np.asarray(num))).real) < -1e-3:
            return k
    raise ValueError("no gain of the list stabilizes the drawn plant")


def _draw(gen, category: str):
    """(num, den) of one drawn plant of a category (stable poles; zeros as the category says)."""
    def real(lo, hi, n):
        return -10 ** gen.uniform(lo, hi, n)

    def pair(wn, zeta):
        p = wn * (-zeta + 1j * np.sqrt(1 - zeta ** 2))
        return [p, np.conj(p)]
    n0 = gen.uniform(0.5, 3.0)
    if category == "lightly damped":
        poles = pair(10 ** gen.uniform(-0.3, 0.7), gen.uniform(0.02, 0.08)) + list(real(-0.3, 0.7, 1))
        zeros = real(-0.3, 0.7, 3)
    elif category == "lightly damped, strictly proper":
        poles = pair(10 ** gen.uniform(-0.3, 0.7), gen.uniform(0.02, 0.08))
        zeros = []
    elif category == "wide band":
        poles = list(real(-1.0, -0.5, 1)) + list(real(0.3, 0.8, 1)) + list(real(1.3, 1.7, 1))
        zeros = list(real(-0.8, -0.3, 1)) + list(real(0.5, 1.0, 1)) + list(real(1.0, 1.5, 1))
    elif category == "non-minimum phase":
        poles = pair(10 ** gen.uniform(-0.2, 0.6), gen.uniform(0.3, 0.8)) + list(real(-0.3, 0.7, 1))
        zeros = [10 ** gen.uniform(0.0, 0.7)] + list(real(-0.3, 0.7, 2))
    elif category == "third order":
        poles = pair(10 ** gen.uniform(-0.3, 0.7), gen.uniform(0.2, 0.9)) + list(real(-0.5, 1.0, 1))
        zeros = real(-0.5, 1.0, 3)
    elif category == "fourth order":
        poles = pair(10 ** gen.uniform(-0.3, 0.3), gen.uniform(0.2, 0.7)) + \
            pair(10 ** gen.uniform(0.4, 1.0), gen.uniform(0.2, 0.7))
        zeros = real(-0.5, 1.0, 4)
    elif category == "strictly proper, relative degree 1":
        poles = pair(10 ** gen.uniform(-0.3, 0.7), gen.uniform(0.2, 0.9)) + list(real(-0.5, 1.0, 1))
        zeros = real(-0.5, 1.0, 2)
    elif category == "strictly proper, relative degree 2":
        poles = pair(10 ** gen.uniform(-0.3, 0.7), gen.uniform(0.3, 0.9)) + list(real(-0.5, 1.0, 1))
        zeros = real(-0.5, 1.0, 1)
    else:  # pragma: no cover
        raise ValueError(category)
    num = n0 * np.real(np.poly(zeros)) if len(zeros) else np.array([n0 * 10 ** gen.uniform(0, 1)])
    return num, np.real(np.poly(poles))


#: Categories of the drawn set, and how many of each.
CATEGORIES = (("lightly damped", 2), ("lightly damped, strictly proper", 1), ("wide band", 2),
              ("non-minimum phase", 2), ("third order", 2), ("fourth order", 2),
              ("strictly proper, relative degree 1", 1), ("strictly proper, relative degree 2", 1))
#: Sensor noise of the noisy rows (1 % of the test sinusoid's amplitude).
NOISE_STD = 0.01


def unknown_plant_cases(seed: int = 17, noisy: bool = True) -> list[UnknownCase]:
    """The hidden-style set: the audit's plants, drawn plants per category, refusal cases; each
    identifiable plant also once with sensor noise (std :data:`NOISE_STD`) when ``noisy``."""
    from fel_mj.lti.plant import Plant

    gen = np.random.default_rng(seed)
    cases = []
    for label, cat, num, den, k in AUDIT_PLANTS:
        cases.append(UnknownCase(label, cat, np.asarray(num, float), np.asarray(den, float), k, len(den) - 1))
    for cat, n in CATEGORIES:
        for i in range(n):
            num, den = _draw(gen, cat)
            cases.append(UnknownCase(f"{cat} #{i}", cat, num, den, _stabilizing_gain(num, den), len(den) - 1))
    # an unstable plant that K_fb stabilizes: inside the method at single frequencies
    cases.append(UnknownCase("unstable, stabilized by K_fb", "unstable plant", np.array([1.0, 2.0]),
                             np.array([1.0, -1.0]), 2.0, 1))
    if noisy:
        cases += [UnknownCase(c.label + ", noise", c.category, c.num, c.den, c.k_fb, c.mu, noise=NOISE_STD, seed=i)
                  for i, c in enumerate(list(cases))]
    nmp = AUDIT_PLANTS[2]
    refusals = [
        UnknownCase("K_fb does not stabilize", "refusal", np.array([1.0, 1.0]), np.array([1.0, -0.5, 2.0]), 0.1, 2,
                    expect="closed_loop_unstable"),
        UnknownCase("non-minimum phase, band where Re T < 0", "refusal", nmp[2], nmp[3], nmp[4], 2,
                    band=(0.05, 0.4), expect="positive_real"),
        UnknownCase("lightly damped, max_time too short", "refusal", np.array([4.0]), np.array([1, 0.2, 4.0]), 5.0,
                    2, band=(1.0, 10.0), max_time=150.0, expect="time"),
        UnknownCase("third order given as mu = 2", "refusal", np.array([1.5, 4, 7, 3.0]), np.array([1, 3, 5, 2.5]),
                    3.0, 2, expect="order"),
        UnknownCase("discrete-time plant", "refusal", np.array([1.0, 0.2]), np.array([1.0, 0.3]), 0.5, 1,
                    expect="scope", plant=Plant.tf([1.0, 0.2], [1.0, 0.3], dt=0.05)),
        UnknownCase("2 x 2 plant", "refusal", np.array([1.0]), np.array([1.0, 1.0]), 1.0, 1, expect="scope",
                    plant=Plant.ss(-np.eye(2), np.eye(2), np.eye(2), np.eye(2))),
    ]
    return cases + refusals


def run_unknown_case(case: UnknownCase, dt: float = 1e-3) -> dict:
    """Identify one case with the tool's own settings; the row of the study table."""
    import time as _time

    from fel_mj.lti.identification import identify_by_fel
    from fel_mj.lti.identification_plan import IdentificationRefused, fit_sensitivity
    from fel_mj.lti.plant import Plant

    P = case.plant if case.plant is not None else Plant.tf(case.num, case.den)
    c0 = _time.process_time()
    row = dict(label=case.label, category=case.category, num=case.num, den=case.den, k_fb=case.k_fb, mu=case.mu,
               noise=case.noise, expect=case.expect, band=case.band)
    try:
        ident = identify_by_fel(P, k_fb=case.k_fb, mu=case.mu, band=case.band, dt=dt, max_time=case.max_time,
                                output_noise_std=case.noise, rng=case.seed)
    except IdentificationRefused as exc:
        row.update(outcome="refused", condition=exc.condition, message=str(exc), cpu=_time.process_time() - c0)
        return row
    if ident.estimate.mu != len(case.den) - 1:
        row.update(outcome="identified with the wrong order", cpu=_time.process_time() - c0,
                   message=f"fitted order {ident.estimate.mu}, true {len(case.den) - 1}")
        return row
    err = siso_coefficient_errors(ident.estimate, case.num, case.den)
    row.update(outcome="identified", max_rel=err["max_rel"], max_abs=err["max_abs"], cpu=_time.process_time() - c0,
               experiment=ident.experiment_time, probe=ident.plan.probe_time,
               frequencies=[r.w for r in ident.runs], k_scales=[r.plan.k_scale for r in ident.runs],
               retries=sum(len(r.attempts) - 1 for r in ident.runs), converged=sum(r.converged for r in ident.runs),
               est_num=ident.estimate.num, est_den=ident.estimate.den,
               kappa=fit_sensitivity(case.num, case.den, [r.w for r in ident.runs]),
               predicted=ident.plan.predicted_error,
               pq=max(abs(r.xi[0] * P.freqresp([r.w]).ravel()[0] - 1) for r in ident.runs))
    return row


def unknown_plant_study(seed: int = 17, noisy: bool = True, dt: float = 1e-3, progress=None) -> list[dict]:
    """Every case of :func:`unknown_plant_cases`, identified (or refused) by the tool's own settings."""
    rows = []
    for case in unknown_plant_cases(seed, noisy):
        rows.append(run_unknown_case(case, dt=dt))
        if progress is not None:
            progress(rows[-1])
    return rows


def format_unknown(rows: list[dict]) -> str:
    """Markdown tables of :func:`unknown_plant_study`: identified plants, then refusals."""
    ok = [r for r in rows if r["outcome"] == "identified"]
    L = ["| plant | num / den | K_fb | noise | worst rel. coef. error | the plan expected | max abs(PQ-1) "
         "| kappa (37) | test w [rad/s] (K_fb x) | experiment [s] | of it probe [s] | CPU [s] |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in ok:
        ws = ", ".join(f"{w:.3g}" + (f" (x{k:g})" if k != 1 else "") for w, k in zip(r["frequencies"], r["k_scales"]))
        exp_ = f"{r['predicted']:.1e}" if r["noise"] > 0 else "-"
        L.append(f"| {r['label']} | {_tf(r['num'], r['den'])} | {r['k_fb']:g} | {r['noise']:g} | {r['max_rel']:.1e} | "
                 f"{exp_} | {r['pq']:.1e} | {r['kappa']:.0f} | {ws} | {r['experiment']:.0f} | {r['probe']:.0f} | {r['cpu']:.2f} |")
    clean = [r for r in ok if r["noise"] == 0]
    noisy = [r for r in ok if r["noise"] > 0]
    L.append("")
    for name, sel in (("noise-free", clean), ("with noise", noisy)):
        if sel:
            e = np.array([r["max_rel"] for r in sel])
            L.append(f"- {name}: {len(sel)} plants, worst relative coefficient error: max {e.max():.2g}, median "
                     f"{np.median(e):.2g}; {int(np.sum(e <= 1e-3))}/{len(sel)} at or below 0.1 %; experiment time "
                     f"median {np.median([r['experiment'] for r in sel]):.0f} s (max "
                     f"{max(r['experiment'] for r in sel):.0f}), CPU median {np.median([r['cpu'] for r in sel]):.2f} s "
                     f"(max {max(r['cpu'] for r in sel):.2f})")
    wrong = [r for r in rows if r["expect"] == "identify" and r["outcome"] != "identified"]
    for r in wrong:
        L.append(f"- {r['label']}: {r['outcome']}: {r.get('message', '')}")
    ref = [r for r in rows if r["expect"] != "identify"]
    if ref:
        L += ["", "| case | expected | outcome | condition | the one line | CPU [s] |", "|---|---|---|---|---|---|"]
        for r in ref:
            L.append(f"| {r['label']} | {r['expect']} | {r['outcome']} | {r.get('condition', '-')} | "
                     f"{r.get('message', '-')} | {r['cpu']:.2f} |")
    return "\n".join(L) + "\n"
