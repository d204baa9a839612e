"""Everything the run scripts do, callable from Python.

>>> from fel_mj.arm import RunConfig, write_character
>>> result = write_character("8", config=RunConfig(trials=3, out_dir="/tmp/logs"))  # doctest: +SKIP
>>> result.table()                                                                  # doctest: +SKIP

A run: validate everything (configuration, model, references and their reach,
parameter files, output paths), and only then create the run folder
``<out_dir>/<YYYYmmdd-HHMMSS>-<task>/``; run one PD trial and one oracle trial
for scale (unless ``baselines=False``); run the trials of the chosen
controller with the listeners (MCAP, Rerun) attached; write the learned
parameters (``params.npz``) and ``summary.json`` atomically. If the run stops
early (an error, Ctrl-C, SIGTERM) the listeners still finish their files and
``summary.json`` records the trials completed and the error.
"""

from __future__ import annotations

import math
import os
import pathlib
import warnings
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable, Mapping, Sequence, TextIO

import numpy as np

from fel_mj.arm.budget import Budget
from fel_mj.arm.feedback import DEFAULT_KD, DEFAULT_KP, PDFeedback, check_gains, spr_margins
from fel_mj.arm.learners import Learner, learner_class, make_learner
from fel_mj.arm.loop import SensorOptions, check_delay, run_trials
from fel_mj.arm.params import load_into
from fel_mj.arm.progress import ProgressBar
from fel_mj.arm.types import Reference, RunInfo, RunListener, RunSummary, TrialData, TrialMetrics
from fel_mj._check import finite_number
from fel_mj.errors import ConfigError, PhysicsError

__all__ = ["RunConfig", "RunResult", "ProgressBar", "write_character", "draw_ellipse", "run_task",
           "compare_controllers", "compare_table", "format_table", "COMPARE_ROWS", "stability_report",
           "format_stability", "build_learner", "build_feedback", "character_task", "ellipse_task", "resolve_seed",
           "run_config_trials"]


def _number(name: str, v, *, strict: bool) -> float:
    """The one checker of a scalar setting: a finite number, > 0 (strict) or >= 0."""
    bound = "> 0" if strict else ">= 0"
    return finite_number(v, name, strict=strict, must=f"must be a finite number {bound}", refuse_bool=True)


def _nonneg(name: str, v) -> float:
    return _number(name, v, strict=False)


@dataclass(frozen=True)
class RunConfig:
    """How to run a task (everything but the task itself). Validated on creation.

    Attributes
    ----------
    controller : str or Learner subclass
        The feedforward learner (default ``"nl-mimo-fel"``, the nonlinear MIMO-FEL; 001's linear
        MIMO-FEL is ``"mimo-fel"``): a registered name (``"pd"``, ``"mimo-fel"``,
        ``"regressor-fel"``, ``"oracle"``, ... see
        :func:`~fel_mj.arm.learners.learner_names`), a class in the user's code as
        ``"package.module:Class"`` or ``"path/to/file.py:Class"``, or the class itself.
    trials : int
        Scored trials (default 10).
    kp, kd : (2,) tuple [N m/rad], [N m s/rad]
        PD gains of the feedback K_fb (shoulder, elbow).
    alpha : float or None
        Adaptation gain of the learning controller (None: its default, lowered
        for a sensor delay by :func:`~fel_mj.arm.learners.delay_safe_alpha`);
        an error for a learner that takes none (pd, oracle).
    delay_ms : float [ms] or None
        Sensor delay in the feedback path: 0 <= delay < the trial, a whole number
        of control steps (checked against the task before any file is written).
        None (default): the hardware profile's, or 0 without one; a number given
        (0 too) replaces the profile's. Always a float once the config is built.
    delay_compensation : bool
        Tell the controllers the sensor delay (default True): they compare the
        measurement with the reference of the same instant, and the learners
        pair u_fb with the regressor of that instant. Without it a learner
        converges to a biased fixed point (u_fb = K (r(t) - r(t - d)) != 0 at
        perfect tracking) or diverges. The default alpha is lowered for a delay.
    noise_std : float [rad] or None
        Sensor noise on the angles (velocities get ten times that per second).
        None (default): the hardware profile's, or 0; a number given replaces it.
    seed : int or None
        Seed of the sensor noise.
    model : str
        MJCF file (models/twolink.xml by default).
    freeze : bool
        Replay loaded parameters without learning.
    load_params, save_params : str or None
        Parameter file to start from / to write besides ``run_dir/params.npz``
        (:func:`write_character` with several characters writes ``p-0.npz``, ``p-8.npz``, ...).
    return_duration : float [s]
        Time of the unscored return path between trials.
    baselines : bool
        Also run one PD-only and one oracle trial for scale.
    out_dir : str
        Parent folder of the run folders.
    summary : str or None
        Also write the summary JSON to this path (one per character, as ``save_params``).
    overwrite : bool
        Let ``save_params`` and ``summary`` replace existing files (refused by default).
    budget : Budget
        Memory and log bounds, checked from the task before anything is allocated.
    hardware : str, path, mapping or HardwareProfile, optional
        What stands between the physics and the learner (:mod:`fel_mj.arm.hardware`): a preset
        (``"ideal"``, ``"desktop"``, ``"harsh"``) or a TOML file. Its sensor delay and noise
        become the run's ``delay_ms`` and ``noise_std`` unless those are given, each on
        its own (a noise given keeps the profile's delay, and the other way round).
    supervisor : mapping or Supervisor, optional
        Divergence thresholds and action (:class:`~fel_mj.arm.supervisor.Supervisor`; None:
        its defaults).
    controller_options : mapping
        Extra keyword arguments of the controller, e.g. ``{"variant": "001"}``
        (001 eqs. (4), (6), (7) as printed, :data:`~fel_mj.arm.learners.MIMO_VARIANTS`)
        or ``{"u_filter": True}``; checked by building the learner once.
    """

    controller: str = "nl-mimo-fel"
    trials: int = 10
    kp: tuple[float, float] = DEFAULT_KP
    kd: tuple[float, float] = DEFAULT_KD
    alpha: float | None = None
    delay_ms: float | None = None
    delay_compensation: bool = True
    noise_std: float | None = None
    seed: int | None = None
    model: str | None = None
    freeze: bool = False
    load_params: str | None = None
    save_params: str | None = None
    return_duration: float = 1.0
    baselines: bool = True
    out_dir: str = "logs"
    summary: str | None = None
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    overwrite: bool = False
    budget: Budget = Budget()
    hardware: Any = None
    supervisor: Any = None

    def __post_init__(self) -> None:
        cls = learner_class(self.controller)
        if isinstance(self.trials, bool) or not isinstance(self.trials, (int, np.integer)) or self.trials < 1:
            raise ConfigError(f"trials must be a positive integer, got {self.trials!r}")
        kp, kd = check_gains(self.kp, self.kd)
        object.__setattr__(self, "kp", tuple(kp.tolist()))
        object.__setattr__(self, "kd", tuple(kd.tolist()))
        if self.alpha is not None:
            _number("alpha", self.alpha, strict=True)
        profile = None
        if self.hardware is not None:
            from fel_mj.arm.hardware import load_profile

            profile = load_profile(self.hardware)  # one-line ConfigError for a bad name, file or value
        for name in ("delay_ms", "noise_std"):  # each the profile's unless given here (0 given is 0)
            if getattr(self, name) is None:
                object.__setattr__(self, name, float(getattr(profile, name)) if profile is not None else 0.0)
            object.__setattr__(self, name, float(_nonneg(name, getattr(self, name))))
        if self.noise_std > math.pi:  # half a turn of noise is no sensor (1e300 made NaN)
            raise ConfigError(f"noise_std must be at most pi rad, got {self.noise_std!r}")
        rd = _nonneg("return_duration", self.return_duration)
        if rd < 0.05:
            raise ConfigError(f"return_duration must be at least 0.05 s, got {self.return_duration!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer))
                                      or self.seed < 0):
            raise ConfigError(f"seed must be a non-negative integer or None, got {self.seed!r}")
        if self.freeze and not cls.learns:
            raise ConfigError(f"freeze needs a learning controller, got {cls.name!r}")
        if self.freeze and not self.load_params:
            raise ConfigError("freeze replays loaded parameters: give load_params too")
        if (self.load_params or self.save_params) and not cls.learns:
            raise ConfigError(f"{cls.name} has no parameters to load or save")
        if not isinstance(self.overwrite, bool):
            raise ConfigError(f"overwrite must be true or false, got {self.overwrite!r}")
        if not isinstance(self.budget, Budget):
            raise ConfigError(f"budget must be a fel_mj.arm.budget.Budget, got {type(self.budget).__name__}")
        if self.supervisor is not None:
            from fel_mj.arm.supervisor import Supervisor

            Supervisor.from_option(self.supervisor)
        opts = dict(self.controller_options)
        object.__setattr__(self, "controller_options", opts)
        if not cls.needs_model:  # every learner option is checked here, once, by building it
            build_learner(self, None)

    def resolved(self) -> dict[str, Any]:
        """JSON-serializable copy (written into every log)."""
        from fel_mj.arm.model import DEFAULT_MODEL

        d = asdict(self)
        d["controller"] = learner_class(self.controller).name
        d["hardware"] = None if self.hardware is None else hardware_profile(self).as_dict()
        d["supervisor"] = supervisor_of(self).as_dict()
        d["kp"], d["kd"] = list(self.kp), list(self.kd)
        d["model"] = str(self.model or DEFAULT_MODEL)
        d["controller_options"] = {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                                   for k, v in self.controller_options.items()}
        return d


@dataclass(frozen=True)
class RunResult:
    """What a run left: its folder, its summary, and the baselines."""

    run_dir: pathlib.Path
    task: str
    controller: str
    summary: RunSummary | None
    baselines: Mapping[str, TrialMetrics]
    summary_path: pathlib.Path
    params_path: pathlib.Path | None
    config: Mapping[str, Any]
    error: str | None = None

    @property
    def trials(self) -> tuple[TrialMetrics, ...]:
        return self.summary.trials if self.summary else ()

    def table(self) -> str:
        variant = (self.config.get("controller_structure") or {}).get("variant")
        name = self.controller + (f" (variant {variant})" if variant not in (None, "default") else "")
        return format_table(self.trials, self.baselines, controller=self.controller, title=f"{self.task}: {name}")


def format_table(trials: Sequence[TrialMetrics], baselines: Mapping[str, TrialMetrics] | None = None, *,
                 controller: str = "", title: str = "") -> str:
    """A per-trial table (plain text) with PD and oracle rows for scale."""
    baselines = baselines or {}
    pd = baselines.get("pd")
    w = max(12, len(controller) + 4)
    head = f"{'trial':>{w}} {'rms [mm]':>10} {'max [mm]':>10} {'% of PD':>8} {'fb share':>9} {'|theta|':>9} {'peak [Nm]':>9}"
    lines = [title, head, "-" * len(head)] if title else [head, "-" * len(head)]

    def row(label, m):
        pct = f"{100 * m.pen_error_rms_mm / pd.pen_error_rms_mm:8.2f}" if pd and pd.pen_error_rms_mm > 0 else f"{'':>8}"
        return (f"{label:>{w}} {m.pen_error_rms_mm:10.4f} {m.pen_error_max_mm:10.4f} {pct} "
                f"{m.feedback_share:9.4f} {m.param_norm:9.4g} {m.torque_peak:9.3f}")

    for name in ("pd", "oracle"):
        if name in baselines:
            lines.append(row(f"{name} (1)", baselines[name]))
    for i, m in enumerate(trials):
        lines.append(row(f"{controller} {i + 1}" if controller else str(i + 1), m))  # trials from 1
    return "\n".join(lines)


def _sensor_delay(config: RunConfig) -> float:
    return config.delay_ms * 1e-3 if config.delay_compensation else 0.0


def build_feedback(config: RunConfig) -> PDFeedback:
    """The run's fixed K_fb: the PD gains, told the sensor delay unless delay_compensation is off."""
    return PDFeedback(config.kp, config.kd, sensor_delay=_sensor_delay(config))


def build_learner(config: RunConfig, arm, spec=None, alpha=None, options: Mapping[str, Any] | None = None,
                  n_arms: int = 1) -> Learner:
    """A learner of the run: told the delay (unless delay_compensation is off), its default alpha
    lowered for the delay the loop really has, told or not.

    ``spec``, ``alpha`` and ``options`` default to the config's own.
    """
    spec = config.controller if spec is None else spec
    alpha = config.alpha if spec is config.controller and alpha is None else alpha
    options = config.controller_options if options is None else options
    return make_learner(spec, n_arms=n_arms, alpha=alpha, sensor_delay=_sensor_delay(config),
                        loop_delay=config.delay_ms * 1e-3, model=arm, **dict(options))


def _check_out_file(path: str | None, what: str, overwrite: bool = False) -> None:
    """The one checker of an output file the user names (:func:`fel_mj.outfiles.check_output_file`)."""
    if path is None:
        return
    from fel_mj.outfiles import check_output_file

    check_output_file(path, what, overwrite=overwrite)


def _output_files(config: RunConfig) -> None:
    ext = ".npz"
    save = config.save_params
    if save is not None and not save.endswith(ext):
        save += ext  # what save_params will write
    _check_out_file(save, "--save-params", config.overwrite)
    _check_out_file(config.summary, "--save-summary", config.overwrite)
    if save is not None and config.summary is not None and \
            os.path.abspath(os.path.expanduser(save)) == os.path.abspath(os.path.expanduser(config.summary)):
        raise ConfigError(f"--save-params and --save-summary name the same file {save}: one would replace the "
                          f"other; give two paths")


def hardware_profile(config: RunConfig):
    """The run's effective hardware profile (its delay and noise the config's), or None."""
    from fel_mj.arm.hardware import load_profile

    profile = load_profile(config.hardware)
    if profile is None:
        return None
    return profile.replace(delay_ms=float(config.delay_ms), noise_std=float(config.noise_std))


def supervisor_of(config: RunConfig):
    """The run's divergence supervisor."""
    from fel_mj.arm.supervisor import Supervisor

    return Supervisor.from_option(config.supervisor)


def _random(config: RunConfig) -> bool:
    profile = hardware_profile(config)
    return config.noise_std > 0 or (profile is not None and not profile.is_ideal and
                                    (profile.jitter_ms > 0 or profile.drop_rate > 0))


def resolve_seed(config: RunConfig) -> RunConfig:
    """The config with a seed drawn (and so recorded) when anything random is on and none was given."""
    if config.seed is None and _random(config):
        return replace(config, seed=int(np.random.SeedSequence().entropy % (2 ** 63)))
    return config


class _SegmentKeeper:
    """Keeps the write segment of a one-trial run (a baseline's traces, for the listeners' ``on_baseline``)."""

    def __init__(self) -> None:
        self.segment: TrialData | None = None

    def on_run_start(self, info) -> None: ...

    def on_segment(self, seg: TrialData) -> None:
        if seg.phase == "write":
            self.segment = seg

    def on_event(self, t, level, message) -> None: ...

    def on_run_end(self, summary, error) -> None: ...


def run_config_trials(arm, learner: Learner, reference: Reference, config: RunConfig, *,
                      trials: int | None = None, learn: bool | None = None,
                      listeners: Sequence[RunListener] = (), info: RunInfo | None = None,
                      baselines: Mapping[str, TrialData] | None = None) -> RunSummary:
    """:func:`~fel_mj.arm.loop.run_trials` under every field of a RunConfig: the one place a config meets the loop.

    The feedback (gains, told delay), the sensors (delay, noise), the hardware profile, the
    supervisor, the seed, the return path's duration, the trials and ``freeze`` all come from
    ``config``; ``trials`` and ``learn`` override the config's own. Used by :func:`run_task`, the
    baselines, and the studies (:mod:`fel_mj.arm.generalize`), so that a study runs what a run would.

    Parameters
    ----------
    arm : ArmModel
    learner : Learner
        Built for ``config`` (:func:`build_learner`).
    reference : Reference
    config : RunConfig
        With its seed resolved when anything is random (:func:`resolve_seed`).
    trials : int, optional
    learn : bool, optional
        Default ``not config.freeze``.
    listeners, info, baselines
        As :func:`~fel_mj.arm.loop.run_trials`; ``info`` defaults to an in-memory one.
    """
    from fel_mj.arm.references import transfer_reference

    if info is None:
        info = RunInfo(run_dir="", task=str(reference.name), controller=learner.name, config={},
                       model_xml_path=str(arm.xml_path), joint_names=tuple(arm.joint_names),
                       link_lengths=tuple(arm.link_lengths), dt=reference.dt, seed=config.seed, version="",
                       git_commit=None)
    n = config.trials if trials is None else trials
    return_path = None
    if n > 1:
        return_path = transfer_reference(reference.q[-1], reference.q[0], duration=config.return_duration,
                                         dt=reference.dt)
    return run_trials(arm, learner, reference, trials=n, feedback=build_feedback(config), return_path=return_path,
                      listeners=listeners, info=info,
                      sensors=SensorOptions(delay_ms=config.delay_ms, noise_std=config.noise_std),
                      rng=config.seed, baselines=baselines, hardware=hardware_profile(config),
                      supervisor=supervisor_of(config), learn=(not config.freeze) if learn is None else learn,
                      return_duration=config.return_duration)


def _one_trial(arm, kind: str, reference: Reference, config: RunConfig) -> TrialData:
    """One trial of a baseline (``"pd"`` or ``"oracle"``) under the run's feedback, sensors and hardware."""
    learner = build_learner(config, arm, spec=kind, options={})
    keep = _SegmentKeeper()
    run_config_trials(arm, learner, reference, config, trials=1, learn=False, listeners=[keep])
    return keep.segment


def stability_report(arm, reference: Reference, kp, kd, *, delay_ms: float = 0.0) -> dict[str, Any]:
    """The Nakanishi-Schaal guidance for the chosen gains on this task (a report, not a controller input).

    H per joint is the largest diagonal entry of the joint-space inertia M(q) (with
    armature) over the reference's configurations, sampled every 10 ms; the condition
    K_D^2 > H K_P per joint (sufficient for the FEL error dynamics to be SPR,
    Nakanishi & Schaal 2004) is evaluated with it. Reading the model is fine here:
    this is guidance for the user, the controllers never see it. The condition is
    for the loop without delay: a sensor delay (``delay_ms`` > 0) is not in it, and
    the report says so (``ignores_delay_ms``).
    """
    step = max(1, int(round(0.01 / reference.dt)))
    H = np.max([np.diag(arm.mass_matrix(q)) for q in reference.q[::step]], axis=0)
    m = spr_margins(kp, kd, H)
    m["inertia_estimate"] = H.tolist()
    m["holds"] = [bool(r > 1.0) for r in m["ratio"]]
    m["ignores_delay_ms"] = float(delay_ms)
    return m


def format_stability(m: Mapping[str, Any]) -> str:
    """One line: the Nakanishi-Schaal ratio per joint and whether it holds."""
    parts = ", ".join(f"{name} {r:.2f}" for name, r in zip(("shoulder", "elbow"), m["ratio"]))
    verdict = "holds" if all(m["holds"]) else "does NOT hold (a sufficient condition: learning may still converge)"
    line = f"stability guidance: K_D^2/(H K_P) = {parts} (> 1 needed per joint, Nakanishi-Schaal): {verdict}"
    d = float(m.get("ignores_delay_ms", 0.0))
    if d > 0:
        line += (f"; the check ignores the {d:g} ms sensor delay (no guarantee with it; the default alpha "
                 f"is lowered for it)")
    return line


def run_task(reference: Reference, *, task: str, config: RunConfig = RunConfig(),
             listeners: Callable[[pathlib.Path], Sequence[RunListener]] | None = None,
             progress: bool | TextIO = False) -> RunResult:
    """Run any task (a prepared Reference) under a RunConfig; the common core of the API.

    Parameters
    ----------
    reference : Reference
        The task, already validated (reach) by its builder.
    task : str
        Short name of the run folder, e.g. ``"digit-8"``.
    config : RunConfig
    listeners : callable, optional
        ``listeners(run_dir) -> list of RunListener`` (e.g. the recorders of
        :func:`fel_mj.record.cli.make_listeners`), called after the run folder exists.
    progress : bool or stream
        Draw a progress bar (on stderr, or the given stream).

    Returns
    -------
    RunResult

    Raises
    ------
    DivergedError
        The supervisor stopped the run (``summary.json`` says ``diverged``).
    DiskFullError
        The disk filled (``summary.json`` says ``stopped: disk full`` where it could be written).
    """
    from fel_mj import __version__
    from fel_mj.arm.model import ArmModel, DEFAULT_MODEL
    from fel_mj.arm.outputs import ParamsWriter, SummaryWriter, is_disk_full
    from fel_mj.errors import DiskFullError
    from fel_mj.runs import check_writable_dir, git_commit, make_run_dir

    # ---- validate everything before anything is written
    config = resolve_seed(config)
    arm = ArmModel(config.model or DEFAULT_MODEL)
    if abs(reference.dt - arm.timestep) > 1e-12:
        raise ConfigError(f"reference dt {reference.dt} s must equal the model timestep {arm.timestep} s")
    check_delay(config.delay_ms, reference)
    n_return = config.budget.check_segment(config.return_duration, reference.dt, "the return path")
    config.budget.check_segment(reference.duration, reference.dt, "the task")
    config.budget.check_trials(config.trials)
    if listeners is not None and getattr(listeners, "writes_log", True):  # a log is written: its size too
        config.budget.check_log(config.trials * reference.n_steps + (config.trials - 1) * n_return)
    ctrl = build_learner(config, arm)
    notes: list[str] = []
    loaded_meta: dict[str, Any] = {}
    if config.load_params:
        loaded_meta, notes = load_into(ctrl, config.load_params, model_path=arm.xml_path)
        for note in notes:
            if note.startswith("model:"):
                warnings.warn(f"{config.load_params} was learned on another model ({note[7:]})", stacklevel=2)
    _output_files(config)
    check_writable_dir(config.out_dir)

    stability = stability_report(arm, reference, config.kp, config.kd, delay_ms=config.delay_ms)
    baseline_segments: dict[str, TrialData] = {}
    if config.baselines:  # one PD and one oracle trial for scale, in memory, before any file exists
        for kind in ("pd", "oracle"):
            baseline_segments[kind] = _one_trial(arm, kind, reference, config)
    baselines = {k: seg.metrics for k, seg in baseline_segments.items()}

    run_dir = make_run_dir(task, config.out_dir)
    resolved = config.resolved()
    resolved["model"] = str(arm.xml_path)
    resolved_full = {
        "task": task,
        "reference": {"name": reference.name, "duration_s": reference.duration, "n_steps": reference.n_steps,
                      **dict(reference.meta)},
        "run": resolved,
        "controller_structure": ctrl.structure(),
        "arm": arm.physical_summary(),
        "stability": stability,
        "loaded_params": {"path": config.load_params, "meta": loaded_meta, "notes": notes} if config.load_params else None,
    }
    info = RunInfo(run_dir=str(run_dir), task=task, controller=ctrl.name, config=resolved_full,
                   model_xml_path=str(arm.xml_path), joint_names=tuple(arm.joint_names),
                   link_lengths=tuple(arm.link_lengths), dt=reference.dt, seed=config.seed,
                   version=__version__, git_commit=git_commit())

    lst: list = []
    if progress:
        lst.append(ProgressBar(config.trials, label=f"{task} {ctrl.name}",
                               stream=None if progress is True else progress))
    if listeners is not None:
        try:
            lst.extend(listeners(run_dir))
        except BaseException:
            # a bad recording option: leave no trace of the run (nothing was written into it)
            _remove_empty_run_dir(run_dir)
            raise
    # the outputs go last: a trial counts in summary.json and params.npz once every recorder has it
    params_out = ParamsWriter(run_dir / "params.npz", ctrl, model_path=arm.xml_path, task=task,
                              trials_before=int(loaded_meta.get("trials_learned", 0)), learning=not config.freeze,
                              copy_to=config.save_params)
    summary_out = SummaryWriter(run_dir / "summary.json", baselines=baselines, seed=config.seed, params=params_out,
                                copy_to=config.summary)
    lst += [params_out, summary_out]
    summary: RunSummary | None = None
    try:
        summary = run_config_trials(arm, ctrl, reference, config, listeners=lst, info=info,
                                    baselines=baseline_segments)
    except BaseException as exc:
        if is_disk_full(exc) and not isinstance(exc, DiskFullError):
            raise DiskFullError(f"the disk is full (or a file-size limit was reached) in {run_dir}: "
                                f"{getattr(exc, 'strerror', exc)}; the log keeps every finished trial") from None
        try:  # what the command line may say was kept (a summary that could not be written was reported)
            exc.fel_mj_summary_written = summary_out.written is not None
        except AttributeError:
            pass
        raise
    for out in (params_out, summary_out):
        if out.error is not None:
            if is_disk_full(out.error):
                raise DiskFullError(f"the disk is full: could not write {out.path.name} in {run_dir}") from None
            raise out.error
    return RunResult(run_dir=run_dir, task=task, controller=ctrl.name, summary=summary, baselines=baselines,
                     summary_path=summary_out.written, params_path=params_out.written, config=resolved_full)


def _remove_empty_run_dir(run_dir: pathlib.Path) -> None:
    try:
        for p in run_dir.iterdir():
            if p.is_file() and p.stat().st_size == 0:
                p.unlink()
        run_dir.rmdir()
    except OSError:
        pass


def _arm_of(config: RunConfig):
    from fel_mj.arm.model import ArmModel, DEFAULT_MODEL

    return ArmModel(config.model or DEFAULT_MODEL)


def _ref_kwargs(**kw) -> dict[str, Any]:
    return {k: v for k, v in kw.items() if v is not None}


def _check_task_size(config: RunConfig, arm, duration) -> None:
    """The budget, from the task's duration, before the reference is built (a bad value is the builder's to refuse)."""
    try:
        d = float(duration)
    except (TypeError, ValueError):
        return
    if math.isfinite(d) and d > 0:
        config.budget.check_segment(d, arm.timestep, "the task")


def character_task(char: str, *, height=None, center=None, duration=None, elbow=None,
                   config: RunConfig = RunConfig()) -> Reference:
    """The reference of one character on the configured arm (validated, reach and budget checked)."""
    from fel_mj.arm import references as refs

    arm = _arm_of(config)
    _check_task_size(config, arm, refs.CHAR_DURATION if duration is None else duration)
    return refs.character_reference(char, link_lengths=arm.link_lengths, dt=arm.timestep,
                                    **_ref_kwargs(height=height, center=center, duration=duration, elbow=elbow))


def ellipse_task(*, center=None, semi_axes=None, rotation=None, period=None, loops=None, elbow=None,
                 config: RunConfig = RunConfig()) -> Reference:
    """The reference of an ellipse on the configured arm (validated, reach and budget checked)."""
    from fel_mj.arm import references as refs

    arm = _arm_of(config)
    try:
        total = refs.ellipse_duration(refs.ELLIPSE_PERIOD if period is None else float(period),
                                      1 if loops is None else int(loops))
    except (TypeError, ValueError, OverflowError):
        total = None
    _check_task_size(config, arm, total)
    return refs.ellipse_reference(link_lengths=arm.link_lengths, dt=arm.timestep,
                                  **_ref_kwargs(center=center, semi_axes=semi_axes, rotation=rotation, period=period,
                                                loops=loops, elbow=elbow))


def write_character(chars: str | Sequence[str] = "8", *, height=None, center=None, duration=None, elbow=None,
                    config: RunConfig = RunConfig(),
                    listeners: Callable[[pathlib.Path], Sequence[RunListener]] | None = None,
                    progress: bool | TextIO = False) -> list[RunResult]:
    """Write one or more characters, each in its own run of ``config.trials`` trials.

    Every character's reference is built (and its reach checked) before the
    first run folder is created. Each character starts from the same initial
    parameters (zero, or ``config.load_params``). With several characters,
    ``config.save_params`` and ``config.summary`` name one file per character:
    ``p.npz`` -> ``p-0.npz``, ``p-8.npz`` (so no run overwrites another's).

    Parameters
    ----------
    chars : str or sequence of str
        E.g. ``"8"`` or ``["0", "8"]``.
    height : float [m], center : (2,) [m], duration : float [s], elbow : {"down", "up"}
        Reference options (None: the defaults of :func:`fel_mj.arm.references.character_reference`).
    config : RunConfig
    listeners, progress
        See :func:`run_task`.

    Returns
    -------
    list of RunResult
    """
    chars = [chars] if isinstance(chars, str) else list(chars)
    if not chars:
        raise ConfigError("give at least one character")
    refs = [character_task(c, height=height, center=center, duration=duration, elbow=elbow, config=config)
            for c in chars]
    for r in refs:  # every character's delay before the first run folder
        check_delay(config.delay_ms, r)
    configs = [config if len(chars) == 1 else  # one file per character: p.npz -> p-8.npz, s.json -> s-8.json
               replace(config, save_params=_per_char(config.save_params, c, ".npz"),
                       summary=_per_char(config.summary, c, ".json")) for c in chars]
    for cfg in configs:  # every character's output files before the first run
        _output_files(cfg)
    return [run_task(r, task=f"digit-{c}" if c.isdigit() else f"char-{c}", config=cfg, listeners=listeners,
                     progress=progress) for c, r, cfg in zip(chars, refs, configs)]


def _per_char(path: str | None, char: str, ext: str) -> str | None:
    """``p.npz`` -> ``p-8.npz`` (the extension kept or added)."""
    if path is None:
        return None
    p = pathlib.Path(path)
    stem = p.name[: -len(ext)] if p.name.endswith(ext) else p.name
    return str(p.with_name(f"{stem}-{char}{ext}"))


def draw_ellipse(*, center=None, semi_axes=None, rotation=None, period=None, loops=None, elbow=None,
                 config: RunConfig = RunConfig(),
                 listeners: Callable[[pathlib.Path], Sequence[RunListener]] | None = None,
                 progress: bool | TextIO = False) -> RunResult:
    """Draw an ellipse ``config.trials`` times (001 Section V-D, Fig. 8). See :func:`write_character`."""
    ref = ellipse_task(center=center, semi_axes=semi_axes, rotation=rotation, period=period, loops=loops,
                       elbow=elbow, config=config)
    return run_task(ref, task="ellipse", config=config, listeners=listeners, progress=progress)


#: The rows of :func:`compare_controllers`: a controller kind, or ``"mimo-fel <variant>"``.
COMPARE_ROWS: tuple[str, ...] = ("pd", "oracle", "nl-mimo-fel", "direct-inverse", "regressor-fel", "mimo-fel",
                                  "mimo-fel 001", "nl-mimo-fel-online", "ilc")


def compare_controllers(reference: Reference, *, trials: int = 10, config: RunConfig = RunConfig(),
                        kinds: Sequence[str] = COMPARE_ROWS) -> dict[str, Any]:
    """Every controller on one task, in memory (no files): the target table.

    The row of ``config.controller`` (with its variant) uses ``config.alpha``
    and ``config.controller_options``; the others their defaults.

    Parameters
    ----------
    reference : Reference
    trials : int
        Trials of each learner (pd and oracle run one).
    config : RunConfig
    kinds : sequence of str
        Controller kinds, or ``"mimo-fel <variant>"`` (:data:`COMPARE_ROWS` by default).

    Returns
    -------
    dict
        ``{row: [TrialMetrics, ...]}`` (one trial for pd and oracle; empty for a
        learner that diverged), plus
        ``"x_real_time"``: {row: simulated time / wall time}.
    """
    config = resolve_seed(config)
    arm = _arm_of(config)
    check_delay(config.delay_ms, reference)
    own_variant = config.controller_options.get("variant", "default")
    out: dict[str, Any] = {"x_real_time": {}}
    for label in kinds:
        kind, _, variant = label.partition(" ")
        opts: dict[str, Any] = {"variant": variant} if variant else {}
        alpha = None
        if kind == learner_class(config.controller).name and (variant or "default") == own_variant:
            opts = dict(config.controller_options)
            alpha = config.alpha
        ctrl = build_learner(config, arm, spec=kind, alpha=alpha, options=opts)
        n = trials if ctrl.learns else 1
        try:
            s = run_config_trials(arm, ctrl, reference, config, trials=n, learn=True)
        except PhysicsError:
            if not ctrl.learns:
                raise
            out[label] = []  # the learner diverged: an empty row
            out["x_real_time"][label] = float("nan")
            continue
        out[label] = list(s.trials)
        out["x_real_time"][label] = s.sim_time_s / s.wall_time_s
    return out


def compare_table(reference: Reference, config: RunConfig, trials: int) -> tuple[str, dict[str, Any]]:
    """Every controller on one task (:func:`compare_controllers`) as a text table, and the raw rows."""
    res = compare_controllers(reference, trials=trials, config=config)
    pd = res["pd"][0].pen_error_rms_mm
    lines = [f"{reference.name}: every controller, {trials} trials of the learners",
             f"{'controller':>18} {'first [mm]':>11} {'last [mm]':>10} {'last % PD':>10} {'best % PD':>10} "
             f"{'worst 2nd half':>15} {'fb share':>9} {'x real time':>12}"]
    for kind in (k for k in res if k != "x_real_time"):
        ms = res[kind]
        if not ms:  # diverged
            lines.append(f"{kind:>18} {'diverged':>11}")
            continue
        best = min(m.pen_error_rms_mm for m in ms)
        worst = max(m.pen_error_rms_mm for m in ms[len(ms) // 2:])  # robustness: the later trials
        lines.append(f"{kind:>18} {ms[0].pen_error_rms_mm:11.4f} {ms[-1].pen_error_rms_mm:10.4f} "
                     f"{100 * ms[-1].pen_error_rms_mm / pd:10.2f} {100 * best / pd:10.2f} {100 * worst / pd:15.2f} "
                     f"{ms[-1].feedback_share:9.4f} {res['x_real_time'][kind]:12.1f}")
    return "\n".join(lines), res
