"""The lean comparisons of the training work: single pins and k-pin sets against the exact oracle.

:func:`compare_single` scores every agent's single pin against :func:`pin_env.core.ranking.rank_pinnings`;
:func:`compare_sets` scores k pins at one gain against :func:`pin_env.core.ranking.best_pinning_set`
(``python -m training.compare``, the report's k = 2 section :func:`evaluate_pairs`, the demo and the
graph-network reports use them). Agreement and normalized regret are those of
:mod:`pin_env.evaluation.metrics`; within 1 %: b − b* ≤ 0.01 |b*|.

Held-out scenarios come from ``numpy.random.default_rng([seed, i])`` (:func:`held_out`), a stream no
training pool uses. Every oracle computation runs in this process with one BLAS thread (``n_jobs=1``),
so its time compares one thread with one thread, and the harness is safe inside worker processes.

Examples
--------
>>> from pin_env.agents import make_agent
>>> from pin_env.evaluation.sets import SPEC, compare_single, held_out
>>> rows = compare_single(held_out(SPEC, 2), {"out_degree": make_agent("out_degree")})
>>> rows["oracle"]["top1"], rows["out_degree"]["scenarios"]
(1.0, 2)
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from pin_env.agents import make_agent
from pin_env.core.average import average_speeds_of
from pin_env.core.ranking import best_pinning_set, rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.envs.pool import DEFAULT_SCENARIO
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import generate_scenario

from .loaders import pair_agent
from .metrics import agrees, gain_index, normalized_regret

__all__ = [
    "HEURISTICS",
    "PAIR_GAIN",
    "PAIR_SEED",
    "SPEC",
    "compare_sets",
    "compare_single",
    "evaluate_pairs",
    "format_table",
    "held_out",
    "plot_results",
    "summarize",
]

#: The registered agents of the comparisons, in order.
HEURISTICS = (
    "average_system",
    "grounded_laplacian",
    "out_degree",
    "pagerank",
    "eigenvector",
    "left_eigenvector",
    "closeness",
    "betweenness",
    "random",
)
#: The default held-out distribution: the environments' default scenario (directed Erdős–Rényi N = 10, p = 4,
#: gains {1, 5, 10}) with T ~ U[0.5, 8] (the distribution ppo-scorer-n10 and gnn-n10 were trained on).
SPEC = {**DEFAULT_SCENARIO, "period": {"uniform": [0.5, 8.0]}}
#: The k = 2 section of the report: seed of its scenarios (``default_rng([PAIR_SEED, i])``) and its gain.
PAIR_SEED = 606
PAIR_GAIN = 10.0


def held_out(spec: dict, count: int, seed: int = 2024) -> list:
    """``count`` scenarios drawn from ``spec`` with ``default_rng([seed, i])``.

    Parameters
    ----------
    spec : dict
        A generator spec.
    count : int
        Number of scenarios.
    seed : int
        The stream's seed.

    Returns
    -------
    list of Scenario
    """
    return [generate_scenario(spec, np.random.default_rng([seed, i])) for i in range(count)]


def summarize(rows: list[tuple[bool, float]], seconds: float) -> dict:
    """Return the summary of one agent's (agrees, normalized regret) pairs.

    Parameters
    ----------
    rows : list of (bool, float)
        One pair per scenario.
    seconds : float
        The agent's total decision time.

    Returns
    -------
    dict
        ``top1``, ``within_1pct``, ``normalized_regret`` (mean), ``median_normalized_regret``,
        ``seconds_per_scenario``, ``scenarios``.
    """
    a = np.array(rows, dtype=float)
    return {
        "top1": float(a[:, 0].mean()),
        "within_1pct": float(np.mean(a[:, 1] <= 0.01)),
        "normalized_regret": float(a[:, 1].mean()),
        "median_normalized_regret": float(np.median(a[:, 1])),
        "seconds_per_scenario": seconds / len(rows),
        "scenarios": len(rows),
    }


def _score(b: float, b_star: float) -> tuple[bool, float]:
    return bool(agrees(b, b_star)), float(normalized_regret(b, b_star))


def compare_single(scenarios: Sequence, agents: dict) -> dict[str, dict]:
    """Single-node pinning: every agent's choice against :func:`pin_env.core.ranking.rank_pinnings`.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Each with a period and a gain grid.
    agents : dict of str to Agent
        Row name → agent (its choice must be on the grid).

    Returns
    -------
    dict of str to dict
        Row name → :func:`summarize`; the ``oracle`` row also has ``best_gain_not_largest``, the share of
        scenarios whose best gain is not the grid's largest (where the gain is a real decision).
    """
    rows = {name: [] for name in ["oracle", *agents]}
    seconds = dict.fromkeys(rows, 0.0)
    not_largest = 0
    with threadpool_limits(1):
        for sc in scenarios:
            t = time.perf_counter()
            ranking = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=1)
            seconds["oracle"] += time.perf_counter() - t
            b_star = ranking.best_speed
            not_largest += sc.gains[ranking.best_index[1]] < max(sc.gains)
            rows["oracle"].append((True, 0.0))
            for name, agent in agents.items():
                t = time.perf_counter()
                pin = agent.select(sc.system, sc.period, sc.gains)
                seconds[name] += time.perf_counter() - t
                column = gain_index(sc.gains, pin.gains[0])
                if column is None:
                    raise ValidationError(f"agents[{name!r}]", f"gain {pin.gains[0]!r}", f"a gain of {list(sc.gains)}")
                rows[name].append(_score(float(ranking.speeds[pin.nodes[0], column]), b_star))
    out = {name: summarize(r, seconds[name]) for name, r in rows.items()}
    out["oracle"]["best_gain_not_largest"] = not_largest / max(1, len(scenarios))
    return out


def _top_sets(S, T, k: int, gain: float, scorers: dict, agents: dict, seconds: dict) -> dict[str, tuple]:
    """Every row's k nodes for one scenario (scorers' picks, the average system's best set, heuristics' top k)."""
    N = S.num_nodes
    choices = {}
    for name, picker in scorers.items():
        t = time.perf_counter()
        choices[name] = picker.select_set(S, T, gain, k).nodes
        seconds[name] += time.perf_counter() - t
    t = time.perf_counter()
    sets = list(itertools.combinations(range(N), k))
    w = np.zeros((len(sets), N))
    for row, s in enumerate(sets):
        w[row, list(s)] = gain
    choices["average_system_set"] = sets[int(np.argmin(average_speeds_of(S, w)))]
    seconds["average_system_set"] += time.perf_counter() - t
    for name, agent in agents.items():
        t = time.perf_counter()
        scores = np.asarray(agent.scores(S, T), dtype=float)
        choices[name] = tuple(np.argsort(-scores, kind="stable")[:k])
        seconds[name] += time.perf_counter() - t
    return choices


def compare_sets(
    scenarios: Sequence, k: int, gain: float, agents: dict, scorer=None, scorers: dict | None = None
) -> dict[str, dict]:
    """K pinned nodes at gain w: the exact best set against the scorers, the heuristics and the average system.

    The exact best set is :func:`pin_env.core.ranking.best_pinning_set`; a scorer's picks are its
    ``select_set`` (a budget policy's greedy picks or the k controllers of a multi-controller agent); a
    heuristic's, the top k of its scores; the average system's, its best set. All rows are scored on the
    same scenarios against one oracle computation.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Each with a period.
    k : int
        Pinned nodes.
    gain : float
        The gain w of every pin.
    agents : dict of str to NodeScoreAgent
        Heuristics (they score nodes).
    scorer : object, optional
        The row ``policy`` (with ``select_set``).
    scorers : dict, optional
        More such rows by name.

    Returns
    -------
    dict of str to dict
        Row name → :func:`summarize`.
    """
    scorers = dict(scorers or {})
    if scorer is not None:
        scorers = {"policy": scorer, **scorers}
    names = ["oracle", *scorers, "average_system_set", *agents]
    rows = {name: [] for name in names}
    seconds = dict.fromkeys(rows, 0.0)
    with threadpool_limits(1):
        for sc in scenarios:
            S, T, N = sc.system, sc.period, sc.system.num_nodes
            t = time.perf_counter()
            b_star = best_pinning_set(S, T, k, gain, n_jobs=1).speed
            seconds["oracle"] += time.perf_counter() - t
            choices = _top_sets(S, T, k, gain, scorers, agents, seconds)
            w = np.zeros((len(choices), N))
            for row, nodes in enumerate(choices.values()):
                np.add.at(w[row], list(nodes), gain)  # a node chosen twice (two controllers) gets 2 w
            speeds = sync_speeds(S, w, T, n_jobs=1)
            rows["oracle"].append((True, 0.0))
            for name, b in zip(choices, speeds, strict=True):
                rows[name].append(_score(b, b_star))
    return {name: summarize(r, seconds[name]) for name, r in rows.items()}


def evaluate_pairs(policies: Sequence[str], count: int) -> dict:
    """Return the report's k = 2 section: two-pin policies against the exact best pair.

    k = 2 pins at w = :data:`PAIR_GAIN` on held-out directed Erdős–Rényi N = 10 scenarios
    (``default_rng([PAIR_SEED, i])``): every ``NAME=PATH`` policy (:func:`pin_env.evaluation.loaders.pair_agent`),
    the average system's best pair and each heuristic's top two (:func:`compare_sets`).

    Parameters
    ----------
    policies : sequence of str
        ``--pair-policy`` values.
    count : int
        Number of scenarios.

    Returns
    -------
    dict
        ``title``, ``count``, ``seed``, ``gain``, ``spec``, ``results`` (:func:`compare_sets`), ``policies``,
        ``wall_seconds``.
    """
    start = time.perf_counter()
    scenarios = held_out(SPEC, count, PAIR_SEED)
    heuristics = {h: make_agent(h) for h in HEURISTICS if h != "average_system"}
    scorers = dict(pair_agent(t) for t in policies)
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


def format_table(results: dict[str, dict], title: str = "") -> str:
    """Format :func:`compare_single` / :func:`compare_sets` results as plain text, oracle first, best top-1 next.

    Parameters
    ----------
    results : dict of str to dict
        Row name → summary.
    title : str
        A first line.

    Returns
    -------
    str
    """
    lines = [title] if title else []
    lines.append(f"{'agent':22s} {'top-1':>7s} {'mean norm. regret':>18s} {'median':>9s} {'s/scenario':>11s}")
    order = sorted(results, key=lambda n: (n != "oracle", -results[n]["top1"], results[n]["normalized_regret"]))
    for name in order:
        r = results[name]
        lines.append(
            f"{name:22s} {r['top1']:7.3f} {r['normalized_regret']:18.4f} "
            f"{r['median_normalized_regret']:9.4f} {r['seconds_per_scenario']:11.4f}"
        )
    return "\n".join(lines)


def plot_results(
    results: dict[str, dict], path: Path, title: str, highlight: tuple[str, ...] = ("policy", "node_scorer")
) -> None:
    """Bar charts of top-1 agreement and mean normalized regret per agent (``highlight`` in red).

    Parameters
    ----------
    results : dict of str to dict
        Row name → summary.
    path : pathlib.Path
        The PNG to write.
    title : str
        The figure's title.
    highlight : tuple of str
        Rows drawn in red.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib: the plot extra
    from matplotlib.figure import Figure

    names = [n for n in sorted(results, key=lambda n: -results[n]["top1"]) if n != "oracle"]
    fig = Figure(figsize=(9, 3.4), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    colors = ["tab:red" if n in highlight else "tab:blue" for n in names]
    ax1.barh(names, [results[n]["top1"] for n in names], color=colors)
    ax1.set_xlabel("top-1 agreement with the oracle")
    ax1.set_xlim(0, 1)
    ax1.invert_yaxis()
    ax2.barh(names, [results[n]["normalized_regret"] for n in names], color=colors)
    ax2.set_xlabel("mean normalized regret (b − b*)/|b*|")
    ax2.invert_yaxis()
    ax2.set_yticklabels([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
