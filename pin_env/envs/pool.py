"""Where an environment's scenarios come from, and the pool of prepared scenarios it cycles through.

* :class:`ScenarioSource`: one fixed scenario (a packaged name, a file, a scenario dict) or a generator
  spec, with optional overrides of the period and the gain grid, and bounds that hold for every
  scenario it gives (what :class:`~pin_env.envs.layout.ObservationLayout` needs).
* :class:`PreparedScenario`: a scenario with everything its episodes need, computed once.
* :class:`ScenarioPool`: which prepared scenario the next episode gets.

Scenario pool
-------------
The exact ranking of a 10-node, 4-topology scenario costs about a hundred times a Gymnasium step
(docs/performance.md). With ``pool_size = K > 0`` (the default, 256) an environment therefore cycles
through K scenarios: each reset draws a slot ``j ~ U{0..K-1}`` from the environment's RNG and, the first
time slot j is drawn, generates its scenario from ``numpy.random.default_rng([pool_key, j])`` and caches
the scenario with everything its steps need (ranking table, observation). The ``pool_key`` is drawn
from the environment's RNG at every seeded reset (and at the first reset), so the pool, like everything
else, is a function of the seed; a seeded reset with a new seed starts a new pool (the same seed again
keeps it). The pool fills lazily: the first resets cost a generation each, later ones almost nothing.
Trade-off: a policy trained on one pool sees K distinct scenarios, not an endless stream; evaluate
generalisation on fresh scenarios (``pool_size=0``: a new scenario every reset, exact) or with a
different seed. A fixed scenario with a fixed period needs no pool.

Nothing here does linear algebra: the environments' ``prepare`` callbacks call the core.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pin_env.checks import check_gains, short_repr
from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import (
    SpecLimits,
    draw_real_param,
    generate_scenario,
    is_generator_spec,
    real_param_range,
    spec_limits,
    validate_real_param,
    validate_spec,
)
from pin_env.scenarios.io import load_scenario

__all__ = ["DEFAULT_POOL_SIZE", "DEFAULT_SCENARIO", "PreparedScenario", "ScenarioPool", "ScenarioSource"]

#: The scenario of every environment unless ``scenario`` is given: random directed
#: Erdős–Rényi graphs, N = 10, p = 4, T log-uniform on [0.5, 10], gains {1, 5, 10}.
DEFAULT_SCENARIO: dict[str, Any] = {
    "family": "erdos_renyi",
    "num_nodes": 10,
    "num_topologies": 4,
    "edge_prob": 0.3,
    "directed": True,
    "period": {"log_uniform": [0.5, 10.0]},
    "gains": [1.0, 5.0, 10.0],
}
#: Default number of distinct scenarios an environment cycles through.
DEFAULT_POOL_SIZE = 256


def _fixed_limits(system: SwitchedSystem) -> SpecLimits:
    """Return the bounds of one fixed system (the period range is set by the caller)."""
    adj_max = float(system.adjacency.max())
    return SpecLimits(
        max_nodes=system.num_nodes,
        num_topologies=system.num_topologies,
        state_dim=system.state_dim,
        weight_max=adj_max if adj_max > 0 else 1.0,
        period=(1.0, 1.0),
        r=(system.r, system.r),
        A_bound=float(np.abs(system.A).max()),
        coupling_bound=float(np.abs(system.coupling).max()),
    )


class ScenarioSource:
    """The scenarios of an environment: one fixed scenario or a generator spec.

    Parameters
    ----------
    scenario : str or dict
        A packaged scenario's name, a scenario file's path, a scenario dict (the file
        format) or a generator spec (a dict with a ``"family"`` key).
    period : number or dict, optional
        Overrides the scenario's period: a number, ``{"uniform": [lo, hi]}`` or
        ``{"log_uniform": [lo, hi]}``.
    gains : list of float, optional
        Overrides the scenario's gain grid.

    Attributes
    ----------
    period : dict
        The period distribution (``{"fixed": T}`` for one period).
    gains : tuple of float
        The gain grid.
    limits : SpecLimits
        Bounds that hold for every scenario drawn.
    name : str or None
        The scenario's or the spec's name.
    """

    def __init__(self, scenario: object, period: object = None, gains: object = None):
        self.spec: dict | None = None
        self.fixed_system: SwitchedSystem | None = None
        self.name: str | None = None
        if is_generator_spec(scenario):
            spec = copy.deepcopy(scenario)
            if period is not None:
                spec["period"] = validate_real_param(period, "period")
            if gains is not None:
                spec["gains"] = list(check_gains(gains, "gains"))
            self.spec = validate_spec(spec, "scenario")
            self.period = self.spec["period"]
            self.gains = tuple(self.spec["gains"])
            limits = spec_limits(self.spec)
            self.name = self.spec["name"]
        elif isinstance(scenario, (str, dict)):
            sc = load_scenario(scenario)
            self.fixed_system = sc.system
            self.name = sc.name
            if period is not None:
                self.period = validate_real_param(period, "period")
            elif sc.period is not None:
                self.period = {"fixed": sc.period}
            else:
                raise ValidationError(
                    "period",
                    "none (the scenario gives no period)",
                    'a period: a number > 0, {"uniform": [lo, hi]} or {"log_uniform": [lo, hi]}',
                )
            self.gains = check_gains(gains, "gains") if gains is not None else tuple(sc.gains)
            limits = _fixed_limits(sc.system)
        else:
            raise ValidationError(
                "scenario",
                short_repr(scenario),
                "a packaged scenario name, a scenario file path, a scenario dict, "
                "or a generator spec (a dict with a 'family' key)",
            )
        self.limits = dataclasses.replace(limits, period=real_param_range(self.period))

    @property
    def varies(self) -> bool:
        """Whether different draws can give different scenarios."""
        return self.spec is not None or "fixed" not in self.period

    @property
    def min_nodes(self) -> int:
        """The smallest N a draw can have."""
        return self.spec["num_nodes"][0] if self.spec is not None else self.limits.max_nodes

    def draw(self, rng: np.random.Generator) -> tuple[SwitchedSystem, float]:
        """Draw one scenario.

        Parameters
        ----------
        rng : numpy.random.Generator
            Every random choice comes from it.

        Returns
        -------
        tuple
            ``(system, period)``.
        """
        if self.spec is not None:
            sc = generate_scenario(self.spec, rng)
            return sc.system, float(sc.period)
        return self.fixed_system, draw_real_param(self.period, rng)


@dataclass
class PreparedScenario:
    """A scenario with everything its episodes need, computed once (a pool entry).

    Parameters
    ----------
    system : SwitchedSystem
        The scenario's system.
    period : float
        T.
    num_nodes : int
        N.
    parts : dict of ndarray
        The static observation parts (see :class:`~pin_env.envs.layout.ObservationLayout`).
    flat : ndarray
        The static flat observation.
    node_mask : ndarray of bool, shape (max_nodes,)
        The real nodes.
    unpinned_speed : float
        b with no pinned node.
    tables : dict
        What the environment's steps need (ranking table, memoised set speeds, oracle).
    """

    system: SwitchedSystem
    period: float
    num_nodes: int
    parts: dict[str, np.ndarray]
    flat: np.ndarray
    node_mask: np.ndarray
    unpinned_speed: float
    tables: dict[str, Any] = field(default_factory=dict)


class ScenarioPool:
    """The prepared scenario of every episode (see the module notes, "Scenario pool").

    Parameters
    ----------
    source : ScenarioSource
        Where the scenarios come from.
    size : int
        K, the number of distinct generated scenarios cycled through; 0: a fresh one every episode.
    prepare : callable
        ``prepare(system, period) -> PreparedScenario``: the environment's preparation of a drawn scenario.
    """

    def __init__(self, source: ScenarioSource, size: int, prepare: Callable[[SwitchedSystem, float], PreparedScenario]):
        self.source, self.size, self.prepare = source, size, prepare
        self._entries: dict[int, PreparedScenario] = {}
        self._key: int | None = None
        self._single: PreparedScenario | None = None

    def next(self, rng: np.random.Generator, seeded: bool) -> PreparedScenario:
        """Return the scenario of the next episode.

        Parameters
        ----------
        rng : numpy.random.Generator
            The environment's RNG (the slot, and at a seeded reset the pool key, come from it).
        seeded : bool
            Whether this episode's reset was seeded (a new seed starts a new pool).

        Returns
        -------
        PreparedScenario
            The episode's scenario.
        """
        source = self.source
        if not source.varies:
            if self._single is None:
                self._single = self.prepare(*source.draw(rng))
            return self._single
        if self.size == 0:
            return self.prepare(*source.draw(rng))
        if seeded or self._key is None:
            key = int(rng.integers(2**63))
            if key != self._key:  # the same seed again keeps its pool
                self._key = key
                self._entries = {}
        slot = int(rng.integers(self.size))
        entry = self._entries.get(slot)
        if entry is None:
            entry = self.prepare(*source.draw(np.random.default_rng([self._key, slot])))
            self._entries[slot] = entry
        return entry

    def __len__(self) -> int:
        """Return the number of prepared pool entries (generated scenarios filled so far)."""
        return len(self._entries)

    def clear(self) -> None:
        """Drop every prepared scenario (the pool key stays)."""
        self._entries = {}
        self._single = None
