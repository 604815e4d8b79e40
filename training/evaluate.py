"""How far is each way of choosing a driver node from the exact answer? (the script; the harness is in the wheel).

Usage::

    python -m training.evaluate --suite results --out docs/      # the committed report docs/results.md
    python -m training.evaluate --suite directed-erdos-renyi-10 --count 50 --policy ppo=runs/ppo-pinning-s0
    python -m training.evaluate --suite paper-system-1 --count 5 --policy gnn-n10   # a shipped model by name
    pin-env evaluate ...                                          # the same command line

The evaluation harness (scenario sets, agents against the oracle, the metrics, the report) is
:mod:`pin_env.evaluation` (``from pin_env.evaluation.harness import evaluate_agents``); this script runs
``pin-env evaluate`` (:mod:`pin_env.evaluation.command`) with the same flags and outputs.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from pin_env.cli import main as cli_main

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``pin-env evaluate`` with these arguments (default ``sys.argv[1:]``); return the exit status."""
    return cli_main(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
