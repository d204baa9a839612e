"""Replay a run's MCAP log in Rerun with the prepared views.

    fel-mj replay logs/<run>/run.mcap                      # spawn a viewer (needs a display)
    fel-mj replay logs/<run>/run.mcap --save-rrd out.rrd   # headless: write a recording file
    fel-mj replay logs/<run>/run.mcap --connect            # stream to a running `rerun`

Rerun's own MCAP importer reads the log; the replay adds the blueprint and the
per-trial entities (the run's run.views.rrd, or derived from the log). Bad input
(missing file, not MCAP, another program's MCAP, a truncated log or a damaged chunk;
a --save-rrd folder that does not exist, a URL that is no Rerun URL or where no viewer
listens, a view rate that is not finite and >= 0, a --save-rrd file that exists without
--overwrite) prints one line and exits with status 2, before any file is written.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None, prog: str = "fel-mj replay") -> int:
    from fel_mj._argparse import deprecated_alias
    from fel_mj.cli.common import HelpFormatter, Parser
    from fel_mj.record.checks import DEFAULT_VIEWER_URL

    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("log", help="a run's .mcap log (logs/<run>/run.mcap)")
    p.add_argument("--save-rrd", metavar="OUT.rrd", help="write the recording to this .rrd file (works headless)")
    p.add_argument("--connect", nargs="?", const="", default=None, metavar="URL",
                   help=f"stream to a running viewer (URL: {DEFAULT_VIEWER_URL} when none is given)")
    p.add_argument("--spawn", action="store_true", help="spawn a viewer even with --save-rrd/--connect")
    p.add_argument("--view-rate", type=float, default=None, metavar="HZ",
                   help="rate of the derived time-series plots [Hz], at most the log's (default: the log's "
                        "view rate); derives the views from the log even when the run left them")
    p.add_argument("--overwrite", action="store_true", help="let --save-rrd replace an existing file")
    deprecated_alias(p, "--save", "--save-rrd", dest="save_rrd", metavar="OUT.rrd")
    a = p.parse_args(argv)

    import os

    from fel_mj.errors import ConfigError, FelError
    from fel_mj.record.replay import replay

    save, tmp = a.save_rrd, None
    try:
        if save is not None:
            from fel_mj.outfiles import check_output_file

            target = check_output_file(save, "--save-rrd", overwrite=a.overwrite)  # before the log is read
            if os.path.exists(target) and os.path.exists(a.log) and os.path.samefile(target, a.log):
                raise ConfigError(f"--save-rrd {save} is the log being replayed: give another file")
        if save and a.overwrite and os.path.lexists(save):
            # replaced only by a whole new recording: written beside it, renamed over it at the end
            tmp = str(target.with_name(f".{target.name}.replacing-{os.getpid()}.rrd"))
            save = tmp
        line = replay(a.log, save=save, connect=a.connect, spawn=True if a.spawn else None,
                      view_rate_hz=a.view_rate)
        if tmp is not None:
            os.replace(tmp, a.save_rrd)
            line = line.replace(tmp, a.save_rrd)
    except FelError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)
    print(line)
    return 0

