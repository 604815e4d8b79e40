"""A saved switching-graph network (:mod:`pin_env.policies`) as an :class:`pin_env.agents.base.Agent`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from typing_extensions import override

from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.models import resolve_model

from .base import Agent

__all__ = ["GraphNetAgent"]


class GraphNetAgent(Agent):
    """:class:`pin_env.policies.agent.GraphPolicyAgent` for the evaluation harness (any N, p, n, gain grid).

    Parameters
    ----------
    path : str or pathlib.Path
        A ``model.pt``, its folder, or a shipped model's name (``"gnn-n10"``; :mod:`pin_env.models`).
    name : str, optional
        The row name (default ``"gnn"``).
    rotations : int, optional
        Test-time rotations of the topology order (default: the model's meta).

    Examples
    --------
    >>> # GraphNetAgent("gnn-n10").select(system, period, gains)
    """

    name = "gnn"

    def __init__(self, path: str | Path, name: str | None = None, rotations: int | None = None):
        from pin_env.policies.agent import GraphPolicyAgent  # torch: the train extra

        path = resolve_model(path, "policy")
        if path.is_dir():
            path = path / "model.pt"
        self.policy = GraphPolicyAgent.load(path, rotations=rotations)
        if name:
            self.name = name

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        return self.policy.select(system, period, gains)

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int) -> Pinning:
        """Return the network's k pins at gain w (greedy picks, or its controllers).

        Parameters
        ----------
        system : SwitchedSystem
            The scenario's system (any N, p, n).
        period : float
            Its switching period T.
        gain : float
            The gain w of every pin.
        k : int
            The number of pins.

        Returns
        -------
        Pinning
        """
        return self.policy.select_set(system, period, gain, k)

    def __repr__(self) -> str:
        return f"GraphNetAgent({self.name})"
