"""``pin-env evaluate [--suite NAME ...] [--policy NAME=PATH[:ALGO] ...] [--out DIR]``.

Every agent (the exact oracle, the average system, the graph heuristics, saved SB3 policies)
against the exact oracle on held-out scenario sets: top-1 agreement, regret b − b*, normalized
regret, rank, synchronization and decision time. A Markdown table per set on stdout; with
``--out DIR`` also ``DIR/results.md``, CSVs under ``DIR/results/`` and figures under ``DIR/figures/``.

The agents and the evaluation live in the ``agents`` and ``training`` packages of a pin_env
checkout (not in the wheel); this module imports them only when the command runs and says so
in one line when they are missing.
"""

from __future__ import annotations

import argparse

from pin_env.cli import add_backend_arguments
from pin_env.errors import PinEnvError

#: The scenario sets of ``training.evaluate.SUITES`` (listed here so that --help needs no checkout).
SUITE_NAMES = (
    "paper-system-1",
    "paper-threshold-example",
    "erdos-renyi-10",
    "barabasi-albert-20",
    "directed-erdos-renyi-10",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``pin-env evaluate`` (and ``python -m training.evaluate``)."""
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
        "model.pt (pin_env.policies; any N, p, gain grid) or its folder (repeatable)",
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
    p = sub.add_parser(
        "evaluate",
        help="every agent against the exact oracle on held-out scenario sets",
        description="Top-1 agreement with the exact oracle, regret b - b*, normalized regret, rank, "
        "synchronization and decision time of every agent on held-out scenario sets drawn from "
        "seeded generators. Needs a pin_env checkout (the agents and training packages).",
    )
    add_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    try:
        from training import evaluate
    except ImportError as exc:
        missing = (exc.name or "").split(".")[0]
        if missing in ("agents", "training", ""):
            raise PinEnvError(
                "evaluate needs a pin_env checkout: the 'agents' and 'training' packages are not "
                "importable here (run it from the repository root, e.g. python -m training.evaluate)"
            ) from None
        raise PinEnvError(f"evaluate needs the package {missing!r}: pip install 'pin-env[train,plot]'") from None
    return evaluate.run_cli(args)
