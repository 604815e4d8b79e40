"""``pin-env rank SCENARIO [--period T] [--gain W]... [--json]``: b of every single-node pinning."""

from __future__ import annotations

import argparse

from pin_env.cli import add_backend_arguments, backend_from_args, load_scenario_arg, print_json, printable
from pin_env.core.backends import default_shards, task_bar
from pin_env.core.ranking import rank_pinnings


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``rank`` subcommand to the ``pin-env`` parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of ``pin-env``.
    """
    p = sub.add_parser(
        "rank",
        help="rank every single-node pinning by synchronization speed b",
        description="Exact synchronization speed b = ln rho(R)/T of every single-node "
        "pinning and gain; the smallest b is the most influential driver node.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario file or a packaged name (e.g. paper-system-1)")
    p.add_argument("--period", type=float, default=None, metavar="T", help="switching period (default: the scenario's)")
    p.add_argument(
        "--gain",
        type=float,
        action="append",
        default=None,
        metavar="W",
        help="a pinning gain; repeat for a grid (default: the scenario's gains)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="K",
        help="worker processes: 1 serial, -1 every core (default: automatic, by the estimated work); "
        "with --backend processes/ray: the workers / the CPUs of a local Ray",
    )
    add_backend_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="with --backend: no progress bar over tasks")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pin-env rank``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit status (0).
    """
    scenario = load_scenario_arg(args.scenario)
    period = scenario.require_period(args.period)
    gains = args.gain if args.gain else scenario.gains
    backend = backend_from_args(args, workers=args.jobs)
    if backend is None:
        ranking = rank_pinnings(scenario.system, period, gains, n_jobs=args.jobs)
    else:
        with backend:
            shards = default_shards(backend, scenario.system.num_nodes * len(gains))
            bar, on_done = task_bar(shards, "rank", enabled=not args.no_progress)
            try:
                ranking = rank_pinnings(
                    scenario.system, period, gains, n_jobs=args.jobs, backend=backend, shards=shards, on_done=on_done
                )
            finally:
                if bar is not None:
                    bar.close()
    if args.json:
        print_json(ranking.to_dict())
        return 0
    order = {pair: pos + 1 for pos, pair in enumerate(ranking.order())}
    title = printable(scenario.name or args.scenario)
    print(
        f"{title}: N = {scenario.system.num_nodes}, n = {scenario.system.state_dim}, "
        f"p = {scenario.system.num_topologies}, T = {period:g}"
    )
    print(f"{'node':>4}  {'gain':>10}  {'b':>13}  {'rho(R)':>11}  {'syncs':>5}  {'rank':>4}")
    for a, node in enumerate(ranking.nodes):
        for g, gain in enumerate(ranking.gains):
            print(
                f"{int(node):>4}  {gain:>10.4g}  {ranking.speeds[a, g]:>13.6g}  "
                f"{ranking.spectral_radius[a, g]:>11.4e}  {'yes' if ranking.synchronizes[a, g] else 'no':>5}  "
                f"{order[(a, g)]:>4}"
            )
    best = ranking.best
    print(
        f"best: node {best.nodes[0]} with gain {best.gains[0]:g}, b = {ranking.best_speed:.6g}"
        f" ({'synchronizes' if ranking.best_speed < 0 else 'does not synchronize'})"
    )
    return 0
