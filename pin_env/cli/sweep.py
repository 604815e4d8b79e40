"""``pin-env sweep SCENARIO --periods START:STOP:COUNT [--log] [--gain W]... [--csv FILE] [--plot FILE]``.

b_i(T) of every single-node pinning on a grid of periods: a table on stdout, or a
CSV file, and optionally the speed-against-period figure (PNG or SVG).
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from pin_env.cli.options import (
    JOBS_WITH_BACKEND,
    add_gain_grid,
    add_jobs,
    backend_from_args,
    check_plot_path,
    load_scenario_arg,
    printable,
    run_sharded,
    subcommand,
)
from pin_env.core.sweep import period_grid, speed_sweep
from pin_env.core.threshold import switch_period_threshold, switch_periods
from pin_env.errors import ValidationError
from pin_env.plots import plot_speed_sweep, save_figure

#: The one-line help and the description of ``pin-env sweep``.
HELP = "b of every single-node pinning on a grid of periods"
DESCRIPTION = "Exact synchronization speed b_i(T) of every single-node pinning for COUNT periods from START to STOP."
PERIODS_HELP = "COUNT periods from START to STOP, both included (e.g. 0.1:10:400)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pin-env sweep``: b_i(T) on a grid of periods, as a table, a CSV file or a figure.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers (``sweep`` joins them).
    """
    p = subcommand(sub, "sweep", run, HELP, DESCRIPTION)
    p.add_argument("--periods", required=True, metavar="START:STOP:COUNT", help=PERIODS_HELP)
    p.add_argument("--log", action="store_true", help="log-spaced periods (default: linear)")
    add_gain_grid(p)
    p.add_argument("--csv", metavar="FILE", default=None, help="write the sweep as CSV to FILE")
    p.add_argument("--plot", metavar="FILE", default=None, help="write the figure to FILE (.png or .svg)")
    add_jobs(p, JOBS_WITH_BACKEND)


def parse_periods(text: str) -> tuple[float, float, int]:
    """``"START:STOP:COUNT"`` → (start, stop, count).

    Parameters
    ----------
    text : str
        The text to parse.
    """
    parts = text.split(":")
    expected = "START:STOP:COUNT with 0 < START <= STOP and an integer COUNT >= 1 (e.g. 0.1:10:400)"
    if len(parts) != 3:
        raise ValidationError("--periods", repr(text), expected)
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise ValidationError("--periods", repr(text), expected) from None
    return start, stop, count


def run(args: argparse.Namespace) -> int:
    """Sweep ``args.scenario`` over ``--periods``; print a table, or write ``--csv`` and ``--plot``.

    Parameters
    ----------
    args : argparse.Namespace
        ``pin-env sweep``'s options.
    """
    scenario = load_scenario_arg(args.scenario)
    start, stop, count = parse_periods(args.periods)
    periods = period_grid(start, stop, count, log=args.log)
    gains = args.gain if args.gain else scenario.gains
    check_plot_path(args.plot)
    backend = backend_from_args(args, workers=args.jobs)
    call = functools.partial(speed_sweep, scenario.system, periods, gains)
    sweep = call() if backend is None else run_sharded(backend, periods.size, "sweep", not args.no_progress, call)
    if args.csv is not None:
        Path(args.csv).write_text(sweep.to_csv(), encoding="utf-8")
    if args.plot is not None:
        switches = (
            switch_periods(scenario.system, gains, t_min=periods.min(), t_max=periods.max()).switches
            if periods.max() > periods.min()
            else ()
        )
        T0 = switch_period_threshold(scenario.system, gains).threshold
        fig = plot_speed_sweep(
            sweep,
            period=scenario.period,
            threshold=T0,
            switches=switches,
            title=f"{printable(scenario.name or args.scenario)}: speed against period",
            log_x=True if args.log else None,
        )
        save_figure(fig, args.plot)
    if args.csv is not None or args.plot is not None:
        written = [f for f in (args.csv, args.plot) if f is not None]
        best = sweep.best()
        print(
            f"{len(periods)} periods x {sweep.nodes.size * sweep.gains.size} candidates; "
            f"best at T = {periods[0]:g}: node {best[0].nodes[0]}, at T = {periods[-1]:g}: node "
            f"{best[-1].nodes[0]}; wrote {', '.join(written)}"
        )
        return 0
    labels = sweep.labels()
    width = max(13, *(len(s) for s in labels))
    print(f"{'period':>13}  " + "  ".join(f"{s:>{width}}" for s in labels) + f"  {'best':>6}")
    flat = sweep.speeds.reshape(periods.size, -1)
    many = sweep.gains.size > 1  # the best column names the node, and the gain when there are several
    for T, row, pin in zip(periods, flat, sweep.best(), strict=True):
        best = f"{pin.nodes[0]}@{pin.gains[0]:g}" if many else f"{pin.nodes[0]}"
        print(f"{T:>13.6g}  " + "  ".join(f"{b:>{width}.6g}" for b in row) + f"  {best:>6}")
    return 0
