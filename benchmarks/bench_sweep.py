"""Speed sweep timing: one batched sweep against a loop of per-period core calls, timed in the same run.

    PYTHONPATH=. python benchmarks/bench_sweep.py [--periods 400] [--repeat 5]

Prints the best-of-``repeat`` wall time of :func:`pin_env.core.sweep.speed_sweep` over
PERIODS log-spaced periods x 4 nodes on each packaged example, the time of the
baseline (one :func:`pin_env.core.speed.sync_speeds` call per period), and their ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pin_env.core.speed import sync_speeds
from pin_env.core.sweep import period_grid, speed_sweep
from pin_env.scenarios import load_scenario


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    periods = period_grid(0.1, 10.0, args.periods, log=True)
    for name in ("paper-system-1", "paper-threshold-example"):
        system = load_scenario(name).system
        W = 5.0 * np.eye(system.num_nodes)
        sweep = speed_sweep(system, periods)
        loop = np.array([sync_speeds(system, W, T) for T in periods])
        assert np.allclose(sweep.speeds[:, :, 0], loop, rtol=0, atol=1e-12)
        t_sweep = best_of(lambda s=system: speed_sweep(s, periods), args.repeat)
        t_loop = best_of(lambda s=system, w=W: [sync_speeds(s, w, T) for T in periods], args.repeat)
        path = "Lambda = cI (N x N)" if system.coupling_scalar is not None else "general Lambda (Nn x Nn)"
        print(
            f"{name:<24} {path:<26} {args.periods} periods x {system.num_nodes} nodes: "
            f"sweep {t_sweep:.3f} s, per-period loop {t_loop:.3f} s, ratio {t_loop / t_sweep:.1f}x"
        )


if __name__ == "__main__":
    main()
