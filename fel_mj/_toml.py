"""Reading a TOML file the user names: one line naming the file for every way it can be wrong.

TOML is UTF-8 by definition; a file in another encoding (Latin-1, UTF-16) is refused with its
name, the offending byte and where it is, instead of a UnicodeDecodeError traceback.
"""

from __future__ import annotations

import os
import pathlib
import tomllib
from typing import Any

from fel_mj.errors import ConfigError

__all__ = ["load_toml_file", "decode_utf8"]

#: A TOML file the CLI reads is a few KB; a larger one is refused before it is read.
MAX_TOML_BYTES = 16 * 2 ** 20


def decode_utf8(data: bytes, what: str) -> str:
    """``data`` as UTF-8 text, or ConfigError naming ``what``, the byte and its offset."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = data[exc.start:exc.start + 1]
        raise ConfigError(f"{what}: not UTF-8 text (byte 0x{bad.hex()} at offset {exc.start}); "
                          f"save it as UTF-8") from None


def load_toml_file(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """Parse a TOML file; ConfigError (one line, ``"<what> <path>: ..."``) for a missing, unreadable,
    oversized, non-UTF-8 or malformed file."""
    p = pathlib.Path(path).expanduser()
    label = f"{what} {p}"
    try:
        if not p.is_file():
            raise ConfigError(f"{what} file not found: {p}")
        size = p.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ConfigError(f"{label}: {size} bytes is too large for a TOML settings file "
                              f"(at most {MAX_TOML_BYTES // 2 ** 20} MB)")
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{label}: cannot read: {exc.strerror or exc}") from None
    text = decode_utf8(data, label)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{label}: not valid TOML: nested too deeply") from None
