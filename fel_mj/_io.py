"""Atomic file writes shared by every room: a file is complete or absent, never half written.

The bytes go to a temporary file in the destination folder, are flushed and fsync'ed,
and the temporary file is renamed over the destination (``os.replace`` is atomic on
POSIX). On any failure the temporary file is removed and the destination is untouched.
"""

from __future__ import annotations

import os
import pathlib
import tempfile

__all__ = ["write_bytes_atomic", "write_text_atomic"]


def _umask() -> int:
    """The process umask (mkstemp makes 0600 files; the result gets the usual mode)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def write_text_atomic(path: str | os.PathLike[str], text: str) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    return write_bytes_atomic(path, text.encode("utf-8"))
