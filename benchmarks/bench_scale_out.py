"""Scale-out: per-task overhead and speed-up of the backends against serial, timed in one run.

    PYTHONPATH=. python benchmarks/bench_scale_out.py [--cpus 2] [--repeat 3]

Starts a local Ray with CPUS CPUs (and the local worker pool with CPUS processes), then times:

* the per-task overhead: ``Backend.map`` of 64 empty tasks (the builtin ``abs``: a task of no work), per task;
* the four sharded workloads, serial against ``processes`` and ``ray`` (best of ``repeat``,
  the backend already started): ``rank_pinnings`` of a 120-node scenario, ``speed_sweep``
  over 4000 periods, ``label_scenarios`` of 2000 scenarios and ``evaluate_agents`` of 40
  scenarios; and checks that each result equals the serial one bit for bit.

Start-up (``ray.init``, the worker pool) is reported separately, not in the workload times.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks._machine import contention, contention_line, cpu_model, cpu_times
from pin_env.core.backends import ProcessBackend, RayBackend, SerialBackend
from pin_env.core.ranking import rank_pinnings
from pin_env.core.sweep import speed_sweep
from pin_env.evaluation import harness, loaders, suites
from pin_env.labels import label_scenarios
from pin_env.scenarios.generate import generate_scenario

LABEL_SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [6, 10],
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
RANK_SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 120,
    "num_topologies": 3,
    "edge_prob": 0.05,
    "period": 4.0,
    "gains": [1.0, 5.0, 10.0],
}


def best_of(fn, repeat: int) -> tuple[float, object]:
    times, value = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - start)
    return min(times), value


def same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)
    if isinstance(a, list):
        return a == b
    return bool(np.array_equal(a, b))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cpus", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    before = cpu_times()
    rank_sc = generate_scenario(RANK_SPEC, np.random.default_rng(7))
    sweep_sc = generate_scenario({**RANK_SPEC, "num_nodes": 8}, np.random.default_rng(8))
    periods = np.geomspace(0.1, 10.0, 4000)
    agents = loaders.build_agents(["oracle", "out_degree", "pagerank", "average_system"])
    suite = suites.make_suite("erdos-renyi-10", count=40)
    strip = lambda res: [repr({k: v for k, v in r.items() if k != "time_ms"}) for r in res.records]
    workloads = {
        "rank N=120 (360 candidates)": lambda b: (
            rank_pinnings(rank_sc.system, rank_sc.period, rank_sc.gains, backend=b).log_radius
        ),
        "sweep 4000 periods x 24": lambda b: (
            speed_sweep(sweep_sc.system, periods, sweep_sc.gains, backend=b).log_radius
        ),
        "label 2000 scenarios": lambda b: label_scenarios(LABEL_SPEC, 2000, seed=3, backend=b),
        "evaluate 40 scenarios x 4 agents": lambda b: strip(harness.evaluate_agents(agents, suite, backend=b)),
    }
    start = time.perf_counter()
    processes = ProcessBackend(args.cpus)
    processes.map(abs, [(i,) for i in range(args.cpus)])  # start the workers
    pool_start = time.perf_counter() - start
    start = time.perf_counter()
    ray_backend = RayBackend(num_cpus=args.cpus)
    ray_backend.map(abs, [(i,) for i in range(args.cpus)])  # start Ray's workers
    ray_start = time.perf_counter() - start
    backends = {"serial": SerialBackend(), "processes": processes, "ray": ray_backend}
    try:
        print(f"machine: {cpu_model()}, {args.cpus} CPUs for the parallel backends")
        print(f"start-up: local worker pool {pool_start:.2f} s, local Ray (ray.init + first tasks) {ray_start:.2f} s")
        print("\n| backend | per-task overhead (64 tasks of abs(i)) |\n| --- | --- |")
        for name, backend in backends.items():
            t, _ = best_of(lambda backend=backend: backend.map(abs, [(i,) for i in range(64)]), args.repeat)
            print(f"| {name} | {1e3 * t / 64:.3f} ms |")
        print("\n| workload | serial | processes | ray | speed-up processes | speed-up ray | identical |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for label, work in workloads.items():
            times, values = {}, {}
            for name, backend in backends.items():
                times[name], values[name] = best_of(lambda work=work, backend=backend: work(backend), args.repeat)
            identical = all(same(values["serial"], values[n]) for n in ("processes", "ray"))
            print(
                f"| {label} | {times['serial']:.2f} s | {times['processes']:.2f} s | {times['ray']:.2f} s | "
                f"{times['serial'] / times['processes']:.2f}x | {times['serial'] / times['ray']:.2f}x | "
                f"{'yes' if identical else 'NO'} |"
            )
    finally:
        ray_backend.close()
    print("\n" + contention_line(contention(before, cpu_times())))


if __name__ == "__main__":
    main()
