"""What the Rerun views show, shared by the live stream and the replay.

One :class:`ArmRerunLogger` logs a run into a :class:`rerun.RecordingStream` in columns
(``send_columns``: one call per entity per segment, never one per control step), and
:func:`arm_blueprint` lays the views out. The replay (:mod:`fel_mj.record.replay`)
takes the arm, its frames, the joint plots and the text log from Rerun's own MCAP
importer and logs only what the importer cannot know (``native=True``); the live view
draws everything itself:

* ``/arm`` — a top view of the arm (a 3-D view looking down -z with x right and y up, so
  a planar arm is not mirrored). Live: the links as a line strip, the joints and the pen
  as points (``/arm/links``, ``/arm/joints``, ``/arm/pen``). Replay: the robot of the
  log's URDF moving on ``/tf`` (the importer's), in the frame ``world``;
* ``/arm/reference`` — the reference pen path of the current trial, and
  ``/arm/trials/trial_NNN/trace`` — the written trace of trial NNN (numbered from 1),
  appearing when the trial ends, in the trial's colour;
* ``/plots/pen_error_mm`` — the Cartesian pen error [mm];
* ``/plots/u_ff/<joint>``, ``/plots/u_fb/<joint>`` — feedforward and feedback torques [N m];
* ``/plots/e/<joint>`` — the error the controller fed back [rad];
* ``/plots/param_norm`` — the norm of the learned parameters;
* ``/trials/feedback_share`` — one point per trial (at its end);
* ``/trials/pen_error_rms_mm/trial_NNN`` — trial NNN's pen error RMS [mm], one series per
  trial in the colour of its trace, named "trial N": the legend of this plot is the colour
  key of the traces; ``/trials/pen_error_rms_mm/pd`` and ``.../oracle`` — the baselines'
  RMS, as lines across the trials;
* ``/params/<name>`` — the final learned parameters (bar charts);
* ``/events`` (live) or ``/rosout`` (replay, the importer's) — the text log.

Timelines: live, ``sim_time`` (duration [s], simulation time) and ``trial`` (sequence);
replay, the importer's ``message_log_time`` (a duration, or a timestamp for a log stamped
from the wall clock) and ``trial``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from fel_mj.record.checks import DEFAULT_VIEW_RATE_HZ
from fel_mj.record.urdf import KinematicChain

__all__ = ["ArmRerunLogger", "arm_blueprint", "task_frame", "TIMELINE", "IMPORTER_TIMELINE", "ARM_VIEW_RATE_HZ",
           "trial_entity", "rerun_ids", "ViewData", "TrialView", "log_views", "plot_ranges"]

TIMELINE = "sim_time"
#: The timeline of the log time in a recording made by Rerun's MCAP importer.
IMPORTER_TIMELINE = "message_log_time"
#: The frame of the pen paths (the log's, and the URDF's root) in the replay.
WORLD_FRAME = "world"
#: Rate [Hz] of the 3-D arm pose in the views (a smooth animation; the plots use the view rate).
ARM_VIEW_RATE_HZ = 50.0

_TRIAL_COLORS = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                          [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]],
                         dtype=np.uint8)
_JOINT_COLORS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189)]


def _stride(dt: float, rate: float) -> int:
    return 1 if rate <= 0 else max(1, int(round(1.0 / (rate * dt))))


def _idx(n: int, stride: int) -> np.ndarray:
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx


def rerun_ids(task: str, run_dir: str | os.PathLike[str]) -> tuple[str, str]:
    """The Rerun application and recording ids of a run: ``fel_mj-<task>`` and ``<that>-<run folder>``.

    The log (its ``fel_mj`` metadata), the run's prepared views and the replay's import of the log
    share them, so Rerun merges them into one recording.
    """
    app = f"fel_mj-{task}"
    return app, f"{app}-{os.path.basename(os.path.normpath(os.fspath(run_dir))) or 'run'}"


def trial_entity(number: int) -> str:
    """The name of trial ``number`` (from 1) in entity paths: ``trial_001``."""
    return f"trial_{int(number):03d}"


def nice_range(lo: float, hi: float, symmetric: bool = False, max_steps: int = 6) -> tuple[float, float]:
    """A y range whose ticks carry labels in Rerun's plots without hovering.

    Rerun's plot (egui_plot) puts grid lines at powers of ten and labels a level
    only when its lines are about 20 px apart or more; an auto-ranged plot of
    0..0.55 N m in a 150 px panel labels only "0". This range ends on multiples of
    the smallest power-of-ten step that divides it into at most ``max_steps``
    intervals (so at least two labelled ticks besides 0 fit), padded by 3 % so
    the end ticks are drawn.
    """
    lo, hi = float(lo), float(hi)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return (-1.0, 1.0)
    if symmetric:
        m = max(abs(lo), abs(hi))
        lo, hi = -m, m
    if hi - lo <= 0:
        hi = lo + max(abs(lo), 1e-9)
    step = 10.0 ** np.floor(np.log10((hi - lo) / max_steps))
    while np.ceil(hi / step - 1e-9) - np.floor(lo / step + 1e-9) > max_steps:
        step *= 10.0
    a, b = np.floor(lo / step + 1e-9) * step, np.ceil(hi / step - 1e-9) * step
    pad = 0.03 * (b - a)
    return (float(a - pad) if a < 0 or lo < 0 else float(a), float(b + pad))


def plot_ranges(pen_error_mm: np.ndarray, u_ff: np.ndarray, u_fb: np.ndarray, param_norm: np.ndarray,
                trial_rms_mm: Sequence[float] = ()) -> dict[str, tuple[float, float]]:
    """Y ranges of the time-series views (:func:`nice_range`): pen error [mm] from 0, u_ff and u_fb [N m]
    symmetric about 0, the parameter norm and the per-trial RMS [mm] from 0, the feedback share 0..1."""
    out = {"feedback_share": (0.0, 1.03)}
    rms = [float(x) for x in trial_rms_mm if np.isfinite(x)]
    if rms:
        out["trial_rms_mm"] = nice_range(0.0, 1.05 * max(rms))
    if np.asarray(pen_error_mm).size == 0:
        return out

    def peak(a) -> float:
        a = np.asarray(a, dtype=float)
        return float(np.nanmax(np.abs(a))) if a.size else 0.0

    return {**out, "pen_error_mm": nice_range(0.0, 1.05 * peak(pen_error_mm)),
            "u_ff": nice_range(-peak(u_ff), peak(u_ff), symmetric=True),
            "u_fb": nice_range(-peak(u_fb), peak(u_fb), symmetric=True),
            "param_norm": nice_range(0.0, 1.05 * peak(param_norm))}


def arm_blueprint(joint_names: Sequence[str], link_lengths: Sequence[float],
                  center_xy: Sequence[float] | None = None, extent: float | None = None,
                  y_ranges: Mapping[str, tuple[float, float]] | None = None, *, native: bool = False,
                  timeline: str = TIMELINE):
    """The Rerun blueprint of a run (top views, time series, per-trial plots, parameters, events).

    Parameters
    ----------
    joint_names : sequence of str
    link_lengths : (2,) sequence of float [m]
        Sets the camera height of the arm view so the whole arm is in view.
    center_xy : (2,) sequence of float [m], optional
        Centre of the task (the reference path); default: 0.6 of the reach along +y.
    extent : float [m], optional
        Size of the task (largest side of the reference's bounding box); sets the
        close-up camera. Default: a third of the reach.
    y_ranges : mapping, optional
        ``{"pen_error_mm" | "u_ff" | "u_fb" | "param_norm" | "trial_rms_mm" | "feedback_share": (lo, hi)}``
        (:func:`plot_ranges`):
        fixed y axes with round ends, so that every plot shows labelled ticks. Without
        them (the live view, before any data) the plots range themselves.
    native : bool
        The layout over a recording of Rerun's MCAP importer (the replay): the arm view
        shows the log's robot and pen paths, the event log is ``/rosout``.
    timeline : str
        The timeline of the time panel.

    Notes
    -----
    Both 3-D views look straight down -z with ``eye_up = +y``, so x runs to the
    right and y up, as on paper (a ``Spatial2DView`` is y-down and would mirror the arm).
    The legend of "Pen error RMS per trial" is the colour key of the traces: each
    trial's point there has its trace's colour and the name "trial N".
    """
    import rerun.blueprint as rrb

    reach = float(sum(link_lengths)) or 0.5
    cx, cy = (0.0, 0.6 * reach) if center_xy is None else (float(center_xy[0]), float(center_xy[1]))
    size = reach / 3 if extent is None else max(float(extent), 0.01)
    # whole arm: look at the middle between the shoulder and the task, high enough for the reach
    ax, ay = 0.5 * cx, 0.5 * cy
    arm_eye = rrb.EyeControls3D(position=(ax, ay, 1.5 * reach), look_target=(ax, ay, 0.0), eye_up=(0.0, 1.0, 0.0))
    pen_eye = rrb.EyeControls3D(position=(cx, cy, 2.6 * size), look_target=(cx, cy, 0.0), eye_up=(0.0, 1.0, 0.0))
    if native:  # the importer's robot (its entity is named after the URDF) and our entities, in one scene
        arm = rrb.Spatial3DView(name="Arm (top view)", origin="/", eye_controls=arm_eye, background=(250, 250, 250),
                                contents=["/**", "- /pen/**", "- /fel/**", "- /clock/**"])
        pen = rrb.Spatial3DView(name="Pen: reference + trials", origin="/",
                                contents=["/arm/reference", "/arm/trials/**"],
                                eye_controls=pen_eye, background=(250, 250, 250))
        events = rrb.TextLogView(name="Events", origin="/rosout")
    else:
        arm = rrb.Spatial3DView(name="Arm (top view)", origin="/arm", eye_controls=arm_eye,
                                background=(250, 250, 250))
        pen = rrb.Spatial3DView(name="Pen: reference + trials", origin="/arm",
                                contents=["/arm/reference", "/arm/trials/**", "/arm/pen"], eye_controls=pen_eye,
                                background=(250, 250, 250))
        events = rrb.TextLogView(name="Events", origin="/events")
    ranges = dict(y_ranges or {})
    legend = rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=True)

    def series(name: str, origin: str, key: str | None = None, legend_=legend):
        kw: dict[str, Any] = {"plot_legend": legend_}
        if key in ranges:
            kw["axis_y"] = rrb.ScalarAxis(range=ranges[key], zoom_lock=False)
        return rrb.TimeSeriesView(name=name, origin=origin, **kw)

    # the three time series get the right column's full height (their ticks need ~20 px per label)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(arm, pen),
                rrb.Horizontal(
                    events,
                    series("Pen error RMS per trial [mm]", "/trials/pen_error_rms_mm", "trial_rms_mm"),
                    column_shares=[3, 2],
                ),
                rrb.Horizontal(
                    series("Feedback share", "/trials/feedback_share", "feedback_share"),
                    series("‖θ‖", "/plots/param_norm", "param_norm"),
                    rrb.BarChartView(name="Final θ", origin="/params"),
                ),
                row_shares=[2.6, 1.2, 1.0],
            ),
            rrb.Vertical(
                series("Pen error [mm]", "/plots/pen_error_mm", "pen_error_mm"),
                series("u_ff [N m]", "/plots/u_ff", "u_ff"),
                series("u_fb [N m]", "/plots/u_fb", "u_fb"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state="following"),
        collapse_panels=True,
    )


def task_frame(pen_ref: np.ndarray) -> tuple[tuple[float, float], float]:
    """Centre (x, y) [m] and size [m] of a reference pen path (N, 2), for the blueprint's cameras."""
    lo, hi = pen_ref.min(axis=0), pen_ref.max(axis=0)
    return (float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1]))), float(max(hi - lo))


class ArmRerunLogger:
    """Logs a run into a Rerun recording, a segment (or a trial) at a time, in columns.

    Parameters
    ----------
    rec : rerun.RecordingStream
    joint_names : sequence of str
        Joint order of the arrays.
    dt : float
        Control period [s].
    chain : KinematicChain, optional
        The arm's frames (from the MJCF): with it, the arm's pose is drawn (the live view);
        without, the recording holds the arm already (the replay, from the log's URDF).
    link_lengths : (2,) sequence of float [m], optional
        For the pen's reachable annulus (default: from ``chain``).
    view_rate_hz : float
        Rate of the time-series plots [Hz] (0 = every step).
    pen_z : float
        Height of the pen paths in the 3-D view [m].
    timeline : str
        The time line (``sim_time`` live, the importer's ``message_log_time`` in the replay).
    origin_ns : int or None
        Log times as timestamps ``origin_ns`` + t (a log stamped from the wall clock);
        None: as durations t.
    frame : str or None
        The coordinate frame of the 3-D entities (``world`` in the replay, where the
        importer's transforms name the frames).
    """

    def __init__(self, rec: Any, joint_names: Sequence[str], dt: float, *, chain: KinematicChain | None = None,
                 link_lengths: Sequence[float] | None = None, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ,
                 pen_z: float = 0.0, timeline: str = TIMELINE, origin_ns: int | None = None,
                 frame: str | None = None) -> None:
        self.rec = rec
        self.chain = chain
        self.joint_names = tuple(joint_names)
        self.dt = float(dt)
        self.plot_stride = _stride(dt, view_rate_hz)
        self.arm_stride = _stride(dt, ARM_VIEW_RATE_HZ)
        self.pen_z = float(pen_z)
        self.timeline = timeline
        self.origin_ns = origin_ns
        self.frame = frame
        self.link_lengths = tuple(link_lengths) if link_lengths is not None else None
        self._last_ref: np.ndarray | None = None
        self._trial_ends: list[float] = []
        # the links drawn: the moving-joint frames and the pen, in chain order
        self._arm_frames = [] if chain is None else [chain.root] + [j.child for j in chain.joints]

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def trial_color(number: int) -> tuple[int, int, int]:
        """The colour (RGB) of trial ``number`` (from 1) in the pen view and in its key (10 colours, cycling)."""
        return tuple(int(c) for c in _TRIAL_COLORS[(int(number) - 1) % len(_TRIAL_COLORS)])

    def _time(self, t: np.ndarray):
        import rerun as rr

        t = np.asarray(t, dtype=float)
        if self.origin_ns is None:
            return rr.TimeColumn(self.timeline, duration=t)
        return rr.TimeColumn(self.timeline, timestamp=(self.origin_ns + np.round(t * 1e9).astype(np.int64))
                             .astype("datetime64[ns]"))

    def _send(self, path: str, t: np.ndarray, columns) -> None:
        self.rec.send_columns(path, indexes=[self._time(t)], columns=columns)

    def _xyz(self, xy: np.ndarray) -> np.ndarray:
        return np.column_stack([xy[:, 0], xy[:, 1], np.full(xy.shape[0], self.pen_z)])

    # -- what is logged ----------------------------------------------------------------------
    def log_static(self) -> None:
        """Styles of the plots, the view axes, and the reachable annulus of the pen."""
        import rerun as rr

        rec = self.rec
        if self.frame is not None:  # our 3-D entities live in the log's frame (the importer's /tf names it)
            for path in ("/arm/reference", "/arm/workspace"):
                rec.log(path, rr.CoordinateFrame(self.frame), static=True)
        else:
            rec.log("/arm", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if self.chain is not None:
            rec.log("/arm/links", rr.LineStrips3D.from_fields(colors=[(120, 135, 160)], radii=[0.008]), static=True)
            rec.log("/arm/joints", rr.Points3D.from_fields(colors=[(40, 44, 52)], radii=[0.013]), static=True)
            rec.log("/arm/pen", rr.Points3D.from_fields(colors=[(220, 60, 30)], radii=[0.004]), static=True)
        rec.log("/plots/pen_error_mm", rr.SeriesLines(colors=[(200, 30, 30)], names=["|pen - ref|"],
                                                      widths=[1.5]), static=True)
        for k, name in enumerate(self.joint_names):
            c = _JOINT_COLORS[k % len(_JOINT_COLORS)]  # one colour per joint, the same in run.png
            for sig in ("u_ff", "u_fb", "e"):
                rec.log(f"/plots/{sig}/{name}", rr.SeriesLines(colors=[c], names=[name], widths=[1.5]), static=True)
        rec.log("/plots/param_norm", rr.SeriesLines(colors=[(90, 90, 90)], names=["‖θ‖"]), static=True)
        rec.log("/trials/feedback_share", rr.SeriesPoints(colors=[(31, 119, 180)], names=["feedback share"],
                                                          marker_sizes=[4.0]), static=True)
        radii = self._annulus()
        if radii:
            ang = np.linspace(0, 2 * np.pi, 181)
            rings = [np.column_stack([r * np.cos(ang), r * np.sin(ang), np.full(ang.size, self.pen_z)]) for r in radii]
            rec.log("/arm/workspace", rr.LineStrips3D(rings, colors=[(200, 200, 200)], radii=[0.0008]), static=True)

    def _annulus(self) -> list[float]:
        """Radii of the pen's reachable annulus [m]: the chain's pen at q2 = 0 and pi, or |l1 -+ l2|."""
        if self.chain is not None:
            n_j = len(self.joint_names)
            q = np.zeros((2, n_j))
            if n_j >= 2:
                q[1, 1] = np.pi
            pens = self.chain.world_positions(q, self.joint_names).get("pen")
            if pens is None:
                return []
            radii = np.linalg.norm(pens[:, :2], axis=1)
        elif self.link_lengths is not None and len(self.link_lengths) == 2:
            l1, l2 = self.link_lengths
            radii = np.array([l1 + l2, abs(l1 - l2)])
        else:
            return []
        return [float(r) for r in sorted(set(np.round(radii, 6))) if r > 1e-6]

    def log_segment(self, index: int, phase: str, arrays: Mapping[str, np.ndarray],
                    metrics: Mapping[str, float] | None) -> None:
        """Log one segment (the fields of a TrialData or a SegmentLog's arrays; ``index`` from 0).

        ``arrays`` needs ``t q tau_ff tau_fb pen pen_ref e param_norm``.
        """
        t = np.asarray(arrays["t"], dtype=float)
        n = t.size
        if n == 0:
            return
        if self.chain is not None:
            self._log_pose(t, np.asarray(arrays["q"]))
        ip = _idx(n, self.plot_stride)
        pen, pen_ref = np.asarray(arrays["pen"])[ip], np.asarray(arrays["pen_ref"])[ip]
        self.log_series(t[ip], 1e3 * np.linalg.norm(pen - pen_ref, axis=1), np.asarray(arrays["tau_ff"])[ip],
                        np.asarray(arrays["tau_fb"])[ip], np.asarray(arrays["param_norm"])[ip],
                        e=np.asarray(arrays["e"])[ip])
        if phase == "write":
            self.log_trial(index + 1, t[0], t[-1], pen, pen_ref, metrics)

    def _log_pose(self, t: np.ndarray, q: np.ndarray) -> None:
        import rerun as rr

        ia = _idx(t.size, self.arm_stride)
        pos = self.chain.world_positions(q[ia], self.joint_names)
        pts = np.stack([pos[f] for f in self._arm_frames if f in pos], axis=1)  # (M, F, 3)
        m, nf = pts.shape[0], pts.shape[1]
        self._send("/arm/links", t[ia], rr.LineStrips3D.columns(strips=pts))  # (M, F, 3): M strips, fast path
        self._send("/arm/joints", t[ia], rr.Points3D.columns(positions=pts.reshape(m * nf, 3)).partition([nf] * m))
        self._send("/arm/pen", t[ia], rr.Points3D.columns(positions=pos["pen"] if "pen" in pos else pts[:, -1]))

    def log_series(self, t: np.ndarray, pen_error_mm: np.ndarray, u_ff: np.ndarray, u_fb: np.ndarray,
                   param_norm: np.ndarray, e: np.ndarray | None = None) -> None:
        """The time series: pen error [mm] (M,), u_ff and u_fb [N m] (M, n_joints), parameter norm (M,),
        optionally e [rad] (M, n_joints), at times ``t`` [s] (M,)."""
        import rerun as rr

        if np.asarray(t).size == 0:
            return
        self._send("/plots/pen_error_mm", t, rr.Scalars.columns(scalars=np.asarray(pen_error_mm, dtype=float)))
        for k, name in enumerate(self.joint_names):
            for sig, a in (("u_ff", u_ff), ("u_fb", u_fb), ("e", e)):
                if a is not None:
                    self._send(f"/plots/{sig}/{name}", t, rr.Scalars.columns(scalars=np.asarray(a)[:, k]))
        self._send("/plots/param_norm", t, rr.Scalars.columns(scalars=np.asarray(param_norm, dtype=float)))

    def log_trial(self, number: int, t_start: float, t_end: float, pen: np.ndarray | None, pen_ref: np.ndarray | None,
                  metrics: Mapping[str, float] | None) -> None:
        """The per-trial entities of trial ``number`` (from 1): its trace and reference (x, y) [m]
        (at the view rate), the reference when it changed, its RMS point and feedback share."""
        import rerun as rr

        if pen_ref is not None:
            ref = self._xyz(np.asarray(pen_ref))
            if self._last_ref is None or self._last_ref.shape != ref.shape or not np.allclose(self._last_ref, ref):
                self._send("/arm/reference", [t_start],
                           rr.LineStrips3D.columns(strips=[ref], colors=[(150, 150, 150)], radii=[0.0012]))
                self._last_ref = ref
        if pen is not None:
            if self.frame is not None:
                self.rec.log(f"/arm/trials/{trial_entity(number)}/trace", rr.CoordinateFrame(self.frame), static=True)
            self._send(f"/arm/trials/{trial_entity(number)}/trace", [t_end],
                       rr.LineStrips3D.columns(strips=[self._xyz(np.asarray(pen))], colors=[self.trial_color(number)],
                                               radii=[0.0006]))
        self._trial_ends.append(float(t_end))
        if metrics:
            idx = [self._time([t_end]), rr.TimeColumn("trial", sequence=[int(number)])]
            if "feedback_share" in metrics:
                self.rec.send_columns("/trials/feedback_share", indexes=idx,
                                      columns=rr.Scalars.columns(scalars=[float(metrics["feedback_share"])]))
            if "pen_error_rms_mm" in metrics:
                # one series per trial, in its trace's colour: the plot's legend is the traces' colour key
                key = f"/trials/pen_error_rms_mm/{trial_entity(number)}"
                self.rec.log(key, rr.SeriesPoints(colors=[self.trial_color(number)], names=[f"trial {number}"],
                                                  marker_sizes=[5.0]), static=True)
                self.rec.send_columns(key, indexes=idx,
                                      columns=rr.Scalars.columns(scalars=[float(metrics["pen_error_rms_mm"])]))

    def log_baselines(self, rms_mm: Mapping[str, float], t: Sequence[float]) -> None:
        """The baselines' pen error RMS [mm] (``{"pd": ..., "oracle": ...}``) as lines over times ``t`` [s]
        in the per-trial plot (the references for scale, as in run.png)."""
        import rerun as rr

        colors = {"pd": (230, 120, 20), "oracle": (90, 90, 90)}
        t = np.asarray(t, dtype=float)
        if t.size == 0:
            return
        for kind, value in rms_mm.items():
            key = f"/trials/pen_error_rms_mm/{kind}"
            # the value in the name: PD's line may lie above the plot's range (which the trials set)
            self.rec.log(key, rr.SeriesLines(colors=[colors.get(kind, (120, 120, 120))],
                                             names=[f"{kind} ({float(value):.3g} mm)"], widths=[1.0]), static=True)
            self._send(key, t, rr.Scalars.columns(scalars=np.full(t.size, float(value))))

    def log_events(self, t: Sequence[float], levels: Sequence[str], messages: Sequence[str]) -> None:
        """Text log entries (``/events``)."""
        import rerun as rr

        if len(t) == 0:
            return
        lv = {"info": "INFO", "warning": "WARN", "error": "ERROR", "debug": "DEBUG", "fatal": "CRITICAL"}
        self._send("/events", np.asarray(t, dtype=float),
                   rr.TextLog.columns(text=list(messages), level=[lv.get(x, "INFO") for x in levels]))

    def log_params(self, params: Mapping[str, np.ndarray]) -> None:
        """The final learned parameters (flattened), one static bar chart per array (``/params/<name>``)."""
        import rerun as rr

        for name, value in params.items():
            a = np.asarray(value, dtype=float).reshape(-1)
            if a.size:
                self.rec.log(f"/params/{name}", rr.BarChart(a), static=True)


@dataclass
class TrialView:
    """One trial as the views show it: its number (from 1), start and end [s], pen path and reference
    (M, 2) [m] at the view rate, and its metrics."""

    number: int
    t0: float
    t1: float
    pen: np.ndarray
    ref: np.ndarray
    metrics: Mapping[str, float]


@dataclass
class ViewData:
    """Everything the prepared views derive from a run (from its log, or from its segments as it runs).

    Attributes
    ----------
    joint_names : tuple of str
    link_lengths : tuple of float [m]
    pen_z : float [m]
    origin_ns : int or None
        The stamp origin of a log stamped from the wall clock (timestamps); None: durations.
    trials : list of TrialView
    series : dict of str to ndarray
        At the log's view rate: ``t`` [s], ``pen_error_mm``, ``param_norm`` (M,), ``u_ff``, ``u_fb``,
        ``e`` (M, n_joints).
    baselines : dict of str to float
        The baselines' pen error RMS [mm] (``pd``, ``oracle``).
    params : dict of str to ndarray
        The final learned parameters.
    """

    joint_names: tuple[str, ...]
    link_lengths: tuple[float, ...]
    pen_z: float = 0.0
    origin_ns: int | None = None
    trials: list[TrialView] = field(default_factory=list)
    series: dict[str, np.ndarray] = field(default_factory=dict)
    baselines: dict[str, float] = field(default_factory=dict)
    params: dict[str, np.ndarray] = field(default_factory=dict)


def log_views(rec: Any, data: ViewData):
    """Log what Rerun's MCAP importer cannot know of a run into ``rec``; returns the blueprint.

    The per-trial entities (trace, reference, metrics), the baselines' RMS, the time series of the
    learner (the importer keeps ``fel_mj_msgs`` messages as structs) and the final parameters, on the
    importer's timeline, in its frame ``world``.
    """
    lg = ArmRerunLogger(rec, data.joint_names, 1.0, link_lengths=data.link_lengths, pen_z=data.pen_z,
                        timeline=IMPORTER_TIMELINE, origin_ns=data.origin_ns, frame=WORLD_FRAME)
    lg.log_static()
    for tr in data.trials:
        lg.log_trial(tr.number, tr.t0, tr.t1, tr.pen, tr.ref, tr.metrics)
    s = data.series
    if s:
        lg.log_series(s["t"], s["pen_error_mm"], s["u_ff"], s["u_fb"], s["param_norm"], e=s.get("e"))
    ends = [tr.t1 for tr in data.trials if np.isfinite(tr.t1)]
    if data.baselines and ends:
        lg.log_baselines(data.baselines, [ends[0], ends[-1]])
    if data.params:
        lg.log_params(data.params)
    refs = [tr.ref for tr in data.trials if tr.ref is not None and len(tr.ref)]
    center, extent = task_frame(np.asarray(refs[0])) if refs else (None, None)
    # the per-trial plot's range: the trials and the oracle (PD, often tens of times larger, would squash them)
    rms = [tr.metrics.get("pen_error_rms_mm", np.nan) for tr in data.trials] + \
        [v for k, v in data.baselines.items() if k != "pd"]
    empty = np.zeros(0)
    ranges = plot_ranges(s.get("pen_error_mm", empty), s.get("u_ff", empty), s.get("u_fb", empty),
                         s.get("param_norm", empty), rms)
    return arm_blueprint(data.joint_names, data.link_lengths or (0.25, 0.22), center, extent, y_ranges=ranges,
                         native=True, timeline=IMPORTER_TIMELINE)
