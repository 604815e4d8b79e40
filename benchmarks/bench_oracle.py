"""The naive oracle a reader of the paper would write against pin_env's ranking, in one run.

    PYTHONPATH=. python benchmarks/bench_oracle.py                # N in 16 64 128 256 (~10-15 min here)
    PYTHONPATH=. python benchmarks/bench_oracle.py --quick        # N in 16 64 128 (~2 min)
    PYTHONPATH=. python benchmarks/bench_oracle.py --sizes 64 128 --repeats 3 --json out.json

For every N: p = 4 random directed weighted topologies (mean in-degree 3, weights
U(0.5, 1.5)), n = 2 (the paper's A), r = 1, equal dwell, T = 6, every node pinned
alone with gain 5, for a general Λ (not commuting with A) and for Λ = I.

* naive: per candidate, ``scipy.linalg.expm`` of every f_k T D_k (Nn x Nn), the ordered
  product, ``numpy.linalg.eigvals``, ln max |λ| / T; one BLAS thread (threadpoolctl),
  the fastest setting here;
* pin_env dense: ``rank_pinnings(..., method="dense")``, serial (``n_jobs=1``) and with
  the automatic process pool (``n_jobs=None``: both cores for these sizes but N = 16);
* pin_env auto: ``rank_pinnings`` with its defaults (the sparse path above m = 256).

Printed: median wall times, the ratio naive / pin_env, the largest relative difference
in b, and GFLOP/s of a flop model (below) against DGEMM measured in the same run (one
thread, and both cores: two BLAS threads or two one-thread processes, the larger).

Flop model (counting the work each method actually does, sampled on 4 candidates): an
expm of an m x m matrix with Padé degree d and s squarings (scipy's own choice) costs
2 m^3 (mm(d) + s) + 8/3 m^3 (mm = 2, 3, 4, 5, 6 matrix products for d = 3, 5, 7, 9, 13;
the solve is an LU and two triangular solves); a product 2 m^3; ``eigvals`` 10 m^3.
pin_env's N x N single-node path and its n = 2 Cayley–Hamilton path are counted by
their own products (see ``flop_model``); its dominant-eigenvalue step 2 m^3 per squaring
plus 10 m^3 when it falls back to ``eigvals``.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import platform
import statistics
import sys
import time

import numpy as np
import scipy
import scipy.linalg
from threadpoolctl import threadpool_info, threadpool_limits

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _machine import contention, contention_line, cpu_model, cpu_times, write_report  # noqa: E402

from pin_env.core import parallel
from pin_env.core import plan as plan_module
from pin_env.core.dominant import dominant_log_modulus
from pin_env.core.generators import general_generators, reduced_generators
from pin_env.core.kron2 import kron2_factor, kron2_plan
from pin_env.core.rank1 import PADE13_THETA
from pin_env.core.ranking import rank_pinnings
from pin_env.core.reduction import commuting_split
from pin_env.core.sparse import use_dense
from pin_env.core.system import SwitchedSystem

PAPER_A = np.array([[0.32, 0.304], [-0.544, 0.112]])
GENERAL_COUPLING = np.array([[1.0, 0.3], [0.1, 0.8]])
PERIOD, GAIN, TOPOLOGIES, MEAN_DEGREE = 6.0, 5.0, 4, 3.0
_PADE_PRODUCTS = {3: 2, 5: 3, 7: 4, 9: 5, 13: 6}


# --- machine ---------------------------------------------------------------------------------------
def machine_info() -> dict:
    model = cpu_model()
    blas = [
        {k: d.get(k) for k in ("internal_api", "version", "architecture", "num_threads", "threading_layer")}
        for d in threadpool_info()
        if d.get("user_api") == "blas"
    ]
    return {
        "nproc": os.cpu_count(),
        "affinity": parallel.available_cores(),
        "cpu": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas": blas,
        "platform": platform.platform(),
    }


def _dgemm_rate(m: int, seconds: float) -> float:
    a = np.random.default_rng(0).random((m, m))
    b = np.random.default_rng(1).random((m, m))
    a @ b
    rates = []
    stop = time.perf_counter() + seconds
    while time.perf_counter() < stop or len(rates) < 3:
        t = time.perf_counter()
        a @ b
        rates.append(2 * m**3 / (time.perf_counter() - t))
    return statistics.median(rates)


def _dgemm_one_thread(args: tuple[int, float]) -> float:
    with threadpool_limits(1, user_api="blas"):
        return _dgemm_rate(*args)


def dgemm_rates(seconds: float = 3.0) -> dict:
    """GFLOP/s: one thread (m = 1024), two BLAS threads (m = 2048), two one-thread processes (m = 1024)."""
    one = _dgemm_one_thread((1024, seconds))
    with threadpool_limits(2, user_api="blas"):
        two_threads = _dgemm_rate(2048, seconds)
    ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
    with ctx.Pool(2) as pool:
        two_procs = sum(pool.map(_dgemm_one_thread, [(1024, seconds)] * 2))
    return {
        "one_thread": one / 1e9,
        "two_blas_threads": two_threads / 1e9,
        "two_processes": two_procs / 1e9,
        "both_cores": max(two_threads, two_procs) / 1e9,
    }


# --- problems --------------------------------------------------------------------------------------
def make_system(N: int, coupling: np.ndarray, seed: int) -> SwitchedSystem:
    rng = np.random.default_rng(seed)
    adj = rng.uniform(0.5, 1.5, size=(TOPOLOGIES, N, N)) * (rng.random((TOPOLOGIES, N, N)) < MEAN_DEGREE / N)
    adj[:, np.arange(N), np.arange(N)] = 0.0
    return SwitchedSystem.from_adjacency(list(adj), PAPER_A, coupling, r=1.0, check_assumption=False)


def naive_speeds(system: SwitchedSystem, period: float, gain: float) -> np.ndarray:
    """The method of the paper, written directly: expm of each segment, product, eigvals, ρ."""
    N, n = system.num_nodes, system.state_dim
    out = np.empty(N)
    with threadpool_limits(1, user_api="blas"):
        for i in range(N):
            W = np.zeros((N, N))
            W[i, i] = gain
            R = np.eye(N * n)
            for f, L in zip(system.dwell, system.laplacians, strict=True):
                D = np.kron(np.eye(N), system.A) - np.kron(system.r * L + W, system.coupling)
                R = scipy.linalg.expm(f * period * D) @ R
            out[i] = np.log(np.max(np.abs(np.linalg.eigvals(R)))) / period
    return out


# --- flop model ------------------------------------------------------------------------------------
def _pade_structure(X: np.ndarray) -> tuple[int, int]:
    """scipy's (degree, squarings) for X (private helper; a norm-based estimate if unavailable)."""
    try:
        from scipy.linalg._matfuncs_expm import pick_pade_structure

        work = np.empty((5,) + X.shape)
        work[0] = X
        return tuple(int(v) for v in pick_pade_structure(work))
    except Exception:  # noqa: BLE001 - benchmark only
        norm = np.abs(X).sum(axis=0).max()
        return 13, max(0, math.ceil(math.log2(max(norm, 1e-300) / 5.371920351148152)))


def _expm_flops(m: int, degree: int, squarings: int) -> float:
    return 2.0 * m**3 * (_PADE_PRODUCTS.get(degree, 6) + squarings) + 8.0 / 3.0 * m**3


def _dominant_flops(P: np.ndarray) -> float:
    """Mean model flops of pin_env's dominant-eigenvalue step on the products P (C, m, m)."""
    m = P.shape[-1]
    squarings = np.zeros(P.shape[0], dtype=int)
    dominant_log_modulus(P, squarings)
    return float(np.mean([2.0 * m**3 * s if s >= 0 else 2.0 * m**3 * 10 + 10.0 * m**3 for s in squarings]))


def _products(F: np.ndarray) -> np.ndarray:
    P = F[:, 0]
    for k in range(1, F.shape[1]):
        P = F[:, k] @ P
        P /= np.abs(P).max(axis=(1, 2))[:, None, None]
    return P


def flop_model(system: SwitchedSystem, period: float, gain: float, sample: int = 4) -> dict:
    """Model flops per candidate of the naive method and of the work pin_env's dense path does.

    pin_env: N x N problems with single-node candidates (Λ = I here): the shared Padé
    (13 + 12 + 12 products, an inverse, 2 more; divided by the N candidates), two rank-26
    outer products and s squarings per segment; n = 2 with a general Λ: the
    Cayley–Hamilton exponentials ((q - 1) + 2 floor(K/q) + 5 s + 1 N x N products per
    segment, ``kron2_plan``); then the 2N x 2N (or N x N) products and the dominant step.
    """
    N, n, p = system.num_nodes, system.state_dim, system.num_topologies
    taus = system.dwell * period
    nodes = np.linspace(0, N - 1, min(sample, N)).astype(int)
    w = np.zeros((nodes.size, N))
    w[np.arange(nodes.size), nodes] = gain
    # naive: expm of tau_k D_k as is (Nn x Nn), 3 products, eigvals
    m_naive = N * n
    D = general_generators(system, w) * taus[None, :, None, None]
    naive = np.mean([sum(_expm_flops(m_naive, *_pade_structure(D[c, k])) for k in range(p)) for c in range(nodes.size)])
    naive += (p - 1) * 2.0 * m_naive**3 + 10.0 * m_naive**3
    groups = commuting_split(system.A, system.coupling)
    mm = 2.0 * N**3
    if groups is None and n == 2:
        idx = np.arange(N)
        expm = 0.0
        for L, tau in zip(system.laplacians, taus, strict=True):
            M = np.broadcast_to(system.r * L, (nodes.size, N, N)).copy()
            M[:, idx, idx] += w
            Ap = system.A  # the norm below is what kron2_factor uses, up to the trace shift
            diag_m = np.diagonal(M, axis1=1, axis2=2)
            mu = tau * (np.trace(Ap) / 2.0 - np.trace(system.coupling) * diag_m.sum(axis=1) / (2.0 * N))
            off_col = np.abs(M).sum(axis=1) - np.abs(diag_m)
            col = np.zeros((nodes.size, 2, N))
            for b in range(2):
                for a in range(2):
                    shifted = Ap[a, b] - (mu / tau)[:, None] * (a == b)
                    col[:, b] += np.abs(shifted - system.coupling[a, b] * diag_m) + abs(system.coupling[a, b]) * off_col
            for norm in tau * col.max(axis=(1, 2)):
                degree, block, squarings = kron2_plan(float(norm))
                expm += ((block - 1) + 2 * (degree // block) + 5 * squarings + 1) * mm / nodes.size
        F = np.stack(
            [
                kron2_factor(
                    system.A,
                    system.coupling,
                    np.broadcast_to(system.r * L, (nodes.size, N, N)) + w[:, None, :] * np.eye(N)[None],
                    tau,
                )[0]
                for L, tau in zip(system.laplacians, taus, strict=True)
            ],
            axis=1,
        )
        total = expm + (p - 1) * 2.0 * (2 * N) ** 3 + _dominant_flops(_products(F))
        m = 2 * N
    elif groups is not None and N >= plan_module.RANK1_FROM:
        total, m = 0.0, N
        for lam, _ in groups:
            factor = 4.0 if isinstance(lam, complex) else 1.0
            expm = 0.0
            for L, tau in zip(system.laplacians, taus, strict=True):
                X0 = -lam * tau * system.r * L
                X0 = X0 - X0.diagonal().mean() * np.eye(N)
                norm0 = np.abs(X0).sum(axis=0).max()
                for a in lam * tau * w[np.arange(nodes.size), nodes]:
                    s = max(0, math.ceil(math.log2((norm0 + abs(a)) / PADE13_THETA)))
                    expm += s * mm + 2 * 2.0 * 26 * N**2 + (13 + 12 + 12 + 2 + 1) * mm / N
            expm /= nodes.size
            G = reduced_generators(system, w, lam) * taus[None, :, None, None]
            F = scipy.linalg.expm(G)
            total += factor * (expm + (p - 1) * mm + _dominant_flops(_products(F)))
    else:
        if groups is None:
            builds, m = [general_generators(system, w)], N * n
        else:
            builds, m = [reduced_generators(system, w, lam) for lam, _ in groups], N
        total = 0.0
        for G in builds:
            X = G * taus[None, :, None, None]
            idx = np.arange(m)
            X[:, :, idx, idx] -= np.diagonal(X, axis1=2, axis2=3).mean(axis=2)[:, :, None]
            factor = 4.0 if np.iscomplexobj(X) else 1.0
            expm = np.mean(
                [sum(_expm_flops(m, *_pade_structure(X[c, k])) for k in range(p)) for c in range(nodes.size)]
            )
            total += factor * (expm + (p - 1) * 2.0 * m**3 + _dominant_flops(_products(scipy.linalg.expm(X))))
    return {"naive": float(naive), "pin_env": float(total), "m_naive": m_naive, "m_pin_env": m}


# --- timing --------------------------------------------------------------------------------------
def timed(fn, repeats: int, budget: float) -> tuple[float, list[float], object]:
    """Median wall time of up to ``repeats`` runs (fewer when one run exceeds ``budget`` seconds)."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
        if sum(times) > budget:
            break
    return statistics.median(times), times, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 128, 256])
    parser.add_argument("--quick", action="store_true", help="N in 16 64 128")
    parser.add_argument("--repeats", type=int, default=3, help="pin_env runs per case (median)")
    parser.add_argument("--naive-repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args()
    sizes = [16, 64, 128] if args.quick else args.sizes

    stat_start = cpu_times()
    info = machine_info()
    print(
        f"machine: {info['nproc']} cores ({info['affinity']} usable), {info['cpu']}; python {info['python']}, "
        f"numpy {info['numpy']}, scipy {info['scipy']}, BLAS {info['blas']}"
    )
    rates = dgemm_rates()
    print(
        f"DGEMM: one thread {rates['one_thread']:.1f} GFLOP/s, two BLAS threads {rates['two_blas_threads']:.1f}, "
        f"two one-thread processes {rates['two_processes']:.1f} (both cores: {rates['both_cores']:.1f})"
    )
    start = time.perf_counter()
    rank_pinnings(make_system(24, GENERAL_COUPLING, 0), PERIOD, [GAIN], n_jobs=2, method="dense")
    print(f"process pool start (first parallel call, N = 24): {time.perf_counter() - start:.2f} s")

    rows = []
    header = (
        f"{'N':>4} {'Lambda':>8} {'naive s':>9} {'dense 1p':>9} {'dense':>8} {'auto':>15} "
        f"{'x dense1p':>9} {'x dense':>8} {'x auto':>7} {'max rel db':>10} {'max rel auto':>12} "
        f"{'GF naive':>8} {'GF dense':>8} {'%1core':>6} {'%2core':>6}"
    )
    print(header)
    for N in sizes:
        for label, coupling in (("general", GENERAL_COUPLING), ("I", np.eye(2))):
            system = make_system(N, coupling, args.seed + N)
            t_naive, naive_runs, b_naive = timed(
                lambda s=system: naive_speeds(s, PERIOD, GAIN), args.naive_repeats, 0.0
            )
            budget = 60.0

            def run(n_jobs: int | None, method: str, s: SwitchedSystem = system) -> np.ndarray:
                return rank_pinnings(s, PERIOD, [GAIN], n_jobs=n_jobs, method=method).speeds[:, 0]

            t_serial, serial_runs, b_serial = timed(lambda: run(1, "dense"), args.repeats, budget)
            t_dense, dense_runs, b_dense = timed(lambda: run(None, "dense"), args.repeats, budget)
            t_auto, auto_runs, b_auto = timed(lambda: run(None, "auto"), args.repeats, budget)
            rel = float(np.max(np.abs(b_dense - b_naive) / np.abs(b_naive)))
            rel_serial = float(np.max(np.abs(b_serial - b_naive) / np.abs(b_naive)))
            rel_auto = float(np.max(np.abs(b_auto - b_naive) / np.abs(b_naive)))
            flops = flop_model(system, PERIOD, GAIN)
            gf_naive = flops["naive"] * N / t_naive / 1e9
            gf_dense = flops["pin_env"] * N / t_dense / 1e9
            groups = commuting_split(system.A, system.coupling)
            jobs = parallel.resolve_n_jobs(None, plan_module.estimated_seconds(system, groups, N), N)
            row = {
                "N": N,
                "coupling": label,
                "naive_s": t_naive,
                "naive_runs": naive_runs,
                "dense_serial_s": t_serial,
                "dense_serial_runs": serial_runs,
                "dense_s": t_dense,
                "dense_runs": dense_runs,
                "dense_jobs": jobs,
                "auto_s": t_auto,
                "auto_runs": auto_runs,
                "auto_path": "dense" if use_dense(system) else "sparse",
                "ratio_dense_serial": t_naive / t_serial,
                "ratio_dense": t_naive / t_dense,
                "ratio_auto": t_naive / t_auto,
                "max_rel_diff_dense": rel,
                "max_rel_diff_dense_serial": rel_serial,
                "max_rel_diff_auto": rel_auto,
                "flops_per_candidate": flops,
                "gflops_naive": gf_naive,
                "gflops_dense": gf_dense,
                "pct_one_core_naive": 100 * gf_naive / rates["one_thread"],
                "pct_both_cores_dense": 100 * gf_dense / rates["both_cores"],
            }
            rows.append(row)
            auto_text = f"{t_auto:.3f} ({row['auto_path']})"
            print(
                f"{N:>4} {label:>8} {t_naive:>9.3f} {t_serial:>9.3f} {t_dense:>8.3f} {auto_text:>15} "
                f"{row['ratio_dense_serial']:>9.2f} {row['ratio_dense']:>8.2f} {row['ratio_auto']:>7.2f} "
                f"{rel:>10.1e} {rel_auto:>12.1e} {gf_naive:>8.1f} {gf_dense:>8.1f} "
                f"{row['pct_one_core_naive']:>6.0f} {row['pct_both_cores_dense']:>6.0f}",
                flush=True,
            )
    print(
        "columns: times are medians in s; 'dense 1p' = rank_pinnings(method='dense', n_jobs=1), 'dense' = "
        "method='dense' with the automatic pool, 'auto' = rank_pinnings defaults; x = naive / pin_env; "
        "max rel db = max |b - b_naive| / |b_naive| (dense, auto); GF = model GFLOP/s (see the docstring); "
        "%1core = naive vs one-thread DGEMM, %2core = pin_env dense vs both-cores DGEMM"
    )
    load = contention(stat_start, cpu_times())
    if load:
        print(contention_line(load))
    if args.json:
        write_report(
            args.json,
            {
                "machine": info,
                "dgemm_gflops": rates,
                "period": PERIOD,
                "gain": GAIN,
                "rows": rows,
            },
            load,
        )


if __name__ == "__main__":
    main()
