"""The MCAP log: what is written is what the reader returns; the file is finished, indexed, never overwritten."""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np

from fel_mj.record.checks import DEFAULT_VIEW_RATE_HZ
import pytest

from fel_mj.errors import ConfigError, LogFormatError
from fel_mj.record import schemas
from fel_mj.record.mcap_reader import read_run
from fel_mj.record.mcap_writer import TOPICS, McapRunWriter, decimation_indices, view_stride
from fel_mj.record.urdf import chain_from_mjcf

import _fake_run as fr

N_TRIALS, N_STEPS = 3, 1200
REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def segments():
    return fr.make_segments(N_TRIALS, N_STEPS, rng=0)


def write_log(folder, segments, name="run.mcap", fail_at=None, baselines=None, **kw):
    os.makedirs(folder, exist_ok=True)
    info = fr.make_info(str(folder))
    w = McapRunWriter(os.path.join(folder, name), **kw)
    if fail_at is None:
        fr.play([w], info, segments, baselines=baselines)
    else:
        with pytest.raises(RuntimeError):
            fr.play([w], info, segments, fail_at=fail_at, baselines=baselines)
    return os.path.join(folder, name), info


@pytest.fixture(scope="module")
def logged(tmp_path_factory, segments):
    folder = tmp_path_factory.mktemp("run")
    path, info = write_log(str(folder), segments, baselines=fr.make_baselines(N_STEPS))
    return path, info, read_run(path)


def test_segments_round_trip_exactly(logged, segments):
    _, _, log = logged
    assert [(s.index, s.phase) for s in log.segments] == [(s.index, s.phase) for s in segments]
    for seg, got in zip(segments, log.segments):
        for name in schemas.SEGMENT_ARRAYS:
            np.testing.assert_array_equal(got.arrays[name], getattr(seg, name), err_msg=name)
        if seg.metrics is None:
            assert got.metrics is None
        else:
            assert got.metrics == seg.metrics.as_dict()
    np.testing.assert_array_equal(log.signal("tau_fb"), np.concatenate([s.tau_fb for s in segments]))
    np.testing.assert_array_equal(log.signal("pen", phase="write"),
                                  np.concatenate([s.pen for s in segments if s.phase == "write"]))
    with pytest.raises(LogFormatError, match="no signal 'torque'"):
        log.signal("torque")


def test_metadata_config_and_attachments(logged, segments):
    _, info, log = logged
    m = log.meta
    assert (m["version"], m["git_commit"], m["seed"], m["task"], m["controller"]) == \
        ("0.1.0", "abc1234", 7, "digit-8", "mimo-fel")
    assert m["dt"] == info.dt and m["joint_names"] == ["shoulder", "elbow"]
    assert m["link_lengths"] == [0.25, 0.22]
    assert log.config == json.loads(json.dumps(dict(info.config)))
    with open(info.model_xml_path, "rb") as f:
        assert log.model_xml == f.read()
    params = log.params
    assert set(params) == {"theta", "bias"}
    for k, v in segments[-1].params.items():
        np.testing.assert_array_equal(params[k], v)
    trials = json.loads(log.attachments["trials.json"])
    assert [t["trial"] for t in trials] == list(range(1, N_TRIALS + 1))  # trials are numbered from 1
    assert log.run_end["status"] == "ok" and log.run_end["n_trials"] == str(N_TRIALS)
    assert "<robot" in log.robot_description and 'name="elbow"' in log.robot_description


def test_events(logged):
    _, _, log = logged
    # one run-start event, the loop's: the writer adds none of its own (its content is in log.meta)
    assert [e.message.split(":")[0] for e in log.events].count("run start") == 1
    assert log.events[0].message.startswith("run start: mimo-fel") and log.events[0].t == 0.0
    assert not any(e.message.startswith("run started") for e in log.events)
    assert log.meta["seed"] == 7 and log.meta["task"] == "digit-8" and log.meta["controller"] == "mimo-fel"
    done = [e for e in log.events if e.message.startswith("trial ")and " done:" in e.message]
    assert len(done) == N_TRIALS and all(e.level == "info" for e in done)
    assert "pen error rms" in done[0].message and "feedback share" in done[0].message
    # the fake run's first trial is all feedback: play() raised a warning event for it
    warn = [e for e in log.events if e.level == "warning"]
    assert len(warn) == 1 and "feedback still dominates" in warn[0].message
    assert [e.t for e in log.events] == sorted(e.t for e in log.events)


def test_per_step_topics_are_the_decimated_signals(logged, segments):
    _, info, log = logged
    stride = view_stride(info.dt, DEFAULT_VIEW_RATE_HZ)
    assert stride == round(1.0 / (DEFAULT_VIEW_RATE_HZ * info.dt)) and log.meta["view_stride"] == stride
    idx = [decimation_indices(s.n_steps, stride) for s in segments]
    cat = lambda name: np.concatenate([getattr(s, name)[i] for s, i in zip(segments, idx)])
    js = log.joint_states
    np.testing.assert_allclose(js.t, cat("t"), rtol=0, atol=1e-9)  # ns resolution
    np.testing.assert_array_equal(js.position, cat("q"))
    np.testing.assert_array_equal(js.velocity, cat("qd"))
    np.testing.assert_array_equal(js.effort, cat("tau"))
    it = log.internals
    np.testing.assert_array_equal(it["e"], cat("e"))
    np.testing.assert_array_equal(it["u_ff"], cat("tau_ff"))
    np.testing.assert_array_equal(it["u_fb"], cat("tau_fb"))
    np.testing.assert_array_equal(it["param_norm"], cat("param_norm"))
    np.testing.assert_array_equal(it["trial"], np.concatenate([np.full(i.size, s.index + 1) for s, i in zip(segments, idx)]))
    np.testing.assert_allclose(it["pen_error"], np.concatenate(
        [np.linalg.norm(s.pen[i] - s.pen_ref[i], axis=1) for s, i in zip(segments, idx)]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(it["phase"], np.concatenate(
        [np.full(i.size, schemas.PHASE_CODES[s.phase]) for s, i in zip(segments, idx)]))
    # per trial: trial 2 is the second (index 1)
    k1 = [n for n, s in enumerate(segments) if s.phase == "write" and s.index == 1][0]
    np.testing.assert_array_equal(log.internals_of(2)["u_fb"], segments[k1].tau_fb[idx[k1]])
    np.testing.assert_array_equal(log.trial(2).arrays["q"], segments[k1].q)
    assert log.trial(2).trial == 2 and log.trial(2).index == 1 and log.trials[0].trial == 1
    with pytest.raises(LogFormatError, match="no trial 9 .*numbered from 1"):
        log.trial(9)
    # /tf: the pen frame in the world equals forward kinematics of the logged angles
    chain = chain_from_mjcf(info.model_xml_path)
    assert set(log.tf) == {"upper_arm", "forearm", "pen"}
    t, xyz, quat = log.tf["forearm"]
    np.testing.assert_allclose(xyz, np.broadcast_to([0.25, 0, 0], xyz.shape), atol=1e-15)
    q = cat("q")
    # elbow rotation about +z: quaternion (cos(q2/2), 0, 0, sin(q2/2))
    np.testing.assert_allclose(quat[:, 0], np.cos(q[:, 1] / 2), atol=1e-15)
    np.testing.assert_allclose(quat[:, 3], np.sin(q[:, 1] / 2), atol=1e-15)
    pen = chain.world_positions(q, ["shoulder", "elbow"])["pen"]
    np.testing.assert_allclose(pen[:, :2], cat("pen"), atol=1e-12)  # the fake pen is exact 2-link FK
    # pen paths of each trial (float32 points)
    assert [k for k, _ in log.pen_traces] == list(range(1, N_TRIALS + 1))
    writes = [(s, i) for s, i in zip(segments, idx) if s.phase == "write"]
    for (k, pts), (s, i) in zip(log.pen_traces, writes):
        np.testing.assert_allclose(pts[:, :2], s.pen[i], atol=1e-6)


def test_every_step_at_view_rate_zero(tmp_path, segments):
    path, _ = write_log(str(tmp_path), segments[:2], view_rate_hz=0.0)
    log = read_run(path)
    np.testing.assert_array_equal(log.joint_states.position, np.concatenate([s.q for s in segments[:2]]))


def _jazzy():
    """rosbags' own ROS2_JAZZY typestore, with the interface package's .msg files registered from ros2/."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for name in ("Segment", "ControllerState"):
        text = (REPO / "ros2" / "fel_mj_msgs" / "msg" / f"{name}.msg").read_text()
        store.register(get_types_from_msg(text, f"fel_mj_msgs/msg/{name}"))
    return store


def test_fixed_layouts_match_rosbags_typestore_byte_for_byte():
    """The numpy per-step encoders (JointState, ControllerState, Clock) equal rosbags' serializer."""
    store = _jazzy()
    T = store.types
    rng = np.random.default_rng(3)
    lay = schemas.joint_state_layout(("shoulder", "elbow"))
    v = {"sec": rng.integers(0, 1000, 4), "nanosec": rng.integers(0, 10 ** 9, 4)}
    for k in ("position", "velocity", "effort"):
        for i in range(2):
            v[f"{k}_{i}"] = rng.standard_normal(4)
    rows = lay.encode(4, v)

    def stamp(r):
        return T["builtin_interfaces/msg/Time"](sec=int(v["sec"][r]), nanosec=int(v["nanosec"][r]))

    for r in range(4):
        msg = T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=stamp(r), frame_id=""), name=["shoulder", "elbow"],
            **{k: np.array([v[f"{k}_{i}"][r] for i in range(2)]) for k in ("position", "velocity", "effort")})
        assert rows[r].tobytes() == bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        back = store.deserialize_cdr(rows[r].tobytes(), "sensor_msgs/msg/JointState")
        assert list(back.position) == [v["position_0"][r], v["position_1"][r]]
    cs = schemas.controller_state_layout(2)
    vals = {"sec": v["sec"], "nanosec": v["nanosec"], "trial": 4, "phase": 2, "pen_error": 2.5e-4,
            "param_norm": rng.standard_normal(4), "e_0": 1e-3, "e_1": -2e-3, "u_ff_0": 0.1, "u_ff_1": 0.2,
            "u_fb_0": -0.3, "u_fb_1": 0.4}
    rows = cs.encode(4, vals)
    for r in range(4):
        msg = T["fel_mj_msgs/msg/ControllerState"](
            header=T["std_msgs/msg/Header"](stamp=stamp(r), frame_id=""), trial=4, phase=2,
            e=np.array([1e-3, -2e-3]), u_ff=np.array([0.1, 0.2]), u_fb=np.array([-0.3, 0.4]), pen_error=2.5e-4,
            param_norm=float(vals["param_norm"][r]))
        assert rows[r].tobytes() == bytes(store.serialize_cdr(msg, "fel_mj_msgs/msg/ControllerState"))
    back = cs.decode(rows)
    assert back["trial"].tolist() == [4] * 4 and back["phase"].tolist() == [2] * 4
    clock = schemas.clock_layout().encode(4, {"sec": v["sec"], "nanosec": v["nanosec"]})
    for r in range(4):
        assert clock[r].tobytes() == bytes(store.serialize_cdr(T["rosgraph_msgs/msg/Clock"](clock=stamp(r)),
                                                                "rosgraph_msgs/msg/Clock"))


def test_record_blocks_equal_per_message_writing(tmp_path, segments, monkeypatch):
    """The fast path (record blocks, the chunk at ZSTD_LEVEL) and the library's add_message and chunks give
    the same records: every message, every chunk's uncompressed bytes, the indexes and the statistics."""
    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from fel_mj.record import mcap_writer

    a, _ = write_log(str(tmp_path / "a"), segments[:2])
    make = mcap_writer._batch_writer_class()

    def slow(stream, chunk_size):
        w = make(stream, chunk_size)
        w.fast = False
        return w

    monkeypatch.setattr(mcap_writer, "_batch_writer_class", lambda: slow)
    b, _ = write_log(str(tmp_path / "b"), segments[:2])

    def dump(path):
        import zstandard

        with open(path, "rb") as f:
            r = make_reader(f, validate_crcs=True)
            per_topic = {}
            for topic in mcap_writer.PER_STEP_TOPICS + ("/fel/segment",):  # through the message indexes
                per_topic[topic] = [(m.log_time, m.sequence, bytes(m.data)) for _, _, m in r.iter_messages(topics=[topic])]
            s = r.get_summary()
            chunks = [(ci.message_start_time, ci.message_end_time, ci.uncompressed_size, sorted(ci.message_index_offsets))
                      for ci in s.chunk_indexes]
        with open(path, "rb") as f:
            raw = [zstandard.decompress(c.data, max_output_size=c.uncompressed_size) if c.compression else c.data
                   for c in StreamReader(f, emit_chunks=True).records if isinstance(c, Chunk)]
        return per_topic, s.statistics.message_count, dict(s.statistics.channel_message_counts), chunks, raw

    da, db = dump(a), dump(b)
    assert da[0] == db[0] and da[1:3] == db[1:3] and da[3] == db[3]
    assert da[4] == db[4]  # the uncompressed records of every chunk, byte for byte


def test_file_is_chunked_compressed_indexed_and_flushed_per_segment(logged):
    from mcap.reader import make_reader

    path, _, log = logged
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s.statistics.message_count == sum(log.message_counts.values())
    # ZSTD, but the chunks of one full-rate segment message each (doubles: 4 % smaller under ZSTD), stored
    ids = {c.id: c.topic for c in s.channels.values()}
    for ci in s.chunk_indexes:
        alone = {ids[c] for c in ci.message_index_offsets} in ({"/fel/segment"}, {"/fel/baselines"})
        assert ci.compression == ("" if alone else "zstd"), ci
    # a chunk is closed once it passes CHUNK_SIZE, so it holds at most CHUNK_SIZE plus the one
    # message that pushed it over (a full-rate /fel/segment message is larger than a chunk)
    from mcap.reader import make_reader as _mr
    from fel_mj.record.mcap_writer import CHUNK_SIZE
    with open(path, "rb") as f:
        biggest = max(len(m.data) for _, _, m in _mr(f).iter_messages())
    assert all(ci.uncompressed_size <= CHUNK_SIZE + biggest + 1024 for ci in s.chunk_indexes)
    # a chunk ends with every segment: after a /fel/segment message its chunk holds no per-step message
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    ids = {c.topic: c.id for c in s.channels.values()}
    n_seg = 0
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                seen = False
                for r in breakup_chunk(rec):
                    if isinstance(r, Message):
                        if r.channel_id == ids["/fel/segment"]:
                            assert not seen
                            seen, n_seg = True, n_seg + 1
                        elif seen:
                            assert r.channel_id not in (ids["/joint_states"], ids["/tf"], ids["/fel/internals"])
    assert n_seg == len(log.segments)
    assert s.statistics.metadata_count == 4 and s.statistics.attachment_count == 3  # fel_mj, config, rosbag2, run_end


def test_never_overwrites(tmp_path, segments):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    w = McapRunWriter(path)
    with pytest.raises(ConfigError, match="already exists; a run never overwrites a log"):
        w.on_run_start(fr.make_info(str(tmp_path)))
    assert path.read_bytes() == b"precious"


def test_exception_finishes_the_file_with_an_error_event(tmp_path, segments):
    path, _ = write_log(str(tmp_path), segments, fail_at=3)
    log = read_run(path)  # seekable reader: footer and summary present
    assert len(log.segments) == 3
    assert log.run_end["status"] == "error" and "simulated failure" in log.run_end["error"]
    assert log.events[-1].level == "error"
    assert log.events[-1].message == "run failed: RuntimeError: simulated failure"
    assert set(log.params) == {"theta", "bias"}  # the last segment's parameters


def test_same_input_same_bytes(tmp_path, segments):
    # the same run folder name (it names the run's Rerun recording), under two parents
    a, _ = write_log(str(tmp_path / "a" / "run"), segments)
    b, _ = write_log(str(tmp_path / "b" / "run"), segments)
    # the MJCF attachment name and model path are identical; no wall clock goes into the file
    assert open(a, "rb").read() == open(b, "rb").read()


@pytest.mark.parametrize("rate", [-1, float("nan"), float("inf"), "fast"])
def test_bad_view_rate(rate):
    with pytest.raises(ConfigError, match="view_rate_hz must be a rate >= 0 Hz"):
        McapRunWriter("x.mcap", view_rate_hz=rate)


def test_reader_rejects_bad_files(tmp_path, logged):
    from mcap.writer import Writer

    with pytest.raises(LogFormatError, match="no such file"):
        read_run(tmp_path / "missing.mcap")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(LogFormatError, match="is not an MCAP file"):
        read_run(tmp_path / "notes.txt")
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, 0, b"{}", 0)
        w.finish()
    with pytest.raises(LogFormatError, match="not a fel_mj run log"):
        read_run(foreign)
    path = logged[0]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(open(path, "rb").read()[: os.path.getsize(path) // 2])
    with pytest.raises(LogFormatError, match=r"truncated .* fel-mj recover"):
        read_run(cut)
    with pytest.raises(LogFormatError, match="is not a file"):
        read_run(tmp_path)


def test_a_real_run_through_the_arm_loop(tmp_path):
    """The arm's loop and the writer together: the log's trials are the run's trials."""
    api = pytest.importorskip("fel_mj.arm.api")
    import argparse

    from fel_mj.record import cli

    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    args = p.parse_args([])
    cfg = api.RunConfig(trials=2, out_dir=str(tmp_path), baselines=False, controller="mimo-fel", seed=3)
    res = api.write_character("8", config=cfg, listeners=lambda d: cli.make_listeners(args, d))[0]
    log = read_run(os.path.join(res.run_dir, "run.mcap"))
    assert [s.phase for s in log.segments] == ["write", "return", "write"]
    assert [t.metrics for t in log.trials] == [m.as_dict() for m in res.summary.trials]
    assert log.meta["seed"] == 3 and log.meta["controller"] == res.controller
    assert log.run_end["status"] == "ok"
    np.testing.assert_array_equal(log.params[sorted(log.params)[0]], res.summary.params[sorted(log.params)[0]])
    t = log.signal("t")
    assert np.all(np.diff(t) > 0)  # simulation time runs on over the segments


def _logged_arrays(log):
    out = {f"seg{k}.{name}": a for k, s in enumerate(log.segments) for name, a in s.arrays.items()}
    js = log.joint_states
    out.update({"js.t": js.t, "js.position": js.position, "js.velocity": js.velocity, "js.effort": js.effort})
    out.update({f"params.{k}": v for k, v in log.params.items()})
    return out


def test_two_real_runs_with_the_same_seed_log_the_same_arrays(tmp_path):
    """write_character twice, same seed and sensor noise: every logged array is identical; another seed is not."""
    a = read_run(fr.real_run(tmp_path / "a", seed=11, noise_std=2e-4))
    b = read_run(fr.real_run(tmp_path / "b", seed=11, noise_std=2e-4))
    c = read_run(fr.real_run(tmp_path / "c", seed=12, noise_std=2e-4))
    xa, xb, xc = _logged_arrays(a), _logged_arrays(b), _logged_arrays(c)
    assert xa.keys() == xb.keys() and len(a.segments) == 3
    for key in xa:
        np.testing.assert_array_equal(xa[key], xb[key], err_msg=key)
    assert [(e.t, e.level, e.message) for e in a.events] == [(e.t, e.level, e.message) for e in b.events]
    assert [s.metrics for s in a.segments] == [s.metrics for s in b.segments]
    same = lambda m: {k: v for k, v in m.items() if k != "rerun_recording_id"}  # noqa: E731  (names the run folder)
    assert same(a.meta) == same(b.meta) and a.meta["seed"] == 11
    # the noise is really drawn from the seed: another seed changes the measured angles
    assert not np.array_equal(xa["seg0.q"], xc["seg0.q"]) and not np.array_equal(xa["seg0.tau_fb"], xc["seg0.tau_fb"])
    # and the loop's own events: one run start, one trial-end line per trial
    msgs = [e.message for e in a.events]
    assert sum(m.startswith("run start") for m in msgs) == 1 and sum(" done:" in m for m in msgs) == 2


def test_logging_on_and_off_give_the_same_trajectories(tmp_path):
    """The same seeded run with no recorder, the writer thread and the writer in the loop's thread:
    every array of every segment is the same, bit for bit, and the log holds exactly those arrays."""
    from fel_mj.arm import write_character
    from fel_mj.arm.api import RunConfig

    class Keep:
        def __init__(self):
            self.segs = []

        def on_run_start(self, info):
            pass

        def on_segment(self, seg):
            self.segs.append({name: np.array(getattr(seg, name)) for name in schemas.SEGMENT_ARRAYS})

        def on_event(self, t, level, message):
            pass

        def on_run_end(self, summary, error):
            pass

    runs, logs = {}, {}
    for mode in ("off", "thread", "inline"):
        keep = Keep()

        def lis(d, mode=mode, keep=keep):
            if mode == "off":
                return [keep]
            return [McapRunWriter(d / "run.mcap", threaded=mode == "thread"), keep]

        cfg = RunConfig(trials=2, out_dir=str(tmp_path / mode), baselines=False, seed=5, noise_std=1e-4,
                        controller="mimo-fel")
        res = write_character("8", config=cfg, listeners=lis)[0]
        runs[mode] = keep.segs
        if mode != "off":
            logs[mode] = read_run(res.run_dir / "run.mcap")
    assert len(runs["off"]) == 3  # two trials and the return between them
    for mode in ("thread", "inline"):
        assert len(runs[mode]) == len(runs["off"])
        for k, (a, b) in enumerate(zip(runs["off"], runs[mode])):
            for name in schemas.SEGMENT_ARRAYS:
                np.testing.assert_array_equal(a[name], b[name], err_msg=f"{mode} segment {k} {name}")
        logged = logs[mode].segments
        assert len(logged) == len(runs["off"])
        for k, (a, seg) in enumerate(zip(runs["off"], logged)):
            for name in schemas.SEGMENT_ARRAYS:
                np.testing.assert_array_equal(np.asarray(seg.arrays[name]).reshape(a[name].shape), a[name],
                                              err_msg=f"{mode} log segment {k} {name}")


def test_no_seed_is_absent_not_empty(tmp_path, segments):
    """A run without a seed: no "seed" (nor empty git commit) in the fel_mj record; read_run gives None."""
    from mcap.reader import make_reader

    info = fr.make_info(str(tmp_path), seed=None)
    info = type(info)(**{**info.__dict__, "git_commit": None})
    fr.play([McapRunWriter(tmp_path / "run.mcap")], info, segments[:2])
    with open(tmp_path / "run.mcap", "rb") as f:
        raw = next(m.metadata for m in make_reader(f).iter_metadata() if m.name == "fel_mj")
    assert "seed" not in raw and "git_commit" not in raw and "" not in raw.values()
    log = read_run(tmp_path / "run.mcap")
    assert log.meta["seed"] is None and log.meta["git_commit"] is None


def test_tf_layout_matches_rosbags_typestore_byte_for_byte():
    store = _jazzy()
    T = store.types
    rng = np.random.default_rng(5)
    frames = (("world", "upper_arm"), ("upper_arm", "forearm"), ("forearm", "pen"))
    lay = schemas.tf_layout(frames)
    v = {"sec": np.array([3, 4]), "nanosec": np.array([5, 999_999_999])}
    for k in range(3):
        for c in ("tx", "ty", "tz", "qx", "qy", "qz", "qw"):
            v[f"{c}_{k}"] = rng.standard_normal(2)
    rows = lay.encode(2, v)
    for r in range(2):
        msg = T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(v["sec"][r]),
                                                                                    nanosec=int(v["nanosec"][r])),
                                            frame_id=p), child_frame_id=c,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](**{a: float(v[f"t{a}_{k}"][r]) for a in "xyz"}),
                rotation=T["geometry_msgs/msg/Quaternion"](**{a: float(v[f"q{a}_{k}"][r]) for a in "xyzw"})))
            for k, (p, c) in enumerate(frames)])
        assert rows[r].tobytes() == bytes(store.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
    back = lay.decode(rows)
    np.testing.assert_array_equal(back["nanosec"], v["nanosec"])
    np.testing.assert_array_equal(back["qw_2"], v["qw_2"])


# --- ROS 2 conformance (issue 10 item 2, issue 16 item 1) ----------------------------------------

#: REP-2016 type hashes as ROS 2 Jazzy reports them (``ros2 topic info --verbose``, "Topic type hash").
JAZZY_HASHES = {
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "sensor_msgs/msg/PointCloud2": "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


def test_the_log_is_a_ros2_bag_with_qos_hashes_and_latched_static_frames(logged):
    """Profile ros2; every channel ROS 2 with rosbag2's offered_qos_profiles and topic_type_hash; a rosbag2
    metadata record; fixed frames once on /tf_static."""
    from mcap.reader import make_reader
    from rosbags.rosbag2.metadata import parse_qos

    path, info, log = logged
    with open(path, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        static = [m for _, c, m in r.iter_messages(topics=["/tf_static"])]
        rosbag2 = [m.metadata for m in r.iter_metadata() if m.name == "rosbag2"]
    assert rosbag2 == [{"ROS_DISTRO": "jazzy"}]
    assert {c.topic for c in s.channels.values()} == set(TOPICS) | {"/pen/baseline/pd", "/pen/baseline/oracle"}
    assert all(t.startswith("/") for t in TOPICS)
    jazzy = _jazzy()
    for c in s.channels.values():
        schema = s.schemas[c.schema_id]
        assert c.message_encoding == "cdr" and schema.encoding == "ros2msg", c.topic
        (qos,) = parse_qos(c.metadata["offered_qos_profiles"])
        assert qos.history.name == "KEEP_LAST"
        assert qos.reliability.name == ("BEST_EFFORT" if c.topic == "/clock" else "RELIABLE"), c.topic
        latched = c.topic in ("/tf_static", "/robot_description", "/rosout", "/fel/baselines")
        assert qos.durability.name == ("TRANSIENT_LOCAL" if latched else "VOLATILE"), c.topic
        # the REP-2016 hash where Jazzy and later expect it, equal to rosbags' own Jazzy typestore's
        assert c.metadata["topic_type_hash"] == jazzy.hash_rihs01(schema.name), c.topic
        assert c.metadata["topic_type_hash"] == JAZZY_HASHES.get(schema.name, c.metadata["topic_type_hash"])
    assert len(static) == 1 and static[0].log_time == 0
    # the pen's fixed frame is on /tf_static only, the moving ones on /tf only
    assert log.meta["tf_frames"] == [["world", "upper_arm"], ["upper_arm", "forearm"]]
    assert log.meta["tf_static_frames"] == [["forearm", "pen"]]
    t, xyz, quat = log.tf["pen"]
    chain = chain_from_mjcf(info.model_xml_path)
    pen_joint = next(j for j in chain.joints if j.child == "pen")
    assert t.tolist() == [0.0]
    np.testing.assert_array_equal(xyz[0], pen_joint.origin_xyz)
    np.testing.assert_array_equal(quat[0], pen_joint.origin_quat)


def test_the_shipped_msg_files_equal_the_schemas_in_the_bag(logged):
    """ros2/fel_mj_msgs/msg/*.msg, byte for byte, lead the bag's schema of each type (rosbag2's layout:
    the definition, then each dependency as '====... MSG: pkg/Type'); the package builds both."""
    from mcap.reader import make_reader

    with open(logged[0], "rb") as f:
        found = {sc.name: sc.data.decode() for sc in make_reader(f).get_summary().schemas.values()}
    pkg = REPO / "ros2" / "fel_mj_msgs"
    msgs = sorted(p.stem for p in (pkg / "msg").glob("*.msg"))
    assert msgs == ["ControllerState", "LtiSample", "Segment"]
    sep = "=" * 80 + "\n"
    for name in ("ControllerState", "Segment"):  # LtiSample is reproduce.mcap's (tests/test_record_lti.py)
        text = (pkg / "msg" / f"{name}.msg").read_text()
        schema = found[f"fel_mj_msgs/msg/{name}"]
        head, *deps = schema.split(sep)
        assert head == text
        assert [d.split("\n", 1)[0] for d in deps] == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    cmake = (pkg / "CMakeLists.txt").read_text()
    assert all(f'"msg/{name}.msg"' in cmake for name in msgs) and "rosidl_generate_interfaces" in cmake
    xml = (pkg / "package.xml").read_text()
    assert "<name>fel_mj_msgs</name>" in xml and "rosidl_interface_packages" in xml and "<depend>std_msgs</depend>" in xml
    # every standard type in the bag is field for field the one ROS 2 Jazzy ships (its constants are
    # written as .msg files spell them, e.g. "byte DEBUG=10", which rosbags' IDL-made store calls uint8)
    jazzy = _jazzy()
    from rosbags.typesys import get_types_from_msg

    for typ, text in found.items():
        mine = get_types_from_msg(text, typ)[typ]
        assert mine[1] == jazzy.fielddefs[typ][1], typ
        assert [(n, v) for n, _t, v in mine[0]] == [(n, v) for n, _t, v in jazzy.fielddefs[typ][0]], typ


def test_rosbags_anyreader_reads_the_log_and_its_clock(logged, segments):
    """rosbags (no ROS install) opens the file: /joint_states equal to what was logged, /clock monotonic,
    every message stamped at its bag time and within the clock's range."""
    from pathlib import Path

    rosbags = pytest.importorskip("rosbags.highlevel")
    from rosbags.typesys import Stores, get_typestore

    path, info, _log = logged
    stride = view_stride(info.dt, DEFAULT_VIEW_RATE_HZ)
    idx = [decimation_indices(s.n_steps, stride) for s in segments]
    want_q = np.concatenate([s.q[i] for s, i in zip(segments, idx)])
    want_t = np.concatenate([s.t[i] for s, i in zip(segments, idx)])
    stamped = {}
    with rosbags.AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        assert {c.topic: c.msgtype for c in r.connections if "/baseline/" not in c.topic} == TOPICS
        by_topic = {}
        for con, ts, raw in r.messages():
            m = r.deserialize(raw, con.msgtype)
            by_topic.setdefault(con.topic, []).append((ts, m))
    got = [m for _, m in by_topic["/joint_states"]]
    assert all(list(m.name) == ["shoulder", "elbow"] for m in got)
    np.testing.assert_array_equal(np.array([m.position for m in got]), want_q)
    np.testing.assert_allclose([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got], want_t,
                               rtol=0, atol=1e-9)
    clock = np.array([m.clock.sec * 10 ** 9 + m.clock.nanosec for _, m in by_topic["/clock"]], dtype=np.int64)
    assert np.all(np.diff(clock) > 0)
    assert [ts for ts, _ in by_topic["/clock"]] == clock.tolist()
    np.testing.assert_allclose(clock * 1e-9, want_t, rtol=0, atol=1e-9)
    for topic, items in by_topic.items():
        for ts, m in items:
            header = getattr(m, "header", None)
            st = header.stamp if header is not None else getattr(m, "stamp", None)
            if st is None and hasattr(m, "transforms"):
                st = m.transforms[0].header.stamp
            if st is None:
                continue  # std_msgs/String
            stamped.setdefault(topic, []).append(ts)
            assert st.sec * 10 ** 9 + st.nanosec == ts, topic  # the header stamp is the bag time
            assert clock[0] <= ts <= clock[-1], topic
    assert set(stamped) >= {"/joint_states", "/tf", "/fel/internals", "/fel/segment", "/rosout", "/pen/trace"}
    assert [(t.header.frame_id, t.child_frame_id) for t in by_topic["/tf_static"][0][1].transforms] == \
        [("forearm", "pen")]
    # the project's own message types are self-describing: rosbags decodes them from the schema text
    seg0 = by_topic["/fel/segment"][0][1]
    np.testing.assert_array_equal(np.asarray(seg0.tau_fb).reshape(-1, 2), segments[0].tau_fb)
    assert list(seg0.metric_names) == list(segments[0].metrics.as_dict())
    assert (seg0.trial, seg0.phase, seg0.controller, list(seg0.joint_names)) == (1, 1, "mimo-fel", ["shoulder", "elbow"])
    assert [m.controller for _, m in by_topic["/fel/baselines"]] == ["pd", "oracle"]


def test_the_baselines_are_in_the_log(logged):
    """on_baseline: the PD and oracle trials on /fel/baselines (every signal) and their pen paths."""
    _, _, log = logged
    want = fr.make_baselines(N_STEPS)
    assert sorted(log.baselines) == ["oracle", "pd"]
    for kind, seg in want.items():
        got = log.baselines[kind]
        assert (got.trial, got.phase, got.controller) == (1, "write", kind)
        assert got.metrics == seg.metrics.as_dict()
        for name in schemas.SEGMENT_ARRAYS:
            np.testing.assert_array_equal(got.arrays[name], getattr(seg, name), err_msg=name)
    assert log.message_counts["/pen/baseline/pd"] == 1 and log.message_counts["/fel/baselines"] == 2


def test_wall_clock_stamps(tmp_path, segments):
    """stamps="wall": every stamp is the wall-clock start plus the simulation time; read_run gives the
    simulation time back, and the bag's times are dates of today."""
    import time as _time

    from mcap.reader import make_reader

    before = _time.time_ns()
    path, _ = write_log(str(tmp_path), segments[:2], stamps="wall")
    after = _time.time_ns()
    log = read_run(path)
    origin = log.meta["stamp_origin_ns"]
    assert before <= origin <= after and log.meta["stamps"] == "wall"
    sim, _ = write_log(str(tmp_path / "sim"), segments[:2])
    ref = read_run(sim)
    np.testing.assert_allclose(log.clock, ref.clock, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.joint_states.t, ref.joint_states.t, rtol=0, atol=1e-6)
    assert [e.t for e in log.events] == pytest.approx([e.t for e in ref.events], abs=1e-6)
    with open(path, "rb") as f:
        r = make_reader(f)
        js = [m for _, _, m in r.iter_messages(topics=["/joint_states"])]
    assert js[0].log_time == origin and js[-1].log_time > origin
    lay = schemas.joint_state_layout(("shoulder", "elbow"))
    v = lay.decode(np.frombuffer(bytes(js[1].data), np.uint8).reshape(1, -1))
    assert int(v["sec"][0]) * 10 ** 9 + int(v["nanosec"][0]) == js[1].log_time
    with pytest.raises(ConfigError, match="stamps must be one of sim, wall"):
        McapRunWriter(tmp_path / "x.mcap", stamps="gps")


def test_once_per_segment_messages_match_rosbags_typestore_byte_for_byte():
    """Segment, PointCloud2, Log, String and the static TFMessage come from rosbags' serializer; they
    equal rosbags' own ROS2_JAZZY typestore's bytes, and decode back."""
    store = _jazzy()
    T = store.types
    rng = np.random.default_rng(8)
    arrays = {n: rng.standard_normal(7) if n in ("t", "param_norm") else rng.standard_normal((7, 2))
              for n in schemas.SEGMENT_ARRAYS}
    metrics = {"pen_error_rms_mm": 1.25, "feedback_share": 0.5}

    def header(t_ns, frame):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10 ** 9,
                                                                              nanosec=t_ns % 10 ** 9), frame_id=frame)

    ref = store.serialize_cdr(T["fel_mj_msgs/msg/Segment"](
        header=header(3_000_000_007, "world"), controller="mimo-fel", trial=3, phase=1, n_steps=7,
        joint_names=["shoulder", "elbow"], metric_names=list(metrics), metric_values=np.array(list(metrics.values())),
        **{n: a.reshape(-1) for n, a in arrays.items()}), "fel_mj_msgs/msg/Segment")
    mine = schemas.segment_bytes(t_ns=3_000_000_007, frame_id="world", controller="mimo-fel", trial=3, phase="write",
                                 joint_names=("shoulder", "elbow"), arrays=arrays, metrics=metrics)
    assert mine == bytes(ref)
    back, m = schemas.decode_segment(schemas.deserialize(mine, schemas.SEGMENT))
    assert m == metrics
    for n, a in arrays.items():
        np.testing.assert_array_equal(back[n], a)
    xyz = rng.standard_normal((5, 3))
    ref = store.serialize_cdr(T["sensor_msgs/msg/PointCloud2"](
        header=header(2_000_000_005, "world"), height=1, width=5,
        fields=[T["sensor_msgs/msg/PointField"](name=c, offset=4 * k, datatype=7, count=1) for k, c in enumerate("xyz")],
        is_bigendian=False, point_step=12, row_step=60, data=np.frombuffer(xyz.astype("<f4").tobytes(), np.uint8),
        is_dense=True), "sensor_msgs/msg/PointCloud2")
    assert schemas.pointcloud2_bytes(2_000_000_005, "world", xyz) == bytes(ref)
    np.testing.assert_array_equal(schemas.decode_pointcloud2(bytes(ref)), xyz.astype("<f4").astype(float))
    ref = store.serialize_cdr(T["rcl_interfaces/msg/Log"](
        stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=7), level=30, name="fel_mj", msg="trial 2: careful",
        file="", function="", line=0), "rcl_interfaces/msg/Log")
    assert schemas.ros_log_bytes(1_000_000_007, "warning", "trial 2: careful") == bytes(ref)
    assert schemas.string_bytes("<robot/>") == bytes(store.serialize_cdr(T["std_msgs/msg/String"](data="<robot/>"),
                                                                        "std_msgs/msg/String"))
    ref = store.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=header(0, "forearm"), child_frame_id="pen", transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.22, y=0.0, z=-0.032),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))]), "tf2_msgs/msg/TFMessage")
    assert schemas.tf_static_bytes(0, [("forearm", "pen", (0.22, 0.0, -0.032), (1.0, 0.0, 0.0, 0.0))]) == bytes(ref)


# --- the writer thread, the mcap internals it reads, a full disk (issue 8 item 4) -----------------

def test_the_fast_path_reads_internals_of_the_verified_mcap_release_only():
    """The record blocks and the chunk compression read private Writer fields of one mcap release; this
    fails when the installed one differs.

    After an mcap upgrade: check that test_record_blocks_equal_per_message_writing passes with the new
    release, then move FAST_PATH_MCAP_VERSION (until then the writer uses add_message: slower, correct).
    """
    from importlib.metadata import version
    import io as _io

    from mcap.writer import Writer

    from fel_mj.record import mcap_writer

    assert version("mcap") == mcap_writer.FAST_PATH_MCAP_VERSION
    w = mcap_writer._batch_writer_class()(_io.BytesIO(), 1024)
    w.start(profile="ros2")
    priv = w._private()
    assert priv is not None, "the private fields the record blocks read are gone"
    cb, stats, chunk_size = priv
    for name in ("record_writer", "num_messages", "message_start_time", "message_end_time", "message_indices",
                 "count", "end", "reset"):
        assert hasattr(cb, name), name
    assert chunk_size == 1024 and hasattr(stats, "channel_message_counts") and hasattr(stats, "chunk_count")
    for name in ("_Writer__record_builder", "_Writer__stream", "_Writer__flush", "_Writer__index_types",
                 "_Writer__chunk_indices", "_Writer__statistics"):
        assert hasattr(w, name), name
    # the library's own finalization is the one overridden (it is called by its name from the Writer)
    assert "_Writer__finalize_chunk" in vars(Writer) and isinstance(w, Writer)


def test_threaded_and_in_thread_writing_give_the_same_bytes(tmp_path, segments):
    a, _ = write_log(str(tmp_path / "a" / "run"), segments)
    b, _ = write_log(str(tmp_path / "b" / "run"), segments, threaded=False)
    assert open(a, "rb").read() == open(b, "rb").read()


def test_the_writer_thread_copies_the_segment(tmp_path, segments):
    """A loop that reuses its arrays for the next segment does not change what was logged."""
    import dataclasses

    info = fr.make_info(str(tmp_path))
    w = McapRunWriter(tmp_path / "run.mcap")
    w.on_run_start(info)
    seg = dataclasses.replace(segments[0], q=segments[0].q.copy())
    w.on_segment(seg)
    seg.q[:] = 99.0  # the loop overwrites its buffer at once
    w.on_run_end(None, None)
    np.testing.assert_array_equal(read_run(tmp_path / "run.mcap").segments[0].arrays["q"], segments[0].q)


_DISK_FULL_CHILD = r"""
import os, resource, signal, sys
sys.path.insert(0, {tests!r})
import _fake_run as fr
from fel_mj.errors import DiskFullError
from fel_mj.record.mcap_writer import McapRunWriter

run_dir = {run_dir!r}
info = fr.make_info(run_dir)
segs = fr.make_segments(6, 1500, rng=0)
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # past the limit, write() fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
w = McapRunWriter(os.path.join(run_dir, "run.mcap"))
w.on_run_start(info)
n = 0
try:
    for seg in segs:
        w.on_segment(seg)
        w.sync()
        n += 1
    print("NO ERROR")
except DiskFullError as exc:
    w.on_run_end(None, exc)  # as the loop does: no second error
    print("DISK FULL after", n, "segments:", exc)
    sys.exit(3)
"""


def test_a_full_disk_stops_the_log_cleanly_with_one_error(tmp_path):
    """A file-size limit (EFBIG, like ENOSPC): one DiskFullError line, no chained traceback, recoverable."""
    import subprocess
    import sys

    from fel_mj.record.recover import recover

    here = os.path.dirname(os.path.abspath(__file__))
    limit = 1_200_000  # about two segments of 1.5 s
    code = _DISK_FULL_CHILD.format(tests=here, run_dir=str(tmp_path), limit=limit)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=os.path.dirname(here), timeout=120)
    assert r.returncode == 3, (r.stdout, r.stderr)
    assert "DISK FULL after" in r.stdout and "the disk is full while writing" in r.stdout
    assert "fel-mj recover" in r.stdout
    assert "Traceback" not in r.stderr and r.stderr.strip() == "", r.stderr
    n_ok = int(r.stdout.split("after")[1].split()[0])
    assert 1 <= n_ok < 12
    path = tmp_path / "run.mcap"
    assert os.path.getsize(path) <= limit
    with pytest.raises(LogFormatError):
        read_run(path)  # no footer: the file stopped where the disk filled
    rep = recover(path)
    log = read_run(rep.output)
    # every segment written before the disk filled is there, exactly
    expected = fr.make_segments(6, 1500, rng=0)
    assert len(log.segments) >= n_ok
    for seg, got in zip(expected, log.segments):
        np.testing.assert_array_equal(got.arrays["q"], seg.q)


def test_the_disk_full_error_is_raised_once_and_then_the_writer_is_quiet(tmp_path, segments):
    """A fake file that fails with ENOSPC on the second segment: one DiskFullError, then silence."""
    import errno

    from fel_mj.errors import DiskFullError

    info = fr.make_info(str(tmp_path))
    w = McapRunWriter(tmp_path / "run.mcap", threaded=False)
    w.on_run_start(info)
    w.on_segment(segments[0])
    real_write = w._file.write

    def full(b):
        raise OSError(errno.ENOSPC, "No space left on device")

    w._file.write = full  # the test's fake disk: the writer's own file object, filled
    with pytest.raises(DiskFullError, match="the disk is full") as ei:
        w.on_segment(segments[1])
    assert ei.value.__cause__ is None and ei.value.__suppress_context__
    w.on_event(1.0, "info", "after")  # quiet: raised once already
    w.on_segment(segments[2])
    w._file.write = real_write
    w.on_run_end(None, ei.value)  # the run's own error is the disk: nothing more is raised


def test_a_format_1_log_still_reads():
    """tests/data/format1_run.mcap: written by main's writer at 17f58e7 (protobuf messages, /events,
    robot_description, the pen frame on /tf) from fr.make_segments(2, 60, rng=0)."""
    here = os.path.dirname(os.path.abspath(__file__))
    log = read_run(os.path.join(here, "data", "format1_run.mcap"))
    segs = fr.make_segments(2, 60, rng=0)
    assert log.meta["log_format"] == "fel_mj-mcap/1"
    assert [(s.index, s.phase) for s in log.segments] == [(s.index, s.phase) for s in segs]
    for seg, got in zip(segs, log.segments):
        np.testing.assert_array_equal(got.arrays["tau_fb"], seg.tau_fb)
    assert log.trials[0].metrics == segs[0].metrics.as_dict()
    assert log.events[0].message.startswith("run start") and log.events[-1].message.startswith("trial 1 done")
    assert set(log.tf) == {"upper_arm", "forearm", "pen"} and "<robot" in log.robot_description
    assert [k for k, _ in log.pen_traces] == [1, 2] and log.internals["u_ff"].shape[1] == 2
    assert log.internals["trial"][0] == 1  # format 1 counted trials from 0 in its messages


def test_a_format_2_log_still_reads():
    """tests/data/format2_run.mcap: written by main's writer at 8c4c8af (fel_mj/msg types, trials from 0 in
    the messages, no /clock) from fr.make_segments(2, 60, rng=0)."""
    here = os.path.dirname(os.path.abspath(__file__))
    log = read_run(os.path.join(here, "data", "format2_run.mcap"))
    segs = fr.make_segments(2, 60, rng=0)
    assert log.meta["log_format"] == "fel_mj-mcap/2"
    assert [(s.trial, s.phase) for s in log.segments] == [(s.index + 1, s.phase) for s in segs]
    for seg, got in zip(segs, log.segments):
        np.testing.assert_array_equal(got.arrays["tau_fb"], seg.tau_fb)
    assert log.trials[0].metrics == segs[0].metrics.as_dict()
    assert log.internals["trial"][0] == 1 and log.internals["u_fb"].shape == (len(log.internals["t"]), 2)
    assert [k for k, _ in log.pen_traces] == [1, 2] and log.clock.size == 0 and log.baselines == {}
    assert set(log.tf) == {"upper_arm", "forearm", "pen"} and "<robot" in log.robot_description


def test_foxglove_s_ros2_decoder_reads_every_message(logged):
    """mcap_ros2 (the decoder of Foxglove's Python stack) decodes every message of the log from its schemas."""
    decoder = pytest.importorskip("mcap_ros2.decoder")
    from mcap.reader import make_reader

    with open(logged[0], "rb") as f:
        seen = {}
        for _schema, channel, _message, msg in make_reader(f, decoder_factories=[decoder.DecoderFactory()]) \
                .iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/fel/segment" and seen[channel.topic] == 1:
                assert msg.trial == 1 and len(msg.q) == 2 * msg.n_steps and msg.phase == 1
    assert set(seen) == set(logged[2].message_counts)
    assert seen == logged[2].message_counts
