r"""The model: a periodically switched multi-agent system and a pinning.

A :class:`SwitchedSystem` holds the data of the paper's error dynamics

.. math::

    \dot e = \bigl(I_N \otimes A - (r L(t) + W) \otimes \Lambda\bigr)\, e,

where :math:`L(t)` cycles through the Laplacians :math:`L_1, \dots, L_p`, topology
:math:`k` holding for the fraction :math:`f_k` of every period :math:`T`. A
:class:`Pinning` holds :math:`W`: which nodes are pinned and with what gains.

Conventions (used everywhere in pin_env):

* nodes are numbered from 0 (the paper numbers them from 1);
* ``adjacency[k][i, j] > 0`` means node *i* listens to node *j* (information flows
  j → i), and :math:`L_k = \operatorname{diag}(\text{row sums}) - \text{Adj}_k`, so
  every row of :math:`L_k` sums to 0 and its off-diagonal entries are ≤ 0;
* within a period the topologies hold in list order.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse.csgraph

from pin_env.checks import check_positive_real, short_repr
from pin_env.errors import AssumptionWarning, ValidationError

if TYPE_CHECKING:
    import networkx as nx

__all__ = [
    "Pinning",
    "SwitchedSystem",
    "SystemData",
    "has_spanning_tree",
    "union_reach",
    "check_dwell",
    "check_dynamics",
    "check_number_leaves",
    "check_topologies",
    "warn_no_spanning_tree",
    "laplacian_from_adjacency",
]

#: Relative tolerance for "every row of a Laplacian sums to zero".
ROW_SUM_RTOL = 1e-9
#: Tolerance for "the dwell fractions sum to one".
DWELL_SUM_TOL = 1e-9


#: Deepest nesting of lists accepted where numbers are expected (a stack of matrices is 3).
_MAX_NESTING = 3


def check_number_leaves(value: object, field: str, max_depth: int = _MAX_NESTING) -> None:
    """Raise :class:`ValidationError` unless every leaf of ``value`` is a real number.

    ``value`` is a number, a numeric numpy array or (nested up to ``max_depth``) lists and
    tuples of them. Booleans, strings (also numeric ones like ``"1.0"``), dicts and None are
    refused, which ``numpy.array(value, dtype=float)`` would silently convert or misread.

    Parameters
    ----------
    value : object
        The value to check.
    field : str
        The field named in error messages.
    max_depth : int
        Deepest nesting of lists accepted.
    """
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, np.ndarray):
            if item.dtype.kind not in "iuf":
                raise ValidationError(field, f"an array of dtype {item.dtype}", "real numbers")
        elif isinstance(item, (list, tuple)):
            if depth >= max_depth:
                raise ValidationError(field, f"lists nested deeper than {max_depth}", "numbers or lists of numbers")
            stack.extend((x, depth + 1) for x in item)
        elif isinstance(item, (bool, np.bool_)) or not isinstance(item, (int, float, np.integer, np.floating)):
            raise ValidationError(field, short_repr(item), "real numbers (not booleans, strings or objects)")


def as_real_matrix(value: object, field: str, shape: tuple[int, int] | None = None, square: bool = True) -> np.ndarray:
    """Convert ``value`` to a finite 2-D float array or raise :class:`ValidationError`.

    Parameters
    ----------
    value : array_like
        The matrix.
    field : str
        Field name used in the error message.
    shape : tuple of int, optional
        Required shape.
    square : bool
        Require a square matrix.

    Returns
    -------
    numpy.ndarray
        A new float64 array.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise ValidationError(field, short_repr(value), "a real matrix (nested lists of finite numbers)") from None
    check_number_leaves(value, field, 2)
    if arr.ndim != 2:
        raise ValidationError(field, f"an array of shape {arr.shape}", "a 2-D matrix")
    if square and arr.shape[0] != arr.shape[1]:
        raise ValidationError(field, f"a {arr.shape[0]}x{arr.shape[1]} matrix", "a square matrix")
    if shape is not None and arr.shape != tuple(shape):
        raise ValidationError(field, f"a {arr.shape[0]}x{arr.shape[1]} matrix", f"a {shape[0]}x{shape[1]} matrix")
    if not np.all(np.isfinite(arr)):
        raise ValidationError(field, "a matrix with NaN or infinite entries", "finite entries")
    return arr


def laplacian_from_adjacency(adjacency: object, field: str = "adjacency") -> np.ndarray:
    r"""Laplacian :math:`L = \operatorname{diag}(\text{Adj}\,\mathbf 1) - \text{Adj}`.

    Parameters
    ----------
    adjacency : array_like, shape (N, N)
        Non-negative weights; ``adjacency[i, j] > 0`` means node *i* listens to node *j*.
        The diagonal must be 0.
    field : str
        Field name used in error messages.

    Returns
    -------
    numpy.ndarray, shape (N, N)
        The Laplacian; rows sum to zero, off-diagonal entries ≤ 0.

    Examples
    --------
    >>> laplacian_from_adjacency([[0, 1], [0, 0]])
    array([[ 1., -1.],
           [ 0.,  0.]])
    """
    adj = as_real_matrix(adjacency, field)
    if np.any(adj < 0):
        i, j = np.argwhere(adj < 0)[0]
        raise ValidationError(f"{field}[{i}][{j}]", adj[i, j], "a non-negative weight")
    if np.any(np.diag(adj) != 0):
        i = int(np.flatnonzero(np.diag(adj))[0])
        raise ValidationError(f"{field}[{i}][{i}]", adj[i, i], "0 on the diagonal (self-loops are not allowed)")
    return np.diag(adj.sum(axis=1)) - adj


def _check_laplacian(lap: np.ndarray, field: str) -> None:
    off = lap - np.diag(np.diag(lap))
    if np.any(off > 0):
        i, j = np.argwhere(off > 0)[0]
        raise ValidationError(f"{field}[{i}][{j}]", lap[i, j], "an off-diagonal entry ≤ 0")
    sums = lap.sum(axis=1)
    scale = np.abs(lap).sum(axis=1) + 1.0
    bad = np.abs(sums) > ROW_SUM_RTOL * scale
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValidationError(f"{field} row {i}", f"row sum {sums[i]!r}", "every row to sum to 0")


def _laplacian_stack_ok(laps: np.ndarray) -> bool:
    """Whether every (N, N) float matrix of ``laps`` (p, N, N) passes as_real_matrix's and _check_laplacian's tests."""
    p, N, _ = laps.shape
    if not np.isfinite(laps).all():
        return False
    positive = laps > 0
    positive.reshape(p, N * N)[:, :: N + 1] = False  # the diagonal may be anything
    if positive.any():
        return False
    sums = laps.sum(axis=2)  # the same reductions as _check_laplacian's, matrix by matrix
    scale = np.abs(laps).sum(axis=2) + 1.0
    return not (np.abs(sums) > ROW_SUM_RTOL * scale).any()


#: has_spanning_tree uses a dense transitive closure up to this many nodes (faster there), strong components above.
_CLOSURE_MAX_NODES = 64


def has_spanning_tree(adjacency: object) -> bool:
    """Whether a weighted digraph contains a directed spanning tree.

    ``adjacency[i, j] > 0`` is an edge along which information flows j → i. A directed
    spanning tree exists iff some node reaches every other node, i.e. the condensation
    has exactly one source component (the paper's Assumption 1, applied to
    :math:`L_{av}`).

    Parameters
    ----------
    adjacency : array_like, shape (N, N)
        Adjacency weights; ``adjacency[i, j] > 0`` means i listens to j.

    Examples
    --------
    >>> has_spanning_tree([[0, 0], [1, 0]])
    True
    >>> has_spanning_tree([[0, 0], [0, 0]])
    False
    """
    edges = np.asarray(adjacency, dtype=float) > 0  # edges[i, j]: j -> i
    N = edges.shape[0]
    if N <= _CLOSURE_MAX_NODES:  # small: transitive closure by squaring, reach[i, j]: j reaches i
        reach = _path_counts((edges | np.eye(N, dtype=bool)).astype(float))
        return bool((reach > 0).all(axis=0).any())
    count, labels = scipy.sparse.csgraph.connected_components(
        scipy.sparse.csr_array(edges.T), directed=True, connection="strong"
    )
    i, j = np.nonzero(edges)
    reached = np.zeros(count, dtype=bool)  # components with an edge from another one
    reached[labels[i][labels[i] != labels[j]]] = True
    return int(count - reached.sum()) == 1


def union_reach(laplacians: np.ndarray) -> np.ndarray:
    r"""Where each node hears each other node along a path of the union graph of stacked topologies.

    Parameters
    ----------
    laplacians : numpy.ndarray, shape (..., p, N, N)
        Laplacians :math:`L_1, \dots, L_p` (of one system, or of a stack of systems).

    Returns
    -------
    numpy.ndarray of float, shape (..., N, N)
        > 0 exactly where node i hears node j (i = j included): path counts of
        :math:`\bigcup_k L_k \ne 0`, clipped to 1 above 64 nodes.

    Examples
    --------
    >>> L = np.array([[[1.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])   # 0 listens to 1; 2 alone
    >>> (union_reach(L) > 0).astype(int).tolist()
    [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    """
    N = laplacians.shape[-1]
    return _path_counts((np.logical_or.reduce(laplacians != 0, axis=-3) | np.eye(N, dtype=bool)).astype(float))


def _path_counts(reach: np.ndarray) -> np.ndarray:
    """Square the (..., N, N) one-step reach (identity included) until it holds every path: > 0 exactly there."""
    N = reach.shape[-1]
    for _ in range(max(1, math.ceil(math.log2(max(N, 2))))):  # path counts: > 0 exactly where a path is ...
        reach = reach @ reach if N <= _CLOSURE_MAX_NODES else np.minimum(reach @ reach, 1.0)  # ... <= N^(2N) < 2^768
    return reach


@dataclass(frozen=True)
class Pinning:
    r"""Pinned nodes and their gains: :math:`W = \operatorname{diag}(w)`.

    Parameters
    ----------
    nodes : tuple of int
        0-based node indices; a node listed twice has its gains added.
    gains : tuple of float
        One gain ≥ 0 per entry of ``nodes``.

    Examples
    --------
    >>> Pinning.single(1, 5.0).gain_vector(3)
    array([0., 5., 0.])
    """

    nodes: tuple[int, ...]
    gains: tuple[float, ...]

    def __post_init__(self) -> None:
        nodes = tuple(self.nodes)
        gains = tuple(self.gains)
        if len(nodes) != len(gains):
            raise ValidationError(
                "pinning.gains", f"{len(gains)} gains for {len(nodes)} nodes", "one gain per pinned node"
            )
        clean_nodes = []
        for node in nodes:
            if isinstance(node, bool) or not isinstance(node, (int, np.integer)) or node < 0:
                raise ValidationError("pinning.nodes", short_repr(node), "a node index, an integer ≥ 0")
            clean_nodes.append(int(node))
        clean_gains = tuple(check_positive_real(g, "pinning.gains", allow_zero=True) for g in gains)
        object.__setattr__(self, "nodes", tuple(clean_nodes))
        object.__setattr__(self, "gains", clean_gains)

    @classmethod
    def single(cls, node: int, gain: float) -> Pinning:
        """Pin one node with one gain."""
        return cls((node,), (gain,))

    @classmethod
    def none(cls) -> Pinning:
        """Return the unpinned system (W = 0)."""
        return cls((), ())

    def gain_vector(self, num_nodes: int) -> np.ndarray:
        """Return the diagonal of :math:`W`, shape ``(num_nodes,)``.

        Parameters
        ----------
        num_nodes : int
            N, the number of nodes.
        """
        w = np.zeros(num_nodes)
        for node, gain in zip(self.nodes, self.gains):
            if node >= num_nodes:
                raise ValidationError("pinning.nodes", node, f"a node index in [0, {num_nodes - 1}]")
            w[node] += gain
        return w

    def to_dict(self) -> dict:
        """``{"nodes": [...], "gains": [...]}`` with plain Python types."""
        return {"nodes": list(self.nodes), "gains": list(self.gains)}


def check_dynamics(A: object, coupling: object, r: object) -> tuple[np.ndarray, np.ndarray, float]:
    """Check the agent dynamics A (n x n, n ≥ 1), the inner coupling Λ (n x n) and r > 0.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Agent dynamics.
    coupling : array_like, shape (n, n)
        Inner coupling Λ.
    r : float
        Coupling strength.

    Returns
    -------
    (A, coupling, r) : (numpy.ndarray, numpy.ndarray, float)
    """
    A_arr = as_real_matrix(A, "A")
    n = A_arr.shape[0]
    if n < 1:
        raise ValidationError("A", "an empty matrix", "an n x n matrix with n ≥ 1")
    return A_arr, as_real_matrix(coupling, "coupling", shape=(n, n)), check_positive_real(r, "r")


def check_topologies(laplacians: object, convert) -> list:
    """Check a non-empty list of p Laplacians of one shape N x N, N ≥ 2, each by ``convert``.

    Parameters
    ----------
    laplacians : sequence
        The Laplacians (or what ``convert`` turns into them).
    convert : callable
        ``convert(value, field)`` returns one checked matrix (dense or sparse) with a ``shape``.

    Returns
    -------
    list
        The converted matrices.
    """
    if isinstance(laplacians, np.ndarray) and laplacians.ndim == 2:
        raise ValidationError("laplacians", "a single matrix", "a list of p N x N matrices")
    try:
        laps_in = list(laplacians)  # type: ignore[arg-type]
    except TypeError:
        raise ValidationError("laplacians", short_repr(laplacians), "a list of p N x N matrices") from None
    if not laps_in:
        raise ValidationError("laplacians", "an empty list", "at least one topology")
    laps: list = []
    for k, lap in enumerate(laps_in):
        arr = convert(lap, f"laplacians[{k}]")
        if k and arr.shape != laps[0].shape:
            raise ValidationError(
                f"laplacians[{k}]",
                f"a {arr.shape[0]}x{arr.shape[1]} matrix",
                f"the {laps[0].shape[0]}x{laps[0].shape[0]} shape of laplacians[0]",
            )
        laps.append(arr)
    N = laps[0].shape[0]
    if N < 2:
        raise ValidationError("laplacians", f"N = {N} nodes", "at least 2 nodes")
    return laps


def check_dwell(dwell: object, p: int) -> np.ndarray:
    r"""Check the dwell fractions :math:`f_1, \dots, f_p` (None: equal), positive and summing to 1.

    Parameters
    ----------
    dwell : sequence of float or None
        The fractions of the period each topology holds.
    p : int
        The number of topologies.

    Returns
    -------
    numpy.ndarray, shape (p,)
    """
    if dwell is None:
        return np.full(p, 1.0 / p)
    try:
        dwell_arr = np.array(dwell, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise ValidationError("dwell", short_repr(dwell), f"a list of {p} positive reals") from None
    if dwell_arr.ndim != 1:
        raise ValidationError("dwell", short_repr(dwell), f"a flat list of {p} positive reals")
    check_number_leaves(dwell, "dwell", 1)
    if dwell_arr.shape != (p,):
        raise ValidationError("dwell", f"{dwell_arr.size} values", f"{p} values, one per topology")
    if not np.all(np.isfinite(dwell_arr)) or np.any(dwell_arr <= 0) or np.any(dwell_arr > 1):
        raise ValidationError("dwell", short_repr(dwell), "positive finite fractions (each ≤ 1)")
    if abs(dwell_arr.sum() - 1.0) > DWELL_SUM_TOL:
        raise ValidationError("dwell", f"{short_repr(dwell)} (sum {dwell_arr.sum()!r})", "fractions summing to 1")
    return dwell_arr


def warn_no_spanning_tree(name: str | None) -> None:
    """Warn (:class:`~pin_env.errors.AssumptionWarning`) that the average graph has no directed spanning tree.

    Parameters
    ----------
    name : str or None
        The system's name, for the message.
    """
    warnings.warn(
        f"system{' ' + str(name) if name else ''}: the average graph has no directed spanning tree "
        "(the paper's Assumption 1); no single pinned node can synchronize every agent",
        AssumptionWarning,
        stacklevel=3,
    )


class SystemData:
    r"""What every switched system holds: A, Λ, r, the dwell fractions and the p Laplacians.

    The base of :class:`SwitchedSystem` (dense Laplacians) and
    :class:`pin_env.core.sparse.SparseSwitchedSystem` (CSR Laplacians); its properties are
    read-only views of the checked data.

    Parameters
    ----------
    A, coupling, r, laplacians, dwell, name, check_assumption
        The fields, as :class:`SwitchedSystem` documents them (the sparse system takes CSR
        Laplacians); each is checked, with a ValidationError naming it.
    """

    _A: np.ndarray
    _coupling: np.ndarray
    _r: float
    _dwell: np.ndarray
    _laplacians: Sequence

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
        self._A, self._coupling, self._r = check_dynamics(A, coupling, r)
        laps = self._checked_topologies(laplacians)
        self._dwell = check_dwell(dwell, len(laps))
        self.name = name
        self._store(laps)
        for arr in (self._A, self._coupling, self._dwell):
            arr.setflags(write=False)
        if check_assumption and not self.has_spanning_tree():
            warn_no_spanning_tree(name)

    def _checked_topologies(self, laplacians: object) -> Sequence:
        return check_topologies(laplacians, self._checked_laplacian)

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
    ) -> SystemData:
        """Build from p adjacency matrices (``adjacency[k][i][j] > 0``: i listens to j).

        The sparse system takes sparse (or dense) matrices; see the class for the other arguments.
        """
        if isinstance(adjacency, np.ndarray) and adjacency.ndim == 2:
            raise ValidationError("adjacency", "a single matrix", "a list of p N x N matrices")
        try:
            adj_list = list(adjacency)
        except TypeError:
            raise ValidationError("adjacency", short_repr(adjacency), "a list of p N x N matrices") from None
        if not adj_list:
            raise ValidationError("adjacency", "an empty list", "at least one topology")
        laps = [cls._laplacian_of(a, f"adjacency[{k}]") for k, a in enumerate(adj_list)]
        for k, lap in enumerate(laps[1:], start=1):
            if lap.shape != laps[0].shape:
                raise ValidationError(
                    f"adjacency[{k}]",
                    f"a {lap.shape[0]}x{lap.shape[1]} matrix",
                    f"the {laps[0].shape[0]}x{laps[0].shape[0]} shape of adjacency[0]",
                )
        return cls(A, coupling, r, laps, dwell=dwell, name=name, check_assumption=check_assumption)

    @classmethod
    def from_networkx(
        cls,
        graphs: Iterable[nx.Graph],
        A: object,
        coupling: object,
        r: object = 1.0,
        dwell: Sequence[float] | None = None,
        weight: str | None = "weight",
        nodelist: Sequence[object] | None = None,
        name: str | None = None,
        check_assumption: bool = True,
    ) -> SystemData:
        """Build from networkx graphs, one per topology.

        A ``DiGraph`` edge ``(u, v)`` means information flows u → v (v listens to u);
        an undirected edge goes both ways. Edge weights come from the attribute
        ``weight`` (1 where missing; ``weight=None`` ignores weights). Nodes are
        ordered as ``nodelist`` (default: the first graph's node order); every
        graph must have the same node set.
        """
        graphs = list(graphs)
        if not graphs:
            raise ValidationError("graphs", "an empty list", "at least one networkx graph")
        import networkx as nx  # on first use (see has_spanning_tree)

        order = list(nodelist) if nodelist is not None else list(graphs[0].nodes)
        adjs = []
        for k, g in enumerate(graphs):
            if set(g.nodes) != set(order):
                raise ValidationError(
                    f"graphs[{k}]", f"nodes {sorted(map(str, g.nodes))}", f"the node set {sorted(map(str, order))}"
                )
            if any(u == v for u, v in g.edges()):
                raise ValidationError(f"graphs[{k}]", "a self-loop", "graphs without self-loops")
            mat = cls._graph_matrix(nx, g, order, weight)
            adjs.append(mat.T)  # networkx: mat[u, v] for edge u -> v; ours: adj[v, u]
        return cls.from_adjacency(adjs, A, coupling, r, dwell=dwell, name=name, check_assumption=check_assumption)

    @property
    def A(self) -> np.ndarray:
        """Node dynamics :math:`A`, shape (n, n) (read-only)."""
        return self._A

    @property
    def coupling(self) -> np.ndarray:
        r"""Inner coupling :math:`\Lambda`, shape (n, n) (read-only)."""
        return self._coupling

    @property
    def r(self) -> float:
        """Coupling strength :math:`r`."""
        return self._r

    @property
    def dwell(self) -> np.ndarray:
        """Dwell fractions :math:`f_k`, shape (p,) (read-only)."""
        return self._dwell

    @property
    def num_nodes(self) -> int:
        """Return N, the number of agents."""
        return self._laplacians[0].shape[0]

    @property
    def state_dim(self) -> int:
        """Return n, the dimension of each agent's state."""
        return self._A.shape[0]

    @property
    def num_topologies(self) -> int:
        """Return p, the number of topologies in a period."""
        return len(self._laplacians)

    @cached_property
    def coupling_scalar(self) -> float | None:
        r"""Return c if :math:`\Lambda = c I` exactly (Proposition 1's case is c = 1), else None (once per object)."""
        c = self._coupling[0, 0]
        if np.array_equal(self._coupling, c * np.eye(self.state_dim)):
            return float(c)
        return None

    @cached_property
    def spectral_abscissa(self) -> float:
        r""":math:`\max_i \operatorname{Re} \lambda_i(A)`, computed once per object (A is read-only)."""
        A = self._A
        return float(np.linalg.eigvals(A).real.max()) if A.shape[0] > 1 else float(A[0, 0])


class SwitchedSystem(SystemData):
    r"""A periodically switched multi-agent system (the paper's eq. (2) without W).

    Parameters
    ----------
    A : array_like, shape (n, n)
        Node dynamics :math:`A`.
    coupling : array_like, shape (n, n)
        Inner coupling matrix :math:`\Lambda`.
    r : float
        Coupling strength :math:`r > 0`.
    laplacians : sequence of array_like, each (N, N)
        :math:`L_1, \dots, L_p` in switching order: rows sum to 0, off-diagonals ≤ 0.
    dwell : sequence of float, optional
        Fractions :math:`f_k > 0` of the period, summing to 1. Default: equal.
    name : str, optional
        A label.
    check_assumption : bool
        Warn (:class:`~pin_env.errors.AssumptionWarning`) when the average graph has no directed
        spanning tree (the paper's Assumption 1).

    Raises
    ------
    ValidationError
        On any malformed field; the message names it.

    Warns
    -----
    AssumptionWarning
        If the average graph has no directed spanning tree (Assumption 1);
        pass ``check_assumption=False`` to skip the check.

    Examples
    --------
    >>> sys = SwitchedSystem.from_adjacency([[[0, 1], [1, 0]]], A=[[0.0]], coupling=[[1.0]], r=1.0)
    >>> sys.num_nodes, sys.state_dim, sys.num_topologies
    (2, 1, 1)
    """

    def _checked_laplacian(self, lap: object, field: str) -> np.ndarray:
        arr = as_real_matrix(lap, field)
        _check_laplacian(arr, field)
        return arr

    def _checked_topologies(self, laplacians: object) -> Sequence:
        # a (p, N, N) real array that passes every check at once (the generators' form) skips the
        # per-topology loop; anything else, and every failure, goes through it for the message
        if isinstance(laplacians, np.ndarray) and laplacians.ndim == 3 and laplacians.dtype.kind in "iuf":
            stack = laplacians.astype(float)  # a new array, as as_real_matrix's
            p, N, M = stack.shape
            if p and N == M and N >= 2 and _laplacian_stack_ok(stack):
                return stack
        return super()._checked_topologies(laplacians)

    def _store(self, laps: Sequence) -> None:
        self._laplacians = laps if isinstance(laps, np.ndarray) else np.stack(laps)
        self._laplacians.setflags(write=False)

    # --- constructors -------------------------------------------------------------
    _laplacian_of = staticmethod(laplacian_from_adjacency)

    @staticmethod
    def _graph_matrix(nx, graph: object, order: list, weight: str | None) -> np.ndarray:
        return nx.to_numpy_array(graph, nodelist=order, weight=weight, dtype=float)

    # --- data -----------------------------------------------------------------------
    @property
    def laplacians(self) -> np.ndarray:
        r""":math:`L_1, \dots, L_p`, shape (p, N, N) (read-only)."""
        return self._laplacians

    @cached_property
    def largest_entries(self) -> tuple[float, float, np.ndarray]:
        r"""(max |A_ij|, max |Λ_ij|, max_ij |(L_k)_ij| for each k, shape (p,)), computed once per object.

        The bounds of :func:`pin_env.core.generators.check_exponent_range`; the arrays are read-only, so they
        never go stale.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            lap = np.abs(self._laplacians).max(axis=(1, 2))
            lap.setflags(write=False)
            return float(np.abs(self._A).max()), float(np.abs(self._coupling).max()), lap

    @cached_property
    def union_reach(self) -> np.ndarray:
        """:func:`union_reach` of the Laplacians, shape (N, N) (read-only), computed once per object."""
        reach = union_reach(self._laplacians)
        reach.setflags(write=False)
        return reach

    @property
    def adjacency(self) -> np.ndarray:
        """Adjacency matrices, shape (p, N, N): the negated off-diagonal of each :math:`L_k`."""
        adj = -self._laplacians.copy()
        idx = np.arange(self.num_nodes)
        adj[:, idx, idx] = 0.0
        return adj + 0.0  # turn -0.0 into 0.0

    @property
    def average_laplacian(self) -> np.ndarray:
        r""":math:`L_{av} = \sum_k f_k L_k`, shape (N, N)."""
        return np.tensordot(self._dwell, self._laplacians, axes=1)

    def has_spanning_tree(self) -> bool:
        """Assumption 1: the average graph :math:`L_{av}` contains a directed spanning tree."""
        return has_spanning_tree(-self.average_laplacian)

    def relabeled(self, perm: Sequence[int]) -> SwitchedSystem:
        """Return the same system with node ``perm[i]`` renamed to ``i``.

        Node ``i`` of the result is node ``perm[i]`` of ``self``.

        Parameters
        ----------
        perm : sequence of int
            A permutation of the nodes.
        """
        perm = np.asarray(perm)
        if sorted(perm.tolist()) != list(range(self.num_nodes)):
            raise ValidationError("perm", short_repr(perm.tolist()), f"a permutation of 0..{self.num_nodes - 1}")
        laps = self._laplacians[:, perm][:, :, perm]
        return SwitchedSystem(
            self._A, self._coupling, self._r, laps, self._dwell, name=self.name, check_assumption=False
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SwitchedSystem):
            return NotImplemented
        return (
            np.array_equal(self._A, other._A)
            and np.array_equal(self._coupling, other._coupling)
            and self._r == other._r
            and np.array_equal(self._laplacians, other._laplacians)
            and np.array_equal(self._dwell, other._dwell)
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"SwitchedSystem({label}N={self.num_nodes}, n={self.state_dim}, p={self.num_topologies}, r={self._r})"
