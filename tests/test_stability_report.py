"""The Nakanishi-Schaal guidance (K_D^2 > H K_P per joint) that every arm run reports."""

import json

import numpy as np

from fel_mj.arm import ArmModel, RunConfig, character_reference, write_character
from fel_mj.arm.api import format_stability, stability_report


def test_default_gains_satisfy_the_condition_and_weak_damping_does_not():
    arm = ArmModel()
    ref = character_reference("8")
    good = stability_report(arm, ref, (10.0, 2.0), (1.2, 0.25))
    assert all(good["holds"]) and "holds" in format_stability(good)
    # the ratio is K_D^2 / (H K_P) with H the largest inertia diagonal along the path
    H = np.asarray(good["inertia_estimate"])
    np.testing.assert_allclose(good["ratio"], np.array([1.2, 0.25]) ** 2 / (H * [10.0, 2.0]), rtol=1e-12)
    # H must exceed M(q) at the start of the path (it is a maximum over the path)
    assert np.all(H >= np.diag(arm.mass_matrix(ref.q[0])) - 1e-15)
    weak = stability_report(arm, ref, (10.0, 2.0), (0.3, 0.1))
    assert not any(weak["holds"]) and "does NOT hold" in format_stability(weak)


def test_the_report_is_in_the_run_summary(tmp_path):
    (res,) = write_character("8", config=RunConfig(trials=1, baselines=False, out_dir=str(tmp_path)))
    doc = json.loads(res.summary_path.read_text())
    assert doc["config"]["stability"]["holds"] == [True, True]
    assert len(doc["config"]["stability"]["ratio"]) == 2


def test_with_a_delay_the_line_says_the_check_ignores_it():
    arm = ArmModel()
    ref = character_reference("8")
    m = stability_report(arm, ref, (10.0, 2.0), (1.2, 0.25), delay_ms=10.0)
    assert m["ignores_delay_ms"] == 10.0 and all(m["holds"])
    line = format_stability(m)
    assert "holds; the check ignores the 10 ms sensor delay" in line
    assert "ignores" not in format_stability(stability_report(arm, ref, (10.0, 2.0), (1.2, 0.25)))
