"""SPR: accept and reject known cases, continuous and discrete, SISO and MIMO; the FEL check."""

import numpy as np
import pytest

from fel_mj.lti.parameterization import Feedforward
from fel_mj.lti.plant import Plant
from fel_mj.lti.spr import _cayley, fel_spr_check, is_spr, spr_test


@pytest.mark.parametrize("num,den,expected", [
    ([1], [1, 1], True),          # 1/(s+1): Re = 1/(1+w^2) > 0, lim w^2 Re = 1
    ([1], [1, 1, 1], False),      # relative degree 2
    ([1, 1], [1, 2], True),       # (s+1)/(s+2): Re = (2+w^2)/(4+w^2) > 0
    ([1, -1], [1, 2], False),     # (s-1)/(s+2): Re(0) = -1/2
    ([1, 3], [1, 1, 2], False),   # Re[(jw+3)(2-w^2-jw)] = 6 - 2w^2 < 0 for w > sqrt(3)
    ([1, 2], [1, 3, 2], True),    # = 1/(s+1) after cancellation (the test uses a minimal realization)
    ([1], [1, -1], False),        # unstable
])
def test_continuous_cases(num, den, expected):
    assert is_spr(Plant.tf(num, den)) is expected


@pytest.mark.parametrize("num,den,expected", [
    ([1, 0.5], [1, 0.2], True),    # Re on the circle >= min(1.5/1.2, 0.5/0.8) > 0
    ([1], [1, 0.5], False),        # strictly proper: never discrete SPR (mean of Re L is L(inf) = 0)
    ([1, -0.9], [1, 0.2], True),   # Re at z = 1 is 0.1/1.2 > 0, at z = -1 1.9/0.8
    ([1, -1.5], [1, 0.2], False),  # Re at z = 1 is -0.5/1.2 < 0
    ([1, 0], [1, -1.5], False),    # unstable
])
def test_discrete_cases(num, den, expected):
    assert is_spr(Plant.tf(num, den, dt=0.1)) is expected


def test_cayley_map_maps_circle_to_axis():
    L = Plant.tf([1, -0.9, 0.1], [1, 0.2, 0.05], dt=0.1)
    Lc = _cayley(L)
    th = np.linspace(0.1, 3.0, 13)
    np.testing.assert_allclose(Lc.evalfr(1j * np.tan(th / 2))[:, 0, 0], L.evalfr(np.exp(1j * th))[:, 0, 0],
                               rtol=1e-10)


def test_mimo_cases():
    Lgood = Plant.tf([[[1], [0]], [[0], [1, 1]]], [[[1, 1], [1]], [[1], [1, 2]]])  # diag(1/(s+1), (s+1)/(s+2))
    assert is_spr(Lgood)
    # L = [[1 + 1/(s+1), 3/(s+1)], [0, 1]]: He L(0) = [[2, 1.5], [1.5, 1]] has det < 0
    Lbad = Plant.ss([[-1.0]], [[1.0, 3.0]], [[1.0], [0.0]], [[1.0, 0.0], [0.0, 1.0]])
    rep = spr_test(Lbad)
    assert not rep.spr and rep.min_re < 0
    Lok = Plant.ss([[-1.0]], [[1.0, 0.5]], [[1.0], [0.0]], [[1.0, 0.0], [0.0, 1.0]])  # det He(0) = 2 - 1/16
    assert is_spr(Lok)


def test_fel_check_k1_large_enough():
    # P^-1 = (s^2+0.2s+1)/(s+1)^2 with d = s^2+5s+5: G = (s^2+0.2s+1)/(s^2+5s+5) has
    # Re G(jw) < 0 for w^2 in ((5-sqrt5)/2, (5+sqrt5)/2), so a small K1 fails and a large one
    # passes (000 Theorem 1: "sufficiently large K1").
    P = Plant.tf([1, 2, 1], [1, 0.2, 1])
    ff = Feedforward([1, 5, 5])
    assert not fel_spr_check(P, 0.005, ff, xi2_input="u").ok  # min Re G = -0.018 at w^2 = 2.5
    assert fel_spr_check(P, 100.0, ff, xi2_input="u").ok


def test_fel_check_paper_cases():
    ff = Feedforward([1, 5, 5])
    assert fel_spr_check(Plant.tf([1, 2, 1], [1, 7, 12]), 5.0, ff, xi2_input="u").ok          # 000 Fig. 3
    assert fel_spr_check(Plant.tf([1, 1], [1, 7, 12]), 5.0, ff, prefilter=Plant.tf([10], [1, 10]),
                         xi2_input="u").ok                                                 # 000 Fig. 4
    ffd = Feedforward([1, -0.5], dt=0.01)
    rep = fel_spr_check(Plant.tf([1, 0.2], [1, 0.3], dt=0.01), 0.5, ffd, alpha=0.1, eta_sq_max=2.0)
    assert rep.spr.spr and rep.alpha_eta_sq_max > 0 and rep.ok == (0.1 < rep.alpha_max)
    # 002 Fig. 6 (W(z) = 1/(z+0.2), static K1): L1 is strictly proper, hence never discrete SPR
    rep6 = fel_spr_check(Plant.tf([1], [1, 0.3], dt=0.01), 0.5, ffd, prefilter=Plant.tf([1], [1, 0.2], dt=0.01))
    assert not rep6.ok and "strictly proper" in rep6.spr.reason
