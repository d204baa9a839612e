"""Q(theta): 000 eqs. (6)-(15), 001 eqs. (3)-(6), 002 eqs. (10)-(19)."""

import numpy as np
import pytest

from fel_mj.lti.parameterization import Feedforward, companion, mimo_filter
from fel_mj.lti.plant import Plant
from fel_mj.lti.prefilter import prefilter_constraint

W = np.logspace(-2, 2, 11)


def test_companion_unchanged():
    F, g = companion([1, 5, 5])
    np.testing.assert_array_equal(F, [[0, 1], [-5, -5]])  # 001 Section V: A_f = [0 1; -5 -5]
    np.testing.assert_array_equal(g, [0, 1])
    Af, Bf = mimo_filter([1, 5, 5], 2)
    assert Af.shape == (4, 4) and Bf.shape == (4, 2)


def test_fig3_ideal_theta_by_hand():
    # 000 eq. (10)/(15) with d(s) = s^2+5s+5 and P^-1 = (s^2+7s+12)/(s^2+2s+1):
    # k0 = 1, c = [12-5, 7-5] = [7, 2], d = [5-1, 5-2] = [4, 3] (worked by hand)
    ff = Feedforward([1, 5, 5])
    th = ff.ideal_theta(Plant.tf([1, 2, 1], [1, 7, 12]))
    np.testing.assert_allclose(th, [[7, 2, 4, 3, 1]], atol=1e-10)


@pytest.mark.parametrize("num,den,poly,dt,W_", [
    ([1, 2, 1], [1, 7, 12], [1, 5, 5], None, None),           # 000 Fig. 3, eq. (42)
    ([1, 1], [1, 7, 12], [1, 5, 5], None, ([10], [1, 10])),   # 000 Fig. 4, eq. (43) with W = 10/(s+10)
    ([1, 3, 2], [1, 7, 12], [1, 5, 5], None, None),           # 001 Section V, A_f = [0 1; -5 -5]
    ([1, 0.2], [1, 0.3], [1, -0.5], 0.01, None),              # 002 Fig. 5
    ([1], [1, 0.3], [1, -0.5], 0.01, ([1], [1, 0.2])),        # 002 Fig. 6 with W(z) = 1/(z+0.2)
    ([1, 0.5, 0.06], [1, -0.2, 0.3], [1, 0.1, 0.02], 0.1, None),  # a 2nd-order discrete plant
])
def test_ideal_theta_inverts_paper_plants(num, den, poly, dt, W_):
    ff = Feedforward(poly, dt=dt)
    P = Plant.tf(num, den, dt=dt)
    Wp = None if W_ is None else Plant.tf(*W_, dt=dt)
    con = None if Wp is None else prefilter_constraint(Wp, ff)
    th = ff.ideal_theta(P, prefilter=Wp, constraint=con)
    target = 1.0 if Wp is None else Wp.freqresp(W)
    np.testing.assert_allclose(ff.freqresp(th, W) * P.freqresp(W), target, rtol=1e-9, atol=1e-12)
    if con is not None:
        assert con.residual(th) < 1e-12


def test_mimo_ideal_theta_and_realization():
    P = Plant.ss([[-1, 0.5], [0, -2]], np.eye(2), [[1, 0], [0.3, 1]], [[1, 0.2], [0, 1]])
    ff = Feedforward([1, 5, 5], m=2)
    th = ff.ideal_theta(P)
    assert th.shape == (2, ff.n_params) == (2, 2 * 2 * 2 + 2)  # 001: l = 2 nu m + m
    Q = ff.freqresp(th, W)
    np.testing.assert_allclose(Q @ P.freqresp(W), np.broadcast_to(np.eye(2), Q.shape), atol=1e-10)
    np.testing.assert_allclose(ff.as_plant(th).freqresp(W), Q, atol=1e-10)


def test_theta_tf_roundtrip_001_printed_q():
    # 001 Section V prints Q_Theta1 = (3.421 s^2 + 16.77 s + 18.28)/(s^2 + 5.428 s + 1.232)
    ff = Feedforward([1, 5, 5])
    th = ff.tf_to_theta([3.421, 16.77, 18.28], [1, 5.428, 1.232])
    num, den = ff.theta_to_tf(th)
    np.testing.assert_allclose(num, [3.421, 16.77, 18.28], rtol=1e-12)
    np.testing.assert_allclose(den, [1, 5.428, 1.232], rtol=1e-12)
    # and the realization of Q(theta) has the same frequency response
    s = 1j * W
    expect = np.polyval(num, s) / np.polyval(den, s)
    np.testing.assert_allclose(ff.as_plant(th).freqresp(W), expect, rtol=1e-10)


def test_lower_degree_q_is_fitted_exactly():
    ff = Feedforward([1, 6, 11, 6])  # nu = 3 > deg Q = 1
    th = ff.tf_to_theta([2, 3], [1, 4])
    s = 1j * W
    np.testing.assert_allclose(ff.freqresp(th, W), (2 * s + 3) / (s + 4), rtol=1e-9)


def test_regressor_and_law_reproduce_the_simulator_in_discrete_time():
    # a hand-written DT loop with the reusable pieces (Regressor, FelLaw) gives simulate_fel's result
    from fel_mj.lti.laws import FelLaw
    from fel_mj.lti.simulate import simulate_fel
    dt = 0.01
    P = Plant.tf([1, 0.2], [1, 0.3], dt=dt)  # 002 Fig. 5
    ff = Feedforward([1, -0.5], dt=dt)
    t = np.arange(301) * dt
    r = np.sin(2 * t) + 0.5 * np.sin(5 * t)
    res = simulate_fel(P, ff, k_fb=0.5, reference=r, t_final=3.0, dt=dt, alpha=0.2)
    reg, law = ff.regressor(), FelLaw(0.2, 1, ff.n_params, dt=dt)
    Theta = np.zeros((1, ff.n_params))
    x = np.zeros(P.n_states)
    y = np.empty(t.size)
    th = np.empty((t.size, ff.n_params))
    for k in range(t.size):
        th[k] = Theta[0]  # theta(k), recorded before its update as FelResult.theta is
        eta = reg.set_reference([r[k]])
        u_ff = float(Theta[0] @ eta)
        # u = u_ff + K (r - C x - D u)  ->  u = (u_ff + K (r - C x)) / (1 + K D)
        u = (u_ff + 0.5 * (r[k] - float(P.C[0] @ x))) / (1 + 0.5 * P.D[0, 0])
        y[k] = float(P.C[0] @ x) + P.D[0, 0] * u
        law.step(Theta, np.array([u - u_ff]), eta)   # 002 eq. (23), generalised to u_fb
        reg.advance([r[k]], [u_ff])
        x = P.A @ x + P.B[:, 0] * u
    np.testing.assert_allclose(y, res.y[:, 0], atol=1e-12)
    np.testing.assert_allclose(th, res.theta[:, 0, :], atol=1e-12)


def test_continuous_regressor_is_zoh_exact():
    ff = Feedforward([1, 5, 5])
    reg = ff.regressor(h=0.01)
    for _ in range(100):  # constant inputs: xi_1 -> steady state -F^-1 g r = [1/5, 0] r after 1 s (nearly)
        reg.advance([2.0], [0.0])
    from scipy.linalg import expm
    k = 2
    x_exact = np.linalg.solve(ff.F, (expm(ff.F * 1.0) - np.eye(k)) @ ff.g) * 2.0
    np.testing.assert_allclose(reg.xi1, x_exact, atol=1e-12)


def test_mimo_theta_tf_roundtrip():
    P = Plant.ss([[-1, 0.5], [0, -2]], np.eye(2), [[1, 0], [0.3, 1]], [[1, 0.2], [0, 1]])
    ff = Feedforward([1, 5, 5], m=2)
    th = ff.ideal_theta(P)
    num, den = ff.theta_to_tf(th)          # per element over a common denominator
    assert num.shape[:2] == (2, 2)
    nested = [[num[i, j] for j in range(2)] for i in range(2)]
    import warnings
    with warnings.catch_warnings():
        # ss2tf leaves round-off leading coefficients (~1e-17) on lower-degree elements: dropping
        # them is scipy's own normalize rule, so no BadCoefficients warning is due
        warnings.simplefilter("error")
        th2 = ff.tf_to_theta(nested, den)
    np.testing.assert_allclose(ff.freqresp(th2, W), ff.freqresp(th, W), atol=1e-9)
