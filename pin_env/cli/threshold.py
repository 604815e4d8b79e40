"""``pin-env threshold SCENARIO [--t-max T] [--t-min T] [--variant V] [--json]``.

The average system's best pinning, Theorem 3's estimate T0, and the exact periods
where the best pinning changes (and where any b crosses 0) in [t_min, t_max].
"""

from __future__ import annotations

import argparse
import math

from pin_env.checks import check_positive_real
from pin_env.cli.options import load_scenario_arg, print_json, printable, subcommand
from pin_env.core.average import average_best, average_speeds
from pin_env.core.threshold import switch_period_threshold, switch_periods
from pin_env.errors import ValidationError

#: The one-line help and the description of ``pin-env threshold``.
HELP = "average-system winner, Theorem 3's T0 and the exact switch periods"
DESCRIPTION = (
    "The best pinning of the average system (T -> 0), Theorem 3's threshold "
    "estimate T0 (d_i = max_k ||D_k,i||_2), and every period in [t_min, t_max] where the "
    "best single-node pinning changes or some b crosses 0 (bisected to 1e-6 relative)."
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pin-env threshold``: the average-system winner, T0 and the switch periods.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        Where the ``threshold`` subcommand goes.
    """
    p = subcommand(sub, "threshold", run, HELP, DESCRIPTION)
    p.add_argument("--t-max", type=float, default=10.0, metavar="T", help="largest period scanned (default 10)")
    p.add_argument(
        "--t-min", type=float, default=None, metavar="T", help="smallest period scanned (default t_max * 1e-4)"
    )
    p.add_argument(
        "--variant",
        choices=("theorem", "remark"),
        default="theorem",
        help="T0 as in Theorem 3 (default) or in the Remark (Lambda = I only)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def _label(pinning) -> str:
    return " + ".join(f"node {i} (w = {w:g})" for i, w in zip(pinning.nodes, pinning.gains, strict=True))


def run(args: argparse.Namespace) -> int:
    """Print the average-system winner, Theorem 3's T0, the switches and zero crossings (or JSON).

    Parameters
    ----------
    args : argparse.Namespace
        ``pin-env threshold``'s options: ``scenario``, ``t_min``, ``t_max``, ``variant``, ``json``.
    """
    scenario = load_scenario_arg(args.scenario)
    system, gains = scenario.system, scenario.gains
    t_max = check_positive_real(args.t_max, "--t-max")
    t_min = check_positive_real(args.t_min, "--t-min") if args.t_min is not None else t_max * 1e-4
    if t_min >= t_max:
        raise ValidationError("--t-min", t_min, f"a period < --t-max = {t_max:g}")
    estimate = switch_period_threshold(system, gains, variant=args.variant)
    bbar = average_speeds(system, gains).ravel()
    best, best_speed = average_best(system, gains)
    scan = switch_periods(system, gains, t_min=t_min, t_max=t_max)
    T0 = estimate.threshold
    if args.json:
        print_json(
            {
                "average_speeds": bbar.tolist(),
                "average_best": best.to_dict(),
                "threshold_estimate": T0 if math.isfinite(T0) else None,
                "switch_periods": [s.to_dict() for s in scan.switches],
                "candidates": [c.to_dict() for c in estimate.candidates()],
                "variant": args.variant,
                "threshold_speeds": estimate.average_speeds.ravel().tolist(),
                "norm_bounds": estimate.norm_bounds.ravel().tolist(),
                "threshold_rival": estimate.rival.to_dict() if estimate.rival is not None else None,
                "t_min": scan.t_min,
                "t_max": scan.t_max,
                "best_at_t_min": scan.best_at_t_min.to_dict(),
                "zero_crossings": [z.to_dict() for z in scan.zero_crossings],
            }
        )
        return 0
    title = printable(scenario.name or args.scenario)
    print(
        f"{title}: N = {system.num_nodes}, n = {system.state_dim}, p = {system.num_topologies}, "
        f"gains {', '.join(f'{g:g}' for g in gains)}"
    )
    d_name = "d (Theorem 3)" if args.variant == "theorem" else "d (Remark)"
    extra = "" if args.variant == "theorem" else f"  {'b_avg (Remark)':>14}"
    print(f"{'node':>4}  {'gain':>8}  {'b_avg':>12}  {d_name:>14}{extra}")
    for k, cand in enumerate(estimate.candidates()):
        row = f"{cand.nodes[0]:>4}  {cand.gains[0]:>8.4g}  {bbar[k]:>12.6g}  {estimate.norm_bounds.ravel()[k]:>14.6g}"
        if args.variant != "theorem":
            row += f"  {estimate.average_speeds.ravel()[k]:>14.6g}"
        print(row)
    print(f"average system (T -> 0) best: {_label(best)}, b_avg = {best_speed:.6g}")
    norm = "d_i = max_k ||D_k,i||_2" if args.variant == "theorem" else "Remark: d_i = max_k ||r L_k + W_i||_2"
    rival = f"; binding rival {_label(estimate.rival)}" if estimate.rival is not None else ""
    print(f"Theorem 3 estimate: T0 = {T0:.4g} ({norm}{rival})")
    note = "" if scan.best_at_t_min == best else "  (not the average winner: a switch lies below t_min)"
    print(f"best at T = {scan.t_min:g}: {_label(scan.best_at_t_min)}{note}")
    if scan.switches:
        print(f"best pinning switches in [{scan.t_min:g}, {scan.t_max:g}]:")
        for s in scan.switches:
            print(f"  T = {s.period:.7g}: {_label(s.before)} -> {_label(s.after)}")
    else:
        print(f"best pinning does not switch in [{scan.t_min:g}, {scan.t_max:g}]")
    if scan.zero_crossings:
        print("b crosses 0 (synchronization won or lost):")
        for z in scan.zero_crossings:
            what = "synchronizes above" if z.synchronizes_above else "stops synchronizing above"
            print(f"  T = {z.period:.7g}: {_label(z.pinning)} {what}")
    return 0
