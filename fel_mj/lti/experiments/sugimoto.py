"""Reproduction of 001 Section V: insufficient excitation and plant estimation by frequency response.

K. Sugimoto, B. Alali, K. Hirata, "MIMO-FEL: insufficient excitation and plant parameter
estimation by frequency response", Section V (Figs. 4-7).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult
from fel_mj.lti.excitation import DEFAULT_RANK_RTOL, Excitation, excitation
from fel_mj.lti.identification import (
    ConventionalIdentification,
    FelIdentification,
    fit_left_factorization,
    identify_by_closed_loop_response,
    identify_by_fel,
    phasor,
    plant_from_closed_loop,
    points_from_response,
    siso_coefficient_errors,
    whole_period_window,
)

__all__ = ["SugimotoResult", "sugimoto_section5", "printed_q_rounding", "exponential_decay", "PAPER_P_FEL", "PAPER_P_CON", "PAPER_Q1", "PAPER_Q2", "PAPER_M",
           "ALPHA_SWEEP", "M_WINDOWS"]

# 001 Section V, as printed: (num, den), highest power first
PLANT_NUM, PLANT_DEN = (1.0, 3.0, 2.0), (1.0, 7.0, 12.0)
PAPER_P_FEL = ((1.0, 2.8387, 1.8611), (1.0, 6.8567, 11.1334))
PAPER_P_CON = ((1.0, 3.405, 2.5697), (1.0, 7.15, 14.51))
PAPER_Q1 = ((3.421, 16.77, 18.28), (1.0, 5.428, 1.232))
PAPER_Q2 = ((1.66, 7.978, 10.6), (1.0, 2.666, 0.3708))
FILTER_POLY = (1.0, 5.0, 5.0)   # A_f = [0 1; -5 -5]: d(s) = s^2 + 5 s + 5
K_FB = 5.0
FREQUENCIES = (1.0, 2.0)        # [rad/s]
BUDGETS = (20.0, 40.0)          # t_1, t_2 [s]
M_WINDOW = 100.0                # [s]: 001's printed M has M_55 = int_0^100 sin^2 = 50.2183
ALPHA = 3.5                     # not printed in 001; reproduces the printed Q_Theta1, Q_Theta2
LONG_BUDGET = 80.0              # [s] per frequency, for the "more time" claim
LONG_TOL = 1e-5                 # error and Q change per period that stop those longer runs
ALPHA_SWEEP = (2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0)  # alphas of the "beats the paper" sweep
M_WINDOWS = (50.0, 100.0, 200.0)  # [s]: M's spectrum over these windows shows which directions grow
PAPER_M = np.array([[1.2161, 0.012, 3.8782, 3.0599, 4.9343],
                    [0.012, 1.2022, -2.9742, 3.8524, 6.0719],
                    [3.8782, -2.9742, 20.1335, 0.1532, 0.6543],
                    [3.0599, 3.8524, 0.1532, 20.1224, 31.5214],
                    [4.9343, 6.0719, 0.6543, 31.5214, 50.2183]])  # 001 Section V-A


#: last-digit units of the printed Q_Theta1, Q_Theta2 coefficients (num 3, den tail 2 each; den[0] = 1 exact)
_Q_UNITS = np.array([1e-3, 1e-2, 1e-2, 1e-3, 1e-3, 1e-2, 1e-3, 1e-1, 1e-3, 1e-4])


def _p_from_printed(v) -> np.ndarray:
    """(n1, n2, d1, d2) from eq. (37) fed with Q coefficients v = [Q1 num(3), Q1 den tail(2), Q2 num(3), Q2 den tail(2)]."""
    w1, w2 = FREQUENCIES
    s1, s2 = 1j * w1, 1j * w2
    q1 = (v[0] * s1 * s1 + v[1] * s1 + v[2]) / (s1 * s1 + v[3] * s1 + v[4])
    q2 = (v[5] * s2 * s2 + v[6] * s2 + v[7]) / (s2 * s2 + v[8] * s2 + v[9])
    a1, a2, b1, b2 = q1.real, q2.real, q1.imag, q2.imag
    # the system below 001 eq. (39), unknowns (d1, d2, n1, n2) (the general eq. (37) gives the same:
    # tests/test_lti_identification.py); solved directly, it is called a few thousand times
    A = np.array([[w1, 0, -a1 * w1, -b1], [w2, 0, -a2 * w2, -b2], [0, 1, b1 * w1, -a1], [0, 1, b2 * w2, -a2]])
    rhs = np.array([-b1 * w1 ** 2, -b2 * w2 ** 2, w1 ** 2 - a1 * w1 ** 2, w2 ** 2 - a2 * w2 ** 2])
    d1, d2, n1, n2 = np.linalg.solve(A, rhs)
    return np.array([n1, n2, d1, d2])


def min_max_solution(J, b) -> np.ndarray:
    r"""The x of least max_i |x_i| with J x = b (J (m, n) of rank m < n): the linear program, solved by its dual.

    .. math:: \min_x \|x\|_\infty \;\text{s.t.}\; Jx = b \quad = \quad
        \max_y \; b^T y \;\text{s.t.}\; \|J^T y\|_1 \le 1 .

    The dual's polytope has its vertices where m - 1 components of J^T y vanish, so its maximum is
    the largest |b^T v| / ||J^T v||_1 over the null vectors v of every m - 1 rows of J^T (for J 4 x 10,
    120 choices). By complementary slackness x_i = t sign((J^T y)_i) where (J^T y)_i != 0, and the rest
    of x solves J x = b. (Exact, and without scipy.optimize, which would cost ``reproduce`` 0.1-0.3 s to import.)
    """
    import itertools

    J = np.asarray(J, float)
    b = np.asarray(b, float)
    m, n = J.shape
    A = J.T
    best, best_y = -1.0, None
    for S in itertools.combinations(range(n), m - 1):
        _, sv, vt = np.linalg.svd(A[list(S)])
        if sv[-1] < 1e-12 * max(1.0, sv[0]):
            continue
        v = vt[-1]
        norm1 = float(np.abs(A @ v).sum())
        if norm1 <= 0:
            continue
        val = abs(float(b @ v)) / norm1
        if val > best:
            best, best_y = val, np.sign(float(b @ v)) * v / norm1
    t = best
    g = A @ best_y
    free = np.abs(g) <= 1e-9 * np.abs(g).max()
    x = np.where(free, 0.0, t * np.sign(g))
    if free.any():
        x[free], *_ = np.linalg.lstsq(J[:, free], b - J[:, ~free] @ x[~free], rcond=None)
    return x


def printed_q_rounding() -> dict:
    """How far 001's printed P_FEL is determined by its printed Q_Theta1, Q_Theta2 (four significant digits).

    * ``cond``: condition number of the 4x4 system below 001 eq. (39) at the printed Q's.
    * ``err_printed_q``: max |coefficient error| of the P that the printed Q's give (eq. (37)).
    * ``err_range``: the least and largest such error when every printed coefficient moves by at
      most half a unit of its last digit (the rounding): the largest over the 1024 corners of
      that box, the least over 1500 seeded uniform draws inside it.
    * ``units_to_printed``: the smallest max |change|, in units of each last digit, that makes
      the Q's give the printed P_FEL to its printed digits (min-max by successive linear
      programs, :func:`min_max_solution`; ``units_residual`` is what is left, below half a unit of P_FEL's last digit).

    Returns
    -------
    dict
    """
    import itertools

    v0 = np.r_[PAPER_Q1[0], PAPER_Q1[1][1:], PAPER_Q2[0], PAPER_Q2[1][1:]]
    true = np.r_[PLANT_NUM[1:], PLANT_DEN[1:]]
    target = np.r_[PAPER_P_FEL[0][1:], PAPER_P_FEL[1][1:]]
    u = _Q_UNITS

    def err(x):
        return float(np.abs(_p_from_printed(v0 + u * x) - true).max())

    q1 = np.polyval(PAPER_Q1[0], 1j) / np.polyval(PAPER_Q1[1], 1j)
    q2 = np.polyval(PAPER_Q2[0], 2j) / np.polyval(PAPER_Q2[1], 2j)
    (a1, a2), (b1, b2), (w1, w2) = np.array([q1, q2]).real, np.array([q1, q2]).imag, FREQUENCIES
    A = np.array([[w1, 0, -a1 * w1, -b1], [w2, 0, -a2 * w2, -b2],
                  [0, 1, b1 * w1, -a1], [0, 1, b2 * w2, -a2]])   # the system below 001 eq. (39)
    hi = max(err(0.5 * np.array(c)) for c in itertools.product((-1.0, 1.0), repeat=u.size))
    gen = np.random.default_rng(0)
    lo = min(err(gen.uniform(-0.5, 0.5, u.size)) for _ in range(1500))
    x = np.zeros(u.size)
    for _ in range(15):            # min t s.t. J dx = residual, |x_i| <= t (linearized, iterated)
        r = target - _p_from_printed(v0 + u * x)
        J = np.column_stack([(_p_from_printed(v0 + u * (x + 1e-7 * e_i)) - _p_from_printed(v0 + u * x)) / 1e-7
                             for e_i in np.eye(u.size)])
        x = min_max_solution(J, r + J @ x)
    resid = float(np.abs(target - _p_from_printed(v0 + u * x)).max())
    return dict(cond=float(np.linalg.cond(A)), err_printed_q=err(np.zeros(u.size)), err_range=(lo, hi),
                units_to_printed=float(np.abs(x).max()), units_residual=resid)


def _max_abs_error(num_den) -> float:
    num, den = num_den
    errs = [abs(a - b) for a, b in zip(num[1:], PLANT_NUM[1:])] + [abs(a - b) for a, b in zip(den[1:], PLANT_DEN[1:])]
    return float(max(errs))


def _band_below(a, e, level: float):
    """[a_lo, a_hi] where e(a) < level, the edges by interpolating log e linearly in a (None if nowhere).

    The first contiguous band around the best grid point.
    """
    below = e < level
    if not below.any():
        return None
    i = j = int(np.argmin(e))
    while i > 0 and below[i - 1]:
        i -= 1
    while j < a.size - 1 and below[j + 1]:
        j += 1

    def cross(k0, k1):
        l0, l1 = np.log(e[k0]), np.log(e[k1])
        return float(a[k0] + (np.log(level) - l0) / (l1 - l0) * (a[k1] - a[k0]))
    lo = cross(i - 1, i) if i > 0 else float(a[i])
    hi = cross(j, j + 1) if j < a.size - 1 else float(a[j])
    return lo, hi


def exponential_decay(t, e, w: float):
    """The error's amplitude at w per one-period window (windows every half period) and its exponential fit.

    Theorem 1 of 001 bounds ||e(t)|| <= phi exp(-sigma t): the lock-in amplitude |E(jw)| of e over
    one-period windows is fitted by log |E| = a - sigma t over the windows from the largest one on.

    Returns
    -------
    (mid-times (K,) [s], amplitudes (K,), sigma [1/s], R^2 of the fit)
    """
    t = np.asarray(t, float)
    e = np.asarray(e, float).reshape(t.size, -1)[:, 0]
    per = 2 * np.pi / w
    starts = np.arange(0.0, t[-1] - t[0] - per + 1e-9, per / 2) + t[0]
    amps = np.array([abs(phasor(e, t, w, (t >= a - 1e-12) & (t <= a + per + 1e-12))) for a in starts])
    mids = starts + per / 2
    k = int(np.argmax(amps))
    if amps.size - k < 3:
        return mids, amps, float("nan"), float("nan")
    y = np.log(amps[k:])
    A = np.polyfit(mids[k:], y, 1)
    ss = np.sum((y - y.mean()) ** 2)
    r2 = 1.0 - np.sum((y - np.polyval(A, mids[k:])) ** 2) / ss if ss > 0 else 1.0
    return mids, amps, float(-A[0]), float(r2)


def _spread(e) -> str:
    """Per-seed spread of coefficient errors: min-max, median, mean (issue 11: not the mean alone)."""
    e = np.asarray(e, dtype=float)
    if e.size == 0:
        return "no seeds"
    return f"min {e.min():.2g}, median {np.median(e):.2g}, max {e.max():.2g}, mean {e.mean():.2g}"


def _tf_str(num, den, var: str = "s") -> str:
    def poly(c):
        c = list(c)
        terms = []
        for k, a in enumerate(c):
            p = len(c) - 1 - k
            mon = "" if p == 0 else (var if p == 1 else f"{var}^{p}")
            if mon and a == 1:
                terms.append(mon)
            else:
                terms.append(f"{a:.4g}{mon}" if mon else f"{a:.4g}")
        return " + ".join(terms).replace("+ -", "- ")
    return f"({poly(num)})/({poly(den)})"


@dataclass(frozen=True, eq=False)
class SugimotoResult(ExperimentResult):
    """Outcome of :func:`sugimoto_section5` (``name``, ``title``, ``rows``, ``plot(path)``).

    Attributes
    ----------
    fel, conventional : FelIdentification, ConventionalIdentification
        Noise-free runs.
    fel_noisy, conventional_noisy : tuple of the same
        With seeded sensor noise, one per seed.
    excitation : Excitation
        Of eta over [0, M_WINDOW] s at omega_1.
    settings : dict
        The resolved choices (alpha, dt, tol, noise, seeds, the Feedforward) and the
        coefficient errors.
    """

    fel: FelIdentification | None = field(default=None, repr=False)
    conventional: ConventionalIdentification | None = field(default=None, repr=False)
    fel_noisy: tuple = field(default=(), repr=False)
    conventional_noisy: tuple = field(default=(), repr=False)
    excitation: Excitation | None = field(default=None, repr=False)
    settings: dict = field(default_factory=dict, repr=False)

    def _draw(self):
        """Figs. 4-7 of 001 in one figure: errors, learned inverses and estimates (Bode magnitude and
        phase, as 001's Figs. 5-6 are), estimation errors."""
        from fel_mj.lti.experiments._result import envelope, lean, new_figure

        fig, ax = new_figure(3, 2, (11, 11))
        for run, ls in zip(self.fel.runs, ("-", "--")):
            res = run.result
            ax[0, 0].plot(*envelope(res.t, np.asarray(res.e)[:, 0], 1000), ls, lw=0.8, label=f"e, w = {run.w:g} rad/s")
        ax[0, 0].set(xlabel="t [s]", ylabel="e [-]", title="Fig. 4: tracking errors, noise-free")
        ax[0, 0].legend()
        w = np.logspace(-1, 2, 200)
        s = 1j * w
        Ptrue = np.polyval(PLANT_NUM, s) / np.polyval(PLANT_DEN, s)
        ff = self.settings["ff"]

        def deg(x):
            return np.degrees(np.unwrap(np.angle(x)))
        ax[1, 0].semilogx(w, 20 * np.log10(np.abs(Ptrue)), "k-", lw=1, label="P")
        ax[1, 1].semilogx(w, deg(Ptrue), "k-", lw=1, label="P")
        for run, ls in zip(self.fel.runs, ("--", ":")):
            inv = 1 / ff.freqresp(run.theta, w)
            ax[1, 0].semilogx(w, 20 * np.log10(np.abs(inv)), ls, label=f"1/Q_Theta, learned at w = {run.w:g}")
            ax[1, 1].semilogx(w, deg(inv), ls, label=f"1/Q_Theta, learned at w = {run.w:g}")
            ax[1, 0].plot(run.w, 20 * np.log10(abs(1 / run.xi[0])), "ko", ms=4)
            ph = np.degrees(np.angle(1 / run.xi[0]))
            ax[1, 1].plot(run.w, ph + 360 * np.round((np.interp(run.w, w, deg(inv)) - ph) / 360), "ko", ms=4)
        ax[1, 0].set(xlabel="w [rad/s]", ylabel="|.| [dB]", title="Fig. 5: P and the learned inverses, magnitude")
        ax[1, 1].set(xlabel="w [rad/s]", ylabel="phase [deg]", title="Fig. 5: phase")
        ax[1, 0].legend(fontsize=8)
        Pf = self.fel.estimate.freqresp(w)[:, 0, 0]
        Pc = self.conventional.estimate.freqresp(w)[:, 0, 0]
        pp = np.polyval(PAPER_P_FEL[0], s) / np.polyval(PAPER_P_FEL[1], s)
        pc = np.polyval(PAPER_P_CON[0], s) / np.polyval(PAPER_P_CON[1], s)
        for val, st, lab in ((Ptrue, "k-", "P"), (Pf, "b--", "P_FEL (here)"), (Pc, "r-.", "P_con (here, lock-in)"),
                             (pp, "b:", "P_FEL (paper)"), (pc, "r:", "P_con (paper)")):
            lw = 0.8 if "paper" in lab else 1.2
            ax[2, 0].semilogx(w, 20 * np.log10(np.abs(val)), st, lw=lw, label=lab)
            ax[2, 1].semilogx(w, deg(val), st, lw=lw, label=lab)
        ax[2, 0].set(xlabel="w [rad/s]", ylabel="|P| [dB]", title="Fig. 6: true and estimated plants, magnitude")
        ax[2, 1].set(xlabel="w [rad/s]", ylabel="phase [deg]", title="Fig. 6: phase")
        ax[2, 0].legend(fontsize=8)
        curves = [(Pf, "b-", "FEL"), (Pc, "r-", "conventional"), (pp, "b:", "FEL (paper)"),
                  (pc, "r:", "conventional (paper)")]
        if self.fel_noisy:
            curves += [(self.fel_noisy[0].estimate.freqresp(w)[:, 0, 0], "b--", "FEL, noise (seed 0)"),
                       (self.conventional_noisy[0].estimate.freqresp(w)[:, 0, 0], "r--",
                        "conventional, noise (seed 0)")]
        for val, st, lab in curves:
            ax[0, 1].loglog(w, np.maximum(np.abs(Ptrue - val), 1e-16), st, lw=0.9, label=lab)
        ax[0, 1].set(xlabel="w [rad/s]", ylabel="|P - P_est|", title="Fig. 7: estimation error")
        ax[0, 1].legend(fontsize=8)
        lean(*ax.ravel())
        fig.suptitle(self.title)
        fig.subplots_adjust(left=0.07, right=0.985, bottom=0.05, top=0.94, hspace=0.35, wspace=0.2)
        return fig


def sugimoto_section5(*, alpha: float = ALPHA, dt: float = 1e-3, tol: float = 1e-3, noise_std: float = 0.01,
                      seeds: int = 4, k_fb_model_error: float = 0.1,
                      alpha_sweep=ALPHA_SWEEP) -> SugimotoResult:
    """001 Section V (Figs. 4-7): FEL with one sinusoid at a time, then plant estimation.

    Plant, controller and filter as printed: :math:`P(s) = (s^2+3s+2)/(s^2+7s+12)`,
    :math:`K_{fb} = 5`, :math:`A_f = [0\\;1; -5\\;-5]`, :math:`B_f = [0; 1]`,
    :math:`r_i = \\sin(\\omega_i t)`, :math:`\\omega = 1, 2` rad/s, learning law 001 eq. (7),
    Theta(0) = 0. The paper does not print alpha: alpha = 3.5 reproduces the printed
    Q_Theta1 (at t_1 = 20 s) and Q_Theta2 (at t_2 = 40 s) to within 0.022 in every coefficient,
    so we take it as the paper's.

    * Fig. 4: the errors vanish; rows give |E(j w)| / |R| over the last period of each budget.
    * Eq. (22): M over [0, 100] s at omega_1 (the window the printed M implies:
      M_55 = int_0^100 sin^2 t dt = 50.2183), its eigenvalues and rank at
      :data:`~fel_mj.lti.excitation.DEFAULT_RANK_RTOL`. The printed "rank 4" is a property of
      that window, not of the signal: lambda_1, lambda_2 (the steady-state sinusoid, two
      directions) grow in proportion to the window, lambda_3..5 (transients of finite
      energy) do not, so the count above any relative threshold falls with a longer window.
      Measured lambda / lambda_1 over [0, 100] s: 1, 0.30, 3.1e-3, 1.4e-4, 2.9e-6, i.e.
      rank 4 at rtol 1e-4 (and over 50 s), rank 3 over 200 s. The spectrum over
      :data:`M_WINDOWS` is in ``settings["m_spectrum"]``.
    * The printed P_FEL and the printed Q_Theta1, Q_Theta2 agree up to rounding
      (:func:`printed_q_rounding`): fed to eq. (37) as printed, the Q's give
      (s^2+2.954s+1.960)/(s^2+6.958s+11.756), error 0.24; but the 4x4 system below eq. (39)
      has condition ~400, so moving every printed coefficient by at most half a unit of its
      last digit moves that error anywhere in about [0.002, 2.4], and changes of at most 1.1
      units reproduce the printed P_FEL to its printed digits. The printed Q's cannot confirm or refute the
      printed P_FEL, and the 0.053-against-0.867 comparison below carries little weight.
    * Section IV / Fig. 5-7: the FEL estimate (eqs. (35)-(39), N_0 = 1 known as in eq. (38)),
      each run stopped when the error at omega_i is below ``tol`` of the reference and
      Q(j omega_i) changes by less than ``tol`` per period (the default of
      :func:`~fel_mj.lti.identification.identify_by_fel`), at the latest at t_1, t_2; the
      omega_1 run has only 3 periods in t_1 = 20 s and never meets that test, so its Theta is
      the one at 20 s (the rows show each run's converged flag). The result depends on
      alpha, which 001 does not print: the sweep over ``alpha_sweep`` (same budgets) gives the
      band of alpha in which the estimate beats the paper's; set ``alpha_sweep=()`` to skip
      it. The conventional estimate (Section V-B) from the same budgets:
      no feedforward, T = Y/R by lock-in over the whole periods of each run's second half,
      P = T / (K (1 - T)), the same fit. Both noise-free and with seeded sensor noise
      (std ``noise_std`` on y, ``seeds`` seeds 0, 1, ...), and the conventional one again
      with a K_fb model off by ``k_fb_model_error`` (FEL's estimate uses no K_fb).
    """
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.simulate import simulate_fel

    plant = Plant.tf(PLANT_NUM, PLANT_DEN)
    ff = Feedforward(FILTER_POLY)
    kw = dict(k_fb=K_FB, frequencies=FREQUENCIES, mu=2, budget=BUDGETS, dt=dt, n0=1.0)
    fel = identify_by_fel(plant, ff, alpha=alpha, tol=tol, **kw)
    con = identify_by_closed_loop_response(plant, ff, **kw)
    # "if we take more time than t_1 and t_2 ... the estimation becomes better" (001 V-A):
    # a tighter stop and a longer budget
    fel_long = identify_by_fel(plant, ff, alpha=alpha, tol=LONG_TOL, **{**kw, "budget": LONG_BUDGET})
    fel_n, con_n = [], []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        fel_n.append(identify_by_fel(plant, ff, alpha=alpha, tol=tol, output_noise_std=noise_std, rng=rng, **kw))
        con_n.append(identify_by_closed_loop_response(plant, ff, output_noise_std=noise_std, rng=rng, **kw))
    # the conventional estimate with a wrong model of K_fb, from the same measured T
    k_wrong = K_FB * (1 + k_fb_model_error)
    pts_wrong = []
    for run in con.runs:
        pts_wrong += points_from_response([run.w], plant_from_closed_loop(run.T, k_wrong)[None])
    con_wrong = fit_left_factorization(pts_wrong, 2, n0=1.0)
    long = simulate_fel(plant, ff, k_fb=K_FB, reference=lambda t: np.sin(FREQUENCIES[0] * t),
                        t_final=max(M_WINDOWS), dt=dt, alpha=alpha, record_eta=True)
    ex_by_window = {}
    for tw in M_WINDOWS:
        sel = long.t <= tw + 1e-9
        ex_by_window[tw] = excitation(long.eta[sel], long.t[sel], rtol=DEFAULT_RANK_RTOL)
    ex = ex_by_window[M_WINDOW]
    sweep = {}
    for a in alpha_sweep:
        est = fel.estimate if a == alpha else identify_by_fel(plant, ff, alpha=a, tol=tol, **kw).estimate
        sweep[float(a)] = siso_coefficient_errors(est, PLANT_NUM, PLANT_DEN)["max_abs"]

    def err(est):
        return siso_coefficient_errors(est, PLANT_NUM, PLANT_DEN)["max_abs"]

    theta0 = ff.ideal_theta(plant)
    rows = []
    for run, tb, tag in zip(fel.runs, BUDGETS, ("1", "2")):
        res = run.result
        t = np.asarray(res.t)
        last = whole_period_window(t, run.w, periods=1)
        amp = abs(phasor(np.asarray(res.e)[:, 0], t, run.w, last))
        rows.append(ClaimRow(
            claim=f"Fig. 4: e_{tag} (w = {run.w:g} rad/s) vanishes by t_{tag}",
            paper=f"around t_{tag} = {tb:g} s",
            measured=f"|E(jw)|/|R| over the last period before {tb:g} s: {amp:.1e}",
            ok=bool(amp < 1e-2)))
    decays = [exponential_decay(r.result.t, r.result.e, r.w) for r in fel.runs]
    rows.append(ClaimRow(
        claim="Theorem 1: the tracking error converges exponentially (Fig. 4), not only its final value",
        paper="||e(t)|| <= phi exp(-sigma t), sigma > 0",
        measured="; ".join(f"w = {r.w:g}: |E(jw)| per period falls at sigma = {d[2]:.3g}/s (time constant "
                           f"{1 / d[2]:.3g} s; R^2 {d[3]:.3f} of the log-linear fit from the largest period on, "
                           f"{d[1].size} windows: {d[1].max():.2g} -> {d[1][-1]:.1g})"
                           for r, d in zip(fel.runs, decays)),
        ok=bool(all(d[2] > 0 and d[3] > 0.9 for d in decays))))
    for run, tag, printed in zip(fel.runs, ("1", "2"), (PAPER_Q1, PAPER_Q2)):
        gap = np.linalg.norm(run.theta - theta0) / np.linalg.norm(theta0)
        q_err = abs(run.xi[0] * plant.freqresp([run.w])[0] - 1)
        num, den = ff.theta_to_tf(run.theta)
        num, den = num / den[0], den / den[0]
        diff = float(np.max(np.abs(np.r_[num, den[1:]] - np.r_[printed[0], printed[1][1:]])))
        rows.append(ClaimRow(
            claim=f"Q_Theta{tag} is P^-1 at w_{tag} only (eq. (36)), Theta != Theta_0",
            paper=f"Q{tag} = {_tf_str(*printed)}",
            measured=f"{_tf_str(num, den)} (max coef diff {diff:.2g}); |PQ-1| = {q_err:.0e}; "
                     f"|Theta-Theta_0|/|Theta_0| = {gap:.2f}",
            ok=bool(q_err < 1e-2 and gap > 0.05 and diff < 0.05)))
    m_diff = float(np.max(np.abs(ex.M - PAPER_M)))
    lam = ex.eigenvalues
    grow = [ex_by_window[M_WINDOWS[-1]].eigenvalues[i] / ex_by_window[M_WINDOWS[0]].eigenvalues[i]
            for i in range(lam.size)]
    top2 = float(lam[:2].sum() / lam.sum())
    others = ", ".join(f"{ex_by_window[tw].rank} over {tw:g} s" for tw in M_WINDOWS if tw != M_WINDOW)
    shape_ok = top2 > 0.99 and min(grow[:2]) > 3.0 and max(grow[2:]) < 1.2   # 2 growing, 3 of finite energy
    rows.append(ClaimRow(
        claim="eq. (22)-(23): M of eta (w = 1, [0, 100] s) is rank deficient",
        paper="rank M = 4 (of 5)",
        measured=f"2 steady-state directions ({100 * top2:.2f}% of the trace) + 3 finite-energy transients; "
                 "lambda/lambda_1 = " + ", ".join(f"{v:.2g}" for v in lam / lam[0])
                 + f": rank {ex.rank} at rtol {ex.rtol:g} on the paper's [0, 100] s window ({others}); "
                 f"{M_WINDOWS[0]:g} -> {M_WINDOWS[-1]:g} s: lambda_1,2 x{min(grow[:2]):.1f}, lambda_3..5 "
                 f"x{min(grow[2:]):.2f}-{max(grow[2:]):.2f}; max |M - M_paper| = {m_diff:.2g}",
        ok=bool(ex.rank == 4 and m_diff < 0.1 and shape_ok)))
    paper_fel, paper_con = _max_abs_error(PAPER_P_FEL), _max_abs_error(PAPER_P_CON)
    e_fel, e_con = err(fel.estimate), err(con.estimate)
    e_fel_n = np.array([err(f.estimate) for f in fel_n])
    e_con_n = np.array([err(c.estimate) for c in con_n])

    def stops(runs):
        return ", ".join(f"w={r.w:g}: " + (f"stop met at {r.t_converged:.1f} s" if r.converged
                                           else f"stop not met, Theta at {r.t_converged:.0f} s") for r in runs)
    n_conv = [sum(f.converged for f in fn.runs) for fn in fel_n]
    a_s = np.array(sorted(sweep)) if sweep else np.array([alpha])
    e_s = np.array([sweep[a] for a in a_s]) if sweep else np.array([e_fel])
    band = _band_below(a_s, e_s, paper_fel)
    rows.append(ClaimRow(
        claim="P_FEL (no K_fb knowledge), max |coefficient error|, same budgets and stop, over alpha "
              f"(001 prints no alpha; alpha = {alpha:g} is the one that reproduces the printed Q_Theta1, Q_Theta2)",
        paper=f"{_tf_str(*PAPER_P_FEL)}: {paper_fel:.3g}",
        measured="coefficient error " + ", ".join(f"{a:g}: {e:.2g}" for a, e in zip(a_s, e_s))
                 + f" (median {np.median(e_s):.2g}); "
                 + (f"beats the paper for alpha in about [{band[0]:.1f}, {band[1]:.1f}], not outside"
                    if band else "never beats the paper")
                 + f"; at alpha = {alpha:g}: {_tf_str(fel.estimate.num, fel.estimate.den)}, {e_fel:.2g} ({stops(fel.runs)}); "
                 f"noise {noise_std:g}, {seeds} seeds: " + _spread(e_fel_n)
                 + f" ({sum(n_conv)}/{2 * seeds} runs met the stop)",
        ok=bool(band is not None and band[0] <= alpha <= band[1])))
    rnd = printed_q_rounding()
    lo, hi = rnd["err_range"]
    rows.append(ClaimRow(
        claim="the printed P_FEL follows from the printed Q_Theta1, Q_Theta2 (eq. (37))",
        paper=f"Q's of 4 significant digits, {_tf_str(*PAPER_P_FEL)}",
        measured=f"as printed the Q's give error {rnd['err_printed_q']:.2f} (not {paper_fel:.3g}); the system below "
                 f"eq. (39) has condition {rnd['cond']:.0f}: within half a unit of every last digit the error "
                 f"ranges over [{lo:.1g}, {hi:.2g}], and changes of at most {rnd['units_to_printed']:.2f} units "
                 f"of the last digits give the printed P_FEL to its digits: agreement up to rounding",
        ok=bool(lo < paper_fel < hi and rnd["units_to_printed"] < 2.0 and rnd["units_residual"] < 5e-5)))
    e_long = err(fel_long.estimate)
    rows.append(ClaimRow(
        claim="more time gives a better FEL estimate",
        paper="better if we take more time than t_1, t_2",
        measured=f"{e_fel:.2g} with ({BUDGETS[0]:g}, {BUDGETS[1]:g}) s; {e_long:.2g} stopping at an error and "
                 f"a Q change < {LONG_TOL:g} ({stops(fel_long.runs)})",
        ok=bool(e_long < e_fel)))
    rows.append(ClaimRow(
        claim="P_con (1DOF, lock-in, K_fb known), max |coefficient error|, same budget",
        paper=f"{_tf_str(*PAPER_P_CON)}: {paper_con:.3g}",
        measured=f"{_tf_str(con.estimate.num, con.estimate.den)}: {e_con:.1g}; noise {noise_std:g}, {seeds} seeds: "
                 + _spread(e_con_n) + f"; K_fb model {100 * k_fb_model_error:+.0f}%: {err(con_wrong):.2g}",
        ok=bool(e_con < paper_con)))
    mean_f, mean_c = (float(e_fel_n.mean()), float(e_con_n.mean())) if e_fel_n.size else (np.nan, np.nan)
    rows.append(ClaimRow(
        claim="V-C: the FEL estimate is better than the conventional one",
        paper=f"yes ({paper_fel:.3g} vs {paper_con:.3g})",
        measured=f"not against an exact lock-in: {e_fel:.2g} vs {e_con:.1g} noise-free; with noise "
                 f"{noise_std:g} FEL is better in {int(np.sum(e_fel_n < e_con_n))} of {seeds} seeds (per seed FEL/con: "
                 + ", ".join(f"{a:.2g}/{b:.2g}" for a, b in zip(e_fel_n, e_con_n))
                 + f"; means {mean_f:.2g}/{mean_c:.2g}); FEL wins outright only when K_fb is "
                 f"{100 * k_fb_model_error:.0f}% off ({err(con_wrong):.2g})",
        ok=bool(e_fel < e_con and (e_fel_n.size == 0 or mean_f < mean_c)),
        finding="001's conventional estimate (error 2.51) is far worse than a least-squares lock-in over "
                "whole periods of the same 20 s + 40 s budget gives; with an exact K_fb the 1DOF method "
                "wins noise-free and on average with noise (the seeds split), FEL's advantage is that it "
                "needs no knowledge of K_fb (see the K_fb-off figure)"))
    settings = dict(alpha=alpha, dt=dt, tol=tol, noise_std=noise_std, seeds=seeds, k_fb=K_FB,
                    filter_poly=FILTER_POLY, frequencies=FREQUENCIES, budgets=BUDGETS, ff=ff,
                    coefficient_errors=dict(fel=e_fel, con=e_con, fel_noisy=e_fel_n.tolist(),
                                            con_noisy=e_con_n.tolist(), con_k_wrong=err(con_wrong),
                                            fel_long=e_long,
                                            paper_fel=paper_fel, paper_con=paper_con),
                    printed_q_rounding=rnd,
                    alpha_sweep=sweep, converged=[r.converged for r in fel.runs],
                    m_spectrum={tw: e.eigenvalues.copy() for tw, e in ex_by_window.items()},
                    m_windows=M_WINDOWS)
    return SugimotoResult(
        name="sugimoto_section5",
        title="001 Section V: FEL with insufficient excitation, plant estimation by frequency response",
        rows=rows, fel=fel, conventional=con, fel_noisy=tuple(fel_n), conventional_noisy=tuple(con_n),
        excitation=ex, settings=settings)
