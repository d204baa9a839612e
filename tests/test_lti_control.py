"""python-control interop: as_plant takes control.TransferFunction and control.StateSpace (SISO, MIMO,
continuous, discrete), Plant.to_control goes back; frequency response, poles and zeros against python-control."""

from __future__ import annotations

import numpy as np
import pytest

from fel_mj.errors import PlantError
from fel_mj.lti import Plant, as_plant

control = pytest.importorskip("control")

W = np.logspace(-2, 2, 41)  # [rad/s]


def _control_freqresp(sys, w):
    """python-control's own response at s = jw (or z = e^{jwT}), as (K, p, m)."""
    s = np.exp(1j * w * sys.dt) if control.isdtime(sys, strict=True) else 1j * w
    H = np.asarray(sys(s))
    return H.reshape(sys.noutputs, sys.ninputs, -1).transpose(2, 0, 1)


def _sorted(z):
    return np.sort_complex(np.round(np.asarray(z, dtype=complex), 9))


def test_the_issue_s_example_and_siso_tf_cross_checked():
    G = control.tf([2, 9, 9], [1, 4, 8])
    P = as_plant(G)
    assert P.is_siso and P.n_states == 2 and P.dt is None
    np.testing.assert_allclose(P.freqresp(W), _control_freqresp(G, W)[:, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(_sorted(P.poles()), _sorted(control.poles(G)), rtol=0, atol=1e-9)
    # zeros of the converted plant, by python-control, are the numerator's roots: 2 s^2 + 9 s + 9 = 0
    np.testing.assert_allclose(_sorted(control.zeros(P.to_control())), _sorted(np.roots([2, 9, 9])),
                               rtol=0, atol=1e-9)
    num, den = P.tf_coeffs()
    np.testing.assert_allclose(num, [2, 9, 9], atol=1e-12) and np.testing.assert_allclose(den, [1, 4, 8], atol=1e-12)


def test_siso_state_space_and_the_way_back():
    S = control.ss([[0.0, 1.0], [-2.0, -3.0]], [[0.0], [1.0]], [[1.0, 0.5]], [[0.25]])
    P = as_plant(S)
    np.testing.assert_array_equal(P.A, S.A) and np.testing.assert_array_equal(P.D, S.D)
    np.testing.assert_allclose(P.freqresp(W), _control_freqresp(S, W)[:, 0, 0], rtol=1e-12)
    back = P.to_control()
    assert isinstance(back, control.StateSpace) and back.dt == 0
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(back, name), getattr(P, name))
    np.testing.assert_allclose(_sorted(control.zeros(back)), _sorted(control.zeros(S)), atol=1e-9)
    assert as_plant(back).n_states == 2


def test_mimo_transfer_matrix_cross_checked():
    """A 2x2 transfer matrix (input j to output i: num[i][j] / den[i][j]): realized minimal, with python-control's
    response, the poles of python-control's minimal realization, and its transmission zeros."""
    num = [[[1.0], [2.0, 1.0]], [[1.0, 0.0], [3.0]]]
    den = [[[1.0, 2.0], [1.0, 3.0, 2.0]], [[1.0, 1.0], [1.0, 4.0]]]
    M = control.tf(num, den)
    P = as_plant(M)
    assert (P.n_outputs, P.n_inputs) == (2, 2)
    np.testing.assert_allclose(P.freqresp(W), _control_freqresp(M, W), rtol=1e-11, atol=1e-14)
    # element (1, 0) is s / (s + 1): input 0 to output 1
    np.testing.assert_allclose(P.freqresp([1.0])[0, 1, 0], 1j / (1j + 1))
    minimal = control.minreal(control.ss(M), verbose=False)
    assert P.n_states == minimal.nstates
    np.testing.assert_allclose(_sorted(P.poles()), _sorted(control.poles(minimal)), atol=1e-8)
    pytest.importorskip("slycot", reason="python-control needs slycot for MIMO zeros")
    np.testing.assert_allclose(_sorted(control.zeros(P.to_control())), _sorted(control.zeros(minimal)), atol=1e-7)


def test_mimo_state_space_cross_checked():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((4, 4)) - 4 * np.eye(4)
    B, C, D = rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2))
    S = control.ss(A, B, C, D)
    P = as_plant(S)
    assert (P.n_outputs, P.n_inputs, P.n_states) == (3, 2, 4)
    np.testing.assert_allclose(P.freqresp(W), _control_freqresp(S, W), rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(_sorted(P.poles()), _sorted(control.poles(S)), atol=1e-9)
    assert P.is_stable() == bool(np.all(control.poles(S).real < 0))


def test_discrete_systems_keep_their_sample_time_and_unspecified_ones_are_refused():
    G = control.tf([0.5, 0.1], [1.0, -0.3], 0.05)
    P = as_plant(G)
    assert P.dt == 0.05 and P.is_discrete
    np.testing.assert_allclose(P.freqresp(W), _control_freqresp(G, W)[:, 0, 0], rtol=1e-12)
    back = P.to_control()
    assert back.dt == 0.05 and control.isdtime(back, strict=True)
    with pytest.raises(PlantError, match="dt=True .* give the sample time in seconds"):
        as_plant(control.tf([1.0], [1.0, 0.5], True))
    # a static gain (no time base) is continuous, and goes both ways
    K = as_plant(control.ss([], [], [], [[2.0, 0.0], [0.0, 3.0]]))
    assert K.n_states == 0 and K.dt is None
    np.testing.assert_array_equal(K.to_control().D, [[2.0, 0.0], [0.0, 3.0]])


def test_other_objects_still_give_the_one_line_error():
    with pytest.raises(PlantError, match="expected a Plant, a scipy lti/dlti, a python-control TransferFunction"):
        as_plant(object())
    with pytest.raises(PlantError, match="expected a python-control TransferFunction or StateSpace"):
        Plant.from_control((1, 2))
