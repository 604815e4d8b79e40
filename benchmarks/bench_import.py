"""Time of ``import pin_env`` in a fresh interpreter, against the imports it cannot avoid.

Each figure is the median (and minimum) over ``--runs`` fresh interpreters, measured inside the
child with ``time.perf_counter`` around the import only (interpreter start-up excluded):

* ``dependencies``: ``import numpy, scipy.linalg, gymnasium, threadpoolctl`` (what the
  math core and the environment registration need at import);
* ``pin_env``: ``import pin_env`` (registers the Gymnasium and PettingZoo ids; heavy optional
  parts such as networkx, scipy.optimize, scipy.integrate, torch and matplotlib load on first use).

The ratio pin_env / dependencies is what pin_env adds; the target is ``import pin_env`` <= 0.5 s on
the development machine. ``--baseline DIR`` also times ``import pin_env`` of another checkout (e.g.
``git archive main | tar -x -C /tmp/main``) in the same interleaved runs, so that the before/after ratio
holds on a loaded machine too. Run: ``python benchmarks/bench_import.py [--runs 9] [--baseline DIR]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile

CASES = {
    "dependencies": "import numpy, scipy.linalg, gymnasium, threadpoolctl",
    "pin_env": "import pin_env",
}
HEAVY = ("networkx", "scipy.optimize", "scipy.integrate", "torch", "matplotlib", "stable_baselines3")


def time_import(statement: str, path: str | None = None) -> tuple[float, float]:
    """(wall, CPU) seconds of ``statement`` in a fresh interpreter."""
    code = (
        "import time; t, c = time.perf_counter(), time.process_time(); "
        f"{statement}; print(time.perf_counter() - t, time.process_time() - c)"
    )
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = path
    # cwd: a neutral folder, so that '' on sys.path does not pick a checkout in the current directory
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env, cwd=tempfile.gettempdir()
    )
    wall, cpu = out.stdout.split()
    return float(wall), float(cpu)


def loaded_modules() -> list[str]:
    code = f"import sys, pin_env; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tempfile.gettempdir()
    )
    return out.stdout.split()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=9)
    parser.add_argument("--baseline", metavar="DIR", help="another checkout whose import pin_env is timed too")
    args = parser.parse_args()
    cases = {name: (statement, None) for name, statement in CASES.items()}
    if args.baseline:
        cases["baseline"] = ("import pin_env", args.baseline)
        CASES["baseline"] = f"import pin_env from {args.baseline}"
    for statement, path in cases.values():  # warm the file cache and the bytecode
        time_import(statement, path)
    results: dict[str, list[float]] = {}
    for _ in range(args.runs):  # interleaved, so that load changes hit all alike
        for name, (statement, path) in cases.items():
            results.setdefault(name, []).append(time_import(statement, path))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{args.runs} fresh interpreters each, {os.cpu_count()} cores, load average {load:.2f} "
        "(CPU time is what the import costs on an idle machine; wall time includes waiting for a core)"
    )
    median = {}
    for name, runs in results.items():
        wall, cpu = (sorted(r[i] for r in runs) for i in (0, 1))
        median[name] = statistics.median(wall), statistics.median(cpu)
        print(
            f"{name:>13}: wall median {median[name][0]:.3f} s (min {wall[0]:.3f}), "
            f"CPU median {median[name][1]:.3f} s (min {cpu[0]:.3f})   ({CASES[name]})"
        )
    for other in ("dependencies", "baseline"):
        if other in median:
            print(
                f"ratio pin_env / {other}: wall {median['pin_env'][0] / median[other][0]:.2f}, "
                f"CPU {median['pin_env'][1] / median[other][1]:.2f}"
            )
    verdict = "meets" if median["pin_env"][1] <= 0.5 else "misses"
    print(f"import pin_env {verdict} the 0.5 s target (median CPU time {median['pin_env'][1]:.3f} s)")
    print(f"heavy modules loaded by import pin_env: {loaded_modules() or 'none'}")


if __name__ == "__main__":
    main()
