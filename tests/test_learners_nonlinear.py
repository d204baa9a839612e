"""The nonlinear learners: nl-mimo-fel (FEL taught by u_fb), direct-inverse (identification), their bases."""

import ast
import pathlib

import numpy as np
import pytest

from fel_mj.arm.api import RunConfig, character_task
from fel_mj.arm.hardware import HardwareProfile
from fel_mj.arm.learners import TrialSignals, make_learner, two_link_regressor
from fel_mj.arm.learners.bases import LagrangianBasis, RevoluteBasis, make_basis
from fel_mj.arm.learners.nonlinear import nonlinear_features, unexcited_share
from fel_mj.arm.learners.sensitivity import feedback_response
from fel_mj.arm.loop import run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.errors import ConfigError

DURATION = None  # the characters' own 3 s: on a 1.5 s character the Stribeck columns, excited only in the
#                 short rests, take 1e-3 N m of noise-free junk (0.27 % of PD after 6 trials, docs/learners.md)
LEARNER_FILES = [pathlib.Path(__file__).resolve().parents[1] / "fel_mj" / "arm" / "learners" / f
                 for f in ("nonlinear.py", "inverse.py", "bases.py", "sensitivity.py", "ilc.py")]


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def refs():
    cfg = RunConfig()
    return {c: character_task(c, duration=DURATION, config=cfg) for c in "237"}


def _rms(arm, learner, ref, trials=1, learn=False, **kw):
    return [m.pen_error_rms_mm for m in run_trials(arm, learner, ref, trials=trials, learn=learn, **kw).trials]


@pytest.fixture(scope="module")
def trained(arm, refs):
    nl = make_learner("nl-mimo-fel")
    _rms(arm, nl, refs["2"], trials=6, learn=True)
    return nl


def _signals(ref, u_fb, kp=(10.0, 2.0), kd=(1.2, 0.25)):
    n, n_arms = u_fb.shape[0], u_fb.shape[1]
    q = np.repeat(np.asarray(ref.q)[:, None], n_arms, 1)
    qd = np.repeat(np.asarray(ref.sampled.qd)[:, None], n_arms, 1)
    return TrialSignals(reference=ref, target_q=ref.q, target_qd=ref.sampled.qd, q=q, qd=qd,
                        e=np.zeros_like(u_fb), u_ff=np.zeros_like(u_fb), u_fb=u_fb,
                        kp=np.tile(kp, (n_arms, 1)), kd=np.tile(kd, (n_arms, 1)))


# ---------------------------------------------------------------- the FEL learner
def test_learns_the_arm_from_u_fb_and_carries_it_to_unseen_characters(arm, refs, trained):
    """Trained on the 2 alone (6 trials), frozen on the 3 and the 7: near the exact inverse on the ideal arm.

    Measured: the 2 at 0.0004 % of PD; zero-shot 3 at 0.0002 %, 7 at 0.0007 %.
    """
    for c in "237":
        pd = _rms(arm, make_learner("pd"), refs[c])[0]
        assert _rms(arm, trained, refs[c])[0] < 0.005 * pd, c
    # the linear MIMO-FEL trained the same way does not (measured 15 % on the 7): the features carry over
    lin = make_learner("mimo-fel")
    _rms(arm, lin, refs["2"], trials=3, learn=True)
    assert _rms(arm, lin, refs["7"])[0] > 10 * _rms(arm, trained, refs["7"])[0]


def test_the_update_is_driven_by_u_fb(refs):
    """FEL's teaching signal: with u_fb zeroed the parameters do not move; with u_fb they do."""
    ref = refs["2"]
    lr = make_learner("nl-mimo-fel")
    lr.reset(ref.dt)
    lr.prepare(ref, learn=True)
    lr.end_trial(_signals(ref, 0.02 * np.random.default_rng(4).standard_normal((ref.n_steps, 1, 2))))
    assert np.abs(lr.params()["theta"]).max() > 0  # it learned something from that u_fb
    for _ in range(2):  # twice: a learner at rest stays at rest, whatever it has accumulated
        before = lr.params()
        lr.prepare(ref, learn=True)
        lr.end_trial(_signals(ref, np.zeros((ref.n_steps, 1, 2))))
        np.testing.assert_allclose(lr.params()["theta"], before["theta"], rtol=1e-9, atol=1e-12)  # to rounding
    lr.prepare(ref, learn=True)
    lr.end_trial(_signals(ref, 0.01 * np.ones((ref.n_steps, 1, 2))))
    assert not np.array_equal(lr.params()["theta"], before["theta"])


def test_its_parameters_converge(arm, refs):
    """|theta_9 - theta_6| / |theta_9| on the 2 (ideal arm): measured 6e-6.

    The issue's figure, |theta_20 - theta_10| / |theta_20| on the 8, is in docs/learners.md.
    """
    lr = make_learner("nl-mimo-fel")
    _rms(arm, lr, refs["2"], trials=6, learn=True)
    t6 = lr.params()["theta"][0]
    _rms(arm, lr, refs["2"], trials=3, learn=True)
    t9 = lr.params()["theta"][0]
    assert np.linalg.norm(t9 - t6) < 1e-3 * np.linalg.norm(t9)


def test_on_the_ideal_arm_the_friction_coefficients_go_to_zero(arm):
    """Friction is part of the default basis; the ideal arm has none, and the learner finds none.

    Measured on the 8 (3 s, 10 trials): every Coulomb and Stribeck coefficient below 1e-6 N m, the viscous
    damping equal to the MJCF's (0.05, 0.03 N m s/rad) to 1e-6, the inertia M(q2) = M0 + Mc cos q2 that of
    mj_fullM (M0 + Mc = [[0.0874, 0.0162], [., 0.0116]] kg m^2 at q2 = 0).
    """
    lr = make_learner("nl-mimo-fel")
    _rms(arm, lr, character_task("8"), trials=10, learn=True)
    th = dict(zip(lr.basis.param_names(), lr.params()["theta"][0]))
    dry = [v for k, v in th.items() if k.startswith(("coulomb", "stribeck"))]
    assert len(dry) == 8 and max(abs(v) for v in dry) < 1e-5
    assert th["damping_shoulder [N m s/rad]"] == pytest.approx(0.05, abs=1e-4)
    assert th["damping_elbow [N m s/rad]"] == pytest.approx(0.03, abs=1e-4)
    M = arm.mass_matrix(np.array([0.0, 0.0]))
    assert th["M0_11 [kg m^2]"] + th["Mc_11 [kg m^2]"] == pytest.approx(M[0, 0], rel=2e-3)
    assert th["M0_12 [kg m^2]"] + th["Mc_12 [kg m^2]"] == pytest.approx(M[0, 1], rel=2e-3)


def test_coulomb_friction_is_learned_where_the_arm_has_it(arm, refs):
    """A profile with Coulomb friction (0.03, 0.02) N m: the coefficients come out near it (measured 0.031, 0.020)."""
    prof = HardwareProfile(name="coulomb", coulomb_nm=(0.03, 0.02))
    lr = make_learner("nl-mimo-fel")
    _rms(arm, lr, refs["2"], trials=5, learn=True, hardware=prof)
    names = lr.basis.param_names()
    th = dict(zip(names, lr.params()["theta"][0]))
    # the Coulomb column and the Stribeck columns share the friction at low speed: their sum at rest-exit
    assert th["coulomb_shoulder [N m]"] == pytest.approx(0.03, abs=0.01)
    assert th["coulomb_elbow [N m]"] == pytest.approx(0.02, abs=0.01)


def test_under_sensor_noise_the_fit_stays_unbiased(arm, refs):
    """3e-4 rad of angle noise (the issue's failing case for a fit on the measured motion): FEL on the plan's
    features is taught by u_fb alone, whose noise the plan does not correlate with.

    Measured (the 2, 5 trials, seed 3): 0.43 % of the noisy PD on the 2, 1.03 % zero-shot on the 7.
    """
    from fel_mj.arm.loop import SensorOptions

    sens = SensorOptions(noise_std=3e-4)
    lr = make_learner("nl-mimo-fel")
    _rms(arm, lr, refs["2"], trials=5, learn=True, sensors=sens, rng=3)
    for c, bound in (("2", 0.015), ("7", 0.03)):
        pd = _rms(arm, make_learner("pd"), refs[c], sensors=sens, rng=3)[0]
        assert _rms(arm, lr, refs[c], sensors=sens, rng=3)[0] < bound * pd, c


def test_frozen_equals_learning_on_the_trained_task(arm, refs):
    lr = make_learner("nl-mimo-fel")
    e = _rms(arm, lr, refs["2"], trials=4, learn=True)
    frozen = _rms(arm, lr, refs["2"])[0]
    # parameters change only at trial ends: frozen is the learning law's next trial (both near 0 here)
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    assert frozen < 0.005 * pd and e[-1] < 0.005 * pd


def test_two_arms_equal_two_single_arm_learners(refs):
    ref = refs["2"]
    rng = np.random.default_rng(0)
    u_fb = 0.02 * rng.standard_normal((ref.n_steps, 2, 2))
    two = make_learner("nl-mimo-fel", n_arms=2)
    two.reset(ref.dt)
    two.prepare(ref, learn=True)
    two.end_trial(_signals(ref, u_fb))
    for a in range(2):
        one = make_learner("nl-mimo-fel")
        one.reset(ref.dt)
        one.prepare(ref, learn=True)
        one.end_trial(_signals(ref, u_fb[:, a: a + 1]))
        for k in ("theta", "info"):
            np.testing.assert_allclose(two.params()[k][a], one.params()[k][0], rtol=1e-10, atol=1e-12)


def test_the_plain_fel_law_converges_too_but_slower(arm, refs):
    """law="fel": 001 eq. (7) integrated over a trial with the plan's information as gain (L0 = I assumed).

    Measured on the 2: 100, 15.1, 4.3, 1.8 % of PD over 4 trials, where the Gauss-Newton law is at 0.0005 %.
    """
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    e = _rms(arm, make_learner("nl-mimo-fel", law="fel", lead=10), refs["2"], trials=4, learn=True)
    assert e[-1] < 0.2 * pd and all(b < a for a, b in zip(e, e[1:])), e


def test_the_online_variant_learns(arm, refs):
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    e = _rms(arm, make_learner("nl-mimo-fel-online"), refs["2"], trials=3, learn=True)
    assert e[-1] < 0.2 * pd


def test_two_arms_with_two_alphas_equal_two_single_arm_runs_online(refs):
    ref = refs["3"]
    rng = np.random.default_rng(1)
    u_fb = 0.01 * rng.standard_normal((ref.n_steps, 2, 2))
    two = make_learner("nl-mimo-fel-online", n_arms=2, alpha=[10.0, 30.0])
    ones = [make_learner("nl-mimo-fel-online", alpha=a) for a in (10.0, 30.0)]
    for lr in (two, *ones):
        lr.reset(ref.dt)
        lr.prepare(ref, learn=True)
    for k in range(0, ref.n_steps, 7):
        uf = two.u_ff(k).copy()
        two.learn(k, u_fb[k])
        for a, one in enumerate(ones):
            np.testing.assert_allclose(one.u_ff(k)[0], uf[a], rtol=1e-12, atol=1e-15)
            one.learn(k, u_fb[k, a: a + 1])
    for a, one in enumerate(ones):
        np.testing.assert_allclose(two.params()["theta"][a], one.params()["theta"][0], rtol=1e-12, atol=1e-15)
    assert not np.allclose(two.params()["theta"][0], two.params()["theta"][1])  # the alphas do differ


def test_predicted_error_grows_off_the_training_set(trained, refs):
    """Know when it does not know: the predictive uncertainty of the feedforward, from the training information."""
    own = trained.predicted_error(refs["2"])
    assert own["relative"] < 1e-3
    far = character_task("2", elbow="up", config=RunConfig())  # an elbow the 2 (elbow down) never visited
    assert trained.predicted_error(far)["relative"] > 10 * own["relative"]


def test_training_excitation_and_unexcited_share(trained, refs):
    ex = trained.training_excitation()
    assert ex.size == trained.n_params
    d = trained.diagnostics()
    assert d["segments"] == [refs["2"].name] and d["segments_learned"] == 6
    own = unexcited_share(ex, trained.features(refs["2"])[0])
    other = unexcited_share(ex, trained.features(refs["7"])[0])
    assert 0 <= own < 0.01 and 0 <= other < 0.05


# ---------------------------------------------------------------- the bases and the loop model
def test_the_lagrangian_basis_spans_the_arms_inverse_dynamics(arm, refs):
    """Its 11 rigid-body columns represent mj_inverse exactly, with the arm's own inertia and damping."""
    ref = refs["2"]
    s = ref.sampled
    b = LagrangianBasis(friction_v0=None, stribeck=())
    Y = b.regressor(ref.q, s.qd, s.qdd).reshape(-1, b.n_params)
    tau = arm.inverse_dynamics(ref.q, s.qd, s.qdd).reshape(-1)
    th, *_ = np.linalg.lstsq(Y, tau, rcond=None)
    assert np.max(np.abs(Y @ th - tau)) < 1e-12 * np.max(np.abs(tau))
    M = arm.mass_matrix(ref.q[0]) if hasattr(arm, "mass_matrix") else None
    names = dict(zip(b.param_names(), th))
    assert names["damping_shoulder [N m s/rad]"] == pytest.approx(0.05, rel=1e-9)
    assert abs(names["Ms_11 [kg m^2]"]) < 1e-12  # a link with its centre of mass on its axis: no sin terms
    del M


def test_the_revolute_basis_spans_a_two_link_arms_regressor(refs):
    ref = refs["2"]
    phi = nonlinear_features(np.stack([ref.q, ref.qd, ref.qdd], axis=1))
    Y = two_link_regressor(ref.q, ref.qd, ref.qdd, coulomb=False)
    for j in range(2):
        coef, *_ = np.linalg.lstsq(phi, Y[:, j], rcond=None)
        assert np.max(np.abs(phi @ coef - Y[:, j])) < 1e-9 * np.max(np.abs(Y[:, j]))


@pytest.mark.parametrize("basis, opts", [("lagrangian", {}), ("revolute", {}), ("rff", {"n_features": 20}),
                                         ("revolute", {"harmonics": 2, "base_angle": True})])
def test_linearize_is_the_derivative_of_the_feedforward(refs, basis, opts):
    ref = refs["3"]
    s = ref.sampled
    b = make_basis(basis, **opts)
    th = np.random.default_rng(2).standard_normal(b.n_params) * 0.1
    J = b.linearize(th, ref.q, s.qd, s.qdd)
    X = [np.asarray(ref.q, float), np.asarray(s.qd, float), np.asarray(s.qdd, float)]
    f = lambda x: np.einsum("nip,p->ni", b.regressor(*x), th)  # noqa: E731
    for J_x, idx in ((J[0], 2), (J[1], 1), (J[2], 0)):
        for j in range(2):
            up = [x.copy() for x in X]
            dn = [x.copy() for x in X]
            h = 1e-6
            up[idx][:, j] += h
            dn[idx][:, j] -= h
            num = (f(up) - f(dn)) / (2 * h)
            if idx == 1 and b.friction is not None:  # the loop model keeps only a positive friction slope
                continue
            np.testing.assert_allclose(J_x[:, :, j], num, atol=1e-5 * max(1.0, np.abs(num).max()))


def test_the_loop_model_predicts_how_the_arm_answers(arm, refs):
    """feedback_response on the learned model equals the arm's own u_fb change for a feedforward change, to 1 %."""
    ref = refs["2"]
    lr = make_learner("nl-mimo-fel")
    _rms(arm, lr, refs["2"], trials=3, learn=True)
    theta = lr.params()["theta"][0]

    def fb(th):
        lr.load_params({**lr.params(), "theta": th})
        keep = []

        class K:
            def on_run_start(self, i): ...
            def on_segment(self, seg): keep.append(seg)  # noqa: E704
            def on_event(self, *a): ...
            def on_run_end(self, *a): ...

        from fel_mj.arm.types import RunInfo
        info = RunInfo(run_dir="", task="t", controller="c", config={}, model_xml_path="", joint_names=("a", "b"),
                       link_lengths=(0.25, 0.22), dt=ref.dt, seed=None, version="", git_commit=None)
        run_trials(arm, lr, ref, trials=1, learn=False, listeners=[K()], info=info)
        return keep[0].tau_fb

    base = fb(theta)
    S = lr.loop_model(theta, ref, (10.0, 2.0), (1.2, 0.25))
    for i in (0, 3, 9):  # an inertia, a coupling and a damping column
        d = np.zeros_like(theta)
        d[i] = 1e-3
        measured = -(fb(theta + d) - base) / 1e-3  # u_fb = L0 (tau* - Y theta): d u_fb / d theta = -S
        assert np.linalg.norm(measured - S[:, :, i]) < 0.01 * np.linalg.norm(measured), i


def test_feedback_response_equals_a_step_by_step_simulation():
    rng = np.random.default_rng(0)
    n, d, dt = 300, 2, 1e-3
    kp, kd = np.array([10.0, 2.0]), np.array([1.2, 0.25])
    Ja = np.tile([[0.08, 0.015], [0.015, 0.012]], (n, 1, 1)) * (1 + 0.1 * rng.standard_normal((n, 1, 1)))
    Jv = np.tile(np.diag([0.05, 0.03]), (n, 1, 1))
    Jq = 0.01 * rng.standard_normal((n, 2, 2))
    delta = rng.standard_normal((n, 2, 3))
    out = feedback_response(Ja, Jv, Jq, kp, kd, d, dt, delta)
    for c in range(3):  # the same semi-implicit sampled dynamics, stepped
        e = np.zeros((n + 1, 2))  # e[k] = e(k); e(0) = e(-1) = 0
        v = np.zeros((n + 1, 2))
        ub = np.zeros((n, 2))
        for k in range(n):
            ek = e[k - d] if k - d >= 0 else 0.0 * e[0]
            vk = v[k - d] if k - d >= 0 else 0.0 * v[0]
            ub[k] = kp * ek + kd * vk
            a = np.linalg.solve(Ja[k], delta[k, :, c] - Jv[k] @ v[k] - Jq[k] @ e[k] - ub[k])
            v[k + 1] = v[k] + dt * a
            e[k + 1] = e[k] + dt * v[k + 1]
        np.testing.assert_allclose(out[:, :, c], ub, rtol=1e-9, atol=1e-12)


# ---------------------------------------------------------------- identification: direct-inverse
def test_direct_inverse_is_identification_and_exact_on_the_ideal_arm(arm, refs):
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    lr = make_learner("direct-inverse")
    e = _rms(arm, lr, refs["2"], trials=2, learn=True)
    assert e[-1] < 0.002 * pd  # measured 0.009 % of PD after one fit (the 7 zero-shot: 0.013 %)
    assert _rms(arm, lr, refs["7"])[0] < 0.005 * _rms(arm, make_learner("pd"), refs["7"])[0]


def test_quantization_does_not_bias_the_instrumental_variable_fit(arm, refs):
    """A 204,800-count encoder (the desktop's) and its velocity estimate: the IV fit stays within a stated bound.

    The angle is quantized to 3.1e-5 rad and the velocity estimated from it. On the 2 (3 trials) the
    feedforward that the instrumental-variable fit learns stays within 0.5 % RMS of the exact fit's
    torque along the path (measured 0.15 %); least squares on the same data is off by 0.74 %, 5x more:
    the errors-in-variables bias.
    """
    ref = refs["2"]
    enc = HardwareProfile(name="encoder", encoder_counts=4096, gear_ratio=50.0, velocity_filter_hz=250.0)
    exact = make_learner("direct-inverse")
    _rms(arm, exact, ref, trials=3, learn=True)
    Y = exact.regressor(ref).reshape(-1, exact.n_params)
    tau = Y @ exact.params()["theta"][0]
    err = {}
    for est in ("iv", "ls"):
        lr = make_learner("direct-inverse", estimator=est)
        _rms(arm, lr, ref, trials=3, learn=True, hardware=enc)
        err[est] = np.sqrt(np.mean((Y @ lr.params()["theta"][0] - tau) ** 2) / np.mean(tau ** 2))
    assert err["iv"] < 0.005, err
    assert err["ls"] > 3 * err["iv"], err


def test_direct_inverse_refuses_a_basis_not_affine_in_the_acceleration():
    with pytest.raises(ConfigError, match="affine in the acceleration"):
        make_learner("direct-inverse", basis="rff")


# ---------------------------------------------------------------- options and the rooms
def test_learner_modules_read_no_model():
    for path in LEARNER_FILES:
        names = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
        bad = {n for n in names if n.split(".")[0] == "mujoco" or n.startswith("fel_mj.arm.model")}
        assert bad == set(), path.name


@pytest.mark.parametrize("kind, opts, match", [
    ("nl-mimo-fel", {"gain": 2.5}, "gain"),
    ("nl-mimo-fel", {"law": "sgd"}, "law"),
    ("nl-mimo-fel", {"basis": "splines"}, "basis must be one of"),
    ("nl-mimo-fel", {"basis": "revolute", "harmonics": 0}, "harmonics"),
    ("nl-mimo-fel", {"basis": "lagrangian", "harmonics": 2}, "takes no option harmonics"),
    ("nl-mimo-fel", {"regularization": -1.0}, "regularization"),
    ("nl-mimo-fel", {"prior_std": 0.0}, "prior_std"),
    ("nl-mimo-fel", {"iterations": 0}, "iterations"),
    ("nl-mimo-fel", {"teach_cutoff": -1.0}, "teach_cutoff"),
    ("nl-mimo-fel", {"friction_v0": -1.0}, "friction_v0 must be a positive velocity"),
    ("nl-mimo-fel", {"stribeck": [0.01, -1]}, "stribeck must be a list of positive velocities"),
    ("nl-mimo-fel", {"friction_v0": None, "stribeck": [0.01]}, "stribeck columns need the Coulomb"),
    ("nl-mimo-fel", {"alpha": 1.0}, "alpha"),
    ("nl-mimo-fel-online", {"alpha": -1.0}, "alpha"),
    ("direct-inverse", {"estimator": "tls"}, "estimator"),
    ("direct-inverse", {"velocity": "angle"}, "unexpected keyword argument 'velocity'"),
    ("direct-inverse", {"cutoff": 0.0}, "cutoff"),
])
def test_bad_options(kind, opts, match):
    with pytest.raises(ConfigError, match=match):
        make_learner(kind, **opts)


@pytest.mark.parametrize("opts, fraction", [
    ({"basis": "revolute"}, 0.01),                  # measured 100, 0.53, 0.16 % of PD over 3 trials on the 2
    ({"friction_v0": None, "stribeck": []}, 0.01),  # the Lagrangian basis without friction columns: 0.0 %
    ({"basis": "rff"}, 0.05),                       # structure-free, slower: 100, 1.56, 1.02 %
])
def test_every_basis_learns(arm, refs, opts, fraction):
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    e = _rms(arm, make_learner("nl-mimo-fel", **opts), refs["2"], trials=3, learn=True)
    assert e[-1] < fraction * pd and e[-1] < e[1] < e[0], (opts, e)


def test_the_basis_is_named_for_what_it_assumes():
    for b in (LagrangianBasis(), RevoluteBasis(), make_basis("rff", n_features=5)):
        o = b.options()
        assert o["assumes"] and o["basis"] == b.name and len(b.param_names()) == b.n_params
    assert "revolute" in LagrangianBasis.assumes and "horizontal plane" in RevoluteBasis.assumes
    assert "smooth function" in make_basis("rff", n_features=5).assumes
