"""A/B of the general-Λ Arnoldi kernel against another version of it, in one process, rounds interleaved.

    git show main:pin_env/core/pinned_krylov.py > /tmp/base_pk.py
    nice -n 19 python benchmarks/ab_krylov.py --baseline /tmp/base_pk.py --sizes 64 96 --rounds 11 --naive-rounds 3

bench_oracle.py's problems (general Λ, every node pinned alone with gain 5). Each round runs the naive
loop (first ``--naive-rounds`` rounds only), ``rank_pinnings(method="dense", n_jobs=1)`` with the baseline's
``log_rho_single_node_krylov`` and with this checkout's, in that order; CPU time (``time.process_time``), one
BLAS thread, medians. Printed: the medians, the naive loop against each (naive/it), each against the
baseline (it/baseline), and the largest relative difference in b against the naive b. ``--set NAME=VALUE`` adds a
variant of this checkout with a module attribute of ``pin_env.core.pinned_krylov`` changed.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_oracle as bo  # noqa: E402

from pin_env.core import log_rho, pinned_krylov  # noqa: E402
from pin_env.core.ranking import rank_pinnings  # noqa: E402


def load(path: str):
    """The module at ``path`` (a pinned_krylov.py of another version), under its own name."""
    spec = importlib.util.spec_from_file_location("baseline_pinned_krylov", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="a pinned_krylov.py to compare with")
    parser.add_argument("--sizes", type=int, nargs="+", default=[64])
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--naive-rounds", type=int, default=3)
    parser.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE", help="a number, e.g. THETA=3.8")
    args = parser.parse_args()
    base = load(args.baseline)
    variants = {"baseline": (base, {}), "this": (pinned_krylov, {})}
    for item in args.set:
        name, value = item.split("=", 1)
        variants[f"this {item}"] = (pinned_krylov, {name: float(value)})
    kernel = log_rho.log_rho_single_node_krylov
    print(f"niceness {os.nice(0)}; baseline {args.baseline}")
    for N in args.sizes:
        system = bo.make_system(N, bo.GENERAL_COUPLING, 2024 + N)  # bench_oracle's seed
        times = {"naive": [], **{k: [] for k in variants}}
        values = {}
        for r in range(args.rounds):
            for name in times:
                if name == "naive" and r >= args.naive_rounds:
                    continue
                module, attrs = variants.get(name, (None, {}))
                saved = {a: getattr(module, a) for a in attrs}
                for a, v in attrs.items():
                    setattr(module, a, type(saved[a])(v))
                if module is not None:
                    log_rho.log_rho_single_node_krylov = module.log_rho_single_node_krylov
                try:
                    with threadpool_limits(1, user_api="blas"):
                        start = time.process_time()
                        if name == "naive":
                            values[name] = bo.naive_speeds(system, bo.PERIOD, bo.GAIN)
                        else:
                            values[name] = rank_pinnings(system, bo.PERIOD, [bo.GAIN], n_jobs=1, method="dense").speeds[
                                :, 0
                            ]
                        times[name].append(time.process_time() - start)
                finally:
                    log_rho.log_rho_single_node_krylov = kernel
                    for a, v in saved.items():
                        setattr(module, a, v)
        naive = statistics.median(times["naive"])
        ref = statistics.median(times["baseline"])
        for name, runs in times.items():
            t = statistics.median(runs)
            rel = np.max(np.abs(values[name] - values["naive"]) / np.abs(values["naive"]))
            against = f"  naive/it {naive / t:6.2f}  it/baseline {t / ref:6.3f}  rel db {rel:.1e}"
            against = "" if name == "naive" else against
            print(f"N={N:4d} {name:24s} {t * 1e3:8.1f} ms{against}  ({len(runs)} rounds)", flush=True)


if __name__ == "__main__":
    main()
