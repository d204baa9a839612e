"""What a fel_mj log is, checked without reading it: the MCAP magic and footer, the log formats.

Imports nothing but the standard library, so a command that only hands a log to Rerun's own
tools (``fel-mj replay --save`` of a log with its prepared views) starts at once.
"""

from __future__ import annotations

import os

from fel_mj.errors import LogFormatError

__all__ = ["MCAP_MAGIC", "LOG_FORMAT", "READABLE_LOG_FORMATS", "check_mcap_file"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Written into the ``fel_mj`` metadata record; the reader checks it. Format 3 (``fel_mj_msgs``
#: types with headers, /clock, baselines, type hashes, trials from 1) replaced 2 and 1; the
#: reader reads all three.
LOG_FORMAT = "fel_mj-mcap/3"
READABLE_LOG_FORMATS = ("fel_mj-mcap/1", "fel_mj-mcap/2", LOG_FORMAT)


def check_mcap_file(path: str | os.PathLike[str]) -> str:
    """Check that ``path`` is a complete MCAP file; return it as a str.

    Raises
    ------
    LogFormatError
        Missing file, not an MCAP file, or an MCAP file with no footer (truncated).
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise LogFormatError(f"{p}: no such file; expected a run's .mcap log")
    if not os.path.isfile(p):
        raise LogFormatError(f"{p} is not a file; expected a run's .mcap log")
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise LogFormatError(f"{p} is not an MCAP file (no MCAP magic bytes)")
        f.seek(0, os.SEEK_END)
        size = f.tell()
        tail = b""
        if size >= 2 * len(MCAP_MAGIC):
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            tail = f.read()
    if tail != MCAP_MAGIC:
        raise LogFormatError(f"{p} is truncated (no MCAP footer: the run was killed?); "
                             f"recover its complete chunks with: fel-mj recover {p}")
    return p
