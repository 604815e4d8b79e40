"""Every agent against the exact oracle on a scenario set: the records and their summary.

Every agent (:class:`pin_env.agents.base.Agent`) chooses a pinning for every scenario of a held-out
set; the choice is scored against the exact oracle (:func:`pin_env.core.ranking.rank_pinnings`
over every node and every gain of the scenario's grid, computed once per scenario and shared by
all agents):

* **top-1**: the fraction of scenarios where the choice is as good as the oracle's,
  :func:`pin_env.evaluation.metrics.agrees` (a tie with the oracle's pinning counts as agreement);
* **regret** b − b* (mean and median) and **normalized regret** (b − b*)/|b*| (mean);
  smaller b is faster, so regret ≥ 0 for choices on the grid (a continuous gain can beat it);
* **rank** of the choice among the N·G candidates, 1 + the number of candidates with a smaller
  b (competition ranking: a tie with the best has rank 1);
* the fraction of scenarios whose chosen pinning **synchronizes** (b < 0);
* the **decision time** of ``select`` per scenario.

Examples
--------
>>> from pin_env.agents import make_agent
>>> from pin_env.evaluation.suites import make_suite
>>> result = evaluate_agents({"oracle": make_agent("oracle")}, make_suite("paper-system-1", count=2))
>>> result.summary()[0]["top1"]
1.0
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from pin_env.agents.base import Agent
from pin_env.checks import check_int
from pin_env.core.backends import Backend, SerialBackend, default_shards, shard_ranges, using_backend
from pin_env.core.ranking import Ranking, rank_pinnings
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning
from pin_env.errors import ValidationError
from pin_env.scenarios.io import Scenario

from .metrics import agreement_tolerance, agrees, gain_index, normalized_regret
from .suites import Suite

__all__ = [
    "RECORD_COLUMNS",
    "SUMMARY_COLUMNS",
    "Evaluation",
    "default_workers",
    "evaluate_agents",
    "grid_speed",
    "score_choice",
]


def grid_speed(ranking: Ranking, pinning: Pinning) -> float | None:
    """Look up b of a one-node pinning on the grid in the ranking table (None if off the grid).

    Parameters
    ----------
    ranking : Ranking
        The oracle's table b[node, gain] of the scenario.
    pinning : Pinning
        A choice.

    Returns
    -------
    float or None
        Its b, or None for a pinning of several nodes, no node, or a gain off the grid.
    """
    if len(pinning.nodes) != 1:
        return None
    column = gain_index(ranking.gains, pinning.gains[0])
    rows = np.flatnonzero(ranking.nodes == pinning.nodes[0])
    if column is None or rows.size == 0:
        return None
    return float(ranking.speeds[rows[0], column])


def score_choice(scenario: Scenario, ranking: Ranking, pinning: Pinning) -> dict[str, Any]:
    """Score one pinning against the oracle's ranking of its scenario.

    Returns ``speed`` (b), ``best_speed`` (b*), ``regret`` (b − b*), ``normalized_regret``
    ((b − b*)/|b*|, |b*| floored at 1e-12), ``rank`` (1 + #candidates with b smaller by more
    than the agreement tolerance), ``agrees`` and ``synchronizes`` (b < 0). A pinning on the
    grid takes its b from the ranking table; any other pinning (a continuous gain, several
    nodes, nothing pinned) is computed with :func:`pin_env.core.speed.sync_speed`.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its system and period).
    ranking : Ranking
        The oracle's ranking of the scenario.
    pinning : Pinning
        The choice.

    Returns
    -------
    dict
        The keys above.
    """
    b_star = ranking.best_speed
    b = grid_speed(ranking, pinning)
    if b is None:
        b = float(sync_speed(scenario.system, pinning, ranking.period))
    return {
        "speed": b,
        "best_speed": b_star,
        "regret": b - b_star,
        "normalized_regret": float(normalized_regret(b, b_star)),
        "rank": int(1 + np.count_nonzero(ranking.speeds < b - agreement_tolerance(b_star))),
        "agrees": bool(agrees(b, b_star)),
        "synchronizes": bool(b < 0),
    }


def _describe_pinning(pinning: Pinning) -> tuple[str, str]:
    if not pinning.nodes:
        return "-", "-"
    return "+".join(str(n) for n in pinning.nodes), "+".join(f"{g:.6g}" for g in pinning.gains)


def _evaluate_scenario(agents: Mapping[str, Agent], scenario: Scenario, seed: int, index: int) -> list[dict]:
    ranking = rank_pinnings(scenario.system, scenario.period, scenario.gains)
    best = ranking.best
    rows = []
    for name, agent in agents.items():
        agent.reset(seed)
        start = time.perf_counter()
        pinning = agent.select(scenario.system, scenario.period, scenario.gains)
        elapsed = time.perf_counter() - start
        nodes, gains = _describe_pinning(pinning)
        row = {
            "scenario": index,
            "period": float(scenario.period),
            "num_nodes": scenario.system.num_nodes,
            "agent": name,
            "nodes": nodes,
            "gains": gains,
            "oracle_node": best.nodes[0],
            "oracle_gain": best.gains[0],
            "num_candidates": int(ranking.speeds.size),
        }
        row.update(score_choice(scenario, ranking, pinning))
        row["time_ms"] = 1e3 * elapsed
        rows.append(row)
    return rows


# --- shards (tasks of a pin_env.core.backends backend) -----------------------------------------
def _evaluate_shard(
    agents: Mapping[str, Agent], scenarios: Sequence[Scenario], seeds: Sequence[int], start: int
) -> list[dict]:
    """Return the rows of scenarios ``start``, ``start + 1``, ... (one task: the agents travel pickled)."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    rows: list[dict] = []
    for offset, (scenario, seed) in enumerate(zip(scenarios, seeds, strict=True)):
        rows.extend(_evaluate_scenario(agents, scenario, seed, start + offset))
    return rows


def default_workers() -> int:
    """Worker processes by default: min(2, the CPUs this process may use).

    Returns
    -------
    int
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(2, cpus))


# --- results ------------------------------------------------------------------------------------
#: (key, Markdown header) of the summary table, in order.
SUMMARY_COLUMNS = (
    ("agent", "agent"),
    ("scenarios", "scenarios"),
    ("top1", "top-1"),
    ("mean_regret", "mean b − b*"),
    ("median_regret", "median b − b*"),
    ("mean_normalized_regret", "mean (b − b*)/\\|b*\\|"),
    ("mean_rank", "mean rank"),
    ("synchronizes", "synchronizes"),
    ("time_ms", "ms / decision"),
)
#: Columns of the per-scenario records CSV.
RECORD_COLUMNS = (
    "scenario",
    "period",
    "num_nodes",
    "agent",
    "nodes",
    "gains",
    "speed",
    "best_speed",
    "regret",
    "normalized_regret",
    "rank",
    "num_candidates",
    "agrees",
    "synchronizes",
    "oracle_node",
    "oracle_gain",
    "time_ms",
)


@dataclass
class Evaluation:
    """The records of one evaluation: one per (scenario, agent).

    Parameters
    ----------
    name : str
        The set's name.
    agents : list of str
        The agents evaluated, in row order.
    records : list of dict
        Keys :data:`RECORD_COLUMNS`.
    skipped : dict
        Agent name → why it was not evaluated (a policy whose layout the scenarios do not fit).
    suite : Suite or None
        The set, if the scenarios came as one.
    wall_seconds : float
        Wall-clock time of the evaluation.
    """

    name: str
    agents: list[str]
    records: list[dict]
    skipped: dict[str, str] = field(default_factory=dict)
    suite: Suite | None = None
    wall_seconds: float = 0.0

    def of(self, agent: str) -> list[dict]:
        """Return the records of one agent, in scenario order.

        Parameters
        ----------
        agent : str
            A row name.

        Returns
        -------
        list of dict
        """
        return [r for r in self.records if r["agent"] == agent]

    def column(self, agent: str, key: str) -> np.ndarray:
        """One record field of one agent as an array, in scenario order.

        Parameters
        ----------
        agent : str
            A row name.
        key : str
            A key of :data:`RECORD_COLUMNS`.

        Returns
        -------
        numpy.ndarray
        """
        return np.array([r[key] for r in self.of(agent)])

    def summary(self) -> list[dict]:
        """One row per agent: the metrics of :data:`SUMMARY_COLUMNS`.

        Returns
        -------
        list of dict
        """
        out = []
        for agent in self.agents:
            rows = self.of(agent)
            regret = np.array([r["regret"] for r in rows])
            out.append(
                {
                    "agent": agent,
                    "scenarios": len(rows),
                    "top1": float(np.mean([r["agrees"] for r in rows])),
                    "mean_regret": float(regret.mean()),
                    "median_regret": float(np.median(regret)),
                    "mean_normalized_regret": float(np.mean([r["normalized_regret"] for r in rows])),
                    "mean_rank": float(np.mean([r["rank"] for r in rows])),
                    "num_candidates": float(np.mean([r["num_candidates"] for r in rows])),
                    "synchronizes": float(np.mean([r["synchronizes"] for r in rows])),
                    "time_ms": float(np.mean([r["time_ms"] for r in rows])),
                }
            )
        return out

    def table(self, timing: bool = True) -> str:
        """Return the summary as a Markdown table.

        Parameters
        ----------
        timing : bool
            Include the decision time (False drops the only non-reproducible column).

        Returns
        -------
        str
        """
        columns = [c for c in SUMMARY_COLUMNS if timing or c[0] != "time_ms"]
        summary = self.summary()
        cands = sorted({round(s["num_candidates"], 2) for s in summary})
        rank_head = f"mean rank (of {cands[0]:g})" if len(cands) == 1 else "mean rank"
        heads = [rank_head if key == "mean_rank" else head for key, head in columns]
        lines = [
            "| " + " | ".join(heads) + " |",
            "|" + "|".join(":---" if key == "agent" else "---:" for key, _ in columns) + "|",
        ]
        for row in summary:
            lines.append("| " + " | ".join(_format(key, row[key]) for key, _ in columns) + " |")
        for agent, why in self.skipped.items():
            lines.append(f"| `{agent}` | 0 | skipped: {why.replace('|', '/')} |" + " |" * (len(columns) - 3))
        return "\n".join(lines)


def _format(key: str, value: Any) -> str:
    if key == "agent":
        return f"`{value}`"
    if key == "scenarios":
        return str(value)
    if key in ("top1", "synchronizes"):
        return f"{value:.3f}"
    if key == "mean_rank":
        return f"{value:.2f}"
    if key == "time_ms":
        return f"{value:.3g}"
    if value == 0:
        return "0"
    return f"{value:.3e}" if abs(value) < 1e-3 else f"{value:.4f}"


def _incompatible(agent: Agent, scenarios: Sequence[Scenario]) -> str | None:
    check = getattr(agent, "incompatibility", None)
    if check is None:
        return None
    for i, sc in enumerate(scenarios):
        why = check(sc.system, sc.period, sc.gains)
        if why is not None:
            return f"scenario {i}: {why}"
    return None


def _checked_scenarios(
    suite: Suite | None, scenarios: Sequence[Scenario], seeds: Sequence[int] | None
) -> tuple[tuple[Scenario, ...], tuple[int, ...]]:
    """Return the scenarios and their seeds (the suite's, or 0..n−1), checked."""
    items = tuple(suite.scenarios if suite else scenarios)
    if not items:
        raise ValidationError("scenarios", "an empty set", "at least one scenario")
    for i, sc in enumerate(items):
        if not isinstance(sc, Scenario) or sc.period is None:
            raise ValidationError(f"scenarios[{i}]", type(sc).__name__, "a Scenario with a period")
    if seeds is None:
        seeds = suite.seeds if suite else tuple(range(len(items)))
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) != len(items):
        raise ValidationError("seeds", f"{len(seeds)} seeds", f"one per scenario ({len(items)})")
    return items, seeds


def _split_agents(
    agents: Mapping[str, Agent], items: Sequence[Scenario], skip_incompatible: bool
) -> tuple[dict[str, Agent], dict[str, str]]:
    """Return (the agents to evaluate, the skipped ones with why): a policy some scenario does not fit is skipped."""
    if not agents:
        raise ValidationError("agents", "none", "at least one agent")
    active: dict[str, Agent] = {}
    skipped: dict[str, str] = {}
    for agent_name, agent in agents.items():
        if not isinstance(agent, Agent):
            raise ValidationError(f"agents[{agent_name!r}]", type(agent).__name__, "a pin_env.agents.base.Agent")
        why = _incompatible(agent, items)
        if why is None:
            active[agent_name] = agent
        elif skip_incompatible:
            skipped[agent_name] = why
        else:
            raise ValidationError(f"agents[{agent_name!r}]", why, "scenarios that fit the policy's environment")
    return active, skipped


def evaluate_agents(
    agents: Mapping[str, Agent],
    scenarios: Suite | Sequence[Scenario],
    *,
    seeds: Sequence[int] | None = None,
    workers: int = 1,
    progress: bool = False,
    name: str | None = None,
    skip_incompatible: bool = True,
    backend: str | Backend | None = None,
    shards: int | None = None,
) -> Evaluation:
    """Score every agent on every scenario against the exact oracle.

    Parameters
    ----------
    agents : mapping of str to Agent
        Row name → agent (e.g. ``{"oracle": OracleAgent(), "ppo": PolicyAgent.load(path)}``).
    scenarios : Suite or sequence of Scenario
        Each scenario needs a period; its gain grid is the candidates' grid.
    seeds : sequence of int, optional
        The seed each agent is reset with before each scenario (default: the suite's, or 0..n−1).
    workers : int
        Processes over scenarios with the default backend (1: this process; k: the local
        worker pool of :mod:`pin_env.core.parallel`, the agents pickled). The results do not
        depend on it.
    progress : bool
        A tqdm bar over scenarios (advanced as each task finishes).
    backend : {"serial", "processes", "ray"} or Backend, optional
        Where the scenario shards run (:mod:`pin_env.core.backends`; default: "processes"
        if ``workers > 1`` else "serial"). Every row but ``time_ms`` is bit-for-bit the
        same whatever the backend and ``shards`` (default: 4 per parallel slot).
    skip_incompatible : bool
        Skip (and report) an agent with ``incompatibility()`` (a policy) whose layout some
        scenario does not fit; False: raise.
    name : str, optional
        The evaluation's name (default: the suite's).
    shards : int, optional
        Tasks the scenarios are cut into (default: 4 per parallel slot).

    Returns
    -------
    Evaluation
    """
    suite = scenarios if isinstance(scenarios, Suite) else None
    items, seeds = _checked_scenarios(suite, scenarios, seeds)
    workers = check_int(workers, "workers", 1)
    active, skipped = _split_agents(agents, items, skip_incompatible)
    label = name or (suite.name if suite else "scenarios")
    records: list[dict] = []
    start = time.perf_counter()
    if active:
        from tqdm.auto import tqdm  # the train extra: only an evaluation imports it

        bar = tqdm(total=len(items), desc=label, unit="scenario", disable=not progress, leave=True)
        if backend is None:
            backend = "processes" if workers > 1 and len(items) > 1 else "serial"
        with threadpool_limits(limits=1), bar, using_backend(backend, workers=workers) as runner:
            serial = isinstance(runner, SerialBackend)  # serially: one scenario a task (a smooth bar)
            ranges = shard_ranges(len(items), shards or (len(items) if serial else default_shards(runner, len(items))))
            sizes = iter([stop - first for first, stop in ranges])
            parts = runner.map(
                _evaluate_shard,
                [(active, items[first:stop], seeds[first:stop], first) for first, stop in ranges],
                on_done=lambda: bar.update(next(sizes)),
            )
        for rows in parts:
            records.extend(rows)
    return Evaluation(
        name=label,
        agents=list(active),
        records=records,
        skipped=skipped,
        suite=suite,
        wall_seconds=time.perf_counter() - start,
    )
