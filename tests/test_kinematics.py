"""Planar 2R kinematics: FK against MuJoCo, IK round trips, derivatives, reach checks."""

import numpy as np
import pytest

from fel_mj.arm import kinematics as kin
from fel_mj.arm.model import ArmModel
from fel_mj.errors import ReachError, ReferenceError_

LINKS = (0.25, 0.22)  # models/twolink.xml (checked against the model below)


@pytest.fixture(scope="module")
def arm():
    return ArmModel()


def _random_q(rng, n, sign=1):
    q1 = rng.uniform(-np.pi, np.pi, n)
    q2 = sign * rng.uniform(0.3, 2.8, n)
    return np.column_stack([q1, q2])


def test_forward_matches_the_mujoco_pen_site(arm):
    assert arm.link_lengths == pytest.approx(LINKS, abs=1e-12)
    rng = np.random.default_rng(0)
    for q in _random_q(rng, 10):
        arm.reset(q)
        np.testing.assert_allclose(kin.forward(q, arm.link_lengths), arm.pen_site_xy(), atol=1e-12)


def test_forward_is_vectorised_and_elbow_position():
    q = np.array([[0.0, 0.0], [np.pi / 2, np.pi / 2]])
    np.testing.assert_allclose(kin.forward(q, LINKS), [[0.47, 0.0], [-0.22, 0.25]], atol=1e-12)
    np.testing.assert_allclose(kin.elbow_position(q, LINKS), [[0.25, 0.0], [0.0, 0.25]], atol=1e-12)
    assert kin.forward(q[0], LINKS).shape == (2,)


@pytest.mark.parametrize("elbow, sign", [("down", 1), ("up", -1), (1, 1), (-1, -1)])
def test_inverse_round_trip_both_elbows(elbow, sign):
    rng = np.random.default_rng(1)
    q = _random_q(rng, 200, sign)
    p = kin.forward(q, LINKS)
    q_back = kin.inverse(p, LINKS, elbow)
    assert np.all(np.sign(q_back[:, 1]) == sign)
    np.testing.assert_allclose(kin.forward(q_back, LINKS), p, atol=1e-12)
    # Angles agree modulo 2 pi (q1 is unwrapped along the array).
    np.testing.assert_allclose(np.angle(np.exp(1j * (q_back - q))), 0.0, atol=1e-9)


def test_jacobian_and_its_derivative_by_finite_differences():
    rng = np.random.default_rng(2)
    q, qd = _random_q(rng, 5), rng.normal(size=(5, 2))
    h = 1e-6
    for i in range(5):
        J_fd = np.column_stack([(kin.forward(q[i] + h * e, LINKS) - kin.forward(q[i] - h * e, LINKS)) / (2 * h)
                                for e in np.eye(2)])
        np.testing.assert_allclose(kin.jacobian(q[i], LINKS), J_fd, atol=1e-8)
        Jd_fd = (kin.jacobian(q[i] + h * qd[i], LINKS) - kin.jacobian(q[i] - h * qd[i], LINKS)) / (2 * h)
        np.testing.assert_allclose(kin.jacobian_dot(q[i], qd[i], LINKS), Jd_fd, atol=1e-8)
    # det J = l1 l2 sin q2
    np.testing.assert_allclose(np.linalg.det(kin.jacobian(q, LINKS)), LINKS[0] * LINKS[1] * np.sin(q[:, 1]))


def test_joint_path_derivatives_match_finite_differences():
    # A smooth pen path; qd and qdd from J^-1 must equal the time derivatives of the IK angles.
    dt = 1e-4
    t = np.arange(0, 1.0, dt)
    p = np.column_stack([0.05 * np.sin(2 * np.pi * t), 0.30 + 0.04 * np.sin(4 * np.pi * t + 0.3)])
    pd = np.column_stack([0.05 * 2 * np.pi * np.cos(2 * np.pi * t), 0.04 * 4 * np.pi * np.cos(4 * np.pi * t + 0.3)])
    pdd = np.column_stack([-0.05 * (2 * np.pi) ** 2 * np.sin(2 * np.pi * t),
                           -0.04 * (4 * np.pi) ** 2 * np.sin(4 * np.pi * t + 0.3)])
    for elbow in ("down", "up"):
        q, qd, qdd = kin.joint_path(p, pd, pdd, LINKS, elbow)
        qd_fd = np.gradient(q, dt, axis=0)
        qdd_fd = np.gradient(qd, dt, axis=0)
        inner = slice(2, -2)
        np.testing.assert_allclose(qd[inner], qd_fd[inner], atol=1e-5 * np.abs(qd).max())
        np.testing.assert_allclose(qdd[inner], qdd_fd[inner], atol=1e-5 * np.abs(qdd).max())
        # and back: pen velocity/acceleration from the joint ones
        np.testing.assert_allclose(kin.pen_velocity(q, qd, LINKS), pd, atol=1e-12)
        np.testing.assert_allclose(kin.pen_acceleration(q, qd, qdd, LINKS), pdd, atol=1e-10)


def test_inverse_unwraps_the_shoulder_angle():
    # A circle around the shoulder: q1 goes once round and must not jump by 2 pi.
    phi = np.linspace(0, 2 * np.pi, 500)
    p = 0.3 * np.column_stack([np.cos(phi), np.sin(phi)])
    q = kin.inverse(p, LINKS)
    assert np.max(np.abs(np.diff(q[:, 0]))) < 0.05
    assert q[-1, 0] - q[0, 0] == pytest.approx(2 * np.pi, abs=1e-9)


def test_reach_annulus_and_checks():
    lo, hi = kin.reach_annulus(LINKS, margin=0.02)
    assert (lo, hi) == pytest.approx((0.05, 0.45))
    kin.check_reach([[0.0, 0.3], [0.1, 0.25]], LINKS)          # fine: no error
    with pytest.raises(ReachError, match=r"leaves the reachable annulus at point 1 .*too far out.*"
                                         r"allowed \[0\.0500, 0\.4500\] m"):
        kin.check_reach([[0.0, 0.3], [0.0, 0.46], [0.0, 0.455]], LINKS)
    with pytest.raises(ReachError, match="at point 0 .*too near the shoulder"):
        kin.check_reach([[0.0, 0.04]], LINKS)
    # r = 0.06 m is inside the annulus but nearly folded: cos q2 = (r^2 - l1^2 - l2^2) / (2 l1 l2)
    # = -0.9755, |sin q2| = 0.220 there: rejected by the default threshold 0.25, accepted at 0.2.
    with pytest.raises(ReachError, match=r"too near a singularity at point 0 .*\|sin q2\| = 0\.220 .*below 0\.250"):
        kin.check_reach([[0.0, 0.06]], LINKS)
    kin.check_reach([[0.0, 0.06]], LINKS, min_abs_sin_q2=0.2)


def test_singularity_band_message_is_consistent():
    # The "keep r inside [a, b]" band of the message is where |sin q2| = threshold.
    s = 0.25
    a = kin._r_of_sin(*LINKS, s, -1)
    b = kin._r_of_sin(*LINKS, s, +1)
    for r in (a, b):
        q = kin.inverse([0.0, r], LINKS)
        assert abs(np.sin(q[1])) == pytest.approx(s, rel=1e-9)


def test_inverse_rejects_unreachable_points():
    with pytest.raises(ReachError, match="outside the reachable annulus"):
        kin.inverse([0.0, 0.5], LINKS)


@pytest.mark.parametrize("call, match", [
    (lambda: kin.elbow_sign("sideways"), "elbow must be 'down'"),
    (lambda: kin.elbow_sign(True), "elbow must be 'down'"),
    (lambda: kin.elbow_sign(2), "elbow must be 'down'"),
    (lambda: kin.forward([0.0, 0.0], (0.25, -0.1)), "link_lengths must be positive"),
    (lambda: kin.forward([0.0, 0.0], 0.25), "link_lengths must be two lengths"),
    (lambda: kin.forward([0.0, 0.0, 0.0], LINKS), r"shape \(2,\) or \(N, 2\)"),
    (lambda: kin.reach_annulus(LINKS, margin=-0.01), "non-negative"),
    (lambda: kin.reach_annulus(LINKS, margin=0.3), "leaves no reachable annulus"),
    (lambda: kin.check_reach([0.0, 0.3], LINKS, min_abs_sin_q2=1.0), r"min_abs_sin_q2 must be in \[0, 1\)"),
    (lambda: kin.check_reach([np.nan, 0.3], LINKS), "non-finite"),
])
def test_bad_inputs(call, match):
    with pytest.raises(ReferenceError_, match=match):
        call()
