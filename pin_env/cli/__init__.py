"""The ``pin-env`` command line (also ``python -m pin_env``).

Each subcommand lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``; :data:`COMMANDS` lists them. Bad input exits with status 2
and one line on stderr, never a traceback; Ctrl-C exits with status 130 and one line
(worker processes of a parallel computation are stopped at once, see
:mod:`pin_env.core.parallel`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import warnings
from collections.abc import Callable, Sequence

from pin_env.errors import PinEnvError

#: Exit status after Ctrl-C (128 + SIGINT, the shell's convention).
INTERRUPTED = 130
#: Subcommand modules, in the order ``pin-env --help`` lists them.
COMMANDS = ("rank", "threshold", "sweep", "simulate", "evaluate", "label", "models")


class UsageError(Exception):
    """Raised by the parser instead of printing usage and exiting."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit status 2 (see main)
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every subcommand registered.

    Returns
    -------
    argparse.ArgumentParser
    """
    from pin_env import __version__

    parser = _Parser(
        prog="pin-env",
        description="Find the driver node that makes a periodically switched multi-agent system synchronize fastest.",
    )
    parser.add_argument("--version", action="version", version=f"pin-env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"pin_env.cli.{name}")
        module.add_parser(sub)
    return parser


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


def resolve_run(run: Callable[[argparse.Namespace], int] | str) -> Callable[[argparse.Namespace], int]:
    """Return a subcommand's ``run``: the function itself, or the one a ``"module:function"`` string names.

    A subcommand whose implementation imports much (``evaluate``: the agents, the environments, networkx)
    names it as a string, so that the other subcommands and ``--help`` do not import it.

    Parameters
    ----------
    run : callable or str
        ``run(args) -> int``, or ``"package.module:function"``.

    Returns
    -------
    callable
    """
    if callable(run):
        return run
    module, _, name = run.partition(":")
    return getattr(importlib.import_module(module), name)


def _fail(message: str) -> int:
    # one line, whatever the input held: control characters (newlines, \r) are escaped
    print(f"pin-env: error: {printable(message)}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, 2 for bad input (one line on stderr), 130 after Ctrl-C.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return _fail(str(exc).split(": ", 1)[-1] if str(exc).startswith("pin-env: ") else str(exc))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            status = int(resolve_run(args.run)(args) or 0)
        except (PinEnvError, ValueError, OSError, UsageError) as exc:  # the error line alone, no warnings before it
            return _fail(str(exc))
        except RecursionError:
            return _fail("the input is nested too deeply")
        except MemoryError:
            return _fail("the input is too large for this machine's memory")
        except KeyboardInterrupt:  # one line, no traceback (Ctrl-C)
            print("pin-env: interrupted", file=sys.stderr)
            return INTERRUPTED
    for warning in caught:  # after the output, one line each
        print(f"pin-env: warning: {printable(warning.message)}", file=sys.stderr)
    return status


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
    from pin_env.core.backends import make_backend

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
    from pin_env.scenarios import load_scenario

    return load_scenario(source)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
