"""Learners and the fixed feedback: the prefilter's states, the regressor's structure, the PD law in the
loop, gain checks, the MIMO-FEL presets, the u0-hat filter's input, the delay pairing, the delay-safe
default alpha, the registry and a learner from outside the package."""

import numpy as np
import pytest

from scipy.signal import cont2discrete, lfilter

from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP, PDFeedback, check_gains, delay_steps, spr_margins
from fel_mj.arm.learners import (DELAY_ALPHA_PRODUCT, MIMO_VARIANTS, Learner, MimoFel, NoFeedforward,
                                 OracleFeedforward, Prefilter, RegressorFel, delay_safe_alpha, learner_class,
                                 learner_names, make_learner, register_learner, two_link_regressor)
from fel_mj.arm.loop import run_trials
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


def test_the_loop_applies_the_pd_law_and_records_it():
    """u_fb = K_P (q_t - q) + K_D (qd_t - qd) from the measured state, recorded by the loop, applied with u_ff."""
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference("1", duration=1.0)
    fb = PDFeedback(kp=(10.0, 2.0), kd=(1.0, 0.5))
    s = []

    class Keep:
        def on_run_start(self, info): ...
        def on_segment(self, seg): s.append(seg)
        def on_event(self, *a): ...
        def on_run_end(self, *a): ...

    from fel_mj.arm.types import RunInfo
    info = RunInfo("", "t", "x", {}, str(arm.xml_path), tuple(arm.joint_names), tuple(arm.link_lengths),
                   ref.dt, None, "", None)
    run_trials(arm, RegressorFel(), ref, trials=1, feedback=fb, listeners=[Keep()], info=info)
    seg = s[0]
    e = ref.q - seg.q
    ed = ref.sampled.qd - seg.qd  # the target velocity is the plan on the control grid (Reference.sampled)
    np.testing.assert_allclose(seg.e, e, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(seg.tau_fb, np.array([10.0, 2.0]) * e + np.array([1.0, 0.5]) * ed,
                               rtol=1e-10, atol=1e-13)
    assert np.abs(seg.tau_ff).max() > 0  # the regressor learned within the trial
    lim = np.asarray(arm.torque_limits)
    np.testing.assert_allclose(seg.tau, np.clip(seg.tau_ff + seg.tau_fb, -lim, lim), rtol=1e-12)


def test_mimo_fel_law_is_001_eq7():
    """One step: Theta_{k+1} - Theta_k = alpha dt u_fb eta^T (001 eq. (7), Euler), u_ff = Theta eta (eq. (6))."""
    ref = _sine_ref()
    c = MimoFel(alpha=3.0, preconditioner="none", u_filter=True, bias=True, position_term=True)
    c.reset(DT)
    c.load_params({"Theta": np.random.default_rng(1).normal(0, 0.1, (2, c.n_eta))})
    c.prepare(ref, learn=True)
    lay = c.eta_layout()
    for k in range(3):
        c.u_ff(k)
        c.learn(k, np.array([[0.01 * k, -0.02]]))
    eta_ref = c.regressor(ref)[3]
    before = c.params()["Theta"][0]
    eta = eta_ref.copy()
    eta[lay["u"]] = c.u_filter_state[0]  # the state step 3 uses (the filter of u_ff(0..2))
    ff = c.u_ff(3).copy()
    assert eta[lay["bias"]] == 1.0
    np.testing.assert_allclose(ff[0], before @ eta, rtol=1e-12)  # 001 eq. (6)
    ufb = np.array([[0.3, -0.7]])
    c.learn(3, ufb)
    np.testing.assert_allclose(c.params()["Theta"][0] - before, 3.0 * DT * np.outer(ufb[0], eta),
                               rtol=1e-12, atol=1e-15)


def _increments(c, ref, k, u_fb):
    """Theta(k+1) - Theta(k) of one learn() at step k from Theta = 0 (public surface only)."""
    c.reset(DT)
    c.load_params({name: np.zeros(shape) for name, shape in c.param_shapes().items()})
    c.prepare(ref, learn=True)
    c.u_ff(k)
    c.learn(k, np.atleast_2d(u_fb))
    return next(iter(c.params().values()))[0]


def test_mimo_fel_preconditioner_equalises_the_excited_directions():
    """With Gamma = alpha (R + eps I)^-1 the averaged law has every excited mode at rate alpha.

    mean_k (Gamma eta_k) eta_k^T = alpha (R + eps I)^-1 R, which is alpha I up to eps. Read
    through learn(): a unit u_fb on joint 0 at step k moves row 0 of Theta by alpha dt (Gamma eta_k)^T.
    """
    ref = _sine_ref()
    c = MimoFel(alpha=1.0, regularization=1e-9)
    E = c.regressor(ref)
    ks = np.arange(0, ref.n_steps, 7)
    Ep = np.array([_increments(c, ref, k, [1.0, 0.0])[0] / DT for k in ks])
    # only the shoulder moves in this reference: the elbow's columns are zero (not excited)
    moving = np.abs(E).max(axis=0) > 0
    A = Ep[:, moving].T @ E[ks][:, moving] / len(ks)
    np.testing.assert_allclose(A, np.eye(int(moving.sum())), atol=2e-2)  # subsampled average
    assert np.all(Ep[:, ~moving] == 0)


def test_frozen_learners_do_not_change_parameters():
    """learn=False: the parameters stay, and u_ff is the static plan Theta eta (Y theta) of the segment."""
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference("1", duration=1.0)
    for c in (MimoFel(), RegressorFel()):
        c.load_params({n: np.full(s, 0.002) for n, s in c.param_shapes().items()})
        before = c.params()
        s = run_trials(arm, c, ref, trials=2, learn=False)
        for k, v in c.params().items():
            np.testing.assert_array_equal(v, before[k])
        c.prepare(ref, learn=False)
        plan = c.static_plan()
        assert plan is not None and plan.shape == (ref.n_steps, 1, 2) and np.abs(plan).max() > 0
        np.testing.assert_allclose(c.u_ff(100), plan[100], rtol=1e-12)
        assert s.trials[0].param_norm == pytest.approx(float(np.sqrt(sum((v ** 2).sum() for v in before.values()))))


def test_oracle_feedforward_is_the_inverse_dynamics():
    arm = ArmModel()
    ref = _sine_ref()
    c = make_learner("oracle", model=arm)
    c.reset(DT)
    c.prepare(ref, learn=False)
    s = ref.sampled  # the plan on the control grid, the damping at the step's end (implicitfast)
    expected = arm.inverse_dynamics(ref.q, s.qd, s.qdd) + arm.timestep * arm.model.dof_damping[:2] * s.qdd
    np.testing.assert_allclose(c.static_plan()[:, 0], expected, rtol=1e-12)
    assert OracleFeedforward.needs_model and not any(learner_class(n).needs_model
                                                     for n in learner_names() if n != "oracle")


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
    ("lqr", {}, "controller must be one of pd, oracle, mimo-fel, regressor-fel"),
    ("mimo-fel", {"alpha": -1.0}, "alpha must be a positive number"),
    ("regressor-fel", {"alpha": 0.0}, "alpha must be a positive number"),
    ("regressor-fel", {"preconditioner": "newton"}, "preconditioner must be"),
    ("oracle", {}, "oracle reads the model"),
    ("pd", {"alpha": 5.0}, "alpha applies to a learning controller"),
    ("pd", {"u_filter": True}, "bad option for controller pd"),
    ("mimo-fel", {"variant": "printed"}, "variant must be one of default, 001"),
    ("mimo-fel", {"u_filter": "no"}, "u_filter must be true or false"),
    ("no.such.module:Foo", {}, "cannot import no.such.module"),
    ("fel_mj.arm.feedback:PDFeedback", {}, "is not a fel_mj.arm.learners.Learner subclass"),
    ("/nonexistent/x.py:Foo", {}, "controller file /nonexistent/x.py not found"),
])
def test_bad_learner_options(kind, kw, match):
    with pytest.raises(ConfigError, match=match):
        make_learner(kind, **kw)


def test_load_params_checks_shape_and_keys():
    c = MimoFel()
    with pytest.raises(ParameterError, match="has no parameter theta"):
        c.load_params({"theta": np.zeros(3)})
    with pytest.raises(ParameterError, match="need the key 'Theta'"):
        c.load_params({})
    with pytest.raises(ParameterError, match="must have shape"):
        c.load_params({"Theta": np.zeros((2, 3))})
    with pytest.raises(ParameterError, match="non-finite"):
        c.load_params({"Theta": np.full((2, c.n_eta), np.nan)})
    with pytest.raises(ParameterError, match="pd has no parameter theta"):
        NoFeedforward().load_params({"theta": np.zeros(2)})


def test_params_carry_a_leading_arm_axis():
    c = RegressorFel(n_arms=3, alpha=[1.0, 2.0, 3.0])
    assert c.params()["theta"].shape == (3, 6) and c.arm_params(1)["theta"].shape == (6,)
    c.load_params({"theta": np.arange(6.0)})  # one arm's parameters go to every arm
    np.testing.assert_array_equal(c.params()["theta"], np.tile(np.arange(6.0), (3, 1)))
    np.testing.assert_allclose(c.param_norm(), np.linalg.norm(np.arange(6.0)))
    assert c.structure()["alpha"] == [1.0, 2.0, 3.0]


def test_a_batch_of_arms_learns_as_single_arms_do():
    """n_arms = 2 with two alphas: each row's increments equal those of a single learner with that alpha."""
    ref = _sine_ref()
    batch = RegressorFel(n_arms=2, alpha=[2.0, 5.0])
    singles = [RegressorFel(alpha=2.0), RegressorFel(alpha=5.0)]
    for c in (batch, *singles):
        c.reset(DT)
        c.prepare(ref, learn=True)
    rng = np.random.default_rng(0)
    for k in range(200):
        u = rng.normal(0, 0.3, (2, 2))
        fb = batch.u_ff(k).copy()
        batch.learn(k, u)
        for j, c in enumerate(singles):
            np.testing.assert_allclose(c.u_ff(k)[0], fb[j], rtol=1e-12, atol=1e-15)
            c.learn(k, u[j: j + 1])
    for j, c in enumerate(singles):
        np.testing.assert_allclose(batch.arm_params(j)["theta"], c.arm_params(0)["theta"], rtol=1e-12)


@pytest.mark.parametrize("make", [lambda **kw: MimoFel(**kw), lambda **kw: MimoFel(variant="001", **kw),
                                  lambda **kw: RegressorFel(**kw)], ids=["mimo-default", "mimo-001", "regressor"])
@pytest.mark.parametrize("delay", [0.0, 0.004])
def test_u_ff_learn_is_u_ff_then_learn(make, delay):
    """The single loop's fused call (MimoFel's one-arm float path, or the base class's) equals the two hooks.

    Reference: the same learner run as two identical arms (n_arms = 2, the numpy path of u_ff and
    learn) with the same teaching signal; the float path sums in its own order, so 1e-12 relative.
    """
    ref = _sine_ref()
    alpha = 20.0 if delay == 0 else 5.0
    one, two = make(alpha=alpha, sensor_delay=delay), make(alpha=alpha, sensor_delay=delay, n_arms=2)
    rng = np.random.default_rng(2)
    theta0 = {k: rng.normal(0, 0.05, v) for k, v in one.param_shapes().items()}
    for c in (one, two):
        c.reset(DT)
        c.load_params(theta0)
        c.prepare(ref, learn=True)
    for k in range(ref.n_steps):
        u = rng.normal(0, 0.3, 2)
        ff = one.u_ff_learn(k, float(u[0]), float(u[1]))
        want = two.u_ff(k).copy()
        two.learn(k, np.array([u, u]))
        assert type(ff) is tuple and len(ff) == 2
        np.testing.assert_allclose(ff, want[0], rtol=1e-12, atol=1e-13)
    for name, v in one.params().items():
        assert np.abs(v[0] - theta0[name]).max() > 1e-3  # it learned
        np.testing.assert_allclose(v[0], two.params()[name][1], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(one.param_norm(), two.param_norm()[:1], rtol=1e-14)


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
    printed = MimoFel(variant="001")
    assert (printed.u_filter, printed.position_term, printed.bias, printed.preconditioner) == (True, True, False, "none")
    assert printed.alpha[0] == MIMO_VARIANTS["001"]["alpha"] == 800.0
    assert printed.n_eta == 2 * 3 + 2 * 2  # [W r, s W r, s^2 W r] and [W u, s W u] per joint
    assert printed.structure()["variant"] == "001" and printed.structure()["alpha_source"] == "default"
    same = MimoFel(variant="001", alpha=400.0)
    assert same.variant == "001" and same.alpha[0] == 400.0 and same.structure()["alpha_source"] == "given"
    default = MimoFel()
    assert (default.u_filter, default.position_term, default.preconditioner, default.alpha[0]) == \
        (False, False, "excitation", 20.0)
    assert MimoFel(variant="001", u_filter=False).u_filter is False  # an explicit option wins
    with pytest.raises(ConfigError, match="variant must be one of default, 001"):
        MimoFel(variant="002")
    c = make_learner("mimo-fel", variant="001")
    assert c.structure()["u_filter"] is True


def test_u_filter_is_fed_u0_hat_not_the_total_torque():
    """The u-part of eta is W u_ff and tau_c s W u_ff per joint (001 eq. (4), footnote 3).

    Reference: scipy's zero-order-hold discretisation of W(s) = omega^2/(s + omega)^2
    and of s W(s) (the torque is held over each control step), run with lfilter on
    the u_ff the learner gave. It fails if the filter is fed u = u_ff + u_fb, or if its
    input gain is zero (then the state stays 0).
    """
    ref = _sine_ref(T=1.0)
    c = MimoFel(variant="001", alpha=1.0)
    c.reset(DT)
    rng = np.random.default_rng(3)
    theta = np.zeros((2, c.n_eta))
    theta[:, c.eta_layout()["r"]] = rng.normal(0, 0.3, (2, 6))  # u_ff != 0 from the first step
    c.load_params({"Theta": theta})
    c.prepare(ref, learn=True)
    n = ref.n_steps
    z = np.empty((n, 4))
    ff = np.empty((n, 2))
    fb = np.empty((n, 2))
    for k in range(n):
        z[k] = c.u_filter_state[0]  # the state the step uses: the filter of u_ff(0..k-1)
        ff[k] = c.u_ff(k)[0]
        fb[k] = (0.5 * np.sin(7 * k * DT), -0.2)  # a teaching signal far from zero
        c.learn(k, fb[k][None])
    assert np.abs(fb).max() > 0.1 * np.abs(ff).max() > 0
    w, tau_c = c.prefilter.omega, c.time_scale
    den = np.poly([-w, -w])
    for i, num in enumerate(([w ** 2], [w ** 2, 0.0])):  # W and s W
        b, a, _ = cont2discrete((num, den), DT, method="zoh")
        expect = tau_c ** i * lfilter(b.ravel(), a, ff, axis=0)  # (N, 2), sample k = filter of u(0..k-1)
        np.testing.assert_allclose(z[1:, [i, 2 + i]], expect[1:], rtol=1e-9, atol=1e-12)
        wrong = tau_c ** i * lfilter(b.ravel(), a, ff + fb, axis=0)
        assert np.abs(wrong[1:] - z[1:, [i, 2 + i]]).max() > 0.05 * np.abs(expect).max()
    assert np.abs(z).max() > 0


def test_delay_safe_alpha_by_hand():
    """alpha / (1 + alpha d / 0.05): 20 at 10 ms -> 20/5 = 4; 5 at 20 ms -> 5/3."""
    assert DELAY_ALPHA_PRODUCT == 0.05
    assert delay_safe_alpha(20.0, 0.010) == pytest.approx(4.0, rel=1e-12)
    assert delay_safe_alpha(5.0, 0.020) == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert delay_safe_alpha(20.0, 0.0) == 20.0
    assert MimoFel(sensor_delay=0.010).alpha[0] == pytest.approx(4.0)
    assert RegressorFel(sensor_delay=0.020).alpha[0] == pytest.approx(5.0 / 3.0)
    assert MimoFel(sensor_delay=0.010, alpha=7.0).alpha[0] == 7.0  # a given alpha is kept
    # not told the delay, the default is still lowered for the delay the loop has
    assert MimoFel(sensor_delay=0.0, loop_delay=0.010).alpha[0] == pytest.approx(4.0)
    with pytest.raises(ConfigError, match="no safe default alpha"):
        MimoFel(variant="001", sensor_delay=0.005)
    assert MimoFel(variant="001", sensor_delay=0.005, alpha=10.0).alpha[0] == 10.0


@pytest.mark.parametrize("delay, steps", [(0.0, 0), (0.007, 7), (0.02, 20)])
def test_delay_steps_whole_steps(delay, steps):
    assert delay_steps(delay, DT) == steps


@pytest.mark.parametrize("delay", [0.0004, -0.001, float("nan"), 0.0015])
def test_delay_steps_rejects_fractions_and_negatives(delay):
    with pytest.raises(ConfigError, match="whole number of 1 ms control steps"):
        delay_steps(delay, DT)


@pytest.mark.parametrize("make", [
    lambda d: MimoFel(alpha=2.0, sensor_delay=d),
    lambda d: MimoFel(alpha=2.0, sensor_delay=d, preconditioner="none"),
    lambda d: RegressorFel(alpha=2.0, sensor_delay=d),
], ids=["mimo", "mimo-plain", "regressor"])
def test_delay_pairing_learning_row_is_that_of_k_minus_d(make):
    """Told a delay of d steps, the learner pairs u_fb(k) with its regressor row of step k - d.

    (u_fb(k) answers the feedforward of step k - d; 000/001 pair signals of the same
    instant.) Fails if the pairing is removed (then the rows are those of step k).
    """
    ref = _sine_ref()
    d = 12
    told, plain = make(d * DT), make(0.0)
    for k in (3, 400, 1500):
        a = _increments(told, ref, k, [0.7, -0.4])
        b = _increments(plain, ref, k - d, [0.7, -0.4]) if k >= d else np.zeros_like(a)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert np.abs(_increments(plain, ref, 400, [0.7, -0.4])).max() > 0
    assert np.all(_increments(told, ref, 3, [0.7, -0.4]) == 0)


def test_delay_pairing_of_the_u_part():
    """With the u0-hat block and a delay, the update's u-part is the filter state of step k - d."""
    ref = _sine_ref(T=0.5)
    d = 5
    c = MimoFel(variant="001", alpha=10.0, sensor_delay=d * DT)
    c.reset(DT)
    theta = np.zeros((2, c.n_eta))
    u = c.eta_layout()["u"]
    theta[:, c.eta_layout()["r"]] = np.random.default_rng(4).normal(0, 0.3, (2, 6))
    c.load_params({"Theta": theta})
    c.prepare(ref, learn=True)
    states, changes = [], []
    for k in range(60):
        states.append(c.u_filter_state[0])
        c.u_ff(k)
        before = c.params()["Theta"][0]
        fb = np.array([0.3 + 0.01 * k, -0.2])
        c.learn(k, fb[None])
        changes.append(((c.params()["Theta"][0] - before)[:, u], fb))
    for k in range(d, 60):
        dTheta_u, fb = changes[k]
        np.testing.assert_allclose(dTheta_u, 10.0 * DT * np.outer(fb, states[k - d]), rtol=1e-10, atol=1e-16)
    assert np.abs(states[30] - states[30 - d]).max() > 0  # the pairing is not trivially the same row


class _Constant(Learner):
    """A learner defined outside the package: a learned constant torque, trial-wise (u_ff += mean u_fb)."""

    name = "test-constant"
    online = False

    def param_shapes(self):
        return {"bias": (2,)}

    def prepare(self, reference, *, learn):
        self._n = reference.n_steps
        return super().prepare(reference, learn=learn)

    def static_plan(self):
        return np.broadcast_to(self.p["bias"][None], (self._n, self.n_arms, 2))

    def u_ff(self, k):
        return self.p["bias"]

    def end_trial(self, signals):
        self.p["bias"] += signals.u_fb.mean(axis=0)


def test_registry_takes_a_class_a_name_and_a_module_path(monkeypatch):
    from fel_mj.arm.learners import base

    assert {"pd", "oracle", "mimo-fel", "regressor-fel"} <= set(learner_names())
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))  # registered here only, not for later tests
    register_learner(_Constant)
    assert learner_class("test-constant") is _Constant
    assert learner_class(f"{__name__}:_Constant") is _Constant
    with pytest.raises(ConfigError, match="is taken by"):
        register_learner(type("Other", (Learner,), {"name": "mimo-fel"}))
    with pytest.raises(ConfigError, match="needs a name"):
        register_learner(type("Nameless", (Learner,), {}))


def test_a_trial_wise_learner_from_outside_learns_through_end_trial():
    from fel_mj.arm.references import character_reference
    from fel_mj.arm.types import RunInfo

    arm = ArmModel()
    ref = character_reference("1", duration=1.0)
    segs = []

    class Keep:
        def on_run_start(self, info): ...
        def on_segment(self, seg): segs.append(seg)
        def on_event(self, *a): ...
        def on_run_end(self, *a): ...

    info = RunInfo("", "t", "x", {}, str(arm.xml_path), tuple(arm.joint_names), tuple(arm.link_lengths),
                   ref.dt, None, "", None)
    c = _Constant()
    s = run_trials(arm, c, ref, trials=2, listeners=[Keep()], info=info)
    w0, w1 = segs[0], segs[2]
    # the mean feedback torque of trial 0 is the constant feedforward of trial 1 (end_trial ran after trial 0)
    np.testing.assert_allclose(w1.tau_ff, np.broadcast_to(w0.tau_fb.mean(axis=0), w1.tau_ff.shape), rtol=1e-12)
    np.testing.assert_array_equal(w0.tau_ff, 0.0)
    assert segs[1].phase == "return" and s.trials[0].param_norm == pytest.approx(np.linalg.norm(w0.tau_fb.mean(0)))


@pytest.mark.parametrize("n_arms", [1, 2])
def test_a_prepared_mimo_fel_pickles_and_learns_on(n_arms):
    """A learner shipped by pickle (a sweep's worker) learns on into its own parameters.

    The one-arm path's memoryview of Theta is not pickled (the next prepare rebuilds it), and
    the views the numpy path writes through are rebuilt over the unpickled parameters.
    """
    import pickle

    ref = _sine_ref()
    u = np.tile([0.1, -0.2], (n_arms, 1))

    def steps(x, k0, k1):
        for k in range(k0, k1):
            if n_arms == 1:
                x.u_ff_learn(k, 0.1, -0.2)
            else:
                x.u_ff(k)
                x.learn(k, u)

    c = MimoFel(alpha=20.0, n_arms=n_arms)
    c.reset(DT)
    c.prepare(ref, learn=True)
    steps(c, 0, 10)
    d = pickle.loads(pickle.dumps(c))
    np.testing.assert_array_equal(d.params()["Theta"], c.params()["Theta"])
    before = d.params()["Theta"]
    for x in (c, d):
        x.prepare(ref, learn=True)
        steps(x, 10, 60)
    np.testing.assert_array_equal(d.params()["Theta"], c.params()["Theta"])
    assert np.abs(d.params()["Theta"] - before).max() > 1e-6  # d learned into its own parameters
