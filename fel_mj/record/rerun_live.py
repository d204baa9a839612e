"""Stream a run to Rerun while it runs: a :class:`~fel_mj.arm.types.RunListener`.

Each segment goes out in columns (one ``send_columns`` per entity per segment),
with the same views as the replay (:mod:`fel_mj.record.rerun_views`), so the
control loop stays fast. Sinks: a file (``save``), a running viewer
(``connect``), a gRPC server with a web viewer (``serve``), standard output
(``stdout``) or a spawned viewer (``spawn``, only with a display).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from typing import TYPE_CHECKING

from fel_mj.record.checks import DEFAULT_VIEW_RATE_HZ
from fel_mj.errors import ConfigError
from fel_mj.record.checks import check_new_file_path, check_view_rate, check_viewer_url, viewer_listening
from fel_mj.record.rerun_views import ArmRerunLogger, arm_blueprint, task_frame
from fel_mj.record.urdf import chain_from_mjcf

if TYPE_CHECKING:
    from fel_mj.arm.types import RunInfo, RunSummary, TrialData

__all__ = ["RerunLive", "FLUSH_TIMEOUT_S"]

#: Longest wait [s] for the live stream to drain at the end of a run (a viewer that went away).
FLUSH_TIMEOUT_S = 10.0


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class RerunLive:
    """Streams every segment of a run to Rerun.

    Parameters
    ----------
    save : str, optional
        Write the live recording to this ``.rrd`` file (must not exist unless ``overwrite``; its folder must).
        It is written as ``save + ".part"`` and renamed when the run ends.
    connect : str, optional
        URL of a running viewer ("" = the default ``rerun+http://127.0.0.1:9876/proxy``).
        With no viewer listening there at the start, one warning line and the run goes
        on without it; a viewer that goes away costs at most :data:`FLUSH_TIMEOUT_S` at the end.
    serve : bool
        Host a gRPC server and a web viewer (kept up after the run until Ctrl-C).
    stdout : bool
        Write the stream to standard output (pipe it into ``rerun -``).
    spawn : bool
        Spawn a viewer (raises ConfigError without a display).
    view_rate_hz : float
        Rate of the plots [Hz] (0 = every step).

    Raises
    ------
    ConfigError
        A bad option (see :mod:`fel_mj.record.checks`), ``spawn`` without a display, no sink.
    """

    def __init__(self, *, save: str | None = None, connect: str | None = None, serve: bool = False,
                 stdout: bool = False, spawn: bool = False, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ,
                 overwrite: bool = False) -> None:
        # every option is checked here, before the run (and its folder's files) start
        rate = check_view_rate(view_rate_hz, "view_rate_hz")
        if spawn and not _has_display():
            raise ConfigError("--spawn needs a display and there is none; use --save-rrd out.rrd "
                              "or --connect to a viewer running elsewhere")
        if save is not None:
            from fel_mj.outfiles import check_output_file

            save = str(check_output_file(save, "--save-rrd", overwrite=bool(overwrite)))
        if connect is not None:
            connect = check_viewer_url(connect)
        if not (save is not None or connect is not None or serve or stdout or spawn):
            raise ConfigError("RerunLive needs a sink: save, connect, serve, stdout or spawn")
        self.save, self.connect, self.serve, self.stdout, self.spawn = save, connect, serve, stdout, spawn
        self.view_rate_hz = float(rate)
        self.rec = None
        self.logger: ArmRerunLogger | None = None
        self._last_t = 0.0
        self._last_params: dict = {}
        self._part: str | None = None

    @classmethod
    def from_args(cls, args: argparse.Namespace, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ) -> "RerunLive":
        """From the options of :func:`fel_mj.record.cli.add_arguments`."""
        return cls(save=getattr(args, "save_rrd", None), connect=getattr(args, "connect", None),
                   serve=bool(getattr(args, "serve", False)), stdout=bool(getattr(args, "stdout", False)),
                   spawn=bool(getattr(args, "spawn", False)), view_rate_hz=view_rate_hz,
                   overwrite=bool(getattr(args, "overwrite", False)))

    # -- RunListener -------------------------------------------------------------------------
    def on_run_start(self, info: RunInfo) -> None:
        import rerun as rr

        rec = rr.RecordingStream(f"fel_mj-{info.task}")
        bp = arm_blueprint(info.joint_names, info.link_lengths)
        sinks = []
        if self.save is not None:
            self._part = f"{self.save}.part"  # renamed to the --save-rrd path when the run ends
            sinks.append(rr.FileSink(self._part))
        if self.connect is not None:
            if viewer_listening(self.connect):
                sinks.append(rr.GrpcSink(self.connect))
            else:
                print(f"fel_mj: warning: no Rerun viewer is listening at {self.connect}; the run goes on "
                      f"without the live view (start `rerun` first, or replay the log later)", file=sys.stderr)
        if self.spawn:
            rec.spawn(connect=False, default_blueprint=bp)
            sinks.append(rr.GrpcSink())
        if sinks:
            rec.set_sinks(*sinks, default_blueprint=bp)
        elif self.serve:
            url = rec.serve_grpc(default_blueprint=bp)
            rr.serve_web_viewer(open_browser=False, connect_to=url)
            print(f"fel_mj: Rerun stream served at {url}", file=sys.stderr)
        elif self.stdout:
            rec.stdout(default_blueprint=bp)
        else:  # the only sink was a viewer that is not there
            return
        self.rec = rec
        self._info = info
        self._framed = False
        chain = chain_from_mjcf(info.model_xml_path)
        zero = [[0.0] * len(info.joint_names)]
        pen_z = float(chain.world_positions(zero, info.joint_names).get("pen", [[0, 0, 0]])[0][2])
        self.logger = ArmRerunLogger(rec, info.joint_names, info.dt, chain=chain, view_rate_hz=self.view_rate_hz,
                                     pen_z=pen_z)
        self.logger.log_static()

    def on_segment(self, segment: TrialData) -> None:
        if self.logger is None:
            return
        arrays = {k: getattr(segment, k) for k in ("t", "q", "tau_ff", "tau_fb", "pen", "pen_ref", "e",
                                                   "param_norm")}
        metrics = segment.metrics.as_dict() if segment.metrics is not None else None
        self.logger.log_segment(segment.index, segment.phase, arrays, metrics)
        if segment.phase == "write" and not self._framed:
            # the task is known now: point the cameras at it (once, before anyone rearranged the views)
            center, extent = task_frame(np.asarray(segment.pen_ref))
            self.rec.send_blueprint(arm_blueprint(self._info.joint_names, self._info.link_lengths, center, extent))
            self._framed = True
        if segment.params:
            self._last_params = segment.params  # shown at the end (a bar chart costs a pyarrow import)
        self._last_t = float(segment.t[-1])

    def on_event(self, t: float, level: str, message: str) -> None:
        if self.logger is not None:
            self.logger.log_events([float(t)], [level], [message])

    def on_run_end(self, summary: RunSummary | None, error: BaseException | None) -> None:
        if self.rec is None:
            return
        try:
            if error is not None:
                self.logger.log_events([self._last_t], ["error"], [f"run failed: {type(error).__name__}: {error}"])
            params = summary.params if summary is not None else self._last_params
            if params:
                self.logger.log_params(params)
            try:
                # bounded: a viewer that went away must not hang the run's end (nor block SIGTERM)
                self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
            except RuntimeError as exc:
                print(f"fel_mj: warning: the live Rerun stream was not fully delivered "
                      f"({str(exc).splitlines()[0]}); the run's own files are complete", file=sys.stderr)
            if self.serve and error is None:
                print("fel_mj: serving the recording until Ctrl-C", file=sys.stderr)
                try:
                    while True:
                        time.sleep(1.0)
                except KeyboardInterrupt:
                    pass
            self.rec.disconnect()
            if self._part is not None and os.path.exists(self._part):
                os.replace(self._part, self.save)
        except Exception as exc:  # a listener must not raise out of on_run_end
            print(f"fel_mj: the live Rerun stream did not finish cleanly: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
