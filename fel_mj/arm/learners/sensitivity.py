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


def _forward(Ainv, C1, C2, kpd, kdt, kp, kd, dt, d, inputs, E, out):  # pragma: no cover - compiled by numba
    """The sampled error dynamics stepped forward (E[m + d + 2] = e(m), zeros before), and u_fb: see loop_matrix."""
    n = inputs.shape[0]
    nc = inputs.shape[2]
    for k in range(n):
        for c in range(nc):
            r0 = inputs[k, 0, c]
            r1 = inputs[k, 1, c]
            a0 = E[k + d + 2, 0, c]
            a1 = E[k + d + 2, 1, c]          # e(k)
            b0 = E[k + d + 1, 0, c]
            b1 = E[k + d + 1, 1, c]          # e(k - 1)
            r0 -= C1[k, 0, 0] * a0 + C1[k, 0, 1] * a1 + C2[k, 0, 0] * b0 + C2[k, 0, 1] * b1
            r1 -= C1[k, 1, 0] * a0 + C1[k, 1, 1] * a1 + C2[k, 1, 0] * b0 + C2[k, 1, 1] * b1
            r0 -= kpd[0] * E[k + 2, 0, c] - kdt[0] * E[k + 1, 0, c]     # the feedback on e(k - d), e(k - d - 1)
            r1 -= kpd[1] * E[k + 2, 1, c] - kdt[1] * E[k + 1, 1, c]
            E[k + d + 3, 0, c] = Ainv[k, 0, 0] * r0 + Ainv[k, 0, 1] * r1   # e(k + 1)
            E[k + d + 3, 1, c] = Ainv[k, 1, 0] * r0 + Ainv[k, 1, 1] * r1
            out[k, 0, c] = kp[0] * E[k + 2, 0, c] + kd[0] * (E[k + 2, 0, c] - E[k + 1, 0, c]) / dt
            out[k, 1, c] = kp[1] * E[k + 2, 1, c] + kd[1] * (E[k + 2, 1, c] - E[k + 1, 1, c]) / dt


_COMPILED: list = []


def _compiled():
    """The numba-compiled :func:`_forward` (cached on disk outside the checkout), or None without numba."""
    if not _COMPILED:
        try:
            import os
            import sys
            import warnings

            from fel_mj.lti.loop import numba_cache_dir

            if "numba" not in sys.modules:   # numba reads its cache folder once, when it is imported
                os.environ.setdefault("NUMBA_CACHE_DIR", numba_cache_dir())
            import numba

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _COMPILED.append(numba.njit(cache=True, nogil=True)(_forward))
        except ImportError:  # pragma: no cover - numba is a dependency; without it the banded solver runs
            _COMPILED.append(None)
    return _COMPILED[0]


def feedback_response(Ja: np.ndarray, Jv: np.ndarray, Jq: np.ndarray, kp, kd, delay: int, dt: float,
                      inputs: np.ndarray, *, method: str = "auto") -> np.ndarray:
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
    method : {"auto", "forward", "banded"}
        ``"forward"``: the rows stepped forward in a numba kernel (the system is lower triangular but
        for each step's 2 x 2 inertia block); ``"banded"``: LAPACK's banded solver on the same matrix;
        ``"auto"`` (default): forward where numba is there.

    Returns
    -------
    (N, 2, C) ndarray [N m]
        The feedback torque u_fb each of them makes.
    """
    n = Ja.shape[0]
    c = inputs.shape[2]
    d = int(delay)
    kernel = _compiled() if method in ("auto", "forward") else None
    if kernel is not None:  # forward substitution, the same arithmetic as the banded system's rows
        idt, idt2 = 1.0 / dt, 1.0 / (dt * dt)
        A = Ja * idt2
        det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
        if not np.all(np.abs(det) > 0):
            raise np.linalg.LinAlgError("singular inertia in the loop model")
        Ainv = np.empty_like(A)
        Ainv[:, 0, 0], Ainv[:, 1, 1] = A[:, 1, 1] / det, A[:, 0, 0] / det
        Ainv[:, 0, 1], Ainv[:, 1, 0] = -A[:, 0, 1] / det, -A[:, 1, 0] / det
        C1 = -2.0 * A + Jv * idt + Jq
        C2 = A - Jv * idt
        kp_, kd_ = np.asarray(kp, float), np.asarray(kd, float)
        E = np.zeros((n + d + 3, 2, c))
        out = np.empty((n, 2, c))
        kernel(np.ascontiguousarray(Ainv), np.ascontiguousarray(C1), np.ascontiguousarray(C2), kp_ + kd_ * idt,
               kd_ * idt, kp_, kd_, float(dt), d, np.ascontiguousarray(inputs, dtype=float), E, out)
        return out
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
