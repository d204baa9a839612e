"""A sweep's grid: named axes of values, their product, its arm-runs and its chunks.

A grid maps a *field* to a list of values; its arm-runs are the Cartesian
product, the last axis varying fastest. A field is

- a :class:`~fel_mj.arm.api.RunConfig` field (``controller``, ``alpha``,
  ``delay_ms``, ``noise_std``, ``seed``, ``kp``, ``kd``, ``trials``, ``hardware``, ...), or one
  controller option as ``controller_options.KEY`` (e.g. ``controller_options.variant``);
- a field of the hardware profile as ``hardware.FIELD`` (``hardware.encoder_counts``,
  ``hardware.coulomb_nm``, ``hardware.current_tau_ms``, ...: every
  :class:`~fel_mj.arm.hardware.HardwareProfile` field but its name, delay and noise, which are
  ``hardware``, ``delay_ms`` and ``noise_std``), applied to ``hardware`` (a preset or a TOML
  file; the ideal arm when it is not given);
- a field of the divergence supervisor as ``supervisor.FIELD`` (``supervisor.action``,
  ``supervisor.pen_error_mm``, ...: :class:`~fel_mj.arm.supervisor.Supervisor`);
- a model factor of :class:`~fel_mj.arm.variants.ModelVariant` (``mass_scale``,
  ``damping_scale``, ``armature_scale``, ``tool_mass`` [kg]);
- the task: ``character`` (``"8"``), ``duration`` (writing time [s]), ``height`` (cap height [m]).

A field with one value is a fixed setting of every run. ``delay_ms`` and ``noise_std`` are
the run's: with a profile in the grid they replace the profile's own (0 is 0). A run
without a ``seed`` gets one derived from the grid and its index (:func:`derived_seed`), so
every row names its seed and a sweep, resumed or run again, gives the same rows. The grid comes from a
TOML file (a ``[grid]`` table; nested tables such as ``[grid.controller_options]``
give dotted names) or from ``key=v1,v2,...`` strings (the command line's ``--grid``).

The whole grid is validated before anything runs (:meth:`Grid.validate`): an
unknown field, an empty range, a repeated value, a value of the wrong type, and
every combination the run would refuse (e.g. ``alpha`` with ``controller = "pd"``,
a delay that is not whole control steps) are one-line :class:`GridError`\\ s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import pathlib
import tomllib
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Mapping, Sequence

from fel_mj.arm.api import RunConfig, build_learner
from fel_mj.arm.budget import MEMORY_PER_TRIAL, Budget  # bytes a run keeps per trial (one figure for every entry point)
from fel_mj.arm.hardware import HardwareProfile, load_profile
from fel_mj.arm.supervisor import Supervisor
from fel_mj.arm.variants import VARIANT_FIELDS, ModelVariant
from fel_mj.errors import ConfigError, FelValueError

__all__ = ["GridError", "Grid", "ArmRun", "TaskSpec", "MIN_CHUNK", "plan_chunks", "parse_grid_arg",
           "RUN_FIELDS", "TASK_FIELDS", "HARDWARE_FIELDS", "SUPERVISOR_FIELDS", "field_names", "load_grid",
           "build_controller", "derived_seed", "MAX_CHECKS", "check_sweep_memory"]

#: Fewest arm-runs in a chunk (one task of a distributed engine): scheduling stays small beside it.
MIN_CHUNK = 100
#: Most checks :meth:`Grid.validate` runs (RunConfigs, variants, tasks; about 0.2 ms each): a larger grid is
#: refused in one line before any check, so that validation stays within seconds.
MAX_CHECKS = 50_000
#: Bytes of one row of the table in memory (0.66-0.73 KB measured on 70 columns, docs/sweep.md), with a
#: margin; plus 8 per trial.
MEMORY_PER_ROW = 2048
#: RunConfig fields RunConfig checks each on its own (not against another field): validated one value at a time.
_ALONE = ("seed", "trials", "return_duration", "baselines")

#: RunConfig fields the sweep does not take: it writes no per-run file.
_NOT_SWEPT = {"save_params": "the sweep writes no per-run parameter file",
              "out_dir": "the sweep writes its table into its own folder (--out)",
              "summary": "the sweep writes no per-run summary file",
              "overwrite": "the sweep writes no per-run file (--overwrite restarts a sweep folder)",
              "budget": "a sweep's runs keep no traces to bound"}
#: RunConfig fields a sweep takes (every field, today's and the ones added later, but those above).
RUN_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RunConfig)
                                    if f.name not in _NOT_SWEPT and f.name != "controller_options")
_RUN_TYPES: dict[str, str] = {f.name: str(f.type) for f in dataclasses.fields(RunConfig)}
#: The task's fields and their defaults (None: the reference builder's default).
TASK_FIELDS: dict[str, Any] = {"character": "8", "duration": None, "height": None}
_OPTION = "controller_options."
_HW = "hardware."
_SUP = "supervisor."
#: The profile fields a grid takes as ``hardware.FIELD`` (name, delay and noise have fields of their own).
HARDWARE_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(HardwareProfile)
                                         if f.name not in ("name", "delay_ms", "noise_std"))
_HW_TYPES: dict[str, str] = {f.name: str(f.type) for f in dataclasses.fields(HardwareProfile)}
#: The supervisor fields a grid takes as ``supervisor.FIELD``.
SUPERVISOR_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Supervisor))
_SUP_TYPES: dict[str, str] = {f.name: str(f.type) for f in dataclasses.fields(Supervisor)}
_NOT_HW = {"name": "give the profile as hardware (a preset or a TOML file)",
           "delay_ms": "the run's sensor delay is delay_ms", "noise_std": "the run's angle noise is noise_std"}


class GridError(ConfigError):
    """A bad grid: unknown field, empty range, invalid value or combination (one line)."""


def field_names() -> list[str]:
    """Every accepted field name (controller options as ``controller_options.KEY``)."""
    return [*RUN_FIELDS, "controller_options.KEY", *(_HW + f for f in HARDWARE_FIELDS),
            *(_SUP + f for f in SUPERVISOR_FIELDS), *VARIANT_FIELDS, *TASK_FIELDS]


def _kind(field: str) -> str:
    """The value kind of a field: pair, bool, int, float, str, or any (a controller option)."""
    if field in VARIANT_FIELDS:
        return "float"
    if field == "character":
        return "str"
    if field in ("duration", "height"):
        return "float?"
    if field.startswith(_OPTION):
        return "any"
    if field == "hardware":
        return "str?"
    if field.startswith(_HW):
        return _type_kind(_HW_TYPES[field[len(_HW):]])
    if field.startswith(_SUP):
        return _type_kind(_SUP_TYPES[field[len(_SUP):]])
    return _type_kind(_RUN_TYPES[field])


def _type_kind(type_text: str) -> str:
    t = type_text.replace(" ", "")
    optional = "None" in t
    base = t.replace("|None", "").replace("None|", "")
    if base.startswith("tuple"):
        kind = "pair"
    elif base in ("bool", "int", "float", "str"):
        kind = base
    else:
        kind = "any"
    return kind + ("?" if optional else "")


def _text_value(text: str) -> Any:
    """A value written on the command line: true/false, none, int, float, else the string."""
    s = text.strip()
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    try:
        v = int(s)
        return v if str(v) == s.lstrip("+") else s  # "001" (a preset) stays a string
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


def _coerce(field: str, v: Any) -> Any:
    """One value of a field, checked for its kind (not yet for its range: RunConfig does that)."""
    kind = _kind(field)
    optional = kind.endswith("?")
    kind = kind.rstrip("?")
    if isinstance(v, str) and kind not in ("str", "any"):
        v = _text_value(v) if (kind != "pair" or ":" not in v) else v
    if v is None:
        if optional or kind == "any":
            return None
        raise GridError(f"grid field {field}: none is not accepted (expected a {kind})")
    bad = f"grid field {field}: expected a {kind}{' or none' if optional else ''}, got {v!r}"
    if kind == "any":
        if isinstance(v, (bool, int, float, str)):
            return v
        raise GridError(f"grid field {field}: expected a bool, number or string, got {v!r}")
    if kind == "str":
        if isinstance(v, (int, float)) and not isinstance(v, bool) and field == "character":
            v = str(v)  # character = [8, 3] in TOML
        if not isinstance(v, str):
            raise GridError(bad)
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise GridError(bad)
        return v
    if kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, float) and v.is_integer():
                v = int(v)
            else:
                raise GridError(bad)
        if not -2 ** 63 <= v < 2 ** 63:
            raise GridError(f"grid field {field}: expected an integer below 2**63 (a 64-bit column of the table), "
                            f"got {v}")
        return v
    if kind == "float":
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise GridError(bad)
        x = float(v)
        if not math.isfinite(x):
            raise GridError(f"grid field {field}: expected a finite number, got {v!r}")
        return x
    if kind == "pair" and field.startswith(_HW) and isinstance(v, (int, float)) and not isinstance(v, bool):
        x = float(v)  # a profile's per-joint value given once: both joints (a numeric axis of its own)
        if not math.isfinite(x):
            raise GridError(f"grid field {field}: expected a finite number, got {v!r}")
        return x
    if kind == "pair":  # a gain pair: [a, b] or "a:b" (shoulder, elbow), or one number for both
        if isinstance(v, str):
            parts = v.split(":")
            try:
                nums = [float(p) for p in parts]
            except ValueError:
                raise GridError(f"grid field {field}: expected a number or a pair 'a:b', got {v!r}") from None
        elif isinstance(v, (list, tuple)):
            nums = list(v)
        else:
            nums = [v]
        if len(nums) == 1:
            nums = nums * 2
        if len(nums) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in nums) \
                or not all(math.isfinite(float(x)) for x in nums):
            raise GridError(f"grid field {field}: expected a number or a pair 'a:b' of finite numbers, got {v!r}")
        return (float(nums[0]), float(nums[1]))
    raise GridError(bad)  # pragma: no cover


def _check_field(field: str) -> None:
    if field in _NOT_SWEPT:
        raise GridError(f"grid field {field} is not accepted: {_NOT_SWEPT[field]}")
    if field == "supervisor":
        raise GridError(f"grid field supervisor: give one threshold as supervisor.FIELD (e.g. supervisor.action="
                        f"stop,freeze); accepted: {', '.join(SUPERVISOR_FIELDS)}")
    if field in RUN_FIELDS or field in VARIANT_FIELDS or field in TASK_FIELDS:
        return
    if field.startswith(_HW):
        name = field[len(_HW):]
        if name in _NOT_HW:
            raise GridError(f"grid field {field} is not accepted: {_NOT_HW[name]}")
        if name not in HARDWARE_FIELDS:
            raise GridError(f"unknown grid field {field!r}; a hardware field is one of "
                            f"{', '.join(_HW + f for f in HARDWARE_FIELDS)}")
        return
    if field.startswith(_SUP):
        if field[len(_SUP):] not in SUPERVISOR_FIELDS:
            raise GridError(f"unknown grid field {field!r}; a supervisor field is one of "
                            f"{', '.join(_SUP + f for f in SUPERVISOR_FIELDS)}")
        return
    if field.startswith(_OPTION) and field[len(_OPTION):].isidentifier():
        return
    if field == "controller_options":
        raise GridError("grid field controller_options: give one option as controller_options.KEY "
                        "(e.g. controller_options.variant=default,001)")
    raise GridError(f"unknown grid field {field!r}; accepted: {', '.join(field_names())}")


def _canonical(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


@dataclass(frozen=True)
class TaskSpec:
    """The task of an arm-run: one character with its writing time and size."""

    character: str = "8"
    duration: float | None = None
    height: float | None = None


@dataclass(frozen=True)
class ArmRun:
    """One arm-run of a sweep: what a chunk runner gets (one per row of the table).

    Attributes
    ----------
    index : int
        Its place in the grid (the row's ``grid_index``).
    config : RunConfig
        The run (controller, gains, alpha, delay, noise, seed, trials, ...).
    variant : ModelVariant
        Model factors applied to ``config.model``.
    task : TaskSpec
    point : mapping
        The grid's value of every field at this run (the row's input columns).
    """

    index: int
    config: RunConfig
    variant: ModelVariant
    task: TaskSpec
    point: Mapping[str, Any]


class Grid:
    """Named axes of values; validated by :meth:`validate` (called by the sweep before it runs).

    Parameters
    ----------
    axes : mapping of str to sequence
        Field -> values (a scalar is one value). Order is kept: the last axis varies fastest.
    """

    def __init__(self, axes: Mapping[str, Any]) -> None:
        if not isinstance(axes, Mapping):
            raise GridError(f"a grid is a table of field = [values], got {type(axes).__name__}")
        self.axes: dict[str, tuple[Any, ...]] = {}
        for field, values in axes.items():
            field = str(field).strip()
            _check_field(field)
            # a list is a range of values; a gain pair in it is itself a list: kp = [[10, 2], [20, 4]]
            vals = list(values) if isinstance(values, (list, tuple)) else [values]
            if not vals:
                raise GridError(f"grid field {field}: empty range (give at least one value)")
            coerced = tuple(_coerce(field, v) for v in vals)
            seen = set()
            for v in coerced:
                if v in seen:
                    raise GridError(f"grid field {field}: value {_canonical(v)!r} given twice")
                seen.add(v)
            self.axes[field] = coerced
        self.shape: tuple[int, ...] = tuple(len(v) for v in self.axes.values())
        self.n_runs: int = math.prod(self.shape) if self.shape else 1
        self._validated = False

    # ------------------------------------------------------------ identity
    def canonical(self) -> dict[str, list[Any]]:
        """JSON form of the axes (pairs as lists), in order."""
        return {k: [_canonical(v) for v in vals] for k, vals in self.axes.items()}

    def hash(self) -> str:
        """SHA-256 of the canonical axes (a resumed sweep must have the same)."""
        if getattr(self, "_hash", None) is None:
            text = json.dumps(self.canonical(), sort_keys=False, separators=(",", ":"))
            self._hash = hashlib.sha256(text.encode()).hexdigest()
        return self._hash

    def swept(self) -> list[str]:
        """The fields with more than one value."""
        return [k for k, v in self.axes.items() if len(v) > 1]

    def __repr__(self) -> str:
        return f"Grid({' x '.join(f'{k}[{len(v)}]' for k, v in self.axes.items())} = {self.n_runs} runs)"

    # ------------------------------------------------------------- points
    def point(self, index: int) -> dict[str, Any]:
        """The field values of arm-run ``index`` (mixed radix, last axis fastest)."""
        if not 0 <= index < self.n_runs:
            raise IndexError(f"arm-run {index} is outside the grid of {self.n_runs}")
        out: dict[str, Any] = {}
        rest = index
        for (field, vals), n in zip(reversed(self.axes.items()), reversed(self.shape)):
            rest, i = divmod(rest, n)
            out[field] = vals[i]
        return {k: out[k] for k in self.axes}

    def run(self, index: int) -> ArmRun:
        """The :class:`ArmRun` at ``index`` (RunConfig, variant and task built and checked; a seed derived
        when the grid gives none)."""
        point = self.point(index)
        config, variant, task = _split(point)
        if config.seed is None:
            config = dataclasses.replace(config, seed=derived_seed(self.hash(), index))
        return ArmRun(index=index, config=config, variant=variant, task=task, point=point)

    def runs(self, start: int = 0, stop: int | None = None) -> list[ArmRun]:
        """Arm-runs ``start <= index < stop`` (a chunk)."""
        stop = self.n_runs if stop is None else stop
        return [self.run(i) for i in range(start, stop)]

    # ---------------------------------------------------------- validation
    def validate(self) -> "Grid":
        """Refuse the grid (one line) if any arm-run of it would be refused; nothing runs before this.

        Each part of a run is checked over the product of only the axes it depends on:
        the RunConfig fields that RunConfig checks together (controller, alpha, delay, noise,
        model, hardware and its fields, options, ...) over their product, the gains over
        theirs, the supervisor's fields over theirs, and ``seed``, ``trials``,
        ``return_duration`` and ``baselines`` one value at a time (each is checked on its
        own), the model variant over the model axes, the task (reference, reach) with the
        model, the delay against the task, and the controller (options, alpha, parameter
        file) once per distinct combination. The memory a run keeps (its return path, its
        trials) is checked against :class:`~fel_mj.arm.budget.Budget`; a grid whose checks
        would pass :data:`MAX_CHECKS` is refused before any of them runs.
        """
        if self._validated:
            return self
        run_axes = [k for k in self.axes if k in RUN_FIELDS or k.startswith((_OPTION, _HW, _SUP))]
        var_axes = [k for k in self.axes if k in VARIANT_FIELDS]
        task_axes = [k for k in self.axes if k in TASK_FIELDS]
        alone = [[k] for k in run_axes if k in _ALONE]
        gains = [k for k in run_axes if k in ("kp", "kd")]
        sup = [k for k in run_axes if k.startswith(_SUP)]
        coupled = [k for k in run_axes if k not in _ALONE and k not in gains and k not in sup]
        groups = [g for g in (coupled, gains, sup, *alone) if g]
        sizes = [math.prod(len(self.axes[f]) for f in g) for g in groups]
        n_checks = sum(sizes) + math.prod(len(self.axes[f]) for f in var_axes) \
            + math.prod(len(self.axes[f]) for f in task_axes)
        if n_checks > MAX_CHECKS:
            big = max(range(len(groups)), key=lambda i: sizes[i])
            raise GridError(f"the grid's {self.n_runs:,} arm-runs need {n_checks:,} checks, over the bound of "
                            f"{MAX_CHECKS:,} (validation stays within seconds): the axes "
                            f"{' x '.join(groups[big])} alone give {sizes[big]:,} combinations; split the sweep "
                            f"into several, or give fewer values")
        first = {k: self.axes[k][0] for k in run_axes}
        configs: list[RunConfig] = []
        for g in groups:
            for combo in self._product(g):
                configs.append(_config({**first, **combo}))
        variants = [_variant(c) for c in self._product(var_axes)]
        tasks = [_task(c) for c in self._product(task_axes)]
        models = sorted({c.model for c in configs}, key=str)
        _check_models(models, variants)
        refs = _check_tasks(models, tasks)
        _check_budget(self, refs)
        _check_delays(configs, refs)
        _check_controllers(configs)
        self._validated = True
        return self

    def values(self, field: str, default: Any = None) -> tuple[Any, ...]:
        """The values of ``field`` in this grid (``(default,)`` when it is not an axis)."""
        return self.axes.get(field, (default,))

    def _product(self, fields: Sequence[str]) -> Iterator[dict[str, Any]]:
        for vals in itertools.product(*(self.axes[f] for f in fields)):
            yield dict(zip(fields, vals))


def _describe(point: Mapping[str, Any]) -> str:
    return "{" + ", ".join(f"{k}={_canonical(v)!r}" for k, v in point.items()) + "}"


def _config(point: Mapping[str, Any]) -> RunConfig:
    """The RunConfig of a grid point: its RunConfig fields, controller options, profile and supervisor."""
    kw: dict[str, Any] = {"baselines": True}
    opts: dict[str, Any] = {}
    hw: dict[str, Any] = {}
    sup: dict[str, Any] = {}
    for k, v in point.items():
        if k.startswith(_OPTION):
            opts[k[len(_OPTION):]] = v
        elif k.startswith(_HW):
            hw[k[len(_HW):]] = v
        elif k.startswith(_SUP):
            sup[k[len(_SUP):]] = v
        elif k in RUN_FIELDS:
            kw[k] = v
    try:
        if hw or (kw.get("hardware") is not None and ("delay_ms" in kw or "noise_std" in kw)):
            kw["hardware"] = _profile(kw.get("hardware"), hw, kw)
        if sup:
            kw["supervisor"] = Supervisor(**sup)
        return RunConfig(**kw, controller_options=opts)
    except FelValueError as exc:
        raise GridError(f"grid point {_describe(point)}: {exc}") from None


def _profile(base, fields: Mapping[str, Any], kw: Mapping[str, Any]) -> HardwareProfile:
    """``hardware`` (a preset or file; the ideal arm if None) with the grid's ``hardware.*`` fields, and the
    grid's own ``delay_ms`` and ``noise_std`` (they replace the profile's: a delay of 0 in the grid is 0)."""
    profile = load_profile(base if base is not None else "ideal")
    changes = dict(fields)
    for k in ("delay_ms", "noise_std"):
        if k in kw:
            changes[k] = kw[k]
    label = ",".join(f"{k}={'none' if v is None else _canonical(v)}" for k, v in fields.items())
    name = profile.name + (f"+{label}" if label else "")
    return profile.replace(name=name, **changes)


def derived_seed(grid_hash: str, index: int) -> int:
    """The seed of arm-run ``index`` of a grid that gives none: from the grid's hash and the index, so that
    every run has its own, and the same grid gives the same seeds (a resumed sweep, a sweep run again)."""
    return int.from_bytes(hashlib.sha256(f"{grid_hash}:{index}".encode()).digest()[:8], "big") % (2 ** 63)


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


def _variant(point: Mapping[str, Any]) -> ModelVariant:
    try:
        return ModelVariant(**{k: v for k, v in point.items() if k in VARIANT_FIELDS})
    except FelValueError as exc:
        raise GridError(f"grid field {exc}") from None


def _task(point: Mapping[str, Any]) -> TaskSpec:
    kw = {k: v for k, v in point.items() if k in TASK_FIELDS}
    for k in ("duration", "height"):
        if kw.get(k) is not None and not kw[k] > 0:
            raise GridError(f"grid field {k}: expected a number > 0 or none, got {kw[k]!r}")
    return TaskSpec(**kw)


def _split(point: Mapping[str, Any]) -> tuple[RunConfig, ModelVariant, TaskSpec]:
    return _config(point), _variant(point), _task(point)


def _check_models(models, variants) -> None:
    from fel_mj.arm.model import DEFAULT_MODEL
    from fel_mj.arm.variants import variant_arm

    for m in models:
        for v in variants:
            try:
                variant_arm(m or DEFAULT_MODEL, v)
            except FelValueError as exc:
                raise GridError(f"grid model {m or DEFAULT_MODEL} with {v}: {exc}") from None


def _check_tasks(models, tasks) -> dict:
    from fel_mj.arm.api import character_task

    refs = {}
    for m in models:
        cfg = RunConfig(model=m)
        for t in tasks:
            try:
                refs[(m, t)] = character_task(t.character, duration=t.duration, height=t.height, config=cfg)
            except FelValueError as exc:
                raise GridError(f"grid task {t.character!r} (duration {t.duration}, height {t.height}): {exc}") \
                    from None
    return refs


def _check_budget(grid: "Grid", refs) -> None:
    """The memory of a run against the default :class:`~fel_mj.arm.budget.Budget`: the return path's
    segment (each return_duration on each task's control period, where a run has more than one trial)
    and the trials a run keeps."""
    budget = Budget()
    trials = max(int(t) for t in grid.values("trials", RunConfig.__dataclass_fields__["trials"].default))
    try:
        if trials > 1:
            for rd in grid.values("return_duration", RunConfig.__dataclass_fields__["return_duration"].default):
                for dt in sorted({ref.dt for ref in refs.values()}):
                    budget.check_segment(float(rd), dt, "the return path")
        budget.check_trials(trials, "a run of the sweep")
    except ConfigError as exc:
        raise GridError(f"grid field {'return_duration' if 'return path' in str(exc) else 'trials'}: {exc}") \
            from None


def check_sweep_memory(grid: "Grid", chunks: Sequence[tuple[int, int]], budget=None) -> None:
    """The memory of the table and of one chunk's results against the budget (one-line GridError)."""
    budget = budget or Budget()
    trials = max(int(t) for t in grid.values("trials", RunConfig.__dataclass_fields__["trials"].default))
    table = grid.n_runs * (MEMORY_PER_ROW + 8 * trials) / 1e6
    if table > budget.memory_mb:
        raise GridError(f"the grid has {grid.n_runs:,} arm-runs of up to {trials:,} trials: its table needs about "
                        f"{table:,.0f} MB of memory, over the {budget.memory_mb:g} MB budget (at most "
                        f"{int(budget.memory_mb * 1e6 // (MEMORY_PER_ROW + 8 * trials)):,} arm-runs): split the "
                        f"sweep into several")
    longest = max(stop - start for start, stop in chunks)
    chunk = longest * trials * MEMORY_PER_TRIAL / 1e6
    if chunk > budget.memory_mb:
        raise GridError(f"a chunk of {longest:,} arm-runs of {trials:,} trials keeps about {chunk:,.0f} MB of "
                        f"per-trial results, over the {budget.memory_mb:g} MB memory budget: fewer trials "
                        f"(a chunk holds at least {MIN_CHUNK} arm-runs)")


def _check_delays(configs, refs) -> None:
    """Each delay against each task (whole steps, shorter than the trial), each profile against the period."""
    from fel_mj.arm.api import hardware_profile
    from fel_mj.arm.sensors import check_delay

    seen = set()
    for c in configs:
        for (m, t), ref in refs.items():
            if m != c.model or (c.delay_ms, m, t, repr(c.hardware)) in seen:
                continue
            seen.add((c.delay_ms, m, t, repr(c.hardware)))
            try:
                check_delay(c.delay_ms, ref)
            except FelValueError as exc:
                raise GridError(f"grid field delay_ms with character {t.character!r}: {exc}") from None
            profile = hardware_profile(c)
            if profile is not None:
                try:
                    profile.check_period(ref.dt)
                except FelValueError as exc:
                    raise GridError(f"grid hardware {profile.name!r}: {exc}") from None


def _check_controllers(configs) -> None:
    from fel_mj.arm.model import ArmModel, DEFAULT_MODEL

    arms: dict = {}
    seen = set()
    for c in configs:
        key = (str(c.controller), c.alpha, c.kp, c.kd, c.delay_ms, c.delay_compensation, c.model, c.load_params,
               tuple(sorted((k, repr(v)) for k, v in c.controller_options.items())))
        if key in seen:
            continue
        seen.add(key)
        arm = arms.get(c.model) or arms.setdefault(c.model, ArmModel(c.model or DEFAULT_MODEL))
        try:
            build_controller(c, arm)
        except FelValueError as exc:
            opts = ", ".join(f"{k}={v!r}" for k, v in c.controller_options.items())
            raise GridError(f"grid controller {c.controller}{' (' + opts + ')' if opts else ''}: {exc}") from None


# ---------------------------------------------------------------- input forms
def parse_grid_arg(text: str) -> tuple[str, list[Any]]:
    """``"key=v1,v2,..."`` -> (key, [values]) (values still text; :class:`Grid` checks them).

    A gain pair is ``a:b`` (``kp=10:2,20:4``); ``none`` is None.
    """
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise GridError(f"--grid expects KEY=V1,V2,... (e.g. alpha=10,20,40), got {text!r}")
    parts = [p.strip() for p in values.split(",")]
    if values.strip() == "" or any(p == "" for p in parts):
        raise GridError(f"--grid {key}: empty range or empty value in {values!r} (give V1,V2,...)")
    return key, parts


def _from_text(field: str, text: str) -> Any:
    """A command-line value in its type: ``none`` is None; a controller option's ``true``/``3``/``0.5``
    become bool/int/float (``"001"`` stays a string); a string field stays the text."""
    _check_field(field)
    kind = _kind(field)
    if text.strip().lower() in ("none", "null") and (kind.endswith("?") or kind == "any"):
        return None
    if kind == "any":
        return _text_value(text)
    return text


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = prefix + str(k)
        if isinstance(v, Mapping):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def load_grid(path: str | os.PathLike[str] | None = None, overrides: Iterable[str] = ()) -> tuple[Grid, dict]:
    """A grid from a TOML file and/or ``key=v1,v2`` strings (which replace the file's axes).

    The TOML file holds a ``[grid]`` table (field = value or [values]) and optionally a
    ``[sweep]`` table of settings (``chunk_size``).

    Returns
    -------
    (Grid, settings)
        Not yet validated (:meth:`Grid.validate`).
    """
    axes: dict[str, Any] = {}
    settings: dict[str, Any] = {}
    if path is not None:
        p = pathlib.Path(path).expanduser()
        if not p.is_file():
            raise GridError(f"grid file not found: {p}")
        try:
            doc = tomllib.loads(p.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise GridError(f"grid file {p} is not valid TOML: {str(exc).splitlines()[0]}") from None
        extra = sorted(set(doc) - {"grid", "sweep"})
        if extra:
            raise GridError(f"grid file {p}: unknown table(s) {', '.join(extra)}; accepted: [grid], [sweep]")
        if "grid" not in doc or not isinstance(doc["grid"], Mapping):
            raise GridError(f"grid file {p} has no [grid] table")
        axes.update(_flatten(doc["grid"]))
        settings = dict(doc.get("sweep") or {})
        bad = sorted(set(settings) - {"chunk_size"})
        if bad:
            raise GridError(f"grid file {p}: unknown [sweep] setting(s) {', '.join(bad)}; accepted: chunk_size")
    given: set[str] = set()
    for text in overrides:
        key, vals = parse_grid_arg(text)
        if key in given:
            raise GridError(f"--grid {key} given twice")
        given.add(key)
        axes[key] = [_from_text(key, v) for v in vals]
    if not axes:
        raise GridError("empty grid: give a grid file or --grid KEY=V1,V2,...")
    return Grid(axes), settings


# -------------------------------------------------------------------- chunks
def plan_chunks(n_runs: int, chunk_size: int = MIN_CHUNK, *, min_chunk: int = MIN_CHUNK) -> list[tuple[int, int]]:
    """Cut ``n_runs`` arm-runs into chunks ``[start, stop)`` of at least ``chunk_size`` each.

    ``n_runs // chunk_size`` chunks of (nearly) equal size, so none is smaller than
    ``chunk_size``; one chunk if the grid is smaller than that.

    Parameters
    ----------
    n_runs : int
    chunk_size : int
        Least arm-runs per chunk, >= ``min_chunk``.
    min_chunk : int
        The floor of ``chunk_size`` (:data:`MIN_CHUNK`; tests pass 1).
    """
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < max(1, min_chunk):
        raise ConfigError(f"chunk_size must be an integer >= {max(1, min_chunk)} (arm-runs per chunk, so that "
                          f"scheduling stays small beside the work), got {chunk_size!r}")
    if n_runs < 1:
        raise ConfigError(f"a sweep needs at least one arm-run, got {n_runs}")
    n_chunks = max(1, n_runs // chunk_size)
    base, extra = divmod(n_runs, n_chunks)
    out, start = [], 0
    for i in range(n_chunks):
        stop = start + base + (1 if i < extra else 0)
        out.append((start, stop))
        start = stop
    return out
