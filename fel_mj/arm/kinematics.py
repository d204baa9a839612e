"""Planar two-link (2R) kinematics: forward, Jacobian, analytic inverse, reach checks.

All functions are vectorised: joint arrays are ``(2,)`` or ``(N, 2)`` (column 0
the shoulder angle ``q1`` from +x, column 1 the elbow angle ``q2`` relative to
the upper arm, counter-clockwise seen from above) and Cartesian arrays are
``(2,)`` or ``(N, 2)`` pen positions (x, y) relative to the shoulder [m]. The
link lengths ``(l1, l2)`` come from the model (:attr:`ArmModel.link_lengths`);
nothing here hard-codes them.

.. math::

    p = \\begin{bmatrix} l_1 c_1 + l_2 c_{12} \\\\ l_1 s_1 + l_2 s_{12} \\end{bmatrix},\\qquad
    J = \\begin{bmatrix} -l_1 s_1 - l_2 s_{12} & -l_2 s_{12} \\\\
                         \\phantom{-}l_1 c_1 + l_2 c_{12} & \\phantom{-}l_2 c_{12} \\end{bmatrix},\\qquad
    \\det J = l_1 l_2 \\sin q_2

    \\dot q = J^{-1} \\dot p, \\qquad \\ddot q = J^{-1} (\\ddot p - \\dot J \\dot q)

Elbow configuration: ``"down"`` is ``q2 > 0`` and ``"up"`` is ``q2 < 0`` (the
textbook names for a 2R arm drawn with x right and y up, which is the top
view here; with the pen in front of the shoulder, ``"down"`` puts the elbow to
the right of the shoulder-pen line, the natural posture of a right arm).

Reach: the pen can reach the annulus ``|l1 - l2| <= r <= l1 + l2``; at its
edges ``sin q2 = 0`` and ``J`` is singular. :func:`check_reach` rejects a path
that comes within ``margin`` of either edge or where ``|sin q2|`` falls below
``min_abs_sin_q2`` (joint speeds grow like ``1 / |sin q2|``).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from fel_mj.errors import ReachError, ReferenceError_

__all__ = [
    "Elbow",
    "elbow_sign",
    "check_link_lengths",
    "forward",
    "elbow_position",
    "jacobian",
    "jacobian_dot",
    "inverse",
    "joint_velocity",
    "joint_acceleration",
    "pen_velocity",
    "pen_acceleration",
    "joint_path",
    "reach_annulus",
    "check_reach",
    "REACH_MARGIN",
    "MIN_ABS_SIN_Q2",
]

Elbow = Literal["up", "down", 1, -1]

#: Default distance kept from both edges of the reachable annulus [m].
REACH_MARGIN: float = 0.02
#: Default lowest allowed |sin q2| along a path (about 14.5 deg from straight or folded).
MIN_ABS_SIN_Q2: float = 0.25


def elbow_sign(elbow: Any) -> int:
    """The sign of ``q2`` for an elbow configuration.

    Parameters
    ----------
    elbow : {"down", "up", 1, -1}
        ``"down"`` or ``+1``: ``q2 > 0``; ``"up"`` or ``-1``: ``q2 < 0``.

    Returns
    -------
    int
        ``+1`` or ``-1``.
    """
    if isinstance(elbow, str):
        key = elbow.strip().lower()
        if key == "down":
            return 1
        if key == "up":
            return -1
    elif isinstance(elbow, (int, np.integer)) and not isinstance(elbow, bool) and int(elbow) in (1, -1):
        return int(elbow)
    raise ReferenceError_(f"elbow must be 'down' (q2 > 0), 'up' (q2 < 0), +1 or -1, got {elbow!r}")


def check_link_lengths(link_lengths: Any) -> tuple[float, float]:
    """The one checker for link lengths: two positive finite numbers [m]."""
    try:
        l1, l2 = (float(v) for v in link_lengths)
    except (TypeError, ValueError):
        raise ReferenceError_(f"link_lengths must be two lengths (l1, l2) in metres, got {link_lengths!r}") from None
    if not (np.isfinite(l1) and np.isfinite(l2) and l1 > 0 and l2 > 0):
        raise ReferenceError_(f"link_lengths must be positive and finite, got ({l1}, {l2})")
    return l1, l2


def _cart(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape[-1:] != (2,) or a.ndim > 2:
        raise ReferenceError_(f"{name} must have shape (2,) or (N, 2) instead of {a.shape}")
    return a


def forward(q: Any, link_lengths: Any) -> np.ndarray:
    """Pen position relative to the shoulder.

    Parameters
    ----------
    q : (2,) or (N, 2) array_like [rad]
    link_lengths : (l1, l2) [m]

    Returns
    -------
    (2,) or (N, 2) ndarray [m]
    """
    l1, l2 = check_link_lengths(link_lengths)
    q = _cart(q, "q")
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([l1 * np.cos(q1) + l2 * np.cos(q12), l1 * np.sin(q1) + l2 * np.sin(q12)], axis=-1)


def elbow_position(q: Any, link_lengths: Any) -> np.ndarray:
    """Elbow axis position relative to the shoulder, (2,) or (N, 2) [m]."""
    l1, _ = check_link_lengths(link_lengths)
    q = _cart(q, "q")
    return np.stack([l1 * np.cos(q[..., 0]), l1 * np.sin(q[..., 0])], axis=-1)


def jacobian(q: Any, link_lengths: Any) -> np.ndarray:
    """Pen Jacobian ``J = dp/dq``, shape (2, 2) or (N, 2, 2) [m/rad]."""
    l1, l2 = check_link_lengths(link_lengths)
    q = _cart(q, "q")
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    J = np.empty(q.shape[:-1] + (2, 2))
    J[..., 0, 0] = -l1 * s1 - l2 * s12
    J[..., 0, 1] = -l2 * s12
    J[..., 1, 0] = l1 * c1 + l2 * c12
    J[..., 1, 1] = l2 * c12
    return J


def jacobian_dot(q: Any, qd: Any, link_lengths: Any) -> np.ndarray:
    """Time derivative of the Jacobian along ``qd``, shape (2, 2) or (N, 2, 2) [m/(rad s)]."""
    l1, l2 = check_link_lengths(link_lengths)
    q, qd = _cart(q, "q"), _cart(qd, "qd")
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    Jd = np.empty(np.broadcast_shapes(q.shape, qd.shape)[:-1] + (2, 2))
    Jd[..., 0, 0] = -l1 * c1 * w1 - l2 * c12 * w12
    Jd[..., 0, 1] = -l2 * c12 * w12
    Jd[..., 1, 0] = -l1 * s1 * w1 - l2 * s12 * w12
    Jd[..., 1, 1] = -l2 * s12 * w12
    return Jd


def _solve(J: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``J x = b`` for 2x2 ``J`` in closed form (vectorised)."""
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    x0 = (J[..., 1, 1] * b[..., 0] - J[..., 0, 1] * b[..., 1]) / det
    x1 = (-J[..., 1, 0] * b[..., 0] + J[..., 0, 0] * b[..., 1]) / det
    return np.stack([x0, x1], axis=-1)


def inverse(p: Any, link_lengths: Any, elbow: Elbow = "down") -> np.ndarray:
    """Analytic inverse kinematics.

    .. math::

        \\cos q_2 = \\frac{x^2 + y^2 - l_1^2 - l_2^2}{2 l_1 l_2},\\quad
        q_2 = \\sigma\\,\\arccos(\\cos q_2),\\quad
        q_1 = \\operatorname{atan2}(y, x) - \\operatorname{atan2}(l_2 \\sin q_2, l_1 + l_2 \\cos q_2)

    with ``sigma = elbow_sign(elbow)``. ``q1`` is unwrapped along an (N, 2)
    path so it is continuous.

    Parameters
    ----------
    p : (2,) or (N, 2) array_like [m]
        Pen positions relative to the shoulder.
    link_lengths : (l1, l2) [m]
    elbow : {"down", "up", 1, -1}

    Returns
    -------
    (2,) or (N, 2) ndarray [rad]

    Raises
    ------
    ReachError
        A point outside the reachable annulus (use :func:`check_reach` first
        for margins and singularity distance).
    """
    l1, l2 = check_link_lengths(link_lengths)
    sign = elbow_sign(elbow)
    p = _cart(p, "p")
    x, y = p[..., 0], p[..., 1]
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    bad = np.abs(c2) > 1 + 1e-12
    if np.any(bad):
        r = np.hypot(x, y)
        i = int(np.argmax(np.abs(c2)))
        ri = float(np.ravel(r)[i])
        raise ReachError(f"point {np.ravel(p.reshape(-1, 2)[i]).round(4).tolist()} m (r = {ri:.4f} m) is "
                         f"outside the reachable annulus [{abs(l1 - l2):.4f}, {l1 + l2:.4f}] m")
    q2 = sign * np.arccos(np.clip(c2, -1.0, 1.0))
    q1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    if q1.ndim == 1:
        q1 = np.unwrap(q1)
    return np.stack([q1, q2], axis=-1)


def joint_velocity(q: Any, pd: Any, link_lengths: Any) -> np.ndarray:
    """``qd = J(q)^-1 pd``: joint velocities [rad/s] from pen velocities [m/s]."""
    return _solve(jacobian(q, link_lengths), _cart(pd, "pd"))


def joint_acceleration(q: Any, qd: Any, pdd: Any, link_lengths: Any) -> np.ndarray:
    """``qdd = J^-1 (pdd - Jdot qd)``: joint accelerations [rad/s^2] from pen accelerations [m/s^2]."""
    q, qd = _cart(q, "q"), _cart(qd, "qd")
    Jd = jacobian_dot(q, qd, link_lengths)
    rhs = _cart(pdd, "pdd") - np.einsum("...ij,...j->...i", Jd, qd)
    return _solve(jacobian(q, link_lengths), rhs)


def pen_velocity(q: Any, qd: Any, link_lengths: Any) -> np.ndarray:
    """``pd = J(q) qd`` [m/s]."""
    return np.einsum("...ij,...j->...i", jacobian(q, link_lengths), _cart(qd, "qd"))


def pen_acceleration(q: Any, qd: Any, qdd: Any, link_lengths: Any) -> np.ndarray:
    """``pdd = J qdd + Jdot qd`` [m/s^2]."""
    q, qd = _cart(q, "q"), _cart(qd, "qd")
    return (np.einsum("...ij,...j->...i", jacobian(q, link_lengths), _cart(qdd, "qdd"))
            + np.einsum("...ij,...j->...i", jacobian_dot(q, qd, link_lengths), qd))


def joint_path(p: Any, pd: Any, pdd: Any, link_lengths: Any, elbow: Elbow = "down",
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint angles, velocities and accelerations of a pen path.

    Parameters
    ----------
    p, pd, pdd : (N, 2) array_like
        Pen position [m], velocity [m/s], acceleration [m/s^2] relative to the shoulder.
    link_lengths : (l1, l2) [m]
    elbow : {"down", "up", 1, -1}

    Returns
    -------
    q, qd, qdd : (N, 2) ndarray
        [rad], [rad/s], [rad/s^2].
    """
    q = inverse(p, link_lengths, elbow)
    qd = joint_velocity(q, pd, link_lengths)
    qdd = joint_acceleration(q, qd, pdd, link_lengths)
    return q, qd, qdd


def reach_annulus(link_lengths: Any, margin: float = REACH_MARGIN) -> tuple[float, float]:
    """The allowed pen distances from the shoulder ``[|l1 - l2| + margin, l1 + l2 - margin]`` [m]."""
    l1, l2 = check_link_lengths(link_lengths)
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 0):
        raise ReferenceError_(f"reach margin must be a non-negative length in metres, got {margin!r}")
    lo, hi = abs(l1 - l2) + margin, l1 + l2 - margin
    if lo >= hi:
        raise ReferenceError_(f"reach margin {margin} m leaves no reachable annulus for links ({l1}, {l2}) m")
    return lo, hi


def check_reach(p: Any, link_lengths: Any, *, margin: float = REACH_MARGIN,
                min_abs_sin_q2: float = MIN_ABS_SIN_Q2, what: str = "path") -> None:
    """Reject a pen path the arm cannot follow well, naming the worst point.

    Parameters
    ----------
    p : (2,) or (N, 2) array_like [m]
        Pen positions relative to the shoulder.
    link_lengths : (l1, l2) [m]
    margin : float [m], optional
        Distance kept from both edges of the reachable annulus.
    min_abs_sin_q2 : float, optional
        Lowest allowed ``|sin q2|`` (``|det J| = l1 l2 |sin q2|``), in [0, 1).
    what : str
        What the points are, for the message.

    Raises
    ------
    ReachError
        Naming the worst point (index and coordinates), its distance and the
        allowed annulus, or its ``|sin q2|`` and the threshold.
    """
    l1, l2 = check_link_lengths(link_lengths)
    lo, hi = reach_annulus((l1, l2), margin)
    s_min = float(min_abs_sin_q2)
    if not (np.isfinite(s_min) and 0 <= s_min < 1):
        raise ReferenceError_(f"min_abs_sin_q2 must be in [0, 1), got {min_abs_sin_q2!r}")
    P = _cart(p, "p").reshape(-1, 2)
    if not np.all(np.isfinite(P)):
        raise ReferenceError_(f"the {what} has non-finite points")
    r = np.hypot(P[:, 0], P[:, 1])
    excess = np.maximum(lo - r, r - hi)
    i = int(np.argmax(excess))
    if excess[i] > 0:
        side = "too near the shoulder" if r[i] < lo else "too far out"
        raise ReachError(
            f"the {what} leaves the reachable annulus at point {i} ({P[i, 0]:.4f}, {P[i, 1]:.4f}) m: "
            f"r = {r[i]:.4f} m is {side}; allowed [{lo:.4f}, {hi:.4f}] m "
            f"(|l1-l2|+margin, l1+l2-margin with links {l1:.3f}, {l2:.3f} m, margin {float(margin):.3f} m)")
    c2 = np.clip((r * r - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
    s2 = np.sqrt(1.0 - c2 * c2)
    j = int(np.argmin(s2))
    if s2[j] < s_min:
        q2 = np.degrees(np.arccos(c2[j]))
        raise ReachError(
            f"the {what} comes too near a singularity at point {j} ({P[j, 0]:.4f}, {P[j, 1]:.4f}) m: "
            f"|sin q2| = {s2[j]:.3f} (|q2| = {q2:.1f} deg) is below {s_min:.3f}; keep r inside "
            f"[{_r_of_sin(l1, l2, s_min, -1):.4f}, {_r_of_sin(l1, l2, s_min, +1):.4f}] m")


def _r_of_sin(l1: float, l2: float, s: float, side: int) -> float:
    """Pen distance where |sin q2| = s, on the folded (side -1) or stretched (side +1) side [m]."""
    c = side * np.sqrt(1.0 - s * s)
    return float(np.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * c))
