"""``pin_env/PinningContinuous-v0``: a continuous action picks the node (by bins) and the gain (log scale)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pin_env.checks import check_int, short_repr
from pin_env.core.batched import SingleNodeSpeeds
from pin_env.core.parallel import one_blas_thread
from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning
from pin_env.envs.actions import ContinuousActions
from pin_env.envs.common import PinningEnvBase, single_real_pin
from pin_env.envs.pool import PreparedScenario
from pin_env.envs.render import Pins
from pin_env.errors import ValidationError

#: Most gains in ``gain_levels`` and ``oracle_grid`` (each is ranked exactly at every reset).
MAX_GAIN_GRID = 1000

__all__ = ["PinningContinuousEnv"]


class PinningContinuousEnv(PinningEnvBase):
    """Pin one node with a continuous action (node by bins, gain on a log scale); the reward is −b.

    ## Description

    `pin_env/Pinning-v0` with a continuous action, for SAC, TD3 and PPO: one
    decision per episode, the node and the gain w in [w_min, w_max]; the reward is
    −b, the exact synchronization speed of the pinned system at that gain.

    ## Action Space

    `Box(-1, 1, (2,), float32)`:

    | Num | Action | Mapping |
    |-----|--------|---------|
    | 0 | node | node = min(⌊(a₀ + 1)/2 · N⌋, N − 1): N equal bins over the scenario's real nodes |
    | 1 | gain | w = exp(ln w_min + (a₁ + 1)/2 · (ln w_max − ln w_min)) (log scale) |

    Every action in the box is valid (the bins cover only real nodes, so padding is
    never chosen and there is no action mask). An action outside the box, or not
    finite, raises `ValidationError`. With `gain_levels=L` the gain is snapped to
    the nearest of L log-spaced levels in [w_min, w_max] and b comes from the
    scenario's cached ranking table (fast); by default (`None`) b is computed
    exactly for the continuous w at every step (`pin_env.core.batched.SingleNodeSpeeds`:
    the scenario's exponent stack built once, memoised answers).

    ## Observation Space

    The layout of `pin_env/Pinning-v0`; its `gains` and `avg_speed` entries use the
    scenario's gain grid as reference gains.

    ## Rewards

    * `reward="speed"` (default): −b.
    * `reward="regret"`: b* − b, with b* the best b over the nodes and a grid of
      gains (the L levels if `gain_levels` is set, else `oracle_grid` log-spaced
      gains in [w_min, w_max]), computed at reset. Without `gain_levels` a
      continuous gain can beat the grid, so the regret can be slightly positive.
    * Both subtract `gain_cost · w`.

    `info`: the keys of `pin_env/Pinning-v0` (numpy values, the same at reset and
    after the step) except `action_mask`: `nodes`, `gains` (shape (1,)), `speed`,
    `synchronizes`, `valid` (always True), `num_nodes`, `period`, `node_mask`, and
    with `oracle_in_info=True` the oracle's `oracle_nodes`, `oracle_gains`,
    `oracle_speed`.

    ## Starting State

    As `pin_env/Pinning-v0`.

    ## Episode End

    One step: `terminated=True`; never truncated.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> env = gym.make("pin_env:pin_env/PinningContinuous-v0", scenario="paper-system-1")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(np.array([-0.4, 0.0], dtype=np.float32))
    >>> info["nodes"], round(float(info["gains"][0]), 4)
    (array([1]), 5.0)

    ```

    All the arguments of `pin_env/Pinning-v0` except `action_format` and
    `invalid_action`, and:

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | `gain_range` | [0.5, 50.0] | [w_min, w_max], 0 < w_min < w_max |
    | `gain_levels` | `None` | snap w to this many log-spaced levels (≥ 2) and use cached tables |
    | `oracle_grid` | 17 | gains in the oracle's grid when `gain_levels` is None |

    ## Version History

    * v0: initial version.
    """

    _excluded_options = ("invalid_action", "max_topologies")

    def __init__(
        self,
        scenario: object = None,
        *,
        gain_range: object = (0.5, 50.0),
        gain_levels: int | None = None,
        oracle_grid: int = 17,
        **options: Any,
    ):
        """Make the environment (the Arguments tables above have every argument and its default).

        Parameters
        ----------
        scenario : str or dict, optional
            A packaged name, a file path, a scenario dict, or a generator spec.
        gain_range : tuple of float
            [w_min, w_max], 0 < w_min < w_max.
        gain_levels : int, optional
            Snap w to this many log-spaced levels (≥ 2) and use cached tables.
        oracle_grid : int
            Gains in the oracle's grid when ``gain_levels`` is None.
        **options
            The shared arguments of ``pin_env/Pinning-v0`` (:class:`~pin_env.envs.common.EnvOptions`)
            except ``invalid_action`` and ``max_topologies``.
        """
        try:
            lo, hi = (float(x) for x in gain_range)  # type: ignore[union-attr]
        except (TypeError, ValueError, OverflowError):
            raise ValidationError(
                "gain_range", short_repr(gain_range), "[w_min, w_max] with 0 < w_min < w_max"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ValidationError("gain_range", short_repr(gain_range), "[w_min, w_max] with 0 < w_min < w_max")
        self.gain_range = (lo, hi)
        self.gain_levels = None if gain_levels is None else check_int(gain_levels, "gain_levels", 2, MAX_GAIN_GRID)
        self.oracle_grid = check_int(oracle_grid, "oracle_grid", 2, MAX_GAIN_GRID)
        self.actions = ContinuousActions(self.gain_range, self.gain_levels)
        self._levels = self.actions.levels
        super().__init__(scenario, invalid_action="noop", **options)
        self.action_space = self.actions.space

    # --- tables -------------------------------------------------------------------------------
    def _prepare_tables(self, entry: PreparedScenario) -> None:
        if self._levels is not None:
            entry.tables["levels"] = rank_pinnings(entry.system, entry.period, self._levels, n_jobs=self.n_jobs)

    def _oracle(self) -> dict[str, Any]:
        e = self._entry
        ranking = e.tables.get("levels", e.tables.get("oracle"))
        if ranking is None:
            grid = np.geomspace(*self.gain_range, self.oracle_grid)
            with one_blas_thread():
                ranking = e.tables["oracle"] = rank_pinnings(e.system, e.period, grid, n_jobs=self.n_jobs)
        best = ranking.best
        return {"nodes": list(best.nodes), "gains": list(best.gains), "speed": ranking.best_speed}

    def _begin_episode(self) -> None:
        if self.reward_mode == "regret":
            self._oracle()

    # --- actions ---------------------------------------------------------------------------------
    def decode(self, action: object) -> tuple[int, float]:
        """Return the node and gain of a continuous action for the current scenario.

        Parameters
        ----------
        action : array_like of float, shape (2,)
            An action in [-1, 1]².

        Returns
        -------
        tuple
            ``(node, gain)``.
        """
        return self.actions.decode(action, self._entry.num_nodes)

    def pinning_of(self, action: object, num_nodes: int) -> Pinning:
        """Return the pinning ``action`` means on a scenario with ``num_nodes`` real nodes.

        Parameters
        ----------
        action : array_like of float, shape (2,)
            A point of the action box.
        num_nodes : int
            The scenario's number of real nodes N (the node bins cover them).

        Returns
        -------
        Pinning
            One node and its gain.
        """
        node, gain = self.actions.decode(action, check_int(num_nodes, "num_nodes", 1, self.max_nodes))
        return Pinning.single(node, gain)

    def action_of(self, pinning: Pinning, num_nodes: int) -> np.ndarray:
        """Return a float32 action that pins ``pinning``: the inverse of :meth:`pinning_of`.

        Parameters
        ----------
        pinning : Pinning
            One real node, a gain in [w_min, w_max].
        num_nodes : int
            N.

        Returns
        -------
        ndarray of float32, shape (2,)
            The node's bin centre and the gain's log-scale position (the nearest level with
            ``gain_levels``); the inverse up to float32 rounding of the gain (relative ~1e-6).
        """
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node, gain = single_real_pin(pinning, N)
        return self.actions.encode(node, gain, N)

    def step(self, action: object):
        """Pin the action's node with its gain and end the episode; Gymnasium's ``step``."""
        self._check_running()
        node, gain = self.decode(action)
        e = self._entry
        if self._levels is not None:
            speed = float(e.tables["levels"].speeds[node, self.actions.level_of(gain)])
        else:
            exact = e.tables.get("exact")
            if exact is None:
                exact = e.tables["exact"] = SingleNodeSpeeds(e.system, e.period)
            # BLAS threads: SingleNodeSpeeds answers only for matrices of size m ≤ batched.MAX_FULL_SIZE (48),
            # below the sizes where BLAS starts a second thread, so it runs without the limit context (~10 µs,
            # 7 % of a step); every larger (or declined) system goes through the core inside one_blas_thread()
            speed = exact.log_rho(node, gain) / e.period
            if math.isnan(speed):  # declined by the batched kernel: the core's own path
                w = np.zeros((1, e.num_nodes))
                w[0, node] = gain
                with one_blas_thread():
                    speed = float(sync_speeds(e.system, w, e.period)[0])
        reward = self._reward(speed, gain)
        self._done = True
        self._last = Pins([node], [gain], speed)
        return self._observation(), reward, True, False, self._info([node], [gain], speed, True)

    def _render_lines(self) -> list[str]:
        lo, hi = self.gain_range
        return [f"gain range [{lo:.4g}, {hi:.4g}]" + (f", {self.gain_levels} levels" if self.gain_levels else "")]
