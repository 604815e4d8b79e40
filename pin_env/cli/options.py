"""Options and steps the subcommands share (rank, sweep, simulate, threshold, label, evaluate, models).

One definition each of the scenario argument, the gain grid, the ``--jobs`` and ``--backend`` options, the
plot file check, the sharded run with its progress bar and the JSON / text output, so the subcommands stay
alike. This module imports nothing of :mod:`pin_env.cli` itself: the subcommands import it, and
:mod:`pin_env.cli` imports the subcommands (no cycle).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from pin_env.core.backends import Backend, default_shards, make_backend, task_bar
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario

__all__ = [
    "OneLineParser",
    "UsageError",
    "add_backend_arguments",
    "backend_from_args",
    "load_scenario_arg",
    "print_json",
    "printable",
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


class OneLineParser(argparse.ArgumentParser):
    """An argument parser for the training scripts: a usage error is one line and exit status 2.

    ``PROG: error: MESSAGE`` on stderr (no usage block), then ``SystemExit(2)``, as the project's bad-input
    rule asks of every command line (``pin-env`` itself raises :class:`UsageError` to its ``main``).

    Parameters
    ----------
    *args, **kwargs
        Those of :class:`argparse.ArgumentParser`.
    name : str, optional
        What the error line starts with (default: ``prog``).

    >>> import contextlib, io
    >>> err = io.StringIO()
    >>> with contextlib.redirect_stderr(err):
    ...     try:
    ...         OneLineParser(prog="demo").parse_args(["--nope"])
    ...     except SystemExit as exc:
    ...         code = exc.code
    >>> code, err.getvalue().strip()
    (2, 'demo: error: unrecognized arguments: --nope')
    """

    def __init__(self, *args: Any, name: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        #: The name the error line starts with (default: ``prog``).
        self.name = self.prog if name is None else name

    def error(self, message: str) -> NoReturn:
        """Print ``NAME: error: MESSAGE`` (one line) to stderr and exit with status 2."""
        print(f"{self.name}: error: {printable(message)}", file=sys.stderr)
        raise SystemExit(2)


class UsageError(Exception):
    """Raised by the parser instead of printing usage and exiting."""


def printable(text: object) -> str:
    """Escape every non-printable character of ``text`` (newlines, ANSI escapes, bidi controls).

    Parameters
    ----------
    text : object
        Anything; its ``str`` is escaped.

    Returns
    -------
    str
    """
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in str(text))


def _finite_or_none(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def print_json(data: object) -> None:
    """Print ``data`` as one line of strict JSON: a non-finite float (ρ(R) = inf, T0 = inf) becomes null.

    Parameters
    ----------
    data : object
        JSON-serialisable data.
    """
    print(json.dumps(_finite_or_none(data), allow_nan=False))


def add_backend_arguments(p: argparse.ArgumentParser) -> None:
    """Add ``--backend serial|processes|ray`` and ``--ray-address ADDR`` (see :mod:`pin_env.core.backends`).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The parser of a subcommand.
    """
    p.add_argument(
        "--backend",
        choices=("serial", "processes", "ray"),
        default=None,
        help="where the shards run: serial, the local worker processes, or Ray (a local Ray, or the "
        "cluster of --ray-address / RAY_ADDRESS); the results are the same",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: join the Ray cluster at HOST:PORT (default: RAY_ADDRESS, else start "
        "a local Ray for this command and stop it after)",
    )


def backend_from_args(args: argparse.Namespace, workers: int | None = None):
    """Open the backend ``--backend``/``--ray-address`` name (None without --backend); the caller closes it.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options with ``backend`` and ``ray_address``.
    workers : int, optional
        Worker processes (or a local Ray's CPUs).

    Returns
    -------
    pin_env.core.backends.Backend or None
    """
    if args.backend is None:
        if args.ray_address is not None:
            raise UsageError("--ray-address needs --backend ray")
        return None
    if args.ray_address is not None and args.backend != "ray":
        raise UsageError("--ray-address needs --backend ray")
    return make_backend(args.backend, workers=workers, address=args.ray_address)


def load_scenario_arg(source: str):
    """Load SCENARIO (a path or a packaged name) for a subcommand.

    Parameters
    ----------
    source : str
        A scenario file or a packaged scenario's name.

    Returns
    -------
    Scenario
    """
    return load_scenario(source)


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
        Also add :func:`add_backend_arguments` and ``--no-progress``.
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
