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
import os
import sys
import warnings
from collections.abc import Callable, Sequence

from pin_env import __version__
from pin_env.cli.options import UsageError, printable
from pin_env.errors import PinEnvError

#: Exit status after Ctrl-C (128 + SIGINT, the shell's convention).
INTERRUPTED = 130
#: Subcommand modules, in the order ``pin-env --help`` lists them.
COMMANDS = ("rank", "threshold", "sweep", "simulate", "evaluate", "label", "models")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit status 2 (see main)
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every subcommand registered.

    Returns
    -------
    argparse.ArgumentParser
    """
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
        except BrokenPipeError:  # the reader went away (pin-env models | head): stop quietly, as cat does
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 1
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
