"""Plants: constructors agree with scipy.signal; algebra; inverse; relative degree."""

import numpy as np
import pytest
from scipy import signal

from fel_mj.lti.plant import Plant, as_plant

W = np.logspace(-2, 2, 9)


def test_tf_siso_matches_scipy_freqresp():
    P = Plant.tf([1, 2, 1], [1, 7, 12])  # 000 eq. (42)
    _, h = signal.freqresp(signal.TransferFunction([1, 2, 1], [1, 7, 12]), W)
    np.testing.assert_allclose(P.freqresp(W), h, rtol=1e-12)
    assert P.is_siso and not P.is_discrete and P.relative_degree() == 0


@pytest.mark.parametrize("sys", [
    signal.lti([1, 1], [1, 7, 12]),
    signal.TransferFunction([1, 1], [1, 7, 12]),
    signal.ZerosPolesGain([-1], [-3, -4], 1.0),
    signal.StateSpace(*signal.tf2ss([1, 1], [1, 7, 12])),
])
def test_from_scipy_continuous(sys):
    P = Plant.from_scipy(sys)
    expected = (1j * W + 1) / ((1j * W) ** 2 + 7j * W + 12)  # 000 eq. (43)
    np.testing.assert_allclose(P.freqresp(W), expected, rtol=1e-12)
    assert P.relative_degree() == 1


def test_from_scipy_dlti_keeps_dt():
    P = as_plant(signal.dlti([1, 0.2], [1, 0.3], dt=0.1))  # 002 Fig. 5 plant
    z = np.exp(1j * W * 0.1)
    np.testing.assert_allclose(P.freqresp(W), (z + 0.2) / (z + 0.3), rtol=1e-12)
    assert P.dt == 0.1 and P.is_stable()


def test_mimo_nested_tf_elements():
    num = [[[1, 1], [0.5]], [[0.2], [1, 3]]]
    P = Plant.tf(num, [1, 7, 12])
    s = 1j * W
    H = P.evalfr(s)
    den = s ** 2 + 7 * s + 12
    np.testing.assert_allclose(H[:, 0, 0], (s + 1) / den, rtol=1e-10)
    np.testing.assert_allclose(H[:, 0, 1], 0.5 / den, rtol=1e-10)
    np.testing.assert_allclose(H[:, 1, 0], 0.2 / den, rtol=1e-10)
    np.testing.assert_allclose(H[:, 1, 1], (s + 3) / den, rtol=1e-10)
    assert P.n_states == 4  # the 8-state block realization is reduced to a minimal one


def test_inverse_series_add():
    P = Plant.tf([1, 3, 2], [1, 7, 12])  # 001 Section V plant
    Pi = P.inverse()
    np.testing.assert_allclose(P.freqresp(W) * Pi.freqresp(W), 1.0, rtol=1e-12)
    np.testing.assert_allclose((P @ Pi).freqresp(W), 1.0, rtol=1e-12)
    np.testing.assert_allclose((P + 2.0).freqresp(W), P.freqresp(W) + 2.0, rtol=1e-12)
    np.testing.assert_allclose((P - P).freqresp(W), 0.0, atol=1e-12)


def test_discrete_flag_requires_dt_and_static_gain():
    K = as_plant(5.0, shape=(2, 2))
    np.testing.assert_array_equal(K.D, 5 * np.eye(2))
    assert K.n_states == 0
    Pd = Plant.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.01)
    assert Pd.is_discrete and Pd.relative_degree() == 1
