"""``pin_env/Pinning-v0``: pin one node with one gain; the reward is −b."""

from __future__ import annotations

from typing import Any

import numpy as np

from pin_env.checks import check_choice, check_int, short_repr
from pin_env.core.ranking import rank_pinnings
from pin_env.core.system import Pinning
from pin_env.envs.actions import ACTION_FORMATS, GridActions, grid_index
from pin_env.envs.common import PinningEnvBase, single_real_pin
from pin_env.envs.pool import PreparedScenario
from pin_env.envs.render import Pins
from pin_env.errors import ValidationError

__all__ = ["PinningEnv"]


class PinningEnv(PinningEnvBase):
    """Pin one node of a switched multi-agent system with one gain; the reward is −b.

    ## Description

    One decision per episode: which node of a periodically switched multi-agent
    system to pin, and with which gain from a grid, so that the system synchronizes
    fastest. A scenario (N agents with states in R^n, p topologies switched in turn
    within a period T, node dynamics A, inner coupling Λ, coupling strength r) is
    drawn at reset; the agent picks node i and gain w; the reward is the exact
    synchronization speed of the pinned system, negated: −b with
    b = ln ρ(R)/T, where R is the one-period transition matrix of
    e' = (I_N ⊗ A − (r L(t) + W) ⊗ Λ) e (Zhang, Liu, Yu and Jalili, arXiv 2405.18712).
    Smaller b is faster; b < 0 means the pinned system synchronizes.

    ## Action Space

    `MultiDiscrete([max_nodes, G])` (default) or, with `action_format="discrete"`,
    `Discrete(max_nodes * G)` (for DQN):

    | Num | Action | Values |
    |-----|--------|--------|
    | 0 | node i to pin (0-based) | 0 … max_nodes − 1; nodes ≥ N are padding (masked) |
    | 1 | gain index g into the gain grid | 0 … G − 1 |

    The flat action a means node a // G, gain a % G. Choosing a padded node
    (i ≥ N) pins nothing (`invalid_action="noop"`, b of the unpinned system,
    `info["valid"] = False`) or raises (`invalid_action="raise"`). An action outside
    the space raises `ValidationError`. `action_masks()` (bool, for sb3-contrib's
    MaskablePPO) marks the real nodes: for MultiDiscrete the node mask followed by
    the gain mask in one flat array, for Discrete one entry per flat action.
    `info["action_mask"]` is what `env.action_space.sample(mask=...)` takes: int8,
    and for MultiDiscrete a tuple `(node_mask, gain_mask)`.

    ## Observation Space

    A float32 `Box` with finite bounds (`observation_format="flat"`, the default)
    or a `Dict` with keys `globals`, `nodes` (max_nodes, F), `adjacency`
    (max_topologies, max_nodes, max_nodes), `node_mask`, and the raw scenario with a
    topology axis: `topology_mask` (max_topologies), `dwell` (max_topologies), `A` and
    `coupling` (n × n), `gains` (G) (`"dict"`, for graph networks). The
    flat vector is `globals`, then `nodes` row by row, then `adjacency`:

    | Part | Entries | Meaning |
    |------|---------|---------|
    | globals | 1 | N / max_nodes |
    | globals | 1 | ln T |
    | globals | 1 | r |
    | globals | p | dwell fractions f_k |
    | globals | n² | A, row-major |
    | globals | n² | Λ, row-major |
    | globals | G | the gain grid |
    | nodes (per node) | 1 | mask: 1 for a real node, 0 for padding |
    | nodes (per node) | p | in-degree in topology k (weighted row sum of Adj_k) |
    | nodes (per node) | p | out-degree in topology k (weighted column sum) |
    | nodes (per node) | G | average-system speed b̄_i at gain g (if `spectral_features`, default on) |
    | adjacency | p·max_nodes² | Adj_k[i][j] > 0: node i listens to node j in topology k |

    The observation carries everything the reward depends on. `env.unwrapped.layout`
    names every entry (`layout.names()`). The average-system speeds b̄_i are on by
    default: they cost one small eigenvalue problem per node and gain (cached with
    the scenario), they are the T → 0 limit of the true ranking (the paper's
    Theorems 2 and 3), and they make the problem learnable by small MLPs; turn
    them off (`spectral_features=False`) to make the policy infer influence from
    the graphs alone.

    ## Rewards

    * `reward="speed"` (default): −b of the chosen pinning at the episode's T.
    * `reward="regret"`: b* − b ≤ 0, with b* the best b over all N·G actions,
      computed at reset (0 for the best action).
    * Both subtract `gain_cost · w` (default 0).

    `info` has the same keys at reset and after the step, all numpy values:
    `num_nodes` (int64), `period` (float64), `nodes` (int64, shape (1,): the
    pinned node, -1 at reset and after a no-op), `gains` (float64, (1,); 0 when
    nothing is pinned), `speed` (float64: b of what is pinned, the unpinned b at
    reset), `synchronizes` (bool: b < 0), `valid` (bool), `node_mask` (bool,
    (max_nodes,): the real nodes), `action_mask` (see above), and with
    `oracle_in_info=True` also `oracle_nodes`, `oracle_gains` (shape (1,)) and
    `oracle_speed` (b*). `pin_env.envs.common.info_pinning(info)` gives the
    `Pinning` back; docs/environments.md has the table.

    ## Starting State

    A scenario from `scenario` (see the Arguments), drawn with `self.np_random`:
    the same seed gives the same scenario, observation and reward. Generated
    scenarios come from a pool (see `pool_size`).

    ## Episode End

    One step: `terminated=True` after the decision; never truncated. Stepping
    again before `reset()` raises.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> env = gym.make("pin_env:pin_env/Pinning-v0", scenario="paper-system-1")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([1, 0]))
    >>> round(reward, 4), info["nodes"], terminated, truncated
    (0.143, array([1]), True, False)

    ```

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | `scenario` | `DEFAULT_SCENARIO` | a packaged name, a file path, a scenario dict, or a generator spec |
    | `action_format` | `"multi_discrete"` | or `"discrete"` |
    | `period` | `None` | override T: a number, `{"uniform": [lo, hi]}` or `{"log_uniform": [lo, hi]}` |
    | `gains` | `None` | override the gain grid (list of gains ≥ 0) |
    | `max_nodes` | largest N of the scenario | pad to this many nodes |
    | `max_topologies` | p of the scenario | pad the `"dict"` observation's topology axis to this many |
    | `pool_size` | 256 | distinct generated scenarios cycled through; 0: a fresh one every reset |
    | `n_jobs` | 1 | processes per scenario ranking: 1 serial, None automatic, k, -1 all cores |
    | `observation_format` | `"flat"` | or `"dict"` |
    | `spectral_features` | `True` | include b̄_i per node and gain |
    | `reward` | `"speed"` | or `"regret"` |
    | `gain_cost` | 0.0 | subtract gain_cost · w |
    | `oracle_in_info` | `False` | add the oracle's best pinning and b* to `info` |
    | `invalid_action` | `"noop"` | or `"raise"`, for padded nodes |
    | `render_mode` | `None` | `"ansi"` or `"rgb_array"` |

    `n_jobs=1` suits vector envs, which already run one process per env (and
    daemonic vector-env workers always compute serially); a single env on large
    scenarios (N ≳ 50) can use `n_jobs=None` or -1 (see `pin_env.core.parallel`).

    `DEFAULT_SCENARIO` (`pin_env.envs.DEFAULT_SCENARIO`) is the generator spec
    `{"family": "erdos_renyi", "num_nodes": 10, "num_topologies": 4, "edge_prob": 0.3,
    "directed": true, "period": {"log_uniform": [0.5, 10.0]}, "gains": [1.0, 5.0, 10.0]}`;
    a packaged name is e.g. `"paper-system-1"`. The generator spec keys are in
    docs/environments.md and :mod:`pin_env.scenarios.generate`.

    ## Version History

    * v0: initial version.
    """

    def __init__(self, scenario: object = None, *, action_format: str = "multi_discrete", **options: Any):
        """Make the environment (the Arguments table above has every argument and its default).

        Parameters
        ----------
        scenario : str or dict, optional
            A packaged name, a file path, a scenario dict, or a generator spec (default ``DEFAULT_SCENARIO``).
        action_format : {"multi_discrete", "discrete"}
            ``MultiDiscrete([max_nodes, G])`` or ``Discrete(max_nodes · G)``.
        **options
            The shared arguments (:class:`~pin_env.envs.common.EnvOptions`): ``period``, ``gains``,
            ``max_nodes``, ``max_topologies``, ``pool_size``, ``n_jobs``, ``observation_format``,
            ``spectral_features``, ``reward``, ``gain_cost``, ``oracle_in_info``, ``invalid_action``,
            ``render_mode``.
        """
        self.action_format = check_choice(action_format, "action_format", ACTION_FORMATS)
        super().__init__(scenario, **options)
        self.gains = tuple(self._source.gains)
        self.actions = GridActions(self.max_nodes, len(self.gains), self.action_format)
        self.action_space = self.actions.space

    # --- tables -------------------------------------------------------------------------------
    def _prepare_tables(self, entry: PreparedScenario) -> None:
        ranking = rank_pinnings(entry.system, entry.period, self.gains, n_jobs=self.n_jobs)
        entry.tables["speeds"] = ranking.speeds  # (N, G): b of node i with gain g
        entry.tables["best"] = ranking.best_index
        entry.tables["mask"] = self._mask_for_nodes(entry.node_mask)

    def _mask_for_nodes(self, node_mask: np.ndarray) -> np.ndarray:
        return self.actions.mask(node_mask)

    def _oracle(self) -> dict[str, Any]:
        e = self._entry
        a, g = e.tables["best"]
        return {"nodes": [int(a)], "gains": [self.gains[g]], "speed": float(e.tables["speeds"][a, g])}

    def _action_mask(self) -> np.ndarray:
        return self._entry.tables["mask"]

    def _sampler_mask(self, mask: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
        return self.actions.sampler_mask(mask)

    def action_masks(self) -> np.ndarray:
        """Return the valid actions as a bool array (sb3-contrib MaskablePPO): real nodes, every gain.

        Returns
        -------
        ndarray of bool
            One entry per flat action, or the node mask then the gain mask (MultiDiscrete).
        """
        if self._entry is None:
            raise ValidationError("action_masks", "a call before reset()", "reset() first")
        return self._entry.tables["mask"].copy()

    # --- actions ---------------------------------------------------------------------------------
    def pinning_of(self, action: object, num_nodes: int) -> Pinning:
        """Return the pinning ``action`` means on a scenario with ``num_nodes`` real nodes.

        Parameters
        ----------
        action : int or ndarray
            An action of the action space.
        num_nodes : int
            N.

        Returns
        -------
        Pinning
            One node and its gain; ``Pinning.none()`` for a padded node (the no-op of ``invalid_action="noop"``).
        """
        node, g = self.actions.decode(action)
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        return Pinning.single(node, self.gains[g]) if node < N else Pinning.none()

    def action_of(self, pinning: Pinning, num_nodes: int) -> np.ndarray:
        """Return the action that pins ``pinning``: the inverse of :meth:`pinning_of`.

        Parameters
        ----------
        pinning : Pinning
            One real node and a gain of the grid.
        num_nodes : int
            N.

        Returns
        -------
        ndarray of int64
            ``[node, gain index]``, or a 0-d array for ``action_format="discrete"``.
        """
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node, gain = single_real_pin(pinning, N)
        return self.actions.encode(node, grid_index(gain, self.gains))

    def step(self, action: object):
        """Pin the action's node with its gain and end the episode; Gymnasium's ``step``."""
        self._check_running()
        node, g = self.actions.decode(action)
        e = self._entry
        valid = node < e.num_nodes
        if valid:
            speed = float(e.tables["speeds"][node, g])
            gain = self.gains[g]
            nodes, gains = [node], [gain]
        elif self.invalid_action == "raise":
            raise ValidationError(
                "action", short_repr(action), f"a real node: index < N = {e.num_nodes} (nodes ≥ N are padding)"
            )
        else:
            speed, gain, nodes, gains = e.unpinned_speed, 0.0, [], []
        reward = self._reward(speed, gain)
        self._done = True
        self._last = Pins(list(nodes), list(gains), speed)
        return self._observation(), reward, True, False, self._info(nodes, gains, speed, valid)

    def _render_lines(self) -> list[str]:
        e = self._entry
        speeds = e.tables["speeds"]
        a, g = e.tables["best"]
        rows = ["b of every action (node x gain):", "node  " + "  ".join(f"w={w:<8.4g}" for w in self.gains)]
        for i in range(e.num_nodes):
            mark = "  <- best" if i == a else ""
            rows.append(f"{i:4d}  " + "  ".join(f"{speeds[i, j]:+10.5f}" for j in range(len(self.gains))) + mark)
        rows.append(f"best: node {a}, w = {self.gains[g]:.4g}, b* = {speeds[a, g]:+.6f}")
        return rows
