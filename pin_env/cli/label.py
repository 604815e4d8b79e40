"""``pin-env label SPEC --count C --seed S --out FILE.npz``: a labelled dataset of generated scenarios."""

from __future__ import annotations

import argparse
import sys

from pin_env.checks import check_output_path
from pin_env.cli.options import JOBS_WITH_BACKEND, add_backend_arguments, add_jobs, backend_from_args
from pin_env.errors import ValidationError
from pin_env.labels import label_scenarios, write_labels
from pin_env.scenarios.generate import load_spec


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pin-env label``: generated scenarios with the exact b of every candidate, to an .npz file.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The ``pin-env`` subparsers.
    """
    p = sub.add_parser(
        "label",
        help="label generated scenarios with the exact b of every single-node pinning",
        description="Draw C scenarios from a generator spec (scenario i from "
        "numpy.random.default_rng([S, i]), the evaluation's stream) and write them with the exact "
        "b of every single-node pinning and gain to an .npz file (keys: see docs/labels.md).",
    )
    p.add_argument("spec", metavar="SPEC", help="a generator spec: a JSON object or a JSON file")
    p.add_argument("--count", type=int, required=True, metavar="C", help="number of scenarios (≥ 1)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the scenario stream (default 0)")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="output file (written atomically)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_backend_arguments(p)
    add_jobs(p, JOBS_WITH_BACKEND, backend=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Label ``--count`` scenarios of the spec and write them to ``--out`` (atomically).

    Parameters
    ----------
    args : argparse.Namespace
        ``pin-env label``'s options.
    """
    spec = load_spec(args.spec, "SPEC")
    if args.count < 1:
        raise ValidationError("--count", args.count, "an integer ≥ 1")
    if args.seed < 0:
        raise ValidationError("--seed", args.seed, "an integer ≥ 0")
    check_output_path(args.out, "--out", args.force)  # fail before the work, not after it
    if not str(args.out).endswith(".npz"):
        raise ValidationError("--out", args.out, "a file name ending in .npz")
    backend = backend_from_args(args, workers=args.jobs)
    if backend is None:
        data = label_scenarios(spec, args.count, args.seed, progress=not args.no_progress)
    else:
        with backend:
            data = label_scenarios(spec, args.count, args.seed, progress=not args.no_progress, backend=backend)
    path = write_labels(args.out, data, force=args.force)
    print(f"wrote {data['speeds'].shape[0]} labelled scenarios to {path}", file=sys.stderr)
    return 0
