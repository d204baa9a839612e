"""fel_mj.record.lti_log: the reproductions' MCAP log (issue 4), read back with mcap's own reader."""

import dataclasses
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

DecoderFactory = pytest.importorskip("mcap_ros2.decoder", reason="mcap-ros2-support (the test extra)").DecoderFactory

from fel_mj.errors import ConfigError
from fel_mj.lti import experiments
from fel_mj.lti.anti_fluctuator import AfResult
from fel_mj.lti.experiments._result import ClaimRow, ExperimentResult
from fel_mj.lti.simulate import FelResult
from fel_mj.record import lti_log
from fel_mj.record.lti_log import LtiLogWriter, find_runs, write_reproductions

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "reproduce.py"
RERUN = shutil.which("rerun") or (str(Path(sys.executable).with_name("rerun"))
                                  if Path(sys.executable).with_name("rerun").exists() else None)
CHEAP = ("wongsura_fig5", "wongsura_fig8")  # 002's runs: 201 samples each, a few ms to compute


@pytest.fixture(scope="module")
def cheap(tmp_path_factory):
    """The two cheap reproductions, run once, with their figures."""
    d = tmp_path_factory.mktemp("figs")
    out = {}
    for name in CHEAP:
        res = experiments.run(name)
        res.plot(d / f"{name}.png")
        out[name] = (res, d / f"{name}.png")
    return out


def _read(path):
    """Every decoded message by topic, the metadata, the attachments, the channels' metadata."""
    by_topic, meta, att, chans = {}, {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False):
            by_topic.setdefault(ch.topic, []).append((msg, dec))
            chans[ch.topic] = dict(ch.metadata)
        for m in reader.iter_metadata():
            meta[m.name] = dict(m.metadata)
        for a in reader.iter_attachments():
            att[a.name] = (a.media_type, a.data)
        summary = reader.get_summary()
    return by_topic, meta, att, chans, summary


def _synthetic_fel(n=7, m=2, l_=3, dt=0.01, seed=0):
    g = np.random.default_rng(seed)
    t = np.arange(n) * dt
    a = {k: g.standard_normal((n, m)) for k in ("r", "target", "y", "e", "u_ff", "u_fb")}
    return FelResult(t=t, theta=g.standard_normal((n, m, l_)), eta=None, dt=dt, **a)


@dataclasses.dataclass(frozen=True, eq=False)
class _Nested(ExperimentResult):
    """A result shaped like sugimoto's: a tuple of records holding dicts of runs."""

    inner: tuple = ()
    settings: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class _Holder:
    runs: dict
    w: float = 1.0


# --- the signals ---------------------------------------------------------------------------

@pytest.mark.parametrize("rate_hz, stride", [(0.0, 1), (10.0, 2), (7.0, 3)])
def test_signals_equal_the_results_at_the_stated_stride(cheap, tmp_path, rate_hz, stride):
    # 002's dt = 0.05 s: 10 Hz keeps every 2nd sample, 7 Hz every round(1/0.35) = 3rd, always the last
    path = tmp_path / "reproduce.mcap"
    write_reproductions(path, {n: r for n, (r, _) in cheap.items()}, rate_hz=rate_hz)
    by_topic, _, _, chans, _ = _read(path)
    expected = {f"/{name}/{p}": res for name, (r, _) in cheap.items() for p, res in find_runs(r)}
    assert set(expected) == {"/wongsura_fig5/runs/fel", "/wongsura_fig8/runs/disturbed",
                             "/wongsura_fig8/runs/af_disturbed"}
    for topic, res in expected.items():
        msgs = by_topic[topic]
        idx = np.arange(0, res.t.size, stride)
        if idx[-1] != res.t.size - 1:
            idx = np.append(idx, res.t.size - 1)
        assert len(msgs) == idx.size and chans[topic]["stride"] == str(stride)
        assert chans[topic]["n_samples"] == str(res.t.size)
        dec = [d for _, d in msgs]
        np.testing.assert_array_equal([d.t for d in dec], res.t[idx])
        np.testing.assert_array_equal([m.log_time for m, _ in msgs], np.round(res.t[idx] * 1e9).astype(np.int64))
        names = ["r", "y", "e", "u_ff", "u_fb"] + (["u", "a", "d"] if isinstance(res, AfResult) else ["target"])
        for k in names:
            np.testing.assert_array_equal(np.array([list(getattr(d, k)) for d in dec]),
                                          np.asarray(getattr(res, k))[idx], err_msg=f"{topic} {k}")
        th = np.asarray(res.theta)[idx].reshape(idx.size, -1)
        np.testing.assert_array_equal(np.array([list(d.theta) for d in dec]), th)
        np.testing.assert_allclose([d.theta_norm for d in dec], np.linalg.norm(th, axis=1), rtol=1e-14)
        if isinstance(res, AfResult):
            assert [d.af_on for d in dec] == [bool(x) for x in np.asarray(res.af_on)[idx]]
            assert all(len(d.target) == 0 for d in dec)  # no prefilter in an AfResult: no target


def test_mimo_and_a_large_theta(tmp_path):
    # m = 2 keeps the two columns in order; m l = 2 x 20 = 40 > THETA_MAX_ENTRIES leaves theta out
    small, large = _synthetic_fel(m=2, l_=3), _synthetic_fel(m=2, l_=20, seed=1)
    res = _Nested("synthetic", "t", [], inner=(_Holder({"a": small}), _Holder({"b": large, "a_again": small})))
    assert [p for p, _ in find_runs(res)] == ["inner/0/runs/a", "inner/1/runs/b"]  # the same run once
    path = tmp_path / "x.mcap"
    write_reproductions(path, [res], rate_hz=0)
    by_topic, _, _, chans, _ = _read(path)
    dec = [d for _, d in by_topic["/synthetic/inner/0/runs/a"]]
    np.testing.assert_array_equal(np.array([list(d.u_fb) for d in dec]), small.u_fb)
    np.testing.assert_array_equal(np.array([list(d.theta) for d in dec]), small.theta.reshape(7, 6))
    dec = [d for _, d in by_topic["/synthetic/inner/1/runs/b"]]
    assert chans["/synthetic/inner/1/runs/b"]["theta_logged"] == "no" and all(len(d.theta) == 0 for d in dec)
    np.testing.assert_allclose([d.theta_norm for d in dec], np.linalg.norm(large.theta.reshape(7, -1), axis=1),
                               rtol=1e-14)


# --- claims, metadata, attachments ---------------------------------------------------------

def test_claims_metadata_and_figures(cheap, tmp_path):
    path = tmp_path / "reproduce.mcap"
    rows = [ClaimRow("agrees", "p", "m", ok=True), ClaimRow("finding", "p", "m", ok=False, finding="why"),
            ClaimRow("unexplained", "p", "m", ok=False)]
    odd = _Nested("odd", "three kinds of row", rows, inner=(_Holder({"a": _synthetic_fel()}),),
                  settings={"alpha": np.array([1.0, 2.0]), "w": 1 + 2j, "nan": float("nan")})
    with LtiLogWriter(path, names=[*CHEAP, "odd", "broken"], metadata={"note": "test"}) as log:
        for name, (res, png) in cheap.items():
            log.add(name, res, figure=png, seconds=0.5)
        log.add("odd", odd)
        log.add_error("broken", "factory raised")
    by_topic, meta, att, _, summary = _read(path)
    assert summary is not None and summary.statistics.message_count > 0  # indexed, with a summary

    # one Log per row: info agrees, warning a documented finding, error an unexplained disagreement
    logs = [d for _, d in by_topic[lti_log.CLAIMS_TOPIC]]
    for name, (res, _) in cheap.items():
        mine = [d for d in logs if d.name == name]
        assert [d.msg.split(" | ")[0] for d in mine] == [f"{name}: {r.claim}" for r in res.rows]
        assert all(d.level == 20 for d in mine)  # rcl_interfaces/msg/Log INFO (every 002 claim agrees)
    assert [d.level for d in logs if d.name == "odd"] == [20, 30, 40]
    assert "finding: why" in [d.msg for d in logs if d.name == "odd"][1]
    (err,) = [d for d in logs if d.name == "broken"]
    assert err.level == 40 and "factory raised" in err.msg

    assert meta["fel_mj"]["log_format"] == lti_log.LTI_LOG_FORMAT
    assert meta["fel_mj"]["version"] and meta["fel_mj"]["note"] == "test"
    assert json.loads(meta["fel_mj"]["reproductions"]) == [*CHEAP, "odd", "broken"]
    for name, (res, _) in cheap.items():
        rec = meta[f"reproduction/{name}"]
        assert json.loads(rec["rows"]) == [{"claim": r.claim, "paper": r.paper, "measured": r.measured,
                                            "ok": r.ok, "finding": r.finding} for r in res.rows]
        assert json.loads(rec["settings"])["dt"] == res.settings["dt"]
        assert rec["status"] == "ok" and rec["figure"] == f"{name}.png"
    odd_settings = json.loads(meta["reproduction/odd"]["settings"])
    assert odd_settings == {"alpha": [1.0, 2.0], "w": [1.0, 2.0], "nan": "nan"}
    assert meta["reproduction/odd"]["status"] == "failed" and meta["reproduction/broken"]["status"] == "error"
    assert meta["run_end"]["status"] == "failed"
    assert json.loads(meta["run_end"]["completed"]) == [*CHEAP, "odd"]

    assert set(att) == {f"{n}.png" for n in CHEAP}
    for name, (_, png) in cheap.items():
        assert att[f"{name}.png"] == ("image/png", png.read_bytes())


def test_the_log_is_a_ros2_bag_rosbags_reads_with_the_package_s_message(cheap, tmp_path):
    """reproduce.mcap follows run.mcap's conventions: profile ros2, ros2msg schemas (LtiSample is the
    interface package's .msg file), rosbag2's QoS and type hash on every channel; rosbags reads it."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2.metadata import parse_qos
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    path = tmp_path / "reproduce.mcap"
    write_reproductions(path, {n: r for n, (r, _) in cheap.items()})
    with open(path, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert [m.metadata for m in r.iter_metadata() if m.name == "rosbag2"] == [{"ROS_DISTRO": "jazzy"}]
    texts = {sc.name: sc.data.decode() for sc in s.schemas.values()}
    assert texts["fel_mj_msgs/msg/LtiSample"] == (ROOT / "ros2" / "fel_mj_msgs" / "msg" / "LtiSample.msg").read_text()
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(texts["fel_mj_msgs/msg/LtiSample"], "fel_mj_msgs/msg/LtiSample"))
    for c in s.channels.values():
        assert c.message_encoding == "cdr" and s.schemas[c.schema_id].encoding == "ros2msg"
        parse_qos(c.metadata["offered_qos_profiles"])
        assert c.metadata["topic_type_hash"] == store.hash_rihs01(s.schemas[c.schema_id].name)
    res = cheap["wongsura_fig8"][0].runs["af_disturbed"]
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        con = [c for c in reader.connections if c.topic == "/wongsura_fig8/runs/af_disturbed"]
        got = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(connections=con)]
    np.testing.assert_array_equal([m.y[0] for m in got], np.asarray(res.y)[:, 0])
    assert [bool(m.af_on) for m in got] == [bool(x) for x in res.af_on] and all(len(m.target) == 0 for m in got)


# --- safety --------------------------------------------------------------------------------

def test_never_overwrites_and_checks_before_creating(cheap, tmp_path):
    path = tmp_path / "reproduce.mcap"
    path.write_bytes(b"old")
    with pytest.raises(ConfigError, match="already exists"):
        LtiLogWriter(path)
    assert path.read_bytes() == b"old"
    fresh = tmp_path / "new.mcap"
    for bad in (-1.0, float("nan"), "fast"):
        with pytest.raises(ConfigError, match="rate_hz"):
            LtiLogWriter(fresh, rate_hz=bad)
    assert not fresh.exists()
    with pytest.raises(ConfigError, match="cannot create"):
        LtiLogWriter(tmp_path / "no_such_dir" / "x.mcap")
    res = cheap["wongsura_fig5"][0]
    with LtiLogWriter(fresh) as log:
        log.add("wongsura_fig5", res)
        with pytest.raises(ConfigError, match="already in"):
            log.add("wongsura_fig5", res)
        with pytest.raises(ConfigError, match="reproduction name"):
            log.add("a/b", res)
        with pytest.raises(ConfigError, match="cannot read the figure"):
            log.add("wongsura_fig8", cheap["wongsura_fig8"][0], figure=tmp_path / "missing.png")
        log.add("wongsura_fig8", cheap["wongsura_fig8"][0])  # nothing of the failed call was kept
    with pytest.raises(ConfigError, match="closed"):
        log.add("wongsura_fig6", res)


def test_a_crash_keeps_the_reproductions_already_written(cheap, tmp_path):
    from mcap.exceptions import McapError

    from fel_mj.record.recover import recover

    path = tmp_path / "reproduce.mcap"
    log = LtiLogWriter(path, names=list(CHEAP))
    log.add("wongsura_fig5", cheap["wongsura_fig5"][0])
    log._file.close()  # the process dies here: no summary, no footer
    with pytest.raises(McapError):  # the seekable reader needs the footer
        _read(path)
    report = recover(path)  # scripts/recover_mcap.py: every complete chunk into a new file
    assert report.truncated
    by_topic, meta, _, _, _ = _read(report.output)
    res = cheap["wongsura_fig5"][0]
    assert len(by_topic["/wongsura_fig5/runs/fel"]) == res.runs["fel"].t.size  # stride 1 at 50 Hz
    assert len(by_topic["/claims"]) == len(res.rows)
    assert "reproduction/wongsura_fig5" in meta and "run_end" not in meta


# --- viewers -------------------------------------------------------------------------------

@pytest.mark.skipif(RERUN is None, reason="the rerun CLI is not installed")
def test_rerun_imports_the_log(cheap, tmp_path):
    path = tmp_path / "reproduce.mcap"
    write_reproductions(path, {n: r for n, (r, _) in cheap.items()}, figures={n: p for n, (_, p) in cheap.items()})
    rrd = tmp_path / "reproduce.rrd"
    conv = subprocess.run([RERUN, "mcap", "convert", "--timeline-type", "duration", str(path), "-o", str(rrd)],
                          capture_output=True, text=True, timeout=60)
    assert conv.returncode == 0 and rrd.stat().st_size > 0, conv.stderr
    ver = subprocess.run([RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert ver.returncode == 0, ver.stderr
    pr = subprocess.run([RERUN, "rrd", "print", "-v", str(rrd)], capture_output=True, text=True, timeout=60)
    assert pr.returncode == 0, pr.stderr
    # the custom messages become queryable structs, the claims a TextLog, time a duration
    assert "/wongsura_fig8/runs/af_disturbed@fel_mj_msgs.msg.LtiSample:message" in pr.stdout
    assert "/claims@TextLog:text" in pr.stdout


@pytest.mark.skipif(RERUN is None, reason="the rerun CLI is not installed")
def test_the_blueprint_plots_every_run(cheap, tmp_path):
    # what it looks like was checked by a headless screenshot (see the module docstring); here:
    # Rerun reads the file, and every run's fields are mapped by a selector on its own entity
    with LtiLogWriter(tmp_path / "reproduce.mcap") as log:
        for name, (res, _) in cheap.items():
            log.add(name, res)
    assert log.channels == {"wongsura_fig5": [("/wongsura_fig5/runs/fel", "FelResult", 1)],
                            "wongsura_fig8": [("/wongsura_fig8/runs/disturbed", "AfResult", 1),
                                              ("/wongsura_fig8/runs/af_disturbed", "AfResult", 1)]}
    rbl = lti_log.write_rerun_blueprint(tmp_path / "reproduce.rbl", log.channels)
    with pytest.raises(ConfigError, match="already exists"):
        lti_log.write_rerun_blueprint(rbl, log.channels)
    ver = subprocess.run([RERUN, "rrd", "verify", rbl], capture_output=True, text=True, timeout=60)
    assert ver.returncode == 0, ver.stderr
    from rerun.chunk import RrdReader

    reader = RrdReader(rbl)
    mapped = set()  # (entity, selector) of every SeriesLines visualizer, read back with Rerun's reader
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        if "VisualizerInstruction:component_map" not in batch.schema.names:
            continue
        entity = str(chunk.entity_path).split("/ViewContents/overrides", 1)[1].split("/visualizers")[0]
        for maps in batch.column("VisualizerInstruction:component_map").to_pylist():
            for mp in maps or []:
                assert mp["source_component"] == "fel_mj_msgs.msg.LtiSample:message" and mp["target"] == "Scalars:scalars"
                mapped.add((entity, mp["selector"]))
    fel = {".r[]", ".target[]", ".y[]", ".e[]", ".u_ff[]", ".u_fb[]", ".theta_norm"}
    af = {".r[]", ".y[]", ".e[]", ".u_ff[]", ".u_fb[]", ".a[]", ".d[]", ".theta_norm"}
    assert mapped == {("/wongsura_fig5/runs/fel", x) for x in fel} | \
        {(f"/wongsura_fig8/runs/{r}", x) for r in ("disturbed", "af_disturbed") for x in af}


# --- the script ----------------------------------------------------------------------------

def _script(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


def test_reproduce_writes_one_log_per_run_and_prints_its_path(tmp_path):
    out = _script("wongsura_fig5", "--out-dir", str(tmp_path / "a"))
    assert out.returncode == 0, out.stderr
    (folder,) = list((tmp_path / "a").iterdir())
    assert sorted(p.name for p in folder.iterdir()) == ["reproduce.mcap", "reproduce.rbl", "summary.json",
                                                        "wongsura_fig5.png"]
    assert f"MCAP log: {folder / 'reproduce.mcap'}" in out.stdout and out.stderr == ""
    assert f"rerun {folder / 'reproduce.rbl'} {folder / 'reproduce.mcap'}" in out.stdout
    by_topic, meta, att, _, _ = _read(folder / "reproduce.mcap")
    assert set(by_topic) == {"/wongsura_fig5/runs/fel", "/claims"} and set(att) == {"wongsura_fig5.png"}
    assert meta["run_end"]["status"] == "ok"
    assert meta["fel_mj"]["git_commit"] == json.loads((folder / "summary.json").read_text())["commit"]

    skip = _script("wongsura_fig5", "--no-mcap", "--out-dir", str(tmp_path / "b"))
    assert skip.returncode == 0 and "MCAP log" not in skip.stdout
    (folder,) = list((tmp_path / "b").iterdir())
    assert sorted(p.name for p in folder.iterdir()) == ["summary.json", "wongsura_fig5.png"]

    bad = _script("wongsura_fig5", "--view-rate", "-3", "--out-dir", str(tmp_path / "c"))
    assert bad.returncode == 2 and bad.stdout == "" and not (tmp_path / "c").exists()
    assert len(bad.stderr.strip().splitlines()) == 1 and "--view-rate" in bad.stderr


def test_a_logging_failure_never_fails_the_run(tmp_path, monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("_reproduce_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    def boom(self, name, result, **kw):
        if name == "wongsura_fig8":
            raise OSError("disk full")
        return real(self, name, result, **kw)

    real = LtiLogWriter.add
    monkeypatch.setattr(LtiLogWriter, "add", boom)
    assert mod.main(["wongsura_fig5", "wongsura_fig8", "--out-dir", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    assert "warning: MCAP log" in cap.err and "disk full" in cap.err and "MCAP log:" not in cap.out
    assert "2 reproduction(s), 7/7 claims agree" in cap.out     # wongsura_fig5: 4 claims (issue 17), fig8: 3
    (folder,) = list(tmp_path.iterdir())
    # the file stays a finished, readable log of what was done before the failure
    by_topic, meta, _, _, _ = _read(folder / "reproduce.mcap")
    assert "/wongsura_fig5/runs/fel" in by_topic and meta["run_end"]["status"] == "error"
    assert "disk full" in meta["run_end"]["error"]


def test_an_interrupted_run_leaves_a_finished_log(tmp_path, monkeypatch):
    # Ctrl-C during the second reproduction: the file is closed with a summary, run_end says so
    spec = importlib.util.spec_from_file_location("_reproduce_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    real = experiments.run

    def run(name, **kw):
        if name == "wongsura_fig8":
            raise KeyboardInterrupt
        return real(name, **kw)

    monkeypatch.setattr(experiments, "run", run)
    with pytest.raises(KeyboardInterrupt):
        mod.main(["wongsura_fig5", "wongsura_fig8", "--out-dir", str(tmp_path)])
    (folder,) = list(tmp_path.iterdir())
    by_topic, meta, _, _, summary = _read(folder / "reproduce.mcap")
    assert summary is not None and set(by_topic) == {"/wongsura_fig5/runs/fel", "/claims"}
    assert meta["run_end"]["status"] == "error" and meta["run_end"]["error"] == "KeyboardInterrupt"
    assert json.loads(meta["run_end"]["completed"]) == ["wongsura_fig5"]
