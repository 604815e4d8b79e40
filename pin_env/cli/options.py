"""Options and steps the analysis subcommands share (rank, sweep, simulate, threshold, label).

One definition each of the scenario argument, the gain grid, the ``--jobs`` option, the plot
file check and the sharded run with its progress bar, so the subcommands stay alike.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pin_env.cli import add_backend_arguments
from pin_env.core.backends import Backend, default_shards, task_bar
from pin_env.errors import ValidationError

__all__ = [
    "JOBS_WITH_BACKEND",
    "add_gain_grid",
    "add_jobs",
    "check_plot_path",
    "run_sharded",
    "subcommand",
]

#: ``--jobs`` help where it only sizes a ``--backend``.
JOBS_WITH_BACKEND = "with --backend processes/ray: the worker processes / the CPUs of a local Ray"
#: Figure formats the ``--plot`` options accept.
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def subcommand(sub: argparse._SubParsersAction, name: str, run: Callable, help: str, description: str):
    """Add a subcommand whose first argument is a scenario (a file or a packaged name).

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of ``pin-env``.
    name : str
        The subcommand.
    run : callable
        ``run(args) -> int``, what the subcommand does.
    help, description : str
        Its one-line help and its description.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser, to add its own options to.
    """
    p = sub.add_parser(name, help=help, description=description)
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario file or a packaged name (e.g. paper-system-1)")
    p.set_defaults(run=run)
    return p


def add_gain_grid(p: argparse.ArgumentParser) -> None:
    """Add ``--gain W`` (repeatable: a grid; default: the scenario's gains).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    """
    p.add_argument(
        "--gain",
        type=float,
        action="append",
        default=None,
        metavar="W",
        help="a pinning gain; repeat for a grid (default: the scenario's gains)",
    )


def add_jobs(p: argparse.ArgumentParser, help: str, backend: bool = True) -> None:
    """Add ``--jobs K`` (and, with ``backend``, the ``--backend`` options and ``--no-progress``).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    help : str
        What K means for this subcommand.
    backend : bool
        Also add :func:`pin_env.cli.add_backend_arguments` and ``--no-progress``.
    """
    if backend:
        add_backend_arguments(p)
    p.add_argument("--jobs", type=int, default=None, metavar="K", help=help)
    if backend:
        p.add_argument("--no-progress", action="store_true", help="with --backend: no progress bar over tasks")


def check_plot_path(path: str | None) -> None:
    """Refuse a ``--plot`` file name without a figure suffix (before any work is done).

    Parameters
    ----------
    path : str or None
        The ``--plot`` value (None: no figure).
    """
    if path is not None and Path(path).suffix.lower() not in PLOT_SUFFIXES:
        raise ValidationError("--plot", repr(path), "a file name ending in .png, .svg or .pdf")


def run_sharded(backend: Backend, count: int, desc: str, progress: bool, call: Callable[..., Any]) -> Any:
    """``call(shards=..., on_done=...)`` on an open ``backend``, with a progress bar over its tasks.

    Parameters
    ----------
    backend : Backend
        The backend (closed here).
    count : int
        Number of items the call shards.
    desc : str
        The progress bar's label.
    progress : bool
        Show the bar.
    call : callable
        The sharded computation; gets ``backend``, ``shards`` and ``on_done`` as keywords.

    Returns
    -------
    object
        What ``call`` returns.
    """
    with backend:
        shards = default_shards(backend, count)
        bar, on_done = task_bar(shards, desc, enabled=progress)
        try:
            return call(backend=backend, shards=shards, on_done=on_done)
        finally:
            if bar is not None:
                bar.close()
