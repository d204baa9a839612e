"""000 Figs. 3 and 4 reproduced with the paper's own laws (17) and (36): every claim row holds; the figures.

The Gamma = 10 M^-1 run is a labelled second experiment; no claim of 000 passes through it.
"""

import numpy as np
import pytest

from fel_mj.lti.experiments.miyamura2002 import (DT, PARAM_TOL, PERIOD, REF_FREQS, miyamura2002_fig3,
                                                 miyamura2002_fig4, parameter_rate)


@pytest.fixture(scope="module")
def fig3():
    return miyamura2002_fig3()


@pytest.fixture(scope="module")
def fig4():
    return miyamura2002_fig4()


def _param_error(res, run):
    th0 = res.theta_ideal.reshape(-1)
    return np.linalg.norm(run.theta[:, 0, :] - th0, axis=1) / np.linalg.norm(th0)


def test_fig3_claims_pass_on_eq_17(fig3, tmp_path):
    assert fig3.name == "miyamura2002_fig3" and len(fig3.rows) == 5
    for row in fig3.rows:
        assert row.ok, row
    # the pass rows are the paper's law; the Gamma run is its own, labelled row
    second = [r for r in fig3.rows if "second experiment" in r.claim]
    assert len(second) == 1 and "not the paper's law" in second[0].claim
    law_rows = [r for r in fig3.rows if "(17)" in r.claim]
    assert len(law_rows) == 3            # e converges, tracking, Theorem 1: each on eq. (17)
    out = tmp_path / "fig3.png"
    fig3.plot(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fig3_parameters_converge_exponentially_under_eq_17(fig3):
    # Theorem 1: Q -> P^-1 with a PE reference. Under the scalar law (17), alpha = 20, the parameter
    # error decays exponentially (measured 1.07e-4/s, R^2 1.0000 over the second half of 1005 s), so
    # slowly that 1 % takes ~4e4 s: the condition of the regressor's M (3e4) is the reason
    err = _param_error(fig3, fig3.learning)
    rate, r2 = parameter_rate(fig3.learning.t, err, 0.5 * fig3.learning.t[-1])
    assert rate == pytest.approx(fig3.rates["theta_rate"]) and 5e-5 < rate < 3e-4 and r2 > 0.999
    assert err[-1] < err[len(err) // 2] < err[1]
    assert 2e4 < fig3.rates["t_to_tol"] < 8e4
    assert fig3.rates["cond_m"] > 1e4
    # the second experiment whitens M: 1e-13 in 251 s (that is what Gamma = 10 M^-1 buys, not a claim of 000)
    assert fig3.rates["gamma_end"] < 1e-8


def test_fig3_tracking_after_adaptation_is_the_adapted_loop_not_a_frozen_theta(fig3):
    # after 1005 s of eq. (17), learning on: RMS(r - y)/RMS(r) 0.0018; with theta frozen there 0.022 (theta
    # has not converged); feedback only 0.51
    row = [r for r in fig3.rows if r.claim.startswith("Fig. 3: tracking")][0]
    assert "frozen there" in row.measured
    a = fig3.after
    rel = np.sqrt(np.mean((a.trace_r - a.trace_y) ** 2)) / np.sqrt(np.mean(a.trace_r ** 2))
    assert rel < 1e-2
    assert a.t[0] == pytest.approx(fig3.learning.t[-1])         # it continues the paper's-law run


def test_fig4_claims_pass_on_eq_36(fig4, tmp_path):
    for row in fig4.rows:
        assert row.ok, row
    # d1 = 55 + 10 d2 (000 eq. (47)) holds at every period boundary of the paper's-law run
    d = fig4.learning.theta[:, 0, 2:4]
    np.testing.assert_allclose(d[:, 0], 55 + 10 * d[:, 1], atol=1e-9)
    # target of 000 eq. (46): theta_w = [c_w, d_w, k_w] for (10s^2+70s+120)/(s^2+11s+10)
    np.testing.assert_allclose(fig4.theta_ideal, [[70, 20, -5, -6, 10]], atol=1e-9)
    err = _param_error(fig4, fig4.learning)
    assert fig4.rates["theta_rate"] > 1e-4 and fig4.rates["theta_r2"] > 0.999 and err[-1] < err[len(err) // 2]
    out = tmp_path / "fig4.png"
    fig4.plot(out)
    assert out.stat().st_size > 10_000


def test_fig4_runs_the_four_simulations_the_paper_describes(fig4):
    # 000 Section 5: "in Fig. 4 we show four simulation result". Each is a run of its own, and the
    # docstring states each in the paper's words
    doc = miyamura2002_fig4.__doc__
    for words in ('"d1(t) is\n       determined by (47), and d2(t) is adaptively estimated"',
                  '"before adaptation from step 0 to step 50"', '"after adaptation from step 50 to step 100"',
                  '"the FEL method gives a relatively poor tracking performance than Fig. 3 where the stable inverse'):
        assert words in doc, words
    runs = (fig4.learning, fig4.before, fig4.after, fig4.comparison)
    assert len({id(r) for r in runs}) == 4
    assert fig4.comparison.constraint is None and fig4.learning.constraint is not None    # 4: Fig. 3's plant
    assert not fig4.before.u_ff.any()                                                     # 2: feedback only
    fig = fig4._draw()
    assert len(fig.axes) == 4                                                             # one panel each


def test_fig4_tracks_worse_than_fig3_by_the_prefilters_lag(fig3, fig4):
    # "relatively poor tracking performance than Fig. 3" (000 Section 5). y follows W r, so
    # r - y = (r - W r) + (W r - y): the part W fixes, |1 - W(jw)| at the reference's frequencies,
    # and the learning error. Last reference period: RMS(r - W r) predicted 0.545 (measured 0.545),
    # RMS(W r - y) 0.021, RMS(r - y) 0.545 against 0.0024 for Fig. 3's plant.
    from fel_mj.lti.plant import Plant

    W = Plant.tf([10], [1, 10])
    pred = np.sqrt(np.sum(np.abs(1 - W.freqresp(np.array(REF_FREQS))) ** 2) / 2)
    tr = fig4.rates["tracking"]
    assert tr["lag"] == pytest.approx(pred)
    assert tr["fig4"] == pytest.approx(pred, rel=0.1)
    assert tr["learning"] < 0.1 * pred
    assert tr["fig4"] > 3 * tr["fig3"]
    # simulation 4 is Fig. 3's own paper's-law run: the same numbers
    assert tr["fig3"] == pytest.approx(fig3.learning.tracking_rms[-1])


def test_simulate_fel_periods_is_simulate_fel():
    # the long runs step the same loop in one-period chunks: Theta and e agree with simulate_fel
    from fel_mj.lti.experiments.miyamura2002 import reference_000
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.simulate import simulate_fel, simulate_fel_periods

    P, W, ff = Plant.tf([1, 1], [1, 7, 12]), Plant.tf([10], [1, 10]), Feedforward([1, 5, 5])
    kw = dict(k_fb=5.0, reference=reference_000, dt=DT, alpha=20.0, xi2_input="u", prefilter=W)
    s = simulate_fel_periods(P, ff, periods=2, period=PERIOD, trace_time=10.0, **kw)
    r = simulate_fel(P, ff, t_final=2 * PERIOD, **kw)
    np.testing.assert_allclose(s.theta[-1], r.theta[-1], atol=1e-11)
    n_per = int(round(PERIOD / DT))
    assert s.error_rms[-1] == pytest.approx(np.sqrt(np.mean(r.e[n_per:2 * n_per] ** 2)), rel=1e-9)
    n = s.trace_t.size
    np.testing.assert_allclose(s.trace_e, r.e[:n], atol=1e-12)
    # a continuation from z_end and the last Theta is the same run continued
    c = simulate_fel_periods(P, ff, periods=1, period=PERIOD, theta0=s.theta[-1], z0=s.z_end, t0=s.t[-1], **kw)
    r3 = simulate_fel(P, ff, t_final=3 * PERIOD, **kw)
    np.testing.assert_allclose(c.theta[-1], r3.theta[-1], atol=1e-10)


@pytest.mark.parametrize("fig", [4, pytest.param(3, marks=pytest.mark.slow)])
def test_the_papers_law_reaches_the_stated_parameter_error_when_predicted(fig):
    # "run as long as the paper's claim needs": eq. (17) / (36) run until |theta - theta_0|/|theta_0|
    # <= 1 %; the time agrees with the one the reproduction extrapolates from its 1005 s run.
    # Measured: Fig. 4 reaches 1 % at about 1.33e4 s (predicted 1.33e4), Fig. 3 at about 4e4 s.
    res = miyamura2002_fig4() if fig == 4 else miyamura2002_fig3()
    predicted = res.rates["t_to_tol"]
    long = res.learning
    from fel_mj.lti.experiments import miyamura2002 as m

    periods = int(np.ceil(1.3 * predicted / PERIOD))
    run = m._paper_law_run(fig, m.ALPHA, periods)
    err = _param_error(res, run)
    reached = run.t[np.argmax(err <= PARAM_TOL)]
    assert np.any(err <= PARAM_TOL)
    assert reached == pytest.approx(predicted, rel=0.15)
    np.testing.assert_allclose(run.theta[:long.theta.shape[0]], long.theta, atol=1e-12)   # the same run, longer

