"""``pin-env evaluate [--suite NAME ...] [--policy NAME | NAME=PATH[:ALGO] ...] [--out DIR]``: the options.

Every agent (the exact oracle, the average system, the graph heuristics, saved or shipped policies)
against the exact oracle on held-out scenario sets: top-1 agreement, regret b − b*, normalized
regret, rank, synchronization and decision time. A Markdown table per set on stdout; with
``--out DIR`` also ``DIR/results.md``, CSVs under ``DIR/results/`` and figures under ``DIR/figures/``.
``python -m training.evaluate`` is the same command line.

This module defines the options; the command runs in :mod:`pin_env.evaluation.command`, which
:func:`pin_env.cli.main` loads only when ``evaluate`` is the subcommand (the harness imports the agents,
the environments and networkx, which the other subcommands do not need).
"""

from __future__ import annotations

import argparse

from pin_env.cli.options import add_backend_arguments
from pin_env.evaluation.suites import SUITES

#: The scenario sets of ``--suite`` (:data:`pin_env.evaluation.suites.SUITES`).
SUITE_NAMES = tuple(SUITES)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``pin-env evaluate`` (and ``python -m training.evaluate``).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The parser to add them to.
    """
    p.add_argument(
        "--suite",
        action="append",
        metavar="NAME",
        help=f"a scenario set: one of {', '.join(SUITE_NAMES)}, or 'results' for all of them "
        "(repeatable; default: results, unless --spec or --scenario is given)",
    )
    p.add_argument(
        "--count", type=int, default=None, metavar="N", help="scenarios per set (default: each set's own, 200)"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="seed of every set (default: each set's own; written into the report)",
    )
    p.add_argument(
        "--spec",
        default=None,
        metavar="JSON",
        help="add a set drawn from this generator spec (a JSON object or a JSON file)",
    )
    p.add_argument(
        "--scenario",
        default=None,
        metavar="SCENARIO",
        help="add a period sweep of this scenario (a file or a packaged name)",
    )
    p.add_argument(
        "--periods",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="period range of the --scenario sweep, log-spaced (default 0.1 10)",
    )
    p.add_argument(
        "--agents",
        default=None,
        metavar="A,B,...",
        help="registered agents to evaluate, comma-separated (default: the oracle, the average system "
        "and every heuristic; add oracle_continuous for the continuous-gain oracle)",
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="NAME=PATH[:ALGO]",
        help="add a saved model as row NAME: an SB3 model .zip or a training run folder (ALGO one of "
        "ppo, a2c, dqn, maskable_ppo; default: the run's run.json), or a switching-graph network "
        "model.pt (pin_env.policies; any N, p, gain grid) or its folder; PATH, or the whole value, may "
        "be a shipped model's name (pin-env models lists them) (repeatable)",
    )
    p.add_argument(
        "--pair-policy",
        action="append",
        metavar="NAME=PATH",
        help="add a k = 2 section: this saved two-pin policy (a PinningBudget-v0 or multi_pinning-v0 "
        "node-scoring model .zip or run folder, or a switching-graph network model.pt) against the exact "
        "best pair, the average system's best "
        "pair and the heuristics' top two, on --pair-count directed Erdős–Rényi N = 10 scenarios "
        "(repeatable)",
    )
    p.add_argument(
        "--pair-count", type=int, default=100, metavar="N", help="scenarios of the k = 2 section (default 100)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="processes over scenarios (default: min(2, CPUs)); results do not depend on it; with "
        "--backend ray: the CPUs of a local Ray",
    )
    add_backend_arguments(p)
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write DIR/results.md, DIR/results/*.csv and DIR/figures/results_*.png",
    )
    p.add_argument("--no-plots", action="store_true", help="with --out: no figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``evaluate``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subcommands of ``pin-env``.
    """
    p = sub.add_parser(
        "evaluate",
        help="every agent against the exact oracle on held-out scenario sets",
        description="Top-1 agreement with the exact oracle, regret b - b*, normalized regret, rank, "
        "synchronization and decision time of every agent on held-out scenario sets drawn from "
        "seeded generators.",
    )
    add_arguments(p)
    p.set_defaults(run="pin_env.evaluation.command:run")
