"""Machine description and CPU contention for the benchmark reports (Linux /proc; harmless elsewhere)."""

from __future__ import annotations

import os
import platform


def cpu_times() -> list[int] | None:
    """The aggregate 'cpu' line of /proc/stat (user nice system idle iowait irq softirq steal ...)."""
    try:
        with open("/proc/stat") as fh:
            return [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def contention(start: list[int] | None, end: list[int] | None) -> dict:
    """Share of all CPU time between two cpu_times() samples that was busy, idle or stolen by the host.

    "busy" includes this benchmark; on 2 cores a benchmark using one core alone shows busy = 0.5.
    """
    if not start or not end:
        return {}
    delta = [b - a for a, b in zip(start, end, strict=False)]
    total = sum(delta) or 1
    idle = delta[3] + (delta[4] if len(delta) > 4 else 0)
    steal = delta[7] if len(delta) > 7 else 0
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "busy": (total - idle - steal) / total,
        "idle": idle / total,
        "steal": steal / total,
        "loadavg_1_5_15": list(load),
    }


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def contention_line(load: dict) -> str:
    """One line describing :func:`contention`'s result for the benchmark reports."""
    return (
        f"CPU during the run: busy {load['busy']:.0%} (this benchmark included), idle {load['idle']:.0%}, "
        f"stolen by the host {load['steal']:.0%}; load average {load['loadavg_1_5_15'][0]:.1f}"
    )


def write_report(path: str, fields: dict, load: dict) -> None:
    """Write a benchmark's JSON report: its ``fields``, then the CPU ``contention`` and the ``command`` run."""
    import json
    import sys

    with open(path, "w") as fh:
        json.dump({**fields, "contention": load, "command": " ".join(sys.argv)}, fh, indent=1)
