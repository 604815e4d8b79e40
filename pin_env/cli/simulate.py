"""``pin-env simulate SCENARIO --node I [--gain W] [--period T] [--t-end S] [--plot FILE] [--csv FILE]``.

The error e(t) = x(t) - c(t) of the paper's simulation with node I pinned: exact
piecewise matrix exponentials (``--method ode`` for an ODE solver), from the paper's
initial states (packaged paper examples; other systems need N = 4, n = 2 for them).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pin_env.checks import check_positive_real
from pin_env.cli.options import check_plot_path, load_scenario_arg, printable, subcommand
from pin_env.core.simulate import max_samples, simulate_errors
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning
from pin_env.errors import ValidationError
from pin_env.plots import plot_error_norms, save_figure

#: The one-line help and the description of ``pin-env simulate``.
HELP = "error trajectories e(t) with one node pinned"
DESCRIPTION = (
    "Simulate the error e(t) = x(t) - c(t) from the paper's initial states "
    "with node I pinned; print the norms, the fitted decay rate and b."
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pin-env simulate``: the error e(t) with one node pinned, its norms and decay rate.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        Subparsers of the ``pin-env`` command line, to which ``simulate`` is added.
    """
    p = subcommand(sub, "simulate", run, HELP, DESCRIPTION)
    p.add_argument("--node", type=int, required=True, metavar="I", help="the pinned node (0-based)")
    p.add_argument("--gain", type=float, default=None, metavar="W", help="its gain (default: the scenario's first)")
    p.add_argument("--period", type=float, default=None, metavar="T", help="switching period (default: the scenario's)")
    p.add_argument("--t-end", type=float, default=None, metavar="S", help="end time (default: 10 periods)")
    p.add_argument("--samples", type=int, default=601, metavar="K", help="sample times from 0 to S (default 601)")
    p.add_argument(
        "--method", choices=("expm", "ode"), default="expm", help="exact matrix exponentials (default) or an ODE solver"
    )
    p.add_argument("--csv", metavar="FILE", default=None, help="write t, the norms and e(t) as CSV to FILE")
    p.add_argument("--plot", metavar="FILE", default=None, help="write the error-norm figure to FILE (.png or .svg)")


def run(args: argparse.Namespace) -> int:
    """Simulate e(t) with ``--node`` pinned; print norms, decay rate and b, or write ``--csv``/``--plot``.

    Parameters
    ----------
    args : argparse.Namespace
        ``pin-env simulate``'s options.
    """
    scenario = load_scenario_arg(args.scenario)
    system = scenario.system
    period = scenario.require_period(args.period)
    gain = args.gain if args.gain is not None else scenario.gains[0]
    if not 0 <= args.node < system.num_nodes:
        raise ValidationError("--node", args.node, f"a node index in [0, {system.num_nodes - 1}]")
    pinning = Pinning.single(args.node, gain)
    t_end = check_positive_real(args.t_end, "--t-end") if args.t_end is not None else 10.0 * period
    limit = max_samples(system)
    if not 2 <= args.samples <= limit:
        raise ValidationError(
            "--samples",
            args.samples if abs(args.samples) < 10**30 else "a huge integer",
            f"an integer from 2 to {limit} (for this system)",
        )
    check_plot_path(args.plot)
    times = np.linspace(0.0, t_end, args.samples)
    traj = simulate_errors(system, pinning, period, times, method=args.method)
    b = sync_speed(system, pinning, period)
    if args.csv is not None:
        Path(args.csv).write_text(traj.to_csv(), encoding="utf-8")
    if args.plot is not None:
        fig = plot_error_norms(
            [traj], speeds=[b], ncols=1, title=f"{printable(scenario.name or args.scenario)}, T = {period:g}"
        )
        save_figure(fig, args.plot)
    N = system.num_nodes
    title = printable(scenario.name or args.scenario)
    print(
        f"{title}: node {args.node} pinned with gain {gain:g}, T = {period:g}, t in [0, {t_end:g}] "
        f"({args.samples} samples, {args.method})"
    )
    print(f"{'t':>10}  " + "  ".join(f"{f'|e_{i}|':>11}" for i in range(N)) + f"  {'|e|':>11}")
    rows = np.unique(np.linspace(0, times.size - 1, min(11, times.size)).round().astype(int))
    for k in rows:
        print(
            f"{times[k]:>10.4g}  "
            + "  ".join(f"{v:>11.4e}" for v in traj.node_norms[k])
            + f"  {traj.total_norm[k]:>11.4e}"
        )
    try:
        rate = f"{traj.decay_rate():.6g}"
    except ValidationError:
        rate = "n/a (norm reached 0)"
    print(
        f"b = ln rho(R)/T = {b:.6g}; fitted decay rate of |e| over the second half = {rate}"
        f" ({'synchronizes' if b < 0 else 'does not synchronize'})"
    )
    written = [f for f in (args.csv, args.plot) if f is not None]
    if written:
        print(f"wrote {', '.join(written)}")
    return 0
