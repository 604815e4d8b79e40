"""How far is each way of choosing a driver node from the exact answer? (the script; the harness is in the wheel).

Usage::

    python -m training.evaluate --suite results --out docs/      # the committed report docs/results.md
    python -m training.evaluate --suite directed-erdos-renyi-10 --count 50 --policy ppo=runs/ppo-pinning-s0
    python -m training.evaluate --suite paper-system-1 --count 5 --policy gnn-n10   # a shipped model by name
    pin-env evaluate ...                                          # the same command line

The evaluation harness (scenario sets, agents against the oracle, the metrics, the report) is
:mod:`pin_env.evaluation`; this script runs ``pin-env evaluate`` (:mod:`pin_env.cli.evaluate`) with
the same flags and outputs. Its names are importable from here as before
(``from training.evaluate import evaluate_agents, make_suite``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from pin_env.cli import main as cli_main
from pin_env.evaluation import (
    AGREE_RTOL,
    DEFAULT_AGENTS,
    RECORD_COLUMNS,
    RESULTS_SUITES,
    SUITES,
    SUMMARY_COLUMNS,
    Evaluation,
    Suite,
    agent_seed,
    build_agents,
    evaluate_agents,
    evaluate_pairs,
    generated_suite,
    make_suite,
    period_sweep_suite,
    score_choice,
)

__all__ = [
    "AGREE_RTOL",
    "DEFAULT_AGENTS",
    "RECORD_COLUMNS",
    "RESULTS_SUITES",
    "SUITES",
    "SUMMARY_COLUMNS",
    "Evaluation",
    "Suite",
    "agent_seed",
    "build_agents",
    "evaluate_agents",
    "evaluate_pairs",
    "generated_suite",
    "main",
    "make_suite",
    "period_sweep_suite",
    "score_choice",
]


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m training.evaluate``: the same command line as ``pin-env evaluate``.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status.
    """
    return cli_main(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
