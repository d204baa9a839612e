"""Format 1 of the run log (protobuf messages), kept so that old logs still read.

Format 1 (``fel_mj-mcap/1``) carried the project's own protobuf messages
``fel_mj.ControllerState`` and ``fel_mj.Segment`` (built at run time from a
:class:`~google.protobuf.descriptor_pb2.FileDescriptorProto`, no ``protoc`` step) and
Foxglove's ``foxglove.Log`` (events) and ``foxglove.PointCloud`` (pen paths). The writer
writes ROS 2 messages only (:mod:`fel_mj.record.schemas`); :func:`~fel_mj.record.read_run`
decodes format-1 files with the classes here.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2

from fel_mj.record.schemas import FixedLayout

__all__ = ["SEGMENT_FIELDS", "fel_message_classes", "controller_state_layout", "varint", "LOG_LEVELS"]


PROTO_PACKAGE = "fel_mj"

#: fel_mj.Segment's array fields: name -> field number (per-joint signals row-major, N x n_joints).
SEGMENT_FIELDS: dict[str, int] = {
    "t": 10, "q": 11, "qd": 12, "q_ref": 13, "qd_ref": 14, "tau": 15, "tau_ff": 16,
    "tau_fb": 17, "pen": 18, "pen_ref": 19, "e": 20, "param_norm": 21,
}


def _file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    F = descriptor_pb2.FieldDescriptorProto
    fdp = descriptor_pb2.FileDescriptorProto(name="fel_mj/record.proto", package=PROTO_PACKAGE,
                                             syntax="proto3")
    phase = fdp.enum_type.add(name="Phase")
    for name, num in (("PHASE_UNSPECIFIED", 0), ("WRITE", 1), ("RETURN", 2)):
        phase.value.add(name=name, number=num)

    def add(msg, name, number, ftype, label=F.LABEL_OPTIONAL, type_name=None):
        f = msg.field.add(name=name, number=number, type=ftype, label=label)
        if type_name:
            f.type_name = type_name
        return f

    cs = fdp.message_type.add(name="ControllerState")
    add(cs, "t", 1, F.TYPE_DOUBLE)
    add(cs, "trial", 2, F.TYPE_FIXED32)
    add(cs, "phase", 3, F.TYPE_ENUM, type_name=".fel_mj.Phase")
    add(cs, "e", 4, F.TYPE_DOUBLE, F.LABEL_REPEATED)
    add(cs, "u_ff", 5, F.TYPE_DOUBLE, F.LABEL_REPEATED)
    add(cs, "u_fb", 6, F.TYPE_DOUBLE, F.LABEL_REPEATED)
    add(cs, "param_norm", 7, F.TYPE_DOUBLE)

    metric = fdp.message_type.add(name="Metric")
    add(metric, "name", 1, F.TYPE_STRING)
    add(metric, "value", 2, F.TYPE_DOUBLE)

    seg = fdp.message_type.add(name="Segment")
    add(seg, "trial", 1, F.TYPE_UINT32)
    add(seg, "phase", 2, F.TYPE_ENUM, type_name=".fel_mj.Phase")
    add(seg, "n_steps", 3, F.TYPE_UINT32)
    add(seg, "n_joints", 4, F.TYPE_UINT32)
    add(seg, "metrics", 5, F.TYPE_MESSAGE, F.LABEL_REPEATED, type_name=".fel_mj.Metric")
    for name, num in SEGMENT_FIELDS.items():
        add(seg, name, num, F.TYPE_DOUBLE, F.LABEL_REPEATED)
    return fdp


def fel_file_descriptor_set() -> bytes:
    """The serialized ``FileDescriptorSet`` of the project's schema (MCAP schema data)."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(_file_descriptor_proto())
    return fds.SerializeToString()


def fel_message_classes() -> dict[str, type]:
    """Runtime protobuf classes ``{"ControllerState": cls, "Segment": cls, ...}`` (for decoding)."""
    from google.protobuf import descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    fd = pool.Add(_file_descriptor_proto())
    return {name: message_factory.GetMessageClass(fd.message_types_by_name[name])
            for name in ("ControllerState", "Metric", "Segment")}


def varint(n: int) -> bytes:
    """Protobuf base-128 varint of a non-negative int (shared by every hand-encoded message)."""
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(number: int, wire: int) -> bytes:
    return varint((number << 3) | wire)


def controller_state_layout(n_joints: int) -> FixedLayout:
    """Layout of ``fel_mj.ControllerState`` for ``n_joints`` joints.

    Fields ``t``, ``trial``, ``phase``, ``param_norm``, ``e_i``, ``u_ff_i``, ``u_fb_i``.
    Encoded here directly (every field present, packed repeated doubles, the
    phase as a one-byte varint), which is valid proto3 wire format.
    """
    if not 1 <= n_joints <= 15:
        raise ValueError(f"n_joints must be in 1..15, got {n_joints}")
    parts: list[bytes] = []
    fields: dict[str, tuple[int, str]] = {}
    pos = 0

    def put(b: bytes) -> None:
        nonlocal pos
        parts.append(b)
        pos += len(b)

    put(_key(1, 1)); fields["t"] = (pos, "<f8"); put(bytes(8))
    put(_key(2, 5)); fields["trial"] = (pos, "<u4"); put(bytes(4))
    put(_key(3, 0)); fields["phase"] = (pos, "u1"); put(b"\x01")
    for name, number in (("e", 4), ("u_ff", 5), ("u_fb", 6)):
        put(_key(number, 2) + varint(8 * n_joints))
        for i in range(n_joints):
            fields[f"{name}_{i}"] = (pos, "<f8"); put(bytes(8))
    put(_key(7, 1)); fields["param_norm"] = (pos, "<f8"); put(bytes(8))
    return FixedLayout(template=b"".join(parts), fields=fields)


#: foxglove.Log levels (the events of format 1).
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
