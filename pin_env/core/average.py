r"""The average system: the limit of fast switching (T → 0).

Averaging the Laplacians over one period, :math:`L_{av} = \sum_k f_k L_k`, gives
the paper's average error matrix for a pinning :math:`W`

.. math::

    \bar D = I_N \otimes A - (r L_{av} + W) \otimes \Lambda ,

and the average system's speed

.. math::

    \bar b = \max \operatorname{Re} \lambda(\bar D) .

Because :math:`\lim_{T\to 0} \ln R(T) / T = \bar D`, the exact speed b(T) of
:mod:`pin_env.core.speed` tends to :math:`\bar b` as T → 0, and the best driver node
for fast switching is the average system's best node (the paper's Theorem 3 starts
from it; :mod:`pin_env.core.threshold` estimates how long it stays best).

When :math:`\Lambda = cI` the eigenvalues of :math:`\bar D` are
:math:`\lambda_a(A) - c\,\mu_j(r L_{av} + W)`, so :math:`\bar b` is computed from the
N x N matrix alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pin_env.checks import check_gains, check_nodes
from pin_env.core.generators import gain_matrix
from pin_env.core.ranking import argmin_lowest_index
from pin_env.core.system import Pinning, SwitchedSystem

__all__ = [
    "average_best",
    "average_generator",
    "average_speed",
    "average_speeds",
    "average_speeds_of",
    "single_node_gain_matrix",
]


def single_node_gain_matrix(
    system: SwitchedSystem, gains: object = (5.0,), nodes: Sequence[int] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W diagonals of every single-node candidate, node-major.

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        Gain grid (validated: finite, ≥ 0, non-empty).
    nodes : sequence of int, optional
        Candidate nodes (default: all).

    Returns
    -------
    w : ndarray, shape (K * G, N)
        Row ``a * G + g`` pins node ``nodes[a]`` with gain ``gains[g]``.
    nodes : ndarray of int, shape (K,)
    gains : ndarray, shape (G,)

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> w, nodes, gains = single_node_gain_matrix(load_scenario("paper-system-1").system, [1.0, 5.0], [0, 2])
    >>> w.tolist()
    [[1.0, 0.0, 0.0, 0.0], [5.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 5.0, 0.0]]
    """
    grid = np.array(check_gains(gains))
    cand = check_nodes(nodes, system.num_nodes)
    w = np.zeros((cand.size * grid.size, system.num_nodes))
    w[np.arange(w.shape[0]), np.repeat(cand, grid.size)] = np.tile(grid, cand.size)
    return w, cand, grid


def average_generator(system: SwitchedSystem, pinning: Pinning | None = None) -> np.ndarray:
    r"""Return the average error matrix :math:`\bar D = I_N \otimes A - (r L_{av} + W) \otimes \Lambda`.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning, optional
        Default: no pinning.

    Returns
    -------
    numpy.ndarray, shape (N n, N n)
        Agent-major, as :func:`pin_env.core.speed.segment_matrices`.

    Examples
    --------
    >>> sys = SwitchedSystem.from_adjacency([[[0, 1], [0, 0]], [[0, 0], [1, 0]]], A=[[0.0]], coupling=[[1.0]])
    >>> average_generator(sys, Pinning.single(0, 1.0))
    array([[-1.5,  0.5],
           [ 0.5, -0.5]])
    """
    w = gain_matrix(system, pinning if pinning is not None else Pinning.none())[0]
    M = system.r * system.average_laplacian + np.diag(w)
    return np.kron(np.eye(system.num_nodes), system.A) - np.kron(M, system.coupling)


def average_log_speeds(system: SwitchedSystem, w: np.ndarray) -> np.ndarray:
    r""":math:`\bar b` for every W diagonal in ``w`` (C, N), shape (C,).

    Parameters
    ----------
    system : SwitchedSystem
    w : numpy.ndarray, shape (C, N)
        One W diagonal a row; each gives the average system :math:`\bar D` of its candidate.
    """
    L = system.r * system.average_laplacian
    M = np.broadcast_to(L, (w.shape[0],) + L.shape).copy()
    idx = np.arange(system.num_nodes)
    M[:, idx, idx] += w
    c = system.coupling_scalar
    if c is not None:
        mu = np.linalg.eigvals(M).real  # (C, N)
        edge = mu.min(axis=1) if c >= 0 else mu.max(axis=1)
        return system.spectral_abscissa - c * edge
    N, n = system.num_nodes, system.state_dim
    D = np.kron(np.eye(N), system.A)[None] - np.einsum("cij,kl->cikjl", M, system.coupling).reshape(-1, N * n, N * n)
    return np.linalg.eigvals(D).real.max(axis=1)


def average_speed(system: SwitchedSystem, pinning: Pinning | None = None) -> float:
    r"""Return the average system's speed :math:`\bar b = \max\operatorname{Re}\lambda(\bar D)`.

    :math:`\bar b` is the limit of b as T → 0.

    Parameters
    ----------
    system : SwitchedSystem
    pinning : Pinning, optional
        The pinned nodes and gains of :math:`W` in :math:`\bar D` (default: none).

    Returns
    -------
    float
        :math:`\bar b`; smaller is faster, < 0 means the average system synchronizes.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-threshold-example").system
    >>> round(average_speed(sys, Pinning.single(2, 5.0)), 4)
    -0.3481
    """
    w = gain_matrix(system, pinning if pinning is not None else Pinning.none())
    return float(average_log_speeds(system, w)[0])


def average_speeds(system: SwitchedSystem, gains: object = (5.0,), nodes: Sequence[int] | None = None) -> np.ndarray:
    r""":math:`\bar b` of every single-node pinning on a gain grid.

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        Gain grid w ≥ 0 (default ``(5.0,)``).
    nodes : sequence of int, optional
        Candidate nodes (default: all).

    Returns
    -------
    numpy.ndarray, shape (K, G)
        ``out[a, g]`` is :math:`\bar b` with node ``nodes[a]`` pinned at gain ``gains[g]``.

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> np.round(average_speeds(load_scenario("paper-threshold-example").system, [5.0]).ravel(), 4)
    array([-0.1322, -0.1731, -0.3481, -0.1236])
    """
    w, cand, grid = single_node_gain_matrix(system, gains, nodes)
    return average_log_speeds(system, w).reshape(cand.size, grid.size)


def average_speeds_of(system: SwitchedSystem, pinnings: object) -> np.ndarray:
    r""":math:`\bar b` of arbitrary pinnings in one batch.

    Parameters
    ----------
    system : SwitchedSystem
    pinnings : Pinning, list of Pinning, or array_like of shape (C, N)
        As :func:`pin_env.core.speed.sync_speeds`: an array row is the diagonal of W.

    Returns
    -------
    numpy.ndarray, shape (C,)

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-threshold-example").system
    >>> np.round(average_speeds_of(sys, [Pinning.single(2, 5.0), Pinning((0, 1), (5.0, 5.0))]), 4)
    array([-0.3481, -0.5747])
    """
    return average_log_speeds(system, gain_matrix(system, pinnings))


def average_best(
    system: SwitchedSystem, gains: object = (5.0,), nodes: Sequence[int] | None = None
) -> tuple[Pinning, float]:
    r"""Return the average system's most influential single-node pinning (smallest :math:`\bar b`).

    Ties (relative 1e-12) go to the first candidate in node-major order (the lowest
    node, then the lowest gain, for sorted inputs), as in :func:`pin_env.core.ranking.rank_pinnings`.

    Parameters
    ----------
    system : SwitchedSystem
    gains : float or sequence of float
        The gain grid.
    nodes : sequence of int, optional
        Candidate nodes (default: all).

    Returns
    -------
    (pinning, speed) : tuple of Pinning and float

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> best, b = average_best(load_scenario("paper-threshold-example").system)
    >>> best, round(b, 4)
    (Pinning(nodes=(2,), gains=(5.0,)), -0.3481)
    """
    w, cand, grid = single_node_gain_matrix(system, gains, nodes)
    speeds = average_log_speeds(system, w)
    k = argmin_lowest_index(speeds)
    a, g = divmod(k, grid.size)
    return Pinning.single(int(cand[a]), float(grid[g])), float(speeds[k])
