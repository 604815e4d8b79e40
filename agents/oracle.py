"""The exact oracle: the analytic spectral-radius method of the paper."""

from __future__ import annotations

from collections.abc import Sequence

from typing_extensions import override

from pin_env.checks import check_gains
from pin_env.core.average import average_best
from pin_env.core.ranking import optimal_gain, rank_pinnings
from pin_env.core.system import Pinning, SwitchedSystem

from .base import Agent, register


@register("oracle")
class OracleAgent(Agent):
    """Exact enumeration: b = ln ρ(R)/T of every node and gain of the grid, the smallest wins.

    Ties go to the lowest node, then the lowest gain (as :func:`pin_env.core.ranking.rank_pinnings`).
    """

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        return rank_pinnings(system, period, gains).best


@register("oracle_continuous")
class ContinuousOracleAgent(Agent):
    """Exact node choice with a continuous gain in [min(grid), max(grid)].

    For every node, :func:`pin_env.core.ranking.optimal_gain` searches the gain interval
    (grid then bounded refinement); the node and gain with the smallest b win. The chosen
    gain is generally *not* in the grid, so its b can beat :class:`OracleAgent`'s.

    Parameters
    ----------
    grid : int
        Points of the gain search's initial grid (:func:`pin_env.core.ranking.optimal_gain`).
    """

    def __init__(self, grid: int = 17):
        self.grid = grid

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        grid = check_gains(gains)
        lo, hi = min(grid), max(grid)
        if hi == lo:
            return rank_pinnings(system, period, [hi]).best
        best = None
        for node in range(system.num_nodes):
            w, b = optimal_gain(system, node, period, lo, hi, grid=self.grid)
            if best is None or b < best[2]:
                best = (node, w, b)
        return Pinning.single(best[0], best[1])


@register("average_system")
class AverageSystemAgent(Agent):
    r"""The paper's choice for fast switching: the smallest average-system speed.

    The speed :math:`\bar b_i = \max\operatorname{Re}\lambda(I\otimes A - (r L_{av} + W_i)\otimes\Lambda)`
    over every node and gain of the grid (exact as T → 0; Theorem 3 bounds how long it stays exact).
    """

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        return average_best(system, gains)[0]
