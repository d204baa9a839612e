"""The columns of a sweep's table: name, Arrow type, unit and meaning of each, in one place.

Every row holds the *resolved* value of every field of its arm-run (what the run used:
the default alpha lowered for the delay, the delay and noise a profile brings, the seed a
run without one got, the task's writing time and size), then what it achieved. A value is
null only where the field has none (a learner that takes no alpha, an exact encoder). Units
live in each field's Parquet metadata (``unit``, ``description``) and, where readers expect
them, in the name (``_mm``, ``_rad``, ``_s``, ``_nm``); the schema's metadata holds the grid,
its hash and every column's unit as JSON (``fel_mj.columns``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Sequence

import pyarrow as pa

from fel_mj.arm.hardware import PROFILE_UNITS, HardwareProfile
from fel_mj.sweep.grid import HARDWARE_FIELDS, SUPERVISOR_FIELDS, Grid

__all__ = ["Column", "table_columns", "table_schema", "METRIC_COLUMNS", "PAIR_FIELDS"]

_ARROW = {"float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_(), "string": pa.string(),
          "list<float64>": pa.list_(pa.float64())}


@dataclass(frozen=True)
class Column:
    """One column: its name, Arrow type name, unit ("" for a pure number or a label) and meaning."""

    name: str
    type: str
    unit: str
    description: str

    def field(self) -> pa.Field:
        return pa.field(self.name, _ARROW[self.type], metadata={"unit": self.unit, "description": self.description})


#: Per-joint fields: one column each for the shoulder and the elbow (``kp_shoulder``, ``kp_elbow``).
PAIR_FIELDS: tuple[str, ...] = ("kp", "kd", "hardware.coulomb_nm", "hardware.breakaway_nm", "hardware.kt_error")

_RUN = [
    Column("controller", "string", "", "the learner (its registered name, or module:Class)"),
    Column("trials", "int64", "", "scored trials asked for"),
    Column("kp", "float64", "N m/rad", "PD position gain of the joint"),
    Column("kd", "float64", "N m s/rad", "PD velocity gain of the joint"),
    Column("alpha", "float64", "1/s", "the adaptation gain the learner used: the given one, or its default lowered "
           "for the delay (1/s for the preconditioned learners; 001's law: 1/(N m s)); null: it takes none"),
    Column("alpha_given", "bool", "", "alpha was given (false: the learner's default rule chose it)"),
    Column("delay_ms", "float64", "ms", "sensor delay of the run (a profile's own unless the grid gives it)"),
    Column("delay_compensation", "bool", "", "the controllers are told the delay"),
    Column("noise_std", "float64", "rad", "std of the white noise on the measured angles"),
    Column("seed", "int64", "", "seed of every random draw of the run (derived from the grid when none given)"),
    Column("model", "string", "", "the MJCF file, relative to the project when it is inside it"),
    Column("model_sha256", "string", "", "SHA-256 of the MJCF file's bytes"),
    Column("freeze", "bool", "", "the loaded parameters were replayed without learning"),
    Column("load_params", "string", "", "parameter file the learner started from (null: none)"),
    Column("return_duration", "float64", "s", "time of the unscored return path between trials"),
    Column("baselines", "bool", "", "a PD trial was run for scale"),
    Column("controller_options", "string", "", "the learner's options, JSON"),
    Column("hardware", "string", "", "name of the hardware profile (ideal: none)"),
]

_HW_TYPES = {f.name: str(f.type) for f in dataclasses.fields(HardwareProfile)}
_HW_DESC = {
    "encoder_counts": "encoder counts per motor turn (null: the exact angle)",
    "gear_ratio": "motor turns per joint turn",
    "velocity_filter_hz": "corner of the velocity estimate's low-pass (null: the true velocity)",
    "coulomb_nm": "Coulomb friction of the joint, beside the MJCF's own",
    "breakaway_nm": "breakaway (static) friction of the joint (null: equal to Coulomb)",
    "stribeck_velocity": "v_s of the Stribeck curve",
    "kt_error": "relative torque-constant error of the motor",
    "ripple": "relative torque ripple",
    "ripple_cycles": "ripple cycles per motor turn",
    "current_tau_ms": "time constant of the current loop",
    "jitter_ms": "scale of the commands' half-normal lateness",
    "drop_rate": "probability that a control cycle is lost",
}
_SUP_UNITS = {"pen_error_mm": "mm", "pen_error_ms": "ms", "check_ms": "ms"}

#: The metric columns every runner fills.
METRIC_COLUMNS: tuple[Column, ...] = (
    Column("trials_done", "int64", "", "scored trials finished (fewer than asked if the run was stopped)"),
    Column("rms_first_mm", "float64", "mm", "RMS pen error of the first trial"),
    Column("rms_last_mm", "float64", "mm", "RMS pen error of the last finished trial"),
    Column("max_last_mm", "float64", "mm", "largest pen error of the last finished trial"),
    Column("pct_of_pd_first", "float64", "% of PD", "100 rms_first_mm / pd_rms_mm (null without baselines)"),
    Column("pct_of_pd_last", "float64", "% of PD", "100 rms_last_mm / pd_rms_mm (null without baselines)"),
    Column("feedback_share_last", "float64", "", "||u_fb|| / (||u_ff|| + ||u_fb||) over the last trial"),
    Column("param_norm_last", "float64", "", "norm of the learned parameters after the last trial (their units)"),
    Column("torque_peak_last_nm", "float64", "N m", "largest applied torque of the last trial"),
    Column("joint_error_rms_last_rad", "float64", "rad", "RMS joint error of the last trial"),
    Column("pd_rms_mm", "float64", "mm", "RMS pen error of the PD-only trial of the same arm, task, hardware, "
           "sensors and seed"),
    Column("rms_per_trial_mm", "list<float64>", "mm", "RMS pen error of every finished trial"),
    Column("diverged", "bool", "", "the run was stopped (supervisor, non-finite values) or its learning frozen"),
    Column("diverged_reason", "string", "", "why (empty: it did not diverge)"),
    Column("wall_time_s", "float64", "s", "wall time of this arm-run: its own (serial runner), or its batch's "
           "divided by the arm-runs in it (batched runner), with its PD baseline when it made one"),
    Column("batch_arms", "int64", "", "arm-runs stepped together in this row's batch (1: the serial runner)"),
    Column("batch_wall_time_s", "float64", "s", "wall time of the whole batch this row ran in"),
)


def _option_type(values: Sequence[Any]) -> str:
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return "bool"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int64"
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float64"
    return "string"


def _type_of(type_text: str) -> str:
    t = type_text.replace(" ", "").replace("|None", "")
    return {"int": "int64", "float": "float64", "bool": "bool", "str": "string"}.get(t, "float64")


def _split_pairs(cols: list[Column]) -> list[Column]:
    out = []
    for c in cols:
        if c.name in PAIR_FIELDS:
            out += [dataclasses.replace(c, name=f"{c.name}_{j}", description=f"{c.description} ({j})")
                    for j in ("shoulder", "elbow")]
        else:
            out.append(c)
    return out


def table_columns(grid: Grid, extra: Sequence[Column] = ()) -> list[Column]:
    """Every column of a sweep's table: the run's resolved inputs, the metrics, then a runner's ``extra``."""
    from fel_mj.arm.supervisor import Supervisor

    cols = [Column("grid_index", "int64", "", "the arm-run's place in the grid (last axis fastest)")]
    cols += _RUN
    cols += [Column(k, _option_type(v), "", "a controller option of the grid")
             for k, v in grid.axes.items() if k.startswith("controller_options.")]
    cols += [Column(f"hardware.{f}", "int64" if f == "encoder_counts" else "float64", PROFILE_UNITS[f],
                    _HW_DESC[f]) for f in HARDWARE_FIELDS]
    sup = {f.name: str(f.type) for f in dataclasses.fields(Supervisor)}
    cols += [Column(f"supervisor.{f}", _type_of(sup[f]) if f != "action" else "string", _SUP_UNITS.get(f, ""),
                    f"the divergence supervisor's {f.replace('_', ' ')} (null: that check is off)")
             for f in SUPERVISOR_FIELDS]
    cols += [Column("mass_scale", "float64", "", "factor on every moving body's mass and inertia"),
             Column("damping_scale", "float64", "", "factor on every joint's damping"),
             Column("armature_scale", "float64", "", "factor on every joint's armature"),
             Column("tool_mass", "float64", "kg", "mass of the tool at the pen"),
             Column("character", "string", "", "the task's character"),
             Column("duration", "float64", "s", "the task's writing time"),
             Column("height", "float64", "m", "the character's cap height")]
    cols += METRIC_COLUMNS
    cols += extra
    return _split_pairs(cols)


def table_schema(grid: Grid, extra: Sequence[Column] = ()) -> pa.Schema:
    """The table's Arrow schema: every column with its unit and meaning; the grid in the metadata."""
    cols = table_columns(grid, extra)
    meta = {"fel_mj.grid": json.dumps(grid.canonical()), "fel_mj.grid_hash": grid.hash(),
            "fel_mj.columns": json.dumps({c.name: {"unit": c.unit, "description": c.description} for c in cols})}
    return pa.schema([c.field() for c in cols], metadata=meta)
