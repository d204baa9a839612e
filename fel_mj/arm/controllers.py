"""Controllers of the two-link arm: PD, MIMO-FEL, regressor FEL, and the oracle.

Every controller has the same interface and sees what a real controller sees:
the measured joint angles and velocities, the reference (a planned path, known
in full before the segment starts) and the time. Only :class:`OracleFeedforward`
(so named) reads the model.

The interface, in the order the trial loop calls it::

    ctrl.reset(dt)                      # once per run: the control period [s]
    ctrl.prepare(reference, learn=True) # per segment: precompute everything that
                                        # depends only on the reference (vectorised)
    for k in range(N):
        tau0, tau1 = ctrl.step(k, q0, q1, qd0, qd1)   # lean, allocation-light
    ctrl.tau_ff, ctrl.tau_fb, ctrl.e, ctrl.param_trace  # (N, 2), (N, 2), (N, 2), (N,)

``step`` takes plain floats (a 2-vector as two Python floats costs less than a
numpy array at 1 kHz) and returns the commanded torque as a tuple of two
floats; it writes its feedforward and feedback parts and the fed-back error
into the per-segment buffers that ``prepare`` allocated.

Every FEL controller uses the PD law of :class:`PDController` as its fixed
feedback K_fb and learns from its output u_fb (Kawato's feedback-error
learning; 001 eq. (7)).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy.linalg import expm
from scipy.signal import cont2discrete, lfilter, ss2tf

from fel_mj.arm.types import Reference
from fel_mj._check import finite_number
from fel_mj.errors import ConfigError, ParameterError
from fel_mj.lti.parameterization import companion

__all__ = [
    "DEFAULT_KP",
    "DEFAULT_KD",
    "Controller",
    "PDController",
    "Prefilter",
    "MimoFelController",
    "MIMO_VARIANTS",
    "DELAY_ALPHA_PRODUCT",
    "delay_safe_alpha",
    "RegressorFelController",
    "OracleFeedforward",
    "CONTROLLER_KINDS",
    "make_controller",
    "check_gains",
    "delay_steps",
    "two_link_regressor",
    "REGRESSOR_PARAM_NAMES",
    "spr_margins",
]

#: Default PD gains per joint (shoulder, elbow) [N m/rad] and [N m s/rad], tuned on
#: models/twolink.xml. With H the largest diagonal of M(q) along the default 8
#: (0.0689, 0.0116 kg m^2) they give omega_n = 12.0, 13.1 rad/s, zeta = 0.72, 0.82,
#: and K_D^2 / (H K_P) = 2.09, 2.70 > 1 (Nakanishi-Schaal; :func:`spr_margins`). On
#: models/twolink_heavy.xml (H = 0.0985, 0.0214): 10.1, 9.7 rad/s, zeta 0.60, ratio 1.46.
DEFAULT_KP: tuple[float, float] = (10.0, 2.0)
DEFAULT_KD: tuple[float, float] = (1.2, 0.25)


def check_gains(kp, kd) -> tuple[np.ndarray, np.ndarray]:
    """The one checker for PD gains: two finite numbers per joint, kp > 0, kd >= 0.

    Parameters
    ----------
    kp : float or (2,) array_like [N m/rad]
    kd : float or (2,) array_like [N m s/rad]

    Returns
    -------
    kp, kd : (2,) ndarray
    """
    out = []
    for name, g, strict in (("kp", kp, True), ("kd", kd, False)):
        try:
            a = np.broadcast_to(np.asarray(g, dtype=float), (2,)).copy()
        except (TypeError, ValueError):
            raise ConfigError(f"{name} must be one number or two (shoulder, elbow), got {g!r}") from None
        if not np.all(np.isfinite(a)) or (np.any(a <= 0) if strict else np.any(a < 0)):
            bound = "> 0" if strict else ">= 0"
            raise ConfigError(f"{name} must be finite and {bound} per joint, got {a.tolist()}")
        out.append(a)
    return out[0], out[1]


def delay_steps(delay: float, dt: float, *, what: str = "delay") -> int:
    """The one checker of a sensor delay: a whole number of control steps >= 0.

    Parameters
    ----------
    delay : float [s]
    dt : float [s]
        The control period.
    what : str
        Name in the error message.

    Returns
    -------
    int
        delay / dt.
    """
    n = delay / dt
    steps = int(round(n)) if math.isfinite(n) else -1
    if not n >= 0 or steps < 0 or abs(n - steps) > 1e-6 * max(1.0, n):
        raise ConfigError(f"{what} must be a whole number of {1e3 * dt:g} ms control steps >= 0, "
                          f"got {1e3 * delay:g} ms")
    return steps


def _check_positive(name: str, x, cls=ConfigError) -> float:
    return finite_number(x, name, strict=True, must="must be a positive number", error=cls)


class Controller:
    """The common interface (see the module docstring). Subclasses implement ``step``.

    Attributes
    ----------
    kind : str
        Short name used on the command line and in parameter files.
    kp, kd : (2,) ndarray
        The PD gains of the fixed feedback K_fb.
    learning : bool
        Whether the current segment updates the parameters (set by ``prepare``).
    tau_ff, tau_fb, e : (N, 2) ndarray
        Per-segment buffers filled by ``step``: feedforward [N m], feedback [N m],
        fed-back error (target minus measurement) [rad].
    target_q, target_qd : (N, 2) ndarray
        What the feedback tracks (the reference, or its prefiltered version) [rad], [rad/s].
    param_trace : (N,) ndarray
        Parameter norm after each step (zeros for a controller that does not learn).
    """

    kind = "controller"

    def __init__(self, kp=DEFAULT_KP, kd=DEFAULT_KD, *, sensor_delay: float = 0.0) -> None:
        self.kp, self.kd = check_gains(kp, kd)
        sd = float(sensor_delay) if isinstance(sensor_delay, (int, float)) else float("nan")
        if not (math.isfinite(sd) and sd >= 0):
            raise ConfigError(f"sensor_delay must be a finite number of seconds >= 0, got {sensor_delay!r}")
        self.sensor_delay = sd
        self._delay_steps = 0
        self._kp0, self._kp1 = float(self.kp[0]), float(self.kp[1])
        self._kd0, self._kd1 = float(self.kd[0]), float(self.kd[1])
        self.dt: float | None = None
        self.learning = False
        self._alloc(0)

    # -- lifecycle -------------------------------------------------------------
    def reset(self, dt: float) -> None:
        """Start a run with control period ``dt`` [s]. Learned parameters are kept."""
        self.dt = _check_positive("dt", dt)
        self._delay_steps = delay_steps(self.sensor_delay, self.dt, what="sensor_delay")

    def _delayed(self, a: np.ndarray, fill_first: bool = False) -> np.ndarray:
        """Rows of ``a`` delayed by the known sensor delay (the first row, or zeros, before)."""
        d = self._delay_steps
        if d == 0:
            return a
        out = np.empty_like(a)
        n = a.shape[0]
        m = min(d, n)
        out[:m] = a[0] if fill_first else 0.0
        if d < n:
            out[d:] = a[:-d]
        return out

    def prepare(self, reference: Reference, *, learn: bool = True) -> None:
        """Precompute everything reference-only for one segment and allocate its buffers."""
        if self.dt is None:
            self.reset(reference.dt)
        if abs(reference.dt - self.dt) > 1e-12:
            raise ConfigError(f"reference dt {reference.dt} differs from the control period {self.dt}")
        self._alloc(reference.n_steps)
        self.learning = bool(learn)
        self._prepare_target(reference)
        self._prepare_feedforward(reference)
        # with a known sensor delay d the measurement at step k is the state of step k - d:
        # compare it with the target of step k - d (at perfect tracking u_fb = 0 again)
        self._w = self._delayed(self.target_q, fill_first=True).tolist()
        self._wd = self._delayed(self.target_qd, fill_first=True).tolist()

    def _alloc(self, n: int) -> None:
        self.tau_ff = np.zeros((n, 2))
        self.tau_fb = np.zeros((n, 2))
        self.e = np.zeros((n, 2))
        self.param_trace = np.full(n, self.param_norm())

    def _prepare_target(self, reference: Reference) -> None:
        self.target_q = np.array(reference.q)
        self.target_qd = np.array(reference.qd)

    def _prepare_feedforward(self, reference: Reference) -> None:
        pass

    # -- per step --------------------------------------------------------------
    def step(self, k: int, q0: float, q1: float, qd0: float, qd1: float) -> tuple[float, float]:
        """One control step: the torque (tau0, tau1) [N m] from the measured state."""
        raise NotImplementedError

    # -- parameters ------------------------------------------------------------
    def params(self) -> dict[str, np.ndarray]:
        """The learned parameters (copies); empty for a controller that does not learn."""
        return {}

    def load_params(self, params: Mapping[str, Any]) -> None:
        """Load parameters saved by :meth:`params`; raises ParameterError on a mismatch."""
        if params:
            raise ParameterError(f"{self.kind} has no learned parameters, got {sorted(params)}")

    def param_norm(self) -> float:
        """Frobenius norm of the learned parameters (0 if none)."""
        return 0.0

    def structure(self) -> dict[str, Any]:
        """JSON-serializable description of the controller (what a parameter file must match)."""
        return {"kind": self.kind, "kp": self.kp.tolist(), "kd": self.kd.tolist(),
                "sensor_delay": self.sensor_delay}


class PDController(Controller):
    """PD feedback alone: the baseline, and the fixed K_fb of every FEL controller.

    .. math::

        u_{fb} = K_P (q_{ref} - q) + K_D (\\dot q_{ref} - \\dot q)

    with diagonal gains (one per joint).
    """

    kind = "pd"

    def step(self, k, q0, q1, qd0, qd1):
        w0, w1 = self._w[k]
        v0, v1 = self._wd[k]
        e0 = w0 - q0
        e1 = w1 - q1
        fb0 = self._kp0 * e0 + self._kd0 * (v0 - qd0)
        fb1 = self._kp1 * e1 + self._kd1 * (v1 - qd1)
        self.e[k] = (e0, e1)
        self.tau_fb[k] = (fb0, fb1)
        return fb0, fb1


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
        _check_positive("prefilter omega", self.omega)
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


#: The product alpha * d (adaptation rate [1/s] times sensor delay [s]) that the
#: delay-safe default alpha stays below (:func:`delay_safe_alpha`). Measured on the
#: default 8 with the controller told the delay (10 trials, alpha halved per step):
#: both preconditioned learners stayed stable at alpha d = 0.05 and diverged at
#: alpha d = 0.1, at 5 ms (MIMO), 10 ms (MIMO) and 20 ms (MIMO and regressor).
DELAY_ALPHA_PRODUCT = 0.05


def delay_safe_alpha(alpha: float, delay: float, product: float = DELAY_ALPHA_PRODUCT) -> float:
    """A default adaptation gain lowered for a sensor delay: alpha / (1 + alpha d / c).

    The learning loop closes through the delay: an integrator of rate alpha
    [1/s] behind a delay d loses its phase margin as alpha d grows, so a safe
    rate scales as 1/d for large d and is alpha itself at d = 0. With c =
    :data:`DELAY_ALPHA_PRODUCT` the product alpha' d stays below c for every d.

    Parameters
    ----------
    alpha : float
        The gain at zero delay (the controller's default).
    delay : float [s]
        The sensor delay, >= 0.
    product : float
        c, the alpha d the result stays below.

    Returns
    -------
    float
    """
    return float(alpha) / (1.0 + float(alpha) * float(delay) / float(product))


class _FelBase(Controller):
    """What the learning controllers share: the adaptation gain alpha.

    ``alpha=None`` takes ``default_alpha``, lowered for the sensor delay by
    :func:`delay_safe_alpha`; a given alpha is used as given.
    """

    def __init__(self, kp, kd, *, alpha: float | None, default_alpha: float, sensor_delay: float = 0.0) -> None:
        super().__init__(kp, kd, sensor_delay=sensor_delay)
        if alpha is None:
            self.alpha = delay_safe_alpha(default_alpha, self.sensor_delay)
            self.alpha_source = ("default" if self.sensor_delay == 0 else
                                 f"default {default_alpha:g} lowered for the {1e3 * self.sensor_delay:g} ms delay: "
                                 f"alpha / (1 + alpha d / {DELAY_ALPHA_PRODUCT:g})")
        else:
            self.alpha = _check_positive("alpha", alpha)
            self.alpha_source = "given"

    def structure(self):
        s = super().structure()
        s["alpha"] = self.alpha
        s["alpha_source"] = self.alpha_source
        return s


#: The MIMO-FEL presets (``variant=``): what eta holds, the gain matrix, and the default
#: alpha at zero sensor delay. Measured comparison (40 trials, % of PD) in the class docstring.
MIMO_VARIANTS: dict[str, dict[str, Any]] = {
    # eta = [tau_c s W r, (tau_c s)^2 W r] per joint, Gamma = alpha (R + eps I)^-1; alpha [1/s]
    "default": {"u_filter": False, "position_term": False, "bias": False, "preconditioner": "excitation",
                "alpha": 20.0},
    # 001 eqs. (4), (6), (7) as printed: the full eta (W r, its derivatives, the u0-hat block
    # of footnote 3), Gamma = alpha I; alpha [1/(N m s)] in the scaled eta
    "001": {"u_filter": True, "position_term": True, "bias": False, "preconditioner": "none",
            "alpha": 800.0},
}


class MimoFelController(_FelBase):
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
    torque (zero-order hold).

    Two presets (``variant``, :data:`MIMO_VARIANTS`):

    ``"default"``: eta = [tau_c s W r, (tau_c s)^2 W r] per joint, with the
    excitation preconditioner Gamma = alpha (R + eps I)^{-1}, R = mean(eta
    eta^T) over the segment (reference only), so every excited direction
    adapts at the same rate alpha [1/s]; on an ellipse R is rank-deficient
    (001 Theorem 1) and eps keeps Gamma finite. The two blocks it leaves out
    carry no unknown for this arm:

    - the u0-hat block: 000 eqs. (31)-(35) with n = k (the arm is of order 2
      and relative degree 2 per joint) leave no free d-hat; d-bar = m = f - w
      is known, and it is 0 when F is built from W's own denominator d(s), as
      here, so the true G_0 = 0;
    - the W r term: P^{-1} W = (M s^2 + D s) W has no s^0 term because the
      arm has no stiffness (horizontal plane, no gravity, no springs), so the
      true coefficient of W r is 0 (000 Section 4.2: "since W is known, the
      number of unknown parameters can be reduced").

    ``"001"``: 001 eqs. (4), (6), (7) as printed: W r, its derivatives and the
    u0-hat block, Gamma = alpha I (alpha = 800 in the scaled eta; 1600 also
    ran, 3200 diverged on the 8 after 158 s). It tracks, better in the mean,
    but its parameters keep moving along directions the task does not pin
    down, and it is less robust. Measured against the default, 40 trials on
    the default tasks, RMS pen error in % of PD as trial 9 / trial 39 / worst
    of trials 10-39 (``python scripts/write_char.py 8 --compare --trials 40``
    prints both rows; ``ellipse.py --loops 2``, ``--model
    models/twolink_heavy.xml``, ``--duration 1.5`` for the others):

    ==================  ====================  ====================
    task                default               001, alpha 800
    ==================  ====================  ====================
    8                   2.60 / 2.60 / 2.60    2.14 / 1.97 / 2.14
    0                   3.21 / 3.21 / 3.21    2.89 / 2.83 / 2.89
    ellipse, 2 loops    3.50 / 3.48 / 3.49    2.54 / 2.67 / 3.23
    8, heavy arm        2.07 / 2.06 / 2.07    1.14 / 1.18 / 1.18
    8 in 1.5 s          4.18 at trial 9       diverged in trial 0
    |Theta| on the 8    5.66 -> 7.03          0.21 -> 4.77
    ==================  ====================  ====================

    The default settles: within 0.02 points of % of PD from trial 4 (8, 0),
    7 (heavy) and 12 (ellipse) on. The printed law is lower on the default
    tasks but settles only after trial 32-39, and |Theta| still grows at
    trial 39; at alpha 400 it burst on the ellipse to 5.8, 6.6 and 8.9% at
    trials 24, 28 and 34 (without diverging) and crept from 1.10% to 1.87% on
    the heavy arm; on the faster
    1.5 s eight it diverged in the first trial at every alpha tried
    (100-800); and it has no safe alpha with a sensor delay (below). Hence the
    default. What diverges on the default 8 is the u0-hat block *without* the
    W r term (``u_filter=True, position_term=False``): within the first
    trial at alpha 1, 2 and 5 (preconditioned, 0.6-0.95 s) and within 1.3-14 s
    at alpha 150, 50 and 20 (plain law).

    With a sensor delay d the default alpha is lowered to
    ``alpha / (1 + alpha d / c)`` (:func:`delay_safe_alpha`); a given alpha is
    used as given. Measured on the default 8, 10 trials, the controller told
    the delay, last trial in % of PD: 3.2 (5 ms, alpha 6.7), 3.8 (10 ms, 4.0),
    4.9 (20 ms, 2.2); twice the rule's alpha diverged at 20 ms. The ``"001"``
    preset has no safe default with a delay: with the same rule it drifted up
    at 1 and 2 ms (alpha 47 and 24: 5.0 -> 9.0% and 8.9 -> 16.8% of PD over
    20 trials) and diverged at 3 ms (alpha 16); at 5, 10 and 20 ms it
    diverged at every alpha tried (2.5-400). So it refuses ``alpha=None``
    with a delay.

    Parameters
    ----------
    kp, kd : float or (2,) array_like
        PD gains of the fixed feedback K_fb.
    alpha : float, optional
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
    sensor_delay : float [s]
        The known delay of the measurement (a whole number of control steps).

    Notes
    -----
    A linear Q represents M qdd + D qd with constant M and D; the arm's
    inertia varies with the elbow angle and its Coriolis terms are bilinear,
    so a linear Q learns the best linear fit around the task and no better;
    see :class:`RegressorFelController` for the nonlinear structure.
    """

    kind = "mimo-fel"

    def __init__(self, kp=DEFAULT_KP, kd=DEFAULT_KD, *, alpha: float | None = None, variant: str = "default",
                 prefilter: Prefilter | None = None, u_filter: bool | None = None, bias: bool | None = None,
                 position_term: bool | None = None, preconditioner: str | None = None,
                 regularization: float = 1e-3, time_scale: float = 0.1, sensor_delay: float = 0.0) -> None:
        if variant not in MIMO_VARIANTS:
            raise ConfigError(f"MIMO-FEL variant must be one of {', '.join(MIMO_VARIANTS)}, got {variant!r}")
        self.variant = variant
        preset = MIMO_VARIANTS[variant]
        self.prefilter = prefilter if prefilter is not None else Prefilter()
        if not isinstance(self.prefilter, Prefilter):
            raise ConfigError(f"prefilter must be a Prefilter, got {type(prefilter).__name__}")
        self.u_filter = bool(preset["u_filter"] if u_filter is None else u_filter)
        self.bias = bool(preset["bias"] if bias is None else bias)
        self.position_term = bool(preset["position_term"] if position_term is None else position_term)
        preconditioner = preset["preconditioner"] if preconditioner is None else preconditioner
        if preconditioner not in ("excitation", "none"):
            raise ConfigError(f"preconditioner must be 'excitation' or 'none', got {preconditioner!r}")
        self.preconditioner = preconditioner
        self.regularization = _check_positive("regularization", regularization)
        self.time_scale = _check_positive("time_scale", time_scale)
        k = int(self.prefilter.order)
        self._i0 = 0 if self.position_term else 1  # first derivative order kept in eta
        self._n_r = 2 * (k + 1 - self._i0)
        self._n_u = 2 * k if self.u_filter else 0
        self.n_eta = self._n_r + self._n_u + (1 if self.bias else 0)
        self.Theta = np.zeros((2, self.n_eta))
        super().__init__(kp, kd, alpha=alpha, default_alpha=preset["alpha"], sensor_delay=sensor_delay)
        if alpha is None and self.sensor_delay > 0 and self.u_filter and self.preconditioner == "none":
            # measured on the default 8, controller told the delay (class docstring): 1 and 2 ms drift
            # up over 20 trials, 3 ms diverges, 5-20 ms diverge at every alpha tried (2.5-400)
            raise ConfigError(f"MIMO-FEL variant {variant!r} (the u0-hat block, Gamma = alpha I) has no safe "
                              f"default alpha with a {1e3 * self.sensor_delay:g} ms sensor delay: use the "
                              f"default variant, or give alpha explicitly")
        # one buffer [r-part | u-part | bias | u_ff]: eta is its head, the u-filter's input
        # vector [u-part, bias, u_ff] its tail, so a step copies nothing but the r-part
        self._buf = np.zeros(self.n_eta + 2)
        self._eta_buf = self._buf[: self.n_eta]
        self._xu = self._buf[self._n_r: self._n_r + self._n_u]
        self._z = self._buf[self._n_r:]
        self._ffv = self._buf[self.n_eta:]
        self._xnew = np.zeros(self._n_u)
        if self.bias:
            self._buf[self.n_eta - 1] = 1.0

    @classmethod
    def as_printed(cls, kp=DEFAULT_KP, kd=DEFAULT_KD, **options) -> "MimoFelController":
        """001 eqs. (4), (6), (7) as printed: ``MimoFelController(variant="001", ...)``."""
        return cls(kp, kd, variant="001", **options)

    @property
    def u_filter_state(self) -> np.ndarray:
        """The u0-hat filter state, (2k,) joint-major: [W u_ff, tau_c s W u_ff, ...] per joint [N m] (a copy)."""
        return self._xu.copy()

    def structure(self):
        s = super().structure()
        s.update(variant=self.variant,
                 prefilter={"omega": self.prefilter.omega, "order": int(self.prefilter.order),
                            "preview": self.prefilter.preview, "poly": self.prefilter.poly.tolist()},
                 u_filter=self.u_filter, bias=self.bias, position_term=self.position_term,
                 preconditioner=self.preconditioner, regularization=self.regularization,
                 time_scale=self.time_scale, n_eta=self.n_eta)
        return s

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
        # x(k+1) = M [x(k); bias; u_ff(k)], block-diagonal per joint (002 eq. (16))
        nb = 1 if self.bias else 0
        M = np.zeros((self._n_u, self._n_u + nb + 2))
        if self.u_filter:
            for j in range(2):
                M[j * k:(j + 1) * k, j * k:(j + 1) * k] = Ad
                M[j * k:(j + 1) * k, self._n_u + nb + j] = Bd
        self._M_u = M
        self._xu[:] = 0.0

    def _prepare_target(self, reference):
        k = int(self.prefilter.order)
        D = self.prefilter.filter_states(np.asarray(reference.q), reference.dt)  # (N, k+1, 2)
        self.target_q = D[:, 0].copy()
        self.target_qd = D[:, 1].copy()
        scale = self.time_scale ** np.arange(k + 1)
        r_part = (D * scale[None, :, None])[:, self._i0:].transpose(0, 2, 1).reshape(D.shape[0], -1)  # joint-major
        n = D.shape[0]
        eta = np.zeros((n, self.n_eta))
        eta[:, : self._n_r] = r_part
        if self.bias:
            eta[:, -1] = 1.0
        self._eta = eta
        self._r_part = np.ascontiguousarray(r_part)
        self._fb = np.zeros((2, 1))
        self._dTheta = np.zeros_like(self.Theta)
        self._adt = self.alpha * self.dt
        self._etap = eta
        self._u_gain = 1.0
        if self.preconditioner == "excitation" and self.learning:
            # Gamma = (R + eps I)^-1 on the reference-only entries of eta (r-part, bias),
            # R = mean_k eta_k eta_k^T over the segment: every excited direction adapts
            # at the rate alpha [1/s]; the u-part (not known in advance) gets 1/mean(diag R).
            idx = np.r_[0:self._n_r, (self.n_eta - 1) if self.bias else []].astype(int)
            E = eta[:, idx]
            R = E.T @ E / n
            tr = np.trace(R) / R.shape[0]
            P = np.linalg.inv(R + self.regularization * tr * np.eye(R.shape[0])) if tr > 0 else np.zeros_like(R)
            etap = np.zeros_like(eta)
            etap[:, idx] = E @ P
            self._etap = etap
            self._u_gain = 1.0 / tr if tr > 0 else 0.0
        d = self._delay_steps
        if self.learning and d > 0:
            # u_fb(k) answers the feedforward of step k - d: pair it with eta(k - d) (zeros before)
            self._etap = self._delayed(self._etap)
        # the learning row of each step: precomputed (no u-part), or built in this buffer
        self._etap_buf = np.zeros(self.n_eta)
        self._etap_u = self._etap_buf[self._n_r: self._n_r + self._n_u]
        self._plain = self._etap is eta  # the learning row is eta itself (Gamma = alpha I, no delay)
        # the u-part of eta along the segment, for the delayed pairing (row k - d at step k)
        self._xu_hist = np.zeros((n, self._n_u)) if (self.u_filter and self.learning and d > 0) else None

    def step(self, k, q0, q1, qd0, qd1):
        w0, w1 = self._w[k]
        v0, v1 = self._wd[k]
        e0 = w0 - q0
        e1 = w1 - q1
        fb0 = self._kp0 * e0 + self._kd0 * (v0 - qd0)
        fb1 = self._kp1 * e1 + self._kd1 * (v1 - qd1)
        if self.u_filter:
            eta = self._eta_buf
            eta[: self._n_r] = self._r_part[k]
        else:
            eta = self._eta[k]
        ff = self._ffv
        np.dot(self.Theta, eta, out=ff)  # 001 eq. (6): u_ff = u0-hat = Theta eta
        ff0, ff1 = ff.tolist()
        if self.learning:
            fb = self._fb  # (2, 1)
            fb[0, 0] = self._adt * fb0
            fb[1, 0] = self._adt * fb1
            if self._plain:
                etap = eta
            elif self.u_filter:
                etap = self._etap_buf
                etap[:] = self._etap[k]  # r-part (and bias) of Gamma eta(k - d); u-part below
                hist = self._xu_hist
                if hist is None:
                    np.multiply(self._xu, self._u_gain, out=self._etap_u)
                else:
                    hist[k] = self._xu
                    d = self._delay_steps
                    if k >= d:
                        np.multiply(hist[k - d], self._u_gain, out=self._etap_u)
                    else:
                        self._etap_u[:] = 0.0
            else:
                etap = self._etap[k]
            np.multiply(fb, etap, out=self._dTheta)  # u_fb (Gamma eta)^T, no allocation
            self.Theta += self._dTheta  # 001 eq. (7), Euler step; 002 eq. (23)
            self.param_trace[k] = math.sqrt(float(np.vdot(self.Theta, self.Theta)))
        if self.u_filter:
            # 002 eq. (16): xi_2(k+1) = F xi_2(k) + g u0-hat(k), per joint, in scaled coordinates
            np.dot(self._M_u, self._z, out=self._xnew)
            self._xu[:] = self._xnew
        self.e[k] = (e0, e1)
        self.tau_fb[k] = (fb0, fb1)
        self.tau_ff[k] = (ff0, ff1)
        return ff0 + fb0, ff1 + fb1

    def prepare(self, reference, *, learn=True):
        # the u-filter state carries over from the previous segment: the filter of
        # 002 eq. (16) runs continuously, as in a real controller (reset() clears it)
        super().prepare(reference, learn=learn)
        self.param_trace[:] = self.param_norm()

    def params(self):
        return {"Theta": self.Theta.copy()}

    def load_params(self, params):
        self.Theta = _take(params, "Theta", (2, self.n_eta), self.kind).copy()
        self._dTheta = np.zeros_like(self.Theta)

    def param_norm(self):
        return float(np.linalg.norm(self.Theta))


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
    Kawato's nonlinear sub-systems, Slotine-Li's regressor (000 note 1).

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


class RegressorFelController(_FelBase):
    """Feedback-error learning of the arm's inverse dynamics with a known structure.

    .. math::

        u_{ff} = Y(q_d, \\dot q_d, \\ddot q_d)\\,\\theta, \\qquad
        \\theta_{k+1} = \\theta_k + \\Delta t\\, \\Gamma\\, Y^T u_{fb}(k)

    Kawato's nonlinear sub-systems of the desired trajectory with linear
    weights (000 note 1; the law is 001 eq. (7) with eta replaced by Y^T). The
    structure is :func:`two_link_regressor`; theta starts at zero and is learned
    from the feedback torque alone: the controller never reads the model.

    Parameters
    ----------
    kp, kd : float or (2,) array_like
    alpha : float, optional
        Overall adaptation gain: the rate [1/s] of every excited direction with the
        excitation preconditioner, or Gamma = alpha diag(1 / scale_i^2) with
        ``preconditioner="scales"``. None: 5, lowered for the sensor delay by
        :func:`delay_safe_alpha`.
    accel_scale, vel_scale : float [rad/s^2], [rad/s]
        Typical sizes of the acceleration and velocity columns: they make the
        adaptation rate of every parameter comparable (defaults 20 and 2).
    coulomb : bool
        Learn smoothed Coulomb friction too (default False: the shipped arms have
        no dry friction, and the two tanh columns, nearly collinear with the
        damping columns on a smooth path, slow the convergence of the others).
    """

    kind = "regressor-fel"

    def __init__(self, kp=DEFAULT_KP, kd=DEFAULT_KD, *, alpha: float | None = None, accel_scale: float = 20.0,
                 vel_scale: float = 2.0, coulomb: bool = False, friction_v0: float = 0.05,
                 preconditioner: str = "excitation", regularization: float = 1e-3,
                 sensor_delay: float = 0.0) -> None:
        self.accel_scale = _check_positive("accel_scale", accel_scale)
        self.vel_scale = _check_positive("vel_scale", vel_scale)
        self.coulomb = bool(coulomb)
        if preconditioner not in ("excitation", "scales"):
            raise ConfigError(f"preconditioner must be 'excitation' or 'scales', got {preconditioner!r}")
        self.preconditioner = preconditioner
        self.regularization = _check_positive("regularization", regularization)
        self.friction_v0 = _check_positive("friction_v0", friction_v0)
        p = 8 if self.coulomb else 6
        self.theta = np.zeros(p)
        scales = np.array([accel_scale] * 4 + [vel_scale] * 2 + [1.0] * (p - 6))
        self.gamma = 1.0 / scales ** 2
        super().__init__(kp, kd, alpha=alpha, default_alpha=5.0, sensor_delay=sensor_delay)

    def structure(self):
        s = super().structure()
        s.update(alpha=self.alpha, accel_scale=self.accel_scale, vel_scale=self.vel_scale,
                 coulomb=self.coulomb, friction_v0=self.friction_v0,
                 preconditioner=self.preconditioner, regularization=self.regularization,
                 param_names=list(REGRESSOR_PARAM_NAMES[: self.theta.size]))
        return s

    def _prepare_feedforward(self, reference):
        Y = two_link_regressor(self.target_q, self.target_qd, reference.qdd,
                               coulomb=self.coulomb, v0=self.friction_v0)
        self._Y = Y
        if not self.learning:
            self._YG = None
        elif self.preconditioner == "excitation":
            # Gamma = alpha (R + eps I)^-1, R = mean_k Y_k^T Y_k over the segment (reference only):
            # every excited direction of theta adapts at the same rate alpha [1/s].
            Yf = Y.reshape(-1, Y.shape[2])
            R = (Yf.T @ Yf) / Y.shape[0]
            eps = self.regularization * np.trace(R) / R.shape[0]
            if eps > 0:
                G = self.alpha * np.linalg.inv(R + eps * np.eye(R.shape[0]))
            else:  # a reference that excites nothing (at rest): nothing to learn
                G = np.zeros_like(R)
            self._YG = (Yf @ (G.T * self.dt)).reshape(Y.shape)  # rows Y_k (Gamma dt)^T
        else:
            self._YG = Y * (self.alpha * self.dt * self.gamma)[None, None, :]
        if self._YG is not None:
            # u_fb(k) answers the feedforward of step k - d: pair it with Y(k - d)
            self._YG = self._delayed(self._YG)
        self._ff = np.zeros(2)
        self._fbv = np.zeros(2)
        self._g = np.zeros_like(self.theta)

    def step(self, k, q0, q1, qd0, qd1):
        w0, w1 = self._w[k]
        v0, v1 = self._wd[k]
        e0 = w0 - q0
        e1 = w1 - q1
        fb0 = self._kp0 * e0 + self._kd0 * (v0 - qd0)
        fb1 = self._kp1 * e1 + self._kd1 * (v1 - qd1)
        ff = self._ff
        np.dot(self._Y[k], self.theta, out=ff)
        ff0, ff1 = ff.tolist()
        if self.learning:
            fbv = self._fbv
            fbv[0] = fb0
            fbv[1] = fb1
            np.dot(fbv, self._YG[k], out=self._g)
            self.theta += self._g  # theta' = Gamma Y^T u_fb (001 eq. (7) with eta -> Y^T)
            self.param_trace[k] = math.sqrt(float(np.dot(self.theta, self.theta)))
        self.e[k] = (e0, e1)
        self.tau_fb[k] = (fb0, fb1)
        self.tau_ff[k] = (ff0, ff1)
        return ff0 + fb0, ff1 + fb1

    def prepare(self, reference, *, learn=True):
        super().prepare(reference, learn=learn)
        self.param_trace[:] = self.param_norm()

    def params(self):
        return {"theta": self.theta.copy()}

    def load_params(self, params):
        self.theta = _take(params, "theta", self.theta.shape, self.kind).copy()

    def param_norm(self):
        return float(np.linalg.norm(self.theta))


class OracleFeedforward(Controller):
    """ORACLE: the exact inverse dynamics of the reference, plus the same PD.

    .. math::

        u_{ff} = M(q_d) \\ddot q_d + c(q_d, \\dot q_d) + \\tau_{damping}(\\dot q_d)

    computed by ``ArmModel.inverse_dynamics`` (MuJoCo's mj_inverse). It reads
    the model, which no real controller could: it is the yardstick of what a
    perfect inverse model would achieve, used only for comparison.
    """

    kind = "oracle"

    def __init__(self, arm, kp=DEFAULT_KP, kd=DEFAULT_KD, *, sensor_delay: float = 0.0) -> None:
        if not hasattr(arm, "inverse_dynamics"):
            raise ConfigError("OracleFeedforward needs an ArmModel (with inverse_dynamics)")
        self._arm = arm
        super().__init__(kp, kd, sensor_delay=sensor_delay)

    def _prepare_feedforward(self, reference):
        q, qd, qdd = reference.q, reference.qd, reference.qdd
        ff = np.empty((reference.n_steps, 2))
        inv = self._arm.inverse_dynamics
        for i in range(reference.n_steps):
            ff[i] = inv(q[i], qd[i], qdd[i])
        self._ff_plan = ff
        self.tau_ff[:] = ff
        self._ffl = ff.tolist()

    def step(self, k, q0, q1, qd0, qd1):
        w0, w1 = self._w[k]
        v0, v1 = self._wd[k]
        e0 = w0 - q0
        e1 = w1 - q1
        fb0 = self._kp0 * e0 + self._kd0 * (v0 - qd0)
        fb1 = self._kp1 * e1 + self._kd1 * (v1 - qd1)
        ff0, ff1 = self._ffl[k]
        self.e[k] = (e0, e1)
        self.tau_fb[k] = (fb0, fb1)
        return ff0 + fb0, ff1 + fb1


def _take(params: Mapping[str, Any], key: str, shape, kind: str) -> np.ndarray:
    if not isinstance(params, Mapping) or key not in params:
        got = sorted(params) if isinstance(params, Mapping) else type(params).__name__
        raise ParameterError(f"{kind} parameters need the key {key!r}, got {got}")
    a = np.asarray(params[key], dtype=float)
    if a.shape != tuple(shape):
        raise ParameterError(f"{kind} parameter {key!r} must have shape {tuple(shape)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{kind} parameter {key!r} has non-finite entries")
    return a


#: Command-line names of the controllers.
CONTROLLER_KINDS: tuple[str, ...] = ("pd", "mimo-fel", "regressor-fel", "oracle")


def make_controller(kind: str, *, arm=None, kp=DEFAULT_KP, kd=DEFAULT_KD, alpha: float | None = None,
                    **options) -> Controller:
    """Build a controller by its command-line name.

    Parameters
    ----------
    kind : {"pd", "mimo-fel", "regressor-fel", "oracle"}
    arm : ArmModel
        Needed by the oracle only.
    kp, kd : PD gains.
    alpha : float, optional
        Adaptation gain of a learning controller (its default if None; an
        error for pd and oracle).
    **options
        Passed to the controller's constructor (``variant="001"`` for the
        printed MIMO-FEL, see :data:`MIMO_VARIANTS`).
    """
    if kind not in CONTROLLER_KINDS:
        raise ConfigError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    extra = dict(options)
    if alpha is not None:
        if kind in ("pd", "oracle"):
            raise ConfigError(f"alpha applies to a learning controller (mimo-fel, regressor-fel), not {kind}")
        extra["alpha"] = alpha
    if kind in ("pd", "oracle"):
        bad = sorted(set(extra) - {"sensor_delay"})
        if bad:
            raise ConfigError(f"{kind} takes no option {', '.join(bad)} (only sensor_delay)")
    if kind == "pd":
        return PDController(kp, kd, **{k: v for k, v in extra.items() if k == "sensor_delay"})
    if kind == "mimo-fel":
        return MimoFelController(kp, kd, **extra)
    if kind == "regressor-fel":
        return RegressorFelController(kp, kd, **extra)
    return OracleFeedforward(arm, kp, kd, **{k: v for k, v in extra.items() if k == "sensor_delay"})


def spr_margins(kp, kd, inertia_diag) -> dict[str, list[float]]:
    """The Nakanishi-Schaal condition K_D^2 > H K_P per joint, and the natural frequencies.

    For FEL around a PD loop on H qdd = u the error dynamics are strictly
    positive real when K_D^2 > H K_P (Nakanishi & Schaal, Neural Networks 17,
    2004): sufficient, not necessary.

    Parameters
    ----------
    kp, kd : (2,) [N m/rad], [N m s/rad]
    inertia_diag : (2,) array_like [kg m^2]
        The joint inertia estimate H per joint (state which one: e.g. the
        largest diagonal of M(q) over the task).

    Returns
    -------
    dict with ``ratio`` = K_D^2 / (H K_P) (> 1 means the condition holds),
    ``omega_n`` = sqrt(K_P / H) [rad/s] and ``zeta`` = K_D / (2 sqrt(K_P H)).
    """
    kp, kd = check_gains(kp, kd)
    H = np.asarray(inertia_diag, float).reshape(2)
    return {
        "ratio": (kd ** 2 / (H * kp)).tolist(),
        "omega_n": np.sqrt(kp / H).tolist(),
        "zeta": (kd / (2 * np.sqrt(kp * H))).tolist(),
    }
