"""fel_mj.gym.vector: the native vector env on mujoco.batch.Batch is N copies of the single env.

It is the registered vector entry point, it passes the checks Gymnasium's vector envs hold to
(batched spaces, dtypes and shapes, seeding, NEXT_STEP autoreset, reset masks, info masks), and
over whole episodes it equals SyncVectorEnv of the same env: the observations bit for bit, the
rewards and infos to 1e-12 (numpy's cos against libm's in the pen error).
"""

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the optional extra 'gym' (pip install -e '.[gym]')")
from gymnasium.vector import AutoresetMode  # noqa: E402

import fel_mj.gym  # noqa: E402, F401  (registers the env id)
from fel_mj.errors import ConfigError, PhysicsError  # noqa: E402
from fel_mj.gym import ENV_ID, TwoLinkWriteVectorEnv  # noqa: E402

N = 5


def both(**kw):
    """The native vector env and SyncVectorEnv of the same options."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns about a missing or wrong autoreset metadata
        native = gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point", **kw)
    sync = gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode="sync", **kw)
    return native, sync


def assert_same_step(a, b, what):
    (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) = a, b
    np.testing.assert_array_equal(oa, ob, err_msg=f"obs {what}")
    np.testing.assert_allclose(ra, rb, rtol=1e-12, atol=1e-18, err_msg=f"reward {what}")
    np.testing.assert_array_equal(ta, tb, err_msg=f"terminated {what}")
    np.testing.assert_array_equal(ua, ub, err_msg=f"truncated {what}")
    assert set(ia) == set(ib), what
    for key in ib:
        assert ia[key].shape == ib[key].shape and ia[key].dtype.kind == ib[key].dtype.kind, (key, what)
        np.testing.assert_allclose(ia[key], ib[key], rtol=1e-12, atol=1e-18, err_msg=f"{key} {what}")


def check_batched(env, obs, info=None):
    """What a Gymnasium vector env returns: batched arrays inside the batched spaces."""
    assert obs.shape == (N, *env.single_observation_space.shape) and obs.dtype == env.single_observation_space.dtype
    assert env.observation_space.contains(obs)
    for key, value in (info or {}).items():
        if not key.startswith("_"):
            assert value.shape == (N,) and info[f"_{key}"].dtype == np.bool_, key


def test_the_vector_entry_point_is_the_native_batched_env():
    native, sync = both()
    assert isinstance(native.unwrapped, TwoLinkWriteVectorEnv) and type(sync).__name__ == "SyncVectorEnv"
    # make_vec's own default mode is the vector entry point
    assert isinstance(gymnasium.make_vec(ENV_ID, num_envs=2).unwrapped, TwoLinkWriteVectorEnv)
    assert native.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert native.num_envs == N and native.single_action_space == sync.single_action_space
    assert native.single_observation_space == sync.single_observation_space
    assert native.action_space == sync.action_space and native.observation_space == sync.observation_space
    assert native.unwrapped.dt == sync.envs[0].unwrapped.dt


@pytest.mark.parametrize("kw", [{}, {"frame_skip": 7, "noise_std": 1e-3, "torque_cost": 1e-3},
                                {"task": "ellipse", "frame_skip": 4, "normalize_action": True, "preview": 3,
                                 "preview_stride": 5}])
def test_equal_to_sync_vector_env_over_episodes_autoresets_and_partial_resets(kw):
    native, sync = both(**kw)
    rng = np.random.default_rng(7)
    scale = 1.0 if kw.get("normalize_action") else native.unwrapped.env.torque_limits
    oa, ia = native.reset(seed=11)
    ob, ib = sync.reset(seed=11)
    check_batched(native, oa, ia)
    np.testing.assert_array_equal(oa, ob)
    steps = native.unwrapped.max_episode_steps
    for t in range(steps + 4):  # through the end of the episode and the NEXT_STEP autoreset
        actions = rng.uniform(-1.2, 1.2, (N, 2)) * scale
        a, b = native.step(actions), sync.step(actions)
        assert_same_step(a, b, f"step {t}")
        check_batched(native, a[0], a[4])
        assert a[1].dtype == np.float64 and a[2].dtype == a[3].dtype == np.bool_ and not a[2].any()
        if t == steps - 1:
            assert a[3].all()  # every copy ends on the same step (one task)
        if t == steps:
            assert (a[1] == 0).all() and (a[4]["k"] == 0).all()  # the autoreset step: reset obs, reward 0
    # a partial reset, then the masked copies restart while the others go on
    mask = np.array([True, False, True, False, False])
    oa, ia = native.reset(seed=[1, 2, 3, 4, 5], options={"reset_mask": mask})
    ob, ib = sync.reset(seed=[1, 2, 3, 4, 5], options={"reset_mask": mask})
    np.testing.assert_array_equal(oa, ob)
    for key in ib:
        np.testing.assert_allclose(ia[key], ib[key], rtol=1e-12, atol=0, err_msg=key)
    for t in range(25):
        actions = rng.uniform(-1, 1, (N, 2)) * scale
        assert_same_step(native.step(actions), sync.step(actions), f"after the partial reset, step {t}")


def test_seeding_is_deterministic_and_per_copy():
    env = TwoLinkWriteVectorEnv(3, noise_std=1e-3)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], a[1])  # copy i is seeded 5 + i: its own noise
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(c[0], a[1])  # copy 0 seeded 6 = copy 1 seeded 5 + 1


def test_max_episode_steps_cuts_the_episode_short():
    env = TwoLinkWriteVectorEnv(2, frame_skip=10, max_episode_steps=4)
    env.reset(seed=0)
    out = [env.step(np.zeros((2, 2)))[3] for _ in range(5)]
    assert [bool(t.all()) for t in out] == [False, False, False, True, False]


def test_bad_input_one_line_errors():
    with pytest.raises(ConfigError, match="num_envs must be a positive integer"):
        TwoLinkWriteVectorEnv(0)
    with pytest.raises(ConfigError, match="renders nothing"):
        TwoLinkWriteVectorEnv(2, render_mode="rgb_array")
    with pytest.raises(ConfigError, match="frame_skip must be a positive integer"):
        TwoLinkWriteVectorEnv(2, frame_skip=0)  # the single env's checks
    env = TwoLinkWriteVectorEnv(2)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros((2, 2)))
    env.reset()
    with pytest.raises(ConfigError, match=r"actions must be \(2, 2\)"):
        env.step(np.zeros(2))
    with pytest.raises(ConfigError, match="reset_mask"):
        env.reset(options={"reset_mask": [True, False]})
    with pytest.raises(ConfigError, match="reset takes no options but reset_mask"):
        env.reset(options={"q0": 1})
    with pytest.raises(PhysicsError, match="non-finite torque .* copy 1"):
        env.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
