"""Recover every complete chunk of a truncated MCAP log (e.g. a run killed with SIGKILL).

    python scripts/recover_mcap.py logs/<run>/run.mcap     # writes logs/<run>/run.recovered.mcap

Never overwrites a file. Bad input prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("log", help="the damaged .mcap file")
    p.add_argument("-o", "--output", default=None,
                   help="where to write (default: LOG.recovered.mcap next to it; must not exist)")
    a = p.parse_args(argv)

    from fel_mj.errors import FelError
    from fel_mj.record.recover import recover

    try:
        report = recover(a.log, a.output)
    except FelError as exc:
        print(f"recover_mcap.py: error: {exc}", file=sys.stderr)
        return 2
    print(report.summary_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
