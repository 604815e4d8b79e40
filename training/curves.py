"""Learning curves: the oracle evaluations a training run logs to ``eval.csv``, as one figure.

    python -m training.curves training/models/ppo-scorer-n10 training/models/ppo-marl-k2 --out curves.png

Each run folder (or ``eval.csv`` path) gives one line in each panel: top-1 agreement with the oracle and mean
normalized regret (b − b*)/|b*| on the held-out seeds, against environment steps (for the multi-controller env,
SB3's steps count one per controller slot). A ``training.pretrain`` / ``training.finetune`` eval.csv (a
``phase`` column) is drawn against training samples: labelled scenarios seen in pretraining (solid), then PPO's
environment steps (dashed). Optional horizontal reference lines (``--reference NAME=TOP1``)
mark e.g. the best heuristic's top-1 on comparable scenarios.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def read_eval_csv(path: str | Path) -> dict[str, list[float]]:
    """Read the columns ``timesteps``, ``top1`` and ``normalized_regret`` of an ``eval.csv`` (or its run folder)."""
    path = Path(path)
    if path.is_dir():
        path = path / "eval.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no eval.csv at {path}")
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if rows and {"phase", "samples", "top1", "normalized_regret"} <= set(rows[0]):  # training.pretrain / finetune
        return {
            "timesteps": [float(r["samples"]) for r in rows],
            "top1": [float(r["top1"]) for r in rows],
            "normalized_regret": [float(r["normalized_regret"]) for r in rows],
            "phase": [r["phase"] for r in rows],
        }
    if not rows or not {"timesteps", "top1", "normalized_regret"} <= set(rows[0]):
        raise ValueError(f"{path}: expected the columns timesteps, top1, normalized_regret (training.train's eval.csv)")
    return {key: [float(r[key]) for r in rows] for key in ("timesteps", "top1", "normalized_regret")}


def plot_curves(
    runs: dict[str, dict[str, list[float]]],
    path: str | Path,
    references: dict[str, float] | None = None,
    title: str = "",
) -> Path:
    """Top-1 and normalized regret against steps, one line per run; returns the written path."""
    from matplotlib.ticker import EngFormatter

    from pin_env.plots import new_figure, save_figure

    fig = new_figure(figsize=(10, 3.6))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    for name, data in runs.items():
        phases = data.get("phase", ["rl"] * len(data["top1"]))
        color = None
        for phase in dict.fromkeys(phases):  # pretraining solid, PPO dashed after it (one colour per run)
            idx = [i for i, ph in enumerate(phases) if ph == phase]
            if phase == "ppo" and idx and idx[0] > 0:
                idx = [idx[0] - 1, *idx]
            label = name if phase in ("rl", "pretrain") else f"{name}: PPO"
            style = {"ls": "--" if phase == "ppo" else "-", "marker": "o", "ms": 3, "label": label}
            if color is not None:
                style["color"] = color
            (line,) = ax1.plot([data["timesteps"][i] for i in idx], [data["top1"][i] for i in idx], **style)
            color = line.get_color()
            ax2.plot(
                [data["timesteps"][i] for i in idx],
                [data["normalized_regret"][i] for i in idx],
                **(style | {"color": color}),
            )
    refs = sorted((references or {}).items(), key=lambda item: -item[1])
    for i, (name, value) in enumerate(refs):  # the highest label above its line, the others below theirs
        ax1.axhline(value, ls="--", lw=1, color="gray")
        ax1.annotate(
            name,
            (0.99, value),
            xycoords=("axes fraction", "data"),
            fontsize=8,
            color="gray",
            ha="right",
            va="bottom" if i == 0 else "top",
        )
    ax1.set_xlabel("training samples (labelled scenarios, then environment steps)")
    ax1.set_ylabel("top-1 agreement with the oracle")
    ax1.set_ylim(0, 1)
    ax2.set_xlabel("training samples")
    ax2.set_ylabel("mean normalized regret (b − b*)/|b*|")
    ax2.set_ylim(bottom=0)
    for ax in (ax1, ax2):  # 1.5M, not an offset "1e6" over the axis label
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax1.legend(fontsize=8, loc="lower right")
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)[0]


def _reference(text: str) -> tuple[str, float]:
    name, _, value = text.rpartition("=")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--reference: expected NAME=TOP1 (a number), got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.curves``; return the exit status."""
    p = argparse.ArgumentParser(prog="python -m training.curves", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders (or eval.csv files); NAME=PATH names the line")
    p.add_argument("--out", required=True, help="the PNG to write")
    p.add_argument(
        "--reference",
        action="append",
        type=_reference,
        default=[],
        metavar="NAME=TOP1",
        help="a horizontal reference line in the top-1 panel (repeatable)",
    )
    p.add_argument("--title", default="")
    args = p.parse_args(argv)
    runs = {}
    for text in args.runs:
        name, _, path = text.rpartition("=") if "=" in text else ("", "", text)
        try:
            runs[name or Path(path).name] = read_eval_csv(path)
        except (OSError, ValueError) as exc:
            p.error(str(exc))
    written = plot_curves(runs, args.out, dict(args.reference), args.title)
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
