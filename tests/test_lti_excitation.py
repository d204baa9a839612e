"""Excitation analysis, 001 Section III: correlation matrix, eigenvalues, rank, directions."""

import numpy as np
import pytest
from scipy import signal

from fel_mj.errors import FelValueError
from fel_mj.lti.excitation import DEFAULT_RANK_RTOL, correlation_matrix, excitation, pe_level
from fel_mj.lti.parameterization import companion

DT = 1e-3


def _r_filters(r, t, poly=(1.0, 5.0, 5.0)):
    """[(sI - F)^-1 g r ; r] for one channel: the r-part of eta, 001 eq. (4)."""
    F, g = companion(poly)
    sys = signal.StateSpace(F, g[:, None], np.eye(F.shape[0]), np.zeros((F.shape[0], 1)))
    _, xi, _ = signal.lsim(sys, r, t)
    return np.column_stack([xi, r])


def test_trapezoid_and_rectangle_integrate_a_known_square():
    # int_0^{2 pi} sin^2 = pi exactly; trapezoid is exact to ~dt^2, rectangles to ~dt
    t = np.linspace(0, 2 * np.pi, 2001)
    x = np.sin(t)
    assert correlation_matrix(x, t)[0, 0] == pytest.approx(np.pi, rel=1e-6)
    assert correlation_matrix(x, t, rule="rectangle")[0, 0] == pytest.approx(np.pi, rel=1e-3)
    # a window picks the right part: int_0^pi sin^2 = pi/2
    assert correlation_matrix(x, t, t0=0.0, t1=np.pi)[0, 0] == pytest.approx(np.pi / 2, rel=1e-5)


def test_one_sinusoid_excites_rank_two_of_the_r_filters():
    # after the start-up transient, xi_1, xi_2 and r all lie in span{sin, cos}
    t = np.arange(0, 60, DT)
    eta = _r_filters(np.sin(t), t)
    ex = excitation(eta, t, t0=15.0)
    assert ex.size == 3
    assert ex.rank == 2
    assert ex.relative_eigenvalues[2] < 1e-9
    # the unexcited direction is orthogonal to every sample of eta in the window
    _, rho2 = ex.rho(eta[t >= 15.0])
    assert np.max(np.abs(rho2)) < 1e-5 * np.max(np.abs(eta))


def test_two_sinusoids_excite_all_three():
    t = np.arange(0, 60, DT)
    eta = _r_filters(np.sin(t) + np.sin(2 * t), t)
    assert excitation(eta, t, t0=15.0).rank == 3


def test_mimo_one_sinusoid_per_channel_gives_rank_two_per_channel():
    # m = 2, nu = 2: r-part of eta is [xi1 (2) | xi1 (2) | r (2)] -> 6 entries, rank 2 + 2
    t = np.arange(0, 60, DT)
    ch1 = _r_filters(np.sin(t), t)
    ch2 = _r_filters(np.sin(3 * t), t)
    eta = np.column_stack([ch1[:, :2], ch2[:, :2], ch1[:, 2], ch2[:, 2]])
    ex = excitation(eta, t, t0=15.0)
    assert ex.size == 6 and ex.rank == 4


def test_kron_and_omega_split():
    rng = np.random.default_rng(3)
    t = np.arange(0, 30, DT)
    eta = np.column_stack([np.sin(t), np.cos(t), np.sin(t) - 2 * np.cos(t)])
    ex = excitation(eta, t)
    assert ex.rank == 2
    # 001 Appendix B: eig(M kron I_m) are eig(M), each m times
    lam = np.sort(np.linalg.eigvalsh(ex.kron(3)))[::-1]
    np.testing.assert_allclose(lam, np.repeat(ex.eigenvalues, 3), rtol=1e-9, atol=1e-9)
    # 001 eq. (32): a learning step along eta leaves Omega_2 = Psi R_2 unchanged
    psi = rng.normal(size=(2, 3))
    u_fb = rng.normal(size=2)
    step = np.outer(u_fb, eta[1234])
    o1a, o2a = ex.omega(psi)
    o1b, o2b = ex.omega(psi - 0.1 * step)
    np.testing.assert_allclose(o2a, o2b, atol=1e-12)
    assert np.max(np.abs(o1a - o1b)) > 1e-3
    assert ex.excited.shape == (3, 2) and ex.unexcited.shape == (3, 1)
    np.testing.assert_allclose(ex.R.T @ ex.R, np.eye(3), atol=1e-12)


def test_paper_correlation_matrix_rank_depends_on_threshold():
    # 001 Section V prints M (4 decimals) and "rank M = 4". Its eigenvalues, computed here,
    # are about 71.3, 21.3, 0.24, 0.012, 1.8e-4: no exact zero, and the smallest is at
    # the level of the printed rounding (5e-5 per entry, ~2.5e-4 on an eigenvalue).
    # "Rank 4" is the rank at a threshold between 2.5e-6 and 1.7e-4 of lambda_1.
    M = np.array([[1.2161, 0.012, 3.8782, 3.0599, 4.9343],
                  [0.012, 1.2022, -2.9742, 3.8524, 6.0719],
                  [3.8782, -2.9742, 20.1335, 0.1532, 0.6543],
                  [3.0599, 3.8524, 0.1532, 20.1224, 31.5214],
                  [4.9343, 6.0719, 0.6543, 31.5214, 50.2183]])
    lam = np.sort(np.linalg.eigvalsh(M))[::-1]
    rel = lam / lam[0]
    assert np.count_nonzero(rel > 1e-5) == 4
    assert np.count_nonzero(rel > 1e-6) == 5
    # its window: M[4,4] = int_0^T sin^2 t dt = T/2 - sin(2T)/4 = 50.2183 for T = 100 s
    T = 100.0
    assert T / 2 - np.sin(2 * T) / 4 == pytest.approx(50.2183, abs=1e-4)


def test_pe_level_detects_persistent_and_fading_excitation():
    t = np.arange(0, 40, DT)
    pe = np.column_stack([np.sin(t), np.cos(t)])
    _, lam = pe_level(pe, t, window=2 * np.pi)
    assert lam.min() > 1.0           # int over one period of sin^2 = pi, of cos^2 = pi
    fading = pe * np.exp(-t)[:, None]
    _, lam2 = pe_level(fading, t, window=2 * np.pi)
    assert lam2[-1] < 1e-12


def test_default_threshold_is_stated():
    assert 0 < DEFAULT_RANK_RTOL < 1
    ex = excitation(np.column_stack([np.sin(np.arange(0, 10, DT)), 1e-5 * np.cos(np.arange(0, 10, DT))]),
                    dt=DT)
    assert ex.rank == 1 and ex.rank_at(1e-12) == 2


@pytest.mark.parametrize("kwargs, match", [
    (dict(eta=np.zeros((1, 3)), dt=DT), "N >= 2"),
    (dict(eta=np.full((5, 2), np.nan), dt=DT), "finite"),
    (dict(eta=np.zeros((5, 2))), "exactly one of t"),
    (dict(eta=np.zeros((5, 2)), dt=-1.0), "positive"),
    (dict(eta=np.zeros((5, 2)), t=np.array([0, 1, 1, 2, 3.0])), "strictly increasing"),
    (dict(eta=np.zeros((5, 2)), dt=DT, rule="simpson"), "rule must be one of"),
    (dict(eta=np.zeros((5, 2)), dt=DT, t0=1.0, t1=0.5), "t1 > t0"),
    (dict(eta=np.zeros((5, 2)), dt=DT, rtol=2.0), "rtol"),
])
def test_bad_inputs(kwargs, match):
    with pytest.raises(FelValueError, match=match):
        excitation(**kwargs)
