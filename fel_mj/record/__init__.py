"""Recording and viewing: MCAP logs, URDF from the MJCF, Rerun live view and replay.

- :class:`McapRunWriter` — the run's ``run.mcap`` (a RunListener); :func:`read_run` reads it back.
- :class:`RunFigure` — ``run.png`` of a run (a RunListener); :func:`compare_figure` — the ``--compare`` table.
- :func:`recover` — every complete chunk of a truncated log, into a new file.
- :class:`RerunLive` — live Rerun stream (a RunListener); :func:`replay` — a log into Rerun.
- :func:`mjcf_to_urdf`, :func:`chain_from_mjcf` — the robot description and frames from the MJCF.
- :class:`LtiLogWriter`, :func:`write_reproductions` — ``reproduce.mcap`` of the paper reproductions.
- :mod:`fel_mj.record.cli` — ``add_arguments(parser)`` / ``make_listeners(args, run_dir)`` for run scripts.

This room may import :mod:`fel_mj.arm` and :mod:`fel_mj.lti`, never the other way round.
"""

import importlib

#: name -> module of the room's public objects, imported on first use (``fel-mj replay`` needs neither
#: the arm nor matplotlib: importing the package costs nothing until an object is asked for).
_EXPORTS = {
    "RunFigure": "figure", "compare_figure": "figure", "LtiLogWriter": "lti_log", "write_reproductions": "lti_log",
    "RunLog": "mcap_reader", "SegmentLog": "mcap_reader", "read_run": "mcap_reader", "McapRunWriter": "mcap_writer",
    "RecoveryReport": "recover", "recover": "recover", "replay": "replay", "RerunLive": "rerun_live",
    "KinematicChain": "urdf", "chain_from_mjcf": "urdf", "mjcf_to_urdf": "urdf",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'fel_mj.record' has no attribute {name!r}")
    return getattr(importlib.import_module(f"fel_mj.record.{module}"), name)


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
