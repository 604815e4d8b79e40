"""Scenarios as padded batches of raw network inputs (NumPy only).

A :class:`ScenarioBatch` holds B scenarios padded to M nodes, P topologies and G gains:

==============  ===============  ==============================================================
field           shape            meaning
==============  ===============  ==============================================================
adjacency       (B, P, M, M)     Adj_k[i, j] > 0: node i listens to node j in topology k, in
                                 switching order (topology k is held for f_k T)
node_mask       (B, M)           True for a real node
topology_mask   (B, P)           True for a real topology (the first p_b)
dwell           (B, P)           f_k (0 on padding)
period          (B,)             T
r               (B,)             the coupling strength r
modes           (B, 8)           eigenvalue summary of A and Λ (:func:`mode_features`)
pencil          (B, 8)           growth rate of A − μΛ along μ (:func:`pencil_features`; NaN
                                 for records labelled before it existed)
mode_spectrum   (B, K, 3)        the decoupled modes of Λ (:func:`decoupled_modes`; NaN rows
                                 pad to the largest K, and fill records labelled before it)
gains           (B, G)           the gain grid
gain_mask       (B, G)           True for a real gain
pinned          (B, M)           gain already on a node (the budget env's earlier picks; 0 here)
speeds          (B, M, G)        labels b[node, gain] (NaN where absent or padded)
==============  ===============  ==============================================================

>>> import numpy as np
>>> from pin_env.scenarios.generate import generate_scenario
>>> sc = generate_scenario({"family": "ring", "num_nodes": 4, "num_topologies": 2, "gains": [1.0, 5.0]},
...                        np.random.default_rng(0))
>>> b = batch_from_systems([sc.system], [sc.period], [sc.gains])
>>> b.adjacency.shape, b.node_mask.tolist(), b.topology_mask.tolist()
((1, 2, 4, 4), [[True, True, True, True]], [[True, True]])
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pin_env.core.system import SwitchedSystem

__all__ = [
    "PENCIL_MU",
    "ScenarioBatch",
    "batch_from_records",
    "batch_from_systems",
    "decoupled_modes",
    "decoupled_modes_batch",
    "mode_features",
    "pencil_features",
    "scenario_record",
]

NUM_MODE_FEATURES = 8
#: The real μ at which :func:`pencil_features` evaluates the growth rate of A − μΛ.
PENCIL_MU = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
NUM_PENCIL_FEATURES = len(PENCIL_MU)


def mode_features(A: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    """Size-independent summary of the node dynamics A and the inner coupling Λ (any n).

    ``[max Re λ(A), min Re λ(A), max |Im λ(A)|, min Re λ(Λ), max Re λ(Λ), mean Re λ(Λ), max |Im λ(Λ)|,
    min Re λ(Λ) · max(0, −1)]``: the last is nonzero only when Λ has an eigenvalue of negative real
    part (then a larger gain can slow synchronisation).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The node dynamics.
    coupling : ndarray, shape (n, n)
        The inner coupling Λ.
    """
    a = np.linalg.eigvals(np.asarray(A, dtype=float))
    c = np.linalg.eigvals(np.asarray(coupling, dtype=float))
    return np.array(
        [
            a.real.max(),
            a.real.min(),
            np.abs(a.imag).max(),
            c.real.min(),
            c.real.max(),
            c.real.mean(),
            np.abs(c.imag).max(),
            min(0.0, c.real.min()),
        ],
        dtype=np.float32,
    )


def decoupled_modes(A: np.ndarray, coupling: np.ndarray, decimals: int = 6) -> np.ndarray:
    r"""Return the distinct eigenmodes of Λ with the growth of A in each: rows (Re λ_j, |Im λ_j|, a_j).

    Write Λ = V diag(λ) V⁻¹ and Ã = V⁻¹ A V. If Ã is block-diagonal on Λ's eigenspaces (A and Λ commute),
    the error system (I_N ⊗ A − (rL(t) + W) ⊗ Λ) e splits into one N-dimensional system per eigenvalue,
    x' = (a I − λ_j (r L(t) + W)) x, whose speed over a period T is

    .. math:: b_j = a_j + \lambda_j\, g(\lambda_j T), \qquad
              g(T') = \tfrac{1}{T'} \ln\rho\big(\textstyle\prod_k e^{-f_k T' (r L_k + W)}\big),

    i.e. the Λ = I problem's graph part at the period scaled by λ_j, and b = max_j b_j. Eigenvalues equal to
    ``decimals`` places (a complex pair counts once: grouped by (Re λ, |Im λ|)) form one row, whose a_j is the
    largest real part of the eigenvalues of Ã's block on that group (unchanged by the choice of basis inside
    an eigenspace; for Λ = I it is max Re λ(A)). Rows are sorted by Re λ. When Ã is not block-diagonal
    this is an approximation (a feature, not an exact split).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The node dynamics.
    coupling : ndarray, shape (n, n)
        The inner coupling Λ (diagonalisable; a defective Λ gives an ill-conditioned V and rough a_j).
    decimals : int
        Eigenvalues that agree to this many decimals are one mode.

    Returns
    -------
    ndarray of float32, shape (K, 3)
        K ≤ n distinct modes.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[0.0, 1.0], [-2.0, -0.5]])
    >>> decoupled_modes(A, np.eye(2)).astype(float).round(3).tolist()
    [[1.0, 0.0, -0.25]]
    >>> decoupled_modes(np.diag([0.3, -1.0]), np.diag([2.0, 0.5])).astype(float).round(3).tolist()
    [[0.5, 0.0, -1.0], [2.0, 0.0, 0.3]]
    """
    A = np.asarray(A, dtype=float)
    lam, V = np.linalg.eig(np.asarray(coupling, dtype=float))
    At = np.linalg.solve(V, A.astype(complex) @ V)
    key = np.round(np.stack([lam.real, np.abs(lam.imag)], 1), decimals) + 0.0  # + 0.0: no −0 keys
    rows = []
    for k in np.unique(key, axis=0):
        idx = np.flatnonzero((key == k).all(1))
        growth = np.linalg.eigvals(At[np.ix_(idx, idx)]).real.max()
        rows.append([lam[idx].real.mean(), np.abs(lam[idx].imag).mean(), growth])
    return np.array(rows, dtype=np.float32)


def decoupled_modes_batch(A: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    """Return :func:`decoupled_modes` of each (A, Λ) of a batch, padded with NaN rows to the largest K.

    Parameters
    ----------
    A : ndarray, shape (B, n, n)
        The node dynamics of each scenario.
    coupling : ndarray, shape (B, n, n)
        Their inner couplings.

    Returns
    -------
    ndarray of float32, shape (B, K, 3)

    Examples
    --------
    >>> import numpy as np
    >>> decoupled_modes_batch(np.zeros((2, 2, 2)), np.stack([np.eye(2), np.diag([1.0, 2.0])])).shape
    (2, 2, 3)
    """
    modes = [decoupled_modes(a, c) for a, c in zip(np.asarray(A), np.asarray(coupling), strict=True)]
    out = np.full((len(modes), max(len(m) for m in modes), 3), np.nan, np.float32)
    for b, m in enumerate(modes):
        out[b, : len(m)] = m
    return out


def pencil_features(A: np.ndarray, coupling: np.ndarray) -> np.ndarray:
    r"""Return the growth rate of a coupled mode, max Re λ(A − μΛ) / (1 + μ), at each μ of :data:`PENCIL_MU`.

    With a fixed topology whose rL + W has eigenvalue μ, the error dynamics split into blocks A − μΛ, so
    this curve is how fast a mode at μ decays (negative) or grows; it depends on how A and Λ interact,
    which :func:`mode_features` (eigenvalues of each alone) cannot say when they do not commute. It is
    unchanged by a common change of basis of A and Λ. For Λ = I it is (max Re λ(A) − μ) / (1 + μ).

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
        The node dynamics (any leading batch axes).
    coupling : ndarray, shape (..., n, n)
        The inner coupling Λ.

    Returns
    -------
    ndarray of float32, shape (..., len(PENCIL_MU))

    Examples
    --------
    >>> import numpy as np
    >>> pencil_features(np.zeros((2, 2)), np.eye(2))[:3].astype(float).round(3).tolist()
    [-0.2, -0.333, -0.5]
    """
    A = np.asarray(A, dtype=float)
    L = np.asarray(coupling, dtype=float)
    mu = np.asarray(PENCIL_MU)
    pencil = A[..., None, :, :] - mu[:, None, None] * L[..., None, :, :]
    return (np.linalg.eigvals(pencil).real.max(-1) / (1.0 + mu)).astype(np.float32)


def scenario_record(
    system: SwitchedSystem, period: float, gains: Sequence[float], speeds: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Return a compact record of one scenario and its speed table.

    A compact record of one scenario (edges as (topology, i, j, weight) rows) and its speed table
    (a record may also hold ``"pinned"``: the gains already on the nodes, shape (N,)).

    Parameters
    ----------
    system : SwitchedSystem
        The scenario's system.
    period : float
        Its period.
    gains : sequence of float
        The gains of the speed table's columns.
    speeds : ndarray, shape (N, G)
        The exact b of every (node, gain).
    """
    adj = system.adjacency
    k, i, j = np.nonzero(adj)
    rec = {
        "num_nodes": np.int32(system.num_nodes),
        "num_topologies": np.int32(system.num_topologies),
        "period": np.float64(period),
        "r": np.float64(system.r),
        "dwell": np.asarray(system.dwell, dtype=np.float64),
        "modes": mode_features(system.A, system.coupling),
        "pencil": pencil_features(system.A, system.coupling),
        "mode_spectrum": decoupled_modes(system.A, system.coupling),
        "gains": np.asarray(gains, dtype=np.float64),
        "edges": np.stack([k, i, j, adj[k, i, j]], axis=1).astype(np.float32).reshape(-1, 4),
    }
    if speeds is not None:
        rec["speeds"] = np.asarray(speeds, dtype=np.float64).ravel()
    return rec


@dataclass
class ScenarioBatch:
    """B scenarios padded to M nodes, P topologies, G gains (see the module docstring).

    Parameters
    ----------
    adjacency : ndarray, shape (B, P, M, M)
        Weighted adjacency of every topology, in switching order.
    node_mask : ndarray of bool, shape (B, M)
        The real nodes.
    topology_mask : ndarray of bool, shape (B, P)
        The real topologies.
    dwell : ndarray, shape (B, P)
        Dwell fractions f_k.
    period : ndarray, shape (B,)
        T.
    r : ndarray, shape (B,)
        The coupling strength.
    modes : ndarray, shape (B, 8)
        Eigenvalue summary of A and Λ (:func:`mode_features`).
    gains : ndarray, shape (B, G)
        The gain grid.
    gain_mask : ndarray of bool, shape (B, G)
        The real gains.
    pinned : ndarray, shape (B, M)
        Gains already on the nodes.
    speeds : ndarray, shape (B, M, G)
        Exact b of every candidate (NaN where unknown).
    pencil : ndarray, shape (B, 8), optional
        Growth rate of A − μΛ along μ (:func:`pencil_features`; NaN where the record has none).
    mode_spectrum : ndarray, shape (B, K, 3), optional
        The decoupled modes (:func:`decoupled_modes`; NaN rows pad, and fill a record without them).
    """

    adjacency: np.ndarray
    node_mask: np.ndarray
    topology_mask: np.ndarray
    dwell: np.ndarray
    period: np.ndarray
    r: np.ndarray
    modes: np.ndarray
    gains: np.ndarray
    gain_mask: np.ndarray
    pinned: np.ndarray
    speeds: np.ndarray
    pencil: np.ndarray | None = None
    mode_spectrum: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.pencil is None:
            self.pencil = np.full((self.adjacency.shape[0], NUM_PENCIL_FEATURES), np.nan, np.float32)
        if self.mode_spectrum is None:
            self.mode_spectrum = np.full((self.adjacency.shape[0], 1, 3), np.nan, np.float32)

    def __len__(self) -> int:
        return self.adjacency.shape[0]


def _empty(B: int, M: int, P: int, G: int, K: int = 1) -> ScenarioBatch:
    return ScenarioBatch(
        adjacency=np.zeros((B, P, M, M), np.float32),
        node_mask=np.zeros((B, M), bool),
        topology_mask=np.zeros((B, P), bool),
        dwell=np.zeros((B, P), np.float32),
        period=np.ones(B, np.float32),
        r=np.ones(B, np.float32),
        modes=np.zeros((B, NUM_MODE_FEATURES), np.float32),
        gains=np.zeros((B, G), np.float32),
        gain_mask=np.zeros((B, G), bool),
        pinned=np.zeros((B, M), np.float32),
        speeds=np.full((B, M, G), np.nan, np.float32),
        pencil=np.full((B, NUM_PENCIL_FEATURES), np.nan, np.float32),
        mode_spectrum=np.full((B, K, 3), np.nan, np.float32),
    )


def batch_from_records(
    records: Sequence[dict], max_nodes: int | None = None, max_topologies: int | None = None
) -> ScenarioBatch:
    """Pad :func:`scenario_record` records into one batch.

    Parameters
    ----------
    records : sequence of dict
        Records of :func:`scenario_record`.
    max_nodes : int, optional
        Pad to this many nodes (default the largest N).
    max_topologies : int, optional
        Pad to this many topologies (default the largest p).
    """
    B = len(records)
    M = max(int(r["num_nodes"]) for r in records) if max_nodes is None else max_nodes
    P = max(int(r["num_topologies"]) for r in records) if max_topologies is None else max_topologies
    G = max(len(r["gains"]) for r in records)
    K = max([len(r["mode_spectrum"]) for r in records if "mode_spectrum" in r], default=1)
    out = _empty(B, M, P, G, K)
    for b, rec in enumerate(records):
        N, p, g = int(rec["num_nodes"]), int(rec["num_topologies"]), len(rec["gains"])
        e = np.asarray(rec["edges"]).reshape(-1, 4)
        out.adjacency[b, e[:, 0].astype(int), e[:, 1].astype(int), e[:, 2].astype(int)] = e[:, 3]
        out.node_mask[b, :N] = True
        out.topology_mask[b, :p] = True
        out.dwell[b, :p] = rec["dwell"]
        out.period[b] = rec["period"]
        out.r[b] = rec["r"]
        out.modes[b] = rec["modes"]
        if "pencil" in rec:
            out.pencil[b] = rec["pencil"]
        if "mode_spectrum" in rec:
            modes = np.asarray(rec["mode_spectrum"]).reshape(-1, 3)
            out.mode_spectrum[b, : len(modes)] = modes
        out.gains[b, :g] = rec["gains"]
        out.gain_mask[b, :g] = True
        if "speeds" in rec:
            out.speeds[b, :N, :g] = np.asarray(rec["speeds"]).reshape(N, g)
        if "pinned" in rec:
            out.pinned[b, :N] = rec["pinned"]
    return out


def batch_from_systems(
    systems: Sequence[SwitchedSystem],
    periods: Sequence[float],
    gains: Sequence[Sequence[float]],
    pinned: Sequence[np.ndarray] | None = None,
) -> ScenarioBatch:
    """Return a batch of systems (``pinned[b]``: gains already on the nodes of system b, or None).

    Parameters
    ----------
    systems : sequence of SwitchedSystem
        The systems.
    periods : sequence of float
        Their T.
    gains : sequence of float
        The gain grid (shared).
    pinned : sequence of array, optional
        Gains already on the nodes of each system.
    """
    batch = batch_from_records([scenario_record(s, T, g) for s, T, g in zip(systems, periods, gains, strict=True)])
    if pinned is not None:
        for b, w in enumerate(pinned):
            if w is not None:
                batch.pinned[b, : len(w)] = w
    return batch
