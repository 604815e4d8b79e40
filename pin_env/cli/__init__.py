"""The ``pin-env`` command line (also ``python -m pin_env``).

Each subcommand lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``; :data:`COMMANDS` lists them. Bad input exits with status 2
and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Sequence

from pin_env.errors import PinEnvError

#: Subcommand modules, in the order ``pin-env --help`` lists them.
COMMANDS = ("rank", "threshold", "sweep", "simulate", "evaluate", "label")


class UsageError(Exception):
    """Raised by the parser instead of printing usage and exiting."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit status 2 (see main)
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from pin_env import __version__

    parser = _Parser(prog="pin-env", description="Find the driver node that makes a periodically "
                     "switched multi-agent system synchronize fastest.")
    parser.add_argument("--version", action="version", version=f"pin-env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"pin_env.cli.{name}")
        module.add_parser(sub)
    return parser


def _fail(message: str) -> int:
    # one line, whatever the input held: control characters (newlines, \r) are escaped
    text = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in message)
    print(f"pin-env: error: {text}", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        return _fail(str(exc).split(": ", 1)[-1] if str(exc).startswith("pin-env: ") else str(exc))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            return int(args.run(args) or 0)
    except (PinEnvError, ValueError, OSError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return _fail("interrupted")


def load_scenario_arg(source: str):
    """Load SCENARIO (a path or a packaged name) for a subcommand."""
    from pin_env.scenarios import load_scenario

    return load_scenario(source)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
