"""000 Figs. 3 and 4 reproduced: every claim row holds; the figures are written."""

import numpy as np
import pytest

from fel_mj.lti.experiments.miyamura2002 import miyamura2002_fig3, miyamura2002_fig4


@pytest.fixture(scope="module")
def fig3():
    return miyamura2002_fig3()


@pytest.fixture(scope="module")
def fig4():
    return miyamura2002_fig4()


def test_fig3_claims(fig3, tmp_path):
    assert fig3.name == "miyamura2002_fig3" and len(fig3.rows) == 5
    for row in fig3.rows:
        assert row.ok, row
    # Q(theta) -> P^-1 = (s^2+7s+12)/(s^2+2s+1): 000 eq. (42) inverted
    np.testing.assert_allclose(fig3.whitened.theta_final, [[7, 2, 4, 3, 1]], atol=1e-5)
    out = tmp_path / "fig3.png"
    fig3.plot(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fig4_claims(fig4, tmp_path):
    for row in fig4.rows:
        assert row.ok, row
    # d1 = 55 + 10 d2 (000 eq. (47)) holds at every sample of the learning run
    d = fig4.learning.theta[:, 0, 2:4]
    np.testing.assert_allclose(d[:, 0], 55 + 10 * d[:, 1], atol=1e-9)
    # target of 000 eq. (46): theta_w = [c_w, d_w, k_w] for (10s^2+70s+120)/(s^2+11s+10)
    np.testing.assert_allclose(fig4.theta_ideal, [[70, 20, -5, -6, 10]], atol=1e-9)
    out = tmp_path / "fig4.png"
    fig4.plot(out)
    assert out.stat().st_size > 10_000


def test_fig4_tracks_worse_than_fig3_by_the_prefilters_lag(fig3, fig4):
    # "relatively poor tracking performance than Fig. 3" (000 Section 5). y follows W r, so
    # r - y = (r - W r) + (W r - y): the part W fixes, |1 - W(jw)| at the reference's three
    # frequencies, and the learning error. Over the last reference period (4 pi s), measured:
    # RMS(r - W r) 0.311 = the prediction 0.311; RMS(W r - y) 0.021; RMS(r - y) 0.306 (Fig. 3: 0.0012).
    # Fails if the prefilter is not applied (target != W r), or if learning does not track W r.
    from fel_mj.lti.experiments.miyamura2002 import PERIOD, REF_FREQS
    from fel_mj.lti.plant import Plant

    L = fig4.learning
    w = L.window(L.t[-1] - PERIOD, L.t[-1])
    W = Plant.tf([10], [1, 10])
    pred = np.sqrt(np.sum(np.abs(1 - W.freqresp(np.array(REF_FREQS))) ** 2) / 2)
    assert pred == pytest.approx(0.311, abs=1e-3)
    lag = np.sqrt(np.mean((L.r - L.target)[w] ** 2))
    assert lag == pytest.approx(pred, rel=0.02)                       # the target is W r
    learn_err = L.error_rms(L.t[-1] - PERIOD, L.t[-1])
    assert learn_err < 0.1 * pred                                      # y follows W r
    tr4 = np.sqrt(np.mean((L.r - L.y)[w] ** 2))
    assert tr4 == pytest.approx(pred, rel=0.1)
    # Fig. 3 on the same window, with its scalar-alpha run: no prefilter, so no lag term
    w3 = fig3.learning.window(L.t[-1] - PERIOD, L.t[-1])
    tr3 = np.sqrt(np.mean((fig3.learning.r - fig3.learning.y)[w3] ** 2))
    assert tr4 > 3 * tr3
    assert fig4.rows[-1].claim.startswith("Fig. 4: tracking of r poorer") and fig4.rows[-1].ok
