"""Hardware profiles: what sits between the physics and the learner on a real arm.

The ideal arm hands the controller MuJoCo's exact joint angles and velocities and
turns every command into exactly that torque. A real desktop arm does not. A
:class:`HardwareProfile` states, per run and seeded, what a real one does instead:

sensing (physics -> controller)
    - **sensor delay** d whole control steps: the controller sees the state of step k - d;
    - **angle noise** (white, std sigma_q [rad]) added before the encoder;
    - **encoder quantization**: c = 2 pi / (counts per motor turn x gear ratio) [rad], and the
      angle read is rounded to the nearest count, q_m = c round(q / c);
    - **estimated velocity**: a backward difference of the quantized angle followed by a
      first-order low-pass of corner f_c [Hz] (one-pole IIR, exact for a sampled RC filter)::

          v_raw(k) = (q_m(k) - q_m(k_prev)) / (t_k - t_prev)          # k_prev: the last sample received
          v(k)     = v(k-1) + a (v_raw(k) - v(k-1)),  a = 1 - exp(-2 pi f_c dt)

      its -3 dB bandwidth is f_c (below the difference's own Nyquist limit of 1 / (2 dt)),
      its low-frequency lag dt / 2 + 1 / (2 pi f_c);

driving (controller -> physics)
    - **dropped cycles** (probability p per cycle, independent): the sensor frame and the
      command frame of that cycle are lost: the controller holds its last measurement
      (and does not learn from it), the drive holds its last command;
    - **timing jitter** (a sample-and-hold timing error): the new command reaches the drive
      delta_k late, delta_k = min(sigma_j |z_k|, dt) with z_k ~ N(0, 1) (a half-normal lateness
      of scale sigma_j); during the step the drive holds the old command for delta_k, so the
      torque integrated over the physics step is that of
      u_j(k) = (delta_k u(k-1) + (dt - delta_k) u(k)) / dt (exact for the impulse of the step);
    - **current-loop lag**: the current (torque) follows the command through a first-order
      lag of time constant tau_i, i' = (u_j - i) / tau_i, solved exactly over the step; the
      physics receives its average over the step,
      i_avg = u_j + (i(k) - u_j) (tau_i / dt)(1 - e^{-dt/tau_i});
    - **torque constant error and ripple**: the motor makes
      tau = i_avg K_t (1 + epsilon_j) (1 + r sin(n_r G q_j)), with epsilon_j the per-motor
      error of the torque constant, r the relative ripple and n_r ripple cycles per motor
      turn (G the gear ratio: n_r G cycles per joint turn, position-dependent);
    - the command is clipped to the motor limits before the drive (the amplifier's current
      limit), and the torque after the motor again (the MJCF ``ctrlrange``);

friction (in the physics)
    - **Coulomb friction and stiction**: MuJoCo's joint ``frictionloss`` (a dry-friction
      constraint that also sticks the joint while the net torque stays below it), set on
      the model for the run, as a Stribeck curve updated every step from the joint speed:
      F(qd) = F_c + (F_s - F_c) exp(-(qd / v_s)^2), breakaway F_s >= Coulomb F_c.

The learner sees the quantized, delayed angles and the estimated velocity; never
MjData. The profiles ``ideal``, ``desktop`` and ``harsh`` are presets
(:data:`PRESETS`); ``docs/hardware.md`` names the real parts ``desktop`` imitates.
A profile also loads from a TOML file (:func:`load_profile`).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import statistics
from dataclasses import dataclass, fields
from typing import Any, Mapping

import numpy as np

from fel_mj.arm.feedback import delay_steps
from fel_mj.arm.sensors import SensorOptions
from fel_mj.errors import ConfigError

__all__ = ["HardwareProfile", "PRESETS", "load_profile", "ArmStages", "profile_names", "PROFILE_UNITS"]


#: The sane range of every profile field: far outside any real arm, and inside what float64 stages compute
#: exactly (``gear_ratio = 1e308`` once validated, then overflowed the count size to 0 and crashed the run).
MAX_ENCODER_COUNTS = 2 ** 32
MAX_GEAR_RATIO = 1e5
MAX_FILTER_HZ = 1e6
MAX_FRICTION_NM = 1e3
MIN_STRIBECK, MAX_STRIBECK = 1e-6, 1e3
MAX_RIPPLE_CYCLES = 1e3
#: For current_tau_ms, jitter_ms and delay_ms (one minute; the period and the trial bound them further).
MAX_TIME_MS = 6e4
#: Angle noise of half a turn is no sensor.
MAX_NOISE_RAD = math.pi


def _num(name: str, v: Any, *, lo: float = 0.0, strict: bool = False, hi: float | None = None,
         closed: bool = False, unit: str = "") -> float:
    bound = f"> {lo:g}" if strict else f">= {lo:g}"
    span = bound + (f" and {'<=' if closed else '<'} {hi:g}" if hi is not None else "")
    msg = f"hardware {name} must be a finite number {span}{(' ' + unit) if unit else ''}, got {v!r}"
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ConfigError(msg)
    try:
        x = float(v)
    except OverflowError:  # an integer past float's range (gear_ratio = 10**400)
        raise ConfigError(msg) from None
    if not math.isfinite(x) or (x <= lo if strict else x < lo) or (hi is not None and (x > hi if closed else x >= hi)):
        raise ConfigError(msg)
    return x


def _pair(name: str, v: Any, *, lo: float = 0.0, hi: float | None = None, closed: bool = False,
          unit: str = "") -> tuple[float, float]:
    if isinstance(v, (list, tuple, np.ndarray)):
        if len(v) != 2:
            raise ConfigError(f"hardware {name} must be one number or two (shoulder, elbow), got {v!r}")
        return (_num(name, v[0], lo=lo, hi=hi, closed=closed, unit=unit),
                _num(name, v[1], lo=lo, hi=hi, closed=closed, unit=unit))
    x = _num(name, v, lo=lo, hi=hi, closed=closed, unit=unit)
    return (x, x)


@dataclass(frozen=True)
class HardwareProfile:
    """A frozen, self-checking description of the arm's sensors and drives (module docstring: the model).

    Every default is the ideal value: ``HardwareProfile()`` is the ideal arm.

    Attributes
    ----------
    name : str
        What it is called in logs (``"desktop"``, a file name, ``"custom"``).
    encoder_counts : int or None
        Counts per motor turn (quadrature edges: 4 x the lines); None: the exact angle.
    gear_ratio : float
        Motor turns per joint turn (>= 1); the joint has ``encoder_counts * gear_ratio`` counts per turn.
    velocity_filter_hz : float or None [Hz]
        Corner f_c of the low-pass on the backward difference; None: MuJoCo's true velocity
        (only with an exact angle, ``encoder_counts=None``).
    coulomb_nm : (2,) tuple [N m]
        Coulomb friction per joint, added to the MJCF's own ``frictionloss``.
    breakaway_nm : (2,) tuple or None [N m]
        Static (breakaway) friction per joint, >= ``coulomb_nm``; None: equal to it.
    stribeck_velocity : float [rad/s]
        v_s of the Stribeck curve.
    kt_error : (2,) tuple
        Relative torque-constant error per motor (e.g. 0.05: 5 % more torque than commanded), > -1.
    ripple : float
        Relative torque ripple amplitude r, in [0, 1).
    ripple_cycles : float
        Ripple cycles per motor turn (e.g. 6 for a three-phase motor's commutation).
    current_tau_ms : float [ms]
        Time constant of the current loop (0: instantaneous).
    jitter_ms : float [ms]
        Scale sigma_j of the commands' half-normal lateness (0: none); below the control period.
    drop_rate : float
        Probability that a control cycle is lost, in [0, 0.5).
    delay_ms : float [ms]
        Sensor delay (a whole number of control steps, checked when dt is known).
    noise_std : float [rad]
        Std of white noise on the angle, before the encoder.
    """

    name: str = "custom"
    encoder_counts: int | None = None
    gear_ratio: float = 1.0
    velocity_filter_hz: float | None = None
    coulomb_nm: tuple[float, float] = (0.0, 0.0)
    breakaway_nm: tuple[float, float] | None = None
    stribeck_velocity: float = 0.02
    kt_error: tuple[float, float] = (0.0, 0.0)
    ripple: float = 0.0
    ripple_cycles: float = 6.0
    current_tau_ms: float = 0.0
    jitter_ms: float = 0.0
    drop_rate: float = 0.0
    delay_ms: float = 0.0
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        put = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"hardware name must be a non-empty string, got {self.name!r}")
        c = self.encoder_counts
        if c is not None:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 4 <= c <= MAX_ENCODER_COUNTS:
                raise ConfigError(f"hardware encoder_counts must be an integer from 4 to 2**32 (counts per motor "
                                  f"turn) or none, got {c!r}")
            put("encoder_counts", int(c))
        # every bound below is far outside any real arm and keeps the derived quantities (count size,
        # ripple phase, filter and current-loop factors) finite and exact enough in float64
        put("gear_ratio", _num("gear_ratio", self.gear_ratio, lo=1.0, hi=MAX_GEAR_RATIO, closed=True))
        if self.velocity_filter_hz is not None:
            put("velocity_filter_hz", _num("velocity_filter_hz", self.velocity_filter_hz, strict=True,
                                           hi=MAX_FILTER_HZ, closed=True, unit="[Hz]"))
        elif self.encoder_counts is not None:
            raise ConfigError("hardware velocity_filter_hz is needed with an encoder: the velocity is estimated "
                              "from the quantized angle (give the filter's corner in Hz)")
        put("coulomb_nm", _pair("coulomb_nm", self.coulomb_nm, hi=MAX_FRICTION_NM, unit="[N m]"))
        if self.breakaway_nm is not None:
            b = _pair("breakaway_nm", self.breakaway_nm, hi=MAX_FRICTION_NM, unit="[N m]")
            if b[0] < self.coulomb_nm[0] or b[1] < self.coulomb_nm[1]:
                raise ConfigError(f"hardware breakaway_nm must be >= coulomb_nm per joint, got {list(b)} "
                                  f"< {list(self.coulomb_nm)}")
            put("breakaway_nm", b)
        put("stribeck_velocity", _num("stribeck_velocity", self.stribeck_velocity, lo=MIN_STRIBECK, hi=MAX_STRIBECK,
                                      closed=True, unit="[rad/s]"))
        put("kt_error", _pair("kt_error", self.kt_error, lo=-1.0 + 1e-12, hi=10.0))
        put("ripple", _num("ripple", self.ripple, hi=1.0))
        put("ripple_cycles", _num("ripple_cycles", self.ripple_cycles, hi=MAX_RIPPLE_CYCLES, closed=True))
        put("current_tau_ms", _num("current_tau_ms", self.current_tau_ms, hi=MAX_TIME_MS, closed=True, unit="[ms]"))
        put("jitter_ms", _num("jitter_ms", self.jitter_ms, hi=MAX_TIME_MS, closed=True, unit="[ms]"))
        put("drop_rate", _num("drop_rate", self.drop_rate, hi=0.5))
        put("delay_ms", _num("delay_ms", self.delay_ms, hi=MAX_TIME_MS, closed=True, unit="[ms]"))
        put("noise_std", _num("noise_std", self.noise_std, hi=MAX_NOISE_RAD, closed=True, unit="[rad]"))
        for k in ("counts_per_joint_rev", "count_rad"):  # derived: finite and positive (the bounds see to it)
            v = getattr(self, k)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"hardware {k} = {v!r} is not a finite positive number: lower encoder_counts "
                                  f"or gear_ratio")

    # ------------------------------------------------------------------ derived
    @property
    def counts_per_joint_rev(self) -> float | None:
        """Encoder counts per joint turn (through the gear), or None."""
        return None if self.encoder_counts is None else self.encoder_counts * self.gear_ratio

    @property
    def count_rad(self) -> float | None:
        """One count at the joint [rad], or None."""
        n = self.counts_per_joint_rev
        return None if n is None else 2.0 * math.pi / n

    @property
    def breakaway(self) -> tuple[float, float]:
        return self.coulomb_nm if self.breakaway_nm is None else self.breakaway_nm

    @property
    def is_ideal(self) -> bool:
        """No effect at all: a run with it is the run without a profile (bit for bit)."""
        return self == dataclasses.replace(HardwareProfile(), name=self.name)

    @property
    def needs_step_path(self) -> bool:
        """Whether a run needs the engine's per-step hardware stages (:class:`ArmStages`). False:
        delay, noise and constant Coulomb friction only, which the single-arm fast path
        (:func:`fel_mj.arm.loop.run_segment`) and the model's ``frictionloss`` do exactly."""
        plain = dataclasses.replace(self, delay_ms=0.0, noise_std=0.0, coulomb_nm=(0.0, 0.0), breakaway_nm=None,
                                    stribeck_velocity=HardwareProfile.stribeck_velocity)
        return not plain.is_ideal or self.breakaway != self.coulomb_nm

    def sensor_options(self) -> SensorOptions:
        """The delay and noise as :class:`~fel_mj.arm.sensors.SensorOptions` (velocity noise 0: it is estimated)."""
        return SensorOptions(delay_ms=self.delay_ms, noise_std=self.noise_std, noise_std_qd=0.0)

    def replace(self, **changes) -> "HardwareProfile":
        """A copy with some fields changed (checked again)."""
        bad = sorted(set(changes) - {f.name for f in fields(self)})
        if bad:
            raise ConfigError(f"hardware has no option {', '.join(bad)} (accepted: {', '.join(_FIELDS)})")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """JSON-serializable: every field, and the derived counts per joint turn and count size."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        for k in ("coulomb_nm", "breakaway_nm", "kt_error"):
            if d[k] is not None:
                d[k] = list(d[k])
        d["counts_per_joint_rev"] = self.counts_per_joint_rev
        d["count_rad"] = self.count_rad
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "hardware profile") -> "HardwareProfile":
        """From a mapping of fields; ``base = "desktop"`` starts from a preset. Derived keys of
        :meth:`as_dict` are accepted when they agree."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"{source} must be a table of options, got {type(d).__name__}")
        d = dict(d)
        derived = {k: d.pop(k) for k in ("counts_per_joint_rev", "count_rad") if k in d}
        base = d.pop("base", None)
        bad = sorted(set(d) - set(_FIELDS))
        if bad:
            raise ConfigError(f"{source}: unknown option {', '.join(map(str, bad))} "
                              f"(accepted: base, {', '.join(_FIELDS)})")
        if base is not None:
            if base not in PRESETS:
                raise ConfigError(f"{source}: base must be one of {', '.join(PRESETS)}, got {base!r}")
            start = PRESETS[base]
        else:
            start = cls()
        for k in ("coulomb_nm", "breakaway_nm", "kt_error"):
            if isinstance(d.get(k), list):
                d[k] = tuple(d[k])
        try:
            out = dataclasses.replace(start, **d)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        for k, v in derived.items():
            mine = getattr(out, k)
            if v is not None and (mine is None or not math.isclose(float(v), mine, rel_tol=1e-9)):
                raise ConfigError(f"{source}: {k} = {v!r} disagrees with the other options ({mine!r})")
        return out

    @property
    def random(self) -> bool:
        """Whether a run on it draws random numbers (noise, jitter, dropped cycles)."""
        return self.noise_std > 0 or self.jitter_ms > 0 or self.drop_rate > 0

    def check_period(self, dt: float) -> None:
        """Refuse what a control period of ``dt`` [s] cannot run (one-line ConfigError): the jitter
        must stay below the period, the delay must be whole steps."""
        if self.jitter_ms * 1e-3 >= dt:
            raise ConfigError(f"hardware jitter_ms must be below the {1e3 * dt:g} ms control period, "
                              f"got {self.jitter_ms:g}")
        delay_steps(self.delay_ms * 1e-3, dt, what="hardware delay_ms")


_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(HardwareProfile))

#: The unit of every profile field ("" for a pure number), for tables and their metadata.
PROFILE_UNITS: dict[str, str] = {
    "name": "", "encoder_counts": "counts/motor turn", "gear_ratio": "", "velocity_filter_hz": "Hz",
    "coulomb_nm": "N m", "breakaway_nm": "N m", "stribeck_velocity": "rad/s", "kt_error": "",
    "ripple": "", "ripple_cycles": "cycles/motor turn", "current_tau_ms": "ms", "jitter_ms": "ms",
    "drop_rate": "", "delay_ms": "ms", "noise_std": "rad",
}

#: The preset profiles (``hardware="desktop"``). ``desktop`` is documented with the parts
#: it imitates in docs/hardware.md.
PRESETS: dict[str, HardwareProfile] = {
    "ideal": HardwareProfile(name="ideal"),
    "desktop": HardwareProfile(
        name="desktop",
        encoder_counts=4096,          # a 1024-line incremental encoder, quadrature, on the motor
        gear_ratio=50.0,              # a 50:1 planetary gearhead: 204,800 counts per joint turn
        velocity_filter_hz=250.0,     # backward difference + 250 Hz first-order low-pass
        coulomb_nm=(0.03, 0.02),      # gearhead and bearing friction at the joint
        breakaway_nm=(0.04, 0.027),   # static friction about 1.35 x Coulomb
        stribeck_velocity=0.02,
        kt_error=(0.04, -0.05),       # within a catalogue's +-10 % torque-constant tolerance
        ripple=0.02,                  # 2 % torque ripple
        ripple_cycles=6.0,            # per motor turn (commutation of a 3-phase motor)
        current_tau_ms=0.2,           # current loop of about 800 Hz bandwidth
        jitter_ms=0.02,               # a PREEMPT_RT control PC: tens of microseconds
        drop_rate=1e-4,               # one lost fieldbus frame in 10 000
        delay_ms=2.0,                 # fieldbus and drive: 2 cycles
    ),
    "harsh": HardwareProfile(
        name="harsh",
        encoder_counts=2000,          # a 500-line encoder behind a 20:1 gear: 40,000 counts per joint turn
        gear_ratio=20.0,
        velocity_filter_hz=50.0,
        coulomb_nm=(0.08, 0.05),
        breakaway_nm=(0.12, 0.075),
        stribeck_velocity=0.03,
        kt_error=(0.10, -0.08),
        ripple=0.05,
        ripple_cycles=6.0,
        current_tau_ms=0.5,
        jitter_ms=0.2,
        drop_rate=0.005,
        delay_ms=4.0,
        noise_std=2e-4,
    ),
}


def _subset(mask: np.ndarray):
    """The arms of a stage: None (no arm), ``slice(None)`` (every arm: views, no copies) or their indices."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return None
    return slice(None) if mask.all() else np.flatnonzero(mask)


def profile_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def load_profile(spec: Any) -> HardwareProfile | None:
    """A profile from a preset name, a TOML file, a mapping, a profile, or None.

    The TOML file holds the fields of :class:`HardwareProfile` at its top level (or in a
    ``[hardware]`` table), optionally ``base = "desktop"`` to start from a preset::

        base = "desktop"
        name = "my-rig"
        delay_ms = 3.0
        coulomb_nm = [0.05, 0.03]

    Raises
    ------
    ConfigError
        An unknown name, a missing or malformed file, an unknown key or a bad value (one line).
    """
    if spec is None or isinstance(spec, HardwareProfile):
        return spec
    if isinstance(spec, Mapping):
        return HardwareProfile.from_dict(spec)
    if isinstance(spec, pathlib.Path) or (isinstance(spec, str) and (spec.endswith(".toml") or "/" in spec)):
        path = pathlib.Path(spec).expanduser()
        if not path.is_file():
            raise ConfigError(f"hardware profile file not found: {path}")
        from fel_mj._toml import load_toml_file

        doc = load_toml_file(path, "hardware profile")
        if set(doc) == {"hardware"} and isinstance(doc["hardware"], dict):
            doc = doc["hardware"]
        doc.setdefault("name", path.stem)
        return HardwareProfile.from_dict(doc, source=f"hardware profile {path}")
    if isinstance(spec, str) and spec in PRESETS:
        return PRESETS[spec]
    raise ConfigError(f"hardware must be one of {', '.join(PRESETS)} or a .toml file, got {spec!r}")


class ArmStages:
    """The sensing and drive stages of N arms on the arm axis, each arm with its own profile and draws.

    The engine (:mod:`fel_mj.arm.engine`) calls, per control step k, :meth:`sense` (what the
    controller measures of the state the physics left), :meth:`drive` (what torque the
    motors make of the command) and :meth:`friction` (the Stribeck frictionloss of the
    step); per block of steps :meth:`block` (one draw per arm). Every stage follows the
    module docstring's model; an arm without a stage gets its identity (no profile: the
    ideal arm, a delay and white noise only). Every array is ``(N, ...)``; a stage no arm
    has is skipped whole, so an ideal batch pays nothing for it.

    Draws, per arm and block of steps (:meth:`block`), from the arm's own generator (so an arm's run is the same
    in a batch of any size): an ideal arm with noise ``(n, 4)`` standard normals (angle
    noise 0, 1, velocity noise 0, 1), as the single-arm fast path draws them; an arm on a
    profile that draws anything ``(n, 6)`` (angle noise 0, 1, velocity noise 0, 1, jitter,
    dropped cycle).

    Parameters
    ----------
    profiles : sequence of HardwareProfile or None
        Per arm; None (or an ideal profile) for the ideal arm's sensing.
    sensors : sequence of SensorOptions
        Per arm: the delay and noise in effect (a profile's own, or given beside it).
    rngs : sequence of numpy Generator
        Per arm.
    dt : float [s]
        The control period.
    torque_limits : (N, 2) array_like [N m]
        The motors' limits (the amplifier's current limit and the MJCF ``ctrlrange``).
    base_friction : (N, 2) array_like [N m]
        Each model's own ``frictionloss``: a profile's Coulomb friction adds to it.
    """

    def __init__(self, profiles, sensors, rngs, dt: float, torque_limits, base_friction) -> None:
        n_arms = len(profiles)
        if not (len(sensors) == len(rngs) == n_arms):
            raise ConfigError(f"ArmStages needs one profile, sensor option and generator per arm, got "
                              f"{n_arms}, {len(sensors)}, {len(rngs)}")
        self.n_arms, self.dt, self.rngs = n_arms, float(dt), list(rngs)
        prof = [p if (p is not None and not p.is_ideal) else None for p in profiles]
        for p in prof:
            if p is not None:
                p.check_period(dt)
        self.profiles = prof
        self.lim = np.array(torque_limits, dtype=float).reshape(n_arms, 2)
        self.nlim = -self.lim
        base = np.array(base_friction, dtype=float).reshape(n_arms, 2)

        def per_arm(get, default=0.0, shape=()):
            out = np.full((n_arms, *shape), default, dtype=float)
            for j, p in enumerate(prof):
                if p is not None:
                    out[j] = get(p)
            return out

        # sensing
        self.d = np.array([s.delay_steps(dt) for s in sensors], dtype=int)
        self.sq = np.array([s.noise_std for s in sensors], dtype=float)                  # [rad]
        est = np.array([p is not None and p.velocity_filter_hz is not None for p in prof])
        self.sv = np.array([0.0 if e else s.velocity_noise for s, e in zip(sensors, est)])  # [rad/s]
        self.count = per_arm(lambda p: p.count_rad or 0.0)                                # [rad], 0: exact
        self.a = per_arm(lambda p: 1.0 - math.exp(-2.0 * math.pi * p.velocity_filter_hz * dt)
                         if p.velocity_filter_hz is not None else 1.0, 1.0)
        self.est = _subset(est)                          # arms whose velocity is estimated
        self.counted = _subset(self.count > 0)           # arms with an encoder
        self._cnt = None if self.counted is None else self.count[self.counted][:, None]
        self._a = None if self.est is None else self.a[self.est][:, None]
        self.z_drop = per_arm(lambda p: statistics.NormalDist().inv_cdf(1.0 - p.drop_rate)
                              if p.drop_rate > 0 else math.inf, math.inf)
        # driving
        self.jitter = per_arm(lambda p: p.jitter_ms * 1e-3)                               # [s]
        tau = per_arm(lambda p: p.current_tau_ms * 1e-3)
        self.e_lag = np.where(tau > 0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)    # i(k+1) = u + (i - u) e
        self.g_lag = np.where(tau > 0, tau / dt * (1.0 - self.e_lag), 0.0)               # i_avg = u + (i - u) g
        self.kt = per_arm(lambda p: (1.0 + p.kt_error[0], 1.0 + p.kt_error[1]), 1.0, (2,))
        self.rip = per_arm(lambda p: p.ripple)[:, None]
        self.rk = per_arm(lambda p: p.ripple_cycles * p.gear_ratio)[:, None]               # per joint radian
        # friction: constant Coulomb on the model; a Stribeck curve per step where breakaway > Coulomb
        self.coulomb = base + per_arm(lambda p: p.coulomb_nm, 0.0, (2,))
        self.stribeck = _subset(np.array([p is not None and p.breakaway != p.coulomb_nm for p in prof]))
        if self.stribeck is not None:
            fc = per_arm(lambda p: p.coulomb_nm, 0.0, (2,))
            fs = per_arm(lambda p: p.breakaway, 0.0, (2,))
            vs = per_arm(lambda p: p.stribeck_velocity, 1.0)
            s = self.stribeck
            self._fl0, self._dfs, self._vs = base[s] + fc[s], fs[s] - fc[s], vs[s][:, None]
        self.draw6 = [p is not None and (p.random or sv > 0) for p, sv in zip(prof, self.sv)]
        self.draw4 = [p is None and s.noisy for p, s in zip(prof, sensors)]
        self.hardware = any(p is not None for p in prof)
        self.drops = bool(np.isfinite(self.z_drop).any())
        self.lags = bool((tau > 0).any())
        self.motor = bool((self.kt != 1.0).any() or (self.rip != 0).any())
        self.jitters = bool((self.jitter > 0).any())
        #: the measurement is the true state itself (no delay, no noise, no stage): no copy per step
        self.plain = not self.hardware and not self.d.any() and not any(self.draw4)
        self.ring = np.zeros((int(self.d.max()) + 1, n_arms, 4))
        self._ar = np.arange(n_arms)
        self._one_delay = bool((self.d == self.d[0]).all())  # every arm the same delay: one row, a view
        self.mq, self.mv = np.zeros((n_arms, 2)), np.zeros((n_arms, 2))   # the measurement (held)
        self._s, self._v = np.zeros((n_arms, 2)), np.zeros((n_arms, 2))
        self.cmd, self.cur = np.zeros((n_arms, 2)), np.zeros((n_arms, 2))   # last command, current
        self._c, self._j = np.zeros((n_arms, 2)), np.zeros((n_arms, 2))
        self.last = np.zeros(n_arms, dtype=np.int64)                        # step of the last sample received
        self.i = self.step = 0
        self.dropped: np.ndarray | None = None  # the step's lost cycles (N,) (None: none this step)
        self.block(0, 0)

    # ---------------------------------------------------------------- per run / segment
    def start(self, q0, qd0) -> None:
        """At the run's first state (every arm at ``q0``, ``qd0``): ring, encoder, filter, drive."""
        q0 = np.broadcast_to(np.asarray(q0, float), (self.n_arms, 2))
        qd0 = np.broadcast_to(np.asarray(qd0, float), (self.n_arms, 2))
        self.ring[:, :, :2] = q0
        self.ring[:, :, 2:] = qd0
        self.mq[:] = q0
        self.mv[:] = qd0
        c = self.counted
        if c is not None:
            self.mq[c] = self._cnt * np.round(q0[c] / self._cnt)
        self.cmd[:] = 0.0
        self.cur[:] = 0.0
        self.i = self.step = 0
        self.last[:] = -1

    def block(self, k0: int, k1: int) -> None:
        """Steps [k0, k1) of a segment: every arm's draws for them, and what they make of them.

        A segment is drawn block by block (the engine's blocks of ``check_ms``); a generator
        gives the same numbers in blocks of rows as in one draw, so the single-arm fast path,
        which draws a segment at once, gets the same noise."""
        n, n_arms = k1 - k0, self.n_arms
        self.k0 = k0
        self.NQ = self.NV = self.DROP = self.JF = self.drop_steps = None
        if not (any(self.draw4) or any(self.draw6)):
            return
        z = np.zeros((n, n_arms, 6))
        for j, g in enumerate(self.rngs):
            if self.draw4[j]:
                z[:, j, :4] = g.standard_normal((n, 4))
            elif self.draw6[j]:
                z[:, j] = g.standard_normal((n, 6))
        if self.sq.any():
            self.NQ = z[:, :, :2] * self.sq[None, :, None]       # angle noise [rad]
        if self.sv.any():
            self.NV = z[:, :, 2:4] * self.sv[None, :, None]      # velocity noise [rad/s]
        if self.drops:
            self.DROP = z[:, :, 5] > self.z_drop[None, :]         # lost cycles (sensor and command frame)
            self.drop_steps = self.DROP.any(axis=1).tolist()
        if self.jitters:
            delta = self.jitter[None, :] * np.abs(z[:, :, 4])     # half-normal lateness [s]
            jf = np.minimum(delta / self.dt, 1.0)                 # the old command's share of the step
            if self.DROP is not None:
                jf[self.DROP] = 0.0                               # a lost frame: the drive holds its command
            self.JF = jf[:, :, None]

    # ---------------------------------------------------------------- per step
    def sense(self, k: int, qt: np.ndarray, qdt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the controllers measure at step k of the true state ``qt``, ``qdt`` (N, 2): delay,
        noise, encoder, velocity estimate, a lost frame held. Returns (N, 2) arrays (reused)."""
        self.dropped = None
        if self.plain:
            return qt, qdt
        ring = self.ring
        if ring.shape[0] > 1:  # the sample of step k - d per arm
            i, size = self.i, ring.shape[0]
            ring[i, :, :2] = qt
            ring[i, :, 2:] = qdt
            raw = ring[(i - self.d[0]) % size] if self._one_delay else ring[(i - self.d) % size, self._ar]
            self.i = (i + 1) % size
            q, qd = raw[:, :2], raw[:, 2:]
        else:
            q, qd = qt, qdt
        s, v = self._s, self._v
        k -= self.k0
        if self.NQ is not None:
            np.add(q, self.NQ[k], out=s)
        else:
            s[:] = q
        if self.NV is not None:
            np.add(qd, self.NV[k], out=v)
        else:
            v[:] = qd
        step = self.step
        self.step = step + 1
        if not self.hardware:
            return s, v
        c = self.counted
        if c is not None:  # encoder: the nearest count
            s[c] = self._cnt * np.round(s[c] / self._cnt)
        e = self.est
        if e is not None:  # backward difference of the last sample received, first-order low-pass
            h = ((step - self.last[e]) * self.dt)[:, None] if self.drops else self.dt
            mv = self.mv[e]
            v[e] = mv + self._a * ((s[e] - self.mq[e]) / h - mv)
        if self.drop_steps is not None and self.drop_steps[k]:
            keep = ~self.DROP[k]
            self.dropped = self.DROP[k]
            self.mq[keep] = s[keep]
            self.mv[keep] = v[keep]
            self.last[keep] = step
        else:
            self.mq[:] = s
            self.mv[:] = v
            self.last[:] = step
        return self.mq, self.mv

    def drive(self, k: int, u: np.ndarray, qt: np.ndarray, out: np.ndarray) -> np.ndarray:
        """The torque the motors apply at step k for the command ``u`` (N, 2) [N m], into ``out``:
        current limit, a lost frame held, jitter, current loop, torque constant and ripple, limit."""
        if not self.hardware:
            np.minimum(u, self.lim, out=out)
            return np.maximum(out, self.nlim, out=out)
        c = self._c
        np.minimum(u, self.lim, out=c)          # the amplifier's current limit
        np.maximum(c, self.nlim, out=c)
        if self.dropped is not None:
            c[self.dropped] = self.cmd[self.dropped]  # the command frame is lost: the drive holds the last
        j = c
        if self.JF is not None:                 # the new command arrives late: the step's mean command
            j = self._j
            np.subtract(self.cmd, c, out=j)
            j *= self.JF[k - self.k0]
            j += c
        self.cmd[:] = c
        a = out
        if self.lags:                           # first-order current loop, exact over the step; its mean
            d = self.cur - j
            np.multiply(d, self.g_lag[:, None], out=a)
            a += j
            d *= self.e_lag[:, None]
            np.add(j, d, out=self.cur)
        else:
            a[:] = j
        if self.motor:                          # torque constant error and position-dependent ripple
            a *= self.kt * (1.0 + self.rip * np.sin(self.rk * qt))
        np.minimum(a, self.lim, out=a)          # the MJCF ctrlrange
        return np.maximum(a, self.nlim, out=a)

    def friction(self, qdt: np.ndarray, frictionloss: np.ndarray | None) -> None:
        """The Stribeck frictionloss of the step from the true joint speed (arms with stiction)."""
        s = self.stribeck
        if s is not None:
            frictionloss[s] = self._fl0 + self._dfs * np.exp(-np.square(qdt[s] / self._vs))
