"""The evaluation report: Markdown, CSVs and figures of :mod:`pin_env.evaluation` results.

:func:`write_report` writes, under an output folder ``DIR``:

* ``DIR/results.md``: how every set was drawn (spec, seed), one table per set, a summary across sets;
* ``DIR/results/summary.csv`` (one row per set and agent) and ``DIR/results/<set>.csv``
  (one row per scenario and agent, :data:`pin_env.evaluation.harness.RECORD_COLUMNS`);
* ``DIR/figures/results_regret.png`` (normalized regret per agent, box plots),
  ``DIR/figures/results_period.png`` (top-1 and regret against T for the generated sets, binned) and
  ``DIR/figures/results_<set>.png`` for every period sweep (agreement and regret against T, with
  the exact switch periods of :func:`pin_env.core.threshold.switch_periods` marked).

matplotlib is imported only for the figures (Agg canvas, no pyplot).
"""

from __future__ import annotations

import csv
import json
import math
import platform
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pin_env.core.threshold import switch_periods
from pin_env.plots import new_figure

from .harness import RECORD_COLUMNS, SUMMARY_COLUMNS, Evaluation
from .sets import plot_results

__all__ = ["plot_period_bins", "plot_period_sweep", "plot_regret", "write_report"]

#: Fixed colours and line styles, so an agent looks the same in every figure.
STYLES = {
    "oracle": ("black", "-", "o"),
    "oracle_continuous": ("0.55", "--", "s"),
    "average_system": ("tab:blue", "-", "^"),
    "grounded_laplacian": ("tab:orange", "-", "v"),
    "left_eigenvector": ("tab:green", "-", "D"),
    "out_degree": ("tab:red", "-", "<"),
    "betweenness": ("tab:purple", "-", ">"),
    "closeness": ("tab:brown", "-", "p"),
    "eigenvector": ("tab:pink", "-", "h"),
    "pagerank": ("tab:olive", "-", "*"),
    "random": ("tab:gray", ":", "x"),
}
_EXTRA = ("tab:cyan", "navy", "darkgoldenrod", "crimson", "teal", "indigo")
#: linthresh of the symlog axes for normalized regret.
SYMLOG_LINTHRESH = 1e-3


def _style(agent: str, order: Sequence[str]) -> tuple[str, str, str]:
    if agent in STYLES:
        return STYLES[agent]
    extra = [a for a in order if a not in STYLES]
    return _EXTRA[extra.index(agent) % len(_EXTRA)], "-", "P"


def _symlog(axis_setter) -> None:
    axis_setter("symlog", linthresh=SYMLOG_LINTHRESH, linscale=0.5)


def _symlog_floor(set_lim, data) -> None:
    """Start a symlog axis just below 0 unless some value is negative (no empty negative decades)."""
    low = min(float(np.nanmin(np.concatenate([np.ravel(d) for d in data]))), 0.0)
    set_lim(low * 2.0 - 0.3 * SYMLOG_LINTHRESH, None)


def _short_title(result: Evaluation) -> str:
    return result.suite.short if result.suite is not None else result.name


def _plain_log_ticks(axis) -> None:
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    axis.set_minor_formatter(NullFormatter())


# --- figures ------------------------------------------------------------------------------------
def plot_regret(results: Sequence[Evaluation], path: str | Path) -> Path:
    """Draw box plots of the normalized regret (b − b*)/|b*| of every agent, one panel per set.

    Parameters
    ----------
    results : sequence of Evaluation
        One evaluation per set.
    path : str or pathlib.Path
        The PNG to write.

    Returns
    -------
    pathlib.Path
    """
    results = [r for r in results if r.agents]
    n = len(results)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    agents = results[0].agents
    fig = new_figure((4.6 * cols, 0.34 * len(agents) * rows + 1.2 * rows + 0.4))
    axes = fig.subplots(rows, cols, squeeze=False)
    for k, result in enumerate(results):
        ax = axes[k // cols][k % cols]
        names = [a for a in agents if a in result.agents]
        data = [result.column(a, "normalized_regret") for a in names]
        pos = np.arange(len(names))[::-1]
        import inspect

        horizontal = (
            {"orientation": "horizontal"}
            if "orientation" in inspect.signature(ax.boxplot).parameters
            else {"vert": False}
        )  # matplotlib < 3.10 has only vert
        box = ax.boxplot(
            data,
            positions=pos,
            widths=0.6,
            patch_artist=True,
            showfliers=True,
            **horizontal,
            flierprops={"marker": ".", "markersize": 3, "alpha": 0.5},
            medianprops={"color": "black"},
        )
        for patch, a in zip(box["boxes"], names):
            patch.set_facecolor(_style(a, agents)[0])
            patch.set_alpha(0.55)
        means = [float(np.mean(d)) for d in data]
        ax.plot(means, pos, "D", color="white", markeredgecolor="black", markersize=4, label="mean")
        _symlog(ax.set_xscale)
        _symlog_floor(ax.set_xlim, data)
        ax.axvline(0.0, color="0.6", lw=0.8)
        ax.set_yticks(pos, names, fontsize=8)
        ax.tick_params(axis="y", labelleft=k % cols == 0)
        ax.set_ylim(-0.6, len(names) - 0.4)
        ax.set_title(f"{_short_title(result)} ({len(result.of(names[0]))} scenarios)", fontsize=9)
        ax.set_xlabel("normalized regret (b − b*)/|b*|  (symlog)", fontsize=8)
        ax.tick_params(axis="x", labelsize=7.5)
        ax.grid(axis="x", alpha=0.3)
        if k == 0:
            ax.legend(loc="lower right", fontsize=7)
    for k in range(n, rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    fig.suptitle(
        "Regret of each agent's choice against the exact oracle (0 = the oracle's speed; "
        "box: quartiles, whiskers: 1.5 IQR, ◆ mean)",
        fontsize=10,
    )
    return _save(fig, path)


def _bins(lo: float, hi: float, count: int = 8) -> np.ndarray:
    return np.geomspace(lo, hi, count + 1)


def plot_period_bins(results: Sequence[Evaluation], path: str | Path, bins: int = 8) -> Path:
    """Draw top-1 agreement and mean normalized regret against T (log bins), one column per generated set.

    Parameters
    ----------
    results : sequence of Evaluation
        Evaluations of generated sets.
    path : str or pathlib.Path
        The PNG to write.
    bins : int
        Log-spaced period bins.

    Returns
    -------
    pathlib.Path
    """
    results = [r for r in results if r.agents]
    n = len(results)
    agents = results[0].agents
    fig = new_figure((4.4 * n + 1.9, 6.4))
    axes = fig.subplots(2, n, squeeze=False, sharex="col")
    for k, result in enumerate(results):
        periods = result.column(result.agents[0], "period")
        lo, hi = (
            result.suite.description["spec"]["period"]["log_uniform"]
            if result.suite and "log_uniform" in result.suite.description.get("spec", {}).get("period", {})
            else (periods.min(), periods.max())
        )
        edges = _bins(lo, hi, bins)
        centres = np.sqrt(edges[:-1] * edges[1:])
        which = np.clip(np.searchsorted(edges, periods, side="right") - 1, 0, bins - 1)
        counts = np.bincount(which, minlength=bins)
        for a in result.agents:
            color, ls, marker = _style(a, agents)
            agree = result.column(a, "agrees").astype(float)
            nreg = result.column(a, "normalized_regret")
            with np.errstate(invalid="ignore"):
                top1 = np.bincount(which, agree, bins) / counts
                mreg = np.bincount(which, nreg, bins) / counts
            kw = {"color": color, "ls": ls, "marker": marker, "markersize": 4, "lw": 1.3, "label": a}
            axes[0][k].plot(centres, top1, **kw)
            axes[1][k].plot(centres, mreg, **kw)
        axes[0][k].set_title(_short_title(result), fontsize=9.5)
        axes[0][k].set_ylim(-0.03, 1.03)
        axes[0][k].set_ylabel("top-1 agreement with the oracle" if k == 0 else "")
        _symlog(axes[1][k].set_yscale)
        _symlog_floor(axes[1][k].set_ylim, [result.column(a, "normalized_regret") for a in result.agents])
        axes[1][k].set_ylabel("mean (b − b*)/|b*|  (symlog)" if k == 0 else "")
        axes[1][k].set_xlabel(f"period T ({bins} log bins, ~{int(np.median(counts))} scenarios each)")
        for ax in axes[:, k]:
            ax.set_xscale("log")
            _plain_log_ticks(ax.xaxis)
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize=8)
    fig.suptitle("Agreement with the exact oracle and regret against the switching period", fontsize=10)
    return _save(fig, path)


def plot_period_sweep(result: Evaluation, path: str | Path) -> Path:
    """Draw a fixed scenario across T: which agents agree with the oracle (top), their normalized regret (bottom).

    The exact switch periods of the best pinning are marked.

    Parameters
    ----------
    result : Evaluation
        The evaluation of a period sweep.
    path : str or pathlib.Path
        The PNG to write.

    Returns
    -------
    pathlib.Path
    """
    suite = result.suite
    agents = result.agents
    T = result.column(agents[0], "period")
    lo, hi = float(T.min()), float(T.max())
    switches = switch_periods(suite.base.system, suite.base.gains, t_min=lo, t_max=hi).switches if suite else ()
    fig = new_figure((9.5, 0.26 * len(agents) + 5.4))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[0.3 * len(agents) + 0.6, 3.2])
    edges = np.concatenate([[T[0] ** 1.5 / T[1] ** 0.5], np.sqrt(T[:-1] * T[1:]), [T[-1] ** 1.5 / T[-2] ** 0.5]])
    grid = np.array([result.column(a, "agrees").astype(float) for a in agents])
    from matplotlib.colors import ListedColormap

    top.pcolormesh(
        edges,
        np.arange(len(agents) + 1),
        grid[::-1],
        cmap=ListedColormap(["#f2c4c4", "#3a8f3a"]),
        vmin=0,
        vmax=1,
        shading="flat",
    )
    top.set_yticks(np.arange(len(agents)) + 0.5, agents[::-1], fontsize=8)
    top.set_title("green: the agent's choice is as fast as the oracle's (top-1), red: slower", fontsize=9)
    seen: dict[bytes, str] = {}
    for a in agents:
        color, ls, marker = _style(a, agents)
        y = result.column(a, "normalized_regret")
        if a == "random":  # a new node at every T: markers only, or its line hides the others
            bottom.plot(T, y, ls="none", marker=marker, color=color, markersize=3, alpha=0.6, label=a)
            continue
        twin = seen.setdefault(result.column(a, "nodes").astype(str).tobytes(), a)
        label = a if twin == a else f"{a} (= {twin})"
        bottom.plot(
            T, y, color=color, ls=ls, lw=1.4, label=label, marker=marker, markevery=max(1, len(T) // 12), markersize=4
        )
    _symlog(bottom.set_yscale)
    _symlog_floor(bottom.set_ylim, [result.column(a, "normalized_regret") for a in agents])
    bottom.set_ylabel("normalized regret (b − b*)/|b*|  (symlog)")
    bottom.set_xlabel("switching period T")
    bottom.set_xscale("log")
    _plain_log_ticks(bottom.xaxis)
    bottom.grid(alpha=0.3)
    for k, s in enumerate(switches):
        for ax in (top, bottom):
            ax.axvline(s.period, color="black", ls="--", lw=0.9)
        bottom.annotate(
            f"{s.period:.4g}: {s.before.nodes[0]} → {s.after.nodes[0]}",
            (s.period, 0.99 - 0.07 * (k % 3)),
            xycoords=("data", "axes fraction"),
            xytext=(3, 0),
            textcoords="offset points",
            va="top",
            fontsize=7.5,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    name = suite.title if suite else result.name
    marks = (
        "dashed: the exact periods where the best node switches (T: old → new)"
        if switches
        else "the best pinning does not switch in this range"
    )
    fig.suptitle(f"{name}\n{len(T)} periods; {marks}", fontsize=10)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


# --- tables and files ---------------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict], columns: Sequence[str]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
    return path


def _matrix(results: Sequence[Evaluation], key: str, fmt: str) -> str:
    agents: list[str] = []
    for r in results:
        agents += [a for a in r.agents if a not in agents]
    heads = [r.name for r in results]
    lines = ["| agent | " + " | ".join(heads) + " |", "|:---|" + "---:|" * len(heads)]
    tables = [{s["agent"]: s for s in r.summary()} for r in results]
    for a in agents:
        cells = [format(t[a][key], fmt) if a in t else "–" for t in tables]
        lines.append(f"| `{a}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _versions() -> str:
    from importlib import metadata

    out = [f"Python {platform.python_version()}"]
    for name in ("numpy", "scipy", "networkx", "stable-baselines3", "torch"):
        try:
            out.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            pass
    return ", ".join(out)


def _best_rows(result: Evaluation) -> str:
    rows = [s for s in result.summary() if not s["agent"].startswith("oracle")]
    if not rows:
        return ""
    best = min(rows, key=lambda s: (s["mean_normalized_regret"], -s["top1"]))
    top = max(rows, key=lambda s: (s["top1"], -s["mean_normalized_regret"]))
    text = (
        f"Lowest mean normalized regret apart from the oracles: `{best['agent']}` "
        f"({best['mean_normalized_regret']:.4f}, top-1 {best['top1']:.3f})."
    )
    if top["agent"] != best["agent"]:
        text += f" Highest top-1: `{top['agent']}` ({top['top1']:.3f})."
    return text


def _suite_section(result: Evaluation, csv_name: str, figure: str | None) -> str:
    suite = result.suite
    d = suite.description if suite else {}
    lines = [f"### {suite.title if suite else result.name}", ""]
    if d.get("kind") == "generated":
        lines += [
            f"`{result.name}`: {d['count']} scenarios, seed {d['seed']}; {d['draw']}. Generator spec "
            "(`pin_env.scenarios.generate_scenario`; omitted keys take their defaults: A = the paper's A1, "
            "Λ = I, r = 1, equal dwell, independent topologies, redrawn until the averaged graph has a "
            "directed spanning tree):",
            "",
            "```json",
            json.dumps(d["spec"]),
            "```",
            "",
        ]
    elif d.get("kind") == "period_sweep":
        lines += [
            f"`{result.name}`: the packaged scenario `{d['scenario']}` at {d['count']} periods; "
            f"{d['draw']} (seed {d['seed']}). Gain grid {d['gains']}.",
            "",
        ]
    lines += [result.table(), ""]
    oracle_rows = result.of(result.agents[0]) if result.agents else []
    if oracle_rows and suite is not None:
        top = max(suite.scenarios[0].gains)
        at_top = sum(abs(r["oracle_gain"] - top) <= 1e-12 * top for r in oracle_rows)
        lines.append(
            f"The oracle's best gain is the grid's largest (w = {top:g}) in {at_top} of {len(oracle_rows)} scenarios."
        )
    lines.append(
        f"{_best_rows(result)} Per-scenario records: [`results/{csv_name}`](results/{csv_name}). "
        f"Wall time {result.wall_seconds:.1f} s."
    )
    if figure:
        lines += ["", f"![{result.name}](figures/{figure})"]
    return "\n".join(lines) + "\n"


INTRO = """\
# Results: every way of choosing a driver node against the exact oracle

The question users come for: how far is each way of choosing the node to pin from the exact answer?
For every scenario of a held-out set, each agent chooses a pinning (a node and a gain of the scenario's grid)
from `select(system, period, gains)`; the exact oracle ranks all N·G single-node candidates by their
synchronization speed b = ln ρ(R)/T (`pin_env.core.ranking.rank_pinnings`, computed once per scenario and shared
by all agents). Smaller b is faster; b* is the oracle's.

| column | meaning |
|:---|:---|
| top-1 | fraction of scenarios where the choice is as fast as the oracle's: b ≤ b* + 1e-9·max(1, \\|b*\\|) |
| mean / median b − b* | regret in units of b (1/time); ≥ 0 on the grid |
| mean (b − b*)/\\|b*\\| | normalized regret (\\|b*\\| floored at 1e-12); large where b* is near 0 |
| mean rank | 1 + the number of the N·G candidates with a smaller b (1 = as good as the best) |
| synchronizes | fraction of scenarios where the chosen pinning synchronizes (b < 0) |
| ms / decision | mean wall time of one `select` call (one process, one BLAS thread; not reproducible exactly) |

Agents (`agents/`): `oracle` (exact enumeration of the grid), `average_system` (the paper's choice for fast
switching, argmin of the average system's b̄), and the graph heuristics on the averaged graph, which pin with the
largest gain of the grid: `grounded_laplacian` (large-gain rule), `left_eigenvector` (small-gain rule),
`out_degree`, `betweenness`, `closeness`, `eigenvector`, `pagerank`, and `random` (re-seeded per scenario).
Trained SB3 policies join as rows with `--policy NAME=PATH[:ALGO]` (see `agents/policy.py`). The continuous-gain
oracle (`--agents ...,oracle_continuous`: exact node, gain optimised in [min, max] of the grid) is not in these
tables: on every set below the best gain of the grid is its largest (counts under each table), and on 40-scenario
checks of the directed Erdős–Rényi set and the paper's example it never beat the grid oracle, at 20–50 times the
cost.
"""


PAIR_COLUMNS = (
    ("top1", "top-1", ".3f"),
    ("normalized_regret", "mean (b − b*)/\\|b*\\|", ".4f"),
    ("median_normalized_regret", "median (b − b*)/\\|b*\\|", ".4f"),
    ("seconds_per_scenario", "ms / decision", "ms"),
)


def pairs_table(pairs: dict) -> str:
    """Format the Markdown table of a k = 2 evaluation, best top-1 first.

    Parameters
    ----------
    pairs : dict
        The result of :func:`pin_env.evaluation.sets.evaluate_pairs`.

    Returns
    -------
    str
    """
    rows = pairs["results"]
    order = sorted(rows, key=lambda n: (n != "oracle", -rows[n]["top1"], rows[n]["normalized_regret"]))
    lines = ["| agent | " + " | ".join(h for _, h, _ in PAIR_COLUMNS) + " |", "|:---|" + "---:|" * len(PAIR_COLUMNS)]
    for name in order:
        cells = []
        for key, _, fmt in PAIR_COLUMNS:
            v = rows[name][key]
            cells.append(f"{1000 * v:.3g}" if fmt == "ms" else format(v, fmt))
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _pairs_section(pairs: dict, figure: str | None) -> str:
    import json

    lines = [
        f"## {pairs['title']}",
        "",
        f"{pairs['count']} scenarios, scenario i = generate_scenario(spec, numpy.random.default_rng("
        f"[{pairs['seed']}, i])); both pins at w = {pairs['gain']:g}. The exact best pair "
        "(`pin_env.core.ranking.best_pinning_set`, all C(10, 2) = 45 pairs) is the oracle; "
        "`average_system_set` is the pair with the best average-system speed b̄ (all 45 pairs); each graph "
        "heuristic pins its two top-scored nodes; the policies are "
        + ", ".join(f"`{t.split('=', 1)[0]}` (`{t.split('=', 1)[1]}`)" for t in pairs["policies"])
        + " (a `PinningBudget-v0` policy picks greedily, one node per step; the two controllers of a "
        "`multi_pinning-v0` policy play its rounds and may both pin one node, whose gains then add). "
        "Top-1: b ≤ b* + 1e-9·max(1, |b*|). Generator spec:",
        "",
        "```json",
        json.dumps(pairs["spec"]),
        "```",
        "",
        pairs_table(pairs),
        "",
        f"Wall time {pairs['wall_seconds']:.1f} s. All numbers: [`results/pairs-k2.csv`](results/pairs-k2.csv).",
    ]
    if figure:
        lines += ["", f"![k = 2](figures/{figure})"]
    return "\n".join(lines) + "\n"


def _write_csvs(results: Sequence[Evaluation], out: Path) -> tuple[list[Path], dict[str, str]]:
    """Write ``results/summary.csv`` and one records CSV per set; (paths written, set name → CSV name)."""
    summary_rows = [{"suite": r.name, **s} for r in results for s in r.summary()]
    summary_cols = ["suite"] + [k for k, _ in SUMMARY_COLUMNS] + ["num_candidates"]
    written = [_write_csv(out / "results" / "summary.csv", summary_rows, summary_cols)]
    csv_names = {}
    for r in results:
        csv_names[r.name] = f"{r.name}.csv"
        rows = [{"suite": r.name, **rec} for rec in r.records]
        written.append(_write_csv(out / "results" / csv_names[r.name], rows, ("suite",) + RECORD_COLUMNS))
    return written, csv_names


def _write_figures(
    results: Sequence[Evaluation], generated: Sequence[Evaluation], out: Path, figures: dict[str, str]
) -> list[Path]:
    """Draw the regret, period-bin and period-sweep figures; ``figures`` gets set name → sweep figure name."""
    written = [plot_regret(results, out / "figures" / "results_regret.png")]
    if generated:
        written.append(plot_period_bins(generated, out / "figures" / "results_period.png"))
    for r in results:
        if r.agents and r.suite and r.suite.base is not None:
            figures[r.name] = f"results_{r.name}.png"
            written.append(plot_period_sweep(r, out / "figures" / figures[r.name]))
    return written


def _write_pairs(pairs: dict, out: Path, plots: bool, written: list[Path]) -> str | None:
    """Write the k = 2 section's CSV (and figure); returns the figure's name (None without plots)."""
    rows = [{"agent": name, **r} for name, r in pairs["results"].items()]
    columns = ("agent", "top1", "normalized_regret", "median_normalized_regret", "seconds_per_scenario", "scenarios")
    written.append(_write_csv(out / "results" / "pairs-k2.csv", rows, columns))
    if not plots:
        return None
    figure = "results_pairs_k2.png"
    path = out / "figures" / figure
    highlight = tuple(t.split("=", 1)[0] for t in pairs["policies"])
    plot_results(pairs["results"], path, pairs["title"], highlight=highlight)
    written.append(path)
    return figure


def write_report(
    results: Sequence[Evaluation],
    out: str | Path,
    *,
    plots: bool = True,
    wall_seconds: float = 0.0,
    workers: int = 1,
    command: str = "python -m training.evaluate",
    pairs: dict | None = None,
) -> list[Path]:
    """Write ``results.md``, the CSVs and (``plots``) the figures under ``out``.

    Parameters
    ----------
    results : sequence of Evaluation
        One evaluation per scenario set.
    out : str or pathlib.Path
        The output folder (``results.md``, ``results/*.csv``, ``figures/results_*.png``).
    plots : bool
        Draw the figures (matplotlib: the plot extra).
    wall_seconds : float
        The wall time reported.
    workers : int
        The worker processes reported.
    command : str
        The command that regenerates the report.
    pairs : dict, optional
        A k = 2 section (:func:`pin_env.evaluation.sets.evaluate_pairs`): its table, CSV and figure.

    Returns
    -------
    list of pathlib.Path
        The files written, ``results.md`` first.
    """
    out = Path(out)
    written, csv_names = _write_csvs(results, out)
    generated = [r for r in results if r.agents and r.suite and r.suite.description.get("kind") == "generated"]
    figures: dict[str, str] = {}
    if plots and any(r.agents for r in results):
        written += _write_figures(results, generated, out, figures)
    lines = [
        INTRO,
        "Regenerate this file, its CSVs and figures with",
        "",
        "```sh",
        command,
        "```",
        "",
        f"({len(results)} sets, {sum(len(r.suite) if r.suite else 0 for r in results)} scenarios, "
        f"{wall_seconds:.0f} s wall time with {workers} worker process(es) on {platform.machine()} "
        f"({_versions()}).)",
        "",
    ]
    if len(results) > 1:
        lines += [
            "## Summary across the sets",
            "",
            "Top-1 agreement with the oracle:",
            "",
            _matrix(results, "top1", ".3f"),
            "",
            "Mean normalized regret (b − b*)/|b*|:",
            "",
            _matrix(results, "mean_normalized_regret", ".4f"),
            "",
            "All numbers: [`results/summary.csv`](results/summary.csv).",
            "",
        ]
    if plots and "results_regret.png" in {p.name for p in written}:
        lines += ["![normalized regret per agent](figures/results_regret.png)", ""]
    if plots and generated:
        lines += ["![top-1 and regret against the period](figures/results_period.png)", ""]
    lines += ["## The sets", ""]
    for r in results:
        lines.append(_suite_section(r, csv_names[r.name], figures.get(r.name)))
    if pairs is not None:
        figure = _write_pairs(pairs, out, plots, written)
        lines.append(_pairs_section(pairs, figure))
    report = out / "results.md"
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text("\n".join(lines), encoding="utf-8")
    written.insert(0, report)
    return written
