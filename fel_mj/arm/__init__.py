"""The MuJoCo two-link arm: model, kinematics, references, controllers, trial loop.

This subpackage never imports mcap or rerun. The public API, re-exported here:

- the arm (:mod:`~fel_mj.arm.model`, :mod:`~fel_mj.arm.kinematics`) and its tasks
  (:mod:`~fel_mj.arm.references`);
- the fixed feedback (:mod:`~fel_mj.arm.feedback`) and the feedforward learners
  (:mod:`~fel_mj.arm.learners`): pd, mimo-fel, regressor-fel, oracle, and any registered one;
- the trial loop (:mod:`~fel_mj.arm.loop`), its hardware profiles (:mod:`~fel_mj.arm.hardware`)
  and divergence supervisor (:mod:`~fel_mj.arm.supervisor`), metrics, parameter files;
- the high-level runs (:mod:`~fel_mj.arm.api`): :func:`write_character`,
  :func:`draw_ellipse`, :class:`RunConfig`.
"""

import importlib

# The public names, each imported from its module on first use (PEP 562): importing one part of the
# arm (fel_mj.arm.identify, fel_mj.arm.types, ...) does not pay for all of it (the learners, the
# references with scipy.interpolate/ndimage, ...: ~0.5 s).
_EXPORTS = {
    "fel_mj.arm.api": ("RunConfig", "RunResult", "ProgressBar", "compare_controllers", "draw_ellipse",
                       "format_table", "run_task", "write_character"),
    "fel_mj.arm.feedback": ("DEFAULT_KD", "DEFAULT_KP", "PDFeedback", "spr_margins"),
    "fel_mj.arm.learners": ("Learner", "MimoFel", "NoFeedforward", "OracleFeedforward", "Prefilter", "RegressorFel",
                            "learner_class", "learner_names", "make_learner", "register_learner",
                            "two_link_regressor"),
    "fel_mj.arm.hardware": ("HardwareProfile", "load_profile"),
    "fel_mj.arm.kinematics": ("forward", "inverse", "jacobian"),
    "fel_mj.arm.loop": ("SensorOptions", "run_trials"),
    "fel_mj.arm.metrics": ("trial_metrics",),
    "fel_mj.arm.model": ("DEFAULT_MODEL", "HEAVY_MODEL", "ArmModel"),
    "fel_mj.arm.params": ("load_into", "read_params", "save_params"),
    "fel_mj.arm.supervisor": ("Supervisor",),
    "fel_mj.arm.references": ("character_reference", "ellipse_reference", "supported_characters",
                              "transfer_reference"),
    "fel_mj.arm.types": ("Reference", "RunInfo", "RunListener", "RunSummary", "TrialData", "TrialMetrics"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'fel_mj.arm' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "ArmModel", "DEFAULT_MODEL", "HEAVY_MODEL",
    "forward", "inverse", "jacobian",
    "character_reference", "ellipse_reference", "transfer_reference", "supported_characters",
    "PDFeedback", "DEFAULT_KP", "DEFAULT_KD", "spr_margins",
    "Learner", "NoFeedforward", "MimoFel", "RegressorFel", "OracleFeedforward", "Prefilter",
    "make_learner", "learner_class", "learner_names", "register_learner", "two_link_regressor",
    "SensorOptions", "run_trials", "HardwareProfile", "load_profile", "Supervisor", "trial_metrics", "save_params", "read_params", "load_into",
    "RunConfig", "RunResult", "ProgressBar", "write_character", "draw_ellipse", "run_task",
    "compare_controllers", "format_table",
    "Reference", "RunInfo", "RunListener", "RunSummary", "TrialData", "TrialMetrics",
]
