"""Rerun: the MCAP opens with no project code; replay and live recordings hold the expected views. Headless."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import numpy as np
import pytest

from fel_mj.errors import ConfigError
from fel_mj.record import cli
from fel_mj.record.mcap_writer import McapRunWriter
from fel_mj.record.rerun_live import RerunLive

import _fake_run as fr

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RERUN = os.path.join(os.path.dirname(sys.executable), "rerun")


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    fr.play([McapRunWriter(d / "run.mcap")], fr.make_info(str(d)), fr.make_segments(2, 800, rng=0))
    return d / "run.mcap"


@pytest.fixture(scope="module")
def real_log(tmp_path_factory):
    """A real short run (MuJoCo arm, write_character, 2 trials) logged by McapRunWriter."""
    return fr.real_run(tmp_path_factory.mktemp("real"))


def convert_and_verify(mcap, out):
    """`rerun mcap convert ... --timeline-type duration` then `rerun rrd verify`; returns verify's result."""
    r = subprocess.run([RERUN, "mcap", "convert", str(mcap), "-o", str(out), "--timeline-type", "duration"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and out.exists(), r.stderr
    return subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True)


def archetypes_by_entity(rrd):
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for col in RrdReader(str(rrd)).store().schema().component_columns():
        out.setdefault(str(col.entity_path), set()).add(str(col.archetype).split(".")[-1])
    return out


def rows_of(rrd, entity, component):
    from rerun.chunk import RrdReader

    n = 0
    for ch in RrdReader(str(rrd)).store().stream():
        if str(ch.entity_path) == entity:
            names = ch.to_record_batch().schema.names
            if any(component in x for x in names):
                n += ch.num_rows
    return n


@pytest.mark.parametrize("which", ["fake", "real"])
def test_rerun_imports_the_mcap_natively(which, run_log, real_log, tmp_path):
    """`rerun run.mcap` with no project code: URDF arm, TF, per-joint plots, pen paths, text log."""
    run_log = run_log if which == "fake" else real_log
    out = tmp_path / "native.rrd"
    # the converted file passes Rerun's own check (a PointCloud pose without a position once gave
    # "Expected non-nullable data" on /pen/*:InstancePoses3D:translations)
    v = convert_and_verify(run_log, out)
    assert v.returncode == 0 and "verified without error" in (v.stdout + v.stderr), v.stderr
    arch = archetypes_by_entity(out)
    assert "Transform3D" in arch["/tf"] and "Transform3D" in arch["/tf_static"]  # the fixed pen frame
    assert "Scalars" in arch["/joint_states/position"] and "Scalars" in arch["/joint_states/effort"]
    assert "TextLog" in arch["/rosout"]  # rcl_interfaces/msg/Log
    assert "Points3D" in arch["/pen/trace"] and "Points3D" in arch["/pen/reference"]  # PointCloud2
    # the project's own ROS 2 messages are decoded by reflection (queryable fields)
    assert "ControllerState" in arch["/fel/internals"] and "Segment" in arch["/fel/segment"]
    # the URDF on /robot_description (leading slash) becomes the robot's geometry, one entity per visual
    visuals = [e for e in arch if "/visual_geometries/forearm/" in e]
    assert visuals and any({"Cylinders3D", "Ellipsoids3D"} & arch[e] for e in visuals)
    # every TF message became a transform row of each of its three frames
    from mcap.reader import make_reader

    with open(run_log, "rb") as f:
        s = make_reader(f).get_summary()
    n_tf = next(s.statistics.channel_message_counts[i] for i, c in s.channels.items() if c.topic == "/tf")
    assert rows_of(out, "/tf", "Transform3D:translation") >= n_tf


#: What the replay holds: Rerun's importer (the robot, frames, joint plots, text log) and the views added to it.
REPLAY_ENTITIES = {
    "/tf": "Transform3D", "/joint_states/position": "Scalars", "/rosout": "TextLog", "/pen/trace": "Points3D",
    "/arm/reference": "LineStrips3D", "/arm/trials/trial_001/trace": "LineStrips3D",
    "/arm/trials/trial_002/trace": "LineStrips3D", "/plots/pen_error_mm": "Scalars",
    "/plots/u_ff/shoulder": "Scalars", "/plots/u_ff/elbow": "Scalars", "/plots/u_fb/shoulder": "Scalars",
    "/plots/u_fb/elbow": "Scalars", "/plots/param_norm": "Scalars", "/trials/feedback_share": "Scalars",
    "/trials/pen_error_rms_mm/trial_001": "Scalars", "/params/theta": "BarChart",
}


def _replay(log, out, *extra):
    r = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "replay.py"), str(log), "--save-rrd", str(out),
                        *extra], capture_output=True, text=True, env={**os.environ, "DISPLAY": ""})
    assert r.returncode == 0, r.stderr
    assert f"saved {out}" in r.stdout and not os.path.exists(f"{out}.part")
    v = subprocess.run([RERUN, "rrd", "verify", str(out)], capture_output=True, text=True)
    assert v.returncode == 0, v.stderr
    return r.stdout


def test_replay_save_is_rerun_s_import_plus_the_views_derived_from_the_log(run_log, tmp_path):
    """A log without the run's prepared views: the replay derives them from the log (its pen paths,
    /fel/internals, trials.json) and adds them to Rerun's own import; one recording."""
    out = tmp_path / "replay.rrd"
    said = _replay(run_log, out)
    assert "Rerun's MCAP importer and views derived from the log" in said and "2 trials" in said
    arch = archetypes_by_entity(out)
    for entity, archetype in REPLAY_ENTITIES.items():
        assert archetype in arch.get(entity, set()), entity
    # no arm drawn by the replay: the robot is the importer's (the URDF's visuals on /tf)
    assert "/arm/links" not in arch and any("/visual_geometries/" in e for e in arch)
    # one feedback-share point per trial; the plots are /fel/internals' rows (the log's view rate)
    assert rows_of(out, "/trials/feedback_share", "Scalars:scalars") == 2
    from fel_mj.record import read_run

    assert rows_of(out, "/plots/pen_error_mm", "Scalars:scalars") == read_run(run_log).internals["t"].size
    from rerun.chunk import RrdReader

    stores = {str(ch.entity_path) for ch in RrdReader(str(out)).store().stream()}
    assert "/arm/reference" in stores and "/tf" in stores  # the two parts in one store: one recording
    # the replay refuses to overwrite
    again = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "replay.py"), str(run_log), "--save-rrd",
                            str(out)], capture_output=True, text=True)
    assert again.returncode == 2 and "exists: choose another file, or give --overwrite" in again.stderr


def test_a_run_leaves_its_views_and_the_replay_merges_them_with_rerun_tools_only(tmp_path):
    """The CLI's listeners write run.views.rrd; `replay --save-rrd` then merges it with Rerun's import
    (`rerun rrd merge`): the same entities and rows as the views the replay derives from the log."""
    from fel_mj.arm.api import RunConfig, write_character

    args = parse("--no-figure")
    res = write_character("8", duration=1.0, config=RunConfig(trials=2, out_dir=str(tmp_path), baselines=True),
                          listeners=lambda d: cli.make_listeners(args, d))[0]
    log = res.run_dir / "run.mcap"
    assert (res.run_dir / "run.views.rrd").is_file()
    merged, derived = tmp_path / "merged.rrd", tmp_path / "derived.rrd"
    assert "the run's prepared views" in _replay(log, merged)
    assert "views derived from the log" in _replay(log, derived, "--view-rate", "100")
    a, b = archetypes_by_entity(merged), archetypes_by_entity(derived)
    assert {k: v for k, v in a.items() if k.startswith(("/arm", "/plots", "/trials", "/params"))} == \
        {k: v for k, v in b.items() if k.startswith(("/arm", "/plots", "/trials", "/params"))}
    for entity, archetype in REPLAY_ENTITIES.items():
        if entity != "/params/theta":
            assert archetype in a.get(entity, set()), entity
    for entity, comp in (("/plots/pen_error_mm", "Scalars:scalars"), ("/plots/u_fb/elbow", "Scalars:scalars"),
                         ("/trials/pen_error_rms_mm/pd", "Scalars:scalars"), ("/arm/trials/trial_002/trace", "LineStrips3D")):
        assert rows_of(merged, entity, comp) == rows_of(derived, entity, comp) > 0, entity


def test_replay_without_display_never_spawns(run_log):
    r = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "replay.py"), str(run_log)],
                       capture_output=True, text=True, env={k: v for k, v in os.environ.items()
                                                             if k not in ("DISPLAY", "WAYLAND_DISPLAY")}, timeout=60)
    assert r.returncode == 2 and "--save" in r.stderr and "Traceback" not in r.stderr


def test_live_stream_to_a_file(tmp_path):
    out = tmp_path / "live.rrd"
    segs = fr.make_segments(2, 600, rng=0)
    live = RerunLive(save=str(out), view_rate_hz=100)
    fr.play([live], fr.make_info(str(tmp_path)), segs)
    arch = archetypes_by_entity(out)
    for entity in ("/arm/links", "/arm/trials/trial_002/trace", "/plots/u_fb/elbow", "/trials/feedback_share",
                   "/events"):
        assert entity in arch, entity
    # the plots went out at 100 Hz (every 10th step, plus the last one): 2 write segments of 600 steps
    # give 60 + 1 rows each, 2 return segments of 200 steps 20 + 1 rows each
    assert rows_of(out, "/plots/pen_error_mm", "Scalars:scalars") == 2 * 61 + 2 * 21


def parse(*argv):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p.parse_args(list(argv))


def test_cli_listeners(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    ls = cli.make_listeners(parse(), tmp_path)
    assert [type(x).__name__ for x in ls] == ["McapRunWriter", "ReplayViews", "RunFigure"]
    assert ls[0].path == str(tmp_path / "run.mcap") and ls[1].path == str(tmp_path / "run.views.rrd")
    assert ls[1].mcap is ls[0] and ls[2].path == str(tmp_path / "run.png") and ls[0].stamps == "sim"
    assert cli.make_listeners(parse("--no-mcap", "--no-figure"), tmp_path) == []
    assert [type(x).__name__ for x in cli.make_listeners(parse("--no-figure", "--no-views"), tmp_path)] == ["McapRunWriter"]
    assert cli.make_listeners(parse("--stamps", "wall"), tmp_path)[0].stamps == "wall"
    ls = cli.make_listeners(parse("--save-rrd", str(tmp_path / "live.rrd"), "--view-rate", "50"), tmp_path)
    assert [type(x).__name__ for x in ls] == ["McapRunWriter", "ReplayViews", "RunFigure", "RerunLive"]
    assert ls[3].view_rate_hz == 50 and ls[0].view_rate_hz == 50
    live = cli.make_listeners(parse("--no-mcap", "--no-figure", "--connect"), tmp_path)[0]
    assert live.connect == "rerun+http://127.0.0.1:9876/proxy"
    live = cli.make_listeners(parse("--no-mcap", "--no-figure", "--connect", "rerun+http://127.0.0.1:9/proxy"), tmp_path)[0]
    assert live.connect == "rerun+http://127.0.0.1:9/proxy"
    # an existing --save-rrd file is refused (never written over, never silently renamed) unless --overwrite
    (tmp_path / "taken.rrd").write_bytes(b"first run")
    with pytest.raises(ConfigError, match="taken.rrd exists: choose another file, or give --overwrite"):
        cli.make_listeners(parse("--no-mcap", "--no-figure", "--save-rrd", str(tmp_path / "taken.rrd")), tmp_path)
    assert (tmp_path / "taken.rrd").read_bytes() == b"first run"
    with pytest.raises(ConfigError, match="--spawn needs a display"):
        cli.make_listeners(parse("--spawn"), tmp_path)
    with pytest.raises(ConfigError, match="--view-rate must be a rate >= 0"):
        cli.make_listeners(parse("--view-rate", "-2"), tmp_path)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a receiver stopped by SIGINT writes none
def test_live_stream_to_a_running_viewer(tmp_path):
    """--connect: a headless receiver (`rerun --bind 127.0.0.1 --save`) gets the live views."""
    import signal
    import socket
    import time

    from rerun.chunk import RrdReader

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "received.rrd"
    wanted = {"/arm/links", "/arm/trials/trial_002/trace", "/plots/u_ff/shoulder", "/events", "/params/theta"}
    recv = subprocess.Popen([RERUN, "--bind", "127.0.0.1", "--port", str(port), "--save", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        for _ in range(50):  # wait for the receiver to listen
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        fr.play([RerunLive(connect=url)], fr.make_info(str(tmp_path)), fr.make_segments(2, 500, rng=0))
        # the receiver writes what it gets as it gets it: wait (bounded) until all of it is on disk,
        # rather than trusting a fixed sleep on a loaded machine
        deadline = time.monotonic() + 60.0
        entities: set = set()
        while time.monotonic() < deadline:
            try:
                entities = {str(c.entity_path) for c in RrdReader(str(out)).stream()}
            except Exception:  # file not there yet, or a chunk still being written
                entities = set()
            if wanted <= entities:
                break
            time.sleep(0.2)
    finally:
        recv.send_signal(signal.SIGINT)
        try:
            recv.wait(timeout=20)
        except subprocess.TimeoutExpired:  # a receiver still holding a connection: the data is saved already
            recv.kill()
            recv.wait(timeout=10)
    assert wanted <= entities


def _vec(batch):
    import numpy as np

    return np.asarray(batch.as_arrow_array().to_pylist(), dtype=float).reshape(3)


def _top_views(bp):
    import rerun.blueprint as rrb

    out, todo = [], [bp.root_container]
    while todo:
        c = todo.pop()
        if isinstance(c, rrb.Spatial3DView):
            out.append(c)
        todo.extend(x for x in getattr(c, "contents", []) if not isinstance(x, str))
    return out


def eye_is_a_top_view(view):
    """(eye above the look target, eye_up = +y, right = forward x up = +x): not mirrored."""
    import numpy as np

    eye = view.properties["EyeControls3D"]
    pos, target, up = _vec(eye.position), _vec(eye.look_target), _vec(eye.eye_up)
    forward = target - pos
    right = np.cross(forward, up)
    return (pos[2] > target[2] and np.allclose(forward[:2], 0) and np.allclose(up, [0, 1, 0])
            and np.allclose(right / np.linalg.norm(right), [1, 0, 0]))


def test_the_top_views_are_not_mirrored():
    """Both 3-D views look down -z with +y up, so x runs right (a view from below would mirror the arm)."""
    import rerun.blueprint as rrb

    from fel_mj.record.rerun_views import arm_blueprint

    for center, extent in ((None, None), ((0.05, 0.3), 0.06), ((-0.2, 0.1), 0.2)):
        views = _top_views(arm_blueprint(["shoulder", "elbow"], [0.25, 0.22], center, extent))
        assert len(views) == 2 and all(eye_is_a_top_view(v) for v in views)
    # the check itself catches a mirrored camera: the same eye below the plane, and a y-down eye
    below = rrb.Spatial3DView(origin="/arm", eye_controls=rrb.EyeControls3D(
        position=(0.0, 0.3, -0.5), look_target=(0.0, 0.3, 0.0), eye_up=(0.0, 1.0, 0.0)))
    flipped = rrb.Spatial3DView(origin="/arm", eye_controls=rrb.EyeControls3D(
        position=(0.0, 0.3, 0.5), look_target=(0.0, 0.3, 0.0), eye_up=(0.0, -1.0, 0.0)))
    assert not eye_is_a_top_view(below) and not eye_is_a_top_view(flipped)


def _closed_port():
    import socket

    with socket.socket() as s:  # bound, never listening, then closed: nothing accepts on it
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_connect_to_no_viewer_warns_and_the_run_finishes(tmp_path):
    """--connect to a closed port: one warning line, the run completes with summary.json, exit 0."""
    url = f"rerun+http://127.0.0.1:{_closed_port()}/proxy"
    r = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "write_char.py"), "8", "--trials", "1",
                        "--no-baselines", "--quiet", "--out-dir", str(tmp_path), "--connect", url],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "no Rerun viewer is listening" in warn[0] and "Traceback" not in r.stderr
    (run_dir,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert (run_dir / "summary.json").exists() and (run_dir / "run.mcap").exists()


def test_live_stream_whose_viewer_went_away_ends_with_a_warning(tmp_path, monkeypatch, capsys):
    """A viewer gone by the end of the run: the bounded flush fails, one warning, on_run_end returns."""
    import fel_mj.record.rerun_live as live_mod

    monkeypatch.setattr(live_mod, "viewer_listening", lambda url, timeout_s=1.0: True)  # it was there at start
    monkeypatch.setattr(live_mod, "FLUSH_TIMEOUT_S", 0.5)
    out = tmp_path / "also.rrd"
    live = RerunLive(connect=f"rerun+http://127.0.0.1:{_closed_port()}/proxy", save=str(out))
    fr.play([live], fr.make_info(str(tmp_path)), fr.make_segments(1, 300, rng=0))
    err = capsys.readouterr().err
    assert "the live Rerun stream was not fully delivered" in err and "did not finish cleanly" not in err
    # the file sink next to it is complete and renamed from its .part
    assert out.exists() and not os.path.exists(f"{out}.part")
    assert "/arm/links" in archetypes_by_entity(out)


@pytest.mark.parametrize("option, message", [
    (["--save-rrd", "/nonexistent/dir/x.rrd"], "the folder /nonexistent/dir does not exist"),
    (["--connect", "http://127.0.0.1:1"], "is not a Rerun viewer URL"),
    (["--view-rate", "nan"], "--view-rate must be a rate >= 0"),
    (["--view-rate", "-3"], "--view-rate must be a rate >= 0"),
    (["--save-rrd", "/tmp"], "is a folder"),
])
def test_write_char_bad_recording_option_leaves_no_run_folder(option, message, tmp_path, capsys):
    import importlib.util
    import signal

    spec = importlib.util.spec_from_file_location("_wc_script", os.path.join(REPO, "scripts", "write_char.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    before = signal.getsignal(signal.SIGTERM)
    try:
        rc = mod.main(["8", "--trials", "1", "--no-baselines", "--quiet", "--out-dir", str(tmp_path), *option])
    finally:
        signal.signal(signal.SIGTERM, before)  # the script turns SIGTERM into an exception
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []  # the run folder was made and removed again, nothing in it


@pytest.mark.parametrize("lo, hi, symmetric", [(0, 1.3, False), (-0.55, 0.55, True), (0, 0.0042, False),
                                               (-3e-3, 2e-3, True), (0, 12.0, False), (0, 5.0, False),
                                               (-0.31, 0.3, True), (0, 0.118, False)])
def test_plot_ranges_give_labelled_ticks(lo, hi, symmetric):
    """Rerun's plots label power-of-ten grid lines ~20 px apart: a range of at most 6 such steps
    (2 or more besides 0) in a 150 px plot is readable without hovering; an auto range of 0..0.55 is not."""
    from fel_mj.record.rerun_views import nice_range

    a, b = nice_range(lo, hi, symmetric=symmetric)
    assert a <= lo and b >= hi  # the data fit
    if symmetric:
        assert a == -b
    span = b - a
    step = 10.0 ** np.floor(np.log10(span / 6 * 1.0001))
    while span / step > 6.5:
        step *= 10
    ticks = np.arange(np.ceil(a / step - 1e-9), np.floor(b / step + 1e-9) + 1) * step
    assert 3 <= ticks.size <= 7, (a, b, step, ticks)
    assert (hi - lo) / span > 0.25  # the data use a fair part of the plot


def test_replay_has_a_colour_key_per_trial_and_a_colour_per_joint(run_log, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "replay.rrd"
    _replay(run_log, out)
    names, colours = {}, {}
    for ch in RrdReader(str(out)).store().stream():
        batch = ch.to_record_batch()
        path = str(ch.entity_path)
        for col in batch.schema.names:
            if col.endswith(":names"):
                names[path] = batch.column(col).to_pylist()[0][0]
            if col.endswith(":colors") and ("/trials/pen_error_rms_mm/" in path or path.startswith("/plots/u_")):
                colours[path] = batch.column(col).to_pylist()[0][0]
    # each trial's pen error RMS is its own series, named "trial N", in the colour of its trace
    assert names["/trials/pen_error_rms_mm/trial_001"] == "trial 1"
    assert names["/trials/pen_error_rms_mm/trial_002"] == "trial 2"
    assert colours["/trials/pen_error_rms_mm/trial_001"] != colours["/trials/pen_error_rms_mm/trial_002"]
    # the two joints differ in colour, in both torque plots
    assert colours["/plots/u_ff/shoulder"] != colours["/plots/u_ff/elbow"]
    assert colours["/plots/u_fb/shoulder"] == colours["/plots/u_ff/shoulder"]
