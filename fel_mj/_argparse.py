"""Two argparse helpers every command line of the project shares (imports only the standard library).

- :func:`deprecated_alias` keeps an old spelling of an option working: it is hidden from the help,
  prints one warning naming the new spelling, and sets the new option's value.
- :func:`format_default` shows a default as a value (``10,2``, ``0.05``, ``logs``), never as a
  Python repr (``[10.0, 2.0]``) or the name of a constant.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["deprecated_alias", "format_default"]


class _Deprecated(argparse.Action):
    def __init__(self, option_strings, dest, *, new: str, value: Any = None, ignored: bool = False, **kw):
        self.new, self.value, self.ignored = new, value, ignored
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        what = (f"{option_string} does nothing and is ignored ({self.new})" if self.ignored
                else f"{option_string} is deprecated; use {self.new}")
        print(f"{parser.prog}: warning: {what}", file=sys.stderr)
        if not self.ignored:
            setattr(namespace, self.dest, self.value if self.nargs == 0 else values)


def deprecated_alias(parser: argparse.ArgumentParser | Any, old: str, new: str, *, dest: str | None = None,
                     nargs: Any = None, value: Any = None, metavar: str | None = None) -> None:
    """Accept ``old`` as a hidden alias of ``new`` (``dest``), with one warning when used.

    Parameters
    ----------
    parser : argparse.ArgumentParser or argument group
    old, new : str
        The old and the new spelling (``"--save"``, ``"--save-rrd"``).
    dest : str, optional
        The new option's destination; None makes ``old`` a no-op that says so (``new`` is then
        the reason shown).
    nargs : optional
        As argparse's; 0 for a flag (then ``value`` is what it sets).
    """
    if dest is None:
        parser.add_argument(old, action=_Deprecated, new=new, ignored=True, nargs=0, dest=argparse.SUPPRESS,
                            default=argparse.SUPPRESS)
        return
    parser.add_argument(old, action=_Deprecated, new=new, value=value, dest=dest, nargs=nargs, metavar=metavar,
                        default=argparse.SUPPRESS)


def format_default(value: Any) -> str:
    """A default as a user types it: a pair as ``10,2``, a number as ``%g``, a string as is."""
    if isinstance(value, (list, tuple)):
        return ",".join(format_default(v) for v in value)
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
