"""The learner contract, checked: what each hook of :class:`~fel_mj.arm.learners.base.Learner` must return.

A learner may be the user's own file (``--controller path/to/file.py:Class``), so the loop checks
what it is handed, once per segment and never per step (the loop runs 1000 steps per simulated
second; docs/speed.md):

=====================  ==============================================================  ============
hook                   expected                                                        checked
=====================  ==============================================================  ============
``param_shapes()``     a mapping of parameter names (str) to shapes (non-negative      construction
                       ints), at most :data:`MAX_PARAM_BYTES` in all
``options()``          a mapping with str keys, JSON-serializable, finite numbers      construction
``prepare()``          ``(q_t, qd_t)``: two finite real (N, 2) arrays                  every segment
``static_plan()``      None or a real (N, n_arms, 2) array                             every segment
``u_ff(k)``            a real (n_arms, 2) array ((2,) for one arm)                     first step of
                                                                                       every segment
``u_ff_learn(k, ..)``  two real numbers                                                first step of
                                                                                       every segment
``self.p``             every parameter a float array of its declared shape             every segment
=====================  ==============================================================  ============

A broken contract raises :class:`~fel_mj.errors.LearnerError`: one line naming the learner, the hook
and what was expected. An exception the learner raises itself is the user's own: it keeps its
traceback (:func:`annotate` adds where the run stopped); a ``SystemExit`` inside a run becomes a
LearnerError (a learner may not end the process, least of all with status 0).
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

import numpy as np

from fel_mj.errors import LearnerError

__all__ = ["MAX_PARAM_BYTES", "check_param_shapes", "check_options", "check_targets", "check_plan", "check_ff",
           "check_ff_pair", "check_state", "first_u_ff", "first_u_ff_learn", "describe", "annotate", "where_of"]

#: The most memory a learner's parameters may take, all arms together (the default memory budget).
MAX_PARAM_BYTES = 4096 * 2 ** 20

_REAL = "fiu"  # float, signed and unsigned integer kinds: what a torque or an angle may be


def describe(v: Any) -> str:
    """What a hook returned, in a few words (its type, and the shape and dtype of an array)."""
    if isinstance(v, np.ndarray):
        return f"{_a(str(v.dtype))} array of shape {v.shape}"
    if isinstance(v, (str, bytes)):
        text = repr(v)
        return f"the {type(v).__name__} {text[:40] + '...' if len(text) > 40 else text}"
    if v is None:
        return "None"
    if isinstance(v, (tuple, list)):
        text = repr(v)
        return f"the {type(v).__name__} {text[:60] + '...' if len(text) > 60 else text}"
    return _a(f"{type(v).__module__ + '.' if type(v).__module__ != 'builtins' else ''}{type(v).__qualname__}")


def _fail(name: str, hook: str, expected: str, got: Any, *, raw: bool = False) -> LearnerError:
    err = LearnerError(f"learner {name}: {hook} must return {expected}, got {got if raw else describe(got)}")
    err.hook = hook.split("(")[0]
    return err


def _a(word: str) -> str:
    return f"an {word}" if word[:1] in "aeiou" else f"a {word}"


def check_param_shapes(name: str, shapes: Any, n_arms: int = 1) -> dict[str, tuple[int, ...]]:
    """``param_shapes()`` checked: {name: shape}, names str, shapes tuples of ints >= 0, bounded in size."""
    expected = "a dict of parameter names to shapes (tuples of integers >= 0)"
    if not isinstance(shapes, Mapping):
        raise _fail(name, "param_shapes()", expected, shapes)
    out: dict[str, tuple[int, ...]] = {}
    total = 0
    for key, shape in shapes.items():
        if not isinstance(key, str) or not key or key == "__meta__":
            raise _fail(name, "param_shapes()", expected + " (a name is a non-empty str, not '__meta__')",
                        f"the name {key!r}", raw=True)
        try:
            dims = tuple(shape)
        except TypeError:
            raise _fail(name, "param_shapes()", expected, f"{key!r}: {describe(shape)}", raw=True) from None
        if not all(isinstance(d, (int, np.integer)) and not isinstance(d, (bool, np.bool_)) and d >= 0
                   for d in dims):
            raise _fail(name, "param_shapes()", expected, f"{key!r}: {dims!r}", raw=True)
        dims = tuple(int(d) for d in dims)
        total += math.prod(dims) * n_arms * 8
        out[key] = dims
    if total > MAX_PARAM_BYTES:
        raise _fail(name, "param_shapes()", f"parameters of at most {MAX_PARAM_BYTES / 2 ** 20:.0f} MB",
                    f"{total / 2 ** 20:.0f} MB for {n_arms} arm(s) ({out})", raw=True)
    return out


def check_options(learner) -> None:
    """``options()`` (and so ``structure()``) checked: a str-keyed mapping that JSON holds exactly (finite numbers)."""
    name = learner.name
    opts = learner.options()
    if not isinstance(opts, Mapping) or not all(isinstance(k, str) for k in opts):
        raise _fail(name, "options()", "a dict with str keys (JSON-serializable)", opts)
    try:
        json.dumps(learner.structure(), allow_nan=False)
    except (TypeError, ValueError, RecursionError) as exc:
        bad = next((k for k, v in opts.items() if not _json_ok(v)), None)
        got = f"{bad!r} = {describe(opts[bad])}" if bad is not None else f"one that is not ({exc})"
        if bad is not None and isinstance(opts[bad], float):
            got = f"{bad!r} = {opts[bad]!r}"
        err = LearnerError(f"learner {name}: options() must return JSON-serializable values (str, finite numbers, "
                           f"bools, None, lists, dicts), got {got}")
        err.hook = "options"
        raise err from None


def _json_ok(v: Any) -> bool:
    try:
        json.dumps(v, allow_nan=False)
        return True
    except (TypeError, ValueError, RecursionError):
        return False


def _real_array(v: Any) -> bool:
    return isinstance(v, np.ndarray) and v.dtype.kind in _REAL


def check_targets(learner, targets: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``prepare()`` checked: ``(q_t, qd_t)``, two finite real (n, 2) arrays."""
    expected = f"(q_t, qd_t): two finite float arrays of shape ({n}, 2) (the segment's steps)"
    if not isinstance(targets, (tuple, list)) or len(targets) != 2:
        raise _fail(learner.name, "prepare()", expected, targets)
    for what, a in zip(("q_t", "qd_t"), targets):
        if not _real_array(a) or a.shape != (n, 2):
            raise _fail(learner.name, "prepare()", expected, f"{what} {describe(a)}", raw=True)
        if not np.isfinite(a).all():
            raise _fail(learner.name, "prepare()", expected, f"{what} with non-finite entries", raw=True)
    return targets[0], targets[1]


def check_plan(learner, plan: Any, n: int) -> None:
    """``static_plan()`` checked: None or a real (n, n_arms, 2) array."""
    shape = (n, learner.n_arms, 2)
    if plan is not None and not (_real_array(plan) and plan.shape == shape):
        raise _fail(learner.name, "static_plan()", f"None or a float array of shape {shape}", plan)


def check_ff(learner, ff: Any, hook: str = "u_ff(k)") -> None:
    """One return of ``u_ff(k)`` checked: a real (n_arms, 2) array ((2,) too for one arm)."""
    n = learner.n_arms
    shapes = ((n, 2), (2,)) if n == 1 else ((n, 2),)
    if not (_real_array(ff) and ff.shape in shapes):
        raise _fail(learner.name, hook, f"a float array of shape ({n}, 2) (n_arms, joints) [N m]", ff)


def check_ff_pair(learner, pair: Any) -> None:
    """One return of ``u_ff_learn(k, u_fb0, u_fb1)`` checked: two real numbers."""
    ok = (isinstance(pair, (tuple, list)) and len(pair) == 2
          and all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
                  for x in pair))
    if not ok:
        raise _fail(learner.name, "u_ff_learn(k, u_fb0, u_fb1)", "two floats (u_ff of the shoulder and the elbow "
                    "[N m])", pair)


def check_state(learner, where: str) -> None:
    """The learned parameters ``self.p`` checked after a segment: each a float array of its declared shape."""
    shapes = learner.param_shapes()
    p = learner.p
    if not isinstance(p, dict) or set(p) != set(shapes):
        got = sorted(p) if isinstance(p, dict) else describe(p)
        err = LearnerError(f"learner {learner.name}: self.p must keep the parameters of param_shapes() "
                           f"({sorted(shapes)}), got {got} {where}")
        err.hook = "self.p"
        raise err
    for key, shape in shapes.items():
        v = p[key]
        full = (learner.n_arms, *shape)
        if not (isinstance(v, np.ndarray) and v.dtype.kind == "f" and v.shape == full):
            err = LearnerError(f"learner {learner.name}: its parameter {key!r} must stay a float array of shape "
                               f"{full} (param_shapes() with the arm axis), got {describe(v)} {where}")
            err.hook = "self.p"
            raise err


def first_u_ff(learner):
    """``learner.u_ff`` that checks what it returns: what the loop calls on a segment's first step."""
    hook = learner.u_ff

    def checked(k: int):
        ff = hook(k)
        check_ff(learner, ff)
        return ff

    return checked


def first_u_ff_learn(learner):
    """``learner.u_ff_learn`` that checks what it (or the ``u_ff`` inside the base class's) returns."""
    from fel_mj.arm.learners.base import Learner

    if type(learner).u_ff_learn is Learner.u_ff_learn:  # the base's two hooks: check u_ff's return
        u_ff = first_u_ff(learner)

        def checked(k: int, u_fb0: float, u_fb1: float):
            ff = u_ff(k)
            ff0, ff1 = ff.item(0), ff.item(1)
            buf = learner._u_fb_one
            buf[0, 0] = u_fb0
            buf[0, 1] = u_fb1
            learner.learn(k, buf)
            return ff0, ff1

        return checked
    hook = learner.u_ff_learn

    def checked_own(k: int, u_fb0: float, u_fb1: float):
        pair = hook(k, u_fb0, u_fb1)
        check_ff_pair(learner, pair)
        return pair

    return checked_own


def mark_step(exc: BaseException, step: int) -> None:
    """Record on ``exc`` the step of the segment it was raised in (read back by the loop's report)."""
    try:
        exc.fel_mj_step = int(step)
    except AttributeError:  # an exception type without a __dict__
        pass


def where_of(exc: BaseException) -> dict[str, Any] | None:
    """Where a run stopped on ``exc`` (set by :func:`annotate`), or None."""
    return getattr(exc, "fel_mj_stopped_at", None)


def annotate(exc: BaseException, learner, *, trial: int, phase: str, step: int | None, t: float | None) -> None:
    """Record on ``exc`` where the run stopped (for the summary), and say it in its traceback (a note).

    The hook is the learner's method the traceback last passed through, when there is one.
    """
    if where_of(exc) is not None:
        return
    hook = getattr(exc, "hook", None) if isinstance(exc, LearnerError) else None
    tb = None if hook else exc.__traceback__
    while tb is not None:
        f = tb.tb_frame
        if f.f_locals.get("self") is learner and f.f_code.co_name in _HOOKS:
            hook = f.f_code.co_name
        tb = tb.tb_next
    where = {"learner": learner.name, "hook": hook, "trial": int(trial) + 1, "phase": phase, "step": step,
             "t": None if t is None or not math.isfinite(t) else float(t)}
    try:
        exc.fel_mj_stopped_at = where
    except AttributeError:  # an exception type with __slots__: its note still says it
        pass
    at = f" at step {step}" if step is not None else ""
    in_hook = f" in {learner.name}.{hook}()" if hook else f" (learner {learner.name})"
    exc.add_note(f"fel_mj: the run stopped{in_hook} in the {phase} segment of trial {int(trial) + 1}{at}")


_HOOKS = frozenset({"reset", "prepare", "static_plan", "u_ff", "learn", "end_trial", "u_ff_learn", "param_norm",
                    "params", "arm_params", "load_params", "finite", "structure", "options", "param_shapes"})
