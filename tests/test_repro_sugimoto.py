"""001 Section V reproduced: claims as assertions (sources: 001 Section V-A/B, printed numbers)."""

import numpy as np
import pytest

from fel_mj.lti.experiments.sugimoto import PAPER_M, sugimoto_section5


@pytest.fixture(scope="module")
def result():
    return sugimoto_section5()


def _row(result, start):
    rows = [r for r in result.rows if r.claim.startswith(start)]
    assert len(rows) == 1, start
    return rows[0]


def test_errors_vanish_within_the_papers_times(result):
    # 001 Fig. 4: e_1, e_2 vanish around t_1 = 20 s, t_2 = 40 s; bound: error amplitude at the test
    # frequency over the last period < 1e-2 of the reference's (measured 6e-4 and 6e-5)
    for run, budget in zip(result.fel.runs, (20.0, 40.0)):
        assert run.t_converged <= budget
    assert _row(result, "Fig. 4: e_1").ok and _row(result, "Fig. 4: e_2").ok


def test_learned_q_is_the_inverse_at_its_frequency_only(result):
    # eq. (36): P(jw_i) Q_Theta_i(jw_i) = 1 although Theta != Theta_0
    from fel_mj.lti.plant import Plant

    plant = Plant.tf([1, 3, 2], [1, 7, 12])
    ff = result.settings["ff"]
    theta0 = ff.ideal_theta(plant)
    for run in result.fel.runs:
        assert abs(run.xi[0] * plant.freqresp([run.w])[0] - 1) < 2e-3
        assert np.linalg.norm(run.theta - theta0) > 0.5 * np.linalg.norm(theta0)
        other = 3.0 - run.w  # the other test frequency: there Q_Theta_i is not the inverse
        assert abs(ff.freqresp(run.theta, [other])[0] * plant.freqresp([other])[0] - 1) > 1e-2


def test_alpha_3_5_reproduces_the_printed_q(result):
    # 001 prints Q_Theta1 = (3.421s^2+16.77s+18.28)/(s^2+5.428s+1.232) and Q_Theta2; alpha is not
    # printed: 3.5 reproduces both to 0.022 in every coefficient (measured), which is our evidence
    assert _row(result, "Q_Theta1").ok and _row(result, "Q_Theta2").ok


def test_correlation_matrix_spectrum_two_steady_directions_and_finite_transients(result):
    # The shape of M's spectrum (eta at w = 1, alpha = 3.5), not a rank count alone: one sinusoid in
    # steady state excites 2 directions, whose eigenvalues grow with the window; the other 3 carry
    # transient energy only, constant in the window. Measured lambda/lambda_1 over [0, 100] s:
    # 1, 0.30, 3.1e-3, 1.4e-4, 2.9e-6; from 50 to 200 s lambda_1,2 grow x4.1, lambda_3..5 x1.03-1.07.
    spec = result.settings["m_spectrum"]
    lam = spec[100.0]
    assert lam[:2].sum() / lam.sum() > 0.99
    assert lam[1] / lam[0] > 0.1                      # both steady-state directions are strong
    assert lam[2] / lam[1] < 0.05                     # the gap after them
    growth = spec[200.0] / spec[50.0]
    np.testing.assert_allclose(growth[:2], 4.0, rtol=0.1)      # energy of a sinusoid: proportional to the window
    np.testing.assert_allclose(growth[2:], 1.0, rtol=0.15)     # transients: finite energy
    # hence a relative-threshold rank depends on the window: at rtol 1e-4 it is 4 over 50 and 100 s, 3 over 200 s
    assert [int(np.sum(spec[tw] > 1e-4 * spec[tw][0])) for tw in (50.0, 100.0, 200.0)] == [4, 4, 3]


def test_correlation_matrix_reproduces_the_printed_m_and_its_rank(result):
    # 001 Section V-A prints M over [0, 100] s and rank 4: our M matches the printed one within
    # 0.073 (measured) on entries up to 50.2, and its rank at DEFAULT_RANK_RTOL = 1e-4 is 4
    ex = result.excitation
    assert ex.size == 5 and ex.rank == 4 and ex.rtol == 1e-4
    assert np.max(np.abs(ex.M - PAPER_M)) < 0.1
    # the r-only entries do not depend on the learning: they agree to the printed digits
    for i, j in ((0, 0), (0, 1), (1, 1), (0, 4), (1, 4), (4, 4)):
        assert ex.M[i, j] == pytest.approx(PAPER_M[i, j], abs=2e-3)
    assert _row(result, "eq. (22)").ok


def test_fel_estimate_beats_the_papers_in_the_same_budget(result):
    errs = result.settings["coefficient_errors"]
    # paper: P_FEL max |coefficient error| 0.867 (d2 = 11.1334 vs 12); ours measured 0.053
    assert errs["paper_fel"] == pytest.approx(12 - 11.1334, abs=1e-9)
    assert errs["fel"] < 0.1
    assert errs["fel"] < errs["paper_fel"]
    assert _row(result, "P_FEL (no K_fb").ok
    # the w1 run has 3 periods in t_1 = 20 s and never meets the stop test: the row must say so
    assert result.settings["converged"] == [False, True]
    assert "w=1: stop not met, Theta at 20 s" in _row(result, "P_FEL (no K_fb").measured


def test_beating_the_paper_holds_only_in_a_band_of_alpha(result):
    # 001 prints no alpha. Measured coefficient errors in the paper's budgets (paper 0.867):
    # 2: 6.7, 2.5: 1.5, 3: 0.22, 3.5: 0.053, 4: 0.18, 5: 0.48, 6: 0.87, 8: 2.1 -> band ~[2.6, 6.0].
    # The P_FEL row reports the whole range with the choice of alpha stated (issue 17), not one alpha
    sweep = result.settings["alpha_sweep"]
    paper = result.settings["coefficient_errors"]["paper_fel"]
    assert sweep[3.5] == result.settings["coefficient_errors"]["fel"]
    assert sweep[2.0] > paper and sweep[8.0] > paper               # outside the band it does not
    assert all(sweep[a] < paper for a in (3.0, 3.5, 4.0, 5.0))
    assert min(sweep, key=sweep.get) == 3.5
    row = _row(result, "P_FEL (no K_fb")
    assert row.ok and "beats the paper for alpha in about [2.6, 6.0], not outside" in row.measured
    assert "alpha = 3.5 is the one that reproduces the printed Q_Theta1, Q_Theta2" in row.claim
    for a in sweep:                                                # every alpha of the range is in the row
        assert f"{a:g}: " in row.measured
    assert not [r for r in result.rows if r.claim.startswith("P_FEL vs alpha")]   # merged into the one row


def test_tracking_error_converges_exponentially_not_only_finally(result):
    # 001 Theorem 1: ||e(t)|| <= phi exp(-sigma t). The lock-in amplitude of e per one-period window
    # (every half period) falls log-linearly from its largest window on: measured sigma = 0.40/s
    # (w = 1, R^2 0.958, 5 windows) and 0.24/s (w = 2, R^2 0.970, 24 windows)
    from fel_mj.lti.experiments.sugimoto import exponential_decay

    row = _row(result, "Theorem 1: the tracking error converges exponentially")
    assert row.ok
    for run in result.fel.runs:
        mids, amps, sigma, r2 = exponential_decay(run.result.t, run.result.e, run.w)
        assert sigma > 0.1 and r2 > 0.9
        k = int(np.argmax(amps))
        assert amps[-1] < 1e-2 * amps[k]                            # two decades down in the paper's budget
    # the check fails on an error that does not decay (it would pass on "the final error is small")
    t = np.linspace(0, 20, 20001)
    flat = 1e-3 * np.sin(t)[:, None]
    _, _, sigma, _ = exponential_decay(t, flat, 1.0)
    assert not sigma > 0.1


def test_min_max_solution_is_the_linear_program():
    # min ||x||_inf s.t. J x = b, against scipy's linprog on random 4 x 10 systems (the LP of printed_q_rounding)
    from scipy.optimize import linprog

    from fel_mj.lti.experiments.sugimoto import min_max_solution

    gen = np.random.default_rng(3)
    n = 10
    for _ in range(6):
        J, b = gen.standard_normal((4, n)), gen.standard_normal(4)
        x = min_max_solution(J, b)
        lp = linprog(np.r_[np.zeros(n), 1.0], A_ub=np.r_[np.c_[np.eye(n), -np.ones(n)], np.c_[-np.eye(n), -np.ones(n)]],
                     b_ub=np.zeros(2 * n), A_eq=np.c_[J, np.zeros(4)], b_eq=b, bounds=[(None, None)] * (n + 1))
        np.testing.assert_allclose(J @ x, b, atol=1e-12)
        assert np.abs(x).max() == pytest.approx(lp.x[-1], rel=1e-9)


def test_conventional_estimate_is_exact_noise_free_and_needs_k_fb(result):
    errs = result.settings["coefficient_errors"]
    # paper: P_con error 2.51 (d2 = 14.51); an exact lock-in over whole periods after the
    # transients is exact for an LTI loop (measured 3e-10): the paper's bias is its analyser's
    assert errs["paper_con"] == pytest.approx(14.51 - 12, abs=1e-9)
    assert errs["con"] < 1e-6
    # with K_fb known 10% wrong the conventional estimate falls apart (measured 9); FEL needs no K_fb
    assert errs["con_k_wrong"] > 1.0


def test_the_papers_fel_versus_conventional_claim_is_reported_as_not_reproduced(result):
    # 001 Section V-C concludes FEL is better. With an honest lock-in it is not noise-free, and with
    # sensor noise (std 0.01, seeds 0-3) not on average (measured means 0.28 vs 0.06); per seed the
    # methods split (FEL better in 1 of 4: 0.025 vs 0.086 on seed 3), so the row gives every seed
    errs = result.settings["coefficient_errors"]
    row = _row(result, "V-C")
    assert not row.ok
    assert errs["con"] < errs["fel"]
    assert np.mean(errs["con_noisy"]) < np.mean(errs["fel_noisy"])
    wins = int(np.sum(np.array(errs["fel_noisy"]) < np.array(errs["con_noisy"])))
    assert f"FEL is better in {wins} of 4 seeds" in row.measured
    for a, b in zip(errs["fel_noisy"], errs["con_noisy"]):
        assert f"{a:.2g}/{b:.2g}" in row.measured
    # the P_FEL and P_con rows give the spread over seeds, not only the mean
    for start, key in (("P_FEL (no K_fb", "fel_noisy"), ("P_con", "con_noisy")):
        e = np.array(errs[key])
        assert f"min {e.min():.2g}" in _row(result, start).measured and f"max {e.max():.2g}" in _row(result, start).measured
    # noise degrades both, and every noisy estimate stays finite and reasonable
    assert np.all(np.isfinite(errs["fel_noisy"])) and max(errs["fel_noisy"]) < 2.0


def test_printed_p_fel_agrees_with_the_printed_q_up_to_rounding(result):
    # issue 11's audit: the 4x4 system below 001 eq. (39) has condition ~400; half a unit of the last
    # printed digit of the Q coefficients moves the error from ~0.002 to 2.4 (measured: 1024 corners give
    # the max 2.40, 1500 seeded draws the min 0.0054); 1.10 units reproduce the printed P_FEL
    rnd = result.settings["printed_q_rounding"]
    assert rnd["cond"] == pytest.approx(397, rel=0.01)
    assert rnd["err_printed_q"] == pytest.approx(0.244, abs=1e-3)
    lo, hi = rnd["err_range"]
    assert lo < 0.05 and hi > 2.0                     # the printed digits do not pin the error down
    assert rnd["units_to_printed"] < 1.5 and rnd["units_residual"] < 5e-5
    row = _row(result, "the printed P_FEL follows")
    assert row.ok and "rounding" in row.measured


def test_plot_writes_a_png(result, tmp_path):
    path = tmp_path / "s5.png"
    result.plot(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_more_time_gives_a_better_estimate(result):
    # 001 V-A: "if we take more time than t_1 and t_2 ... the result of estimation becomes better";
    # measured 0.053 -> 1.3e-4 with the default stop (error and Q change) at 1e-5: 56.5 s and 50.3 s
    errs = result.settings["coefficient_errors"]
    assert errs["fel_long"] < 1e-3 < errs["fel"]
    assert _row(result, "more time").ok


def test_no_noise_seeds_is_a_valid_run():
    # seeds=0 skips the noisy runs; the rows say so instead of failing on an empty spread
    res = sugimoto_section5(seeds=0, alpha_sweep=())
    assert "no seeds" in _row(res, "P_FEL (no K_fb").measured
    assert "better in 0 of 0 seeds" in _row(res, "V-C").measured
