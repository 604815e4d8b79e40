"""The naive oracle a reader of the paper would write against pin_env's ranking, in one run.

    nice -n 10 python benchmarks/bench_oracle.py                  # N in 16 64 128 256 (~15-25 min here)
    nice -n 10 python benchmarks/bench_oracle.py --quick          # N in 16 64 128 (~3 min)
    nice -n 10 python benchmarks/bench_oracle.py --sizes 16 24 32 64 128 --couplings general --json out.json

For every N: p = 4 random directed weighted topologies (mean in-degree 3, weights
U(0.5, 1.5)), n = 2 (the paper's A), r = 1, equal dwell, T = 6, every node pinned
alone with gain 5, for a general Λ (not commuting with A) and for Λ = I.

Times are this process's CPU time (``time.process_time``: on the shared machine wall time
also counts the waits for a core), everything serial with one BLAS thread, repeats
interleaved (round r runs every method once; naive only in the first ``--naive-repeats``
rounds), medians:

* naive: per candidate, ``scipy.linalg.expm`` of every f_k T D_k (Nn x Nn), the ordered
  product, ``numpy.linalg.eigvals``, ln max |λ| / T;
* dense: ``rank_pinnings(..., method="dense", n_jobs=1)`` (for a general Λ at N >= 17, n = 2 from 25, the
  Arnoldi kernel of ``pin_env.core.pinned_krylov``);
* old dense: the same with that kernel switched off (``plan.USE_KRYLOV = False``: the
  dense kernels before it, e.g. the n = 2 Cayley–Hamilton path);
* sparse: ``method="sparse"`` (ARPACK on the period map, ``pin_env.core.sparse``);
* auto: ``rank_pinnings`` with its defaults but ``n_jobs=1``.

Printed: median times, the ratio naive / each, the largest relative difference in b
against the naive b, and GFLOP/s of a flop model (below) for the naive method and the old
dense path against DGEMM measured in the same run (one thread).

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
METHODS = ("naive", "dense", "old_dense", "sparse", "auto")


def _runner(name: str, system: SwitchedSystem):
    """A function computing b of every single-node candidate by method ``name``."""
    if name == "naive":
        return lambda: naive_speeds(system, PERIOD, GAIN)
    method = {"dense": "dense", "old_dense": "dense", "sparse": "sparse", "auto": "auto"}[name]

    def run() -> np.ndarray:
        plan_module.USE_KRYLOV = name != "old_dense"
        try:
            with threadpool_limits(1, user_api="blas"):
                return rank_pinnings(system, PERIOD, [GAIN], n_jobs=1, method=method).speeds[:, 0]
        finally:
            plan_module.USE_KRYLOV = True

    return run


def interleaved(system: SwitchedSystem, repeats: int, naive_repeats: int, budget: float) -> dict:
    """CPU seconds of every method, ``repeats`` interleaved rounds (a method stops after ``budget`` s)."""
    runs = {name: [] for name in METHODS}
    results = {}
    for r in range(repeats):
        for name in METHODS:
            if (name == "naive" and r >= naive_repeats) or sum(runs[name]) > budget:
                continue
            fn = _runner(name, system)
            start = time.process_time()
            results[name] = fn()
            runs[name].append(time.process_time() - start)
    return {name: (statistics.median(runs[name]), runs[name], results[name]) for name in METHODS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 128, 256])
    parser.add_argument("--couplings", nargs="+", choices=["general", "I"], default=["general", "I"])
    parser.add_argument("--quick", action="store_true", help="N in 16 64 128")
    parser.add_argument("--repeats", type=int, default=3, help="rounds (median)")
    parser.add_argument("--naive-repeats", type=int, default=1, help="rounds that also run the naive method")
    parser.add_argument("--seed", type=int, default=2024)
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args()
    sizes = [16, 64, 128] if args.quick else args.sizes
    couplings = {"general": GENERAL_COUPLING, "I": np.eye(2)}

    stat_start = cpu_times()
    info = machine_info()
    print(
        f"machine: {info['nproc']} cores ({info['affinity']} usable), {info['cpu']}; python {info['python']}, "
        f"numpy {info['numpy']}, scipy {info['scipy']}, BLAS {info['blas']}; niceness {os.nice(0)}"
    )
    dgemm = _dgemm_one_thread((1024, 3.0)) / 1e9
    print(f"DGEMM one thread: {dgemm:.1f} GFLOP/s")

    rows = []
    header = (
        f"{'N':>4} {'Lambda':>8} {'naive s':>9} {'dense s':>8} {'old s':>8} {'sparse s':>8} {'auto s':>8} "
        f"{'x dense':>8} {'x old':>6} {'x sparse':>8} {'x auto':>7} {'rel db dense':>12} {'rel db auto':>11} "
        f"{'GF naive':>8} {'GF old':>6}"
    )
    print(header)
    for N in sizes:
        for label in args.couplings:
            system = make_system(N, couplings[label], args.seed + N)
            times = interleaved(system, args.repeats, args.naive_repeats, budget=120.0)
            t_naive, _, b_naive = times["naive"]

            flops = flop_model(system, PERIOD, GAIN)
            row = {
                "N": N,
                "coupling": label,
                "kernel": plan_module.plan_for(system, GAIN * np.eye(N), n_jobs=1).kernel,  # auto's choice
                "flops_per_candidate": flops,
                "gflops_naive": flops["naive"] * N / t_naive / 1e9,
                "gflops_old_dense": flops["pin_env"] * N / times["old_dense"][0] / 1e9,
            }
            for name in METHODS:
                row[f"{name}_s"] = times[name][0]
                row[f"{name}_runs"] = times[name][1]
                if name != "naive":
                    row[f"ratio_{name}"] = t_naive / times[name][0]
                    row[f"max_rel_diff_{name}"] = float(np.max(np.abs(times[name][2] - b_naive) / np.abs(b_naive)))
            rows.append(row)
            print(
                f"{N:>4} {label:>8} {t_naive:>9.3f} {row['dense_s']:>8.3f} {row['old_dense_s']:>8.3f} "
                f"{row['sparse_s']:>8.3f} {row['auto_s']:>8.3f} {row['ratio_dense']:>8.2f} "
                f"{row['ratio_old_dense']:>6.2f} {row['ratio_sparse']:>8.2f} {row['ratio_auto']:>7.2f} "
                f"{row['max_rel_diff_dense']:>12.1e} {row['max_rel_diff_auto']:>11.1e} "
                f"{row['gflops_naive']:>8.1f} {row['gflops_old_dense']:>6.1f}",
                flush=True,
            )
    print(
        "columns: CPU s, medians; dense = rank_pinnings(method='dense', n_jobs=1) (general Λ, N >= 17: the "
        "Arnoldi kernel), old = the same without it, sparse = method='sparse', auto = defaults with n_jobs=1; "
        "x = naive / pin_env; rel db = max |b - b_naive| / |b_naive|; GF = model GFLOP/s (see the docstring)"
    )
    load = contention(stat_start, cpu_times())
    if load:
        print(contention_line(load))
    if args.json:
        write_report(
            args.json,
            {"machine": info, "dgemm_gflops_one_thread": dgemm, "period": PERIOD, "gain": GAIN, "rows": rows},
            load,
        )


if __name__ == "__main__":
    main()
