"""Screening: the best single driver node of a large graph without ranking every node exactly.

An exhaustive ranking costs one exact evaluation of b per node (N of them). Screening
scores every node with one cheap computation, then evaluates b exactly only for the
``top`` best-scored nodes, and returns the best of those.

Scores (higher = more promising)
--------------------------------
**Directed graphs** (some :math:`L_k` not symmetric): the first-order sensitivity of the
switched system's Perron root to the gain at the *unpinned* system. For
:math:`\\Lambda = cI`, :math:`Q(w) = \\prod_k e^{-c\\tau_k(rL_k + W)}` has
:math:`Q(0)\\mathbf 1 = \\mathbf 1`, :math:`\\rho(Q(0)) = 1`; with the left Perron vector
:math:`u^T Q(0) = u^T`, :math:`u^T\\mathbf 1 = 1`, and
:math:`\\tilde u_k^T = u^T F_p \\cdots F_{k+1}`,

.. math::

    \\frac{\\partial \\rho}{\\partial w_i}\\Big|_{W=0}
    = -c \\sum_k \\tau_k \\Bigl[\\varphi_1(-c\\tau_k r L_k^T)\\, \\tilde u_k\\Bigr]_i,
    \\qquad \\varphi_1(X) = \\int_0^1 e^{sX} ds,

computed exactly with sparse products (``phi_1`` by the exponential of an augmented
matrix); the score is :math:`-\\partial\\rho/\\partial w_i \\ge 0`. Its cost is about
that of two exact candidates. A and Λ are ignored when Λ is not cI (then the score is
a heuristic on the Laplacians alone).

**Undirected graphs** (every :math:`L_k` symmetric): there :math:`u = \\mathbf 1/N` and
the first-order score is :math:`cT/N` for every node, no information. The score is
:math:`-\\operatorname{diag}(L_{av}^+)_i` (nodes central in the resistance distance of
the average graph first), estimated by Hutchinson's method (``probes`` Rademacher
vectors, block conjugate gradients with a Jacobi preconditioner), then recomputed
exactly (one CG solve each) for the ``max(4 * top, 40)`` best-estimated nodes; the
other nodes keep the estimate.

What it guarantees, and what not
--------------------------------
* The returned speed is the exact b (dense path, or the sparse path within its
  documented tolerance) of the returned node, and that node is the best of the
  ``top`` evaluated candidates (ties to the lowest index).
* It does **not** guarantee the global optimum: a node outside the top ``top`` scores
  is never evaluated. The scores are first-order (directed) or average-system
  (undirected) information, exact at small gains, not at the gain asked. The benchmark
  (``benchmarks/bench_sparse.py --screen``) reports how often it matched the exhaustive
  best on graphs of N <= 2000; raise ``top`` for more safety (``top = N`` is exhaustive).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import scipy.sparse.linalg

from pin_env.checks import check_positive_real, short_repr
from pin_env.core.ranking import argmin_lowest_index
from pin_env.core.sparse import (
    AnySystem,
    SparseSwitchedSystem,  # noqa: F401 (used by the doctests)
    _sparse_data,
    _TaylorStep,
)
from pin_env.core.speed import _blas_one_thread, _log_rho_auto, check_period
from pin_env.core.system import Pinning
from pin_env.errors import PinEnvError, ValidationError

__all__ = ["Screening", "screen_pinnings", "screen_scores"]

#: Relative residual of the conjugate-gradient solves of the undirected score.
CG_RTOL = 1e-8


@dataclass(frozen=True)
class Screening:
    """Result of :func:`screen_pinnings`.

    Attributes
    ----------
    period, gain : float
    kind : str
        "sensitivity" (directed) or "resistance" (undirected).
    scores : ndarray, shape (N,)
        Screening score of every node (higher = more promising).
    candidates : ndarray of int, shape (K,)
        Nodes evaluated exactly, best score first.
    speeds : ndarray, shape (K,)
        Their exact b.
    screen_seconds, exact_seconds : float
        Wall time of the two phases.
    """

    period: float
    gain: float
    kind: str
    scores: np.ndarray
    candidates: np.ndarray
    speeds: np.ndarray
    screen_seconds: float
    exact_seconds: float

    @property
    def best(self) -> Pinning:
        """The evaluated node with the smallest b (ties to the lowest node index)."""
        return Pinning.single(int(self.candidates[self._best_position]), self.gain)

    @property
    def best_speed(self) -> float:
        """b of :attr:`best`."""
        return float(self.speeds[self._best_position])

    @property
    def _best_position(self) -> int:
        order = np.argsort(self.candidates, kind="stable")
        return int(order[argmin_lowest_index(self.speeds[order])])


def _exact(step: _TaylorStep, v: np.ndarray) -> np.ndarray:
    """e^{tau G} v exactly (undoing the step's fixed scales)."""
    for j in range(step.sub_steps()):
        v = step.apply_sub(v, j)
    return v * math.exp(step.base_log - step.step_log_scales.sum())


def _left_perron(steps_t: list[_TaylorStep], N: int) -> np.ndarray:
    """Left Perron vector u >= 0 of Q(0), u^T 1 = 1, from ARPACK on Q(0)^T = F_1^T ... F_p^T."""

    def apply(v: np.ndarray) -> np.ndarray:
        x = np.asarray(v, dtype=float).reshape(-1)
        for step in reversed(steps_t):
            x = _exact(step, x)
        return x

    if N <= 64:
        QT = np.stack([apply(e) for e in np.eye(N)], axis=1)
        values, vectors = np.linalg.eig(QT)
        u = np.real(vectors[:, int(np.argmax(np.abs(values)))])
        u = u if u.sum() >= 0 else -u
        u = np.maximum(u, 0.0)
        return u / u.sum()
    op = scipy.sparse.linalg.LinearOperator((N, N), matvec=apply, dtype=float)
    v0 = np.ones(N)
    for _ in range(3):  # a few power steps: a positive, well-aligned start
        v0 = apply(v0)
        v0 /= np.abs(v0).max()
    try:
        _, vec = scipy.sparse.linalg.eigs(op, k=1, which="LM", v0=v0, ncv=min(N - 1, 12), tol=1e-10, maxiter=500)
        u = np.real(vec[:, 0])
    except scipy.sparse.linalg.ArpackNoConvergence:
        u = v0
        for _ in range(200):
            u = apply(u)
            u /= np.abs(u).sum()
    u = u if u.sum() >= 0 else -u
    u = np.maximum(u, 0.0)
    total = u.sum()
    if not total > 0:
        raise PinEnvError("screening: the left Perron vector of the unpinned system vanished")
    return u / total


def _directed_scores(system: AnySystem, period: float) -> np.ndarray:
    """-dρ/dw_i at W = 0 for every node (see the module notes)."""
    data = _sparse_data(system)
    c = system.coupling_scalar if system.coupling_scalar is not None else 1.0
    if c <= 0:
        raise ValidationError("coupling", f"c = {c}", "Λ = cI with c > 0 for the directed screen")
    N = system.num_nodes
    taus = [float(f * period) for f in system.dwell]
    steps_t = [
        _TaylorStep(scipy.sparse.csr_array(-c * system.r * lap.T), tau)
        for lap, tau in zip(data.laplacians, taus, strict=True)
    ]
    u = _left_perron(steps_t, N)
    sens = np.zeros(N)
    u_k = u
    last = np.zeros(N + 1)
    last[N] = 1.0
    for k in range(len(steps_t) - 1, -1, -1):
        X = scipy.sparse.csr_array(-c * taus[k] * system.r * data.laplacians[k].T)
        aug = scipy.sparse.csr_array(
            scipy.sparse.block_array(
                [[X, scipy.sparse.csr_array(u_k[:, None])], [None, scipy.sparse.csr_array((1, 1))]]
            )
        )
        phi = _exact(_TaylorStep(aug, 1.0), last)[:N]  # phi_1(X) u_k
        sens += -c * taus[k] * phi
        u_k = _exact(steps_t[k], u_k)
    return -sens


def _block_cg(L: scipy.sparse.csr_array, B: np.ndarray, labels: np.ndarray, rtol: float) -> np.ndarray:
    """Solve L X = B column by column (vectorised CG, Jacobi preconditioner) for a symmetric Laplacian.

    Right-hand sides are projected to mean zero on every connected component (the range of L)
    and so are the solutions: X = L^+ B.
    """
    counts = np.bincount(labels)

    def project(Y: np.ndarray) -> np.ndarray:
        means = np.stack([np.bincount(labels, weights=Y[:, j]) / counts for j in range(Y.shape[1])], axis=1)
        return Y - means[labels]

    B = project(B)
    diag = L.diagonal()
    inv_diag = np.where(diag > 0, 1.0 / np.where(diag > 0, diag, 1.0), 1.0)
    X = np.zeros_like(B)
    R = B.copy()
    Z = inv_diag[:, None] * R
    P = Z.copy()
    rz = np.einsum("ij,ij->j", R, Z)
    target = rtol * np.linalg.norm(B, axis=0)
    for _ in range(10 * L.shape[0] + 100):
        if np.all(np.linalg.norm(R, axis=0) <= target):
            break
        AP = L @ P
        pAp = np.einsum("ij,ij->j", P, AP)
        alpha = np.divide(rz, pAp, out=np.zeros_like(rz), where=pAp > 0)
        X += alpha * P
        R -= alpha * AP
        Z = inv_diag[:, None] * R
        rz_new = np.einsum("ij,ij->j", R, Z)
        beta = np.divide(rz_new, rz, out=np.zeros_like(rz), where=rz > 0)
        P = Z + beta * P
        rz = rz_new
    return project(X)


def _undirected_scores(system: AnySystem, probes: int, refine: int, seed: int) -> np.ndarray:
    """-diag(L_av^+): Hutchinson estimate, refined exactly for the ``refine`` best nodes."""
    data = _sparse_data(system)
    L = data.laplacians[0] * system.dwell[0]
    for f, lap in zip(system.dwell[1:], data.laplacians[1:], strict=True):
        L = L + f * lap
    L = scipy.sparse.csr_array(L)
    N = L.shape[0]
    _, labels = scipy.sparse.csgraph.connected_components(abs(L), directed=False)
    rng = np.random.default_rng(seed)
    Z = rng.choice([-1.0, 1.0], size=(N, probes))
    X = _block_cg(L, Z, labels, CG_RTOL)
    estimate = (Z * X).sum(axis=1) / probes
    refine = min(refine, N)
    chosen = np.argsort(estimate, kind="stable")[:refine]
    E = np.zeros((N, refine))
    E[chosen, np.arange(refine)] = 1.0
    exact = _block_cg(L, E, labels, CG_RTOL)[chosen, np.arange(refine)]
    diag = estimate.copy()
    diag[chosen] = exact
    return -diag


def screen_scores(
    system: AnySystem, period: object, probes: int = 64, refine: int = 40, seed: int = 0
) -> tuple[np.ndarray, str]:
    """Screening scores of every node (higher = more promising) and their kind.

    Parameters
    ----------
    system : SwitchedSystem or SparseSwitchedSystem
    period : float
        T > 0.
    probes : int
        Hutchinson probe vectors (undirected graphs).
    refine : int
        Nodes whose diag(L_av^+) is recomputed exactly (undirected graphs).
    seed : int
        Seed of the probe vectors.

    Returns
    -------
    (scores, kind) : (ndarray of shape (N,), str)
        ``kind`` is "sensitivity" (directed) or "resistance" (undirected).

    Examples
    --------
    >>> import networkx as nx
    >>> g = nx.star_graph(5)                      # node 0 is the hub
    >>> sys = SparseSwitchedSystem.from_networkx([g], A=[[0.0]], coupling=[[1.0]])
    >>> scores, kind = screen_scores(sys, 1.0)
    >>> kind, int(np.argmax(scores))
    ('resistance', 0)
    """
    T = check_period(period)
    for value, field in ((probes, "probes"), (refine, "refine")):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValidationError(field, short_repr(value), "an integer ≥ 1")
    data = _sparse_data(system)
    with _blas_one_thread():
        if all(data.symmetric):
            return _undirected_scores(system, int(probes), int(refine), int(seed)), "resistance"
        return _directed_scores(system, T), "sensitivity"


def screen_pinnings(
    system: AnySystem,
    period: object,
    gain: float = 5.0,
    top: int = 10,
    probes: int = 64,
    seed: int = 0,
    n_jobs: int | None = None,
    method: str = "auto",
    dense_max: int | None = None,
) -> Screening:
    """Best single driver node by screening, then exact b of the ``top`` best-scored nodes.

    Parameters
    ----------
    system : SwitchedSystem or SparseSwitchedSystem
    period : float
        T > 0.
    gain : float
        The gain w of the pinning.
    top : int
        Number of nodes evaluated exactly (``top >= N`` is the exhaustive ranking).
    probes, seed
        As in :func:`screen_scores`.
    n_jobs, method, dense_max
        As in :func:`pin_env.core.ranking.rank_pinnings` (for the exact evaluations).

    Returns
    -------
    Screening
        ``.best`` / ``.best_speed``: the best evaluated node and its exact b. See the
        module notes for what this guarantees (the best of the evaluated candidates) and
        what not (the global optimum).

    Examples
    --------
    >>> import networkx as nx
    >>> g = nx.star_graph(5)
    >>> sys = SparseSwitchedSystem.from_networkx([g], A=[[0.0]], coupling=[[1.0]])
    >>> res = screen_pinnings(sys, 1.0, gain=5.0, top=2)
    >>> res.best
    Pinning(nodes=(0,), gains=(5.0,))
    """
    T = check_period(period)
    w_val = check_positive_real(gain, "gain")
    if isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < 1:
        raise ValidationError("top", short_repr(top), "an integer ≥ 1")
    N = system.num_nodes
    start = time.perf_counter()
    scores, kind = screen_scores(system, T, probes=probes, refine=max(4 * int(top), 40), seed=seed)
    screen_seconds = time.perf_counter() - start
    order = np.argsort(-scores, kind="stable")
    candidates = order[: min(int(top), N)]
    w = np.zeros((candidates.size, N))
    w[np.arange(candidates.size), candidates] = w_val
    start = time.perf_counter()
    speeds = _log_rho_auto(system, w, T, n_jobs=n_jobs, method=method, dense_max=dense_max) / T
    exact_seconds = time.perf_counter() - start
    return Screening(
        period=T,
        gain=w_val,
        kind=kind,
        scores=scores,
        candidates=candidates.astype(int),
        speeds=speeds,
        screen_seconds=screen_seconds,
        exact_seconds=exact_seconds,
    )
