"""The MCAP log of the paper reproductions: ``reproduce.mcap`` in the reproduce run folder.

One file per ``fel-mj reproduce`` call, a ROS 2 bag in MCAP as the arm's ``run.mcap`` is
(profile ``ros2``, ``ros2msg`` schemas, CDR messages, rosbag2's ``offered_qos_profiles`` and
``topic_type_hash`` on every channel, a ``rosbag2`` metadata record), ZSTD-compressed,
chunked (128 KiB), indexed, with a summary. Written incrementally by :class:`LtiLogWriter`
(a chunk is closed after every reproduction, so a crash keeps the reproductions already
done: ``fel-mj recover`` reads every complete chunk), or in one call by
:func:`write_reproductions`. It has no ``/clock``: its runs each start at 0.

Time base
---------
The log time is the simulation time of each run [ns], starting at 0 for every run: no
offsets. Runs are told apart by their topic, and a viewer's time cursor at 37 s shows
every run at its own 37 s (the papers' figures use the same axis). Open the file in
Rerun with ``rerun mcap convert --timeline-type duration`` (else 0 shows as 1970).

Topics
------
======================================  ======================  ===============================================
topic                                   schema                  what
======================================  ======================  ===============================================
``/<reproduction>/<field path>``        ``LtiSample``           one message per kept sample of one simulation
                                                                (a FelResult or AfResult found in the result:
                                                                e.g. ``/miyamura2002_fig3/learning``,
                                                                ``/sugimoto_section5/fel_noisy/2/runs/1/result``,
                                                                ``/wongsura_fig8/runs/af_disturbed``)
``/claims``                             ``Log``                 one per claim row: info = agrees, warning = a
                                                                documented finding, error = an unexplained
                                                                disagreement (or a reproduction that raised);
                                                                ``name`` (and the text's prefix) = the
                                                                reproduction; stamped at the end
                                                                of that reproduction's longest run
======================================  ======================  ===============================================

``LtiSample`` is ``fel_mj_msgs/msg/LtiSample`` (``ros2/fel_mj_msgs/msg/LtiSample.msg``), ``Log``
``rcl_interfaces/msg/Log`` (its ``name`` the reproduction). ``LtiSample`` fields: ``t`` [s]
(the sample time, also the log time), ``r``,
``target`` (FelResult only: W r with a prefilter, else r), ``y``, ``e``, ``u_ff``, ``u_fb``
(each ``m`` values), ``theta_norm`` (Frobenius norm of the whole Theta(t_k), ``m x l``),
``theta`` (Theta(t_k) row-major, when ``m l <= 32``), and for an AfResult ``u``, ``a``, ``d``
(``m`` values each) and ``af_on``. Samples are kept every ``stride`` steps, with
``stride = max(1, round(1 / (rate_hz dt)))`` (every sample with ``rate_hz = 0``), always with
the last one; the channel metadata states ``dt``, ``stride``, ``n_samples``, ``m``, ``l``.

Metadata records: ``fel_mj`` (log format, version, git commit, the planned reproduction
names, ``rate_hz``, the time base), ``reproduction/<name>`` per reproduction (title,
``rows`` and ``settings`` as JSON, its topics, status, run time), ``run_end`` (the
completed names, status). Attachments: each reproduction's figure, ``<name>.png``.

Viewers
-------
Foxglove plots the fields directly (``/wongsura_fig8/runs/af_disturbed.y[0]`` in a Plot
panel; ``/claims`` in a Log panel), rosbags reads every message with no project code. Rerun
turns ``/claims`` into a TextLog on its own, but imports ``LtiSample`` as a queryable struct,
not as plots; :func:`write_rerun_blueprint`
writes ``reproduce.rbl``, which maps the fields onto time-series views (one tab per
reproduction): ``rerun reproduce.rbl reproduce.mcap``, or with durations for times,
``rerun mcap convert --timeline-type duration --application-id reproduce reproduce.mcap
-o reproduce.rrd`` then ``rerun reproduce.rbl reproduce.rrd``.

Size and cost (``reproduce.py all``, measured December 2026): at the default 50 Hz,
81 266 messages, 8.7 MB with the figures (7.5 MB without), written in 0.2 s; 200 Hz gives
33 MB, every sample 97 MB. The blueprint is 2.1 MB and takes 0.5 s.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
from typing import Any, Iterable, Mapping

import numpy as np

from fel_mj.errors import ConfigError
from fel_mj.lti.anti_fluctuator import AfResult
from fel_mj.lti.simulate import FelResult
from fel_mj.record import schemas
from fel_mj.record.checks import DEFAULT_LTI_RATE_HZ, check_view_rate
from fel_mj.record.mcap_writer import CHUNK_SIZE, ROS_DISTRO, RecordBlock, _batch_writer_class, decimation_indices

__all__ = ["LtiLogWriter", "write_reproductions", "write_rerun_blueprint", "find_runs", "sample_layout",
           "LTI_LOG_FORMAT", "DEFAULT_RATE_HZ", "THETA_MAX_ENTRIES", "CLAIMS_TOPIC", "SCHEMA_NAME"]

#: Written into the ``fel_mj`` metadata record. Format 2 (ROS 2: ``fel_mj_msgs/msg/LtiSample`` and
#: ``rcl_interfaces/msg/Log``) replaced format 1 (protobuf ``fel_mj.LtiSample`` and ``foxglove.Log``).
LTI_LOG_FORMAT = "fel_mj-lti-mcap/2"
#: Default rate of the kept samples [Hz of simulation time] (held in fel_mj.record.checks). 50 Hz
#: keeps 002's 50 ms step whole, keeps every 10th sample of 000's 2 ms and every 20th of 001's 1 ms:
#: the fastest reference component (000's 4.5 rad/s, 0.72 Hz) still gets about 70 samples a period.
DEFAULT_RATE_HZ = DEFAULT_LTI_RATE_HZ
#: Theta's entries are logged one by one when there are at most this many (``m l``).
THETA_MAX_ENTRIES = 32
CLAIMS_TOPIC = "/claims"
SCHEMA_NAME = schemas.LTI_SAMPLE
#: The component Rerun's importer makes of a sample (its ROS 2 reflection of the message).
RERUN_COMPONENT = "fel_mj_msgs.msg.LtiSample:message"

#: LtiSample's fields, in order: kind "d" = float64, "v" = float64[] (its width fixed per channel:
#: m, or m l for theta; 0 when the run has no such signal), "b" = bool.
_FIELDS: dict[str, str] = {
    "t": "d", "r": "v", "target": "v", "y": "v", "e": "v", "u_ff": "v", "u_fb": "v", "theta_norm": "d",
    "theta": "v", "u": "v", "a": "v", "d": "v", "af_on": "b",
}


# --- the sample's fixed layout ------------------------------------------------------------

def sample_layout(widths: Mapping[str, int]) -> schemas.FixedLayout:
    """The fixed byte layout of ``fel_mj_msgs/msg/LtiSample`` for a channel's array widths.

    Parameters
    ----------
    widths : mapping of str to int
        Field name -> number of values (1 for the scalar fields ``t``, ``theta_norm``,
        ``af_on``); a field not given is empty (0 values). Column ``i`` of an array field ``x``
        is the layout field ``x_i``.

    Notes
    -----
    The template is serialized by rosbags (:func:`fel_mj.record.schemas.serialize`) with a
    sentinel in every numeric place; ``af_on``, one byte, is the message's last.
    """
    T = schemas.typestore().types
    fields: dict[str, str] = {}
    for name, kind in _FIELDS.items():
        if kind == "d" and name in widths:
            fields[name] = "<f8"
        elif kind == "v":
            for i in range(int(widths.get(name, 0))):
                fields[f"{name}_{i}"] = "<f8"

    def make(v):
        arrays = {name: np.array([v[f"{name}_{i}"] for i in range(int(widths.get(name, 0)))], dtype=float)
                  for name, kind in _FIELDS.items() if kind == "v"}
        return T[SCHEMA_NAME](t=v.get("t", 0.0), theta_norm=v.get("theta_norm", 0.0), af_on="af_on" in widths,
                              **arrays)

    lay = schemas._find_layout(make, SCHEMA_NAME, fields)
    if "af_on" in widths:
        return schemas.FixedLayout(template=lay.template, fields={**lay.fields, "af_on": (lay.size - 1, "u1")})
    return lay


# --- finding the simulations in a result ---------------------------------------------------

def find_runs(result: Any, max_depth: int = 8) -> list[tuple[str, FelResult | AfResult]]:
    """Every FelResult / AfResult held by a reproduction's result, with its field path.

    Walks dataclass fields, dicts (by key), lists and tuples (by index), depth first in
    field order; a path is the names joined by ``/`` (``"fel_noisy/2/runs/1/result"``).

    Parameters
    ----------
    result : object
        A reproduction's result (e.g. :class:`~fel_mj.lti.experiments.wongsura.WongsuraResult`).
    max_depth : int
        Deepest nesting searched.

    Returns
    -------
    list of (str, FelResult or AfResult)
    """
    out: list[tuple[str, Any]] = []
    seen: set[int] = set()

    def walk(obj: Any, path: tuple[str, ...], depth: int) -> None:
        if isinstance(obj, (FelResult, AfResult)):
            if id(obj) not in seen:  # the same simulation held twice is logged once
                seen.add(id(obj))
                out.append(("/".join(path), obj))
            return
        if depth >= max_depth or isinstance(obj, (str, bytes, np.ndarray)):
            return
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            for f in dataclasses.fields(obj):
                walk(getattr(obj, f.name, None), path + (f.name,), depth + 1)
        elif isinstance(obj, Mapping):
            for k, v in obj.items():
                walk(v, path + (str(k),), depth + 1)
        elif isinstance(obj, (list, tuple)):
            for i, v in enumerate(obj):
                walk(v, path + (str(i),), depth + 1)

    walk(result, (), 0)
    return out


def _topic(name: str, path: str) -> str:
    safe = "/".join(p.replace(" ", "_") for p in path.split("/") if p)
    return f"/{name}/{safe}" if safe else f"/{name}"


def _dt(res: FelResult | AfResult) -> float:
    dt = float(getattr(res, "dt", 0.0) or 0.0)
    if dt <= 0 and res.t.size > 1:
        dt = float(np.median(np.diff(res.t)))
    return dt


def _stride(dt: float, rate_hz: float) -> int:
    if rate_hz <= 0 or dt <= 0:
        return 1
    return max(1, int(round(1.0 / (rate_hz * dt))))


def _ns(t: np.ndarray) -> np.ndarray:
    return np.maximum(np.round(np.asarray(t, dtype=float) * 1e9), 0).astype(np.int64)


def _json(obj: Any) -> str:
    """JSON of rows or settings: arrays as lists, complex as [re, im], anything else by str()."""

    def default(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            if np.iscomplexobj(x):
                return np.stack([x.real, x.imag], axis=-1).tolist()
            return x.tolist()
        if isinstance(x, (np.floating, np.integer, np.bool_)):
            return x.item()
        if isinstance(x, complex):
            return [x.real, x.imag]
        if isinstance(x, pathlib.Path):
            return str(x)
        return str(x)

    def clean(x: Any) -> Any:  # NaN and inf are not JSON: say them as strings
        if isinstance(x, float) and not math.isfinite(x):
            return str(x)
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(json.loads(json.dumps(obj, default=default))), allow_nan=False)


def _row_status(row: Any) -> tuple[str, str]:
    """(level, status word) of a claim row."""
    if row.ok:
        return "info", "yes"
    if getattr(row, "finding", ""):
        return "warning", "NO (finding)"
    return "error", "NO"


# --- the writer ----------------------------------------------------------------------------

class LtiLogWriter:
    """Writes the reproductions of one ``reproduce.py`` call to one MCAP file, one at a time.

    Parameters
    ----------
    path : path
        The file to create (``<run folder>/reproduce.mcap``); it must not exist (opened
        ``"xb"``: a log is never overwritten).
    metadata : mapping of str to str, optional
        Extra entries of the ``fel_mj`` metadata record; ``version`` and ``git_commit``
        default to the installed fel_mj's and this work tree's.
    names : iterable of str, optional
        The reproductions that are planned (written into the ``fel_mj`` record).
    rate_hz : float
        Rate of the kept samples [Hz of simulation time]; 0 = every sample.
    chunk_size : int
        MCAP chunk size [bytes] before compression.

    Raises
    ------
    ConfigError
        A bad ``rate_hz``, or the file exists or cannot be created.

    Examples
    --------
    >>> with LtiLogWriter(run_dir / "reproduce.mcap", names=["wongsura_fig5"]) as log:  # doctest: +SKIP
    ...     log.add("wongsura_fig5", result, figure=run_dir / "wongsura_fig5.png")
    """

    def __init__(self, path: str | os.PathLike[str], *, metadata: Mapping[str, Any] | None = None,
                 names: Iterable[str] = (), rate_hz: float = DEFAULT_RATE_HZ,
                 chunk_size: int = CHUNK_SIZE) -> None:
        rate = check_view_rate(rate_hz, "rate_hz")
        if rate is None:
            raise ConfigError("rate_hz must be a rate >= 0 Hz (0 = every sample), got None")
        self.rate_hz = float(rate)
        self.path = os.fspath(path)
        meta = {"log_format": LTI_LOG_FORMAT, "rate_hz": repr(self.rate_hz),
                "time_base": "log time = simulation time of each run from 0; runs are told apart by topic",
                "reproductions": json.dumps(list(names))}
        extra = {str(k): str(v) for k, v in dict(metadata or {}).items() if v is not None}
        meta.update(self._default_identity(need_commit="git_commit" not in extra))
        meta.update(extra)
        try:
            self._file = open(self.path, "xb")
        except FileExistsError:
            raise ConfigError(f"{self.path} already exists; a log is never overwritten") from None
        except OSError as exc:
            raise ConfigError(f"cannot create {self.path}: {exc.strerror or exc}") from None
        try:
            w = _batch_writer_class()(self._file, int(chunk_size))
            w.start(profile="ros2", library=f"fel_mj {meta.get('version', '')}".strip())
            self._schema = w.register_schema(SCHEMA_NAME, "ros2msg", schemas.SCHEMAS[SCHEMA_NAME].encode())
            log_schema = w.register_schema(schemas.ROS_LOG, "ros2msg", schemas.SCHEMAS[schemas.ROS_LOG].encode())
            self._claims = w.register_channel(CLAIMS_TOPIC, "cdr", log_schema,
                                              _ros2_channel_meta(schemas.ROS_LOG, latched=True, depth=1000))
            w.add_metadata("fel_mj", meta)
            w.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
            w.flush()
        except BaseException:
            self._file.close()
            os.remove(self.path)  # nothing half-written is left behind
            raise
        self._w = w
        self._topics: set[str] = {CLAIMS_TOPIC}
        #: reproduction -> [(topic, kind "FelResult"/"AfResult", m)], in writing order
        self.channels: dict[str, list[tuple[str, str, int]]] = {}
        self._done: list[str] = []
        self._failed: list[str] = []
        self._finished = False
        self.message_count = 0

    @staticmethod
    def _default_identity(need_commit: bool = True) -> dict[str, str]:
        from fel_mj import __version__
        from fel_mj.runs import git_commit

        out = {"version": str(__version__)}
        commit = git_commit() if need_commit else None
        if commit:  # absent, not "", when unknown
            out["git_commit"] = commit
        return out

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> "LtiLogWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(error=exc)

    # -- writing -----------------------------------------------------------------------------
    def add(self, name: str, result: Any, *, figure: str | os.PathLike[str] | None = None,
            seconds: float | None = None) -> list[str]:
        """Log one finished reproduction: its runs, claim rows, settings and figure.

        Parameters
        ----------
        name : str
            The reproduction's name (the topic prefix).
        result : object
            Its result: ``.title``, ``.rows`` (ClaimRow), optionally ``.settings``; every
            FelResult / AfResult inside (:func:`find_runs`) becomes a topic.
        figure : path, optional
            The PNG to attach as ``<name>.png``.
        seconds : float, optional
            Its wall-clock run time [s] (metadata only).

        Returns
        -------
        list of str
            The topics written.
        """
        self._check_open()
        name = self._check_name(name)
        png = None
        if figure is not None:  # read before anything is written: a bad figure leaves no half entry
            try:
                png = pathlib.Path(figure).read_bytes()
            except OSError as exc:
                raise ConfigError(f"cannot read the figure {figure}: {exc.strerror or exc}") from None
        runs = find_runs(result)
        topics = []
        t_end = 0
        for path, res in runs:
            topic = _topic(name, path)
            if topic in self._topics:
                raise ConfigError(f"topic {topic} is already in {self.path}; reproduction names must be unique")
            self._write_run(topic, path, res)
            topics.append(topic)
            self.channels.setdefault(name, []).append((topic, type(res).__name__, int(res.r.shape[1])))
            t_end = max(t_end, int(_ns(res.t[-1:])[0]) if res.t.size else 0)
        rows = list(getattr(result, "rows", []) or [])
        for row in rows:
            level, status = _row_status(row)
            text = f"{name}: {row.claim} | paper: {row.paper} | measured: {row.measured} | {status}"
            if getattr(row, "finding", "") and not row.ok:
                text += f" | finding: {row.finding}"
            self._log(t_end, level, text, name)
        failed = any(not r.ok and not getattr(r, "finding", "") for r in rows)
        found = any(not r.ok and getattr(r, "finding", "") for r in rows)
        status = "failed" if failed else ("finding" if found else "ok")
        rec = {"title": str(getattr(result, "title", "")), "status": status, "topics": json.dumps(topics),
               "rows": _json([{"claim": r.claim, "paper": r.paper, "measured": r.measured, "ok": bool(r.ok),
                               "finding": getattr(r, "finding", "")} for r in rows])}
        settings = getattr(result, "settings", None)
        if settings:
            rec["settings"] = _json(settings)
        if seconds is not None:
            rec["seconds"] = repr(round(float(seconds), 3))
        if png is not None:
            self._w.add_attachment(t_end, t_end, f"{name}.png", "image/png", png)
            rec["figure"] = f"{name}.png"
        self._w.add_metadata(f"reproduction/{name}", rec)
        self._w.flush()  # a chunk per reproduction: a crash keeps the ones done
        self._done.append(name)
        if failed:
            self._failed.append(name)
        return topics

    def add_error(self, name: str, message: str) -> None:
        """Log a reproduction that raised instead of returning a result (an error on ``/claims``)."""
        self._check_open()
        name = self._check_name(name)
        self._log(0, "error", f"{name}: reproduction raised: {message}", name)
        self._w.add_metadata(f"reproduction/{name}", {"status": "error", "error": str(message)})
        self._w.flush()
        self._failed.append(name)

    def close(self, error: BaseException | None = None) -> None:
        """Write the ``run_end`` record and the summary, and close the file (idempotent).

        ``error`` (an exception that stopped the run) is recorded as ``status = "error"``.
        """
        if self._finished:
            return
        self._finished = True
        try:
            end = {"status": "error" if error is not None else ("failed" if self._failed else "ok"),
                   "completed": json.dumps(self._done), "failed": json.dumps(self._failed)}
            if error is not None:
                end["error"] = f"{type(error).__name__}: {error}".rstrip(": ")
            self._w.add_metadata("run_end", end)
            self._w.finish()
        finally:
            self._file.close()

    # -- helpers -----------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._finished:
            raise ConfigError(f"{self.path} is already closed")

    def _check_name(self, name: Any) -> str:
        if not isinstance(name, str) or not name or "/" in name or name.strip() != name:
            raise ConfigError(f"reproduction name must be a non-empty string without '/' or edge spaces, "
                              f"got {name!r}")
        if name in self._done or name in self._failed:
            raise ConfigError(f"reproduction {name!r} is already in {self.path}")
        return name

    def _log(self, t_ns: int, level: str, message: str, name: str) -> None:
        self._w.add_message(self._claims, int(t_ns), schemas.ros_log_bytes(int(t_ns), level, message, name=name),
                            int(t_ns))
        self.message_count += 1

    def _write_run(self, topic: str, path: str, res: FelResult | AfResult) -> None:
        n = int(res.t.size)
        m = int(res.r.shape[1])
        l_ = int(res.theta.shape[2])
        dt = _dt(res)
        stride = _stride(dt, self.rate_hz)
        idx = decimation_indices(n, stride) if n else np.zeros(0, dtype=int)
        is_af = isinstance(res, AfResult)
        vec = ["r"] + ([] if is_af else ["target"]) + ["y", "e", "u_ff", "u_fb"]
        widths: dict[str, int] = {"t": 1, **{k: m for k in vec}, "theta_norm": 1}
        with_theta = m * l_ <= THETA_MAX_ENTRIES
        if with_theta:
            widths["theta"] = m * l_
        if is_af:
            widths.update({"u": m, "a": m, "d": m, "af_on": 1})
        layout = sample_layout(widths)
        theta = np.asarray(res.theta)[idx].reshape(idx.size, m * l_)
        values: dict[str, Any] = {"t": np.asarray(res.t)[idx],
                                  "theta_norm": np.sqrt(np.sum(theta * theta, axis=1))}
        for k in vec + (["u", "a", "d"] if is_af else []):
            a = np.asarray(getattr(res, k))[idx]
            for i in range(m):
                values[f"{k}_{i}"] = a[:, i]
        if with_theta:
            for i in range(m * l_):
                values[f"theta_{i}"] = theta[:, i]
        if is_af:
            values["af_on"] = np.asarray(res.af_on)[idx].astype(np.uint8)
        meta = {"kind": type(res).__name__, "field": path, "dt": repr(dt), "stride": str(stride),
                "n_samples": str(n), "n_logged": str(idx.size), "m": str(m), "l": str(l_),
                "theta_logged": "yes" if with_theta else "no", "discrete": str(bool(getattr(res, "discrete", True)))}
        meta.update(_ros2_channel_meta(SCHEMA_NAME, latched=False, depth=10))
        ch = self._w.register_channel(topic, "cdr", self._schema, meta)
        self._topics.add(topic)
        t_ns = _ns(values["t"])
        block = RecordBlock([(ch, layout)])
        self._w.add_block(block, block.encode(t_ns, idx.astype(np.uint32), [values]), t_ns)
        self.message_count += int(idx.size)


#: The signals of the two Rerun time-series views of a run (tracking, learning), by kind of run.
_PLOTTED = {"FelResult": (("r", "target", "y", "e"), ("u_ff", "u_fb", "theta_norm")),
            "AfResult": (("r", "y", "e"), ("u_ff", "u_fb", "a", "d", "theta_norm"))}


def write_rerun_blueprint(path: str | os.PathLike[str], channels: Mapping[str, Iterable[tuple[str, str, int]]],
                          *, application_id: str = "reproduce") -> str:
    """A Rerun blueprint (``.rbl``) that plots the log's signals: one tab per reproduction.

    Rerun imports ``fel_mj_msgs/msg/LtiSample`` as a queryable struct, not as plots; this blueprint
    maps its fields onto time-series lines (``SeriesLines`` with the selectors ``.y[]``,
    ``.theta_norm``, ...): per run a tracking view (r, target, y, e) and a learning view
    (u_ff, u_fb, theta_norm; a and d for an AfResult), plus the ``/claims`` text log. Rerun applies a
    blueprint to recordings of the same application id: opening ``reproduce.mcap``
    directly gives it the file's stem, ``reproduce`` (hence the default); after
    ``rerun mcap convert --timeline-type duration --application-id reproduce`` the times
    read as durations. Open with ``rerun reproduce.rbl reproduce.mcap`` (blueprint first).

    Parameters
    ----------
    path : path
        The ``.rbl`` file to create; it must not exist.
    channels : mapping of str to iterable of (topic, kind, m)
        Per reproduction, its topics, ``"FelResult"`` or ``"AfResult"``, and the number of
        channels ``m`` (:attr:`LtiLogWriter.channels`).
    application_id : str
        The application id of the recordings it applies to.

    Returns
    -------
    str
        The path written.

    Notes
    -----
    Component mappings are marked experimental in Rerun 0.41 (``VisualizerComponentMapping``);
    checked there by a headless screenshot.
    """
    import tempfile

    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import ComponentSourceKind, VisualizerComponentMapping

    path = os.fspath(path)
    if os.path.exists(path):
        raise ConfigError(f"{path} already exists; a log is never overwritten")

    def line(field: str, m: int):
        names = field if (m == 1 or field == "theta_norm") else [f"{field}[{i}]" for i in range(m)]
        return rr.SeriesLines(names=names).visualizer(mappings=[VisualizerComponentMapping(
            target="Scalars:scalars", source_kind=ComponentSourceKind.SourceComponent,
            source_component=RERUN_COMPONENT, selector=f".{field}" + ("" if field == "theta_norm" else "[]"))])

    def view(topic: str, title: str, fields: tuple[str, ...], m: int):
        return rrb.TimeSeriesView(origin="/", contents=[topic], name=title,
                                  overrides={topic: [line(f, m) for f in fields]})

    tabs = []
    for name, chans in channels.items():
        runs = []
        for topic, kind, m in chans:
            run = topic[len(name) + 2:] or name
            tracking, learning = _PLOTTED[kind]
            runs.append(rrb.Vertical(view(topic, f"{run}: tracking", tracking, m),
                                     view(topic, f"{run}: learning", learning, m), name=run))
        if runs:
            tabs.append(rrb.Grid(*runs, name=name))
    bp = rrb.Blueprint(rrb.Vertical(rrb.Tabs(*tabs), rrb.TextLogView(origin=CLAIMS_TOPIC, name="claims"),
                                    row_shares=[3, 1]) if tabs else rrb.TextLogView(origin=CLAIMS_TOPIC),
                       collapse_panels=False)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".rbl", dir=d)
    os.close(fd)
    try:
        os.remove(tmp)  # rerun writes the file itself
        bp.save(application_id, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def _ros2_channel_meta(typename: str, *, latched: bool, depth: int) -> dict[str, str]:
    """rosbag2's channel metadata: the offered QoS and the type's REP-2016 hash."""
    return {"offered_qos_profiles": schemas.qos_profiles_yaml(depth=depth, latched=latched),
            "topic_type_hash": schemas.type_hash(typename)}


def write_reproductions(path: str | os.PathLike[str], results: Mapping[str, Any] | Iterable[Any], *,
                        metadata: Mapping[str, Any] | None = None,
                        figures: Mapping[str, str | os.PathLike[str]] | None = None,
                        rate_hz: float = DEFAULT_RATE_HZ) -> str:
    """Write finished reproductions to a new MCAP file in one call.

    Parameters
    ----------
    path : path
        The file to create; it must not exist.
    results : mapping of name to result, or iterable of results (named by ``.name``)
    metadata : mapping, optional
        Extra ``fel_mj`` metadata entries (see :class:`LtiLogWriter`).
    figures : mapping of name to PNG path, optional
    rate_hz : float
        Rate of the kept samples [Hz]; 0 = every sample.

    Returns
    -------
    str
        The path written.
    """
    items = list(results.items()) if isinstance(results, Mapping) else [(r.name, r) for r in results]
    figures = dict(figures or {})
    with LtiLogWriter(path, metadata=metadata, names=[n for n, _ in items], rate_hz=rate_hz) as log:
        for name, res in items:
            log.add(name, res, figure=figures.get(name))
    return os.fspath(path)
