"""The one interface every agent implements, and the registry of agents by name.

:func:`pin_env.agents.make_agent` (module :mod:`pin_env.agents.factory`) builds a registered agent or a
shipped model by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

import numpy as np
from typing_extensions import override

from pin_env.checks import check_gains
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError

_REGISTRY: dict[str, Callable[..., Agent]] = {}


def register(name: str) -> Callable[[type], type]:
    """Class decorator: make an agent available to :func:`pin_env.agents.make_agent` under ``name``.

    Parameters
    ----------
    name : str
        The agent's name (``"oracle"``, ``"out_degree"``, ...).

    Returns
    -------
    callable
        The decorator; it sets the class's ``name`` and returns the class.
    """

    def wrap(cls: type) -> type:
        _REGISTRY[name] = cls
        cls.name = name
        return cls

    return wrap


def registered_agents() -> list[str]:
    """Names of the registered agents.

    Returns
    -------
    list of str
        Sorted; every one is accepted by :func:`pin_env.agents.make_agent`.
    """
    return sorted(_REGISTRY)


def agent_class(name: str) -> Callable[..., Agent] | None:
    """Return the class registered under ``name``.

    Parameters
    ----------
    name : str
        A name of :func:`registered_agents`.

    Returns
    -------
    type or None
        The agent class, or None if nothing is registered under ``name``.
    """
    return _REGISTRY.get(name)


class Agent(ABC):
    """Chooses which node(s) to pin, with what gain, for a switched system at a period.

    Subclasses implement :meth:`select`. Agents that only rank nodes use the **largest**
    gain of the grid (more gain never hurts them, since they cannot tell) unless built
    with ``gain=`` a specific value of the grid.
    """

    name: str = "agent"

    @abstractmethod
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        """Return the pinning this agent chooses; its gain is taken from ``gains``.

        Parameters
        ----------
        system : SwitchedSystem
            The switched system (its p graphs, dwell fractions f_k, A, Λ, r).
        period : float
            The switching period T.
        gains : sequence of float
            The gain grid of the candidates.

        Returns
        -------
        Pinning
        """

    def reset(self, seed: int | None = None) -> None:
        """Re-seed an agent that uses randomness (others ignore it).

        Parameters
        ----------
        seed : int, optional
            The new seed.
        """
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class NodeScoreAgent(Agent):
    """An agent that scores nodes and pins the highest score (ties to the lowest index).

    Parameters
    ----------
    gain : float, optional
        The gain to use; must be in the grid. Default: the largest gain of the grid.
    """

    def __init__(self, gain: float | None = None):
        self.gain = gain

    @abstractmethod
    def scores(self, system: SwitchedSystem, period: float) -> np.ndarray:
        """One score per node, shape (N,); higher is a better driver node.

        Parameters
        ----------
        system : SwitchedSystem
            Whose nodes are scored.
        period : float
            T (a rule on the averaged graph ignores it).

        Returns
        -------
        numpy.ndarray
            Shape (N,).
        """

    def choose_gain(self, gains: Sequence[float]) -> float:
        """Return the gain this agent pins with: its ``gain`` (which must be in the grid), else the grid's largest.

        Parameters
        ----------
        gains : sequence of float
            The gain grid.

        Returns
        -------
        float
        """
        grid = check_gains(gains)
        if self.gain is None:
            return max(grid)
        if self.gain not in grid:
            raise ValidationError("gain", self.gain, f"one of the grid's gains {list(grid)}")
        return float(self.gain)

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        s = np.asarray(self.scores(system, period), dtype=float)
        s = np.where(np.isfinite(s), s, -np.inf)
        best = s.max()
        node = int(np.flatnonzero(s >= best - 1e-12 * max(1.0, abs(best)))[0]) if np.isfinite(best) else 0
        return Pinning.single(node, self.choose_gain(gains))
