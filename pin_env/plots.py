"""Figures: speed against period (the paper's Figs 2 and 4) and error norms (Fig. 3).

matplotlib is optional (``pip install pin-env[plot]``) and imported only inside these
functions, so the math core never needs it. Figures are built with
:class:`matplotlib.figure.Figure` and rendered by the Agg backend, without pyplot
and without touching the global backend; :func:`save_figure` writes PNG and/or SVG.

The functions only draw: every number comes from :mod:`pin_env.core`
(:func:`~pin_env.core.sweep.speed_sweep`, :func:`~pin_env.core.threshold.switch_periods`,
:func:`~pin_env.core.threshold.switch_period_threshold`,
:func:`~pin_env.core.simulate.simulate_errors`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from pin_env.errors import PinEnvError, ValidationError

__all__ = ["new_figure", "plot_error_norms", "plot_speed_sweep", "save_figure"]

#: x range ratio from which the period axis is logarithmic.
LOG_AXIS_RATIO = 20.0


def new_figure(figsize: tuple[float, float]):
    """Return a matplotlib Figure with an Agg canvas (no pyplot, no global backend change).

    Parameters
    ----------
    figsize : tuple of float
        Figure size in inches.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:  # pragma: no cover - matplotlib is a dev dependency
        raise PinEnvError("plotting needs matplotlib: pip install 'pin-env[plot]'") from None
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _node_label(node: int, gain: float, many_gains: bool) -> str:
    label = f"node {node} (paper {node + 1})"
    return f"{label}, w = {gain:g}" if many_gains else label


def _plain_log_ticks(axis, lo: float, hi: float) -> None:
    """Plain-number tick labels (0.1, 1, 10) on a log axis that spans few decades."""
    if lo >= 1e-3 and hi <= 1e4:
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0) if hi / lo <= 1e3 else (1.0,)))
        axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
        axis.set_minor_formatter(NullFormatter())


def _fmt_period(T: float) -> str:
    return f"{T:.4g}" if 1e-2 <= T < 1e3 else f"{T:.2e}"


def _mark_switches(ax, shown: Sequence, sweep, T: np.ndarray, speeds: np.ndarray, colors: dict, log_x: bool) -> None:
    """Mark the switches ``shown`` on the curves of ``plot_speed_sweep``, each labelled with its period."""
    for k, sw in enumerate(shown):
        ax.axvline(sw.period, color="0.55", lw=0.8, ls="-", zorder=1, label="best node switches" if k == 0 else None)
        key = (sw.after.nodes[0], sw.after.gains[0]) if sw.after.nodes else None
        b_at = np.interp(
            np.log(sw.period) if log_x else sw.period,
            np.log(T) if log_x else T,
            speeds[:, list(sweep.nodes).index(key[0]), list(sweep.gains).index(key[1])],
        )
        ax.plot([sw.period], [b_at], "o", ms=5, mfc="white", mec=colors.get(key, "k"), mew=1.5, zorder=5)
        where = np.log(sw.period / T[0]) / np.log(T[-1] / T[0]) if log_x else (sw.period - T[0]) / (T[-1] - T[0])
        right_edge = where > 0.92  # label left of the line there, so it is not clipped
        ax.annotate(
            _fmt_period(sw.period),
            (sw.period, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(-2 if right_edge else 2, -3 - 11 * (k % 2)),
            textcoords="offset points",
            ha="right" if right_edge else "left",
            va="top",
            fontsize=8,
            color="0.25",
        )


def plot_speed_sweep(
    sweep,
    period: float | None = None,
    threshold: float | None = None,
    switches: Sequence = (),
    title: str | None = None,
    log_x: bool | None = None,
    figsize: tuple[float, float] = (7.5, 5.0),
    ax=None,
    legend: bool = True,
):
    """b_i(T) of every candidate against the period (the paper's Figs 2 and 4).

    Parameters
    ----------
    sweep : SpeedSweep
        From :func:`pin_env.core.sweep.speed_sweep`.
    period : float, optional
        The chosen period, drawn as a dashed vertical line.
    threshold : float, optional
        Theorem 3's :math:`T_0`, drawn as a dotted line (when inside the plotted range).
    switches : sequence of Switch
        Periods where the best pinning changes (:func:`pin_env.core.threshold.switch_periods`),
        marked on the curves and labelled with their period.
    title : str, optional
    log_x : bool, optional
        Log period axis; default: when the periods span a factor ≥ 20.
    figsize : (float, float)
        Size of a new figure (ignored with ``ax``).
    ax : matplotlib.axes.Axes, optional
        Draw into these axes instead of a new figure.
    legend : bool
        Add a legend below the axes (default).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ax is None:
        fig = new_figure(figsize)
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    T = np.asarray(sweep.periods)
    order = np.argsort(T)
    T = T[order]
    speeds = np.asarray(sweep.speeds)[order]
    many = sweep.gains.size > 1
    colors = {}
    for a, node in enumerate(sweep.nodes):
        for g, gain in enumerate(sweep.gains):
            (line,) = ax.plot(T, speeds[:, a, g], lw=1.6, label=_node_label(int(node), float(gain), many))
            colors[(int(node), float(gain))] = line.get_color()
    if log_x is None:
        log_x = T[-1] / T[0] >= LOG_AXIS_RATIO
    if log_x:
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis, T[0], T[-1])
    ax.set_xlim(T[0], T[-1])
    ax.axhline(0.0, color="0.3", lw=0.9, zorder=1)
    ymin, ymax = float(np.nanmin(speeds)), float(np.nanmax(speeds))
    pad = 0.06 * (ymax - ymin if ymax > ymin else 1.0)
    ax.set_ylim(min(ymin, 0.0) - pad, max(ymax, 0.0) + 2.5 * pad)
    inside = lambda x: x is not None and T[0] <= x <= T[-1]  # noqa: E731
    if inside(period):
        ax.axvline(period, color="k", ls="--", lw=1.1, label=f"chosen period T = {_fmt_period(period)}")
    if inside(threshold):
        ax.axvline(
            threshold, color="tab:purple", ls=":", lw=1.8, label=f"Theorem 3 estimate $T_0$ = {_fmt_period(threshold)}"
        )
        ax.annotate(
            f"$T_0$ = {_fmt_period(threshold)}",
            (threshold, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -3),
            textcoords="offset points",
            ha="left",
            va="top",
            fontsize=8,
            color="tab:purple",
        )
    _mark_switches(ax, [s for s in switches if inside(s.period)], sweep, T, speeds, colors, log_x)
    ax.set_xlabel("switching period T")
    ax.set_ylabel("synchronization speed b = ln ρ(R) / T")
    ax.grid(True, which="major", alpha=0.3)
    if title:
        ax.set_title(title)
    if legend:  # one legend for every panel of the figure, below them
        entries: dict[str, object] = {}
        for each in fig.axes:
            for handle, label in zip(*each.get_legend_handles_labels(), strict=True):
                entries.setdefault(label, handle)
        fig.legend(
            list(entries.values()),
            list(entries),
            loc="outside lower center",
            ncols=min(4, len(entries)),
            fontsize=8,
            frameon=False,
        )
    return fig


def plot_error_norms(
    trajectories: Iterable,
    speeds: Sequence[float] | None = None,
    ncols: int = 2,
    log_y: bool = True,
    title: str | None = None,
    panel_size: tuple[float, float] = (4.4, 3.0),
):
    r"""Per-agent error norms :math:`\|e_i(t)\|` against time, one panel per trajectory (the paper's Fig. 3).

    Parameters
    ----------
    trajectories : iterable of ErrorTrajectory
        From :func:`pin_env.core.simulate.simulate_errors`, e.g. one per pinned node.
    speeds : sequence of float, optional
        b of each trajectory's pinning, shown in the panel titles.
    ncols : int
        Panels per row (2 gives the paper's 2 x 2 for four nodes).
    log_y : bool
        Log error axis (default; the norms span decades).
    title : str, optional
    panel_size : (float, float)
        Inches per panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    trajs = list(trajectories)
    if not trajs:
        raise ValidationError("trajectories", "an empty list", "at least one ErrorTrajectory")
    if speeds is not None and len(speeds) != len(trajs):
        raise ValidationError("speeds", f"{len(speeds)} values", f"{len(trajs)}, one per trajectory")
    ncols = max(1, min(int(ncols), len(trajs)))
    nrows = math.ceil(len(trajs) / ncols)
    fig = new_figure((panel_size[0] * ncols, panel_size[1] * nrows + 0.5))
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    handles = None
    for k, traj in enumerate(trajs):
        ax = axes[k // ncols][k % ncols]
        norms = traj.node_norms
        for i in range(norms.shape[1]):
            ax.plot(traj.times, norms[:, i], lw=1.3, label=f"agent {i}: $\\|e_{{{i}}}(t)\\|$")
        ax.plot(traj.times, traj.total_norm, color="k", lw=1.0, ls="--", label="all: $\\|e(t)\\|$")
        if log_y:
            ax.set_yscale("log")
        pinned = ", ".join(f"{n} (paper {n + 1})" for n in traj.pinning.nodes) or "none"
        head = f"pinned node {pinned}"
        if speeds is not None:
            head += f": b = {speeds[k]:+.4f}"
        ax.set_title(head, fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
        ax.set_xlim(traj.times[0], traj.times[-1])
        if k // ncols == nrows - 1 or k + ncols >= len(trajs):
            ax.set_xlabel("time t")
        if k % ncols == 0:
            ax.set_ylabel("error norm $\\|e_i(t)\\|$")
        handles = ax.get_legend_handles_labels()
    for k in range(len(trajs), nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    per_row = len(handles[0]) if ncols > 1 else min(len(handles[0]), 3)
    fig.legend(*handles, loc="outside lower center", ncols=per_row, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig, path: str | os.PathLike, formats: Sequence[str] | None = None, dpi: int = 150) -> list[Path]:
    """Write ``fig`` to ``path``; with ``formats`` (e.g. ``("png", "svg")``) write one file per format.

    The format of a single file comes from its suffix (``.png`` or ``.svg``; ``.pdf`` also works).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        The file path.
    formats : sequence of str, optional
        File formats (default: the suffix of ``path``).
    dpi : int
        Resolution of raster formats.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    path = Path(path)
    if formats is None:
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in ("png", "svg", "pdf"):
            raise ValidationError("plot file", repr(str(path)), "a file name ending in .png, .svg or .pdf")
        targets = [path]
    else:
        targets = [path.with_suffix(f".{fmt.lower().lstrip('.')}") for fmt in formats]
    written = []
    for target in targets:
        # no creation date in SVGs, so regenerated figures only differ when their content does
        fig.savefig(target, dpi=dpi, metadata={"Date": None} if target.suffix == ".svg" else None)
        written.append(target)
    return written
