r"""ln ρ(R) of single-node pinnings with a general Λ, by Arnoldi on the period map (no Nn x Nn product).

For a general coupling Λ (not commuting with A) every candidate's monodromy
:math:`R = e^{\tau_p D_p} \cdots e^{\tau_1 D_1}` is a full Nn x Nn product, and forming
it costs :math:`O((Nn)^3)` per candidate. A single-node candidate (node i, gain w)
differs from the unpinned segment matrix :math:`D_k^0 = I_N \otimes A - r L_k \otimes
\Lambda` only in node i's n x n diagonal block,

.. math::

    D_k = D_k^0 - w\,(e_i e_i^T \otimes \Lambda) = D_k^0 + P_i \Lambda' P_i^T ,
    \qquad P_i = e_i \otimes I_n \;(Nn \times n),

so this module never forms R. Per segment, with the trace shift :math:`\mu_k` (mean of
the diagonal of :math:`D_k^0`) and q sub-steps, :math:`Y_c = \tau_k (D_k - \mu_k I)/q`
and :math:`e^{\tau_k D_k} = e^{\tau_k \mu_k} (e^{Y_c})^q` (q the smallest with
:math:`\|Y_c\| \le` :data:`THETA` for every candidate, in the smaller of two bounds: the
exact 1-norms, and :math:`\|X_0\|_2 + \tau w \|\Lambda\|_2`). By Duhamel's formula
(:math:`E = P_i \Lambda' P_i^T = Y_c - Y_0`, :math:`Y_0` unpinned),

.. math::

    e^{Y_c} = e^{Y_0} + \int_0^1 e^{(1-s) Y_c} P_i \Lambda' P_i^T e^{s Y_0}\, ds
    \approx e^{Y_0} + \sum_{j=1}^{d} \omega_j\, T_K(h_j Y_c) P_i\, \Lambda'\,
    P_i^T T_K(s_j Y_0) = e^{Y_0} + L_c R_c ,

with Gauss–Legendre nodes :math:`s_j` and weights :math:`\omega_j` on [0, 1],
:math:`h_j = 1 - s_j`, and Taylor polynomials :math:`T_K(Y) = \sum_{l \le K} Y^l / l!`:
a correction of rank d n (d is 12 for the benchmark's sub-steps, against the rank K n = 60
of the exact difference of two degree-30 Taylor polynomials used before). d and K are the
smallest whose error bound (:func:`quadrature_plan`: Gauss–Legendre's error on the
series of the integrand, bounded term by term, the two Taylor remainders, and :math:`T_K(Y_0)` for
:math:`e^{Y_0}`) is below :data:`FACTOR_TOL` = :math:`2^{-53}` per sub-step factor, in the
1-norm or the 2-norm. Everything comes from the shared powers :math:`Y_0^l`, l ≤ K:

* :math:`R_c` (d n x Nn): node i's rows of :math:`T_K(s_j Y_0)`, one GEMM
  :math:`\sum_l (s_j^l / l!) Y_0^l` for all candidates;
* :math:`L_c` (Nn x d n): since :math:`Y_c - Y_0` lives in node i's block,
  :math:`Y_c^a P_i = \sum_{l \le a} Y_0^l P_i \beta_{a-l}` with :math:`\beta_0 = I`,
  :math:`\beta_{k+1} = \Lambda' \sum_{l \le k} G_l \beta_{k-l}` and
  :math:`G_l = P_i^T Y_0^l P_i`, so :math:`T_K(h Y_c) P_i = \sum_l Y_0^l P_i A_l(h)`,
  :math:`A_l(h) = \sum_{k \le K-l} h^{l+k} \beta_k / (l+k)!`: one small GEMM per
  candidate with node i's columns of the powers;
* :math:`e^{Y_0} = T_K(Y_0)` (the same GEMM).

When every node is a candidate the powers are formed in full (K products of Nn x Nn);
for a few candidates, node rows and columns by recursions instead. One step of the period
map for all candidates at once is, q times per segment, one dense (Nn x Nn) @ (Nn x C)
product plus two batched products with the rank-dn factors (candidates in groups whose
factors fit in :data:`CACHE_BYTES`, so they stay in the last-level cache through the q sub-steps).

The dominant eigenvalue of every candidate's R comes from Arnoldi (one start vector,
the same for all candidates, from a fixed seed), batched across the candidates, with
classical Gram–Schmidt twice per step; a candidate stops when the Arnoldi estimate of
the relative residual of its largest-modulus Ritz pair, and of every Ritz value within
:data:`TIE_RATIO` of it in modulus, is below :data:`ESTIMATE_TOL`. Then it is
**certified**: the explicit relative residual :math:`\|R x - \theta x\| / (|\theta|
\|x\|)` of the Ritz pair must be below :data:`RESIDUAL_TOL`, with :math:`R x = \sum_j y_j
(R q_j)` from the products :math:`R q_j` as computed (before orthogonalisation; so a loss
of orthogonality of the basis cannot hide in the Arnoldi relation).
Candidates that do not certify within :data:`MAX_STEPS` steps, and those this kernel
declines (shifted total exponent :math:`\sum_k \|\tau_k (D_k - \mu_k I)\|_1` above
:data:`MAX_TOTAL_NORM`, or :math:`\sum_k \|\tau_k D_k\|_1` at most
:data:`~pin_env.core.near_identity.NEAR_IDENTITY_NORM`,
and :func:`~pin_env.core.near_identity.stiff` results), come back as NaN for the exact
dense kernels (:mod:`pin_env.core.log_rho` runs them).

Cost per candidate: about :math:`J \sum_k q_k (2 (Nn)^2 + 4 Nn\,dn)` flops for J Arnoldi
steps (J = 9 to 10 on the benchmark systems, whose R has a complex dominant pair and a gap
of about 30; Ritz checks skip ahead by the observed rate of convergence), against
:math:`O(60 (Nn)^3)` for forming R; per segment, for all candidates: K products of
Nn x Nn. docs/performance.md has the timings.

Examples
--------
>>> from pin_env.core.system import SwitchedSystem
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> adj = (rng.random((2, 12, 12)) < 0.3) * (1.0 - np.eye(12))
>>> system = SwitchedSystem.from_adjacency(list(adj), [[0.3, 0.3], [-0.5, 0.1]],
...                                        [[1.0, 0.3], [0.1, 0.8]], check_assumption=False)
>>> w = 4.0 * np.eye(12)[:3]
>>> fast = log_rho_single_node_krylov(system, w, system.dwell * 5.0)
>>> from pin_env.core.speed import monodromy
>>> from pin_env.core.system import Pinning
>>> exact = [np.log(np.abs(np.linalg.eigvals(monodromy(system, Pinning.single(i, 4.0), 5.0))).max())
...          for i in range(3)]
>>> bool(np.allclose(fast, exact, rtol=1e-12, atol=0))
True
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.special

from pin_env.core.near_identity import NEAR_IDENTITY_NORM, stiff
from pin_env.core.system import SwitchedSystem

__all__ = [
    "ESTIMATE_TOL",
    "MAX_STEPS",
    "MAX_TOTAL_NORM",
    "RESIDUAL_TOL",
    "FACTOR_TOL",
    "THETA",
    "TIE_RATIO",
    "PinnedSegment",
    "apply_period_map",
    "candidate_bytes",
    "log_rho_single_node_krylov",
    "pinned_segment",
    "quadrature_plan",
]

#: Sub-steps: q is the smallest with every candidate's ||Y|| <= THETA (1-norm, or the 2-norm bound). 4.6 against
#: 3.8: fewer sub-steps (19 against 23 per period at N = 64), d 11 -> 12, K 27-29 -> 30-32; a few per cent faster
#: at N = 64-128 (0.89-1.04x the time in interleaved A/Bs: gains of the size of the noise).
THETA = 4.6
#: Bound on the error of each sub-step factor F_c (the quadrature's, the Taylor polynomials' and e^{Y_0}'s).
FACTOR_TOL = 2.0**-53
#: Most Gauss nodes d (rank d n) and Taylor degree K of a sub-step (well above what norms up to THETA need).
MAX_NODES = 40
MAX_DEGREE = 100
#: Terms of each index of the integrand's double series that the quadrature bound sums term by term.
SERIES_TERMS = 100
#: Nodes a candidate is planned with (for the plan's chunks, :func:`candidate_bytes`).
TYPICAL_NODES = 12
#: Candidates with sum_k ||tau_k (D_k - mu_k I)||_1 above this are declined (growth e^this within a period).
MAX_TOTAL_NORM = 400.0
#: Arnoldi steps: first check after MIN_STEPS, give up (NaN) after MAX_STEPS.
MIN_STEPS = 6
MAX_STEPS = 30
#: A candidate stops when the Arnoldi residual estimate of its dominant Ritz pair is below this ...
ESTIMATE_TOL = 1e-14
#: ... and so is that of every Ritz value within this ratio of its modulus (near-ties).
TIE_RATIO = 0.99
#: Ritz checks skip ahead to the step at which this share of the candidates is predicted to converge.
CHECK_QUANTILE = 0.25
#: The factors are cut down to the unfinished candidates when they are at most this share of those held.
SHRINK_RATIO = 0.75
#: Certificate: explicit relative residual ||R x - theta x|| / (|theta| ||x||) of the accepted pair.
RESIDUAL_TOL = 1e-12
#: Bytes of per-candidate factors processed together through a segment's sub-steps (half the 32 MB L3 here;
#: larger groups make the shared (group x Nn) @ (Nn x Nn) product larger, which paid more than L2-sized groups).
CACHE_BYTES = 2**24
#: ... unless fewer than this many candidates fit (large N): then all at once.
MIN_GROUP = 4
_SEED = 20240528


@dataclass(frozen=True)
class PinnedSegment:
    r"""One segment's sub-step factor :math:`F_c \approx e^{Y_c}` of every candidate of a chunk, shared + rank d n.

    :math:`F_c = e^{Y_0} + L_c R_c`, applied q times per segment.

    Parameters
    ----------
    expm0 : numpy.ndarray, shape (m, m)
        :math:`e^{Y_0}`, the unpinned sub-step factor (m = N n).
    rows : numpy.ndarray, shape (C, d n, m)
        :math:`R_c`: node i's rows of :math:`T_K(s_j Y_0)` at the d Gauss nodes :math:`s_j`.
    left : numpy.ndarray, shape (C, d n, m)
        :math:`L_c^T`: block j is :math:`(\omega_j\, T_K((1 - s_j) Y_c) P_i \Lambda')^T`.
    repeats : int
        q, sub-steps per segment.
    log_shift : float
        :math:`\tau_k \mu_k`, the trace shift taken out.
    """

    expm0: np.ndarray
    rows: np.ndarray
    left: np.ndarray
    repeats: int
    log_shift: float

    def take(self, index: np.ndarray) -> PinnedSegment:
        """Return the segment restricted to the candidates ``index``.

        Parameters
        ----------
        index : numpy.ndarray of int
            Candide positions to keep.
        """
        return PinnedSegment(self.expm0, self.rows[index], self.left[index], self.repeats, self.log_shift)


@functools.lru_cache(maxsize=MAX_NODES)
def _gauss(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes s_j and weights ω_j on [0, 1] (d points)."""
    t, weights = np.polynomial.legendre.leggauss(d)
    return (1.0 + t) / 2.0, weights / 2.0


def _log_remainder(x: np.ndarray, degree: np.ndarray) -> np.ndarray:
    """Return the log of a bound of sum_{j>K} x^j / j! (x >= 0), elementwise.

    The smaller of x^{K+1} e^x / (K+1)! (Lagrange) and, for x < K + 2, the geometric majorant
    x^{K+1} / ((K+1)! (1 - x / (K+2))) (each further term is at most x / (K+2) times the one before).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        lead = (degree + 1) * np.log(x) - scipy.special.gammaln(degree + 2)
        ratio = x / (degree + 2.0)
        geometric = np.where(ratio < 1.0, -np.log1p(-np.minimum(ratio, 1.0)), np.inf)
        return lead + np.minimum(x, geometric)


def _round_up(x: float) -> float:
    """X rounded up to a multiple of 2^-6 (so that plans of nearby norms share the cache)."""
    return math.ceil(x * 64.0) / 64.0


@functools.lru_cache(maxsize=MAX_NODES)
def _monomial_errors(d: int) -> np.ndarray:
    r"""Gauss–Legendre's error on the monomials of the integrand's series, rounded up: (SERIES_TERMS, SERIES_TERMS).

    Entry [a, b] is :math:`|\sum_j \omega_j h_j^a s_j^b - \int_0^1 (1-s)^a s^b ds| / (a!\, b!)` (the
    integral is :math:`a!\, b! / (a+b+1)!`), plus :math:`10^{-12}` of the two terms for rounding; zero where the
    rule is exact (:math:`a + b < 2d`) and where :math:`a + b \ge` :data:`SERIES_TERMS` (the tail is bounded apart).
    """
    s, weights = _gauss(d)
    a = np.arange(SERIES_TERMS)
    total = a[:, None] + a[None, :]
    log_fact = scipy.special.gammaln(a + 1)
    exact = np.exp(-scipy.special.gammaln(total + 2))
    with np.errstate(under="ignore"):
        quad = (((1.0 - s)[None, :] ** a[:, None]) * weights) @ (s[None, :] ** a[:, None]).T
        quad *= np.exp(-log_fact[:, None] - log_fact[None, :])
    errors = np.abs(quad - exact) + 1e-12 * (quad + exact)
    errors[(total < 2 * d) | (total >= SERIES_TERMS)] = 0.0
    return errors


def _termwise_quadrature_bound(d: int, nu_pinned: float, nu_unpinned: float, coupling_norm: float) -> float:
    r"""Bound of the d-node quadrature's error on Duhamel's integrand, term by term of its double series.

    :math:`e^{(1-s)Y_c} E e^{sY_0} = \sum_{a,b} (1-s)^a s^b Y_c^a E Y_0^b / (a!\, b!)`, so the error is at most
    :math:`e \sum_{a,b} \epsilon_{ab}\, \nu_Y^a \nu_0^b` with :math:`\epsilon_{ab}` from :func:`_monomial_errors`;
    the terms with :math:`a + b \ge T` (:data:`SERIES_TERMS`), where :math:`|\epsilon_{ab}| \le 2 / (a!\, b!)`,
    add at most :math:`2 r_{T-1}(\nu_Y + \nu_0)`.
    """
    a = np.arange(SERIES_TERMS)
    with np.errstate(divide="ignore", over="ignore"):
        pinned = np.exp(a * math.log(nu_pinned)) if nu_pinned > 0 else (a == 0) * 1.0
        unpinned = np.exp(a * math.log(nu_unpinned)) if nu_unpinned > 0 else (a == 0) * 1.0
        total = nu_pinned + nu_unpinned
        log_tail = SERIES_TERMS * math.log(total) + total - math.lgamma(SERIES_TERMS + 1)
        tail = 2.0 * math.exp(min(log_tail, 700.0))
        return coupling_norm * (float(pinned @ _monomial_errors(d) @ unpinned) + tail)


def quadrature_plan(nu_pinned: float, nu_unpinned: float, coupling_norm: float) -> tuple[int, int] | None:
    r"""Smallest Gauss nodes d and Taylor degree K whose sub-step factor error is within :data:`FACTOR_TOL`.

    With :math:`\nu_Y \ge \|Y_c\|`, :math:`\nu_0 \ge \|Y_0\|`, :math:`e \ge \|\Lambda'\|` (any one
    consistent norm) and :math:`\mu = (\nu_Y + \nu_0)/2`, the three parts of :math:`F_c - e^{Y_c}` are
    at most: the quadrature, the smaller of :math:`\tfrac12 e\, c_d\, \mu^{2d} e^{2\mu}` (Gauss–Legendre's
    error :math:`c_d f^{(2d)}(\xi)`, :math:`c_d = 2^{2d+1}(d!)^4 / ((2d+1)((2d)!)^3)`, on the series of the
    integrand in :math:`t = 2s - 1`) and the rule's error on each monomial of the integrand's double series
    (:func:`_termwise_quadrature_bound`, about a node tighter), allowed a quarter; the Taylor polynomials inside
    it, :math:`e \sum_j \omega_j (r_K(h_j\nu_Y) e^{s_j\nu_0} + e^{h_j\nu_Y} r_K(s_j\nu_0))`, allowed a half;
    and :math:`r_K(\nu_0)` for :math:`e^{Y_0} \approx T_K(Y_0)`, a quarter (:math:`r_K(x) \ge \sum_{j>K}
    x^j/j!`: the smaller of :math:`x^{K+1}e^x/(K+1)!` and :math:`x^{K+1}/((K+1)!(1 - x/(K+2)))`;
    :math:`h_j = 1 - s_j`).

    Parameters
    ----------
    nu_pinned : float
        :math:`\nu_Y`.
    nu_unpinned : float
        :math:`\nu_0`.
    coupling_norm : float
        :math:`e`.

    Returns
    -------
    tuple of int or None
        (d, K), or None if none within :data:`MAX_NODES` and :data:`MAX_DEGREE` will do.
    """
    return _quadrature_plan(_round_up(nu_pinned), _round_up(nu_unpinned), _round_up(coupling_norm))


@functools.lru_cache(maxsize=1024)
def _quadrature_plan(nu_pinned: float, nu_unpinned: float, coupling_norm: float) -> tuple[int, int] | None:
    """:func:`quadrature_plan` of its arguments as given (cached)."""
    log_tol, mu = math.log(FACTOR_TOL), 0.5 * (nu_pinned + nu_unpinned)
    if coupling_norm <= 0.0 or mu <= 0.0:
        d = 1
    else:
        d_all = np.arange(1, MAX_NODES + 1)
        log_c = (
            (2 * d_all + 1) * math.log(2.0)
            + 4 * scipy.special.gammaln(d_all + 1)
            - np.log(2 * d_all + 1)
            - 3 * scipy.special.gammaln(2 * d_all + 1)
        )
        bound = math.log(0.5 * coupling_norm) + log_c + 2 * d_all * math.log(mu) + 2 * mu
        fits = np.flatnonzero(bound <= log_tol - math.log(4.0))
        d = int(d_all[fits[0]]) if fits.size else MAX_NODES + 1
        while d > 1 and _termwise_quadrature_bound(d - 1, nu_pinned, nu_unpinned, coupling_norm) <= FACTOR_TOL / 4.0:
            d -= 1  # the term-by-term bound: tighter by about a node (both are rigorous; the smaller d is taken)
        if d > MAX_NODES:
            return None
    s, weights = _gauss(d)
    degree = np.arange(1, MAX_DEGREE + 1)[:, None]
    with np.errstate(under="ignore"):
        inner = np.exp(_log_remainder((1.0 - s) * nu_pinned, degree) + s * nu_unpinned)
        inner += np.exp(_log_remainder(s * nu_unpinned, degree) + (1.0 - s) * nu_pinned)
        inner = coupling_norm * inner @ weights
        own = np.exp(_log_remainder(np.full(1, nu_unpinned), degree[:, 0]))
    fits = np.flatnonzero((inner <= FACTOR_TOL / 2.0) & (own <= FACTOR_TOL / 4.0))
    return (d, int(degree[fits[0], 0])) if fits.size else None


def _candidate_norms(X0: np.ndarray, nodes: np.ndarray, lam_tau: np.ndarray, n: int) -> np.ndarray:
    """Exact 1-norms (C,) of X0 + P_i (-lam_tau_c Λ) P_i^T, given lam_tau (C, n, n) = tau * gain * Λ."""
    m = X0.shape[0]
    N = m // n
    col = np.abs(X0).sum(axis=0).reshape(N, n)
    block = X0.reshape(N, n, N, n)[nodes, :, nodes, :]  # (C, n, n)
    cols = np.broadcast_to(col, (nodes.size, N, n)).copy()
    c = np.arange(nodes.size)
    cols[c, nodes] += np.abs(block - lam_tau).sum(axis=1) - np.abs(block).sum(axis=1)
    return cols.max(axis=(1, 2))


def _two_norm(X: np.ndarray) -> float:
    """Return an upper bound of ||X||_2 (from the largest eigenvalue of X^T X, rounded up by a relative 1e-8)."""
    top = scipy.linalg.eigvalsh(X.T @ X, subset_by_index=[X.shape[0] - 1, X.shape[0] - 1])[0]
    return math.sqrt(max(float(top), 0.0)) * (1.0 + 1e-8)


def _shifted_exponent(system: SwitchedSystem, k: int, tau: float) -> tuple[np.ndarray, float]:
    """X0 = tau (D_k^0 - mu I) and tau mu for segment k."""
    N, n = system.num_nodes, system.state_dim
    m = N * n
    X0 = (-tau * system.r) * system.laplacians[k][:, None, :, None] * system.coupling[None, :, None, :]
    X0[np.arange(N), :, np.arange(N), :] += tau * system.A  # tau (I_N ⊗ A - r L_k ⊗ Λ), as (N, n, N, n)
    X0 = X0.reshape(m, m)
    mu = float(np.trace(X0)) / m  # tau mu
    X0[np.arange(m), np.arange(m)] -= mu
    return X0, mu


@functools.lru_cache(maxsize=256)
def _point_coefficients(d: int, degree: int) -> np.ndarray:
    """(d+1, K+1), read-only: row j < d holds s_j^l / l! (the d Gauss nodes), the last row 1 / l! (T_K(Y0))."""
    s, _ = _gauss(d)
    factorial = scipy.special.factorial(np.arange(degree + 1))
    table = np.vstack([(s[:, None] ** np.arange(degree + 1)) / factorial, 1.0 / factorial])
    table.flags.writeable = False
    return table


@functools.lru_cache(maxsize=256)
def _left_weights(d: int, degree: int) -> np.ndarray:
    """((K+1) d, K+1), read-only: entry [(l, j), k] is ω_j h_j^{l+k} / (l+k)!, zero where l + k > K."""
    s, weights = _gauss(d)
    K = degree
    total = np.minimum(np.arange(K + 1)[:, None] + np.arange(K + 1)[None, :], K + 1)  # (l, k); K+1: beyond
    power = (1.0 - s)[None, :, None] ** total[:, None, :] / scipy.special.factorial(total)[:, None, :]  # (l, j, k)
    power[np.broadcast_to((total > K)[:, None, :], power.shape)] = 0.0
    table = (power * weights[None, :, None]).reshape((K + 1) * d, K + 1)
    table.flags.writeable = False
    return table


def _node_powers(
    Y0: np.ndarray, nodes: np.ndarray, n: int, degree: int, d: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Each candidate's node rows of the powers of Y0^T and of T_K(s Y0) at the d Gauss nodes s.

    Returns krylov (C, n, K+1, m): P_i^T (Y0^T)^l (node i's columns of Y0^l, transposed; a view of
    the powers when every node is a candidate, in order), taylor (C, n, d, m): node i's rows
    of T_K(s Y0), blocks (C, K+1, n, n): P_i^T Y0^l P_i, and T_K(Y0)^T when the full powers are
    formed (else None).
    """
    m = Y0.shape[0]
    N, K = m // n, degree
    unique, inverse = np.unique(nodes, return_inverse=True)
    every = np.array_equal(nodes, np.arange(N))
    coef = _point_coefficients(d, K)  # (d+1, K+1): the Gauss nodes' T_K(s_j Y0), then T_K(Y0)
    if 2 * unique.size * n >= m:  # full powers of Y0^T: cheaper than two recursions on the nodes' rows
        powers = np.empty((m, K + 1, m))  # [r, l] = row r of (Y0^T)^l: a node's rows of all powers adjacent
        powers[:, 0] = np.eye(m)
        powers[:, 1] = Y0.T
        for lag in range(2, K + 1):
            np.matmul(powers[:, lag - 1], Y0.T, out=powers[:, lag])
        taylor_t = coef @ powers  # (m, d+1, m): [r, j, c] = T_K(s_j Y0)[c, r]
        taylor = np.empty((m, d, m))
        for j in range(d):  # one transposition per point (much faster than one strided copy of all)
            taylor[:, j] = taylor_t[:, j].T
        krylov, taylor = powers.reshape(N, n, K + 1, m), taylor.reshape(N, n, d, m)
        if not every:
            krylov, taylor = krylov[nodes], taylor[nodes]
        expm0_t = np.ascontiguousarray(taylor_t[:, d])
    else:  # recursions: Z_{l+1} = Z_l Y0 for the rows, the same with Y0^T for the columns
        rows = np.empty((unique.size, n, K + 1, m))
        krylov = np.empty((unique.size, n, K + 1, m))
        Z = np.zeros((unique.size, n, N, n))
        Z[np.arange(unique.size), :, unique, :] = np.eye(n)
        Z = Zt = Z.reshape(-1, m)
        rows[:, :, 0] = krylov[:, :, 0] = Z.reshape(-1, n, m)
        for lag in range(1, K + 1):
            Z, Zt = Z @ Y0, Zt @ Y0.T
            rows[:, :, lag], krylov[:, :, lag] = Z.reshape(-1, n, m), Zt.reshape(-1, n, m)
        krylov, taylor, expm0_t = krylov[inverse], (coef[:d] @ rows)[inverse], None
    C = nodes.size
    blocks = krylov.reshape(C, n, K + 1, N, n)[np.arange(C), :, :, nodes, :].transpose(0, 2, 3, 1)
    return krylov, taylor, blocks, expm0_t


def _pinned_coefficients(blocks: np.ndarray, lam_p: np.ndarray, d: int, degree: int) -> np.ndarray:
    r"""Coefficients (C, n d, n (K+1)) of :math:`L_c^T` in the rows :math:`P_i^T (Y_0^T)^l`.

    :math:`Y_c^a P_i = \sum_{l \le a} Y_0^l P_i \beta_{a-l}` with :math:`\beta_0 = I`,
    :math:`\beta_{k+1} = \Lambda' \sum_{l \le k} G_l \beta_{k-l}`, so
    :math:`T_K(h Y_c) P_i = \sum_l Y_0^l P_i A_l(h)`, :math:`A_l(h) = \sum_{k \le K-l} h^{l+k}\beta_k/(l+k)!`.
    Entry [c, (b, j), (a, l)] is :math:`(A_l(h_j) \Lambda' \omega_j)_{ab}`.
    """
    C, K, n = lam_p.shape[0], degree, lam_p.shape[1]
    G_cat = blocks.transpose(0, 2, 1, 3).reshape(C, n, (K + 1) * n)  # [G_0 ... G_K]
    rev = np.zeros((C, K + 1, n, n))  # rev[:, K - a] = beta_a: reversed, so a prefix sum is a slice
    rev[:, K] = np.eye(n)
    for a in range(K):
        t = G_cat[:, :, : (a + 1) * n] @ rev[:, K - a :].reshape(C, (a + 1) * n, n)  # sum_l G_l beta_{a-l}
        rev[:, K - 1 - a] = lam_p @ t
    beta_lam = rev[:, ::-1].reshape(C, (K + 1) * n, n) @ lam_p  # beta_k Λ': (C, (K+1) n, n)
    A = _left_weights(d, K) @ beta_lam.reshape(C, K + 1, n * n).transpose(1, 0, 2).reshape(
        K + 1, C * n * n
    )  # ((l, j), (c, a, b))
    return np.ascontiguousarray(A.reshape(K + 1, d, C, n, n).transpose(2, 4, 1, 3, 0)).reshape(C, n * d, n * (K + 1))


def _segment_factors(
    X0: np.ndarray,
    log_shift: float,
    two0: float,
    coupling: np.ndarray,
    nodes: np.ndarray,
    tau_gains: np.ndarray,
    repeats: int | None,
) -> PinnedSegment:
    """:func:`pinned_segment` from the segment's X0, tau mu and ||X0||_2, and tau w of each candidate."""
    n = coupling.shape[0]
    lam_tau = tau_gains[:, None, None] * coupling[None]
    one = float(_candidate_norms(X0, nodes, lam_tau, n).max(initial=0.0))
    one0 = float(np.abs(X0).sum(axis=0).max())
    top = float(np.abs(tau_gains).max(initial=0.0))
    lam_one, lam_two = top * float(np.abs(coupling).sum(axis=0).max()), top * float(np.linalg.norm(coupling, 2))
    if repeats is None:  # the smaller of two bounds of max_c ||X_c||: exact 1-norms, 2-norm triangle inequality
        repeats = max(1, math.ceil(min(one, two0 + lam_two) / THETA))
    q = repeats
    plans = [
        plan
        for plan in (
            quadrature_plan(max(one, one0) / q, one0 / q, lam_one / q),
            quadrature_plan((two0 + lam_two) / q, two0 / q, lam_two / q),
        )
        if plan is not None
    ]
    if not plans:
        raise ValueError(f"no quadrature reaches FACTOR_TOL with {q} sub-steps")
    d, K = min(plans)
    Y0 = X0 / q
    krylov, rows, blocks, expm0_t = _node_powers(Y0, nodes, n, K, d)
    coefficients = _pinned_coefficients(blocks, -lam_tau / q, d, K)
    left = coefficients @ krylov.reshape(nodes.size, n * (K + 1), -1)
    expm0 = scipy.linalg.expm(Y0) if expm0_t is None else expm0_t.T
    return PinnedSegment(expm0, rows.reshape(nodes.size, n * d, -1), left, repeats, log_shift)


def pinned_segment(
    system: SwitchedSystem, k: int, tau: float, nodes: np.ndarray, gains: np.ndarray, repeats: int | None = None
) -> PinnedSegment:
    r"""Build segment k's sub-step factors :math:`F_c` for the single-node candidates (``nodes``, ``gains``).

    Parameters
    ----------
    system : SwitchedSystem
    k : int
        The segment (topology) index.
    tau : float
        :math:`\tau_k = f_k T`.
    nodes : numpy.ndarray of int, shape (C,)
        Pinned node of each candidate.
    gains : numpy.ndarray, shape (C,)
        Its gain w.
    repeats : int, optional
        q (default: the smallest with every candidate's :math:`\|Y\| \le` :data:`THETA`, see the module notes).

    Returns
    -------
    PinnedSegment

    Raises
    ------
    ValueError
        If no quadrature within :data:`MAX_NODES` and :data:`MAX_DEGREE` reaches :data:`FACTOR_TOL`
        (a ``repeats`` far too small).
    """
    X0, log_shift = _shifted_exponent(system, k, tau)
    two0 = _two_norm(X0)
    tau_gains = tau * np.asarray(gains, dtype=float)
    return _segment_factors(X0, log_shift, two0, system.coupling, np.asarray(nodes), tau_gains, repeats)


def _substeps(segments: list[PinnedSegment], X: np.ndarray) -> np.ndarray:
    """Every candidate's shifted period map on its row vectors X (C, b, m) (see :func:`apply_period_map`)."""
    C, b, m = X.shape
    X = X.copy()
    for seg in segments:
        group = CACHE_BYTES // (seg.rows[0].nbytes + seg.left[0].nbytes)
        group = group if group >= MIN_GROUP else C  # a few candidates a group: one batch is better
        for start in range(0, C, group):
            part = slice(start, start + group)
            Z, rows, left = X[part], seg.rows[part], seg.left[part]
            c = Z.shape[0]
            for _ in range(seg.repeats):
                dense = (Z.reshape(c * b, m) @ seg.expm0.T).reshape(c, b, m)
                Z = dense + (Z @ rows.transpose(0, 2, 1)) @ left
            X[part] = Z
    return X


def apply_period_map(segments: list[PinnedSegment], V: np.ndarray) -> np.ndarray:
    r"""Apply every candidate's shifted period map :math:`e^{-\sum_k \tau_k\mu_k} R` to its vectors.

    Candidates go through each segment's q sub-steps in groups whose factors fit in
    :data:`CACHE_BYTES` (the sub-steps re-read them q times: memory-bound otherwise).

    Parameters
    ----------
    segments : list of PinnedSegment
        Segments 1..p in time order (same candidates).
    V : numpy.ndarray, shape (C, m, b)
        b vectors per candidate.

    Returns
    -------
    numpy.ndarray, shape (C, m, b)
    """
    return _substeps(segments, np.ascontiguousarray(V.transpose(0, 2, 1))).transpose(0, 2, 1)


def _ritz(H: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Dominant Ritz value (C,), its vector in the Krylov basis (C, steps), whether it has converged.

    Also the largest residual estimate (C,) of it and of the Ritz values tied with it.
    """
    theta, Y = np.linalg.eig(H[:, :steps, :steps])
    C = H.shape[0]
    top = np.argmax(np.abs(theta), axis=1)
    dominant = theta[np.arange(C), top]
    estimate = np.abs(H[:, steps, steps - 1])[:, None] * np.abs(Y[:, steps - 1, :])  # unit eigenvectors
    estimate = estimate / np.maximum(np.abs(theta), 1e-300)
    near = np.abs(theta) >= TIE_RATIO * np.abs(dominant)[:, None]
    worst = np.where(near, estimate, 0.0).max(axis=1)
    return dominant, Y[np.arange(C), :, top], worst <= ESTIMATE_TOL, worst


def _next_check(last: np.ndarray, steps: int, worst: np.ndarray) -> int:
    """Return the next Arnoldi step worth a Ritz check.

    Each candidate's estimate is extrapolated geometrically at the rate seen since its previous check
    (``last``: step, estimate; the estimates fall faster than that as the steps go on, so this is early);
    the check comes when a quarter of the candidates (:data:`CHECK_QUANTILE`) would have converged, the
    next step where no rate is known yet. A check costs about half an Arnoldi step of one candidate.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        rate = np.log(worst / last[:, 1]) / (steps - last[:, 0])
        ahead = np.floor(np.log(ESTIMATE_TOL / worst) / rate)
    known = np.isfinite(ahead) & (rate < 0)
    if not known.any():
        return steps + 1
    return steps + int(max(1.0, np.quantile(np.where(worst[known] <= ESTIMATE_TOL, 0.0, ahead[known]), CHECK_QUANTILE)))


def _arnoldi(segments: list[PinnedSegment], m: int) -> tuple[np.ndarray, np.ndarray]:
    """Dominant Ritz value (C,) of every candidate's map and whether it is certified (C,) (see the module notes)."""
    C = segments[0].rows.shape[0]
    start = np.random.default_rng(_SEED).standard_normal(m)
    Q = np.zeros((C, MAX_STEPS + 1, m))
    Q[:, 0] = start / np.linalg.norm(start)
    products = np.zeros((C, MAX_STEPS, m))  # R q_j as computed, for the explicit residual
    H = np.zeros((C, MAX_STEPS + 1, MAX_STEPS))
    theta = np.full(C, np.nan, dtype=complex)
    certified = np.zeros(C, dtype=bool)
    active = held = np.arange(C)  # held: the candidates of segs
    segs = segments
    last = np.full((C, 2), np.nan)  # (step, residual estimate) of each candidate's latest check
    check = MIN_STEPS  # the next step whose Ritz values are looked at
    for j in range(MAX_STEPS):
        every = active.size == C  # no candidate finished yet: slices instead of gathers
        if every:
            w = _substeps(segs, Q[:, j : j + 1])[:, 0]
            products[:, j] = w
            basis = Q[:, : j + 1]
        else:
            V = np.zeros((held.size, 1, m))
            at = np.searchsorted(held, active)
            V[at, 0] = Q[active, j]
            w = _substeps(segs, V)[at, 0]
            products[active, j] = w
            basis = Q[active, : j + 1]
        for _ in range(2):  # classical Gram-Schmidt, twice
            h = (basis @ w[:, :, None])[:, :, 0]
            w -= (h[:, None, :] @ basis)[:, 0]
            H[active, : j + 1, j] += h
        norm = np.linalg.norm(w, axis=1)
        H[active, j + 1, j] = norm
        Q[active, j + 1] = w / np.where(norm > 0, norm, 1.0)[:, None]
        if j + 1 < check and np.all(norm > 0):
            continue
        value, y, done, worst = _ritz(H[active], j + 1)
        check = min(_next_check(last[active], j + 1, worst), m)  # the Krylov space ends at m
        last[active] = np.column_stack([np.full(active.size, j + 1.0), worst])
        done &= np.isfinite(value)
        if np.any(done):
            fin = active[done]
            theta[fin] = value[done]
            x = np.einsum("cjm,cj->cm", Q[fin, : j + 1], y[done])
            Rx = np.einsum("cjm,cj->cm", products[fin, : j + 1], y[done])  # R x, from the computed R q_j
            residual = np.linalg.norm(Rx - value[done, None] * x, axis=1)
            certified[fin] = residual <= RESIDUAL_TOL * np.abs(value[done]) * np.linalg.norm(x, axis=1)
            active = active[~done]
            if active.size <= SHRINK_RATIO * held.size:  # copy the factors of the rest only when it pays
                keep = np.searchsorted(held, active)
                segs, held = [seg.take(keep) for seg in segs], active
        if not active.size:
            break
    return theta, certified


def candidate_bytes(system: SwitchedSystem) -> int:
    """Bytes per candidate held by :func:`log_rho_single_node_krylov` (for the plan's chunks).

    Parameters
    ----------
    system : SwitchedSystem
    """
    m, rank = system.num_nodes * system.state_dim, TYPICAL_NODES * system.state_dim
    return 8 * (system.num_topologies * 2 * rank * m + (2 * MAX_STEPS + 4) * m)


def log_rho_single_node_krylov(system: SwitchedSystem, w: np.ndarray, taus: np.ndarray) -> np.ndarray:
    r"""Compute ln ρ(R) of single-node candidates by Arnoldi on the period map; NaN where declined.

    See the module notes for the method, the certificate and what is declined. Candidates
    whose gains give the same 2-norm bound of q are one batch (its q: the largest any of
    them needs), so a gain grid costs one batch per gain, not the largest gain's q for all.

    Parameters
    ----------
    system : SwitchedSystem
        Any n; the full Nn x Nn problem (no commuting split).
    w : numpy.ndarray, shape (C, N)
        W diagonals with at most one nonzero a row.
    taus : numpy.ndarray, shape (p,)
        Segment durations :math:`\tau_k = f_k T`.

    Returns
    -------
    numpy.ndarray, shape (C,)
        ln ρ(R), NaN for the candidates to compute by the exact dense kernels.
    """
    C, N = w.shape
    n = system.state_dim
    nonzero = np.count_nonzero(w, axis=1)
    if np.any(nonzero > 1):
        raise ValueError("log_rho_single_node_krylov takes single-node candidates (one nonzero per row of w)")
    nodes = np.where(nonzero == 1, np.argmax(w != 0, axis=1), 0)
    gains = w[np.arange(C), nodes]
    out = np.full(C, np.nan)
    raw = np.zeros(C)  # sum_k ||tau_k D_k||_1 (unshifted)
    shifted = np.zeros((C, len(taus)))  # ||X_k||_1 with the trace shift
    two = np.zeros((C, len(taus)))  # the 2-norm bound ||X0||_2 + tau |w| ||Λ||_2 (depends on the gain only)
    lam_two = float(np.linalg.norm(system.coupling, 2))
    exponents = []  # (X0, tau mu, ||X0||_2) of every segment
    for k, tau in enumerate(taus):
        X0, log_shift = _shifted_exponent(system, k, float(tau))
        two0 = _two_norm(X0)
        exponents.append((X0, log_shift, two0))
        lam_tau = tau * gains[:, None, None] * system.coupling[None]
        shifted[:, k] = _candidate_norms(X0, nodes, lam_tau, n)
        two[:, k] = two0 + tau * np.abs(gains) * lam_two
        raw += _candidate_norms(X0 + log_shift * np.eye(N * n), nodes, lam_tau, n)
    accepted = (shifted.sum(axis=1) <= MAX_TOTAL_NORM) & (raw > NEAR_IDENTITY_NORM)
    if not accepted.any():
        return out
    rows = np.flatnonzero(accepted)
    need = np.maximum(1, np.ceil(np.minimum(shifted[rows], two[rows]) / THETA)).astype(int)  # q each needs
    _, group = np.unique(np.ceil(two[rows] / THETA), axis=0, return_inverse=True)  # batches: by gain, coarsely
    for g in range(group.max() + 1):  # one batch per group, q = the largest its candidates need
        keep = rows[group.ravel() == g]
        plan = need[group.ravel() == g].max(axis=0)
        segments = [
            _segment_factors(X0, log_shift, two0, system.coupling, nodes[keep], tau * gains[keep], int(plan[k]))
            for k, ((X0, log_shift, two0), tau) in enumerate(zip(exponents, taus, strict=True))
        ]
        theta, good = _arnoldi(segments, N * n)
        with np.errstate(divide="ignore", invalid="ignore"):
            value = np.log(np.abs(theta)) + sum(seg.log_shift for seg in segments)
        good &= np.isfinite(value) & ~stiff(raw[keep], value)
        out[keep[good]] = value[good]
    return out
