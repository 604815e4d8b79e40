"""A/B of the batched small-system kernels against another version of them, in one process, rounds interleaved.

    git show main:pin_env/core/batched.py > /tmp/base_batched.py
    nice -n 19 python benchmarks/ab_batched.py --baseline /tmp/base_batched.py --rounds 21

bench_small.py's cases: ``rank16`` (``rank_pinnings(system, 6, [5], n_jobs=1)`` at N = 16, Λ = I, the problem
of bench_oracle.py), ``rank16g`` (the same, general Λ) and ``label`` (``label_scenarios`` of ``--count`` N = 10
scenarios of the training spec). Each round runs the naive loop of rank16 (the benchmark's cold pattern: the
kernels run after other work) and then every case with the baseline's module and with this checkout's, the
order of the two flipped every round; CPU time (``time.process_time``), one BLAS thread, medians. The baseline
runs by swapping the contents of ``pin_env.core.batched``'s namespace for the baseline module's (every
function of the module, including those other modules imported by name, then finds the baseline's helpers
and constants); restored after each call. Printed: medians, this/baseline (the median of the per-round ratios
too), naive/it for rank16, and the largest relative difference of b against the naive loop (rank16) or between
the two versions (label).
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

from pin_env.core import batched  # noqa: E402
from pin_env.core.ranking import rank_pinnings  # noqa: E402
from pin_env.evaluation.sets import SPEC  # noqa: E402
from pin_env.labels import label_scenarios  # noqa: E402


def load(path: str):
    """The module at ``path`` (a batched.py of another version), under its own name."""
    spec = importlib.util.spec_from_file_location("baseline_batched", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


class Swapped:
    """Context: ``pin_env.core.batched``'s namespace holds the baseline module's names while inside."""

    def __init__(self, base):
        self.base = base

    def __enter__(self):
        self.saved = dict(batched.__dict__)
        batched.__dict__.update({k: v for k, v in vars(self.base).items() if not k.startswith("__")})

    def __exit__(self, *exc):
        batched.__dict__.clear()
        batched.__dict__.update(self.saved)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="a batched.py to compare with")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--count", type=int, default=512, help="label scenarios per call")
    parser.add_argument("--cases", nargs="+", default=["rank16", "rank16g", "label"])
    args = parser.parse_args()
    base = load(args.baseline)
    systems = {
        "rank16": bo.make_system(16, np.eye(2), 2024 + 16),
        "rank16g": bo.make_system(16, bo.GENERAL_COUPLING, 2040),
    }
    cases = {
        "rank16": lambda: rank_pinnings(systems["rank16"], 6.0, [5.0], n_jobs=1).speeds[:, 0],
        "rank16g": lambda: rank_pinnings(systems["rank16g"], 6.0, [5.0], n_jobs=1).speeds[:, 0],
        "label": lambda: label_scenarios(SPEC, args.count, 2024),
    }
    cases = {k: cases[k] for k in args.cases}
    print(f"niceness {os.nice(0)}; baseline {args.baseline}; {args.rounds} rounds", flush=True)
    times = {(c, v): [] for c in cases for v in ("baseline", "this")}
    naive_times, values = [], {}
    with threadpool_limits(1, user_api="blas"):
        for r in range(args.rounds):
            start = time.process_time()
            values["naive"] = bo.naive_speeds(systems["rank16"], 6.0, 5.0)
            naive_times.append(time.process_time() - start)
            for case, fn in cases.items():
                order = ("baseline", "this") if r % 2 == 0 else ("this", "baseline")
                for variant in order:
                    if variant == "baseline":
                        with Swapped(base):
                            start = time.process_time()
                            values[case, variant] = fn()
                            times[case, variant].append(time.process_time() - start)
                    else:
                        start = time.process_time()
                        values[case, variant] = fn()
                        times[case, variant].append(time.process_time() - start)
    naive = statistics.median(naive_times)
    print(f"naive rank16 {naive * 1e3:8.3f} ms")
    for case in cases:
        ref = statistics.median(times[case, "baseline"])
        ratios = [t / b for t, b in zip(times[case, "this"], times[case, "baseline"], strict=True)]
        for variant in ("baseline", "this"):
            t = statistics.median(times[case, variant])
            if case == "rank16":
                rel = np.max(np.abs(values[case, variant] - values["naive"]) / np.abs(values["naive"]))
                extra = f"  naive/it {naive / t:6.2f}  rel db vs naive {rel:.1e}"
            elif case == "label":  # relative in b, absolute in bT where |bT| < 1 (bench_small's convention)
                a, b = values[case, variant]["speeds"], values[case, "baseline"]["speeds"]
                scale = np.maximum(np.abs(b), 1.0 / values[case, "baseline"]["period"][:, None, None])
                extra = f"  max rel diff vs baseline {np.nanmax(np.abs(a - b) / scale):.1e}"
            else:
                a, b = values[case, variant], values[case, "baseline"]
                extra = f"  max rel diff vs baseline {np.max(np.abs(a - b) / np.abs(b)):.1e}"
            line = f"{case:8s} {variant:9s} {t * 1e3:8.3f} ms  it/baseline {t / ref:6.3f}"
            if variant == "this":
                spread = f"{min(ratios):.2f}-{max(ratios):.2f}"
                line += f" (median of round ratios {statistics.median(ratios):.3f}, range {spread})"
            print(line + extra, flush=True)


if __name__ == "__main__":
    main()
