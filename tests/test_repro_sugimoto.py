"""001 Section V reproduced: claims as assertions (sources: 001 Section V-A/B, printed numbers)."""

import numpy as np
import pytest

from fel_mj.lti.experiments.sugimoto import PAPER_M, PAPER_P_CON, PAPER_P_FEL, sugimoto_section5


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


def test_correlation_matrix_rank_four_and_close_to_the_printed_one(result):
    ex = result.excitation
    assert ex.size == 5 and ex.rank == 4
    # printed M vs ours over [0, 100] s: max |difference| 0.073 measured, on entries up to 50.2
    assert np.max(np.abs(ex.M - PAPER_M)) < 0.1
    # the r-only entries do not depend on the learning: they agree to the printed digits
    for i, j in ((0, 0), (0, 1), (1, 1), (0, 4), (1, 4), (4, 4)):
        assert ex.M[i, j] == pytest.approx(PAPER_M[i, j], abs=2e-3)
    # two directions carry almost everything: steady state of one sinusoid is rank 2
    assert ex.eigenvalues[:2].sum() / ex.eigenvalues.sum() > 0.99


def test_fel_estimate_beats_the_papers_in_the_same_budget(result):
    errs = result.settings["coefficient_errors"]
    # paper: P_FEL max |coefficient error| 0.867 (d2 = 11.1334 vs 12); ours measured 0.053
    assert errs["paper_fel"] == pytest.approx(12 - 11.1334, abs=1e-9)
    assert errs["fel"] < 0.1
    assert errs["fel"] < errs["paper_fel"]
    assert _row(result, "P_FEL").ok


def test_conventional_estimate_is_exact_noise_free_and_needs_k_fb(result):
    errs = result.settings["coefficient_errors"]
    # paper: P_con error 2.51 (d2 = 14.51); an exact lock-in over whole periods after the
    # transients is exact for an LTI loop (measured 3e-10): the paper's bias is its analyser's
    assert errs["paper_con"] == pytest.approx(14.51 - 12, abs=1e-9)
    assert errs["con"] < 1e-6
    # with K_fb known 10% wrong the conventional estimate falls apart (measured 9); FEL needs no K_fb
    assert errs["con_k_wrong"] > 1.0


def test_the_papers_fel_versus_conventional_claim_is_reported_as_not_reproduced(result):
    # 001 Section V-C concludes FEL is better. With an honest lock-in it is not, noise-free or with
    # sensor noise (std 0.01, 4 seeds, measured mean 0.28 vs 0.06): the row must say NO.
    errs = result.settings["coefficient_errors"]
    row = _row(result, "V-C")
    assert not row.ok
    assert errs["con"] < errs["fel"]
    assert np.mean(errs["con_noisy"]) < np.mean(errs["fel_noisy"])
    # noise degrades both, and every noisy estimate stays finite and reasonable
    assert np.all(np.isfinite(errs["fel_noisy"])) and max(errs["fel_noisy"]) < 2.0


def test_plot_writes_a_png(result, tmp_path):
    path = tmp_path / "s5.png"
    result.plot(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_printed_estimates_are_the_papers():
    assert PAPER_P_FEL == ((1.0, 2.8387, 1.8611), (1.0, 6.8567, 11.1334))
    assert PAPER_P_CON == ((1.0, 3.405, 2.5697), (1.0, 7.15, 14.51))


def test_more_time_gives_a_better_estimate(result):
    # 001 V-A: "if we take more time than t_1 and t_2 ... the result of estimation becomes better";
    # measured 0.053 -> 1.3e-4 with the Q-change stop at 1e-5 per period (about 55 s per run)
    errs = result.settings["coefficient_errors"]
    assert errs["fel_long"] < 1e-3 < errs["fel"]
    assert _row(result, "more time").ok
