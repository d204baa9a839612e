"""The MCAP log of a run: a :class:`~fel_mj.arm.types.RunListener` writing ``run.mcap``.

One file per run, a ROS 2 bag in MCAP (profile ``ros2``, the layout rosbag2's MCAP
storage plugin writes): ``ros2 bag play run.mcap`` publishes it once the interface package
``ros2/fel_mj_msgs`` is built, and rosbags, Rerun and Foxglove read it with no project
code. ZSTD-compressed, chunked, indexed, with a summary. Topics (see :data:`TOPICS`):

========================  ===================================  ==============================================
topic                     type (all ROS 2, CDR)                what
========================  ===================================  ==============================================
``/clock``                ``rosgraph_msgs/msg/Clock``          the simulation time, at the view rate
``/robot_description``    ``std_msgs/msg/String``              URDF made from the MJCF, once, latched
``/joint_states``         ``sensor_msgs/msg/JointState``       q [rad], qd [rad/s], applied tau [N m]
``/tf``                   ``tf2_msgs/msg/TFMessage``           moving frames (world, upper_arm, forearm)
``/tf_static``            ``tf2_msgs/msg/TFMessage``           fixed frames (forearm -> pen), once, latched
``/fel/internals``        ``fel_mj_msgs/msg/ControllerState``  e, u_ff, u_fb per joint, pen error, |theta|
``/fel/segment``          ``fel_mj_msgs/msg/Segment``          every signal of a segment at the full
                                                               control rate, and the trial's metrics
``/fel/baselines``        ``fel_mj_msgs/msg/Segment``          the PD and oracle trials run for scale
``/pen/trace``            ``sensor_msgs/msg/PointCloud2``      the written pen path of a trial (at its end)
``/pen/reference``        ``sensor_msgs/msg/PointCloud2``      the intended pen path of a trial
``/pen/baseline/<name>``  ``sensor_msgs/msg/PointCloud2``      the pen path of a baseline
``/rosout``               ``rcl_interfaces/msg/Log``           the loop's events, errors; latched
========================  ===================================  ==============================================

Every channel carries rosbag2's metadata: ``offered_qos_profiles``
(:func:`~fel_mj.record.schemas.qos_profiles_yaml`; transient local for ``/tf_static``,
``/robot_description`` and ``/rosout``, best effort for ``/clock`` as rclcpp's
``ClockQoS``) and ``topic_type_hash`` (the REP-2016 ``RIHS01_`` hash of its type, which
rosbag2 records since Iron and checks on play from Jazzy); a ``rosbag2`` metadata record
names the ``ROS_DISTRO`` the hashes follow (:data:`ROS_DISTRO`).

Time. The log time of a message is its header stamp: the simulation time of the run from
0 [ns], or, with ``stamps="wall"``, that plus the wall-clock time of the run's start (a
date a ROS tool shows as such; ``/clock`` carries the same times, so ``use_sim_time``
nodes follow the bag). Trials are numbered from 1 in every message.

The per-step topics (clock, joint states, TF, internals) are written at
``view_rate_hz`` (default :data:`~fel_mj.record.checks.DEFAULT_VIEW_RATE_HZ`, every
control step with 0); ``/fel/segment`` keeps every step. Metadata records: ``fel_mj``
(version, git commit and seed when known, task, controller, dt, joint names, link
lengths, the log format, the stamp origin), ``config`` (the resolved configuration as
JSON), ``rosbag2`` and, at the end, ``run_end`` (status, error). Attachments: the MJCF
file, and at the end ``params.npz`` (the learned parameters) and ``trials.json``
(per-trial metrics).

Cost. The loop's thread encodes each finished segment into the bytes of its MCAP records
(the per-step messages many at a time with numpy, :class:`~fel_mj.record.schemas.FixedLayout`;
the segment message through rosbags' serializer): those bytes are the segment's copy, so
the loop may reuse its arrays at once. A writer thread (``threaded=True``, the default)
then appends them to the chunk, compresses (ZSTD at :data:`ZSTD_LEVEL`, which releases the
GIL), checks (CRC-32) and writes, while the loop runs the next segment; at most
:data:`QUEUE_SEGMENTS` segments wait. ``python -m fel_mj.record.bench`` measures the cost.

Crash safety. A chunk is closed at :data:`CHUNK_SIZE` bytes of uncompressed records and
at the end of every segment and event, so after a SIGKILL every segment the thread has
written can be recovered (``fel-mj recover``); what is lost is the segment under way and
any still queued (the thread takes milliseconds for a segment the loop takes seconds to
run). An exception in the loop (Ctrl-C, SIGTERM turned into one) reaches
:meth:`McapRunWriter.on_run_end`, which waits for the queue and finishes the file. A full
disk (``ENOSPC``, ``EFBIG`` past a file-size limit, ``EDQUOT``) stops the writing, leaves
the complete chunks recoverable, and raises one :class:`~fel_mj.errors.DiskFullError` from
the next listener call.
"""

from __future__ import annotations

import errno
import functools
import io
import json
import os
import queue
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from fel_mj.errors import ConfigError, DiskFullError
from fel_mj.record import schemas
from fel_mj.record._mcapfile import LOG_FORMAT, READABLE_LOG_FORMATS, crc32
from fel_mj.record.checks import DEFAULT_VIEW_RATE_HZ, check_view_rate

if TYPE_CHECKING:  # the reader imports this module's constants: it must not load the arm
    from fel_mj.arm.types import RunInfo, RunSummary, TrialData

__all__ = ["McapRunWriter", "TOPICS", "LOG_FORMAT", "READABLE_LOG_FORMATS", "CHUNK_SIZE", "QUEUE_SEGMENTS",
           "FAST_PATH_MCAP_VERSION", "ZSTD_LEVEL", "ROS_DISTRO", "STAMPS", "decimation_indices", "view_stride"]

#: Finished segments (and events) that may wait for the writer thread before the loop blocks.
QUEUE_SEGMENTS = 4
#: The one ``mcap`` release whose private Writer fields the batch writer reads (the record
#: blocks, the chunk compression); with any other release the writer uses the public
#: ``add_message`` for every message and the library's own chunks (same messages, slower).
#: ``tests/test_record_mcap.py`` fails when the installed release is not this one.
FAST_PATH_MCAP_VERSION = "1.6.0"
#: ZSTD level of the chunks (the library's default is 3). On a 10-trial run of the 8 (9.2 MB of
#: records) level -1 (ZSTD's first "fast" level, an ordinary frame for every decoder) gives 0.70
#: of the size in 5.9 ms, level 1 0.67 in 12 ms, level 3 0.65 in 18 ms: the full-rate doubles
#: of /fel/segment barely compress (0.96 at -1, 0.90 at 3), the per-step messages do (0.34).
ZSTD_LEVEL = -1
#: The errno values of a full disk (a full file system, a file-size limit, a quota).
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, getattr(errno, "EDQUOT", errno.ENOSPC)})
#: Chunk size [bytes] before compression (NOTES: 64-256 KiB was smallest and fastest to read);
#: a chunk with one larger message (a segment) is as large as that message.
CHUNK_SIZE = 128 * 1024
#: The ROS 2 distribution whose conventions (type hashes) the bag follows (the ``rosbag2`` record).
ROS_DISTRO = "jazzy"
#: Stamp origins: "sim" (simulation time from 0) or "wall" (from the wall-clock start of the run).
STAMPS = ("sim", "wall")
#: The frame of the pen paths and of the Segment messages' pen positions.
WORLD_FRAME = "world"

TOPICS = {
    "/clock": schemas.CLOCK,
    "/robot_description": schemas.STRING,
    "/joint_states": schemas.JOINT_STATE,
    "/tf": schemas.TF_MESSAGE,
    "/tf_static": schemas.TF_MESSAGE,
    "/fel/internals": schemas.CONTROLLER_STATE,
    "/fel/segment": schemas.SEGMENT,
    "/fel/baselines": schemas.SEGMENT,
    "/pen/trace": schemas.POINT_CLOUD2,
    "/pen/reference": schemas.POINT_CLOUD2,
    "/rosout": schemas.ROS_LOG,
}
#: One channel per baseline (made when the baseline arrives): ``/pen/baseline/pd``, ...
BASELINE_TRACE_TOPIC = "/pen/baseline/{}"
#: Topics offered transient-local (latched), with their history depth (rcl offers /rosout so); the
#: others are volatile.
LATCHED_TOPICS = {"/robot_description": 1, "/tf_static": 1, "/rosout": 1000, "/fel/baselines": 2}
#: History depth offered on the volatile topics (rclcpp's tf2 broadcaster uses 100, its clock 1).
VOLATILE_DEPTH = {"/tf": 100, "/clock": 1}
BEST_EFFORT_TOPICS = frozenset({"/clock"})
#: The per-step topics, in the order of their messages within a step.
PER_STEP_TOPICS = ("/clock", "/joint_states", "/tf", "/fel/internals")

# An MCAP Message record: opcode u8, record length u64, channel u16, sequence u32, log time u64,
# publish time u64, then the message.
_MSG_HEAD = 1 + 8 + 2 + 4 + 8 + 8
_OFF_CHANNEL, _OFF_SEQ, _OFF_LOG, _OFF_PUB = 9, 11, 15, 23


def decimation_indices(n: int, stride: int) -> np.ndarray:
    """Indices ``0, stride, 2 stride, ...`` of ``n`` samples, always with the last one."""
    idx = np.arange(0, n, max(1, int(stride)))
    if idx.size == 0 or idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def view_stride(dt: float, view_rate_hz: float) -> int:
    """Steps between logged samples for a control period ``dt`` [s] and a rate [Hz] (0 = every step)."""
    if view_rate_hz <= 0:
        return 1
    return max(1, int(round(1.0 / (view_rate_hz * dt))))


def _ns(t: np.ndarray) -> np.ndarray:
    return np.maximum(np.round(np.asarray(t, dtype=float) * 1e9), 0).astype(np.int64)


@functools.lru_cache(maxsize=8)
def _robot(path: str, mtime_ns: int, size: int):
    """The kinematic chain and the URDF of an MJCF file, compiled once per version of the file (a
    process that runs many arms on one model, a sweep or a benchmark, pays it once)."""
    from fel_mj.record.urdf import chain_from_mjcf, load_model, mjcf_to_urdf

    model = load_model(path)
    return chain_from_mjcf(model), mjcf_to_urdf(model)


def _params_npz(params: Any) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{str(k): np.asarray(v) for k, v in dict(params or {}).items()})
    return buf.getvalue()


class RecordBlock:
    """The MCAP Message records of several fixed-layout channels, one row per time step.

    A row holds one record per channel (in ``layouts`` order), each the record header and
    the message; the fixed bytes come from one template and every value is written into a
    strided column view of the ``(M, row_size)`` block, so a segment's per-step messages
    of every channel are encoded in one numpy pass per field.

    Parameters
    ----------
    channels : sequence of (channel id, FixedLayout)
    """

    def __init__(self, channels: Sequence[tuple[int, schemas.FixedLayout]]) -> None:
        parts, self.record_offsets, self.slots = [], [], []
        pos = 0
        for k, (cid, lay) in enumerate(channels):
            head = np.zeros(_MSG_HEAD, dtype=np.uint8)
            head[0] = 0x05
            head[1:9] = np.frombuffer(np.uint64(_MSG_HEAD - 9 + lay.size).tobytes(), np.uint8)
            head[9:11] = np.frombuffer(np.uint16(cid).tobytes(), np.uint8)
            parts += [head.tobytes(), lay.template]
            self.record_offsets.append(pos)
            self.slots += [(k, "__seq__", pos + _OFF_SEQ, "<u4"), (k, "__log__", pos + _OFF_LOG, "<u8"),
                           (k, "__log__", pos + _OFF_PUB, "<u8")]
            self.slots += [(k, name, pos + _MSG_HEAD + off, dt) for name, off, dt in lay.slots()]
            pos += _MSG_HEAD + lay.size
        self.channel_ids = [cid for cid, _ in channels]
        self.template = np.frombuffer(b"".join(parts), dtype=np.uint8)
        self.row_size = pos

    def encode(self, log_ns: np.ndarray, seq: np.ndarray, values: Sequence[dict[str, Any]]) -> np.ndarray:
        """(M, row_size) uint8: the records of every channel at log times ``log_ns`` [ns] (M,).

        ``values[k]`` holds channel ``k``'s fields (scalars or (M,) arrays).
        """
        m = int(log_ns.size)
        buf = np.empty((m, self.row_size), dtype=np.uint8)
        buf[:] = self.template
        for k, name, off, dt in self.slots:
            v = log_ns if name == "__log__" else seq if name == "__seq__" else values[k][name]
            schemas.strided_field(buf, off, dt)[...] = v
        return buf


def _batch_writer_class():
    """An ``mcap.writer.Writer`` that appends record blocks and compresses its chunks at :data:`ZSTD_LEVEL`.

    The library's ``add_message`` costs about 3.7 us a message (NOTES.md); a segment at the
    default view rate has over a thousand. :meth:`add_block` appends a :class:`RecordBlock`
    to the chunk under construction in one write and extends the chunk's message indexes
    and statistics, with the bytes ``add_message`` would write (``tests/test_record_mcap.py``
    compares them). It reaches into the writer's private chunk state, and so does the chunk
    compression at a chosen level (the library compresses at ZSTD's default level 3): both
    only with the ``mcap`` release :data:`FAST_PATH_MCAP_VERSION`, whose internals were
    checked; with any other release every message goes through the public ``add_message``
    and the library's own chunks.
    """
    from importlib.metadata import PackageNotFoundError, version

    import zstandard
    from mcap.records import ChunkIndex, MessageIndex
    from mcap.writer import IndexType, Writer

    try:
        fast_path_allowed = version("mcap") == FAST_PATH_MCAP_VERSION
    except PackageNotFoundError:  # no distribution metadata: do not guess
        fast_path_allowed = False

    class _FastMessageIndex(MessageIndex):
        """A MessageIndex whose records are (log time, offset) tuples or (k, 2) uint64 blocks of them."""

        def write(self, stream):  # the bytes of MessageIndex.write, in one pass
            from mcap.opcode import Opcode

            parts = [r if isinstance(r, np.ndarray) else np.array([r], dtype="<u8") for r in self.records]
            body = np.concatenate(parts).astype("<u8", copy=False).tobytes() if parts else b""
            stream.start_record(Opcode.MESSAGE_INDEX)
            stream.write2(self.channel_id)
            stream.write4(len(body))
            stream.write(body)
            stream.finish_record()

    class BatchWriter(Writer):
        fast = fast_path_allowed

        def _private(self):
            if not self.fast:
                return None
            try:
                return (self._Writer__chunk_builder, self._Writer__statistics, self._Writer__chunk_size)
            except AttributeError:
                return None

        def add_block(self, block: RecordBlock, rows: np.ndarray, log_ns: np.ndarray) -> None:
            """Append the records of a :meth:`RecordBlock.encode` (``rows``, at times ``log_ns`` [ns])."""
            m = int(log_ns.size)
            if m == 0:
                return
            priv = self._private()
            if priv is None:
                sizes = np.diff([*block.record_offsets, block.row_size])
                for r in range(m):
                    for k, cid in enumerate(block.channel_ids):
                        rec = rows[r, block.record_offsets[k]:block.record_offsets[k] + sizes[k]]
                        seq = int(np.frombuffer(rec[_OFF_SEQ:_OFF_SEQ + 4].tobytes(), "<u4")[0])
                        self.add_message(cid, int(log_ns[r]), rec[_MSG_HEAD:].tobytes(), int(log_ns[r]), seq)
                return
            cb, stats, chunk_size = priv
            row_bytes = block.row_size
            within = np.asarray(block.record_offsets, dtype=np.int64)
            n_ch = len(block.channel_ids)
            r0 = 0
            while r0 < m:
                room = max(1, (chunk_size - cb.count) // row_bytes + 1)
                r1 = min(m, r0 + room)
                start = cb.count
                # bytes first, bookkeeping after: an interrupt in between leaves unindexed
                # messages (still readable by a stream reader), never index entries without bytes
                cb.record_writer.write(rows[r0:r1].data)
                lo, hi = int(log_ns[r0:r1].min()), int(log_ns[r0:r1].max())
                if cb.num_messages == 0:
                    cb.message_start_time = lo
                else:
                    cb.message_start_time = min(cb.message_start_time, lo)
                cb.message_end_time = max(cb.message_end_time, hi)
                entries = np.empty((r1 - r0, 2), dtype="<u8")
                entries[:, 0] = log_ns[r0:r1]
                base = start + row_bytes * np.arange(r1 - r0, dtype=np.int64)
                for k, c in enumerate(block.channel_ids):
                    idx = cb.message_indices.get(c)
                    if not isinstance(idx, _FastMessageIndex):
                        idx = cb.message_indices[c] = _FastMessageIndex(
                            channel_id=c, records=[] if idx is None else list(idx.records))
                    entries[:, 1] = base + within[k]
                    idx.records.append(entries.copy())
                    stats.channel_message_counts[c] += r1 - r0
                cb.num_messages += (r1 - r0) * n_ch
                if stats.message_count == 0:
                    stats.message_start_time = lo
                else:
                    stats.message_start_time = min(stats.message_start_time, lo)
                stats.message_end_time = max(stats.message_end_time, hi)
                stats.message_count += (r1 - r0) * n_ch
                if cb.count > chunk_size:
                    self._Writer__finalize_chunk()
                r0 = r1

        def add_alone(self, channel_id: int, log_time: int, data) -> None:
            """One large message in an uncompressed chunk of its own, written straight to the stream.

            The records a ``flush(); add_message(...); flush()`` would put in that chunk (the chunk
            under way is finished first), without copying the message through the chunk builder
            and without compressing it: the full-rate doubles of ``/fel/segment`` shrink by 4 % under
            ZSTD (docs/recording.md), not worth a pass over them.
            """
            priv = self._private()
            if priv is None:
                self.flush()
                self.add_message(channel_id, log_time, bytes(data), log_time)
                self.flush()
                return
            _cb, stats, _size = priv
            self._Writer__finalize_chunk()
            rb, stream = self._Writer__record_builder, self._Writer__stream
            self._Writer__flush()
            data = memoryview(data).cast("B")
            head = struct.pack("<BQHIQQ", 0x05, 2 + 4 + 8 + 8 + len(data), channel_id, 0, log_time, log_time)
            n = len(head) + len(data)
            chunk = struct.pack("<BQQQQIIQ", 0x06, 8 + 8 + 8 + 4 + 4 + 8 + n, log_time, log_time, n,
                                crc32(data, crc32(head)), 0, n)
            start = stream.tell()
            stream.write(chunk)
            stream.write(head)
            stream.write(data)
            index = ChunkIndex(message_start_time=log_time, message_end_time=log_time, chunk_start_offset=start,
                               chunk_length=len(chunk) + n, message_index_offsets={}, message_index_length=0,
                               compression="", compressed_size=n, uncompressed_size=n)
            if self._Writer__index_types & IndexType.MESSAGE:
                index.message_index_offsets[channel_id] = stream.tell() + rb.count
                MessageIndex(channel_id=channel_id, records=[(log_time, 0)]).write(rb)
            index.message_index_length = rb.count
            self._Writer__flush()
            self._Writer__chunk_indices.append(index)
            stats.chunk_count += 1
            stats.message_start_time = log_time if stats.message_count == 0 else min(stats.message_start_time, log_time)
            stats.message_end_time = max(stats.message_end_time, log_time)
            stats.message_count += 1
            stats.channel_message_counts[channel_id] += 1

        def _Writer__finalize_chunk(self):  # noqa: N802 - overrides Writer.__finalize_chunk (mcap 1.6.0)
            """The library's chunk finalization (mcap 1.6.0), compressing at :data:`ZSTD_LEVEL`."""
            if not self.fast:
                return Writer._Writer__finalize_chunk(self)
            cb = self._Writer__chunk_builder
            if not cb or cb.num_messages == 0:
                return None
            self._Writer__statistics.chunk_count += 1
            data = cb.end()
            compressed = self._zstd.compress(data)
            rb, stream = self._Writer__record_builder, self._Writer__stream
            self._Writer__flush()
            chunk_start = stream.tell()
            # the Chunk record, as Chunk.write builds it, written straight to the stream (no copy
            # of the compressed data through the record builder)
            head = struct.pack("<BQQQQI", 0x06, 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(compressed), cb.message_start_time,
                               cb.message_end_time, len(data), crc32(data)) \
                + struct.pack("<I", 4) + b"zstd" + struct.pack("<Q", len(compressed))
            stream.write(head)
            stream.write(compressed)
            index = ChunkIndex(message_start_time=cb.message_start_time, message_end_time=cb.message_end_time,
                               chunk_start_offset=chunk_start, chunk_length=len(head) + len(compressed),
                               message_index_offsets={}, message_index_length=0, compression="zstd",
                               compressed_size=len(compressed), uncompressed_size=len(data))
            index_start = stream.tell()
            if self._Writer__index_types & IndexType.MESSAGE:
                for cid, mi in cb.message_indices.items():
                    index.message_index_offsets[cid] = index_start + rb.count
                    mi.write(rb)
            index.message_index_length = rb.count
            self._Writer__flush()
            self._Writer__chunk_indices.append(index)
            cb.reset()
            return None

    def make(stream, chunk_size: int):
        from mcap.writer import CompressionType

        w = BatchWriter(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        return w

    return make


@dataclass
class _Encoded:
    """A segment (or baseline) turned into the bytes of its records, ready for the writer thread."""

    block: RecordBlock | None
    rows: np.ndarray | None
    row_ns: np.ndarray | None
    messages: list[tuple[str, int, bytes]]  # (topic, log time [ns], CDR bytes)
    trial_metrics: dict[str, Any] | None
    params: dict[str, np.ndarray] | None
    end_ns: int


def _signal(event: threading.Event) -> None:
    """A writer-thread job that only says: everything before me is written (:meth:`McapRunWriter.sync`)."""
    event.set()


class McapRunWriter:
    """Writes every run to one MCAP file (a :class:`~fel_mj.arm.types.RunListener`).

    Parameters
    ----------
    path : path
        The file to create (``run_dir/run.mcap``); it must not exist.
    view_rate_hz : float
        Rate of the per-step topics [Hz]; 0 = every control step.
    chunk_size : int
        MCAP chunk size [bytes].
    threaded : bool
        Compress and write segments in a writer thread (default), or in the caller's
        thread (the same bytes).
    stamps : {"sim", "wall"}
        Stamp origin: the simulation time from 0 (default), or from the wall-clock
        time of the run's start.

    Raises
    ------
    ConfigError
        A bad ``view_rate_hz`` or ``stamps`` (here); from :meth:`on_run_start` if the file
        exists or cannot be created.
    DiskFullError
        From :meth:`on_segment`, :meth:`on_event` or :meth:`sync` once the disk
        (or a file-size limit) filled; from :meth:`on_run_end` when the run
        itself ended without an error. Raised once, with no chained traceback.
    """

    def __init__(self, path: str | os.PathLike[str], view_rate_hz: float = DEFAULT_VIEW_RATE_HZ,
                 chunk_size: int = CHUNK_SIZE, threaded: bool = True, stamps: str = "sim") -> None:
        view_rate_hz = check_view_rate(view_rate_hz, "view_rate_hz")
        if stamps not in STAMPS:
            raise ConfigError(f"stamps must be one of {', '.join(STAMPS)}, got {stamps!r}")
        self.path = os.fspath(path)
        self.view_rate_hz = float(view_rate_hz)
        self.chunk_size = int(chunk_size)
        self.threaded = bool(threaded)
        self.stamps = stamps
        self.origin_ns = 0
        self._file = None
        self._w = None
        self._last_ns = 0
        self._last_params: dict[str, np.ndarray] = {}
        self._trials: list[dict[str, Any]] = []
        self._finished = False
        self._queue: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None  # what stopped the writing (set by the writer thread)
        self._reported = False  # the DiskFullError was raised once already
        #: CPU time the writer thread spent [s] (``time.thread_time``), for the benchmark.
        self.thread_cpu_s = 0.0

    # -- RunListener -------------------------------------------------------------------------
    def on_run_start(self, info: RunInfo) -> None:
        # everything that can fail on bad input is done before the file exists
        self.info = info
        self.joint_names = tuple(info.joint_names)
        self.controller = str(info.controller)
        self.stride = view_stride(info.dt, self.view_rate_hz)
        path = os.fspath(info.model_xml_path)
        try:
            st = os.stat(path)
        except OSError as exc:
            raise ConfigError(f"MJCF model file {path!r} cannot be read: {exc.strerror}") from None
        chain, urdf = _robot(os.path.abspath(path), st.st_mtime_ns, st.st_size)
        missing = [n for n in chain.moving_joint_names if n not in self.joint_names]
        if missing:
            raise ConfigError(f"joint names {list(self.joint_names)} miss the model's joints {missing}")
        self.chain = chain
        # moving frames on /tf at the view rate; fixed ones on /tf_static once (ROS 2 convention)
        self.tf_frames = [(j.parent, j.child) for j in chain.joints if j.moving]
        self.tf_static_frames = [(j.parent, j.child) for j in chain.joints if not j.moving]
        self._moving = [k for k, j in enumerate(chain.joints) if j.moving]
        self._tf_rows = self._revolute_frames(chain)
        # pen height in the world frame, for the 3-D pen paths (the arm moves in a plane)
        zero = np.zeros((1, len(self.joint_names)))
        self.pen_z = float(chain.world_positions(zero, self.joint_names).get("pen", np.zeros((1, 3)))[0, 2])
        with open(info.model_xml_path, "rb") as f:
            model_bytes = f.read()
        config_json = json.dumps(info.config, sort_keys=True, default=str)
        try:
            self._file = open(self.path, "xb")  # never overwrite a log
        except FileExistsError:
            raise ConfigError(f"{self.path} already exists; a run never overwrites a log") from None
        except OSError as exc:
            if exc.errno in DISK_FULL_ERRNOS:
                raise DiskFullError(f"cannot create {self.path}: {exc.strerror}") from None
            raise ConfigError(f"cannot create {self.path}: {exc.strerror}") from None
        self.origin_ns = time.time_ns() if self.stamps == "wall" else 0
        self._w = _batch_writer_class()(self._file, self.chunk_size)
        # the header, schemas and channels here (a few buffered records): the caller's thread
        # encodes the segments with their channel ids
        self._w.start(profile="ros2", library=f"fel_mj {info.version}")
        self._register(self._w)
        if self.threaded:
            self._queue = queue.Queue(maxsize=QUEUE_SEGMENTS)
            self._thread = threading.Thread(target=self._drain, name=f"fel_mj mcap {os.path.basename(self.path)}",
                                            daemon=True)  # a dying process leaves a recoverable file
            self._thread.start()
        # the URDF and the file's first records: the writer thread's first job
        try:
            self._submit(self._write_start, self._w, info, urdf, model_bytes, config_json)
        except BaseException:  # in the caller's thread (threaded=False): no on_run_end will follow
            self._close_quietly()
            raise

    def _revolute_frames(self, chain):
        """Per moving frame: (joint column, its fixed translation (3,), P, Q (4,)) with the frame's quaternion
        ``cos(q/2) P + sin(q/2) Q`` (the origin's rotation times the one about the axis), when every
        moving joint is a revolute one of the log's joints; else None (the chain computes them)."""
        from fel_mj.record.urdf import _quat_mul

        out = []
        for j in chain.joints:
            if not j.moving:
                continue
            if j.kind not in ("revolute", "continuous") or j.name not in self.joint_names:
                return None
            q0 = np.asarray(j.origin_quat, dtype=float)
            Q = _quat_mul(q0[None, :], np.concatenate([[0.0], j.axis])[None, :])[0]
            out.append((self.joint_names.index(j.name), np.asarray(j.origin_xyz, dtype=float), q0, Q))
        return out

    def _register(self, w) -> None:
        """Schemas, channels and the per-step record block."""
        self._schema_ids = {name: w.register_schema(name, "ros2msg", text.encode())
                            for name, text in schemas.SCHEMAS.items() if name in TOPICS.values()}
        self.ch = {topic: self._channel(w, topic, typ) for topic, typ in TOPICS.items()}
        layouts = {"/clock": schemas.clock_layout(), "/joint_states": schemas.joint_state_layout(self.joint_names),
                   "/tf": schemas.tf_layout(tuple(self.tf_frames)),
                   "/fel/internals": schemas.controller_state_layout(len(self.joint_names))}
        self._block = RecordBlock([(self.ch[t], layouts[t]) for t in PER_STEP_TOPICS])

    def _channel(self, w, topic: str, typename: str) -> int:
        latched = topic in LATCHED_TOPICS
        depth = LATCHED_TOPICS[topic] if latched else VOLATILE_DEPTH.get(topic, 10)
        meta = {"offered_qos_profiles": schemas.qos_profiles_yaml(depth=depth, latched=latched,
                                                                  best_effort=topic in BEST_EFFORT_TOPICS),
                "topic_type_hash": schemas.type_hash(typename)}
        return w.register_channel(topic, "cdr", self._schema_ids[typename], meta)

    def _write_start(self, w, info, urdf: str, model_bytes, config_json) -> None:
        from fel_mj.record.rerun_views import rerun_ids

        meta = {
            "log_format": LOG_FORMAT,
            "version": str(info.version),
            "task": str(info.task),
            "controller": self.controller,
            "dt": repr(float(info.dt)),
            "joint_names": json.dumps(list(self.joint_names)),
            "link_lengths": json.dumps([float(x) for x in info.link_lengths]),
            "model_file": os.path.basename(info.model_xml_path),
            "view_rate_hz": repr(self.view_rate_hz),
            "view_stride": str(self.stride),
            "tf_frames": json.dumps(self.tf_frames),
            "tf_static_frames": json.dumps(self.tf_static_frames),
            "pen_z": repr(self.pen_z),
            "stamps": self.stamps,
            "stamp_origin_ns": str(self.origin_ns),
            "trial_numbers": "from 1",
        }
        # the ids of the run's recording in Rerun: the replay's import of this log and the run's prepared
        # views (fel_mj.record.replay) carry them, so Rerun merges the two
        meta["rerun_application_id"], meta["rerun_recording_id"] = rerun_ids(info.task, info.run_dir)
        # absent, not "", when unknown (MCAP metadata values are strings; read_run gives None)
        if info.git_commit:
            meta["git_commit"] = str(info.git_commit)
        if info.seed is not None:
            meta["seed"] = str(int(info.seed))
        w.add_metadata("fel_mj", meta)
        w.add_metadata("config", {"json": config_json})
        w.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
        w.add_attachment(0, self.origin_ns, os.path.basename(info.model_xml_path), "application/xml", model_bytes)
        t0 = self.origin_ns
        w.add_message(self.ch["/robot_description"], t0, schemas.string_bytes(urdf), t0)
        if self.tf_static_frames:  # the fixed frames, once, at the start
            zero = np.zeros((1, len(self.joint_names)))
            fixed = [(j.parent, j.child, xyz[0], quat[0])
                     for j, xyz, quat in self.chain.transforms(zero, self.joint_names) if not j.moving]
            w.add_message(self.ch["/tf_static"], t0, schemas.tf_static_bytes(t0, fixed), t0)
        # empty pen paths at the start: Rerun's 3-D view flags entities whose frame has no data yet
        empty = schemas.pointcloud2_bytes(t0, WORLD_FRAME, np.zeros((0, 3)))
        for topic in ("/pen/trace", "/pen/reference"):
            w.add_message(self.ch[topic], t0, empty, t0)
        # no event of its own: the loop logs "run start: ..." and the rest is in the fel_mj record
        w.flush()

    def on_baseline(self, kind: str, seg: TrialData) -> None:
        """A baseline's one trial (``"pd"``, ``"oracle"``): on ``/fel/baselines`` and ``/pen/baseline/<kind>``."""
        if self._w is None or self._finished:
            return
        t0 = self.origin_ns
        arrays = {name: getattr(seg, name) for name in schemas.SEGMENT_ARRAYS}
        metrics = seg.metrics.as_dict() if seg.metrics is not None else None
        msg = schemas.segment_bytes(t_ns=t0, frame_id=WORLD_FRAME, controller=str(kind), trial=1, phase="write",
                                    joint_names=self.joint_names, arrays=arrays, metrics=metrics)
        z = np.full((seg.pen.shape[0], 1), self.pen_z)
        cloud = schemas.pointcloud2_bytes(t0, WORLD_FRAME, np.hstack([seg.pen, z])[::self.stride])
        self._submit(self._write_baseline, str(kind), msg, cloud)

    def _write_baseline(self, kind: str, msg: bytes, cloud: bytes) -> None:
        w, t0 = self._w, self.origin_ns
        topic = BASELINE_TRACE_TOPIC.format(kind)
        if topic not in self.ch:
            self.ch[topic] = self._channel(w, topic, schemas.POINT_CLOUD2)
        w.add_alone(self.ch["/fel/baselines"], t0, msg)
        w.add_message(self.ch[topic], t0, cloud, t0)
        w.flush()

    def on_segment(self, seg: TrialData) -> None:
        if self._w is None or self._finished:
            return
        # encoded here, in the caller's thread: the bytes are the segment's copy (the loop may
        # reuse its arrays), and the writer thread is left with work that releases the GIL
        self._submit(self._write_segment, self._encode_segment(seg))

    def on_event(self, t: float, level: str, message: str) -> None:
        if self._w is None or self._finished:
            return
        self._submit(self._write_event, float(t), str(level), str(message))

    def sync(self, timeout: float | None = None) -> bool:
        """Wait until every segment and event handed over so far is written and flushed to the OS.

        (Each segment and event is flushed when written; a run needs no call: the loop's
        next segment takes far longer than the writing. The SIGKILL test uses it.)

        Parameters
        ----------
        timeout : float, optional
            At most this long [s].

        Returns
        -------
        bool
            False if the timeout passed first.

        Raises
        ------
        DiskFullError
            The disk filled (once).
        """
        if self._thread is not None and self._queue is not None and self._thread.is_alive():
            done = threading.Event()
            self._queue.put((_signal, (done,)))  # runs after everything queued before it
            if not done.wait(timeout):
                return False
        self._raise_failure()
        return True

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None:
        if self._w is None or self._finished:
            return
        self._finished = True
        if self._thread is not None:
            self._queue.put(None)  # the thread writes what is queued, then stops
            self._thread.join()
            self._thread = None
        if self._failure is not None:
            # nothing more can be written: leave the complete chunks for fel-mj recover
            self._close_quietly()
            if error is None or not isinstance(error, DiskFullError):
                self._raise_failure()
            return
        w = self._w
        try:
            self._write_end(w, summary, error)
        except OSError as exc:
            self._failure = exc
            self._close_quietly()
            if error is None:
                self._raise_failure()
            return
        except Exception as exc:  # a listener must not raise out of on_run_end
            print(f"fel_mj: could not finish {self.path}: {type(exc).__name__}: {exc}", file=sys.stderr)
        self._close_quietly()

    # -- encoding (the caller's thread) --------------------------------------------------------
    def _encode_segment(self, seg: TrialData) -> _Encoded:
        n = seg.n_steps
        idx = decimation_indices(n, self.stride)
        t_ns = _ns(seg.t[idx]) + self.origin_ns
        sec, nsec = schemas.time_split(t_ns)
        trial = int(seg.index) + 1
        take = np.take
        q, qd, tau, e, uff, ufb, pen, pen_ref = (take(a, idx, axis=0) for a in (
            seg.q, seg.qd, seg.tau, seg.e, seg.tau_ff, seg.tau_fb, seg.pen, seg.pen_ref))
        stamp = {"sec": sec, "nanosec": nsec}
        js = dict(stamp)
        cs = {**stamp, "trial": trial, "phase": schemas.PHASE_CODES[seg.phase],
              "pen_error": np.hypot(pen[:, 0] - pen_ref[:, 0], pen[:, 1] - pen_ref[:, 1]),
              "param_norm": take(seg.param_norm, idx)}
        for i in range(len(self.joint_names)):
            js[f"position_{i}"], js[f"velocity_{i}"], js[f"effort_{i}"] = q[:, i], qd[:, i], tau[:, i]
            cs[f"e_{i}"], cs[f"u_ff_{i}"], cs[f"u_fb_{i}"] = e[:, i], uff[:, i], ufb[:, i]
        tf = dict(stamp)
        if self._tf_rows is not None:  # revolute joints: the translation is fixed, the quaternion closed-form
            for k, (col, xyz, P, Q) in enumerate(self._tf_rows):
                half = 0.5 * q[:, col]
                c, s_ = np.cos(half), np.sin(half)
                tf[f"tx_{k}"], tf[f"ty_{k}"], tf[f"tz_{k}"] = xyz
                for n, comp in enumerate("wxyz"):
                    tf[f"q{comp}_{k}"] = c * P[n] + s_ * Q[n]
        else:
            for k, (_j, xyz, quat) in enumerate(self.chain.transforms(q, self.joint_names, only_moving=True)):
                tf[f"tx_{k}"], tf[f"ty_{k}"], tf[f"tz_{k}"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
                for n, comp in enumerate("wxyz"):
                    tf[f"q{comp}_{k}"] = quat[:, n]
        rows = self._block.encode(t_ns, idx.astype(np.uint32), [stamp, js, tf, cs])

        t_end = int(t_ns[-1])  # the last step is always kept
        metrics = seg.metrics.as_dict() if seg.metrics is not None else None
        messages = []
        if seg.phase == "write":  # the pen paths first: a small chunk of their own before the segment's
            z = np.full((idx.size, 1), self.pen_z)
            messages += [("/pen/trace", t_end, schemas.pointcloud2_bytes(t_end, WORLD_FRAME, np.hstack([pen, z]))),
                         ("/pen/reference", t_end, schemas.pointcloud2_bytes(t_end, WORLD_FRAME, np.hstack([pen_ref, z])))]
        messages.append(("/fel/segment", t_end, schemas.segment_bytes(
            t_ns=t_end, frame_id=WORLD_FRAME, controller=self.controller, trial=trial, phase=seg.phase,
            joint_names=self.joint_names, arrays={name: getattr(seg, name) for name in schemas.SEGMENT_ARRAYS},
            metrics=metrics)))
        return _Encoded(block=self._block, rows=rows, row_ns=t_ns, messages=messages,
                        trial_metrics=None if metrics is None else {"trial": trial, **metrics},
                        params={k: np.array(v) for k, v in dict(seg.params).items()}, end_ns=t_end)

    # -- the writing (the writer thread's, or the caller's) ------------------------------------
    def _write_segment(self, enc: _Encoded) -> None:
        w = self._w
        w.add_block(enc.block, enc.rows, enc.row_ns)
        for topic, t_ns, data in enc.messages:
            # the per-step rows, the pen paths and the large segment message in chunks of their own: a
            # reader of one of them (the replay reads the pen paths) decompresses nothing else
            if topic == "/fel/segment":
                w.add_alone(self.ch[topic], t_ns, data)
                continue
            if topic == "/pen/trace":
                w.flush()
            w.add_message(self.ch[topic], t_ns, data, t_ns)
        if enc.trial_metrics is not None:
            # the trial-end event itself comes from the loop through on_event (TrialMetrics.describe)
            self._trials.append(enc.trial_metrics)
        self._last_params = enc.params or {}
        self._last_ns = max(self._last_ns, enc.end_ns)
        w.flush()  # a chunk per segment at least: everything before it survives a SIGKILL

    def _write_event(self, t: float, level: str, message: str) -> None:
        t_ns = int(_ns(np.array([t]))[0]) + self.origin_ns
        self._last_ns = max(self._last_ns, t_ns)
        self._log(t_ns, level, message)
        # events are rare (run start, trial ends, warnings): close a chunk so that the
        # trial-end event, which follows its segment, survives a SIGKILL with it
        self._w.flush()

    def _write_end(self, w, summary: RunSummary | None, error: BaseException | None) -> None:
        t = max(self._last_ns, self.origin_ns)
        if error is not None:
            what = f"{type(error).__name__}: {error}".rstrip(": ")
            self._log(t, "error", f"run failed: {what}")
        params = summary.params if summary is not None else self._last_params
        w.add_attachment(t, t, "params.npz", "application/x-npz", _params_npz(params))
        w.add_attachment(t, t, "trials.json", "application/json",
                         json.dumps(self._trials, indent=1).encode())
        end = {"status": "ok" if error is None else "error",
               "error": "" if error is None else f"{type(error).__name__}: {error}",
               "n_trials": str(len(self._trials))}
        if summary is not None:
            end["wall_time_s"] = repr(float(summary.wall_time_s))
            end["sim_time_s"] = repr(float(summary.sim_time_s))
        w.add_metadata("run_end", end)
        w.finish()

    def _log(self, t_ns: int, level: str, message: str) -> None:
        if level not in schemas.ROS_LOG_LEVELS:
            message = f"[{level}] {message}"
            level = "info"
        self._w.add_message(self.ch["/rosout"], int(t_ns), schemas.ros_log_bytes(int(t_ns), level, message),
                            int(t_ns))

    # -- the writer thread and its failures ----------------------------------------------------
    def _submit(self, job: Callable[..., None], *args: Any) -> None:
        self._raise_failure()
        if self._failure is not None:
            return  # stopped: the DiskFullError was raised once already
        if self._thread is None:
            self._run_job(job, args)
            self._raise_failure()
        else:
            self._queue.put((job, args))

    def _run_job(self, job: Callable[..., None], args: tuple) -> None:
        try:
            job(*args)
        except BaseException as exc:  # the first failure stops the writing; the caller raises it
            self._failure = exc

    def _drain(self) -> None:
        t0 = time.thread_time()
        try:
            while True:
                item = self._queue.get()
                try:
                    if item is None:
                        return
                    if self._failure is None or item[0] is _signal:
                        self._run_job(*item)
                finally:
                    self._queue.task_done()
        finally:
            self.thread_cpu_s += time.thread_time() - t0

    def _raise_failure(self) -> None:
        exc = self._failure
        if exc is None or self._reported:
            return
        self._reported = True
        if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
            raise DiskFullError(f"the disk is full while writing {self.path} ({exc.strerror}); the log stops at its "
                                f"last complete segment: fel-mj recover {self.path}") from None
        raise exc

    def _close_quietly(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            f.close()  # flushes what is buffered; on a full disk that fails again: the fd is closed anyway
        except OSError:
            pass
