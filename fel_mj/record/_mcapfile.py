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

__all__ = ["MCAP_MAGIC", "LOG_FORMAT", "READABLE_LOG_FORMATS", "check_mcap_file", "check_chunks", "crc32",
           "decode_log_metadata", "check_mjcf_attachment"]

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


def _finite(x) -> bool:
    import math

    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def decode_log_metadata(raw, path: str) -> dict:
    """The ``fel_mj`` metadata record of a log, decoded and checked (a received log may be crafted).

    Raises
    ------
    LogFormatError
        One line naming the entry, its value and what is accepted.
    """
    import json
    import math

    m = dict(raw)

    def bad(key: str, accepted: str) -> LogFormatError:
        return LogFormatError(f"{path}: its fel_mj metadata has {key} = {str(raw.get(key))[:40]!r}; expected "
                              f"{accepted} (a damaged or crafted log)")

    def js(key: str):
        try:
            return json.loads(m[key])
        except (ValueError, TypeError, RecursionError):
            raise bad(key, "JSON") from None

    if "joint_names" in m:
        v = js("joint_names")
        if not (isinstance(v, list) and 1 <= len(v) <= 64 and all(isinstance(x, str) and x for x in v)):
            raise bad("joint_names", "a JSON list of joint names")
        m["joint_names"] = v
    if "link_lengths" in m:
        v = js("link_lengths")
        if not (isinstance(v, list) and all(_finite(x) and x > 0 for x in v)):
            raise bad("link_lengths", "a JSON list of positive lengths [m]")
        m["link_lengths"] = v
    for key in ("tf_frames", "tf_static_frames"):
        if key in m:
            v = js(key)
            if not (isinstance(v, list) and all(isinstance(x, list) and len(x) == 2 and all(isinstance(y, str) for y in x)
                                                for x in v)):
                raise bad(key, "a JSON list of [parent, child] frame names")
            m[key] = v
    for key, low, strict in (("dt", 0.0, True), ("view_rate_hz", 0.0, False), ("pen_z", -math.inf, False)):
        if key in m:
            try:
                v = float(m[key])
            except (TypeError, ValueError):
                raise bad(key, "a number") from None
            if not math.isfinite(v) or v < low or (strict and v <= low):
                raise bad(key, f"a finite number {'>' if strict else '>='} {low:g}" if low > -math.inf else
                          "a finite number")
            m[key] = v
    for key, low in (("view_stride", 1), ("stamp_origin_ns", 0), ("seed", None)):
        text = m.get(key)
        if key in ("stamp_origin_ns", "seed") and not text:
            m[key] = 0 if key == "stamp_origin_ns" else None
            continue
        if text is None:
            continue
        try:
            v = int(text)
        except (TypeError, ValueError):
            raise bad(key, "an integer" + (f" >= {low}" if low is not None else "")) from None
        if low is not None and v < low:
            raise bad(key, f"an integer >= {low}")
        m[key] = v
    m["git_commit"] = m.get("git_commit") or None
    m.setdefault("stamps", "sim")
    if m["stamps"] not in ("sim", "wall"):
        raise bad("stamps", "'sim' or 'wall'")
    return m


def check_mjcf_attachment(data: bytes, name: str, path: str) -> None:
    """A log's MJCF attachment checked without compiling it: well-formed XML under ``<mujoco>``, and
    nothing that would read another file (``<include>``, a ``file`` attribute, asset folders): a
    received log must not make this machine read its files.

    Raises
    ------
    LogFormatError
    """
    import xml.etree.ElementTree as ET

    where = f"{path}: its MJCF attachment {name!r}"
    try:
        root = ET.fromstring(data)
    except (ET.ParseError, ValueError, RecursionError) as exc:
        raise LogFormatError(f"{where} is not well-formed XML ({str(exc).splitlines()[0][:80]}); expected the run's "
                             f"MJCF model (a damaged or crafted log)") from None
    if root.tag != "mujoco":
        raise LogFormatError(f"{where} has the root <{root.tag}>, expected <mujoco> (a damaged or crafted log)")
    for el in root.iter():
        if el.tag == "include":
            raise LogFormatError(f"{where} uses <include file={el.get('file')!r}>: a received log may not read "
                                 f"other files (refused)")
        for attr in ("file", "meshdir", "texturedir", "assetdir"):
            if attr in el.attrib:
                raise LogFormatError(f"{where} names a file (<{el.tag} {attr}={el.get(attr)!r}>): a received log "
                                     f"may not read other files (refused)")
