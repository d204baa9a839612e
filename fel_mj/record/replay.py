"""Replay a run's MCAP log in Rerun: Rerun's own MCAP importer, plus the prepared views.

Rerun's importer (``rerun mcap convert``) turns the log into the robot of its URDF moving on
``/tf``, the joint plots of ``/joint_states``, the pen paths and the text log of ``/rosout``.
The replay adds only what the importer cannot know (:func:`~fel_mj.record.rerun_views.log_views`):
the blueprint, and the entities derived from the run — each trial's trace in its colour and
its metrics, the baselines' RMS, the learner's torques and the pen error at the view rate (the
importer keeps ``fel_mj_msgs`` messages as structs), the final parameters. Both share the
run's application and recording id (:func:`~fel_mj.record.rerun_views.rerun_ids`), so Rerun
holds them as one recording.

A run leaves those views next to its log (``run.views.rrd``, written by :class:`ReplayViews`
at the run's end from the segments it saw); then ``fel-mj replay --save`` runs no Python
viewer code at all: Rerun's importer converts the log and ``rerun rrd merge`` adds the views.
For a log without them (written by an older version, recovered after a crash, or with
``--no-views``), :func:`replay` derives them from the log itself
(:func:`view_data`). ``rerun run.mcap`` shows the importer's part alone, with no project code.

Timelines: the importer's ``message_log_time`` (a duration from the run's start, or a
timestamp for a log stamped from the wall clock) and ``trial``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from typing import TYPE_CHECKING, Any

from fel_mj.errors import ConfigError, LogFormatError
from fel_mj.record.checks import check_new_file_path, check_view_rate, check_viewer_url, viewer_listening

if TYPE_CHECKING:  # the replay of a log with its views imports nothing but mcap (a fast command)
    from fel_mj.arm.types import RunInfo, RunSummary, TrialData
    from fel_mj.record.mcap_reader import RunLog
    from fel_mj.record.rerun_views import ViewData

__all__ = ["replay", "view_data", "ReplayViews", "VIEWS_FILE", "has_display", "rerun_executable"]

#: The prepared views a run leaves next to its log.
VIEWS_FILE = "run.views.rrd"
#: Longest wait [s] for the recording to reach a viewer (a viewer that went away).
FLUSH_TIMEOUT_S = 10.0
#: Longest run [s] of Rerun's importer or merge.
CONVERT_TIMEOUT_S = 600.0
#: The topics the derived entities come from (the rest is the importer's).
VIEW_TOPICS = ("/pen/trace", "/pen/reference", "/fel/internals", "/fel/baselines")


def has_display() -> bool:
    """True when a GUI can open (an X11 or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str:
    """The ``rerun`` binary of the installed rerun-sdk (``RERUN_CLI_PATH`` overrides it), else the one on PATH."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    spec = importlib.util.find_spec("rerun_cli")  # the binary itself: no Python wrapper to start first
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        exe = os.path.join(folder, "rerun.exe" if os.name == "nt" else "rerun")
        if os.path.isfile(exe) and os.access(exe, os.X_OK):
            return exe
    exe = shutil.which("rerun")
    if exe is None:
        raise ConfigError("Rerun's command-line tool is missing (the rerun-sdk package installs it); "
                          "reinstall rerun-sdk")
    return exe


# --- the views, from a log or from a run as it goes ----------------------------------------

def _trial_metrics(log: "RunLog") -> dict[int, dict[str, float]]:
    """Per trial number (from 1): its metrics, from the ``trials.json`` attachment (format 3 counts from 1)."""
    shift = 0 if log.meta["log_format"] == "fel_mj-mcap/3" else 1
    rows = json.loads(log.attachments.get("trials.json", b"[]") or b"[]")
    return {int(m["trial"]) + shift: {k: float("nan") if v is None else float(v) for k, v in m.items() if k != "trial"}
            for m in rows}


def view_data(log: RunLog, view_rate_hz: float | None = None) -> ViewData:
    """What the prepared views show, derived from a log.

    From a log of format 3: the pen paths (``/pen/trace``, ``/pen/reference``), the time series
    (``/fel/internals``), the baselines (``/fel/baselines``), the metrics (``trials.json``) and the
    parameters (``params.npz``); from older formats (or a log without ``trials.json``), from the
    full-rate segments (``log.segments`` must have been read).

    Parameters
    ----------
    log : RunLog
    view_rate_hz : float, optional
        Rate of the time series [Hz], at most the log's view rate (default: the log's).
    """
    import numpy as np

    from fel_mj.record.rerun_views import TrialView, ViewData

    meta = log.meta
    nj = len(meta["joint_names"])
    data = ViewData(tuple(meta["joint_names"]), tuple(meta.get("link_lengths", (0.25, 0.22))), meta.get("pen_z", 0.0),
                    meta["stamp_origin_ns"] if meta.get("stamps") == "wall" else None,
                    baselines={k: b.metrics["pen_error_rms_mm"] for k, b in log.baselines.items()
                               if b.metrics and "pen_error_rms_mm" in b.metrics},
                    params=log.params)
    rate = float(meta.get("view_rate_hz", 0.0) or 0.0)
    extra = max(1, int(round(rate / view_rate_hz))) if view_rate_hz and rate and view_rate_hz < rate else 1
    it = log.internals
    metrics = _trial_metrics(log)
    if "pen_error" in it and it["t"].size and metrics:
        refs = dict(log.pen_references)
        write = it["phase"] == 1
        for number, pts in log.pen_traces:
            rows = np.flatnonzero(write & (it["trial"] == number))
            t0, t1 = (float(it["t"][rows[0]]), float(it["t"][rows[-1]])) if rows.size else (np.nan, np.nan)
            data.trials.append(TrialView(number, t0, t1, pts[:, :2], refs.get(number, np.zeros((0, 3)))[:, :2],
                                         metrics.get(number, {})))
        sl = slice(None, None, extra)
        data.series = {"t": it["t"][sl], "pen_error_mm": 1e3 * it["pen_error"][sl], "u_ff": it["u_ff"][sl],
                       "u_fb": it["u_fb"][sl], "e": it["e"][sl], "param_norm": it["param_norm"][sl]}
        return data
    step = max(1, int(meta.get("view_stride", 1))) * extra
    for s in log.trials:
        a = s.arrays
        data.trials.append(TrialView(s.trial, float(a["t"][0]), float(a["t"][-1]), a["pen"][::step],
                                     a["pen_ref"][::step], dict(s.metrics or {})))
    segs = log.segments
    if segs:
        cat = lambda name: np.concatenate([s.arrays[name][::step] for s in segs])  # noqa: E731
        pen, ref = cat("pen"), cat("pen_ref")
        data.series = {"t": cat("t"), "pen_error_mm": 1e3 * np.hypot(pen[:, 0] - ref[:, 0], pen[:, 1] - ref[:, 1]),
                       "u_ff": cat("tau_ff").reshape(-1, nj), "u_fb": cat("tau_fb").reshape(-1, nj),
                       "e": cat("e").reshape(-1, nj), "param_norm": cat("param_norm")}
    return data


class ReplayViews:
    """Writes ``run.views.rrd``, the prepared views of the run, at its end (a :class:`~fel_mj.arm.types.RunListener`).

    It keeps, per segment, what the views show at the log's view rate (the values the log's
    ``/fel/internals``, ``/pen/trace`` and ``/pen/reference`` hold), and writes them at the run's
    end with the stamps and ids of the log written by ``mcap`` beside it. ``fel-mj replay``
    merges the file with Rerun's import of the log.

    Parameters
    ----------
    path : path
        The file to write (``run_dir/run.views.rrd``); it must not exist.
    mcap : McapRunWriter
        The run's log writer (its stamps and view rate).
    """

    def __init__(self, path: str | os.PathLike[str], mcap: Any) -> None:
        self.path = check_new_file_path(os.fspath(path), "the views file")
        self.mcap = mcap
        self.data: ViewData | None = None
        self._series: list[dict[str, np.ndarray]] = []

    def on_run_start(self, info: RunInfo) -> None:
        from fel_mj.record.rerun_views import ViewData

        self.info = info
        self.data = ViewData(tuple(info.joint_names), tuple(float(x) for x in info.link_lengths))

    def on_baseline(self, kind: str, seg: TrialData) -> None:
        if seg.metrics is not None and self.data is not None:
            self.data.baselines[str(kind)] = float(seg.metrics.pen_error_rms_mm)

    def on_segment(self, seg: TrialData) -> None:
        import numpy as np

        from fel_mj.record.mcap_writer import decimation_indices
        from fel_mj.record.rerun_views import TrialView

        if self.data is None:
            return
        idx = decimation_indices(seg.n_steps, getattr(self.mcap, "stride", 1))
        pen, ref = np.asarray(seg.pen)[idx], np.asarray(seg.pen_ref)[idx]
        t = np.asarray(seg.t)[idx]
        self._series.append({"t": t, "pen_error_mm": 1e3 * np.hypot(pen[:, 0] - ref[:, 0], pen[:, 1] - ref[:, 1]),
                             "u_ff": np.asarray(seg.tau_ff)[idx], "u_fb": np.asarray(seg.tau_fb)[idx],
                             "e": np.asarray(seg.e)[idx], "param_norm": np.asarray(seg.param_norm)[idx]})
        if seg.phase == "write":
            # float32 on the way, as the log's point clouds hold them
            self.data.trials.append(TrialView(int(seg.index) + 1, float(t[0]), float(t[-1]),
                                              pen.astype("<f4").astype(float), ref.astype("<f4").astype(float),
                                              seg.metrics.as_dict() if seg.metrics is not None else {}))
        if seg.params:
            self.data.params = {k: np.array(v) for k, v in dict(seg.params).items()}

    def on_event(self, t: float, level: str, message: str) -> None:
        pass

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None:
        if self.data is None or not self.data.trials or getattr(self.mcap, "_w", None) is None:
            return  # no trial, or no log to merge with
        try:
            self._write(summary)
        except Exception as exc:  # a listener must not raise out of on_run_end; the log is complete anyway
            print(f"fel_mj: warning: the prepared views {self.path} were not written ({type(exc).__name__}: {exc}); "
                  f"fel-mj replay derives them from the log", file=sys.stderr)

    def _write(self, summary: RunSummary | None) -> None:
        import numpy as np
        import rerun as rr

        from fel_mj.record.rerun_views import log_views, rerun_ids

        d = self.data
        m = self.mcap
        d.pen_z = float(getattr(m, "pen_z", 0.0))
        d.origin_ns = m.origin_ns if getattr(m, "stamps", "sim") == "wall" else None
        if summary is not None and summary.params:
            d.params = {k: np.array(v) for k, v in dict(summary.params).items()}
        if self._series:
            d.series = {k: np.concatenate([s[k] for s in self._series]) for k in self._series[0]}
        app, rid = rerun_ids(self.info.task, self.info.run_dir)
        rec = rr.RecordingStream(app, recording_id=rid)
        tmp = f"{self.path}.part"
        try:
            rec.set_sinks(rr.FileSink(tmp))
            rec.send_blueprint(log_views(rec, d), make_active=True, make_default=True)
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            rec.disconnect()
            os.replace(tmp, self.path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)


# --- the replay ----------------------------------------------------------------------------

def _head(path: str) -> tuple[dict[str, str], set[str]]:
    """The raw ``fel_mj`` metadata record of a log and the names of its attachments (mcap alone: quick).

    Raises
    ------
    LogFormatError
        Not a fel_mj run log.
    """
    from mcap.reader import make_reader

    from fel_mj.record._mcapfile import LOG_FORMAT, READABLE_LOG_FORMATS, check_mcap_file

    from fel_mj.record._mcapfile import check_chunks

    p = check_mcap_file(path)
    try:
        with open(p, "rb") as f:
            r = make_reader(f)
            records = {m.name: dict(m.metadata) for m in r.iter_metadata()}
            meta = records.get("fel_mj")
            summary = r.get_summary()
            names = {a.name for a in summary.attachment_indexes} if summary is not None else set()
            if meta is not None and meta.get("log_format") in READABLE_LOG_FORMATS:
                _check_received(p, meta, records.get("config"), r)
        if summary is not None:
            check_chunks(p, summary)  # Rerun's importer checks none: a flipped bit must not reach the viewer
    except LogFormatError:
        raise
    except Exception as exc:  # the full reader below says what is wrong, in its words
        from fel_mj.record.mcap_reader import read_run

        read_run(p, topics=())
        raise LogFormatError(f"{p} cannot be read ({type(exc).__name__}: {exc})") from None
    if meta is None or meta.get("log_format") not in READABLE_LOG_FORMATS:
        raise LogFormatError(f"{p} is an MCAP file but not a fel_mj run log (no '{LOG_FORMAT}' metadata record)")
    return meta, names


def _check_received(p: str, meta: dict[str, str], config: dict[str, str] | None, reader) -> None:
    """What a received log hands this machine, checked before anything runs or is written: its metadata
    (a zero dt or view stride), its config record, and its attachments (the MJCF, which must read no other
    file; the parameters, bounded by their headers; the trials' metrics).

    Raises
    ------
    LogFormatError
        One line naming the entry and what is accepted.
    """
    from fel_mj.record._mcapfile import check_mjcf_attachment, decode_log_metadata

    decode_log_metadata(meta, p)
    cfg = {}
    if config is not None:
        try:
            cfg = json.loads(config.get("json", "{}"))
        except (ValueError, RecursionError):
            cfg = None
        if not isinstance(cfg, dict):
            raise LogFormatError(f"{p}: its config record is not a JSON object (a damaged or crafted log)")
    model = meta.get("model_file")
    for att in reader.iter_attachments():
        if att.name == "params.npz":
            from fel_mj.record.mcap_reader import read_params_attachment

            read_params_attachment(att.data, cfg, p)
        elif att.name == "trials.json":
            _check_trials_json(att.data, p)
        elif model and att.name == model or att.name.endswith(".xml"):
            check_mjcf_attachment(bytes(att.data), att.name, p)


def _check_trials_json(data: bytes, p: str) -> None:
    """The ``trials.json`` attachment: a JSON list of objects, each with an integer ``trial`` and numbers."""
    try:
        rows = json.loads(bytes(data) or b"[]")
    except (ValueError, RecursionError):
        rows = None
    ok = isinstance(rows, list) and all(
        isinstance(m, dict) and isinstance(m.get("trial"), int) and not isinstance(m.get("trial"), bool)
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) or v is None for k, v in m.items())
        for m in rows)
    if not ok:
        raise LogFormatError(f"{p}: its trials.json attachment is not a JSON list of per-trial metrics "
                             f"({{\"trial\": N, name: number, ...}}) (a damaged or crafted log)")


def _refused(what: str, path: str, err: bytes | None) -> LogFormatError:
    last = (err or b"").decode(errors="replace").strip().splitlines()
    return LogFormatError(f"{what} refused {path}: {last[-1] if last else 'no output'}")


def _convert_and_merge(convert: list[str], converted: str, merge: list[str], views: str, out: str, path: str) -> None:
    """``rerun mcap convert`` piped into ``rerun rrd merge`` with the views (both at once where the system
    names standard input as a file), else one after the other through ``converted``."""
    if os.path.exists("/dev/stdin"):
        with tempfile.TemporaryFile() as conv_err, tempfile.TemporaryFile() as merge_err:
            conv = subprocess.Popen(convert[:convert.index("-o")] + convert[convert.index("-o") + 2:],
                                    stdout=subprocess.PIPE, stderr=conv_err)
            try:
                mrg = subprocess.run([*merge, "/dev/stdin", views, "-o", out], stdin=conv.stdout,
                                     stdout=subprocess.DEVNULL, stderr=merge_err, timeout=CONVERT_TIMEOUT_S)
                conv.stdout.close()
                conv.wait(timeout=CONVERT_TIMEOUT_S)
            finally:
                if conv.poll() is None:
                    conv.kill()
                    conv.wait()
            if conv.returncode != 0:
                conv_err.seek(0)
                raise _refused("Rerun's MCAP importer", path, conv_err.read())
            if mrg.returncode != 0:
                merge_err.seek(0)
                raise _refused("rerun rrd merge", views, merge_err.read())
        return
    for cmd, what in ((convert, "Rerun's MCAP importer"), ([*merge, converted, views, "-o", out], "rerun rrd merge")):
        r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=CONVERT_TIMEOUT_S)
        if r.returncode != 0:
            raise _refused(what, path, r.stderr)


def replay(path: str | os.PathLike[str], *, save: str | None = None, connect: str | None = None,
           spawn: bool | None = None, view_rate_hz: float | None = None) -> str:
    """Build a Rerun recording of a run's log and send it where asked.

    Parameters
    ----------
    path : path
        The run's ``.mcap`` log.
    save : str, optional
        Write an ``.rrd`` file here (never overwriting; works headless).
    connect : str, optional
        gRPC URL of a running viewer (``rerun+http://127.0.0.1:9876/proxy``; "" for the default).
    spawn : bool, optional
        Spawn a viewer. Default: when neither ``save`` nor ``connect`` is given and a
        display exists. Never spawns without a display.
    view_rate_hz : float, optional
        Rate of the derived time-series plots [Hz], at most the log's view rate (default: the
        log's). Derives the views from the log, even when the run left them.

    Returns
    -------
    str
        What was done, one line (for the command to print).

    Raises
    ------
    LogFormatError
        The log cannot be read (see :func:`~fel_mj.record.mcap_reader.read_run`), or Rerun's
        importer refused it.
    ConfigError
        A bad option (``save`` exists or its folder does not, a view rate that is not
        finite and >= 0, a URL that is no Rerun URL or where no viewer listens,
        ``spawn`` without a display), or the recording did not reach the viewer.
    """
    # every option is checked before the log is read or a file or connection is opened
    view_rate_hz = check_view_rate(view_rate_hz)
    if save is not None:
        save = check_new_file_path(save, "--save-rrd")
    if connect is not None:
        connect = check_viewer_url(connect)
    if spawn and not has_display():
        raise ConfigError("no display to spawn a viewer on; use --save-rrd out.rrd (then `rerun out.rrd`) "
                          "or --connect to a running viewer")
    from fel_mj.record._mcapfile import check_mcap_file

    p = check_mcap_file(path)
    if spawn is None:
        spawn = save is None and connect is None and has_display()
    if save is None and connect is None and not spawn:
        raise ConfigError(f"no display: nothing to show {p} on; use --save-rrd out.rrd and open it with "
                          f"`rerun out.rrd`, or open the log directly with `rerun {p}`")
    if connect is not None and not viewer_listening(connect):
        raise ConfigError(f"no Rerun viewer is listening at {connect}; start one (`rerun`) first, "
                          f"or use --save-rrd out.rrd")
    meta, attachments = _head(p)  # a fel_mj log, before anything runs
    if "rerun_recording_id" in meta:
        app, rid = meta["rerun_application_id"], meta["rerun_recording_id"]
    else:  # an older log
        from fel_mj.record.rerun_views import rerun_ids

        app, rid = rerun_ids(meta.get("task", "run"), os.path.dirname(os.path.abspath(p)))
    views = os.path.join(os.path.dirname(os.path.abspath(p)), VIEWS_FILE)
    use_views = view_rate_hz is None and "rerun_recording_id" in meta and os.path.isfile(views)
    work = tempfile.mkdtemp(prefix="fel_mj_replay_")
    converted = os.path.join(work, "import.rrd")
    exe = rerun_executable()
    convert = [exe, "mcap", "convert", p, "-o", converted,
               "--timeline-type", "timestamp" if meta.get("stamps") == "wall" else "duration",
               "--application-id", app, "--recording-id", rid]
    tmp = None if save is None else f"{save}.part"
    n_trials = None
    how = "the run's prepared views" if use_views else "views derived from the log"
    try:
        if use_views and save is not None and not spawn and connect is None:
            # no viewer code in this process: Rerun's importer, then Rerun's merge of the two recordings
            _convert_and_merge(convert, converted, [exe, "rrd", "merge"], views, tmp, p)
            os.replace(tmp, save)
        else:
            proc = subprocess.Popen(convert, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            try:  # the importer runs while this process reads the log and imports the SDK
                n_trials = _stream(p, meta, "trials.json" in attachments, proc, converted,
                                   views if use_views else None, tmp, spawn, connect, app, rid, view_rate_hz)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
            if tmp is not None:
                os.replace(tmp, save)
    finally:
        shutil.rmtree(work, ignore_errors=True)
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)
    done = []
    if save is not None:
        done.append(f"saved {save} (open it with: rerun {save})")
    if connect is not None:
        done.append(f"streamed to {connect}")
    if spawn:
        done.append("sent to a spawned viewer")
    trials = f"{n_trials} trials; " if n_trials else ""
    return f"{p}: {trials}Rerun's MCAP importer and {how}; " + "; ".join(done)


def _stream(p, meta, has_trials, proc, converted, views, tmp, spawn, connect, app, rid,
            view_rate_hz) -> int | None:
    """The recording through the SDK: the importer's part, then the views (the run's, or derived here)."""
    from fel_mj.record.mcap_reader import read_run
    from fel_mj.record.rerun_views import log_views

    log = None
    if views is None:  # a log of format 3 with its trials' metrics needs only its small topics
        small = meta["log_format"] == "fel_mj-mcap/3" and has_trials
        log = read_run(p, topics=VIEW_TOPICS if small else None)
    import rerun as rr

    err = proc.communicate(timeout=CONVERT_TIMEOUT_S)[1]
    if proc.returncode != 0 or not os.path.exists(converted):
        raise _refused("Rerun's MCAP importer", p, err)
    rec = rr.RecordingStream(app, recording_id=rid)
    try:
        sinks = []
        if tmp is not None:
            sinks.append(rr.FileSink(tmp))
        if spawn:
            rec.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        rec.set_sinks(*sinks)
    except RuntimeError as exc:  # the SDK's error for a sink it cannot open
        raise ConfigError(f"cannot open the Rerun output: {str(exc).splitlines()[0]}") from None
    data = None
    try:
        rec.log_file_from_path(converted)  # the importer's recording, into this one
        if views is not None:
            rec.log_file_from_path(views)
        else:
            data = view_data(log, view_rate_hz)
            rec.send_blueprint(log_views(rec, data), make_active=True, make_default=True)
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)  # bounded: a viewer that went away must not hang
    except RuntimeError as exc:
        rec.disconnect()
        kept = "" if tmp is None else " (the file was written)"
        raise ConfigError(f"the recording did not reach the viewer ({str(exc).splitlines()[0]}){kept}") from None
    rec.disconnect()
    return len(data.trials) if data is not None else None
