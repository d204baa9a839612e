"""Read a run's MCAP log back into arrays: :func:`read_run`.

>>> log = read_run("logs/20261212-081500-digit-8/run.mcap")    # doctest: +SKIP
>>> log.trial(3).arrays["pen"]           # (N, 2) pen path of trial 3 [m], every control step
>>> log.trials[0].trial                  # 1: trials are numbered from 1, Python lists index from 0
>>> log.signal("tau_fb")                 # (N_total, 2) over the whole run
>>> log.joint_states.position            # (M, 2) at the view rate
>>> log.baselines["pd"].metrics          # the PD trial run for scale
>>> log.meta["seed"], log.config, log.params["theta"], log.events[-1]

Times are the simulation time of the run [s] from 0, also for a log stamped from the
wall clock (``stamps="wall"``: its origin is ``log.meta["stamp_origin_ns"]``). Reads
the formats 3 (``fel_mj_msgs`` types), 2 (``fel_mj/msg`` types, trials from 0 in the
messages) and 1 (protobuf); trial numbers are from 1 in what it returns for all three.
"""

from __future__ import annotations

import functools
import json
import os
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from fel_mj.errors import LogFormatError
from fel_mj.record import schemas
from fel_mj.record._mcapfile import LOG_FORMAT, MCAP_MAGIC, READABLE_LOG_FORMATS, check_mcap_file, crc32

__all__ = ["read_run", "RunLog", "SegmentLog", "Event", "check_mcap_file", "MCAP_MAGIC"]

_PHASE_NAMES = {v: k for k, v in schemas.PHASE_CODES.items()}
_ROS_LEVEL_NAMES = {v: k for k, v in schemas.ROS_LOG_LEVELS.items()}


@dataclass(frozen=True)
class Event:
    """One ``/rosout`` entry: ``t`` [s], ``level`` ("info", "warning", "error", ...), ``message``."""

    t: float
    level: str
    message: str


@dataclass(frozen=True)
class SegmentLog:
    """One segment as logged on ``/fel/segment`` (or a baseline's trial on ``/fel/baselines``).

    Attributes
    ----------
    trial : int
        The trial number, from 1 (a return segment carries the trial it follows).
    phase : {"write", "return"}
    arrays : mapping of str to ndarray
        ``t``, ``param_norm`` (N,); ``q qd q_ref qd_ref tau tau_ff tau_fb pen pen_ref e`` (N, 2).
    metrics : mapping of str to float or None
        The :class:`~fel_mj.arm.types.TrialMetrics` fields, for a write segment.
    controller : str
        The learner (or the baseline) that ran it ("" in format 1 and 2 logs).
    """

    trial: int
    phase: str
    arrays: Mapping[str, np.ndarray]
    metrics: Mapping[str, float] | None
    controller: str = ""

    @property
    def index(self) -> int:
        """The 0-based index of the trial (``trial - 1``), as :class:`~fel_mj.arm.types.TrialData` counts."""
        return self.trial - 1


@dataclass(frozen=True)
class JointStates:
    """``/joint_states`` at the view rate: ``t`` (M,) [s], ``position velocity effort`` (M, n)."""

    names: tuple[str, ...]
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class RunLog:
    """Everything a fel_mj MCAP log holds.

    Attributes
    ----------
    path : str
    meta : dict
        The ``fel_mj`` metadata, decoded: ``version``, ``git_commit``, ``seed`` (int or None),
        ``task``, ``controller``, ``dt`` [s], ``joint_names``, ``link_lengths`` [m],
        ``stamps``, ``stamp_origin_ns``, ...
    config : dict
        The resolved configuration of the run.
    run_end : dict or None
        ``status`` ("ok" or "error"), ``error``, ``n_trials``, ...; None if the run never ended
        (a recovered file).
    segments : list of SegmentLog
        In time order.
    joint_states : JointStates
    internals : dict of str to ndarray
        ``/fel/internals`` at the view rate: ``t trial phase param_norm`` (M,) (``pen_error``
        [m] too from format 3), ``e u_ff u_fb`` (M, n).
    tf : dict of str to (t (M,), translation (M, 3), quaternion (M, 4) (w, x, y, z))
        Per child frame: the moving frames from ``/tf`` (at the view rate), the
        fixed ones from ``/tf_static`` (one sample at t = 0).
    pen_traces, pen_references : list of (trial number, points (K, 3) [m])
    events : list of Event
    attachments : dict of str to bytes
    robot_description : str
        The URDF.
    baselines : dict of str to SegmentLog
        The baselines' trials (``"pd"``, ``"oracle"``), from format 3.
    clock : (K,) ndarray [s]
        The ``/clock`` times (format 3).
    """

    path: str
    meta: dict[str, Any]
    config: dict[str, Any]
    run_end: dict[str, str] | None
    segments: list[SegmentLog]
    joint_states: JointStates
    internals: dict[str, np.ndarray]
    tf: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    pen_traces: list[tuple[int, np.ndarray]]
    pen_references: list[tuple[int, np.ndarray]]
    events: list[Event]
    attachments: dict[str, bytes]
    robot_description: str
    message_counts: dict[str, int] = field(default_factory=dict)
    baselines: dict[str, SegmentLog] = field(default_factory=dict)
    clock: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def trials(self) -> list[SegmentLog]:
        """The write segments (scored trials), in order."""
        return [s for s in self.segments if s.phase == "write"]

    def trial(self, number: int) -> SegmentLog:
        """The write segment of trial ``number`` (from 1)."""
        for s in self.segments:
            if s.phase == "write" and s.trial == number:
                return s
        raise LogFormatError(f"no trial {number} in {self.path}; it holds trials {[s.trial for s in self.trials]} "
                             f"(trials are numbered from 1)")

    def internals_of(self, number: int, phase: str = "write") -> dict[str, np.ndarray]:
        """``/fel/internals`` rows of trial ``number`` (from 1; ``phase`` "write" or "return")."""
        it = self.internals
        mask = (it["trial"] == number) & (it["phase"] == schemas.PHASE_CODES[phase])
        return {k: v[mask] for k, v in it.items()}

    @property
    def params(self) -> dict[str, np.ndarray]:
        """The learned parameters at the end of the run (the ``params.npz`` attachment)."""
        raw = self.attachments.get("params.npz")
        if raw is None:
            return {}
        return read_params_attachment(raw, self.config, self.path)

    @property
    def model_xml(self) -> bytes | None:
        """The MJCF file the run used (attachment)."""
        return self.attachments.get(self.meta.get("model_file", ""))

    def signal(self, name: str, phase: str | None = None) -> np.ndarray:
        """One signal of every segment (or only ``"write"`` / ``"return"`` ones), concatenated."""
        segs = [s for s in self.segments if phase is None or s.phase == phase]
        if not segs:
            return np.zeros((0,))
        if name not in segs[0].arrays:
            raise LogFormatError(f"no signal {name!r}; expected one of {sorted(segs[0].arrays)}")
        return np.concatenate([s.arrays[name] for s in segs], axis=0)


def read_params_attachment(raw: bytes, config: Any, path: str) -> dict[str, np.ndarray]:
    """A log's ``params.npz`` attachment, bounded (:func:`fel_mj.arm.params.read_npz`): every header checked
    against the shapes the log's ``controller_structure`` declares before any array is read.

    Raises
    ------
    LogFormatError
        One line: not an npz, an entry that is no real array of the declared shape, or too large.
    """
    from fel_mj.arm.params import read_npz
    from fel_mj.errors import ParameterError

    shapes = (config.get("controller_structure") or {}).get("params") if isinstance(config, dict) else None
    expected = None
    if isinstance(shapes, dict) and all(isinstance(v, list) and all(isinstance(d, int) and not isinstance(d, bool)
                                                                    and 0 <= d for d in v) for v in shapes.values()):
        expected = {str(k): tuple(v) for k, v in shapes.items()}
    try:
        return read_npz(bytes(raw), what=f"{path}: its params.npz attachment", expected=expected)
    except ParameterError as exc:
        raise LogFormatError(f"{exc} (a damaged or crafted log)") from None


def _decode_meta(raw: Mapping[str, str], path: str = "the log") -> dict[str, Any]:
    from fel_mj.record._mcapfile import decode_log_metadata

    return decode_log_metadata(raw, path)


def _datas(msgs):
    """The message bytes of a topic (its block when it was read as one)."""
    return msgs if isinstance(msgs, _Rows) else [d for _, d in msgs]


def _rows(datas, layout: schemas.FixedLayout) -> np.ndarray | None:
    """Stack equal-length messages that match ``layout`` into an (M, L) array (None if not)."""
    if isinstance(datas, _Rows):  # read as a block, already checked against the layout
        return datas.rows
    L = layout.size
    if not datas or any(len(d) != L for d in datas):
        return None
    rows = np.frombuffer(b"".join(datas), dtype=np.uint8).reshape(len(datas), L)
    mask = layout.fixed_mask()
    if not np.array_equal(rows[:, mask], np.broadcast_to(np.frombuffer(layout.template, np.uint8)[mask],
                                                          (len(datas), int(mask.sum())))):
        return None
    return rows


@functools.lru_cache(maxsize=8)
def _file_typestore(definitions: tuple[tuple[str, str], ...]):
    """A typestore of a file's own ``ros2msg`` schemas (a log of another format than the writer's)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    for name, text in definitions:
        store.register(get_types_from_msg(text, name))
    return store


class _Decoder:
    """Deserializes a file's ROS 2 messages: the writer's typestore when the file's schema is
    the writer's, else one built from the file's own schema texts."""

    def __init__(self, schema_texts: Mapping[str, str]) -> None:
        self.texts = dict(schema_texts)
        own = {k: v for k, v in self.texts.items() if schemas.SCHEMAS.get(k) != v}
        self._own = tuple(sorted(own.items()))

    def __call__(self, data: bytes, typename: str):
        if self.texts.get(typename, schemas.SCHEMAS.get(typename)) == schemas.SCHEMAS.get(typename):
            return schemas.deserialize(data, typename)
        return _file_typestore(self._own).deserialize_cdr(data, typename)


def _chunk_errors() -> tuple[type[BaseException], ...]:
    """What the decompressors and the CRC check raise for a damaged chunk."""
    from mcap.stream_reader import CRCValidationError

    errs: list[type[BaseException]] = [CRCValidationError]
    try:
        import zstandard

        errs.append(zstandard.ZstdError)
    except ImportError:
        pass
    try:  # lz4.frame raises a bare RuntimeError ("LZ4F_decompress failed ...")
        import lz4.frame  # noqa: F401

        errs.append(RuntimeError)
    except ImportError:
        pass
    return tuple(errs)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard

        return zstandard.decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "":
        return data
    raise ValueError(f"unknown chunk compression {compression!r}")


def _fixed_size_messages(f, summary, channel_id: int, size: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Every message of a channel whose messages all have ``size`` bytes, through the chunks' message
    indexes: ``(log times [ns] (M,), rows (M, size) uint8)`` in log-time order, or None when a message
    has another size.

    The library's reader parses every record of a chunk in Python; a segment's per-step chunks hold
    thousands of them. Here each chunk is decompressed and checked against its CRC once, and the
    channel's messages are cut out of it with numpy at the offsets its message index gives.
    """
    from mcap.stream_reader import CRCValidationError

    times, rows = [], []
    head = struct.Struct("<BQQQQI")
    for ci in summary.chunk_indexes:
        mi_at = ci.message_index_offsets.get(channel_id)
        if mi_at is None:
            continue
        f.seek(ci.chunk_start_offset)
        raw = f.read(ci.chunk_length)
        _op, _len, _t0, _t1, usize, crc = head.unpack_from(raw, 0)
        (clen,) = struct.unpack_from("<I", raw, head.size)
        comp = raw[head.size + 4:head.size + 4 + clen].decode()
        at = head.size + 4 + clen
        (rlen,) = struct.unpack_from("<Q", raw, at)
        data = _decompress(comp, raw[at + 8:at + 8 + rlen], usize)
        if crc and crc32(data) != crc:
            raise CRCValidationError(expected=crc, actual=crc32(data), record=ci)
        f.seek(mi_at)
        op, _rl, _ch, n = struct.unpack("<BQHI", f.read(15))
        if op != 0x07:
            raise ValueError(f"no message index at {mi_at}")
        entries = np.frombuffer(f.read(n), dtype="<u8").reshape(-1, 2)
        buf = np.frombuffer(data, dtype=np.uint8)
        off = entries[:, 1].astype(np.int64)
        lengths = buf[off[:, None] + np.arange(1, 9)].copy().view("<u8").reshape(-1)
        if buf[off].any() and not np.all(buf[off] == 0x05) or not np.all(lengths == 2 + 4 + 8 + 8 + size):
            return None
        rows.append(buf[off[:, None] + (1 + 8 + 2 + 4 + 8 + 8) + np.arange(size)])
        times.append(entries[:, 0].astype(np.int64))
    if not rows:
        return np.zeros(0, dtype=np.int64), np.zeros((0, size), dtype=np.uint8)
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(rows)[order]


def read_run(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> RunLog:
    """Read a fel_mj MCAP log.

    Parameters
    ----------
    path : path
        A ``run.mcap`` (or a file written by ``fel-mj recover``).
    topics : iterable of str, optional
        Read only these topics (the others come back empty); the metadata and
        attachments are always read. Chunks without them are not decompressed.

    Returns
    -------
    RunLog

    Raises
    ------
    LogFormatError
        Missing file, not an MCAP file, truncated file (use ``fel-mj recover``),
        or an MCAP file that another program wrote (no ``fel_mj`` metadata).
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = check_mcap_file(path)
    try:
        with open(p, "rb") as f:
            reader = make_reader(f, validate_crcs=True)  # a flipped bit is an error, not a wrong number
            meta_raw, config, run_end = None, {}, None
            for rec in reader.iter_metadata():
                if rec.name == "fel_mj":
                    meta_raw = rec.metadata
                elif rec.name == "config":
                    config = json.loads(rec.metadata.get("json", "{}"))
                elif rec.name == "run_end":
                    run_end = dict(rec.metadata)
            if meta_raw is None or meta_raw.get("log_format") not in READABLE_LOG_FORMATS:
                raise LogFormatError(f"{p} is an MCAP file but not a fel_mj run log "
                                     f"(no '{LOG_FORMAT}' metadata record)")
            meta = _decode_meta(meta_raw, p)
            attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
            summary = reader.get_summary()
            texts = {s.name: bytes(s.data).decode(errors="replace") for s in summary.schemas.values()
                     if s.encoding == "ros2msg"} if summary is not None else {}
            by_topic: dict[str, list[tuple[int, bytes]]] = {}
            schema_of: dict[str, str] = {}
            wanted = None if topics is None else list(topics)
            fixed = _read_fixed(f, summary, meta, wanted)
            rest = [c.topic for c in summary.channels.values() if c.topic not in fixed] if summary is not None else None
            if wanted is not None and rest is not None:
                rest = [t for t in rest if t in wanted]
            for schema, channel, message in ([] if rest == [] else
                                             reader.iter_messages(topics=rest, log_time_order=True)):
                by_topic.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
                schema_of[channel.topic] = schema.name if schema is not None else ""
    except LogFormatError:
        raise
    except _chunk_errors() as exc:  # a chunk that does not decompress or fails its CRC
        raise LogFormatError(f"{p} has a damaged chunk ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
                             f"run: fel-mj recover {p} (it keeps every intact chunk)") from None
    except (McapError, OSError, ValueError, KeyError, EOFError) as exc:
        raise LogFormatError(f"{p} is a damaged MCAP file ({type(exc).__name__}: {exc}); "
                             f"try: fel-mj recover {p}") from None
    for topic, (t_ns, rows, typename) in fixed.items():
        by_topic[topic] = _Rows(t_ns, rows)
        schema_of[topic] = typename
    return _assemble(p, meta, config, run_end, attachments, by_topic, schema_of, _Decoder(texts))


class _Rows(list):
    """Fixed-size messages of one topic read as a block: ``(log time, bytes)`` pairs on demand, and
    :attr:`rows` (M, size) uint8 for the fixed-layout decoders."""

    def __init__(self, t_ns: np.ndarray, rows: np.ndarray) -> None:
        super().__init__()
        self.t_ns, self.rows = t_ns, rows
        self._n = len(t_ns)

    def __len__(self) -> int:
        return self._n

    def __bool__(self) -> bool:
        return self._n > 0

    def __iter__(self):
        return iter([(int(t), r.tobytes()) for t, r in zip(self.t_ns, self.rows)])

    def __getitem__(self, k):
        return list(iter(self))[k]


def _per_step_layouts(meta: Mapping[str, Any]) -> dict[str, schemas.FixedLayout]:
    """The fixed layouts of the per-step topics of a log of this format."""
    fmt = int(meta["log_format"].rsplit("/", 1)[1])
    names = tuple(meta["joint_names"])
    out = {"/joint_states": lambda: schemas.joint_state_layout(names)}
    frames = tuple(tuple(x) for x in meta.get("tf_frames", []))
    if frames:
        out["/tf"] = lambda: schemas.tf_layout(frames)
    if fmt == 3:
        out["/fel/internals"] = lambda: schemas.controller_state_layout(len(names))
        out["/clock"] = schemas.clock_layout
    return out


def _read_fixed(f, summary, meta, wanted) -> dict[str, tuple[np.ndarray, np.ndarray, str]]:
    """The per-step topics whose messages have the writer's fixed layout, read as blocks."""
    if summary is None or not summary.chunk_indexes:
        return {}
    out = {}
    layouts = _per_step_layouts(meta)
    for ch in summary.channels.values():
        if ch.topic not in layouts or (wanted is not None and ch.topic not in wanted):
            continue
        lay = layouts[ch.topic]()
        got = _fixed_size_messages(f, summary, ch.id, lay.size)
        if got is None:
            continue
        t_ns, rows = got
        if rows.shape[0] and not np.array_equal(rows[:, lay.fixed_mask()],
                                                np.broadcast_to(np.frombuffer(lay.template, np.uint8)[lay.fixed_mask()],
                                                                (rows.shape[0], int(lay.fixed_mask().sum())))):
            continue  # same size, other bytes: decoded one message at a time
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = (t_ns, np.ascontiguousarray(rows), schema.name if schema is not None else "")
    return out


def _segment_log(dec: _Decoder, typename: str, data: bytes, fmt: int) -> SegmentLog:
    if fmt == 1:
        from fel_mj.record._format1 import SEGMENT_FIELDS, fel_message_classes

        m = fel_message_classes()["Segment"]()
        m.ParseFromString(data)
        n = int(m.n_steps)
        arrays = {}
        for name in SEGMENT_FIELDS:
            a = np.array(getattr(m, name), dtype=float)
            arrays[name] = a if name in ("t", "param_norm") else a.reshape(n, -1)
        metrics = {x.name: float(x.value) for x in m.metrics} or None
        return SegmentLog(int(m.trial) + 1, _PHASE_NAMES.get(int(m.phase), "unknown"), arrays, metrics)
    msg = dec(data, typename)
    arrays, metrics = schemas.decode_segment(msg)
    trial = int(msg.trial) + (1 if fmt == 2 else 0)  # format 2 counted trials from 0
    return SegmentLog(trial, _PHASE_NAMES.get(int(msg.phase), "unknown"), arrays, metrics,
                      str(getattr(msg, "controller", "")))


def _assemble(p, meta, config, run_end, attachments, by_topic, schema_of, dec: _Decoder) -> RunLog:
    fmt = int(meta["log_format"].rsplit("/", 1)[1])
    origin = meta["stamp_origin_ns"]
    names = tuple(meta["joint_names"])
    nj = len(names)

    def secs(t_ns) -> np.ndarray:
        return (np.asarray(t_ns, dtype=np.int64) - origin) * 1e-9

    def stamp(sec, nsec) -> np.ndarray:
        return secs(np.asarray(sec, dtype=np.int64) * 1_000_000_000 + np.asarray(nsec, dtype=np.int64))

    segments = [_segment_log(dec, schema_of.get("/fel/segment", ""), d, fmt) for _t, d in by_topic.get("/fel/segment", [])]
    baselines = {}
    for _t, d in by_topic.get("/fel/baselines", []):
        s = _segment_log(dec, schema_of["/fel/baselines"], d, fmt)
        baselines[s.controller] = s

    # /joint_states
    js_msgs = by_topic.get("/joint_states", [])
    lay = schemas.joint_state_layout(names) if js_msgs else None
    rows = _rows(_datas(js_msgs), lay) if js_msgs else None
    if rows is not None:
        v = lay.decode(rows)
        t = stamp(v["sec"], v["nanosec"])
        pos = np.stack([v[f"position_{i}"] for i in range(nj)], axis=1)
        vel = np.stack([v[f"velocity_{i}"] for i in range(nj)], axis=1)
        eff = np.stack([v[f"effort_{i}"] for i in range(nj)], axis=1)
    else:
        msgs = [dec(d, schemas.JOINT_STATE) for _, d in js_msgs]
        t = stamp([m.header.stamp.sec for m in msgs], [m.header.stamp.nanosec for m in msgs])
        pos = np.array([m.position for m in msgs], dtype=float).reshape(-1, nj)
        vel = np.array([m.velocity for m in msgs], dtype=float).reshape(-1, nj)
        eff = np.array([m.effort for m in msgs], dtype=float).reshape(-1, nj)
    joint_states = JointStates(names, t, pos, vel, eff)

    # /tf and /tf_static
    frames = tuple(tuple(x) for x in meta.get("tf_frames", []))
    tf: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    tf_msgs = by_topic.get("/tf", [])
    tl = schemas.tf_layout(frames) if frames and tf_msgs else None
    rows = _rows(_datas(tf_msgs), tl) if tl is not None else None
    if rows is not None:
        v = tl.decode(rows)
        t = stamp(v["sec"], v["nanosec"])
        for k, (_parent, child) in enumerate(frames):
            tf[child] = (t, np.stack([v[f"t{c}_{k}"] for c in "xyz"], axis=1),
                         np.stack([v[f"q{c}_{k}"] for c in "wxyz"], axis=1))
    elif tf_msgs:
        acc: dict[str, list] = {}
        for _, d in tf_msgs:
            for ts in dec(d, schemas.TF_MESSAGE).transforms:
                tr, ro = ts.transform.translation, ts.transform.rotation
                acc.setdefault(ts.child_frame_id, []).append(
                    (ts.header.stamp.sec * 1_000_000_000 + ts.header.stamp.nanosec, tr.x, tr.y, tr.z,
                     ro.w, ro.x, ro.y, ro.z))
        for child, lst in acc.items():
            a = np.array(lst, dtype=object)
            tf[child] = (secs(a[:, 0].astype(np.int64)), a[:, 1:4].astype(float), a[:, 4:8].astype(float))
    for _, d in by_topic.get("/tf_static", []):  # fixed frames, latched: one message
        for ts in dec(d, schemas.TF_MESSAGE).transforms:
            tr, ro = ts.transform.translation, ts.transform.rotation
            tf[ts.child_frame_id] = (stamp([ts.header.stamp.sec], [ts.header.stamp.nanosec]),
                                     np.array([[tr.x, tr.y, tr.z]]), np.array([[ro.w, ro.x, ro.y, ro.z]]))

    internals = _internals(by_topic.get("/fel/internals", []), fmt, nj, dec, schema_of.get("/fel/internals", ""),
                           stamp)

    def clouds(topic: str) -> list[tuple[int, np.ndarray]]:
        out = []
        trials = [s.trial for s in segments if s.phase == "write"]
        for _t, d in by_topic.get(topic, []):
            if fmt == 1:
                from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

                m = PointCloud()
                m.ParseFromString(d)
                pts = np.frombuffer(m.data, dtype="<f4").reshape(-1, m.point_stride // 4)[:, :3].astype(float)
            else:
                pts = schemas.decode_pointcloud2(d)
            if not pts.size:  # the empty placeholder at the start
                continue
            k = len(out)
            out.append((trials[k] if k < len(trials) else k + 1, pts))
        return out

    events = []
    if by_topic.get("/events"):  # format 1
        from foxglove_schemas_protobuf.Log_pb2 import Log

        from fel_mj.record._format1 import LOG_LEVELS

        levels = {v: k for k, v in LOG_LEVELS.items()}
        for t_ns, d in by_topic["/events"]:
            m = Log()
            m.ParseFromString(d)
            events.append(Event(t_ns * 1e-9, levels.get(int(m.level), "info"), m.message))
    for t_ns, d in by_topic.get("/rosout", []):
        m = dec(d, schemas.ROS_LOG)
        events.append(Event(float(secs(t_ns)), _ROS_LEVEL_NAMES.get(int(m.level), "info"), m.msg))

    urdf = ""
    rd = by_topic.get("/robot_description", []) or by_topic.get("robot_description", [])  # formats 2-3, 1
    if rd:
        urdf = dec(rd[0][1], schemas.STRING).data
    clock = by_topic.get("/clock", [])
    if clock:
        lay = schemas.clock_layout()
        rows = _rows(_datas(clock), lay)
        v = lay.decode(rows) if rows is not None else None
        clock_t = (stamp(v["sec"], v["nanosec"]) if v is not None else
                   np.array([float(stamp([m.clock.sec], [m.clock.nanosec])[0])
                             for m in (dec(d, schemas.CLOCK) for _, d in clock)]))
    else:
        clock_t = np.zeros(0)

    return RunLog(path=p, meta=meta, config=config, run_end=run_end, segments=segments,
                  joint_states=joint_states, internals=internals, tf=tf,
                  pen_traces=clouds("/pen/trace"), pen_references=clouds("/pen/reference"),
                  events=events, attachments=attachments, robot_description=urdf,
                  message_counts={k: len(v) for k, v in by_topic.items()}, baselines=baselines, clock=clock_t)


def _internals(msgs, fmt: int, nj: int, dec: _Decoder, typename: str, stamp) -> dict[str, np.ndarray]:
    """``/fel/internals`` as arrays (the fixed layout of the writer, else one message at a time)."""
    datas = _datas(msgs)
    if not len(datas):
        empty = np.zeros(0)
        return {"t": empty, "trial": np.zeros(0, dtype=int), "phase": np.zeros(0, dtype=int), "param_norm": empty,
                **({"pen_error": empty} if fmt == 3 else {}), **{k: np.zeros((0, nj)) for k in ("e", "u_ff", "u_fb")}}
    if fmt == 1:
        from fel_mj.record._format1 import controller_state_layout as layout_1

        lay = layout_1(nj)
    elif fmt == 3:
        lay = schemas.controller_state_layout(nj)
    else:
        lay = None
    rows = _rows(datas, lay) if lay is not None else None
    if rows is not None:
        v = lay.decode(rows)
        t = v["t"] if fmt == 1 else stamp(v["sec"], v["nanosec"])
        out = {"t": t, "trial": v["trial"].astype(int) + (1 if fmt == 1 else 0), "phase": v["phase"].astype(int),
               "param_norm": v["param_norm"]}
        if "pen_error" in v:
            out["pen_error"] = v["pen_error"]
        for k in ("e", "u_ff", "u_fb"):
            out[k] = np.stack([v[f"{k}_{i}"] for i in range(nj)], axis=1)
        return out
    if fmt == 1:
        from fel_mj.record._format1 import fel_message_classes

        cls = fel_message_classes()["ControllerState"]
        lst = []
        for d in datas:
            m = cls()
            m.ParseFromString(d)
            lst.append(m)
        t = np.array([m.t for m in lst])
    else:
        lst = [dec(d, typename) for d in datas]
        t = (np.array([m.t for m in lst]) if fmt == 2 else
             stamp([m.header.stamp.sec for m in lst], [m.header.stamp.nanosec for m in lst]))
    out = {"t": np.asarray(t, dtype=float), "trial": np.array([m.trial for m in lst], dtype=int) + (0 if fmt == 3 else 1),
           "phase": np.array([m.phase for m in lst], dtype=int), "param_norm": np.array([m.param_norm for m in lst])}
    if fmt == 3:
        out["pen_error"] = np.array([m.pen_error for m in lst])
    for k in ("e", "u_ff", "u_fb"):
        out[k] = np.array([list(getattr(m, k)) for m in lst], dtype=float).reshape(-1, nj)
    return out
