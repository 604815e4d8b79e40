"""A saved switching-graph network (:mod:`pin_env.policies`) as an :class:`agents.base.Agent`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from agents.base import Agent
from pin_env.core.system import Pinning, SwitchedSystem

__all__ = ["GraphNetAgent"]


class GraphNetAgent(Agent):
    """:class:`pin_env.policies.agent.GraphPolicyAgent` for the evaluation harness (any N, p, n, gain grid).

    >>> # GraphNetAgent("training/models/gnn-n10/model.pt", name="gnn-n10").select(system, period, gains)
    """

    name = "gnn"

    def __init__(self, path: str | Path, name: str | None = None, rotations: int | None = None):
        from pin_env.policies.agent import GraphPolicyAgent

        self.policy = GraphPolicyAgent.load(path, rotations=rotations)
        if name:
            self.name = name

    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        return self.policy.select(system, period, gains)

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int) -> Pinning:
        return self.policy.select_set(system, period, gain, k)

    def __repr__(self) -> str:
        return f"GraphNetAgent({self.name})"
