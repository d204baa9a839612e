"""Headless tracking checks: the learners learn the arm, on digits, an ellipse, and a heavier arm.

Reference numbers are those measured on this code (10 trials, default gains
and learners; ``python scripts/write_char.py 8 --compare`` prints them):

==========  ======  ========  =============  ========
task        PD mm   oracle %  regressor %    MIMO %
==========  ======  ========  =============  ========
8           4.56    1e-12     0.0096         2.6
0           1.77    3e-12     0.0074         3.2
ellipse     6.0     8e-13     0.036          3.5
8 (heavy)   7.71    6e-13     0.017          2.1
==========  ======  ========  =============  ========

(% = RMS pen error as a percentage of PD's; MIMO = the default variant. The
oracle is the exact inverse dynamics of the plan on the control grid
(``Reference.sampled``), so it is exact to rounding; the feedback tracks that
sampled plan too. The printed variant, ``MimoFel(variant="001")``, measured
2.14 / 2.89 / 2.54 / 1.14% at trial 9 on the same four tasks, but diverged in
the first trial on the 1.5 s eight at every alpha tried, 100-800, where the
default reaches 4.2%.)
The thresholds below sit above
these with a margin for platform differences; they are the targets of the brief
where it states one (regressor < 1% of PD on the 8, MIMO < 20%).
"""

import numpy as np
import pytest

from fel_mj.arm.learners import MimoFel, NoFeedforward, OracleFeedforward, RegressorFel
from fel_mj.arm.loop import run_trials
from fel_mj.arm.model import HEAVY_MODEL, ArmModel
from fel_mj.arm.references import character_reference, ellipse_reference

TRIALS = 10


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def _task(name):
    return ellipse_reference(loops=2) if name == "ellipse" else character_reference(name)


@pytest.fixture(scope="module")
def results(arm):
    """PD, oracle, and 10 trials of each learner on 0, 8 and the ellipse (about 10 s in all)."""
    out = {}
    for name in ("8", "0", "ellipse"):
        ref = _task(name)
        out[name] = {
            "pd": run_trials(arm, NoFeedforward(), ref, trials=1).trials[0],
            "oracle": run_trials(arm, OracleFeedforward(model=arm), ref, trials=1).trials[0],
            "regressor-fel": run_trials(arm, RegressorFel(), ref, trials=TRIALS).trials,
            "mimo-fel": run_trials(arm, MimoFel(), ref, trials=TRIALS).trials,
        }
    return out


#: (task, learner, last-trial RMS error as a fraction of PD's); measured values in the module docstring
TARGETS = [
    ("8", "regressor-fel", 0.010),   # the brief's target: < 1% of PD on the default 8 (measured 0.90%)
    ("8", "mimo-fel", 0.05),         # brief: < 20% (measured 2.6%)
    ("0", "regressor-fel", 0.03),    # measured 1.95%; the oracle itself is at 0.97%
    ("0", "mimo-fel", 0.06),         # measured 3.2%
    ("ellipse", "regressor-fel", 0.015),  # measured 0.94%
    ("ellipse", "mimo-fel", 0.06),        # measured 3.5%
]


@pytest.mark.parametrize("task", ["8", "0", "ellipse"])
def test_pd_alone_leaves_a_clear_error(results, task):
    pd = results[task]["pd"]
    assert pd.pen_error_rms_mm > 1.0
    oracle = results[task]["oracle"]
    assert oracle.pen_error_rms_mm < 0.02 * pd.pen_error_rms_mm
    # with the exact inverse dynamics as feedforward the PD is left almost nothing to do
    # (measured feedback shares 0.0052 on the 8, 0.0058 on the 0, 0.0017 on the ellipse)
    assert oracle.feedback_share < 0.02


@pytest.mark.parametrize("task, learner, fraction", TARGETS)
def test_learners_reach_a_fraction_of_pd(results, task, learner, fraction):
    pd = results[task]["pd"].pen_error_rms_mm
    trials = results[task][learner]
    assert trials[-1].pen_error_rms_mm < fraction * pd
    # the error falls over trials (by at least a third: the slowest measured is MIMO on the
    # ellipse, 6.4% -> 3.5% of PD, because trial 0 already learns within the trial), and the
    # feedback share with it
    assert trials[-1].pen_error_rms_mm < 0.67 * trials[0].pen_error_rms_mm
    assert trials[-1].feedback_share < 0.5 * trials[0].feedback_share
    assert trials[-1].param_norm > 0


@pytest.mark.parametrize("task", ["8", "0", "ellipse"])
def test_regressor_approaches_the_oracle(results, task):
    pd = results[task]["pd"].pen_error_rms_mm
    reg = results[task]["regressor-fel"][-1].pen_error_rms_mm
    oracle = results[task]["oracle"].pen_error_rms_mm
    assert oracle < 1e-9 * pd  # exact to rounding (measured 1e-14 of PD): the sampled plan's inverse dynamics
    assert reg < 1e-3 * pd     # measured 0.0096 % (8), 0.0074 % (0), 0.036 % (ellipse) of PD


def test_the_same_learners_learn_the_heavy_arm():
    """Unchanged learners (same gains, same alpha) on models/twolink_heavy.xml."""
    arm = ArmModel(HEAVY_MODEL)
    ref = character_reference("8")
    pd = run_trials(arm, NoFeedforward(), ref, trials=1).trials[0].pen_error_rms_mm
    reg = run_trials(arm, RegressorFel(), ref, trials=TRIALS).trials
    mimo = run_trials(arm, MimoFel(), ref, trials=TRIALS).trials
    assert reg[-1].pen_error_rms_mm < 0.015 * pd    # measured 0.63%
    assert mimo[-1].pen_error_rms_mm < 0.05 * pd    # measured 2.1%
    assert reg[-1].pen_error_rms_mm < 0.5 * reg[0].pen_error_rms_mm


def test_the_printed_001_variant_tracks_the_8(arm):
    """MimoFel(variant="001"): 001 eqs. (4), (6), (7) as printed, alpha 800.

    Measured on the default 8: 2.22, 2.33, 2.19, 2.19% of PD over 4 trials (the
    default variant: 8.45, 4.60, 2.61, 2.57%). Threshold 3.5% of PD: about 1.5x the
    measured, below the default variant's first trials.
    """
    ref = character_reference("8")
    pd = run_trials(arm, NoFeedforward(), ref, trials=1).trials[0].pen_error_rms_mm
    c = MimoFel(variant="001")
    trials = run_trials(arm, c, ref, trials=4).trials
    assert all(m.pen_error_rms_mm < 0.035 * pd for m in trials)
    assert np.abs(c.params()["Theta"][0][:, c.eta_layout()["u"]]).max() > 0  # the u0-hat block learns too


def test_ellipse_excitation_is_insufficient_yet_tracking_converges(arm):
    """001 Theorem 1 on the arm: a one-frequency ellipse excites eta in two of four directions.

    Over the steady loops (ramps cut off) the correlation matrix M of eta
    (001 eq. (22)) has two eigenvalues below 1% of the largest (measured 0.16%
    and 0.28%; on the 8 the smallest is 12%). With the printed law (001
    eq. (7), no preconditioner) two runs from different starts, one shifted
    along the weakest direction, track equally well, but keep different
    parameters along that direction (measured: 12.7% of the shift remains,
    against 2.6% for the same shift along the strongest direction).
    """
    ref = ellipse_reference(loops=2)
    probe = MimoFel(preconditioner="none")
    ramp = int(ref.meta["ramp_s"] / ref.dt)
    E = probe.regressor(ref)[ramp:-ramp]
    ev, V = np.linalg.eigh(E.T @ E / len(E))
    rel = ev / ev[-1]
    assert rel[0] < 0.01 and rel[1] < 0.01 and rel[2] > 0.1

    eta8 = MimoFel(preconditioner="none").regressor(character_reference("8"))
    ev8 = np.linalg.eigvalsh(eta8.T @ eta8)
    assert ev8[0] / ev8[-1] > 0.05

    shift = np.array([0.05, 0.02])
    runs = {}
    for label, start in (("zero", None), ("weak", V[:, 0]), ("strong", V[:, -1])):
        c = MimoFel(preconditioner="none", alpha=400.0)
        if start is not None:
            c.load_params({"Theta": np.outer(shift, start)})
        runs[label] = (run_trials(arm, c, ref, trials=TRIALS).trials, c.params()["Theta"][0])
    pd = run_trials(arm, NoFeedforward(), ref, trials=1).trials[0].pen_error_rms_mm
    for label, (trials, _) in runs.items():
        assert trials[-1].pen_error_rms_mm < 0.5 * trials[0].pen_error_rms_mm
        assert trials[-1].pen_error_rms_mm < 0.2 * pd
    e0 = runs["zero"][0][-1].pen_error_rms_mm
    assert runs["weak"][0][-1].pen_error_rms_mm == pytest.approx(e0, rel=0.02)
    weak_left = np.linalg.norm((runs["weak"][1] - runs["zero"][1]) @ V[:, 0]) / np.linalg.norm(shift)
    strong_left = np.linalg.norm(runs["strong"][1] - runs["zero"][1]) / np.linalg.norm(shift)
    assert weak_left > 2.5 * strong_left
    assert weak_left > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("learner", [MimoFel, RegressorFel,
                                     lambda: MimoFel(variant="001")], ids=["mimo", "regressor", "mimo-001"])
def test_learning_holds_over_40_trials(arm, learner):
    """No slow drift: the error after 40 trials is within 5% of the error after 10.

    Measured on the default 8 over 40 trials: MIMO-FEL 2.60% of PD from trial 4
    on, the regressor 0.90% from trial 3 on (both flat to 3 digits); the printed
    variant 2.14% at trial 9, 1.97% at trial 39, at most 2.14% in between (its
    |Theta| still grows, 0.21 -> 4.77, which this test does not bound).
    """
    ref = character_reference("8")
    trials = run_trials(arm, learner(), ref, trials=40).trials
    assert trials[-1].pen_error_rms_mm < 1.05 * trials[9].pen_error_rms_mm
    assert max(m.pen_error_rms_mm for m in trials[10:]) < 1.1 * trials[9].pen_error_rms_mm
