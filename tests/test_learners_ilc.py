"""The ILC baseline (fel_mj.arm.learners.ilc): it converges on its task and only there."""

import numpy as np
import pytest

from fel_mj.arm.api import RunConfig, character_task
from fel_mj.arm.learners import make_learner
from fel_mj.arm.loop import run_trials
from fel_mj.arm.model import ArmModel
from fel_mj.errors import ConfigError

DURATION = 1.5  # s: a short character keeps the test fast (the 3 s study numbers are in docs/learners.md)


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def refs():
    cfg = RunConfig()
    return {c: character_task(c, duration=DURATION, config=cfg) for c in "27"}


def _rms(arm, learner, ref, trials=1, learn=False):
    return [m.pen_error_rms_mm for m in run_trials(arm, learner, ref, trials=trials, learn=learn).trials]


def test_ilc_converges_on_a_short_character(arm, refs):
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    ilc = make_learner("ilc")
    e = _rms(arm, ilc, refs["2"], trials=6, learn=True)
    assert e[0] == pytest.approx(pd, rel=1e-12)  # trial 0: no sequence yet, the PD alone
    assert all(b < a for a, b in zip(e, e[1:])), e  # the error falls every trial
    assert e[-1] < 0.10 * pd, e  # measured: 7.0 % of PD after 5 updates (1.5 s "2"); PD alone is 100 %
    frozen = _rms(arm, ilc, refs["2"])[0]
    assert frozen < e[-1]  # the frozen replay applies the sequence after the last update


def test_ilc_is_trajectory_specific_no_feedforward_elsewhere(arm, refs):
    ilc = make_learner("ilc")
    _rms(arm, ilc, refs["2"], trials=3, learn=True)
    assert ilc.owns(refs["2"]) and not ilc.owns(refs["7"])
    pd7 = _rms(arm, make_learner("pd"), refs["7"])[0]
    assert _rms(arm, ilc, refs["7"])[0] == pytest.approx(pd7, rel=1e-12)  # another reference: the PD alone
    # learning on another reference starts a new sequence there: the old one is gone
    _rms(arm, ilc, refs["7"], trials=1, learn=True)
    assert ilc.owns(refs["7"]) and not ilc.owns(refs["2"])


def test_ilc_params_round_trip(arm, refs):
    a = make_learner("ilc")
    _rms(arm, a, refs["2"], trials=3, learn=True)
    b = make_learner("ilc")
    b.load_params(a.arm_params(0))  # the file's sequence length is adopted
    assert b.n_steps == refs["2"].n_steps
    assert _rms(arm, b, refs["2"]) == _rms(arm, a, refs["2"])
    assert b.param_norm()[0] == pytest.approx(float(np.linalg.norm(a.arm_params(0)["u"])))


def test_ilc_fixed_length_refuses_another_length(arm, refs):
    ilc = make_learner("ilc", n_steps=100)
    with pytest.raises(ConfigError, match="n_steps=1501"):
        run_trials(arm, ilc, refs["2"], trials=1)


@pytest.mark.parametrize("opts, match", [
    ({"gain": 0.0}, "gain"),
    ({"lead": -1}, "lead"),
    ({"lead": 1.5}, "lead"),
    ({"q_order": 0}, "q_order"),
    ({"lp": 1.0}, "both lp and ld"),
    ({"lp": [1.0, -1.0], "ld": 0.1}, "lp and ld"),
    ({"n_steps": 1}, "n_steps"),
    ({"alpha": 1.0}, "alpha"),
])
def test_ilc_bad_options(opts, match):
    with pytest.raises(ConfigError, match=match):
        make_learner("ilc", **opts)


def test_ilc_q_cutoff_above_nyquist_is_refused(arm, refs):
    with pytest.raises(ConfigError, match="Nyquist"):
        run_trials(arm, make_learner("ilc", q_cutoff=600.0), refs["2"], trials=1)


def test_ilc_explicit_pd_gains_learn_too(arm, refs):
    pd = _rms(arm, make_learner("pd"), refs["2"])[0]
    e = _rms(arm, make_learner("ilc", lp=[10.0, 2.0], ld=[1.2, 0.25]), refs["2"], trials=4, learn=True)
    assert e[-1] < 0.2 * pd, e


def test_two_arms_equal_two_single_arm_runs(refs):
    from fel_mj.arm.learners import TrialSignals

    ref = refs["2"]
    rng = np.random.default_rng(3)
    u_fb = 0.01 * rng.standard_normal((ref.n_steps, 2, 2))
    e = 1e-3 * rng.standard_normal((ref.n_steps, 2, 2))

    def signals(sl):
        return TrialSignals(reference=ref, target_q=ref.q, target_qd=ref.qd, q=e[:, sl], qd=e[:, sl], e=e[:, sl],
                            u_ff=u_fb[:, sl], u_fb=u_fb[:, sl])

    two = make_learner("ilc", n_arms=2, lp=[10.0, 2.0], ld=[1.0, 0.2])
    ones = [make_learner("ilc", lp=[10.0, 2.0], ld=[1.0, 0.2]) for _ in range(2)]
    for _ in range(2):  # two trial ends: the second starts from the first's sequence
        for lr, sl in ((two, slice(0, 2)), (ones[0], slice(0, 1)), (ones[1], slice(1, 2))):
            lr.reset(ref.dt)
            lr.prepare(ref, learn=True)
            lr.end_trial(signals(sl))
    for a, one in enumerate(ones):
        np.testing.assert_allclose(two.params()["u"][a], one.params()["u"][0], rtol=1e-12, atol=1e-15)
    assert not np.allclose(two.params()["u"][0], two.params()["u"][1])


def test_ilc_converges_on_a_character_that_does_not_start_where_it_ends(arm):
    """The 2 ends far from where it starts: the return path has its own sequence (learns_returns).

    With the PD alone on the way back each trial started off its plan by the return's tracking
    error, and ILC plateaued at 13.5 % of PD on the 2 (17 % on the 7). Measured with the return
    learned (3 s digits, 10 trials): the 2 at 0.18 %, the 7 at 0.16 % of PD.
    """
    ref = character_task("2")
    start, end = ref.pen[0], ref.pen[-1]
    assert np.linalg.norm(end - start) > 0.02  # [m]: a character that needs a real return path
    pd = _rms(arm, make_learner("pd"), ref)[0]
    ilc = make_learner("ilc")
    assert ilc.learns_returns
    e = _rms(arm, ilc, ref, trials=8, learn=True)
    assert e[-1] < 0.015 * pd, e  # the target (1.5 % of PD within 10 trials), reached by trial 8
    assert np.abs(ilc.params()["u_return"]).max() > 0  # the way back learned a sequence of its own
