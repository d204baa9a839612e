"""Chunk runners: a list of arm-runs in, one row per arm-run out.

A runner is any callable ``runner(runs: Sequence[ArmRun]) -> list[dict]`` that
returns, in the order of ``runs``, one row per arm-run: :func:`input_row` of the
run merged with :func:`metric_row` of what it achieved. The sweep calls it once
per chunk, in a worker process or a task of the distributed engine, so it must
be importable by name (a module-level function). :data:`RUNNERS` names them;
``"serial"`` (:func:`run_chunk`) runs each arm-run after the other in memory with
the single-arm loop (:func:`fel_mj.arm.loop.run_trials`): no files, no MCAP. The
batched engine (``mujoco.batch.Batch``) registers itself beside it with
:func:`register_runner` and returns the same rows.

A run that diverges (:class:`~fel_mj.errors.PhysicsError`, or a non-finite
metric) is a row with ``diverged = True`` and the reason; it does not stop the chunk.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Any, Callable, Sequence

import numpy as np

from fel_mj.arm.api import RunConfig, build_feedback, build_learner, character_task, resolve_seed
from fel_mj.arm.loop import SensorOptions, run_trials
from fel_mj.arm.types import Reference, RunInfo, TrialMetrics
from fel_mj.errors import ConfigError, PhysicsError
from fel_mj.sweep.grid import RUN_FIELDS, ArmRun, TaskSpec

__all__ = ["Runner", "RUNNERS", "register_runner", "get_runner", "run_chunk", "build_controller",
           "input_row", "metric_row", "METRIC_COLUMNS"]

Runner = Callable[[Sequence[ArmRun]], list]

#: The chunk runners by name (``--runner NAME``).
RUNNERS: dict[str, Runner] = {}

#: The metric columns every runner fills, with their Arrow type names.
METRIC_COLUMNS: dict[str, str] = {
    "alpha_used": "float64",            # the learner's alpha (the default lowered for a delay); NaN for pd/oracle
    "trials_done": "int64",             # scored trials finished (fewer than trials if it diverged)
    "rms_first_mm": "float64",          # pen error RMS of the first trial [mm]
    "rms_last_mm": "float64",           # ... of the last finished trial [mm]
    "max_last_mm": "float64",           # pen error max of the last finished trial [mm]
    "pct_of_pd_first": "float64",       # 100 rms_first / PD's rms (NaN without baselines)
    "pct_of_pd_last": "float64",        # 100 rms_last / PD's rms
    "feedback_share_last": "float64",   # ||u_fb|| / (||u_ff|| + ||u_fb||) of the last trial
    "param_norm_last": "float64",       # norm of the learned parameters after the last trial
    "torque_peak_last": "float64",      # [N m]
    "joint_error_rms_last_rad": "float64",
    "pd_rms_mm": "float64",             # the PD-only trial of the same arm, task, sensors and seed [mm]
    "rms_per_trial_mm": "list<float64>",
    "diverged": "bool",
    "diverged_reason": "string",
    "wall_time_s": "float64",           # of this arm-run (with the PD baseline when this run made it)
}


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
def input_row(run: ArmRun) -> dict[str, Any]:
    """Every input of an arm-run as flat columns (the RunConfig, the options, the model, the task)."""
    from fel_mj.arm.model import DEFAULT_MODEL

    c = run.config
    row: dict[str, Any] = {"grid_index": int(run.index)}
    for name in RUN_FIELDS:
        v = getattr(c, name)
        if name in ("kp", "kd"):
            row[f"{name}_shoulder"], row[f"{name}_elbow"] = float(v[0]), float(v[1])
        elif name == "model":
            row[name] = str(v or DEFAULT_MODEL)
        else:
            row[name] = v
    row["controller_options"] = json.dumps(dict(c.controller_options), sort_keys=True, default=repr)
    for k, v in run.point.items():
        if k.startswith("controller_options."):
            row[k] = v
    row.update(run.variant.as_dict())
    row.update({"character": run.task.character, "duration": run.task.duration, "height": run.task.height})
    return row


def metric_row(trials: Sequence[TrialMetrics], *, pd: TrialMetrics | None, alpha_used: float | None,
               error: str | None, wall_time_s: float) -> dict[str, Any]:
    """The metric columns (:data:`METRIC_COLUMNS`) of one arm-run from its per-trial metrics.

    Parameters
    ----------
    trials : sequence of TrialMetrics
        The finished trials (all of them, or those before it diverged).
    pd : TrialMetrics or None
        The PD-only baseline trial (None: no baselines).
    alpha_used : float or None
    error : str or None
        Why it diverged (None: it did not). A non-finite metric also marks it diverged.
    wall_time_s : float [s]
    """
    nan = float("nan")
    first = trials[0] if trials else None
    last = trials[-1] if trials else None
    pd_rms = pd.pen_error_rms_mm if pd is not None else nan

    def pct(m):
        return 100.0 * m.pen_error_rms_mm / pd_rms if (m is not None and pd is not None and pd_rms > 0) else nan

    def get(m, name):
        return float(getattr(m, name)) if m is not None else nan

    if error is None:
        bad = [f"{name} of trial {i + 1}" for i, m in enumerate(trials) for name, v in m.as_dict().items()
               if not math.isfinite(v)]
        if bad:
            error = f"non-finite result: {bad[0]}"
        elif not trials:
            error = "no trial finished"
    return {
        "alpha_used": nan if alpha_used is None else float(alpha_used),
        "trials_done": len(trials),
        "rms_first_mm": get(first, "pen_error_rms_mm"),
        "rms_last_mm": get(last, "pen_error_rms_mm"),
        "max_last_mm": get(last, "pen_error_max_mm"),
        "pct_of_pd_first": pct(first),
        "pct_of_pd_last": pct(last),
        "feedback_share_last": get(last, "feedback_share"),
        "param_norm_last": get(last, "param_norm"),
        "torque_peak_last": get(last, "torque_peak"),
        "joint_error_rms_last_rad": get(last, "joint_error_rms_rad"),
        "pd_rms_mm": pd_rms,
        "rms_per_trial_mm": [float(m.pen_error_rms_mm) for m in trials],
        "diverged": error is not None,
        "diverged_reason": error or "",
        "wall_time_s": float(wall_time_s),
    }


# ----------------------------------------------------- the single-arm runner
def build_controller(config: RunConfig, arm):
    """The learner of a run as :func:`fel_mj.arm.api.run_task` builds it, its parameters loaded.

    It is told the sensor delay unless ``delay_compensation`` is off; a default alpha is
    lowered for the delay the loop really has, told or not (:func:`fel_mj.arm.api.build_learner`).
    """
    learner = build_learner(config, arm)
    if config.load_params:
        from fel_mj.arm.params import load_into

        load_into(learner, config.load_params, model_path=arm.xml_path)
    return learner


def _alpha_of(learner) -> float | None:
    a = getattr(learner, "alpha", None)
    return None if a is None else float(np.asarray(a).reshape(-1)[0])


class _Trials:
    """A listener that keeps the metrics of finished trials (those before a divergence too)."""

    def __init__(self) -> None:
        self.trials: list[TrialMetrics] = []

    def on_run_start(self, info) -> None: ...

    def on_segment(self, seg) -> None:
        if seg.metrics is not None:
            self.trials.append(seg.metrics)

    def on_event(self, t, level, message) -> None: ...

    def on_run_end(self, summary, error) -> None: ...


def _info(arm, config: RunConfig, ref: Reference) -> RunInfo:
    from fel_mj import __version__

    return RunInfo(run_dir="", task=ref.name, controller=str(config.controller), config={},
                   model_xml_path=str(arm.xml_path),
                   joint_names=tuple(arm.joint_names), link_lengths=tuple(arm.link_lengths), dt=ref.dt,
                   seed=config.seed, version=__version__, git_commit=None)


class _Cache:
    """Arms, references and PD baselines shared by the arm-runs of one chunk."""

    def __init__(self) -> None:
        self.arms: dict = {}
        self.refs: dict = {}
        self.pd: dict = {}

    def arm(self, run: ArmRun):
        from fel_mj.arm.model import DEFAULT_MODEL
        from fel_mj.arm.variants import variant_arm

        key = (run.config.model, run.variant)
        if key not in self.arms:
            self.arms[key] = variant_arm(run.config.model or DEFAULT_MODEL, run.variant)
        return self.arms[key]

    def ref(self, run: ArmRun) -> Reference:
        t: TaskSpec = run.task
        key = (run.config.model, t)
        if key not in self.refs:
            self.refs[key] = character_task(t.character, duration=t.duration, height=t.height,
                                            config=RunConfig(model=run.config.model))
        return self.refs[key]

    def baseline(self, run: ArmRun, arm, ref: Reference, sensors: SensorOptions) -> tuple[TrialMetrics, float]:
        """The PD-only trial of this arm, task, gains and sensors (one per distinct key) and the wall
        time spent on it now (0 when it was made for an earlier arm-run of the chunk)."""
        c = run.config
        key = (c.model, run.variant, run.task, c.kp, c.kd, c.delay_ms, c.delay_compensation, c.noise_std, c.seed)
        if key in self.pd:
            return self.pd[key], 0.0
        t0 = time.perf_counter()
        pd = build_learner(c, arm, spec="pd", options={})  # as run_task's baseline trial
        self.pd[key] = run_trials(arm, pd, ref, trials=1, feedback=build_feedback(c), sensors=sensors,
                                  rng=c.seed).trials[0]
        return self.pd[key], time.perf_counter() - t0


def run_one(run: ArmRun, cache: _Cache | None = None) -> dict[str, Any]:
    """One arm-run in memory with the single-arm loop: its row (inputs and metrics)."""
    cache = cache or _Cache()
    c = resolve_seed(run.config)  # noise without a seed: one is drawn, and the row records it
    if c is not run.config:
        run = dataclasses.replace(run, config=c)
    t0 = time.perf_counter()
    arm = cache.arm(run)
    ref = cache.ref(run)
    sensors = SensorOptions(delay_ms=c.delay_ms, noise_std=c.noise_std)
    pd, pd_wall = (None, 0.0)
    error = None
    if c.baselines:
        try:
            pd, pd_wall = cache.baseline(run, arm, ref, sensors)
        except PhysicsError as exc:
            error = f"the PD baseline diverged: {exc}"
    ctrl = build_controller(c, arm)
    alpha = _alpha_of(ctrl)
    keep = _Trials()
    if error is None:
        try:
            # a diverging learner overflows: the row says so (non-finite metric), no warning per arm
            with np.errstate(over="ignore", invalid="ignore"):
                run_trials(arm, ctrl, ref, trials=c.trials, feedback=build_feedback(c), listeners=[keep],
                           info=_info(arm, c, ref), sensors=sensors, rng=c.seed, learn=not c.freeze,
                           return_duration=c.return_duration)
        except PhysicsError as exc:
            error = f"{type(exc).__name__}: {exc}"
        except FloatingPointError as exc:
            error = f"non-finite arithmetic: {exc}"
    wall = time.perf_counter() - t0 + pd_wall
    return {**input_row(run), **metric_row(keep.trials, pd=pd, alpha_used=alpha, error=error, wall_time_s=wall)}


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
    """Runs that share one batch: one task, one model layout (a tool adds a body: another layout)."""
    c = run.config
    return (c.model, run.variant.tool_mass > 0, run.task, c.trials, c.return_duration)


@register_runner("batch")
def run_chunk_batched(runs: Sequence[ArmRun], *, nthread: int | None = None) -> list[dict[str, Any]]:
    """Run a chunk's arm-runs in ``mujoco.batch.Batch``\\ es (:func:`fel_mj.arm.batch.run_batch`).

    The runs of one task and model layout (model file, tool or not, character, trials,
    return path) go into one batch,
    each arm with its own model variant, learner, gains, delay, noise and seed; their PD
    baselines into another (one arm per distinct arm, task, gains and sensors). Runs that
    load parameters or replay them frozen run on the single-arm loop (:func:`run_one`).
    The rows equal :func:`run_chunk`'s (the batch equals single-arm runs to 1e-9 relative;
    ``tests/test_sweep.py``) but for ``wall_time_s``, which is the batch's wall time per arm,
    and the wording of ``diverged_reason``.

    Parameters
    ----------
    runs : sequence of ArmRun
    nthread : int, optional
        Threads of each batch (0: every core); default ``$FEL_MJ_BATCH_THREADS`` or 0.
    """
    import os

    from fel_mj.arm.batch import run_batch

    if nthread is None:
        nthread = int(os.environ.get("FEL_MJ_BATCH_THREADS", "0") or 0)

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
        ref = cache.ref(group[0])
        arms = [cache.arm(r) for r in group]
        t0 = time.perf_counter()
        pd_of: dict[tuple, Any] = {}
        if any(r.config.baselines for r in group):  # one PD arm per distinct arm, gains and sensors
            keys = []
            for r in group:
                c = r.config
                k = (r.variant, c.kp, c.kd, c.delay_ms, c.delay_compensation, c.noise_std, c.seed)
                if r.config.baselines and k not in pd_of:
                    pd_of[k] = None
                    keys.append((k, r))
            pd_cfgs = [dataclasses.replace(r.config, controller="pd", alpha=None, controller_options={}, trials=1)
                       for _, r in keys]
            with np.errstate(over="ignore", invalid="ignore"):
                pd_res = run_batch(ref, pd_cfgs, models=[cache.arm(r) for _, r in keys], nthread=nthread)
            for (k, _), res in zip(keys, pd_res):
                pd_of[k] = res
        with np.errstate(over="ignore", invalid="ignore"):
            results = run_batch(ref, [r.config for r in group], models=arms, nthread=nthread)
        wall = (time.perf_counter() - t0) / len(group)
        for i, r, res in zip(members, group, results):
            c = r.config
            pd, error = None, None
            if c.baselines:
                p = pd_of[(r.variant, c.kp, c.kd, c.delay_ms, c.delay_compensation, c.noise_std, c.seed)]
                if p.diverged or not p.trials:
                    error = f"the PD baseline diverged: {p.reason}"
                else:
                    pd = p.trials[0]
            trials = res.trials if error is None else []
            if error is None and res.diverged:
                error = res.reason or "diverged"
            rows[i] = {**input_row(r), **metric_row(trials, pd=pd, alpha_used=res.alpha, error=error,
                                                    wall_time_s=wall)}
    return rows  # type: ignore[return-value]


#: The batched runner fills the cores itself (C threads): one local worker process is enough.
run_chunk_batched.uses_all_cores = True  # type: ignore[attr-defined]
