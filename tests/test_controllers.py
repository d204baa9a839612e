"""Controllers: the prefilter's states, the regressor's structure, PD math, gain checks."""

import numpy as np
import pytest

from fel_mj.arm.controllers import (DEFAULT_KD, DEFAULT_KP, MimoFelController, OracleFeedforward, PDController,
                                    Prefilter, RegressorFelController, check_gains, make_controller,
                                    spr_margins, two_link_regressor)
from fel_mj.arm.model import HEAVY_MODEL, ArmModel
from fel_mj.arm.types import Reference
from fel_mj.errors import ConfigError, ParameterError

DT = 1e-3


def _sine_ref(omega=3.0, T=3.0, amp=0.4):
    """A reference that starts at rest: q = amp sin(omega t) * s(t) with a smooth ramp s."""
    t = np.arange(0, T, DT)
    ramp = t ** 3 / (0.2 + t ** 3)
    q = np.stack([0.5 + amp * np.sin(omega * t) * ramp, 1.2 + 0 * t], axis=1)
    qd = np.gradient(q, DT, axis=0)
    qdd = np.gradient(qd, DT, axis=0)
    return Reference("sine", DT, t, np.zeros_like(q), q, qd, qdd)


@pytest.mark.parametrize("preview, tol0", [(False, None), (True, 6e-3)])
def test_prefilter_states_are_derivatives_of_w_r(preview, tol0):
    """s^i W r from the filter states of 001 eq. (3) equal the derivatives of W r.

    Reference: W = omega^2/(s+omega)^2 at omega = 40 rad/s on a 3 rad/s sine of
    amplitude 0.4: without preview the lag is 2/omega = 50 ms (error about
    0.4 * 3 * 0.05 = 0.06 rad); with preview the error is second order,
    0.4 * (3/40)^2 = 2.3e-3 rad (derived, checked here with margin).
    """
    ref = _sine_ref()
    D = Prefilter(omega=40.0, order=2, preview=preview).filter_states(np.asarray(ref.q), DT)
    assert D.shape == (ref.n_steps, 3, 2)
    m = slice(1000, 2800)
    w = D[:, 0, 0]
    # the states are consistent derivatives of each other (finite differences of the filter output)
    np.testing.assert_allclose(np.gradient(w, DT)[m], D[m, 1, 0], atol=2e-3 * 3)
    np.testing.assert_allclose(np.gradient(D[:, 1, 0], DT)[m], D[m, 2, 0], atol=0.05)
    # a constant channel stays constant, its derivatives zero
    np.testing.assert_allclose(D[:, 0, 1], 1.2, atol=1e-12)
    np.testing.assert_allclose(D[:, 1:, 1], 0.0, atol=1e-9)
    err = np.abs(w[m] - ref.q[m, 0]).max()
    if tol0 is None:
        assert 0.03 < err < 0.08  # the lag of W without preview
    else:
        assert err < tol0


def test_prefilter_rejects_bad_order_and_omega():
    with pytest.raises(ConfigError, match="order"):
        Prefilter(order=1)
    with pytest.raises(ConfigError, match="omega"):
        Prefilter(omega=-1.0)


@pytest.mark.parametrize("model", [None, HEAVY_MODEL])
def test_regressor_structure_is_exact_for_the_mujoco_arm(model):
    """Y(q, qd, qdd) theta* reproduces mj_inverse to machine precision (the structure is right)."""
    arm = ArmModel(model) if model else ArmModel()
    rng = np.random.default_rng(0)
    q = rng.uniform([-1, 0.3], [2, 2.5], (200, 2))
    qd = rng.normal(0, 1.5, (200, 2))
    qdd = rng.normal(0, 10, (200, 2))
    tau = arm.inverse_dynamics(q, qd, qdd)
    Y = two_link_regressor(q, qd, qdd, coulomb=False)
    theta, *_ = np.linalg.lstsq(Y.reshape(-1, 6), tau.reshape(-1), rcond=None)
    np.testing.assert_allclose(np.einsum("kij,j->ki", Y, theta), tau, atol=1e-10)
    # the damping columns are the MJCF joint damping
    np.testing.assert_allclose(theta[4:6], arm.model.dof_damping, rtol=1e-8)


def test_pd_step_is_the_pd_law():
    ref = _sine_ref()
    c = PDController(kp=(10.0, 2.0), kd=(1.0, 0.5))
    c.reset(DT)
    c.prepare(ref, learn=False)
    tau = c.step(5, 0.4, 1.0, 0.1, -0.2)
    e = ref.q[5] - (0.4, 1.0)
    ed = ref.qd[5] - (0.1, -0.2)
    np.testing.assert_allclose(tau, (10 * e[0] + 1.0 * ed[0], 2 * e[1] + 0.5 * ed[1]), rtol=1e-12)
    np.testing.assert_allclose(c.tau_fb[5], tau)
    np.testing.assert_allclose(c.e[5], e)


def test_mimo_fel_law_is_001_eq7():
    """One step: Theta_{k+1} - Theta_k = alpha dt u_fb eta^T (001 eq. (7), Euler)."""
    ref = _sine_ref()
    c = MimoFelController(alpha=3.0, preconditioner="none", u_filter=True, bias=True, position_term=True)
    c.reset(DT)
    c.Theta[:] = np.random.default_rng(1).normal(0, 0.1, c.Theta.shape)
    c.prepare(ref, learn=True)
    for k in range(3):
        c.step(k, *ref.q[k], *ref.qd[k])
    eta = np.concatenate([c._eta[3, : c._n_r], c._xu, [1.0] if c.bias else []])
    before = c.Theta.copy()
    tau = c.step(3, ref.q[3, 0] - 0.01, ref.q[3, 1] + 0.02, ref.qd[3, 0], ref.qd[3, 1])
    ufb = c.tau_fb[3]
    np.testing.assert_allclose(c.tau_ff[3], before @ eta, rtol=1e-12)  # 001 eq. (6)
    np.testing.assert_allclose(c.Theta - before, 3.0 * DT * np.outer(ufb, eta), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(tau, c.tau_ff[3] + ufb)


def test_mimo_fel_preconditioner_equalises_the_excited_directions():
    """With Gamma = alpha (R + eps I)^-1 the averaged law has every excited mode at rate alpha.

    mean_k (Gamma eta_k) eta_k^T = alpha (R + eps I)^-1 R, which is alpha I up to eps.
    """
    ref = _sine_ref()
    c = MimoFelController(alpha=1.0, regularization=1e-9)
    c.reset(DT)
    c.prepare(ref, learn=True)
    E, Ep = c._eta, c._etap
    # only the shoulder moves in this reference: the elbow's columns are zero (not excited)
    moving = np.abs(E).max(axis=0) > 0
    A = Ep[:, moving].T @ E[:, moving] / E.shape[0]
    np.testing.assert_allclose(A, np.eye(int(moving.sum())), atol=1e-6)
    assert np.all(Ep[:, ~moving] == 0)


def test_frozen_controllers_do_not_change_parameters():
    ref = _sine_ref()
    for c in (MimoFelController(), RegressorFelController()):
        c.reset(DT)
        c.prepare(ref, learn=False)
        before = {k: v.copy() for k, v in c.params().items()}
        for k in range(50):
            c.step(k, ref.q[k, 0] + 0.01, ref.q[k, 1], 0.0, 0.0)
        for k, v in c.params().items():
            np.testing.assert_array_equal(v, before[k])


def test_oracle_feedforward_is_the_inverse_dynamics():
    arm = ArmModel()
    ref = _sine_ref()
    c = OracleFeedforward(arm)
    c.reset(DT)
    c.prepare(ref)
    np.testing.assert_allclose(c.tau_ff, arm.inverse_dynamics(ref.q, ref.qd, ref.qdd), rtol=1e-12)


@pytest.mark.parametrize("kp, kd, match", [
    ((0, 1), (1, 1), "kp must be finite and > 0"),
    ((1, 1), (-1, 1), "kd must be finite and >= 0"),
    ((1, np.nan), (1, 1), "kp must be finite"),
    ((1, 2, 3), (1, 1), "kp must be one number or two"),
    ("abc", (1, 1), "kp must be one number or two"),
])
def test_bad_gains(kp, kd, match):
    with pytest.raises(ConfigError, match=match):
        check_gains(kp, kd)


@pytest.mark.parametrize("kind, kw, match", [
    ("lqr", {}, "controller must be one of pd, mimo-fel, regressor-fel, oracle"),
    ("mimo-fel", {"alpha": -1.0}, "alpha must be a positive number"),
    ("regressor-fel", {"alpha": 0.0}, "alpha must be a positive number"),
    ("regressor-fel", {"preconditioner": "newton"}, "preconditioner must be"),
    ("oracle", {}, "needs an ArmModel"),
])
def test_bad_controller_options(kind, kw, match):
    with pytest.raises(ConfigError, match=match):
        make_controller(kind, **kw)


def test_load_params_checks_shape_and_keys():
    c = MimoFelController()
    with pytest.raises(ParameterError, match="need the key 'Theta'"):
        c.load_params({"theta": np.zeros(3)})
    with pytest.raises(ParameterError, match="must have shape"):
        c.load_params({"Theta": np.zeros((2, 3))})
    with pytest.raises(ParameterError, match="non-finite"):
        c.load_params({"Theta": np.full(c.Theta.shape, np.nan)})
    with pytest.raises(ParameterError, match="no learned parameters"):
        PDController().load_params({"theta": np.zeros(2)})


def test_spr_margins_of_the_default_gains():
    """Nakanishi-Schaal K_D^2 > H K_P holds for the default gains on the default arm.

    H = the largest diagonal of M(q) over the default 8's joint path (model read:
    this is a report, not a controller).
    """
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference("8")
    H = np.max([np.diag(arm.mass_matrix(q)) for q in ref.q[::50]], axis=0)
    m = spr_margins(DEFAULT_KP, DEFAULT_KD, H)
    assert min(m["ratio"]) > 1.0
    np.testing.assert_allclose(m["ratio"], np.asarray(DEFAULT_KD) ** 2 / (H * np.asarray(DEFAULT_KP)))
    assert all(8.0 <= w <= 20.0 for w in m["omega_n"])
