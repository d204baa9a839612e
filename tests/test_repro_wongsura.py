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
    e = res.e[:, 0]
    before = np.sqrt(np.mean(e[res.t < 5.7] ** 2))
    after = np.sqrt(np.mean(e[res.t >= 5.7] ** 2))
    assert after < 0.25 * before          # measured 0.032 vs 0.18
    assert all(r.ok for r in fig5.rows)   # incl. SPR + step bound of 002 Theorem 2, K2 -> P^-1 at 2000 s


def test_fig6_prefilter_tracks_w_r_and_learns_p_inv_w(fig6):
    res = fig6.runs["fel"]
    # the target is W r, W = 1/(z + 0.2): check it against a direct filter of r
    from scipy import signal
    np.testing.assert_allclose(res.target[:, 0], signal.lfilter([0.0, 1.0], [1.0, 0.2], res.r[:, 0]), atol=1e-12)
    assert fig6.rows[0].ok and fig6.rows[1].ok


def test_fig6_reports_that_theorem_4s_premise_cannot_hold(fig6):
    # 002 Theorem 4 needs L1 = (G + K1)^-1 alpha/K1 SPR; with W^-1 in G, L1 is strictly proper for
    # every K1, and a strictly proper discrete L has mean Re L(e^jw) = L(inf) = 0: never SPR.
    row = fig6.rows[2]
    assert not row.ok and "strictly proper" in row.measured


def test_fig7_disturbance_spoils_tracking_with_the_predicted_gain():
    r = wongsura_fig7()
    assert all(row.ok for row in r.rows)
    g = r.settings["gains"]["no_af"]
    assert 0.5 < g < 0.9                  # H2 norm of P/(1 + P K1) = 0.668; measured 0.738 on 100 samples


def test_fig8_anti_fluctuator_halves_the_gain(fig8):
    gains = fig8.settings["gains"]
    assert gains["af"] / gains["no_af"] == pytest.approx(0.5, abs=0.05)   # measured 0.481
    exact = fig8.settings["exact_gains"]
    assert exact[1.0] / exact[0.0] == pytest.approx(0.5, rel=1e-9)
    assert exact[3.0] / exact[0.0] == pytest.approx(0.25, rel=1e-9)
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
