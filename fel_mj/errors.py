"""The error hierarchy every room of fel_mj raises.

Bad input raises a subclass of both :class:`FelError` and the builtin
:class:`ValueError`, so callers may catch either. Messages name what was wrong
and what is accepted, on one line: ``"alpha must be positive, got -1.0"``.
"""

from __future__ import annotations

__all__ = [
    "FelError",
    "FelValueError",
    "PlantError",
    "ParameterError",
    "ReferenceError_",
    "ReachError",
    "ConfigError",
    "LearnerError",
    "PhysicsError",
    "DivergedError",
    "LogFormatError",
    "DiskFullError",
]


class FelError(Exception):
    """Base class of every error fel_mj raises on purpose."""


class FelValueError(FelError, ValueError):
    """Bad input: a value, shape or option outside what is accepted."""


class PlantError(FelValueError):
    """An LTI plant that cannot be used (improper, mismatched, non-finite, ...)."""


class ParameterError(FelValueError):
    """A bad parameter of the feedforward, a tuning law, or a learned-parameter file."""


class ReferenceError_(FelValueError):
    """A bad reference: unknown character, non-positive size or time, ...

    (Named with a trailing underscore so it does not shadow the builtin
    ``ReferenceError``, which means something else.)
    """


class ReachError(ReferenceError_):
    """A path that leaves the arm's reachable annulus or comes too near a singularity."""


class ConfigError(FelValueError):
    """A bad option of a run (gains, trials, delay, paths, ...)."""


class LearnerError(FelError):
    """A learner broke the contract of :class:`fel_mj.arm.learners.Learner`: a hook returned the wrong
    type, shape or dtype, or raised ``SystemExit`` inside a run.

    The message names the learner, the hook and what was expected, on one line; the command line
    exits with its own status (``EXIT_LEARNER`` = 5 in :mod:`fel_mj.cli.common`). Not a ValueError
    or a TypeError, so that no handler of bad options mistakes it for one.
    """


class PhysicsError(FelError, RuntimeError):
    """The simulation diverged (non-finite state, torque or parameters)."""


class DivergedError(PhysicsError):
    """The divergence supervisor stopped a run (:class:`fel_mj.arm.supervisor.Supervisor`).

    Its status is ``"diverged"``: distinct from bad input and from success.

    Attributes
    ----------
    reason : str
        What tripped, on one line (``"pen error above 50 mm for 100 ms"``).
    trial : int
        Index (0-based) of the trial during (or after) which it tripped; the message numbers it from 1.
    phase : str
        ``"write"`` or ``"return"``: the segment it tripped in.
    t : float [s]
        Run time of the trip.
    summary : object or None
        The RunSummary of the trials run (with ``action="freeze"`` the run goes on frozen
        to its end and the summary holds every trial), or None.
    """

    status = "diverged"

    def __init__(self, reason: str, trial: int, *, phase: str = "write", t: float = float("nan"),
                 summary=None) -> None:
        super().__init__(f"diverged in {phase} segment of trial {trial + 1} at t = {t:.3f} s: {reason}")
        self.reason = reason
        self.trial = int(trial)
        self.phase = phase
        self.t = float(t)
        self.summary = summary


class LogFormatError(FelValueError):
    """A file that is not a fel_mj MCAP log (missing, not MCAP, from another program, truncated)."""


class DiskFullError(FelError):
    """The disk (or the file-size limit) filled while a log was written.

    The log stops at its last complete chunk (every segment written before is
    recoverable with ``fel-mj recover``); the run cannot go on logging.
    """
