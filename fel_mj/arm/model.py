"""The MuJoCo two-link arm behind named accessors.

:class:`ArmModel` owns the ``MjModel``/``MjData`` pair of a planar two-link arm
(``models/twolink.xml`` by default) and gives the trial loop what it needs in
its own words: joint angles and velocities as read-only views (no copies),
``apply(tau)`` clipped to the motor limits, ``step(n)`` that raises
:class:`~fel_mj.errors.PhysicsError` instead of letting MuJoCo silently reset a
diverged state, and the pen position.

Geometry is read from the model, never hard-coded: the link lengths are the
distances between the joint anchors and the ``"pen"`` site at ``q = 0``.

Only this module and the oracle baseline may read ``model``/``data``:
:meth:`ArmModel.inverse_dynamics` and :meth:`ArmModel.mass_matrix` exist for
the oracle feedforward and for analysis (peak torques, coupling), never for a
learning controller, which sees only measured ``q``, ``qd``, the reference and
time.

Conventions (see ``models/twolink.xml``): x right, y away from the writer, z up;
``q = (0, 0)`` is the arm stretched along +x; angles counter-clockwise seen
from above; column 0 the shoulder, column 1 the elbow.
"""

from __future__ import annotations

import math
import os
import pathlib
from typing import Any

import mujoco
import numpy as np

from fel_mj.errors import ConfigError, PhysicsError

__all__ = ["DEFAULT_MODEL", "HEAVY_MODEL", "ArmModel", "MODELS_DIR", "MUJOCO_WARNINGS"]

#: The folder of the shipped MJCF models (repository layout: ``<repo>/models``).
#: ``FEL_MJ_MODELS`` in the environment overrides it (for an installed copy).
def _default_models_dir() -> pathlib.Path:
    """``<repo>/models`` in a checkout; the data package ``fel_mj/_models`` in an installed copy."""
    repo = pathlib.Path(__file__).resolve().parents[2] / "models"
    if (repo / "twolink.xml").is_file():
        return repo
    return pathlib.Path(__file__).resolve().parents[1] / "_models"


MODELS_DIR: pathlib.Path = pathlib.Path(os.environ.get("FEL_MJ_MODELS", _default_models_dir()))
#: The light desktop arm (links 0.25 m and 0.22 m, motors +-3 and +-1.5 N m).
DEFAULT_MODEL: pathlib.Path = MODELS_DIR / "twolink.xml"
#: The same geometry with a 60 % heavier forearm, a 0.2 kg tool and more damping.
HEAVY_MODEL: pathlib.Path = MODELS_DIR / "twolink_heavy.xml"

JOINT_NAMES: tuple[str, str] = ("shoulder", "elbow")
ACTUATOR_NAMES: tuple[str, str] = ("shoulder_motor", "elbow_motor")
PEN_SITE = "pen"

class _WarningLog:
    """MuJoCo's warnings, kept in the process instead of printed and written to ``MUJOCO_LOG.TXT``.

    MuJoCo's default warning handler prints and appends to ``MUJOCO_LOG.TXT`` in the
    current folder. This one (installed once, on import of this module, with
    ``mujoco.set_mju_user_warning``) only counts the warnings and keeps the last few,
    so that :class:`ArmModel` can turn them into errors: a warning while loading an
    MJCF is a :class:`~fel_mj.errors.ConfigError`, one while stepping a
    :class:`~fel_mj.errors.PhysicsError`. Nothing is written to disk.
    """

    def __init__(self) -> None:
        self.count = 0
        self.messages: list[str] = []

    def __call__(self, message: str) -> None:
        self.count += 1
        self.messages.append(" ".join(str(message).split()))
        del self.messages[:-8]

    def since(self, count: int) -> list[str]:
        """The messages after the ``count``-th warning (the last 8 at most)."""
        n = self.count - count
        return self.messages[-n:] if 0 < n <= len(self.messages) else list(self.messages[-1:])


#: The process-wide MuJoCo warning log (see :class:`_WarningLog`).
MUJOCO_WARNINGS = _WarningLog()
mujoco.set_mju_user_warning(MUJOCO_WARNINGS)

_DIVERGENCE_WARNINGS = (
    (mujoco.mjtWarning.mjWARN_BADQACC, "acceleration"),
    (mujoco.mjtWarning.mjWARN_BADQPOS, "position"),
    (mujoco.mjtWarning.mjWARN_BADQVEL, "velocity"),
    (mujoco.mjtWarning.mjWARN_BADCTRL, "control"),
)


def _joint_vector(x: Any, name: str) -> np.ndarray:
    """The one checker for a (2,) joint-space input (angles, velocities, torques)."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be 2 numbers (shoulder, elbow), got {x!r}") from None
    if a.shape != (2,):
        raise ConfigError(f"{name} must have shape (2,) (shoulder, elbow) instead of {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be finite, got {a.tolist()}")
    return a


def _joint_array(x: Any, name: str) -> np.ndarray:
    """A (2,) or (N, 2) joint-space input, returned as (N, 2) float."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be an array of shape (2,) or (N, 2), got {x!r}") from None
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise ConfigError(f"{name} must have shape (2,) or (N, 2) instead of {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be finite")
    return a


def _check_physics(model: mujoco.MjModel, name: str) -> None:
    """Refuse, in one line, a compiled model whose physics numbers are non-finite or out of range.

    MuJoCo accepts some of these silently (a negative damping or armature, a zero or
    NaN timestep); others it replaces (a NaN geom mass falls back to the density,
    which the warning check catches). Checked: the timestep (finite, > 0), every
    moving body's mass and inertia (finite, > 0), each joint's armature, damping
    and frictionloss (finite, >= 0), geom sizes (finite), actuator ranges (finite).
    """
    ts = float(model.opt.timestep)
    if not (math.isfinite(ts) and ts > 0):
        raise ConfigError(f"{name}: option timestep must be a finite number of seconds > 0, got {ts}")
    for b in range(1, model.nbody):
        mass = float(model.body_mass[b])
        inertia = model.body_inertia[b]
        bname = model.body(b).name or f"#{b}"
        if not (math.isfinite(mass) and mass > 0):
            raise ConfigError(f"{name}: body {bname!r} must have a finite mass > 0 kg, got {mass}")
        if not (np.all(np.isfinite(inertia)) and np.all(inertia > 0)):
            raise ConfigError(f"{name}: body {bname!r} must have a finite inertia > 0 kg m^2, "
                              f"got {inertia.tolist()}")
    for label, values in (("armature", model.dof_armature), ("damping", model.dof_damping),
                          ("frictionloss", model.dof_frictionloss)):
        for k, v in enumerate(values):
            if not (math.isfinite(float(v)) and v >= 0):
                jname = model.joint(int(model.dof_jntid[k])).name or f"#{k}"
                raise ConfigError(f"{name}: joint {jname!r} {label} must be finite and >= 0, got {float(v)}")
    if not np.all(np.isfinite(model.geom_size)):
        raise ConfigError(f"{name}: every geom size must be finite")
    if model.nu and not np.all(np.isfinite(model.actuator_ctrlrange)):
        raise ConfigError(f"{name}: every actuator ctrlrange must be finite, got "
                          f"{model.actuator_ctrlrange.tolist()}")


class ArmModel:
    """A planar two-link arm simulated by MuJoCo, with named accessors.

    Parameters
    ----------
    xml_path : path-like, optional
        The MJCF file; :data:`DEFAULT_MODEL` by default. It must hold two hinge
        joints ``"shoulder"`` and ``"elbow"`` about +z (qpos order shoulder,
        elbow), torque motors ``"shoulder_motor"`` and ``"elbow_motor"`` with
        symmetric ``ctrlrange``, and a site ``"pen"``, with the arm stretched
        along +x at ``q = 0``.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The simulation (only this class and the oracle baseline read them).
    xml_path : pathlib.Path
    joint_names : tuple of str
        ``("shoulder", "elbow")``, the controller's joint order.
    link_lengths : (2,) tuple of float
        Shoulder to elbow and elbow to pen [m], read from the model.
    torque_limits : (2,) ndarray
        Motor limits [N m] (``ctrlrange`` upper bounds; the range is symmetric).
    timestep : float
        Physics step [s].
    base_xy : (2,) ndarray
        Shoulder axis position (x, y) in the world [m].

    Raises
    ------
    ConfigError
        A missing file, an MJCF MuJoCo cannot load, or a model that is not the
        planar two-link arm described above (the message names what is off).

    Examples
    --------
    >>> arm = ArmModel()
    >>> arm.reset([0.8, 1.6])
    >>> arm.apply([0.1, -0.05]); arm.step(10)
    >>> arm.q, arm.pen_xy()          # doctest: +SKIP
    """

    def __init__(self, xml_path: str | os.PathLike[str] = DEFAULT_MODEL) -> None:
        path = pathlib.Path(xml_path).expanduser()
        if not path.is_file():
            hint = (f" (the shipped models live in {MODELS_DIR}; set FEL_MJ_MODELS to move them)"
                    if path.parent == MODELS_DIR else "")
            raise ConfigError(f"model file not found: {path}{hint}")
        seen = MUJOCO_WARNINGS.count
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except Exception as exc:  # mujoco raises ValueError with a multi-line text
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"cannot load MJCF {path}: {first}") from None
        _check_physics(model, path.name)  # first: it names the value; the warning text may not
        if MUJOCO_WARNINGS.count != seen:  # e.g. mass="nan": MuJoCo warns, then falls back to the density
            raise ConfigError(f"cannot load MJCF {path}: MuJoCo warned: {'; '.join(MUJOCO_WARNINGS.since(seen))}")
        self._setup(model, path)

    @classmethod
    def from_model(cls, model: "mujoco.MjModel | str", *,
                   source: str | os.PathLike[str] = DEFAULT_MODEL) -> "ArmModel":
        """An arm around a compiled ``MjModel`` or an MJCF string (e.g. a model variant).

        Parameters
        ----------
        model : mujoco.MjModel or str
            The model itself (used as is, not copied), or MJCF text.
        source : path-like
            The MJCF file the model was made from: :attr:`xml_path`, used in
            messages and metadata (e.g. :func:`fel_mj.arm.variants.model_variant`'s base file).

        Raises
        ------
        ConfigError
            MJCF text MuJoCo cannot load, or a model that is not the planar two-link arm.
        """
        path = pathlib.Path(source).expanduser()
        seen = MUJOCO_WARNINGS.count
        if isinstance(model, str):
            try:
                model = mujoco.MjModel.from_xml_string(model)
            except Exception as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise ConfigError(f"cannot load the MJCF text made from {path.name}: {first}") from None
        elif not isinstance(model, mujoco.MjModel):
            raise ConfigError(f"model must be a mujoco.MjModel or MJCF text, got {type(model).__name__}")
        _check_physics(model, path.name)
        if MUJOCO_WARNINGS.count != seen:
            raise ConfigError(f"cannot load the MJCF text made from {path.name}: MuJoCo warned: "
                              f"{'; '.join(MUJOCO_WARNINGS.since(seen))}")
        arm = cls.__new__(cls)
        arm._setup(model, path)
        return arm

    def _setup(self, model: mujoco.MjModel, path: pathlib.Path) -> None:
        """Everything but loading: check the structure, read the geometry, the views."""
        self.xml_path: pathlib.Path = path.resolve()
        self.model: mujoco.MjModel = model
        self.data: mujoco.MjData = mujoco.MjData(model)
        self.joint_names: tuple[str, str] = JOINT_NAMES
        self._check_structure()

        # Geometry at q = 0, from the joint anchors and the pen site.
        d = self.data
        mujoco.mj_forward(model, d)
        jid = [model.joint(n).id for n in JOINT_NAMES]
        sid = model.site(PEN_SITE).id
        shoulder = d.xanchor[jid[0]].copy()
        elbow = d.xanchor[jid[1]].copy()
        pen = d.site_xpos[sid].copy()
        for k in jid:
            axis = d.xaxis[k]
            if not np.allclose(axis, (0.0, 0.0, 1.0), atol=1e-9):
                raise ConfigError(f"{path.name}: joint {model.joint(k).name!r} must turn about +z "
                                  f"(a planar arm in the horizontal plane), its axis is {axis.round(6).tolist()}")
        upper = elbow[:2] - shoulder[:2]
        fore = pen[:2] - elbow[:2]
        for label, v in (("shoulder->elbow", upper), ("elbow->pen", fore)):
            if v[0] <= 0 or abs(v[1]) > 1e-9 * max(1.0, abs(v[0])):
                raise ConfigError(f"{path.name}: at q = 0 the {label} segment must point along +x, "
                                  f"it is {v.round(6).tolist()} m")
        # Rounded to 1e-12 m so 0.22 reads as 0.22, not 0.21999999999999997.
        self.link_lengths: tuple[float, float] = (round(float(upper[0]), 12), round(float(fore[0]), 12))
        self.base_xy: np.ndarray = shoulder[:2].copy()
        self.base_xy.setflags(write=False)
        self._l1, self._l2 = self.link_lengths
        self._bx, self._by = float(shoulder[0]), float(shoulder[1])

        rng = model.actuator_ctrlrange
        self.torque_limits: np.ndarray = rng[:, 1].copy()
        self.torque_limits.setflags(write=False)
        self._lo0, self._lo1 = float(rng[0, 0]), float(rng[1, 0])
        self._hi0, self._hi1 = float(rng[0, 1]), float(rng[1, 1])
        self.timestep: float = float(model.opt.timestep)

        # Read-only views for the hot loop (no copies); ctrl is written in place.
        self._q = d.qpos[0:2]
        self._q.flags.writeable = False
        self._qd = d.qvel[0:2]
        self._qd.flags.writeable = False
        self._ctrl = d.ctrl
        self._warnings = [(d.warning[int(w)], what) for w, what in _DIVERGENCE_WARNINGS]
        self._warn_seen = MUJOCO_WARNINGS.count

        # Scratch data for inverse dynamics / mass matrix (never the live data).
        self._scratch = mujoco.MjData(model)
        self._M = np.zeros((model.nv, model.nv))

    # ------------------------------------------------------------------ checks
    def _check_structure(self) -> None:
        m, name = self.model, self.xml_path.name
        if m.nq != 2 or m.nv != 2:
            raise ConfigError(f"{name}: expected a two-joint arm (nq = nv = 2), got nq = {m.nq}, nv = {m.nv}")
        for k, jn in enumerate(JOINT_NAMES):
            try:
                j = m.joint(jn)
            except KeyError:
                raise ConfigError(f"{name}: no joint named {jn!r} (expected joints {JOINT_NAMES})") from None
            if int(j.type[0]) != int(mujoco.mjtJoint.mjJNT_HINGE):
                raise ConfigError(f"{name}: joint {jn!r} must be a hinge")
            if int(j.qposadr[0]) != k or int(j.dofadr[0]) != k:
                raise ConfigError(f"{name}: joint {jn!r} must be qpos/qvel entry {k} (order shoulder, elbow)")
        if m.nu != 2:
            raise ConfigError(f"{name}: expected 2 actuators {ACTUATOR_NAMES}, got {m.nu}")
        for k, an in enumerate(ACTUATOR_NAMES):
            try:
                a = m.actuator(an)
            except KeyError:
                raise ConfigError(f"{name}: no actuator named {an!r} (expected {ACTUATOR_NAMES})") from None
            if a.id != k:
                raise ConfigError(f"{name}: actuator {an!r} must be actuator {k} (order shoulder, elbow)")
            if int(a.trntype[0]) != int(mujoco.mjtTrn.mjTRN_JOINT) or int(a.trnid[0]) != k:
                raise ConfigError(f"{name}: actuator {an!r} must drive joint {JOINT_NAMES[k]!r}")
            if not np.allclose(a.gear[:1], 1.0) or not np.allclose(a.gainprm[:1], 1.0) \
                    or int(a.dyntype[0]) != int(mujoco.mjtDyn.mjDYN_NONE):
                raise ConfigError(f"{name}: actuator {an!r} must be a torque motor (<motor gear=\"1\">)")
            lo, hi = (float(v) for v in a.ctrlrange)
            if not (int(a.ctrllimited[0]) and hi > 0 and math.isclose(lo, -hi)):
                raise ConfigError(f"{name}: actuator {an!r} needs a symmetric ctrlrange \"-T T\" with T > 0, "
                                  f"got {lo} {hi}")
        try:
            m.site(PEN_SITE)
        except KeyError:
            raise ConfigError(f"{name}: no site named {PEN_SITE!r} at the pen tip") from None

    # --------------------------------------------------------------- hot path
    @property
    def q(self) -> np.ndarray:
        """(2,) ndarray [rad]: joint angles, a read-only view of ``data.qpos`` (no copy)."""
        return self._q

    @property
    def qd(self) -> np.ndarray:
        """(2,) ndarray [rad/s]: joint velocities, a read-only view of ``data.qvel`` (no copy)."""
        return self._qd

    @property
    def time(self) -> float:
        """Simulation time since the last :meth:`reset` [s]."""
        return float(self.data.time)

    def reset(self, q: Any, qd: Any = (0.0, 0.0)) -> None:
        """Put the arm at rest (or moving) at ``q``, ``qd``, time 0, zero torque.

        Parameters
        ----------
        q : (2,) array_like [rad]
        qd : (2,) array_like [rad/s], optional
        """
        q = _joint_vector(q, "q")
        qd = _joint_vector(qd, "qd")
        mujoco.mj_resetData(self.model, self.data)
        self._warn_seen = MUJOCO_WARNINGS.count
        self.data.qpos[:] = q
        self.data.qvel[:] = qd
        self.data.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def apply(self, tau: Any) -> None:
        """Set the motor torques, clipped to :attr:`torque_limits`.

        Parameters
        ----------
        tau : (2,) array_like [N m]
            Shoulder and elbow torque. Allocation-free (clips on Python floats).

        Raises
        ------
        PhysicsError
            A non-finite torque (a diverged controller).
        """
        t0 = float(tau[0])
        t1 = float(tau[1])
        if t0 - t0 != 0.0 or t1 - t1 != 0.0:  # NaN or inf (x - x is NaN for both)
            raise PhysicsError(f"non-finite torque ({t0}, {t1}) N m at t = {self.data.time:.3f} s")
        ctrl = self._ctrl
        ctrl[0] = self._hi0 if t0 > self._hi0 else (self._lo0 if t0 < self._lo0 else t0)
        ctrl[1] = self._hi1 if t1 > self._hi1 else (self._lo1 if t1 < self._lo1 else t1)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of :attr:`timestep` with the current torques.

        Raises
        ------
        PhysicsError
            When MuJoCo flags a non-finite or huge acceleration, position,
            velocity or control (it then resets the state by itself; this turns
            that silent reset into an error).
        """
        mujoco.mj_step(self.model, self.data, n)
        if MUJOCO_WARNINGS.count != self._warn_seen:  # any MuJoCo warning is an error
            self._raise_warning()

    def _raise_warning(self) -> None:
        seen, self._warn_seen = self._warn_seen, MUJOCO_WARNINGS.count
        w = self._warnings
        if any(stat.number for stat, _ in w):
            bad = ", ".join(what for stat, what in w if stat.number)
            raise PhysicsError(f"the simulation diverged (non-finite or huge {bad}) before "
                               f"t = {self.data.time:.3f} s; MuJoCo reset the state")
        raise PhysicsError(f"MuJoCo warned before t = {self.data.time:.3f} s: "
                           f"{'; '.join(MUJOCO_WARNINGS.since(seen))}")

    def pen_xy(self, out: np.ndarray | None = None) -> np.ndarray:
        """Pen tip position (x, y) relative to the shoulder [m] at the current ``q``.

        Computed from :attr:`q` with the model's link lengths (the same point
        as the ``"pen"`` site). Unlike ``data.site_xpos``, which ``mj_step``
        leaves at the state *before* its last integration, this is always in
        step with :attr:`q`.

        Parameters
        ----------
        out : (2,) ndarray, optional
            Written in place and returned (no allocation in the hot loop).

        Returns
        -------
        (2,) ndarray [m]
        """
        q1 = float(self._q[0])
        q12 = q1 + float(self._q[1])
        if out is None:
            out = np.empty(2)
        out[0] = self._l1 * math.cos(q1) + self._l2 * math.cos(q12)
        out[1] = self._l1 * math.sin(q1) + self._l2 * math.sin(q12)
        return out

    def pen_site_xy(self) -> np.ndarray:
        """The ``"pen"`` site (x, y) relative to the shoulder [m], from MuJoCo's own kinematics.

        Runs ``mj_kinematics`` on a scratch copy of the current state (slow;
        for checks, not for the hot loop).
        """
        s = self._scratch
        s.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(self.model, s)
        return s.site_xpos[self.model.site(PEN_SITE).id][:2] - self.base_xy

    # ------------------------------------------------- oracle / analysis only
    def inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        """Joint torques that produce ``qdd`` at ``(q, qd)``: ``mj_inverse`` on scratch data.

        .. math:: \\tau = M(q)\\,\\ddot q + c(q, \\dot q) + B\\,\\dot q

        (inertia with armature, Coriolis/centripetal terms, joint damping;
        gravity does not load the joints of this horizontal arm). For the
        Oracle baseline and for analysis ONLY: a learning controller must not
        call it.

        Parameters
        ----------
        q, qd, qdd : (2,) or (N, 2) array_like [rad], [rad/s], [rad/s^2]

        Returns
        -------
        (2,) or (N, 2) ndarray [N m]
        """
        single = np.ndim(q) == 1
        Q, QD, QDD = _joint_array(q, "q"), _joint_array(qd, "qd"), _joint_array(qdd, "qdd")
        if not (Q.shape == QD.shape == QDD.shape):
            raise ConfigError(f"q, qd, qdd must have the same shape, got {Q.shape}, {QD.shape}, {QDD.shape}")
        m, s = self.model, self._scratch
        out = np.empty_like(Q)
        for i in range(Q.shape[0]):
            s.qpos[:] = Q[i]
            s.qvel[:] = QD[i]
            s.qacc[:] = QDD[i]
            mujoco.mj_inverse(m, s)
            out[i] = s.qfrc_inverse
        return out[0] if single else out

    def step_inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        r"""The torque held over one control step that takes the state (q, qd) to qd + dt qdd.

        .. math:: \tau = M(q)\,\ddot q + c(q, \dot q) + B\,(\dot q + \Delta t\,\ddot q)

        :meth:`inverse_dynamics` with the joint damping B taken at the step's end velocity, as
        MuJoCo's implicit integrators (``implicit``, ``implicitfast``) apply it; with the Euler
        integrator it is :meth:`inverse_dynamics` itself. For the oracle baseline and analysis ONLY.

        Parameters
        ----------
        q, qd, qdd : (2,) or (N, 2) array_like
            The sampled state and the acceleration over the step (:class:`~fel_mj.arm.types.SampledPlan`)
            [rad], [rad/s], [rad/s^2].
        """
        tau = self.inverse_dynamics(q, qd, qdd)
        if self.model.opt.integrator in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
            tau = tau + self.timestep * self.model.dof_damping[:2] * np.asarray(qdd, dtype=float)
        return tau

    def mass_matrix(self, q: Any) -> np.ndarray:
        """Joint-space inertia ``M(q)`` including rotor armature [kg m^2], shape (2, 2).

        For the Oracle baseline and analysis only (``mj_fullM`` on scratch data).
        """
        q = _joint_vector(q, "q")
        s = self._scratch
        s.qpos[:] = q
        mujoco.mj_fwdPosition(self.model, s)
        mujoco.mj_fullM(self.model, s, self._M)
        return self._M.copy()

    def physical_summary(self) -> dict[str, Any]:
        """The arm's physical numbers, JSON-serializable (for run configs and reports).

        Returns
        -------
        dict
            ``link_lengths_m``, ``body_mass_kg`` (upper arm and forearm incl.
            motor and pen), ``com_from_joint_m``, ``armature_kgm2``,
            ``damping_Nms_per_rad``, ``frictionloss_Nm``, ``torque_limits_Nm``,
            ``timestep_s``, ``integrator``, ``mass_matrix_q0_kgm2``.
        """
        m = self.model
        bodies = [m.body(n) for n in ("upper_arm", "forearm")] if self._has_bodies() else []
        integrators = {int(v): k for k, v in mujoco.mjtIntegrator.__members__.items()}
        return {
            "model": self.xml_path.name,
            "link_lengths_m": list(self.link_lengths),
            "body_mass_kg": [float(b.mass[0]) for b in bodies],
            "com_from_joint_m": [float(np.linalg.norm(b.ipos[:2])) for b in bodies],
            "armature_kgm2": m.dof_armature.tolist(),
            "damping_Nms_per_rad": m.dof_damping.tolist(),
            "frictionloss_Nm": m.dof_frictionloss.tolist(),
            "torque_limits_Nm": self.torque_limits.tolist(),
            "timestep_s": self.timestep,
            "integrator": integrators.get(int(m.opt.integrator), str(m.opt.integrator)),
            "mass_matrix_q0_kgm2": self.mass_matrix([0.0, 0.0]).tolist(),
        }

    def _has_bodies(self) -> bool:
        try:
            self.model.body("upper_arm"), self.model.body("forearm")
        except KeyError:
            return False
        return True

    def __repr__(self) -> str:
        l1, l2 = self.link_lengths
        return (f"ArmModel({self.xml_path.name}: links {l1:.3f} m, {l2:.3f} m; "
                f"torque limits {self.torque_limits.tolist()} N m; dt {self.timestep} s)")
