"""Write one-stroke characters with the two-link arm, learning over trials (001 Fig. 3).

    fel-mj write 8                      # 10 trials of MIMO-FEL, table, logs/<run>/
    fel-mj write 0 8 --controller regressor-fel --trials 5   # one run per character
    fel-mj write 8 --compare            # every controller, the target table
    fel-mj write 8 --mimo-variant 001   # 001 eqs. (4), (6), (7) as printed
    fel-mj write 8 --delay-ms 10        # a sensor delay: the default alpha is lowered for it
    fel-mj write 8 --controller examples/my_learner.py:MyIlc   # a learner of your own
    fel-mj write 8 --save-params p.npz; fel-mj write 8 --load-params p.npz --freeze

Everything here is callable from Python: :func:`fel_mj.arm.write_character`.
"""

from __future__ import annotations

from fel_mj.cli.common import pair, run_main, run_parser


def _per_char_rrd(args, chars: list[str]) -> list[str] | None:
    """With several characters, one ``--save-rrd`` file per character (``out.rrd`` -> ``out-8.rrd``), each
    checked now (never replaced without --overwrite); None for one character or no --save-rrd."""
    from fel_mj.arm.api import _per_char
    from fel_mj.outfiles import check_output_file

    if not getattr(args, "save_rrd", None) or len(chars) < 2:
        return None
    names = [_per_char(args.save_rrd, c, ".rrd") for c in chars]
    for n in names:
        check_output_file(n, "--save-rrd", overwrite=args.overwrite)
    args.save_rrd = None  # each run is given its own name (the recording options' check skips the common one)
    return names


def main(argv=None, prog: str = "fel-mj write") -> int:
    import fel_mj.arm.references as refs
    from fel_mj.arm.api import character_task, write_character

    parser = run_parser(__doc__.splitlines()[0], prog=prog)
    t = parser.add_argument_group("the characters")
    t.add_argument("chars", nargs="+", metavar="CHAR", help="one or more characters, e.g. 0 8")
    t.add_argument("--height", type=float, default=None, help=f"cap height [m] (default: {refs.HEIGHT:g})")
    t.add_argument("--duration", type=float, default=None,
                   help=f"writing time of one character [s] (default: {refs.CHAR_DURATION:g})")
    t.add_argument("--center", type=pair, default=None, metavar="X,Y",
                   help="centre of the character relative to the shoulder [m] "
                        f"(default: {refs.CENTER[0]:g},{refs.CENTER[1]:g}; write --center=-0.05,0.3 for x < 0)")
    t.add_argument("--elbow", choices=("down", "up"), default=None, help=f"elbow configuration (default: {refs.ELBOW})")

    def build(args, config):
        chars = [c for arg in args.chars for c in (arg if len(arg) > 1 and arg.isdigit() else [arg])]
        tasks = [character_task(c, height=args.height, center=args.center, duration=args.duration,
                                elbow=args.elbow, config=config) for c in chars]

        rrds = _per_char_rrd(args, chars)

        def runner(config, listeners, progress):
            # write_character names one parameter / summary file per character (p.npz -> p-8.npz), and so
            # does --save-rrd here (out.rrd -> out-8.rrd): every name was checked above, before any run
            if rrds is not None:
                names = iter(rrds)
                own = listeners

                def listeners(run_dir):
                    return own(run_dir, save_rrd=next(names))

                listeners.writes_log = own.writes_log
            return write_character(chars, height=args.height, center=args.center, duration=args.duration,
                                   elbow=args.elbow, config=config, listeners=listeners, progress=progress)

        return tasks, runner

    return run_main(parser, build, argv)
