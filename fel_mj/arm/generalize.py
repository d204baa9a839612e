"""The generalization study: does a learner learn the arm, or the path?

Two experiments, in memory (no MCAP), through the real trial loop
(:func:`fel_mj.arm.loop.run_trials`):

- :func:`zero_shot_study`: each learner learns on a training set (default: the
  8 alone; a curriculum such as 8, 0, ellipse), then is frozen (``learn=False``
  with its learned parameters) and writes each test character once. The table
  is learner x test character, the pen error RMS in % of that character's PD
  RMS, with the trained task's rows (last learning trial, and frozen) and the
  oracle for scale. For learners with a feature space (the nonlinear MIMO-FEL)
  it adds the training set's excitation (001's M, eq. (22)) and, per test
  character, the share of its regressor in directions the training set did not
  excite (001 Theorem 1: those are not taught).
- :func:`writing_session`: a sequence (0123456789) written once per character,
  ``passes`` times, learning throughout; the per-character error of each pass.

:func:`save_study` writes both tables (JSON and CSV) into a new run folder,
and :func:`plot_zero_shot` the traces of one zero-shot character (PNG).
``python scripts/generalize.py`` is the command line.
"""

from __future__ import annotations

import csv
import pathlib
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from fel_mj.arm.api import (
    RunConfig,
    build_learner,
    character_task,
    ellipse_task,
    run_config_trials,
)
from fel_mj.arm.loop import check_delay
from fel_mj.arm.types import Reference, TrialData
from fel_mj.errors import ConfigError

__all__ = ["DEFAULT_LEARNERS", "DEFAULT_TESTS", "CURRICULUM", "task_reference", "zero_shot_study",
           "writing_session", "save_study", "plot_zero_shot", "format_zero_shot", "format_session", "StudyTasks",
           "generalization_curve", "format_curve", "CURVE_SETS", "FAIL_PCT"]

#: The learners compared by default.
DEFAULT_LEARNERS: tuple[str, ...] = ("nl-mimo-fel", "direct-inverse", "regressor-fel", "mimo-fel",
                                     "nl-mimo-fel basis=rff", "ilc")
#: The test characters by default: every digit and a few letters.
DEFAULT_TESTS: tuple[str, ...] = tuple("0123456789") + ("S", "a", "e")
#: A small curriculum (``--train curriculum``).
CURRICULUM: tuple[str, ...] = ("8", "0", "ellipse")


def task_reference(name: str, config: RunConfig = RunConfig(), *, duration: float | None = None) -> Reference:
    """A task by name: one character (``"8"``, ``"S"``) or ``"ellipse"`` (reach checked).

    Raises
    ------
    ConfigError
        An unknown name (the accepted ones are the supported characters and ``ellipse``).
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"a task is one character or 'ellipse', got {name!r}")
    if name == "ellipse":
        return ellipse_task(config=config)
    if len(name) != 1:
        raise ConfigError(f"a task is one character (a digit or a letter) or 'ellipse', got {name!r}")
    return character_task(name, duration=duration, config=config)


@dataclass
class StudyTasks:
    """References and baselines, built once and shared by every learner of a study."""

    config: RunConfig
    duration: float | None = None
    refs: dict[str, Reference] = field(default_factory=dict)
    pd: dict[str, float] = field(default_factory=dict)
    oracle: dict[str, float] = field(default_factory=dict)
    segments: dict[tuple[str, str], TrialData] = field(default_factory=dict)
    variants: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from fel_mj.arm.api import resolve_seed
        from fel_mj.arm.model import DEFAULT_MODEL, ArmModel

        self.config = resolve_seed(self.config)  # a drawn seed is recorded, as a run's is
        self.arm = ArmModel(self.config.model or DEFAULT_MODEL)

    def ref(self, name: str) -> Reference:
        """The task ``name``: a character, ``"ellipse"``, or ``"<char>@<variant>"`` (:meth:`variant`)."""
        if name not in self.refs:
            base, _, var = name.partition("@")
            if var:
                r = self.variants[var](base)
            else:
                r = task_reference(base, self.config, duration=self.duration)
            check_delay(self.config.delay_ms, r)
            self.refs[name] = r
        return self.refs[name]

    def variant(self, tag: str, *, elbow: str | None = None, center=None) -> str:
        """Register a way of writing the characters (another elbow, another place): tasks ``"<char>@<tag>"``."""
        if not tag or "@" in tag:
            raise ConfigError(f"a variant tag is a non-empty name without '@', got {tag!r}")

        def make(char: str) -> Reference:
            kw = {k: v for k, v in (("elbow", elbow), ("center", center)) if v is not None}
            return character_task(char, duration=self.duration, config=self.config, **kw)

        self.variants[tag] = make
        return tag

    def run(self, learner, name: str, *, trials: int = 1, learn: bool, keep: str | None = None):
        """``learner`` on task ``name`` under every field of the study's config (hardware, supervisor, seed,
        ...: :func:`~fel_mj.arm.api.run_config_trials`, as a run); keeps the last write segment under
        ``(keep, name)``."""
        keeper = _Keeper()
        s = run_config_trials(self.arm, learner, self.ref(name), self.config, trials=trials, learn=learn,
                              listeners=[keeper])
        if keep is not None:
            self.segments[(keep, name)] = keeper.segment
        return s

    def baseline(self, name: str) -> float:
        """The PD RMS pen error [mm] of task ``name`` (and the oracle's, cached)."""
        if name not in self.pd:
            for kind, store in (("pd", self.pd), ("oracle", self.oracle)):
                lr = build_learner(self.config, self.arm, spec=kind, options={})
                store[name] = self.run(lr, name, learn=False, keep=kind).trials[0].pen_error_rms_mm
        return self.pd[name]

    def pct(self, name: str, rms_mm: float) -> float:
        return 100.0 * rms_mm / self.baseline(name)


class _Keeper:
    def __init__(self) -> None:
        self.segment: TrialData | None = None

    def on_run_start(self, info) -> None: ...

    def on_segment(self, seg) -> None:
        if seg.phase == "write":
            self.segment = seg

    def on_event(self, t, level, message) -> None: ...

    def on_run_end(self, summary, error) -> None: ...


def _learner(entry: str, config: RunConfig, arm):
    """(label, learner) of a study entry: a learner name, optionally with options, ``"nl-mimo-fel law=information"``."""
    from fel_mj.arm.learners.base import parse_learner_entry

    name, opts = parse_learner_entry(entry)
    learner = build_learner(config, arm, spec=name, options=opts)
    rest = entry.split()[1:]
    return (learner.name + (" " + " ".join(rest) if rest else "")), learner


def _check_names(what: str, names) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise ConfigError(f"{what}: give at least one")
    return names


def _excitation_report(learner, tasks: StudyTasks, tests: Sequence[str]) -> dict[str, Any] | None:
    """001's M of the training set over the learner's feature space, and each test path's unexcited share."""
    if not hasattr(learner, "training_excitation"):
        return None
    from fel_mj.arm.learners.nonlinear import unexcited_share

    ex = learner.training_excitation()
    rep = dict(learner.diagnostics())
    rep["unexcited_share"] = {c: unexcited_share(ex, learner.features(tasks.ref(c))[0]) for c in tests}
    return rep


#: A zero-shot error above this share of the PD's counts as a failure for :func:`_prediction` [%].
FAIL_PCT = 3.0


def _prediction(learner, tasks: "StudyTasks", train: Sequence[str], trained_pct: Mapping[str, float],
                tests: Sequence[str]) -> dict[str, Any] | None:
    r"""Know when it does not know: a zero-shot error predicted before each test path is written.

    From the learner's posterior over its parameters (the information of every trial it learned, its
    training excitation) and each path's own regressor, :meth:`predicted_error` gives sigma_ff / rms(tau),
    the predictive uncertainty of the feedforward against the torque the path needs. The prediction
    for a test path scales the error reached on the training tasks by how much less the learner knows
    there:

    .. math:: \hat e_{test} = \bar e_{train}\; \frac{(\sigma_{ff}/\tau)_{test}}{(\sigma_{ff}/\tau)_{train}}

    and flags it when it exceeds :data:`FAIL_PCT`. Learners without a posterior (ILC, the linear
    MIMO-FEL) get None.
    """
    if not hasattr(learner, "predicted_error"):
        return None
    own = float(np.mean([learner.predicted_error(tasks.ref(t))["relative"] for t in train]))
    base = float(np.mean([trained_pct[t] for t in train]))
    out: dict[str, Any] = {"train_relative_uncertainty": own, "train_pct": base, "threshold_pct": FAIL_PCT,
                           "relative_uncertainty": {}, "predicted_pct": {}, "flag": {}}
    for c in tests:
        r = float(learner.predicted_error(tasks.ref(c))["relative"])
        pred = base * r / own if own > 0 else (0.0 if r == 0 else float("inf"))
        out["relative_uncertainty"][c] = r
        out["predicted_pct"][c] = pred
        out["flag"][c] = bool(pred > FAIL_PCT)
    return out


def _train(tasks: "StudyTasks", learner, train: Sequence[str], trials: int, row: dict | None = None) -> str:
    """Learn every training task in order; the supervisor's reason if it stopped one ('' otherwise)."""
    from fel_mj.errors import DivergedError, PhysicsError

    for t in train:
        try:
            s = tasks.run(learner, t, trials=trials, learn=learner.learns)
        except (DivergedError, PhysicsError) as exc:
            if row is not None:
                row["trained"][t] = float("inf")
            return f"{t}: {exc}"
        if row is not None:
            row["trained"][t] = tasks.pct(t, s.trials[-1].pen_error_rms_mm)
    return ""


def _frozen_pct(tasks: "StudyTasks", learner, label: str, c: str) -> tuple[float, float, str]:
    """(% of PD, RMS [mm], note) of one frozen trial; a diverged one is inf with the supervisor's reason."""
    from fel_mj.errors import DivergedError, PhysicsError

    try:
        mm = tasks.run(learner, c, learn=False, keep=label).trials[0].pen_error_rms_mm
    except (DivergedError, PhysicsError) as exc:
        return float("inf"), float("inf"), f"diverged: {exc}"
    return tasks.pct(c, mm), mm, ""


def zero_shot_study(learners: Sequence[str] = DEFAULT_LEARNERS, *, train: Sequence[str] = ("8",),
                    tests: Sequence[str] = DEFAULT_TESTS, trials: int = 10, config: RunConfig = RunConfig(),
                    duration: float | None = None, tasks: StudyTasks | None = None,
                    progress=None, test_elbow: str | None = None, test_center=None) -> dict[str, Any]:
    """Learn on ``train``, freeze, write every test character once: % of each character's PD RMS.

    Parameters
    ----------
    learners : sequence of str
        Learner names (registered, or ``module:Class``), each optionally followed by
        its options, ``"nl-mimo-fel law=information"``; each runs under ``config``
        (gains, delay, noise).
    train : sequence of str
        Training tasks, learned in order, ``trials`` trials each (characters or ``"ellipse"``).
    tests : sequence of str
        Characters written once, frozen.
    trials : int
        Trials per training task.
    config : RunConfig
    duration : float [s], optional
        Writing time of every character (default: the reference's).
    tasks : StudyTasks, optional
        Share references and baselines with another study.
    progress : callable, optional
        ``progress(message)`` after each learner.
    test_elbow : {"up", "down"}, optional
        Write the test characters with this elbow (the training ones keep the default).
    test_center : (x, y) [m], optional
        Write the test characters there.

    Returns
    -------
    dict
        ``{"train", "tests", "trials", "pd_rms_mm": {task: mm}, "oracle": {task: %},
        "rows": [{"learner", "trained": {task: % (last learning trial)},
        "trained_frozen": {task: %}, "zero_shot": {char: %}, "zero_shot_mm": {char: mm},
        "zero_shot_mean_digits", "zero_shot_max_digits", "excitation": ... or None,
        "prediction": ... or None (:func:`_prediction`), "diverged": {char: reason}, "note"}]}``.
        A test run the supervisor stops counts as inf (and its reason is kept).
    """
    learners = _check_names("learners", learners)
    train = _check_names("train", train)
    tests = _check_names("tests", tests)
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ConfigError(f"trials must be a positive integer, got {trials!r}")
    config.budget.check_trials(trials, "a training run")  # before any reference is built
    tasks = tasks or StudyTasks(config, duration)
    if test_elbow is not None or test_center is not None:
        parts = ([f"elbow {test_elbow}"] if test_elbow is not None else []) + \
                ([f"at {test_center[0]:g},{test_center[1]:g}"] if test_center is not None else [])
        tag = " ".join(parts)
        tasks.variant(tag, elbow=test_elbow, center=test_center)
        tests = tuple(f"{c}@{tag}" for c in tests)
    for name in (*train, *tests):  # every reference (and its reach) before the first run
        tasks.ref(name)
    for lname in learners:  # every learner name before the first run
        _learner(lname, config, tasks.arm)
    out: dict[str, Any] = {"train": list(train), "tests": list(tests), "trials": int(trials), "rows": []}
    for lname in learners:
        label, learner = _learner(lname, config, tasks.arm)
        row: dict[str, Any] = {"learner": label, "trained": {}, "trained_frozen": {}, "zero_shot": {},
                               "zero_shot_mm": {}, "diverged": {}}
        failed = _train(tasks, learner, train, trials, row)
        if failed:  # the supervisor stopped the training: nothing frozen to test
            for c in tests:
                row["zero_shot"][c], row["zero_shot_mm"][c] = float("inf"), float("inf")
            row["trained_frozen"] = {t: float("inf") for t in train}
            row.update(prediction=None, zero_shot_mean_digits=float("inf"), zero_shot_max_digits=float("inf"),
                       excitation=None, note=f"training diverged: {failed}")
            out["rows"].append(row)
            continue
        for t in train:
            row["trained_frozen"][t], _, _ = _frozen_pct(tasks, learner, label, t)
        for c in tests:
            row["zero_shot"][c], row["zero_shot_mm"][c], why = _frozen_pct(tasks, learner, label, c)
            if why:
                row["diverged"][c] = why
        row["prediction"] = _prediction(learner, tasks, train, row["trained"], tests)
        digits = [v for c, v in row["zero_shot"].items() if c[0].isdigit() and c not in train]
        row["zero_shot_mean_digits"] = float(np.mean(digits)) if digits else None
        row["zero_shot_max_digits"] = float(np.max(digits)) if digits else None
        row["excitation"] = _excitation_report(learner, tasks, tests)
        row["note"] = ("trajectory-specific: on a reference it was not trained on it applies no feedforward "
                       "(= PD alone)" if hasattr(learner, "owns") else "")
        out["rows"].append(row)
        if progress is not None:
            progress(f"{label}: done")
    names = (*train, *tests)
    out["pd_rms_mm"] = {t: tasks.baseline(t) for t in names}
    out["oracle"] = {t: tasks.pct(t, tasks.oracle[t]) for t in names}
    return out


#: The training sets of :func:`generalization_curve`: the 8 alone, a few characters, all but the test digit.
CURVE_SETS: tuple[str, ...] = ("8", "8+0+3", "all-but-test")


def generalization_curve(learners: Sequence[str] = DEFAULT_LEARNERS, *, sets: Sequence[str] = CURVE_SETS,
                         tests: str = "0123456789", trials: int = 10, config: RunConfig = RunConfig(),
                         duration: float | None = None, tasks: StudyTasks | None = None,
                         progress=None) -> dict[str, Any]:
    """How the zero-shot error falls as the training set grows: the Miyamoto-Kawato question, of every learner.

    Does the learned inverse model carry over to movements it never saw, and how much training does
    that take (Miyamoto, Kawato, Setoyama & Suzuki, "Feedback-error-learning neural network for
    trajectory control of a robotic manipulator", Neural Networks 1(3), 1988: trained on one
    movement, tested on others)? For each training set, a fresh learner learns every character of it
    (``trials`` each, in order), is frozen, and writes each test digit outside the set once:

    - ``"8"``, ``"8+0+3"`` (characters joined by ``+``): one learner per set, tested on every digit
      not in it;
    - ``"all-but-test"``: for each test digit d, a learner trained on every other test digit.

    Returns
    -------
    dict
        ``{"sets", "tests", "trials", "rows": [{"learner", "curve": {set: {"zero_shot": {digit: %},
        "mean", "max"}}}]}``.
    """
    learners = _check_names("learners", learners)
    sets = _check_names("sets", sets)
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ConfigError(f"trials must be a positive integer, got {trials!r}")
    config.budget.check_trials(trials, "a training run")
    tasks = tasks or StudyTasks(config, duration)
    digits = [c for c in tests]
    plan: dict[str, list[tuple[tuple[str, ...], tuple[str, ...]]]] = {}
    for st in sets:
        if st == "all-but-test":
            plan[st] = [(tuple(c for c in digits if c != d), (d,)) for d in digits]
        else:
            tr = tuple(p for p in st.split("+") if p)
            plan[st] = [(tr, tuple(c for c in digits if c not in tr))]
    for st, jobs in plan.items():  # every reference (and its reach) before the first run
        for tr, te in jobs:
            for name in (*tr, *te):
                tasks.ref(name)
    for lname in learners:
        _learner(lname, config, tasks.arm)
    out: dict[str, Any] = {"sets": list(sets), "tests": digits, "trials": int(trials), "rows": []}
    for lname in learners:
        row: dict[str, Any] = {"learner": lname, "curve": {}}
        for st, jobs in plan.items():
            zs: dict[str, float] = {}
            notes = []
            for tr, te in jobs:
                label, learner = _learner(lname, config, tasks.arm)
                failed = _train(tasks, learner, tr, trials)
                for c in te:
                    zs[c] = float("inf") if failed else _frozen_pct(tasks, learner, label, c)[0]
                if failed:
                    notes.append(f"training on {'+'.join(tr)} diverged: {failed}")
            vals = list(zs.values())
            row["curve"][st] = {"zero_shot": zs, "mean": float(np.mean(vals)) if vals else None,
                                "max": float(np.max(vals)) if vals else None, "notes": notes}
            if progress is not None:
                progress(f"{lname}: {st} done")
        out["rows"].append(row)
    return out


def format_curve(res: Mapping[str, Any]) -> str:
    """The generalization curve as text: zero-shot mean / max over the test digits, per training set."""
    sets = res["sets"]
    w = max(24, *(len(r["learner"]) + 1 for r in res["rows"]))
    head = f"{'learner':<{w}}" + "".join(f"{s + ' mean/max':>26}" for s in sets)
    lines = [f"zero-shot error as the training set grows ({res['trials']} trials per training character); "
             f"% of each digit's PD RMS", head, "-" * len(head)]
    for r in res["rows"]:
        cells = []
        for s_ in sets:
            c = r["curve"][s_]
            cells.append(f"{c['mean']:.2f} / {c['max']:.2f}" if c["mean"] is not None else "-")
        lines.append(f"{r['learner']:<{w}}" + "".join(f"{c:>26}" for c in cells))
    for r in res["rows"]:
        for s_ in sets:
            for note in r["curve"][s_].get("notes", []):
                lines.append(f"{r['learner']}, {s_}: {note}")
    return "\n".join(lines)


def writing_session(learners: Sequence[str] = DEFAULT_LEARNERS, *, sequence: str = "0123456789", passes: int = 2,
                    config: RunConfig = RunConfig(), duration: float | None = None,
                    tasks: StudyTasks | None = None, progress=None) -> dict[str, Any]:
    """Write ``sequence`` once per character, ``passes`` times, learning throughout.

    Each character is one trial of the loop (learning on), one
    :func:`~fel_mj.arm.loop.run_trials` call that starts the arm at rest at the
    character's first point (no transfer move between characters); the learner
    keeps what it learned from character to character. A trial-wise learner
    (nl-mimo-fel, ilc) learns at the end of each character, so its first pass
    shows what it carried over from the characters before.

    Returns
    -------
    dict
        ``{"sequence", "passes", "rows": [{"learner", "passes": [{char: % of PD}, ...],
        "pass_max": [...], "pass_mean": [...]}], "oracle": {char: %}}``
    """
    learners = _check_names("learners", learners)
    if not isinstance(sequence, str) or not sequence:
        raise ConfigError(f"sequence must be a non-empty string of characters, got {sequence!r}")
    if isinstance(passes, bool) or not isinstance(passes, (int, np.integer)) or passes < 1:
        raise ConfigError(f"passes must be a positive integer, got {passes!r}")
    config.budget.check_trials(passes * len(sequence), "the writing session")  # one result per character written
    tasks = tasks or StudyTasks(config, duration)
    for c in sequence:
        tasks.ref(c)
    for lname in learners:
        _learner(lname, config, tasks.arm)
    out: dict[str, Any] = {"sequence": sequence, "passes": int(passes), "rows": []}
    for lname in learners:
        label, learner = _learner(lname, config, tasks.arm)
        per_pass = []
        for _ in range(passes):
            errs = {}
            for c in sequence:
                s = tasks.run(learner, c, trials=1, learn=learner.learns)
                errs[c] = tasks.pct(c, s.trials[0].pen_error_rms_mm)
            per_pass.append(errs)
        out["rows"].append({"learner": label, "passes": per_pass,
                            "pass_max": [max(p.values()) for p in per_pass],
                            "pass_mean": [float(np.mean(list(p.values()))) for p in per_pass]})
        if progress is not None:
            progress(f"{label}: session done")
    out["oracle"] = {c: tasks.pct(c, tasks.oracle[c]) for c in sequence}
    return out


def format_zero_shot(res: Mapping[str, Any]) -> str:
    """The zero-shot table as plain text: % of each character's PD RMS."""
    train, tests = res["train"], res["tests"]
    cols = [f"{t} (trained)" for t in train] + [f"{t} frozen" for t in train] + list(tests)
    w = max(20, *(len(r["learner"]) + 1 for r in res["rows"]))
    head = f"{'learner':<{w}}" + "".join(f"{c:>{max(8, len(c) + 2)}}" for c in cols) + f"{'mean 0-9':>9}{'max 0-9':>9}"
    lines = [f"trained on {' + '.join(train)} ({res['trials']} trials each), then frozen; % of each task's PD RMS",
             head, "-" * len(head)]

    def fmt(v, c):
        return f"{v:>{max(8, len(c) + 2)}.2f}" if v is not None else f"{'-':>{max(8, len(c) + 2)}}"

    for r in res["rows"]:
        vals = [r["trained"][t] for t in train] + [r["trained_frozen"][t] for t in train] + \
               [r["zero_shot"][c] for c in tests]
        m, x = r["zero_shot_mean_digits"], r["zero_shot_max_digits"]
        lines.append(f"{r['learner']:<{w}}" + "".join(fmt(v, c) for v, c in zip(vals, cols))
                     + (f"{m:9.2f}{x:9.2f}" if m is not None else ""))
    orc = res["oracle"]
    vals = [orc[t] for t in train] * 2 + [orc[c] for c in tests]
    lines.append(f"{'oracle':<{w}}" + "".join(fmt(v, c) for v, c in zip(vals, cols)))
    lines.append(f"{'PD RMS [mm]':<{w}}" + "".join(fmt(res['pd_rms_mm'][t], c) for t, c in
                                                    zip([*train, *train, *tests], cols)))
    for r in res["rows"]:
        ex = r.get("excitation")
        if ex:
            shares = " ".join(f"{c}:{100 * v:.2g}" for c, v in ex["unexcited_share"].items())
            lines.append(f"{r['learner']}: training-set M (001 eq. (22)) over {ex['excitation_size']} features: "
                         f"rank {ex['excitation_rank']}, lambda_min/lambda_max {ex['lambda_min_over_max']:.2e}; "
                         f"unexcited share of each test path [%]: {shares}")
        pr = r.get("prediction")
        if pr:
            marks = " ".join(f"{c}:{pr['predicted_pct'][c]:.2g}{'!' if pr['flag'][c] else ''}"
                             for c in res["tests"])
            lines.append(f"{r['learner']}: predicted zero-shot [% of PD] (! = above {pr['threshold_pct']:g} %): "
                         f"{marks}")
        for c, why in (r.get("diverged") or {}).items():
            lines.append(f"{r['learner']}: {c}: {why}")
        if r.get("note"):
            lines.append(f"{r['learner']}: {r['note']}")
    return "\n".join(lines)


def format_session(res: Mapping[str, Any]) -> str:
    """The writing-session table: per pass, per character, % of its PD RMS."""
    seq = res["sequence"]
    w = max(20, *(len(r["learner"]) + 1 for r in res["rows"]))
    head = f"{'learner':<{w}}{'pass':>5}" + "".join(f"{c:>7}" for c in seq) + f"{'mean':>8}{'max':>8}"
    lines = [f"writing session: {seq} x {res['passes']}, learning throughout; % of each character's PD RMS",
             head, "-" * len(head)]
    for r in res["rows"]:
        for i, p in enumerate(r["passes"]):
            lines.append(f"{r['learner']:<{w}}{i + 1:>5}" + "".join(f"{p[c]:7.2f}" for c in seq)
                         + f"{r['pass_mean'][i]:8.2f}{r['pass_max'][i]:8.2f}")
    lines.append(f"{'oracle':<{w}}{'':>5}" + "".join(f"{res['oracle'][c]:7.2f}" for c in seq))
    return "\n".join(lines)


def _finite(x):
    """JSON has no inf or NaN: a diverged run's figure is written as null (its reason is in ``diverged``)."""
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def save_study(zero_shot: Mapping[str, Any] | None, session: Mapping[str, Any] | None, *,
               out_dir: str = "logs", task: str = "generalize", config: RunConfig | None = None,
               curve: Mapping[str, Any] | None = None) -> pathlib.Path:
    """Write the tables into a new run folder ``out_dir/<stamp>-<task>/`` (never overwriting).

    Files: ``study.json`` (everything, with the configuration; a diverged run's figure is null),
    ``zero_shot.csv`` (learner, test, pct_of_pd, kind), ``session.csv`` (learner, pass, char,
    pct_of_pd) and ``curve.csv`` (learner, training set, digit, pct_of_pd).
    """
    from fel_mj.runs import make_run_dir, write_json_atomic, write_text_atomic

    run_dir = make_run_dir(task, out_dir)
    doc = _finite({"format": "fel_mj.generalize", "format_version": 2,
                   "config": config.resolved() if config is not None else None,
                   "zero_shot": zero_shot, "session": session, "curve": curve})
    write_json_atomic(run_dir / "study.json", doc)
    if zero_shot is not None:
        rows = [["learner", "task", "kind", "pct_of_pd"]]
        for r in zero_shot["rows"]:
            rows += [[r["learner"], t, "trained", f"{v:.4f}"] for t, v in r["trained"].items()]
            rows += [[r["learner"], t, "trained_frozen", f"{v:.4f}"] for t, v in r["trained_frozen"].items()]
            rows += [[r["learner"], c, "zero_shot", f"{v:.4f}"] for c, v in r["zero_shot"].items()]
        rows += [["oracle", t, "oracle", f"{v:.4f}"] for t, v in zero_shot["oracle"].items()]
        write_text_atomic(run_dir / "zero_shot.csv", _csv(rows))
    if session is not None:
        rows = [["learner", "pass", "char", "pct_of_pd"]]
        for r in session["rows"]:
            for i, p in enumerate(r["passes"]):
                rows += [[r["learner"], str(i + 1), c, f"{v:.4f}"] for c, v in p.items()]
        write_text_atomic(run_dir / "session.csv", _csv(rows))
    if curve is not None:
        rows = [["learner", "training_set", "digit", "pct_of_pd"]]
        for r in curve["rows"]:
            for st, c in r["curve"].items():
                rows += [[r["learner"], st, d, f"{v:.4f}"] for d, v in c["zero_shot"].items()]
        write_text_atomic(run_dir / "curve.csv", _csv(rows))
    return run_dir


def _csv(rows) -> str:
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def plot_zero_shot(tasks: StudyTasks, char: str, learners: Sequence[str], path) -> pathlib.Path:
    """PNG: the pen traces of zero-shot character ``char``: reference, PD, oracle and each frozen learner.

    Needs a :func:`zero_shot_study` run with the same ``tasks`` (its kept segments).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = tasks.ref(char)
    gain = 20.0  # the deviations from the reference are mm on a glyph of cm: drawn magnified
    fig, (ax, axe) = plt.subplots(1, 2, figsize=(12, 5.5))
    ax.plot(1e3 * ref.pen[:, 0], 1e3 * ref.pen[:, 1], "k-", lw=3, alpha=0.25, label="reference")
    styles = {"pd": ("tab:red", "-", 3.0, 0.45), "oracle": ("k", ":", 1.2, 1.0)}
    for name in ("pd", "oracle", *learners):
        seg = tasks.segments.get((name, char))
        if seg is None:
            continue
        color, ls, lw, alpha = styles.get(name, (None, "-", 1.0, 1.0))
        pct = 100 * seg.metrics.pen_error_rms_mm / tasks.pd[char]
        shown = ref.pen + gain * (seg.pen - ref.pen)
        ax.plot(1e3 * shown[:, 0], 1e3 * shown[:, 1], ls=ls, color=color, lw=lw, alpha=alpha,
                label=f"{name} ({pct:.2f} % of PD)")
        err = 1e3 * np.linalg.norm(seg.pen - ref.pen, axis=1)
        axe.semilogy(seg.t - seg.t[0], np.maximum(err, 1e-5), ls=ls, color=color, lw=lw, alpha=alpha, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"'{char}' written zero-shot (frozen after training); deviation x{gain:g}")
    ax.legend(fontsize=7, loc="best")
    axe.set_xlabel("t [s]")
    axe.set_ylabel("pen error [mm]")
    axe.set_title("pen error along the trial")
    axe.legend(fontsize=7)
    fig.tight_layout()
    path = pathlib.Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
