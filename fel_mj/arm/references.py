"""References for the arm: one-stroke characters, ellipses, and smooth joint-space transfers.

Every reference is a :class:`~fel_mj.arm.types.Reference` sampled at the
control period ``dt``: the intended pen path (x, y) relative to the shoulder
and the joint angles, velocities and accelerations from analytic inverse
kinematics (:func:`fel_mj.arm.kinematics.joint_path`). Each starts and ends at
rest (pen velocity and acceleration zero), is C2 in time (bounded jerk), and is
checked for reach *before* anything runs (:func:`~fel_mj.arm.kinematics.check_reach`).

Characters (001, Sec. II and Fig. 3: the manipulator learned to write the
one-stroke characters 0 and 8)
    The glyph path of :mod:`fel_mj.arm.glyphs` (Hershey's futural font, strokes
    joined into one path, smoothed to C2 in arc length ``s``) is traversed with
    a corner-aware minimum-jerk time law: a "slowness" ``rho(s) = sqrt(1 +
    r_c |P''(s)|)`` (``r_c`` = ``corner_radius``) defines the travel coordinate
    ``u(s) = int_0^s rho``, and ``u`` follows the quintic ``u(t) = U (10 tau^3
    - 15 tau^4 + 6 tau^5)``, ``tau = t / T``. On straight strokes the pen
    cruises; in a turn of curvature ``kappa`` its normal acceleration is
    ``kappa v^2 = kappa udot^2 / (1 + r_c kappa) <= udot^2 / r_c``, so a sharp
    corner costs time, not torque.

Ellipses (001, Sec. V and Fig. 8: "sinusoidal signals are applied as reference
in X and Y axes, so that the manipulator learns to draw various ellipsoids")
    ``p = c + R(theta) [a cos phi, b sin phi]`` with a phase whose rate rises
    smoothly from 0 to ``omega = 2 pi / period`` over ``ramp`` seconds, holds,
    and falls back to 0: while it holds, x and y are pure sinusoids at
    ``omega``, the single-frequency reference of 001 eq. (35); the ramps make
    the start and end rest-to-rest.

Transfers
    ``q(t) = q0 + (q1 - q0) (10 tau^3 - 15 tau^4 + 6 tau^5)`` in joint space,
    used between trials to bring the arm back to the start (unscored).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from fel_mj.arm import kinematics as kin
from fel_mj.arm.glyphs import FONT, SMOOTHING, SmoothPath, glyph_path, supported_characters
from fel_mj.arm.types import Reference
from fel_mj._check import finite_number
from fel_mj.errors import ReferenceError_

__all__ = [
    "character_reference",
    "ellipse_reference",
    "transfer_reference",
    "supported_characters",
    "HEIGHT",
    "CENTER",
    "CHAR_DURATION",
    "CORNER_RADIUS",
    "ELBOW",
    "DT",
    "ELLIPSE_SEMI_AXES",
    "ELLIPSE_PERIOD",
]

#: Default glyph cap height [m].
HEIGHT: float = 0.08
#: Default centre of a glyph or ellipse relative to the shoulder [m]: in front
#: of the arm, mid-annulus (|q2| about 100 deg, |sin q2| about 0.98).
CENTER: tuple[float, float] = (0.0, 0.30)
#: Default writing time of one character [s].
CHAR_DURATION: float = 3.0
#: Default corner radius of the time law [cap heights] (turns tighter than this are slowed).
CORNER_RADIUS: float = 0.3
#: Default elbow configuration ("down": q2 > 0).
ELBOW: str = "down"
#: Default control period [s].
DT: float = 0.001
#: Default ellipse semi-axes (a, b) [m].
ELLIPSE_SEMI_AXES: tuple[float, float] = (0.08, 0.05)
#: Default ellipse period [s].
ELLIPSE_PERIOD: float = 1.5


# ----------------------------------------------------------------- checkers
def _positive(x: Any, name: str, unit: str) -> float:
    """The one checker for a positive scalar (size, time, period, ...)."""
    return finite_number(x, name, strict=True, must=f"must be a positive number [{unit}]", error=ReferenceError_)


def _nonnegative(x: Any, name: str, unit: str) -> float:
    return finite_number(x, name, strict=False, must=f"must be a non-negative number [{unit}]",
                         error=ReferenceError_)


def _point(x: Any, name: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in x)
    except (TypeError, ValueError):
        raise ReferenceError_(f"{name} must be two numbers (x, y) [m], got {x!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ReferenceError_(f"{name} must be finite, got ({a}, {b})")
    return a, b


def _joint(x: Any, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ReferenceError_(f"{name} must be 2 joint angles (shoulder, elbow) [rad], got {x!r}") from None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ReferenceError_(f"{name} must be 2 finite joint angles (shoulder, elbow) [rad], got {x!r}")
    return a


@functools.lru_cache(maxsize=1)
def _default_link_lengths() -> tuple[float, float]:
    from fel_mj.arm.model import ArmModel

    return ArmModel().link_lengths


def _links(link_lengths: Any) -> tuple[float, float]:
    """Link lengths from a tuple, an object with ``link_lengths`` (an ArmModel), or the default model."""
    if link_lengths is None:
        return _default_link_lengths()
    return kin.check_link_lengths(getattr(link_lengths, "link_lengths", link_lengths))


def _time_grid(duration: float, dt: float) -> np.ndarray:
    """Samples ``t_i = i dt`` covering [0, duration]; the last sample is at or just after the end."""
    n = int(math.ceil(duration / dt - 1e-9)) + 1
    return np.arange(n) * dt


def _min_jerk(t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rest-to-rest quintic ``m(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` and its time derivatives.

    Held at 1 (with zero derivatives) for ``t > T``.
    """
    tau = np.clip(t / T, 0.0, 1.0)
    m = tau**3 * (10 - 15 * tau + 6 * tau**2)
    md = 30 * tau**2 * (1 - tau) ** 2 / T
    mdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
    return m, md, mdd


def _finish(name: str, dt: float, t: np.ndarray, pen: np.ndarray, pd: np.ndarray, pdd: np.ndarray,
            links: tuple[float, float], elbow: Any, meta: dict[str, Any]) -> Reference:
    q, qd, qdd = kin.joint_path(pen, pd, pdd, links, elbow)
    return Reference(name=name, dt=dt, t=t, pen=pen, q=q, qd=qd, qdd=qdd, meta=meta)


# --------------------------------------------------------------- characters
def character_reference(
    char: str,
    *,
    height: float = HEIGHT,
    center: Any = CENTER,
    duration: float = CHAR_DURATION,
    elbow: Any = ELBOW,
    dt: float = DT,
    link_lengths: Any = None,
    smoothing: float = SMOOTHING,
    corner_radius: float = CORNER_RADIUS,
    font: str = FONT,
    reach_margin: float = kin.REACH_MARGIN,
    min_abs_sin_q2: float = kin.MIN_ABS_SIN_Q2,
) -> Reference:
    """The reference for writing one character in one stroke (001, Fig. 3).

    Parameters
    ----------
    char : str
        One of :func:`supported_characters` (digits 0-9 and letters).
    height : float [m], optional
        Cap height (the height of a digit); lower-case letters are smaller in proportion.
    center : (2,) array_like [m], optional
        Centre of the glyph's bounding box relative to the shoulder.
    duration : float [s], optional
        Writing time, rest to rest.
    elbow : {"down", "up", 1, -1}, optional
        Elbow configuration of the inverse kinematics (``"down"``: q2 > 0).
    dt : float [s], optional
        Sample period (the control period).
    link_lengths : (l1, l2) [m] or ArmModel, optional
        The arm's links; by default those of ``models/twolink.xml``.
    smoothing : float [cap heights], optional
        Gaussian smoothing width of the glyph path (corner rounding).
    corner_radius : float [cap heights], optional
        The time law slows turns tighter than this radius (0: constant-rate
        minimum jerk over arc length, no slowing).
    font : str, optional
        Hershey font name.
    reach_margin : float [m], optional
        Distance kept from the edges of the reachable annulus.
    min_abs_sin_q2 : float, optional
        Lowest allowed ``|sin q2|`` along the path.

    Returns
    -------
    Reference
        ``name`` ``"digit 8"`` / ``"letter a"``; ``meta`` holds every parameter,
        the font's stroke count, the drawn connectors and the path length.

    Raises
    ------
    ReferenceError_
        Unknown character (lists the supported ones), non-positive size, time or dt.
    ReachError
        A path outside the reachable annulus or too near a singularity.
    """
    g = glyph_path(char, font)
    height = _positive(height, "height", "m")
    duration = _positive(duration, "duration", "s")
    dt = _positive(dt, "dt", "s")
    smoothing = _positive(smoothing, "smoothing", "cap heights")
    corner_radius = _nonnegative(corner_radius, "corner_radius", "cap heights")
    cx, cy = _point(center, "center")
    sign = kin.elbow_sign(elbow)
    links = _links(link_lengths)
    if duration < 2 * dt:
        raise ReferenceError_(f"duration {duration} s must span at least two samples of dt = {dt} s")

    # Geometry in cap heights: C2 in arc length s of the joined polyline.
    path = SmoothPath(g.points, smoothing, closed=g.closed)
    L = path.length
    n_grid = max(int(math.ceil(L / (smoothing / 10.0))), 400)
    s = np.linspace(0.0, L, n_grid + 1)
    # Corner-aware travel coordinate u(s) = int rho ds, rho = sqrt(1 + r_c kbar(s)), where kbar
    # spreads |P''(s)| over the approach to each turn (running max over r_c / 2, then a Gaussian
    # of width r_c / 4): the pen slows down *before* a corner, so the tangential deceleration
    # stays bounded as well as the normal acceleration.
    kappa = np.hypot(*path(s, 2).T)
    h = L / n_grid
    if corner_radius > 0:
        mode = "wrap" if g.closed else "nearest"
        kappa = maximum_filter1d(kappa, max(int(round(corner_radius / 2 / h)), 1), mode=mode)
        kappa = gaussian_filter1d(kappa, corner_radius / 4 / h, mode=mode, truncate=4.0)
    rho = np.sqrt(1.0 + corner_radius * kappa)
    # u(s) as the antiderivative of a C2 spline of rho, and s(u) as a C2 spline of the inverse:
    # smooth to O(h^4), so the path's jerk carries no resampling ripple.
    u = CubicSpline(s, rho).antiderivative()(s)
    U = float(u[-1])
    uk = np.linspace(0.0, U, n_grid + 1)
    pk = path(np.clip(CubicSpline(u, s)(uk), 0.0, L))
    if g.closed:
        pk[-1] = pk[0]
        spline = CubicSpline(uk, pk, bc_type="periodic")
    else:
        spline = CubicSpline(uk, pk, bc_type="not-a-knot")
    d1, d2 = spline.derivative(1), spline.derivative(2)

    # Time law: u(t) = U m(t / T), rest to rest.
    t = _time_grid(duration, dt)
    m, md, mdd = _min_jerk(t, duration)
    ut, utd, utdd = U * m, U * md, U * mdd
    xmin, ymin, xmax, ymax = g.bbox
    offset = np.array([cx, cy]) - height * np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    pen = offset + height * spline(ut)
    pd = height * d1(ut) * utd[:, None]
    pdd = height * (d2(ut) * utd[:, None] ** 2 + d1(ut) * utdd[:, None])
    # Exactly at rest at both ends (the quintic's derivatives vanish there; remove round-off).
    pd[0] = pdd[0] = pd[-1] = pdd[-1] = 0.0

    kind = "digit" if char.isdigit() else "letter"
    name = f"{kind} {char}"
    kin.check_reach(pen, links, margin=reach_margin, min_abs_sin_q2=min_abs_sin_q2, what=f"{name} path")
    meta = {
        "kind": "character",
        "char": char,
        "font": g.font,
        "height_m": height,
        "center_m": [cx, cy],
        "duration_s": duration,
        "dt_s": dt,
        "elbow": "down" if sign > 0 else "up",
        "smoothing_cap_heights": smoothing,
        "corner_radius_cap_heights": corner_radius,
        "link_lengths_m": list(links),
        "font_strokes": g.n_strokes,
        "single_stroke_in_font": g.single_stroke,
        "connectors": len(g.connector_lengths),
        "connector_length_m": float(sum(g.connector_lengths) * height),
        "connector_note": ("pen-up moves between the font's strokes are drawn as straight connectors"
                           if g.connector_lengths else "no connector: strokes joined at shared endpoints"
                           if g.n_strokes > 1 else "single stroke"),
        "closed": g.closed,
        "path_length_m": float(np.sum(np.hypot(*np.diff(pen, axis=0).T))),
        "reach_margin_m": float(reach_margin),
        "min_abs_sin_q2": float(min_abs_sin_q2),
        "glyph_credit": "A. V. Hershey, U.S. National Bureau of Standards (HersheyFonts package)",
    }
    return _finish(name, dt, t, pen, pd, pdd, links, sign, meta)


# ----------------------------------------------------------------- ellipses
def _ramped_phase(t: np.ndarray, omega: float, ramp: float, total: float, phase_end: float,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase ``phi(t)`` whose rate rises 0 -> omega over ``ramp``, holds, and falls back to 0.

    The rate follows the smoothstep ``h(x) = 10 x^3 - 15 x^4 + 6 x^5`` on the
    ramps (``h'`` and ``h''`` vanish at both ends, so ``phi`` is C3); its
    integral is ``H(x) = 2.5 x^4 - 3 x^5 + x^6`` with ``H(1) = 1/2``.
    """
    phi = np.empty_like(t)
    phid = np.empty_like(t)
    phidd = np.empty_like(t)
    up = t < ramp
    down = t > total - ramp
    mid = ~(up | down)
    x = t[up] / ramp
    phi[up] = omega * ramp * (2.5 * x**4 - 3 * x**5 + x**6)
    phid[up] = omega * x**3 * (10 - 15 * x + 6 * x**2)
    phidd[up] = omega * 30 * x**2 * (1 - x) ** 2 / ramp
    phi[mid] = omega * (ramp / 2 + (t[mid] - ramp))
    phid[mid] = omega
    phidd[mid] = 0.0
    x = np.clip((total - t[down]) / ramp, 0.0, 1.0)  # held at the end for t > total
    phi[down] = phase_end - omega * ramp * (2.5 * x**4 - 3 * x**5 + x**6)
    phid[down] = omega * x**3 * (10 - 15 * x + 6 * x**2)
    phidd[down] = -omega * 30 * x**2 * (1 - x) ** 2 / ramp
    return phi, phid, phidd


#: The fewest control steps one loop of an ellipse may take: fewer draw a polygon of a handful of
#: corners (``--period 1e-6`` once ran on 2 samples and reported 0.0000 mm).
MIN_LOOP_SAMPLES = 20


def ellipse_duration(period: float = ELLIPSE_PERIOD, loops: int = 1, ramp: float | None = None) -> float:
    """The duration of :func:`ellipse_reference`'s path, ``loops * period + ramp`` [s] (ramp: period / 2)."""
    return loops * period + (period / 2 if ramp is None else ramp)


def ellipse_reference(
    *,
    center: Any = CENTER,
    semi_axes: Any = ELLIPSE_SEMI_AXES,
    rotation: float = 0.0,
    period: float = ELLIPSE_PERIOD,
    loops: int = 1,
    dt: float = DT,
    elbow: Any = ELBOW,
    link_lengths: Any = None,
    ramp: float | None = None,
    reach_margin: float = kin.REACH_MARGIN,
    min_abs_sin_q2: float = kin.MIN_ABS_SIN_Q2,
) -> Reference:
    """An ellipse from sinusoids in x and y, started and stopped smoothly (001, Fig. 8).

    .. math::

        p(t) = c + R(\\theta) \\begin{bmatrix} a \\cos\\varphi(t) \\\\ b \\sin\\varphi(t) \\end{bmatrix},
        \\qquad \\dot\\varphi = \\omega = 2\\pi / T_p \\text{ between the ramps}

    Between the ramps this is the single-frequency reference of 001 eq. (35)
    in each Cartesian axis. The pen starts and ends at rest at
    ``c + R(theta) [a, 0]`` and turns counter-clockwise; the total phase is
    ``2 pi loops`` and the duration ``loops * period + ramp``.

    Parameters
    ----------
    center : (2,) array_like [m], optional
        Centre relative to the shoulder.
    semi_axes : (2,) array_like [m], optional
        ``(a, b)`` along the ellipse's own x and y axes, both positive.
    rotation : float [rad], optional
        Angle ``theta`` of the ellipse's x axis from the base x axis.
    period : float [s], optional
        Time of one revolution at the full rate.
    loops : int, optional
        Full revolutions (>= 1).
    dt : float [s], optional
    elbow : {"down", "up", 1, -1}, optional
    link_lengths : (l1, l2) [m] or ArmModel, optional
    ramp : float [s], optional
        Duration of each ramp of the phase rate, in (0, loops * period];
        default ``period / 2``.
    reach_margin, min_abs_sin_q2 : float, optional
        See :func:`fel_mj.arm.kinematics.check_reach`.

    Returns
    -------
    Reference
        ``name`` ``"ellipse"``; ``meta`` holds the parameters and ``omega_rad_s``.
    """
    cx, cy = _point(center, "center")
    try:
        a, b = (float(v) for v in semi_axes)
    except (TypeError, ValueError):
        raise ReferenceError_(f"semi_axes must be two positive lengths (a, b) [m], got {semi_axes!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and a > 0 and b > 0):
        raise ReferenceError_(f"semi_axes must be two positive lengths (a, b) [m], got {semi_axes!r}")
    try:
        theta = float(rotation)
    except (TypeError, ValueError):
        raise ReferenceError_(f"rotation must be an angle [rad], got {rotation!r}") from None
    if not math.isfinite(theta):
        raise ReferenceError_(f"rotation must be a finite angle [rad], got {rotation!r}")
    period = _positive(period, "period", "s")
    if isinstance(loops, bool) or not isinstance(loops, (int, np.integer)) or loops < 1:
        raise ReferenceError_(f"loops must be a whole number of revolutions >= 1, got {loops!r}")
    loops = int(loops)
    dt = _positive(dt, "dt", "s")
    if period < MIN_LOOP_SAMPLES * dt * (1 - 1e-12):  # a loop of a handful of samples is no ellipse
        raise ReferenceError_(f"period {period:g} s is {period / dt:.3g} control steps of {dt * 1e3:g} ms: too few "
                              f"samples for a loop; give at least {MIN_LOOP_SAMPLES} (period >= "
                              f"{MIN_LOOP_SAMPLES * dt:g} s)")
    ramp = period / 2 if ramp is None else _positive(ramp, "ramp", "s")
    if ramp > loops * period * (1 + 1e-12):
        raise ReferenceError_(f"ramp must be at most loops * period = {loops * period} s, got {ramp} s")
    sign = kin.elbow_sign(elbow)
    links = _links(link_lengths)

    omega = 2 * math.pi / period
    total = ellipse_duration(period, loops, ramp)
    t = _time_grid(total, dt)
    phi, phid, phidd = _ramped_phase(t, omega, ramp, total, 2 * math.pi * loops)
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    cphi, sphi = np.cos(phi), np.sin(phi)
    local = np.column_stack([a * cphi, b * sphi])
    tangent = np.column_stack([-a * sphi, b * cphi])
    pen = np.array([cx, cy]) + local @ R.T
    pd = (tangent * phid[:, None]) @ R.T
    pdd = (-local * phid[:, None] ** 2 + tangent * phidd[:, None]) @ R.T
    pd[0] = pdd[0] = pd[-1] = pdd[-1] = 0.0

    kin.check_reach(pen, links, margin=reach_margin, min_abs_sin_q2=min_abs_sin_q2, what="ellipse")
    meta = {
        "kind": "ellipse",
        "center_m": [cx, cy],
        "semi_axes_m": [a, b],
        "rotation_rad": theta,
        "period_s": period,
        "omega_rad_s": omega,
        "loops": loops,
        "ramp_s": ramp,
        "duration_s": total,
        "dt_s": dt,
        "elbow": "down" if sign > 0 else "up",
        "link_lengths_m": list(links),
        "reach_margin_m": float(reach_margin),
        "min_abs_sin_q2": float(min_abs_sin_q2),
    }
    return _finish("ellipse", dt, t, pen, pd, pdd, links, sign, meta)


# ---------------------------------------------------------------- transfers
def transfer_reference(q_from: Any, q_to: Any, *, duration: float = 1.0, dt: float = DT,
                       link_lengths: Any = None) -> Reference:
    """A smooth rest-to-rest joint-space move (the unscored return between trials).

    .. math:: q(t) = q_0 + (q_1 - q_0)\\,(10\\tau^3 - 15\\tau^4 + 6\\tau^5),\\quad \\tau = t / T

    Parameters
    ----------
    q_from, q_to : (2,) array_like [rad]
    duration : float [s], optional
    dt : float [s], optional
    link_lengths : (l1, l2) [m] or ArmModel, optional
        For the pen path (forward kinematics); by default those of ``models/twolink.xml``.

    Returns
    -------
    Reference
        ``name`` ``"transfer"``; ``pen`` is the forward kinematics of ``q``
        (no reach check: a joint-space path needs no inverse kinematics).
    """
    q0, q1 = _joint(q_from, "q_from"), _joint(q_to, "q_to")
    duration = _positive(duration, "duration", "s")
    dt = _positive(dt, "dt", "s")
    links = _links(link_lengths)
    t = _time_grid(duration, dt)
    m, md, mdd = _min_jerk(t, duration)
    dq = q1 - q0
    q = q0 + m[:, None] * dq
    qd = md[:, None] * dq
    qdd = mdd[:, None] * dq
    qd[0] = qdd[0] = qd[-1] = qdd[-1] = 0.0
    q[-1] = q1
    pen = kin.forward(q, links)
    meta = {"kind": "transfer", "q_from_rad": q0.tolist(), "q_to_rad": q1.tolist(), "duration_s": duration,
            "dt_s": dt, "link_lengths_m": list(links)}
    return Reference(name="transfer", dt=dt, t=t, pen=pen, q=q, qd=qd, qdd=qdd, meta=meta)
