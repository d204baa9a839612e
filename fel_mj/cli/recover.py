"""Recover every complete chunk of a truncated MCAP log (e.g. a run killed with SIGKILL).

    fel-mj recover logs/<run>/run.mcap     # writes logs/<run>/run.recovered.mcap

Never overwrites a file without --overwrite (and never the damaged log). Bad input prints one
line and exits with status 2, before anything is read.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None, prog: str = "fel-mj recover") -> int:
    from fel_mj.cli.common import HelpFormatter, Parser

    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("log", help="the damaged .mcap file")
    p.add_argument("-o", "--output", default=None,
                   help="where to write (default: LOG.recovered.mcap next to it; must not exist)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    a = p.parse_args(argv)

    from fel_mj.errors import FelError
    from fel_mj.record.recover import recover

    try:
        report = recover(a.log, a.output, overwrite=a.overwrite)
    except FelError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    print(report.summary_line())
    return 0

