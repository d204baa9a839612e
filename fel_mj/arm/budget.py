"""The resources a run may take, estimated from its task before anything is allocated.

A run holds one segment's arrays at a time (the reference, the learner's per-segment
precomputation, the loop's records and the TrialData handed to the listeners), and the
log grows with every step of every segment. Both are linear in the steps, so the budget
is checked from the task's duration and the control period, before the reference is
built: ``write_char.py 8 --duration 100000`` once took 7.8 GB before printing anything.

The per-step figures were measured with tracemalloc and the MCAP file size on the default
8 (3 s and 30 s, MIMO-FEL, 2 trials with the MCAP writer): a peak of 1.4-2.8 KB per step
of a segment, and 165 B of log per logged step; :data:`MEMORY_PER_STEP` and
:data:`LOG_PER_STEP` keep a margin over them.
"""

from __future__ import annotations

from dataclasses import dataclass

from fel_mj._check import finite_number
from fel_mj.errors import ConfigError

__all__ = ["Budget", "MEMORY_PER_STEP", "LOG_PER_STEP", "MEMORY_PER_TRIAL", "MEMORY_PER_ARM_STEP"]

#: Bytes of memory per control step of one segment (measured peak 1.4-2.8 KB, see the module docstring).
MEMORY_PER_STEP = 3072
#: Bytes of MCAP log per logged control step (measured 165 B).
LOG_PER_STEP = 200
#: Bytes of memory a run keeps per trial until its end (the metrics the loop, the summary, the figure and
#: the supervisor keep; measured with tracemalloc, no listeners, as the growth of the peak between
#: 10 and 60 trials of the default 8: pd 0.27 KB, mimo-fel 0.69 KB, ilc 0.82 KB per trial; scripts/budget_figures.py),
#: with a margin.
MEMORY_PER_TRIAL = 4096
#: Bytes of memory per arm and control step of a batched trial (:func:`fel_mj.arm.batch.run_batch`; measured
#: with tracemalloc as the growth of the peak from 16 to 64 MIMO-FEL arms on the 8: 137 B, ideal and desktop;
#: scripts/budget_figures.py).
MEMORY_PER_ARM_STEP = 512


@dataclass(frozen=True)
class Budget:
    """Upper bounds on a run's memory and log size, checked before the run allocates anything.

    Attributes
    ----------
    memory_mb : float [MB]
        For one segment (the longest of the task and the return path). Default 4096.
    log_mb : float [MB]
        For the whole MCAP log (every trial and return). Default 4096.
    """

    memory_mb: float = 4096.0
    log_mb: float = 4096.0

    def __post_init__(self) -> None:
        for name in ("memory_mb", "log_mb"):
            finite_number(getattr(self, name), name, strict=True, must="must be a positive number of MB",
                          refuse_bool=True)

    def check_segment(self, duration_s: float, dt: float, what: str) -> int:
        """The steps of a segment of ``duration_s``; ConfigError past the memory budget.

        Parameters
        ----------
        duration_s : float [s]
        dt : float [s]
        what : str
            What the segment is, for the message (``"the task"``, ``"the return path"``).
        """
        steps = float(duration_s) / float(dt) + 1  # a float first: 1e308 s is inf steps, not an OverflowError
        need = steps * MEMORY_PER_STEP / 1e6
        if not need <= self.memory_mb:
            shown = f"{steps:.3g}" if steps >= 1e15 or steps != steps else f"{int(steps)}"
            raise ConfigError(f"{what} of {duration_s:g} s is {shown} control steps, about {need:,.0f} MB of memory, "
                              f"over the {self.memory_mb:g} MB budget: shorten {what} or raise --memory-budget")
        return int(duration_s / dt) + 1

    def check_trials(self, trials: int, what: str = "the run", per_trial: int = MEMORY_PER_TRIAL) -> None:
        """ConfigError if ``trials`` would keep more than the memory budget (``per_trial`` bytes each) until the end."""
        need = int(trials) * per_trial / 1e6
        if need > self.memory_mb:
            most = int(self.memory_mb * 1e6 // per_trial)
            raise ConfigError(f"{what} keeps about {per_trial / 1024:g} KB per trial until its end: {int(trials)} "
                              f"trials need about {need:,.0f} MB, over the {self.memory_mb:g} MB memory budget; "
                              f"give at most {most} trials or raise --memory-budget")

    def check_bytes(self, nbytes: float, what: str, hint: str) -> None:
        """ConfigError if an allocation of ``nbytes`` (``what``) passes the memory budget; ``hint`` says what to change."""
        need = float(nbytes) / 1e6
        if not need <= self.memory_mb:
            raise ConfigError(f"{what} needs about {need:,.0f} MB of memory, over the {self.memory_mb:g} MB "
                              f"budget: {hint}")

    def check_log(self, steps: int) -> None:
        """ConfigError if ``steps`` logged control steps would pass the log budget."""
        need = steps * LOG_PER_STEP / 1e6
        if need > self.log_mb:
            raise ConfigError(f"the run logs {steps} control steps, about {need:,.0f} MB of MCAP, over the "
                              f"{self.log_mb:g} MB log budget: fewer trials, a shorter task, or raise --log-budget")
