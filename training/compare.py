"""Compare agents with the exact oracle on held-out generated scenarios (single pin and k-sets).

A lean harness for the training work and the demo (the full harness is ``training/evaluate.py``):

    python -m training.compare --model training/models/gnn-n10/model.pt --spec SPEC --count 200 --seed 2024 \\
        [--heuristics average_system,out_degree] [--json OUT]

SPEC is a generator spec (a JSON file or inline JSON) of any family, N or p.

Top-1 agreement: the agent's b is within 1e-9 (relative) of b*. Normalized regret: (b − b*) / |b*|; within 1 %:
b − b* ≤ 0.01 |b*|.
Held-out scenarios come from ``numpy.random.default_rng([seed, i])``, a stream no training pool uses. Every
oracle computation runs in this process with one BLAS thread (``n_jobs=1``), so its time compares one thread
with one thread, and the harness is safe inside worker processes.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from agents.loading import load_model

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
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 10,
    "num_topologies": 4,
    "edge_prob": 0.3,
    "directed": True,
    "period": {"uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0, 10.0],
}
AGREE_RTOL = 1e-9


def held_out(spec: dict, count: int, seed: int = 2024):
    """``count`` scenarios drawn from ``spec`` with ``default_rng([seed, i])``."""
    from pin_env.scenarios.generate import generate_scenario

    return [generate_scenario(spec, np.random.default_rng([seed, i])) for i in range(count)]


def _summary(rows: list[tuple[bool, float]], seconds: float) -> dict:
    a = np.array(rows, dtype=float)
    return {
        "top1": float(a[:, 0].mean()),
        "within_1pct": float(np.mean(a[:, 1] <= 0.01)),
        "normalized_regret": float(a[:, 1].mean()),
        "median_normalized_regret": float(np.median(a[:, 1])),
        "seconds_per_scenario": seconds / len(rows),
        "scenarios": len(rows),
    }


def compare_single(scenarios, agents: dict) -> dict[str, dict]:
    """Single-node pinning: every agent's choice against :func:`pin_env.core.ranking.rank_pinnings`.
    The ``oracle`` row also has ``best_gain_not_largest``: the share of scenarios whose best gain is not
    the grid's largest (where the gain is a real decision)."""
    from threadpoolctl import threadpool_limits

    from pin_env.core.ranking import rank_pinnings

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
                b = float(ranking.speeds[pin.nodes[0], list(sc.gains).index(pin.gains[0])])
                rows[name].append(
                    (b <= b_star + AGREE_RTOL * max(1.0, abs(b_star)), (b - b_star) / max(abs(b_star), 1e-12))
                )
    out = {name: _summary(r, seconds[name]) for name, r in rows.items()}
    out["oracle"]["best_gain_not_largest"] = not_largest / max(1, len(scenarios))
    return out


def compare_sets(
    scenarios, k: int, gain: float, agents: dict, scorer=None, scorers: dict | None = None
) -> dict[str, dict]:
    """k pinned nodes at gain w: the exact best set (:func:`pin_env.core.ranking.best_pinning_set`) against
    the scorer's picks (``scorer.select_set``: the budget policy's greedy picks or the k controllers of a
    :class:`agents.scorer.MultiControllerAgent`), the top-k of each heuristic's scores, and the
    average system's best set. ``scorer`` is the row ``policy``; ``scorers`` adds more such rows by name,
    all scored on the same scenarios against one oracle computation."""
    from threadpoolctl import threadpool_limits

    from pin_env.core.average import average_speeds_of
    from pin_env.core.ranking import best_pinning_set
    from pin_env.core.speed import sync_speeds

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
            best = best_pinning_set(S, T, k, gain, n_jobs=1)
            seconds["oracle"] += time.perf_counter() - t
            b_star = best.speed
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
            w = np.zeros((len(choices), N))
            for row, nodes in enumerate(choices.values()):
                np.add.at(w[row], list(nodes), gain)  # a node chosen twice (two controllers) gets 2 w
            speeds = sync_speeds(S, w, T, n_jobs=1)
            rows["oracle"].append((True, 0.0))
            for name, b in zip(choices, speeds, strict=True):
                rows[name].append(
                    (b <= b_star + AGREE_RTOL * max(1.0, abs(b_star)), (b - b_star) / max(abs(b_star), 1e-12))
                )
    return {name: _summary(r, seconds[name]) for name, r in rows.items()}


def format_table(results: dict[str, dict], title: str = "") -> str:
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
    """Bar charts of top-1 agreement and mean normalized regret per agent (``highlight`` in red)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def read_spec(text: str) -> dict:
    """A generator spec from a JSON file path or inline JSON, validated and normalised (a ValidationError names
    ``--spec``)."""
    from pin_env.scenarios.generate import load_spec, validate_spec

    return validate_spec(load_spec(text, "--spec"), "spec")


class _ModelMismatch(Exception):
    pass


def load_scorer(path: str, spec: dict, k: int | None):
    """(agent, k) for a model file: a switching-graph network (``.pt``, any N, p, n, gain grid) or a
    NodeScoringPolicy ``model.zip`` (fixed p, n and number of gains: a mismatch with ``spec`` is one clear
    error naming both)."""
    if str(path).endswith(".pt"):
        from pin_env.policies.agent import GraphPolicyAgent
        from pin_env.policies.agent import load_model as load_network

        net, meta = load_network(path)
        agent = GraphPolicyAgent(
            net,
            rotations=int(meta.get("rotations", 1)),
            name="policy",
            controllers=int(meta.get("controllers", 0)),
            rounds=int(meta.get("rounds", 1)),
        )
        if agent.controllers and k is not None and k != agent.controllers:
            raise _ModelMismatch(f"--k {k}: {path} plays k = {agent.controllers} controllers")
        return agent, int(meta.get("k", 1)) if k is None else k
    from stable_baselines3 import PPO

    from agents.scorer import MultiControllerAgent, NodeScoringAgent

    model = load_model(PPO, path)
    obs_spec = getattr(model.policy, "obs_spec", None)
    if obs_spec is None:
        raise _ModelMismatch(f"{path} is not a NodeScoringPolicy model (policy {type(model.policy).__name__})")
    n = (
        2
        if spec["A"] in ("paper", "paper-system-2")
        else len(spec["A"])
        if isinstance(spec["A"], list)
        else spec.get("state_dim", 2)
    )
    want = {
        "num_topologies": spec["num_topologies"],
        "state_dim": n,
        "num_gains": len(spec["gains"]) if (k or 1) == 1 and not obs_spec.controllers else 1,
    }
    have = {key: getattr(obs_spec, key) for key in want}
    if want != have:
        raise _ModelMismatch(f"{path} was built for observations with {have}; the spec gives {want}")
    multi = obs_spec.controllers > 0
    if multi:
        if k is not None and k != obs_spec.controllers:
            raise _ModelMismatch(f"--k {k}: {path} is a multi-controller policy for k = {obs_spec.controllers}")
        return MultiControllerAgent(model, name="policy"), obs_spec.controllers
    return NodeScoringAgent(model, name="policy"), 1 if k is None else k


def main(argv: list[str] | None = None) -> int:
    from agents import make_agent, registered_agents
    from pin_env.errors import PinEnvError

    p = argparse.ArgumentParser(prog="python -m training.compare", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--model",
        required=True,
        help="a switching-graph network model.pt (pin_env.policies) or a "
        "NodeScoringPolicy model.zip (single pin, budget or multi-controller)",
    )
    p.add_argument(
        "--spec",
        default=None,
        help="a generator spec of the held-out scenarios: a JSON file or "
        "inline JSON, any family, N or p (default: the N = 10 set, with --num-nodes)",
    )
    p.add_argument("--num-nodes", type=int, default=10, help="N of the default set (without --spec)")
    p.add_argument("--count", type=int, default=200)
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument(
        "--k", type=int, default=None, help="pinned nodes (default: the model's; k > 1: k nodes at gain --gain)"
    )
    p.add_argument("--gain", type=float, default=None, help="the gain of k > 1 (default: the spec's largest)")
    p.add_argument("--heuristics", default=",".join(HEURISTICS))
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--plot", default=None, help="write a bar chart here (PNG)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    try:
        spec = read_spec(args.spec) if args.spec else dict(SPEC, num_nodes=args.num_nodes)
        names = [h for h in args.heuristics.split(",") if h]
        unknown = [h for h in names if h not in registered_agents()]
        if unknown:
            p.error(f"--heuristics: unknown agent {unknown[0]!r} (known: {', '.join(registered_agents())})")
        scorer, k = load_scorer(args.model, spec, args.k)
        start = time.perf_counter()
        scenarios = held_out(spec, args.count, args.seed)
        if k == 1:
            results = compare_single(scenarios, {"policy": scorer, **{n: make_agent(n) for n in names}})
        else:
            gain = args.gain if args.gain is not None else max(spec["gains"])
            results = compare_sets(
                scenarios, k, gain, {n: make_agent(n) for n in names if n != "average_system"}, scorer
            )
    except (PinEnvError, _ModelMismatch) as exc:
        print(f"compare: error: {exc}", file=sys.stderr)
        return 2
    title = f"{args.count} held-out scenarios of {spec.get('family')} (k = {k}, seed {args.seed})"
    print(format_table(results, title))
    print(f"({time.perf_counter() - start:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"spec": spec, "k": k, "results": results}, indent=2) + "\n")
    if args.plot:
        plot_results(results, Path(args.plot), title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
