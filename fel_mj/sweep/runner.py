"""Chunk runners: a list of arm-runs in, one row per arm-run out.

A runner is any callable ``runner(runs: Sequence[ArmRun]) -> list[dict]`` that
returns, in the order of ``runs``, one row per arm-run: :func:`input_row` of the
run merged with :func:`metric_row` of what it achieved. The sweep calls it once
per chunk, in a worker process or a task of the distributed engine, so it must
be importable by name (a module-level function). A runner may carry a
``check(grid)`` attribute: :func:`fel_mj.sweep.run_sweep` calls it at validation,
before the sweep folder exists, so that a field it cannot apply is refused in one
line there, never after the manifest. :data:`RUNNERS` names them;
``"serial"`` (:func:`run_chunk`) runs each arm-run after the other in memory with
the single-arm loop (:func:`fel_mj.arm.loop.run_trials`): no files, no MCAP. The
batched engine (``mujoco.batch.Batch``) registers itself beside it with
:func:`register_runner` and returns the same rows.

A run that diverges (:class:`~fel_mj.errors.PhysicsError`, or a non-finite
metric) is a row with ``diverged = True`` and the reason; it does not stop the chunk.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import pathlib
import time
from typing import Any, Callable, Sequence

import numpy as np

from fel_mj.arm.api import (RunConfig, _random, build_learner, character_task, hardware_profile, run_config_trials,
                            supervisor_of)
from fel_mj.arm.hardware import HardwareProfile
from fel_mj.arm.types import Reference, RunInfo, TrialMetrics
from fel_mj.errors import ConfigError, PhysicsError
from fel_mj.sweep.columns import METRIC_COLUMNS, PAIR_FIELDS
from fel_mj.sweep.grid import HARDWARE_FIELDS, SUPERVISOR_FIELDS, ArmRun, TaskSpec, build_controller

__all__ = ["Runner", "RUNNERS", "register_runner", "get_runner", "run_chunk", "build_controller",
           "input_row", "metric_row", "METRIC_COLUMNS", "batch_threads", "refuse_fields"]

Runner = Callable[[Sequence[ArmRun]], list]

#: The chunk runners by name (``--runner NAME``).
RUNNERS: dict[str, Runner] = {}


def register_runner(name: str) -> Callable[[Runner], Runner]:
    """Decorator: ``@register_runner("batch")`` names a chunk runner for ``--runner``."""

    def deco(fn: Runner) -> Runner:
        RUNNERS[name] = fn
        return fn

    return deco


def get_runner(runner: str | Runner) -> Runner:
    """A registered runner by name, ``"package.module:function"``, or the callable itself."""
    if callable(runner):
        return runner
    if isinstance(runner, str) and ":" in runner:
        import importlib

        mod, _, name = runner.partition(":")
        try:
            fn = getattr(importlib.import_module(mod), name)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"cannot import runner {runner}: {exc}") from None
        if not callable(fn):
            raise ConfigError(f"runner {runner} is not callable")
        return fn
    try:
        return RUNNERS[runner]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown runner {runner!r}; registered: {', '.join(sorted(RUNNERS))} "
                          f"(or give package.module:function)") from None


# ------------------------------------------------------------------ the rows
_PROJECT = pathlib.Path(__file__).resolve().parents[2]


def _project_path(path) -> str | None:
    """A file relative to the project when it is inside it (the table travels), else its absolute path."""
    if path is None:
        return None
    p = pathlib.Path(path).expanduser().resolve()
    try:
        return str(p.relative_to(_PROJECT))
    except ValueError:
        return str(p)


@functools.lru_cache(maxsize=64)
def _sha256(path: str) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def input_row(run: ArmRun, *, alpha: float | None = None, reference: Reference | None = None) -> dict[str, Any]:
    """Every input of an arm-run as flat columns, resolved: what the run used (module :mod:`~fel_mj.sweep.columns`).

    Parameters
    ----------
    run : ArmRun
    alpha : float, optional
        The adaptation gain the learner used (None: it takes none).
    reference : Reference, optional
        The task as built (its writing time and height; default: built here).
    """
    from fel_mj.arm.learners import learner_class
    from fel_mj.arm.model import DEFAULT_MODEL

    c = run.config
    ref = reference if reference is not None else _task_reference(c.model, run.task)
    model = str(c.model or DEFAULT_MODEL)
    profile = hardware_profile(c)
    sup = supervisor_of(c)
    row: dict[str, Any] = {
        "grid_index": int(run.index), "controller": learner_class(c.controller).name, "trials": int(c.trials),
        "kp": c.kp, "kd": c.kd, "alpha": None if alpha is None else float(alpha), "alpha_given": c.alpha is not None,
        "delay_ms": float(c.delay_ms), "delay_compensation": bool(c.delay_compensation),
        "noise_std": float(c.noise_std), "seed": c.seed, "model": _project_path(model),
        "model_sha256": _sha256(str(pathlib.Path(model).expanduser().resolve())), "freeze": bool(c.freeze),
        "load_params": _project_path(c.load_params), "return_duration": float(c.return_duration),
        "baselines": bool(c.baselines),
        "controller_options": json.dumps(dict(c.controller_options), sort_keys=True, default=repr),
        "hardware": "ideal" if profile is None else profile.name,
    }
    for k, v in run.point.items():
        if k.startswith("controller_options."):
            row[k] = v
    prof = profile if profile is not None else HardwareProfile()
    for f in HARDWARE_FIELDS:
        v = getattr(prof, f)
        row[f"hardware.{f}"] = None if v is None else (tuple(v) if isinstance(v, tuple) else v)
    if row["hardware.breakaway_nm"] is None:  # null breakaway: equal to Coulomb (no stiction)
        row["hardware.breakaway_nm"] = prof.coulomb_nm
    for f in SUPERVISOR_FIELDS:
        row[f"supervisor.{f}"] = getattr(sup, f)
    row.update(run.variant.as_dict())
    row.update({"character": run.task.character, "duration": float(ref.duration),
                "height": float(ref.meta.get("height_m", run.task.height or math.nan))})
    for name in PAIR_FIELDS:
        v = row.pop(name)
        row[f"{name}_shoulder"], row[f"{name}_elbow"] = float(v[0]), float(v[1])
    return row


def metric_row(trials: Sequence[TrialMetrics], *, pd: TrialMetrics | None, error: str | None,
               wall_time_s: float, batch_arms: int = 1, batch_wall_time_s: float | None = None) -> dict[str, Any]:
    """The metric columns (:data:`METRIC_COLUMNS`) of one arm-run from its per-trial metrics.

    Parameters
    ----------
    trials : sequence of TrialMetrics
        The finished trials (all of them, or those before it was stopped).
    pd : TrialMetrics or None
        The PD-only baseline trial (None: no baselines).
    error : str or None
        Why it diverged (None: it did not). A non-finite metric also marks it diverged.
    wall_time_s : float [s]
        This arm-run's wall time (its share of its batch's).
    batch_arms : int
        Arm-runs stepped together with it (1: on its own).
    batch_wall_time_s : float [s], optional
        The whole batch's wall time (default: ``wall_time_s * batch_arms``).
    """
    first = trials[0] if trials else None
    last = trials[-1] if trials else None
    pd_rms = pd.pen_error_rms_mm if pd is not None else None

    def pct(m):
        return 100.0 * m.pen_error_rms_mm / pd_rms if (m is not None and pd is not None and pd_rms > 0) else None

    def get(m, name):
        return float(getattr(m, name)) if m is not None else None  # null: no trial finished

    if error is None:
        bad = [f"{name} of trial {i + 1}" for i, m in enumerate(trials) for name, v in m.as_dict().items()
               if not math.isfinite(v)]
        if bad:
            error = f"non-finite result: {bad[0]}"
        elif not trials:
            error = "no trial finished"
    return {
        "trials_done": len(trials),
        "rms_first_mm": get(first, "pen_error_rms_mm"),
        "rms_last_mm": get(last, "pen_error_rms_mm"),
        "max_last_mm": get(last, "pen_error_max_mm"),
        "pct_of_pd_first": pct(first),
        "pct_of_pd_last": pct(last),
        "feedback_share_last": get(last, "feedback_share"),
        "param_norm_last": get(last, "param_norm"),
        "torque_peak_last_nm": get(last, "torque_peak"),
        "joint_error_rms_last_rad": get(last, "joint_error_rms_rad"),
        "pd_rms_mm": pd_rms if pd is not None else None,
        "rms_per_trial_mm": [float(m.pen_error_rms_mm) for m in trials],
        "diverged": error is not None,
        "diverged_reason": error or "",
        "wall_time_s": float(wall_time_s),
        "batch_arms": int(batch_arms),
        "batch_wall_time_s": float(wall_time_s * batch_arms if batch_wall_time_s is None else batch_wall_time_s),
    }


# ----------------------------------------------------- the single-arm runner
@functools.lru_cache(maxsize=32)
def _task_reference(model, task: TaskSpec) -> Reference:
    return character_task(task.character, duration=task.duration, height=task.height, config=RunConfig(model=model))


class _Trials:
    """A listener that keeps the metrics of the finished (complete) trials, those before a trip too."""

    def __init__(self, n_steps: int) -> None:
        self.n_steps = n_steps
        self.trials: list[TrialMetrics] = []

    def on_run_start(self, info) -> None: ...

    def on_segment(self, seg) -> None:
        if seg.metrics is not None and seg.n_steps == self.n_steps:
            self.trials.append(seg.metrics)

    def on_event(self, t, level, message) -> None: ...

    def on_run_end(self, summary, error) -> None: ...


def _info(arm, config: RunConfig, ref: Reference) -> RunInfo:
    from fel_mj import __version__

    return RunInfo(run_dir="", task=ref.name, controller=str(config.controller), config={},
                   model_xml_path=str(arm.xml_path),
                   joint_names=tuple(arm.joint_names), link_lengths=tuple(arm.link_lengths), dt=ref.dt,
                   seed=config.seed, version=__version__, git_commit=None)


def _pd_key(run: ArmRun) -> tuple:
    """What a run's PD baseline depends on: the arm, the task, the gains, the sensors and hardware, the
    supervisor, and the seed where anything is random."""
    c = run.config
    return (c.model, run.variant, run.task, c.kp, c.kd, c.delay_ms, c.delay_compensation, c.noise_std,
            repr(hardware_profile(c)), supervisor_of(c), c.seed if _random(c) else None)


def _pd_config(c: RunConfig) -> RunConfig:
    return dataclasses.replace(c, controller="pd", alpha=None, controller_options={}, trials=1, freeze=False,
                               load_params=None)


def _single(arm, c: RunConfig, ref: Reference, learner, listeners=()):
    """One run of the single-arm loop with every field of its config: through
    :func:`~fel_mj.arm.api.run_config_trials`, the one place a RunConfig meets the loop (as ``fel-mj write``
    runs it: gains, sensors, the whole hardware profile, the supervisor, seed, return path, freeze)."""
    return run_config_trials(arm, learner, ref, c, listeners=listeners, info=_info(arm, c, ref))


class _Cache:
    """Arms and PD baselines shared by the arm-runs of one chunk."""

    def __init__(self) -> None:
        self.arms: dict = {}
        self.pd: dict = {}

    def arm(self, run: ArmRun):
        from fel_mj.arm.model import DEFAULT_MODEL
        from fel_mj.arm.variants import variant_arm

        key = (run.config.model, run.variant)
        if key not in self.arms:
            self.arms[key] = variant_arm(run.config.model or DEFAULT_MODEL, run.variant)
        return self.arms[key]

    def baseline(self, run: ArmRun, arm, ref: Reference) -> tuple[TrialMetrics | None, str | None, float]:
        """The PD-only trial of this arm-run's arm, task, gains, sensors and hardware (one per distinct key):
        (metrics or None, why it failed or None, the wall time spent on it now)."""
        key = _pd_key(run)
        if key in self.pd:
            return (*self.pd[key], 0.0)
        t0 = time.perf_counter()
        c = _pd_config(run.config)
        keep = _Trials(ref.n_steps)
        try:
            _single(arm, c, ref, build_learner(c, arm, spec="pd", options={}), [keep])
            self.pd[key] = (keep.trials[0], None)
        except PhysicsError as exc:
            self.pd[key] = (None, f"the PD baseline diverged: {exc}")
        return (*self.pd[key], time.perf_counter() - t0)


def run_one(run: ArmRun, cache: _Cache | None = None) -> dict[str, Any]:
    """One arm-run in memory with the single-arm loop, every field of its RunConfig applied: its row."""
    from fel_mj.arm.api import resolve_seed

    cache = cache or _Cache()
    c = resolve_seed(run.config)  # noise without a seed: one is drawn, and the row records it
    if c is not run.config:
        run = dataclasses.replace(run, config=c)
    t0 = time.perf_counter()
    arm = cache.arm(run)
    ref = _task_reference(c.model, run.task)
    pd, error = None, None
    if c.baselines:
        pd, error, _ = cache.baseline(run, arm, ref)
    ctrl = build_controller(c, arm)
    alpha = _alpha_of(ctrl)
    keep = _Trials(ref.n_steps)
    if error is None:
        try:
            # a diverging learner overflows: the row says so (non-finite metric), no warning per arm
            with np.errstate(over="ignore", invalid="ignore"):
                _single(arm, c, ref, ctrl, [keep])
        except PhysicsError as exc:
            error = f"{type(exc).__name__}: {exc}"
        except FloatingPointError as exc:
            error = f"non-finite arithmetic: {exc}"
    wall = time.perf_counter() - t0  # with the PD baseline when this run made it
    return {**input_row(run, alpha=alpha, reference=ref),
            **metric_row(keep.trials, pd=pd, error=error, wall_time_s=wall)}


def _alpha_of(learner) -> float | None:
    a = getattr(learner, "alpha", None)
    return None if a is None else float(np.asarray(a).reshape(-1)[0])


@register_runner("serial")
def run_chunk(runs: Sequence[ArmRun]) -> list[dict[str, Any]]:
    """Run a chunk's arm-runs one after the other in this process; one row per arm-run, in order.

    Parameters
    ----------
    runs : sequence of ArmRun

    Returns
    -------
    list of dict
        :func:`input_row` | :func:`metric_row` per arm-run.
    """
    cache = _Cache()
    return [run_one(r, cache) for r in runs]


# ------------------------------------------------------------- the batched runner
def _batch_key(run: ArmRun) -> tuple:
    """Runs that share one batch: one task, one model layout (a tool adds a body: another layout), one
    trial count, return path and supervisor."""
    c = run.config
    return (c.model, run.variant.tool_mass > 0, run.task, c.trials, c.return_duration, supervisor_of(c))


@register_runner("batch")
def run_chunk_batched(runs: Sequence[ArmRun], *, nthread: int | None = None) -> list[dict[str, Any]]:
    """Run a chunk's arm-runs in ``mujoco.batch.Batch``\\ es (:func:`fel_mj.arm.batch.run_batch`).

    The runs of one task, model layout, trial count, return path and supervisor go into one
    batch, each arm with its own model variant, learner, gains, delay, noise, seed and hardware
    profile; their PD baselines into another (one arm per distinct arm, task, gains, sensors and
    hardware). Runs that load parameters or replay them frozen run on the single-arm loop
    (:func:`run_one`). The rows equal :func:`run_chunk`'s (the batch equals single-arm runs to
    1e-9 relative; ``tests/test_sweep.py``) but for the wall times, which are the batch's per arm.

    Parameters
    ----------
    runs : sequence of ArmRun
    nthread : int, optional
        Threads of each batch (0: every core); default ``$FEL_MJ_BATCH_THREADS`` or 0.
    """
    from fel_mj.arm.api import resolve_seed
    from fel_mj.arm.batch import run_batch

    if nthread is None:
        nthread = batch_threads()
    cache = _Cache()
    rows: list[dict[str, Any] | None] = [None] * len(runs)
    resolved = [r if resolve_seed(r.config) is r.config else dataclasses.replace(r, config=resolve_seed(r.config))
                for r in runs]
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(resolved):
        if r.config.load_params or r.config.freeze:
            rows[i] = run_one(r, cache)
        else:
            groups.setdefault(_batch_key(r), []).append(i)
    for members in groups.values():
        group = [resolved[i] for i in members]
        ref = _task_reference(group[0].config.model, group[0].task)
        t0 = time.perf_counter()
        pd_of: dict[tuple, Any] = {}
        firsts = []  # one PD arm per distinct arm, task, gains, sensors and hardware
        for r in group:
            if r.config.baselines and _pd_key(r) not in pd_of:
                pd_of[_pd_key(r)] = None
                firsts.append(r)
        if firsts:
            with np.errstate(over="ignore", invalid="ignore"):
                pd_res = run_batch(ref, [_pd_config(r.config) for r in firsts], models=[cache.arm(r) for r in firsts],
                                   nthread=nthread)
            pd_of.update({_pd_key(r): res for r, res in zip(firsts, pd_res)})
        with np.errstate(over="ignore", invalid="ignore"):
            results = run_batch(ref, [r.config for r in group], models=[cache.arm(r) for r in group],
                                nthread=nthread)
        batch_wall = time.perf_counter() - t0
        for i, r, res in zip(members, group, results):
            pd, error = None, None
            if r.config.baselines:
                p = pd_of[_pd_key(r)]
                if p.diverged or not p.trials:
                    error = f"the PD baseline diverged: {p.reason}"
                else:
                    pd = p.trials[0]
            trials = res.trials if error is None else []
            if error is None and res.diverged:
                error = res.reason or "diverged"
            rows[i] = {**input_row(r, alpha=res.alpha, reference=ref),
                       **metric_row(trials, pd=pd, error=error, wall_time_s=batch_wall / len(group),
                                    batch_arms=len(group), batch_wall_time_s=batch_wall)}
    return rows  # type: ignore[return-value]


def batch_threads() -> int:
    """``$FEL_MJ_BATCH_THREADS``: threads of each batch (0 or unset: every core); one-line ConfigError if it is
    not a non-negative integer."""
    import os

    text = os.environ.get("FEL_MJ_BATCH_THREADS", "").strip()
    if not text:
        return 0
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0 or n > 4096:
        raise ConfigError(f"FEL_MJ_BATCH_THREADS must be an integer from 0 (every core) to 4096 (threads of each "
                          f"batch), got {text[:40]!r}")
    return n


def refuse_fields(grid, fields: Sequence[str], runner: str) -> None:
    """For a runner's ``check(grid)``: one-line GridError if the grid gives any of ``fields`` a value other than
    the sweep's default (``baselines`` true, the others RunConfig's), e.g.
    ``run_x.check = lambda g: refuse_fields(g, ("load_params", "freeze"), "x")``."""
    from fel_mj.sweep.grid import GridError

    defaults = {f.name: f.default for f in dataclasses.fields(RunConfig)}
    defaults["baselines"] = True
    for f in fields:
        bad = [v for v in grid.axes.get(f, ()) if v != defaults.get(f)]
        if bad:
            raise GridError(f"the {runner} runner cannot apply grid field {f} (got {bad[0]!r}): leave it out, or "
                            f"use --runner serial or batch")


def _check_batched(grid) -> None:
    """What the batched runner cannot do, refused at validation (before the sweep folder exists): today only a
    bad ``$FEL_MJ_BATCH_THREADS`` (it applies every RunConfig field; tests/test_sweep_fields.py)."""
    batch_threads()


#: The batched runner fills the cores itself (C threads): one local worker process is enough.
run_chunk_batched.uses_all_cores = True  # type: ignore[attr-defined]
#: A runner's ``check(grid)`` refuses, at validation, what it cannot run (run_sweep calls it before any file).
run_chunk_batched.check = _check_batched  # type: ignore[attr-defined]
