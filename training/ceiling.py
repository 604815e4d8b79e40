"""How far can the node-scoring policy's features go? A supervised ceiling for the RL target.

    python -m training.ceiling --train 8000 --test 500 --epochs 60 --seed 0

The same :class:`pin_env.policies.scorer.NodeScorer` (same features, same shared MLP) that PPO trains is
fitted here *with the oracle's labels*: every training scenario's exact ranking
(:func:`pin_env.core.ranking.rank_pinnings`) gives the best candidate, and the scorer's softmax over
candidates is trained by cross-entropy on it (Adam, full information, many more scenarios than a
15-minute PPO run sees). Its held-out top-1 agreement is an estimate of the best any policy reading
these features can do, whatever the RL algorithm; where it stays below a target, the features (not
PPO's sample efficiency) are what limits the policy.

Scenarios come from the training spec of ``training/hyperparams/ppo_scorer.yml`` (directed
Erdős–Rényi, N = 10, p = 4, T ~ U[0.5, 8], gains {1, 5, 10}); training scenarios from
``default_rng([seed, 0, i])``, held-out ones from ``default_rng([seed, 1, i])``. Observations are
built by ``pin_env/Pinning-v0`` itself. Prints a table (this scorer on the training and held-out
sets, and the average-system heuristic on the held-out set) and writes ``--json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from pathlib import Path

import numpy as np

from pin_env.evaluation.metrics import agrees, normalized_regret
from pin_env.evaluation.sets import SPEC


def _labelled(job: tuple[int, int, int, int]) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Label scenarios ``start .. start + count - 1`` of stream ``which``; ``job = (seed, which, count, start)``.

    Returns (observation, speeds (N, G), average-system speeds (N, G)) per scenario.
    """
    seed, which, count, start = job
    from threadpoolctl import threadpool_limits

    import pin_env  # noqa: F401
    from pin_env.core.average import average_speeds
    from pin_env.core.ranking import rank_pinnings
    from pin_env.envs.pinning import PinningEnv
    from pin_env.scenarios.generate import generate_scenario

    out = []
    with threadpool_limits(1):
        env = PinningEnv(SPEC, action_format="discrete", pool_size=0)
        for i in range(start, start + count):
            sc = generate_scenario(SPEC, np.random.default_rng([seed, which, i]))
            obs = env.observe(sc.system, sc.period)
            ranking = rank_pinnings(sc.system, sc.period, sc.gains)
            out.append((obs, ranking.speeds, average_speeds(sc.system, sc.gains)))
        env.close()
    return out


def labelled_scenarios(seed: int, which: int, count: int, workers: int) -> list:
    """``count`` labelled scenarios, computed in ``workers`` processes (one BLAS thread each)."""
    chunks = [(seed, which, len(part), int(part[0])) for part in np.array_split(np.arange(count), workers) if len(part)]
    if workers <= 1 or len(chunks) == 1:
        return [row for chunk in chunks for row in _labelled(chunk)]
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    with ctx.Pool(len(chunks)) as pool:
        return [row for part in pool.map(_labelled, chunks) for row in part]


def _score(picks: np.ndarray, speeds: np.ndarray) -> dict:
    """Top-1 agreement and mean / median normalized regret of flat candidate indices ``picks``."""
    flat = speeds.reshape(len(speeds), -1)
    b = flat[np.arange(len(flat)), picks]
    b_star = flat.min(axis=1)
    regret = normalized_regret(b, b_star)
    agree = agrees(b, b_star)
    return {
        "top1": float(agree.mean()),
        "normalized_regret": float(regret.mean()),
        "median_normalized_regret": float(np.median(regret)),
        "scenarios": len(b),
    }


def fit(train: list, test: list, epochs: int, hidden: int, seed: int, lr: float = 1e-3) -> dict:
    """Fit a fresh NodeScorer to the oracle's labels; its train / held-out scores and the average system's."""
    import torch as th

    from pin_env.policies.scorer import NodeScorer, ObsSpec

    th.manual_seed(seed)
    spec = ObsSpec(num_topologies=4, state_dim=2, num_gains=3)
    scorer = NodeScorer(spec, "flat", hidden)

    def tensors(rows):
        obs = th.as_tensor(np.stack([r[0] for r in rows]))
        with th.no_grad():
            x, valid = scorer.features(obs)
        return x, valid, np.stack([r[1] for r in rows])

    x_tr, v_tr, b_tr = tensors(train)
    x_te, v_te, b_te = tensors(test)
    labels = th.as_tensor(b_tr.reshape(len(b_tr), -1).argmin(axis=1))
    opt = th.optim.Adam(scorer.parameters(), lr=lr)
    for _ in range(epochs):
        for batch in th.randperm(len(labels)).split(256):
            logits = scorer.scores_from_features(x_tr[batch], v_tr[batch]).reshape(len(batch), -1)
            loss = th.nn.functional.cross_entropy(logits, labels[batch])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with th.no_grad():
        pick_tr = scorer.scores_from_features(x_tr, v_tr).reshape(len(b_tr), -1).argmax(1).numpy()
        pick_te = scorer.scores_from_features(x_te, v_te).reshape(len(b_te), -1).argmax(1).numpy()
    avg = np.stack([r[2] for r in test])
    return {
        "supervised_scorer_train": _score(pick_tr, b_tr),
        "supervised_scorer_held_out": _score(pick_te, b_te),
        "average_system_held_out": _score(avg.reshape(len(avg), -1).argmin(axis=1), b_te),
    }


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.ceiling``; return the exit status."""
    p = argparse.ArgumentParser(prog="python -m training.ceiling", description=__doc__.split("\n\n")[0])
    p.add_argument("--train", type=int, default=8000, help="labelled training scenarios (default 8000)")
    p.add_argument("--test", type=int, default=500, help="held-out scenarios (default 500)")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes labelling scenarios (default 2)")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    for name in ("train", "test", "epochs", "hidden", "workers"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    import torch

    torch.set_num_threads(1)
    start = time.perf_counter()
    train = labelled_scenarios(args.seed, 0, args.train, args.workers)
    test = labelled_scenarios(args.seed, 1, args.test, args.workers)
    label_seconds = time.perf_counter() - start
    results = fit(train, test, args.epochs, args.hidden, args.seed)
    print(
        f"supervised ceiling of the node-scoring features: {args.train} labelled training scenarios, "
        f"{args.test} held out, {args.epochs} epochs (labelling {label_seconds:.0f} s, "
        f"total {time.perf_counter() - start:.0f} s)"
    )
    print(f"{'':34s} {'top-1':>7s} {'mean norm. regret':>18s} {'median':>8s}")
    for name, r in results.items():
        print(f"{name:34s} {r['top1']:7.3f} {r['normalized_regret']:18.4f} {r['median_normalized_regret']:8.4f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"args": vars(args), "spec": SPEC, "results": results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
