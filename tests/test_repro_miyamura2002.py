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


def test_fig4_tracks_worse_than_fig3(fig3, fig4):
    # "relatively poor tracking performance than Fig. 3" (000 Section 5): y follows W r, not r
    w3 = fig3.after.window(50, 100)
    rel3 = np.sqrt(np.mean((fig3.after.r - fig3.after.y)[w3] ** 2))
    rel4 = np.sqrt(np.mean((fig4.after.r - fig4.after.y)[w3] ** 2))
    assert rel4 > 100 * rel3
