"""Time of ``import pin_env`` in a fresh interpreter, against the imports it cannot avoid.

Each figure is the median (and minimum) over ``--runs`` fresh interpreters, measured inside the
child with ``time.perf_counter`` around the import only (interpreter start-up excluded):

* ``dependencies``: ``import numpy, scipy.linalg, gymnasium, threadpoolctl`` (what the
  math core and the environment registration need at import);
* ``pin_env``: ``import pin_env`` (registers the Gymnasium and PettingZoo ids; heavy optional
  parts such as networkx, scipy.optimize, scipy.integrate, torch and matplotlib load on first use).

The ratio pin_env / dependencies is what pin_env adds; the target is ``import pin_env`` <= 0.5 s on
the development machine. Run: ``python benchmarks/bench_import.py [--runs 9]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys

CASES = {
    "dependencies": "import numpy, scipy.linalg, gymnasium, threadpoolctl",
    "pin_env": "import pin_env",
}
HEAVY = ("networkx", "scipy.optimize", "scipy.integrate", "torch", "matplotlib", "stable_baselines3")


def time_import(statement: str) -> float:
    code = f"import time; t = time.perf_counter(); {statement}; print(time.perf_counter() - t)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, PYTHONDONTWRITEBYTECODE="1"))
    return float(out.stdout.strip())


def loaded_modules() -> list[str]:
    code = f"import sys, pin_env; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=9)
    args = parser.parse_args()
    time_import(CASES["pin_env"])                   # warm the file cache and the bytecode
    results = {}
    for _ in range(args.runs):                      # interleaved, so that load changes hit both alike
        for name, statement in CASES.items():
            results.setdefault(name, []).append(time_import(statement))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{args.runs} fresh interpreters each, {os.cpu_count()} cores, load average {load:.2f}")
    for name, times in results.items():
        print(f"{name:>13}: median {statistics.median(times):.3f} s, min {min(times):.3f} s   ({CASES[name]})")
    ratio = statistics.median(results["pin_env"]) / statistics.median(results["dependencies"])
    verdict = "meets" if statistics.median(results["pin_env"]) <= 0.5 else "misses"
    print(f"ratio pin_env / dependencies: {ratio:.2f}; import pin_env {verdict} the 0.5 s target (median)")
    print(f"heavy modules loaded by import pin_env: {loaded_modules() or 'none'}")


if __name__ == "__main__":
    main()
