"""The observation of the pinning environments: its parts, their order and their bounds.

Two objects, one order:

* :class:`FeatureLayout` names the global entries and the per-node columns and gives their slices. It
  knows no bounds and no number of nodes, so it also reads observations of any size (the PPO
  node-scoring policy of :mod:`pin_env.policies.scorer` cuts its flat observations with it).
* :class:`ObservationLayout` adds the padding to ``max_nodes`` and the finite bounds that hold for every
  scenario a :class:`~pin_env.envs.pool.ScenarioSource` can give; it builds the observation space and the
  observation of a scenario.

The layout does no linear algebra: the spectral features come from
:func:`pin_env.core.average.average_speeds`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from pin_env.core.average import average_speeds
from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import SpecLimits

__all__ = [
    "BUDGET_EXTRAS",
    "ROUNDS_EXTRAS",
    "Extras",
    "NO_EXTRAS",
    "FeatureLayout",
    "ObservationLayout",
]


@dataclass(frozen=True)
class Extras:
    """An environment's own observation entries, all in [0, 1].

    Parameters
    ----------
    globals : tuple of str
        Global entries, after the gain grid.
    node_columns : tuple of str
        Node columns, after the per-node features.
    """

    globals: tuple[str, ...] = ()
    node_columns: tuple[str, ...] = ()


#: No extra entries (``Pinning-v0``, ``PinningContinuous-v0``, one-round ``multi_pinning-v0``).
NO_EXTRAS = Extras()
#: ``pin_env/PinningBudget-v0``: the picks left ((k − picks made) / k) and whether a node is pinned.
BUDGET_EXTRAS = Extras(("picks_left",), ("pinned",))
#: ``pin_env/multi_pinning-v0`` with ``rounds > 1``: the rounds left, the total gain on a node
#: (/ (k · max gain)) and the observing controller's own gain (/ max gain).
ROUNDS_EXTRAS = Extras(("rounds_left",), ("pinned_gain", "own_gain"))


def _expand(groups: list[tuple[str, list[str]]]) -> tuple[dict[str, slice], list[str]]:
    """Slices and entry names of consecutive groups ``(group, entry names)``."""
    slices: dict[str, slice] = {}
    names: list[str] = []
    for group, entries in groups:
        slices[group] = slice(len(names), len(names) + len(entries))
        names += entries
    return slices, names


@dataclass(frozen=True)
class FeatureLayout:
    """The order of the global entries and the node columns of an observation.

    Globals: ``num_nodes_frac``, ``log_period``, ``r``, ``dwell[k]`` (p), ``A[i][j]`` (n², row-major),
    ``coupling[i][j]`` (Λ, n²), ``gains[g]`` (G), then the extras. Node columns: ``mask``,
    ``in_degree[k]`` (p), ``out_degree[k]`` (p), ``avg_speed[g]`` (G, if ``spectral_features``), then
    the extras. The flat observation of ``M`` nodes is ``concat(globals, nodes (M, F).ravel(),
    adjacency (p, M, M).ravel())``, optionally followed by trailing entries (the multi-controller
    environment's one-hot agent id).

    Parameters
    ----------
    num_topologies : int
        p, the number of topologies.
    state_dim : int
        n, the dimension of a node's state.
    num_gains : int
        G, the size of the observed gain grid.
    spectral_features : bool
        Whether the node columns hold the average system's speeds ``avg_speed[g]``.
    extras : Extras
        The environment's own entries.

    Examples
    --------
    >>> f = FeatureLayout(4, 2, 3)
    >>> f.num_globals, f.num_node_features, f.global_slices["gains"]
    (18, 12, slice(15, 18, None))
    >>> f.max_nodes_for(f.flat_size(10))
    10
    """

    num_topologies: int
    state_dim: int
    num_gains: int
    spectral_features: bool = True
    extras: Extras = NO_EXTRAS

    @functools.cached_property
    def _globals(self) -> tuple[dict[str, slice], list[str]]:
        p, n, G = self.num_topologies, self.state_dim, self.num_gains
        square = [f"[{i}][{j}]" for i in range(n) for j in range(n)]
        groups = [("num_nodes_frac", ["num_nodes_frac"]), ("log_period", ["log_period"]), ("r", ["r"])]
        groups += [("dwell", [f"dwell[{k}]" for k in range(p)]), ("A", ["A" + s for s in square])]
        groups += [("coupling", ["coupling" + s for s in square]), ("gains", [f"gains[{g}]" for g in range(G)])]
        groups += [(name, [name]) for name in self.extras.globals]
        return _expand(groups)

    @functools.cached_property
    def _columns(self) -> tuple[dict[str, slice], list[str]]:
        p, G = self.num_topologies, self.num_gains
        groups = [("mask", ["mask"]), ("in_degree", [f"in_degree[{k}]" for k in range(p)])]
        groups.append(("out_degree", [f"out_degree[{k}]" for k in range(p)]))
        if self.spectral_features:
            groups.append(("avg_speed", [f"avg_speed[{g}]" for g in range(G)]))
        groups += [(name, [name]) for name in self.extras.node_columns]
        return _expand(groups)

    @property
    def global_slices(self) -> dict[str, slice]:
        """Slice of every group of global entries (``"dwell"``, ``"A"``, ``"gains"``, an extra's name …)."""
        return self._globals[0]

    @property
    def global_names(self) -> list[str]:
        """The name of every global entry, e.g. ``"dwell[2]"``."""
        return list(self._globals[1])

    @property
    def column_slices(self) -> dict[str, slice]:
        """Slice of every group of node columns (``"in_degree"``, ``"avg_speed"``, an extra's name …)."""
        return self._columns[0]

    @property
    def node_columns(self) -> list[str]:
        """The name of every node column, e.g. ``"out_degree[1]"``."""
        return list(self._columns[1])

    @property
    def num_globals(self) -> int:
        """The number of global entries."""
        return len(self._globals[1])

    @property
    def num_node_features(self) -> int:
        """F, the number of node columns."""
        return len(self._columns[1])

    def flat_size(self, max_nodes: int, trailing: int = 0) -> int:
        """Return the size of a flat observation padded to ``max_nodes`` nodes.

        Parameters
        ----------
        max_nodes : int
            M, the padded number of nodes.
        trailing : int
            Entries after the adjacency (the multi-controller environment's agent id).

        Returns
        -------
        int
            ``num_globals + M F + p M² + trailing``.
        """
        return self.num_globals + max_nodes * self.num_node_features + self.num_topologies * max_nodes**2 + trailing

    def max_nodes_for(self, size: int, trailing: int = 0) -> int:
        """M from the size of a flat observation (the inverse of :meth:`flat_size`).

        Parameters
        ----------
        size : int
            The size of the flat observation.
        trailing : int
            Entries after the adjacency.

        Returns
        -------
        int
            M.

        Raises
        ------
        ValueError
            If no M gives that size.
        """
        p, F, g = self.num_topologies, self.num_node_features, self.num_globals
        rest = size - trailing - g
        M = int(round((-F + math.sqrt(F * F + 4 * p * max(rest, 0))) / (2 * p)))
        if M < 1 or self.flat_size(M, trailing) != size:
            raise ValueError(f"observation size {size} does not fit the layout {self}")
        return M

    def split(self, obs, trailing: int = 0):
        """Cut a batch of flat observations into its parts (NumPy arrays or torch tensors).

        Parameters
        ----------
        obs : array of shape (B, size)
            Flat observations of one M.
        trailing : int
            Entries after the adjacency (dropped).

        Returns
        -------
        tuple
            ``(globals (B, num_globals), nodes (B, M, F), adjacency (B, p, M, M))``.
        """
        B, size = obs.shape
        M = self.max_nodes_for(size, trailing)
        g, F, p = self.num_globals, self.num_node_features, self.num_topologies
        nodes = obs[:, g : g + M * F].reshape(B, M, F)
        adjacency = obs[:, g + M * F : g + M * F + p * M * M].reshape(B, p, M, M)
        return obs[:, :g], nodes, adjacency


def _widen(bounds: np.ndarray) -> np.ndarray:
    """Give every constant entry (low == high) a margin of half its size (at least 0.5) on each side.

    Gymnasium's checker warns about a Box entry with equal bounds; an entry that is
    constant for this environment (a fixed period, r or A) still lies well inside.
    """
    low, high = bounds.copy()
    same = high - low <= 0
    pad = 0.5 * np.maximum(1.0, np.abs(low))
    low[same] -= pad[same]
    high[same] += pad[same]
    return np.stack([low, high])


def _bounds(slices: dict[str, slice], size: int, group_bounds: dict[str, tuple[float, float]]) -> np.ndarray:
    """(2, size) bounds from one (low, high) pair per group; every group must fit a float32 observation."""
    out = np.zeros((2, size))
    limit = float(np.finfo(np.float32).max) / 2
    for group, sl in slices.items():
        low, high = group_bounds.get(group, (0.0, 1.0))  # the extras lie in [0, 1]
        if not (abs(low) < limit and abs(high) < limit):
            raise ValidationError(
                f"observation entry {group}",
                f"a bound of {max(abs(low), abs(high)):.3g}",
                "values that fit a float32 observation (below 1.7e38): use smaller gains, weights, r, A or coupling",
            )
        out[0, sl], out[1, sl] = low, high
    return _widen(out)


class ObservationLayout:
    r"""The observation: its parts, their order, their bounds.

    The flat observation is ``concat(globals, nodes.ravel(), adjacency.ravel())`` in the order of
    :class:`FeatureLayout` (:attr:`features`):

    * ``globals`` (``num_globals``,): ``num_nodes_frac`` (N / max_nodes),
      ``log_period`` (ln T), ``r``, ``dwell[k]`` (p), ``A[i][j]`` (n², row-major),
      ``coupling[i][j]`` (Λ, n²), ``gains[g]`` (G), then any environment extras;
    * ``nodes`` (max_nodes, F), one row per node (rows ≥ N are zero padding):
      ``mask`` (1 for a real node), ``in_degree[k]`` (p; weighted, how much node i
      listens in topology k: the row sum of Adj_k), ``out_degree[k]`` (p; the column
      sum), ``avg_speed[g]`` (G; if ``spectral_features``: the average system's
      :math:`\bar b_i` with node i pinned at gain g), then any extras;
    * ``adjacency`` (p, max_nodes, max_nodes): ``adjacency[k][i][j] > 0`` when node i
      listens to node j in topology k (zero padding beyond N).

    Every bound is finite and holds for every scenario the source can give (the
    ``avg_speed`` bound is Gershgorin's on the average system).

    The ``"dict"`` observation also carries the raw scenario with a **topology axis** of
    ``max_topologies`` ≥ p entries (default p), so that one observation space fits scenarios with
    any number of topologies up to it: ``adjacency`` (max_topologies, max_nodes, max_nodes),
    ``topology_mask`` (1 for the p real topologies, in switching order, then 0), ``dwell``
    (f_k, 0 on padding), ``A`` (n, n), ``coupling`` (Λ, n × n) and ``gains`` (G,).

    Parameters
    ----------
    limits : SpecLimits
        Bounds that hold for every scenario (:attr:`pin_env.envs.pool.ScenarioSource.limits`).
    max_nodes : int
        M, the padded number of nodes.
    gains : tuple of float
        The observed gain grid (G entries).
    spectral_features : bool
        Whether the node columns hold ``avg_speed[g]``.
    extras : Extras
        The environment's own entries (:data:`BUDGET_EXTRAS`, :data:`ROUNDS_EXTRAS`).
    max_topologies : int, optional
        The topology axis of the ``"dict"`` observation (default p).
    """

    def __init__(
        self,
        limits: SpecLimits,
        max_nodes: int,
        gains: tuple[float, ...],
        spectral_features: bool,
        extras: Extras = NO_EXTRAS,
        max_topologies: int | None = None,
    ):
        M, p, n = max_nodes, limits.num_topologies, limits.state_dim
        self.features = FeatureLayout(p, n, len(gains), spectral_features, extras)
        self.max_nodes, self.num_topologies, self.state_dim = M, p, n
        self.max_topologies = p if max_topologies is None else max_topologies
        self._A_bound, self._coupling_bound = limits.A_bound, limits.coupling_bound
        self.gains = np.array(gains, dtype=float)
        self.spectral_features = spectral_features
        wmax = limits.weight_max
        degree_max = (M - 1) * wmax
        g_max = float(self.gains.max())
        # |Re λ| ≤ ||I⊗A − (r L_av + W)⊗Λ||_∞ ≤ n a + (2 r (M−1) w + g) n c
        speed_bound = n * limits.A_bound + (2 * limits.r[1] * degree_max + g_max) * n * limits.coupling_bound
        speed_bound = 1.01 * speed_bound + 1e-6
        f = self.features
        self.global_names, self.node_columns = f.global_names, f.node_columns
        self.num_globals, self.num_node_features = f.num_globals, f.num_node_features
        globals_bounds = {
            "num_nodes_frac": (0.0, 1.0),
            "log_period": (math.log(limits.period[0]), math.log(limits.period[1])),
            "r": tuple(limits.r),
            "dwell": (0.0, 1.0),
            "A": (-limits.A_bound, limits.A_bound),
            "coupling": (-limits.coupling_bound, limits.coupling_bound),
            "gains": (0.0, g_max),
        }
        column_bounds = {
            "mask": (0.0, 1.0),
            "in_degree": (0.0, degree_max),
            "out_degree": (0.0, degree_max),
            "avg_speed": (-speed_bound, speed_bound),
        }
        self._glob_bounds = _bounds(f.global_slices, f.num_globals, globals_bounds)
        self._col_bounds = _bounds(f.column_slices, f.num_node_features, column_bounds)
        _bounds({"adjacency": slice(0, 1)}, 1, {"adjacency": (0.0, wmax)})  # the weights fit float32 too
        self._wmax = wmax
        self.nodes_offset = self.num_globals
        self.adjacency_offset = self.num_globals + M * self.num_node_features
        self.size = f.flat_size(M)

    # bounds ---------------------------------------------------------------------------------
    def _part_spaces(self) -> dict[str, spaces.Box]:
        M, p = self.max_nodes, self.num_topologies
        f32 = np.float32
        return {
            "globals": spaces.Box(self._glob_bounds[0].astype(f32), self._glob_bounds[1].astype(f32), dtype=f32),
            "nodes": spaces.Box(
                np.tile(self._col_bounds[0], (M, 1)).astype(f32),
                np.tile(self._col_bounds[1], (M, 1)).astype(f32),
                dtype=f32,
            ),
            "adjacency": spaces.Box(0.0, self._wmax, (p, M, M), dtype=f32),
            "node_mask": spaces.Box(0.0, 1.0, (M,), dtype=f32),
        }

    def _dict_spaces(self) -> dict[str, spaces.Box]:
        """Return the dict observation's parts: the flat parts with the topology axis padded, and the raw scenario."""
        parts = self._part_spaces()
        M, P, n, G = self.max_nodes, self.max_topologies, self.state_dim, self.gains.size
        f32 = np.float32
        a, c = max(self._A_bound, 1e-3), max(self._coupling_bound, 1e-3)
        parts["adjacency"] = spaces.Box(0.0, self._wmax, (P, M, M), dtype=f32)
        parts["topology_mask"] = spaces.Box(0.0, 1.0, (P,), dtype=f32)
        parts["dwell"] = spaces.Box(0.0, 1.0, (P,), dtype=f32)
        parts["A"] = spaces.Box(-a, a, (n, n), dtype=f32)
        parts["coupling"] = spaces.Box(-c, c, (n, n), dtype=f32)
        parts["gains"] = spaces.Box(0.0, max(float(self.gains.max()), 1.0), (G,), dtype=f32)
        return parts

    def space(self, observation_format: str) -> spaces.Space:
        """Return the observation space.

        Parameters
        ----------
        observation_format : {"flat", "dict"}
            A float32 Box (``"flat"``) or a Dict of float32 Boxes (``"dict"``).

        Returns
        -------
        gymnasium.spaces.Space
            The space.
        """
        parts = self._part_spaces()
        if observation_format == "dict":
            return spaces.Dict(self._dict_spaces())
        low = np.concatenate([parts[k].low.ravel() for k in ("globals", "nodes", "adjacency")])
        high = np.concatenate([parts[k].high.ravel() for k in ("globals", "nodes", "adjacency")])
        return spaces.Box(low, high, dtype=np.float32)

    def names(self) -> list[str]:
        """Name every entry of the flat observation, e.g. ``"nodes[3].in_degree[1]"``.

        Returns
        -------
        list of str
            One name per entry, in order.
        """
        M, p = self.max_nodes, self.num_topologies
        out = [f"globals.{g}" for g in self.global_names]
        out += [f"nodes[{i}].{c}" for i in range(M) for c in self.node_columns]
        out += [f"adjacency[{k}][{i}][{j}]" for k in range(p) for i in range(M) for j in range(M)]
        return out

    def node_column_indices(self, column: str) -> np.ndarray:
        """Flat indices of one node column.

        Parameters
        ----------
        column : str
            A node column's name (:attr:`node_columns`).

        Returns
        -------
        ndarray of int, shape (max_nodes,)
            Its index in the flat observation, for every node.
        """
        c = self.node_columns.index(column)
        return self.nodes_offset + np.arange(self.max_nodes) * self.num_node_features + c

    def global_index(self, name: str) -> int:
        """Flat index of one global entry.

        Parameters
        ----------
        name : str
            A global entry's name (:attr:`global_names`).

        Returns
        -------
        int
            Its index in the flat observation.
        """
        return self.global_names.index(name)

    # values ---------------------------------------------------------------------------------
    def static_parts(self, system: SwitchedSystem, period: float) -> dict[str, np.ndarray]:
        """Return the parts of an observation that do not change during an episode (extras zero).

        Parameters
        ----------
        system : SwitchedSystem
            The scenario's system (at most ``max_nodes`` nodes, p topologies, state dimension n).
        period : float
            T.

        Returns
        -------
        dict of str to ndarray
            float32 ``globals``, ``nodes``, ``adjacency`` (with the topology axis padded to
            ``max_topologies``), ``node_mask``, ``topology_mask``, ``dwell``, ``A``, ``coupling`` and ``gains``.
        """
        M, p, P = self.max_nodes, self.num_topologies, self.max_topologies
        N = system.num_nodes
        gs, cs = self.features.global_slices, self.features.column_slices
        glob = np.zeros(self.num_globals)
        glob[gs["num_nodes_frac"]] = N / M
        glob[gs["log_period"]] = math.log(period)
        glob[gs["r"]] = system.r
        glob[gs["dwell"]] = system.dwell
        glob[gs["A"]] = system.A.ravel()
        glob[gs["coupling"]] = system.coupling.ravel()
        glob[gs["gains"]] = self.gains
        adj = system.adjacency
        nodes = np.zeros((M, self.num_node_features))
        nodes[:N, cs["mask"]] = 1.0
        nodes[:N, cs["in_degree"]] = adj.sum(axis=2).T
        nodes[:N, cs["out_degree"]] = adj.sum(axis=1).T
        if self.spectral_features:
            nodes[:N, cs["avg_speed"]] = average_speeds(system, self.gains)
        adjacency = np.zeros((P, M, M))
        adjacency[:p, :N, :N] = adj
        mask = np.zeros(M)
        mask[:N] = 1.0
        topology_mask, dwell = np.zeros(P), np.zeros(P)
        topology_mask[:p] = 1.0
        dwell[:p] = system.dwell
        f32 = np.float32
        return {
            "globals": glob.astype(f32),
            "nodes": nodes.astype(f32),
            "adjacency": adjacency.astype(f32),
            "node_mask": mask.astype(f32),
            "topology_mask": topology_mask.astype(f32),
            "dwell": dwell.astype(f32),
            "A": system.A.astype(f32),
            "coupling": system.coupling.astype(f32),
            "gains": self.gains.astype(f32),
        }

    def flatten(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        """Return the flat observation of the parts.

        Parameters
        ----------
        parts : dict of str to ndarray
            As :meth:`static_parts` gives them.

        Returns
        -------
        ndarray of float32, shape (size,)
            ``concat(globals, nodes.ravel(), adjacency[:p].ravel())``.
        """
        adjacency = parts["adjacency"][: self.num_topologies]
        return np.concatenate([parts["globals"], parts["nodes"].ravel(), adjacency.ravel()])
