"""``pin_env/PinningBudget-v0``: pin k nodes one at a time; each step's reward is the decrease of b."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from pin_env.checks import check_int, check_nonneg
from pin_env.core.parallel import one_blas_thread
from pin_env.core.ranking import best_pinning_set, rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning
from pin_env.envs.actions import GridActions
from pin_env.envs.common import PinningEnvBase, single_real_pin
from pin_env.envs.layout import BUDGET_EXTRAS
from pin_env.envs.pool import PreparedScenario, ScenarioSource
from pin_env.envs.render import Pins
from pin_env.errors import ValidationError

__all__ = ["PRECOMPUTE_SETS", "PinningBudgetEnv"]

#: If at most this many sets of 1..k nodes exist, all their speeds are computed when a
#: scenario is prepared (one batched call); otherwise each set's b is computed the first
#: time an episode reaches it and memoised with the scenario.
PRECOMPUTE_SETS = 512


class PinningBudgetEnv(PinningEnvBase):
    """Pin k nodes one at a time with one gain; each step's reward is the decrease of b.

    ## Description

    A budget of k pinned nodes, chosen one per step, each pinned with the same gain
    w. After every pick the pinned set S grows by one node; the reward is how much
    the pick lowered the synchronization speed b (smaller b is faster), so the
    return of an episode is b(unpinned) − b(final set). The scenarios, the
    observation and the exact speeds are those of `pin_env/Pinning-v0`.

    ## Action Space

    `Discrete(max_nodes)`: the next node to pin. A node that is already pinned, or
    a padded node (index ≥ N), pins nothing (`invalid_action="noop"`: the step's
    reward is 0 − nothing changes, `info["valid"] = False`, and the pick still
    counts against the budget) or raises (`invalid_action="raise"`).
    `action_masks()` (bool) and `info["action_mask"]` (int8, what
    `action_space.sample(mask=...)` takes) forbid both.

    ## Observation Space

    The layout of `pin_env/Pinning-v0` (float32 `Box`, or `Dict` with
    `observation_format="dict"`) with the gain grid replaced by the one gain w,
    plus a global entry `picks_left` ((k − picks made) / k) after the gain grid
    and a node column `pinned` (1 for a pinned node) after the per-node features.

    ## Rewards

    * `reward="speed"` (default): step t gives b(S_{t−1}) − b(S_t), with b(S_0) the
      unpinned system's b; the return is b(unpinned) − b(S_k).
    * `reward="regret"`: the same, and the last step also adds b* − b(unpinned),
      so that the return is b* − b(S_k) ≤ 0 (the last reward is computed as that
      return less the rewards given before it, so that the rewards summed in order
      never exceed 0 where b(S_k) ≥ b*), where b* is the best k-set's b
      (:func:`pin_env.core.ranking.best_pinning_set`: exact when C(N, k) ≤ 5000,
      else greedy, see `info["oracle_exact"]`), computed at reset.
    * Both subtract `gain_cost · w` per valid pick.

    `info` (the keys of `pin_env/Pinning-v0`, the same at reset and every step):
    `nodes` (int64, shape (k,): pinned so far in pick order, padded with -1),
    `gains` (float64, (k,)), `speed` (b of the set), `synchronizes`, `valid`,
    `pick` (int64: this step's node, -1 at reset), `num_nodes`, `period`,
    `node_mask`, `action_mask`; with `oracle_in_info=True` also `oracle_nodes`,
    `oracle_gains` ((k,)), `oracle_speed`, `oracle_exact` (bool).

    ## Starting State

    As `pin_env/Pinning-v0`; nothing pinned. When a scenario is prepared, b of
    every set of 1…k nodes is computed in one batched core call if there are at
    most `PRECOMPUTE_SETS` (512) such sets; otherwise each set's b is computed
    when an episode first reaches it and cached with the scenario.

    ## Episode End

    `terminated=True` after k steps; never truncated.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> env = gym.make("pin_env:pin_env/PinningBudget-v0", scenario="paper-system-1", k=2)
    >>> obs, info = env.reset(seed=0)
    >>> obs, r1, terminated, truncated, info = env.step(1)
    >>> obs, r2, terminated, truncated, info = env.step(3)
    >>> info["nodes"], terminated
    (array([1, 3]), True)

    ```

    All the arguments of `pin_env/Pinning-v0` except `action_format`, and:

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | `k` | 2 | number of picks (1 ≤ k ≤ the smallest N) |
    | `gain` | the middle entry of the gain grid (index (G − 1) // 2) | w of every pinned node |

    ## Version History

    * v0: initial version.
    """

    _extras = BUDGET_EXTRAS

    def __init__(self, scenario: object = None, *, k: int = 2, gain: float | None = None, **options: Any):
        """Make the environment (the Arguments tables above have every argument and its default).

        Parameters
        ----------
        scenario : str or dict, optional
            A packaged name, a file path, a scenario dict, or a generator spec.
        k : int
            The number of picks, 1 ≤ k ≤ the smallest N.
        gain : float, optional
            w of every pinned node (default the middle entry of the gain grid).
        **options
            The shared arguments of ``pin_env/Pinning-v0`` (:class:`~pin_env.envs.common.EnvOptions`).
        """
        self._gain_arg = gain
        super().__init__(scenario, **options)
        self.k = check_int(k, "k", 1, self._source.min_nodes)
        self.actions = GridActions(self.max_nodes, 1, "discrete")
        self.action_space = self.actions.space
        self._pinned_idx = self._layout.node_column_indices("pinned")
        self._picks_idx = self._layout.global_index("picks_left")
        self._chosen: list[int] = []
        self._picks = 0
        self._speed = 0.0
        self._returned = 0.0

    def _feature_gains(self, source: ScenarioSource) -> tuple[float, ...]:
        grid = source.gains
        self.gain = grid[(len(grid) - 1) // 2] if self._gain_arg is None else check_nonneg(self._gain_arg, "gain")
        return (self.gain,)

    # --- tables -------------------------------------------------------------------------------
    def _prepare_tables(self, entry: PreparedScenario) -> None:
        N = entry.num_nodes
        if sum(math.comb(N, j) for j in range(1, self.k + 1)) <= PRECOMPUTE_SETS:  # counted before listing
            subsets = [s for j in range(1, self.k + 1) for s in itertools.combinations(range(N), j)]
            # every set an episode can reach, in one batched core call
            w = np.zeros((len(subsets), N))
            for row, subset in enumerate(subsets):
                w[row, list(subset)] = self.gain
            speeds = sync_speeds(entry.system, w, entry.period, n_jobs=self.n_jobs)
            entry.tables["sets"] = {s: float(b) for s, b in zip(subsets, speeds, strict=True)}
        else:
            singles = rank_pinnings(entry.system, entry.period, [self.gain], n_jobs=self.n_jobs).speeds[:, 0]
            entry.tables["sets"] = {(i,): float(b) for i, b in enumerate(singles)}

    def _set_speed(self, nodes: tuple[int, ...]) -> float:
        """B of pinning ``nodes`` (sorted) with gain w each; memoised per scenario."""
        e = self._entry
        memo = e.tables["sets"]
        speed = memo.get(nodes)
        if speed is None:
            w = np.zeros((1, e.num_nodes))
            w[0, list(nodes)] = self.gain
            with one_blas_thread():
                speed = memo[nodes] = float(sync_speeds(e.system, w, e.period)[0])
        return speed

    def _oracle(self) -> dict[str, Any]:
        e = self._entry
        oracle = e.tables.get("oracle")
        if oracle is None:
            with one_blas_thread():
                res = best_pinning_set(e.system, e.period, self.k, self.gain, n_jobs=self.n_jobs)
            oracle = e.tables["oracle"] = {
                "nodes": list(res.pinning.nodes),
                "gains": list(res.pinning.gains),
                "speed": res.speed,
                "exact": res.exact,
            }
        return oracle

    def _add_oracle(self, info: dict) -> None:
        super()._add_oracle(info)
        info["oracle_exact"] = np.bool_(self._oracle()["exact"])

    @property
    def _info_slots(self) -> int:
        return self.k

    def _reset_info_extra(self) -> dict[str, Any]:
        return {"pick": np.int64(-1)}

    # --- episode -----------------------------------------------------------------------------
    def _begin_episode(self) -> None:
        self._chosen = []
        self._picks = 0
        self._speed = self._entry.unpinned_speed
        self._returned = 0.0  # the rewards given so far this episode, summed in order
        if self.reward_mode == "regret":
            self._oracle()

    def _mask_now(self) -> np.ndarray:
        mask = self._entry.node_mask.copy()
        mask[self._chosen] = False
        return mask

    def _action_mask(self) -> np.ndarray:
        return self._mask_now()

    def action_masks(self) -> np.ndarray:
        """Return the valid actions as a bool array (sb3-contrib MaskablePPO): real nodes not yet pinned."""
        if self._entry is None:
            raise ValidationError("action_masks", "a call before reset()", "reset() first")
        return self._mask_now()

    def _observation(self):
        return self._mark(super()._observation(), self._chosen, self._picks)

    def _mark(self, obs, chosen: list[int], picks: int):
        """Write the episode's state (pinned nodes, picks left) into a static observation."""
        left = (self.k - picks) / self.k
        if self.observation_format == "flat":
            obs[self._pinned_idx[chosen]] = 1.0
            obs[self._picks_idx] = left
        else:
            obs["nodes"][chosen, -1] = 1.0
            obs["globals"][self._picks_idx] = left
        return obs

    def observe(self, system, period):
        """Return the first observation of an episode on ``(system, period)``.

        The first observation of an episode on ``(system, period)`` (nothing pinned, k picks left);
        see :meth:`PinningEnvBase.observe`.

        Parameters
        ----------
        system : SwitchedSystem
            The system (at most ``max_nodes`` nodes, the layout's p and n).
        period : float
            T.
        """
        return self._mark(super().observe(system, period), [], 0)

    def _mask_for_nodes(self, node_mask: np.ndarray) -> np.ndarray:
        return node_mask.copy()

    def pinning_of(self, action: object, num_nodes: int) -> Pinning:
        """Return the one-node pinning a first pick ``action`` means.

        The one-node pinning (gain w) a first pick ``action`` means on a scenario with ``num_nodes``
        real nodes (``Pinning.none()`` for a padded node).

        Parameters
        ----------
        action : int
            A first pick.
        num_nodes : int
            N.
        """
        node, _ = self.actions.decode(action)
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        return Pinning.single(node, self.gain) if node < N else Pinning.none()

    def action_of(self, pinning: Pinning, num_nodes: int) -> np.ndarray:
        """Return the pick of the one node of ``pinning``.

        The pick of the one node of ``pinning`` (its gain must be the environment's w), a 0-d int64
        array; the inverse of :meth:`pinning_of`.

        Parameters
        ----------
        pinning : Pinning
            One real node, at the environment's gain w.
        num_nodes : int
            N.
        """
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node, gain = single_real_pin(pinning, N)
        if abs(gain - self.gain) > 1e-12 * max(1.0, self.gain):
            raise ValidationError("pinning.gains", gain, f"this environment's gain w = {self.gain}")
        return self.actions.encode(node, 0)

    def step(self, action: object):
        """Pin the action's node (one pick of the budget); Gymnasium's ``step``."""
        self._check_running()
        node, _ = self.actions.decode(action)
        e = self._entry
        valid = node < e.num_nodes and node not in self._chosen
        before = self._speed
        if valid:
            self._chosen.append(node)
            after = self._set_speed(tuple(sorted(self._chosen)))
            gain = self.gain
        elif self.invalid_action == "raise":
            why = "already pinned" if node in self._chosen else f"padding (N = {e.num_nodes})"
            raise ValidationError("action", node, f"a real node that is not pinned yet (node {node} is {why})")
        else:
            after, gain = before, 0.0
        self._picks += 1
        self._speed = after
        terminated = self._picks >= self.k
        reward = before - after - self.gain_cost * gain
        if terminated and self.reward_mode == "regret":
            # The last reward closes the return to b* − b(S_k) − Σ costs, so that the rewards summed in
            # order give it up to one rounding and never exceed 0 when b(S_k) ≥ b* (rounding is
            # monotone); adding b* − b(unpinned) to the telescoped steps gave +5.6e-17 where b(S_k) = b*.
            costs = self.gain_cost * self.gain * len(self._chosen)  # w for each valid pick
            reward = (self._oracle()["speed"] - after - costs) - self._returned
        self._returned += reward
        self._done = terminated
        gains = [self.gain] * len(self._chosen)
        self._last = Pins(list(self._chosen), gains, after)
        info = self._info(list(self._chosen), gains, after, valid, pick=np.int64(node))
        return self._observation(), float(reward), terminated, False, info

    def _render_lines(self) -> list[str]:
        return [f"budget k = {self.k}, gain w = {self.gain:.4g}, picks made {self._picks}, pinned {self._chosen}"]
