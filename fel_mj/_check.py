"""The one checker of a scalar setting shared by the arm and the recorders.

Every room states its own message (``"must be a positive number [m]"``, ...); the test
itself (a finite number, ``> 0`` or ``>= 0``) lives here once.
"""

from __future__ import annotations

import math
from typing import Any

from fel_mj.errors import ConfigError

__all__ = ["finite_number"]


def finite_number(x: Any, name: str, *, strict: bool, must: str, error: type[Exception] = ConfigError,
                  refuse_bool: bool = False) -> float:
    """``float(x)`` if it is finite and ``> 0`` (``strict``) or ``>= 0``, else ``error``.

    The message is ``f"{name} {must}, got {x!r}"``, e.g. ``"height must be a positive
    number [m], got -1.0"``. ``refuse_bool`` also refuses ``True``/``False``.
    """
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise error(f"{name} {must}, got {x!r}") from None
    if (refuse_bool and isinstance(x, bool)) or not (math.isfinite(v) and (v > 0 if strict else v >= 0)):
        raise error(f"{name} {must}, got {x!r}")
    return v
