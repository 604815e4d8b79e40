"""Regenerate the paper's figures from the packaged example into docs/figures/ (PNG and SVG).

    PYTHONPATH=. python scripts/make_figures.py [--out docs/figures]

* ``system1_speed``  b_i(T), T in [0.1, 10], system 1 (the paper's Fig. 2), T = 6 marked;
* ``system2_speed``  the same for system 2 (the paper's second speed figure: every curve
  shifted by max Re eig(A2) - max Re eig(A1) = 0.184);
* ``threshold_speed``  the threshold example, T in [1e-4, 10] (the paper's Fig. 4), with
  Theorem 3's T0 and the exact switch periods;
* ``system1_errors``  error norms of system 1 at T = 6, one panel per pinned node (Fig. 3).

Every number is computed by pin_env.core; the plots only draw. Nodes are 0-based
(the paper's node k is node k - 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pin_env.core import (
    Pinning,
    period_grid,
    simulate_errors,
    speed_sweep,
    switch_period_threshold,
    switch_periods,
    sync_speed,
)
from pin_env.plots import _figure, plot_error_norms, plot_speed_sweep, save_figure
from pin_env.scenarios import load_scenario

FORMATS = ("png", "svg")


def speed_figure(name: str, t_min: float, t_max: float, count: int, title: str):
    sc = load_scenario(name)
    sweep = speed_sweep(sc.system, period_grid(t_min, t_max, count, log=True), sc.gains)
    scan = switch_periods(sc.system, sc.gains, t_min=t_min, t_max=t_max)
    return plot_speed_sweep(sweep, period=sc.period, switches=scan.switches, title=title), scan


def main() -> None:
    import matplotlib

    matplotlib.rcParams["svg.hashsalt"] = "pin_env"  # stable SVG ids: regenerated files only change with content
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "figures"))
    out = Path(parser.parse_args().out)
    out.mkdir(parents=True, exist_ok=True)

    for name, stem, label in [
        ("paper-system-1", "system1_speed", "System 1"),
        ("paper-system-2", "system2_speed", "System 2"),
    ]:
        fig, scan = speed_figure(name, 0.1, 10.0, 400, f"{label} ($\\Lambda = I$): speed against period")
        save_figure(fig, out / stem, FORMATS)
        print(f"{stem}: switches at {[round(s.period, 4) for s in scan.switches]}")

    sc = load_scenario("paper-threshold-example")
    scan = switch_periods(sc.system, sc.gains, t_min=1e-4, t_max=10.0)
    T0 = switch_period_threshold(sc.system, sc.gains).threshold
    fig = _figure((7.5, 8.0))
    top, bottom = fig.subplots(2, 1)
    plot_speed_sweep(
        speed_sweep(sc.system, period_grid(1e-4, 10.0, 600, log=True), sc.gains),
        period=sc.period,
        threshold=T0,
        switches=scan.switches,
        ax=top,
        legend=False,
        title="Threshold example: b against T (log axis: the average-system limit and $T_0$)",
    )
    plot_speed_sweep(
        speed_sweep(sc.system, period_grid(0.02, 8.0, 600), sc.gains),
        period=sc.period,
        threshold=T0,
        switches=scan.switches,
        ax=bottom,
        log_x=False,
        title="Threshold example: b against T (linear axis: the switches of the best node)",
    )
    save_figure(fig, out / "threshold_speed", FORMATS)
    print(f"threshold_speed: T0 = {T0:.4g}, switches at {[round(s.period, 4) for s in scan.switches]}")

    sc = load_scenario("paper-system-1")
    T = 6.0
    times = np.linspace(0.0, 60.0, 1201)
    pins = [Pinning.single(i, sc.gains[0]) for i in range(sc.system.num_nodes)]
    trajs = [simulate_errors(sc.system, p, T, times) for p in pins]
    speeds = [sync_speed(sc.system, p, T) for p in pins]
    fig = plot_error_norms(trajs, speeds=speeds, ncols=2, title="System 1, T = 6: error norms for each pinned node")
    save_figure(fig, out / "system1_errors", FORMATS)
    print(f"system1_errors: b = {np.round(speeds, 4).tolist()}")


if __name__ == "__main__":
    main()
