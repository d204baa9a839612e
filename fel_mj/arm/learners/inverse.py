"""Identification of the inverse dynamics from the measured motion: direct inverse modelling.

Not feedback-error learning. ``direct-inverse`` fits the torque that was applied, u_ff + u_fb, to
the motion the arm was measured to make: what Kawato called *direct inverse modelling*, the scheme
FEL was proposed to replace, and what control engineers call closed-loop identification of the
inverse dynamics. Torque from any source would give the same fit; u_fb enters only as part of it.
It is kept as the baseline every FEL learner is compared with, and made consistent under real
sensing:

- **No acceleration is measured.** The regressor is the filtered one of Slotine & Li
  ("Composite adaptive control of robot manipulators", Automatica 25(4), 1989): for a basis
  affine in the acceleration, T(q) q'' is rewritten with the product rule on the control grid,

  .. math::

      T(q_k)\\, a_k = \\frac{T(q_{k+1}) v_{k+1} - T(q_k) v_k}{\\Delta t}
                     - \\frac{T(q_{k+1}) - T(q_k)}{\\Delta t}\\, v_{k+1}

  (exact for the sampled v_k, a_k = (v_{k+1} - v_k)/dt), and both sides of tau = Y theta pass
  through the same zero-phase low-pass F (Butterworth, forward and backward): F[Y] theta = F[tau]
  holds for any linear filter. The measured velocity is differenced once, inside a filter; the
  angle is never differenced twice.
- **Instrumental variables** (``estimator="iv"``, default; Soderstrom & Stoica, *System
  Identification*, 1989, ch. 8): sensor noise enters the measured regressor *and*, through the
  feedback, the torque, so least squares is biased (the errors-in-variables problem of closed-loop
  identification). The same filtered regressor of the *plan* (noise-free, known before the trial,
  correlated with the true motion, not with the noise) is the instrument: the two-stage least
  squares estimate over every trial learned,

  .. math::

      \\theta = \\big(S_{z\\phi}^T S_{zz}^{-1} S_{z\\phi} + R\\big)^{-1} S_{z\\phi}^T S_{zz}^{-1} S_{zy},
      \\qquad S_{ab} = \\textstyle\\sum_{\\text{trials}} \\sum_k a_k b_k^T,

  with z the plan's row, phi the measured one, y = F[tau] and R a ridge (relative) plus a Gaussian
  prior. ``estimator="ls"`` is ordinary least squares (z = phi): the biased baseline.

The feedforward is u_ff = Y(plan) theta (the basis's regressor of the sampled plan), fixed within
a trial. It reads no model.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

from fel_mj._check import finite_number
from fel_mj.arm.learners.base import TrialSignals, register_learner
from fel_mj.arm.learners.bases import nonnegative_mask
from fel_mj.arm.learners.nonlinear import _DEFAULT, BasisLearner, bounded_solve
from fel_mj.errors import ConfigError

__all__ = ["DirectInverse", "ESTIMATORS"]

#: The estimators of :class:`DirectInverse` (``estimator=``).
ESTIMATORS = ("iv", "ls")


@register_learner
class DirectInverse(BasisLearner):
    """Direct inverse modelling: the applied torque fitted to the measured motion (identification, not FEL).

    See the module docstring for the regressor and the estimators.

    Parameters
    ----------
    estimator : {"iv", "ls"}
        Instrumental variables with the plan as instrument (default), or least squares.
    cutoff : float [Hz]
        Corner of the zero-phase low-pass F applied to both sides (default 20 Hz).
    regularization : float
        Ridge relative to the mean eigenvalue of the normal matrix (default 1e-6): the directions
        no trial excites stay at zero.
    basis : "revolute"
        A basis affine in the acceleration (``rff`` is not: its features are not linear in q'').
    time_scale, harmonics, base_angle, friction_v0 : see :class:`~fel_mj.arm.learners.bases.RevoluteBasis`
    """

    name = "direct-inverse"

    def __init__(self, *, estimator: str = "iv", cutoff: float = 20.0, regularization: float = 1e-6,

                 basis="lagrangian", time_scale=_DEFAULT, harmonics=_DEFAULT,
                 base_angle=_DEFAULT, friction_v0=_DEFAULT, stribeck=_DEFAULT, **kw) -> None:
        if estimator not in ESTIMATORS:
            raise ConfigError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {estimator!r}")
        self.estimator = estimator
        self.cutoff = finite_number(cutoff, "cutoff", strict=True, must="must be a positive frequency [Hz]")
        self.regularization = finite_number(regularization, "regularization", strict=True,
                                            must="must be a positive number")
        # Coulomb friction only by default: a Stribeck column is a function of the measured velocity near
        # rest, where a quantized angle's difference is mostly noise (and no instrument undoes a nonlinear
        # function of a noisy regressor)
        opts = dict(friction_v0=friction_v0, stribeck=() if stribeck is _DEFAULT else stribeck)
        if basis == "revolute":
            opts.update(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle)
        elif any(v is not _DEFAULT for v in (time_scale, harmonics, base_angle)):
            raise ConfigError(f"basis {basis!r} takes no option time_scale, harmonics or base_angle")
        self._init_basis(basis, opts)
        if not self.basis.affine_in_acceleration:
            raise ConfigError(f"direct-inverse needs a basis affine in the acceleration (revolute), "
                              f"got {self.basis.name!r}")
        super().__init__(**kw)
        self._theta = self.p["theta"]
        self._nonneg = nonnegative_mask(self.basis)

    def param_shapes(self):
        p = self.n_params
        return {"theta": (p,), "s_zz": (p, p), "s_zphi": (p, p), "s_zy": (p,)}

    def param_norm(self):
        return np.sqrt(np.square(self._theta).sum(axis=1))

    def options(self):
        return {"estimator": self.estimator, "cutoff": self.cutoff, "regularization": self.regularization,
                **self.basis.options(), "param_names": self.basis.param_names()}

    def reset(self, dt):
        super().reset(dt)
        nyq = 0.5 / self.dt
        if not self.cutoff < nyq:
            raise ConfigError(f"cutoff must be below the Nyquist frequency {nyq:g} Hz, got {self.cutoff:g}")
        self._filter = butter(2, self.cutoff / nyq)

    def prepare(self, reference, *, learn):
        target = super().prepare(reference, learn=learn)
        Y = self.regressor(reference)
        self._plan = self._plan_of(self._theta, Y)
        return target

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]

    # ------------------------------------------------------------------ the fit
    def filtered_rows(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The acceleration-free regressor of samples k = 0..N-2 of (q, v), before the filter, (N-1, 2, p).

        With Y = A(q) q'' + B(q, q') (the basis affine in the acceleration), the acceleration part by
        the product rule on the grid (module docstring), B at sample k.
        """
        b = self.basis
        dt = self.dt
        A = b.acceleration_matrix(q)                                     # (N, 2, p, 2)
        B = b.regressor(q, v, np.zeros_like(v))                          # (N, 2, p)
        Av = np.einsum("nipj,nj->nip", A, v)                             # A(q_k) v_k
        dA = (A[1:] - A[:-1]) / dt
        acc = (Av[1:] - Av[:-1]) / dt - np.einsum("nipj,nj->nip", dA, v[1:])
        return B[:-1] + acc

    def _filt(self, x: np.ndarray) -> np.ndarray:
        bb, aa = self._filter
        return filtfilt(bb, aa, x, axis=0)

    def end_trial(self, signals: TrialSignals) -> None:
        ref = signals.reference
        self._record_excitation(ref)
        d = self.delay
        s = ref.sampled
        p = self.n_params
        # the instrument: the same rows of the plan (noise-free), samples 0..N-2
        Zr = self.filtered_rows(np.asarray(ref.q, float), np.asarray(s.qd, float))
        for a in range(self.n_arms):
            q = np.asarray(signals.q, float)[:, a]
            v = np.asarray(signals.qd, float)[:, a]  # the sensing stage's velocity, differenced once below
            tau = np.asarray(signals.u_ff, float)[:, a] + np.asarray(signals.u_fb, float)[:, a]
            # seen q(k) is the true q(k - d): the torque of step k moved the arm from q(k) (seen at k + d)
            n = q.shape[0] - d
            if n < 20:
                continue
            P = self.filtered_rows(q[d:], v[d:])                # (n - 1, 2, p)
            y = tau[: n - 1]
            Z = Zr[: n - 1]
            F = self._filt
            Pf = F(P.reshape(n - 1, -1)).reshape(-1, p)
            yf = F(y).reshape(-1)
            Zf = F(Z.reshape(n - 1, -1)).reshape(-1, p) if self.estimator == "iv" else Pf
            m = Pf.shape[0]
            self.p["s_zz"][a] += Zf.T @ Zf / m
            self.p["s_zphi"][a] += Zf.T @ Pf / m
            self.p["s_zy"][a] += Zf.T @ yf / m
            self._theta[a] = self._solve(a)

    def _solve(self, a: int) -> np.ndarray:
        szz, szp, szy = self.p["s_zz"][a], self.p["s_zphi"][a], self.p["s_zy"][a]
        p = self.n_params
        lam = np.trace(szz) / p
        if not lam > 0:
            return self._theta[a]
        W = np.linalg.inv(szz + 1e-12 * lam * np.eye(p))        # 2SLS weight (Z^T Z)^-1
        G = szp.T @ W @ szp                                     # normal matrix of the projected regressor
        g = szp.T @ W @ szy
        mu = np.trace(G) / p
        # the dry friction >= 0, as in nl-mimo-fel (a path that barely excites a column cannot drive it unphysical)
        return bounded_solve(G + self.regularization * mu * np.eye(p), g, self._nonneg)
