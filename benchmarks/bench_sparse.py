"""Large sparse graphs: the sparse path's exact b of one candidate, and screening, with peak memory.

    PYTHONPATH=. python benchmarks/bench_sparse.py                  # N = 10^5 ER + BA, check vs dense
    PYTHONPATH=. python benchmarks/bench_sparse.py --screen         # + screening: N = 10^4 and 24 graphs
    PYTHONPATH=. python benchmarks/bench_sparse.py --n 20000 --repeats 1 --json out.json

Systems: p = 4 topologies, n = 2 (the paper's A), Λ = I, r = 1, equal dwell, T = 6, gain 5.
* directed Erdős–Rényi: each topology has N * 4 random directed edges (mean in-degree 4),
  weight 1;
* Barabási–Albert (undirected, m = 2, mean degree 4): one networkx graph per topology.

One candidate: the node of largest degree in topology 0 (``sparse_sync_speed``).
Reported: median wall time over ``--repeats`` (graph generation excluded; the first call
includes the one-off per-system preparation), peak memory of the computation
(``tracemalloc``, numpy's allocations included, in a separate run) and the process's
peak resident size (``resource``). ``--check`` compares the sparse and dense paths on
moderate N. ``--screen``: ``screen_pinnings`` on N = 10^4 graphs, and screened best vs
the exhaustive ranking (``rank_pinnings``) on 24 graphs of N <= 800.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc

import networkx as nx
import numpy as np
import scipy
import scipy.sparse
from scipy.stats import spearmanr

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import contention, cpu_model, cpu_times  # noqa: E402

from pin_env.core.ranking import rank_pinnings
from pin_env.core.screening import screen_pinnings
from pin_env.core.sparse import SparseSwitchedSystem, sparse_sync_speed
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning

PAPER_A = np.array([[0.32, 0.304], [-0.544, 0.112]])
PERIOD, GAIN, TOPOLOGIES = 6.0, 5.0, 4


def er_directed(N: int, degree: float, rng: np.random.Generator, weighted: bool = False) -> scipy.sparse.csr_array:
    count = int(degree * N)
    rows, cols = rng.integers(0, N, count), rng.integers(0, N, count)
    keep = rows != cols
    data = rng.uniform(0.5, 1.5, keep.sum()) if weighted else np.ones(keep.sum())
    adj = scipy.sparse.csr_array((data, (rows[keep], cols[keep])), shape=(N, N))
    adj.sum_duplicates()
    if not weighted:
        adj.data[:] = 1.0
    return adj


def barabasi_albert(N: int, rng: np.random.Generator, weighted: bool = False) -> scipy.sparse.csr_array:
    graph = nx.barabasi_albert_graph(N, 2, seed=int(rng.integers(2**31)))
    adj = nx.to_scipy_sparse_array(graph, format="csr", dtype=float)
    if weighted:
        upper = scipy.sparse.triu(adj, 1, format="csr")
        upper.data = rng.uniform(0.5, 1.5, upper.nnz)
        adj = scipy.sparse.csr_array(upper + upper.T)
    return adj


def make_system(kind: str, N: int, seed: int, weighted: bool = False) -> SparseSwitchedSystem:
    rng = np.random.default_rng(seed)
    adj = [
        er_directed(N, 4.0, rng, weighted) if kind == "er" else barabasi_albert(N, rng, weighted)
        for _ in range(TOPOLOGIES)
    ]
    return SparseSwitchedSystem.from_adjacency(adj, PAPER_A, np.eye(2), r=1.0, check_assumption=False)


def hub(system: SparseSwitchedSystem) -> int:
    lap = system.laplacians[0]
    return int(np.argmax(lap.diagonal()))


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def one_candidate(kind: str, N: int, repeats: int, seed: int) -> dict:
    start = time.perf_counter()
    system = make_system(kind, N, seed)
    build = time.perf_counter() - start
    pin = Pinning.single(hub(system), GAIN)
    times, cpu, value = [], [], None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        value = sparse_sync_speed(system, pin, PERIOD)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    fresh = make_system(kind, N, seed)  # memory of a cold run (preparation included)
    tracemalloc.start()
    sparse_sync_speed(fresh, pin, PERIOD)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    lap_mib = sum(L.data.nbytes + L.indices.nbytes + L.indptr.nbytes for L in system.laplacians) / 2**20
    return {
        "kind": kind,
        "N": N,
        "node": pin.nodes[0],
        "b": value,
        "seconds": statistics.median(times),
        "runs": times,
        "cpu_seconds": statistics.median(cpu),
        "cpu_runs": cpu,
        "build_seconds": build,
        "tracemalloc_peak_mib": peak / 2**20,
        "laplacians_mib": lap_mib,
        "peak_rss_mib": peak_rss_mib(),
        "dense_nn_matrix_would_be_gib": (2 * N) ** 2 * 8 / 2**30,
    }


def check_against_dense(N: int, seed: int) -> list[dict]:
    out = []
    for kind in ("er", "ba"):
        for label, coupling in (("I", np.eye(2)), ("general", np.array([[1.0, 0.3], [0.1, 0.8]]))):
            base = make_system(kind, N, seed, weighted=True)
            system = SparseSwitchedSystem(PAPER_A, coupling, 1.0, base.laplacians, check_assumption=False)
            rng = np.random.default_rng(seed)
            nodes = rng.choice(N, 6, replace=False)
            w = np.zeros((6, N))
            w[np.arange(6), nodes] = [0.5, 1.0, 2.0, 5.0, 10.0, 50.0]
            start = time.perf_counter()
            dense = sync_speeds(system.to_dense(), w, PERIOD, method="dense", n_jobs=1)
            t_dense = time.perf_counter() - start
            start = time.perf_counter()
            sparse = sync_speeds(system, w, PERIOD, method="sparse", n_jobs=1)
            t_sparse = time.perf_counter() - start
            rel = float(np.max(np.abs(sparse - dense) / np.maximum(np.abs(dense), 1.0 / PERIOD)))
            out.append(
                {
                    "kind": kind,
                    "coupling": label,
                    "N": N,
                    "max_rel_diff": rel,
                    "dense_s_per_candidate": t_dense / 6,
                    "sparse_s_per_candidate": t_sparse / 6,
                }
            )
    return out


def screening_large(N: int, seed: int) -> list[dict]:
    out = []
    for kind in ("er", "ba"):
        system = make_system(kind, N, seed)
        start = time.perf_counter()
        res = screen_pinnings(system, PERIOD, GAIN, top=10)
        total = time.perf_counter() - start
        out.append(
            {
                "kind": kind,
                "N": N,
                "best": res.best.nodes[0],
                "b": res.best_speed,
                "seconds": total,
                "screen_seconds": res.screen_seconds,
                "exact_seconds": res.exact_seconds,
                "score": res.kind,
            }
        )
    return out


def screening_quality(sizes: list[int], seeds: int, top: int) -> list[dict]:
    out = []
    for kind in ("er", "ba"):
        for N in sizes:
            for seed in range(seeds):
                system = make_system(kind, N, 1000 + 17 * N + seed, weighted=True)
                start = time.perf_counter()
                ranking = rank_pinnings(system, PERIOD, [GAIN])
                t_exhaustive = time.perf_counter() - start
                start = time.perf_counter()
                res = screen_pinnings(system, PERIOD, GAIN, top=top)
                t_screen = time.perf_counter() - start
                exact = ranking.speeds[:, 0]
                best = int(ranking.best.nodes[0])
                order = np.argsort(exact, kind="stable")
                recall = len(set(order[:10].tolist()) & set(res.candidates[:10].tolist())) / 10
                screened = int(res.best.nodes[0])
                gap = float(res.best_speed - exact[best])
                tie = abs(gap) <= 1e-9 * max(abs(exact[best]), 1.0 / PERIOD)
                out.append(
                    {
                        "kind": kind,
                        "N": N,
                        "seed": seed,
                        "exhaustive_best": best,
                        "screened_best": screened,
                        "match": screened == best or tie,
                        "exact_match": screened == best,
                        "b_gap": gap,
                        "rank_of_screened": int(np.flatnonzero(order == screened)[0]) + 1,
                        "recall_top10": recall,
                        "spearman": float(spearmanr(res.scores, -exact).statistic),
                        "exhaustive_seconds": t_exhaustive,
                        "screen_seconds": t_screen,
                    }
                )
                row = out[-1]
                print(
                    f"  {kind} N={N:<5} seed={seed} best={best:<5} screened={screened:<5} match={row['match']!s:<5} "
                    f"recall@10={recall:.1f} spearman={row['spearman']:.3f} exhaustive {t_exhaustive:6.1f} s, "
                    f"screen {t_screen:5.2f} s",
                    flush=True,
                )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000, help="nodes of the large graphs")
    parser.add_argument("--kinds", nargs="+", default=["er", "ba"], choices=["er", "ba"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check-n", type=int, default=400, help="N of the sparse-vs-dense check (0: skip)")
    parser.add_argument("--screen", action="store_true", help="also run the screening benchmarks")
    parser.add_argument("--screen-n", type=int, default=10_000)
    parser.add_argument("--screen-sizes", type=int, nargs="+", default=[100, 200, 400, 800])
    parser.add_argument("--screen-seeds", type=int, default=3)
    parser.add_argument("--top", type=int, default=10)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    stat_start = cpu_times()
    results: dict = {
        "command": " ".join(sys.argv),
        "machine": {
            "nproc": os.cpu_count(),
            "cpu": cpu_model(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        },
    }
    print(f"machine: {os.cpu_count()} cores, {cpu_model()}, numpy {np.__version__}, scipy {scipy.__version__}")

    print(f"one candidate, N = {args.n}, p = {TOPOLOGIES}, n = 2, Lambda = I, T = {PERIOD}, gain {GAIN}:")
    results["one_candidate"] = []
    for kind in args.kinds:
        row = one_candidate(kind, args.n, args.repeats, args.seed)
        results["one_candidate"].append(row)
        runs = ", ".join(f"{t:.2f}" for t in row["runs"])
        print(
            f"  {kind}: b = {row['b']:.12f}  time {row['seconds']:.2f} s (runs {runs}; "
            f"CPU {row['cpu_seconds']:.2f} s), "
            f"peak traced memory {row['tracemalloc_peak_mib']:.0f} MiB (Laplacians {row['laplacians_mib']:.0f} MiB; "
            f"a dense Nn x Nn matrix would be {row['dense_nn_matrix_would_be_gib']:.0f} GiB), "
            f"process peak RSS {row['peak_rss_mib']:.0f} MiB; graph generation {row['build_seconds']:.1f} s",
            flush=True,
        )
    if args.check_n:
        print(f"sparse vs dense path, N = {args.check_n}, 6 candidates (gains 0.5 ... 50), weighted graphs:")
        results["check"] = check_against_dense(args.check_n, args.seed)
        for row in results["check"]:
            print(
                f"  {row['kind']} Lambda={row['coupling']:<8} max rel diff {row['max_rel_diff']:.1e}  "
                f"dense {row['dense_s_per_candidate']:.3f} s/candidate, sparse {row['sparse_s_per_candidate']:.3f}",
                flush=True,
            )
    if args.screen:
        print(f"screening (top {args.top} evaluated exactly), N = {args.screen_n}:")
        results["screen_large"] = screening_large(args.screen_n, args.seed)
        for row in results["screen_large"]:
            print(
                f"  {row['kind']} ({row['score']}): best node {row['best']}, b = {row['b']:.9f}, "
                f"{row['seconds']:.2f} s (screen {row['screen_seconds']:.2f} s + exact {row['exact_seconds']:.2f} s)",
                flush=True,
            )
        print(f"screened vs exhaustive best, N in {args.screen_sizes}, {args.screen_seeds} seeds, weighted graphs:")
        rows = screening_quality(args.screen_sizes, args.screen_seeds, args.top)
        results["screen_quality"] = rows
        for kind in ("er", "ba"):
            sel = [r for r in rows if r["kind"] == kind]
            print(
                f"  {kind}: {len(sel)} graphs, best found {sum(r['match'] for r in sel)}/{len(sel)} "
                f"(exact index {sum(r['exact_match'] for r in sel)}), mean recall@10 "
                f"{np.mean([r['recall_top10'] for r in sel]):.2f}, mean Spearman "
                f"{np.mean([r['spearman'] for r in sel]):.3f}, worst rank of the screened best "
                f"{max(r['rank_of_screened'] for r in sel)}"
            )
    load = contention(stat_start, cpu_times())
    results["contention"] = load
    if load:
        print(
            f"CPU during the run: busy {load['busy']:.0%} (this benchmark included), idle {load['idle']:.0%}, "
            f"stolen by the host {load['steal']:.0%}; load average {load['loadavg_1_5_15'][0]:.1f}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
