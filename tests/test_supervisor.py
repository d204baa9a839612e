"""The divergence supervisor (issue 9 item 4): trips, partial trials logged, last good parameters kept."""

import numpy as np
import pytest

from fel_mj.arm import ArmModel, character_reference, make_learner, run_trials
from fel_mj.arm.learners.base import Learner
from fel_mj.arm.loop import SensorOptions
from fel_mj.arm.supervisor import ROW, Supervisor
from fel_mj.arm.types import RunInfo, TrialMetrics
from fel_mj.errors import ConfigError, DivergedError, PhysicsError

INFO = RunInfo(run_dir="", task="t", controller="c", config={}, model_xml_path="", joint_names=("a", "b"),
               link_lengths=(0.25, 0.22), dt=1e-3, seed=None, version="", git_commit=None)


class Keep:
    def __init__(self):
        self.segs, self.events, self.end = [], [], None

    def on_run_start(self, info): ...

    def on_segment(self, seg):
        self.segs.append(seg)

    def on_event(self, t, level, msg):
        self.events.append((level, msg))

    def on_run_end(self, summary, error):
        self.end = (summary, error)


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def ref():
    return character_reference("8")


def _errors(keep):
    return [m for level, m in keep.events if level == "error"]


@pytest.mark.parametrize("kind", ["mimo-fel", "regressor-fel"])
def test_alpha_1e4_trips_and_the_partial_trial_reaches_the_listener(arm, ref, kind):
    keep = Keep()
    L = make_learner(kind, alpha=1e4)
    with pytest.raises(DivergedError) as info:
        run_trials(arm, L, ref, trials=3, listeners=[keep], info=INFO)
    err = info.value
    assert isinstance(err, PhysicsError) and err.status == "diverged" and err.trial == 0
    seg = keep.segs[-1]
    assert seg.phase == "write" and 0 < seg.n_steps < ref.n_steps          # truncated, but logged
    assert seg.metrics is not None and seg.t.shape == seg.q.shape[:1] == seg.pen_ref.shape[:1]
    assert any("supervisor: diverged" in m and err.reason in m for m in _errors(keep))
    assert keep.end == (None, err)
    np.testing.assert_array_equal(L.param_norm(), 0.0)                   # the start's parameters are back


def test_a_50_ms_delay_trips_and_the_last_good_parameters_are_restored(arm, ref):
    keep = Keep()
    L = make_learner("mimo-fel", sensor_delay=0.05)
    with pytest.raises(DivergedError) as info:
        run_trials(arm, L, ref, trials=4, listeners=[keep], info=INFO, sensors=SensorOptions(delay_ms=50.0))
    assert info.value.trial == 1 and "pen error above 50 mm for 100 ms" in info.value.reason
    writes = [s for s in keep.segs if s.phase == "write"]
    assert len(writes) == 2 and writes[1].n_steps < ref.n_steps
    good = writes[0].params["Theta"]                                      # after trial 0 (and its return)
    assert not np.array_equal(writes[1].params["Theta"], good)            # trial 1 moved away ...
    np.testing.assert_array_equal(L.arm_params()["Theta"], good)         # ... and is undone
    assert "the parameters of the end of trial 1 restored" in _errors(keep)[-1]  # trials from 1 in messages


def test_freeze_goes_on_frozen_and_ends_diverged_with_every_trial(arm, ref):
    keep = Keep()
    L = make_learner("mimo-fel", sensor_delay=0.05)
    with pytest.raises(DivergedError) as info:
        run_trials(arm, L, ref, trials=4, listeners=[keep], info=INFO, sensors=SensorOptions(delay_ms=50.0),
                   supervisor=Supervisor(action="freeze", saturation_fraction=None, pen_error_mm=200.0))
    writes = [s for s in keep.segs if s.phase == "write"]
    summary = info.value.summary
    if summary is None:   # a second trip while frozen stops the run: also a stated outcome
        assert "the run stops" in _errors(keep)[-1]
        pytest.skip("the frozen arm tripped again")
    assert len(summary.trials) == len(writes) == 4
    assert any("learning frozen" in m for m in _errors(keep))
    frozen = writes[info.value.trial + 1:]
    for s in frozen:                                                      # nothing learned after the trip
        np.testing.assert_array_equal(s.params["Theta"], L.arm_params()["Theta"])


def test_freeze_restores_at_once_and_learns_no_more(arm, ref):
    keep = Keep()
    L = make_learner("regressor-fel", alpha=1e4)
    with pytest.raises(DivergedError) as info:
        run_trials(arm, L, ref, trials=2, listeners=[keep], info=INFO,
                   supervisor=Supervisor(action="freeze", saturation_fraction=0.1))
    np.testing.assert_array_equal(L.param_norm(), 0.0)
    assert "learning frozen, the parameters of the start of the run restored" in _errors(keep)[0]
    assert info.value.trial == 0


class NanAfter(Learner):
    """A feedforward that turns NaN at step 700 of its first segment (a blown-up learner)."""

    name = "nan-after-700"
    learns = False
    online = False

    def prepare(self, reference, *, learn):
        self._ff = np.zeros((1, 2))
        return super().prepare(reference, learn=learn)

    def u_ff(self, k):
        self._ff[:] = np.nan if k >= 700 else 0.0
        return self._ff


def test_non_finite_values_trip_and_the_data_before_them_is_logged(arm, ref):
    keep = Keep()
    with pytest.raises(DivergedError, match="non-finite physics: non-finite torque") as info:
        run_trials(arm, NanAfter(), ref, trials=2, listeners=[keep], info=INFO)
    assert keep.segs[-1].n_steps == 700 and np.all(np.isfinite(keep.segs[-1].tau))
    assert info.value.t == pytest.approx(0.7)
    # with the supervisor off: the PhysicsError of before, nothing of the trial logged
    keep = Keep()
    with pytest.raises(PhysicsError) as info:
        run_trials(arm, NanAfter(), ref, trials=1, listeners=[keep], info=INFO, supervisor=Supervisor.off())
    assert not isinstance(info.value, DivergedError) and keep.segs == []


def test_a_good_run_does_not_trip(arm, ref):
    keep = Keep()
    s = run_trials(arm, make_learner("regressor-fel"), ref, trials=2, listeners=[keep], info=INFO)
    assert len(s.trials) == 2 and _errors(keep) == []
    assert [x.n_steps for x in keep.segs] == [ref.n_steps, 1001, ref.n_steps]


# ---------------------------------------------------------------- the checks, one by one
def _rows(pen_error_m, n, tau=0.0):
    """Flat loop rows of n steps whose true angles put the pen pen_error_m from a reference at q = (0, 0)."""
    rows = np.zeros((n, ROW))
    # q2 = 0, q1 = phi: the pen is at 0.47 (cos phi, sin phi); chord 2 r sin(phi / 2) = error
    rows[:, 4] = 2 * np.arcsin(np.asarray(pen_error_m) / (2 * 0.47))
    rows[:, 12] = tau
    return rows.ravel().tolist()


class _Ref:
    def __init__(self, n):
        self.pen = np.tile([0.47, 0.0], (n, 1))
        self.n_steps = n


def test_pen_error_must_last_pen_error_ms_even_across_two_checks():
    sup = Supervisor(pen_error_mm=10.0, pen_error_ms=100.0, saturation_fraction=None, check_ms=60.0)
    err = np.zeros(300)
    err[30:129] = 0.02      # 99 ms above 10 mm: no trip
    err[200:300] = 0.02     # 100 ms: a trip, seen at the check after it
    w = sup.watch(1e-3, (3.0, 1.5), (0.25, 0.22))
    w.begin(_Ref(300), index=0, phase="write", t0=0.0)
    rows = _rows(err, 300)
    trips = [(k, w.check(rows, k)) for k in range(60, 301, 60)]
    assert [k for k, t in trips if t is not None] == [300]
    assert "pen error above 10 mm for 100 ms (peak 20.0 mm)" == trips[-1][1].reason


def test_time_at_the_torque_limit_trips_once_the_fraction_is_certain():
    sup = Supervisor(pen_error_mm=None, saturation_fraction=0.25, check_ms=100.0)
    w = sup.watch(1e-3, (3.0, 1.5), (0.25, 0.22))
    w.begin(_Ref(1000), index=2, phase="return", t0=1.0)
    tau = np.where(np.arange(1000) < 251, 3.0, 0.0)
    rows = _rows(np.zeros(1000), 1000, tau=tau)
    assert w.check(rows, 100) is None and w.check(rows, 200) is None
    trip = w.check(rows, 300)
    assert trip is not None and (trip.trial, trip.phase, trip.t) == (2, "return", pytest.approx(1.3))


def _m(rms):
    return TrialMetrics(pen_error_rms_mm=rms, pen_error_max_mm=rms, joint_error_rms_rad=0.0, feedback_share=0.5,
                        param_norm=1.0, torque_peak=0.1)


def test_the_run_warnings_come_from_the_supervisor():
    w = Supervisor().watch(1e-3, (3.0, 1.5), (0.25, 0.22))
    tau = np.zeros((100, 2))
    tau[:5, 0] = 3.0                                         # 5 % of the steps at the limit
    events, trip = w.end_trial(2, _m(3.0), [_m(2.0), _m(1.2)], tau, learning=True, t=1.0)
    assert trip is None
    assert [lvl for lvl, _ in events] == ["warning", "warning"]
    assert "the pen error grew 2.5x (1.200 -> 3.000 mm)" in events[0][1] and "5.0%" in events[1][1]
    events, trip = w.end_trial(2, _m(5.0), [_m(2.0), _m(1.2)], tau, learning=True, t=1.0)
    assert trip is not None and "grew 4.2x" in trip.reason
    quiet = Supervisor(warn_rms_growth=None, warn_saturation_fraction=None).watch(1e-3, (3.0, 1.5), (0.25, 0.22))
    assert quiet.end_trial(2, _m(3.0), [_m(2.0), _m(1.2)], tau, learning=True, t=1.0) == ([], None)


@pytest.mark.parametrize("kw, match", [
    ({"pen_error_mm": -1.0}, "supervisor pen_error_mm must be a number > 0 or None"),
    ({"pen_error_ms": None}, "pen_error_ms must be a number > 0"),
    ({"saturation_fraction": 1.5}, "saturation_fraction must be a number in \\(0, 1\\]"),
    ({"action": "halt"}, "action must be 'stop' or 'freeze'"),
    ({"check_ms": 0}, "check_ms must be a number"),
    ({"nonfinite": 1}, "nonfinite must be true or false"),
])
def test_bad_supervisor_options(kw, match):
    with pytest.raises(ConfigError, match=match):
        Supervisor(**kw)


def test_supervisor_from_a_mapping(arm, ref):
    assert Supervisor.from_option({"action": "freeze"}).action == "freeze"
    with pytest.raises(ConfigError, match="supervisor has no option pen_mm"):
        run_trials(arm, make_learner("pd"), ref, trials=1, supervisor={"pen_mm": 3})
    assert Supervisor().as_dict()["pen_error_mm"] == 50.0


def test_growth_of_micrometre_errors_does_not_trip():
    """rms_floor_mm: below it, a ratio of two tiny RMS errors is no divergence (an exact inverse tracks to 1e-12 mm)."""
    class M:
        def __init__(self, rms):
            self.pen_error_rms_mm = rms

    w = Supervisor().watch(1e-3, (3.0, 1.5), (0.25, 0.22))
    events, trip = w.end_trial(1, M(5e-4), [M(1e-12)], np.zeros((10, 2)), learning=True, t=1.0)
    assert trip is None and not events
    events, trip = w.end_trial(1, M(0.05), [M(1e-3)], np.zeros((10, 2)), learning=True, t=1.0)
    assert trip is not None and "grew" in trip.reason  # above the floor the 4x rule holds as before
    with pytest.raises(ConfigError, match="rms_floor_mm"):
        Supervisor(rms_floor_mm=-1.0)
