"""Exact b of a pinning on large sparse graphs, without any dense N n x N n matrix.

The dense path (:mod:`pin_env.core.speed`) forms every :math:`e^{\\tau_k D_k}` and
their product: memory :math:`O((Nn)^2)`, time :math:`O((Nn)^3)` per candidate. For
large sparse graphs this module computes the same

.. math::

    b = \\ln \\rho(R) / T, \\qquad R = e^{\\tau_p D_p} \\cdots e^{\\tau_1 D_1},

from products :math:`R v` only: ARPACK (``scipy.sparse.linalg.eigs``, largest
modulus) on a ``LinearOperator`` that applies the period map segment by segment.
Each segment applies :math:`e^{\\tau_k G_k} v` for the sparse generator
:math:`G_k` with series whose parameters are computed once per segment:

* **symmetric segments** (undirected :math:`L_k` and :math:`\\Lambda = cI`, the
  paper's case): a Chebyshev expansion of :math:`e^{\\tau x}` on an interval that
  provably contains the spectrum of :math:`G_k = -c(rL_k + W)` (upper end from the
  Gershgorin bound, lower end from a Collatz–Wielandt bound on the signless
  Laplacian). Its degree grows like :math:`\\sqrt{\\tau \\lambda_{max}}`, which matters
  on graphs with hubs (Barabási–Albert);
* **other segments** (directed graphs, general :math:`\\Lambda`): a truncated Taylor
  series in s sub-steps with the trace shift, degree and s chosen from the exact
  norm :math:`\\|G - \\mu I\\|_1` so that the truncation error is at most
  :math:`2^{-53}\\|v\\|` per sub-step, and early termination when two consecutive
  terms are below that (Al-Mohy & Higham's scheme without the power-norm estimates).

When :math:`\\Lambda = cI` (or A and Λ commute, see :mod:`pin_env.core.speed`) the
operator is N x N (Proposition 1); otherwise :math:`G_k = I \\otimes A - (rL_k + W)
\\otimes \\Lambda` is a sparse Nn x Nn matrix. Every step carries a fixed scalar
scale (Gershgorin shift, then a calibration by two power-iteration periods), so
vectors neither over- nor underflow and :math:`b` stays finite where
:math:`\\rho(R)` is not a double.

Tolerance
---------
ARPACK stops when the Ritz residual is below ``tol`` (default :data:`SPARSE_TOL` =
1e-12) relative to the Ritz value; with the series' truncation below
:math:`2^{-53}` per step, :math:`\\ln \\rho(R)` is then accurate to about
``tol`` times the condition number of the dominant eigenvalue. The documented
tolerance of the sparse path is **1e-9 relative in b** (or 1e-9 / T absolute when
:math:`|bT| < 1`); the tests check it against the dense path on random directed and
undirected instances, where the observed difference is around 1e-12.

Dense or sparse
---------------
:func:`use_dense` decides ("auto"): the dense path when the matrices it would build
have size :math:`m \\le` :data:`DENSE_MAX_SIZE` (256; m = N when the problem reduces
to N x N, m = Nn otherwise), the sparse path above it, except for dense graphs
(more than max(5 % of N, 32) nonzeros per row, :data:`DENSE_ROW_FRACTION`), which stay
on the dense path up to :data:`DENSE_HARD_MAX` = 2048. The default was measured on this
machine with graphs of mean degree 4 (per candidate, Λ = I: N = 128 dense 8 ms / sparse 15 ms,
N = 256 dense 51 ms / sparse 16 ms; general Λ, N = 128: 60 ms / 36 ms).
``method="dense"`` / ``"sparse"`` in :func:`pin_env.core.speed.sync_speeds`,
:func:`pin_env.core.speed.sync_speed` and :func:`pin_env.core.ranking.rank_pinnings`
override it, as does ``dense_max``. On the sparse path no dense N n x N n matrix is
built (a :class:`SwitchedSystem` already holds dense N x N Laplacians; a
:class:`SparseSwitchedSystem` holds sparse ones and no dense N x N matrix is formed
either).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterable, Sequence

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import scipy.sparse.linalg
from scipy.linalg.blas import daxpy as _daxpy

from pin_env.core.parallel import map_tasks, resolve_n_jobs
from pin_env.core.speed import _taylor_thetas
from pin_env.core.system import (
    DWELL_SUM_TOL,
    ROW_SUM_RTOL,
    Pinning,
    SwitchedSystem,
    as_real_matrix,
    check_positive_real,
    short_repr,
)
from pin_env.errors import AssumptionWarning, PinEnvError, ValidationError

__all__ = [
    "DENSE_MAX_SIZE",
    "SPARSE_TOL",
    "SparseSwitchedSystem",
    "dense_size",
    "sparse_log_spectral_radius",
    "sparse_sync_speed",
    "sparse_sync_speeds",
    "use_dense",
]

#: "auto" uses the dense path up to this matrix size m (N if the problem reduces to N x N, else N n).
#: Measured here on graphs of mean degree 4: the sparse path is faster per candidate from m ~ 200.
DENSE_MAX_SIZE = 256
#: Above DENSE_MAX_SIZE, graphs with more nonzeros per row than this fraction of N stay dense ...
DENSE_ROW_FRACTION = 0.05
#: ... up to this size; above it "auto" is always the sparse path.
DENSE_HARD_MAX = 2048
#: ARPACK's relative residual tolerance for the dominant eigenvalue of the period map.
SPARSE_TOL = 1e-12
#: Truncation error of one series step, relative to the norm of its input vector.
_SERIES_TOL = 2.0**-53
#: Highest Taylor degree per sub-step.
_TAYLOR_MAX_DEGREE = 55
#: Periods of power iteration used to calibrate the step scales and the start vector.
_CALIBRATION_PERIODS = 1
#: A Chebyshev step shrinking the dominant mode by more than e^this gets a tighter interval.
_CHEBYSHEV_DECAY = 20.0
#: Period maps up to this size are formed explicitly (size products) instead of calling ARPACK.
_EXPLICIT_MAX = 16
#: ARPACK Krylov dimensions tried after the first (see _dominant) if it does not converge.
_NCV_TRIES = (10, 20, 40)


# --- the system ---------------------------------------------------------------------------------
def _as_sparse_laplacian(value: object, field: str) -> scipy.sparse.csr_array:
    if scipy.sparse.issparse(value):
        lap = scipy.sparse.csr_array(value, dtype=float)
    else:
        lap = scipy.sparse.csr_array(as_real_matrix(value, field))
    if lap.ndim != 2 or lap.shape[0] != lap.shape[1]:
        raise ValidationError(field, f"a {lap.shape[0]}x{lap.shape[1]} matrix", "a square matrix")
    lap.sum_duplicates()
    lap.eliminate_zeros()
    if not np.all(np.isfinite(lap.data)):
        raise ValidationError(field, "a matrix with NaN or infinite entries", "finite entries")
    coo = lap.tocoo()
    off = coo.row != coo.col
    if np.any(coo.data[off] > 0):
        k = int(np.flatnonzero(off & (coo.data > 0))[0])
        raise ValidationError(f"{field}[{coo.row[k]}][{coo.col[k]}]", float(coo.data[k]), "an off-diagonal entry ≤ 0")
    sums = np.asarray(lap.sum(axis=1)).ravel()
    scale = np.asarray(abs(lap).sum(axis=1)).ravel() + 1.0
    bad = np.abs(sums) > ROW_SUM_RTOL * scale
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValidationError(f"{field} row {i}", f"row sum {sums[i]!r}", "every row to sum to 0")
    return lap


def _sparse_laplacian_from_adjacency(adjacency: object, field: str) -> scipy.sparse.csr_array:
    if scipy.sparse.issparse(adjacency):
        adj = scipy.sparse.csr_array(adjacency, dtype=float)
    else:
        adj = scipy.sparse.csr_array(as_real_matrix(adjacency, field))
    if adj.shape[0] != adj.shape[1]:
        raise ValidationError(field, f"a {adj.shape[0]}x{adj.shape[1]} matrix", "a square matrix")
    adj.sum_duplicates()
    if not np.all(np.isfinite(adj.data)):
        raise ValidationError(field, "a matrix with NaN or infinite entries", "finite entries")
    if np.any(adj.data < 0):
        coo = adj.tocoo()
        k = int(np.flatnonzero(coo.data < 0)[0])
        raise ValidationError(f"{field}[{coo.row[k]}][{coo.col[k]}]", float(coo.data[k]), "a non-negative weight")
    diag = adj.diagonal()
    if np.any(diag != 0):
        i = int(np.flatnonzero(diag)[0])
        raise ValidationError(f"{field}[{i}][{i}]", float(diag[i]), "0 on the diagonal (self-loops are not allowed)")
    degree = np.asarray(adj.sum(axis=1)).ravel()
    return scipy.sparse.csr_array(scipy.sparse.diags_array(degree) - adj)


def _spanning_tree_sparse(adjacency: scipy.sparse.csr_array) -> bool:
    """Directed spanning tree of ``adjacency`` (``adj[i, j] > 0``: j → i): one source component."""
    flow = scipy.sparse.csr_array((adjacency > 0).T.astype(np.int8))  # flow[j, i]: edge j -> i
    count, labels = scipy.sparse.csgraph.connected_components(flow, directed=True, connection="strong")
    coo = flow.tocoo()
    cross = labels[coo.row] != labels[coo.col]
    has_in = np.zeros(count, dtype=bool)
    has_in[labels[coo.col[cross]]] = True
    return int(np.count_nonzero(~has_in)) == 1


class SparseSwitchedSystem:
    """A periodically switched multi-agent system with sparse Laplacians.

    The same model as :class:`pin_env.core.system.SwitchedSystem` (same conventions,
    same validation), stored as ``scipy.sparse`` CSR matrices so graphs of
    :math:`10^5` nodes fit in memory. Use it with :func:`sparse_sync_speed`,
    :func:`pin_env.core.speed.sync_speed`, :func:`pin_env.core.ranking.rank_pinnings`
    and :mod:`pin_env.core.screening`.

    Parameters
    ----------
    A : array_like, shape (n, n)
    coupling : array_like, shape (n, n)
        :math:`\\Lambda`.
    r : float
    laplacians : sequence of sparse or dense (N, N) matrices
        Rows sum to 0, off-diagonals ≤ 0.
    dwell : sequence of float, optional
        Fractions of the period, summing to 1 (default equal).
    name : str, optional
    check_assumption : bool
        Warn (:class:`AssumptionWarning`) if the average graph has no directed spanning tree.

    Examples
    --------
    >>> import scipy.sparse
    >>> adj = scipy.sparse.csr_array([[0.0, 1.0], [1.0, 0.0]])
    >>> sys = SparseSwitchedSystem.from_adjacency([adj], A=[[0.0]], coupling=[[1.0]])
    >>> sys.num_nodes, sys.num_topologies, sys.symmetric
    (2, 1, (True,))
    """

    def __init__(
        self,
        A: object,
        coupling: object,
        r: object,
        laplacians: Sequence[object],
        dwell: Sequence[float] | None = None,
        name: str | None = None,
        check_assumption: bool = True,
    ):
        A_arr = as_real_matrix(A, "A")
        n = A_arr.shape[0]
        if n < 1:
            raise ValidationError("A", "an empty matrix", "an n x n matrix with n ≥ 1")
        self._A = A_arr
        self._coupling = as_real_matrix(coupling, "coupling", shape=(n, n))
        self._r = check_positive_real(r, "r")
        try:
            laps_in = list(laplacians)
        except TypeError:
            raise ValidationError("laplacians", short_repr(laplacians), "a list of p N x N matrices") from None
        if not laps_in:
            raise ValidationError("laplacians", "an empty list", "at least one topology")
        laps = []
        for k, lap in enumerate(laps_in):
            csr = _as_sparse_laplacian(lap, f"laplacians[{k}]")
            if k and csr.shape != laps[0].shape:
                raise ValidationError(
                    f"laplacians[{k}]",
                    f"a {csr.shape[0]}x{csr.shape[1]} matrix",
                    f"the {laps[0].shape[0]}x{laps[0].shape[0]} shape of laplacians[0]",
                )
            laps.append(csr)
        N = laps[0].shape[0]
        if N < 2:
            raise ValidationError("laplacians", f"N = {N} nodes", "at least 2 nodes")
        p = len(laps)
        if dwell is None:
            dwell_arr = np.full(p, 1.0 / p)
        else:
            try:
                dwell_arr = np.array(dwell, dtype=float).reshape(-1)
            except (TypeError, ValueError, OverflowError):
                raise ValidationError("dwell", short_repr(dwell), f"a list of {p} positive reals") from None
            if dwell_arr.shape != (p,):
                raise ValidationError("dwell", f"{dwell_arr.size} values", f"{p} values, one per topology")
            if not np.all(np.isfinite(dwell_arr)) or np.any(dwell_arr <= 0):
                raise ValidationError("dwell", short_repr(list(dwell)), "positive finite fractions")
            if abs(dwell_arr.sum() - 1.0) > DWELL_SUM_TOL:
                raise ValidationError("dwell", f"sum {dwell_arr.sum()!r}", "fractions summing to 1")
        self._laplacians = tuple(laps)
        self._dwell = dwell_arr
        self._symmetric = tuple(bool(abs(lap - lap.T).max() == 0) if lap.nnz else True for lap in laps)
        self._sparse_cache = None
        self.name = name
        for arr in (self._A, self._coupling, self._dwell):
            arr.setflags(write=False)
        if check_assumption and not self.has_spanning_tree():
            warnings.warn(
                f"system {name or ''!s}: the average graph has no directed spanning tree "
                "(the paper's Assumption 1); no single pinned node can synchronize every agent",
                AssumptionWarning,
                stacklevel=2,
            )

    @classmethod
    def from_adjacency(
        cls,
        adjacency: Sequence[object],
        A: object,
        coupling: object,
        r: object = 1.0,
        dwell: Sequence[float] | None = None,
        name: str | None = None,
        check_assumption: bool = True,
    ) -> SparseSwitchedSystem:
        """Build from p sparse (or dense) adjacency matrices (``adjacency[k][i, j] > 0``: i listens to j)."""
        try:
            adj_list = list(adjacency)
        except TypeError:
            raise ValidationError("adjacency", short_repr(adjacency), "a list of p N x N matrices") from None
        if not adj_list:
            raise ValidationError("adjacency", "an empty list", "at least one topology")
        laps = [_sparse_laplacian_from_adjacency(a, f"adjacency[{k}]") for k, a in enumerate(adj_list)]
        return cls(A, coupling, r, laps, dwell=dwell, name=name, check_assumption=check_assumption)

    @classmethod
    def from_networkx(
        cls,
        graphs: Iterable[object],
        A: object,
        coupling: object,
        r: object = 1.0,
        dwell: Sequence[float] | None = None,
        weight: str | None = "weight",
        nodelist: Sequence[object] | None = None,
        name: str | None = None,
        check_assumption: bool = True,
    ) -> SparseSwitchedSystem:
        """Build from networkx graphs (same conventions as :meth:`SwitchedSystem.from_networkx`)."""
        import networkx as nx

        graphs = list(graphs)
        if not graphs:
            raise ValidationError("graphs", "an empty list", "at least one networkx graph")
        order = list(nodelist) if nodelist is not None else list(graphs[0].nodes)
        adjs = []
        for k, g in enumerate(graphs):
            if set(g.nodes) != set(order):
                raise ValidationError(f"graphs[{k}]", "a different node set", "the node set of graphs[0]")
            if nx.number_of_selfloops(g):
                raise ValidationError(f"graphs[{k}]", "a self-loop", "graphs without self-loops")
            mat = nx.to_scipy_sparse_array(g, nodelist=order, weight=weight, dtype=float, format="csr")
            adjs.append(mat.T)  # networkx: mat[u, v] for edge u -> v; ours: adj[v, u]
        return cls.from_adjacency(adjs, A, coupling, r, dwell=dwell, name=name, check_assumption=check_assumption)

    @classmethod
    def from_system(cls, system: SwitchedSystem) -> SparseSwitchedSystem:
        """The sparse form of a dense :class:`SwitchedSystem`."""
        return cls(
            system.A,
            system.coupling,
            system.r,
            [scipy.sparse.csr_array(L) for L in system.laplacians],
            dwell=system.dwell,
            name=system.name,
            check_assumption=False,
        )

    def to_dense(self) -> SwitchedSystem:
        """The same system as a dense :class:`SwitchedSystem` (N x N Laplacians)."""
        return SwitchedSystem(
            self._A,
            self._coupling,
            self._r,
            [L.toarray() for L in self._laplacians],
            dwell=self._dwell,
            name=self.name,
            check_assumption=False,
        )

    @property
    def A(self) -> np.ndarray:
        """Node dynamics :math:`A`, shape (n, n)."""
        return self._A

    @property
    def coupling(self) -> np.ndarray:
        """Inner coupling :math:`\\Lambda`, shape (n, n)."""
        return self._coupling

    @property
    def r(self) -> float:
        """Coupling strength r."""
        return self._r

    @property
    def laplacians(self) -> tuple[scipy.sparse.csr_array, ...]:
        """:math:`L_1, \\dots, L_p` as CSR matrices (do not modify)."""
        return self._laplacians

    @property
    def dwell(self) -> np.ndarray:
        """Dwell fractions :math:`f_k`, shape (p,)."""
        return self._dwell

    @property
    def symmetric(self) -> tuple[bool, ...]:
        """Whether each :math:`L_k` is symmetric (an undirected topology)."""
        return self._symmetric

    @property
    def num_nodes(self) -> int:
        """N."""
        return self._laplacians[0].shape[0]

    @property
    def state_dim(self) -> int:
        """n."""
        return self._A.shape[0]

    @property
    def num_topologies(self) -> int:
        """p."""
        return len(self._laplacians)

    @property
    def coupling_scalar(self) -> float | None:
        """c if :math:`\\Lambda = cI` exactly, else None."""
        c = self._coupling[0, 0]
        return float(c) if np.array_equal(self._coupling, c * np.eye(self.state_dim)) else None

    @property
    def average_laplacian(self) -> scipy.sparse.csr_array:
        """:math:`L_{av} = \\sum_k f_k L_k` (CSR)."""
        total = self._dwell[0] * self._laplacians[0]
        for f, L in zip(self._dwell[1:], self._laplacians[1:], strict=True):
            total = total + f * L
        return scipy.sparse.csr_array(total)

    def has_spanning_tree(self) -> bool:
        """Assumption 1 on :math:`L_{av}` (strongly connected components, no dense matrix)."""
        lap = self.average_laplacian
        adj = scipy.sparse.csr_array(-(lap - scipy.sparse.diags_array(lap.diagonal())))
        adj.eliminate_zeros()
        return _spanning_tree_sparse(adj)

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return (
            f"SparseSwitchedSystem({label}N={self.num_nodes}, n={self.state_dim}, p={self.num_topologies}, r={self._r})"
        )


AnySystem = SwitchedSystem | SparseSwitchedSystem


class _SparseData:
    """Per-system data of the sparse path, computed once: CSR Laplacians, symmetry flags, and
    λmax bounds of r L_k for symmetric L_k. (Relabelling by reverse Cuthill–McKee was tried:
    no measurable gain in the products here.)"""

    def __init__(self, system: AnySystem):
        if isinstance(system, SparseSwitchedSystem):
            laps, symmetric = system.laplacians, system.symmetric
        else:
            laps = tuple(scipy.sparse.csr_array(L) for L in system.laplacians)
            symmetric = tuple(bool(np.array_equal(L, L.T)) for L in system.laplacians)
        self.laplacians = laps
        self.symmetric = symmetric
        self.lmax = tuple(
            _symmetric_lmax_bound(system.r * lap) if sym else math.nan for lap, sym in zip(laps, symmetric, strict=True)
        )


def _sparse_data(system: AnySystem) -> _SparseData:
    if isinstance(system, SparseSwitchedSystem):
        if system._sparse_cache is None:
            system._sparse_cache = _SparseData(system)
        return system._sparse_cache
    return _SparseData(system)


def dense_size(system: AnySystem) -> int:
    """Size m of the matrices the dense path would build: N if the problem reduces to N x N, else N n."""
    from pin_env.core.speed import _commuting_split

    if _commuting_split(system.A, system.coupling) is not None:
        return system.num_nodes
    return system.num_nodes * system.state_dim


def _mean_row_nonzeros(system: AnySystem) -> float:
    """Largest mean number of nonzeros per row of the L_k (diagonal included)."""
    if isinstance(system, SparseSwitchedSystem):
        return max(lap.nnz for lap in system.laplacians) / system.num_nodes
    return float(max(np.count_nonzero(L) for L in system.laplacians)) / system.num_nodes


def use_dense(system: AnySystem, method: str = "auto", dense_max: int | None = None) -> bool:
    """Whether ``method`` ("auto", "dense" or "sparse") means the dense path for ``system``.

    "auto": with m = :func:`dense_size`, the dense path iff m <= ``dense_max`` (default
    :data:`DENSE_MAX_SIZE` = 256), or the graphs are dense (some L_k has more than
    max(:data:`DENSE_ROW_FRACTION` N, 32) nonzeros per row on average, where the sparse
    products cost about as much as dense ones) and m <= :data:`DENSE_HARD_MAX`. Above
    :data:`DENSE_HARD_MAX` it is always the sparse path.
    """
    if method not in ("auto", "dense", "sparse"):
        raise ValidationError("method", short_repr(method), '"auto", "dense" or "sparse"')
    if method != "auto":
        return method == "dense"
    limit = DENSE_MAX_SIZE if dense_max is None else dense_max
    if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 0:
        raise ValidationError("dense_max", short_repr(dense_max), "an integer matrix size ≥ 0")
    m = dense_size(system)
    if m <= limit:
        return True
    if m > max(limit, DENSE_HARD_MAX):
        return False
    return _mean_row_nonzeros(system) > max(DENSE_ROW_FRACTION * system.num_nodes, 32.0)


# --- series for e^{tau G} v ---------------------------------------------------------------------
_THETAS = _taylor_thetas(_SERIES_TOL, _TAYLOR_MAX_DEGREE)


def _one_norm(G: scipy.sparse.csr_array) -> float:
    """max column sum of |G| (no index sorting: works on the unsorted output of a product)."""
    if not G.nnz:
        return 0.0
    return float(np.bincount(G.indices, weights=np.abs(G.data), minlength=G.shape[1]).max())


class _TaylorStep:
    """:math:`e^{h(G - \\mu)} v` by a degree-l Taylor polynomial, repeated s times (s sub-steps)."""

    def __init__(self, G: scipy.sparse.csr_array, tau: float):
        m = G.shape[0]
        mu = complex(G.diagonal().sum() / m) if np.iscomplexobj(G.data) else float(G.diagonal().sum() / m)
        shifted = scipy.sparse.csr_array(G - mu * scipy.sparse.eye_array(m, format="csr"))
        # Al-Mohy & Higham's alpha_p(G) would be smaller, but on graph Laplacians ||G^2||^(1/2)
        # is within ~10 % of ||G||_1 (measured) and not worth a sparse product per segment
        alpha = _one_norm(shifted)
        beta = tau * alpha
        if beta == 0:
            degree, substeps = 0, 1
        else:
            best = None
            for degree in range(1, _TAYLOR_MAX_DEGREE + 1):
                substeps = max(1, math.ceil(beta / _THETAS[degree]))
                cost = degree * substeps
                if best is None or cost < best[0]:
                    best = (cost, degree, substeps)
            _, degree, substeps = best
        self.degree, self.substeps = degree, substeps
        self.h = tau / substeps
        self.matrix = scipy.sparse.csr_array(self.h * shifted)  # h (G - mu)
        hi = _gershgorin_upper(G)
        # sub-step j returns e^{h(G - mu)} v * e^{s_j}; e^{tau G} = e^{tau mu} prod_j e^{h(G - mu)}.
        # s_j = h(Re mu - hi) <= 0 makes each sub-step non-expanding in the infinity norm
        self.base_log = tau * float(np.real(mu))
        self.step_log_scales = np.full(substeps, self.h * (float(np.real(mu)) - hi))
        self.initial_log_scales = self.step_log_scales.copy()
        self.matvecs_per_apply = degree * substeps

    def sub_steps(self) -> int:
        return self.substeps

    def apply_sub(self, v: np.ndarray, j: int) -> np.ndarray:
        x = v.copy()
        term = v
        previous = np.inf
        x_norm = np.linalg.norm(v)
        for k in range(1, self.degree + 1):
            term = self.matrix @ term
            term *= 1.0 / k
            x += term
            size = np.linalg.norm(term)
            if size + previous <= _SERIES_TOL * x_norm:
                x_norm = np.linalg.norm(x)  # confirm with the current sum
                if size + previous <= _SERIES_TOL * x_norm:
                    break
            previous = size
        x *= math.exp(self.step_log_scales[j])
        return x


class _ChebyshevStep:
    """:math:`e^{\\tau (G - hi)} v` for symmetric G with spectrum in [lo, hi], by Chebyshev's series."""

    def __init__(self, G: scipy.sparse.csr_array, tau: float, lo: float, hi: float):
        m = G.shape[0]
        center, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        z = tau * half
        if half > 0:
            k_max = int(z + 40.0 * math.sqrt(z) + 60)
            import scipy.special  # on first use: it is slow to import (benchmarks/bench_import.py)

            coef = scipy.special.ive(np.arange(k_max + 1), z)
            coef[1:] *= 2.0
            tail = np.cumsum(coef[::-1])[::-1]  # tail[k] = sum_{j >= k} coef[j]
            beyond = np.flatnonzero(tail <= _SERIES_TOL)  # |T_k| <= 1 on the interval
            degree = int(beyond[0]) if beyond.size else k_max
            self.coef = coef[:degree]
            # 2 Y with Y = (G - center) / half, whose spectrum lies in [-1, 1]
            self.matrix = scipy.sparse.csr_array((G - center * scipy.sparse.eye_array(m, format="csr")) * (2.0 / half))
        else:
            self.coef = np.array([1.0])
            self.matrix = None
        self.degree = self.coef.size - 1
        self.base_log = tau * hi  # e^{tau G} = e^{tau hi} e^{tau (G - hi)}
        self.step_log_scales = np.zeros(1)
        self.matvecs_per_apply = self.degree
        self.tau = tau
        self.source = None  # (M, lam, lower, upper) of G = -lam M, for tightening

    def sub_steps(self) -> int:
        return 1

    def apply_sub(self, v: np.ndarray, j: int) -> np.ndarray:
        c = self.coef
        x = c[0] * v
        if c.size > 1:
            t_prev, t_cur = v, self.matrix @ v
            t_cur *= 0.5  # T_1 = Y v
            x += c[1] * t_cur
            axpy = _daxpy if x.dtype == np.float64 and x.flags.c_contiguous else None
            for k in range(2, c.size):
                t_next = self.matrix @ t_cur  # T_k = 2 Y T_{k-1} - T_{k-2}
                t_next -= t_prev
                if axpy is not None:
                    axpy(t_next, x, a=c[k])  # x += c_k T_k in place (one pass)
                else:
                    x += c[k] * t_next
                t_prev, t_cur = t_cur, t_next
        x *= math.exp(self.step_log_scales[j])
        return x


def _gershgorin_upper(G: scipy.sparse.csr_array) -> float:
    """Upper bound of Re eig(G): max_i Re G_ii + sum_{j != i} |G_ij| (the infinity-norm log norm)."""
    diag = G.diagonal()
    rows = np.repeat(np.arange(G.shape[0]), np.diff(G.indptr))
    radius = np.bincount(rows, weights=np.abs(G.data), minlength=G.shape[0]) - np.abs(diag)
    return float((diag.real + radius).max())


def _symmetric_lmin_bound(M: scipy.sparse.csr_array) -> float:
    """A lower bound of λmin(M) for symmetric M: the smallest Lanczos Ritz value minus its residual.

    (The Ritz value is ≥ λmin and within its residual of an eigenvalue; taken as a bound of
    λmin, which holds when Lanczos found the smallest one. Exact for m <= 64.)
    """
    m = M.shape[0]
    if m <= 64:
        return float(np.linalg.eigvalsh(M.toarray())[0]) - 1e-12 * max(1.0, abs(M).max())
    try:
        values, vectors = scipy.sparse.linalg.eigsh(
            M, k=1, which="SA", tol=1e-10, ncv=min(m - 1, 40), maxiter=2000, v0=np.ones(m)
        )
    except scipy.sparse.linalg.ArpackNoConvergence:
        return -np.inf
    x = vectors[:, 0]
    residual = float(np.linalg.norm(M @ x - values[0] * x))
    return float(values[0]) - residual - 1e-12 * float(abs(M).max())


def _symmetric_lmax_bound(L: scipy.sparse.csr_array) -> float:
    """A rigorous, nearly tight upper bound of λmax(L) for a symmetric Laplacian L (weights ≥ 0).

    λmax(L) ≤ ρ(|L|) (|L| = D + Adj dominates L entrywise in modulus) ≤ max_i (|L| x)_i / x_i
    for every x > 0 (Collatz–Wielandt), with x an approximate Perron vector of |L| from a few
    Lanczos steps; never above Gershgorin's bound 2 max_i d_i.
    """
    absolute = abs(L)
    gersh = float(np.asarray(absolute.sum(axis=1)).ravel().max()) if L.nnz else 0.0
    m = L.shape[0]
    if m < 3 or gersh == 0:
        return gersh
    try:
        _, vec = scipy.sparse.linalg.eigsh(
            absolute, k=1, which="LA", v0=np.ones(m), tol=1e-4, ncv=min(m - 1, 20), maxiter=300
        )
        x = np.abs(vec[:, 0])
        x = np.maximum(x, 1e-12 * x.max())
        bound = float(((absolute @ x) / x).max())
    except (scipy.sparse.linalg.ArpackNoConvergence, scipy.sparse.linalg.ArpackError):
        bound = gersh
    return min(gersh, bound)


class _PeriodMap:
    """The scaled period map v -> e^{tau_p G_p} ... e^{tau_1 G_1} v (one problem of the split)."""

    def __init__(self, system: AnySystem, w: np.ndarray, period: float, lam: complex | None):
        data = _sparse_data(system)
        N, n = system.num_nodes, system.state_dim
        W = scipy.sparse.diags_array(w)
        self.steps = []
        for f, lap, sym, lmax in zip(system.dwell, data.laplacians, data.symmetric, data.lmax, strict=True):
            tau = float(f * period)
            M = scipy.sparse.csr_array(system.r * lap + W)
            if lam is None:
                G = scipy.sparse.csr_array(
                    scipy.sparse.kron(scipy.sparse.eye_array(N), system.A) - scipy.sparse.kron(M, system.coupling)
                )
                self.steps.append(_TaylorStep(G, tau))
            elif sym and not isinstance(lam, complex):
                # spectrum of M = rL + W in [min w, λmax(rL) + max w] (Gershgorin, Weyl)
                mlo, mhi = float(w.min()), lmax + float(w.max())
                lo, hi = sorted((-lam * mlo, -lam * mhi))
                step = _ChebyshevStep(scipy.sparse.csr_array(-lam * M), tau, lo, hi)
                step.source = (M, lam, mlo, mhi)
                self.steps.append(step)
            else:
                self.steps.append(_TaylorStep(scipy.sparse.csr_array(-lam * M), tau))
        self.size = N if lam is not None else N * n
        self.dtype = complex if isinstance(lam, complex) else float
        self.matvecs = 0
        self.symmetric = all(isinstance(step, _ChebyshevStep) for step in self.steps)
        # Λ = cI, c > 0: Q >= e^{-c T max w} Q(0) entrywise, so the scaled map's Perron root is
        # >= e^{-c T (max w - min w)}; and λmin(rL_k + W) <= mean w (Rayleigh quotient of 1), so no
        # Chebyshev step decays by more than e^{c tau_k (mean w - min w)}. Within these bounds the
        # scales built in are safe and calibrating is not needed.
        spread, lift = float(w.max() - w.min()), float(w.mean() - w.min())
        self.needs_calibration = not (
            lam is not None
            and not isinstance(lam, complex)
            and lam > 0
            and lam * period * spread <= 300.0
            and lam * float(max(system.dwell)) * period * lift <= _CHEBYSHEV_DECAY
        )

    @property
    def log_scale(self) -> float:
        """ln ρ(R) = this + ln ρ(scaled map) (phases of complex shifts do not change moduli)."""
        return float(sum(step.base_log - step.step_log_scales.sum() for step in self.steps))

    def apply(self, v: np.ndarray) -> np.ndarray:
        x = np.asarray(v).reshape(-1)
        if x.dtype != self.dtype and self.dtype is complex:
            x = x.astype(complex)
        for step in self.steps:
            for j in range(step.sub_steps()):
                x = step.apply_sub(x, j)
            self.matvecs += step.matvecs_per_apply
        return x

    def calibrate(self, v: np.ndarray, periods: int) -> np.ndarray:
        """Power iteration renormalised after every sub-step, folding each growth into its scale.

        Afterwards every sub-step of the (fixed, linear) scaled map returns vectors of size
        about 1 along the dominant mode, so nothing under- or overflows; returns the iterate
        (a good ARPACK start vector). A Chebyshev step whose output is more than
        e^:data:`_CHEBYSHEV_DECAY` smaller than its input covers the whole segment with an
        interval whose top is far above the slowest mode: its rounding errors would swamp
        that mode, so the interval is tightened (:func:`_symmetric_lmin_bound`) first.
        """
        x0 = v / np.abs(v).max()
        for attempt in range(2):
            x = x0
            tighten = []
            for period in range(periods):
                for step in self.steps:
                    for j in range(step.sub_steps()):
                        y = step.apply_sub(x, j)
                        size = float(np.abs(y).max())
                        if (
                            attempt == 0
                            and period == 0
                            and isinstance(step, _ChebyshevStep)
                            and step.source is not None
                            and not size > math.exp(-_CHEBYSHEV_DECAY)
                        ):
                            tighten.append(step)  # skip it for now: rebuilt below, then recalibrated
                            size, y = 1.0, x
                        if not (size > 0 and np.isfinite(size)):
                            raise PinEnvError(
                                "the sparse period map lost all precision (zero or non-finite); "
                                "the inputs are too extreme for double precision"
                            )
                        step.step_log_scales[j] -= math.log(size)
                        x = y / size
                    self.matvecs += step.matvecs_per_apply
            if not tighten:
                return x
            for step in tighten:
                M, lam, mlo, mhi = step.source
                mlo = max(mlo, _symmetric_lmin_bound(M))
                lo, hi = sorted((-lam * mlo, -lam * mhi))
                new = _ChebyshevStep(scipy.sparse.csr_array(-lam * M), step.tau, lo, hi)
                step.__dict__.update(new.__dict__)
            self._reset_scales()
        return x

    def _reset_scales(self) -> None:
        """Back to the scales the steps were built with (before calibration)."""
        for step in self.steps:
            if isinstance(step, _TaylorStep):
                step.step_log_scales[:] = step.initial_log_scales
            else:
                step.step_log_scales[:] = 0.0


def _dominant(op: _PeriodMap, v0: np.ndarray, tol: float) -> complex:
    """Eigenvalue of largest modulus of the scaled period map (ARPACK, growing Krylov spaces).

    The first Krylov dimension is the one that needed the fewest period maps in measurements
    (N = 3e4..1e5, one pinned node): 3 when every segment is symmetric, 4 otherwise.
    """
    if op.size <= _EXPLICIT_MAX:  # tiny maps: the matrix itself from op.size products
        explicit = np.stack([op.apply(e) for e in np.eye(op.size, dtype=op.dtype)], axis=1)
        values = np.linalg.eigvals(explicit)
        return complex(values[int(np.argmax(np.abs(values)))])
    linop = scipy.sparse.linalg.LinearOperator((op.size, op.size), matvec=op.apply, dtype=op.dtype)
    last_error: Exception | None = None
    for ncv in ((3,) if op.symmetric else (4,)) + _NCV_TRIES:
        ncv = min(ncv, op.size)
        try:
            values = scipy.sparse.linalg.eigs(
                linop, k=1, which="LM", v0=v0, ncv=ncv, tol=tol, maxiter=max(300, 20 * ncv), return_eigenvectors=False
            )
            return complex(values[0])
        except scipy.sparse.linalg.ArpackNoConvergence as exc:
            last_error = exc
    raise PinEnvError(
        f"ARPACK did not converge on the period map ({last_error}); try a larger tol or the dense path (method='dense')"
    )


# --- public functions ---------------------------------------------------------------------------
def _start_vector(size: int, n: int | None, dtype: type) -> np.ndarray:
    """Ones (the unpinned Perron vector of the reduced map) or ones ⊗ xi, with a small deterministic spread."""
    rng = np.random.default_rng(7)
    if n is None:
        v = np.ones(size)
    else:
        v = np.kron(np.ones(size // n), rng.uniform(0.5, 1.5, n))
    v = v + 1e-3 * rng.standard_normal(size)
    return v.astype(dtype)


def _check_tol(tol: object) -> float:
    value = check_positive_real(tol, "tol")
    if value >= 1e-2:
        raise ValidationError("tol", value, "a relative tolerance in (0, 0.01)")
    return value


def _log_rho_one(system: AnySystem, w: np.ndarray, period: float, tol: float) -> float:
    """ln ρ(R) of one W diagonal ``w`` (N,) by the sparse path."""
    from pin_env.core.speed import _commuting_split

    groups = _commuting_split(system.A, system.coupling)
    problems = [(None, 0.0)] if groups is None else [(lam, period * alpha) for lam, alpha in groups]
    best = -np.inf
    for lam, offset in problems:
        op = _PeriodMap(system, w, period, lam)
        v = _start_vector(op.size, None if lam is not None else system.state_dim, op.dtype)
        if op.needs_calibration:
            v = op.calibrate(v, _CALIBRATION_PERIODS)
        theta = _dominant(op, v, tol)
        if not (abs(theta) > 0 and np.isfinite(abs(theta))):
            raise PinEnvError("the spectral radius of the period map could not be resolved in double precision")
        best = max(best, op.log_scale + math.log(abs(theta)) + offset)
    return float(best)


def _log_rho_rows(system: AnySystem, w: np.ndarray, period: float, tol: float) -> np.ndarray:
    """ln ρ(R) for each row of ``w`` (C, N), serially, with one BLAS thread (the vector
    operations here are too small for a second thread, which only adds latency)."""
    from pin_env.core.speed import _blas_one_thread

    with _blas_one_thread():
        return np.array([_log_rho_one(system, row, period, tol) for row in w])


def _check_exponent_range_sparse(system: AnySystem, w: np.ndarray, period: float) -> None:
    """The dense path's range check (:data:`pin_env.core.speed.MAX_EXPONENT_ENTRY`) on sparse data."""
    from pin_env.core.speed import MAX_EXPONENT_ENTRY

    laps = _sparse_data(system).laplacians
    lap = np.array([np.abs(L.data).max() if L.nnz else 0.0 for L in laps])
    gen = np.abs(system.A).max() + np.abs(system.coupling).max() * (system.r * lap + (w.max() if w.size else 0.0))
    biggest = float(np.max(system.dwell * period * gen))
    if not biggest <= MAX_EXPONENT_ENTRY:
        raise PinEnvError(
            f"the exponents f_k T D_k have entries up to {biggest:.3g}; pin_env computes b only "
            f"while they stay below {MAX_EXPONENT_ENTRY:.0e} (double precision): reduce T, r, "
            "the gains or A"
        )


def _sparse_log_rho_batch(
    system: AnySystem, w: np.ndarray, period: float, tol: float = SPARSE_TOL, n_jobs: int | None = None
) -> np.ndarray:
    """ln ρ(R) for each row of ``w`` (C, N); over worker processes when that pays.

    ``n_jobs=None``: the first candidate is timed and the rest run in parallel if they
    would take more than :func:`pin_env.core.parallel.resolve_n_jobs` allows serially.
    """
    C = w.shape[0]
    if C == 0:
        return np.empty(0)
    _check_exponent_range_sparse(system, w, period)
    jobs = resolve_n_jobs(n_jobs, 0.0, C) if n_jobs is not None else None
    if jobs == 1 or C == 1:
        return _log_rho_rows(system, w, period, tol)
    start = time.perf_counter()
    first = _log_rho_rows(system, w[:1], period, tol)
    if jobs is None:
        jobs = resolve_n_jobs(None, (time.perf_counter() - start) * (C - 1), C - 1)
    if jobs == 1:
        return np.concatenate([first, _log_rho_rows(system, w[1:], period, tol)])
    pieces = np.array_split(np.arange(1, C), min(C - 1, 4 * jobs))
    results = map_tasks(_log_rho_rows, [(system, w[rows], period, tol) for rows in pieces], jobs)
    return np.concatenate([first, *results])


def sparse_log_spectral_radius(
    system: AnySystem, pinning: Pinning | None, period: object, tol: float = SPARSE_TOL
) -> float:
    """:math:`\\ln \\rho(R)` by the sparse path (ARPACK on the period map), finite.

    Parameters
    ----------
    system : SparseSwitchedSystem or SwitchedSystem
    pinning : Pinning or None
    period : float
        T > 0.
    tol : float
        ARPACK's relative residual tolerance (see the module notes for what it means for b).

    Examples
    --------
    >>> import networkx as nx
    >>> g = nx.cycle_graph(40)
    >>> sys = SparseSwitchedSystem.from_networkx([g, nx.path_graph(40)], A=[[0.0]], coupling=[[1.0]])
    >>> round(sparse_log_spectral_radius(sys, Pinning.single(0, 5.0), 2.0), 6)
    -0.011189
    """
    from pin_env.core.speed import _gain_matrix, check_period

    T = check_period(period)
    w = _gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return float(_sparse_log_rho_batch(system, w, T, _check_tol(tol), n_jobs=1)[0])


def sparse_sync_speed(system: AnySystem, pinning: Pinning | None, period: object, tol: float = SPARSE_TOL) -> float:
    """Synchronization speed :math:`b = \\ln\\rho(R)/T` by the sparse path."""
    from pin_env.core.speed import check_period

    T = check_period(period)
    return sparse_log_spectral_radius(system, pinning, T, tol) / T


def sparse_sync_speeds(
    system: AnySystem, pinnings: object, period: object, tol: float = SPARSE_TOL, n_jobs: int | None = None
) -> np.ndarray:
    """b for many pinnings (a Pinning, a list, or W diagonals (C, N)) by the sparse path.

    Candidates run over worker processes when the first one shows the rest would take
    longer than :data:`pin_env.core.parallel.PARALLEL_MIN_SECONDS` (``n_jobs`` as in
    :func:`pin_env.core.speed.sync_speeds`).
    """
    from pin_env.core.speed import _gain_matrix, check_period

    T = check_period(period)
    w = _gain_matrix(system, pinnings)
    return _sparse_log_rho_batch(system, w, T, _check_tol(tol), n_jobs=n_jobs) / T
