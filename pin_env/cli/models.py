"""``pin-env models``: the shipped trained models, one a line (name first).

Each line holds the model's name (what ``pin-env evaluate --policy NAME``, ``make_agent(NAME)`` and
``PolicyAgent.load(NAME)`` accept), its kind, the environment it was trained on and the headline
evaluation of its ``run.json``, separated by two spaces; ``--json`` prints one JSON object instead.
The models are package data (:mod:`pin_env.models`).
"""

from __future__ import annotations

import argparse

from pin_env.cli.options import print_json
from pin_env.models import shipped_models


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the ``models`` subcommand and its ``--json`` flag.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        Where ``pin-env``'s subcommands are registered.
    """
    p = sub.add_parser(
        "models",
        help="list the shipped trained models",
        description="The shipped trained models (package data): name, kind, training environment and the "
        "headline evaluation of each. A name is accepted by pin-env evaluate --policy.",
    )
    p.add_argument("--json", action="store_true", help="one JSON object: name -> kind, env, summary, path")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pin-env models``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options.

    Returns
    -------
    int
        The exit status (0).
    """
    models = shipped_models()
    if args.json:
        print_json(
            {m.name: {"kind": m.kind, "env": m.env, "summary": m.summary, "path": str(m.path)} for m in models.values()}
        )
        return 0
    widths = [max(len(getattr(m, key)) for m in models.values()) for key in ("name", "kind", "env")]
    for m in models.values():
        cells = [getattr(m, key).ljust(width) for key, width in zip(("name", "kind", "env"), widths, strict=True)]
        print("  ".join([*cells, m.summary]))
    return 0
