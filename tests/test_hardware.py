"""Hardware profiles (issue 9 item 6): each stage does what its stated model says, seeded, and ideal is exact."""

import json
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from fel_mj.arm import ArmModel, character_reference, make_learner, run_trials
from fel_mj.arm.hardware import PRESETS, HardwareProfile, load_profile
from fel_mj.arm.loop import SensorOptions, resolve_hardware
from fel_mj.arm.supervisor import Supervisor
from fel_mj.arm.types import RunInfo
from fel_mj.errors import ConfigError

INFO = RunInfo(run_dir="", task="t", controller="c", config={}, model_xml_path="", joint_names=("a", "b"),
               link_lengths=(0.25, 0.22), dt=1e-3, seed=None, version="", git_commit=None)


class Keep:
    def __init__(self, arm=None):
        self.segs, self.events, self.arm, self.friction = [], [], arm, []

    def on_run_start(self, info): ...

    def on_segment(self, seg):
        self.segs.append(seg)
        if self.arm is not None:
            self.friction.append(self.arm.model.dof_frictionloss.copy())

    def on_event(self, t, level, msg):
        self.events.append((level, msg))

    def on_run_end(self, summary, error): ...


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def ref():
    return character_reference("8", duration=1.0)


def _run(arm, ref, hardware, *, kind="pd", trials=1, rng=0, sensors=None, **lkw):
    keep = Keep(arm)
    L = make_learner(kind, **lkw)
    run_trials(arm, L, ref, trials=trials, hardware=hardware, rng=rng, sensors=sensors, listeners=[keep],
               info=INFO, return_duration=0.3, supervisor=Supervisor.off())
    return keep


def _arrays(seg):
    return [seg.q, seg.qd, seg.tau, seg.tau_ff, seg.tau_fb, seg.e, seg.pen, seg.param_norm]


# ---------------------------------------------------------------- the ideal profile is the fast path
@pytest.mark.parametrize("ideal", ["ideal", HardwareProfile(), PRESETS["ideal"]])
def test_the_ideal_profile_is_bit_identical_to_no_profile(arm, ref, ideal):
    sens = SensorOptions(delay_ms=2.0, noise_std=1e-4)
    a = _run(arm, ref, None, kind="regressor-fel", trials=2, rng=5, sensors=sens, sensor_delay=0.002)
    b = _run(arm, ref, ideal, kind="regressor-fel", trials=2, rng=5, sensors=sens, sensor_delay=0.002)
    assert len(a.segs) == len(b.segs) == 3
    for sa, sb in zip(a.segs, b.segs):
        for x, y in zip(_arrays(sa), _arrays(sb)):
            np.testing.assert_array_equal(x, y)


def test_seeds_give_bit_identical_runs_and_other_seeds_differ(arm, ref):
    a = _run(arm, ref, "harsh", kind="mimo-fel", trials=2, rng=11, sensor_delay=0.004)
    b = _run(arm, ref, "harsh", kind="mimo-fel", trials=2, rng=11, sensor_delay=0.004)
    c = _run(arm, ref, "harsh", kind="mimo-fel", trials=2, rng=12, sensor_delay=0.004)
    for sa, sb in zip(a.segs, b.segs):
        for x, y in zip(_arrays(sa), _arrays(sb)):
            np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.segs[0].q, c.segs[0].q)


# ---------------------------------------------------------------- sensing
def test_the_encoder_really_quantizes(arm, ref):
    p = PRESETS["desktop"]
    c = 2 * math.pi / (4096 * 50)
    assert p.counts_per_joint_rev == 204_800 and p.count_rad == pytest.approx(c, rel=1e-15)
    q = _run(arm, ref, p).segs[0].q
    counts = q / c
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)   # a multiple of the count
    assert len(np.unique(np.round(counts[:, 0]))) > 100                      # and it moves


def test_the_velocity_estimate_is_its_stated_filter(arm, ref):
    # v(k) = v(k-1) + a ((q_m(k) - q_m(k-1)) / dt - v(k-1)), a = 1 - exp(-2 pi f_c dt), from rest
    p = HardwareProfile(encoder_counts=4096, gear_ratio=50.0, velocity_filter_hz=80.0)
    seg = _run(arm, ref, p).segs[0]
    dt = ref.dt
    a = 1 - math.exp(-2 * math.pi * 80.0 * dt)
    q = seg.q
    raw = np.diff(np.vstack([q[:1], q]), axis=0) / dt          # the arm starts at rest on the first sample
    v = lfilter([a], [1.0, -(1.0 - a)], raw, axis=0)
    np.testing.assert_allclose(seg.qd, v, rtol=0, atol=1e-9)
    assert not np.allclose(seg.qd, raw, atol=1e-3)              # it is filtered, not the raw difference


def test_the_sensor_delay_shifts_the_measurement(arm, ref):
    exact = _run(arm, ref, HardwareProfile(kt_error=(1e-12, 0.0))).segs[0]  # the per-step path, no delay
    delayed = _run(arm, ref, HardwareProfile(kt_error=(1e-12, 0.0), delay_ms=3.0)).segs[0]
    fast = _run(arm, ref, None).segs[0]
    np.testing.assert_allclose(exact.q, fast.q, rtol=0, atol=1e-9)       # the per-step path at its ideal
    pen_q = delayed.pen  # true pen positions; the measured angles lag them by 3 steps
    from fel_mj.arm.kinematics import forward
    np.testing.assert_allclose(forward(delayed.q[3:], arm.link_lengths), pen_q[:-3], rtol=0, atol=1e-12)


def test_dropped_cycles_hold_the_measurement_and_the_command(arm, ref):
    p = HardwareProfile(drop_rate=0.2)
    seg = _run(arm, ref, p, rng=4).segs[0]
    held = np.all(seg.q[1:] == seg.q[:-1], axis=1)
    moving = np.all(np.abs(np.diff(seg.pen, axis=0)) > 0, axis=1)
    frac = held[moving].mean()
    assert 0.15 < frac < 0.25                                                  # about drop_rate
    np.testing.assert_array_equal(seg.tau[1:][held & moving], seg.tau[:-1][held & moving])  # the drive holds
    assert not np.array_equal(seg.tau[1:][~held], seg.tau[:-1][~held])


# ---------------------------------------------------------------- driving
def _command(seg, arm):
    return np.clip(seg.tau_ff + seg.tau_fb, -arm.torque_limits, arm.torque_limits)


def test_torque_constant_error_scales_the_torque(arm, ref):
    seg = _run(arm, ref, HardwareProfile(kt_error=(0.1, -0.05))).segs[0]
    expect = np.clip(_command(seg, arm) * [1.1, 0.95], -arm.torque_limits, arm.torque_limits)
    np.testing.assert_allclose(seg.tau, expect, rtol=1e-12, atol=1e-15)


def test_torque_ripple_is_position_dependent(arm, ref):
    p = HardwareProfile(ripple=0.05, ripple_cycles=6.0, gear_ratio=50.0)
    seg = _run(arm, ref, p).segs[0]          # no encoder, no delay: the measured angle is the true one
    expect = _command(seg, arm) * (1 + 0.05 * np.sin(300.0 * seg.q))
    np.testing.assert_allclose(seg.tau, expect, rtol=1e-12, atol=1e-15)


def test_the_current_loop_is_a_first_order_lag(arm, ref):
    tau_i = 0.5e-3
    seg = _run(arm, ref, HardwareProfile(current_tau_ms=0.5)).segs[0]
    u = _command(seg, arm)
    e = math.exp(-ref.dt / tau_i)
    g = tau_i / ref.dt * (1 - e)
    i = np.zeros(2)
    expect = np.empty_like(u)
    for k in range(len(u)):          # i' = (u - i) / tau_i, exact over the step; the step's mean is applied
        expect[k] = u[k] + (i - u[k]) * g
        i = u[k] + (i - u[k]) * e
    np.testing.assert_allclose(seg.tau, expect, rtol=1e-12, atol=1e-15)


def test_jitter_applies_a_mix_of_the_old_and_the_new_command(arm, ref):
    seg = _run(arm, ref, HardwareProfile(jitter_ms=0.3), rng=2).segs[0]
    u = _command(seg, arm)
    lo = np.minimum(u[1:], u[:-1]) - 1e-15
    hi = np.maximum(u[1:], u[:-1]) + 1e-15
    assert np.all((seg.tau[1:] >= lo) & (seg.tau[1:] <= hi))
    assert np.mean(np.abs(seg.tau - u)) > 1e-4


def test_friction_is_set_on_the_model_for_the_run_and_restored(arm, ref):
    before = arm.model.dof_frictionloss.copy()
    p = HardwareProfile(coulomb_nm=(0.05, 0.03))
    assert not p.needs_step_path                                  # constant friction: the fast path
    keep = _run(arm, ref, p)
    np.testing.assert_allclose(keep.friction[0], [0.05, 0.03])
    np.testing.assert_array_equal(arm.model.dof_frictionloss, before)
    ideal = _run(arm, ref, None)
    assert keep.segs[0].metrics.pen_error_rms_mm > 1.005 * ideal.segs[0].metrics.pen_error_rms_mm  # friction costs PD
    # stiction: the Stribeck curve on the per-step path, breakaway at rest
    keep = _run(arm, ref, HardwareProfile(coulomb_nm=(0.05, 0.03), breakaway_nm=(0.08, 0.05)))
    np.testing.assert_array_equal(arm.model.dof_frictionloss, before)
    assert keep.segs[0].metrics.pen_error_rms_mm != _run(arm, ref, p).segs[0].metrics.pen_error_rms_mm


def test_the_desktop_arm_learns(arm):
    # The regressor FEL (with its Coulomb terms) on the desktop profile: far better than PD in 3 trials.
    ref = character_reference("8")
    p = PRESETS["desktop"]
    pd = _run(arm, ref, p).segs[0].metrics.pen_error_rms_mm
    keep = _run(arm, ref, p, kind="regressor-fel", trials=3, sensor_delay=0.002, coulomb=True, friction_v0=0.002)
    last = [s for s in keep.segs if s.phase == "write"][-1].metrics.pen_error_rms_mm
    assert last < 0.15 * pd


# ---------------------------------------------------------------- the profile as a value
def test_as_dict_is_json_and_round_trips():
    for p in PRESETS.values():
        d = json.loads(json.dumps(p.as_dict()))
        assert HardwareProfile.from_dict(d) == p
    assert PRESETS["desktop"].as_dict()["counts_per_joint_rev"] == 204_800


def test_a_toml_file_with_a_base_and_overrides(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text('base = "desktop"\ndelay_ms = 3.0\ncoulomb_nm = [0.05, 0.04]\nbreakaway_nm = [0.06, 0.05]\n')
    p = load_profile(f)
    assert p.name == "rig" and p.delay_ms == 3.0 and p.coulomb_nm == (0.05, 0.04)
    assert p.encoder_counts == 4096 and p.gear_ratio == 50.0
    g = tmp_path / "table.toml"
    g.write_text('[hardware]\nname = "mine"\nencoder_counts = 1024\nvelocity_filter_hz = 200\n')
    assert load_profile(str(g)).encoder_counts == 1024


@pytest.mark.parametrize("text, match", [
    ("delay = 2\n", "unknown option delay \\(accepted: base, name, encoder_counts"),
    ("delay_ms = -2\n", "hardware delay_ms must be a finite number >= 0 and <= 60000 \\[ms\\], got -2"),
    ("encoder_counts = 4096\n", "velocity_filter_hz is needed with an encoder"),
    ('base = "best"\n', "base must be one of ideal, desktop, harsh"),
    ("coulomb_nm = [0.1, 0.1, 0.1]\n", "coulomb_nm must be one number or two"),
    ("coulomb_nm = 0.1\nbreakaway_nm = 0.05\n", "breakaway_nm must be >= coulomb_nm"),
    ("drop_rate = 0.7\n", "drop_rate must be a finite number >= 0 and < 0.5"),
    ("kt_error = -1.0\n", "kt_error must be a finite number"),
    ("ripple = true\n", "ripple must be a finite number"),
    ("delay_ms = [\n", "not valid TOML"),
])
def test_bad_toml_is_a_one_line_error(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_profile(f)
    assert "\n" not in str(info.value)


def test_unknown_names_and_missing_files(tmp_path):
    with pytest.raises(ConfigError, match="hardware must be one of ideal, desktop, harsh or a .toml file"):
        load_profile("laptop")
    with pytest.raises(ConfigError, match="hardware profile file not found"):
        load_profile(tmp_path / "none.toml")


def test_jitter_must_stay_below_the_control_period(arm, ref):
    with pytest.raises(ConfigError, match="jitter_ms must be below the 1 ms control period"):
        _run(arm, ref, HardwareProfile(jitter_ms=1.0))


def test_delay_and_noise_are_given_in_one_place():
    with pytest.raises(ConfigError, match="give the sensor delay and noise in one place"):
        resolve_hardware("desktop", SensorOptions(delay_ms=5.0))
    p, s = resolve_hardware(HardwareProfile(jitter_ms=0.1), SensorOptions(delay_ms=2.0, noise_std=1e-4))
    assert (p.delay_ms, p.noise_std) == (2.0, 1e-4) and s.delay_ms == 2.0
    p, s = resolve_hardware("desktop", None)
    assert s.delay_ms == 2.0 and p is PRESETS["desktop"]
    p, s = resolve_hardware("desktop", SensorOptions(delay_ms=2.0))   # the same delay twice is fine
    assert p.delay_ms == 2.0
    with pytest.raises(ConfigError, match="estimates the velocity"):
        resolve_hardware("desktop", SensorOptions(delay_ms=2.0, noise_std_qd=0.1))
    assert resolve_hardware("ideal", None)[0] is None
