"""The affine constraint of 000 Section 4 / 002 eqs. (28)-(51), derived in general."""

import numpy as np
import pytest

from fel_mj.lti.parameterization import Feedforward
from fel_mj.lti.plant import Plant
from fel_mj.lti.prefilter import paper_h_constraint, prefilter_constraint


def test_fig4_constraint_matches_printed_eq47():
    # 000 eq. (47) prints d1 = 55 + 10 d2 for W = 10/(s+10). It agrees with the general derivation
    # for d(s) = s^2 + 5s + 5 (the denominator of eq. (44)); eq. (44)'s numerator "2k + c1" is a typo
    # for "5k + c1" (with f1 = 2 the constraint would be d1 = 52 + 10 d2).
    con = prefilter_constraint(Plant.tf([10], [1, 10]), Feedforward([1, 5, 5]))
    np.testing.assert_allclose(con.mvec, [55.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(con.M, [[10.0]], rtol=0, atol=1e-12)
    con2 = prefilter_constraint(Plant.tf([10], [1, 10]), Feedforward([1, 5, 2]))
    np.testing.assert_allclose(con2.mvec, [52.0], atol=1e-12)


@pytest.mark.parametrize("omega,poly", [
    ([1, 3, 2], [1, 6, 11, 6]),            # k = 2, n = 3
    ([1, 2.5, 1.5, 0.3], [1, 4, 6, 4, 1]),  # k = 3, n = 4
])
def test_paper_h_sequence_form_equals_derivation(omega, poly):
    ff = Feedforward(poly)
    W = Plant.tf([omega[-1]], omega)
    con = prefilter_constraint(W, ff)
    Hmat, rhs = paper_h_constraint(omega, ff.f)
    k = len(omega) - 1
    np.testing.assert_allclose(Hmat[:, :k], np.eye(k), atol=1e-14)  # 000 eq. (34): [I  H_hat]
    rng = np.random.default_rng(3)
    for _ in range(5):
        d_hat = rng.normal(size=ff.nu - k)
        d = np.concatenate([con.M @ d_hat + con.mvec, d_hat])
        np.testing.assert_allclose(Hmat @ (ff.f - d), rhs, atol=1e-10)
        # and D_Q(s) = d(s) - d^T S(s) is divisible by omega(s)
        DQ = ff.poly.copy()
        DQ[1:] -= d[::-1]
        _, rem = np.polydiv(DQ, omega)
        np.testing.assert_allclose(rem, 0, atol=1e-9)


def test_002_eq35_relative_degree_one():
    # 002 eq. (35): sum_j (-w1)^j (d_{j+1} - f_{j+1}) = (-w1)^n
    ff = Feedforward([1, 0.1, -0.02, 0.001], dt=0.1)
    w1 = 0.2
    con = prefilter_constraint(Plant.tf([1], [1, w1], dt=0.1), ff)
    d_hat = np.array([0.3, -0.7])
    d = np.concatenate([con.M @ d_hat + con.mvec, d_hat])
    lhs = sum((-w1) ** j * (d[j] - ff.f[j]) for j in range(3))
    np.testing.assert_allclose(lhs, (-w1) ** 3, atol=1e-14)


def test_mimo_constraint_and_ideal_theta():
    P = Plant.ss([[-1, 0.5], [0, -2]], np.eye(2), [[1, 0], [0.3, 1]], np.zeros((2, 2)))
    ff = Feedforward([1, 5, 5], m=2)
    W = Plant.tf([3], [1, 3])
    con = prefilter_constraint(W, ff)
    assert con.n_learned == ff.n_params - 2 * 1  # l - m k
    th = ff.ideal_theta(P, prefilter=W, constraint=con)
    w = np.logspace(-2, 2, 9)
    Q = ff.freqresp(th, w)
    np.testing.assert_allclose(Q @ P.freqresp(w), np.eye(2) * W.freqresp(w)[:, None, None], atol=1e-9)
    assert con.residual(th) < 1e-12


@pytest.mark.parametrize("dt", [None, 0.05])
def test_default_theta_is_admissible_and_stable(dt):
    from fel_mj.lti.prefilter import default_theta
    poly = [1, 5, 5] if dt is None else [1, -0.3, 0.05]
    ff = Feedforward(poly, dt=dt)
    W = Plant.tf([10], [1, 10]) if dt is None else Plant.tf([0.5], [1, -0.5], dt=dt)
    con = prefilter_constraint(W, ff)
    th = default_theta(con, ff)
    assert con.residual(th) < 1e-12
    num, den = ff.theta_to_tf(th)
    np.testing.assert_allclose(num, 0, atol=1e-12)  # c = k = 0: no feedforward from r yet
    roots = np.roots(den)
    assert (np.all(roots.real < 0) if dt is None else np.all(np.abs(roots) < 1))
    # the zero learned part instead gives 000 Fig. 4's unstable denominator s^2 + 5s - 50
    if dt is None:
        _, den0 = ff.theta_to_tf(con.expand(np.zeros((1, con.n_learned))))
        np.testing.assert_allclose(den0, [1, 5, -50], atol=1e-12)
