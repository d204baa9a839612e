"""Measure what logging costs: the same run with and without the recorders.

    python -m fel_mj.record.bench [--trials 10] [--repeats 5] [--view-rate 200] [--live] [--inline]
    python -m fel_mj.record.bench --replay [--trials 10] [--repeats 7]
    python -m fel_mj.record.bench --parts [--trials 10] [--repeats 7]
    valgrind --tool=cachegrind --cache-sim=no python -m fel_mj.record.bench --once {none,off,on,inline}

Runs a digit-8 task (MIMO-FEL, no baselines) alternately with logging off and
with the MCAP writer (and, with ``--live``, the Rerun stream to a file; with
``--inline``, also the MCAP writer writing in the loop's thread), interleaved,
and prints the medians over the repetitions of each one's cost against the run
without logging beside it: process CPU (the writer thread included), the loop
thread's CPU, wall time; and the log size. With ``--replay``, the wall time of
``fel-mj replay --save-rrd`` against Rerun's own ``rerun mcap convert`` on the same
log. Timings are only meaningful as ratios measured side by side on the same machine.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import tempfile
import time
from typing import Any

from fel_mj.record.checks import DEFAULT_VIEW_RATE_HZ


class _Timed:
    """Wraps a listener and adds up the wall time spent inside its calls, per kind of call."""

    def __init__(self, inner, clock: dict[str, float]) -> None:
        self.inner, self.clock = inner, clock

    def _call(self, name, *a):
        t0 = time.perf_counter()
        try:
            return getattr(self.inner, name)(*a)
        finally:
            self.clock[name] = self.clock.get(name, 0.0) + time.perf_counter() - t0

    def on_run_start(self, info):
        self._call("on_run_start", info)

    def on_segment(self, segment):
        self._call("on_segment", segment)

    def on_event(self, t, level, message):
        self._call("on_event", t, level, message)

    def on_run_end(self, summary, error):
        self._call("on_run_end", summary, error)


class _CpuProbe:
    """Reads the CPU clocks: the first listener at ``on_run_start``, the last at ``on_run_end``
    (after the writer has joined its thread and finished the file)."""

    def __init__(self, clocks: dict[str, float], role: str) -> None:
        self.clocks, self.role = clocks, role

    def on_run_start(self, info):
        if self.role == "start":
            self.clocks["main0"], self.clocks["proc0"] = time.thread_time(), time.process_time()

    def on_segment(self, segment):
        pass

    def on_event(self, t, level, message):
        pass

    def on_run_end(self, summary, error):
        if self.role == "end":
            self.clocks["main"] = time.thread_time() - self.clocks["main0"]
            self.clocks["proc"] = time.process_time() - self.clocks["proc0"]


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = len(xs) // 2
    return xs[k] if len(xs) % 2 else 0.5 * (xs[k - 1] + xs[k])


def measure(trials: int = 10, repeats: int = 5, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ, live: bool = False,
            out_dir: str | None = None, inline: bool = False) -> dict[str, float]:
    """The cost of logging: the same run without recorders and with them, interleaved, ``repeats`` times.

    Each repetition runs every mode once, back to back (the order rotates from one
    repetition to the next), and a mode's cost is its ratio to the "off" run of the same
    repetition; the medians over the repetitions are reported, with their range: runs
    side by side share the machine's load, so their ratio is steadier than either time.
    Three clocks: the whole process's CPU time (the loop and the writer thread, from the
    run's start to its end: the writer's start and finish included), the loop thread's CPU
    time, and the loop's wall time. Within each logged run, the time spent inside the
    listeners' per-segment calls is also taken against the rest of the loop
    (``overhead_in_run``).

    Returns
    -------
    dict
        For each logged mode (``"on"``, with ``inline`` also ``"inline"``, the writer in the
        loop's thread): ``cpu_proc_<mode>``, ``cpu_main_<mode>``, ``wall_<mode>`` (median of
        on/off - 1) and ``..._range`` ((min, max)); ``overhead_in_run``, ``fixed_s``,
        ``thread_cpu_share`` (the writer thread's CPU time / the loop's wall time), medians;
        ``wall_off_s``, ``cpu_off_s`` (medians); ``mcap_bytes``, ``bytes_per_trial``,
        ``bytes_per_sim_s``, ``sim_time_s``.
    """
    from fel_mj.arm.api import RunConfig, write_character
    from fel_mj.record import cli

    out = out_dir or tempfile.mkdtemp(prefix="fel_mj_bench_")
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    argv = ["--view-rate", str(view_rate_hz), "--no-figure", "--no-views"]  # the MCAP writer (and the live view) only
    cfg = RunConfig(trials=trials, out_dir=out, baselines=False, controller="mimo-fel")
    modes = ("off", "on", "inline") if inline else ("off", "on")
    runs: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
    size, sim = 0, 0.0
    shares: list[float] = []
    fixeds: list[float] = []
    thread_shares: list[float] = []
    write_character("8", config=RunConfig(trials=1, out_dir=out, baselines=False, controller="mimo-fel"),
                    listeners=lambda d: cli.make_listeners(parser.parse_args(argv), d))  # warm-up: imports, caches
    # The objects of the imports (some 95k: mujoco, numpy, rerun, ...) out of the collector's reach: a
    # full (generation-2) collection of them takes ~100 ms, about a third of a run, and falls about once
    # a run, in or out of the timed span, whether the run logs or not; frozen, the collections the
    # run's own allocations trigger (the writer's included) still run and are charged to it.
    gc.collect()
    gc.freeze()
    for rep in range(repeats):
        order = modes[rep % len(modes):] + modes[:rep % len(modes)]
        for mode in order:
            made: list = []
            cpu: dict[str, float] = {}
            if mode == "off":
                def lis(d, cpu=cpu):
                    return [_CpuProbe(cpu, "start"), _CpuProbe(cpu, "end")]
            else:
                extra = ["--save-rrd", os.path.join(out, f"live{rep}{mode}.rrd")] if live else []
                args = parser.parse_args(argv + extra)
                clock: dict[str, float] = {}

                def lis(d, a=args, c=clock, m=mode, made=made, cpu=cpu):
                    xs = cli.make_listeners(a, d)
                    for x in xs:
                        if hasattr(x, "threaded"):
                            x.threaded = m == "on"
                            made.append(x)
                    return [_CpuProbe(cpu, "start")] + [_Timed(x, c) for x in xs] + [_CpuProbe(cpu, "end")]
            gc.collect()  # garbage of the run before is not charged to this one
            r = write_character("8", config=cfg, listeners=lis)[0]
            runs[mode].append({"wall": r.summary.wall_time_s, "main": cpu["main"], "proc": cpu["proc"]})
            if mode == "on":
                if made:
                    thread_shares.append(sum(x.thread_cpu_s for x in made) / r.summary.wall_time_s)
                per_seg = clock.get("on_segment", 0.0) + clock.get("on_event", 0.0)
                fixed = clock.get("on_run_start", 0.0) + clock.get("on_run_end", 0.0)
                shares.append(per_seg / (r.summary.wall_time_s - per_seg - fixed))
                fixeds.append(fixed)
                size = os.path.getsize(os.path.join(r.run_dir, "run.mcap"))
                sim = r.summary.sim_time_s
    gc.unfreeze()
    res: dict[str, Any] = {"wall_off_s": _median([x["wall"] for x in runs["off"]]),
                           "cpu_off_s": _median([x["proc"] for x in runs["off"]])}
    for mode in modes[1:]:
        for clk, key in (("proc", "cpu_proc"), ("main", "cpu_main"), ("wall", "wall")):
            ratios = [on[clk] / off[clk] - 1.0 for on, off in zip(runs[mode], runs["off"])]
            res[f"{key}_{mode}"] = _median(ratios)
            res[f"{key}_{mode}_range"] = (min(ratios), max(ratios))
            # the least of each against the least of the other: waiting for a core, and the slow runs of a
            # busy machine, are in neither (the other estimate; both are printed)
            res[f"{key}_{mode}_least"] = min(x[clk] for x in runs[mode]) / min(x[clk] for x in runs["off"]) - 1.0
    res.update({"thread_cpu_share": _median(thread_shares), "overhead_in_run": _median(shares),
                "fixed_s": _median(fixeds), "mcap_bytes": float(size), "bytes_per_trial": size / trials,
                "bytes_per_sim_s": size / sim if sim else float("nan"), "sim_time_s": sim, "repeats": repeats})
    return res


def measure_parts(trials: int = 10, repeats: int = 7, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ,
                  out_dir: str | None = None) -> dict[str, float]:
    """The writer's own work on a run's segments, in the caller's thread, part by part (process CPU [s]).

    One ``trials``-trial MIMO-FEL run of the 8 (no baselines) is run once, its segments kept; then
    ``repeats`` times: ``on_run_start``, the encoding of every segment, the writing of every
    segment, ``on_run_end``, each the least of the repeats (the least disturbed by other processes).
    ``loop_s`` is the run's own CPU time without logging (least of ``repeats`` runs).
    """
    from fel_mj.arm.api import RunConfig, write_character
    from fel_mj.record.mcap_writer import McapRunWriter

    out = out_dir or tempfile.mkdtemp(prefix="fel_mj_bench_parts_")
    segs: list = []
    info: list = []
    cpu: dict[str, float] = {}

    class _Keep(_CpuProbe):
        def on_run_start(self, i):
            info.append(i)
            super().on_run_start(i)

        def on_segment(self, seg):
            segs.append(seg)

    loops = []
    for rep in range(repeats):
        segs.clear()
        gc.collect()
        write_character("8", config=RunConfig(trials=trials, out_dir=out, baselines=False, controller="mimo-fel"),
                        listeners=lambda d: [_Keep(cpu, "start"), _CpuProbe(cpu, "end")])
        loops.append(cpu["proc"])
    parts: dict[str, list[float]] = {"start": [], "encode": [], "write": [], "end": []}
    for rep in range(repeats):
        w = McapRunWriter(os.path.join(out, f"parts{rep}.mcap"), view_rate_hz=view_rate_hz, threaded=False)
        gc.collect()
        t = time.process_time()
        w.on_run_start(info[-1])
        parts["start"].append(time.process_time() - t)
        t = time.process_time()
        enc = [w._encode_segment(s) for s in segs]
        parts["encode"].append(time.process_time() - t)
        t = time.process_time()
        for e in enc:
            w._write_segment(e)
        parts["write"].append(time.process_time() - t)
        t = time.process_time()
        w.on_run_end(None, None)
        parts["end"].append(time.process_time() - t)
    out_ = {f"{k}_s": min(v) for k, v in parts.items()}
    out_["writer_s"] = sum(out_.values())
    out_["loop_s"] = min(loops)
    out_["segments"] = len(segs)
    return out_


def measure_replay(trials: int = 10, repeats: int = 7, out_dir: str | None = None) -> dict[str, Any]:
    """Wall time of ``fel-mj replay --save-rrd`` against ``rerun mcap convert`` on the same log, interleaved.

    Two logs of one ``trials``-trial MIMO-FEL run of the 8 (made as ``fel-mj write`` makes them): one
    with the run's prepared views (``run.views.rrd``) and one without (``--no-views``: the replay
    derives them from the log). Each repetition times, as a user waits for them (a fresh process each,
    imports included): ``rerun mcap convert LOG -o X.rrd``, the replay of the first log and the replay
    of the second.

    Returns
    -------
    dict
        ``convert_s``, ``replay_views_s``, ``replay_derived_s`` (medians [s]), their lists, the ratios
        ``views_ratio`` and ``derived_ratio`` (median of the per-repetition ratios), ``mcap_bytes``.
    """
    import shutil
    import subprocess

    from fel_mj.arm.api import RunConfig, write_character
    from fel_mj.record import cli

    out = out_dir or tempfile.mkdtemp(prefix="fel_mj_bench_replay_")
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    logs = {}
    for kind, argv in (("views", ["--no-figure"]), ("derived", ["--no-figure", "--no-views"])):
        args = parser.parse_args(argv)
        cfg = RunConfig(trials=trials, out_dir=os.path.join(out, kind), controller="mimo-fel")
        r = write_character("8", config=cfg, listeners=lambda d, a=args: cli.make_listeners(a, d))[0]
        logs[kind] = os.path.join(r.run_dir, "run.mcap")
    rerun = shutil.which("rerun", path=os.path.dirname(sys.executable)) or "rerun"
    fel_mj = shutil.which("fel-mj", path=os.path.dirname(sys.executable))
    replay_cmd = [fel_mj, "replay"] if fel_mj else [sys.executable, "-m", "fel_mj", "replay"]
    times: dict[str, list[float]] = {"convert": [], "views": [], "derived": []}

    def timed(cmd: list[str], dest: str) -> float:
        if os.path.exists(dest):
            os.remove(dest)
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t

    for rep in range(repeats + 1):  # the first round warms the file cache and is not counted
        dest = os.path.join(out, "out.rrd")
        c = timed([rerun, "mcap", "convert", logs["views"], "-o", dest], dest)
        v = timed([*replay_cmd, logs["views"], "--save-rrd", dest], dest)
        d = timed([*replay_cmd, logs["derived"], "--save-rrd", dest], dest)
        if rep:
            times["convert"].append(c)
            times["views"].append(v)
            times["derived"].append(d)
    return {"convert_s": _median(times["convert"]), "replay_views_s": _median(times["views"]),
            "replay_derived_s": _median(times["derived"]), "times": times,
            "views_ratio": _median([v / c for v, c in zip(times["views"], times["convert"])]),
            "derived_ratio": _median([d / c for d, c in zip(times["derived"], times["convert"])]),
            "mcap_bytes": os.path.getsize(logs["views"]), "trials": trials, "repeats": repeats}


def run_once(mode: str, trials: int = 10, view_rate_hz: float = DEFAULT_VIEW_RATE_HZ) -> None:
    """One warm-up run (imports, caches), then one ``trials``-trial MIMO-FEL run of the 8 in ``mode``.

    For an instruction count, which other processes do not disturb: under valgrind, the
    difference between two modes is the cost of logging in instructions, ``none`` (the
    warm-up alone) the part to subtract for the run itself::

        valgrind --tool=cachegrind --cache-sim=no python -m fel_mj.record.bench --once MODE

    ``mode``: ``none``, ``off`` (no listener), ``on`` (the MCAP writer and its thread) or
    ``inline`` (the MCAP writer in the loop's thread).
    """
    from fel_mj.arm.api import RunConfig, write_character
    from fel_mj.record import cli

    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(["--view-rate", str(view_rate_hz), "--no-figure", "--no-views"])

    def lis(d, m):
        if m == "off":
            return []
        xs = cli.make_listeners(args, d)
        for x in xs:
            if hasattr(x, "threaded"):
                x.threaded = m == "on"
        return xs

    with tempfile.TemporaryDirectory(prefix="fel_mj_bench_once_") as out:
        write_character("8", config=RunConfig(trials=1, out_dir=out, baselines=False, controller="mimo-fel"),
                        listeners=lambda d: lis(d, "on"))
        gc.collect()
        gc.freeze()  # as in measure()
        if mode != "none":
            write_character("8", config=RunConfig(trials=trials, out_dir=out, baselines=False, controller="mimo-fel"),
                            listeners=lambda d: lis(d, mode))
        gc.unfreeze()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="logging overhead of the MCAP writer (and the live Rerun stream)")
    p.add_argument("--trials", type=int, default=10, help="trials of the digit-8 MIMO-FEL run")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repetitions (medians over them)")
    p.add_argument("--view-rate", type=float, default=DEFAULT_VIEW_RATE_HZ, metavar="HZ",
                   help="rate of the per-step topics [Hz]")
    p.add_argument("--live", action="store_true", help="also stream to Rerun (a file sink)")
    p.add_argument("--inline", action="store_true",
                   help="also time the MCAP writer writing in the loop's thread (no writer thread)")
    p.add_argument("--replay", action="store_true",
                   help="time `fel-mj replay --save-rrd` against `rerun mcap convert` on a log of the run instead")
    p.add_argument("--parts", action="store_true",
                   help="time the writer's own work on the run's segments, part by part, instead")
    p.add_argument("--once", choices=("none", "off", "on", "inline"), default=None, metavar="MODE",
                   help="a warm-up and one run in MODE (none, off, on, inline), nothing printed: to count "
                        "instructions under valgrind")
    a = p.parse_args(argv)
    if a.once is not None:
        run_once(a.once, a.trials, a.view_rate)
        return 0
    if a.parts:
        r = measure_parts(a.trials, a.repeats, a.view_rate)
        ms = {k: 1e3 * v for k, v in r.items() if k.endswith("_s")}
        print(f"the writer on a {a.trials}-trial run of the 8 ({r['segments']} segments), in the caller's thread, "
              f"process CPU, least of {a.repeats}:")
        print(f"  start {ms['start_s']:.1f} ms, encoding {ms['encode_s']:.1f} ms, writing {ms['write_s']:.1f} ms, "
              f"finish {ms['end_s']:.1f} ms: {ms['writer_s']:.1f} ms in all, against {ms['loop_s']:.0f} ms for the "
              f"run without logging ({100 * r['writer_s'] / r['loop_s']:.1f}%)")
        return 0
    if a.replay:
        r = measure_replay(a.trials, a.repeats)
        t = r["times"]
        print(f"a {a.trials}-trial run of the 8 ({r['mcap_bytes'] / 1e6:.1f} MB log), {a.repeats} interleaved "
              f"repetitions, wall time of each command in a fresh process (medians, range):")
        for key, label in (("convert", "rerun mcap convert LOG -o X.rrd"),
                           ("views", "fel-mj replay LOG --save-rrd X.rrd  (the run's prepared views)"),
                           ("derived", "fel-mj replay LOG --save-rrd X.rrd  (views derived from the log)")):
            print(f"  {label:<66} {_median(t[key]):.3f} s ({min(t[key]):.3f}-{max(t[key]):.3f})")
        print(f"replay / convert, median of the per-repetition ratios: {r['views_ratio']:.2f}x with the run's views, "
              f"{r['derived_ratio']:.2f}x deriving them")
        return 0
    r = measure(a.trials, a.repeats, a.view_rate, a.live, inline=a.inline)
    what = "MCAP + live Rerun" if a.live else "MCAP"

    def pct(key: str) -> str:
        lo, hi = r[f"{key}_range"]
        return f"{100 * r[key]:+.1f}% ({100 * lo:+.1f} to {100 * hi:+.1f}; least/least {100 * r[key + '_least']:+.1f}%)"

    print(f"{a.trials} trials of the 8 ({r['sim_time_s']:.1f} s simulated), view rate {a.view_rate:g} Hz, "
          f"{a.repeats} interleaved repetitions; without logging: {r['cpu_off_s']:.3f} s CPU, "
          f"{r['wall_off_s']:.3f} s wall (medians)")
    print(f"{what}, writer thread:  process CPU {pct('cpu_proc_on')}, loop thread CPU {pct('cpu_main_on')}, "
          f"wall {pct('wall_on')}  (median of on/off - 1 per repetition, its range, and the least run of each "
          f"against the least of the other)")
    if a.inline:
        print(f"{what}, in the loop:    process CPU {pct('cpu_proc_inline')}, loop thread CPU "
              f"{pct('cpu_main_inline')}, wall {pct('wall_inline')}")
    print(f"same run, medians: time inside the recorders' per-segment calls / rest of the loop "
          f"{100 * r['overhead_in_run']:.1f}%, plus {1e3 * r['fixed_s']:.0f} ms once per run (start, finish); "
          f"the writer thread's CPU time / loop wall time {100 * r['thread_cpu_share']:.1f}%")
    print(f"run.mcap: {r['mcap_bytes'] / 1e6:.2f} MB, {r['bytes_per_trial'] / 1e3:.0f} kB per trial, "
          f"{r['bytes_per_sim_s'] / 1e3:.0f} kB per simulated second")
    return 0


if __name__ == "__main__":
    sys.exit(main())
