"""The files of a run folder besides the log: the learned parameters and the summary, as listeners.

Both subscribe to the loop like the recorders do (:class:`~fel_mj.arm.types.RunListener`),
so a run's outputs all come from one stream of segments. They go LAST in the listener
list: a trial counts in ``summary.json`` and ``params.npz`` only once every listener
before them (the MCAP log) has it, so an interrupted run leaves files that agree.

Neither raises out of ``on_run_end`` (the loop's rule); a write that fails (a full disk)
is kept in ``error`` and re-raised by :func:`fel_mj.arm.api.run_task` after the run.
"""

from __future__ import annotations

import errno
import pathlib
import sys
import time
from typing import Any, Mapping

from fel_mj.arm.params import save_params
from fel_mj.arm.types import RunInfo, RunSummary, TrialData, TrialMetrics
from fel_mj.errors import DiskFullError, DivergedError

__all__ = ["ParamsWriter", "SummaryWriter", "run_status", "is_disk_full"]

#: errno values that mean "the disk (or a file-size limit) said no".
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT})


def is_disk_full(exc: BaseException | None) -> bool:
    """Whether ``exc`` (or what it was raised from) is a full disk or a file-size limit."""
    while exc is not None:
        if isinstance(exc, DiskFullError) or (isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def run_status(error: BaseException | None) -> str:
    """The status line of a run: ``complete``, ``diverged: ...``, ``stopped: disk full``, ``stopped: ...``."""
    if error is None:
        return "complete"
    if isinstance(error, DivergedError):
        return f"diverged: {error}"
    if is_disk_full(error):
        return "stopped: disk full"
    return f"stopped: {type(error).__name__}: {error}"


def _stopped_at(error: BaseException | None) -> dict[str, Any] | None:
    """Where a run that did not complete stopped: learner, hook, trial, phase, step, t (what is known)."""
    if error is None:
        return None
    where = getattr(error, "fel_mj_stopped_at", None)
    if isinstance(error, DivergedError):
        where = {**(where or {}), "trial": error.trial + 1, "phase": error.phase,
                 "t": error.t if error.t == error.t else None}
    return dict(where) if where else None


class ParamsWriter:
    """Writes the learner's parameters at the end of the run: ``run_dir/params.npz`` and a copy.

    Parameters
    ----------
    path : path
        Usually ``run_dir / "params.npz"``; written when the learner has parameters and the
        run completed, or stopped after at least one trial.
    learner : Learner
    model_path : path
        The MJCF the parameters were learned on (its hash goes into the file).
    task : str
    trials_before : int
        Trials the loaded parameters had already learned from.
    learning : bool
        False for a frozen replay (no trial adds to ``trials_learned``).
    copy_to : path, optional
        Also write here, when the run completed (``--save-params``).
    """

    def __init__(self, path, learner, *, model_path, task: str, trials_before: int = 0, learning: bool = True,
                 copy_to=None) -> None:
        self.path, self.learner, self.model_path, self.task = pathlib.Path(path), learner, model_path, task
        self.trials_before, self.learning, self.copy_to = int(trials_before), bool(learning), copy_to
        self.trials = 0
        self.written: pathlib.Path | None = None
        self.error: BaseException | None = None

    def on_run_start(self, info: RunInfo) -> None: ...

    def on_segment(self, seg: TrialData) -> None:
        if seg.phase == "write":
            self.trials += 1

    def on_event(self, t: float, level: str, message: str) -> None: ...

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None:
        if not self.learner.p or (error is not None and self.trials == 0):
            return
        learned = self.trials_before + (self.trials if self.learning else 0)
        try:
            self.written = save_params(self.path, self.learner, model_path=self.model_path,
                                       trials_learned=learned, task=self.task)
            if self.copy_to and error is None:
                save_params(self.copy_to, self.learner, model_path=self.model_path, trials_learned=learned,
                            task=self.task)
        except Exception as exc:  # kept, reported by run_task; never masks the run's own error
            self.error = exc


class SummaryWriter:
    """Writes ``summary.json`` (and a copy): per-trial metrics, the baselines, the status, the config.

    Parameters
    ----------
    path : path
        ``run_dir / "summary.json"``.
    baselines : mapping of str to TrialMetrics
    seed : int or None
    params : ParamsWriter, optional
        Whose file the summary names.
    copy_to : path, optional
        Also write here (``--save-summary``).
    """

    def __init__(self, path, *, baselines: Mapping[str, TrialMetrics], seed, params: ParamsWriter | None = None,
                 copy_to=None) -> None:
        self.path, self.baselines, self.seed, self.params, self.copy_to = (pathlib.Path(path), dict(baselines),
                                                                           seed, params, copy_to)
        self.trials: list[TrialMetrics] = []
        self.t_end = 0.0
        self.info: RunInfo | None = None
        self.error: BaseException | None = None
        self.written: pathlib.Path | None = None
        self._wall0 = time.perf_counter()

    def on_run_start(self, info: RunInfo) -> None:
        self.info = info
        self._wall0 = time.perf_counter()

    def on_segment(self, seg: TrialData) -> None:
        if seg.metrics is not None:
            self.trials.append(seg.metrics)
        self.t_end = float(seg.t[-1])

    def on_event(self, t: float, level: str, message: str) -> None: ...

    def document(self, error: BaseException | None) -> dict[str, Any]:
        from fel_mj import __version__

        info = self.info
        pd = self.baselines.get("pd")
        params_file = self.params.written if self.params is not None else None
        return {
            "format": "fel_mj.summary", "format_version": 1,
            "status": run_status(error),
            "task": info.task if info else None, "controller": info.controller if info else None,
            "run_dir": info.run_dir if info else None,
            "fel_mj_version": __version__, "git_commit": info.git_commit if info else None, "seed": self.seed,
            "trials": [{"trial": k + 1, **m.as_dict()} for k, m in enumerate(self.trials)],  # trials from 1
            "baselines": {k: v.as_dict() for k, v in self.baselines.items()},
            "pen_error_rms_pct_of_pd": ([100 * m.pen_error_rms_mm / pd.pen_error_rms_mm for m in self.trials]
                                        if pd is not None else None),
            "params_file": str(params_file) if params_file else None,
            "wall_time_s": time.perf_counter() - self._wall0, "sim_time_s": self.t_end,
            "config": dict(info.config) if info else {},
            "stopped_at": _stopped_at(error),
        }

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None:
        from fel_mj.runs import write_json_atomic

        if self.params is not None and self.params.error is not None and error is None:
            error = self.params.error  # the parameters could not be written: the summary says so
        doc = self.document(error)
        try:
            self.written = write_json_atomic(self.path, doc)
            if self.copy_to:
                write_json_atomic(pathlib.Path(self.copy_to).expanduser(), doc)
        except Exception as exc:  # kept, reported by run_task; never masks the run's own error, never silent
            self.error = exc
            if error is not None:  # run_task re-raises the run's own error: say this one here
                print(f"fel_mj: error: the summary {self.path} could not be written ({type(exc).__name__}: {exc})",
                      file=sys.stderr)
