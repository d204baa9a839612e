"""The feedforward learner interface, and the registry that finds learners by name.

A run of the arm is three parts (DESIGN.md, "Next"):

- the fixed feedback K_fb (:class:`~fel_mj.arm.feedback.PDFeedback`), evaluated by the loop;
- a feedforward **learner** Q, a strategy object of this module's :class:`Learner` type;
- the loop (:mod:`fel_mj.arm.loop`), which applies u = u_ff + u_fb, records e, u_ff,
  u_fb and the parameter norm itself, and calls the learner's hooks.

The hooks, in the order the loop calls them::

    learner.reset(dt)                              # once per run (learned parameters kept)
    q_t, qd_t = learner.prepare(reference, learn=) # per segment: precompute from the plan alone;
                                                   # returns what the feedback tracks (N, 2)
    plan = learner.static_plan()                   # (N, n_arms, 2) if u_ff is fixed for the segment
    for k in range(N):
        u_ff = learner.u_ff(k)                     # (n_arms, 2) [N m]   (unless plan is not None)
        ...                                        # the loop applies u_ff + u_fb, steps the physics
        learner.learn(k, u_fb)                     # (n_arms, 2) [N m]   (online learners, when learning)
    learner.end_trial(signals)                     # after a scored segment, when learning

The single-arm loop calls ``ff0, ff1 = learner.u_ff_learn(k, fb0, fb1)`` instead of the
pair ``u_ff(k)``, ``learn(k, u_fb)`` of an online learner while it learns: the same two
steps on plain floats (u_fb of step k is known before u_ff(k) is applied). The base
class does it with the two hooks; a learner may override it with a faster one-arm path
of the same arithmetic.

Every array of a learner's state carries a leading arm axis ``(n_arms, ...)``:
the same class runs one arm, or a batch of arms stepped together (each arm with
its own adaptation gain). A learner sees only what a real controller sees: the
planned reference before the segment, and the measured signals the loop hands
it. Only a learner that declares ``needs_model = True`` (the oracle baseline,
so named) is given the model.

Learners are found by name in a registry (:func:`register_learner`,
:func:`learner_class`): a registered name (``"mimo-fel"``), or a class in the
user's own code as ``"package.module:Class"`` or ``"path/to/file.py:Class"``.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
import pathlib
import sys
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

from fel_mj.arm.feedback import delay_steps
from fel_mj.arm.learners.contract import check_options, check_param_shapes
from fel_mj.errors import ConfigError, LearnerError, ParameterError

__all__ = ["Learner", "TrialSignals", "register_learner", "learner_class", "learner_names", "make_learner",
           "learner_spec", "DELAY_ALPHA_PRODUCT", "delay_safe_alpha", "parse_option_value", "parse_option",
           "parse_learner_entry"]

#: The product alpha * d (adaptation rate [1/s] times sensor delay [s]) that the
#: delay-safe default alpha stays below (:func:`delay_safe_alpha`). Measured on the
#: default 8 with the controller told the delay (10 trials, alpha halved per step):
#: both preconditioned learners stayed stable at alpha d = 0.05 and diverged at
#: alpha d = 0.1, at 5 ms (MIMO), 10 ms (MIMO) and 20 ms (MIMO and regressor).
DELAY_ALPHA_PRODUCT = 0.05


def delay_safe_alpha(alpha: float, delay: float, product: float = DELAY_ALPHA_PRODUCT) -> float:
    """A default adaptation gain lowered for a sensor delay: alpha / (1 + alpha d / c).

    The learning loop closes through the delay: an integrator of rate alpha
    [1/s] behind a delay d loses its phase margin as alpha d grows, so a safe
    rate scales as 1/d for large d and is alpha itself at d = 0. With c =
    :data:`DELAY_ALPHA_PRODUCT` the product alpha' d stays below c for every d.

    Parameters
    ----------
    alpha : float
        The gain at zero delay (the learner's default).
    delay : float [s]
        The sensor delay, >= 0.
    product : float
        c, the alpha d the result stays below.
    """
    return float(alpha) / (1.0 + float(alpha) * float(delay) / float(product))


@dataclass(frozen=True)
class TrialSignals:
    """What one scored segment gave a learner to learn from at its end (``end_trial``).

    All arrays are time first, then the arm axis: ``(N, n_arms, 2)``.

    Attributes
    ----------
    reference : Reference
        The segment's plan.
    target_q, target_qd : (N, 2) ndarray
        What the feedback tracked (from :meth:`Learner.prepare`) [rad], [rad/s].
    q, qd : ndarray
        Measured joint angles [rad] and velocities [rad/s].
    e : ndarray
        The fed-back error (delayed target minus measurement) [rad].
    u_ff, u_fb : ndarray
        The feedforward and feedback torques applied [N m].
    kp, kd : (n_arms, 2) ndarray, optional
        The gains of the fixed feedback K_fb that made u_fb [N m/rad], [N m s/rad]: a design
        quantity the controller's designer knows (not the plant), for a learner that models
        how u_fb answers a change of its feedforward (000's L0 = K1 (G + K1)^-1).
    phase : {"write", "return"}
        The segment: a scored trial, or the return path (only for a learner with
        ``learns_returns``).
    """

    reference: Any
    target_q: np.ndarray
    target_qd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    e: np.ndarray
    u_ff: np.ndarray
    u_fb: np.ndarray
    kp: np.ndarray | None = None
    kd: np.ndarray | None = None
    phase: str = "write"


class Learner:
    """Base class of the feedforward learners (the protocol is in the module docstring).

    A subclass sets the class attributes, declares its parameters in
    :meth:`param_shapes` (per arm; the state ``self.p[name]`` gets the leading
    arm axis), and implements :meth:`prepare` and :meth:`u_ff`, and
    :meth:`learn` (online learners) or :meth:`end_trial` (trial-wise ones).
    ``params``, ``load_params``, ``param_norm`` and ``structure`` are generic.

    Class attributes
    ----------------
    name : str
        Registry name (set by :func:`register_learner`), used on the command
        line, in parameter files and in logs.
    learns : bool
        Whether it has parameters that learn (False: a fixed baseline).
    online : bool
        True: :meth:`learn` is called every step while learning (FEL, 001 eq. (7)).
        False: parameters change only in :meth:`end_trial` (ILC, trial-wise fits).
    needs_model : bool
        True only for the oracle: it is given the ArmModel. No other learner may read the model.
    default_alpha : float or None
        The adaptation gain at zero delay; None: the learner takes no alpha.
    learns_returns : bool
        True: the return path between trials is learned too (``prepare(return, learn=True)``, and
        ``end_trial`` after it, with ``signals.phase == "return"``), e.g. an ILC that keeps a
        sequence for the way back, so that every trial starts where its plan does. False
        (default): the return path is run with the learned feedforward, frozen.
    freeze_on_saturation : bool
        True: the loop does not call :meth:`learn` on a step where a motor's command
        reached its torque limit (the applied torque is then not u_ff + u_fb). Read by
        the loop once per segment; the online FEL learners set it from their
        ``robust`` option.

    Parameters
    ----------
    n_arms : int
        Arms stepped together (1 for a single run).
    alpha : float or (n_arms,) array_like, optional
        Adaptation gain per arm; None: ``default_alpha`` lowered for the loop's
        sensor delay by :func:`delay_safe_alpha`.
    sensor_delay : float [s]
        The delay the learner is told (it pairs u_fb(k) with its regressor of step k - d).
    loop_delay : float [s], optional
        The delay the loop really has, for the default alpha (None: ``sensor_delay``).
        It differs when the learner is not told the delay.
    """

    name: ClassVar[str] = "learner"
    learns: ClassVar[bool] = True
    online: ClassVar[bool] = True
    needs_model: ClassVar[bool] = False
    default_alpha: ClassVar[float | None] = None
    learns_returns: ClassVar[bool] = False
    freeze_on_saturation: bool = False

    def __init__(self, *, n_arms: int = 1, alpha=None, sensor_delay: float = 0.0,
                 loop_delay: float | None = None) -> None:
        if isinstance(n_arms, bool) or not isinstance(n_arms, (int, np.integer)) or n_arms < 1:
            raise ConfigError(f"n_arms must be a positive integer, got {n_arms!r}")
        self.n_arms = int(n_arms)
        self.sensor_delay = _seconds("sensor_delay", sensor_delay)
        real_delay = self.sensor_delay if loop_delay is None else _seconds("loop_delay", loop_delay)
        self.alpha, self.alpha_source = self._resolve_alpha(alpha, real_delay)
        if alpha is None and self.alpha is not None and real_delay != self.sensor_delay:
            self.alpha_source += " (the controller is not told the delay)"
        self.dt: float | None = None
        self.delay = 0
        self.learning = False
        shapes = check_param_shapes(self.name, self.param_shapes(), self.n_arms)  # a user's learner: checked
        self.p: dict[str, np.ndarray] = {k: np.zeros((self.n_arms, *s)) for k, s in shapes.items()}
        self._u_fb_one = np.zeros((1, 2))  # the teaching signal of u_ff_learn, reused

    # ------------------------------------------------------------------ to implement
    def param_shapes(self) -> dict[str, tuple[int, ...]]:
        """The learned arrays and their shapes per arm (``{}`` for a baseline)."""
        return {}

    def options(self) -> dict[str, Any]:
        """The constructor options that define the learner (JSON-serializable), for logs and files."""
        return {}

    def prepare(self, reference, *, learn: bool) -> tuple[np.ndarray, np.ndarray]:
        """Precompute what depends on the plan alone; return the feedback's target (q_t, qd_t), (N, 2).

        The default target is the plan on the control grid (:attr:`Reference.sampled
        <fel_mj.arm.types.Reference.sampled>`): the angles q_d(k) and the velocity the sampled arm
        has when it follows them exactly, the backward difference of q_d, which is what a measured
        velocity (an encoder's difference, MuJoCo's ``qvel``) is compared with.
        """
        self.learning = bool(learn) and self.learns
        return reference.q, reference.sampled.qd

    def static_plan(self) -> np.ndarray | None:
        """The segment's u_ff as one (N, n_arms, 2) array if it cannot change within it, else None."""
        return None

    def u_ff(self, k: int) -> np.ndarray:
        """The feedforward torque of step k, (n_arms, 2) [N m] (a buffer the learner may reuse)."""
        raise NotImplementedError

    def learn(self, k: int, u_fb: np.ndarray) -> None:
        """Online update from the feedback torque of step k, (n_arms, 2) [N m] (the FEL teaching signal)."""

    def end_trial(self, signals: TrialSignals) -> None:
        """Update after a scored segment (called only while learning)."""

    def u_ff_learn(self, k: int, u_fb0: float, u_fb1: float) -> tuple[float, float]:
        """One arm, one online step: ``u_ff(k)``, then ``learn(k, u_fb)``; returns u_ff(k) [N m].

        What the single-arm loop calls while an online learner learns (``n_arms == 1``).
        The feedforward is taken before the update, so this equals the two hooks in
        protocol order; a subclass may override it with a faster path on plain floats
        that keeps the arithmetic of :meth:`u_ff` and :meth:`learn`.

        Parameters
        ----------
        k : int
            Step of the segment.
        u_fb0, u_fb1 : float [N m]
            The feedback torque of step k (shoulder, elbow): the teaching signal.

        Returns
        -------
        (float, float)
            The feedforward torque of step k [N m].
        """
        ff = self.u_ff(k)
        ff0 = ff.item(0)
        ff1 = ff.item(1)
        buf = self._u_fb_one
        buf[0, 0] = u_fb0
        buf[0, 1] = u_fb1
        self.learn(k, buf)
        return ff0, ff1

    # ------------------------------------------------------------------ generic
    def reset(self, dt: float) -> None:
        """Start a run with control period ``dt`` [s]; learned parameters are kept."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = float(dt)
        self.delay = delay_steps(self.sensor_delay, self.dt, what="sensor_delay")

    def params(self) -> dict[str, np.ndarray]:
        """The learned parameters, copies with the leading arm axis (n_arms, ...)."""
        return {k: v.copy() for k, v in self.p.items()}

    def arm_params(self, arm: int = 0) -> dict[str, np.ndarray]:
        """The learned parameters of one arm (no arm axis): what a parameter file holds."""
        return {k: v[arm].copy() for k, v in self.p.items()}

    def load_params(self, params: Mapping[str, Any]) -> None:
        """Load parameters: per arm (shape as :meth:`param_shapes`, copied to every arm) or with the arm axis.

        Raises
        ------
        ParameterError
            A missing, extra, misshapen or non-finite entry.
        """
        shapes = self.param_shapes()
        if not isinstance(params, Mapping):
            raise ParameterError(f"{self.name} parameters must be a mapping of arrays, got {type(params).__name__}")
        extra = sorted(set(params) - set(shapes))
        if extra:
            raise ParameterError(f"{self.name} has no parameter {', '.join(extra)} "
                                 f"(it has {', '.join(shapes) or 'none'})")
        new = {}
        for key, shape in shapes.items():
            if key not in params:
                raise ParameterError(f"{self.name} parameters need the key {key!r}, got {sorted(params)}")
            a = np.asarray(params[key], dtype=float)
            if a.shape == tuple(shape):
                a = np.broadcast_to(a, (self.n_arms, *shape))
            elif a.shape != (self.n_arms, *shape):
                raise ParameterError(f"{self.name} parameter {key!r} must have shape {tuple(shape)} "
                                     f"(or {(self.n_arms, *shape)}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"{self.name} parameter {key!r} has non-finite entries")
            new[key] = np.array(a, dtype=float)
        for key, a in new.items():
            self.p[key][...] = a  # in place: views a subclass keeps stay valid

    def param_norm(self) -> np.ndarray:
        """Frobenius norm of each arm's learned parameters, (n_arms,) (zeros for a baseline)."""
        if self.n_arms == 1:
            # one arm (the loop records it every few steps): one C call on plain floats
            # instead of five numpy calls; hypot is the same norm, rounded at least as well
            if len(self.p) == 1:
                (v,) = self.p.values()
                return np.array([math.hypot(*v.ravel().tolist())])
            return np.array([math.hypot(*(x for v in self.p.values() for x in v.ravel().tolist()))])
        out = np.zeros(self.n_arms)
        for v in self.p.values():
            out += np.square(v).reshape(self.n_arms, -1).sum(axis=1)
        return np.sqrt(out)

    def finite(self) -> np.ndarray:
        """Per arm: whether every learned parameter is finite, (n_arms,) bool."""
        ok = np.ones(self.n_arms, dtype=bool)
        for v in self.p.values():
            ok &= np.isfinite(v).reshape(self.n_arms, -1).all(axis=1)
        return ok

    def structure(self) -> dict[str, Any]:
        """JSON-serializable description: what a parameter file must match, and what the log records."""
        s: dict[str, Any] = {"kind": self.name, "class": f"{type(self).__module__}:{type(self).__qualname__}",
                             "learns": self.learns, "online": self.online, "sensor_delay": self.sensor_delay}
        if self.alpha is not None:
            s["alpha"] = float(self.alpha[0]) if self.n_arms == 1 else self.alpha.tolist()
            s["alpha_source"] = self.alpha_source
        s.update(self.options())
        s["params"] = {k: list(v) for k, v in self.param_shapes().items()}
        return s

    # ------------------------------------------------------------------ helpers for subclasses
    def _resolve_alpha(self, alpha, delay: float):
        if self.default_alpha is None:
            if alpha is not None:
                what = "a learning controller" if not self.learns else "an online learner's adaptation rate"
                raise ConfigError(f"alpha applies to {what}; {self.name} takes none (an online FEL learner does: "
                                  f"mimo-fel, regressor-fel, nl-mimo-fel-online)")
            return None, None
        if alpha is None:
            a = delay_safe_alpha(self.default_alpha, delay)
            src = ("default" if delay == 0 else
                   f"default {self.default_alpha:g} lowered for the {1e3 * delay:g} ms delay: "
                   f"alpha / (1 + alpha d / {DELAY_ALPHA_PRODUCT:g})")
            return np.full(self.n_arms, a), src
        try:
            arr = np.broadcast_to(np.asarray(alpha, dtype=float), (self.n_arms,)).copy()
        except (TypeError, ValueError):
            raise ConfigError(f"alpha must be a positive number (or one per arm), got {alpha!r}") from None
        if isinstance(alpha, bool) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ConfigError(f"alpha must be a positive number (or one per arm), got {alpha!r}")
        return arr, "given"

    def _delayed(self, a: np.ndarray, fill_first: bool = False) -> np.ndarray:
        """Rows of ``a`` (time first) delayed by the told sensor delay (first row, or zeros, before)."""
        from fel_mj.arm.feedback import delay_rows

        return delay_rows(a, self.delay, fill_first=fill_first)


def _seconds(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (math.isfinite(v) and v >= 0):
        raise ConfigError(f"{name} must be a finite number of seconds >= 0, got {v!r}")
    return float(v)


# ---------------------------------------------------------------------- registry
_REGISTRY: dict[str, type[Learner]] = {}


def register_learner(cls: type[Learner] | None = None, *, name: str | None = None):
    """Class decorator: make a learner known by ``name`` (default: its ``name`` attribute).

    >>> @register_learner(name="my-ilc")          # doctest: +SKIP
    ... class MyIlc(Learner): ...
    """

    def deco(c: type[Learner]) -> type[Learner]:
        if not (isinstance(c, type) and issubclass(c, Learner)):
            raise ConfigError(f"register_learner takes a Learner subclass, got {c!r}")
        key = name or c.__dict__.get("name") or c.name
        if not isinstance(key, str) or not key or key == Learner.name:
            raise ConfigError(f"learner {c.__qualname__} needs a name (class attribute or name=)")
        old = _REGISTRY.get(key)
        if old is not None and old is not c and (old.__module__, old.__qualname__) != (c.__module__, c.__qualname__):
            raise ConfigError(f"learner name {key!r} is taken by {old.__module__}:{old.__qualname__}")
        c.name = key
        _REGISTRY[key] = c
        return c

    return deco(cls) if cls is not None else deco


def learner_names() -> tuple[str, ...]:
    """The registered learner names (the built-in ones first)."""
    _builtins()
    return tuple(_REGISTRY)


def _builtins() -> None:
    import fel_mj.arm.learners  # noqa: F401  (registers the built-in learners)


def learner_class(spec) -> type[Learner]:
    """The learner class of ``spec``: a registered name, ``"module:Class"``, ``"file.py:Class"`` or a class.

    Raises
    ------
    ConfigError
        Unknown name, a module or file that cannot be imported, or not a Learner.
    """
    _builtins()
    if isinstance(spec, type):
        if not issubclass(spec, Learner):
            raise ConfigError(f"controller class {spec.__qualname__} must subclass fel_mj.arm.learners.Learner")
        return spec
    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"controller must be a learner name or 'module:Class', got {spec!r}")
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    accepted = f"one of {', '.join(_REGISTRY)}, or 'package.module:Class' / 'path/to/file.py:Class'"
    mod_name, sep, attr = spec.rpartition(":")
    if not sep or not mod_name or not attr.isidentifier():
        raise ConfigError(f"controller must be {accepted}; got {spec!r}")
    try:
        if mod_name.endswith(".py"):
            path = pathlib.Path(mod_name).expanduser().resolve()
            if not path.is_file():
                raise ConfigError(f"controller file {mod_name} not found (in {spec!r})")
            key = f"fel_mj_user_{abs(hash(str(path)))}_{path.stem}"
            module = sys.modules.get(key)
            if module is None:
                s = importlib.util.spec_from_file_location(key, path)
                module = importlib.util.module_from_spec(s)
                sys.modules[key] = module
                try:
                    s.loader.exec_module(module)
                except SystemExit as exc:  # a file that ends the process on import: not exit 0, one line
                    sys.modules.pop(key, None)
                    raise ConfigError(f"controller {spec!r}: importing {mod_name} called sys.exit({exc.code!r}); "
                                      f"a learner file must define its class, not end the process") from None
                except BaseException:
                    sys.modules.pop(key, None)
                    raise
        else:
            module = importlib.import_module(mod_name)
    except ConfigError:
        raise
    except Exception as exc:  # the user's code: any import error is bad input to us, in one line
        raise ConfigError(f"controller {spec!r}: cannot import {mod_name}: {type(exc).__name__}: {exc}") from None
    cls = getattr(module, attr, None)
    if not (isinstance(cls, type) and issubclass(cls, Learner)):
        raise ConfigError(f"controller {spec!r}: {attr} is not a fel_mj.arm.learners.Learner subclass")
    if cls.name == Learner.name:
        cls.name = spec  # an unnamed user learner is known by its spec in logs and files
    return cls


def learner_spec(spec) -> str:
    """The string that names ``spec`` in configs and logs (its registry name, or 'module:Class')."""
    return learner_class(spec).name if not isinstance(spec, str) else spec


def make_learner(spec, *, n_arms: int = 1, alpha=None, sensor_delay: float = 0.0,
                 loop_delay: float | None = None, model=None, **options) -> Learner:
    """Build a learner from its name (or class) and options.

    Parameters
    ----------
    spec : str or type
        See :func:`learner_class`.
    n_arms, alpha, sensor_delay, loop_delay
        See :class:`Learner`.
    model : ArmModel, optional
        Given only to a learner with ``needs_model`` (the oracle).
    **options
        The learner's own keyword options (e.g. ``variant="001"``).

    Raises
    ------
    ConfigError
        Unknown learner or option, or a bad value.
    LearnerError
        The learner's ``param_shapes()`` or ``options()`` break the contract
        (:mod:`fel_mj.arm.learners.contract`).
    """
    cls = learner_class(spec)
    kw = dict(n_arms=n_arms, alpha=alpha, sensor_delay=sensor_delay, loop_delay=loop_delay, **options)
    if cls.needs_model:
        if model is None:
            raise ConfigError(f"{cls.name} reads the model: give model=ArmModel(...)")
        kw["model"] = model
    try:
        learner = cls(**kw)
        check_options(learner)  # what the logs and parameter files record: JSON, before any file exists
    except TypeError as exc:
        raise ConfigError(f"bad option for controller {cls.name}: {exc}") from None
    except SystemExit as exc:  # a learner may not end the process (with status 0 least of all)
        raise LearnerError(f"learner {cls.name}: its constructor or options() raised SystemExit({exc.code!r}); "
                           f"a learner must return or raise an exception, not end the process") from None
    return learner


def parse_option_value(text: str):
    """A learner option's value from text: true/false, none, an int, a float, else the string.

    Only ``true`` and ``false`` (any case) are booleans; ``yes``, ``no``, ``1`` stay what they
    are, and a learner that wants a boolean refuses them with one line. ``"001"`` (a preset's
    name) stays a string: only a canonical integer is an int. ``{...}`` and ``[...]`` are JSON.
    """
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low[:1] in ("{", "["):  # a mapping or a list, e.g. robust={"sigma": 0.01, "dead_zone": 1e-3}
        import json

        try:
            return json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"option value {text!r} is not valid JSON: {exc.msg}") from None
    if low == "none":
        return None
    try:
        v = int(text)
        return v if str(v) == text.strip().lstrip("+") else text.strip()
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_option(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> (key, :func:`parse_option_value` of the value); ConfigError otherwise."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip().isidentifier():
        raise ConfigError(f"expected KEY=VALUE (e.g. u_filter=true), got {text!r}")
    return key.strip(), parse_option_value(value)


def parse_learner_entry(entry: str) -> tuple[str, dict[str, Any]]:
    """``"nl-mimo-fel law=information"`` -> (``"nl-mimo-fel"``, {``"law"``: ``"information"``})."""
    if not isinstance(entry, str) or not entry.strip():
        raise ConfigError(f"a learner is a name with optional KEY=VALUE options, got {entry!r}")
    name, *rest = entry.split()
    try:
        return name, dict(parse_option(t) for t in rest)
    except ConfigError as exc:
        raise ConfigError(f"learner {entry!r}: {exc}") from None
