"""Input checkers of the recording room: one per kind of input, each raising a one-line ConfigError.

Run scripts and the library call these before any file, folder or network
connection is opened, so a bad option leaves nothing behind.
"""

from __future__ import annotations

import os
import socket
from urllib.parse import urlsplit

from fel_mj._check import finite_number
from fel_mj.errors import ConfigError

__all__ = ["check_view_rate", "check_new_file_path", "check_viewer_url", "viewer_listening", "DEFAULT_VIEWER_URL",
           "DEFAULT_VIEW_RATE_HZ", "DEFAULT_LTI_RATE_HZ"]

#: Where ``rerun`` (the viewer) listens by default.
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"

#: Rate of the per-step viewer topics (/joint_states, /tf, /fel/internals) and of the live
#: view [Hz]. 100 Hz draws smooth plots and a smooth arm; the full 1 kHz signals are always
#: in /fel/segment. The one place this default lives (every other signature refers here).
DEFAULT_VIEW_RATE_HZ = 100.0

#: Default rate of the kept samples of reproduce.mcap [Hz of simulation time] (see
#: :mod:`fel_mj.record.lti_log`: 50 Hz keeps 002's 50 ms step whole, every 10th sample of 000's 2 ms
#: and every 20th of 001's 1 ms). The one place this default lives.
DEFAULT_LTI_RATE_HZ = 50.0


def check_view_rate(rate: float | None, option: str = "--view-rate") -> float | None:
    """A rate of the viewer topics [Hz]: finite and >= 0 (0 = every control step); None passes.

    Raises
    ------
    ConfigError
        NaN, infinite, negative or not a number.
    """
    if rate is None:
        return None
    return finite_number(rate, option, strict=False, must="must be a rate >= 0 Hz (0 = every step)")


def check_new_file_path(path: str | os.PathLike[str], option: str, *, may_exist: bool = False) -> str:
    """A path a file will be written to: its folder exists and is writable, the path is no folder.

    Parameters
    ----------
    path : path
    option : str
        The option's name for the message (``"--save-rrd"``).
    may_exist : bool
        Accept an existing file (the caller picks another name then); else it is an error.

    Returns
    -------
    str
        The path.

    Raises
    ------
    ConfigError
        The folder is missing or not writable, the path is a folder, or (unless
        ``may_exist``) the file exists.
    """
    p = os.fspath(path)
    if not p:
        raise ConfigError(f"{option} needs a file path, got an empty string")
    if os.path.isdir(p):
        raise ConfigError(f"{option} {p} is a folder; give a file path such as {os.path.join(p, 'out.rrd')}")
    parent = os.path.dirname(os.path.abspath(p))
    if not os.path.isdir(parent):
        raise ConfigError(f"{option} {p}: the folder {parent} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {p}: the folder {parent} is not writable; choose another path")
    if not may_exist and os.path.lexists(p):
        raise ConfigError(f"{option} {p} already exists; choose another path (nothing is overwritten)")
    return p


def check_viewer_url(url: str | None, option: str = "--connect") -> str:
    """A Rerun viewer's gRPC URL (None or "" = :data:`DEFAULT_VIEWER_URL`), checked by the SDK's own parser.

    Raises
    ------
    ConfigError
        Not a ``rerun://``, ``rerun+http://`` or ``rerun+https://`` URL.
    """
    import rerun as rr

    u = url or DEFAULT_VIEWER_URL
    try:
        rr.GrpcSink(u)  # parses the URL, connects nothing
    except Exception as exc:  # rerun raises a RuntimeError naming the accepted schemes
        raise ConfigError(f"{option} {u!r} is not a Rerun viewer URL ({str(exc).splitlines()[0]}); "
                          f"e.g. {DEFAULT_VIEWER_URL}") from None
    return u


def viewer_listening(url: str, timeout_s: float = 1.0) -> bool:
    """True when something accepts a TCP connection at the URL's host and port (a quick probe).

    URLs without an explicit port are assumed reachable (the probe cannot tell).
    """
    parts = urlsplit(url.replace("rerun+", "", 1) if url.startswith("rerun+") else url)
    host, port = parts.hostname, parts.port
    if host is None or port is None:
        return True
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False
