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

__all__ = ["make_run_dir", "task_slug", "git_commit", "write_json_atomic", "json_finite", "Terminated",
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
    if not os.fspath(path):  # pathlib reads "" as ".": the current folder would be used silently
        raise ConfigError(f"{what} needs a folder path, got an empty string")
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
    """Write ``obj`` as indented JSON: a temporary file in the same folder, then ``os.replace``.

    JSON has no NaN or infinity: a non-finite number is written as ``null``, and a mapping at the top
    gets the key ``"non_finite"`` listing where (``"trials[1].pen_error_rms_mm"``), so that the file is
    always written and says what it could not hold.
    """
    path = pathlib.Path(path)
    where: list[str] = []
    clean = json_finite(obj, where)
    if where and isinstance(clean, dict):
        clean["non_finite"] = sorted(set(where) | set(clean.get("non_finite") or []))
    text = json.dumps(clean, indent=2, sort_keys=False, allow_nan=False, default=_json_default) + "\n"
    return write_text_atomic(path, text)


def json_finite(obj: Any, where: list[str] | None = None, at: str = "") -> Any:
    """A copy of ``obj`` for JSON: every non-finite float (numpy's too) ``None``, its place added to ``where``."""
    import math

    if isinstance(obj, dict):
        return {k: json_finite(v, where, f"{at}.{k}" if at else str(k)) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_finite(v, where, f"{at}[{i}]") for i, v in enumerate(obj)]
    if type(obj).__module__ == "numpy":
        try:
            obj = _json_default(obj)
        except TypeError:  # not an array or a scalar: json.dumps says so
            return obj
        if isinstance(obj, list):
            return json_finite(obj, where, at)
    if isinstance(obj, float) and not math.isfinite(obj):
        if where is not None:
            where.append(at or "(top)")
        return None
    return obj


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
    """Make SIGTERM raise :class:`Terminated` and SIGINT KeyboardInterrupt in the main thread, once.

    After the first of them the process ignores both while it finishes its files: a second
    Ctrl-C during the finish would otherwise cut a log or a summary short.
    """

    def _handler(signum, frame):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if signum == signal.SIGTERM:
            raise Terminated(f"terminated by signal {signum}")
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _handler)
    signal.signal(signal.SIGINT, _handler)


class deferred_signals:
    """A block that Ctrl-C (SIGINT) and SIGTERM do not cut in two: they are held and raised at its end.

    Listeners get a segment one after the other; a second Ctrl-C between two of them once
    left a summary that counted a trial the log did not hold. The loop hands each segment
    to every listener, and finishes the files at the end, inside this block. Outside the
    main thread (where handlers cannot be set) it does nothing.
    """

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self):
        import threading

        self._held: list = []
        self._old = {}
        if threading.current_thread() is not threading.main_thread():
            return self
        for sig in self._SIGNALS:
            old = signal.getsignal(sig)
            if old in (signal.SIG_IGN, None):
                continue
            self._old[sig] = old
            signal.signal(sig, lambda signum, frame: self._held.append((signum, frame)))
        return self

    def __exit__(self, *exc) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        if self._held and exc[0] is None:
            signum, frame = self._held[0]
            old = self._old.get(signum)
            if callable(old):
                old(signum, frame)  # raises KeyboardInterrupt / Terminated now, between segments
            elif old == signal.SIG_DFL:
                signal.raise_signal(signum)
        return False
