"""fel_mj.gym: the Gymnasium environment is the project's arm and task.

The central check: a PD policy built from the observation, run through the env, gives the
same pen error, sample by sample, as the project's own PD (fel_mj.arm.loop.run_trials with
the NoFeedforward learner and PDFeedback) on the same reference (bit-for-bit in practice;
asserted to 1e-12 relative).
"""

import math
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the optional extra 'gym' (pip install -e '.[gym]')")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import fel_mj.gym  # noqa: E402, F401  (registers the env id)
from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP, PDFeedback
from fel_mj.arm.learners import NoFeedforward
from fel_mj.arm.loop import SensorOptions, run_trials
from fel_mj.arm.metrics import pen_error
from fel_mj.arm.model import HEAVY_MODEL
from fel_mj.arm.references import transfer_reference
from fel_mj.arm.types import RunInfo
from fel_mj.errors import ConfigError, FelValueError, ReferenceError_
from fel_mj.gym import ENV_ID, TwoLinkWriteEnv

KP, KD = np.asarray(DEFAULT_KP), np.asarray(DEFAULT_KD)

# check_env's advice that does not fit this env, by design: the action is a torque in N m within
# the motors' limits (the issue asks for that, not a [-1, 1] box), and joint angles and velocities
# have no natural bound. Any other warning fails the test.
EXPECTED_WARNINGS = ("symmetric and normalized space", "minimum value is -infinity",
                     "maximum value is infinity")


def make(**kw) -> TwoLinkWriteEnv:
    return gymnasium.make(ENV_ID, **kw).unwrapped


def pd_policy(env, obs):
    """kp (q_d - q) + kd (qd_d - qd) from the observation alone (the first preview row is 'now')."""
    q, qd, q_d, qd_d = env.split_observation(obs)
    return KP * (q_d[0] - q) + KD * (qd_d[0] - qd)


def run_episode(env, policy, seed=None):
    """Obs, rewards and per-sample pen errors [m] of one episode (the reset's error first)."""
    obs, info = env.reset(seed=seed)
    observations, rewards, errors = [obs], [], [info["pen_error_m"]]
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(env, obs))
        observations.append(obs)
        rewards.append(reward)
        errors.append(info["pen_error_m"])
        assert terminated is False
        if truncated:
            return np.array(observations), np.array(rewards), np.array(errors), info


class Segments:
    """A listener keeping the write segments of a run."""

    def __init__(self):
        self.write = []

    def on_run_start(self, info): ...

    def on_segment(self, seg):
        if seg.phase == "write":
            self.write.append(seg)

    def on_event(self, t, level, message): ...

    def on_run_end(self, summary, error): ...


def project_pd(env, noise_std=0.0, seed=None):
    """The project's own PD trial on the env's arm and reference: (TrialData, TrialMetrics)."""
    arm = env.arm
    info = RunInfo(run_dir="-", task="t", controller="pd", config={}, model_xml_path=str(arm.xml_path),
                   joint_names=arm.joint_names, link_lengths=arm.link_lengths, dt=arm.timestep, seed=seed,
                   version="0", git_commit=None)
    seg = Segments()
    summary = run_trials(arm, NoFeedforward(), env.reference, trials=1, feedback=PDFeedback(KP, KD), listeners=[seg], info=info,
                         sensors=SensorOptions(noise_std=noise_std), rng=seed)
    return seg.write[0], summary.trials[0]


def gl_works() -> bool:
    env = make(render_mode="rgb_array", width=64, height=48)
    env.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        frame = env.render()
    env.close()
    return frame is not None


# ----------------------------------------------------------------- registration, check_env
def test_registered_and_made_with_options():
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "fel_mj.gym.env:make_env"
    assert spec.vector_entry_point == "fel_mj.gym.vector:TwoLinkWriteVectorEnv"
    env = make(task="ellipse", frame_skip=4, preview=3)
    assert isinstance(env, TwoLinkWriteEnv)
    assert env.reference.name.startswith("ellipse")
    assert env.frame_skip == 4 and env.observation_space.shape == (4 + 4 * 3,)


@pytest.mark.parametrize("kw", [{}, {"frame_skip": 5}, {"frame_skip": 7}, {"task": "ellipse", "frame_skip": 3},
                                {"task": "0", "task_options": {"duration": 2.0}}])
def test_the_spec_holds_the_episode_length_of_the_task_and_frame_skip(kw):
    """gymnasium.make puts max_episode_steps = ceil((N - 1) / frame_skip) in the env's spec, with a TimeLimit
    at that step (which is also where the env itself truncates)."""
    env = gymnasium.make(ENV_ID, **kw)
    base = env.unwrapped
    assert env.spec.max_episode_steps == base.max_episode_steps == math.ceil((base.n_samples - 1) / base.frame_skip)
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, _, truncated, info = env.step(np.zeros(2))
        steps += 1
    assert steps == env.spec.max_episode_steps and info["k"] == base.n_samples - 1
    # a shorter limit asked for is the user's: the outer TimeLimit cuts the episode there
    short = gymnasium.make(ENV_ID, max_episode_steps=10, **kw)
    assert short.spec.max_episode_steps == 10


@pytest.mark.parametrize("kw", [{}, {"task": "ellipse", "frame_skip": 5, "noise_std": 1e-3, "torque_cost": 1e-3},
                                {"normalize_action": True}])
def test_check_env_passes(kw):
    env = make(**kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=not gl_works())
    unexpected = [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)]
    assert unexpected == []
    # the normalized float32 action box is the one check_env advises: its warning is gone
    advised = [str(w.message) for w in caught if "symmetric and normalized space" in str(w.message)]
    assert bool(advised) != bool(kw.get("normalize_action"))


def test_the_normalized_action_is_the_torque_as_a_fraction_of_the_limits():
    torque, frac = make(), make(normalize_action=True)
    assert frac.action_space.dtype == np.float32 and frac.action_space.low.tolist() == [-1, -1]
    assert frac.action_space.high.tolist() == [1, 1] and np.all(torque.action_space.high == torque.torque_limits)
    torque.reset(seed=0)
    frac.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = rng.uniform(-1.3, 1.3, 2).astype(np.float32)  # beyond the box: clipped to the limits on both sides
        o1, r1, *_ = torque.step(a.astype(float) * torque.torque_limits)
        o2, r2, *_ = frac.step(a)
        np.testing.assert_array_equal(o2, o1)
        assert r2 == r1


def test_human_rendering_needs_a_display(monkeypatch):
    """render_mode='human' is offered (MuJoCo's passive viewer); without a display the env refuses it at once,
    in one line, and never opens a viewer (the tests never do)."""
    assert "human" in TwoLinkWriteEnv.metadata["render_modes"]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ConfigError, match="render_mode='human' needs a display and there is none"):
        TwoLinkWriteEnv(render_mode="human")


# ---------------------------------------------------------------- the same arm and task
@pytest.mark.parametrize("task", ["8", "ellipse"])
def test_pd_through_the_env_equals_the_projects_pd(task):
    env = make(task=task)
    _, rewards, errors, _ = run_episode(env, pd_policy)
    seg, metrics = project_pd(env)
    assert errors.shape == (env.reference.n_steps,)  # samples 0 .. N-1, as a trial scores them
    np.testing.assert_allclose(errors, pen_error(seg.pen, seg.pen_ref), rtol=1e-12, atol=1e-15)
    rms_mm = 1e3 * math.sqrt(np.mean(errors**2))
    assert rms_mm == pytest.approx(metrics.pen_error_rms_mm, rel=1e-12)
    assert 1e3 * errors.max() == pytest.approx(metrics.pen_error_max_mm, rel=1e-12)
    # the reward is minus the error of the state the action led to, in metres
    np.testing.assert_array_equal(rewards, -errors[1:])
    assert rms_mm > 1.0  # PD alone leaves millimetres of error: the comparison is not of zeros


def test_noisy_pd_through_the_env_equals_the_projects_with_the_same_seed():
    # the env draws its sensor noise as the loop's Sensors do (one (N, 4) draw, std noise_std on q,
    # 10 noise_std on qd), from np_random seeded like numpy's default_rng(seed)
    env = make(noise_std=2e-4)
    _, _, errors, _ = run_episode(env, pd_policy, seed=11)
    seg, _ = project_pd(env, noise_std=2e-4, seed=11)
    np.testing.assert_allclose(errors, pen_error(seg.pen, seg.pen_ref), rtol=1e-12, atol=1e-15)
    clean = run_episode(make(), pd_policy)[2]
    assert np.max(np.abs(errors - clean)) > 1e-6  # the noise did change the run


def test_another_model_and_a_ready_reference():
    env = make(model=HEAVY_MODEL, task=transfer_reference([0.5, 1.5], [0.8, 1.1], duration=0.3))
    _, _, errors, info = run_episode(env, pd_policy)
    seg, _ = project_pd(env)
    np.testing.assert_allclose(errors, pen_error(seg.pen, seg.pen_ref), rtol=1e-12, atol=1e-15)
    assert env.arm.xml_path.name == HEAVY_MODEL.name
    assert info["t"] == pytest.approx(0.3)


# ------------------------------------------------------------------------- the layout
def test_observation_layout_and_preview():
    H, s = 4, 3
    env = make(preview=H, preview_stride=s)
    ref = env.reference
    n = ref.n_steps
    obs, info = env.reset()
    assert obs.shape == (4 + 4 * H,) and obs.dtype == np.float64
    np.testing.assert_array_equal(obs[:2], ref.q[0])
    np.testing.assert_array_equal(obs[2:4], ref.qd[0])
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        obs, _, _, truncated, info = env.step(rng.uniform(-0.2, 0.2, 2))
        steps += 1
        k = info["k"]
        q, qd, q_d, qd_d = env.split_observation(obs)
        np.testing.assert_array_equal(q, env.arm.q)  # measured = true without noise
        np.testing.assert_array_equal(qd, env.arm.qd)
        rows = np.minimum(k + s * np.arange(H), n - 1)  # past the end: the last sample repeated
        np.testing.assert_array_equal(q_d, ref.q[rows])
        np.testing.assert_array_equal(qd_d, ref.sampled.qd[rows])
        np.testing.assert_array_equal(obs[4:4 + 2 * H], ref.q[rows].ravel())  # row by row
        np.testing.assert_array_equal(obs[4 + 2 * H:], ref.sampled.qd[rows].ravel())
        assert info["t"] == pytest.approx(k * env.physics_dt)
        if truncated:
            break
    assert k == n - 1 and steps == env.max_episode_steps == n - 1


def test_action_space_is_the_models_motor_limits_and_actions_are_clipped():
    env = make()
    limits = env.arm.model.actuator_ctrlrange[:, 1]
    np.testing.assert_array_equal(env.action_space.high, limits)
    np.testing.assert_array_equal(env.action_space.low, -limits)
    env.reset()
    over = env.step(10 * limits)[0]
    env.reset()
    at = env.step(limits)[0]
    np.testing.assert_array_equal(over, at)
    np.testing.assert_array_equal(env.arm.data.ctrl, limits)


def test_torque_cost_is_off_by_default_and_subtracts_c_tau_squared():
    tau = np.array([0.5, -2.0])  # elbow beyond its 1.5 N m limit: the cost is of the applied torque
    env = make()
    env.reset()
    _, r0, _, _, info0 = env.step(tau)
    assert r0 == -info0["pen_error_m"]
    env = make(torque_cost=0.01)
    env.reset()
    _, r1, _, _, info1 = env.step(tau)
    assert info1["pen_error_m"] == info0["pen_error_m"]
    assert r1 == pytest.approx(-info1["pen_error_m"] - 0.01 * (0.5**2 + 1.5**2), rel=1e-15)


def test_frame_skip_holds_the_action_and_averages_the_error():
    skip = 7
    fast, slow = make(frame_skip=1), make(frame_skip=skip)
    n = fast.n_samples
    assert slow.max_episode_steps == math.ceil((n - 1) / skip)
    fast.reset()
    obs, _ = slow.reset()
    steps = 0
    while True:
        a = pd_policy(slow, obs)
        obs, r, _, truncated, info = slow.step(a)
        steps += 1
        sub = []
        while len(sub) < skip:
            fobs, fr, _, ftrunc, finfo = fast.step(a)
            sub.append(fr)
            if ftrunc:
                break
        assert finfo["k"] == info["k"]
        np.testing.assert_array_equal(fobs, obs)
        assert r == pytest.approx(np.mean(sub), rel=1e-12)
        if truncated:
            break
    assert ftrunc and steps == slow.max_episode_steps
    assert len(sub) == (n - 1) - skip * (steps - 1)  # the last step is the rest of the trial
    # dt is the duration of a step, as in Gymnasium's MuJoCo envs
    assert slow.dt == pytest.approx(skip * slow.physics_dt) and fast.dt == fast.physics_dt == 0.001
    assert slow.metadata["render_fps"] == pytest.approx(1 / slow.dt)


# ------------------------------------------------------------------------- noise and seeds
def test_noise_is_seeded_by_reset_and_only_on_the_measurement():
    std = 1e-3
    noisy, clean = make(noise_std=std), make()
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, (400, 2))

    def trace(env, seed):
        obs = [env.reset(seed=seed)[0]]
        obs += [env.step(a)[0] for a in actions]
        return np.array(obs)

    a1, a2, b = trace(noisy, 1), trace(noisy, 1), trace(noisy, 2)
    c = trace(clean, 1)
    np.testing.assert_array_equal(a1, a2)  # same seed, same episode
    assert not np.array_equal(a1[:, :4], b[:, :4])
    d = a1 - c  # the physics is the same (open-loop actions): the difference is the noise
    np.testing.assert_array_equal(d[:, 4:], 0.0)  # the preview is exact
    # 401 x 2 draws: the sample std is within 10 % of the true one with overwhelming probability
    assert np.std(d[:, :2]) == pytest.approx(std, rel=0.1)
    assert np.std(d[:, 2:4]) == pytest.approx(10 * std, rel=0.1)
    np.testing.assert_array_equal(noisy.arm.q, clean.arm.q)


# ---------------------------------------------------------------------------- episodes
def test_step_needs_a_reset_before_and_after_the_trial():
    env = TwoLinkWriteEnv(task=transfer_reference([0.5, 1.5], [0.6, 1.4], duration=0.005))
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step([0.0, 0.0])
    env.reset()
    for _ in range(env.max_episode_steps):
        *_, truncated, _ = env.step([0.0, 0.0])
    assert truncated
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step([0.0, 0.0])
    env.reset()
    env.step([0.0, 0.0])  # a new trial


# ----------------------------------------------------------------------------- rendering
def test_render_rgb_array_offscreen_or_none_with_a_warning():
    env = make(render_mode="rgb_array", width=160, height=120, frame_skip=20)
    obs, _ = env.reset()
    first = env.render()
    if not gl_works():
        assert first is None
        pytest.skip("no OpenGL context (MUJOCO_GL unusable here): render() returned None as documented")
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8
    clean = make(frame_skip=20)
    clean.reset()
    for _ in range(60):
        a = pd_policy(env, obs)
        obs = env.step(a)[0]
        frame = env.render()
        cobs = clean.step(a)[0]
        np.testing.assert_array_equal(obs, cobs)  # rendering leaves the simulation alone
    assert frame.shape == first.shape
    assert np.mean(np.any(frame != first, axis=2)) > 0.001  # the arm moved and the pen left a trace
    env.close()


def test_render_without_render_mode_returns_none():
    env = make()
    env.reset()
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw, error, match", [
    ({"preview": 0}, ConfigError, "preview must be a positive integer"),
    ({"preview_stride": 1.5}, ConfigError, "preview_stride must be a positive integer"),
    ({"frame_skip": True}, ConfigError, "frame_skip must be a positive integer"),
    ({"torque_cost": -1.0}, ConfigError, "torque_cost must be a number >= 0"),
    ({"noise_std": -1e-3}, ConfigError, "noise_std must be a finite number >= 0"),
    ({"render_mode": "video"}, ConfigError, "render_mode must be None or one of"),
    ({"normalize_action": 1}, ConfigError, "normalize_action must be True or False"),
    ({"task": "ellipsoid"}, ReferenceError_, "ellipsoid"),
    ({"task": 8}, ConfigError, "task must be 'ellipse', one character"),
    ({"task_options": {"dt": 0.002}}, ConfigError, "must not set 'dt'"),
    ({"task_options": {"colour": "red"}}, ConfigError, "task_options for '8'"),
    ({"task": transfer_reference([0.5, 1.5], [0.6, 1.4], duration=0.1, dt=0.002)}, ConfigError,
     "must equal the model step"),
    ({"model": "/nonexistent.xml"}, ConfigError, "model file not found"),
    ({"camera": 3}, ConfigError, "camera must be a camera name"),
    ({"width": 4000}, ConfigError, "must fit the model's offscreen buffer 1280 x 720"),
])
def test_bad_options_one_line_errors(kw, error, match):
    with pytest.raises(error, match=match) as exc:
        TwoLinkWriteEnv(**kw)
    assert isinstance(exc.value, FelValueError) and "\n" not in str(exc.value)


def test_bad_actions_and_reset_options():
    env = TwoLinkWriteEnv()
    env.reset()
    with pytest.raises(ConfigError, match=r"shape \(2,\) instead of \(3,\)"):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match="reset takes no options"):
        env.reset(options={"q0": [0, 0]})


# ------------------------------------------------------------------------------ example
def _example():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "examples" / "gym_pd.py"
    spec = importlib.util.spec_from_file_location("gym_pd_example", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_prints_the_projects_pd_error_and_exits_2_on_bad_input(capsys):
    example = _example()
    assert example.main(["8"]) == 0
    out = capsys.readouterr().out
    env = make()
    _, metrics = project_pd(env)
    assert f"rms pen error {metrics.pen_error_rms_mm:.3f} mm over the {env.n_samples} samples" in out
    assert example.main(["?"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown character '?'") and err.count("\n") == 1
