"""Run folders, atomic JSON, the git commit, and SIGTERM as an exception.

A run never overwrites an existing folder: ``logs/<YYYYmmdd-HHMMSS>-<task>/``
is created with ``exist_ok=False``; if that name is taken (two runs in the same
second) the suffix ``-2``, ``-3``, ... is added.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import pathlib
import re
import signal
import subprocess
import tempfile
from typing import Any

from fel_mj._io import write_text_atomic
from fel_mj.errors import ConfigError

__all__ = ["make_run_dir", "task_slug", "git_commit", "write_json_atomic", "Terminated",
           "sigterm_as_exception", "check_writable_dir"]

_SLUG = re.compile(r"[^A-Za-z0-9._-]+")


def task_slug(task: str) -> str:
    """A folder-safe task name: ``"digit 8"`` -> ``"digit-8"``."""
    s = _SLUG.sub("-", str(task)).strip("-.")
    if not s:
        raise ConfigError(f"task name must contain a letter or digit, got {task!r}")
    return s[:60]


def check_writable_dir(path: str | os.PathLike[str], what: str = "out-dir") -> pathlib.Path:
    """The folder runs go into (created later if missing): it must be possible to make a folder in it.

    The check makes and removes an empty probe folder in ``path`` or its nearest
    existing ancestor (``os.access`` alone says yes to root everywhere, even in
    ``/proc``), so nothing is left behind.

    Raises
    ------
    ConfigError
        ``"<what> <path>: <reason>"``.
    """
    p = pathlib.Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what} {p} exists and is not a folder")
    parent = p if p.exists() else next((a for a in p.parents if a.exists()), pathlib.Path("."))
    if not parent.is_dir():
        raise ConfigError(f"{what} {p}: {parent} is not a folder")
    try:
        probe = tempfile.mkdtemp(prefix=".fel_mj-probe-", dir=parent)
        os.rmdir(probe)
    except OSError as e:
        raise ConfigError(f"{what} {p}: {e.strerror or e}") from None
    return p


def make_run_dir(task: str, out_dir: str | os.PathLike[str] = "logs", *,
                 now: _dt.datetime | None = None) -> pathlib.Path:
    """Create and return a fresh run folder ``out_dir/<YYYYmmdd-HHMMSS>-<task>[-n]``.

    Parameters
    ----------
    task : str
        Short task name (made folder-safe by :func:`task_slug`).
    out_dir : path-like
        Parent folder (``logs`` by default); created if missing.

    Raises
    ------
    ConfigError
        The folder cannot be made (``"out-dir <path>: <reason>"``).
    now : datetime, optional
        The time stamp (UTC now by default).
    """
    root = check_writable_dir(out_dir)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"out-dir {root}: {e.strerror or e}") from None
    stamp = (now or _dt.datetime.now(_dt.timezone.utc)).strftime("%Y%m%d-%H%M%S")
    base = f"{stamp}-{task_slug(task)}"
    for n in range(1, 1000):
        p = root / (base if n == 1 else f"{base}-{n}")
        try:
            p.mkdir(exist_ok=False)
            return p
        except FileExistsError:
            continue
        except OSError as e:
            raise ConfigError(f"out-dir {root}: {e.strerror or e}") from None
    raise ConfigError(f"cannot create a run folder {base} in {root}: 999 names taken")


def git_commit(path: str | os.PathLike[str] | None = None) -> str | None:
    """The commit of the git work tree holding ``path`` (this package by default), or None.

    A ``+dirty`` suffix says the tree has uncommitted changes to tracked files.
    """
    where = pathlib.Path(path) if path else pathlib.Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        commit = out.stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--"], cwd=where, capture_output=True, timeout=5)
        return commit + ("+dirty" if dirty.returncode == 1 else "")
    except (OSError, subprocess.SubprocessError):
        return None


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> pathlib.Path:
    """Write ``obj`` as indented JSON: a temporary file in the same folder, then ``os.replace``."""
    path = pathlib.Path(path)
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False, default=_json_default) + "\n"
    return write_text_atomic(path, text)


def _json_default(x):
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, pathlib.Path):
        return str(x)
    raise TypeError(f"not JSON-serializable: {type(x).__name__}")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an exception so every ``finally`` runs (logs are finished)."""


def sigterm_as_exception() -> None:
    """Make SIGTERM raise :class:`Terminated` in the main thread."""

    def _handler(signum, frame):
        raise Terminated(f"terminated by signal {signum}")

    signal.signal(signal.SIGTERM, _handler)
