"""A URDF and a kinematic chain generated from the MJCF model.

The MJCF file stays the single source of truth: the log's ``robot_description``
(a URDF that Rerun and Foxglove draw, driven by ``/tf``) and the transforms on
``/tf`` are both computed here from the model MuJoCo compiles.

Mapping: the MuJoCo world body is the root link ``world``; every body is a
link of the same name, joined to its parent by its hinge (``revolute``, or
``continuous`` when unlimited), its slide (``prismatic``) or, with no joint, a
``fixed`` joint; every site is a link joined by a ``fixed`` joint (so the pen
site is a frame). Geoms become ``<visual>`` elements (box, sphere, cylinder; a
capsule as a cylinder and two spheres; planes, height fields, ellipsoids and
meshes are skipped). A URDF link frame sits on its joint's axis: when a MuJoCo
joint is anchored away from its body origin the link frame is shifted by the
anchor and the link's contents are shifted back.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from fel_mj.errors import ConfigError

__all__ = ["ChainJoint", "KinematicChain", "chain_from_mjcf", "mjcf_to_urdf", "load_model", "joint_effort_limit", "URDF_VELOCITY_LIMIT"]


def load_model(model):
    """An ``mujoco.MjModel`` from a path to an MJCF file, an XML string or a model."""
    import mujoco

    if isinstance(model, mujoco.MjModel):
        return model
    if isinstance(model, (str, os.PathLike)):
        s = os.fspath(model)
        if s.lstrip().startswith("<"):
            return mujoco.MjModel.from_xml_string(s)
        if not os.path.isfile(s):
            raise ConfigError(f"MJCF model file {s!r} does not exist; expected a path to an .xml file")
        try:
            return mujoco.MjModel.from_xml_path(s)
        except ValueError as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"cannot load MJCF model {s!r}: {msg}") from None
    raise ConfigError(f"expected an MJCF path, XML string or mujoco.MjModel, got {type(model).__name__}")


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4) in (w, x, y, z) order."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) (w, x, y, z)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def _quat_to_rpy(q: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) of (w, x, y, z)."""
    R = _quat_to_mat(np.asarray(q, dtype=float))
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1 - 1e-12:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    return roll, pitch, yaw


@dataclass(frozen=True)
class ChainJoint:
    """One parent-to-child transform of the chain (a URDF joint).

    Attributes
    ----------
    name : str
        Joint name (the MuJoCo joint name for a moving joint).
    parent, child : str
        Link (frame) names.
    kind : {"revolute", "continuous", "prismatic", "fixed"}
    origin_xyz : (3,) ndarray [m]
        Child frame origin in the parent frame at zero joint position.
    origin_quat : (4,) ndarray
        Child frame orientation in the parent frame at zero (w, x, y, z).
    axis : (3,) ndarray
        Joint axis in the child (= joint) frame (unit).
    limits : (2,) tuple of float or None
        Joint range [rad] or [m] when limited.
    """

    name: str
    parent: str
    child: str
    kind: str
    origin_xyz: np.ndarray
    origin_quat: np.ndarray
    axis: np.ndarray
    limits: tuple[float, float] | None

    @property
    def moving(self) -> bool:
        return self.kind != "fixed"


@dataclass(frozen=True)
class KinematicChain:
    """The tree of frames of a model, in parent-before-child order.

    Attributes
    ----------
    root : str
        The root link (``"world"``).
    joints : tuple of ChainJoint
    """

    root: str
    joints: tuple[ChainJoint, ...]

    @property
    def links(self) -> tuple[str, ...]:
        return (self.root,) + tuple(j.child for j in self.joints)

    @property
    def moving_joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.moving)

    def _joint_values(self, q: np.ndarray, joint_names: Sequence[str]) -> dict[str, np.ndarray]:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        cols = {name: k for k, name in enumerate(joint_names)}
        out = {}
        for j in self.joints:
            if j.moving:
                out[j.name] = q[:, cols[j.name]] if j.name in cols else np.zeros(q.shape[0])
        return out

    def transforms(self, q: np.ndarray, joint_names: Sequence[str],
                   only_moving: bool = False) -> list[tuple[ChainJoint, np.ndarray, np.ndarray]]:
        """Parent-to-child transforms at joint positions ``q``.

        Parameters
        ----------
        q : (N, n) ndarray [rad] or [m]
            Joint positions; column ``k`` belongs to ``joint_names[k]`` (moving
            joints not named are held at 0).
        joint_names : sequence of str
        only_moving : bool
            Only the moving joints' transforms (the ``/tf`` ones).

        Returns
        -------
        list of (ChainJoint, translation (N, 3) [m], quaternion (N, 4) (w, x, y, z))
        """
        vals = self._joint_values(q, joint_names)
        n = np.atleast_2d(q).shape[0]
        out = []
        for j in self.joints:
            if only_moving and not j.moving:
                continue
            xyz = np.broadcast_to(j.origin_xyz, (n, 3)).copy()
            quat = np.broadcast_to(j.origin_quat, (n, 4)).copy()
            if j.kind in ("revolute", "continuous"):
                half = 0.5 * vals[j.name]
                qa = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * j.axis[None, :]], axis=1)
                quat = _quat_mul(quat, qa)
            elif j.kind == "prismatic":
                xyz = xyz + vals[j.name][:, None] * (_quat_to_mat(j.origin_quat) @ j.axis)[None, :]
            out.append((j, xyz, quat))
        return out

    def world_positions(self, q: np.ndarray, joint_names: Sequence[str]) -> dict[str, np.ndarray]:
        """Origin of every link in the root frame, ``{link: (N, 3) [m]}``."""
        n = np.atleast_2d(q).shape[0]
        pos = {self.root: np.zeros((n, 3))}
        rot = {self.root: np.broadcast_to(np.eye(3), (n, 3, 3))}
        for j, xyz, quat in self.transforms(q, joint_names):
            R = _quat_to_mat(quat)
            pos[j.child] = pos[j.parent] + np.einsum("nij,nj->ni", rot[j.parent], xyz)
            rot[j.child] = rot[j.parent] @ R
        return pos


def _body_names(m) -> list[str]:
    import mujoco

    names = []
    for b in range(m.nbody):
        nm = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
        names.append("world" if b == 0 else (nm or f"body{b}"))
    return names


def _analyse(m):
    """Per body: (parent, joint id or None, kind, shift [joint anchor in the body frame])."""
    import mujoco

    info = []
    for b in range(1, m.nbody):
        nj = int(m.body_jntnum[b])
        if nj == 0:
            info.append((b, None, "fixed", np.zeros(3)))
            continue
        if nj > 1:
            raise ConfigError(f"URDF export supports one joint per body; body {b} has {nj}")
        jid = int(m.body_jntadr[b])
        jt = int(m.jnt_type[jid])
        if jt == mujoco.mjtJoint.mjJNT_HINGE:
            kind = "revolute" if bool(m.jnt_limited[jid]) else "continuous"
        elif jt == mujoco.mjtJoint.mjJNT_SLIDE:
            kind = "prismatic"
        else:
            raise ConfigError("URDF export supports hinge and slide joints (or none) per body; "
                              f"joint {jid} is a free or ball joint")
        info.append((b, jid, kind, np.array(m.jnt_pos[jid], dtype=float)))
    return info


def chain_from_mjcf(model) -> KinematicChain:
    """The kinematic chain of an MJCF model (path, XML string or ``mujoco.MjModel``).

    Returns
    -------
    KinematicChain
        One joint per body (and one fixed joint per site), parents first.
    """
    import mujoco

    m = load_model(model)
    names = _body_names(m)
    shifts = {0: np.zeros(3)}
    joints: list[ChainJoint] = []
    for b, jid, kind, shift in _analyse(m):
        shifts[b] = shift
        parent = int(m.body_parentid[b])
        qb = np.array(m.body_quat[b], dtype=float)
        origin = np.array(m.body_pos[b], dtype=float) - shifts[parent] + _quat_to_mat(qb) @ shift
        if jid is None:
            jname, axis, limits = f"{names[b]}_fixed", np.array([1.0, 0.0, 0.0]), None
        else:
            jname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid) or f"joint{jid}"
            axis = np.array(m.jnt_axis[jid], dtype=float)
            axis = axis / np.linalg.norm(axis)
            limits = (float(m.jnt_range[jid, 0]), float(m.jnt_range[jid, 1])) if m.jnt_limited[jid] else None
        joints.append(ChainJoint(jname, names[parent], names[b], kind, origin, qb, axis, limits))
    for s in range(m.nsite):
        b = int(m.site_bodyid[s])
        sname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or f"site{s}"
        joints.append(ChainJoint(f"{sname}_fixed", names[b], sname, "fixed",
                                 np.array(m.site_pos[s], dtype=float) - shifts[b],
                                 np.array(m.site_quat[s], dtype=float), np.array([1.0, 0.0, 0.0]), None))
    return KinematicChain(root="world", joints=tuple(joints))


#: The URDF ``<limit velocity>`` [rad/s or m/s]: MuJoCo has no joint speed limit, so a stated large
#: value (ROS tools read 0 as a joint that cannot move).
URDF_VELOCITY_LIMIT = 100.0
#: The URDF ``<limit effort>`` [N m or N] of a joint driven by an actuator without a control or force range.
UNLIMITED_EFFORT = 1e6


def joint_effort_limit(m, jid: int) -> float:
    """Largest joint torque [N m] (force [N] on a slide) the model's actuators can apply.

    The sum over the actuators that drive joint ``jid`` directly of ``|gear| *
    max|ctrlrange|`` (clipped to ``max|forcerange|`` when force-limited), clipped
    to the joint's ``actuatorfrcrange`` when set; 0 for an unactuated joint, and
    :data:`UNLIMITED_EFFORT` for an actuator with neither range.
    """
    import mujoco

    total = 0.0
    for a in range(m.nu):
        if int(m.actuator_trntype[a]) != mujoco.mjtTrn.mjTRN_JOINT or int(m.actuator_trnid[a, 0]) != jid:
            continue
        f = np.inf
        if m.actuator_ctrllimited[a]:
            f = abs(float(m.actuator_gear[a, 0])) * float(np.max(np.abs(m.actuator_ctrlrange[a])))
        if m.actuator_forcelimited[a]:
            f = min(f, float(np.max(np.abs(m.actuator_forcerange[a]))))
        total += f
    if m.jnt_actfrclimited[jid]:
        total = min(total, float(np.max(np.abs(m.jnt_actfrcrange[jid]))))
    return UNLIMITED_EFFORT if not np.isfinite(total) else total


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _origin(parent: ET.Element, xyz, quat) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(_quat_to_rpy(np.asarray(quat, dtype=float))))


def mjcf_to_urdf(model, robot_name: str | None = None) -> str:
    """A URDF of an MJCF model (path, XML string or ``mujoco.MjModel``).

    Parameters
    ----------
    model : path, str or mujoco.MjModel
    robot_name : str, optional
        Defaults to the MJCF ``<mujoco model=...>`` name.

    Returns
    -------
    str
        URDF XML. Link and joint names are the MuJoCo body, site and joint names.
    """
    import mujoco

    m = load_model(model)
    chain = chain_from_mjcf(m)
    names = _body_names(m)
    if robot_name is None:
        robot_name = (m.names[:m.names.index(b"\0")].decode() if m.names else "") or "robot"
    robot = ET.Element("robot", name=robot_name)
    links = {name: ET.SubElement(robot, "link", name=name) for name in chain.links}
    shifts = {0: np.zeros(3)}
    for b, _jid, _kind, shift in _analyse(m):
        shifts[b] = shift
    # inertials
    for b in range(1, m.nbody):
        el = ET.SubElement(links[names[b]], "inertial")
        _origin(el, np.array(m.body_ipos[b]) - shifts[b], m.body_iquat[b])
        ET.SubElement(el, "mass", value=f"{float(m.body_mass[b]):.9g}")
        ixx, iyy, izz = (float(x) for x in m.body_inertia[b])
        ET.SubElement(el, "inertia", ixx=f"{ixx:.9g}", ixy="0", ixz="0", iyy=f"{iyy:.9g}", iyz="0",
                      izz=f"{izz:.9g}")
    # visuals
    G = mujoco.mjtGeom
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        gt = int(m.geom_type[g])
        size = np.array(m.geom_size[g], dtype=float)
        pos = np.array(m.geom_pos[g], dtype=float) - shifts[b]
        quat = np.array(m.geom_quat[g], dtype=float)
        rgba = np.array(m.geom_rgba[g], dtype=float)
        if int(m.geom_matid[g]) >= 0:
            rgba = np.array(m.mat_rgba[int(m.geom_matid[g])], dtype=float)
        shapes: list[tuple[np.ndarray, str, dict[str, str]]] = []
        if gt == G.mjGEOM_BOX:
            shapes.append((pos, "box", {"size": _fmt(2 * size)}))
        elif gt == G.mjGEOM_SPHERE:
            shapes.append((pos, "sphere", {"radius": f"{size[0]:.9g}"}))
        elif gt == G.mjGEOM_CYLINDER:
            shapes.append((pos, "cylinder", {"radius": f"{size[0]:.9g}", "length": f"{2 * size[1]:.9g}"}))
        elif gt == G.mjGEOM_CAPSULE:
            shapes.append((pos, "cylinder", {"radius": f"{size[0]:.9g}", "length": f"{2 * size[1]:.9g}"}))
            zdir = _quat_to_mat(quat)[:, 2]
            for sgn in (-1.0, 1.0):
                shapes.append((pos + sgn * size[1] * zdir, "sphere", {"radius": f"{size[0]:.9g}"}))
        else:
            continue  # plane, hfield, ellipsoid, mesh, sdf: not drawn
        for k, (p, kind, attrs) in enumerate(shapes):
            vis = ET.SubElement(links[names[b]], "visual")
            _origin(vis, p, quat)
            geo = ET.SubElement(vis, "geometry")
            ET.SubElement(geo, kind, **attrs)
            mat = ET.SubElement(vis, "material", name=f"geom{g}_{k}")
            ET.SubElement(mat, "color", rgba=_fmt(rgba))
    # joints
    for j in chain.joints:
        el = ET.SubElement(robot, "joint", name=j.name, type=j.kind)
        _origin(el, j.origin_xyz, j.origin_quat)
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        if j.moving:
            ET.SubElement(el, "axis", xyz=_fmt(j.axis))
        if j.moving:
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)
            lim = {"effort": f"{joint_effort_limit(m, jid):.9g}", "velocity": f"{URDF_VELOCITY_LIMIT:.9g}"}
            if j.kind in ("revolute", "prismatic"):
                lo, hi = j.limits if j.limits is not None else (-np.pi, np.pi)
                lim = {"lower": f"{lo:.9g}", "upper": f"{hi:.9g}", **lim}
            ET.SubElement(el, "limit", **lim)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
