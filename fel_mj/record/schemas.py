"""The ROS 2 messages of the run log: their definitions, type hashes and encoders.

Every channel of ``run.mcap`` is ROS 2 (``ros2msg`` schema text, CDR messages), so
rosbags, ROS 2 tools, Rerun and Foxglove read the log with no project code:

* standard types: ``std_msgs/msg/String`` (the URDF on ``/robot_description``),
  ``sensor_msgs/msg/JointState``, ``tf2_msgs/msg/TFMessage``, ``sensor_msgs/msg/PointCloud2``
  (pen paths), ``rcl_interfaces/msg/Log`` (``/rosout``), ``rosgraph_msgs/msg/Clock``;
* the project's own, ``fel_mj_msgs/msg/Segment`` and ``fel_mj_msgs/msg/ControllerState``,
  defined by the ament interface package ``ros2/fel_mj_msgs`` of the repository (build it
  and ``ros2 bag play`` publishes them). Their ``.msg`` files are read from that package
  (or, in an installed copy, from the data package ``fel_mj._ros2_msgs``), so the text in
  the bag is the file, byte for byte.

One :func:`typestore` (rosbags', holding exactly these definitions) serializes every
message written once per segment or event and gives every type's REP-2016 hash
(:func:`type_hash`, ``RIHS01_...``, the channel metadata ``topic_type_hash`` of rosbag2
since Iron). The per-step messages of a segment have a fixed layout (same joint names,
same frames), so they are encoded many at a time with numpy (:class:`FixedLayout`): a
byte template is serialized once by the typestore with sentinel values, the byte offset
of every numeric field is found in it, and a segment's values are written into an
``(N, L)`` byte array at those offsets (3000 JointStates: 0.45 ms, against 178 ms through
the typestore). ``tests/test_record_mcap.py`` checks both against rosbags' own
``ROS2_JAZZY`` typestore byte for byte.
"""

from __future__ import annotations

import functools
import os
import pathlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = [
    "PACKAGE", "SEGMENT", "CONTROLLER_STATE", "LTI_SAMPLE", "STRING", "JOINT_STATE", "TF_MESSAGE", "POINT_CLOUD2", "ROS_LOG",
    "CLOCK", "SCHEMAS", "MSG_DIR", "msg_file", "typestore", "type_hash", "serialize", "deserialize",
    "FixedLayout", "joint_state_layout", "tf_layout", "controller_state_layout", "clock_layout",
    "PHASE_CODES", "SEGMENT_ARRAYS", "ROS_LOG_LEVELS", "time_split", "qos_profiles_yaml",
    "segment_bytes", "decode_segment", "pointcloud2_bytes", "decode_pointcloud2", "ros_log_bytes",
    "string_bytes", "tf_static_bytes",
]

#: The ROS 2 interface package of the project's own messages (``ros2/fel_mj_msgs``).
PACKAGE = "fel_mj_msgs"
SEGMENT = f"{PACKAGE}/msg/Segment"
CONTROLLER_STATE = f"{PACKAGE}/msg/ControllerState"
LTI_SAMPLE = f"{PACKAGE}/msg/LtiSample"
STRING = "std_msgs/msg/String"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
ROS_LOG = "rcl_interfaces/msg/Log"
CLOCK = "rosgraph_msgs/msg/Clock"

#: Phase codes of ``Segment.phase`` and ``ControllerState.phase`` (the messages' constants).
PHASE_CODES = {"write": 1, "return": 2}
#: The per-step arrays of a segment, in the order of ``fel_mj_msgs/msg/Segment``.
SEGMENT_ARRAYS = ("t", "q", "qd", "q_ref", "qd_ref", "tau", "tau_ff", "tau_fb", "pen", "pen_ref", "e",
                  "param_norm")
_PER_STEP = ("t", "param_norm")  # (N,); the others are (N, n_joints) or (N, 2)
#: rcl_interfaces/msg/Log levels (the /rosout convention).
ROS_LOG_LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40, "fatal": 50}


def _msg_dir() -> pathlib.Path:
    """``<repo>/ros2/fel_mj_msgs/msg`` in a checkout; the data package ``fel_mj/_ros2_msgs`` when installed."""
    here = pathlib.Path(__file__).resolve()
    repo = here.parents[2] / "ros2" / PACKAGE / "msg"
    if (repo / "Segment.msg").is_file():
        return repo
    return here.parents[1] / "_ros2_msgs"


#: Where the ``.msg`` files of :data:`PACKAGE` are read from.
MSG_DIR: pathlib.Path = pathlib.Path(os.environ.get("FEL_MJ_MSGS", _msg_dir()))


def msg_file(name: str) -> str:
    """The text of ``ros2/fel_mj_msgs/msg/<name>.msg`` ("Segment", "ControllerState" or "LtiSample")."""
    return (MSG_DIR / f"{name}.msg").read_text()


# --- the definitions (each dependency once, as rosbag2 concatenates them) -------------------

_SEP = "=" * 80 + "\n"
_TIME = "builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"
_HEADER = "std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"
_DEFS: dict[str, str] = {
    STRING: "string data\n",
    JOINT_STATE: ("std_msgs/Header header\n"
                  "string[] name\n"
                  "float64[] position\n"
                  "float64[] velocity\n"
                  "float64[] effort\n"),
    TF_MESSAGE: "geometry_msgs/TransformStamped[] transforms\n",
    "geometry_msgs/TransformStamped": ("std_msgs/Header header\n"
                                       "string child_frame_id\n"
                                       "Transform transform\n"),
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    POINT_CLOUD2: ("std_msgs/Header header\n"
                   "uint32 height\nuint32 width\n"
                   "PointField[] fields\n"
                   "bool is_bigendian\nuint32 point_step\nuint32 row_step\n"
                   "uint8[] data\n"
                   "bool is_dense\n"),
    "sensor_msgs/PointField": ("uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\n"
                               "uint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n"
                               "string name\nuint32 offset\nuint8 datatype\nuint32 count\n"),
    ROS_LOG: ("byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
              "builtin_interfaces/Time stamp\n"
              "uint8 level\nstring name\nstring msg\nstring file\nstring function\nuint32 line\n"),
    CLOCK: "builtin_interfaces/Time clock\n",
    _TIME[0]: _TIME[1],
    _HEADER[0]: _HEADER[1],
}
_DEPS: dict[str, tuple[str, ...]] = {
    STRING: (),
    JOINT_STATE: (_HEADER[0], _TIME[0]),
    TF_MESSAGE: ("geometry_msgs/TransformStamped", _HEADER[0], _TIME[0], "geometry_msgs/Transform",
                 "geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    POINT_CLOUD2: (_HEADER[0], _TIME[0], "sensor_msgs/PointField"),
    ROS_LOG: (_TIME[0],),
    CLOCK: (_TIME[0],),
    SEGMENT: (_HEADER[0], _TIME[0]),
    CONTROLLER_STATE: (_HEADER[0], _TIME[0]),
    LTI_SAMPLE: (),
}


def _schema_text(typename: str) -> str:
    main = msg_file(typename.rsplit("/", 1)[1]) if typename.startswith(PACKAGE + "/") else _DEFS[typename]
    return main + "".join(f"{_SEP}MSG: {dep}\n{_DEFS[dep]}" for dep in _DEPS[typename])


#: Every type the log writes -> its schema text in the bag (the definition, then each dependency).
SCHEMAS: dict[str, str] = {name: _schema_text(name) for name in _DEPS}


@functools.lru_cache(maxsize=None)
def typestore():
    """A rosbags typestore holding exactly the definitions of :data:`SCHEMAS` (built once per process)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    for name, text in SCHEMAS.items():
        store.register(get_types_from_msg(text, name))
    return store


@functools.lru_cache(maxsize=None)
def type_hash(typename: str) -> str:
    """The REP-2016 type description hash (``RIHS01_<sha256>``) of a type of :data:`SCHEMAS`."""
    return typestore().hash_rihs01(typename)


def serialize(msg: Any, typename: str) -> bytes:
    """CDR bytes of a rosbags message object of ``typename``."""
    return bytes(typestore().serialize_cdr(msg, typename))


def serialize_view(msg: Any, typename: str) -> memoryview:
    """CDR of a message as rosbags' own buffer (no copy: a large message goes to the file from it)."""
    return typestore().serialize_cdr(msg, typename)


def deserialize(data: bytes, typename: str) -> Any:
    """The rosbags message object of CDR bytes of ``typename``."""
    return typestore().deserialize_cdr(data, typename)


def _types():
    return typestore().types


def _stamp(t_ns: int):
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _header(t_ns: int, frame_id: str):
    return _types()["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame_id)


def qos_profiles_yaml(*, depth: int, latched: bool, best_effort: bool = False) -> str:
    """The ``offered_qos_profiles`` channel metadata of rosbag2 (one publisher's QoS, YAML).

    rosbag2 stores, per channel, the QoS profiles its publishers offered, as a
    YAML list with rmw's enum values (the form every rosbag2 since Foxy reads;
    rosbags' ``parse_qos`` reads it too): history 1 = keep last, reliability
    1 = reliable or 2 = best effort, durability 1 = transient local (latched: a late
    subscriber still gets the last ``depth`` messages, as ``/tf_static`` and
    ``/robot_description`` need) or 2 = volatile, liveliness 1 = automatic.
    Deadline, lifespan and lease are rmw's "infinite" (2^63 - 1 ns), as rosbag2
    records the default profile.

    Parameters
    ----------
    depth : int
        History depth (messages kept for a late subscriber).
    latched : bool
        Transient-local durability (True) or volatile (False).
    best_effort : bool
        Best-effort reliability (rclcpp's ``ClockQoS`` for ``/clock``), else reliable.
    """
    inf = "\n    sec: 9223372036\n    nsec: 854775807"
    return (f"- history: 1\n  depth: {int(depth)}\n  reliability: {2 if best_effort else 1}\n"
            f"  durability: {1 if latched else 2}\n"
            f"  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n"
            f"  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false")


def time_split(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ROS 2 ``builtin_interfaces/Time`` (sec, nanosec) of times [ns] (>= 0)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    return (t_ns // 1_000_000_000).astype(np.int32), (t_ns % 1_000_000_000).astype(np.uint32)


# --- fixed-layout batch encoder ---------------------------------------------------------------

@dataclass(frozen=True)
class FixedLayout:
    """A message layout whose numeric fields sit at fixed byte offsets.

    Attributes
    ----------
    template : bytes
        One encoded message (with sentinel values).
    fields : mapping of str to (offset, dtype)
        Byte offset and little-endian numpy dtype of each numeric field.
    tied : mapping of str to tuple of (offset, dtype)
        Values written at several offsets (the stamp of every transform of a TFMessage,
        ``sec`` and ``nanosec``); :meth:`decode` reads the first.
    """

    template: bytes
    fields: Mapping[str, tuple[int, str]]
    tied: Mapping[str, tuple[tuple[int, str], ...]] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.template)

    @property
    def names(self) -> tuple[str, ...]:
        """Every value :meth:`encode` needs."""
        return (*self.fields, *self.tied)

    def slots(self):
        """``(name, offset, dtype)`` of every field to write (tied values once per offset)."""
        for name, (off, dt) in self.fields.items():
            yield name, off, dt
        for name, places in self.tied.items():
            for off, dt in places:
                yield name, off, dt

    def encode(self, n: int, values: Mapping[str, Any]) -> np.ndarray:
        """Encode ``n`` messages in one pass.

        Parameters
        ----------
        n : int
            Number of messages.
        values : mapping of str to scalar or (n,) array
            A value for every name of :attr:`names` (a scalar is broadcast).

        Returns
        -------
        (n, size) uint8 ndarray
            Row ``i`` is the encoded message ``i``.
        """
        buf = np.empty((n, self.size), dtype=np.uint8)
        buf[:] = np.frombuffer(self.template, dtype=np.uint8)
        for name, off, dt in self.slots():
            strided_field(buf, off, dt)[...] = values[name]
        return buf

    def decode(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Inverse of :meth:`encode` for a C-contiguous ``(n, size)`` uint8 array."""
        out = {name: strided_field(rows, off, dt).copy() for name, (off, dt) in self.fields.items()}
        for name, places in self.tied.items():
            off, dt = places[0]
            out[name] = strided_field(rows, off, dt).copy()
        return out

    def fixed_mask(self) -> np.ndarray:
        """(size,) bool: True on the template's fixed bytes (False on the bytes of a value)."""
        mask = np.ones(self.size, dtype=bool)
        for _name, off, dt in self.slots():
            mask[off:off + np.dtype(dt).itemsize] = False
        return mask


def strided_field(buf: np.ndarray, offset: int, dtype: str) -> np.ndarray:
    """The column view of a field at byte ``offset`` of every row of a C-contiguous ``(n, L)`` uint8 array."""
    return np.ndarray(shape=(buf.shape[0],), dtype=np.dtype(dtype), buffer=buf, offset=offset,
                      strides=(buf.shape[1],))


def _find_layout(make_msg: Callable[[Mapping[str, Any]], Any], typename: str, fields: Mapping[str, str],
                 ties: Mapping[str, tuple[str, ...]] | None = None) -> FixedLayout:
    """Locate every numeric field by serializing a message full of distinct sentinels.

    ``ties`` maps a value to the fields written from it (each field gets its own sentinel here).
    """
    sentinels: dict[str, Any] = {}
    for k, (name, dt) in enumerate(fields.items()):
        if np.dtype(dt).kind == "f":
            sentinels[name] = 1.2345678901234567e8 + 7919.0 * k + 0.3125
        else:
            sentinels[name] = 0x3A5C0001 + 977 * k
    data = serialize(make_msg(sentinels), typename)
    offsets: dict[str, tuple[int, str]] = {}
    for name, dt in fields.items():
        pat = np.array([sentinels[name]], dtype=dt).tobytes()
        at = data.find(pat)
        if at < 0 or data.find(pat, at + 1) >= 0:
            raise RuntimeError(f"cannot locate field {name!r} of {typename} in the encoded template")
        offsets[name] = (at, dt)
    ties = dict(ties or {})
    members = {m for ms in ties.values() for m in ms}
    return FixedLayout(template=bytes(data), fields={k: v for k, v in offsets.items() if k not in members},
                       tied={name: tuple(offsets[m] for m in ms) for name, ms in ties.items()})


def _layout_cache(fn):
    return functools.lru_cache(maxsize=32)(fn)


@_layout_cache
def joint_state_layout(joint_names: tuple[str, ...], frame_id: str = "") -> FixedLayout:
    """Layout of ``sensor_msgs/msg/JointState`` for these joints.

    Fields: ``sec``, ``nanosec`` (header stamp) and ``position_i``,
    ``velocity_i``, ``effort_i`` for joint ``i``.
    """
    T = _types()
    n = len(joint_names)
    fields = {"sec": "<i4", "nanosec": "<u4"}
    for kind in ("position", "velocity", "effort"):
        for i in range(n):
            fields[f"{kind}_{i}"] = "<f8"

    def make(v: Mapping[str, Any]):
        return T[JOINT_STATE](header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=v["sec"], nanosec=v["nanosec"]), frame_id=frame_id), name=list(joint_names),
            **{kind: np.array([v[f"{kind}_{i}"] for i in range(n)]) for kind in ("position", "velocity", "effort")})

    return _find_layout(make, JOINT_STATE, fields)


@_layout_cache
def tf_layout(frames: tuple[tuple[str, str], ...]) -> FixedLayout:
    """Layout of ``tf2_msgs/msg/TFMessage`` holding one transform per (parent, child) pair.

    Fields: ``sec``, ``nanosec`` (the stamp of every transform), and for transform
    ``k``: ``tx_k ty_k tz_k`` (translation [m]) and ``qx_k qy_k qz_k qw_k``.
    """
    T = _types()
    fields: dict[str, str] = {}
    for k in range(len(frames)):
        fields[f"sec_{k}"], fields[f"nanosec_{k}"] = "<i4", "<u4"
        for c in ("tx", "ty", "tz", "qx", "qy", "qz", "qw"):
            fields[f"{c}_{k}"] = "<f8"

    def make(v: Mapping[str, Any]):
        return T[TF_MESSAGE](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                sec=v[f"sec_{k}"], nanosec=v[f"nanosec_{k}"]), frame_id=p), child_frame_id=c,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=v[f"tx_{k}"], y=v[f"ty_{k}"], z=v[f"tz_{k}"]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=v[f"qx_{k}"], y=v[f"qy_{k}"], z=v[f"qz_{k}"],
                                                           w=v[f"qw_{k}"])))
            for k, (p, c) in enumerate(frames)])

    ties = {"sec": tuple(f"sec_{k}" for k in range(len(frames))),
            "nanosec": tuple(f"nanosec_{k}" for k in range(len(frames)))}
    return _find_layout(make, TF_MESSAGE, fields, ties)


@_layout_cache
def controller_state_layout(n_joints: int) -> FixedLayout:
    """Layout of ``fel_mj_msgs/msg/ControllerState`` for ``n_joints`` joints.

    Fields ``sec``, ``nanosec`` (header stamp), ``trial``, ``phase``, ``pen_error``,
    ``param_norm``, and ``e_i``, ``u_ff_i``, ``u_fb_i`` per joint ``i``.
    """
    T = _types()
    fields = {"sec": "<i4", "nanosec": "<u4", "trial": "<u4", "phase": "u1", "pen_error": "<f8",
              "param_norm": "<f8"}
    for name in ("e", "u_ff", "u_fb"):
        for i in range(n_joints):
            fields[f"{name}_{i}"] = "<f8"

    def make(v: Mapping[str, Any]):
        return T[CONTROLLER_STATE](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=v["sec"], nanosec=v["nanosec"]),
                                            frame_id=""),
            trial=v["trial"], phase=0x5B, pen_error=v["pen_error"], param_norm=v["param_norm"],
            **{name: np.array([v[f"{name}_{i}"] for i in range(n_joints)]) for name in ("e", "u_ff", "u_fb")})

    # the phase is one byte (no unique 4- or 8-byte sentinel): it follows the trial's uint32
    lay = _find_layout(make, CONTROLLER_STATE, {k: v for k, v in fields.items() if k != "phase"})
    at = lay.fields["trial"][0] + 4
    if lay.template[at] != 0x5B:
        raise RuntimeError(f"cannot locate field 'phase' of {CONTROLLER_STATE} in the encoded template")
    return FixedLayout(template=lay.template, fields={**lay.fields, "phase": (at, "u1")})


@_layout_cache
def clock_layout() -> FixedLayout:
    """Layout of ``rosgraph_msgs/msg/Clock``: fields ``sec``, ``nanosec``."""
    T = _types()
    return _find_layout(lambda v: T[CLOCK](clock=T["builtin_interfaces/msg/Time"](sec=v["sec"], nanosec=v["nanosec"])),
                        CLOCK, {"sec": "<i4", "nanosec": "<u4"})


# --- the messages written once per segment or event (rosbags' serializer) -------------------

def segment_bytes(*, t_ns: int, frame_id: str, controller: str, trial: int, phase: str,
                  joint_names: Sequence[str], arrays: Mapping[str, np.ndarray],
                  metrics: Mapping[str, float] | None) -> memoryview:
    """One ``fel_mj_msgs/msg/Segment`` (CDR, a buffer of its own): every signal of a segment at the control rate.

    Parameters
    ----------
    t_ns : int
        The header stamp [ns] (the segment's last step).
    frame_id : str
        The frame of the pen positions.
    controller : str
        The learner or baseline.
    trial : int
        The trial number, from 1.
    phase : {"write", "return"}
    joint_names : sequence of str
    arrays : mapping
        ``t`` and ``param_norm`` as (N,), the others of :data:`SEGMENT_ARRAYS` as (N, k).
    metrics : mapping of str to float or None
    """
    names = list((metrics or {}).keys())
    msg = _types()[SEGMENT](
        header=_header(t_ns, frame_id), controller=str(controller), trial=int(trial), phase=PHASE_CODES[phase],
        n_steps=int(np.asarray(arrays["t"]).size), joint_names=list(joint_names), metric_names=names,
        metric_values=np.array([float(metrics[n]) for n in names], dtype=np.float64),
        **{name: np.ascontiguousarray(arrays[name], dtype=np.float64).reshape(-1) for name in SEGMENT_ARRAYS})
    return serialize_view(msg, SEGMENT)


def decode_segment(msg: Any) -> tuple[dict[str, np.ndarray], dict[str, float] | None]:
    """The arrays (reshaped) and metrics of a deserialized ``fel_mj_msgs/msg/Segment``."""
    n = int(msg.n_steps)
    arrays = {}
    for name in SEGMENT_ARRAYS:
        a = np.asarray(getattr(msg, name), dtype=float)
        arrays[name] = a if name in _PER_STEP else a.reshape(n, -1)
    metrics = {k: float(v) for k, v in zip(msg.metric_names, msg.metric_values)} or None
    return arrays, metrics


def pointcloud2_bytes(t_ns: int, frame_id: str, xyz: np.ndarray) -> bytes:
    """A ``sensor_msgs/msg/PointCloud2`` of points (M, 3) [m]: float32 x, y, z, 12-byte points, one row."""
    T = _types()
    pts = np.ascontiguousarray(xyz, dtype="<f4").reshape(-1, 3)
    fields = [T["sensor_msgs/msg/PointField"](name=c, offset=4 * k, datatype=7, count=1) for k, c in enumerate("xyz")]
    msg = T[POINT_CLOUD2](header=_header(t_ns, frame_id), height=1, width=pts.shape[0], fields=fields,
                          is_bigendian=False, point_step=12, row_step=12 * pts.shape[0],
                          data=pts.reshape(-1).view(np.uint8), is_dense=True)
    return serialize(msg, POINT_CLOUD2)


def decode_pointcloud2(data: bytes) -> np.ndarray:
    """The (M, 3) float points [m] of a :func:`pointcloud2_bytes` message (x, y, z float32 at 0, 4, 8)."""
    msg = deserialize(data, POINT_CLOUD2)
    step = int(msg.point_step) or 12
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(-1, step // 4)[:, :3].astype(float)


def ros_log_bytes(t_ns: int, level: str, message: str, name: str = "fel_mj") -> bytes:
    """An ``rcl_interfaces/msg/Log`` message (the ``/rosout`` convention)."""
    msg = _types()[ROS_LOG](stamp=_stamp(t_ns), level=ROS_LOG_LEVELS[level], name=name, msg=message, file="",
                            function="", line=0)
    return serialize(msg, ROS_LOG)


def string_bytes(text: str) -> bytes:
    """A ``std_msgs/msg/String``."""
    return serialize(_types()[STRING](data=text), STRING)


def tf_static_bytes(t_ns: int, transforms: Sequence[tuple[str, str, Sequence[float], Sequence[float]]]) -> bytes:
    """A ``tf2_msgs/msg/TFMessage`` of fixed frames: (parent, child, translation xyz [m], quaternion wxyz)."""
    T = _types()
    return serialize(T[TF_MESSAGE](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=_header(t_ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
            rotation=T["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))))
        for parent, child, xyz, q in transforms]), TF_MESSAGE)
