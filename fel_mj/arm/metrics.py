"""Per-trial metrics, computed once after each trial from whole arrays (never per step)."""

from __future__ import annotations

import numpy as np

from fel_mj.arm.types import TrialMetrics

__all__ = ["trial_metrics", "arms_trial_metrics", "pen_error"]


def pen_error(pen: np.ndarray, pen_ref: np.ndarray) -> np.ndarray:
    """Cartesian distance between the pen and the intended path at each step.

    Parameters
    ----------
    pen, pen_ref : (N, 2) ndarray [m]

    Returns
    -------
    (N,) ndarray [m]
    """
    d = np.asarray(pen, float) - np.asarray(pen_ref, float)
    return np.hypot(d[:, 0], d[:, 1])


def trial_metrics(*, pen: np.ndarray, pen_ref: np.ndarray, q: np.ndarray, q_ref: np.ndarray,
                  tau_ff: np.ndarray, tau_fb: np.ndarray, tau: np.ndarray,
                  param_norm: float) -> TrialMetrics:
    """What one trial achieved (see :class:`~fel_mj.arm.types.TrialMetrics`).

    Parameters
    ----------
    pen, pen_ref : (N, 2) ndarray [m]
        Pen position and the intended (not prefiltered) pen path.
    q, q_ref : (N, 2) ndarray [rad]
        True joint angles and the intended joint path.
    tau_ff, tau_fb, tau : (N, 2) ndarray [N m]
        Feedforward, feedback, and applied (clipped) torque.
    param_norm : float
        Norm of the learned parameters at the end of the trial.

    Returns
    -------
    TrialMetrics
        RMS and max pen error [mm]; RMS joint error over time and joints [rad];
        feedback share ||u_fb|| / (||u_ff|| + ||u_fb||) with 2-norms over the
        trial (1 for feedback alone); parameter norm; torque peak [N m].
    """
    dist = pen_error(pen, pen_ref)
    ej = np.asarray(q_ref, float) - np.asarray(q, float)
    nff = float(np.linalg.norm(tau_ff))
    nfb = float(np.linalg.norm(tau_fb))
    share = nfb / (nff + nfb) if (nff + nfb) > 0 else 0.0
    return TrialMetrics(
        pen_error_rms_mm=float(np.sqrt(np.mean(dist ** 2)) * 1e3),
        pen_error_max_mm=float(dist.max() * 1e3),
        joint_error_rms_rad=float(np.sqrt(np.mean(ej ** 2))),
        feedback_share=share,
        param_norm=float(param_norm),
        torque_peak=float(np.abs(tau).max()),
    )


def arms_trial_metrics(*, pen: np.ndarray | None, pen_ref: np.ndarray, q: np.ndarray, q_ref: np.ndarray,
                       tau_ff: np.ndarray, tau_fb: np.ndarray, tau: np.ndarray,
                       param_norm: np.ndarray, dist: np.ndarray | None = None) -> list[TrialMetrics]:
    """:func:`trial_metrics` of N arms of one task at once, from time-major arrays (the batched engine).

    The same definitions, reduced over the time (and joint) axes, so a batch needs no per-arm
    copies; ``tests/test_loop.py`` checks it against :func:`trial_metrics` arm by arm.

    Parameters
    ----------
    pen : (n, N, 2) ndarray [m], or None with ``dist``
    pen_ref : (n, 2) ndarray [m]
        The intended pen path, shared by the arms.
    q : (n, N, 2) ndarray [rad]
    q_ref : (n, 2) ndarray [rad]
    tau_ff, tau_fb, tau : (n, N, 2) ndarray [N m]
    param_norm : (N,) array_like
    dist : (n, N) ndarray [m], optional
        The pen error itself, when it is known already (the supervisor's checks computed it).

    Returns
    -------
    list of TrialMetrics, one per arm.
    """
    # sums of squares as einsum (one pass, no temporary): 6x faster than square().sum(axis=(0, 2)) at N = 256
    if dist is None:
        pr = np.asarray(pen_ref, float)
        dist = np.hypot(pen[..., 0] - pr[:, None, 0], pen[..., 1] - pr[:, None, 1])   # (n, N)
    ej = np.asarray(q_ref, float)[:, None, :] - q
    nff = np.sqrt(np.einsum("knj,knj->n", tau_ff, tau_ff))
    nfb = np.sqrt(np.einsum("knj,knj->n", tau_fb, tau_fb))
    tot = nff + nfb
    share = np.divide(nfb, tot, out=np.zeros_like(tot), where=tot > 0)
    rms_mm = np.sqrt(np.einsum("kn,kn->n", dist, dist) / dist.shape[0]) * 1e3
    max_mm = dist.max(axis=0) * 1e3
    joint = np.sqrt(np.einsum("knj,knj->n", ej, ej) / (ej.shape[0] * ej.shape[2]))
    peak = np.maximum(tau.max(axis=(0, 2)), -tau.min(axis=(0, 2)))
    pn = np.broadcast_to(np.asarray(param_norm, float), rms_mm.shape)
    return [TrialMetrics(pen_error_rms_mm=float(rms_mm[j]), pen_error_max_mm=float(max_mm[j]),
                         joint_error_rms_rad=float(joint[j]), feedback_share=float(share[j]),
                         param_norm=float(pn[j]), torque_peak=float(peak[j])) for j in range(rms_mm.shape[0])]
