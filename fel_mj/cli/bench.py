"""Speed of the loop, as ratios measured side by side in one run.

    fel-mj bench                          # every row, 5 interleaved repetitions, the default 8
    fel-mj bench --reps 3 --no-mcap       # skip the 10-trial MCAP off/on rows
    fel-mj bench --no-batch               # single-arm rows only
    fel-mj bench --batch-n 16,256 --figure docs/batch_speed.png

Rows, all measured in one process, interleaved (A B C ... A B C ...), medians reported:

- single arm: a raw ``mj_step`` loop (no controller), then one write trial of each
  learner of :data:`LEARNER_ROWS` through the real loop (sensors, K_fb, u_ff and learn,
  apply, mj_step, per-segment metrics and TrialData), then a 10-trial MIMO-FEL run with
  and without the MCAP writer;
- batched: :func:`fel_mj.arm.batch.run_batch` of N MIMO-FEL arms (one write trial each,
  with metrics, no MCAP) beside a bare ``mujoco.rollout`` of the same model for the same
  steps on the same threads (``nthread = os.cpu_count()``), as arm-steps per second.

Wall-clock numbers on a shared machine move with the other jobs; the ratios measured in
one run, on CPU time, are what to compare. Everything is also callable from Python
(:func:`measure_single`, :func:`measure_batch`).
"""

from __future__ import annotations

import gc
import os
import statistics
import sys
import tempfile
import time
from typing import Any, NamedTuple

#: Trials of the logging on/off comparison (the scripts' default run)
RUN_TRIALS = 10
#: Arms of the batched rows
BATCH_N: tuple[int, ...] = (16, 64, 256, 512, 1024)
#: Steps per ``mujoco.rollout`` call of the bare rows (its state output is preallocated per call)
ROLLOUT_CHUNK = 100


class LearnerRow(NamedTuple):
    """One single-arm row: a label, a registered learner name and its options."""

    label: str
    kind: str
    options: dict[str, Any] = {}


#: The single-arm learner rows, in print order. Add a learner by adding a row.
LEARNER_ROWS: tuple[LearnerRow, ...] = (
    LearnerRow("pd", "pd"),
    LearnerRow("mimo-fel", "mimo-fel"),
    LearnerRow("mimo-fel 001", "mimo-fel", {"variant": "001"}),
    LearnerRow("regressor-fel", "regressor-fel"),
    LearnerRow("nl-mimo-fel", "nl-mimo-fel"),          # trial-wise: its end-of-trial fit is in the row
    LearnerRow("nl-mimo-fel-online", "nl-mimo-fel-online"),
    LearnerRow("ilc", "ilc"),                          # trial-wise, likewise
    LearnerRow("oracle", "oracle"),
)


def _clock() -> tuple[float, float]:
    """Start a timed case: first collect the garbage earlier cases left (an MCAP run leaves much, and a
    collection inside the next case would be charged to it), then read both clocks."""
    gc.collect()
    return time.perf_counter(), time.process_time()


def _since(t0: tuple[float, float]) -> tuple[float, float]:
    """(wall, cpu) seconds since ``t0``: on a shared machine the cpu time is the steadier one."""
    w, c = time.perf_counter(), time.process_time()
    return w - t0[0], c - t0[1]


def _raw(arm, n: int) -> tuple[float, float]:
    import mujoco

    m, d = arm.model, arm.data
    arm.reset((0.3, 1.5))
    t = _clock()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return _since(t)


def _trial(arm, row: LearnerRow, ref, cache: dict) -> tuple[tuple[float, float], Any]:
    from fel_mj.arm.feedback import PDFeedback
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import SensorOptions, Sensors, run_segment

    if row.label not in cache:
        cache[row.label] = make_learner(row.kind, model=arm, **row.options)
    learner = cache[row.label]
    learner.reset(ref.dt)
    arm.reset(ref.q[0], ref.qd[0])
    sens = Sensors(SensorOptions(), ref.dt, None)
    sens.start(ref.q[0], ref.qd[0])
    t = _clock()
    seg = run_segment(arm, learner, PDFeedback(), ref, sens, index=0, phase="write", t0=0.0, learn=learner.learns)
    return _since(t), seg


def _run(arm, ref, mcap: bool, tmp: str, i: int) -> tuple[float, float]:
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials

    listeners = []
    info = None
    if mcap:
        from fel_mj.arm.types import RunInfo
        from fel_mj.record.mcap_writer import McapRunWriter

        listeners = [McapRunWriter(f"{tmp}/bench-{i}.mcap")]
        info = RunInfo(run_dir=tmp, task="bench", controller="mimo-fel", config=RunConfig().resolved(),
                       model_xml_path=str(arm.xml_path), joint_names=tuple(arm.joint_names),
                       link_lengths=tuple(arm.link_lengths), dt=ref.dt, seed=None, version="bench",
                       git_commit=None)
    learner = make_learner("mimo-fel")
    t = _clock()
    run_trials(arm, learner, ref, trials=RUN_TRIALS, listeners=listeners, info=info)
    return _since(t)


def _batch(ref, n_arms: int, nthread: int) -> tuple[float, float]:
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.batch import run_batch

    configs = [RunConfig(controller="mimo-fel", trials=1)] * n_arms
    t = _clock()
    res = run_batch(ref, configs, nthread=nthread)
    took = _since(t)
    if any(r.diverged or len(r.trials) != 1 for r in res):
        raise RuntimeError("a benchmark arm diverged")  # a broken engine must not print a speed
    return took


def _bare_batch(arm, ref, tau, n_arms: int, nthread: int) -> tuple[float, float]:
    """The batched engine's own floor: ``Batch.step`` with the torques written, nothing else per step."""
    import mujoco.batch

    b = mujoco.batch.Batch(arm.model, n_arms, nthread, persistent=False)  # as run_batch makes it
    b.qpos[:] = ref.q[0]
    b.qvel[:] = ref.qd[0]
    b.forward()
    ctrl = b.bind("ctrl")
    rows = list(tau)
    t = _clock()
    for row in rows:
        ctrl[:] = row
        b.step()
    return _since(t)


def _rollout(arm, ref, tau, n_arms: int, nthread: int, pool) -> tuple[float, float]:
    """The bare model, no controller: the torques of a MIMO-FEL trial replayed open loop by every arm."""
    import mujoco
    import numpy as np

    m = arm.model
    d = mujoco.MjData(m)
    d.qpos[:2] = ref.q[0]
    d.qvel[:2] = ref.qd[0]
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, x0, spec)
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    n = tau.shape[0]
    control = np.ascontiguousarray(tau[None, :, :])  # (1, n, nu): tiled over the arms
    state0 = np.repeat(x0[None], n_arms, axis=0)
    out = np.empty((n_arms, ROLLOUT_CHUNK, x0.size))
    t = _clock()
    for k0 in range(0, n, ROLLOUT_CHUNK):
        k1 = min(n, k0 + ROLLOUT_CHUNK)
        buf = out if k1 - k0 == ROLLOUT_CHUNK else np.empty((n_arms, k1 - k0, x0.size))
        pool.rollout(m, datas, state0, control[:, k0:k1], nstep=k1 - k0, state=buf)
        state0[:] = buf[:, -1]
    return _since(t)


def measure_single(char: str = "8", reps: int = 5, mcap: bool = True,
                   rows: tuple[LearnerRow, ...] = LEARNER_ROWS) -> dict[str, Any]:
    """The single-arm rows: medians of ``reps`` interleaved repetitions.

    Returns
    -------
    dict
        ``steps`` (per trial), ``dt`` [s], ``rows``: label -> (wall, cpu) seconds per step,
        ``run_steps`` and ``runs``: "mcap off"/"mcap on" -> (wall, cpu) seconds per step
        of the 10-trial run (absent without ``mcap``), ``tau``: the applied torque of the
        MIMO-FEL trial, (N, 2) [N m].
    """
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference(char)
    n = ref.n_steps
    times: dict[str, list] = {k: [] for k in ("raw mj_step", *(r.label for r in rows))}
    runs: dict[str, list] = {"mcap off": [], "mcap on": []}
    cache: dict = {}
    tau = None
    with tempfile.TemporaryDirectory() as tmp:
        for r in rows:  # warm-up, not timed: first calls load modules and fill caches
            _trial(arm, r, ref, cache)
        for rep in range(reps):
            times["raw mj_step"].append(_raw(arm, n))
            for r in rows:
                took, seg = _trial(arm, r, ref, cache)
                times[r.label].append(took)
                if r.kind == "mimo-fel" and not r.options:
                    tau = seg.tau
            if mcap:
                for mode in ("mcap off", "mcap on"):
                    runs[mode].append(_run(arm, ref, mode == "mcap on", tmp, rep))
    out: dict[str, Any] = {"name": ref.name, "steps": n, "dt": ref.dt, "reps": reps, "tau": tau,
                           "rows": {k: _med(v, n) for k, v in times.items()}}
    if mcap:
        ret_steps = int(round(RunConfig().return_duration / ref.dt)) + 1
        steps = RUN_TRIALS * n + (RUN_TRIALS - 1) * ret_steps
        out["run_steps"] = steps
        out["runs"] = {k: _med(v, steps) for k, v in runs.items()}
    return out


def measure_batch(char: str = "8", sizes: tuple[int, ...] = BATCH_N, reps: int = 3,
                  nthread: int | None = None, tau=None) -> dict[str, Any]:
    """The batched rows: run_batch of N MIMO-FEL arms beside a bare rollout, per N.

    Parameters
    ----------
    tau : (N, 2) ndarray [N m], optional
        The torques the bare rollout replays (default: zeros).

    Returns
    -------
    dict
        ``nthread``, ``steps``, ``rows``: N -> {"batch": ..., "bare batch": ..., "rollout": ...},
        each (wall, cpu) seconds per arm-step (medians); "bare batch" is ``Batch.step`` with
        the torques written and nothing else, the batched engine's floor.
    """
    import mujoco.rollout
    import numpy as np

    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference

    nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
    arm = ArmModel()
    ref = character_reference(char)
    n = ref.n_steps
    if tau is None:
        tau = np.zeros((n, 2))
    got: dict[int, dict[str, list]] = {s: {"batch": [], "bare batch": [], "rollout": []} for s in sizes}
    with mujoco.rollout.Rollout(nthread=nthread) as pool:
        _batch(ref, 2, nthread)  # warm-up, not timed
        _rollout(arm, ref, tau, 2, nthread, pool)
        for _ in range(reps):
            for s in sizes:
                got[s]["batch"].append(_batch(ref, s, nthread))
                got[s]["bare batch"].append(_bare_batch(arm, ref, tau, s, nthread))
                got[s]["rollout"].append(_rollout(arm, ref, tau, s, nthread, pool))
    rows = {s: {k: _med(v, n * s) for k, v in got[s].items()} for s in sizes}
    return {"nthread": nthread, "steps": n, "reps": reps, "rows": rows}


def _med(v: list, steps: int) -> tuple[float, float]:
    return statistics.median(x[0] for x in v) / steps, statistics.median(x[1] for x in v) / steps


def single_table(res: dict[str, Any]) -> str:
    """The single-arm table (us per step, x real time, ratios to raw mj_step and to the PD loop)."""
    n, dt = res["steps"], res["dt"]
    lines = [f"{res['name']}: {n} steps of {dt * 1e3:g} ms, median of {res['reps']} interleaved repetitions",
             "(wall: elapsed time; cpu: this process's CPU time, steadier when other jobs share the cores)",
             f"{'loop':>19} {'wall us/step':>13} {'x real time':>12} {'cpu us/step':>12} {'x real time':>12} "
             f"{'cpu vs raw':>11} {'cpu vs pd':>10}"]
    raw = res["rows"]["raw mj_step"][1]
    pd = res["rows"].get("pd", (None, None))[1]
    for k, (w, c) in res["rows"].items():
        vs_pd = f"{c / pd:10.2f}" if pd else f"{'':>10}"
        lines.append(f"{k:>19} {w * 1e6:13.2f} {dt / w:12.1f} {c * 1e6:12.2f} {dt / c:12.1f} {c / raw:11.2f} {vs_pd}")
    if "runs" in res:
        steps = res["run_steps"]
        lines.append(f"{RUN_TRIALS}-trial mimo-fel run ({steps} steps incl. returns), MCAP writer off / on:")
        off_w, off_c = res["runs"]["mcap off"]
        for mode, (w, c) in res["runs"].items():
            extra = (f"   logging costs {100 * (w / off_w - 1):+.1f}% wall, {100 * (c / off_c - 1):+.1f}% cpu"
                     if mode == "mcap on" else "")
            lines.append(f"{mode:>19} {w * 1e6:13.2f} {dt / w:12.1f} {c * 1e6:12.2f} {dt / c:12.1f}{extra}")
    return "\n".join(lines)


def batch_table(res: dict[str, Any], single: tuple[float, float] | None = None) -> str:
    """The batched table: arm-steps/s of run_batch, of bare Batch.step and of bare rollout; run_batch / rollout."""
    lines = [f"batched MIMO-FEL (run_batch, one write trial of {res['steps']} steps per arm, metrics, no MCAP) "
             f"beside bare Batch.step and bare mujoco.rollout, nthread = {res['nthread']}, median of {res['reps']}",
             "(arm-steps/s on wall time, then per CPU-second of this process; ratio = run_batch / rollout)"]
    for j, what in ((0, "wall"), (1, "cpu")):
        lines.append(f"{what:>5} {'N':>5} {'run_batch':>11} {'bare Batch':>11} {'rollout':>11} {'ratio':>6} "
                     f"{'Batch/rollout':>14}")
        for s, r in res["rows"].items():
            b, bb, ro = (1.0 / r[k][j] for k in ("batch", "bare batch", "rollout"))
            lines.append(f"{'':>5} {s:>5} {b:11.3g} {bb:11.3g} {ro:11.3g} {b / ro:6.2f} {bb / ro:14.2f}")
        if single is not None:
            lines.append(f"{'':>5} {'1':>5} {1.0 / single[j]:11.3g}   (the single-arm MIMO-FEL loop)")
    return "\n".join(lines)


def figure(res: dict[str, Any], single: tuple[float, float] | None, path: str) -> None:
    """arm-steps/s against N: batched MIMO-FEL, bare rollout, the single-arm loop (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = list(res["rows"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, j, what in ((axes[0], 0, "wall clock"), (axes[1], 1, "per CPU-second of the process")):
        ax.plot(sizes, [1.0 / res["rows"][s]["rollout"][j] for s in sizes], "s-", label="bare mujoco.rollout")
        ax.plot(sizes, [1.0 / res["rows"][s]["bare batch"][j] for s in sizes], "^:", label="bare Batch.step")
        ax.plot(sizes, [1.0 / res["rows"][s]["batch"][j] for s in sizes], "o-", label="batched MIMO-FEL (run_batch)")
        if single is not None:
            ax.axhline(1.0 / single[j], color="gray", ls="--", label="single-arm MIMO-FEL loop")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xticks(sizes, [str(s) for s in sizes])
        ax.set_xlabel("arms N")
        ax.set_title(what)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("arm-steps / s")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"two-link arm, {res['steps']} steps of 1 ms per arm, nthread = {res['nthread']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sizes(text: str) -> tuple[int, ...]:
    import argparse

    try:
        out = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated arm counts like 16,256, got {text!r}") from None
    if not out or any(v < 1 for v in out):
        raise argparse.ArgumentTypeError(f"arm counts must be >= 1, got {text!r}")
    return out


def main(argv=None, prog: str = "fel-mj bench") -> int:
    from fel_mj.cli.common import HelpFormatter, Parser, guarded

    p = Parser(prog=prog, description=__doc__.splitlines()[0], formatter_class=HelpFormatter)
    p.add_argument("--reps", type=int, default=5, help="interleaved repetitions of the single-arm rows (median)")
    p.add_argument("--batch-reps", type=int, default=3, help="interleaved repetitions of the batched rows (median)")
    p.add_argument("--char", default="8", help="the task")
    p.add_argument("--no-mcap", action="store_true", help="skip the 10-trial MCAP off/on rows")
    p.add_argument("--no-batch", action="store_true", help="skip the batched rows")
    p.add_argument("--batch-n", type=_sizes, default=BATCH_N, metavar="N,N,...",
                   help=f"arm counts of the batched rows (default: {','.join(map(str, BATCH_N))})")
    p.add_argument("--nthread", type=int, default=None, help="threads of the batched rows (default: every core)")
    p.add_argument("--figure", default=None, metavar="PNG", help="save arm-steps/s against N as a PNG")
    args = p.parse_args(argv)
    for name in ("reps", "batch_reps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.nthread is not None and args.nthread < 1:
        p.error(f"--nthread must be >= 1, got {args.nthread}")
    if args.figure is not None and args.no_batch:
        p.error("--figure draws the batched rows: drop --no-batch")
    if args.figure is not None and not os.path.isdir(os.path.dirname(os.path.abspath(args.figure))):
        p.error(f"--figure: no such directory {os.path.dirname(os.path.abspath(args.figure))!r}")

    def body() -> int:
        from fel_mj.arm.references import character_reference

        character_reference(args.char)  # a bad character fails here, before anything is timed
        single = measure_single(args.char, args.reps, mcap=not args.no_mcap)
        print(single_table(single))
        if args.no_batch:
            return 0
        loop = single["rows"].get("mimo-fel")
        res = measure_batch(args.char, args.batch_n, args.batch_reps, args.nthread, tau=single["tau"])
        print()
        print(batch_table(res, loop))
        if args.figure is not None:
            figure(res, loop, args.figure)
            print(f"figure: {args.figure}")
        return 0

    return guarded(prog, body)


if __name__ == "__main__":
    sys.exit(main())
