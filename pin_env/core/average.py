"""The average system: the limit of fast switching (T → 0).

Averaging the topologies over one period gives :math:`L_{av} = \\sum_k f_k L_k` and the
time-invariant error dynamics

.. math::

    \\dot e = \\bigl(I_N \\otimes A - (r L_{av} + W) \\otimes \\Lambda\\bigr) e ,

whose decay rate

.. math::

    \\bar b(W) = \\max \\operatorname{Re} \\lambda\\bigl(I_N \\otimes A - (r L_{av} + W) \\otimes \\Lambda\\bigr)

is the limit of the switched system's speed b as :math:`T \\to 0` (the paper's
Theorems 2 and 3 use it; :math:`\\bar b_i` is :math:`\\bar b` with node *i* pinned).
It costs one eigenvalue problem per candidate instead of p matrix exponentials.

When :math:`\\Lambda = c I` the eigenvalues are :math:`\\lambda_a - c \\mu_j` for the
eigenvalues :math:`\\lambda_a` of A and :math:`\\mu_j` of :math:`r L_{av} + W`, so
:math:`\\bar b = \\max \\operatorname{Re} \\lambda(A) - c \\min \\operatorname{Re} \\mu`
(for c ≥ 0), computed on N x N matrices.
"""

from __future__ import annotations

import numpy as np

from pin_env.core.speed import _gain_matrix
from pin_env.core.system import Pinning, SwitchedSystem

__all__ = ["average_speed", "average_speeds"]


def average_speeds(system: SwitchedSystem, pinnings: object) -> np.ndarray:
    """Average-system speeds :math:`\\bar b` of many pinnings at once.

    Parameters
    ----------
    system : SwitchedSystem
    pinnings : Pinning, list of Pinning, or array_like of shape (C, N)
        Candidates; an array gives the diagonal of :math:`W` for each candidate
        (as for :func:`~pin_env.core.speed.sync_speeds`).

    Returns
    -------
    numpy.ndarray, shape (C,)
        :math:`\\bar b = \\max \\operatorname{Re} \\lambda(I_N \\otimes A - (r L_{av} + W) \\otimes \\Lambda)`.

    Examples
    --------
    The paper's threshold example: node 2 (0-based) is the best driver of the
    average system at w = 5.

    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-threshold-example").system
    >>> np.round(average_speeds(sys, np.eye(4) * 5.0), 4)
    array([-0.1322, -0.1731, -0.3481, -0.1236])
    """
    w = _gain_matrix(system, pinnings)
    N = system.num_nodes
    M = system.r * system.average_laplacian
    H = np.broadcast_to(M, (w.shape[0], N, N)).copy()
    idx = np.arange(N)
    H[:, idx, idx] += w
    c = system.coupling_scalar
    if c is not None and c >= 0:
        mu_min = np.linalg.eigvals(H).real.min(axis=1)
        return float(np.linalg.eigvals(system.A).real.max()) - c * mu_min
    big = np.kron(np.eye(N), system.A)[None] - np.stack([np.kron(h, system.coupling) for h in H])
    return np.linalg.eigvals(big).real.max(axis=1)


def average_speed(system: SwitchedSystem, pinning: Pinning | None) -> float:
    """Average-system speed :math:`\\bar b` of one pinning (None: unpinned).

    Examples
    --------
    >>> from pin_env.scenarios import load_scenario
    >>> sys = load_scenario("paper-threshold-example").system
    >>> round(average_speed(sys, Pinning.single(2, 5.0)), 4)
    -0.3481
    """
    return float(average_speeds(system, pinning if pinning is not None else Pinning.none())[0])
