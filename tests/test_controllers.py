"""Controllers: the prefilter's states, the regressor's structure, PD math, gain checks, the MIMO-FEL
presets, the u0-hat filter's input, the delay pairing and the delay-safe default alpha."""

import numpy as np
import pytest

from scipy.signal import cont2discrete, lfilter

from fel_mj.arm.controllers import (DEFAULT_KD, DEFAULT_KP, DELAY_ALPHA_PRODUCT, MIMO_VARIANTS, MimoFelController,
                                    OracleFeedforward, PDController, Prefilter, RegressorFelController, check_gains,
                                    delay_safe_alpha, delay_steps, make_controller, spr_margins,
                                    two_link_regressor)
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
    ("pd", {"alpha": 5.0}, "alpha applies to a learning controller"),
    ("pd", {"u_filter": True}, "pd takes no option u_filter"),
    ("mimo-fel", {"variant": "printed"}, "variant must be one of default, 001"),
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


def test_spr_margins_against_hand_computed_numbers():
    """K_D^2/(H K_P), sqrt(K_P/H), K_D/(2 sqrt(K_P H)) for H = (0.05, 0.01) kg m^2, by hand.

    kp = (10, 2), kd = (1.2, 0.25): ratio 1.44/0.5 = 2.88 and 0.0625/0.02 = 3.125;
    omega_n = sqrt(200) = 14.1421356 rad/s for both joints; zeta = 1.2/(2 sqrt(0.5))
    = 0.8485281 and 0.25/(2 sqrt(0.02)) = 0.8838835.
    """
    m = spr_margins((10.0, 2.0), (1.2, 0.25), (0.05, 0.01))
    np.testing.assert_allclose(m["ratio"], [2.88, 3.125], rtol=1e-12)
    np.testing.assert_allclose(m["omega_n"], [14.1421356, 14.1421356], rtol=1e-8)
    np.testing.assert_allclose(m["zeta"], [0.8485281, 0.8838835], rtol=1e-7)


def test_default_gains_meet_nakanishi_schaal_on_the_default_8():
    """With H the largest diagonal of M(q) along the default 8 (a report: it reads the model).

    Measured ratios 2.09 (shoulder), 2.70 (elbow); DEFAULT_KP's comment states them.
    """
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference("8")
    H = np.max([np.diag(arm.mass_matrix(q)) for q in ref.q[::50]], axis=0)
    m = spr_margins(DEFAULT_KP, DEFAULT_KD, H)
    np.testing.assert_allclose(m["ratio"], [2.09, 2.70], atol=0.01)
    assert all(8.0 <= w <= 20.0 for w in m["omega_n"])


def test_mimo_variants_are_presets_that_explicit_options_override():
    printed = MimoFelController(variant="001")
    assert (printed.u_filter, printed.position_term, printed.bias, printed.preconditioner) == (True, True, False, "none")
    assert printed.alpha == MIMO_VARIANTS["001"]["alpha"] == 800.0
    assert printed.n_eta == 2 * 3 + 2 * 2  # [W r, s W r, s^2 W r] and [W u, s W u] per joint
    assert printed.structure()["variant"] == "001" and printed.structure()["alpha_source"] == "default"
    same = MimoFelController.as_printed(alpha=400.0)
    assert same.variant == "001" and same.alpha == 400.0 and same.structure()["alpha_source"] == "given"
    default = MimoFelController()
    assert (default.u_filter, default.position_term, default.preconditioner, default.alpha) == \
        (False, False, "excitation", 20.0)
    assert MimoFelController(variant="001", u_filter=False).u_filter is False  # an explicit option wins
    with pytest.raises(ConfigError, match="variant must be one of default, 001"):
        MimoFelController(variant="002")
    c = make_controller("mimo-fel", variant="001")
    assert c.structure()["u_filter"] is True


def test_u_filter_is_fed_u0_hat_not_the_total_torque():
    """The u-part of eta is W u_ff and tau_c s W u_ff per joint (001 eq. (4), footnote 3).

    Reference: scipy's zero-order-hold discretisation of W(s) = omega^2/(s + omega)^2
    and of s W(s) (the torque is held over each control step), run with lfilter on
    the recorded u_ff. It fails if the filter is fed u = u_ff + u_fb, or if its
    input gain is zero (then the state stays 0).
    """
    ref = _sine_ref(T=1.0)
    c = MimoFelController(variant="001", alpha=1.0)
    c.reset(DT)
    rng = np.random.default_rng(3)
    c.Theta[:, : c._n_r] = rng.normal(0, 0.3, (2, c._n_r))  # u_ff != 0 from the first step
    c.prepare(ref, learn=True)
    n = ref.n_steps
    z = np.empty((n, 4))
    for k in range(n):
        z[k] = c.u_filter_state  # the state the step uses: the filter of u_ff(0..k-1)
        # measurement off the reference, so that u_fb is far from zero
        c.step(k, ref.q[k, 0] + 0.02 * np.sin(7 * k * DT), ref.q[k, 1] - 0.01, ref.qd[k, 0], ref.qd[k, 1])
    assert np.abs(c.tau_fb).max() > 0.1 * np.abs(c.tau_ff).max() > 0
    w, tau_c = c.prefilter.omega, c.time_scale
    den = np.poly([-w, -w])
    for i, num in enumerate(([w ** 2], [w ** 2, 0.0])):  # W and s W
        b, a, _ = cont2discrete((num, den), DT, method="zoh")
        expect = tau_c ** i * lfilter(b.ravel(), a, c.tau_ff, axis=0)  # (N, 2), sample k = filter of u(0..k-1)
        np.testing.assert_allclose(z[1:, [i, 2 + i]], expect[1:], rtol=1e-9, atol=1e-12)
        wrong = tau_c ** i * lfilter(b.ravel(), a, c.tau_ff + c.tau_fb, axis=0)
        assert np.abs(wrong[1:] - z[1:, [i, 2 + i]]).max() > 0.05 * np.abs(expect).max()
    assert np.abs(z).max() > 0


def test_delay_safe_alpha_by_hand():
    """alpha / (1 + alpha d / 0.05): 20 at 10 ms -> 20/5 = 4; 5 at 20 ms -> 5/3."""
    assert DELAY_ALPHA_PRODUCT == 0.05
    assert delay_safe_alpha(20.0, 0.010) == pytest.approx(4.0, rel=1e-12)
    assert delay_safe_alpha(5.0, 0.020) == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert delay_safe_alpha(20.0, 0.0) == 20.0
    assert MimoFelController(sensor_delay=0.010).alpha == pytest.approx(4.0)
    assert RegressorFelController(sensor_delay=0.020).alpha == pytest.approx(5.0 / 3.0)
    assert MimoFelController(sensor_delay=0.010, alpha=7.0).alpha == 7.0  # a given alpha is kept
    with pytest.raises(ConfigError, match="no safe default alpha"):
        MimoFelController(variant="001", sensor_delay=0.005)
    assert MimoFelController(variant="001", sensor_delay=0.005, alpha=10.0).alpha == 10.0


@pytest.mark.parametrize("delay, steps", [(0.0, 0), (0.007, 7), (0.02, 20)])
def test_delay_steps_whole_steps(delay, steps):
    assert delay_steps(delay, DT) == steps


@pytest.mark.parametrize("delay", [0.0004, -0.001, float("nan"), 0.0015])
def test_delay_steps_rejects_fractions_and_negatives(delay):
    with pytest.raises(ConfigError, match="whole number of 1 ms control steps"):
        delay_steps(delay, DT)


@pytest.mark.parametrize("make, key", [
    (lambda d: MimoFelController(alpha=2.0, sensor_delay=d), "_etap"),
    (lambda d: MimoFelController(alpha=2.0, sensor_delay=d, preconditioner="none"), "_etap"),
    (lambda d: RegressorFelController(alpha=2.0, sensor_delay=d), "_YG"),
])
def test_delay_pairing_learning_row_is_that_of_k_minus_d(make, key):
    """Told a delay of d steps, the learner pairs u_fb(k) with its regressor row of step k - d.

    (u_fb(k) answers the feedforward of step k - d; 000/001 pair signals of the same
    instant.) Fails if the pairing is removed (then the rows are those of step k).
    """
    ref = _sine_ref()
    d = 12
    told, plain = make(d * DT), make(0.0)
    for c in (told, plain):
        c.reset(DT)
        c.prepare(ref, learn=True)
    a, b = getattr(told, key), getattr(plain, key)
    assert np.abs(b).max() > 0
    np.testing.assert_allclose(a[d:], b[:-d], rtol=1e-12, atol=1e-15)
    assert np.all(a[:d] == 0)


def test_delay_pairing_of_the_u_part():
    """With the u0-hat block and a delay, the update's u-part is the filter state of step k - d."""
    ref = _sine_ref(T=0.5)
    d = 5
    c = MimoFelController(variant="001", alpha=10.0, sensor_delay=d * DT)
    c.reset(DT)
    c.Theta[:, : c._n_r] = np.random.default_rng(4).normal(0, 0.3, (2, c._n_r))
    c.prepare(ref, learn=True)
    states, changes = [], []
    u = slice(c._n_r, c._n_r + c._n_u)
    for k in range(60):
        states.append(c.u_filter_state)
        before = c.Theta.copy()
        c.step(k, ref.q[k, 0] + 0.01, ref.q[k, 1] - 0.01, ref.qd[k, 0], ref.qd[k, 1])
        changes.append(((c.Theta - before)[:, u], c.tau_fb[k].copy()))
    for k in range(d, 60):
        dTheta_u, fb = changes[k]
        np.testing.assert_allclose(dTheta_u, 10.0 * DT * np.outer(fb, states[k - d]), rtol=1e-10, atol=1e-16)
    assert np.abs(states[30] - states[30 - d]).max() > 0  # the pairing is not trivially the same row
