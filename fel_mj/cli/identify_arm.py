"""Identify the arm by FEL frequency response around a posture (001 Section IV) and compare with MuJoCo.

    fel-mj identify-arm                                  # table; logs/<stamp>-identify-arm/ holds the figure
    fel-mj identify-arm --posture 0.3,1.8 --frequencies 1,3,9,27 --figure arm_bode.png

Prints the runs, the error against mujoco.mjd_transitionFD per channel, and 000's SPR test of
K_fb on the identified model and on the linearization; writes 2x2 Bode plots (magnitude and
phase) and the printed table into a new run folder ``OUT-DIR/<YYYYmmdd-HHMMSS>-identify-arm/``
(``arm_identification.png``, ``identification.txt``), or the figure alone to ``--figure PATH``
(a folder: ``PATH/arm_identification.png``). Every path is checked before the identification
runs; an existing file is never replaced without ``--overwrite``. Everything is callable from
Python: :func:`fel_mj.arm.identify.arm_study`.
"""

from __future__ import annotations

import argparse
import sys

from fel_mj.cli.common import HelpFormatter, Parser


#: The figure's name in the run folder, or in a folder given as --figure.
FIGURE = "arm_identification.png"


def _floats(n: int | None):
    def parse(text: str):
        try:
            v = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
        if n is not None and len(v) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return v
    return parse


def main(argv=None, prog: str = "fel-mj identify-arm") -> int:
    from fel_mj.arm import identify as ai

    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("--posture", type=_floats(2), default=list(ai.DEFAULT_POSTURE), metavar="Q1,Q2",
                   help="joint angles [rad]")
    p.add_argument("--frequencies", type=_floats(None), default=list(ai.DEFAULT_FREQUENCIES), metavar="W1,W2,...",
                   help="test frequencies [rad/s]")
    p.add_argument("--amplitude", type=float, default=0.02, help="sinusoid amplitude [rad]")
    p.add_argument("--periods", type=int, default=40, help="periods per run (at least 10 s)")
    p.add_argument("--rate", type=float, default=3.0, help="normalized learning rate c")
    p.add_argument("--figure", default=None, metavar="PNG",
                   help=f"write the Bode figure here instead of into a run folder (a folder: FOLDER/{FIGURE})")
    p.add_argument("--out-dir", default="logs", metavar="DIR",
                   help="parent folder of the run folder (without --figure)")
    p.add_argument("--overwrite", action="store_true", help="let --figure replace an existing file")
    args = p.parse_args(argv)
    from fel_mj.cli.common import EXIT_DISK_FULL, guarded
    from fel_mj.errors import ConfigError
    from fel_mj.outfiles import check_output_file, save_figure
    from fel_mj.runs import check_writable_dir, make_run_dir, write_text_atomic

    def body() -> int:
        if args.periods < 1:
            raise ConfigError(f"--periods must be a positive integer, got {args.periods}")
        # every output before the computation: a bad path fails now, not after the runs
        figure = None if args.figure is None else check_output_file(args.figure, "--figure",
                                                                     overwrite=args.overwrite,
                                                                     default_name=FIGURE, figure=True)
        if figure is None:
            check_writable_dir(args.out_dir, what="--out-dir")
        try:
            res = ai.arm_study(posture=args.posture, frequencies=args.frequencies, amplitude=args.amplitude,
                               periods=args.periods, rate=args.rate)
        except ValueError as exc:  # numpy's own (a singular fit): bad input, one line
            raise ConfigError(str(exc)) from None
        text = ai.format_study(res)
        print(text)
        fig = ai.bode_figure_object(res["ident"], res["lin"])
        try:
            if figure is None:
                run_dir = make_run_dir("identify-arm", args.out_dir)
                write_text_atomic(run_dir / "identification.txt", text + "\n")
                figure = run_dir / FIGURE
                print(f"run folder: {run_dir}")
            save_figure(fig, figure, dpi=70)
        except OSError as exc:
            from fel_mj.arm.outputs import is_disk_full

            print(f"{prog}: error: {figure}: {exc.strerror or exc}", file=sys.stderr)
            return EXIT_DISK_FULL if is_disk_full(exc) else 2
        print(f"figure: {figure}")
        return 0

    return guarded(prog, body)
