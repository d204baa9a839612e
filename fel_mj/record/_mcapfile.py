"""What a fel_mj log is, checked without reading it: the MCAP magic and footer, the log formats.

Imports nothing but the standard library, so a command that only hands a log to Rerun's own
tools (``fel-mj replay --save`` of a log with its prepared views) starts at once.
"""

from __future__ import annotations

import os

from fel_mj.errors import LogFormatError

try:  # zlib-ng's CRC-32 (the same checksum, with the CPU's carry-less multiply: ~10x zlib's here)
    from zlib_ng.zlib_ng import crc32
except ImportError:  # pragma: no cover - zlib-ng is a dependency; zlib's is the same function
    from zlib import crc32

__all__ = ["MCAP_MAGIC", "LOG_FORMAT", "READABLE_LOG_FORMATS", "check_mcap_file", "check_chunks", "crc32"]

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


def check_chunks(path: str, summary) -> None:
    """Check every chunk of a log against its CRC (each decompressed once, nothing parsed).

    For a command that hands the log to another program (Rerun's importer checks no CRC, and a
    flipped bit would reach the viewer as a wrong number).

    Parameters
    ----------
    path : str
    summary : mcap.records.Summary
        The file's summary (its chunk indexes).

    Raises
    ------
    LogFormatError
        A chunk that does not decompress or fails its CRC.
    """
    import struct

    head = struct.Struct("<BQQQQI")
    with open(path, "rb") as f:
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset)
            raw = f.read(ci.chunk_length)
            try:
                _op, _len, _t0, _t1, size, crc = head.unpack_from(raw, 0)
                (clen,) = struct.unpack_from("<I", raw, head.size)
                comp = raw[head.size + 4:head.size + 4 + clen].decode()
                at = head.size + 4 + clen
                (rlen,) = struct.unpack_from("<Q", raw, at)
                data = raw[at + 8:at + 8 + rlen]
                if comp == "zstd":
                    import zstandard

                    data = zstandard.decompress(data, max_output_size=size)
                elif comp == "lz4":
                    import lz4.frame

                    data = lz4.frame.decompress(data)
                elif comp != "":
                    raise ValueError(f"unknown compression {comp!r}")
                ok = len(data) == size and (crc == 0 or crc32(data) == crc)
                why = "" if ok else f"CRC or size check failed at offset {ci.chunk_start_offset}"
            except Exception as exc:  # a chunk whose framing or compressed data is broken
                ok, why = False, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            if not ok:
                raise LogFormatError(f"{path} has a damaged chunk ({why}); run: fel-mj recover {path} "
                                     f"(it keeps every intact chunk)")
