"""Studies of the learners on the hardware profiles (issue 9 targets); run by ``scripts/hardware_study.py``.

- :func:`profile_table`: PD and the learners on a profile, 10 trials of a task, as % of PD.
- :func:`drift_study`: the parameter norm over many trials with noise, with and without
  robust adaptation: how far |Theta| drifts between two trials.

Both return plain data (rows of dicts) and print nothing; the script prints them.
"""

from __future__ import annotations

import time
from typing import Any, Mapping, Sequence

import numpy as np

from fel_mj.arm.hardware import HardwareProfile, load_profile
from fel_mj.arm.learners import make_learner
from fel_mj.arm.loop import resolve_hardware, run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.arm.supervisor import Supervisor

__all__ = ["DESKTOP_LEARNERS", "profile_table", "drift_study"]

#: The learners of the desktop table: (label, registry name, options).
DESKTOP_LEARNERS: tuple[tuple[str, str, Mapping[str, Any]], ...] = (
    ("regressor FEL + Coulomb (v0 2 mrad/s)", "regressor-fel", {"coulomb": True, "friction_v0": 0.002}),
    ("regressor FEL (default, no Coulomb)", "regressor-fel", {}),
    ("nonlinear MIMO-FEL (default: Lagrangian basis, Coulomb + Stribeck friction)", "nl-mimo-fel", {}),
    ("nonlinear MIMO-FEL without dry friction", "nl-mimo-fel", {"friction_v0": None, "stribeck": []}),
    ("nonlinear MIMO-FEL, revolute basis (trig x motion)", "nl-mimo-fel", {"basis": "revolute"}),
    ("direct inverse modelling (identification, IV)", "direct-inverse", {}),
    ("linear MIMO-FEL (default)", "mimo-fel", {}),
)


def profile_table(reference, hardware="desktop", *, trials: int = 10, seed: int = 0,
                  learners: Sequence[tuple[str, str, Mapping[str, Any]]] = DESKTOP_LEARNERS,
                  return_duration: float = 1.0, model=None) -> list[dict[str, Any]]:
    """PD, then each learner, ``trials`` trials of ``reference`` on one hardware profile.

    The learners are told the profile's sensor delay (the feedback too). Every run uses
    the same seed.

    Returns
    -------
    list of dict
        Per row: ``label``, ``first_mm``, ``last_mm``, ``best_mm`` (RMS pen error), and
        ``last_pct_of_pd``, ``best_pct_of_pd``, ``wall_s``.
    """
    profile, _ = resolve_hardware(hardware, None)
    delay = 0.0 if profile is None else profile.delay_ms * 1e-3
    arm = ArmModel(model) if model is not None else ArmModel()
    t = time.perf_counter()
    pd = run_trials(arm, make_learner("pd", sensor_delay=delay), reference, trials=1, hardware=hardware,
                    rng=seed).trials[0].pen_error_rms_mm
    rows = [{"label": "PD alone", "first_mm": pd, "last_mm": pd, "best_mm": pd, "last_pct_of_pd": 100.0,
             "best_pct_of_pd": 100.0, "wall_s": time.perf_counter() - t}]
    for label, kind, options in learners:
        t = time.perf_counter()
        L = make_learner(kind, sensor_delay=delay, **dict(options))
        s = run_trials(arm, L, reference, trials=trials, hardware=hardware, rng=seed,
                       return_duration=return_duration)
        r = [m.pen_error_rms_mm for m in s.trials]
        rows.append({"label": label, "first_mm": r[0], "last_mm": r[-1], "best_mm": min(r),
                     "last_pct_of_pd": 100 * r[-1] / pd, "best_pct_of_pd": 100 * min(r) / pd,
                     "wall_s": time.perf_counter() - t})
    return rows


def drift_study(reference, hardware: HardwareProfile | str = "desktop", *, kind: str = "regressor-fel",
                options: Mapping[str, Any] | None = None, robust: Mapping[str, Any] | None = None,
                trials: int = 200, marks: tuple[int, int] = (100, 200), seed: int = 0,
                return_duration: float = 0.3) -> dict[str, Any]:
    """The learned parameter norm over ``trials`` trials: how much it drifts between two trials.

    Parameters
    ----------
    reference : Reference
    hardware : profile or name
        With its noise (give ``noise_std`` in the profile).
    kind, options, robust
        The learner, its options, and its robust adaptation (None: the plain law).
    marks : (int, int)
        The two trials (1-based) compared: drift = | |Theta(b)| - |Theta(a)| | / |Theta(a)|.

    Returns
    -------
    dict
        ``norms`` (per trial, end of trial), ``rms_mm`` (per trial), ``drift_pct`` (of the
        norm), ``window_std_pct`` (the trial-to-trial spread of the norm over trials a..b,
        std / mean), ``change_pct`` (|Theta(b) - Theta(a)| / |Theta(a)|, the vector change),
        ``wall_s``, and the settings.
    """
    profile = load_profile(hardware)
    a, b = marks
    if not (1 <= a < b <= trials):
        from fel_mj.errors import ConfigError
        raise ConfigError(f"marks must be two trials 1 <= a < b <= trials, got {marks!r}")
    L = make_learner(kind, sensor_delay=profile.delay_ms * 1e-3, robust=robust, **dict(options or {}))
    params: dict[int, np.ndarray] = {}

    class _Marks:
        def on_run_start(self, info): ...

        def on_segment(self, seg):
            if seg.phase == "write" and seg.index + 1 in (a, b):
                params[seg.index + 1] = np.concatenate([np.ravel(v) for v in seg.params.values()])

        def on_event(self, *args): ...

        def on_run_end(self, *args): ...

    from fel_mj.arm.types import RunInfo
    arm = ArmModel()
    info = RunInfo(run_dir="", task="drift", controller=L.name, config={}, model_xml_path=str(arm.xml_path),
                   joint_names=tuple(arm.joint_names), link_lengths=tuple(arm.link_lengths), dt=reference.dt,
                   seed=seed, version="", git_commit=None)
    t = time.perf_counter()
    s = run_trials(arm, L, reference, trials=trials, hardware=profile, rng=seed, return_duration=return_duration,
                   listeners=[_Marks()], info=info, supervisor=Supervisor())
    norms = np.array([m.param_norm for m in s.trials])
    rms = np.array([m.pen_error_rms_mm for m in s.trials])
    na, nb = norms[a - 1], norms[b - 1]
    return {"kind": kind, "options": dict(options or {}), "robust": robust, "hardware": profile.as_dict(),
            "trials": trials, "marks": marks, "seed": seed, "norms": norms.tolist(), "rms_mm": rms.tolist(),
            "norm_a": float(na), "norm_b": float(nb), "drift_pct": float(100 * abs(nb - na) / na),
            "window_std_pct": float(100 * np.std(norms[a - 1:b]) / np.mean(norms[a - 1:b])),
            "change_pct": float(100 * np.linalg.norm(params[b] - params[a]) / np.linalg.norm(params[a])),
            "wall_s": time.perf_counter() - t}
