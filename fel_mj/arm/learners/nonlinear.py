"""The nonlinear MIMO-FEL: features of the plan, taught by u_fb alone, parameters that converge.

The linear MIMO-FEL (:class:`~fel_mj.arm.learners.fel.MimoFel`, 001) learns u_ff = Theta eta
with eta the derivatives of the prefiltered reference: a linear Q cannot represent an arm whose
inertia depends on its configuration. The learners here take u_ff = Y(plan) theta with the wider
regressors of :mod:`fel_mj.arm.learners.bases` (what each assumes is said there), and learn
theta from the feedback torque u_fb, the teaching signal of feedback-error learning
(001 eq. (7), Kawato): they never regress on the measured motion.

- ``nl-mimo-fel`` (:class:`NonlinearMimoFel`): trial-wise. During a trial u_ff is a fixed plan;
  after it, a Gauss-Newton step on the teaching signal through the learner's *own* model of the
  learning loop (:mod:`fel_mj.arm.learners.sensitivity`), and the steps of every trial combined by
  their information. Default.
- ``nl-mimo-fel-online`` (:class:`OnlineNonlinearMimoFel`): the same regressor under the online
  law of 001 eq. (7) with the excitation gain of the current reference, kept to measure what the
  law, not the features, does.

Neither reads the model: this module imports only numpy, scipy, fel_mj.lti and
fel_mj.arm.learners. The measured comparison is in docs/learners.md.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.signal import butter, filtfilt

from fel_mj._check import finite_number
from fel_mj.arm.learners.base import Learner, TrialSignals, register_learner
from fel_mj.arm.learners.bases import Basis, RevoluteBasis, make_basis, nonnegative_mask, stribeck_mask
from fel_mj.arm.learners.fel import _OnlineFel, excitation_gain
from fel_mj.arm.learners.sensitivity import feedback_response
from fel_mj.errors import ConfigError
from fel_mj.lti.excitation import DEFAULT_RANK_RTOL, Excitation

__all__ = ["NonlinearMimoFel", "OnlineNonlinearMimoFel", "NL_LAWS", "bounded_solve", "excitation_of", "unexcited_share",
           "nonlinear_features", "feature_names", "BasisLearner"]

#: The trial-wise laws of :class:`NonlinearMimoFel` (``law=``).
NL_LAWS = ("gauss-newton", "fel")

_DEFAULT = object()  # "the basis's own default" for a basis option


def feature_names(harmonics: int = 1, base_angle: bool = False, friction: bool = False) -> list[str]:
    """Names of the shared motion columns of the revolute basis (one row of Y), in order."""
    b = RevoluteBasis(harmonics=harmonics, base_angle=base_angle, friction_v0=None)
    names = [n.split(":", 1)[1] for n in b.param_names()[: b.n_row]]
    return names + (["tanh(qd1/v0)", "tanh(qd2/v0)"] if friction else [])


def nonlinear_features(states: np.ndarray, *, time_scale: float = 0.1, harmonics: int = 1,
                       base_angle: bool = False, friction_v0: float | None = None) -> np.ndarray:
    """The revolute basis's shared feature rows phi(k) of stacked states [q, q', q''] (N, 3, 2).

    ``[1, cos h q2, sin h q2] (x) [tau_c^2 q'', tau_c q', tau_c^2 q' q' products]`` (7 (1 + 2 H
    + 2 base_angle) columns), and with ``friction_v0`` the two columns tanh(q'_j / v0) (both
    joints' velocities, as one shared row). See :class:`~fel_mj.arm.learners.bases.RevoluteBasis`.
    """
    b = RevoluteBasis(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle, friction_v0=None)
    phi = b.row_features(states[:, 0], states[:, 1], states[:, 2])
    if friction_v0 is not None:
        phi = np.concatenate([phi, np.tanh(states[:, 1] / float(friction_v0))], axis=1)
    return np.ascontiguousarray(phi)


def excitation_of(M: np.ndarray, rtol: float = DEFAULT_RANK_RTOL) -> Excitation:
    """The :class:`~fel_mj.lti.excitation.Excitation` of a correlation matrix M (001 eqs. (22)-(23))."""
    lam, vec = np.linalg.eigh(M)
    lam, vec = np.clip(lam[::-1], 0.0, None), vec[:, ::-1]
    idx = np.argmax(np.abs(vec), axis=0)
    vec = vec * np.sign(vec[idx, np.arange(vec.shape[1])])
    rank = int(np.count_nonzero(lam > rtol * lam[0])) if lam[0] > 0 else 0
    return Excitation(M=M, eigenvalues=lam, R=vec, rank=rank, rtol=float(rtol))


def unexcited_share(ex: Excitation, phi: np.ndarray) -> float:
    """The share of a path's regressor energy in directions a training set did not excite (001 Theorem 1).

    ``sum |phi R_2|^2 / sum |phi|^2`` with R_2 the unexcited eigenvectors of the training set's M
    and phi the path's regressor rows ((N, p), or (N, 2, p) for both joints): the part of the new
    path's regressor along which the learned parameters were never taught (001 eq. (32): Omega_2
    stays put).
    """
    phi = np.asarray(phi).reshape(-1, ex.M.shape[0])
    _, rho2 = ex.rho(phi)  # 001 eqs. (24)-(25)
    tot = float(np.sum(phi * phi))
    return float(np.sum(rho2 * rho2)) / tot if tot > 0 else 0.0


class BasisLearner(Learner):
    """What the regressor learners share: a basis, the regressor of the sampled plan, the excitation record.

    The regressor is taken on the plan as the sampled loop follows it (q_d(k), the backward
    difference v(k), the acceleration over the step a(k): :class:`~fel_mj.arm.types.SampledPlan`),
    once per reference (cached), never on measured signals.
    """

    online = False

    def _init_basis(self, basis, basis_options: dict[str, Any]) -> None:
        if isinstance(basis, Basis):
            self.basis = basis
        else:
            self.basis = make_basis(basis, **{k: v for k, v in basis_options.items() if v is not _DEFAULT})
        self.n_params = self.basis.n_params
        self._cache: dict[int, tuple[Any, np.ndarray]] = {}
        self._gram = np.zeros((self.n_params, self.n_params))   # 001 eq. (22) M, summed over learned segments
        self._grams: dict[int, tuple[Any, np.ndarray]] = {}
        self._learned_segments: list[str] = []

    def regressor(self, reference) -> np.ndarray:
        """Y (N, 2, p) of a reference's sampled plan (cached per reference object)."""
        hit = self._cache.get(id(reference))
        if hit is not None and hit[0] is reference:
            return hit[1]
        s = reference.sampled
        Y = self.basis.regressor(reference.q, s.qd, s.qdd)
        Y.setflags(write=False)
        if len(self._cache) >= 16:
            self._cache.clear()
        self._cache[id(reference)] = (reference, Y)
        return Y

    def features(self, reference) -> tuple[np.ndarray, None]:
        """(Y (N, 2, p), None): the regressor of the plan, for the study's excitation report."""
        return self.regressor(reference), None

    def _record_excitation(self, reference) -> None:
        """Add the segment's 001 eq. (22) M to the training record (computed once per reference, for the report)."""
        hit = self._grams.get(id(reference))
        if hit is None or hit[0] is not reference:
            f = self.regressor(reference).reshape(-1, self.n_params)
            hit = (reference, f.T @ f * (reference.dt / max(reference.duration, reference.dt)))
            if len(self._grams) >= 16:
                self._grams.clear()
            self._grams[id(reference)] = hit
        self._gram += hit[1]
        self._learned_segments.append(str(reference.name))

    def training_excitation(self, rtol: float = DEFAULT_RANK_RTOL) -> Excitation:
        """001's M over every segment this learner has learned on (the plan's regressor), eigen-decomposed.

        001 Theorem 1: only the directions with lambda_i > 0 are taught.
        """
        return excitation_of(self._gram.copy(), rtol)

    def diagnostics(self) -> dict[str, Any]:
        """JSON-serializable: the training set's excitation (eigenvalues, rank, condition)."""
        ex = self.training_excitation()
        lam = ex.eigenvalues
        return {"segments_learned": len(self._learned_segments),
                "segments": sorted(set(self._learned_segments)),
                "excitation_rank": ex.rank, "excitation_size": ex.size,
                "relative_eigenvalues": ex.relative_eigenvalues.tolist(),
                "lambda_min_over_max": float(lam[-1] / lam[0]) if lam[0] > 0 else 0.0}

    def _plan_of(self, theta: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return np.einsum("ap,kjp->kaj", theta, Y)  # (N, n_arms, 2): u_ff = Y theta per arm

    @staticmethod
    def _gains(signals: TrialSignals, a: int) -> tuple[np.ndarray, np.ndarray]:
        if signals.kp is None or signals.kd is None:
            raise ConfigError("this learner models the feedback loop: the trial's signals must carry the PD gains "
                              "(kp, kd), as fel_mj's loops give them")
        return np.asarray(signals.kp, float)[a], np.asarray(signals.kd, float)[a]


@register_learner
class NonlinearMimoFel(BasisLearner):
    """Nonlinear MIMO-FEL: u_ff = Y(plan) theta, taught by u_fb, a Gauss-Newton gain through its own loop model.

    .. math::

        u_{ff}(k) = Y_d(k)\\,\\theta_j \\qquad\\text{(trial j, fixed within it)}

        \\hat\\theta_j = \\theta_j + \\big(S_j^T S_j + \\epsilon\\bar\\lambda I\\big)^{-1} S_j^T u_{fb,j},
        \\qquad S_j = \\frac{\\partial u_{fb}}{\\partial \\delta}\\, Y_d \\Big|_{\\text{model } \\hat\\theta_j}

        \\theta_{j+1} = \\Big(\\sum_{i \\le j} W_i + \\sigma_0^{-2} I\\Big)^{-1} \\sum_{i \\le j} W_i \\hat\\theta_i,
        \\qquad W_i = \\frac{N}{s_i^2}\\big(S_i^T S_i + \\epsilon \\bar\\lambda I\\big)

    **Features from the plan.** Y_d is the basis's regressor of the plan on the control grid
    (q_d, v, a: :class:`~fel_mj.arm.types.SampledPlan`), known before the trial and noise-free.

    **Teaching signal u_fb** (001 eq. (7), Kawato). The feedback answers a feedforward error
    delta = tau*(q_d) - Y_d theta through the closed loop, u_fb = L0 delta with
    L0 = K1 (G + K1)^-1 (000 eq. (25)): a filtered error, not the error itself. The plain
    trial-wise law (``law="fel"``: theta += gain (A + eps I)^-1 mean(u_fb Y_d^T), A the plan's
    information accumulated over the trials, 001 eq. (7) integrated over a trial) converges when
    L0 is strictly positive real over the band the features occupy (000 Theorem 1 in its MIMO
    form, He L0(jw) > 0), but only as fast as L0's lag lets it. The default
    (``law="gauss-newton"``) instead pairs u_fb with S, the regressor passed through the
    learner's *own* linearised model of the loop: its inertia, damping and friction along the
    plan from d(Y theta)/d(q'', q', q) of its parameters (:meth:`Basis.linearize`), the fixed PD
    gains and the told delay (:func:`~fel_mj.arm.learners.sensitivity.feedback_response`). The
    model that makes S is the one being estimated, so the step is iterated to self-consistency
    (``iterations``): hat theta_j is then the parameter vector whose own closed loop explains
    the trial's u_fb. With u_fb = 0 nothing moves. The first trial, with nothing learned yet
    (no positive inertia to model the loop with), starts from S = Y_d (L0 = I) and a strong
    regularisation that the iteration relaxes.

    **Combined by their information.** Each trial's estimate enters with its information
    W_i = N (S^T S + eps I) / s_i^2, s_i^2 the mean square of the u_fb it did not explain (noise,
    and what the model cannot represent): recursive least squares in batch form (Ljung &
    Soderstrom 1983), so the parameters converge as the trials accumulate, noise averages out,
    and what one character taught is kept while the next one is learned. sigma_0 (``prior_std``)
    is a Gaussian prior on theta (in the basis's units), which holds the directions that no
    trial excites at zero: 001 Theorem 1's Omega_2 stays put. The dry-friction coefficients are
    projected onto >= 0 after each update (:func:`~fel_mj.arm.learners.bases.nonnegative_mask`).

    **When it converges.** The Gauss-Newton iteration converges where the model's loop is close
    enough to the arm's that I - (S^T S)^-1 S^T S_true has spectral radius below one, the
    trial-domain analogue of ILC's |1 - L T| < 1 (Bristow et al. 2006, eq. (12)); the plain law
    where He L0 > 0 on the features' band. ``scripts/fel_convergence.py`` measures both on the arm.

    Parameters
    ----------
    basis : {"revolute", "rff"} or Basis
        See :mod:`fel_mj.arm.learners.bases` (default "revolute").
    law : {"gauss-newton", "fel"}
    gain : float in (0, 2]
        Relaxation of the step (default 1).
    regularization : float
        eps, relative to the mean eigenvalue of S^T S (default 1e-7).
    prior_std : float
        sigma_0 of the prior on theta (default 1).
    iterations : int
        Self-consistency iterations of a warm trial's Gauss-Newton step (default 2; a cold start adds its
        relaxation of the regularisation).
    lead : int
        ``law="fel"`` only: u_fb(k + d + lead) answers u_ff(k) (a phase lead of the filtered error).
    teach_cutoff : float [Hz] or None
        A zero-phase low-pass (Butterworth, order 2, forward and backward) applied alike to u_fb and
        to S before the fit: linear and on both sides, it keeps u_fb = S delta, but drops the sensor
        noise the PD passes into u_fb above the band a character's motion occupies (default 10 Hz;
        None: none).
    time_scale, harmonics, base_angle, friction_v0 :
        Options of the revolute basis (default friction_v0 = 2 mrad/s: Coulomb friction is learned).
    n_features, length_scale, scales, seed :
        Options of the ``rff`` basis.
    """

    name = "nl-mimo-fel"

    def __init__(self, *, basis="lagrangian", law: str = "gauss-newton", gain: float = 1.0,
                 regularization: float = 1e-7, prior_std: float = 1.0, iterations: int = 2, lead: int = 0,
                 teach_cutoff: float | None = 10.0, projection: str = "clip",
                 time_scale=_DEFAULT, harmonics=_DEFAULT, base_angle=_DEFAULT, friction_v0=_DEFAULT,
                 stribeck=_DEFAULT, n_features=_DEFAULT, length_scale=_DEFAULT, scales=_DEFAULT, seed=_DEFAULT,
                 **kw) -> None:
        if law not in NL_LAWS:
            raise ConfigError(f"law must be one of {', '.join(NL_LAWS)}, got {law!r}")
        self.law = law
        self.gain = finite_number(gain, "gain", strict=True, must="must be a number in (0, 2]")
        if not self.gain <= 2:
            raise ConfigError(f"gain must be a number in (0, 2], got {gain!r}")
        self.regularization = finite_number(regularization, "regularization", strict=True,
                                            must="must be a positive number")
        self.prior_std = finite_number(prior_std, "prior_std", strict=True, must="must be a positive number")
        if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or not 1 <= iterations <= 50:
            raise ConfigError(f"iterations must be an integer from 1 to 50, got {iterations!r}")
        self.iterations = int(iterations)
        if isinstance(lead, bool) or not isinstance(lead, (int, np.integer)) or lead < 0:
            raise ConfigError(f"lead must be an integer number of samples >= 0, got {lead!r}")
        self.lead = int(lead)
        if projection not in ("clip", "none"):
            raise ConfigError(f"projection must be 'clip' or 'none', got {projection!r}")
        self.projection = projection
        self.teach_cutoff = None if teach_cutoff is None else finite_number(
            teach_cutoff, "teach_cutoff", strict=True, must="must be a positive frequency [Hz] or None")
        name = basis if isinstance(basis, str) else getattr(basis, "name", basis)
        fr = dict(friction_v0=friction_v0, stribeck=stribeck)
        opts = {"lagrangian": fr,
                "revolute": dict(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle, **fr),
                "rff": dict(n_features=n_features, length_scale=length_scale, scales=scales, seed=seed,
                            **fr)}.get(name, {})
        other = {"lagrangian": dict(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle,
                                    n_features=n_features, length_scale=length_scale, scales=scales, seed=seed),
                 "revolute": dict(n_features=n_features, length_scale=length_scale, scales=scales, seed=seed),
                 "rff": dict(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle)}.get(name, {})
        given = sorted(k for k, v in other.items() if v is not _DEFAULT)
        if given:
            raise ConfigError(f"basis {name!r} takes no option {', '.join(given)}")
        self._init_basis(basis, opts)
        super().__init__(**kw)
        self._theta = self.p["theta"]     # (n_arms, p)
        self._info = self.p["info"]       # (n_arms, p, p): sum of W_i
        self._stride = max(1, int(round(self.n_params / 64)))  # rows of the normal equations (large bases)
        self._nonneg = nonnegative_mask(self.basis)  # projected onto >= 0 after each update
        self._later = stribeck_mask(self.basis)          # held at their values on a cold start
        # the prior's precision: theta_i ~ N(0, (prior_std x the basis's typical size of theta_i)^2)
        self._prior = np.diag(1.0 / (self.prior_std * self.basis.param_scale()) ** 2)
        self.last_fit: list[dict[str, Any]] = []

    def param_shapes(self):
        # the information and its cross term are learned state too (as RLS keeps its P): a learner loaded
        # from a file continues the same fit
        p = self.n_params
        return {"theta": (p,), "info": (p, p)}

    def param_norm(self):
        """Norm of each arm's theta (n_arms,) (the information it holds is not a parameter size)."""
        return np.sqrt(np.square(self._theta).sum(axis=1))

    def options(self):
        return {"law": self.law, "gain": self.gain, "regularization": self.regularization,
                "prior_std": self.prior_std, "iterations": self.iterations, "lead": self.lead,
                "teach_cutoff": self.teach_cutoff,
                **self.basis.options(), "param_names": self.basis.param_names()}

    def prepare(self, reference, *, learn):
        target = super().prepare(reference, learn=learn)
        self._Y = self.regressor(reference)
        self._ref = reference
        self._plan = self._plan_of(self._theta, self._Y)
        return target

    def static_plan(self):
        return self._plan

    def u_ff(self, k):
        return self._plan[k]

    # ------------------------------------------------------------------ the law
    def end_trial(self, signals: TrialSignals) -> None:
        ref = signals.reference
        Y = self._Y
        self._record_excitation(ref)
        s = ref.sampled
        X = (ref.q, s.qd, s.qdd)
        self.last_fit = []
        for a in range(self.n_arms):
            kp, kd = self._gains(signals, a)
            u_fb = np.asarray(signals.u_fb, float)[:, a]
            if self.law == "fel":
                self._fel_step(a, Y, u_fb)
                continue
            theta_j = self._theta[a].copy()
            theta_hat, W, fit = self._gauss_newton(theta_j, Y, X, u_fb, kp, kd, ref.dt)
            # recursive least squares: the new trial's estimate, weighted by its information against all before
            self._info[a] += W
            step = _solve(self._info[a] + self._prior, W @ (theta_hat - theta_j))
            new = theta_j + self.gain * step
            if self.projection == "clip":  # the dry friction >= 0 (parameter projection)
                new = np.where(self._nonneg, np.maximum(new, 0.0), new)
            self._theta[a] = new
            self.last_fit.append(fit)

    def _fel_step(self, a: int, Y: np.ndarray, u_fb: np.ndarray) -> None:
        """The plain trial-wise FEL: theta += gain (A + eps I)^-1 mean_k Y_d(k)^T u_fb(k + d + lead)."""
        n, _, p = Y.shape
        s = min(self.delay + self.lead, n - 1)
        y = np.empty_like(u_fb)
        y[: n - s] = u_fb[s:]
        y[n - s:] = u_fb[-1:]
        f = Y.reshape(-1, p)
        g = f.T @ y.reshape(-1) / n                 # 001 eq. (7) integrated over the trial
        self._info[a] += f.T @ f / n                # the plan's information, accumulated
        A = self._info[a] / max(len(self._learned_segments), 1)
        lam = np.trace(A) / p
        if lam > 0:
            self._theta[a] += self.gain * np.linalg.solve(A + self.regularization * lam * np.eye(p), g)

    def _loop_model_or_none(self, theta, X, Y, kp, kd, dt):
        """S of the model theta along the plan X, or None where the model cannot stand for the arm's loop
        (no positive inertia, or a loop model that is singular or blows up)."""
        if not np.all(np.isfinite(theta)):
            return None
        Ja, Jv, Jq = self.basis.linearize(theta, *X)
        if not _positive_inertia(Ja):
            return None
        try:
            S = feedback_response(Ja, Jv, Jq, kp, kd, self.delay, dt, Y)
        except (np.linalg.LinAlgError, ValueError):
            return None
        # a stable closed loop answers a torque mismatch with a feedback torque of its order (|L0| of a
        # few at most); a model whose loop is unstable along the plan answers with a blow-up
        if not (np.all(np.isfinite(S)) and np.abs(S).max() <= 100.0 * np.abs(Y).max()):
            return None
        return S

    def loop_model(self, theta: np.ndarray, reference, kp, kd, inputs: np.ndarray | None = None):
        """u_fb's answer to each regressor column along ``reference`` in the model ``theta``: S (N, 2, p).

        None when the model holds no positive inertia along the path (then L0 = I is assumed).
        """
        s = reference.sampled
        Ja, Jv, Jq = self.basis.linearize(theta, reference.q, s.qd, s.qdd)
        if not _positive_inertia(Ja):
            return None
        Y = self.regressor(reference) if inputs is None else inputs
        return feedback_response(Ja, Jv, Jq, kp, kd, self.delay, reference.dt, Y)

    def _gauss_newton(self, theta_j, Y, X, u_fb, kp, kd, dt):
        n, _, p = Y.shape
        fb = u_fb.reshape(-1)
        eps = self.regularization
        Ja, _, _ = self.basis.linearize(theta_j, *X)
        warm = _positive_inertia(Ja)
        schedule = [eps] * self.iterations
        if not warm:  # nothing learned yet: start strongly regularised (the strong directions first)
            r, head = 1e-2, []
            while r > eps * 1.0001:
                head.append(r)
                r /= 10.0
            schedule = head + schedule
        cand = theta_j
        st = self._stride
        used_model = False
        filt = self._teach_filter(dt)
        if filt is not None:  # the same zero-phase low-pass on both sides keeps u_fb = S delta
            u_fb = filtfilt(*filt, u_fb, axis=0)
            fb = u_fb.reshape(-1)
        s2 = max(float(np.mean(fb * fb)), 1e-14)  # the noise level, first bounded by u_fb itself
        for r in schedule:
            S = self._loop_model_or_none(cand, X, Y, kp, kd, dt)
            if S is not None:
                used_model = True
            else:  # no inertia to model the loop with: u_fb taken as the delayed mismatch (L0 = I)
                S = np.zeros_like(Y)
                S[self.delay:] = Y[: n - self.delay]
            if filt is not None:
                S = filtfilt(*filt, S, axis=0)
            Sf = S[::st].reshape(-1, p)
            H = Sf.T @ Sf / Sf.shape[0] * 2
            g = Sf.T @ u_fb[::st].reshape(-1) / Sf.shape[0] * 2
            lam = np.trace(H) / p
            if not lam > 0:
                return theta_j, np.zeros((p, p)), {"used_model": False, "rms_unexplained": 0.0}
            Hr = H + r * lam * np.eye(p)
            # the MAP step: the prior (scaled to this trial's noise, s2 / n per sample) holds what the trial
            # barely excites where the combination has it, so the model it linearises next stays sensible;
            # a cold start learns the rigid body and the Coulomb friction first (the Stribeck columns held)
            P = (s2 / n) * self._prior + (0.0 if warm else np.diag(np.where(self._later, 1e6 * lam, 0.0)))
            delta = _solve(Hr + P, g - P @ theta_j)
            new = theta_j + delta
            resid = fb - S.reshape(-1, p) @ delta
            s2 = max(float(np.mean(resid * resid)), 1e-14)
            if not np.all(np.isfinite(new)):  # a degenerate step: keep the last candidate
                break
            new = np.where(self._nonneg, np.maximum(new, 0.0), new)  # the model it linearises is physical
            done = r == eps and np.linalg.norm(new - cand) <= 1e-4 * max(np.linalg.norm(new), 1e-12)
            cand = new
            if done:
                break
        # what this trial's data say, the prior left out (the combination holds it once): with u_fb = 0, nothing
        theta_hat = theta_j + _solve(Hr, g)
        W = (n / s2) * Hr
        return theta_hat, W, {"used_model": used_model, "rms_unexplained": float(np.sqrt(s2)),
                         "rms_u_fb": float(np.sqrt(np.mean(fb * fb)))}

    def _teach_filter(self, dt: float):
        if self.teach_cutoff is None:
            return None
        nyq = 0.5 / dt
        if not self.teach_cutoff < nyq:
            raise ConfigError(f"teach_cutoff must be below the Nyquist frequency {nyq:g} Hz, got {self.teach_cutoff:g}")
        return butter(2, self.teach_cutoff / nyq)

    # ------------------------------------------------------------------ what it knows
    def posterior_covariance(self, arm: int = 0) -> np.ndarray:
        """Covariance of theta given every trial learned (p, p): (sum W_i + sigma_0^-2 I)^-1."""
        return np.linalg.inv(self._info[arm] + self._prior)

    def predicted_error(self, reference, arm: int = 0) -> dict[str, float]:
        """What the learner expects of itself on ``reference`` before it writes it (know when it does not know).

        The predictive uncertainty of its feedforward along the path's plan, from the information
        of every trial it learned and the path's own regressor:
        sigma_ff^2 = mean_k tr(Y(k) Sigma Y(k)^T) / 2, with Sigma the posterior covariance of theta,
        against the torque the path needs, tau = Y theta. ``relative`` = sigma_ff / rms(tau): a feedforward
        error of that share of the torque leaves about that share of the PD's error (the PD alone
        errs by the whole torque), so 100 x ``relative`` predicts the zero-shot error in % of PD on
        top of what the learner reaches where it was trained.
        """
        Y = self.regressor(reference)
        cov = self.posterior_covariance(arm)
        f = Y.reshape(-1, self.n_params)
        var = np.einsum("kp,pq,kq->k", f, cov, f)
        tau = f @ self._theta[arm]
        s_ff = float(np.sqrt(max(np.mean(var), 0.0)))
        s_tau = float(np.sqrt(np.mean(tau * tau)))
        return {"sigma_ff_nm": s_ff, "rms_tau_nm": s_tau, "relative": s_ff / s_tau if s_tau > 0 else float("inf")}


def bounded_solve(A: np.ndarray, b: np.ndarray, nonneg: np.ndarray) -> np.ndarray:
    """argmin_x x^T A x / 2 - b^T x subject to x_i >= 0 where ``nonneg``; A symmetric positive definite.

    The primal active-set method for a bound-constrained convex quadratic program (Nocedal & Wright,
    *Numerical Optimization*, 2nd ed., Algorithm 16.3): the KKT point in the metric of A, so a
    solution that already satisfies the bounds is the unconstrained one, and one that stays optimal
    when data that agree with it are added does not move.
    """
    p = b.shape[0]
    active = np.zeros(p, dtype=bool)
    x = _solve(A, b)
    if not np.any(nonneg & (x < 0)):
        return x
    active = nonneg & (x < 0)
    for _ in range(4 * p):
        free = ~active
        x = np.zeros(p)
        x[free] = _solve(A[np.ix_(free, free)], b[free])
        bad = nonneg & free & (x < 0)
        if np.any(bad):
            active |= bad
            continue
        lam = A @ x - b                          # the multipliers of the active bounds: >= 0 at the optimum
        release = active & (lam < -1e-12 * max(1.0, np.abs(b).max()))
        if not np.any(release):
            return x
        active[np.argmin(np.where(release, lam, np.inf))] = False
    return np.where(nonneg, np.maximum(x, 0.0), x)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def _positive_inertia(Ja: np.ndarray) -> bool:
    """Whether a model's inertia along a path is symmetric-positive everywhere (it can model the loop)."""
    sym = 0.5 * (Ja + Ja.transpose(0, 2, 1))
    a, b, c = sym[:, 0, 0], sym[:, 0, 1], sym[:, 1, 1]
    lam_min = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b)
    scale = np.median(0.5 * (a + c))
    return bool(scale > 0 and np.all(lam_min > 1e-3 * scale))


@register_learner
class OnlineNonlinearMimoFel(BasisLearner, _OnlineFel):
    """The nonlinear regressor under the online law of 001 eq. (7), gain from the current reference.

    .. math::

        u_{ff} = Y_d \\theta, \\qquad
        \\theta_{k+1} = \\theta_k + \\alpha \\Delta t\\, \\Gamma\\, Y_d(k - d)^T u_{fb}(k),
        \\quad \\Gamma = (R + \\epsilon I)^{-1},\\ R = \\tfrac1N \\textstyle\\sum_k Y_d^T Y_d

    exactly the regressor FEL's law (:class:`~fel_mj.arm.learners.fel.RegressorFel`) on the
    basis of :mod:`~fel_mj.arm.learners.bases`. It tracks well while it learns, but the online
    adaptation inside each trial does part of the tracking: its parameters wander along the
    directions the path excites only weakly, so the frozen learner is worse than the learning one
    (compare with :class:`NonlinearMimoFel` in the generalization study).

    Parameters
    ----------
    alpha : float or (n_arms,), optional
        Rate [1/s] of every excited direction; None: 20, lowered for the sensor delay.
    basis, time_scale, harmonics, base_angle, friction_v0 : see :class:`NonlinearMimoFel`
        (default here: no friction columns).
    regularization : float
        eps of Gamma (default 1e-3).
    """

    name = "nl-mimo-fel-online"
    online = True
    default_alpha = 20.0

    def __init__(self, *, alpha=None, basis="revolute", time_scale=_DEFAULT, harmonics=_DEFAULT,
                 base_angle=_DEFAULT, friction_v0=None, regularization: float = 1e-3, **kw) -> None:
        self.regularization = finite_number(regularization, "regularization", strict=True,
                                            must="must be a positive number")
        if basis != "revolute":
            raise ConfigError(f"nl-mimo-fel-online takes the revolute basis, got {basis!r}")
        self._init_basis(basis, dict(time_scale=time_scale, harmonics=harmonics, base_angle=base_angle,
                                     friction_v0=friction_v0))
        super().__init__(alpha=alpha, **kw)
        self._theta = self.p["theta"]
        self._ff = np.zeros((self.n_arms, 2))

    def param_shapes(self):
        return {"theta": (self.n_params,)}

    def options(self):
        return {"regularization": self.regularization, **self.basis.options()}

    def prepare(self, reference, *, learn):
        target = Learner.prepare(self, reference, learn=learn)
        Y = self.regressor(reference)
        self._Yt = np.ascontiguousarray(Y.transpose(0, 2, 1))  # (N, p, 2)
        if self.learning:
            self._record_excitation(reference)
            G = excitation_gain(Y.reshape(-1, self.n_params), self.regularization, n_steps=Y.shape[0])
            self._set_gained_regressor(Y @ G.T)  # rows Y_k Gamma^T (Gamma symmetric)
        return target

    def static_plan(self):
        if self.learning:
            return None
        return np.einsum("ap,kpj->kaj", self._theta, self._Yt)

    def u_ff(self, k):
        np.dot(self._theta, self._Yt[k], out=self._ff)  # u_ff = Y_d(k) theta
        return self._ff
