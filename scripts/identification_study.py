"""The identification study of docs/identification.md (001 Section IV): a plant the user does not know.

    python scripts/identification_study.py                      # the hidden-style set, noise-free and noisy
    python scripts/identification_study.py --no-noise           # the noise-free rows only (about a minute)
    python scripts/identification_study.py --legacy --figure docs/identification_bode.png
                                                                # issue 11's study (frequencies from the true plant)

Every plant is identified by ``identify_by_fel(plant, k_fb=..., mu=...)`` with no other setting:
the tool probes the loop, checks each frequency's convergence condition, picks the frequencies,
the filter and the rates, and refuses in one line what the method cannot reach.
"""

from __future__ import annotations

import argparse
import sys


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=None, help="seed of the drawn plants (default 17; legacy 0)")
    p.add_argument("--no-noise", action="store_true", help="skip the rows with sensor noise")
    p.add_argument("--legacy", action="store_true",
                   help="issue 11's four-method study instead (its frequencies come from the true plant's corners)")
    p.add_argument("--random", type=int, default=12, help="legacy: random plants (default 12)")
    p.add_argument("--seeds", type=int, default=10, help="legacy: noise seeds per plant (default 10; 0 skips)")
    p.add_argument("--figure", default=None, help="legacy: a Bode figure of the issue 11 plant's estimates (PNG)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.random < 0 or args.seeds < 0:
        print("identification_study: --random and --seeds must be >= 0", file=sys.stderr)
        return 2
    from fel_mj.lti.experiments import identification_study as st

    if not args.legacy:
        def progress(row):
            what = (f"{row['max_rel']:.1e} in {row['experiment']:.0f} s" if row["outcome"] == "identified"
                    else f"{row['outcome']} ({row.get('condition', '')})")
            print(f"  {row['label']}: {what}", file=sys.stderr, flush=True)
        rows = st.unknown_plant_study(seed=17 if args.seed is None else args.seed, noisy=not args.no_noise,
                                      progress=progress)
        print(st.format_unknown(rows))
        return 0
    acc = st.accuracy_study(args.random, 0 if args.seed is None else args.seed)
    stops = st.stop_rule_study()
    noise = {}
    if args.seeds:
        noise = {name: st.noise_study(plant, seeds=args.seeds)
                 for name, plant in (("issue 11", st.ISSUE_PLANT), ("001 Section V", st.SUGIMOTO_PLANT))}
    out = ["### Noise-free: worst relative coefficient error, 60 s per frequency, n0 unknown", "",
           st.format_accuracy(acc),
           "### Stop rules on 001's example (w = 1, 2 rad/s, n0 = 1 known, 60 s)", "", st.format_stops(stops)]
    for name, res in noise.items():
        out += [f"### Sensor noise std 0.01 on y, {name}: worst relative coefficient error over seeds", "",
                st.format_noise(res)]
    print("\n".join(out))
    if args.figure:
        st.bode_figure(args.figure)
        print(f"figure: {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
