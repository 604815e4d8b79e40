"""``pin-env sweep SCENARIO --periods START:STOP:COUNT [--log] [--gain W]... [--csv FILE] [--plot FILE]``.

b_i(T) of every single-node pinning on a grid of periods: a table on stdout, or a
CSV file, and optionally the speed-against-period figure (PNG or SVG).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pin_env.cli import add_backend_arguments, backend_from_args, load_scenario_arg, printable
from pin_env.core.backends import default_shards, task_bar
from pin_env.core.sweep import period_grid, speed_sweep
from pin_env.errors import ValidationError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` subcommand to the ``pin-env`` parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of ``pin-env``.
    """
    p = sub.add_parser(
        "sweep",
        help="b of every single-node pinning on a grid of periods",
        description="Exact synchronization speed b_i(T) of every single-node pinning for "
        "COUNT periods from START to STOP.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario file or a packaged name")
    p.add_argument(
        "--periods",
        required=True,
        metavar="START:STOP:COUNT",
        help="COUNT periods from START to STOP, both included (e.g. 0.1:10:400)",
    )
    p.add_argument("--log", action="store_true", help="log-spaced periods (default: linear)")
    p.add_argument(
        "--gain",
        type=float,
        action="append",
        default=None,
        metavar="W",
        help="a pinning gain; repeat for a grid (default: the scenario's gains)",
    )
    p.add_argument("--csv", metavar="FILE", default=None, help="write the sweep as CSV to FILE")
    p.add_argument("--plot", metavar="FILE", default=None, help="write the figure to FILE (.png or .svg)")
    add_backend_arguments(p)
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="K",
        help="with --backend processes/ray: the worker processes / the CPUs of a local Ray",
    )
    p.add_argument("--no-progress", action="store_true", help="with --backend: no progress bar over tasks")
    p.set_defaults(run=run)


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
    """Run ``pin-env sweep``.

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
    start, stop, count = parse_periods(args.periods)
    periods = period_grid(start, stop, count, log=args.log)
    gains = args.gain if args.gain else scenario.gains
    if args.plot is not None and Path(args.plot).suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ValidationError("--plot", repr(args.plot), "a file name ending in .png, .svg or .pdf")
    backend = backend_from_args(args, workers=args.jobs)
    if backend is None:
        sweep = speed_sweep(scenario.system, periods, gains)
    else:
        with backend:
            shards = default_shards(backend, periods.size)
            bar, on_done = task_bar(shards, "sweep", enabled=not args.no_progress)
            try:
                sweep = speed_sweep(scenario.system, periods, gains, backend=backend, shards=shards, on_done=on_done)
            finally:
                if bar is not None:
                    bar.close()
    if args.csv is not None:
        Path(args.csv).write_text(sweep.to_csv(), encoding="utf-8")
    if args.plot is not None:
        from pin_env.core.threshold import switch_period_threshold, switch_periods
        from pin_env.plots import plot_speed_sweep, save_figure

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
