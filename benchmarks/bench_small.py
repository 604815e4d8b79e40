"""Many small systems: labelled scenarios per second, N = 16 rankings and PinningContinuous-v0 exact steps.

    PYTHONPATH=. python benchmarks/bench_small.py                  # about 30 s here (2-core AMD EPYC)
    PYTHONPATH=. python benchmarks/bench_small.py --quick          # a quarter of the scenarios and steps
    PYTHONPATH=. python benchmarks/bench_small.py --repeats 5 --json out.json

Everything runs in this one process with one BLAS thread (threadpoolctl), times are this
process's CPU time (``time.process_time``: on the shared 2-core machine wall time also
counts the waits for a core), and every ratio is taken against a baseline timed in the same
run, case by case, repeats interleaved (median of ``--repeats``):

* **label**: N = 10 scenarios of the training spec (directed Erdős–Rényi, p = 4,
  T ~ U[0.5, 8], gains {1, 5, 10}: 30 candidates each), generation included.
  ``pin_env``: ``label_scenarios(spec, count, seed)`` (batched generator + ``rank_many``);
  ``core``: ``generate_scenario`` + ``rank_pinnings`` per scenario with the batched kernels
  switched off (``plan.USE_BATCHED = False``: the dense path as before this module);
  ``naive``: ``generate_scenario`` + the per-candidate loop of ``bench_oracle.naive_speeds``
  (``scipy.linalg.expm`` of every f_k T D_k, Nn x Nn, ordered product, ``eigvals``).
  Generation alone: ``generate_scenario`` per scenario, and ``generate_draws`` (the arrays, BATCH
  at a time: what ``label_scenarios`` draws). Agreement: max |b - b_naive| / max(|b_naive|, 1/T) over
  all labels.
* **rank16**: ``rank_pinnings(system, 6, [5], n_jobs=1)`` at N = 16 (the problems of
  ``bench_oracle.py``: p = 4, mean in-degree 3, n = 2, paper A) for Λ = I and the general Λ,
  against ``naive_speeds`` and the core path without batching.
* **continuous**: ``gym.make("pin_env/PinningContinuous-v0")`` (default N = 10 spec, exact
  mode, pool 32 filled first), random actions, step + reset per transition; against the same
  env with the exact evaluation through ``sync_speeds`` per step as before (``old``), and the
  ``gain_levels=17`` table mode (no core call: the environment's own cost).

The last lines compare the run's figures with the issue's targets (``targets`` in the JSON).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import gymnasium as gym
import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import contention, contention_line, cpu_model, cpu_times, write_report  # noqa: E402
from bench_oracle import GENERAL_COUPLING, make_system, naive_speeds  # noqa: E402

import pin_env  # noqa: E402,F401
import pin_env.envs.continuous as continuous_module  # noqa: E402
from pin_env.core import plan as plan_module  # noqa: E402
from pin_env.core.batched import SingleNodeSpeeds  # noqa: E402
from pin_env.core.ranking import rank_pinnings  # noqa: E402
from pin_env.evaluation.sets import SPEC  # noqa: E402  (the held-out distribution of the training work)
from pin_env.labels import BATCH, label_scenarios  # noqa: E402
from pin_env.scenarios.generate import generate_draws, generate_scenario  # noqa: E402


def naive_ranking(system, period: float, gains) -> np.ndarray:
    """(N, G) speeds by the naive per-candidate loop."""
    return np.stack([naive_speeds(system, period, g) for g in gains], axis=1)


def relative(a: np.ndarray, b: np.ndarray, period: float) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0 / period)))


def clock() -> float:
    """This process's CPU time (one thread here): on a shared machine it leaves out the time the process waits
    for a core, which wall time counts; cache and memory-bandwidth contention still show."""
    return time.process_time()


def timed_rounds(cases: dict, repeats: int) -> dict[str, list[float]]:
    """CPU seconds of every case, once per round, ``repeats`` rounds (interleaved, so load changes hit all alike)."""
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            start = clock()
            fn()
            times[name].append(clock() - start)
    return times


def bench_label(count: int, naive_count: int, repeats: int, seed: int) -> dict:
    def core(n: int) -> list[np.ndarray]:
        plan_module.USE_BATCHED = False
        try:
            return [
                rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=1).speeds
                for sc in (generate_scenario(SPEC, np.random.default_rng([seed, i])) for i in range(n))
            ]
        finally:
            plan_module.USE_BATCHED = True

    def naive(n: int) -> list[np.ndarray]:
        out = []
        for i in range(n):
            sc = generate_scenario(SPEC, np.random.default_rng([seed, i]))
            out.append(naive_ranking(sc.system, sc.period, sc.gains))
        return out

    def generate_only(n: int) -> None:
        for i in range(n):
            generate_scenario(SPEC, np.random.default_rng([seed, i]))

    def draws_only(n: int) -> None:
        for a in range(0, n, BATCH):
            generate_draws(SPEC, [np.random.default_rng([seed, i]) for i in range(a, min(n, a + BATCH))])

    cases = {
        "pin_env": lambda: label_scenarios(SPEC, count, seed),
        "core": lambda: core(naive_count),
        "naive": lambda: naive(naive_count),
        "generate": lambda: generate_only(count),
        "draws": lambda: draws_only(count),
    }
    times = timed_rounds(cases, repeats)
    per = {
        name: statistics.median(t) / (count if name in ("pin_env", "generate", "draws") else naive_count)
        for name, t in times.items()
    }
    data = label_scenarios(SPEC, naive_count, seed)
    reference = naive(naive_count)
    err = max(relative(data["speeds"][i], reference[i], float(data["period"][i])) for i in range(naive_count))
    return {
        "count": count,
        "naive_count": naive_count,
        "seconds_per_scenario": per,
        "runs": times,
        "scenarios_per_s": {k: 1.0 / v for k, v in per.items()},
        "ratio_vs_naive": per["naive"] / per["pin_env"],
        "ratio_vs_core": per["core"] / per["pin_env"],
        "max_rel_diff_vs_naive": err,
    }


def bench_rank16(repeats: int, seed: int) -> list[dict]:
    rows = []
    for label, coupling in (("I", np.eye(2)), ("general", GENERAL_COUPLING)):
        system = make_system(16, coupling, seed + 16)

        def old(s=system) -> np.ndarray:
            plan_module.USE_BATCHED = False
            try:
                return rank_pinnings(s, 6.0, [5.0], n_jobs=1).speeds[:, 0]
            finally:
                plan_module.USE_BATCHED = True

        cases = {
            "pin_env": lambda s=system: rank_pinnings(s, 6.0, [5.0], n_jobs=1).speeds[:, 0],
            "core": old,
            "naive": lambda s=system: naive_speeds(s, 6.0, 5.0),
        }
        times = timed_rounds(cases, repeats)
        med = {k: statistics.median(v) for k, v in times.items()}
        b = rank_pinnings(system, 6.0, [5.0], n_jobs=1).speeds[:, 0]
        rows.append(
            {
                "N": 16,
                "coupling": label,
                "seconds": med,
                "runs": times,
                "ratio_vs_naive": med["naive"] / med["pin_env"],
                "ratio_vs_core": med["core"] / med["pin_env"],
                "max_rel_diff_vs_naive": relative(b, naive_speeds(system, 6.0, 5.0), 6.0),
            }
        )
    return rows


class _ThroughCore:
    """The exact step as before: no stack kept, every step one ``sync_speeds`` call."""

    def __init__(self, system, period):
        pass

    def log_rho(self, node: int, gain: float) -> float:
        return float("nan")


def _steps_per_s(env: gym.Env, steps: int) -> float:
    start = clock()
    for _ in range(steps):
        env.step(env.action_space.sample())
        env.reset()
    return steps / (clock() - start)


def bench_continuous(steps: int, repeats: int) -> dict:
    def make(kwargs: dict, evaluator) -> gym.Env:
        continuous_module.SingleNodeSpeeds = evaluator
        env = gym.make("pin_env/PinningContinuous-v0", pool_size=32, **kwargs)
        env.reset(seed=0)
        env.action_space.seed(0)
        _steps_per_s(env, 300)  # fills the pool (32 scenarios) and warms up
        return env

    rates: dict[str, list[float]] = {"pin_env": [], "old": [], "table": []}
    for _ in range(repeats):
        for name, kwargs, evaluator in (
            ("pin_env", {}, SingleNodeSpeeds),
            ("old", {}, _ThroughCore),
            ("table", {"gain_levels": 17}, SingleNodeSpeeds),
        ):
            env = make(kwargs, evaluator)
            rates[name].append(_steps_per_s(env, steps))
            env.close()
    continuous_module.SingleNodeSpeeds = SingleNodeSpeeds
    med = {k: statistics.median(v) for k, v in rates.items()}
    return {"steps": steps, "steps_per_s": med, "runs": rates, "ratio_vs_old": med["pin_env"] / med["old"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    count, naive_count, steps = (512, 8, 1000) if args.quick else (2048, 24, 4000)
    stat_start = cpu_times()
    print(
        f"machine: {os.cpu_count()} cores, {cpu_model()}; numpy {np.__version__}; one BLAS thread; "
        f"shared with other sessions (see the CPU line at the end)",
        flush=True,
    )
    with threadpool_limits(1, user_api="blas"):
        label = bench_label(count, naive_count, args.repeats, args.seed)
        per, rate = label["seconds_per_scenario"], label["scenarios_per_s"]
        print(
            f"label N=10 (30 candidates, generation included): pin_env {rate['pin_env']:.0f} scenarios/s "
            f"({per['pin_env'] * 1e3:.3f} ms), core path {rate['core']:.0f}/s, naive {rate['naive']:.1f}/s, "
            f"generation alone {rate['generate']:.0f}/s (as arrays, what label uses: {rate['draws']:.0f}/s); "
            f"x naive {label['ratio_vs_naive']:.1f}, "
            f"x core {label['ratio_vs_core']:.2f}; max rel db vs naive {label['max_rel_diff_vs_naive']:.1e}",
            flush=True,
        )
        rank16 = bench_rank16(args.repeats, args.seed)
        for row in rank16:
            s = row["seconds"]
            print(
                f"rank N=16 Lambda={row['coupling']:>7}: pin_env {s['pin_env'] * 1e3:.2f} ms, core "
                f"{s['core'] * 1e3:.2f} ms, naive {s['naive'] * 1e3:.2f} ms; x naive {row['ratio_vs_naive']:.1f}, "
                f"x core {row['ratio_vs_core']:.2f}; max rel db {row['max_rel_diff_vs_naive']:.1e}",
                flush=True,
            )
    cont = bench_continuous(steps, args.repeats)
    r = cont["steps_per_s"]
    print(
        f"PinningContinuous-v0 exact: pin_env {r['pin_env']:.0f} steps/s, old (sync_speeds per step) "
        f"{r['old']:.0f}/s, x {cont['ratio_vs_old']:.2f}; gain_levels table mode {r['table']:.0f}/s "
        f"(the environment's own cost)",
        flush=True,
    )
    targets = target_rows(label, rank16, cont)
    for row in targets:
        print(f"target {row['target']}: {row['measured']} -> {'met' if row['met'] else 'MISSED'}")
    load = contention(stat_start, cpu_times())
    if load:
        print(contention_line(load))
    if args.json:
        write_report(
            args.json,
            {
                "label": label,
                "rank16": rank16,
                "continuous": cont,
                "targets": targets,
            },
            load,
        )


def target_rows(label: dict, rank16: list[dict], cont: dict) -> list[dict]:
    """The issue's targets against this run's figures (rates and ratios of the same run)."""
    rate = label["scenarios_per_s"]["pin_env"]
    rows = [
        {
            "target": "labelled N=10 scenarios/s >= 2000",
            "measured": f"{rate:.0f}/s",
            "met": rate >= 2000,
        },
        {
            "target": "labelled N=10 scenarios >= 20x naive",
            "measured": f"{label['ratio_vs_naive']:.2f}x",
            "met": label["ratio_vs_naive"] >= 20,
        },
    ]
    rows += [
        {
            "target": f"rank N=16 Lambda={row['coupling']} >= 10x naive",
            "measured": f"{row['ratio_vs_naive']:.2f}x",
            "met": row["ratio_vs_naive"] >= 10,
        }
        for row in rank16
    ]
    steps = cont["steps_per_s"]["pin_env"]
    rows.append(
        {"target": "PinningContinuous-v0 exact >= 5000 steps/s", "measured": f"{steps:.0f}/s", "met": steps >= 5000}
    )
    worst = max([label["max_rel_diff_vs_naive"]] + [row["max_rel_diff_vs_naive"] for row in rank16])
    rows.append({"target": "max rel db vs naive <= 1e-10", "measured": f"{worst:.1e}", "met": worst <= 1e-10})
    return rows


if __name__ == "__main__":
    main()
