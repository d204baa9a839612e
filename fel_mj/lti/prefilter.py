r"""The non-invertible case: a prefilter W and the affine constraint on d (000 Section 4, 002 eqs. (28)-(51)).

For a plant of relative degree k the feedforward learns :math:`Q = P^{-1} W` (000 eq. (30),
002 eq. (43)) with a known stable W of relative degree k whose denominator is
:math:`\omega(s) = s^k + w_1 s^{k-1} + \dots + w_k`. The denominator of
:math:`Q(\theta)`, :math:`D_Q(s) = d(s) - d^T S(s)` (000 eq. (10)), must then be divisible by
:math:`\omega`: :math:`D_Q \equiv 0 \pmod{\omega}`. Writing :math:`\rho_i(s) = s^i \bmod \omega`
(coefficient vectors in :math:`1, s, \dots, s^{k-1}`), :math:`\rho_i = e_{i+1}` for i < k and

.. math::

    \rho_i = -w_1 \rho_{i-1} - \dots - w_k \rho_{i-k}, \quad i \ge k,

which is 000's difference equation (32) (and 002 eq. (46)): row j of 000's
:math:`h^{(j)}_i` is the j-th coordinate of :math:`\rho_i`. The k remainder equations are
000 eq. (34) (002 eq. (49)):

.. math::

    [I_k\ \ \hat H](f - d) = -h_n, \qquad\text{i.e.}\qquad
    \bar d = M \hat d + m,\quad M = -\hat H,\quad m = (d(s) \bmod \omega) .

(000 eqs. (33)-(34) print the right side as a product with :math:`[w_k \dots 1]^T` whose
dimensions do not match; the consistent right side is :math:`-h_n = w_1 h_{n-1} + \dots + w_k h_{n-k}`,
the scalar form printed just after 000 eq. (32).)

Printed typos this derivation resolves (checked in tests/test_lti_prefilter.py):

- 000 eq. (44): numerator "(2k + c1)" with denominator "(5 - d1)": one polynomial d(s) = s^2+5s+5
  needs "5k + c1"; the printed constraint (47) d1 = 55 + 10 d2 agrees with s^2+5s+5 (f1 = 2 would
  give d1 = 52 + 10 d2).
- 000 eqs. (33)-(34) and 002 eqs. (48)-(49): the right side is a (k, k-1) matrix times a k-vector;
  the consistent right side is :math:`-h^{(j)}_n` (the scalar line after 000 eq. (32), 002 eq. (47)).
- 002 eq. (45): the column multiplying the banded w-matrix should be the ratios b_i/b_k of the
  plant numerator (as in 000 eq. (31)), not :math:`[0 \dots 0\ w_k \dots w_1]^T`, which is the
  additive term; 002 after eq. (47) says "n-k independent solutions" where there are k (j = 1..k);
  002 writes :math:`\bar d = [d_1 \dots d_n]` for :math:`[d_1 \dots d_k]`.
- 000 eq. (39) defines :math:`G_1 = (1 - c_w^T (sI-F)^{-1} g_w) P^{-1}`; by analogy with eq. (20) it
  is :math:`d_w`, and the learned count "2n - k" omits k (it is 2n - k + 1).

MIMO (001's form, W applied per channel): every polynomial block of G must satisfy the same
divisibility, :math:`\delta_{ij} d(s) - G_{ij}(s) \equiv 0 \pmod \omega`, which for m = 1 is the
above. The learned parameters per row are then :math:`\hat\theta_i` of length
:math:`l - m k` (000's 2n - k counts c and d only; with k it is 2n - k + 1), and

.. math::

    \Theta = \hat\Theta T + O, \qquad u_{ff} = \hat\Theta (T\eta) + O\eta, \qquad
    \dot{\hat\Theta} = \alpha\, u_{fb} (T \eta)^T

with :math:`T\eta = [\xi_1;\ M^T\bar\xi_2 + \hat\xi_2;\ r]` (000 eq. (36), 002 eq. (51)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fel_mj.errors import ParameterError, PlantError
from fel_mj.lti.plant import Plant, as_plant

__all__ = ["Constraint", "prefilter_constraint", "paper_h_constraint", "default_theta"]


def _remainders(omega: np.ndarray, upto: int) -> np.ndarray:
    """(upto+1, k) coefficient vectors (ascending powers) of s^i mod omega, i = 0..upto,
    by the difference equation 000 eq. (32)."""
    w = omega[1:]  # [w_1, ..., w_k]
    k = w.size
    R = np.zeros((upto + 1, k))
    for i in range(upto + 1):
        if i < k:
            R[i, i] = 1.0
        else:
            for q in range(1, k + 1):
                R[i] -= w[q - 1] * R[i - q]  # 000 eq. (32): h_i + w_1 h_{i-1} + ... + w_k h_{i-k} = 0
    return R


@dataclass(frozen=True, eq=False)
class Constraint:
    r"""The affine constraint of a prefilter on Theta, 000 eq. (35) / 002 eq. (50).

    Attributes
    ----------
    W : Plant  the prefilter (SISO, applied per channel)
    k : int    relative degree of W
    omega : (k+1,) ndarray  monic denominator of W
    M : (k, nu-k) ndarray, mvec : (k,) ndarray  with :math:`\bar d = M \hat d + m` (SISO row / diagonal block)
    T : (l_hat, l) ndarray, O : (m, l) ndarray  with Theta = Theta_hat T + O
    free : (l_hat,) int ndarray  columns of Theta that are learned (Theta_hat = Theta[:, free])
    """

    W: Plant
    k: int
    omega: np.ndarray
    M: np.ndarray
    mvec: np.ndarray
    T: np.ndarray
    O: np.ndarray
    free: np.ndarray

    @property
    def n_learned(self) -> int:
        return self.T.shape[0]

    def expand(self, theta_hat) -> np.ndarray:
        """Full Theta (m, l) from the learned Theta_hat (m, l_hat)."""
        th = np.atleast_2d(np.asarray(theta_hat, dtype=float))
        if th.shape != (self.O.shape[0], self.n_learned):
            raise ParameterError(f"theta_hat must have shape {(self.O.shape[0], self.n_learned)}, got {th.shape}")
        return th @ self.T + self.O

    def reduce(self, theta) -> np.ndarray:
        """Learned part Theta_hat (m, l_hat) of a full Theta (m, l)."""
        return np.atleast_2d(np.asarray(theta, dtype=float))[:, self.free]

    def residual(self, theta) -> float:
        """max |Theta - expand(reduce(Theta))|: 0 when Theta satisfies the constraint."""
        th = np.atleast_2d(np.asarray(theta, dtype=float))
        return float(np.abs(th - self.expand(self.reduce(th))).max())


def prefilter_constraint(W, ff) -> Constraint:
    """Derive the affine constraint of a prefilter W on a :class:`~fel_mj.lti.parameterization.Feedforward`.

    Parameters
    ----------
    W : Plant or (num, den)  stable SISO, relative degree k with 1 <= k <= nu, same time domain as ff
    ff : Feedforward

    Returns
    -------
    Constraint
    """
    W = as_plant(W, dt=ff.dt)
    if not W.is_siso:
        raise PlantError(f"the prefilter W must be SISO (applied to every channel), got {W.n_outputs}x{W.n_inputs}")
    if W.dt != ff.dt:
        raise PlantError(f"the prefilter (dt={W.dt}) must share the feedforward's time domain (dt={ff.dt})")
    if not W.is_stable():
        raise PlantError("the prefilter W must be stable")
    W = W.minimal()
    k = W.relative_degree()
    nu, m = ff.nu, ff.m
    if k < 1:
        raise PlantError("the prefilter W must be strictly proper (relative degree k >= 1, that of the plant)")
    if k > nu:
        raise ParameterError(f"the prefilter's relative degree k = {k} exceeds nu = {nu}: raise the order of poly")
    _num, den = W.tf_coeffs()
    omega = np.asarray(den, float) / den[0]
    R = _remainders(omega, nu)  # rows rho_0 .. rho_nu
    Rhat = R[k:nu].T            # (k, nu-k): rho_k .. rho_{nu-1}
    rem_d = R[nu] + ff.f @ R[:nu]  # d(s) mod omega = rho_nu + sum_i f_i rho_{i-1}
    M = -Rhat                   # 000 eq. (35): d_bar = M d_hat + m
    mvec = rem_d
    l = ff.n_params
    cols = []   # (free column index, full-theta row of T)
    T_rows = []
    O = np.zeros((m, l))
    gofs = nu * m
    for c in range(nu * m):      # F: all free
        t = np.zeros(l); t[c] = 1.0
        T_rows.append(t); cols.append(c)
    for j in range(m):           # G blocks: d_hat free, d_bar = M d_hat (+ m on the diagonal)
        base = gofs + j * nu
        for q in range(nu - k):
            t = np.zeros(l)
            t[base + k + q] = 1.0
            t[base:base + k] = M[:, q]
            T_rows.append(t); cols.append(base + k + q)
    for j in range(m):           # H: all free
        t = np.zeros(l); t[2 * gofs + j] = 1.0
        T_rows.append(t); cols.append(2 * gofs + j)
    for i in range(m):
        O[i, gofs + i * nu: gofs + i * nu + k] = mvec
    T = np.array(T_rows)
    for a in (T, O, M, mvec, omega):
        a.setflags(write=False)
    free = np.array(cols, dtype=int)
    free.setflags(write=False)
    return Constraint(W=W, k=k, omega=omega, M=M, mvec=mvec, T=T, O=O, free=free)


def paper_h_constraint(omega, f):
    r"""000 eqs. (32)-(34) literally (SISO): the h-sequences and the relation on f - d.

    Parameters
    ----------
    omega : (k+1,) monic [1, w_1, ..., w_k]
    f : (n,) [f_1, ..., f_n]

    Returns
    -------
    (Hmat, rhs) with Hmat (k, n) the rows :math:`[h^{(j)}_0 \dots h^{(j)}_{n-1}]` and rhs (k,)
    :math:`-h^{(j)}_n`, so that every admissible d satisfies ``Hmat @ (f - d) == rhs``.
    """
    omega = np.asarray(omega, float)
    omega = omega / omega[0]
    f = np.asarray(f, float)
    n = f.size
    R = _remainders(omega, n)  # R[i, j-1] = h_i^{(j)}
    return R[:n].T.copy(), -R[n].copy()


def default_theta(con: Constraint, ff) -> np.ndarray:
    r"""A safe starting Theta (m, l) that satisfies the constraint: F = 0, H = 0 (u_ff starts at 0
    for r), off-diagonal G blocks 0, and each diagonal block d chosen so that the denominator of
    Q is :math:`D_Q = \omega(s)\beta(s)` with a stable :math:`\beta`: :math:`(s + \rho)^{n-k}`,
    :math:`\rho` the mean of :math:`-\operatorname{Re}` of the roots of d(s) (continuous), or
    :math:`z^{n-k}` (discrete).

    Why: :math:`\hat\Theta = 0` gives :math:`\bar d = m`, and then :math:`D_Q` may be unstable
    (000 Fig. 4: :math:`D_Q = s^2 + 5s - 50`), which makes the frozen loop or the first seconds of
    learning diverge when xi_2 filters u (000 eq. (12)).
    """
    nu, m, k = ff.nu, ff.m, con.k
    if ff.is_discrete:
        beta = np.zeros(nu - k + 1)
        beta[0] = 1.0
    else:
        rho = float(np.mean(-np.roots(ff.poly).real))
        beta = np.poly(-rho * np.ones(nu - k)) if nu > k else np.array([1.0])
    DQ = np.polymul(con.omega, beta)  # monic, degree nu
    dvec = (ff.poly[1:] - DQ[1:])[::-1]  # 000 eq. (10): s^{i-1} coefficient of D_Q is f_i - d_i
    th = np.zeros((m, ff.n_params))
    for i in range(m):
        th[i, nu * m + i * nu: nu * m + (i + 1) * nu] = dvec
    if con.residual(th) > 1e-9 * max(1.0, float(np.abs(th).max())):  # pragma: no cover - by construction
        raise ParameterError("internal: the default theta does not satisfy the prefilter constraint")
    return th
