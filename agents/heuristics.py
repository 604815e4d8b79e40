r"""Classical driver-node heuristics, computed on the averaged graph.

Each rule sees only the graph :math:`L_{av} = \sum_k f_k L_k` (the period enters only
through the averaging), scores every node, and pins the best one with the largest gain
of the grid (see :class:`pin_env.agents.base.NodeScoreAgent`). Directed graphs are read with
information flowing j → i where ``adjacency[i, j] > 0``; "influence" rules measure how
well a node's signal reaches the others, so they run on the graph of information flow.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import scipy.linalg
import scipy.sparse.linalg
from typing_extensions import override

from pin_env.core.system import SwitchedSystem

from .base import NodeScoreAgent, register


def averaged_flow_graph(system: SwitchedSystem) -> nx.DiGraph:
    r"""Build the averaged graph as a networkx DiGraph with an edge j → i of weight Adj_av[i, j].

    Parameters
    ----------
    system : SwitchedSystem
        The switched system (its averaged Laplacian :math:`L_{av} = \sum_k f_k L_k`).

    Returns
    -------
    networkx.DiGraph
        The graph of information flow.
    """
    adj = -system.average_laplacian
    np.fill_diagonal(adj, 0.0)
    return nx.from_numpy_array(np.clip(adj, 0.0, None).T, create_using=nx.DiGraph)


@register("out_degree")
class OutDegreeAgent(NodeScoreAgent):
    r"""Weighted out-degree in the averaged graph: how much the other nodes listen to the node.

    Score of j: :math:`\sum_i \text{Adj}_{av}[i, j]`. The classic degree rule of pinning
    control (e.g. Wang & Chen 2002, "Pinning control of scale-free dynamical networks").
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        adj = -system.average_laplacian
        np.fill_diagonal(adj, 0.0)
        return adj.sum(axis=0)


@register("betweenness")
class BetweennessAgent(NodeScoreAgent):
    """Betweenness centrality of the averaged flow graph (networkx; unweighted shortest paths).

    The betweenness rule of driver-node selection (e.g. Qiu et al. 2021, cited by the paper).
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        c = nx.betweenness_centrality(averaged_flow_graph(system))
        return np.array([c[i] for i in range(system.num_nodes)])


@register("closeness")
class ClosenessAgent(NodeScoreAgent):
    """Out-closeness: inverse mean distance *from* the node to the nodes it reaches (networkx).

    networkx's directed closeness uses distances *to* a node, so it runs on the reversed flow
    graph (Wasserman–Faust normalisation for unreachable nodes).
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        c = nx.closeness_centrality(averaged_flow_graph(system).reverse(copy=True), wf_improved=True)
        return np.array([c[i] for i in range(system.num_nodes)])


def _dense_eigenvector_centrality(graph: nx.DiGraph, num_nodes: int) -> dict[int, float]:
    """Return networkx's ``eigenvector_centrality_numpy`` by a dense eigensolver (for graphs ARPACK cannot take).

    ARPACK needs N ≥ 3 and may not converge where several eigenvalues share the largest modulus (a
    directed ring); a strongly connected graph's Perron vector is the same either way. Graphs that are not
    strongly connected raise ``networkx.AmbiguousSolution``, as networkx does.
    """
    if not nx.is_strongly_connected(graph):
        raise nx.AmbiguousSolution("eigenvector centrality is not unique on a graph that is not strongly connected")
    vals, vecs = scipy.linalg.eig(nx.to_numpy_array(graph, nodelist=range(num_nodes), weight="weight").T)
    v = vecs[:, int(np.argmax(vals.real))].real
    return dict(enumerate((v / np.linalg.norm(v)).tolist()))


def _power_centrality(graph: nx.DiGraph, kind: str, num_nodes: int) -> np.ndarray:
    try:
        if kind == "eigenvector" and num_nodes < 3:
            c = _dense_eigenvector_centrality(graph, num_nodes)
        elif kind == "eigenvector":
            try:
                c = nx.eigenvector_centrality_numpy(graph, weight="weight")
            except scipy.sparse.linalg.ArpackNoConvergence:
                c = _dense_eigenvector_centrality(graph, num_nodes)
        else:
            c = nx.pagerank(graph, weight="weight")
    except (nx.NetworkXException, nx.PowerIterationFailedConvergence, ArithmeticError, ValueError):
        c = dict(graph.in_degree(weight="weight"))  # documented fallback: in-degree of the given graph
    return np.array([abs(c[i]) for i in range(num_nodes)])


@register("eigenvector")
class EigenvectorAgent(NodeScoreAgent):
    """Eigenvector centrality of the reversed flow graph.

    A node is influential if it is heard by influential nodes; networkx ``eigenvector_centrality_numpy``
    (a dense eigensolver where ARPACK cannot run or does not converge: N < 3, a directed ring), falling back
    to the out-degree where the graph's Perron vector is not defined (e.g. acyclic graphs).
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        return _power_centrality(averaged_flow_graph(system).reverse(copy=True), "eigenvector", system.num_nodes)


@register("pagerank")
class PageRankAgent(NodeScoreAgent):
    """PageRank (damping 0.85) of the reversed flow graph.

    The random surfer follows whom a node is heard by (networkx ``pagerank``).
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        return _power_centrality(averaged_flow_graph(system).reverse(copy=True), "pagerank", system.num_nodes)


@register("grounded_laplacian")
class GroundedLaplacianAgent(NodeScoreAgent):
    r"""Grounded-Laplacian rule for large gains: the node whose removal leaves the largest :math:`\lambda_{\min}`.

    It maximises :math:`\lambda_{\min}` of :math:`r L_{av}` with the node's row and column removed
    (smallest real part of its eigenvalues).

    As w → ∞ the pinned node's error is forced to 0 and the remaining dynamics are those of the
    grounded Laplacian (Liu et al. 2018; Han et al. 2019).
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        L = system.r * system.average_laplacian
        N = system.num_nodes
        out = np.empty(N)
        for i in range(N):
            keep = np.delete(np.arange(N), i)
            out[i] = np.linalg.eigvals(L[np.ix_(keep, keep)]).real.min()
        return out


@register("left_eigenvector")
class LeftEigenvectorAgent(NodeScoreAgent):
    r"""Left-eigenvector rule for small gains: the largest entry of the zero left eigenvector of :math:`L_{av}`.

    The left eigenvector of :math:`L_{av}` for eigenvalue 0: :math:`v^\top L_{av} = 0`, v ≥ 0.

    To first order in w, pinning node i moves the zero eigenvalue by :math:`w\,v_i u_i` with u = 1
    (Han et al. 2019). Nodes outside the root component get 0.
    """

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        L = system.average_laplacian
        vals, vecs = scipy.linalg.eig(L.T)
        k = int(np.argmin(np.abs(vals)))
        v = np.real(vecs[:, k])
        if v.sum() < 0:
            v = -v
        return v


@register("random")
class RandomAgent(NodeScoreAgent):
    """A uniformly random node (seeded; ``reset(seed)`` re-seeds), the floor any rule should beat.

    Parameters
    ----------
    gain : float, optional
        The gain to use; must be in the grid. Default: the largest gain of the grid.
    seed : int, optional
        The seed of the node draws.
    """

    def __init__(self, gain: float | None = None, seed: int | None = 0):
        super().__init__(gain)
        self.reset(seed)

    @override
    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    @override
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        s = np.zeros(system.num_nodes)
        s[self._rng.integers(system.num_nodes)] = 1.0
        return s
