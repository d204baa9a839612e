"""Command-line options of recording and live viewing, shared by every run command.

A run command calls :func:`add_arguments` on its parser and :func:`make_listeners`
after it has made the run folder::

    parser = argparse.ArgumentParser()
    ...
    fel_mj.record.cli.add_arguments(parser)
    args = parser.parse_args()
    listeners = fel_mj.record.cli.make_listeners(args, run_dir)

By default a run writes ``run_dir/run.mcap``, ``run_dir/run.views.rrd`` and
``run_dir/run.png`` and streams nothing live. ``--connect [URL]``, ``--serve``,
``--save-rrd OUT.rrd``, ``--stdout`` or ``--spawn`` turn on the live Rerun view; a
viewer is spawned only on ``--spawn`` and only with a display. The same names mean the
same in ``fel-mj replay`` (``--connect [URL]``, ``--save-rrd``, ``--spawn``,
``--view-rate``). The spellings of earlier versions (``--save``, ``--connect --url URL``,
``--headless``) still work and say what replaced them.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import TYPE_CHECKING, Any

from fel_mj._argparse import deprecated_alias
from fel_mj.errors import ConfigError
from fel_mj.record.checks import (DEFAULT_VIEWER_URL, DEFAULT_VIEW_RATE_HZ, check_view_rate,
                                  check_viewer_url)

if TYPE_CHECKING:
    from fel_mj.arm.types import RunListener

__all__ = ["add_arguments", "check_args", "make_listeners", "live_requested", "DEFAULT_VIEW_RATE_HZ"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the recording and Rerun options to ``parser`` (one argument group each).

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    g = parser.add_argument_group("recording (in the run folder)")
    g.add_argument("--no-mcap", action="store_true",
                   help="do not write run.mcap (the log of every signal, event and setting; a ROS 2 bag)")
    g.add_argument("--no-views", action="store_true",
                   help="do not write run.views.rrd (the prepared Rerun views fel-mj replay adds to Rerun's own "
                        "import of the log; without it, the replay derives them from the log)")
    g.add_argument("--no-figure", action="store_true",
                   help="do not draw run.png (pen paths, pen error per trial, u_ff against u_fb) at the run's end")
    g.add_argument("--stamps", choices=("sim", "wall"), default="sim",
                   help="stamps of the log: the simulation time from 0 (ROS tools show 1970 dates), or from the "
                        "wall-clock time of the run's start")
    g.add_argument("--view-rate", type=float, default=DEFAULT_VIEW_RATE_HZ, metavar="HZ",
                   help="rate of the per-step topics (/clock, /joint_states, /tf, /fel/internals) in the log and "
                        "of the live view [Hz]; 0 = every control step; the full-rate signals are always logged")
    r = parser.add_argument_group("live Rerun view (off unless one of these is given)")
    r.add_argument("--connect", nargs="?", const="", default=None, metavar="URL",
                   help=f"stream the run live to a running viewer (URL: {DEFAULT_VIEWER_URL} when none is given)")
    r.add_argument("--spawn", action="store_true",
                   help="spawn a Rerun viewer and stream the run to it live (needs a display)")
    r.add_argument("--serve", action="store_true",
                   help="host a gRPC server and a web viewer for the live run (kept up after it until Ctrl-C)")
    r.add_argument("--save-rrd", default=None, metavar="OUT.rrd",
                   help="save the live recording to this .rrd file (never replaced without --overwrite; with "
                        "several characters OUT-<char>.rrd each)")
    r.add_argument("--stdout", action="store_true", help="write the live recording to standard output (pipe it "
                                                         "into `rerun -`)")
    deprecated_alias(r, "--save", "--save-rrd", dest="save_rrd", metavar="OUT.rrd")
    deprecated_alias(r, "--url", "--connect URL", dest="connect", metavar="URL")
    deprecated_alias(r, "--headless", "nothing is spawned unless --spawn")


def live_requested(args: argparse.Namespace) -> bool:
    """True when a Rerun option asks for a live view."""
    return bool(getattr(args, "spawn", False) or getattr(args, "connect", None) is not None
                or getattr(args, "serve", False) or getattr(args, "save_rrd", None)
                or getattr(args, "stdout", False))


def _view_rate(args: argparse.Namespace) -> float:
    return check_view_rate(getattr(args, "view_rate", DEFAULT_VIEW_RATE_HZ))


def check_args(args: argparse.Namespace) -> None:
    """Check the recording and live options (no file, folder or connection is made).

    :func:`make_listeners` calls it first; a command may call it before it makes the
    run folder, so that a bad option leaves nothing behind.

    Raises
    ------
    ConfigError
        A view rate that is not finite and >= 0, a ``--save-rrd`` whose folder is
        missing or not writable, that is a folder, or that exists (without ``--overwrite``), a ``--connect`` URL that is no
        Rerun URL, ``--spawn`` without a display.
    """
    _view_rate(args)
    if getattr(args, "save_rrd", None) == "":  # an empty path would silently mean no recording at all
        raise ConfigError("--save-rrd needs a file path, got an empty string")
    if live_requested(args):
        save = getattr(args, "save_rrd", None)
        if save:
            from fel_mj.outfiles import check_output_file

            check_output_file(save, "--save-rrd", overwrite=bool(getattr(args, "overwrite", False)))
        if getattr(args, "connect", None) is not None:
            check_viewer_url(args.connect, "--connect")
        if getattr(args, "spawn", False) and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise ConfigError("--spawn needs a display and there is none; use --save-rrd out.rrd "
                              "or --connect to a viewer running elsewhere")


def make_listeners(args: argparse.Namespace, run_dir: str | os.PathLike[str]) -> list[RunListener]:
    """The listeners a run command's options ask for.

    Every option is checked (:func:`check_args`) before any listener is made, and
    making them creates no file: the MCAP log and the live stream open in
    ``on_run_start``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options, from a parser that went through :func:`add_arguments`.
    run_dir : path
        The run's (new) folder; the MCAP log is ``run_dir/run.mcap``.

    Returns
    -------
    list of RunListener
        The MCAP writer (unless ``--no-mcap``) and the prepared Rerun views beside it
        (:class:`~fel_mj.record.replay.ReplayViews`, ``run_dir/run.views.rrd``, unless
        ``--no-views``), the run figure ``run_dir/run.png``
        (:class:`~fel_mj.record.figure.RunFigure`, unless ``--no-figure``), then the live
        Rerun streamer when a Rerun option asks for one.

    Raises
    ------
    ConfigError
        For a bad option (see :func:`check_args`).
    """
    check_args(args)
    rate = _view_rate(args)
    live = None
    if live_requested(args):
        from fel_mj.record.rerun_live import RerunLive

        live = RerunLive.from_args(args, view_rate_hz=rate)
    listeners: list[Any] = []
    if not getattr(args, "no_mcap", False):
        from fel_mj.record.mcap_writer import McapRunWriter

        mcap = McapRunWriter(os.path.join(os.fspath(run_dir), "run.mcap"), view_rate_hz=rate,
                             stamps=getattr(args, "stamps", "sim"))
        listeners.append(mcap)
        if not getattr(args, "no_views", False):
            from fel_mj.record.replay import VIEWS_FILE, ReplayViews

            listeners.append(ReplayViews(os.path.join(os.fspath(run_dir), VIEWS_FILE), mcap))
    if not getattr(args, "no_figure", False):
        from fel_mj.record.figure import RunFigure

        listeners.append(RunFigure(os.path.join(os.fspath(run_dir), "run.png")))
    if live is not None:
        listeners.append(live)
    return listeners
