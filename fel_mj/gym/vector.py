"""A native vector environment of the arm: N copies of :class:`~fel_mj.gym.env.TwoLinkWriteEnv` in one batch.

:class:`TwoLinkWriteVectorEnv` steps every copy in one ``mujoco.batch.Batch`` (the project's
batched engine, as :mod:`fel_mj.arm.batch` runs it: one C call steps every arm on the
batch's threads, non-persistent, so each thread steps its rows in one MjData that stays in
cache), and computes the observations, rewards and infos of all copies with numpy over the
(N, ...) arrays: no Python loop over the copies. It is the registered vector entry point::

    import gymnasium, fel_mj.gym
    envs = gymnasium.make_vec("fel_mj/TwoLinkWrite-v0", num_envs=32, frame_skip=5)

Every option of the single env is taken (except rendering), and each copy is that env,
step for step: the same reset state, the same clipping, the same sensor noise drawn from
each copy's own generator (seeded ``seed + i`` by ``reset(seed=seed)``, as
``SyncVectorEnv`` seeds its copies), the same reward and info; ``tests/test_gym.py``
checks it against ``SyncVectorEnv`` over whole episodes, autoresets and partial resets.
Autoreset follows Gymnasium's default mode ``NEXT_STEP``: the step after a copy's episode
ended resets that copy (its action is ignored, its reward 0), and ``reset`` takes
``options={"reset_mask": mask}``. ``python examples/gym_vector_speed.py`` measures the
steps per second against ``SyncVectorEnv`` (docs/gym.md).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from fel_mj.errors import ConfigError, PhysicsError
from fel_mj.gym.env import TwoLinkWriteEnv

__all__ = ["TwoLinkWriteVectorEnv"]


class TwoLinkWriteVectorEnv(VectorEnv):
    """N copies of the two-link arm writing one task, stepped together in one ``mujoco.batch.Batch``.

    Parameters
    ----------
    num_envs : int
        N, the number of copies (>= 1).
    nthread : int, optional
        Threads of the batch (0: every core). The default 1 steps the copies in the caller's
        thread: a vector step is short, and handing it to a second thread cost more than it
        saved up to N = 128 on this 2-core machine (docs/gym.md).
    max_episode_steps : int, optional
        Truncate an episode after this many steps (at most the task's own length,
        ``ceil((N_samples - 1) / frame_skip)``, where every episode ends anyway).
    **env_options
        The options of :class:`~fel_mj.gym.env.TwoLinkWriteEnv` (``task``, ``model``,
        ``task_options``, ``preview``, ``preview_stride``, ``frame_skip``, ``noise_std``,
        ``noise_std_qd``, ``torque_cost``, ``normalize_action``); rendering is not offered
        (``render_mode`` None).

    Attributes
    ----------
    env : TwoLinkWriteEnv
        A copy that holds the task, the spaces and the options (not stepped).
    dt, physics_dt : float [s]
        As the single env's.

    Raises
    ------
    ConfigError
        A bad option (the single env's messages), or a render mode.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, nthread: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, **env_options: Any) -> None:
        import mujoco.batch

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        if render_mode is not None:
            raise ConfigError(f"the vector env renders nothing (render_mode None), got {render_mode!r}; render one "
                              f"copy with gymnasium.make(..., render_mode='rgb_array')")
        if "render_mode" in env_options:
            raise ConfigError("the vector env renders nothing: no render_mode")
        self.env = proto = TwoLinkWriteEnv(**env_options)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.physics_dt, self.dt, self.frame_skip = proto.physics_dt, proto.dt, proto.frame_skip
        steps = proto.max_episode_steps
        if max_episode_steps is not None:
            if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
                    or max_episode_steps < 1:
                raise ConfigError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
            steps = min(steps, int(max_episode_steps))
        self.max_episode_steps = steps
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.dt}
        self.single_observation_space = proto.observation_space
        self.single_action_space = proto.action_space
        self.observation_space = batch_space(proto.observation_space, self.num_envs)
        self.action_space = batch_space(proto.action_space, self.num_envs)
        self.spec = None

        n_env = self.num_envs
        self._batch = mujoco.batch.Batch(proto.arm.model, n_env, nthread, persistent=False)
        self._qpos, self._qvel = self._batch.bind("qpos"), self._batch.bind("qvel")
        self._ctrl = self._batch.bind("ctrl")
        ref = proto.reference
        self._n = proto.n_samples
        self._q0, self._qd0 = np.asarray(ref.q[0], dtype=float), np.asarray(ref.qd[0], dtype=float)
        self._pen_ref = np.asarray(ref.pen, dtype=float)
        self._l1, self._l2 = (float(x) for x in proto.arm.link_lengths)
        self._lim = np.asarray(proto.torque_limits, dtype=float)
        self._nlim = -self._lim
        self._lengths = np.array([self._l1, self._l2])
        H, s = proto.preview, proto.preview_stride
        self._offsets = s * np.arange(H)  # the preview's samples after k
        self._k = np.zeros(n_env, dtype=np.int64)
        self._angles = np.empty((n_env, 2))
        self._elapsed = np.zeros(n_env, dtype=np.int64)
        self._autoreset = np.zeros(n_env, dtype=bool)
        self._started = np.zeros(n_env, dtype=bool)
        o = proto.sensor_options
        self._noisy = o.noise_std > 0 or o.velocity_noise > 0
        self._noise = np.zeros((n_env, self._n, 4)) if self._noisy else None
        self._rngs: list[np.random.Generator | None] = [None] * n_env
        self._all_started = False
        self._lockstep: int | None = None
        self._elapsed0 = 0
        self._any_autoreset = False
        self._simulation_error = mujoco.batch.SimulationError
        self._warned = self._warnings()
        self._total_warnings = int(self._warned.sum())

    # ---------------------------------------------------------------- the API
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: Mapping[str, Any] | None = None):
        """Reset every copy (or those of ``options["reset_mask"]``): the arm at the reference's first sample.

        Parameters
        ----------
        seed : int, sequence of int or None, optional
            ``seed + i`` seeds copy ``i`` (a sequence: one seed per copy), as ``SyncVectorEnv``.
        options : mapping, optional
            ``{"reset_mask": (N,) bool ndarray}``: reset only these copies. No other option.

        Returns
        -------
        obs : (N, 4 + 4 H) ndarray
        info : dict of str to (N,) ndarray, with ``_key`` masks
        """
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError(f"reset options must be None or a dict; accepted keys: reset_mask, got "
                              f"{type(options).__name__} {options!r:.60}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ConfigError(f"reset takes no options but reset_mask, got {sorted(options)}")
        n_env = self.num_envs
        if mask is None:
            mask = np.ones(n_env, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n_env,) and mask.any()):
            raise ConfigError(f"options['reset_mask'] must be a bool ndarray of shape ({n_env},) with a True, "
                              f"got {mask!r}")
        if seed is None:
            seeds: list[int | None] = [None] * n_env
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n_env)]
        else:
            seeds = list(seed)
            if len(seeds) != n_env:
                raise ConfigError(f"seed must be an int or {n_env} seeds (one per copy), got {len(seeds)}")
        ids = np.flatnonzero(mask)
        for i in ids:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = gymnasium.utils.seeding.np_random(seeds[i])
        self._reset_copies(ids)
        self._sync_lockstep()
        obs = self._observe()
        return obs, self._info(self._pen_errors(), mask)

    def step(self, actions):
        """Step every copy (NEXT_STEP autoreset: a copy whose episode ended is reset instead).

        Parameters
        ----------
        actions : (N, 2) array_like
            Torques [N m] (or fractions of the limits with ``normalize_action``), clipped.

        Returns
        -------
        obs (N, 4 + 4 H), rewards (N,), terminations (N,), truncations (N,), infos
        """
        n_env = self.num_envs
        try:
            a = np.asarray(actions)
            bad = a.dtype.kind not in "biuf"  # strings, objects, complex
            if not bad:
                a = a.astype(float, copy=False)
        except (TypeError, ValueError):  # ragged sequences
            bad = True
        if bad or a.shape != (n_env, 2):
            got = f"{type(actions).__name__} {actions!r:.60}" if bad else str(a.shape)
            raise ConfigError(f"actions must be ({n_env}, 2): two real numbers per copy, in the action space "
                              f"{self.action_space}, instead of {got}")
        if not self._all_started:
            if not self._started.all():
                raise gymnasium.error.ResetNeeded("call reset() before step()")
            self._all_started = True
        lim = self._lim
        if self.env.normalize_action:
            tau = lim * np.minimum(np.maximum(a, -1.0), 1.0)
        else:
            tau = np.minimum(np.maximum(a, self._nlim), lim)
        if not math.isfinite(tau.sum()):  # one reduction finds NaN and inf; then the exact copy
            bad = np.flatnonzero(~self._autoreset & ~np.isfinite(tau).all(axis=1))
            if bad.size:
                raise PhysicsError(f"non-finite torque {tau[bad[0]].tolist()} N m in copy {int(bad[0])} "
                                   f"(a diverged controller)")
        k, n_last = self._k, self._n - 1
        k0 = self._lockstep
        if k0 is not None and k0 + self.frame_skip <= n_last and self._elapsed0 + 1 < self.max_episode_steps \
                and not self._any_autoreset:
            # every copy at the same sample, a whole frame skip from the end (the common case): no masks
            self._ctrl[:] = tau
            err_sum = np.zeros(n_env)
            for _ in range(self.frame_skip):
                self._physics_step(None)
                k0 += 1
                err = self._pen_errors(k0)
                err_sum += err
            k += self.frame_skip
            self._lockstep = k0
            self._elapsed += 1
            self._elapsed0 += 1
            self._check_warnings()
            rewards = err_sum / -self.frame_skip
            if self.env.torque_cost:
                rewards -= self.env.torque_cost * np.einsum("ij,ij->i", tau, tau)
            none = np.zeros(n_env, dtype=bool)
            return self._observe(), rewards, none, none.copy(), self._info(err, None)
        reset_now = np.flatnonzero(self._autoreset)
        go = ~self._autoreset
        rewards = np.zeros(n_env)
        if go.any():
            self._ctrl[go] = tau[go]
            todo = np.where(go, np.minimum(self.frame_skip, n_last - k), 0)
            err_sum = np.zeros(n_env)
            for sub in range(int(todo.max())):
                ids = np.flatnonzero(todo > sub)
                self._physics_step(None if ids.size == n_env else ids)
                k[ids] += 1
                err_sum[ids] += self._pen_errors()[ids]
            self._check_warnings()
            rewards = np.where(go, -err_sum / np.maximum(todo, 1), 0.0)
            if self.env.torque_cost:
                rewards -= np.where(go, self.env.torque_cost * np.einsum("ij,ij->i", tau, tau), 0.0)
            self._elapsed[go] += 1
        truncated = go & ((k >= n_last) | (self._elapsed >= self.max_episode_steps))
        if reset_now.size:  # the step after the end: the copy starts its next episode (NEXT_STEP)
            self._reset_copies(reset_now)
        self._autoreset = truncated.copy()
        self._sync_lockstep()
        return (self._observe(), rewards, np.zeros(n_env, dtype=bool), truncated, self._info(self._pen_errors(),
                                                                                               None))

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()

    # ------------------------------------------------------------ internals
    def _reset_copies(self, ids: np.ndarray) -> None:
        """The single env's reset (``ArmModel.reset``: mj_resetData, q0, qd0, zero control, mj_forward)."""
        import mujoco

        b = self._batch
        b.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        self._qpos[ids] = self._q0
        self._qvel[ids] = self._qd0
        self._ctrl[ids] = 0.0
        b.forward(ids)
        self._k[ids] = 0
        self._elapsed[ids] = 0
        self._autoreset[ids] = False
        self._started[ids] = True
        self._warned = self._warnings()
        self._total_warnings = int(self._warned.sum())
        if self._noisy:  # one draw of each copy's trial, the single env's (and the loop's) convention
            o = self.env.sensor_options
            for i in ids:
                z = self._rngs[i].standard_normal((self._n, 4))
                z[:, :2] *= o.noise_std
                z[:, 2:] *= o.velocity_noise
                self._noise[i] = z

    def _physics_step(self, ids) -> None:
        try:
            self._batch.step(ids)
        except self._simulation_error as exc:
            raise PhysicsError(f"the simulation of copy {int(exc.ids[0])} diverged: {exc}") from None

    def _check_warnings(self) -> None:
        """MuJoCo's warning counters of every copy (a silent reset of a non-finite or huge state counts)."""
        total = int(self._batch.warning[:, :, 1].sum())
        if total == self._total_warnings:
            return
        self._total_warnings = total
        warned = self._warnings()
        if (warned > self._warned).any():
            i = int(np.flatnonzero(warned > self._warned)[0])
            self._warned = warned
            raise PhysicsError(f"the simulation of copy {i} diverged (MuJoCo flagged a non-finite or huge state "
                               f"and reset it)")

    def _warnings(self) -> np.ndarray:
        return np.asarray(self._batch.warning[:, :, 1]).sum(axis=1)

    def _pen_errors(self, k0: int | None = None) -> np.ndarray:
        """(N,) pen error [m] at each copy's sample: |pen(q) - pen_ref[k]| (the single env's ``_error``);
        ``k0``: every copy is at that sample."""
        ang = self._angles
        np.cumsum(self._qpos, axis=1, out=ang)  # q1, q1 + q2
        if k0 is not None:
            rx, ry = self._pen_ref[k0]
        else:
            ref = self._pen_ref[self._k]
            rx, ry = ref[:, 0], ref[:, 1]
        return np.hypot(np.cos(ang) @ self._lengths - rx, np.sin(ang) @ self._lengths - ry)

    def _observe(self) -> np.ndarray:
        env, n_env, k = self.env, self.num_envs, self._k
        H = env.preview
        obs = np.empty((n_env, 4 + 4 * H))
        obs[:, 0:2] = self._qpos
        obs[:, 2:4] = self._qvel
        if self._noise is not None:
            obs[:, 0:4] += self._noise[np.arange(n_env), k]
        k0 = self._lockstep
        if k0 is not None:  # every copy at one sample: one preview for all
            s = env.preview_stride
            obs[:, 4:4 + 2 * H] = env._q_pad[k0:k0 + H * s:s].reshape(1, 2 * H)
            obs[:, 4 + 2 * H:] = env._qd_pad[k0:k0 + H * s:s].reshape(1, 2 * H)
            return obs
        idx = k[:, None] + self._offsets[None, :]  # (N, H) samples of the preview (past the end: the pad)
        obs[:, 4:4 + 2 * H] = env._q_pad[idx].reshape(n_env, 2 * H)
        obs[:, 4 + 2 * H:] = env._qd_pad[idx].reshape(n_env, 2 * H)
        return obs

    def _sync_lockstep(self) -> None:
        """The sample of every copy when they all are at the same one (else None): the step's fast path."""
        k = self._k
        same = bool((k == k[0]).all() and (self._elapsed == self._elapsed[0]).all())
        self._lockstep = int(k[0]) if same else None
        self._elapsed0 = int(self._elapsed[0])
        self._any_autoreset = bool(self._autoreset.any())

    def _info(self, err: np.ndarray, mask: np.ndarray | None) -> dict[str, np.ndarray]:
        """Gymnasium's vector info: per key the (N,) values and a ``_key`` mask of the copies that gave one
        (the others 0, as ``SyncVectorEnv`` fills them); ``mask`` None: every copy."""
        if mask is None:
            every = np.ones(self.num_envs, dtype=bool)
            return {"t": self._k * self.physics_dt, "_t": every, "k": self._k.copy(), "_k": every.copy(),
                    "pen_error_m": err, "_pen_error_m": every.copy()}
        return {"t": np.where(mask, self._k * self.physics_dt, 0.0), "_t": mask.copy(),
                "k": np.where(mask, self._k, 0), "_k": mask.copy(),
                "pen_error_m": np.where(mask, err, 0.0), "_pen_error_m": mask.copy()}
