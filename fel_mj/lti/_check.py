"""Input checkers of the LTI room: one per kind of input.

Each raises a subclass of :class:`ValueError` (from :mod:`fel_mj.errors`) with a
one-line message naming what was wrong and what is accepted.
"""

from __future__ import annotations

import numbers

import numpy as np

from fel_mj.errors import ConfigError, ParameterError, PlantError

__all__ = ["check_matrix", "check_dt", "check_gain", "check_positive", "check_poly", "check_rng", "read_only",
           "check_horizon"]


def _short(x) -> str:
    s = repr(x)
    return s if len(s) <= 60 else s[:57] + "..."


def check_matrix(x, name: str, shape=None, error=PlantError, allow_empty: bool = False) -> np.ndarray:
    """A finite real 2-D float array; ``shape`` entries of None are free."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be a real matrix, got {_short(x)}") from None
    if a.ndim == 0:
        a = a.reshape(1, 1)
    elif a.ndim == 1:
        a = a.reshape(1, -1) if a.size else a.reshape(0, 0)
    if a.ndim != 2:
        raise error(f"{name} must be a 2-D matrix, got an array of shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise error(f"{name} must have finite entries, got {_short(x)}")
    if shape is not None:
        for k, (want, got) in enumerate(zip(shape, a.shape)):
            if want is not None and want != got:
                raise error(f"{name} must have shape {tuple('*' if s is None else s for s in shape)}, "
                            f"got {a.shape}")
    if not allow_empty and a.size == 0 and (shape is None or all(s != 0 for s in shape if s is not None)):
        raise error(f"{name} must not be empty")
    return a


def check_dt(dt, name: str = "dt", error=PlantError) -> float:
    """A positive finite sample time [s] (a bare True, as scipy's dlti allows, is refused)."""
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise error(f"{name} must be a positive sample time in seconds, got {_short(dt)}")
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0:
        raise error(f"{name} must be a positive finite sample time in seconds, got {dt!r}")
    return dt


def check_positive(x, name: str, error=ConfigError) -> float:
    """A positive finite real number."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real) or not np.isfinite(x) or x <= 0:
        raise error(f"{name} must be a positive finite number, got {_short(x)}")
    return float(x)


def check_gain(alpha, size: int, name: str = "alpha") -> float | np.ndarray:
    """An adaptation gain: a positive scalar, or a symmetric positive definite (size, size) matrix.

    Returns a float or a read-only (size, size) array.
    """
    if isinstance(alpha, numbers.Real) and not isinstance(alpha, bool):
        a = float(alpha)
        if not np.isfinite(a) or a <= 0:
            raise ParameterError(f"{name} must be a positive scalar or a symmetric positive definite "
                                 f"({size}, {size}) matrix, got {a!r}")
        return a
    g = check_matrix(alpha, name, error=ParameterError)
    if g.shape != (size, size):
        raise ParameterError(f"{name} as a matrix must be ({size}, {size}) (one row per learned "
                             f"parameter), got {g.shape}")
    if not np.allclose(g, g.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(g).max())):
        raise ParameterError(f"{name} as a matrix must be symmetric, got an asymmetric ({size}, {size}) matrix")
    if np.linalg.eigvalsh(g).min() <= 0:
        raise ParameterError(f"{name} as a matrix must be positive definite, smallest eigenvalue "
                             f"{np.linalg.eigvalsh(g).min():.3g}")
    g = g.copy()
    g.setflags(write=False)
    return g


def check_poly(p, name: str, error=PlantError, allow_zero: bool = False) -> np.ndarray:
    """Real finite 1-D polynomial coefficients, highest power first, leading zeros trimmed."""
    try:
        a = np.atleast_1d(np.array(p, dtype=float))
    except (TypeError, ValueError):
        raise error(f"{name} must be real polynomial coefficients (highest power first), got {_short(p)}") from None
    if a.ndim != 1 or a.size == 0:
        raise error(f"{name} must be a 1-D list of polynomial coefficients (highest power first), got {_short(p)}")
    if not np.all(np.isfinite(a)):
        raise error(f"{name} must have finite coefficients, got {_short(p)}")
    nz = np.flatnonzero(a)
    if nz.size == 0:
        if allow_zero:
            return np.zeros(1)
        raise error(f"{name} must not be the zero polynomial, got {_short(p)}")
    return a[nz[0]:].copy()


def check_rng(rng) -> np.random.Generator:
    """``np.random.Generator | int | None`` -> Generator (None: a fresh, seeded-from-OS generator)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise ConfigError(f"rng must be a numpy Generator, an int seed or None, got {_short(rng)}")


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (``a`` itself keeps its flags): for the arrays of frozen results."""
    v = a.view()
    v.setflags(write=False)
    return v


def check_horizon(t_final: float, dt: float, error=ConfigError) -> int:
    """The number of samples N of a fixed-step run on [0, t_final]: t_final must be a whole number of steps.

    ``t_final`` and ``dt`` are positive finite floats already (see :func:`check_positive`);
    t_final = (N - 1) dt to 1e-9 relative (a float like 0.3 / 0.1 passes), else the run would
    end silently before or after t_final.
    """
    steps = t_final / dt
    n = int(round(steps))
    if n < 1:
        raise error(f"t_final = {t_final:g} s must be at least one step dt = {dt:g} s")
    if abs(steps - n) > 1e-9 * max(1.0, steps):
        raise error(f"t_final = {t_final:g} s must be a whole number of steps dt = {dt:g} s "
                    f"(nearest: {(n if n * dt <= t_final else n - 1) * dt:g} or "
                    f"{(n + 1 if n * dt <= t_final else n) * dt:g} s)")
    return n + 1
