"""How the closed loop turns a feedforward error into the teaching signal u_fb.

In feedback-error learning the teaching signal is the feedback command, and it is a *filtered*
image of the torque the feedforward gets wrong (000 Section 3, with G = P^-1 and K1 = K_fb):

.. math::

    u_{fb} = L_0\\,\\delta, \\qquad L_0 = K_1 (G + K_1)^{-1}, \\qquad \\delta = \\tau^*(q_d) - u_{ff}

(000 eq. (25): the learning loop converges when L0 is strictly positive real, Theorem 1; in the
MIMO case, He L0(jw) = L0(jw) + L0(jw)^H > 0). On the arm, G is the inverse dynamics linearised
about the plan, a time-varying second-order system. Along a plan of N control steps with the
learner's own model of it (inertia J_a, damping J_v, stiffness J_q, each (N, 2, 2), from
:meth:`Basis.linearize <fel_mj.arm.learners.bases.Basis.linearize>` of its parameters), the fixed
PD gains and the sensor delay of d steps, the error e = q_d - q obeys, sampled as MuJoCo's
semi-implicit integrator steps it (v(k) = (e(k) - e(k-1)) / dt, a(k) = (v(k+1) - v(k)) / dt),

.. math::

    J_a(k)\\, a(k) + J_v(k)\\, v(k) + J_q(k)\\, e(k) + u_{fb}(k) = \\delta(k), \\qquad
    u_{fb}(k) = K_P\\, e(k - d) + K_D\\, v(k - d),

from rest (e = 0 before the segment). :func:`feedback_response` solves it for many inputs delta at
once: written for the unknowns e(1..N) it is one block-banded, nearly lower-triangular system
(bandwidth 2 d + 5 below the diagonal, one above), which LAPACK's banded solver factors once for
every column.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_banded

__all__ = ["feedback_response", "loop_matrix"]


def loop_matrix(Ja: np.ndarray, Jv: np.ndarray, Jq: np.ndarray, kp, kd, delay: int, dt: float):
    """The banded matrix of the sampled error dynamics (module docstring), LAPACK band storage.

    Returns
    -------
    ab : (l + u + 1, 2 N) ndarray, (l, u) : tuple
        For :func:`scipy.linalg.solve_banded`; the unknowns are ordered e_0(1), e_1(1), e_0(2), ...
    """
    n = Ja.shape[0]
    d = int(delay)
    lo, up = 2 * d + 5, 1
    ab = np.zeros((lo + up + 1, 2 * n))
    k = np.arange(n)
    idt, idt2 = 1.0 / dt, 1.0 / (dt * dt)
    kp = np.asarray(kp, float)
    kd = np.asarray(kd, float)

    def put(i: int, shift: int, j: int, vals) -> None:
        # equation (k, joint i) times the unknown e_j(k + 1 + shift)
        row = 2 * k + i
        col = 2 * (k + shift) + j
        ok = col >= 0
        ab[up + row[ok] - col[ok], col[ok]] += np.broadcast_to(vals, (n,))[ok]

    for i in range(2):
        for j in range(2):
            put(i, 0, j, Ja[:, i, j] * idt2)                                          # e(k + 1)
            put(i, -1, j, -2.0 * Ja[:, i, j] * idt2 + Jv[:, i, j] * idt + Jq[:, i, j])  # e(k)
            put(i, -2, j, Ja[:, i, j] * idt2 - Jv[:, i, j] * idt)                     # e(k - 1)
        put(i, -d - 1, i, kp[i] + kd[i] * idt)                                        # e(k - d)
        put(i, -d - 2, i, -kd[i] * idt)                                               # e(k - d - 1)
    return ab, (lo, up)


def feedback_response(Ja: np.ndarray, Jv: np.ndarray, Jq: np.ndarray, kp, kd, delay: int, dt: float,
                      inputs: np.ndarray) -> np.ndarray:
    """u_fb's answer to torque mismatches along a plan, through the linearised closed loop.

    Parameters
    ----------
    Ja, Jv, Jq : (N, 2, 2) ndarray
        The model's inertia [kg m^2], damping [N m s/rad] and stiffness [N m/rad] along the plan.
    kp, kd : (2,) array_like
        The fixed PD gains [N m/rad], [N m s/rad].
    delay : int
        The sensor delay in control steps (the feedback compares e(k - d)).
    dt : float [s]
    inputs : (N, 2, C) ndarray [N m]
        C torque-mismatch sequences delta (e.g. one regressor column each).

    Returns
    -------
    (N, 2, C) ndarray [N m]
        The feedback torque u_fb each of them makes.
    """
    n = Ja.shape[0]
    c = inputs.shape[2]
    d = int(delay)
    ab, lu = loop_matrix(Ja, Jv, Jq, kp, kd, d, dt)
    x = solve_banded(lu, ab, inputs.reshape(2 * n, c), overwrite_ab=True, check_finite=False)
    e = np.zeros((n + 2, 2, c))      # e[m + 1] = e(m), m = -1 .. N; e(-1) = e(0) = 0 (rest)
    e[2:] = x.reshape(n, 2, c)[: n]  # e(1) .. e(N)
    e = e[: n + 1]                   # e(-1) .. e(N - 1)
    out = np.zeros((n, 2, c))
    if d < n:
        cur = e[1: n + 1 - d]        # e(k - d), k = d .. N - 1
        prev = e[: n - d]            # e(k - d - 1)
        kp = np.asarray(kp, float)[None, :, None]
        kd = np.asarray(kd, float)[None, :, None]
        out[d:] = kp * cur + kd * (cur - prev) / dt
    return out
