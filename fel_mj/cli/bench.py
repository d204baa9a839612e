"""Speed of the loop, as ratios measured side by side in one run.

    fel-mj bench                          # every row, 5 interleaved repetitions, the default 8
    fel-mj bench --reps 3 --no-mcap       # skip the 10-trial MCAP off/on rows
    fel-mj bench --no-batch               # single-arm rows only
    fel-mj bench --batch-n 16,256 --figure docs/batch_speed.png

Rows, all measured in one process, interleaved (A B C ... A B C ...), medians reported:

- single arm: raw ``mj_step`` of a run's motion (a PD run's torques replayed open loop, no
  controller), then a whole
  run of each learner of :data:`LEARNER_ROWS` (``run_trials`` of :data:`ROW_TRIALS` trials with
  their returns: sensors, K_fb, u_ff and learn, apply, mj_step, every segment's prepare,
  the trial-wise learners' ``end_trial``, metrics, TrialData, the supervisor), per simulated
  step of the run; then a 10-trial MIMO-FEL run with and without the MCAP writer;
- batched: :func:`fel_mj.arm.batch.run_batch` of N MIMO-FEL arms (one write trial each, with
  metrics, no MCAP) on the ideal arm and on the ``desktop`` profile, beside a bare
  ``mujoco.rollout`` of the same model for the same steps on the same threads
  (``nthread = os.cpu_count()``), and of the model with the desktop profile's Coulomb
  friction (the physics a desktop arm steps), as arm-steps per second.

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
#: Trials of each learner row's whole run (with the returns between them)
ROW_TRIALS = 3
#: The profile of the batched rows beside the ideal arm
BATCH_PROFILE = "desktop"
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
    LearnerRow("nl-mimo-fel", "nl-mimo-fel"),          # trial-wise: its end-of-trial work is in the row
    LearnerRow("nl-mimo-fel-online", "nl-mimo-fel-online"),
    LearnerRow("ilc", "ilc"),                          # trial-wise, likewise
    LearnerRow("direct-inverse", "direct-inverse"),    # trial-wise, likewise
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


def _raw(arm, ref, tau) -> tuple[float, float]:
    """Raw ``mj_step`` of the same motion as a run, no controller: a PD run's applied torques replayed open
    loop from the task's start (the torques written through a memoryview, the loop's own way). At rest
    the physics costs about a fifth less than along the path (docs/speed.md): the row steps the path."""
    import mujoco

    m, d = arm.model, arm.data
    arm.reset(ref.q[0], ref.qd[0])
    ctrl = memoryview(d.ctrl)
    rows = tau.tolist()
    t = _clock()
    for c0, c1 in rows:
        ctrl[0] = c0
        ctrl[1] = c1
        mujoco.mj_step(m, d)
    return _since(t)


class _Torques:
    """Keeps every segment's applied torques (the open-loop replay of the raw row)."""

    def __init__(self) -> None:
        self.tau: list = []

    def on_run_start(self, info) -> None: ...

    def on_segment(self, seg) -> None:
        self.tau.append(seg.tau)

    def on_event(self, t, level, message) -> None: ...

    def on_run_end(self, summary, error) -> None: ...


def _learner_run(arm, row: LearnerRow, ref, trials: int) -> tuple[tuple[float, float], Any]:
    """A whole run of one learner (built before the clock starts): its trials, returns and end-of-trial work."""
    from fel_mj.arm.api import _SegmentKeeper
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials
    from fel_mj.arm.supervisor import Supervisor

    learner = make_learner(row.kind, model=arm, **row.options)
    keep = _SegmentKeeper()  # the last write segment: its torques feed the bare rollout
    # the supervisor checks as in every run, but a learner that grows worse on a short task is timed, not stopped
    sup = Supervisor(rms_growth=None)
    t = _clock()
    run_trials(arm, learner, ref, trials=trials, listeners=[keep], info=_info(arm, ref), supervisor=sup)
    return _since(t), keep.segment


def _pd_torques(arm, ref, trials: int):
    """The applied torques of a PD run of ``trials`` trials with its returns, (steps, 2) [N m]."""
    import numpy as np

    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials

    keep = _Torques()
    run_trials(arm, make_learner("pd"), ref, trials=trials, listeners=[keep], info=_info(arm, ref))
    return np.concatenate(keep.tau)


def _info(arm, ref, config=None, run_dir: str = ""):
    from fel_mj.arm.types import RunInfo

    return RunInfo(run_dir=run_dir, task="bench", controller="bench", config=config or {},
                   model_xml_path=str(arm.xml_path), joint_names=tuple(arm.joint_names),
                   link_lengths=tuple(arm.link_lengths), dt=ref.dt, seed=None, version="bench", git_commit=None)


def _run(arm, ref, mcap: bool, tmp: str, i: int) -> tuple[float, float]:
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials

    listeners = []
    info = None
    if mcap:
        from fel_mj.record.mcap_writer import McapRunWriter

        listeners = [McapRunWriter(f"{tmp}/bench-{i}.mcap")]
        info = _info(arm, ref, RunConfig().resolved(), tmp)
    learner = make_learner("mimo-fel")
    t = _clock()
    run_trials(arm, learner, ref, trials=RUN_TRIALS, listeners=listeners, info=info)
    return _since(t)


def _batch(ref, n_arms: int, nthread: int, hardware=None) -> tuple[float, float]:
    """run_batch of N MIMO-FEL arms, one write trial each (every arm its own seed on a random profile)."""
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.batch import run_batch

    configs = [RunConfig(controller="mimo-fel", trials=1, hardware=hardware, seed=j) for j in range(n_arms)]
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


def _rollout(arm, ref, tau, n_arms: int, nthread: int, pool, model=None) -> tuple[float, float]:
    """The bare model (or ``model``), no controller: the torques of a MIMO-FEL trial replayed open loop
    by every arm."""
    import mujoco
    import numpy as np

    m = arm.model if model is None else model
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
                   rows: tuple[LearnerRow, ...] = LEARNER_ROWS, trials: int = ROW_TRIALS) -> dict[str, Any]:
    """The single-arm rows: medians of ``reps`` interleaved repetitions.

    Returns
    -------
    dict
        ``steps`` (of a learner row's run: ``trials`` trials and the returns between), ``dt`` [s],
        ``rows``: label -> (wall, cpu) seconds per simulated step of the whole run,
        ``run_steps`` and ``runs``: "mcap off"/"mcap on" -> (wall, cpu) seconds per step
        of the 10-trial run (absent without ``mcap``), ``tau``: the applied torque of the
        MIMO-FEL run's last trial, (N, 2) [N m].
    """
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference

    arm = ArmModel()
    ref = character_reference(char)
    ret_steps = int(round(RunConfig().return_duration / ref.dt)) + 1
    n = trials * ref.n_steps + (trials - 1) * ret_steps
    times: dict[str, list] = {k: [] for k in ("raw mj_step", *(r.label for r in rows))}
    runs: dict[str, list] = {"mcap off": [], "mcap on": []}
    tau = None
    with tempfile.TemporaryDirectory() as tmp:
        for r in rows:  # warm-up, not timed: first calls load modules and fill caches
            _learner_run(arm, r, ref, 1)
        tau_run = _pd_torques(arm, ref, trials)
        for rep in range(reps):
            times["raw mj_step"].append(_raw(arm, ref, tau_run))
            for r in rows:
                took, seg = _learner_run(arm, r, ref, trials)
                times[r.label].append(took)
                if r.kind == "mimo-fel" and not r.options:
                    tau = seg.tau
            if mcap:
                for mode in ("mcap off", "mcap on"):
                    runs[mode].append(_run(arm, ref, mode == "mcap on", tmp, rep))
    out: dict[str, Any] = {"name": ref.name, "steps": n, "trials": trials, "dt": ref.dt, "reps": reps, "tau": tau,
                           "rows": {k: _med(v, n) for k, v in times.items()}}
    if mcap:
        steps = RUN_TRIALS * ref.n_steps + (RUN_TRIALS - 1) * ret_steps
        out["run_steps"] = steps
        out["runs"] = {k: _med(v, steps) for k, v in runs.items()}
    return out


#: The batched cases of :func:`measure_batch`, in print order.
BATCH_CASES: tuple[str, ...] = ("batch", f"batch {BATCH_PROFILE}", "bare batch", "rollout",
                                f"rollout {BATCH_PROFILE} friction")


def measure_batch(char: str = "8", sizes: tuple[int, ...] = BATCH_N, reps: int = 3,
                  nthread: int | None = None, tau=None) -> dict[str, Any]:
    """The batched rows: run_batch of N MIMO-FEL arms on the ideal arm and on :data:`BATCH_PROFILE`,
    beside a bare rollout of the model and of the model with that profile's Coulomb friction, per N.

    Parameters
    ----------
    tau : (N, 2) ndarray [N m], optional
        The torques the bare rollouts replay (default: zeros).

    Returns
    -------
    dict
        ``nthread``, ``steps``, ``profile``, ``rows``: N -> {case: (wall, cpu) seconds per arm-step}
        for each case of :data:`BATCH_CASES` (medians); "bare batch" is ``Batch.step`` with the
        torques written and nothing else, the batched engine's floor.
    """
    import copy

    import mujoco.rollout
    import numpy as np

    from fel_mj.arm.hardware import load_profile
    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference

    nthread = (os.cpu_count() or 1) if nthread is None else int(nthread)
    if not 1 <= nthread <= max_nthread():  # before any thread is made
        from fel_mj.errors import ConfigError

        raise ConfigError(f"nthread must be from 1 to {max_nthread()} ({MAX_THREADS_PER_CORE} per core), got {nthread}")
    arm = ArmModel()
    ref = character_reference(char)
    n = ref.n_steps
    if tau is None:
        tau = np.zeros((n, 2))
    rough = copy.copy(arm.model)  # the physics of the profile: its Coulomb friction in the model
    rough.dof_frictionloss[:] = arm.model.dof_frictionloss + np.asarray(load_profile(BATCH_PROFILE).coulomb_nm)
    got: dict[int, dict[str, list]] = {s: {k: [] for k in BATCH_CASES} for s in sizes}
    with mujoco.rollout.Rollout(nthread=nthread) as pool:
        _batch(ref, 2, nthread)  # warm-up, not timed
        _batch(ref, 2, nthread, BATCH_PROFILE)
        _rollout(arm, ref, tau, 2, nthread, pool)
        for _ in range(reps):
            for s in sizes:
                g = got[s]
                g["batch"].append(_batch(ref, s, nthread))
                g[f"batch {BATCH_PROFILE}"].append(_batch(ref, s, nthread, BATCH_PROFILE))
                g["bare batch"].append(_bare_batch(arm, ref, tau, s, nthread))
                g["rollout"].append(_rollout(arm, ref, tau, s, nthread, pool))
                g[f"rollout {BATCH_PROFILE} friction"].append(_rollout(arm, ref, tau, s, nthread, pool, rough))
    rows = {s: {k: _med(v, n * s) for k, v in got[s].items()} for s in sizes}
    return {"nthread": nthread, "steps": n, "reps": reps, "profile": BATCH_PROFILE, "rows": rows}


def _med(v: list, steps: int) -> tuple[float, float]:
    return statistics.median(x[0] for x in v) / steps, statistics.median(x[1] for x in v) / steps


def single_table(res: dict[str, Any]) -> str:
    """The single-arm table (us per simulated step of a whole run, x real time, ratios to raw mj_step and PD)."""
    n, dt = res["steps"], res["dt"]
    lines = [f"{res['name']}: a whole run of {res['trials']} trials with their returns ({n} steps of {dt * 1e3:g} ms, "
             f"every prepare and end_trial), median of {res['reps']} interleaved repetitions",
             "(wall: elapsed time; cpu: this process's CPU time, steadier when other jobs share the cores)",
             f"{'run':>19} {'wall us/step':>13} {'x real time':>12} {'cpu us/step':>12} {'x real time':>12} "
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
    """The batched table: arm-steps/s of each case; run_batch / rollout on the ideal arm and on the profile."""
    p = res["profile"]
    lines = [f"batched MIMO-FEL (run_batch, one write trial of {res['steps']} steps per arm, metrics, no MCAP) "
             f"on the ideal arm and on the {p} profile, beside bare Batch.step and bare mujoco.rollout "
             f"(of the model, and of the model with {p}'s Coulomb friction), nthread = {res['nthread']}, "
             f"median of {res['reps']}",
             f"(arm-steps/s on wall time, then per CPU-second of this process; ideal = run_batch / rollout, "
             f"{p} = run_batch {p} / rollout, {p} / fr = run_batch {p} / rollout with {p}'s friction)"]
    for j, what in ((0, "wall"), (1, "cpu")):
        lines.append(f"{what:>5} {'N':>5} {'run_batch':>10} {p:>10} {'bare Batch':>11} {'rollout':>10} "
                     f"{'+friction':>10} {'ideal':>6} {p:>8} {p + ' / fr':>12}")
        for s, r in res["rows"].items():
            b, bp, bb, ro, rf = (1.0 / r[k][j] for k in BATCH_CASES)
            lines.append(f"{'':>5} {s:>5} {b:10.3g} {bp:10.3g} {bb:11.3g} {ro:10.3g} {rf:10.3g} {b / ro:6.2f} "
                         f"{bp / ro:8.2f} {bp / rf:12.2f}")
        if single is not None:
            lines.append(f"{'':>5} {'1':>5} {1.0 / single[j]:10.3g}   (the single-arm MIMO-FEL run)")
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
        ax.plot(sizes, [1.0 / res["rows"][s][f"batch {res['profile']}"][j] for s in sizes], "o--",
                label=f"batched MIMO-FEL, {res['profile']} profile")
        if single is not None:
            ax.axhline(1.0 / single[j], color="gray", ls="--", label="single-arm MIMO-FEL run")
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
    from fel_mj.outfiles import save_figure

    save_figure(fig, path, dpi=110)  # atomic: an --overwrite replaces the old file only with a whole new one
    plt.close(fig)


#: The learners of the paths comparison (:func:`measure_paths`).
PATH_ROWS: tuple[str, ...] = ("pd", "mimo-fel", "regressor-fel")


def measure_paths(char: str = "8", reps: int = 5, trials: int = ROW_TRIALS,
                  learners: tuple[str, ...] = PATH_ROWS) -> dict[str, Any]:
    """What the single arm's fast path saves: the same ideal run on it and on the engine with one arm.

    The engine is made to take the ideal arm by a profile whose only stage is a torque-constant
    error of 1e-300 (1 + 1e-300 is 1.0: every stage is its identity, the results the same), beside the
    desktop profile on the engine. Medians of ``reps`` interleaved repetitions, (wall, cpu) s per step.
    """
    from fel_mj.arm.api import RunConfig
    from fel_mj.arm.hardware import HardwareProfile
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.loop import run_trials
    from fel_mj.arm.model import ArmModel
    from fel_mj.arm.references import character_reference

    arm, ref = ArmModel(), character_reference(char)
    n = trials * ref.n_steps + (trials - 1) * (int(round(RunConfig().return_duration / ref.dt)) + 1)
    paths = {"fast path": None, "engine, 1 arm": HardwareProfile(name="ideal-on-the-engine", kt_error=(1e-300, 0.0)),
             "engine, desktop": "desktop"}
    got: dict[tuple[str, str], list] = {(L, p): [] for L in learners for p in paths}
    for rep in range(reps + 1):  # the first round is a warm-up
        for L in learners:
            for p, hw in paths.items():
                learner = make_learner(L, sensor_delay=0.002 if hw == "desktop" else 0.0)
                t = _clock()
                run_trials(arm, learner, ref, trials=trials, hardware=hw, rng=rep)
                if rep:
                    got[(L, p)].append(_since(t))
    return {"steps": n, "reps": reps, "trials": trials, "paths": list(paths),
            "rows": {k: _med(v, n) for k, v in got.items()}}


def paths_table(res: dict[str, Any]) -> str:
    lines = [f"the fast path against the engine with one arm: a whole run of {res['trials']} trials "
             f"({res['steps']} steps), CPU us per step, median of {res['reps']} interleaved repetitions",
             f"{'learner':>15} " + " ".join(f"{p:>16}" for p in res["paths"]) + f" {'engine / fast':>14}"]
    for L in dict.fromkeys(k[0] for k in res["rows"]):
        c = [res["rows"][(L, p)][1] for p in res["paths"]]
        lines.append(f"{L:>15} " + " ".join(f"{x * 1e6:16.2f}" for x in c) + f" {c[1] / c[0]:14.2f}")
    return "\n".join(lines)


#: Threads of the batched rows per core at most: more only add switching (32,281 threads were once made
#: for --nthread 100000, and SIGTERM went unanswered while they were).
MAX_THREADS_PER_CORE = 4


def max_nthread() -> int:
    """The largest ``--nthread`` accepted: :data:`MAX_THREADS_PER_CORE` per core of this machine."""
    return MAX_THREADS_PER_CORE * (os.cpu_count() or 1)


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
    p.add_argument("--trials", type=int, default=ROW_TRIALS,
                   help="trials of each learner row's whole run (with the returns between them)")
    p.add_argument("--no-mcap", action="store_true", help="skip the 10-trial MCAP off/on rows")
    p.add_argument("--no-batch", action="store_true", help="skip the batched rows")
    p.add_argument("--batch-n", type=_sizes, default=BATCH_N, metavar="N,N,...",
                   help=f"arm counts of the batched rows (default: {','.join(map(str, BATCH_N))})")
    p.add_argument("--nthread", type=int, default=None, help="threads of the batched rows (default: every core)")
    p.add_argument("--figure", default=None, metavar="PNG",
                   help="save arm-steps/s against N as a PNG (a folder: FOLDER/batch_speed.png; never replaces a "
                        "file without --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="let --figure replace an existing file")
    p.add_argument("--memory-budget", type=float, default=None, metavar="MB",
                   help="refuse rows whose runs or batches would need more memory (default: 4096 MB)")
    p.add_argument("--paths", action="store_true",
                   help="only the single arm's fast path against the engine with one arm (what the fast path saves)")
    args = p.parse_args(argv)
    for name in ("reps", "batch_reps", "trials"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    most = max_nthread()
    if args.nthread is not None and not 1 <= args.nthread <= most:  # before any thread exists
        p.error(f"--nthread must be from 1 to {most} ({MAX_THREADS_PER_CORE} per core of the {os.cpu_count() or 1} "
                f"here), got {args.nthread}")
    if args.figure is not None and (args.no_batch or args.paths):
        p.error(f"--figure draws the batched rows: drop {'--paths' if args.paths else '--no-batch'}")
    from fel_mj.errors import ConfigError

    try:
        from fel_mj.arm.budget import MEMORY_PER_ARM_STEP, Budget
        from fel_mj.outfiles import check_output_file

        if args.figure is not None:  # the figure's path, before anything is measured
            args.figure = str(check_output_file(args.figure, "--figure", overwrite=args.overwrite,
                                                default_name="batch_speed.png", figure=True))
        budget = Budget() if args.memory_budget is None else Budget(memory_mb=args.memory_budget)
        budget.check_trials(args.trials, "a learner row's run (--trials)")
        if not (args.no_batch or args.paths):  # every arm of a batch holds its trial's arrays
            from fel_mj.arm.references import CHAR_DURATION, DT

            steps = int(CHAR_DURATION / DT) + 1
            budget.check_bytes(max(args.batch_n) * steps * MEMORY_PER_ARM_STEP,
                               f"a batch of {max(args.batch_n)} arms (--batch-n)", "fewer arms per batch")
    except ConfigError as exc:
        p.error(str(exc))

    def body() -> int:
        from fel_mj.arm.references import character_reference

        character_reference(args.char)  # a bad character fails here, before anything is timed
        if args.paths:
            print(paths_table(measure_paths(args.char, args.reps, args.trials)))
            return 0
        single = measure_single(args.char, args.reps, mcap=not args.no_mcap, trials=args.trials)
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
