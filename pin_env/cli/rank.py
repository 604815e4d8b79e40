"""``pin-env rank SCENARIO [--period T] [--gain W]... [--json]``: b of every single-node pinning."""

from __future__ import annotations

import argparse
import functools

from pin_env.cli.options import (
    add_gain_grid,
    add_jobs,
    backend_from_args,
    load_scenario_arg,
    print_json,
    printable,
    run_sharded,
    subcommand,
)
from pin_env.core.ranking import rank_pinnings

#: The one-line help and the description of ``pin-env rank``.
HELP = "rank every single-node pinning by synchronization speed b"
DESCRIPTION = (
    "Exact synchronization speed b = ln rho(R)/T of every single-node "
    "pinning and gain; the smallest b is the most influential driver node."
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pin-env rank``: the exact b of every single-node pinning, best first.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        ``pin-env``'s subparsers; ``rank`` is added to them.
    """
    p = subcommand(sub, "rank", run, HELP, DESCRIPTION)
    p.add_argument("--period", type=float, default=None, metavar="T", help="switching period (default: the scenario's)")
    add_gain_grid(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_jobs(
        p,
        "worker processes: 1 serial, -1 every core (default: automatic, by the estimated work); "
        "with --backend processes/ray: the workers / the CPUs of a local Ray",
    )


def run(args: argparse.Namespace) -> int:
    """Print the ranking of ``args.scenario`` at its period as a table, or as JSON with ``--json``.

    Parameters
    ----------
    args : argparse.Namespace
        ``pin-env rank``'s options.
    """
    scenario = load_scenario_arg(args.scenario)
    period = scenario.require_period(args.period)
    gains = args.gain if args.gain else scenario.gains
    backend = backend_from_args(args, workers=args.jobs)
    call = functools.partial(rank_pinnings, scenario.system, period, gains, n_jobs=args.jobs)
    if backend is None:
        ranking = call()
    else:
        count = scenario.system.num_nodes * len(gains)
        ranking = run_sharded(backend, count, "rank", not args.no_progress, call)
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
