"""How far is each way of choosing a driver node from the exact answer?

    python -m training.evaluate --suite results --out docs/      # the committed report docs/results.md
    python -m training.evaluate --suite directed-erdos-renyi-10 --count 50 --policy ppo=runs/ppo-pinning-s0
    pin-env evaluate ...                                          # the same command line

Every agent (:class:`agents.base.Agent`) chooses a pinning for every scenario of a held-out
set; the choice is scored against the exact oracle (:func:`pin_env.core.ranking.rank_pinnings`
over every node and every gain of the scenario's grid, computed once per scenario and shared by
all agents):

* **top-1**: the fraction of scenarios where the choice is as good as the oracle's, b ≤ b* +
  1e-9·max(1, |b*|) (a tie with the oracle's pinning counts as agreement);
* **regret** b − b* (mean and median) and **normalized regret** (b − b*)/|b*| (mean);
  smaller b is faster, so regret ≥ 0 for choices on the grid (a continuous gain can beat it);
* **rank** of the choice among the N·G candidates, 1 + the number of candidates with a smaller
  b (competition ranking: a tie with the best has rank 1);
* the fraction of scenarios whose chosen pinning **synchronizes** (b < 0);
* the **decision time** of ``select`` per scenario.

The API for other scripts (the training work adds its policies as rows)::

    from training.evaluate import evaluate_agents, make_suite
    suite = make_suite("directed-erdos-renyi-10", count=100)
    result = evaluate_agents({"oracle": OracleAgent(), "ppo": PolicyAgent.load("runs/ppo")}, suite)
    print(result.table())

Scenario sets (:data:`SUITES`) are drawn from seeded generators: scenario i of a set with seed s
is ``generate_scenario(spec, numpy.random.default_rng([s, i]))``, a stream no environment pool
uses, so the sets are held out from training. Agents that use randomness are re-seeded for every
scenario (``agent.reset(agent_seed(s, i))``), so results do not depend on the order or on the
number of worker processes.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.base import Agent, make_agent, registered_agents
from agents.loading import load_model
from pin_env.cli import backend_from_args
from pin_env.core.backends import Backend, SerialBackend, default_shards, shard_ranges, using_backend
from pin_env.core.ranking import Ranking, rank_pinnings
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import generate_scenario, load_spec, validate_spec
from pin_env.scenarios.io import Scenario, load_scenario

__all__ = [
    "AGREE_RTOL",
    "DEFAULT_AGENTS",
    "RESULTS_SUITES",
    "SUITES",
    "Evaluation",
    "Suite",
    "agent_seed",
    "evaluate_agents",
    "generated_suite",
    "make_suite",
    "period_sweep_suite",
    "score_choice",
]

#: A choice agrees with the oracle when b ≤ b* + AGREE_RTOL·max(1, |b*|) (ties count as agreement).
AGREE_RTOL = 1e-9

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
    """The seed an agent is reset with before scenario ``index`` of a set with seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index), 1]).generate_state(1)[0])


# --- scenario sets ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Suite:
    """A held-out scenario set.

    Attributes
    ----------
    name, title : str
    scenarios : tuple of Scenario
        Each with its period and gain grid.
    seeds : tuple of int
        The seed every agent is reset with before each scenario (:func:`agent_seed`).
    description : dict
        How the set was drawn (kind, spec or scenario, seed, count, period rule), for the report.
    base : Scenario or None
        The fixed scenario of a period sweep (None for generated sets).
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


def _check_count(count: object, field_name: str = "count") -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValidationError(field_name, repr(count), "an integer ≥ 1")
    return int(count)


def _check_seed(seed: object, field_name: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValidationError(field_name, repr(seed), "an integer ≥ 0")
    return int(seed)


def generated_suite(
    name: str, spec: dict, count: int, seed: int, title: str | None = None, short: str | None = None
) -> Suite:
    """``count`` scenarios of a generator spec: scenario i from ``default_rng([seed, i])``."""
    count, seed = _check_count(count), _check_seed(seed)
    full = validate_spec(spec)
    scenarios = tuple(generate_scenario(full, np.random.default_rng([seed, i])) for i in range(count))
    description = {
        "kind": "generated",
        "spec": copy.deepcopy(spec),
        "count": count,
        "seed": seed,
        "draw": f"scenario i = generate_scenario(spec, numpy.random.default_rng([{seed}, i])), i = 0..{count - 1}",
    }
    return Suite(
        name,
        title or name,
        scenarios,
        tuple(agent_seed(seed, i) for i in range(count)),
        description,
        short=short or name,
    )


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
    """One fixed scenario at ``count`` log-spaced periods in ``[lo, hi]`` (its own gain grid unless given)."""
    count, seed = _check_count(count), _check_seed(seed)
    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    try:
        lo, hi = (float(x) for x in periods)
    except (TypeError, ValueError):
        raise ValidationError("periods", repr(periods)[:80], "two periods lo < hi") from None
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
    return Suite(
        name,
        title or name,
        scenarios,
        tuple(agent_seed(seed, i) for i in range(count)),
        description,
        base=Scenario(system=base.system, period=base.period, gains=grid, name=base.name),
        short=short or name,
    )


def make_suite(name: str, count: int | None = None, seed: int | None = None) -> Suite:
    """A set of :data:`SUITES` by name, optionally with another size or seed."""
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


# --- scoring ------------------------------------------------------------------------------------
def _grid_speed(ranking: Ranking, pinning: Pinning) -> float | None:
    """b of a one-node pinning on the grid, from the ranking table (None if off the grid)."""
    if len(pinning.nodes) != 1:
        return None
    node, gain = pinning.nodes[0], pinning.gains[0]
    hits = np.flatnonzero(np.abs(ranking.gains - gain) <= 1e-12 * np.maximum(1.0, np.abs(ranking.gains)))
    rows = np.flatnonzero(ranking.nodes == node)
    if hits.size == 0 or rows.size == 0:
        return None
    return float(ranking.speeds[rows[0], hits[0]])


def score_choice(scenario: Scenario, ranking: Ranking, pinning: Pinning) -> dict[str, Any]:
    """Score one pinning against the oracle's ranking of its scenario.

    Returns ``speed`` (b), ``best_speed`` (b*), ``regret`` (b − b*), ``normalized_regret``
    ((b − b*)/|b*|, |b*| floored at 1e-12), ``rank`` (1 + #candidates with b smaller by more
    than the agreement tolerance), ``agrees`` and ``synchronizes`` (b < 0). A pinning on the
    grid takes its b from the ranking table; any other pinning (a continuous gain, several
    nodes, nothing pinned) is computed with :func:`pin_env.core.speed.sync_speed`.
    """
    b_star = ranking.best_speed
    b = _grid_speed(ranking, pinning)
    if b is None:
        b = float(sync_speed(scenario.system, pinning, ranking.period))
    tol = AGREE_RTOL * max(1.0, abs(b_star))
    regret = b - b_star
    return {
        "speed": b,
        "best_speed": b_star,
        "regret": regret,
        "normalized_regret": regret / max(abs(b_star), 1e-12),
        "rank": int(1 + np.count_nonzero(ranking.speeds < b - tol)),
        "agrees": bool(b <= b_star + tol),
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
    """The rows of scenarios ``start``, ``start + 1``, ... (one task: the agents travel pickled)."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    rows: list[dict] = []
    for offset, (scenario, seed) in enumerate(zip(scenarios, seeds, strict=True)):
        rows.extend(_evaluate_scenario(agents, scenario, seed, start + offset))
    return rows


def default_workers() -> int:
    """Worker processes by default: min(2, the CPUs this process may use)."""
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

    Attributes
    ----------
    name : str
    agents : list of str
        The agents evaluated, in row order.
    records : list of dict
        Keys :data:`RECORD_COLUMNS`.
    skipped : dict
        Agent name → why it was not evaluated (a policy whose layout the scenarios do not fit).
    suite : Suite or None
    wall_seconds : float
    """

    name: str
    agents: list[str]
    records: list[dict]
    skipped: dict[str, str] = field(default_factory=dict)
    suite: Suite | None = None
    wall_seconds: float = 0.0

    def of(self, agent: str) -> list[dict]:
        """The records of one agent, in scenario order."""
        return [r for r in self.records if r["agent"] == agent]

    def column(self, agent: str, key: str) -> np.ndarray:
        """One record field of one agent as an array, in scenario order."""
        return np.array([r[key] for r in self.of(agent)])

    def summary(self) -> list[dict]:
        """One row per agent: the metrics of :data:`SUMMARY_COLUMNS`."""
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
        """The summary as a Markdown table (``timing=False`` drops the only non-reproducible column)."""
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

    Returns
    -------
    Evaluation
    """
    suite = scenarios if isinstance(scenarios, Suite) else None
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
    if not agents:
        raise ValidationError("agents", "none", "at least one agent")
    workers = _check_count(workers, "workers")
    active: dict[str, Agent] = {}
    skipped: dict[str, str] = {}
    for agent_name, agent in agents.items():
        if not isinstance(agent, Agent):
            raise ValidationError(f"agents[{agent_name!r}]", type(agent).__name__, "an agents.base.Agent")
        why = _incompatible(agent, items)
        if why is None:
            active[agent_name] = agent
        elif skip_incompatible:
            skipped[agent_name] = why
        else:
            raise ValidationError(f"agents[{agent_name!r}]", why, "scenarios that fit the policy's environment")
    label = name or (suite.name if suite else "scenarios")
    records: list[dict] = []
    start = time.perf_counter()
    if active:
        from threadpoolctl import threadpool_limits
        from tqdm.auto import tqdm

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


# --- the command line (pin-env evaluate) --------------------------------------------------------
def _parse_policy(text: str) -> tuple[str, str, str | None]:
    from agents.policy import ALGORITHMS

    if "=" not in text:
        raise ValidationError("--policy", repr(text), "NAME=PATH[:ALGO], e.g. ppo=runs/ppo-pinning-s0:ppo")
    name, rest = text.split("=", 1)
    algo = None
    if ":" in rest and rest.rsplit(":", 1)[1] in ALGORITHMS:
        rest, algo = rest.rsplit(":", 1)
    if not name or not rest:
        raise ValidationError("--policy", repr(text), "NAME=PATH[:ALGO] with a name and a path")
    return name, rest, algo


def build_agents(names: Sequence[str] | None = None, policies: Sequence[str] = ()) -> dict[str, Agent]:
    """Registered agents by name (default :data:`DEFAULT_AGENTS`) and ``NAME=PATH[:ALGO]`` policies."""
    out: dict[str, Agent] = {}
    for n in DEFAULT_AGENTS if names is None else names:
        if n not in registered_agents():
            raise ValidationError("--agents", repr(n), f"registered agents {registered_agents()}")
        out[n] = make_agent(n)
    for text in policies:
        name, path, algo = _parse_policy(text)
        if name in out:
            raise ValidationError("--policy", repr(name), "a name not used by another row")
        graph = _graph_model(path)
        if graph is not None:
            from agents.graph import GraphNetAgent

            out[name] = GraphNetAgent(graph, name=name)
            continue
        from agents.policy import PolicyAgent

        out[name] = PolicyAgent.load(path, algo, name=name)
    return out


def _graph_model(path: str):
    """The ``model.pt`` of a switching-graph network (:mod:`pin_env.policies`) that ``path`` names (the
    file, or a folder holding model.pt and no model.zip), else None (an SB3 zip or run folder)."""
    from pathlib import Path

    file = Path(path)
    if file.is_dir() and (file / "model.pt").is_file() and not (file / "model.zip").is_file():
        file = file / "model.pt"
    return file if file.suffix == ".pt" else None


def _load_spec(text: str) -> dict:
    return load_spec(text, "--spec")


def suites_from_args(args) -> list[Suite]:
    """The scenario sets a command line asks for (every argument is checked before any set is drawn)."""
    count = None if args.count is None else _check_count(args.count, "--count")
    seed = None if args.seed is None else _check_seed(args.seed, "--seed")
    if args.periods is not None and args.scenario is None:
        raise ValidationError("--periods", list(args.periods), "--scenario as well (it sets a sweep's range)")
    names = list(args.suite or [])
    if not names and args.spec is None and args.scenario is None:
        names = ["results"]
    wanted: list[str] = []
    for name in names:
        for n in RESULTS_SUITES if name == "results" else [name]:
            if n not in SUITES:
                raise ValidationError("--suite", repr(n), f"one of {list(SUITES)} or 'results'")
            if n not in wanted:
                wanted.append(n)
    spec = _load_spec(args.spec) if args.spec is not None else None
    out = [make_suite(n, count, seed) for n in wanted]
    if spec is not None:
        out.append(generated_suite("custom", spec, count or 200, 0 if seed is None else seed, "Scenarios of --spec"))
    if args.scenario is not None:
        periods = args.periods if args.periods is not None else (0.1, 10.0)
        out.append(
            period_sweep_suite(
                "sweep",
                args.scenario,
                periods,
                count or 200,
                0 if seed is None else seed,
                f"{args.scenario} across T in [{periods[0]:g}, {periods[1]:g}]",
            )
        )
    return out


def run_cli(args) -> int:
    """``pin-env evaluate`` (arguments: :func:`pin_env.cli.evaluate.add_arguments`)."""
    from training import report

    workers = default_workers() if args.workers is None else _check_count(args.workers, "--workers")
    names = None if args.agents is None else [a.strip() for a in args.agents.split(",") if a.strip()]
    agents = build_agents(names, args.policy or ())
    suites = suites_from_args(args)
    results = []
    total = time.perf_counter()
    backend = backend_from_args(args, workers=workers if args.backend != "ray" else args.workers)
    try:
        for suite in suites:
            result = evaluate_agents(agents, suite, workers=workers, progress=not args.no_progress, backend=backend)
            results.append(result)
            print(f"\n## {suite.title} ({len(suite)} scenarios, {result.wall_seconds:.1f} s)\n")
            print(result.table())
    finally:
        if backend is not None:
            backend.close()
    pairs = None
    if args.pair_policy:
        pairs = evaluate_pairs(args.pair_policy, _check_count(args.pair_count, "--pair-count"))
        print(f"\n## {pairs['title']} ({pairs['count']} scenarios, {pairs['wall_seconds']:.1f} s)\n")
        print(report.pairs_table(pairs))
    elapsed = time.perf_counter() - total
    if args.out is not None:
        written = report.write_report(
            results,
            args.out,
            plots=not args.no_plots,
            wall_seconds=elapsed,
            workers=workers,
            command=_command_line(args),
            pairs=pairs,
        )
        print("\nwrote " + ", ".join(str(p) for p in written))
    return 0


#: The k = 2 section: seed of its scenarios (``default_rng([PAIR_SEED, i])``) and its gain.
PAIR_SEED = 606
PAIR_GAIN = 10.0


def _pair_agent(text: str):
    """A ``--pair-policy NAME=PATH``: a budget policy (greedy picks), a multi-controller policy, or a
    switching-graph network ``model.pt`` (greedy picks, or its controllers if its meta has them)."""
    from pathlib import Path

    from stable_baselines3 import PPO

    from agents.scorer import MultiControllerAgent, NodeScoringAgent

    name, path, _ = _parse_policy(text)
    graph = _graph_model(path)
    if graph is not None:
        from agents.graph import GraphNetAgent

        agent = GraphNetAgent(graph, name=name)
        if agent.policy.controllers not in (0, 2):
            raise ValidationError(
                "--pair-policy",
                repr(text),
                f"a graph network for k = 2 (its model plays {agent.policy.controllers} controllers)",
            )
        return name, agent
    file = Path(path)
    if file.is_dir():
        file = file / "model.zip"
    if not file.is_file():
        raise ValidationError("--pair-policy", repr(text), "NAME=PATH with PATH a model .zip or a run folder")
    model = load_model(PPO, file)
    spec = getattr(model.policy, "obs_spec", None)
    if spec is None or not (spec.budget or spec.controllers == 2):
        raise ValidationError(
            "--pair-policy",
            repr(text),
            "a NodeScoringPolicy trained on PinningBudget-v0 or on multi_pinning-v0 with 2 controllers",
        )
    return name, (MultiControllerAgent(model, name=name) if spec.controllers else NodeScoringAgent(model, name=name))


def evaluate_pairs(policies: Sequence[str], count: int) -> dict:
    """k = 2 pins at w = 10 on held-out directed Erdős–Rényi N = 10 scenarios: every ``NAME=PATH`` policy, the
    average system's best pair and each heuristic's top two against the exact best pair
    (:func:`training.compare.compare_sets`). Returns the results and how they were drawn."""
    from training.compare import HEURISTICS, SPEC, compare_sets, held_out

    start = time.perf_counter()
    scenarios = held_out(SPEC, count, PAIR_SEED)
    heuristics = {h: make_agent(h) for h in HEURISTICS if h != "average_system"}
    scorers = dict(_pair_agent(t) for t in policies)
    if len(scorers) != len(policies):
        raise ValidationError("--pair-policy", list(policies), "NAME=PATH entries with different names")
    rows = compare_sets(scenarios, 2, PAIR_GAIN, heuristics, scorers=scorers)
    title = (
        f"k = 2 pins (w = {PAIR_GAIN:g}) against the exact best pair, directed Erdős–Rényi N = 10, p = 4, T ~ U[0.5, 8]"
    )
    return {
        "title": title,
        "count": count,
        "seed": PAIR_SEED,
        "gain": PAIR_GAIN,
        "spec": SPEC,
        "results": rows,
        "policies": list(policies),
        "wall_seconds": time.perf_counter() - start,
    }


def _command_line(args) -> str:
    """The command that reproduces this run, rebuilt from the parsed arguments."""
    import shlex

    parts = ["python -m training.evaluate"]
    for name in args.suite or []:
        parts += ["--suite", name]
    for flag, value in (
        ("--count", args.count),
        ("--seed", args.seed),
        ("--spec", args.spec),
        ("--scenario", args.scenario),
        ("--agents", args.agents),
        ("--workers", args.workers),
        ("--backend", getattr(args, "backend", None)),
        ("--ray-address", getattr(args, "ray_address", None)),
    ):
        if value is not None:
            parts += [flag, str(value)]
    if args.periods is not None:
        parts += ["--periods", f"{args.periods[0]:g}", f"{args.periods[1]:g}"]
    for text in args.policy or []:
        parts += ["--policy", text]
    for text in args.pair_policy or []:
        parts += ["--pair-policy", text]
    if args.pair_policy and args.pair_count != 100:
        parts += ["--pair-count", str(args.pair_count)]
    if args.no_plots:
        parts.append("--no-plots")
    parts += ["--out", str(args.out)]
    return " ".join(parts[:1] + [shlex.quote(x) for x in parts[1:]])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.evaluate``: the same command line as ``pin-env evaluate``."""
    from pin_env.cli import main as cli_main

    return cli_main(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
