"""Feature bases of the nonlinear learners: what each assumes of the arm, said plainly.

A basis maps the plan (q, q', q'' per joint) to a regressor Y (2 x p per sample), and the
learned feedforward is u_ff = Y theta, linear in the parameters theta (Kawato's nonlinear
sub-systems with linear weights; the Slotine-Li regressor form). Two bases:

- :class:`RevoluteBasis` (``basis="revolute"``): a Fourier basis in the elbow angle times the
  motion terms of second-order mechanics, with viscous and Coulomb friction per joint. It
  **assumes revolute joints moving in a horizontal plane**: nothing depends on the base angle,
  the inertia on the relative angle through one harmonic, the Coriolis terms are quadratic in
  the velocities. It is the planar two-link arm's own basis (not structure-free), but no
  parameter value of this arm: its 21 motion columns per joint span the inverse dynamics of
  every planar two-link chain.
- :class:`FourierFeatureBasis` (``basis="rff"``): random Fourier features of the normalised
  plan state (q, q', q''), plus the state itself (Rahimi & Recht, "Random features for
  large-scale kernel machines", NIPS 2007). It **assumes only that the inverse dynamics is a
  smooth function of (q, q', q'')** (a Gaussian kernel of the given length scale): no joint
  type, no mechanics, no friction model.

Every basis also gives the linearisation of its feedforward about the plan (:meth:`Basis.linearize`:
d(Y theta)/d q'', d q', d q), which the learners use to model how the closed loop turns a
feedforward error into the teaching signal u_fb (:mod:`fel_mj.arm.learners.sensitivity`).
No basis reads the model.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fel_mj._check import finite_number
from fel_mj.errors import ConfigError

__all__ = ["Basis", "nonnegative_mask", "stribeck_mask", "LagrangianBasis", "RevoluteBasis", "FourierFeatureBasis", "BASES", "make_basis", "MOTION_TERMS"]

#: The motion block of the revolute basis, per sample (tau_c-scaled): accelerations, velocities, velocity products.
MOTION_TERMS = ("a1", "a2", "v1", "v2", "v1v1", "v1v2", "v2v2")


class Basis:
    """A regressor of the plan: u_ff = Y(q, q', q'') theta, Y (N, 2, p).

    Attributes
    ----------
    name : str
    assumes : str
        What the basis assumes of the arm, in one sentence (printed in docs and logs).
    n_params : int
        p.
    affine_in_acceleration : bool
        Y = A(q, q') q'' + B(q, q'): what the filtered (acceleration-free) regressor of
        :class:`~fel_mj.arm.learners.inverse.DirectInverse` needs.
    """

    name = "basis"
    assumes = ""
    n_params = 0
    affine_in_acceleration = False

    def param_names(self) -> list[str]:
        raise NotImplementedError

    def regressor(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Y (N, 2, p) at the samples (q, qd, qdd), each (N, 2) [rad], [rad/s], [rad/s^2]."""
        raise NotImplementedError

    def linearize(self, theta: np.ndarray, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J_a, J_v, J_q), each (N, 2, 2): d(Y theta)/dq'', d(Y theta)/dq', d(Y theta)/dq at the samples.

        J_a is the inertia the model holds, J_v its damping (friction included), J_q its stiffness
        along the path; together the linear error dynamics of the arm as the model sees it.
        """
        raise NotImplementedError

    def options(self) -> dict[str, Any]:
        return {"basis": self.name}

    def param_scale(self) -> np.ndarray:
        """The typical size of each parameter (p,): the scale of a prior on theta, in the parameters' units."""
        return np.ones(self.n_params)


class DryFriction:
    r"""Dry friction per joint, as columns of a regressor: Coulomb, and optionally the Stribeck rise at low speed.

    .. math::

        \tau_{f,i} = c_i \tanh(\dot q_i / v_0)
                      + \sum_s c_{i,s} \tanh(\dot q_i / v_0)\, e^{-(\dot q_i / v_s)^2}

    on joint i's own velocity (a term of any geared joint: the friction of its gears and bearings
    opposes its own motion). The Stribeck columns (Armstrong-Helouvry, Dupont & Canudas de Wit,
    "A survey of models, analysis tools and compensation methods for the control of machines with
    friction", Automatica 30(7), 1994) let the friction be higher near rest than in motion, for a
    set of velocity scales v_s that spans the usual range rather than one fitted value.

    Parameters
    ----------
    v0 : float [rad/s]
        Smoothing of the sign (default 2 mrad/s).
    stribeck : tuple of float [rad/s]
        The v_s of the Stribeck columns (empty: Coulomb only).
    """

    def __init__(self, v0: float, stribeck=()) -> None:
        self.v0 = finite_number(v0, "friction_v0", strict=True, must="must be a positive velocity [rad/s] or None")
        try:
            vs = tuple(float(v) for v in (stribeck or ()))
        except (TypeError, ValueError):
            vs = (float("nan"),)
        if not all(np.isfinite(v) and v > 0 for v in vs):
            raise ConfigError(f"stribeck must be a list of positive velocities [rad/s], got {stribeck!r}")
        self.stribeck = vs
        self.per_joint = 1 + len(vs)
        self.n_params = 2 * self.per_joint

    def names(self) -> list[str]:
        out = []
        for j in ("shoulder", "elbow"):
            out.append(f"coulomb_{j} [N m]")
            out += [f"stribeck_{j}_vs{v:g} [N m]" for v in self.stribeck]
        return out

    def shapes(self, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(f, df/dq') of every column shape, each (N, 2, per_joint): joint j's shapes of its own velocity."""
        qd = np.asarray(qd, float)
        t = np.tanh(qd / self.v0)
        dt_ = (1.0 - t * t) / self.v0
        f = [t]
        df = [dt_]
        for v in self.stribeck:
            e = np.exp(-(qd / v) ** 2)
            f.append(t * e)
            df.append(dt_ * e - t * e * 2.0 * qd / (v * v))
        return np.stack(f, axis=-1), np.stack(df, axis=-1)

    def fill(self, Y: np.ndarray, qd: np.ndarray, start: int) -> None:
        """Write the columns into Y[:, :, start:start + n_params] (joint 0's first)."""
        f, _ = self.shapes(qd)
        k = self.per_joint
        Y[:, 0, start: start + k] = f[:, 0]
        Y[:, 1, start + k: start + 2 * k] = f[:, 1]

    def add_jv(self, Jv: np.ndarray, theta_f: np.ndarray, qd: np.ndarray) -> None:
        """Add d(tau_f)/dq' (diagonal) to Jv, where it is positive.

        The loop model takes dry friction as a damping only: where the friction curve falls with
        speed (a negative slope, the Stribeck effect that drives stick-slip) a linearisation would
        make the model's loop unstable, which the arm's is not (its dry friction sticks instead).
        """
        _, df = self.shapes(qd)
        k = self.per_joint
        for j in range(2):
            c = np.maximum(np.asarray(theta_f[j * k: (j + 1) * k], float), 0.0)
            Jv[:, j, j] += np.maximum(df[:, j] @ c, 0.0)

    def options(self) -> dict[str, Any]:
        return {"friction_v0": self.v0, "stribeck": list(self.stribeck)}


def nonnegative_mask(basis: "Basis") -> np.ndarray:
    """(p,) bool: the dry-friction coefficients, which physics keeps >= 0.

    Friction opposes motion (a Coulomb coefficient below zero would push the joint along), and the
    Stribeck columns carry the *excess* of friction near rest over its value in motion. A learner
    projects them onto >= 0 after each update (parameter projection, a standard robust
    modification of adaptive laws: Ioannou & Sun, *Robust Adaptive Control*, 1996, Section 8.5),
    so that a path that barely excites them cannot drive them to an unphysical value.
    """
    m = np.zeros(basis.n_params, dtype=bool)
    if getattr(basis, "friction", None) is not None:
        m[basis.n_params - basis.friction.n_params:] = True
    return m


def stribeck_mask(basis: "Basis") -> np.ndarray:
    """(p,) bool: the Stribeck columns, which live near rest and come last on a cold start."""
    m = np.zeros(basis.n_params, dtype=bool)
    f = getattr(basis, "friction", None)
    if f is not None and f.stribeck:
        start = basis.n_params - f.n_params
        for j in range(2):
            m[start + j * f.per_joint + 1: start + (j + 1) * f.per_joint] = True
    return m


def _shared_rows(phi: np.ndarray, friction: DryFriction | None, qd, n_params: int) -> np.ndarray:
    """Y (N, 2, p) with one shared feature row phi (N, r) per joint, then each joint's friction columns."""
    n, r = phi.shape
    Y = np.zeros((n, 2, n_params))
    Y[:, 0, :r] = phi
    Y[:, 1, r: 2 * r] = phi
    if friction:
        friction.fill(Y, np.asarray(qd, float), 2 * r)
    return Y


def _friction_options(f: DryFriction | None) -> dict[str, Any]:
    return {"friction_v0": None, "stribeck": []} if f is None else f.options()


def _friction(friction_v0, stribeck) -> DryFriction | None:
    if friction_v0 is None:
        if stribeck:
            raise ConfigError("stribeck columns need the Coulomb columns: give friction_v0 too")
        return None
    return DryFriction(friction_v0, stribeck)


class RevoluteBasis(Basis):
    """A Fourier basis in the elbow angle times the motion terms, plus friction per joint.

    .. math::

        \\tau_i = \\sum_{t, m} \\theta_{i,tm}\\, T_t(q)\\, m_m(\\dot q, \\ddot q)
                  + c_i \\tanh(\\dot q_i / v_0), \\qquad
        T = [1, \\cos h q_2, \\sin h q_2]_{h = 1..H}, \\quad
        m = [\\tau_c^2 \\ddot q_1, \\tau_c^2 \\ddot q_2, \\tau_c \\dot q_1, \\tau_c \\dot q_2,
             \\tau_c^2 \\dot q_1^2, \\tau_c^2 \\dot q_1 \\dot q_2, \\tau_c^2 \\dot q_2^2]

    Why it spans a planar two-link arm's inverse dynamics, without its equations: the inverse
    dynamics of a rigid chain of revolute joints is M(q) q'' + C(q, q') q' + D q' (second-order
    mechanics); M is built from dot products of link vectors, trigonometric polynomials of the
    joint angles; C is quadratic in q' with the derivatives of M as coefficients. In a horizontal
    plane nothing depends on the base angle q1 (rotating the whole chain changes no kinetic energy),
    and for two links one harmonic of the relative angle q2 is the highest a product of two link
    vectors holds. ``harmonics`` and ``base_angle`` widen the basis where those counting arguments
    fail (a gravity plane, more links). The "1" row times q'' and q' is the linear MIMO-FEL's
    regressor (001 eq. (4)'s r-part), expanded. Viscous friction is the "1" x q' columns;
    Coulomb friction, c_i tanh(q'_i / v0) on joint i's own velocity, is a term of any geared
    joint (``friction_v0=None``: none).

    Parameters
    ----------
    time_scale : float [s]
        tau_c, which brings the columns to comparable size (default 0.1 s).
    harmonics : int, 1..4
    base_angle : bool
        Also cos q1, sin q1 in T.
    friction_v0 : float [rad/s] or None
        v0 of the Coulomb columns (default 2 mrad/s: a sharp sign of the planned velocity; the
        dry friction of a real joint switches within a few mrad/s).
    """

    name = "revolute"
    assumes = ("revolute joints in a horizontal plane: inertia a Fourier series of the elbow angle, "
               "Coriolis terms quadratic in the velocities, viscous and Coulomb friction per joint")
    affine_in_acceleration = True

    def __init__(self, *, time_scale: float = 0.1, harmonics: int = 1, base_angle: bool = False,
                 friction_v0: float | None = 0.002, stribeck=()) -> None:
        self.time_scale = finite_number(time_scale, "time_scale", strict=True, must="must be a positive number")
        if isinstance(harmonics, bool) or not isinstance(harmonics, (int, np.integer)) or not 1 <= harmonics <= 4:
            raise ConfigError(f"harmonics must be an integer from 1 to 4, got {harmonics!r}")
        self.harmonics = int(harmonics)
        if not isinstance(base_angle, (bool, np.bool_)):
            raise ConfigError(f"base_angle must be true or false, got {base_angle!r}")
        self.base_angle = bool(base_angle)
        self.friction = _friction(friction_v0, stribeck)
        self.friction_v0 = None if self.friction is None else self.friction.v0
        self.n_trig = 1 + 2 * self.harmonics + (2 if self.base_angle else 0)
        self.n_row = 7 * self.n_trig                      # motion columns per joint
        self.n_friction = 0 if self.friction is None else self.friction.n_params
        self.n_params = 2 * self.n_row + self.n_friction

    def trig_names(self) -> list[str]:
        names = ["1"]
        for h in range(1, self.harmonics + 1):
            names += [f"cos{h}q2", f"sin{h}q2"]
        if self.base_angle:
            names += ["cos q1", "sin q1"]
        return names

    def param_names(self) -> list[str]:
        row = [f"{t}*{m}" for t in self.trig_names() for m in MOTION_TERMS]
        fr = self.friction.names() if self.friction else []
        return [f"shoulder:{c}" for c in row] + [f"elbow:{c}" for c in row] + fr

    def options(self) -> dict[str, Any]:
        return {"basis": self.name, "time_scale": self.time_scale, "harmonics": self.harmonics,
                "base_angle": self.base_angle, **_friction_options(self.friction), "n_params": self.n_params,
                "assumes": self.assumes}

    # ---- the pieces: T(q) (N, t), dT/dq (N, t, 2), m(qd, qdd) (N, 7)
    def _trig(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = q.shape[0]
        T = np.empty((n, self.n_trig))
        dT = np.zeros((n, self.n_trig, 2))
        T[:, 0] = 1.0
        c = 1
        for h in range(1, self.harmonics + 1):
            ch, sh = np.cos(h * q[:, 1]), np.sin(h * q[:, 1])
            T[:, c], T[:, c + 1] = ch, sh
            dT[:, c, 1], dT[:, c + 1, 1] = -h * sh, h * ch
            c += 2
        if self.base_angle:
            c1, s1 = np.cos(q[:, 0]), np.sin(q[:, 0])
            T[:, c], T[:, c + 1] = c1, s1
            dT[:, c, 0], dT[:, c + 1, 0] = -s1, c1
        return T, dT

    def _motion(self, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        tc = self.time_scale
        v = qd * tc
        return np.column_stack([qdd[:, 0] * tc * tc, qdd[:, 1] * tc * tc, v[:, 0], v[:, 1],
                                v[:, 0] * v[:, 0], v[:, 0] * v[:, 1], v[:, 1] * v[:, 1]])

    def row_features(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """The shared motion columns phi = T (x) m, (N, 7 t): one row of Y per joint."""
        T, _ = self._trig(np.asarray(q, float))
        m = self._motion(np.asarray(qd, float), np.asarray(qdd, float))
        return (T[:, :, None] * m[:, None, :]).reshape(T.shape[0], -1)

    def regressor(self, q, qd, qdd) -> np.ndarray:
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        return _shared_rows(self.row_features(q, qd, qdd), self.friction, qd, self.n_params)

    def linearize(self, theta, q, qd, qdd):
        q, qd, qdd = (np.asarray(x, float) for x in (q, qd, qdd))
        theta = np.asarray(theta, float)
        tc = self.time_scale
        T, dT = self._trig(q)
        m = self._motion(qd, qdd)
        rows = theta[: 2 * self.n_row].reshape(2, self.n_trig, 7)      # theta_i,(t, m)
        G = np.einsum("nt,itm->nim", T, rows)                           # motion coefficients (N, 2, 7)
        n = q.shape[0]
        Ja = np.empty((n, 2, 2))
        Ja[:, :, 0] = G[:, :, 0] * tc * tc
        Ja[:, :, 1] = G[:, :, 1] * tc * tc
        v = qd * tc
        Jv = np.empty((n, 2, 2))
        Jv[:, :, 0] = tc * (G[:, :, 2] + 2 * v[:, None, 0] * G[:, :, 4] + v[:, None, 1] * G[:, :, 5])
        Jv[:, :, 1] = tc * (G[:, :, 3] + v[:, None, 0] * G[:, :, 5] + 2 * v[:, None, 1] * G[:, :, 6])
        if self.friction:
            self.friction.add_jv(Jv, theta[2 * self.n_row:], qd)
        Jq = np.einsum("ntj,itm,nm->nij", dT, rows, m)                  # d tau_i / d q_j
        return Ja, Jv, Jq

    def acceleration_matrix(self, q) -> np.ndarray:
        """A(q) (N, 2, p, 2): the regressor's acceleration part, Y = A(q) q'' + (the rest)."""
        q = np.asarray(q, float)
        T, _ = self._trig(q)
        tc2 = self.time_scale ** 2
        n, r = q.shape[0], self.n_row
        A = np.zeros((n, 2, self.n_params, 2))
        for t in range(self.n_trig):
            for j in range(2):          # the column (t, a_j) of joint i's row
                for i in range(2):
                    A[:, i, i * r + 7 * t + j, j] = tc2 * T[:, t]
        return A


class LagrangianBasis(Basis):
    r"""Rigid-body mechanics of revolute joints in a plane: an inertia in the elbow angle, its Christoffel terms.

    .. math::

        \tau = M(q_2)\,\ddot q + c(q, \dot q) + D\,\dot q + C_c \tanh(\dot q / v_0), \qquad
        M(q_2) = M_0 + M_c \cos q_2 + M_s \sin q_2 ,

        c_i = \sum_{j,k} \Gamma_{ijk}\, \dot q_j \dot q_k, \quad
        \Gamma_{ijk} = \tfrac12 \big(\partial_k M_{ij} + \partial_j M_{ik} - \partial_i M_{jk}\big)
        \;\Rightarrow\; c = M'\dot q\, \dot q_2 - \tfrac12 e_2\, \dot q^T M' \dot q,
        \quad M' = \partial M / \partial q_2

    with M_0, M_c, M_s symmetric (3 parameters each), D diagonal (viscous friction per joint) and
    the dry friction of :class:`DryFriction` per joint (Coulomb and, by default, three Stribeck
    columns at v_s = 5, 20, 80 mrad/s, log-spaced over the range of geared joints): 19 parameters. The Coriolis and centripetal terms are not free: they are
    the Christoffel symbols of the same inertia (Lagrange's equations), so a path that turns
    the elbow teaches M's variation twice, through q'' and through the velocity products.

    It **assumes rigid-body (Lagrangian) mechanics of revolute joints in a horizontal plane**: the
    kinetic energy of any planar chain of two revolute joints has this inertia (a rigid link's
    offset centre of mass included: the sin terms), and nothing depends on the base angle. It
    is the class of planar two-link arms, not this arm's parameter values; the regressor FEL
    (:func:`~fel_mj.arm.learners.fel.two_link_regressor`) is the special case M_s = 0,
    (M_c)_{22} = 0, (M_c)_{11} = 2 (M_c)_{12}.

    Parameters
    ----------
    friction_v0 : float [rad/s] or None
        v0 of the Coulomb columns (default 2 mrad/s); None: no dry friction.
    stribeck : tuple of float [rad/s]
        The v_s of the Stribeck columns (default (0.005, 0.02, 0.08); () for Coulomb only).
    """

    name = "lagrangian"
    assumes = ("rigid-body (Lagrangian) mechanics of revolute joints in a horizontal plane: a symmetric "
               "inertia M0 + Mc cos q2 + Ms sin q2, its Christoffel (Coriolis) terms, viscous and Coulomb "
               "friction per joint")
    affine_in_acceleration = True

    #: (matrix, entry) of each inertia parameter: 0 = M0, 1 = Mc (cos q2), 2 = Ms (sin q2)
    _ENTRIES = ((0, 0), (0, 1), (1, 1))

    def __init__(self, *, friction_v0: float | None = 0.002, stribeck=(0.005, 0.02, 0.08)) -> None:
        self.friction = _friction(friction_v0, stribeck)
        self.friction_v0 = None if self.friction is None else self.friction.v0
        self.n_friction = 0 if self.friction is None else self.friction.n_params
        self.n_params = 9 + 2 + self.n_friction
        E = np.zeros((9, 2, 2))
        self._trig_index = np.repeat(np.arange(3), 3)   # which of (1, cos, sin) multiplies each E
        for b in range(3):
            for e, (i, j) in enumerate(self._ENTRIES):
                E[3 * b + e, i, j] = E[3 * b + e, j, i] = 1.0
        self._E = E

    def param_names(self) -> list[str]:
        names = [f"{m}_{i + 1}{j + 1} [kg m^2]" for m in ("M0", "Mc", "Ms") for (i, j) in self._ENTRIES]
        names += ["damping_shoulder [N m s/rad]", "damping_elbow [N m s/rad]"]
        if self.friction:
            names += self.friction.names()
        return names

    def options(self) -> dict[str, Any]:
        return {"basis": self.name, **_friction_options(self.friction), "n_params": self.n_params,
                "assumes": self.assumes}

    def _trig(self, q2: np.ndarray):
        c, s = np.cos(q2), np.sin(q2)
        one = np.ones_like(q2)
        f = np.stack([one, c, s], axis=1)[:, self._trig_index]          # (N, 9)
        df = np.stack([0 * q2, -s, c], axis=1)[:, self._trig_index]     # d/dq2
        ddf = np.stack([0 * q2, -c, -s], axis=1)[:, self._trig_index]   # d2/dq2^2
        return f, df, ddf

    def param_scale(self) -> np.ndarray:
        # 0.1 kg m^2 for an inertia entry, 0.1 N m s/rad for damping, 0.1 N m for Coulomb friction: a desktop arm
        return np.full(self.n_params, 0.1)

    def acceleration_matrix(self, q) -> np.ndarray:
        """A(q) (N, 2, p, 2): the regressor's acceleration part, Y = A(q) q'' + (the rest)."""
        q = np.asarray(q, float)
        f, _, _ = self._trig(q[:, 1])
        A = np.zeros((q.shape[0], 2, self.n_params, 2))
        A[:, :, :9, :] = np.einsum("np,pij->nipj", f, self._E)
        return A

    def regressor(self, q, qd, qdd) -> np.ndarray:
        q, qd, qdd = (np.asarray(x, float) for x in (q, qd, qdd))
        n = q.shape[0]
        f, df, _ = self._trig(q[:, 1])
        Eq = np.einsum("pij,nj->nip", self._E, qdd)                      # E_p q''
        Ev = np.einsum("pij,nj->nip", self._E, qd)                       # E_p q'
        vEv = np.einsum("ni,nip->np", qd, Ev)                            # q'^T E_p q'
        Y = np.zeros((n, 2, self.n_params))
        cor = Ev * qd[:, 1, None, None]
        cor[:, 1, :] -= 0.5 * vEv
        Y[:, :, :9] = f[:, None, :] * Eq + df[:, None, :] * cor
        Y[:, 0, 9] = qd[:, 0]
        Y[:, 1, 10] = qd[:, 1]
        if self.friction:
            self.friction.fill(Y, qd, 11)
        return Y

    def linearize(self, theta, q, qd, qdd):
        q, qd, qdd = (np.asarray(x, float) for x in (q, qd, qdd))
        theta = np.asarray(theta, float)
        f, df, ddf = self._trig(q[:, 1])
        w = theta[:9]
        M = np.einsum("np,p,pij->nij", f, w, self._E)                    # inertia (N, 2, 2)
        Mp = np.einsum("np,p,pij->nij", df, w, self._E)                  # dM/dq2
        Mpp = np.einsum("np,p,pij->nij", ddf, w, self._E)                # d2M/dq2^2
        v2 = qd[:, 1]
        Mpv = np.einsum("nij,nj->ni", Mp, qd)                            # M' q'
        # c = M' q' q2' - 1/2 e2 q'^T M' q';  dc_i/dq'_l = M'_il q2' + d_l2 (M' q')_i - d_i2 (M' q')_l
        Jv = Mp * v2[:, None, None]
        Jv[:, :, 1] += Mpv
        Jv[:, 1, :] -= Mpv
        Jv[:, 0, 0] += theta[9]
        Jv[:, 1, 1] += theta[10]
        if self.friction:
            self.friction.add_jv(Jv, theta[11:], qd)
        # d tau / d q2 = M' q'' + M'' q' q2' - 1/2 e2 q'^T M'' q'
        Mppv = np.einsum("nij,nj->ni", Mpp, qd)
        dq2 = np.einsum("nij,nj->ni", Mp, qdd) + Mppv * v2[:, None]
        dq2[:, 1] -= 0.5 * np.einsum("ni,ni->n", qd, Mppv)
        Jq = np.zeros_like(M)
        Jq[:, :, 1] = dq2
        return M, Jv, Jq


class FourierFeatureBasis(Basis):
    """Random Fourier features of the normalised plan state, plus the state itself.

    .. math::

        x = \\Big(\\frac{q_1}{s_q}, \\frac{q_2}{s_q}, \\frac{\\dot q_1}{s_v}, \\frac{\\dot q_2}{s_v},
              \\frac{\\ddot q_1}{s_a}, \\frac{\\ddot q_2}{s_a}\\Big),\\qquad
        \\phi(x) = \\big[x,\\ \\sqrt{2/M}\\cos(W x + b)\\big],\\quad
        W_{ij} \\sim \\mathcal N(0, \\ell^{-2}),\\ b_i \\sim U(0, 2\\pi)

    (Rahimi & Recht 2007): the linear span of M such features approximates any function in the
    reproducing-kernel space of the Gaussian kernel exp(-|x - x'|^2 / (2 l^2)). The same phi drives
    both joints' rows (``2 (6 + M)`` parameters). It assumes nothing of the arm but smoothness in
    (q, q', q''): the function approximator of the Gomi-Kawato line (a fixed random hidden layer,
    learned linear output weights).

    Parameters
    ----------
    n_features : int
        M (default 100).
    length_scale : float
        l in the normalised units (default 2: wider kernels extrapolate less wildly off the training path).
    scales : (3,) tuple
        s_q [rad], s_v [rad/s], s_a [rad/s^2]: the typical sizes of the plan's angles, velocities and
        accelerations (default 1 rad, 2 rad/s, 20 rad/s^2: those of a written character).
    seed : int
        Seed of W and b (part of the basis: a parameter file keeps it).
    friction_v0 : float [rad/s] or None
        Optional Coulomb columns as in :class:`RevoluteBasis` (default None: nothing assumed).
    """

    name = "rff"
    assumes = "only that the inverse dynamics is a smooth function of (q, q', q'') (a Gaussian kernel)"
    affine_in_acceleration = False

    def __init__(self, *, n_features: int = 100, length_scale: float = 2.0, scales=(1.0, 2.0, 20.0),
                 seed: int = 0, friction_v0: float | None = None, stribeck=()) -> None:
        if isinstance(n_features, bool) or not isinstance(n_features, (int, np.integer)) or not 1 <= n_features <= 5000:
            raise ConfigError(f"n_features must be an integer from 1 to 5000, got {n_features!r}")
        self.n_features = int(n_features)
        self.length_scale = finite_number(length_scale, "length_scale", strict=True, must="must be a positive number")
        try:
            sc = [float(v) for v in scales]
        except (TypeError, ValueError):
            sc = []
        if len(sc) != 3 or not all(np.isfinite(v) and v > 0 for v in sc):
            raise ConfigError(f"scales must be three positive numbers (s_q [rad], s_v [rad/s], s_a [rad/s^2]), "
                              f"got {scales!r}")
        self.scales = tuple(sc)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        self.friction = _friction(friction_v0, stribeck)
        self.friction_v0 = None if self.friction is None else self.friction.v0
        rng = np.random.default_rng(self.seed)
        self.W = rng.standard_normal((self.n_features, 6)) / self.length_scale
        self.b = rng.uniform(0.0, 2.0 * np.pi, self.n_features)
        self._inv = 1.0 / np.repeat(np.asarray(self.scales), 2)          # (6,): x = state * inv
        self.n_row = 6 + self.n_features
        self.n_friction = 0 if self.friction is None else self.friction.n_params
        self.n_params = 2 * self.n_row + self.n_friction

    def param_names(self) -> list[str]:
        row = ["q1", "q2", "qd1", "qd2", "qdd1", "qdd2"] + [f"rff{i}" for i in range(self.n_features)]
        fr = self.friction.names() if self.friction else []
        return [f"shoulder:{c}" for c in row] + [f"elbow:{c}" for c in row] + fr

    def options(self) -> dict[str, Any]:
        return {"basis": self.name, "n_features": self.n_features, "length_scale": self.length_scale,
                "scales": list(self.scales), "seed": self.seed, **_friction_options(self.friction),
                "n_params": self.n_params, "assumes": self.assumes}

    def _x(self, q, qd, qdd) -> np.ndarray:
        return np.concatenate([np.asarray(q, float), np.asarray(qd, float), np.asarray(qdd, float)], axis=1) * self._inv

    def regressor(self, q, qd, qdd) -> np.ndarray:
        x = self._x(q, qd, qdd)
        z = x @ self.W.T + self.b
        phi = np.concatenate([x, np.sqrt(2.0 / self.n_features) * np.cos(z)], axis=1)
        return _shared_rows(phi, self.friction, qd, self.n_params)

    def linearize(self, theta, q, qd, qdd):
        x = self._x(q, qd, qdd)
        z = x @ self.W.T + self.b
        theta = np.asarray(theta, float)
        rows = theta[: 2 * self.n_row].reshape(2, self.n_row)
        lin, feat = rows[:, :6], rows[:, 6:]                              # (2, 6), (2, M)
        s = -np.sqrt(2.0 / self.n_features) * np.sin(z)                  # d cos / dz, (N, M)
        # d tau_i / d x_c = lin_ic + sum_f feat_if s_f W_fc, then / scale (x = state / scale)
        J = lin[None] + np.einsum("if,nf,fc->nic", feat, s, self.W)      # (N, 2, 6)
        J = J * self._inv[None, None, :]
        Jq, Jv, Ja = J[:, :, 0:2], J[:, :, 2:4].copy(), J[:, :, 4:6]
        if self.friction:
            self.friction.add_jv(Jv, theta[2 * self.n_row:], qd)
        return np.ascontiguousarray(Ja), Jv, np.ascontiguousarray(Jq)


#: The bases by name (``basis=``).
BASES: dict[str, type[Basis]] = {"lagrangian": LagrangianBasis, "revolute": RevoluteBasis,
                                 "rff": FourierFeatureBasis}

_BASIS_OPTIONS = {"lagrangian": ("friction_v0", "stribeck"),
                  "revolute": ("time_scale", "harmonics", "base_angle", "friction_v0", "stribeck"),
                  "rff": ("n_features", "length_scale", "scales", "seed", "friction_v0", "stribeck")}


def make_basis(name: str, **options) -> Basis:
    """A basis by name with its options (the others are refused in one line)."""
    if name not in BASES:
        raise ConfigError(f"basis must be one of {', '.join(BASES)}, got {name!r}")
    extra = sorted(set(options) - set(_BASIS_OPTIONS[name]))
    if extra:
        raise ConfigError(f"basis {name!r} takes the options {', '.join(_BASIS_OPTIONS[name])}; "
                          f"not {', '.join(extra)}")
    return BASES[name](**options)
