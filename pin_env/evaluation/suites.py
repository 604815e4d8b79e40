"""The held-out scenario sets of the evaluation, and the agents of the report.

Scenario sets (:data:`SUITES`) are drawn from seeded generators: scenario i of a set with seed s
is ``generate_scenario(spec, numpy.random.default_rng([s, i]))``, a stream no environment pool
uses, so the sets are held out from training. Agents that use randomness are re-seeded for every
scenario (``agent.reset(agent_seed(s, i))``), so results do not depend on the order or on the
number of worker processes.

Examples
--------
>>> from pin_env.evaluation.suites import make_suite
>>> suite = make_suite("paper-system-1", count=3)
>>> len(suite), suite.scenarios[0].gains == suite.scenarios[2].gains
(3, True)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pin_env.checks import check_int, short_repr
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import generate_scenario, validate_spec
from pin_env.scenarios.io import Scenario, load_scenario

__all__ = [
    "DEFAULT_AGENTS",
    "RESULTS_SUITES",
    "SUITES",
    "Suite",
    "agent_seed",
    "generated_suite",
    "make_suite",
    "period_sweep_suite",
]

#: The registered agents of the report, in its row order. ``oracle_continuous`` is left out: on these sets
#: the best gain of the grid is always its largest (see the report), where b(w) keeps decreasing, so the
#: continuous-gain oracle matched the grid oracle on every scenario checked, at 20-50 times its cost.
DEFAULT_AGENTS = (
    "oracle",
    "average_system",
    "grounded_laplacian",
    "left_eigenvector",
    "out_degree",
    "betweenness",
    "closeness",
    "eigenvector",
    "pagerank",
    "random",
)

#: Period and gain grid of the random sets: those of the environments' DEFAULT_SCENARIO, so that
#: policies trained on the default environment can be evaluated on them.
RANDOM_PERIOD = {"log_uniform": [0.5, 10.0]}
RANDOM_GAINS = [1.0, 5.0, 10.0]

#: The scenario sets of the report. ``kind`` "generated": ``count`` draws of ``spec``;
#: "period_sweep": one scenario at ``count`` log-spaced periods in ``periods``.
SUITES: dict[str, dict[str, Any]] = {
    "paper-system-1": {
        "short": "paper System 1 across T",
        "kind": "period_sweep",
        "scenario": "paper-system-1",
        "periods": [0.1, 10.0],
        "count": 200,
        "seed": 601,
        "title": "The paper's example (System 1), T in [0.1, 10]",
    },
    "paper-threshold-example": {
        "short": "paper threshold example across T",
        "kind": "period_sweep",
        "scenario": "paper-threshold-example",
        "periods": [0.1, 10.0],
        "count": 200,
        "seed": 602,
        "title": "The paper's threshold example (non-identity coupling), T in [0.1, 10]",
    },
    "erdos-renyi-10": {
        "short": "undirected ER, N = 10",
        "kind": "generated",
        "count": 200,
        "seed": 603,
        "title": "Random undirected Erdős–Rényi graphs, N = 10, p = 4",
        "spec": {
            "family": "erdos_renyi",
            "num_nodes": 10,
            "num_topologies": 4,
            "edge_prob": 0.3,
            "directed": False,
            "period": RANDOM_PERIOD,
            "gains": RANDOM_GAINS,
            "name": "erdos-renyi-10",
        },
    },
    "barabasi-albert-20": {
        "short": "undirected BA, N = 20, r = 2",
        "kind": "generated",
        "count": 200,
        "seed": 604,
        "title": "Random undirected Barabási–Albert graphs, N = 20, m = 2, p = 4, r = 2",
        # r = 2: with r = 1 the best single pinning synchronizes in only ~3 % of these draws
        "spec": {
            "family": "barabasi_albert",
            "num_nodes": 20,
            "num_topologies": 4,
            "m": 2,
            "r": 2.0,
            "directed": False,
            "period": RANDOM_PERIOD,
            "gains": RANDOM_GAINS,
            "name": "barabasi-albert-20",
        },
    },
    "directed-erdos-renyi-10": {
        "short": "directed ER, N = 10",
        "kind": "generated",
        "count": 200,
        "seed": 605,
        "title": "Random directed Erdős–Rényi graphs, N = 10, p = 4 (the environments' default scenario)",
        "spec": {
            "family": "erdos_renyi",
            "num_nodes": 10,
            "num_topologies": 4,
            "edge_prob": 0.3,
            "directed": True,
            "period": RANDOM_PERIOD,
            "gains": RANDOM_GAINS,
            "name": "directed-erdos-renyi-10",
        },
    },
}
#: ``--suite results``: every set of the committed report.
RESULTS_SUITES = tuple(SUITES)


def agent_seed(seed: int, index: int) -> int:
    """Return the seed an agent is reset with before scenario ``index`` of a set with seed ``seed``.

    Parameters
    ----------
    seed : int
        The set's seed.
    index : int
        The scenario's index in the set.

    Returns
    -------
    int
        ``SeedSequence([seed, index, 1])``'s first word.
    """
    return int(np.random.SeedSequence([int(seed), int(index), 1]).generate_state(1)[0])


@dataclass(frozen=True)
class Suite:
    """A held-out scenario set.

    Parameters
    ----------
    name, title : str
        The set's name and the report's title.
    scenarios : tuple of Scenario
        Each with its period and gain grid.
    seeds : tuple of int
        The seed every agent is reset with before each scenario (:func:`agent_seed`).
    description : dict
        How the set was drawn (kind, spec or scenario, seed, count, period rule), for the report.
    base : Scenario or None
        The fixed scenario of a period sweep (None for generated sets).
    short : str
        A short title (default: ``name``).
    """

    name: str
    title: str
    scenarios: tuple[Scenario, ...]
    seeds: tuple[int, ...]
    description: dict
    base: Scenario | None = None
    short: str = ""

    def __post_init__(self) -> None:
        if not self.short:
            object.__setattr__(self, "short", self.name)

    def __len__(self) -> int:
        return len(self.scenarios)


def _suite(
    name: str,
    title: str | None,
    scenarios: tuple[Scenario, ...],
    seed: int,
    description: dict,
    short: str | None,
    base: Scenario | None = None,
) -> Suite:
    """Build a Suite whose agents are re-seeded with :func:`agent_seed` before each scenario."""
    seeds = tuple(agent_seed(seed, i) for i in range(len(scenarios)))
    return Suite(name, title or name, scenarios, seeds, description, base=base, short=short or name)


def generated_suite(
    name: str, spec: dict, count: int, seed: int, title: str | None = None, short: str | None = None
) -> Suite:
    """``count`` scenarios of a generator spec: scenario i from ``default_rng([seed, i])``.

    Parameters
    ----------
    name : str
        The set's name.
    spec : dict
        A generator spec (:func:`pin_env.scenarios.generate.validate_spec`).
    count : int
        Number of scenarios.
    seed : int
        The set's seed.
    title, short : str, optional
        The report's titles (default: ``name``).

    Returns
    -------
    Suite
    """
    count, seed = check_int(count, "count", 1), check_int(seed, "seed", 0)
    full = validate_spec(spec)
    scenarios = tuple(generate_scenario(full, np.random.default_rng([seed, i])) for i in range(count))
    description = {
        "kind": "generated",
        "spec": copy.deepcopy(spec),
        "count": count,
        "seed": seed,
        "draw": f"scenario i = generate_scenario(spec, numpy.random.default_rng([{seed}, i])), i = 0..{count - 1}",
    }
    return _suite(name, title, scenarios, seed, description, short)


def period_sweep_suite(
    name: str,
    scenario: str | dict | Scenario,
    periods: Sequence[float] = (0.1, 10.0),
    count: int = 200,
    seed: int = 0,
    title: str | None = None,
    gains: Sequence[float] | None = None,
    short: str | None = None,
) -> Suite:
    """One fixed scenario at ``count`` log-spaced periods in ``[lo, hi]`` (its own gain grid unless given).

    Parameters
    ----------
    name : str
        The set's name.
    scenario : str, dict or Scenario
        The scenario (a file, a packaged name, a dict or a Scenario).
    periods : (float, float)
        The period range [lo, hi].
    count : int
        Number of periods.
    seed : int
        Re-seeds random agents only.
    title, short : str, optional
        The report's titles (default: ``name``).
    gains : sequence of float, optional
        The gain grid (default: the scenario's).

    Returns
    -------
    Suite
    """
    count, seed = check_int(count, "count", 1), check_int(seed, "seed", 0)
    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    try:
        lo, hi = (float(x) for x in periods)
    except (TypeError, ValueError):
        raise ValidationError("periods", short_repr(periods), "two periods lo < hi") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi) and not (count == 1 and 0 < lo == hi):
        raise ValidationError("periods", [lo, hi], "two finite periods 0 < lo < hi")
    grid = tuple(gains) if gains is not None else base.gains
    Ts = np.geomspace(lo, hi, count)
    scenarios = tuple(Scenario(system=base.system, period=float(T), gains=grid, name=base.name) for T in Ts)
    label = scenario if isinstance(scenario, str) else (base.name or "scenario")
    description = {
        "kind": "period_sweep",
        "scenario": label,
        "periods": [lo, hi],
        "count": count,
        "seed": seed,
        "gains": list(grid),
        "draw": f"T_i = numpy.geomspace({lo:g}, {hi:g}, {count})[i]; the seed only re-seeds random agents",
    }
    fixed = Scenario(system=base.system, period=base.period, gains=grid, name=base.name)
    return _suite(name, title, scenarios, seed, description, short, base=fixed)


def make_suite(name: str, count: int | None = None, seed: int | None = None) -> Suite:
    """Return a set of :data:`SUITES` by name, optionally with another size or seed.

    Parameters
    ----------
    name : str
        A key of :data:`SUITES`.
    count : int, optional
        Number of scenarios (default: the set's own).
    seed : int, optional
        The seed (default: the set's own).

    Returns
    -------
    Suite
    """
    if name not in SUITES:
        raise ValidationError("suite", repr(name), f"one of {list(SUITES)} (or 'results' on the command line)")
    entry = SUITES[name]
    count = entry["count"] if count is None else count
    seed = entry["seed"] if seed is None else seed
    if entry["kind"] == "generated":
        return generated_suite(name, entry["spec"], count, seed, entry["title"], entry["short"])
    return period_sweep_suite(
        name, entry["scenario"], entry["periods"], count, seed, entry["title"], short=entry["short"]
    )
