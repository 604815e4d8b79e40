"""``pin_env/PinningContinuous-v0``: a continuous action picks the node (by bins) and the gain (log scale)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from pin_env.core.batched import SingleNodeSpeeds
from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning, describe_value
from pin_env.envs.common import (
    DEFAULT_POOL_SIZE,
    PinningEnvBase,
    PreparedScenario,
    check_int,
    one_blas_thread,
    single_real_pin,
)
from pin_env.errors import ValidationError

#: Most gains in ``gain_levels`` and ``oracle_grid`` (each is ranked exactly at every reset).
MAX_GAIN_GRID = 1000

__all__ = ["PinningContinuousEnv"]


class PinningContinuousEnv(PinningEnvBase):
    """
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

    def __init__(
        self,
        scenario: object = None,
        *,
        gain_range: object = (0.5, 50.0),
        gain_levels: int | None = None,
        oracle_grid: int = 17,
        period: object = None,
        gains: object = None,
        max_nodes: int | None = None,
        pool_size: int = DEFAULT_POOL_SIZE,
        n_jobs: int | None = 1,
        observation_format: str = "flat",
        spectral_features: bool = True,
        reward: str = "speed",
        gain_cost: float = 0.0,
        oracle_in_info: bool = False,
        render_mode: str | None = None,
    ):
        try:
            lo, hi = (float(x) for x in gain_range)  # type: ignore[union-attr]
        except (TypeError, ValueError, OverflowError):
            raise ValidationError(
                "gain_range", describe_value(gain_range), "[w_min, w_max] with 0 < w_min < w_max"
            ) from None
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise ValidationError("gain_range", describe_value(gain_range), "[w_min, w_max] with 0 < w_min < w_max")
        self.gain_range = (lo, hi)
        self.gain_levels = None if gain_levels is None else check_int(gain_levels, "gain_levels", 2, MAX_GAIN_GRID)
        self.oracle_grid = check_int(oracle_grid, "oracle_grid", 2, MAX_GAIN_GRID)
        self._log_lo, self._log_span = math.log(lo), math.log(hi) - math.log(lo)
        self._levels = None if self.gain_levels is None else np.geomspace(lo, hi, self.gain_levels)
        super().__init__(
            scenario,
            period=period,
            gains=gains,
            max_nodes=max_nodes,
            pool_size=pool_size,
            n_jobs=n_jobs,
            observation_format=observation_format,
            spectral_features=spectral_features,
            reward=reward,
            gain_cost=gain_cost,
            oracle_in_info=oracle_in_info,
            invalid_action="noop",
            render_mode=render_mode,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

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
        """(node, gain) of a continuous action for the current scenario."""
        return self._decode_for(action, self._entry.num_nodes)

    def _decode_for(self, action: object, N: int) -> tuple[int, float]:
        expected = "a finite float array of shape (2,) in [-1, 1]"
        try:
            a = np.asarray(action, dtype=float) if not isinstance(action, np.ndarray) else action
        except (TypeError, ValueError, OverflowError):
            raise ValidationError("action", describe_value(action), expected) from None
        if a.shape != (2,) or a.dtype.kind != "f" or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1.0):
            raise ValidationError("action", describe_value(action), expected)
        node = min(int((float(a[0]) + 1.0) / 2.0 * N), N - 1)
        u = (float(a[1]) + 1.0) / 2.0
        if self._levels is not None:
            level = int(round(u * (self.gain_levels - 1)))
            return node, float(self._levels[level])
        return node, float(math.exp(self._log_lo + u * self._log_span))

    def pinning_of(self, action: object, num_nodes: int) -> Pinning:
        """The pinning ``action`` means on a scenario with ``num_nodes`` real nodes."""
        node, gain = self._decode_for(action, check_int(num_nodes, "num_nodes", 1, self.max_nodes))
        return Pinning.single(node, gain)

    def action_of(self, pinning: Pinning, num_nodes: int) -> np.ndarray:
        """A float32 action that pins ``pinning`` (one real node, a gain in [w_min, w_max]): the node's
        bin centre and the gain's log-scale position (the nearest level with ``gain_levels``). The
        inverse of :meth:`pinning_of` up to float32 rounding of the gain (relative ~1e-6)."""
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node, gain = single_real_pin(pinning, N)
        lo, hi = self.gain_range
        if not lo * (1 - 1e-12) <= gain <= hi * (1 + 1e-12):
            raise ValidationError("pinning.gains", gain, f"a gain in gain_range [{lo:g}, {hi:g}]")
        u = min(1.0, max(0.0, (math.log(gain) - self._log_lo) / self._log_span))
        if self._levels is not None:
            u = int(np.argmin(np.abs(self._levels - gain))) / (self.gain_levels - 1)
        return np.array([(2 * node + 1) / N - 1, 2 * u - 1], dtype=np.float32)

    def step(self, action: object):
        self._check_running()
        node, gain = self.decode(action)
        e = self._entry
        if self._levels is not None:
            level = int(np.argmin(np.abs(self._levels - gain)))
            speed = float(e.tables["levels"].speeds[node, level])
        else:
            exact = e.tables.get("exact")
            if exact is None:
                exact = e.tables["exact"] = SingleNodeSpeeds(e.system, e.period)
            with one_blas_thread():
                speed = exact.log_rho(node, gain) / e.period
                if math.isnan(speed):  # declined by the batched kernel: the core's own path
                    w = np.zeros((1, e.num_nodes))
                    w[0, node] = gain
                    speed = float(sync_speeds(e.system, w, e.period)[0])
        reward = self._reward(speed, gain)
        self._done = True
        self._last = {"nodes": [node], "gains": [gain], "speed": speed, "synchronizes": speed < 0}
        return self._observation(), reward, True, False, self._info([node], [gain], speed, True)

    def _render_lines(self) -> list[str]:
        lo, hi = self.gain_range
        return [f"gain range [{lo:.4g}, {hi:.4g}]" + (f", {self.gain_levels} levels" if self.gain_levels else "")]
