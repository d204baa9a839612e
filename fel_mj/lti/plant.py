"""Linear time-invariant plants, continuous or discrete, SISO or MIMO.

A :class:`Plant` is a state-space quadruple with an optional sample time:

.. math::

    \\dot x = A x + B u, \\quad y = C x + D u \\qquad (dt = None)

    x(k+1) = A x(k) + B u(k), \\quad y(k) = C x(k) + D u(k) \\qquad (dt > 0)

It is built from state space (:meth:`Plant.ss`), from transfer-function coefficients
(:meth:`Plant.tf`, SISO ``num, den`` or MIMO nested lists ``num[i][j], den[i][j]``), from
any scipy.signal LTI object (:meth:`Plant.from_scipy`), from python-control's
``TransferFunction`` and ``StateSpace`` (:meth:`Plant.from_control`, SISO or MIMO), or from
any of those by :func:`as_plant`; :meth:`Plant.to_control` goes back to python-control.
Improper, mismatched, non-finite plants and discrete plants without a sample time raise
:class:`~fel_mj.errors.PlantError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class _LazySignal:
    """``scipy.signal`` as this module uses it, without importing it (~0.5 s) until it is needed.

    ``signal.tf2ss``-style calls import it. The ``lti``/``dlti`` classes serve isinstance checks
    (:meth:`Plant.from_scipy`, :func:`as_plant`): an object of those classes can only exist once
    ``scipy.signal`` is loaded, so while it is not, they are a class nothing is an instance of.
    """

    class _NoLti:
        pass

    def __getattr__(self, name):
        import sys as _sys

        if name in ("lti", "dlti", "TransferFunction", "ZerosPolesGain", "StateSpace") \
                and "scipy.signal" not in _sys.modules:
            return self._NoLti
        import scipy.signal as _signal

        return getattr(_signal, name)


signal = _LazySignal()

from fel_mj.errors import PlantError
from fel_mj.lti._check import check_dt, check_matrix, check_poly

__all__ = ["Plant", "as_plant"]


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _ctrb_basis(A, B, tol):
    """Orthonormal basis of the controllable subspace, built block by block with
    re-orthogonalization (an Arnoldi-style staircase; raw Krylov powers are ill-conditioned)."""
    n = A.shape[0]
    scale = max(1.0, np.linalg.norm(A, 2), np.linalg.norm(B, 2) if B.size else 0.0)
    u, s, _ = np.linalg.svd(B, full_matrices=False) if B.size else (np.zeros((n, 0)), np.zeros(0), None)
    new = u[:, s > tol * scale]
    basis = new
    while new.shape[1] and basis.shape[1] < n:
        W = A @ new
        for _ in range(2):
            W = W - basis @ (basis.T @ W)
        u, s, _ = np.linalg.svd(W, full_matrices=False)
        new = u[:, s > tol * scale]
        basis = np.hstack([basis, new])
    return basis


def _minreal(A, B, C, tol=1e-9):
    """Drop uncontrollable, then unobservable states (orthogonal projections)."""
    if A.shape[0] == 0:
        return A, B, C
    T = _ctrb_basis(A, B, tol)
    A, B, C = T.T @ A @ T, T.T @ B, C @ T
    if A.shape[0] == 0:
        return A, B, C
    T = _ctrb_basis(A.T, C.T, tol)  # observable subspace by duality
    return T.T @ A @ T, T.T @ B, C @ T


@dataclass(frozen=True, eq=False)
class Plant:
    """A proper LTI system in state space, continuous (``dt=None``) or discrete (``dt > 0``).

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    C : (p, n) array_like
    D : (p, m) array_like
    dt : float or None [s]
        Sample time of a discrete plant; None for continuous time.

    Notes
    -----
    A static gain has n = 0 (A is (0, 0), B is (0, m), C is (p, 0)).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None

    def __post_init__(self):
        D = check_matrix(self.D, "D")
        p, m = D.shape
        A = check_matrix(self.A, "A", allow_empty=True)
        n = A.shape[0] if A.size else 0
        if A.size and A.shape[0] != A.shape[1]:
            raise PlantError(f"A must be square, got shape {A.shape}")
        A = A.reshape(n, n)
        B = check_matrix(self.B, "B", allow_empty=True)
        C = check_matrix(self.C, "C", allow_empty=True)
        if n == 0:
            B = B.reshape(0, m) if B.size == 0 else B
            C = C.reshape(p, 0) if C.size == 0 else C
        if B.shape != (n, m):
            raise PlantError(f"B must have shape (n, m) = ({n}, {m}) to match A and D, got {B.shape}")
        if C.shape != (p, n):
            raise PlantError(f"C must have shape (p, n) = ({p}, {n}) to match A and D, got {C.shape}")
        dt = None if self.dt is None else check_dt(self.dt)
        for name, val in (("A", A), ("B", B), ("C", C), ("D", D)):
            object.__setattr__(self, name, _ro(val))
        object.__setattr__(self, "dt", dt)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def ss(cls, A, B, C, D=None, dt=None, discrete: bool = False) -> "Plant":
        """From a state-space quadruple; ``D`` defaults to zeros (strictly proper)."""
        dt = _resolve_dt(dt, discrete)
        if D is None:
            Bm = check_matrix(B, "B", allow_empty=True)
            Cm = check_matrix(C, "C", allow_empty=True)
            D = np.zeros((Cm.shape[0], Bm.shape[1]))
        return cls(A, B, C, D, dt)

    @classmethod
    def tf(cls, num, den, dt=None, discrete: bool = False) -> "Plant":
        """From transfer-function coefficients, highest power of s (or z) first.

        Parameters
        ----------
        num, den : array_like (SISO) or nested lists ``[[num_11, num_12], [num_21, num_22]]``
            For MIMO, element (i, j) is the transfer from input j to output i; ``den`` may
            also be one common polynomial for all elements.
        dt : float or None [s]
        discrete : bool
            True requires ``dt``.
        """
        dt = _resolve_dt(dt, discrete)
        if _is_nested(num):
            rows = [list(r) for r in num]
            p = len(rows)
            m = len(rows[0]) if p else 0
            if p == 0 or m == 0 or any(len(r) != m for r in rows):
                raise PlantError("MIMO num must be a rectangular nested list num[i][j] of polynomials")
            if _is_nested(den):
                drows = [list(r) for r in den]
                if len(drows) != p or any(len(r) != m for r in drows):
                    raise PlantError(f"MIMO den must match num's shape ({p}, {m}) or be one common polynomial")
            else:
                drows = [[den] * m for _ in range(p)]
            blocks = [[_siso_ss(rows[i][j], drows[i][j], f"element ({i}, {j})") for j in range(m)]
                      for i in range(p)]
            ns = [[b[0].shape[0] for b in row] for row in blocks]
            n = int(sum(sum(r) for r in ns))
            A = np.zeros((n, n)); B = np.zeros((n, m)); C = np.zeros((p, n)); D = np.zeros((p, m))
            o = 0
            for i in range(p):
                for j in range(m):
                    a, b, c, d = blocks[i][j]
                    k = a.shape[0]
                    A[o:o + k, o:o + k] = a
                    B[o:o + k, j:j + 1] = b
                    C[i:i + 1, o:o + k] = c
                    D[i, j] = d[0, 0]
                    o += k
            A, B, C = _minreal(A, B, C)
            return cls(A, B, C, D, dt)
        a, b, c, d = _siso_ss(num, den, "the transfer function")
        return cls(a, b, c, d, dt)

    @classmethod
    def from_scipy(cls, sys) -> "Plant":
        """From scipy.signal ``lti``/``dlti`` (StateSpace, TransferFunction, ZerosPolesGain)."""
        if not isinstance(sys, (signal.lti, signal.dlti)):
            raise PlantError(f"expected a scipy.signal lti or dlti object, got {type(sys).__name__}")
        dt = None
        if isinstance(sys, signal.dlti):
            if sys.dt is True or sys.dt is None or isinstance(sys.dt, bool):
                raise PlantError("a scipy dlti with dt=True (unspecified sample time) cannot be used: "
                                 "give the sample time in seconds, e.g. dlti(num, den, dt=0.01)")
            dt = check_dt(sys.dt)
        if isinstance(sys, (signal.TransferFunction, signal.ZerosPolesGain)):
            tfs = sys.to_tf() if isinstance(sys, signal.ZerosPolesGain) else sys
            num = np.atleast_2d(tfs.num)
            if num.shape[0] == 1:
                return cls.tf(num[0], tfs.den, dt=dt)
            return cls.tf([[row] for row in num], tfs.den, dt=dt)
        s = sys.to_ss()
        return cls(s.A, s.B, s.C, s.D, dt)

    @classmethod
    def from_control(cls, sys) -> "Plant":
        """From python-control's ``TransferFunction`` or ``StateSpace`` (SISO or MIMO).

        python-control's time base maps to ``dt``: 0 (and None, no time base: a static gain or
        a system that is either) is continuous, ``dt > 0`` discrete; ``dt = True`` (discrete
        with an unspecified sample time) is refused, as for scipy's ``dlti``. A transfer matrix
        ``num[i][j] / den[i][j]`` (input j to output i) is realized element by element and made
        minimal (:meth:`tf`); a state space is taken as it is.

        Raises
        ------
        PlantError
            Not a python-control TransferFunction or StateSpace, or an unspecified sample time.
        """
        kind = _control_kind(sys)
        if kind is None:
            raise PlantError(f"expected a python-control TransferFunction or StateSpace, got {type(sys).__name__}")
        dt = sys.dt
        if dt is True or (isinstance(dt, bool) and dt):
            raise PlantError("a python-control system with dt=True (discrete, unspecified sample time) cannot be "
                             "used: give the sample time in seconds, e.g. control.tf(num, den, 0.01)")
        dt = None if dt is None or dt == 0 else check_dt(float(dt))
        if kind == "ss":
            return cls(np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float), np.asarray(sys.C, dtype=float),
                       np.asarray(sys.D, dtype=float), dt)
        num = [[np.asarray(sys.num[i][j], dtype=float) for j in range(sys.ninputs)] for i in range(sys.noutputs)]
        den = [[np.asarray(sys.den[i][j], dtype=float) for j in range(sys.ninputs)] for i in range(sys.noutputs)]
        if sys.ninputs == 1 and sys.noutputs == 1:
            return cls.tf(num[0][0], den[0][0], dt=dt)
        return cls.tf(num, den, dt=dt)

    def to_control(self):
        """This plant as a python-control ``StateSpace`` (the same A, B, C, D; ``dt`` 0 when continuous).

        Needs python-control (``pip install control``); ``control.tf(P.to_control())`` gives its
        transfer function.
        """
        try:
            import control
        except ImportError:
            raise PlantError("Plant.to_control needs python-control: pip install control") from None
        return control.ss(self.A, self.B, self.C, self.D, 0 if self.dt is None else self.dt)

    # ---------------------------------------------------------------- properties
    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.D.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.D.shape[0]

    @property
    def is_discrete(self) -> bool:
        return self.dt is not None

    @property
    def is_siso(self) -> bool:
        return self.D.shape == (1, 1)

    @property
    def is_square(self) -> bool:
        return self.D.shape[0] == self.D.shape[1]

    def require_square(self, what: str = "FEL") -> "Plant":
        """Return self, or raise PlantError if inputs != outputs."""
        if not self.is_square:
            raise PlantError(f"{what} needs a square plant (as many inputs as outputs), got "
                             f"{self.n_outputs} outputs x {self.n_inputs} inputs")
        return self

    # ---------------------------------------------------------------- analysis
    def poles(self) -> np.ndarray:
        """Eigenvalues of A (poles of a minimal realization)."""
        return np.linalg.eigvals(self.A) if self.n_states else np.zeros(0, complex)

    def is_stable(self, margin: float = 0.0) -> bool:
        """Re(p) < -margin (continuous) or |p| < 1 - margin (discrete) for every pole."""
        p = self.poles()
        if p.size == 0:
            return True
        if self.is_discrete:
            return bool(np.max(np.abs(p)) < 1.0 - margin)
        return bool(np.max(p.real) < -margin)

    def evalfr(self, s) -> np.ndarray:
        """Transfer matrix at complex points: C (sI - A)^{-1} B + D.

        Parameters
        ----------
        s : complex array_like, (K,)
            Values of s (continuous) or z (discrete).

        Returns
        -------
        (K, p, m) complex ndarray
        """
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        n = self.n_states
        out = np.broadcast_to(self.D.astype(complex), (s.size,) + self.D.shape).copy()
        if n:
            M = s[:, None, None] * np.eye(n) - self.A
            X = np.linalg.solve(M, np.broadcast_to(self.B.astype(complex), (s.size,) + self.B.shape))
            out += self.C @ X
        return out

    def freqresp(self, w) -> np.ndarray:
        """Frequency response at w [rad/s]: P(jw), or P(e^{jw dt}) for a discrete plant.

        Returns
        -------
        (K,) complex ndarray for a SISO plant, else (K, p, m).
        """
        w = np.atleast_1d(np.asarray(w, dtype=float))
        s = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        H = self.evalfr(s)
        return H[:, 0, 0] if self.is_siso else H

    def markov(self, k: int) -> list[np.ndarray]:
        """First k Markov parameters [D, CB, CAB, ...]."""
        out = [self.D.copy()]
        if self.n_states:
            X = self.B.copy()
            for _ in range(k - 1):
                out.append(self.C @ X)
                X = self.A @ X
        else:
            out += [np.zeros_like(self.D)] * (k - 1)
        return out

    def relative_degree(self, rtol: float = 1e-10) -> int:
        """Relative degree of a SISO plant: index of its first non-zero Markov parameter."""
        if not self.is_siso:
            raise PlantError("relative_degree is defined here for SISO plants; take elements of a MIMO plant")
        mk = self.markov(self.n_states + 1)
        scale = max(float(np.max(np.abs(np.concatenate([np.ravel(x) for x in mk])))), 1e-300)
        for k, mp in enumerate(mk):
            if abs(mp[0, 0]) > rtol * scale:
                return k
        raise PlantError("the plant's transfer function is zero")

    def tf_coeffs(self):
        """Transfer-function coefficients, highest power first.

        Returns
        -------
        (num, den) : 1-D arrays for a SISO plant; for MIMO, ``num`` is (p, m, n+1) and
        ``den`` (n+1,) the common characteristic polynomial.
        """
        if self.n_states == 0:
            if self.is_siso:
                return np.array([self.D[0, 0]]), np.array([1.0])
            return self.D[:, :, None].copy(), np.array([1.0])
        nums = []
        den = None
        for j in range(self.n_inputs):
            nj, den = _ss2tf(self.A, self.B, self.C, self.D, j)
            nums.append(nj)
        if self.is_siso:
            num = np.atleast_1d(nums[0][0])
            return num, den
        return np.stack(nums, axis=1), den

    # ---------------------------------------------------------------- algebra
    def _compatible(self, other: "Plant", what: str):
        if self.dt != other.dt:
            raise PlantError(f"cannot {what} plants of different time domains (dt={self.dt} and dt={other.dt})")

    def series(self, other: "Plant") -> "Plant":
        """``self`` after ``other``: y = self(other(u)) (transfer matrix self @ other)."""
        other = as_plant(other, dt=self.dt)
        self._compatible(other, "connect")
        if other.n_outputs != self.n_inputs:
            raise PlantError(f"series: {other.n_outputs} outputs do not feed {self.n_inputs} inputs")
        n1, n2 = self.n_states, other.n_states
        A = np.block([[self.A, self.B @ other.C], [np.zeros((n2, n1)), other.A]])
        B = np.vstack([self.B @ other.D, other.B])
        C = np.hstack([self.C, self.D @ other.C])
        return Plant(A, B, C, self.D @ other.D, self.dt)

    def __matmul__(self, other):
        return self.series(other)

    def __add__(self, other) -> "Plant":
        other = as_plant(other, dt=self.dt, shape=self.D.shape)
        self._compatible(other, "add")
        if other.D.shape != self.D.shape:
            raise PlantError(f"cannot add plants of shapes {self.D.shape} and {other.D.shape}")
        n1, n2 = self.n_states, other.n_states
        A = np.block([[self.A, np.zeros((n1, n2))], [np.zeros((n2, n1)), other.A]])
        return Plant(A, np.vstack([self.B, other.B]), np.hstack([self.C, other.C]),
                     self.D + other.D, self.dt)

    __radd__ = __add__

    def __neg__(self) -> "Plant":
        return Plant(self.A, self.B, -self.C, -self.D, self.dt)

    def __sub__(self, other) -> "Plant":
        return self + (-as_plant(other, dt=self.dt, shape=self.D.shape))

    def scaled(self, k: float) -> "Plant":
        """k * P for a real scalar k."""
        return Plant(self.A, self.B, k * self.C, k * self.D, self.dt)

    def inverse(self) -> "Plant":
        """The proper inverse of a biproper square plant (D invertible).

        .. math:: P^{-1} = (A - B D^{-1} C,\\; B D^{-1},\\; -D^{-1} C,\\; D^{-1})
        """
        self.require_square("inverse")
        if np.linalg.cond(self.D) > 1e12:
            raise PlantError("the plant is not biproper (D is singular): it has no proper inverse; "
                             "use a prefilter W of the plant's relative degree")
        Di = np.linalg.inv(self.D)
        return Plant(self.A - self.B @ Di @ self.C, self.B @ Di, -Di @ self.C, Di, self.dt)

    def minimal(self, tol: float = 1e-9) -> "Plant":
        """A minimal realization (uncontrollable and unobservable states removed)."""
        A, B, C = _minreal(self.A, self.B, self.C, tol)
        return Plant(A, B, C, self.D, self.dt)

    def __repr__(self) -> str:
        dom = f"dt={self.dt}" if self.is_discrete else "continuous"
        return f"Plant({self.n_outputs}x{self.n_inputs}, {self.n_states} states, {dom})"


def _is_nested(x) -> bool:
    if isinstance(x, np.ndarray):
        return x.ndim >= 3 or (x.dtype == object)
    if isinstance(x, (list, tuple)) and len(x) and isinstance(x[0], (list, tuple, np.ndarray)):
        first = x[0]
        return len(first) > 0 and isinstance(first[0], (list, tuple, np.ndarray))
    return False


def _siso_ss(num, den, what: str):
    num = check_poly(num, f"numerator of {what}", allow_zero=True)
    den = check_poly(den, f"denominator of {what}")
    if num.size > den.size:
        raise PlantError(f"{what} is improper (numerator degree {num.size - 1} > denominator degree "
                         f"{den.size - 1}); only proper plants are accepted")
    if den.size == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[0] / den[0]]])
    # leading numerator coefficients at round-off level (|num_k / den_0| <= 1e-14, e.g. from ss2tf of
    # a lower-degree element) are dropped: the rule scipy.signal.normalize applies, with the same
    # result, but without its BadCoefficients warning for what is only round-off
    k = 0
    while k < num.size - 1 and abs(num[k] / den[0]) <= 1e-14:
        k += 1
    num = num[k:]
    return _tf2ss(num, den)


def _tf2ss(num: np.ndarray, den: np.ndarray):
    """Controller canonical form of num/den (den degree >= 1, deg num <= deg den): scipy.signal.tf2ss's form."""
    num = np.asarray(num, dtype=float) / den[0]
    den = np.asarray(den, dtype=float) / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(den.size - num.size), num])
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = (num[1:] - num[0] * den[1:])[None, :]
    D = np.array([[num[0]]])
    return A, B, C, D


def _ss2tf(A, B, C, D, j: int):
    """Numerators (p, n+1) from input j and the characteristic polynomial (n+1,): scipy.signal.ss2tf's formula,
    num_i = poly(A - B_j C_i) + (D_ij - 1) poly(A)."""
    den = np.poly(A)
    b = B[:, j:j + 1]
    nums = np.array([np.poly(A - b @ C[i:i + 1, :]) + (D[i, j] - 1.0) * den for i in range(C.shape[0])])
    return nums, den


def _resolve_dt(dt, discrete: bool):
    if dt is None:
        if discrete:
            raise PlantError("a discrete plant needs its sample time: give dt in seconds (dt=None means continuous)")
        return None
    return check_dt(dt)


def _control_kind(obj) -> str | None:
    """"tf" or "ss" for python-control's TransferFunction or StateSpace, else None (control is not imported
    for anything else: it is an optional package)."""
    mod = type(obj).__module__ or ""
    if not (mod == "control" or mod.startswith("control.")):
        return None
    import control

    if isinstance(obj, control.TransferFunction):
        return "tf"
    if isinstance(obj, control.StateSpace):
        return "ss"
    return None


def as_plant(obj, dt=None, discrete: bool = False, shape=None) -> Plant:
    """Coerce to a :class:`Plant`.

    Accepts a Plant (returned as is), a scipy.signal lti/dlti, a python-control
    ``TransferFunction`` or ``StateSpace`` (:meth:`Plant.from_control`), a tuple ``(num, den)``
    or ``(A, B, C, D)``, or a real scalar / matrix static gain (with ``shape`` to broadcast a
    scalar to (p, m)). ``dt`` (and ``discrete``) apply to tuples and gains; a scipy or
    python-control system carries its own.
    """
    if isinstance(obj, Plant):
        return obj
    if isinstance(obj, (signal.lti, signal.dlti)):
        return Plant.from_scipy(obj)
    if _control_kind(obj) is not None:
        return Plant.from_control(obj)
    if isinstance(obj, tuple) and len(obj) == 2:
        return Plant.tf(obj[0], obj[1], dt=dt, discrete=discrete)
    if isinstance(obj, tuple) and len(obj) == 4:
        return Plant.ss(*obj, dt=dt, discrete=discrete)
    try:
        g = np.array(obj, dtype=float)
    except (TypeError, ValueError):
        raise PlantError(f"cannot make a plant from {type(obj).__name__}: expected a Plant, a scipy lti/dlti, "
                         f"a python-control TransferFunction or StateSpace, (num, den), (A, B, C, D) or a static "
                         f"gain") from None
    if g.ndim == 0 and shape is not None:
        if shape[0] != shape[1]:
            raise PlantError(f"a scalar gain cannot be broadcast to the non-square shape {shape}")
        g = g * np.eye(shape[0])
    g = check_matrix(g, "static gain")
    p, m = g.shape
    return Plant(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0)), g, _resolve_dt(dt, discrete))
