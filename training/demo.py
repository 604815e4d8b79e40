"""The end-to-end demonstration run by ``bash scripts/demo.sh``.

1. The paper example: the exact ranking of system 1 (``pin-env rank``) and the switching-period
   threshold of the threshold example (``pin-env threshold``).
2. The shipped policies (``training/models/``) against the exact oracle and the graph heuristics on
   held-out random scenarios: single pin at N = 10, the size-generalising policy at N = 50, and
   k = 2 pins against the exact best pair (the greedy graph network ``gnn-budget-k2`` and the two
   PettingZoo controllers of ``gnn-marl-k2``, which replaces the node-scoring ``ppo-marl-k2``: 0.728 against
   0.562 on the 400-scenario k = 2 set); tables printed, JSON and plots written.
3. Optionally (``--train-seconds S``, at most 180) a short PPO run of the node-scoring policy.

Everything is written under ``--out`` (default ``outputs/demo``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pin_env.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "training" / "models"


def _section(title: str) -> None:
    print()
    print(f"== {title} ==", flush=True)


def _evaluate_models(out: Path, count: int) -> None:
    """Evaluate the demo's models: single pins and k = 2 sets.

    Single pins go through the evaluation harness (:func:`pin_env.evaluation.harness.evaluate_agents` and its
    report); k = 2 sets through :func:`pin_env.evaluation.sets.compare_sets` (the harness scores single pins only).
    """
    from pin_env.agents import make_agent
    from pin_env.agents.graph import GraphNetAgent
    from pin_env.agents.scorer import MultiControllerAgent, NodeScoringAgent
    from pin_env.evaluation.harness import evaluate_agents
    from pin_env.evaluation.loaders import build_agents
    from pin_env.evaluation.report import write_report
    from pin_env.evaluation.sets import HEURISTICS, SPEC, compare_sets, format_table, held_out, plot_results
    from training.train import MULTI_AGENT_ENVS

    evaluations = []
    jobs = [  # (model folder, N, k, scenarios)
        ("ppo-scorer-n10", 10, 1, count),
        ("ppo-scorer-sizes", 50, 1, max(5, count // 10)),
        ("gnn-n10", 10, 1, count),
        ("gnn-budget-k2", 10, 2, max(10, count // 2)),
        ("gnn-marl-k2", 10, 2, max(10, count // 2)),
    ]
    for name, N, k, n_sc in jobs:
        path = MODELS / name / ("model.pt" if name.startswith("gnn-") else "model.zip")
        if not path.exists():
            print(f"(no shipped model {path.relative_to(ROOT)}; skipped)")
            continue
        start = time.perf_counter()
        scenarios = held_out(dict(SPEC, num_nodes=N), n_sc)
        run = json.loads((path.parent / "run.json").read_text())
        if path.suffix == ".pt":
            scorer = GraphNetAgent(path, name=name)
        else:
            scorer = (
                MultiControllerAgent(path, name=name)
                if run["env"] in MULTI_AGENT_ENVS
                else NodeScoringAgent(path, name=name)
            )
        title = (
            f"{name}: N = {N}, k = {k}, {n_sc} held-out Erdős–Rényi scenarios (p = 4, edge prob 0.3, "
            f"T ~ U[0.5, 8], gains {{1, 5, 10}}{', w = 10' if k > 1 else ''})"
        )
        if k == 1:
            agents = {"oracle": make_agent("oracle"), name: scorer, **build_agents(list(HEURISTICS))}
            result = evaluate_agents(agents, scenarios, name=f"{name}-N{N}")
            evaluations.append(result)
            print(title)
            print(result.table())
        else:
            results = compare_sets(
                scenarios, k, 10.0, {h: make_agent(h) for h in HEURISTICS if h != "average_system"}, scorer
            )
            print(format_table(results, title))
            stem = f"eval-{name}-N{N}-k{k}"
            (out / f"{stem}.json").write_text(
                json.dumps({"model": name, "num_nodes": N, "k": k, "results": results}, indent=2) + "\n"
            )
            plot_results(results, out / f"{stem}.png", title)
        print(f"({time.perf_counter() - start:.1f} s)")
        print()
    if evaluations:
        write_report(evaluations, out, command="python -m training.demo")


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.demo``; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="outputs/demo", help="output folder (default: outputs/demo)")
    parser.add_argument("--count", type=int, default=100, help="held-out scenarios at N = 10 (default 100)")
    parser.add_argument(
        "--train-seconds",
        type=float,
        default=0.0,
        help="also run a short PPO training of this many seconds (at most 180; default 0: none)",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    import torch

    torch.set_num_threads(1)

    _section("Exact ranking of the paper's system 1 at T = 6 (0-based nodes; smaller b is faster)")
    status = cli_main(["rank", "paper-system-1"])
    if status:
        return status
    from pin_env import load_scenario, rank_pinnings

    for name in ("paper-system-1", "paper-system-2", "paper-threshold-example"):
        sc = load_scenario(name)
        ranking = rank_pinnings(sc.system, sc.period, sc.gains)
        (out / f"rank-{name}.json").write_text(json.dumps(ranking.to_dict(), indent=2) + "\n")

    _section("Switching-period threshold of the paper's threshold example (Theorem 3)")
    status = cli_main(["threshold", "paper-threshold-example"])
    if status:
        return status

    _section("Shipped policies against the exact oracle and the heuristics (held-out scenarios)")
    _evaluate_models(out, args.count)

    if args.train_seconds > 0:
        seconds = min(float(args.train_seconds), 180.0)
        _section(f"A short training run ({seconds:.0f} s) of the node-scoring policy")
        from training.train import main as train_main

        status = train_main(
            [
                "--algo",
                "ppo",
                "--conf-file",
                str(ROOT / "training" / "hyperparams" / "ppo_scorer.yml"),
                "--env-kwargs",
                json.dumps({"pool_size": 128}),
                "--timesteps",
                str(int(seconds * 150)),
                "--max-seconds",
                str(seconds),
                "--seed",
                "0",
                "--out",
                str(out / "train"),
                "--eval-freq",
                "10000",
                "--eval-episodes",
                "100",
                "--checkpoint-freq",
                "10000",
            ]
        )
        if status:
            return status

    _section("Done")
    trained = ", train/ (model.zip, eval.csv, tb/)" if args.train_seconds > 0 else ""
    print(
        f"outputs in {out.resolve()} ({time.perf_counter() - start:.1f} s): rank-*.json, results.md, "
        f"results/*.csv and figures/*.png (single pins), eval-*-k2.json/.png (k = 2){trained}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
