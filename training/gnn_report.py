"""The switching-graph models' results: held-out sets, the oracle, the paper's rule and heuristics.

    python -m training.gnn_report --out docs/ [--workers 2] [--scale 1.0]

Scores every shipped ``training/models/gnn-*`` model (and, where a folder has them, its pretraining-only
network ``pretrain/model.pt`` and its network after PPO ``ppo/model.pt``, so that what PPO adds is a row) with
:func:`pin_env.evaluation.sets.compare_single` on the sets of :data:`training.gnn_sets.EVAL_SETS` plus gnn-n10's
own distribution, and the two-pin models with :func:`pin_env.evaluation.sets.compare_sets` against the exact best
pair. Writes ``OUT/results/gnn.json`` and replaces the block between ``<!-- gnn:begin -->`` and
``<!-- gnn:end -->`` of ``OUT/results.md`` (appended if absent). Scenario i of a set with seed s is
``generate_scenario(spec, default_rng([s, i]))``; no training label used these seeds.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

MODELS = Path(__file__).resolve().parent / "models"
HEURISTICS = ("average_system", "grounded_laplacian", "out_degree", "pagerank")
BEGIN, END = "<!-- gnn:begin -->", "<!-- gnn:end -->"
#: (set name, spec key in EVAL_SETS or "n10", count, seed, models scored on it)
PLAN = [
    (
        "gnn-n10 distribution",
        "n10",
        2000,
        2024,
        ("gnn-n10", "gnn-n10 (pretrain only)", "gnn-n10 (after PPO)", "gnn-mixed"),
    ),
    ("er-directed-n10", "er-directed-n10", 400, 3001, ("gnn-mixed", "gnn-n10")),
    ("er-undirected-n10", "er-undirected-n10", 400, 3002, ("gnn-mixed", "gnn-n10")),
    ("ba-n20", "ba-n20", 400, 3003, ("gnn-mixed",)),
    ("ws-n20", "ws-n20", 400, 3004, ("gnn-mixed",)),
    ("p3", "p3", 400, 3005, ("gnn-mixed",)),
    ("p6", "p6", 400, 3006, ("gnn-mixed",)),
    ("dirichlet-dwell", "dirichlet-dwell", 400, 3007, ("gnn-mixed",)),
    ("reversing-coupling", "reversing-coupling", 400, 3008, ("gnn-mixed", "gnn-n10")),
    ("positive-coupling", "positive-coupling", 400, 3009, ("gnn-mixed",)),
    ("er-n50", "er-n50", 400, 3010, ("gnn-mixed", "gnn-n10")),
    ("er-n100", "er-n100", 400, 3011, ("gnn-mixed", "gnn-n10")),
]
PAIR_MODELS = ("gnn-budget-k2", "gnn-marl-k2", "gnn-marl-k2 (after PPO)")
PAIR_COUNT, PAIR_SEED, PAIR_GAIN = 400, 606, 10.0


def model_paths() -> dict[str, Path]:
    """Row name → model.pt of every shipped switching-graph model (and pretraining-only networks)."""
    out = {}
    for folder in sorted(MODELS.glob("gnn-*")):
        if (folder / "model.pt").is_file():
            out[folder.name] = folder / "model.pt"
        if (folder / "pretrain" / "model.pt").is_file():
            out[f"{folder.name} (pretrain only)"] = folder / "pretrain" / "model.pt"
        if (folder / "ppo" / "model.pt").is_file():
            out[f"{folder.name} (after PPO)"] = folder / "ppo" / "model.pt"
    return out


def _spec(key: str) -> dict:
    from training.gnn_sets import EVAL_SETS, N10_SPEC

    return N10_SPEC if key == "n10" else EVAL_SETS[key]


def run_set(job) -> dict:
    """Compare the graph networks and heuristics on one evaluation set; ``job = (name, key, count, seed, models)``."""
    name, key, count, seed, models = job
    import torch

    from pin_env.agents import make_agent
    from pin_env.evaluation.sets import compare_single, held_out
    from pin_env.policies.agent import GraphPolicyAgent

    torch.set_num_threads(1)
    paths = model_paths()
    agents = {m: GraphPolicyAgent.load(paths[m], name=m) for m in models if m in paths}
    agents |= {h: make_agent(h) for h in HEURISTICS}
    start = time.perf_counter()
    results = compare_single(held_out(_spec(key), count, seed), agents)
    return {
        "set": name,
        "spec": _spec(key),
        "count": count,
        "seed": seed,
        "results": results,
        "wall_seconds": round(time.perf_counter() - start, 1),
    }


def run_pairs(count: int) -> dict | None:
    """Compare the two-pin models with the exact best pair on ``count`` scenarios (None without them)."""
    from pin_env.agents import make_agent
    from pin_env.evaluation.sets import compare_sets, held_out
    from pin_env.policies.agent import GraphPolicyAgent
    from training.gnn_sets import N10_SPEC

    paths = model_paths()
    scorers = {m: GraphPolicyAgent.load(paths[m], name=m) for m in PAIR_MODELS if m in paths}
    if not scorers:
        return None
    start = time.perf_counter()
    rows = compare_sets(
        held_out(N10_SPEC, count, PAIR_SEED),
        2,
        PAIR_GAIN,
        {h: make_agent(h) for h in HEURISTICS if h != "average_system"},
        scorers=scorers,
    )
    return {
        "set": "k = 2 pins",
        "spec": N10_SPEC,
        "count": count,
        "seed": PAIR_SEED,
        "gain": PAIR_GAIN,
        "results": rows,
        "wall_seconds": round(time.perf_counter() - start, 1),
    }


def _row(name: str, r: dict) -> str:
    return (
        f"| `{name}` | {r['top1']:.3f} | {r.get('within_1pct', float('nan')):.3f} | "
        f"{r['normalized_regret']:.4f} | {r['median_normalized_regret']:.4f} | "
        f"{1000 * r['seconds_per_scenario']:.3g} |"
    )


def _table(res: dict) -> list[str]:
    """One set's agents, the oracle first, then by top-1."""
    head = [
        "| agent | top-1 | within 1 % | mean (b − b*)/\\|b*\\| | median | ms / decision |",
        "|:---|---:|---:|---:|---:|---:|",
    ]
    return head + [_row(n, res[n]) for n in sorted(res, key=lambda n: (n != "oracle", -res[n]["top1"]))]


def markdown(sets: list[dict], pairs: dict | None, command: str) -> str:
    """Format the graph-network section of docs/results.md."""
    lines = [
        BEGIN,
        "## Switching-graph network policies (`gnn-*`, `pin_env.policies`)",
        "",
        "A graph network over the switching sequence (`pin_env/policies/network.py`): every topology's "
        "adjacency in switching order, message passing with weights shared across topologies, a per-candidate "
        "stage; pretrained on oracle labels of the whole b table (`training/pretrain.py`), then PPO "
        "(`training/finetune.py`). A `(pretrain only)` row is a network before PPO, an `(after PPO)` row "
        "the network after it (for gnn-n10 PPO lowered top-1, so the shipped `gnn-n10` is the pretrained "
        "network). Columns as above; "
        "within 1 %: b − b* ≤ 0.01·|b*|. The heuristics pin with the grid's largest gain. Regenerate with",
        "",
        "```sh",
        command,
        "```",
        "",
    ]
    lines += [
        "| set | N | p | scenarios | best gain not the largest | `average_system` | best gnn | gnn − avg |",
        "|:---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in sets:
        res = s["results"]
        gnn = {k: v for k, v in res.items() if k.startswith("gnn")}
        best = max(gnn, key=lambda k: gnn[k]["top1"]) if gnn else None
        avg = res["average_system"]["top1"]
        spec = s["spec"]
        tail = f"{gnn[best]['top1']:.3f} (`{best}`) | {gnn[best]['top1'] - avg:+.3f} |" if best else "– | – |"
        lines.append(
            f"| {s['set']} | {spec['num_nodes']} | {spec['num_topologies']} | {s['count']} | "
            f"{res['oracle']['best_gain_not_largest']:.1%} | {avg:.3f} | " + tail
        )
    lines.append("")
    for s in sets:
        lines += [
            f"### {s['set']}",
            "",
            f"{s['count']} scenarios, seed {s['seed']}, "
            f"{s['results']['oracle']['best_gain_not_largest']:.1%} of them with a best gain that is not the "
            f"grid's largest; wall time {s['wall_seconds']} s. Spec:",
            "",
            "```json",
            json.dumps(s["spec"]),
            "```",
            "",
            *_table(s["results"]),
            "",
        ]
    if pairs:
        lines += [
            f"### k = 2 pins (w = {pairs['gain']:g}) against the exact best pair",
            "",
            f"{pairs['count']} scenarios of the gnn-n10 distribution, seed {pairs['seed']} (the same as the "
            "k = 2 section above); `gnn-budget-k2` picks greedily, each pick scored with the earlier one "
            "pinned, trained on pair labels; `gnn-marl-k2` is that network as the two controllers of "
            "`multi_pinning-v0` (round 1: controller j plays step j of the network's greedy chain; round 2: "
            "controller 0 best-responds to controller 1's pin); `gnn-marl-k2 (after PPO)` is it after PPO "
            "as those controllers (SuperSuit), which lowered validation top-1, so it is not the shipped "
            "network.",
            "",
            *_table(pairs["results"]),
            "",
        ]
    lines.append(END)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.gnn_report``; return the exit status."""
    p = argparse.ArgumentParser(prog="python -m training.gnn_report", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--scale", type=float, default=1.0, help="multiply every set's scenario count (quick runs)")
    p.add_argument(
        "--pairs-only",
        action="store_true",
        help="recompute only the k = 2 table; the single-pin sets are read from OUT/results/gnn.json",
    )
    args = p.parse_args(argv)
    jobs = [(n, k, max(2, int(c * args.scale)), s, m) for n, k, c, s, m in PLAN]
    start = time.perf_counter()
    if args.pairs_only:
        sets = json.loads((Path(args.out) / "results" / "gnn.json").read_text(encoding="utf-8"))["sets"]
    elif args.workers > 1:  # not a multiprocessing.Pool: its daemonic workers may not start the core's own pool
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            sets = list(pool.map(run_set, jobs))
    else:
        sets = [run_set(j) for j in jobs]
    pairs = run_pairs(max(2, int(PAIR_COUNT * args.scale)))
    out = Path(args.out)
    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "results" / "gnn.json").write_text(json.dumps({"sets": sets, "pairs": pairs}, indent=2) + "\n")
    command = (
        "python -m training.gnn_report --out " + str(args.out) + (f" --scale {args.scale:g}" if args.scale != 1 else "")
    )
    block = markdown(sets, pairs, command)
    md = out / "results.md"
    text = md.read_text(encoding="utf-8") if md.exists() else ""
    if BEGIN in text and END in text:
        text = text[: text.index(BEGIN)] + block + text[text.index(END) + len(END) + 1 :]
    else:
        text = text + ("\n" if text else "") + block
    md.write_text(text, encoding="utf-8")
    print(block)
    print(f"wrote {md} and {out / 'results' / 'gnn.json'} ({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
