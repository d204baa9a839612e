"""A Gymnasium environment of the two-link arm writing one task: bring your own agent.

:class:`TwoLinkWriteEnv` is the arm of :class:`fel_mj.arm.model.ArmModel` and a
task of :mod:`fel_mj.arm.references` (a one-stroke character, 001 Fig. 3, or an
ellipse, 001 Fig. 8) behind the Gymnasium API, so a reinforcement-learning or
learning-control agent sees the same arm and the same task as the project's own
controllers. One episode is one trial of the task.

Time
    The reference is sampled at the model's step ``physics_dt`` (1 ms for the
    shipped models); sample ``k`` is time ``k physics_dt``.
    :meth:`~TwoLinkWriteEnv.reset` puts the arm at the reference's first sample
    (``q_d[0]``, ``qd_d[0]``), ``k = 0``. A :meth:`~TwoLinkWriteEnv.step` holds the
    action for ``frame_skip`` physics steps, so ``dt = frame_skip * physics_dt`` is
    the duration of a step, as in Gymnasium's MuJoCo environments (the last step is
    shorter when ``N - 1`` is not a multiple of ``frame_skip``: the episode ends
    exactly at the last sample ``N - 1``). An episode has
    ``max_episode_steps = ceil((N - 1) / frame_skip)`` steps, which ``gymnasium.make``
    also puts in the env's spec (a ``TimeLimit`` at the same step), and ends with
    ``truncated=True`` (``terminated`` is always False: the trial has no failure
    state; a diverged simulation raises :class:`~fel_mj.errors.PhysicsError`).

Action, shape (2,)
    Joint torques (shoulder, elbow) [N m] in a ``Box(-T, T)`` (float64) whose bounds
    ``T`` are the motors' ``ctrlrange`` read from the model; actions outside are
    clipped. With ``normalize_action=True`` the action is the torque as a fraction of
    the limits instead, in a float32 ``Box(-1, 1)``: torque = action * T (clipped to
    [-1, 1] first), the box ``check_env`` advises.

Observation, shape (4 + 4 H,), float64
    ============================  ==================================================
    ``obs[0:2]``                  measured q (shoulder, elbow) [rad]
    ``obs[2:4]``                  measured qd [rad/s]
    ``obs[4 : 4+2H]``             preview of q_d: samples ``k, k+s, ..., k+(H-1)s``,
                                  row by row (``q_d[k,0], q_d[k,1], q_d[k+s,0], ...``) [rad]
    ``obs[4+2H : 4+4H]``          the same samples of qd_d on the control grid (the backward
                                  difference of q_d, :attr:`Reference.sampled`) [rad/s]
    ============================  ==================================================

    ``H`` is ``preview`` and ``s`` is ``preview_stride``; samples past the end
    repeat the last one (the arm is to stay at rest there). The first preview
    row is the reference *now*, so the PD law ``kp (q_d - q) + kd (qd_d - qd)``
    reads it from ``obs[4:6]`` and ``obs[4+2H : 6+2H]``;
    :meth:`~TwoLinkWriteEnv.split_observation` cuts an observation into its four
    parts. With ``noise_std > 0`` the measured q and qd carry white Gaussian
    noise (the loop's :class:`~fel_mj.arm.loop.SensorOptions` convention: std
    ``noise_std`` [rad] on q, ``noise_std_qd`` [rad/s], by default ``10 *
    noise_std``, on qd), drawn from the env's ``np_random`` (seeded by
    ``reset(seed=...)``); the physics never sees the noise.

Reward [m]
    Minus the pen error: the Cartesian distance between the pen and the
    intended pen path, averaged over the physics steps of the env step (the
    state after each), the error :func:`fel_mj.arm.metrics.pen_error` scores.
    With ``torque_cost = c > 0`` it is also minus ``c (tau_0^2 + tau_1^2)`` of the
    applied (clipped) torque [m / (N m)^2]; off by default.

Info
    ``t`` [s] and ``k`` (the sample the arm is at), ``pen_error_m`` (at that
    sample; ``reset`` gives the initial one, so the ``N`` values of an episode
    with ``frame_skip=1`` are the ``N`` samples a project trial scores).

Rendering
    ``rgb_array``: offscreen frames (``mujoco.Renderer``). ``human``: MuJoCo's passive
    viewer, synced once per env step and paced to real time (``dt``); it needs a
    display, and without one the env refuses the mode when it is made.

Vectorized
    :class:`fel_mj.gym.vector.TwoLinkWriteVectorEnv` steps N copies in one
    ``mujoco.batch.Batch``; it is the registered vector entry point
    (``gymnasium.make_vec(ENV_ID, num_envs=N)``).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, Mapping

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from fel_mj.arm.budget import Budget
from fel_mj.arm.loop import SensorOptions
from fel_mj.arm.model import DEFAULT_MODEL, ArmModel
from fel_mj.arm.references import character_reference, ellipse_reference
from fel_mj.arm.types import Reference
from fel_mj._check import finite_number
from fel_mj.errors import ConfigError

__all__ = ["TwoLinkWriteEnv", "DEFAULT_PREVIEW", "make_env", "RENDER_MODES", "has_display"]

#: Default preview length H [samples].
DEFAULT_PREVIEW: int = 10

_REFERENCE_DOTS = 200  # reference pen path markers drawn by render()
#: The render modes of the env (``human`` only with a display).
RENDER_MODES = ("human", "rgb_array")


def has_display() -> bool:
    """True when a window can open (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _positive_int(x: Any, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 1:
        raise ConfigError(f"{name} must be a positive integer, got {x!r}")
    return int(x)


class TwoLinkWriteEnv(gymnasium.Env):
    """The two-link arm tracking one task, one trial per episode (see the module docstring).

    Parameters
    ----------
    task : str or Reference, optional
        ``"ellipse"`` (:func:`~fel_mj.arm.references.ellipse_reference`), one
        character of :func:`~fel_mj.arm.references.supported_characters`
        (:func:`~fel_mj.arm.references.character_reference`), or a ready
        :class:`~fel_mj.arm.types.Reference` sampled at the model's step.
        Default ``"8"``.
    model : path-like, optional
        The MJCF file (:data:`fel_mj.arm.model.DEFAULT_MODEL` by default).
    task_options : mapping, optional
        Keyword arguments of the reference builder (``height``, ``center``,
        ``duration``, ``semi_axes``, ``period``, ...); only with a named task.
    preview : int, optional
        H, the number of reference samples in the observation (>= 1).
    preview_stride : int, optional
        s, the spacing of the preview samples [model steps] (>= 1).
    frame_skip : int, optional
        Physics steps per env step, the action held over them (>= 1).
    noise_std : float [rad], optional
        Sensor noise on the measured q (0: none).
    noise_std_qd : float [rad/s] or None, optional
        Sensor noise on the measured qd; None means ``10 * noise_std``.
    torque_cost : float [m / (N m)^2], optional
        Weight of the squared torque subtracted from the reward (0: off).
    normalize_action : bool, optional
        The action as a fraction of the torque limits in a float32 ``Box(-1, 1)``
        (default False: torques [N m] in ``Box(-T, T)``).
    render_mode : {None, "rgb_array", "human"}, optional
        ``"rgb_array"`` renders offscreen with ``mujoco.Renderer`` (set
        ``MUJOCO_GL=egl`` or ``osmesa`` on a machine without a display); if no
        OpenGL context can be made, :meth:`render` warns once and returns None.
        ``"human"`` opens MuJoCo's passive viewer (needs a display).
    width, height : int [pixels], optional
        Size of a rendered frame (at most the model's offscreen buffer).
    camera : str or None, optional
        Camera name of the model (the shipped models have ``"top"``); None or a
        name the model lacks uses MuJoCo's default free camera.
    budget : Budget, optional
        The memory bound (:class:`fel_mj.arm.budget.Budget`, 4096 MB by default): the task's
        duration and the preview (H, s) are checked against it before anything is allocated.

    Attributes
    ----------
    arm : ArmModel
    reference : Reference
        The task; sample ``k`` at time ``k * dt``.
    physics_dt : float [s]
        The model's step (the reference's sample period).
    dt : float [s]
        The duration of an env step, ``frame_skip * physics_dt``.
    torque_limits : (2,) ndarray [N m]

    Raises
    ------
    ConfigError
        A bad option (the message names it and what is accepted).
    ReferenceError_, ReachError
        A task that cannot be built on this arm.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1000}

    def __init__(self, task: str | Reference = "8", *, model: str | os.PathLike[str] = DEFAULT_MODEL,
                 task_options: Mapping[str, Any] | None = None, preview: int = DEFAULT_PREVIEW,
                 preview_stride: int = 1, frame_skip: int = 1, noise_std: float = 0.0,
                 noise_std_qd: float | None = None, torque_cost: float = 0.0, normalize_action: bool = False,
                 render_mode: str | None = None, width: int = 480, height: int = 360,
                 camera: str | None = "top", budget: Budget | None = None) -> None:
        self.preview = _positive_int(preview, "preview")
        self.preview_stride = _positive_int(preview_stride, "preview_stride")
        budget = Budget() if budget is None else budget
        if not isinstance(budget, Budget):
            raise ConfigError(f"budget must be a fel_mj.arm.budget.Budget, got {type(budget).__name__}")
        # the preview's padding (q_d, qd_d: 32 B per sample) and the observation, before any of it exists
        budget.check_bytes(self.preview * self.preview_stride * 32.0 + (4 + 4 * self.preview) * 8.0 * 4,
                           f"a preview of {self.preview} samples every {self.preview_stride} steps",
                           "lower preview or preview_stride")
        self.frame_skip = _positive_int(frame_skip, "frame_skip")
        self.torque_cost = finite_number(torque_cost, "torque_cost", strict=False,
                                         must="must be a number >= 0 [m / (N m)^2]", refuse_bool=True)
        self.sensor_options = SensorOptions(noise_std=noise_std, noise_std_qd=noise_std_qd)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                              f"got {render_mode!r}")
        if render_mode == "human" and not has_display():
            raise ConfigError("render_mode='human' needs a display and there is none; use render_mode='rgb_array' "
                              "(offscreen frames, MUJOCO_GL=egl)")
        if not isinstance(normalize_action, bool):
            raise ConfigError(f"normalize_action must be True or False, got {normalize_action!r}")
        self.normalize_action = normalize_action
        self.render_mode = render_mode
        self._width = _positive_int(width, "width")
        self._height = _positive_int(height, "height")
        if camera is not None and not isinstance(camera, str):
            raise ConfigError(f"camera must be a camera name of the model or None, got {camera!r}")

        self.arm = ArmModel(model)
        self.physics_dt = float(self.arm.timestep)
        self.dt = self.physics_dt * self.frame_skip
        vis = self.arm.model.vis.global_
        if self._width > vis.offwidth or self._height > vis.offheight:
            raise ConfigError(f"width x height must fit the model's offscreen buffer {vis.offwidth} x "
                              f"{vis.offheight} pixels (<visual><global offwidth offheight>), "
                              f"got {self._width} x {self._height}")
        self._check_task_size(task, task_options, budget)
        self.reference = self._build_reference(task, task_options)
        self.torque_limits = np.array(self.arm.torque_limits, dtype=float)
        # the modes this instance can render here: "human" only with a display (check_env tries every one)
        modes = [m for m in self.metadata["render_modes"] if m != "human" or has_display()]
        self.metadata = {**self.metadata, "render_modes": modes, "render_fps": 1.0 / self.dt}

        ref = self.reference
        n = ref.n_steps
        H, s = self.preview, self.preview_stride
        pad = H * s
        # the reference padded with its last sample, so every preview is a slice (no per-step branching)
        self._q_pad = np.vstack([ref.q, np.repeat(ref.q[-1:], pad, axis=0)])
        # qd_d on the control grid (Reference.sampled: the backward difference, what a measured
        # velocity is compared with), as the project's own feedback takes it
        qd = ref.sampled.qd
        self._qd_pad = np.vstack([qd, np.repeat(qd[-1:], pad, axis=0)])
        self._pen_ref = ref.pen.tolist()  # Python floats for the per-step error
        self._n = n
        self._obs = np.empty(4 + 4 * H)
        self._pen = np.empty(2)
        self._noise: np.ndarray | None = None
        self._k = 0
        self._done = True

        if normalize_action:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(-self.torque_limits, self.torque_limits, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4 + 4 * H,), dtype=np.float64)

        self._camera = camera if camera is not None and self._has_camera(camera) else None
        self._renderer: mujoco.Renderer | None = None
        self._render_data: mujoco.MjData | None = None
        self._render_failed = False
        self._viewer = None
        self._last_sync = 0.0
        self._trace: list[tuple[float, float]] = []

    # ------------------------------------------------------------ building
    def _check_task_size(self, task: Any, options: Any, budget: Budget) -> None:
        """The memory budget of the task (its duration) and of the padded preview, before the reference is built."""
        from fel_mj.arm import references as refs

        if isinstance(task, Reference):
            n = task.n_steps
        else:
            kw = dict(options) if isinstance(options, Mapping) else {}
            try:
                if task == "ellipse":
                    duration = refs.ellipse_duration(float(kw.get("period", refs.ELLIPSE_PERIOD)),
                                                     int(kw.get("loops", 1)),
                                                     None if kw.get("ramp") is None else float(kw["ramp"]))
                else:
                    duration = float(kw.get("duration", refs.CHAR_DURATION))
            except (TypeError, ValueError, OverflowError):
                return  # a bad value: the reference builder refuses it with its own message
            if not (math.isfinite(duration) and duration > 0):
                return
            n = budget.check_segment(duration, self.physics_dt, "the task")
        budget.check_bytes((n + self.preview * self.preview_stride) * 32.0,
                           f"the task's {n} samples with a preview of {self.preview} x {self.preview_stride} steps",
                           "a shorter task or a smaller preview")

    def _build_reference(self, task: Any, options: Mapping[str, Any] | None) -> Reference:
        if isinstance(task, Reference):
            if options:
                raise ConfigError("task_options apply to a named task, not to a ready Reference")
            if abs(task.dt - self.physics_dt) > 1e-12:
                raise ConfigError(f"the reference's dt {task.dt} s must equal the model step {self.physics_dt} s")
            return task
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError(f"task_options must be a mapping of reference options, got {options!r}")
        kwargs = dict(options or {})
        for reserved in ("dt", "link_lengths"):
            if reserved in kwargs:
                raise ConfigError(f"task_options must not set {reserved!r}: the model fixes it")
        if not isinstance(task, str):
            raise ConfigError(f"task must be 'ellipse', one character (e.g. '8') or a Reference, got {task!r}")
        try:
            if task == "ellipse":
                return ellipse_reference(dt=self.physics_dt, link_lengths=self.arm, **kwargs)
            return character_reference(task, dt=self.physics_dt, link_lengths=self.arm, **kwargs)
        except TypeError as exc:  # an unknown keyword of the reference builder
            raise ConfigError(f"task_options for {task!r}: {exc}") from None

    def _has_camera(self, name: str) -> bool:
        try:
            self.arm.model.camera(name)
        except KeyError:
            return False
        return True

    # ----------------------------------------------------------- the API
    @property
    def n_samples(self) -> int:
        """N, the reference's number of samples (an episode runs from sample 0 to N - 1)."""
        return self._n

    @property
    def max_episode_steps(self) -> int:
        """Env steps of one episode: ``ceil((N - 1) / frame_skip)``."""
        return -(-(self._n - 1) // self.frame_skip)

    def split_observation(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Cut an observation into measured q (2,), qd (2,), and the previews q_d (H, 2), qd_d (H, 2).

        Views into ``obs`` (no copies); see the module docstring for the layout.
        """
        obs = np.asarray(obs)
        if obs.shape != self.observation_space.shape:
            raise ConfigError(f"obs must have shape {self.observation_space.shape} instead of {obs.shape}")
        H = self.preview
        return obs[0:2], obs[2:4], obs[4:4 + 2 * H].reshape(H, 2), obs[4 + 2 * H:].reshape(H, 2)

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start a trial: the arm at the reference's first sample (``q_d[0]``, ``qd_d[0]``), ``k = 0``.

        Parameters
        ----------
        seed : int, optional
            Seeds ``np_random`` (the sensor noise, the only randomness).
        options : mapping, optional
            None or empty (no reset options yet).

        Returns
        -------
        obs : (4 + 4 H,) ndarray
        info : dict
        """
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError(f"reset options must be None or a dict; accepted keys: none (this env has no reset "
                              f"options yet), got {type(options).__name__} {options!r:.60}")
        if options:
            raise ConfigError(f"reset takes no options (accepted keys: none), got keys {sorted(map(str, options))}")
        ref = self.reference
        self.arm.reset(ref.q[0], ref.qd[0])
        o = self.sensor_options
        if o.noise_std > 0 or o.velocity_noise > 0:
            # one draw of the whole trial's noise, the loop's Sensors.noise convention
            z = self.np_random.standard_normal((self._n, 4))
            z[:, :2] *= o.noise_std
            z[:, 2:] *= o.velocity_noise
            self._noise = z
        else:
            self._noise = None
        self._k = 0
        self._done = False
        if self.render_mode is not None:
            self._trace_reset()
        out = self._observe(), self._info(self._error())
        if self.render_mode == "human":
            self.render()
        return out

    def step(self, action):
        """Hold the torque ``action`` [N m] for ``frame_skip`` physics steps (clipped to the limits).

        Returns
        -------
        obs, reward, terminated, truncated, info
            ``reward`` [m] as in the module docstring; ``truncated`` is True at
            the trial's last sample.
        """
        if self._done:
            raise gymnasium.error.ResetNeeded("the trial is over (or never started): call reset() first")
        try:
            a = np.asarray(action)
            bad = a.dtype.kind not in "biuf"  # strings, objects, complex (its imaginary part would be dropped)
            if not bad:
                a = a.astype(float, copy=False)
        except (TypeError, ValueError):  # ragged sequences
            bad = True
        if bad or a.shape != (2,):
            what = "2 torques as fractions of the limits" if self.normalize_action else \
                "2 joint torques (shoulder, elbow) [N m]"
            got = str(a.shape) if not bad else f"{type(action).__name__} {action!r:.60}"
            raise ConfigError(f"action must be {what}, real numbers in the action space {self.action_space}: "
                              f"shape (2,) instead of {got}")
        lim = self.torque_limits
        if self.normalize_action:  # the fraction, clipped to [-1, 1], times the limit (NaN passes to apply)
            t0 = float(lim[0]) * min(max(float(a[0]), -1.0), 1.0)
            t1 = float(lim[1]) * min(max(float(a[1]), -1.0), 1.0)
        else:
            t0 = min(max(float(a[0]), -float(lim[0])), float(lim[0]))
            t1 = min(max(float(a[1]), -float(lim[1])), float(lim[1]))
        arm = self.arm
        arm.apply((t0, t1))  # raises PhysicsError on NaN (min/max pass NaN through)
        k = self._k
        n = min(self.frame_skip, self._n - 1 - k)
        err_sum = 0.0
        for _ in range(n):
            arm.step(1)
            k += 1
            err_sum += self._error(k)
        self._k = k
        err = self._last_error
        reward = -err_sum / n
        if self.torque_cost:
            reward -= self.torque_cost * (t0 * t0 + t1 * t1)
        truncated = k >= self._n - 1
        self._done = truncated
        if self.render_mode is not None:
            self._trace_add()
        if self.render_mode == "human":
            self.render()
        return self._observe(), reward, False, truncated, self._info(err)

    # ----------------------------------------------------------- internals
    def _error(self, k: int = 0) -> float:
        """Pen error [m] at sample k (the arm's current state), kept as ``_last_error``."""
        p = self.arm.pen_xy(self._pen)
        r = self._pen_ref[k]
        e = math.hypot(float(p[0]) - r[0], float(p[1]) - r[1])
        self._last_error = e
        return e

    def _observe(self) -> np.ndarray:
        k, H, s = self._k, self.preview, self.preview_stride
        obs = self._obs
        obs[0:2] = self.arm.q
        obs[2:4] = self.arm.qd
        if self._noise is not None:
            obs[0:4] += self._noise[k]
        obs[4:4 + 2 * H] = self._q_pad[k:k + H * s:s].ravel()
        obs[4 + 2 * H:] = self._qd_pad[k:k + H * s:s].ravel()
        return obs.copy()

    def _info(self, err: float) -> dict[str, float | int]:
        return {"t": self._k * self.physics_dt, "k": self._k, "pen_error_m": err}

    # ----------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 of the arm, the reference (grey) and the pen trace (red).

        None when ``render_mode`` is None or no OpenGL context can be made
        (warned once; set ``MUJOCO_GL=egl`` or ``osmesa``).
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called with render_mode=None; make the env with "
                                  "render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            return self._render_human()
        if self._renderer is None:
            if self._render_failed:
                return None
            try:
                self._renderer = mujoco.Renderer(self.arm.model, self._height, self._width)
            except Exception as exc:  # no GL context (MUJOCO_GL unset or unusable), or a size too big
                self._render_failed = True
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                gymnasium.logger.warn(f"rgb_array rendering is unavailable ({first}); "
                                      f"set MUJOCO_GL=egl or osmesa (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r})")
                return None
            self._render_data = mujoco.MjData(self.arm.model)
        m, d = self.arm.model, self._render_data
        # a scratch copy of the state: the env's own MjData is left exactly as mj_step left it
        d.qpos[:] = self.arm.q
        mujoco.mj_forward(m, d)
        r = self._renderer
        r.update_scene(d, camera=self._camera if self._camera is not None else -1)
        z = float(d.site_xpos[m.site("pen").id][2])
        base = self.arm.base_xy
        ref = self.reference.pen
        idx = np.linspace(0, ref.shape[0] - 1, _REFERENCE_DOTS).astype(int)
        self._add_dots(r.scene, ref[idx] + base, z, (0.45, 0.45, 0.45, 1.0), 0.0015)
        trace = np.asarray(self._trace)
        trace = trace[::max(1, len(trace) // _REFERENCE_DOTS)]
        self._add_dots(r.scene, np.vstack([trace, trace[-1:]]) + base, z, (0.85, 0.1, 0.1, 1.0), 0.0012)
        return r.render()

    def _render_human(self) -> None:
        """MuJoCo's passive viewer on the env's own MjData, synced and paced to real time (``dt``)."""
        import mujoco.viewer

        if self._viewer is None:
            self._viewer = mujoco.viewer.launch_passive(self.arm.model, self.arm.data, show_left_ui=False,
                                                        show_right_ui=False)
            scn = self._viewer.user_scn  # the reference path, drawn once (the viewer keeps user geoms)
            ref = self.reference.pen[np.linspace(0, self.reference.pen.shape[0] - 1, _REFERENCE_DOTS).astype(int)]
            z = float(self.arm.data.site_xpos[self.arm.model.site("pen").id][2])
            self._add_dots(scn, ref + self.arm.base_xy, z, (0.45, 0.45, 0.45, 1.0), 0.0015)
        if not self._viewer.is_running():
            return None
        wait = self._last_sync + self.dt - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self._viewer.sync()
        self._last_sync = time.perf_counter()
        return None

    def _trace_reset(self) -> None:
        self._trace.clear()
        self._trace_add()

    def _trace_add(self) -> None:
        p = self.arm.pen_xy()
        self._trace.append((float(p[0]), float(p[1])))

    @staticmethod
    def _add_dots(scene: mujoco.MjvScene, xy: np.ndarray, z: float, rgba, radius: float) -> None:
        size = np.array([radius, 0.0, 0.0])
        mat = np.eye(3).ravel()
        color = np.asarray(rgba, dtype=np.float32)
        # keep the last points of a long trace when the scene is nearly full
        room = scene.maxgeom - scene.ngeom
        for x, y in xy[-room:] if room > 0 else ():
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(g, int(mujoco.mjtGeom.mjGEOM_SPHERE), size, np.array([x, y, z]), mat, color)
            scene.ngeom += 1

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def make_env(**kwargs: Any) -> gymnasium.Env:
    """The registered entry point: a :class:`TwoLinkWriteEnv` under a ``TimeLimit`` of its own episode length.

    ``gymnasium.make(ENV_ID, ...)`` calls it, so the made env's ``spec.max_episode_steps`` is
    ``ceil((N - 1) / frame_skip)`` for the task and frame skip asked for (a fixed number in the
    registry would cut a longer task short, or leave the spec empty).
    """
    from gymnasium.wrappers import TimeLimit

    env = TwoLinkWriteEnv(**kwargs)
    return TimeLimit(env, max_episode_steps=env.max_episode_steps)


make_env.metadata = TwoLinkWriteEnv.metadata  # gymnasium.make reads the render modes from the entry point
