"""One decision of the switching-graph policy against the exact oracle (N = 100) and screening (N = 1000).

    PYTHONPATH=. python benchmarks/bench_gnn.py --model training/models/gnn-mixed/model.pt [--verify-top K] [--json OUT]

Everything runs in this process with one BLAS thread and one torch thread, timed in the same run (CPU
time of this process, ``time.process_time``):

* N = 100 (``gnn_sets.er_spec(100)``: directed ER at mean degree 3, p = 4, gains {1, 5, 10}): seconds per
  decision of :func:`pin_env.core.ranking.rank_pinnings` and of the policy (with the model's test-time
  rotations and with none), their ratio, and whether the policy's pick is the oracle's.
* N = 1000 (the same family, one gain w = 10): the policy against
  :func:`pin_env.core.screening.screen_pinnings` (top 10): seconds, whether they pick the same node, and the
  exact b of both picks (the exhaustive ranking, N exact candidates of a 2000-dimensional system, is not
  affordable here).
* ``--verify-top K`` (K > 0): at N = 100 also the verified shortlist (``GraphPolicyAgent(verify_top=K)``,
  the model's rotations plus K exact b): seconds per decision, its ratio to ``rank_pinnings`` and its
  agreement with the oracle (JSON keys ``verify_top``, ``policy_verified_s``, ``speedup_verified``,
  ``agreement_verified``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))  # training.gnn_sets: run from a checkout
from _machine import contention, cpu_model, cpu_times  # noqa: E402

from pin_env.core.ranking import rank_pinnings  # noqa: E402
from pin_env.core.screening import screen_pinnings  # noqa: E402
from pin_env.core.speed import sync_speeds  # noqa: E402
from pin_env.policies.agent import GraphPolicyAgent  # noqa: E402
from pin_env.scenarios.generate import generate_scenario  # noqa: E402
from training.gnn_sets import er_spec  # noqa: E402


def timed(fn):
    """Seconds of this process's CPU time for ``fn()`` and its result.

    CPU time, not wall time: on a shared machine wall time also counts the waits for a core, which
    inflates the oracle's longer calls more than the policy's and so flatters the ratio. Both sides
    run in this process with one thread, so CPU time is their whole cost.
    """
    start = time.process_time()
    out = fn()
    return time.process_time() - start, out


def main() -> int:
    import torch
    from threadpoolctl import threadpool_limits

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True)
    p.add_argument("--count", type=int, default=5, help="scenarios at N = 100")
    p.add_argument("--large-count", type=int, default=2, help="scenarios at N = 1000")
    p.add_argument("--seed", type=int, default=77)
    p.add_argument("--verify-top", type=int, default=0, help="K > 0: also time the verified shortlist of K")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    agent = GraphPolicyAgent.load(args.model)
    plain = GraphPolicyAgent(agent.net, rotations=1)
    verified = GraphPolicyAgent(agent.net, rotations=agent.rotations, verify_top=args.verify_top)
    stat = cpu_times()
    rows = []
    with threadpool_limits(1):
        spec = er_spec(100)
        for i in range(args.count):
            sc = generate_scenario(spec, np.random.default_rng([args.seed, i]))
            t_oracle, ranking = timed(lambda s=sc: rank_pinnings(s.system, s.period, s.gains, n_jobs=1))
            t_pol, pin = timed(lambda s=sc: agent.select(s.system, s.period, s.gains))
            t_plain, pin1 = timed(lambda s=sc: plain.select(s.system, s.period, s.gains))
            best = ranking.best
            row = {
                "N": 100,
                "oracle_s": t_oracle,
                "policy_s": t_pol,
                "policy_no_rotation_s": t_plain,
                "agrees": pin == best,
                "agrees_no_rotation": pin1 == best,
            }
            line = (
                f"N = 100 #{i}: oracle {t_oracle:.3f} s, policy {t_pol:.3f} s ({agent.rotations} rotations), "
                f"{t_plain:.3f} s (none); pick = oracle's: {pin == best} / {pin1 == best}"
            )
            if args.verify_top:
                t_ver, pin_v = timed(lambda s=sc: verified.select(s.system, s.period, s.gains))
                row |= {"policy_verified_s": t_ver, "agrees_verified": pin_v == best}
                line += f"; verified top {args.verify_top} {t_ver:.3f} s, = oracle's: {pin_v == best}"
            rows.append(row)
            print(line)
        large = []
        spec = er_spec(1000) | {"gains": [10.0]}
        for i in range(args.large_count):
            sc = generate_scenario(spec, np.random.default_rng([args.seed + 1, i]))
            S, T = sc.system, sc.period
            t_pol, pin = timed(lambda S=S, T=T: plain.select(S, T, [10.0]))
            t_screen, res = timed(lambda S=S, T=T: screen_pinnings(S, T, 10.0, top=10, n_jobs=1))
            w = np.zeros((1, S.num_nodes))
            w[0, pin.nodes[0]] = 10.0
            b_pol = float(sync_speeds(S, w, T)[0])
            large.append(
                {
                    "N": 1000,
                    "policy_s": t_pol,
                    "screening_s": t_screen,
                    "same_node": pin.nodes[0] == res.best.nodes[0],
                    "policy_b": b_pol,
                    "screening_b": float(res.best_speed),
                }
            )
            print(
                f"N = 1000 #{i}: policy {t_pol:.2f} s (b = {b_pol:+.5f}), screening {t_screen:.2f} s "
                f"(b = {res.best_speed:+.5f}); same node: {pin.nodes[0] == res.best.nodes[0]}"
            )
    summary = {
        "cpu": cpu_model(),
        "contention": contention(stat, cpu_times()),
        "model": args.model,
        "rotations": agent.rotations,
        "n100": {
            "oracle_s": statistics.median(r["oracle_s"] for r in rows),
            "policy_s": statistics.median(r["policy_s"] for r in rows),
            "policy_no_rotation_s": statistics.median(r["policy_no_rotation_s"] for r in rows),
            "agreement": float(np.mean([r["agrees"] for r in rows])),
            "agreement_no_rotation": float(np.mean([r["agrees_no_rotation"] for r in rows])),
        },
        "n1000": large,
        "rows": rows,
    }
    n = summary["n100"]
    n["speedup"] = n["oracle_s"] / n["policy_s"]
    n["speedup_no_rotation"] = n["oracle_s"] / n["policy_no_rotation_s"]
    if args.verify_top:
        n["verify_top"] = args.verify_top
        n["policy_verified_s"] = statistics.median(r["policy_verified_s"] for r in rows)
        n["speedup_verified"] = n["oracle_s"] / n["policy_verified_s"]
        n["agreement_verified"] = float(np.mean([r["agrees_verified"] for r in rows]))
    print(
        f"N = 100: oracle / policy = {n['speedup']:.1f}x ({agent.rotations} rotations), "
        f"{n['speedup_no_rotation']:.1f}x (none)"
    )
    if args.verify_top:
        print(f"N = 100: oracle / verified top {args.verify_top} = {n['speedup_verified']:.1f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
