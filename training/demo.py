"""The end-to-end demonstration run by ``bash scripts/demo.sh``.

Prints the paper example's exact ranking, and writes what it computes under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pin_env.cli import main as cli_main


def _section(title: str) -> None:
    print()
    print(f"== {title} ==")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="outputs/demo", help="output folder (default: outputs/demo)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    _section("Exact ranking of the paper's system 1 at T = 6 (0-based nodes; smaller b is faster)")
    status = cli_main(["rank", "paper-system-1"])
    if status:
        return status
    from pin_env import load_scenario, rank_pinnings

    for name in ("paper-system-1", "paper-system-2", "paper-threshold-example"):
        sc = load_scenario(name)
        ranking = rank_pinnings(sc.system, sc.period, sc.gains)
        (out / f"rank-{name}.json").write_text(json.dumps(ranking.to_dict(), indent=2) + "\n")

    _section("Done")
    print(f"outputs in {out.resolve()} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
