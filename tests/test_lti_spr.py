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


def test_discrete_step_bound_is_sufficient_here():
    # 002 eq. (8) "d large enough", made precise as alpha * max|eta|^2 < 2 min He L0^-1(e^jw).
    from fel_mj.errors import PhysicsError
    from fel_mj.lti.simulate import simulate_fel
    Pd = Plant.tf([1, 0.2], [1, 0.3], dt=0.01)   # 002 Fig. 5 plant
    ffd = Feedforward([1, -0.5], dt=0.01)

    def r(t):
        return np.sin(2 * t) + 0.5 * np.sin(5 * t) + 0.3
    probe = simulate_fel(Pd, ffd, k_fb=0.5, reference=r, t_final=20.0, dt=0.01, alpha=0.01, record_eta=True)
    rep = fel_spr_check(Pd, 0.5, ffd, eta_sq_max=float((probe.eta ** 2).sum(axis=1).max()))
    good = simulate_fel(Pd, ffd, k_fb=0.5, reference=r, t_final=20.0, dt=0.01, alpha=0.9 * rep.alpha_max)
    assert good.error_rms(15, 20) < 0.3 * good.error_rms(0, 5)
    # measured on this machine: converges at 3x the bound, diverges at 6x (the bound is sufficient only)
    with pytest.raises(PhysicsError, match="diverged"):
        simulate_fel(Pd, ffd, k_fb=0.5, reference=r, t_final=20.0, dt=0.01, alpha=12 * rep.alpha_max)


@pytest.mark.parametrize("xi2_input", ["u", "u_ff"])
def test_fel_check_mimo(xi2_input):
    Pm = Plant.ss([[-1, 0.5], [0, -2]], np.eye(2), [[1, 0], [0.3, 1]], [[1, 0.2], [0, 1]])
    rep = fel_spr_check(Pm, 5 * np.eye(2), Feedforward([1, 5, 5], m=2), xi2_input=xi2_input)
    assert rep.ok and rep.L0.D.shape == (2, 2) and rep.theta0.shape == (2, 10)


@pytest.mark.parametrize("xi2_input", ["u", "u_ff"])
@pytest.mark.parametrize("with_w", [False, True])
def test_error_system_l0_is_exact(xi2_input, with_w):
    # With a frozen Theta = Theta_0 + delta the loop is LTI and u_fb = -L0[delta eta] exactly
    # (000 eqs. (20)-(23) for xi2 <- u; the derivation in fel_spr_check's docstring for xi2 <- u_ff).
    from scipy import signal as sg
    from fel_mj.lti.simulate import simulate_fel
    dt = 0.01
    if with_w:
        P, W = Plant.tf([1, 0.5], [1, -0.2, 0.3], dt=dt), Plant.tf([0.8], [1, -0.2], dt=dt)
    else:
        P, W = Plant.tf([1, 0.2], [1, 0.3], dt=dt), None
    ff = Feedforward([1, -0.3, 0.05], dt=dt)
    rep = fel_spr_check(P, 0.5, ff, prefilter=W, xi2_input=xi2_input)
    delta = np.zeros_like(rep.theta0)
    if with_w:
        delta[0, [0, 1, 3, 4]] = [0.05, -0.02, 0.03, 0.04]   # keep the constraint: move free entries only
        from fel_mj.lti.prefilter import prefilter_constraint
        con = prefilter_constraint(W, ff)
        delta = con.expand(con.reduce(rep.theta0 + delta)) - rep.theta0
    else:
        delta[0] = [0.05, -0.02, 0.01, 0.03, 0.04]
    t = np.arange(401) * dt
    r = np.sin(3 * t) + 0.5 * np.cos(11 * t)
    res = simulate_fel(P, ff, k_fb=0.5, reference=r, t_final=4.0, dt=dt, alpha=1.0, learn=False,
                       theta0=rep.theta0 + delta, prefilter=W, xi2_input=xi2_input, record_eta=True)
    v = res.eta @ delta[0]
    L0 = rep.L0
    _, y, _ = sg.dlsim(sg.StateSpace(L0.A, L0.B, L0.C, L0.D, dt=dt), v)
    np.testing.assert_allclose(res.u_fb[:, 0], -y[:, 0], atol=1e-10 * max(1.0, np.abs(v).max()))


def test_relative_degree_two_prefilter_needs_dynamic_k1():
    # 000 Section 4.4 Remark: with W of relative degree 2 and a static K1, L1 = K1 W (...)^-1 has
    # relative degree 2, so it cannot be SPR ("K1(s) must contain higher derivatives").
    P = Plant.tf([1], [1, 3, 2])
    W = Plant.tf([4], [1, 4, 4])
    ff = Feedforward([1, 6, 11, 6])
    for xi2_input in ("u", "u_ff"):
        rep = fel_spr_check(P, 5.0, ff, prefilter=W, xi2_input=xi2_input)
        assert not rep.ok and "relative degree" in rep.spr.reason
