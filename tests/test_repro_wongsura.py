"""002 Figs. 5-8 reproduced: claims as assertions."""

import numpy as np
import pytest

from fel_mj.lti.experiments.wongsura import wongsura_fig5, wongsura_fig6, wongsura_fig7, wongsura_fig8


@pytest.fixture(scope="module")
def fig5():
    return wongsura_fig5()


@pytest.fixture(scope="module")
def fig6():
    return wongsura_fig6()


@pytest.fixture(scope="module")
def fig8():
    return wongsura_fig8()


def test_fig5_tracking_improves_and_the_conditions_hold(fig5):
    res = fig5.runs["fel"]
    e, t = res.e[:, 0], res.t
    calm = ~((t >= 7.0 - 1e-9) & (t < 8.0 - 1e-9))
    before = np.sqrt(np.mean(e[t < 5.7] ** 2))
    after = np.sqrt(np.mean(e[(t >= 5.7) & calm] ** 2))
    assert after < 0.25 * before          # measured 0.032 vs 0.18
    assert all(r.ok for r in fig5.rows)   # incl. SPR + step bound of 002 Theorem 2, K2 -> P^-1 at 2000 s


def test_fig5_error_pulses_between_7_and_8_s_come_from_the_input(fig5):
    # 002 Fig. 5: "the pulses in the error between 7 seconds and 8 seconds can be considered as the
    # unusual performance of the input. It is interested that the system still be stable." The input here
    # carries two pulses in that second (reference_fig5); the largest errors after adaptation are there
    # (measured 0.185 against 0.080 elsewhere) and the error returns to its level after them
    from fel_mj.lti.experiments.wongsura import PULSES, reference, reference_fig5

    t = fig5.runs["fel"].t
    dr = reference_fig5(t) - reference(t)
    assert set(np.round(t[dr != 0], 2)) == {7.2, 7.25, 7.6, 7.65} and len(PULSES) == 2
    row = [r for r in fig5.rows if r.claim.startswith("error pulses between 7 and 8 s")][0]
    assert row.ok
    e = np.abs(fig5.runs["fel"].e[:, 0])
    pulse = (t >= 7.0) & (t < 8.0)
    assert e[pulse].max() > 2 * e[(t >= 5.7) & ~pulse].max()
    assert np.all(np.isfinite(e)) and e[t >= 8.5].max() < e[pulse].max()


@pytest.mark.parametrize("k1", [0.5, 0.3])
def test_fig6_learning_loop_converges_with_xi2_of_u(k1):
    # 002 Fig. 6 as printed: xi_2 of the plant input u = u_ff + K1 e (002 eqs. (16), (18)), the learning
    # law (51) on, alpha = 0.2. Theta -> Theta_w from three starts (measured max |Theta - Theta_w| < 1e-15
    # at 2000 s, max |e| 3e-15 over the last 10 s), at the K1 = 0.5 used and at 0.3
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.prefilter import prefilter_constraint
    from fel_mj.lti.simulate import simulate_fel
    from fel_mj.lti.experiments.wongsura import ALPHA, DT, fig6_starts, reference

    P, W = Plant.tf([1.0], [1.0, 0.3], dt=DT), Plant.tf([1.0], [1.0, 0.2], dt=DT)
    ff = Feedforward((1.0, -0.5), dt=DT)
    con = prefilter_constraint(W, ff)
    theta_w = ff.ideal_theta(P, prefilter=W, constraint=con)
    for name, th in fig6_starts(con, theta_w).items():
        res = simulate_fel(P, ff, k_fb=k1, reference=reference, t_final=200.0, dt=DT, alpha=ALPHA, prefilter=W,
                           xi2_input="u", theta0=th)
        assert np.abs(res.theta[-1] - theta_w).max() < 1e-9, name
        assert res.error_max(190.0, 200.0) < 1e-9, name
        t, e = res.t, res.e[:, 0]
        ratio = np.sqrt(np.mean(e[(t >= 5.7) & (t <= 10)] ** 2)) / np.sqrt(np.mean(e[t < 5.7] ** 2))
        assert ratio < (0.25 if k1 == 0.5 else 0.5), name     # Fig. 6's split at 5.7 s (measured 0.10 / 0.28)


def test_fig6_is_the_printed_loop_and_tracks_w_r(fig6):
    res = fig6.runs["fel"]
    assert fig6.settings["xi2_input"] == "u"
    # the target is W r, W = 1/(z + 0.2): check it against a direct filter of r
    from scipy import signal
    np.testing.assert_allclose(res.target[:, 0], signal.lfilter([0.0, 1.0], [1.0, 0.2], res.r[:, 0]), atol=1e-12)
    assert fig6.rows[0].ok and fig6.rows[1].ok
    assert all(v < 1e-12 for v in fig6.settings["starts"].values())


def test_fig6_reports_that_theorem_4s_premise_cannot_hold(fig6):
    # 002 Theorem 4 needs L1 = (G + K1)^-1 alpha/K1 SPR; with W^-1 in G, L1 is strictly proper for
    # every K1, and a strictly proper discrete L has mean Re L(e^jw) = L(inf) = 0: never SPR.
    row = fig6.rows[2]
    assert not row.ok and row.finding and "strictly proper" in row.measured
    assert "The learning loop converges anyway" in row.measured
    l1 = fig6.settings["spr_l1_002"].L0
    np.testing.assert_allclose(l1.D, 0.0, atol=1e-12)
    # 002's own error system at K1 = 0.5 is not even stable (measured poles -1.163, 0.163) ...
    assert max(abs(l1.poles())) == pytest.approx(1.1633, abs=1e-3)


def test_fig6_unstable_l1_shows_in_the_frozen_loop_not_in_the_learning_loop():
    # ... and the frozen loop shows it: Theta held 0.05 off Theta_w under the constraint, xi_2 of u
    # (002 eq. (16)) diverges (measured max |e| 1.5e24 in 15-20 s). That is L1's instability with learning
    # off; with learning on the same loop converges (test_fig6_learning_loop_converges_with_xi2_of_u)
    from fel_mj.lti.parameterization import Feedforward
    from fel_mj.lti.plant import Plant
    from fel_mj.lti.prefilter import prefilter_constraint
    from fel_mj.lti.simulate import simulate_fel
    from fel_mj.lti.experiments.wongsura import DT, K1, reference

    P, W = Plant.tf([1.0], [1.0, 0.3], dt=DT), Plant.tf([1.0], [1.0, 0.2], dt=DT)
    ff = Feedforward((1.0, -0.5), dt=DT)
    con = prefilter_constraint(W, ff)
    theta = con.expand(con.reduce(ff.ideal_theta(P, prefilter=W)) + 0.05)
    kw = dict(k_fb=K1, reference=reference, t_final=20.0, dt=DT, alpha=0.2, prefilter=W, xi2_input="u", theta0=theta)
    frozen = simulate_fel(P, ff, learn=False, **kw)
    learning = simulate_fel(P, ff, learn=True, **kw)
    assert frozen.error_max(15.0, 20.0) > 1e6
    assert learning.error_max(15.0, 20.0) < 0.1


def test_fig7_disturbance_spoils_tracking_with_the_predicted_gain():
    r = wongsura_fig7()
    assert all(row.ok for row in r.rows)
    g = r.settings["gains"]["no_af"]
    assert 0.5 < g < 0.9                  # H2 norm of P/(1 + P K1) = 0.668; measured 0.710 on 100 samples
    # "the input is indistinguishable" (002 Fig. 7): the disturbance's part of y is 0.80-1.00 times r in
    # rms over seeds 0-7 and r explains 46-60 % of y's variance (99.8 % clean)
    row = [x for x in r.rows if x.claim.startswith("the disturbance makes the input indistinguishable")][0]
    assert row.ok and "R^2" in row.measured


def test_fig8_anti_fluctuator_halves_the_gain(fig8):
    gains = fig8.settings["gains"]
    assert gains["af"] / gains["no_af"] == pytest.approx(0.5, abs=0.05)   # measured 0.486 (xi_2 of u)
    # every seed, not only the one drawn: measured 0.485-0.497 over seeds 0-7
    assert np.all(np.abs(fig8.settings["seed_ratios"] - 0.5) < 0.05) and fig8.settings["seed_ratios"].size == 8
    exact = fig8.settings["exact_gains"]
    assert exact[1.0] / exact[0.0] == pytest.approx(0.5, rel=1e-9)
    # beta on P^-1 Y only (002's closing remark): P/(1+beta+2PK_eff) against P/(1+PK_eff), not 1/(1+beta);
    # measured 0.2934 on seed 0's disturbance: between 1/(1+beta) = 0.25 and 1/2, so it suppresses more
    assert 0.25 < exact[3.0] / exact[0.0] < 0.5
    assert all(row.ok for row in fig8.rows)


def test_fig8_is_deterministic_per_seed():
    a, b = wongsura_fig8(seed=3), wongsura_fig8(seed=3)
    assert a.settings["gains"] == b.settings["gains"]
    assert wongsura_fig8(seed=4).settings["gains"] != a.settings["gains"]


def test_plots(fig5, fig8, tmp_path):
    for r in (fig5, fig8):
        p = tmp_path / f"{r.name}.png"
        r.plot(p)
        assert p.stat().st_size > 10_000
