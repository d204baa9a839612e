"""References: every digit, ellipses and transfers are rest-to-rest, C2, reachable, consistent."""

import json

import numpy as np
import pytest

from fel_mj.arm import kinematics as kin
from fel_mj.arm.glyphs import SmoothPath, glyph_path, stroke_table, supported_characters
from fel_mj.arm.model import HEAVY_MODEL, ArmModel
from fel_mj.arm.references import (
    CENTER,
    HEIGHT,
    character_reference,
    ellipse_reference,
    transfer_reference,
)
from fel_mj.errors import ReachError, ReferenceError_

DIGITS = "0123456789"


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


@pytest.fixture(scope="module")
def digit_refs():
    return {c: character_reference(c) for c in DIGITS}


def _consistent(ref, links):
    """q, qd, qdd are derivatives of each other and FK(q) is the pen path.

    Tolerances from Taylor's theorem for the central difference with step h = dt and
    jerk bound j = max |d qdd/dt| (measured on the reference): for q (C3 a.e.) the error
    is at most h^2 j / 6; for qd (C1 with bounded second derivative j) at most h j / 2.
    j is estimated from differences of the samples, which under-read the peak: x 1.5.
    """
    np.testing.assert_allclose(kin.forward(ref.q, links), ref.pen, atol=1e-12)
    h = ref.dt
    jerk = 1.5 * np.abs(np.diff(ref.qdd, axis=0)).max() / h
    for x, xd, tol in ((ref.q, ref.qd, h * h * jerk / 6), (ref.qd, ref.qdd, h * jerk / 2)):
        fd = np.gradient(x, h, axis=0)
        np.testing.assert_allclose(fd[1:-1], xd[1:-1], atol=tol + 1e-12)


def _at_rest_at_both_ends(ref):
    for k in (0, -1):
        np.testing.assert_allclose(ref.qd[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.qdd[k], 0.0, atol=1e-12)
    # and just after the start / before the end the pen barely moves (v ~ t^2, a ~ t)
    v = np.hypot(*np.gradient(ref.pen, ref.dt, axis=0).T)
    assert v[1] < 1e-3 * v.max() and v[-2] < 1e-3 * v.max()


def test_supported_characters_include_digits_and_letters():
    s = supported_characters()
    assert s.startswith(DIGITS)
    assert "a" in s and "Z" in s


def test_which_glyphs_are_single_stroke():
    # NOTES.md (Hershey futural): 0 1 2 3 5 6 8 9 are one stroke, 4 and 7 two.
    table = stroke_table()
    assert [c for c in DIGITS if table[c]["strokes"] == 1] == list("01235689")
    assert [c for c in DIGITS if table[c]["strokes"] == 2] == list("47")
    # 4 and 7 join at a shared endpoint: no drawn connector.
    assert all(table[c]["connectors"] == 0 for c in DIGITS)
    # 'H' needs pen-up moves: two drawn connectors, each 1/3 or more of the cap height.
    assert table["H"]["connectors"] == 2 and table["H"]["connector_length"] > 0.6
    assert glyph_path("0").closed and glyph_path("8").closed and not glyph_path("2").closed


@pytest.mark.parametrize("c", DIGITS)
def test_every_digit_is_rest_to_rest_consistent_and_reachable(c, digit_refs, arm):
    ref = digit_refs[c]
    assert ref.name == f"digit {c}"
    assert ref.duration == pytest.approx(3.0)
    _at_rest_at_both_ends(ref)
    _consistent(ref, arm.link_lengths)
    kin.check_reach(ref.pen, arm.link_lengths)       # the defaults keep every digit well inside
    assert np.all(ref.q[:, 1] > 0)                    # elbow "down"
    json.dumps(dict(ref.meta))
    # Size and place: the cap height and bounding-box centre (smoothing rounds the
    # extreme points a little, at most 3 % of the height here).
    lo, hi = ref.pen.min(axis=0), ref.pen.max(axis=0)
    assert 0.97 * HEIGHT < hi[1] - lo[1] <= HEIGHT + 1e-12
    np.testing.assert_allclose((lo + hi) / 2, CENTER, atol=0.015 * HEIGHT)


@pytest.mark.parametrize("c", ["0", "4", "8"])
def test_path_is_c2_jerk_does_not_grow_with_the_sample_rate(c):
    # A C2 path has bounded jerk: max |d qdd / dt| is the same at 1 kHz and 4 kHz. A kink in
    # the acceleration (C1 only) would make the finite-difference jerk grow like 1/dt.
    jerks = []
    for dt in (1e-3, 2.5e-4):
        ref = character_reference(c, dt=dt)
        jerks.append(np.abs(np.diff(ref.qdd, axis=0)).max() / dt)
    assert jerks[1] == pytest.approx(jerks[0], rel=0.02)


def test_closed_glyphs_end_where_they_start(digit_refs):
    for c in "08":
        np.testing.assert_allclose(digit_refs[c].pen[0], digit_refs[c].pen[-1], atol=1e-12)


def test_meta_records_strokes_and_connectors(digit_refs):
    m4 = digit_refs["4"].meta
    assert m4["font_strokes"] == 2 and m4["connectors"] == 0 and not m4["single_stroke_in_font"]
    assert digit_refs["8"].meta["single_stroke_in_font"]
    ma = character_reference("a").meta
    assert ma["connectors"] == 1 and ma["connector_length_m"] > 0
    assert "A. V. Hershey" in ma["glyph_credit"]


def test_parameters_move_and_scale_the_glyph():
    ref = character_reference("8", height=0.05, center=(0.05, 0.28), duration=2.0, elbow="up")
    lo, hi = ref.pen.min(axis=0), ref.pen.max(axis=0)
    np.testing.assert_allclose(hi[1] - lo[1], 0.05, rtol=0.03)
    np.testing.assert_allclose((lo + hi) / 2, (0.05, 0.28), atol=0.001)
    assert ref.duration == pytest.approx(2.0) and np.all(ref.q[:, 1] < 0)
    same = character_reference("8", height=0.05, center=(0.05, 0.28), duration=2.0, elbow="up",
                               link_lengths=ArmModel())
    np.testing.assert_array_equal(ref.q, same.q)


def test_corner_slowing_lowers_the_peak_acceleration_at_corners():
    # The 4 has three sharp corners: the corner-aware time law must lower the peak pen
    # acceleration against a plain minimum-jerk traversal of the same path.
    def peak_acc(ref):
        return np.hypot(*np.gradient(np.gradient(ref.pen, ref.dt, axis=0), ref.dt, axis=0).T).max()
    assert peak_acc(character_reference("4")) < 0.6 * peak_acc(character_reference("4", corner_radius=0.0))


def test_smooth_path_keeps_open_ends_and_is_periodic_when_closed():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], float)
    p = SmoothPath(square, 0.05)
    assert p.closed and p.length == pytest.approx(4.0)
    np.testing.assert_allclose(p(0.0), p(4.0), atol=1e-12)
    np.testing.assert_allclose(p(0.0, 1), p(4.0, 1), atol=1e-9)
    line = SmoothPath([[0, 0], [1, 0], [1, 1]], 0.05)
    np.testing.assert_allclose(line(0.0), [0, 0], atol=1e-12)
    np.testing.assert_allclose(line(2.0), [1, 1], atol=1e-12)
    # the corner is rounded (the path cuts inside it) but stays close: about sigma
    corner = line(1.0)
    assert 0.005 < np.hypot(*(corner - [1, 0])) < 0.05


def test_peak_torques_of_the_defaults_stay_within_60_percent_of_the_limits():
    # Measured with mj_inverse along each reference, on the light and the heavy arm.
    refs = [character_reference(c) for c in DIGITS] + [ellipse_reference()]
    for model in (ArmModel(), ArmModel(HEAVY_MODEL)):
        for ref in refs:
            tau = model.inverse_dynamics(ref.q, ref.qd, ref.qdd)
            share = np.abs(tau).max(axis=0) / model.torque_limits
            assert np.all(share < 0.6), (model.xml_path.name, ref.name, share)


def test_ellipse_geometry_center_axes_rotation():
    c, (a, b), theta, period = (0.03, 0.31), (0.07, 0.04), 0.4, 1.5
    ref = ellipse_reference(center=c, semi_axes=(a, b), rotation=theta, period=period, loops=2, ramp=0.5)
    assert ref.duration == pytest.approx(2 * period + 0.5)
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    local = (ref.pen - c) @ R                          # R^T (p - c), row-wise
    np.testing.assert_allclose((local[:, 0] / a) ** 2 + (local[:, 1] / b) ** 2, 1.0, atol=1e-12)
    np.testing.assert_allclose(ref.pen[0], c + R @ [a, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.pen[-1], ref.pen[0], atol=1e-9)
    # counter-clockwise, two full revolutions
    ang = np.unwrap(np.arctan2(local[:, 1] / b, local[:, 0] / a))
    assert ang[-1] - ang[0] == pytest.approx(4 * np.pi, abs=1e-9)
    assert np.all(np.diff(ang) >= -1e-12)
    _at_rest_at_both_ends(ref)
    _consistent(ref, kin.check_link_lengths(ref.meta["link_lengths_m"]))


def test_ellipse_is_a_pure_sinusoid_between_the_ramps():
    # 001 eq. (35): between the ramps x and y are single-frequency sinusoids at omega.
    period, ramp = 1.5, 0.75
    ref = ellipse_reference(center=(0.0, 0.3), semi_axes=(0.08, 0.05), period=period, loops=2, ramp=ramp)
    w = ref.meta["omega_rad_s"]
    assert w == pytest.approx(2 * np.pi / period)
    mid = (ref.t > ramp + 1e-9) & (ref.t < ref.duration - ramp - 1e-9)
    t = ref.t[mid]
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    for k, amp in ((0, 0.08), (1, 0.05)):
        coef, *_ = np.linalg.lstsq(basis, ref.pen[mid, k], rcond=None)
        np.testing.assert_allclose(basis @ coef, ref.pen[mid, k], atol=1e-12)
        assert np.hypot(coef[0], coef[1]) == pytest.approx(amp, rel=1e-9)


def test_transfer_is_a_rest_to_rest_joint_move(arm):
    q0, q1 = np.array([0.3, 1.2]), np.array([1.1, 1.9])
    ref = transfer_reference(q0, q1, duration=0.8, link_lengths=arm)
    assert ref.name == "transfer" and ref.duration == pytest.approx(0.8)
    np.testing.assert_allclose(ref.q[0], q0, atol=0)
    np.testing.assert_allclose(ref.q[-1], q1, atol=1e-15)
    _at_rest_at_both_ends(ref)
    _consistent(ref, arm.link_lengths)
    # straight line in joint space
    frac = (ref.q - q0) / (q1 - q0)
    np.testing.assert_allclose(frac[:, 0], frac[:, 1], atol=1e-12)


def test_unreachable_characters_are_rejected_before_anything_runs():
    with pytest.raises(ReachError, match=r"digit 8 path leaves the reachable annulus .*too far out"):
        character_reference("8", center=(0.0, 0.42))
    with pytest.raises(ReachError, match="too near a singularity|too near the shoulder"):
        character_reference("0", center=(0.0, 0.07), height=0.04)
    with pytest.raises(ReachError, match="ellipse leaves the reachable annulus"):
        ellipse_reference(center=(0.0, 0.40), semi_axes=(0.08, 0.08))


@pytest.mark.parametrize("call, match", [
    (lambda: character_reference("%"), "unknown character '%': supported are 0123456789ABC"),
    (lambda: character_reference("88"), "unknown character '88'"),
    (lambda: character_reference(8), "unknown character 8"),
    (lambda: character_reference("8", font="nofont"), "unknown Hershey font 'nofont'"),
    (lambda: character_reference("8", height=0.0), r"height must be a positive number \[m\], got 0.0"),
    (lambda: character_reference("8", height=-0.05), "height must be a positive"),
    (lambda: character_reference("8", duration=0), r"duration must be a positive number \[s\]"),
    (lambda: character_reference("8", duration=float("nan")), "duration must be a positive"),
    (lambda: character_reference("8", dt=0), r"dt must be a positive number \[s\]"),
    (lambda: character_reference("8", dt=-1e-3), "dt must be a positive"),
    (lambda: character_reference("8", duration=0.001, dt=0.001), "at least two samples"),
    (lambda: character_reference("8", elbow="left"), "elbow must be 'down'"),
    (lambda: character_reference("8", center=(0.1,)), r"center must be two numbers \(x, y\)"),
    (lambda: character_reference("8", smoothing=0), "smoothing must be positive|smoothing must be a positive"),
    (lambda: character_reference("8", corner_radius=-1), "corner_radius must be a non-negative"),
    (lambda: character_reference("8", link_lengths=(0.25, 0)), "link_lengths must be positive"),
    (lambda: ellipse_reference(loops=0), "loops must be a whole number of revolutions >= 1, got 0"),
    (lambda: ellipse_reference(loops=1.5), "loops must be a whole number"),
    (lambda: ellipse_reference(semi_axes=(0.05, 0.0)), "semi_axes must be two positive lengths"),
    (lambda: ellipse_reference(semi_axes=(-0.05, 0.03)), "semi_axes must be two positive lengths"),
    (lambda: ellipse_reference(semi_axes=0.05), "semi_axes must be two positive lengths"),
    (lambda: ellipse_reference(period=0), r"period must be a positive number \[s\]"),
    (lambda: ellipse_reference(dt=0), "dt must be a positive"),
    (lambda: ellipse_reference(ramp=0), "ramp must be a positive"),
    (lambda: ellipse_reference(period=1.0, ramp=1.5), r"ramp must be at most loops \* period = 1.0 s"),
    (lambda: ellipse_reference(rotation="x"), "rotation must be an angle"),
    (lambda: transfer_reference([0, 0], [1, 1], duration=0), "duration must be a positive"),
    (lambda: transfer_reference([0, 0], [1, 1], dt=-1), "dt must be a positive"),
    (lambda: transfer_reference([0, 0, 0], [1, 1]), "q_from must be 2 finite joint angles"),
    (lambda: transfer_reference([0, 0], [np.nan, 1]), "q_to must be 2 finite joint angles"),
])
def test_bad_inputs_are_rejected_with_one_line(call, match):
    with pytest.raises(ReferenceError_, match=match) as info:
        call()
    assert "\n" not in str(info.value)


def test_every_supported_character_builds_at_rest_within_reach():
    # Letters too (the same font; lower case at its own size): joined strokes, drawn
    # connectors and retraced cusps (b, d, p, q) must all give rest-to-rest C2 paths.
    for c in supported_characters():
        ref = character_reference(c)
        for k in (0, -1):
            assert np.all(ref.qd[k] == 0.0) and np.all(ref.qdd[k] == 0.0)
        assert np.all(np.isfinite(ref.qdd))
        # measured: at most 22 rad/s^2 (letter m); with corner slowing off and smoothing 0.01
        # (a third of the default) the m needs 177 rad/s^2, and it grows like 1/smoothing
        assert np.abs(ref.qdd).max() < 60.0, (c, np.abs(ref.qdd).max())


def test_many_stroke_glyphs_are_joined_greedily_keeping_every_vertex():
    # futuram (a double-line font) draws the 3 in 8 strokes: more than the exhaustive
    # search takes (5), so the greedy join runs; every font vertex must be on the path.
    from fel_mj.arm.glyphs import _raw_strokes

    g = glyph_path("3", "futuram")
    assert g.n_strokes > 5 and len(g.connector_lengths) >= 1
    raw = np.vstack(_raw_strokes("3", "futuram"))
    assert len(g.points) == len(raw) - (g.n_strokes - 1 - len(g.connector_lengths))
    ref = character_reference("3", font="futuram")
    assert ref.meta["font"] == "futuram" and ref.meta["connectors"] == len(g.connector_lengths)
