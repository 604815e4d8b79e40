"""Rendering of a prepared scenario and its pins: a text table (``"ansi"``) or an image (``"rgb_array"``).

Shared by the Gymnasium environments and the PettingZoo one; matplotlib and networkx are imported on the
first image (they are needed only for ``render_mode="rgb_array"``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pin_env.envs.pool import PreparedScenario
from pin_env.errors import PinEnvError

__all__ = ["RENDER_MODES", "Pins", "render_ansi", "render_frame", "render_rgb"]

#: The render modes of every pinning environment.
RENDER_MODES = ("ansi", "rgb_array")


@dataclass
class Pins:
    """What is pinned after a step, for rendering.

    Parameters
    ----------
    nodes : list of int
        The pinned nodes.
    gains : list of float
        Their gains.
    speed : float
        b of the pinning.
    """

    nodes: list[int] = field(default_factory=list)
    gains: list[float] = field(default_factory=list)
    speed: float = 0.0

    @property
    def synchronizes(self) -> bool:
        """B < 0."""
        return self.speed < 0


def render_ansi(title: str, entry: PreparedScenario, pins: Pins | None, lines: list[str]) -> str:
    """Return a text table of a scenario: per node its degrees per topology and its pins.

    Parameters
    ----------
    title : str
        The first words of the header (the environment's class and scenario names).
    entry : PreparedScenario
        The scenario.
    pins : Pins or None
        What is pinned (None before the first step).
    lines : list of str
        The environment's own lines, after the table.

    Returns
    -------
    str
        The table, one line per row, ending with a newline.
    """
    s = entry.system
    nodes, gains = (pins.nodes, pins.gains) if pins is not None else ([], [])
    head = (
        f"{title}  N={entry.num_nodes} p={s.num_topologies} "
        f"n={s.state_dim} T={entry.period:.4g} r={s.r:.4g}  b(unpinned)={entry.unpinned_speed:+.5f}"
    )
    adj = s.adjacency
    rows = [head, "node  in-degree per topology   out-degree per topology   pinned"]
    for i in range(entry.num_nodes):
        ins = " ".join(f"{x:4.3g}" for x in adj[:, i, :].sum(axis=1))
        outs = " ".join(f"{x:4.3g}" for x in adj[:, :, i].sum(axis=1))
        pin = ", ".join(f"w={g:.4g}" for n_, g in zip(nodes, gains, strict=True) if n_ == i)
        rows.append(f"{i:4d}  {ins:<24s}  {outs:<24s}  {pin}")
    rows += lines
    if pins is not None:
        rows.append(f"b = {pins.speed:+.6f}  synchronizes: {pins.synchronizes}")
    return "\n".join(rows) + "\n"


def render_rgb(entry: PreparedScenario, pins: Pins | None) -> np.ndarray:
    """Return an image of the p topologies (information flows j → i), pinned nodes in red.

    Parameters
    ----------
    entry : PreparedScenario
        The scenario.
    pins : Pins or None
        What is pinned (None before the first step).

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        The image.
    """
    import networkx as nx  # optional: only rgb_array rendering needs it
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    s = entry.system
    p, N = s.num_topologies, entry.num_nodes
    nodes = pins.nodes if pins is not None else []
    fig = Figure(figsize=(2.6 * p, 3.1), dpi=80)
    FigureCanvasAgg(fig)
    pos = nx.circular_layout(range(N))
    colors = ["tab:red" if i in nodes else "tab:blue" for i in range(N)]
    for k in range(p):
        ax = fig.add_subplot(1, p, k + 1)
        g = nx.DiGraph()
        g.add_nodes_from(range(N))
        g.add_edges_from((j, i) for i, j in zip(*np.nonzero(s.adjacency[k]), strict=True))  # information j -> i
        nx.draw_networkx(
            g, pos=pos, ax=ax, node_color=colors, node_size=180, font_size=7, font_color="white", arrowsize=8, width=0.8
        )
        ax.set_title(f"topology {k} (f={s.dwell[k]:.2f})", fontsize=8)
        ax.set_axis_off()
    if pins is not None:
        title = f"T = {entry.period:.3g}   pinned {nodes}   b = {pins.speed:+.4f}"
    else:
        title = f"T = {entry.period:.3g}   nothing pinned   b = {entry.unpinned_speed:+.4f}"
    fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.8, wspace=0.1)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def render_frame(
    render_mode: str | None,
    title: str,
    entry: PreparedScenario | None,
    pins: Pins | None,
    lines: Callable[[], list[str]],
) -> str | np.ndarray | None:
    """Render an environment's current episode in its render mode (its ``render()``).

    Parameters
    ----------
    render_mode : {None, "ansi", "rgb_array"}
        The environment's render mode.
    title : str
        The text table's header (:func:`render_ansi`).
    entry : PreparedScenario or None
        The episode's scenario (None before the first reset: an error).
    pins : Pins or None
        What is pinned.
    lines : callable
        ``lines()``: the environment's own text lines (called for ``"ansi"`` only).

    Returns
    -------
    str or ndarray or None
        The text, the image, or None without a render mode.
    """
    if render_mode is None:
        return None
    if entry is None:
        raise PinEnvError("render() called before reset()")
    if render_mode == "ansi":
        return render_ansi(title, entry, pins, lines())
    return render_rgb(entry, pins)
