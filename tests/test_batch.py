"""The batched engine: N arms in one mujoco.batch.Batch equal N single-arm runs, and one diverging arm
does not stop the others."""

import numpy as np
import pytest

from fel_mj.arm.api import RunConfig, build_feedback, build_learner, character_task
from fel_mj.arm.batch import run_batch
from fel_mj.arm.learners import Learner
from fel_mj.arm.loop import SensorOptions, run_trials
from fel_mj.arm.model import HEAVY_MODEL, ArmModel


@pytest.fixture(scope="module")
def ref():
    return character_task("1", duration=1.0)


def _single(cfg, ref, arm=None):
    arm = arm or ArmModel(cfg.model) if cfg.model else (arm or ArmModel())
    learner = build_learner(cfg, arm)
    s = run_trials(arm, learner, ref, trials=cfg.trials, feedback=build_feedback(cfg),
                   sensors=SensorOptions(delay_ms=cfg.delay_ms, noise_std=cfg.noise_std), rng=cfg.seed,
                   return_duration=cfg.return_duration)
    return s


CONFIGS = [
    RunConfig(controller="mimo-fel", trials=3, return_duration=0.3),
    RunConfig(controller="mimo-fel", trials=3, return_duration=0.3, alpha=7.0),
    RunConfig(controller="mimo-fel", trials=3, return_duration=0.3, delay_ms=4.0),
    RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, noise_std=1e-4, seed=5),
    RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, kp=(14.0, 3.0), kd=(1.5, 0.3)),
    RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, delay_ms=3.0, delay_compensation=False),
    RunConfig(controller="pd", trials=3, return_duration=0.3),
    RunConfig(controller="oracle", trials=3, return_duration=0.3, model=str(HEAVY_MODEL)),
]


def test_a_batch_equals_single_arm_runs(ref):
    """Per-trial metrics and final parameters equal to 1e-9 relative, arm by arm, in mixed groups."""
    models = [ArmModel(c.model) if c.model else ArmModel() for c in CONFIGS]
    batch = run_batch(ref, CONFIGS, models=models, nthread=2)
    assert len(batch) == len(CONFIGS)
    for cfg, arm, res in zip(CONFIGS, models, batch):
        single = _single(cfg, ref, ArmModel(cfg.model) if cfg.model else ArmModel())
        assert not res.diverged, res.reason
        assert len(res.trials) == cfg.trials
        for a, b in zip(res.trials, single.trials):
            for k, v in b.as_dict().items():
                assert a.as_dict()[k] == pytest.approx(v, rel=1e-9, abs=1e-12), (cfg.controller, k)
        for k, v in single.params.items():
            np.testing.assert_allclose(res.params[k], v, rtol=1e-9, atol=1e-14)
    # the learners did learn (the comparison is not of zeros)
    assert batch[4].trials[-1].pen_error_rms_mm < 0.5 * batch[4].trials[0].pen_error_rms_mm
    assert batch[3].params["theta"].any() and np.abs(batch[0].params["Theta"]).max() > 0


def test_the_u0_hat_filter_variant_batched_equals_single(ref):
    """MIMO-FEL as printed (001 eqs. (4), (6), (7): the u0-hat filter state per arm), two alphas."""
    cfgs = [RunConfig(controller="mimo-fel", trials=2, alpha=a, controller_options={"variant": "001"})
            for a in (20.0, 40.0)]
    res = run_batch(ref, cfgs)
    for cfg, r in zip(cfgs, res):
        s = _single(cfg, ref)
        assert [m.pen_error_rms_mm for m in r.trials] == pytest.approx([m.pen_error_rms_mm for m in s.trials],
                                                                       rel=1e-9)
        np.testing.assert_allclose(r.params["Theta"], s.params["Theta"], rtol=1e-9, atol=1e-14)


def test_model_variants_run_as_per_simulation_models(ref):
    heavy = RunConfig(controller="pd", trials=1, model=str(HEAVY_MODEL))
    light = RunConfig(controller="pd", trials=1)
    a, b = run_batch(ref, [light, heavy])
    assert a.trials[0].pen_error_rms_mm != pytest.approx(b.trials[0].pen_error_rms_mm, rel=1e-3)
    assert b.trials[0].pen_error_rms_mm == pytest.approx(_single(heavy, ref).trials[0].pen_error_rms_mm, rel=1e-9)


class _BlowsUp(Learner):
    """A feedforward that becomes non-finite after 300 steps of its second trial."""

    name = "test-blows-up"
    learns = False
    online = False

    def prepare(self, reference, *, learn):
        self._seg = getattr(self, "_seg", -1) + 1
        return super().prepare(reference, learn=learn)

    def u_ff(self, k):
        return np.full((self.n_arms, 2), np.inf if (self._seg == 2 and k > 300) else 0.0)


def test_one_diverging_arm_is_stopped_and_reported(ref):
    good = RunConfig(controller="regressor-fel", trials=3, return_duration=0.3)
    bad = RunConfig(controller=_BlowsUp, trials=3, return_duration=0.3)
    res = run_batch(ref, [good, bad, good])
    assert res[1].diverged and "non-finite torque in the write segment at step 301" in res[1].reason
    assert res[1].diverged_trial == 1 and len(res[1].trials) == 1
    for r in (res[0], res[2]):
        assert not r.diverged and len(r.trials) == 3
    assert res[0].trials[-1].pen_error_rms_mm == pytest.approx(_single(good, ref).trials[-1].pen_error_rms_mm,
                                                               rel=1e-9)


def test_the_supervisor_stops_an_arm_that_diverges_without_going_non_finite(ref):
    """alpha = 1e4: the torques saturate but stay finite; the supervisor's thresholds stop that arm only."""
    good = RunConfig(controller="regressor-fel", trials=3, return_duration=0.3)
    wild = RunConfig(controller="regressor-fel", trials=3, return_duration=0.3, alpha=1e4)
    res = run_batch(ref, [good, wild])
    assert res[1].diverged and ("torque limit" in res[1].reason or "pen error" in res[1].reason), res[1].reason
    assert not res[0].diverged and len(res[0].trials) == 3


def test_bad_batches_are_refused(ref):
    from fel_mj.errors import ConfigError

    with pytest.raises(ConfigError, match="at least one arm"):
        run_batch(ref, [])
    with pytest.raises(ConfigError, match="same return_duration"):
        run_batch(ref, [RunConfig(return_duration=0.3), RunConfig(return_duration=0.5)])


class _AngleIlc(Learner):
    """A trial-wise learner that learns from the measured angles it is handed at the trial's end."""

    name = "test-angle-ilc"
    online = False

    def prepare(self, reference, *, learn):  # one sequence per task (the return path has its own)
        self._plans = getattr(self, "_plans", {})
        self._u = self._plans.setdefault(reference.name, np.zeros((reference.n_steps, self.n_arms, 2)))
        return super().prepare(reference, learn=learn)

    def static_plan(self):
        return self._u

    def u_ff(self, k):
        return self._u[k]

    def end_trial(self, s):
        self._u += 2.0 * (s.target_q[:, None, :] - s.q) + 0.2 * (s.target_qd[:, None, :] - s.qd)


@pytest.mark.parametrize("extra", [{}, {"noise_std": 1e-4, "seed": 3}, {"delay_ms": 3.0}],
                         ids=["plain", "noise", "delay"])
def test_a_trial_wise_learner_gets_the_measured_state(ref, extra):
    """end_trial's q, qd in a batch are what the single loop hands it (with and without noise or delay)."""
    cfg = RunConfig(controller=_AngleIlc, trials=3, return_duration=0.3, **extra)
    res = run_batch(ref, [cfg, RunConfig(controller="mimo-fel", trials=3, return_duration=0.3), cfg])
    single = _single(cfg, ref)
    assert single.trials[-1].pen_error_rms_mm < 0.95 * single.trials[0].pen_error_rms_mm  # it learns
    for r in (res[0], res[2]):
        assert not r.diverged, r.reason
        for a, b in zip(r.trials, single.trials):
            assert a.pen_error_rms_mm == pytest.approx(b.pen_error_rms_mm, rel=1e-9)
