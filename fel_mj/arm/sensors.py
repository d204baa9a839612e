"""What the controller's sensors add to the true state: the options every run states, and their checker.

The one type that the hardware profiles (:mod:`fel_mj.arm.hardware`) and the loop
(:mod:`fel_mj.arm.loop`) share, below both so that neither imports the other for it.
A :class:`SensorOptions` is the ideal arm's sensing (a delay and white noise); a
:class:`~fel_mj.arm.hardware.HardwareProfile` adds an encoder, an estimated velocity
and the drive, and hands its own delay and noise over as a SensorOptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fel_mj.arm.feedback import delay_steps
from fel_mj.errors import ConfigError

__all__ = ["SensorOptions", "check_delay"]


@dataclass(frozen=True)
class SensorOptions:
    """What the controller's sensors add to the true state.

    Attributes
    ----------
    delay_ms : float
        Sensor delay in the feedback path [ms]: a whole number of control
        steps, shorter than the trial (checked by :func:`check_delay` when the
        control period is known).
    noise_std : float
        Standard deviation of white noise on the measured angles [rad].
    noise_std_qd : float or None
        On the measured velocities [rad/s]; None means ``10 * noise_std`` per second.
    """

    delay_ms: float = 0.0
    noise_std: float = 0.0
    noise_std_qd: float | None = None

    def __post_init__(self) -> None:
        for name in ("delay_ms", "noise_std"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a finite number >= 0, got {v!r}")
        v = self.noise_std_qd
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"noise_std_qd must be a finite number >= 0 or None, got {v!r}")

    def delay_steps(self, dt: float) -> int:
        """The delay in control steps of ``dt`` [s] (ConfigError if not a whole number)."""
        return delay_steps(self.delay_ms * 1e-3, dt, what="delay_ms")

    @property
    def velocity_noise(self) -> float:
        """Std of the white noise on the measured velocities [rad/s]."""
        return 10.0 * self.noise_std if self.noise_std_qd is None else float(self.noise_std_qd)

    @property
    def noisy(self) -> bool:
        """Whether anything is drawn (angle or velocity noise)."""
        return self.noise_std > 0 or self.velocity_noise > 0


def check_delay(delay_ms: float, reference) -> int:
    """The one checker of a run's sensor delay against its task: 0 <= delay < trial, whole steps.

    Parameters
    ----------
    delay_ms : float [ms]
    reference : Reference
        The task (its control period and length).

    Returns
    -------
    int
        The delay in control steps.
    """
    dt = reference.dt
    span = f"0 <= delay < {1e3 * reference.duration:g} ms (the trial) in whole {1e3 * dt:g} ms control steps"
    try:
        v = float(delay_ms)
    except (TypeError, ValueError):
        raise ConfigError(f"delay_ms must be a number, {span}; got {delay_ms!r}") from None
    if not (math.isfinite(v) and 0 <= v < 1e3 * reference.duration):
        raise ConfigError(f"delay_ms must be {span}, got {delay_ms!r} ms")
    try:
        return delay_steps(v * 1e-3, dt, what="delay_ms")
    except ConfigError:
        raise ConfigError(f"delay_ms must be {span}, got {delay_ms!r} ms") from None
