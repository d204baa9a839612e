"""One engine (issue 15 item 1): a batch of arms on any hardware profile equals the single-arm runs of it.

The single run on a profile with per-step stages is the engine with one arm; the ideal single arm is the
float fast path. Either way a batch of N arms, each with its own profile, model, learner and seeded draws,
gives every arm's single run to 1e-9 relative: per-trial metrics and final parameters.
"""

import pathlib

import numpy as np
import pytest

from fel_mj.arm.api import RunConfig, build_feedback, build_learner, character_task, hardware_profile, supervisor_of
from fel_mj.arm.batch import run_batch
from fel_mj.arm.hardware import PRESETS, HardwareProfile
from fel_mj.arm.loop import run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.arm.sensors import SensorOptions
from fel_mj.arm.variants import variant_arm, ModelVariant
from fel_mj.arm.model import DEFAULT_MODEL

EXAMPLE = str(pathlib.Path(__file__).resolve().parents[1] / "examples" / "my_learner.py")


@pytest.fixture(scope="module")
def ref():
    return character_task("2", duration=1.0)


def _single(cfg, ref, arm=None):
    arm = arm or ArmModel(cfg.model or DEFAULT_MODEL)
    s = run_trials(arm, build_learner(cfg, arm), ref, trials=cfg.trials, feedback=build_feedback(cfg),
                   sensors=SensorOptions(delay_ms=cfg.delay_ms, noise_std=cfg.noise_std), rng=cfg.seed,
                   return_duration=cfg.return_duration, hardware=hardware_profile(cfg), supervisor=supervisor_of(cfg))
    return s


def _same(batch, single):
    assert not batch.diverged, batch.reason
    assert len(batch.trials) == len(single.trials)
    for a, b in zip(batch.trials, single.trials):
        for k, v in b.as_dict().items():
            assert a.as_dict()[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    for k, v in single.params.items():
        np.testing.assert_allclose(batch.params[k], v, rtol=1e-9, atol=1e-14)


LEARNERS = ["mimo-fel", "regressor-fel", "nl-mimo-fel", "ilc", f"{EXAMPLE}:MyIlc"]


@pytest.mark.parametrize("hardware", ["desktop", "harsh"])
def test_a_batch_on_a_profile_equals_the_single_runs(ref, hardware):
    """Two profiles, every kind of learner (online, trial-wise, a user's own), each arm its own seed."""
    cfgs = [RunConfig(controller=c, trials=3, return_duration=0.3, hardware=hardware, seed=7 + i)
            for i, c in enumerate(LEARNERS)]
    batch = run_batch(ref, cfgs, nthread=2)
    for cfg, res in zip(cfgs, batch):
        _same(res, _single(cfg, ref))
    # the learners learned (the comparison is not of zeros), on draws of their own
    assert batch[1].trials[-1].pen_error_rms_mm < batch[1].trials[0].pen_error_rms_mm
    assert len({r.trials[0].pen_error_rms_mm for r in batch[:3]}) == 3


def test_arms_of_one_batch_on_profiles_of_their_own(ref):
    """Per arm: another encoder, friction with and without stiction, a current loop, lost frames, a tool,
    noise on the ideal arm (the fast path on its own); one learner group across the profiles."""
    desk = PRESETS["desktop"]
    profiles = [desk, desk.replace(encoder_counts=512, name="coarse"), HardwareProfile(coulomb_nm=(0.04, 0.02)),
                HardwareProfile(coulomb_nm=(0.04, 0.02), breakaway_nm=(0.06, 0.03)),
                HardwareProfile(current_tau_ms=1.0, jitter_ms=0.3, drop_rate=0.05), None]
    cfgs = [RunConfig(controller="regressor-fel", trials=2, return_duration=0.3, hardware=p, seed=3,
                      noise_std=1e-4 if p is None else 0.0) for p in profiles]
    tool = ModelVariant(tool_mass=0.1)
    models = [variant_arm(DEFAULT_MODEL, tool if i % 2 else None) for i in range(len(cfgs))]
    # a tool adds a body: one layout per batch
    for sel in (slice(0, None, 2), slice(1, None, 2)):
        res = run_batch(ref, cfgs[sel], models=models[sel], nthread=2)
        for cfg, arm, r in zip(cfgs[sel], models[sel], res):
            _same(r, _single(cfg, ref, variant_arm(DEFAULT_MODEL, tool if arm.model.nbody > 3 else None)))


def test_learning_masked_per_arm_equals_single_runs(ref):
    """Steps that must not teach an arm (a lost frame, a motor at its limit under freeze_on_saturation)
    keep that arm's parameters while the others of its group learn."""
    robust = {"robust": {"freeze_on_saturation": True, "sigma": 0.05}}
    off = {"pen_error_mm": None, "saturation_fraction": None, "rms_growth": None, "nonfinite": False}
    # one alpha for the group (a per-arm alpha scales the law's step in another order: last bits), at which
    # 0.4 % of the steps reach a motor's limit (measured on this task); each arm its own lost frames
    cfgs = [RunConfig(controller="mimo-fel", trials=2, return_duration=0.3, alpha=100.0, seed=s,
                      controller_options=robust, hardware=HardwareProfile(drop_rate=0.02), supervisor=off)
            for s in (1, 2, 3)]
    batch = run_batch(ref, cfgs, nthread=2)
    for cfg, res in zip(cfgs, batch):
        _same(res, _single(cfg, ref))


def test_a_frozen_arm_of_a_batch_equals_the_frozen_single_run(ref):
    """The supervisor's freeze, per arm: back to its last good parameters, on frozen, as the single run."""
    from fel_mj.errors import DivergedError

    sup = {"action": "freeze", "saturation_fraction": 0.3}
    wild = RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, alpha=1e4, supervisor=sup)
    calm = RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, supervisor=sup)
    res = run_batch(ref, [calm, wild], nthread=2)
    _same(res[0], _single(calm, ref))
    assert res[1].diverged and res[1].frozen and "torque limit" in res[1].reason
    with pytest.raises(DivergedError) as info:
        _single(wild, ref)
    single = info.value.summary
    assert len(res[1].trials) == len(single.trials) == 3
    for a, b in zip(res[1].trials, single.trials):
        assert a.pen_error_rms_mm == pytest.approx(b.pen_error_rms_mm, rel=1e-9)
    np.testing.assert_allclose(res[1].params["theta"], single.params["theta"], rtol=1e-9, atol=1e-14)


def test_the_ideal_fast_path_and_the_engine_agree(ref):
    """A profile with a stage of no effect (k_t error 1e-15) takes the engine; without, the fast path.
    (Without noise: an arm on a profile draws six numbers a step, the ideal arm four.)"""
    plain = RunConfig(controller="mimo-fel", trials=2, return_duration=0.3, delay_ms=3.0)
    engine = RunConfig(controller="mimo-fel", trials=2, return_duration=0.3, delay_ms=3.0,
                       hardware=HardwareProfile(kt_error=(1e-15, 0.0), delay_ms=3.0))
    assert hardware_profile(engine).needs_step_path and hardware_profile(plain) is None
    a, b = _single(plain, ref), _single(engine, ref)
    for x, y in zip(a.trials, b.trials):
        assert x.pen_error_rms_mm == pytest.approx(y.pen_error_rms_mm, rel=1e-9)
