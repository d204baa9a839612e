"""The online FEL learners: linear MIMO-FEL (001) and the regressor FEL (Kawato / Slotine-Li).

Both learn from the feedback torque u_fb alone, every control step, with the
one law of :func:`fel_mj.lti.laws.fel_update` (001 eq. (7) in regressor form).
Neither reads the model. Measured comparisons of their presets are in
docs/learners.md (produced by ``python scripts/write_char.py 8 --compare``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm
from scipy.signal import cont2discrete, lfilter, ss2tf

from fel_mj._check import finite_number
from fel_mj.arm.learners.base import Learner, register_learner
from fel_mj.errors import ConfigError
from fel_mj.lti.laws import RobustAdaptation, RobustWork, fel_update, robust_fel_update, robust_update
from fel_mj.lti.parameterization import companion

__all__ = ["Prefilter", "MimoFel", "MIMO_VARIANTS", "RegressorFel", "two_link_regressor",
           "REGRESSOR_PARAM_NAMES", "excitation_gain"]


def _positive(name: str, x) -> float:
    return finite_number(x, name, strict=True, must="must be a positive number")


@dataclass(frozen=True)
class Prefilter:
    """The prefilter W(s) of the non-invertible case (000 Section 4, 001 footnote 2).

    .. math::

        W(s) = \\frac{\\omega^k}{(s + \\omega)^k}

    a critically damped low-pass of relative degree ``k`` per joint, so that
    P^{-1}(s) W(s) is proper for the arm (relative degree 2 per joint). The
    feedback error is e = W r - q (000 Section 4.3).

    Attributes
    ----------
    omega : float [rad/s]
        Corner frequency; default 100 rad/s.
    order : int
        Relative degree k >= 2 (default 2).
    preview : bool
        The reference is a plan known in advance, so the filter may be fed the
        reference advanced by W's low-frequency group delay k/omega: the target
        W r(t + k/omega) then follows the intended path to second order instead
        of lagging it by k/omega (default True).
    """

    omega: float = 100.0
    order: int = 2
    preview: bool = True

    def __post_init__(self) -> None:
        _positive("prefilter omega", self.omega)
        if isinstance(self.order, bool) or not isinstance(self.order, (int, np.integer)) or self.order < 2:
            raise ConfigError(f"prefilter order must be an integer >= 2 (the arm's relative degree), "
                              f"got {self.order!r}")

    @property
    def poly(self) -> np.ndarray:
        """d(s) = (s + omega)^k, highest power first."""
        return np.poly(np.full(int(self.order), -float(self.omega)))

    def filter_states(self, r: np.ndarray, dt: float) -> np.ndarray:
        """Derivatives s^i W r, i = 0..k, of the (previewed) reference.

        Parameters
        ----------
        r : (N, m) ndarray
            Reference samples [rad], the first sample a rest state.
        dt : float
            Sampling period [s].

        Returns
        -------
        (N, k+1, m) ndarray
            ``out[:, 0]`` is W r [rad], ``out[:, i]`` its i-th time derivative.

        Notes
        -----
        The states are those of 001 eq. (3) with d(s) = (s + omega)^k and
        nu = k: xi = (sI - A_f)^{-1} B_f r, discretised with a first-order hold
        of the sampled input (this project's choice: 002 eqs. (10)-(11) are
        discrete filters and prescribe no hold); since W = omega^k / d(s),
        s^i W r = omega^k xi_{i+1} for i < k and s^k W r = omega^k (r - f^T xi).
        So [W r, ..., s^k W r] = T [xi; r] with a fixed invertible T: the same
        span as 001 eq. (4)'s r-part, better conditioned.
        """
        k = int(self.order)
        F, g = companion(self.poly)
        gain = float(self.omega) ** k
        n, m = r.shape
        shift = int(round(k / float(self.omega) / dt)) if self.preview else 0
        r0 = r[0]
        # r_ext[j] = r(j - shift) clamped at both ends; y = W r_ext; w[i] = y[i + 2 shift]
        r_ext = np.concatenate([np.repeat(r[:1], shift, 0), r, np.repeat(r[-1:], shift, 0)])
        # The input is the sampled reference, so discretise with a first-order hold
        # (piecewise-linear input): a zero-order hold would lag every state by dt/2,
        # which s^k W r amplifies by omega^k. Each state component of 001 eq. (3)
        # is a linear filter of the input; run it as one lfilter each, from rest at r0.
        u = r_ext - r0
        xi = np.empty((k, u.shape[0], m))
        for i, (b, a) in enumerate(_component_filters(float(self.omega), k, float(dt))):
            xi[i] = lfilter(b, a, u, axis=0)
        xi[0] += r0 / gain
        out = np.empty((k + 1, u.shape[0], m))
        out[:k] = gain * xi
        f = F[-1, :]  # -f_1 ... -f_k
        out[k] = gain * (r_ext + np.tensordot(f, xi, axes=(0, 0)))
        out = out[:, 2 * shift: 2 * shift + n]
        return np.ascontiguousarray(np.moveaxis(out, 0, 1))

    def as_dict(self) -> dict[str, Any]:
        return {"omega": self.omega, "order": int(self.order), "preview": self.preview,
                "poly": self.poly.tolist()}


@functools.lru_cache(maxsize=32)
def _component_filters(omega: float, k: int, dt: float) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(b, a) of each state of (sI - F)^{-1} g, d(s) = (s + omega)^k, first-order hold at dt (cached)."""
    F, g = companion(np.poly(np.full(k, -omega)))
    out = []
    for i in range(k):
        C = np.zeros((1, k))
        C[0, i] = 1.0
        Ad, Bd, Cd, Dd, _ = cont2discrete((F, g[:, None], C, np.zeros((1, 1))), dt, method="foh")
        b, a = ss2tf(Ad, Bd, Cd, Dd)
        b.setflags(write=False)
        a.setflags(write=False)
        out.append((b[0], a))
    return tuple(out)


def excitation_gain(rows: np.ndarray, regularization: float, n_steps: int | None = None) -> np.ndarray:
    """Gamma = (R + eps I)^{-1} with R = sum_k y_k y_k^T / N: every excited direction adapts at one rate.

    Parameters
    ----------
    rows : (M, p) ndarray
        The regressor rows of the segment (reference only); M = N, or 2 N for a
        regressor with one row per joint.
    regularization : float
        eps relative to the mean eigenvalue of R (keeps Gamma finite where R
        is rank-deficient, 001 Theorem 1).
    n_steps : int, optional
        N, the control steps of the segment (default M).

    Returns
    -------
    (p, p) ndarray (zeros for a segment that excites nothing).
    """
    R = rows.T @ rows / (rows.shape[0] if n_steps is None else n_steps)
    tr = np.trace(R) / R.shape[0]
    if not tr > 0:
        return np.zeros_like(R)
    return np.linalg.inv(R + regularization * tr * np.eye(R.shape[0]))


class _OnlineFel(Learner):
    """What the online FEL learners share: a gained regressor per step, the one law, robust options.

    A subclass keeps its parameters as one (n_arms, p) view ``self._theta`` and either
    calls :meth:`_set_gained_regressor` in ``prepare`` (then the inherited :meth:`learn`
    applies the law), or computes its own increment and hands it to :meth:`_apply_increment`.

    Parameters
    ----------
    robust : RobustAdaptation, mapping or None
        Robust modifications of the law (sigma- or e-modification, dead zone, projection,
        freeze on saturation): see :class:`fel_mj.lti.laws.RobustAdaptation` for the
        equation. None (default): the plain law, on its unchanged fast path.
    **kw
        See :class:`~fel_mj.arm.learners.base.Learner`.
    """

    online = True

    def __init__(self, *, robust=None, **kw) -> None:
        self.robust: RobustAdaptation | None = RobustAdaptation.from_option(robust)
        # read by the loop: it skips learn() on a step where a motor's command reached its limit
        self.freeze_on_saturation = bool(self.robust is not None and self.robust.freeze_on_saturation)
        self._robust_law = self.robust is not None and self.robust.changes_the_law
        super().__init__(**kw)

    def structure(self):
        s = super().structure()
        s["robust"] = None if self.robust is None else self.robust.as_dict()
        return s

    def _set_gained_regressor(self, yg: np.ndarray) -> None:
        """yg: (N, 2, p) rows Y_Gamma(k) without alpha; stores them delayed and scaled by alpha dt."""
        a = self.alpha * self.dt
        uniform = bool(np.all(a == a[0]))
        # u_fb(k) answers the feedforward of step k - d: pair it with Y_Gamma(k - d) (zeros before)
        self._yg = self._delayed(yg * a[0] if uniform else yg)
        self._scale = None if uniform else a[:, None]
        self._work = np.zeros((self.n_arms, yg.shape[2]))
        if self._robust_law:
            self._rwork = RobustWork(self.n_arms, yg.shape[2], yg.shape[1])

    def learn(self, k, u_fb):
        if not self._robust_law:
            fel_update(self._theta, u_fb, self._yg[k], self._work, self._scale)  # 001 eq. (7), Euler step
            return
        robust_fel_update(self._theta, u_fb, self._yg[k], self.dt, self.robust, self._rwork, self._scale)

    def _apply_increment(self, delta: np.ndarray, u_fb: np.ndarray) -> None:
        """theta += delta (the plain law's step, (n_arms, p)), with the robust terms when they are on."""
        if not self._robust_law:
            self._theta += delta
            return
        if getattr(self, "_rwork", None) is None or self._rwork.delta.shape != delta.shape:
            self._rwork = RobustWork(self.n_arms, delta.shape[1], u_fb.shape[1])
        robust_update(self._theta, delta, u_fb, self.dt, self.robust, self._rwork)


#: The MIMO-FEL presets (``variant=``): what eta holds, the gain matrix, and the default
#: alpha at zero sensor delay. The measured comparison is in docs/learners.md.
MIMO_VARIANTS: dict[str, dict[str, Any]] = {
    # eta = [tau_c s W r, (tau_c s)^2 W r] per joint, Gamma = alpha (R + eps I)^-1; alpha [1/s]
    "default": {"u_filter": False, "position_term": False, "bias": False, "preconditioner": "excitation",
                "alpha": 20.0},
    # 001 eqs. (4), (6), (7) as printed: the full eta (W r, its derivatives, the u0-hat block
    # of footnote 3), Gamma = alpha I; alpha [1/(N m s)] in the scaled eta
    "001": {"u_filter": True, "position_term": True, "bias": False, "preconditioner": "none",
            "alpha": 800.0},
}


@register_learner
class MimoFel(_OnlineFel):
    """MIMO feedback-error learning with a linear feedforward Q(Theta) (001 Section II).

    .. math::

        u_{ff} = \\hat u_0 = \\Theta \\eta, \\qquad
        \\Theta_{k+1} = \\Theta_k + \\Delta t\\, u_{fb}(k)\\, (\\Gamma \\eta(k))^T

    the Euler discretisation of 001 eq. (7) (a matrix form of 002 eq. (23))
    with an adaptation gain matrix Gamma (001 uses Gamma = alpha I). The arm
    is strictly proper (relative degree 2 per joint), so Q learns P^{-1} W with
    the prefilter W of :class:`Prefilter` (000 Section 4), and the feedback
    tracks W r: e = W r - q.

    The regressor vector, per joint j (m = 2 channels)::

        eta = [ (tau_c s)^i W r_j,  i = i0..k ;      # 001 eq. (4) r-part and r, in the basis T[xi; r]
                (tau_c s)^i W u_ff_j, i = 0..k-1 ;   # 001 eq. (4) u0-hat part (footnote 3), optional
                1 ]                                   # a bias, optional

    with ``tau_c`` a fixed time scale that brings the derivatives to comparable
    size. The r-part depends only on the reference and is precomputed per
    segment; the u-part is the filter of 001 eq. (3) run on the applied
    feedforward u0-hat = u_ff (not the total u: 001 footnote 3), one step per
    control step (002 eq. (16)), discretised exactly for the piecewise-constant
    torque (zero-order hold). It runs continuously across segments.

    Two presets (``variant``, :data:`MIMO_VARIANTS`):

    ``"default"``: eta = [tau_c s W r, (tau_c s)^2 W r] per joint, with the
    excitation preconditioner Gamma = alpha (R + eps I)^{-1}, R = mean(eta
    eta^T) over the segment (reference only), so every excited direction
    adapts at the same rate alpha [1/s]. The two blocks it leaves out carry no
    unknown for this arm:

    - the u0-hat block: 000 eqs. (31)-(35) with n = k (the arm is of order 2
      and relative degree 2 per joint) leave no free d-hat; d-bar = m = f - w
      is known, and it is 0 when F is built from W's own denominator d(s), as
      here, so the true G_0 = 0;
    - the W r term: P^{-1} W = (M s^2 + D s) W has no s^0 term because the
      arm has no stiffness (horizontal plane, no gravity, no springs), so the
      true coefficient of W r is 0 (000 Section 4.2).

    ``"001"``: 001 eqs. (4), (6), (7) as printed: W r, its derivatives and the
    u0-hat block, Gamma = alpha I. It tracks, but its parameters keep moving
    along directions the task does not pin down, it is less robust, and it
    has no safe default alpha with a sensor delay, so it refuses
    ``alpha=None`` with one.

    Parameters
    ----------
    alpha : float or (n_arms,), optional
        Adaptation rate [1/s] (preconditioned), or 001's alpha [1/(N m s)] in
        the scaled eta with ``preconditioner="none"``. None: the variant's,
        lowered for the sensor delay.
    variant : {"default", "001"}
        The preset of the options below; an option given explicitly wins.
    prefilter : Prefilter
    u_filter, bias, position_term : bool, optional
        Optional entries of eta (None: the variant's).
    preconditioner : {"excitation", "none"}, optional
    regularization : float
        eps of the preconditioner, relative to the mean eigenvalue of R.
    time_scale : float [s]
        tau_c above (default 0.1 s).

    Notes
    -----
    A linear Q represents M qdd + D qd with constant M and D; the arm's
    inertia varies with the elbow angle and its Coriolis terms are bilinear,
    so a linear Q learns the best linear fit around the task and no better;
    see :class:`RegressorFel` and the structure-free nonlinear MIMO-FEL.
    """

    name = "mimo-fel"
    default_alpha = MIMO_VARIANTS["default"]["alpha"]  # the preset's, set per instance

    def __init__(self, *, alpha=None, variant: str = "default", prefilter: Prefilter | None = None,
                 u_filter: bool | None = None, bias: bool | None = None, position_term: bool | None = None,
                 preconditioner: str | None = None, regularization: float = 1e-3, time_scale: float = 0.1,
                 **kw) -> None:
        if variant not in MIMO_VARIANTS:
            raise ConfigError(f"MIMO-FEL variant must be one of {', '.join(MIMO_VARIANTS)}, got {variant!r}")
        self.variant = variant
        preset = MIMO_VARIANTS[variant]
        self.prefilter = prefilter if prefilter is not None else Prefilter()
        if not isinstance(self.prefilter, Prefilter):
            raise ConfigError(f"prefilter must be a Prefilter, got {type(prefilter).__name__}")
        for name, v in (("u_filter", u_filter), ("bias", bias), ("position_term", position_term)):
            if v is not None and not isinstance(v, (bool, np.bool_)):
                raise ConfigError(f"{name} must be true or false, got {v!r}")
        self.u_filter = bool(preset["u_filter"] if u_filter is None else u_filter)
        self.bias = bool(preset["bias"] if bias is None else bias)
        self.position_term = bool(preset["position_term"] if position_term is None else position_term)
        preconditioner = preset["preconditioner"] if preconditioner is None else preconditioner
        if preconditioner not in ("excitation", "none"):
            raise ConfigError(f"preconditioner must be 'excitation' or 'none', got {preconditioner!r}")
        self.preconditioner = preconditioner
        self.regularization = _positive("regularization", regularization)
        self.time_scale = _positive("time_scale", time_scale)
        k = int(self.prefilter.order)
        self._i0 = 0 if self.position_term else 1  # first derivative order kept in eta
        self._n_r = 2 * (k + 1 - self._i0)
        self._n_u = 2 * k if self.u_filter else 0
        self.n_eta = self._n_r + self._n_u + (1 if self.bias else 0)
        self.default_alpha = preset["alpha"]  # the instance's, read by Learner.__init__
        super().__init__(alpha=alpha, **kw)
        if alpha is None and self.sensor_delay > 0 and self.u_filter and self.preconditioner == "none":
            raise ConfigError(f"MIMO-FEL variant {variant!r} (the u0-hat block, Gamma = alpha I) has no safe "
                              f"default alpha with a {1e3 * self.sensor_delay:g} ms sensor delay: use the "
                              f"default variant, or give alpha explicitly")
        n = self.n_arms
        self._Theta = self.p["Theta"]            # (n, 2, l)
        self._theta = self._Theta.reshape(n, -1)  # (n, 2 l): the same memory, for the law
        # per-arm eta row [r-part | u-part | bias]; the u-filter state lives in its u-part
        self._eta_row = np.zeros((n, self.n_eta))
        if self.bias:
            self._eta_row[:, -1] = 1.0
        self._x = self._eta_row[:, self._n_r: self._n_r + self._n_u]
        self._ff = np.zeros((n, 2))
        self._pending = False  # the u-filter step of the last u_ff is still to be taken
        self._one = False  # the one-arm fast path of u_ff_learn (set by prepare)

    def param_shapes(self):
        return {"Theta": (2, self.n_eta)}

    def options(self):
        return {"variant": self.variant, "prefilter": self.prefilter.as_dict(), "u_filter": self.u_filter,
                "bias": self.bias, "position_term": self.position_term, "preconditioner": self.preconditioner,
                "regularization": self.regularization, "time_scale": self.time_scale, "n_eta": self.n_eta}

    def eta_layout(self) -> dict[str, slice]:
        """Where each block of eta sits: ``{"r": ..., "u": ..., "bias": ...}`` (slices of the l entries)."""
        nb = 1 if self.bias else 0
        return {"r": slice(0, self._n_r), "u": slice(self._n_r, self._n_r + self._n_u),
                "bias": slice(self.n_eta - nb, self.n_eta)}

    def regressor(self, reference) -> np.ndarray:
        """The reference-only entries of eta along a reference, (N, l): the r-part and the bias, u-part 0.

        (001 eq. (4): what the plan alone determines; its correlation is 001's M, eq. (22).)
        """
        return self._eta_of(self.prefilter.filter_states(np.asarray(reference.q), reference.dt))

    def _eta_of(self, D: np.ndarray) -> np.ndarray:
        """eta's reference-only entries from the filter states D = [W r, s W r, ...], (N, k+1, 2)."""
        scale = self.time_scale ** np.arange(int(self.prefilter.order) + 1)
        r_part = (D * scale[None, :, None])[:, self._i0:].transpose(0, 2, 1).reshape(D.shape[0], -1)  # joint-major
        eta = np.zeros((D.shape[0], self.n_eta))
        eta[:, : self._n_r] = r_part
        if self.bias:
            eta[:, -1] = 1.0
        return eta

    @property
    def u_filter_state(self) -> np.ndarray:
        """The u0-hat filter state, (n_arms, 2k) joint-major: [W u_ff, tau_c s W u_ff, ...] [N m] (a copy)."""
        self._advance_u_filter()
        return self._x.copy()

    def reset(self, dt):
        super().reset(dt)
        k = int(self.prefilter.order)
        F, g = companion(self.prefilter.poly)
        aug = np.zeros((k + 1, k + 1))
        aug[:k, :k] = F * self.dt
        aug[:k, k] = g * self.dt
        E = expm(aug)  # exact discretisation of 001 eq. (3) for a piecewise-constant input
        gain = float(self.prefilter.omega) ** k
        # scaled states z_i = gain * tau_c^i * xi_i (so z_0 = W u, z_1 = tau_c s W u, ...)
        S = np.array([gain * self.time_scale ** i for i in range(k)])
        Ad = S[:, None] * E[:k, :k] / S[None, :]
        Bd = S * E[:k, k]
        # x(k+1) = A x(k) + B u_ff(k), block-diagonal per joint (002 eq. (16)); applied to rows of arms
        A = np.zeros((self._n_u, self._n_u))
        B = np.zeros((2, self._n_u))
        if self.u_filter:
            for j in range(2):
                A[j * k:(j + 1) * k, j * k:(j + 1) * k] = Ad
                B[j, j * k:(j + 1) * k] = Bd
        self._At, self._Bt = A.T.copy(), B
        self._x[...] = 0.0
        self._pending = False

    def _plan(self, reference):
        """What the plan alone gives a segment, computed once per reference: a run's trials share it.

        Returns the filter states D (N, k+1, 2), eta's reference-only entries (N, l) and a dict for the
        learning parts (Gamma eta, the one-arm rows). A Reference is frozen, so one object is one plan.
        """
        memo = getattr(self, "_plan_memo", None)
        if memo is None or memo[0] is not reference or memo[1] != (self.dt, self.delay):
            D = self.prefilter.filter_states(np.asarray(reference.q), reference.dt)  # (N, k+1, 2)
            memo = self._plan_memo = (reference, (self.dt, self.delay), D, self._eta_of(D), {})
        return memo[2], memo[3], memo[4]

    def prepare(self, reference, *, learn):
        super().prepare(reference, learn=learn)
        D, eta, memo = self._plan(reference)  # eta: the reference-only entries (the u-part is 0 here)
        n = eta.shape[0]
        self._r_part = np.ascontiguousarray(eta[:, : self._n_r])
        self._eta = eta
        self._one = False
        if self.learning:
            if "gamma_eta" not in memo:
                memo["gamma_eta"] = self._gamma_eta(eta)
            gamma_eta, self._u_gain = memo["gamma_eta"]
            # Y_Gamma(k) = I_2 kron (Gamma eta(k))^T: Theta += u_fb (Gamma eta)^T as theta += u_fb Y_Gamma
            yg = np.zeros((n, 2, 2 * self.n_eta))
            yg[:, 0, : self.n_eta] = gamma_eta
            yg[:, 1, self.n_eta:] = gamma_eta
            self._set_gained_regressor(yg)
            self._prepare_one_arm(eta, memo)
            if self.u_filter:
                # the u-part of eta(k - d) along the segment (zeros before d)
                self._x_hist = np.zeros((n, self.n_arms, self._n_u))
                self._adt = (self.alpha * self.dt)[:, None, None]
                self._dT = np.zeros_like(self._Theta)
                self._row = np.zeros((self.n_arms, self.n_eta))
        return D[:, 0].copy(), D[:, 1].copy()

    def _gamma_eta(self, eta: np.ndarray) -> tuple[np.ndarray, float]:
        """(Gamma eta along the plan, the u-part's gain): the preconditioner of the reference-only entries."""
        n = eta.shape[0]
        idx = np.r_[0:self._n_r, (self.n_eta - 1) if self.bias else []].astype(int)
        gamma_eta = eta.copy()
        u_gain = 1.0
        if self.preconditioner == "excitation":
            # Gamma = (R + eps I)^-1 on the reference-only entries of eta: every excited direction
            # adapts at the rate alpha [1/s]; the u-part (not known in advance) gets 1/mean(diag R)
            E = eta[:, idx]
            gamma_eta[:, idx] = E @ excitation_gain(E, self.regularization)
            tr = np.trace(E.T @ E / n) / len(idx)
            u_gain = 1.0 / tr if tr > 0 else 0.0
        return gamma_eta, u_gain

    def _prepare_one_arm(self, eta: np.ndarray, memo: dict) -> None:
        """The one-arm fast path of :meth:`u_ff_learn`: the default preset's layout (l = 4), learning.

        Theta is read and written through a flat memoryview of its own memory (no copy:
        ``self.p["Theta"]`` stays the state), eta(k) and (alpha dt) Gamma eta(k - d) are
        plain float rows of this segment.
        """
        self._one = self.n_arms == 1 and not self.u_filter and self.n_eta == 4 and self._scale is None
        if self._one:
            self._theta_one = memoryview(self._Theta.reshape(-1))  # [Theta_0., Theta_1.], row-major
            key = ("rows", float(self.alpha[0]))  # the plan's rows as floats, once per reference and alpha
            if key not in memo:  # (a segment's tolist cost about 1 ms)
                # Y_Gamma(k) = I_2 kron g(k)^T: both joints' rows hold the same g(k) (see prepare)
                memo[key] = eta.tolist(), self._yg[:, 0, : self.n_eta].tolist()
            self._eta_rows, self._g_rows = memo[key]

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_theta_one", None)  # a memoryview: rebuilt by the next prepare
        state.pop("_plan_memo", None)  # the plan's cache: rebuilt by the next prepare
        state["_one"] = False
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        # pickle copies views: make the law's flat Theta and the u-filter state views again
        self._Theta = self.p["Theta"]
        self._theta = self._Theta.reshape(self.n_arms, -1)
        self._x = self._eta_row[:, self._n_r: self._n_r + self._n_u]

    def u_ff_learn(self, k, u_fb0, u_fb1):
        if not (self._one and self.learning):
            return super().u_ff_learn(k, u_fb0, u_fb1)
        # one arm, default layout: the arithmetic of u_ff and learn on plain floats
        th = self._theta_one
        t0, t1, t2, t3, t4, t5, t6, t7 = th.tolist()
        e0, e1, e2, e3 = self._eta_rows[k]
        g0, g1, g2, g3 = self._g_rows[k]
        # 001 eq. (7), Euler step: Theta += u_fb (alpha dt Gamma eta(k - d))^T (fel_update's theta += u_fb Y_G)
        th[0] = t0 + u_fb0 * g0
        th[1] = t1 + u_fb0 * g1
        th[2] = t2 + u_fb0 * g2
        th[3] = t3 + u_fb0 * g3
        th[4] = t4 + u_fb1 * g0
        th[5] = t5 + u_fb1 * g1
        th[6] = t6 + u_fb1 * g2
        th[7] = t7 + u_fb1 * g3
        # 001 eq. (6): u_ff = Theta eta, with Theta before the update (u_ff(k) precedes learn(k))
        return t0 * e0 + t1 * e1 + t2 * e2 + t3 * e3, t4 * e0 + t5 * e1 + t6 * e2 + t7 * e3

    def static_plan(self):
        if self.learning or self.u_filter:
            return None
        return np.einsum("ajl,kl->kaj", self._Theta, self._eta)  # (N, n_arms, 2): Theta eta (001 eq. (6))

    def _advance_u_filter(self) -> None:
        if self._pending:
            # 002 eq. (16): x(k+1) = A x(k) + B u_ff(k), per joint, in scaled coordinates
            x = self._x
            x[...] = x @ self._At + self._ff @ self._Bt
            self._pending = False

    def u_ff(self, k):
        ff = self._ff
        if self.u_filter:
            self._advance_u_filter()
            row = self._eta_row
            row[:, : self._n_r] = self._r_part[k]
            np.matmul(self._Theta, row[:, :, None], out=ff[:, :, None])  # 001 eq. (6): u_ff = Theta eta
            self._pending = True
            if self.learning:
                self._x_hist[k] = self._x
        else:
            np.dot(self._Theta, self._eta[k], out=ff)  # 001 eq. (6): u_ff = u0-hat = Theta eta
        return ff

    def learn(self, k, u_fb):
        if not self.u_filter:
            return super().learn(k, u_fb)
        # (alpha dt) Gamma eta(k - d): the reference-only part precomputed (its u-part is 0 there),
        # the u-part from the filter history of this segment (zeros before d)
        row = self._row
        row[:] = self._yg[k, 0, : self.n_eta]
        d = self.delay
        uniform = self._scale is None
        if k >= d:
            g = self._u_gain * (self.alpha[0] * self.dt if uniform else 1.0)
            np.multiply(self._x_hist[k - d], g, out=row[:, self._n_r: self._n_r + self._n_u])
        if uniform:
            np.multiply(u_fb[:, :, None], row[:, None, :], out=self._dT)
        else:
            np.multiply(u_fb[:, :, None] * self._adt, row[:, None, :], out=self._dT)
        if self._robust_law:
            self._apply_increment(self._dT.reshape(self.n_arms, -1), u_fb)
        else:
            self._Theta += self._dT  # 001 eq. (7), Euler step; 002 eq. (23)


#: Names of the regressor FEL's parameters, in order (see :func:`two_link_regressor`).
REGRESSOR_PARAM_NAMES: tuple[str, ...] = (
    "a1_shoulder_inertia",   # I1 + I2 + m1 lc1^2 + m2 (l1^2 + lc2^2) + armature1   [kg m^2]
    "a2_coupling",           # m2 l1 lc2                                           [kg m^2]
    "a3_forearm_inertia",    # I2 + m2 lc2^2                                       [kg m^2]
    "a4_elbow_armature",     # armature2                                           [kg m^2]
    "b1_shoulder_damping",   # [N m s/rad]
    "b2_elbow_damping",      # [N m s/rad]
    "c1_shoulder_friction",  # Coulomb, smoothed by tanh(qd / v0)                   [N m]
    "c2_elbow_friction",     # [N m]
)


def two_link_regressor(q, qd, qdd, *, coulomb: bool = True, v0: float = 0.05) -> np.ndarray:
    """The horizontal two-link arm's inverse-dynamics regressor Y(q, qd, qdd).

    .. math::

        \\tau_1 &= a_1 \\ddot q_1 + a_2 [\\cos q_2 (2\\ddot q_1 + \\ddot q_2)
                 - \\sin q_2 (2\\dot q_1 \\dot q_2 + \\dot q_2^2)] + a_3 \\ddot q_2
                 + b_1 \\dot q_1 + c_1 \\tanh(\\dot q_1/v_0) \\\\
        \\tau_2 &= a_2 [\\cos q_2 \\ddot q_1 + \\sin q_2 \\dot q_1^2] + a_3 (\\ddot q_1 + \\ddot q_2)
                 + a_4 \\ddot q_2 + b_2 \\dot q_2 + c_2 \\tanh(\\dot q_2/v_0)

    (no gravity: the arm moves in a horizontal plane; q2 is the elbow angle
    relative to the upper arm). Linear in the parameters theta, tau = Y theta:
    Kawato's nonlinear sub-systems, Slotine-Li's regressor (000 note 1). It is
    the *structure* of a two-link arm's equations, never its parameter values.

    Parameters
    ----------
    q, qd, qdd : (N, 2) ndarray [rad], [rad/s], [rad/s^2]
    coulomb : bool
        Include the two smoothed Coulomb-friction columns.
    v0 : float [rad/s]
        Smoothing velocity of the friction sign.

    Returns
    -------
    Y : (N, 2, p) ndarray
        p = 8 with Coulomb terms, else 6; columns in the order of
        :data:`REGRESSOR_PARAM_NAMES`.
    """
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    qdd = np.asarray(qdd, float)
    n = q.shape[0]
    p = 8 if coulomb else 6
    Y = np.zeros((n, 2, p))
    c2 = np.cos(q[:, 1])
    s2 = np.sin(q[:, 1])
    Y[:, 0, 0] = qdd[:, 0]
    Y[:, 0, 1] = c2 * (2 * qdd[:, 0] + qdd[:, 1]) - s2 * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2)
    Y[:, 0, 2] = qdd[:, 1]
    Y[:, 0, 4] = qd[:, 0]
    Y[:, 1, 1] = c2 * qdd[:, 0] + s2 * qd[:, 0] ** 2
    Y[:, 1, 2] = qdd[:, 0] + qdd[:, 1]
    Y[:, 1, 3] = qdd[:, 1]
    Y[:, 1, 5] = qd[:, 1]
    if coulomb:
        Y[:, 0, 6] = np.tanh(qd[:, 0] / v0)
        Y[:, 1, 7] = np.tanh(qd[:, 1] / v0)
    return Y


@register_learner
class RegressorFel(_OnlineFel):
    """Feedback-error learning of the arm's inverse dynamics with a known structure.

    .. math::

        u_{ff} = Y(q_d, \\dot q_d, \\ddot q_d)\\,\\theta, \\qquad
        \\theta_{k+1} = \\theta_k + \\Delta t\\, \\Gamma\\, Y^T u_{fb}(k)

    Kawato's nonlinear sub-systems of the desired trajectory with linear
    weights (000 note 1; the law is 001 eq. (7) with eta replaced by Y^T). The
    structure is :func:`two_link_regressor`; theta starts at zero and is learned
    from the feedback torque alone: the learner never reads the model.

    Parameters
    ----------
    alpha : float or (n_arms,), optional
        Overall adaptation gain: the rate [1/s] of every excited direction with the
        excitation preconditioner, or Gamma = alpha diag(1 / scale_i^2) with
        ``preconditioner="scales"``. None: 5, lowered for the sensor delay.
    accel_scale, vel_scale : float [rad/s^2], [rad/s]
        Typical sizes of the acceleration and velocity columns (``"scales"`` only).
    coulomb : bool
        Learn smoothed Coulomb friction too (default False: the shipped arms have
        no dry friction, and the two tanh columns, nearly collinear with the
        damping columns on a smooth path, slow the convergence of the others).
    friction_v0 : float [rad/s]
    preconditioner : {"excitation", "scales"}
    regularization : float
        eps of the excitation preconditioner (relative).
    """

    name = "regressor-fel"
    default_alpha = 5.0

    def __init__(self, *, alpha=None, accel_scale: float = 20.0, vel_scale: float = 2.0, coulomb: bool = False,
                 friction_v0: float = 0.05, preconditioner: str = "excitation", regularization: float = 1e-3,
                 **kw) -> None:
        self.accel_scale = _positive("accel_scale", accel_scale)
        self.vel_scale = _positive("vel_scale", vel_scale)
        if not isinstance(coulomb, (bool, np.bool_)):
            raise ConfigError(f"coulomb must be true or false, got {coulomb!r}")
        self.coulomb = bool(coulomb)
        if preconditioner not in ("excitation", "scales"):
            raise ConfigError(f"preconditioner must be 'excitation' or 'scales', got {preconditioner!r}")
        self.preconditioner = preconditioner
        self.regularization = _positive("regularization", regularization)
        self.friction_v0 = _positive("friction_v0", friction_v0)
        self._p = 8 if self.coulomb else 6
        super().__init__(alpha=alpha, **kw)
        self._theta = self.p["theta"]
        self._ff = np.zeros((self.n_arms, 2))

    def param_shapes(self):
        return {"theta": (self._p,)}

    def options(self):
        return {"accel_scale": self.accel_scale, "vel_scale": self.vel_scale, "coulomb": self.coulomb,
                "friction_v0": self.friction_v0, "preconditioner": self.preconditioner,
                "regularization": self.regularization, "param_names": list(REGRESSOR_PARAM_NAMES[: self._p])}

    def prepare(self, reference, *, learn):
        target = super().prepare(reference, learn=learn)
        Y = two_link_regressor(reference.q, reference.qd, reference.qdd, coulomb=self.coulomb, v0=self.friction_v0)
        self._Yt = np.ascontiguousarray(Y.transpose(0, 2, 1))  # (N, p, 2): u_ff = theta Y^T per arm row
        if self.learning:
            Yf = Y.reshape(-1, self._p)
            if self.preconditioner == "excitation":
                # Gamma = (R + eps I)^-1, R = mean_k Y_k^T Y_k over the segment (reference only):
                # every excited direction of theta adapts at the same rate alpha [1/s]
                G = excitation_gain(Yf, self.regularization, n_steps=Y.shape[0])
            else:
                scales = np.array([self.accel_scale] * 4 + [self.vel_scale] * 2 + [1.0] * (self._p - 6))
                G = np.diag(1.0 / scales ** 2)
            self._set_gained_regressor(Y @ G.T)  # rows Y_k Gamma^T (Gamma symmetric)
        return target

    def static_plan(self):
        if self.learning:
            return None
        return np.einsum("ap,kpj->kaj", self._theta, self._Yt)

    def u_ff(self, k):
        np.dot(self._theta, self._Yt[k], out=self._ff)  # u_ff = Y(q_d, qd_d, qdd_d) theta
        return self._ff
