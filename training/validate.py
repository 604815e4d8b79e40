"""Validation of switching-graph models on the held-out sets' distributions, with validation seeds.

    python -m training.validate --model PATH[,PATH...] [--sets positive-coupling,er-n50] [--count 300]
        [--large-count 400] [--labels outputs/val] [--workers 2] [--rotations R] [--json OUT]

Set j of :data:`training.gnn_sets.EVAL_SETS` (j = 1, 2, … in its order) is labelled with seed 7000 + j by
:mod:`training.label` (scenario i is ``generate_scenario(spec, default_rng([7000 + j, i]))``), never the test
seeds of :mod:`training.gnn_report` (3001–3011, 2024) nor any training seed. Labels are cached in
``--labels/<set>`` (resumable shards) and reused by later calls; the first ``--count`` scenarios of a set are
scored (``--large-count`` for the N ≥ 50 sets), so a call with a larger count extends the cache. Each model's
top-1, share within 1 % and normalized regret come from :func:`training.pretrain.evaluate` with the model's
own test-time rotations (``--rotations`` overrides). ``--model`` may also be repeated; every model named runs
(once). This is the command for choosing (stages, whether to
ship); the test report is :mod:`training.gnn_report`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

#: Seed of the j-th set of EVAL_SETS (1-based) is VALIDATION_SEED + j.
VALIDATION_SEED = 7000
LARGE_N = 50


def validation_seeds() -> dict[str, int]:
    """Set name → its validation seed (7000 + its 1-based position in ``EVAL_SETS``)."""
    from training.gnn_sets import EVAL_SETS

    return {name: VALIDATION_SEED + j for j, name in enumerate(EVAL_SETS, start=1)}


def set_count(name: str, count: int, large_count: int) -> int:
    """Scenarios scored on set ``name``: ``large_count`` where its N ≥ 50, else ``count``."""
    from training.gnn_sets import EVAL_SETS

    return large_count if EVAL_SETS[name]["num_nodes"] >= LARGE_N else count


def ensure_labels(name: str, count: int, root: Path, workers: int, modes: bool = False) -> list[dict]:
    """Label (or reuse) the first ``count`` scenarios of set ``name`` under ``root/name``; return them.

    With ``modes``, records without ``mode_spectrum`` get it (:func:`training.label.attach_mode_spectrum`).
    """
    from pin_env.errors import ValidationError
    from pin_env.scenarios.generate import validate_spec
    from training import label
    from training.gnn_sets import EVAL_SETS

    folder = root / name
    seed = validation_seeds()[name]
    spec_file = folder / "spec.json"
    if spec_file.exists():
        old = json.loads(spec_file.read_text())
        if old.get("seed") != seed or old.get("spec") != json.loads(json.dumps(validate_spec(EVAL_SETS[name]))):
            raise ValidationError(
                "--labels",
                str(folder),
                (
                    f"a folder of set {name}'s labels (seed {seed}): it holds labels of another spec or seed; "
                    "use another folder"
                ),
            )
    have = label.load_labels(folder) if folder.exists() else []
    if len(have) < count:
        shard = 50 if EVAL_SETS[name]["num_nodes"] >= LARGE_N else 100
        argv = ["--spec", json.dumps(EVAL_SETS[name]), "--count", str(count), "--seed", str(seed)]
        argv += ["--out", str(folder), "--workers", str(workers), "--shard", str(shard)]
        label.main(argv)
        have = label.load_labels(folder)
    return label.attach_mode_spectrum(have[:count], folder) if modes else have[:count]


def _arguments(argv: list[str] | None):
    """Parse the command line; a bad option exits with one line and status 2."""
    from pin_env.cli.options import OneLineParser
    from training.gnn_sets import EVAL_SETS

    p = OneLineParser(prog="python -m training.validate", name="validate", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--model",
        required=True,
        action="append",
        help="model.pt files or shipped model names, comma-separated (the option may be repeated)",
    )
    p.add_argument("--sets", default=",".join(EVAL_SETS), help="names of training.gnn_sets.EVAL_SETS, comma-separated")
    p.add_argument("--count", type=int, default=300, help="scenarios per set with N < 50")
    p.add_argument("--large-count", type=int, default=400, help="scenarios per set with N >= 50")
    p.add_argument("--labels", default="outputs/val", help="folder of the cached validation labels")
    p.add_argument("--workers", type=int, default=2, help="labelling processes")
    p.add_argument("--rotations", type=int, default=None, help="test-time rotations (default: each model's own)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--json", default=None, help="write the table here")
    args = p.parse_args(argv)
    args.sets = [s for s in args.sets.split(",") if s]
    unknown = [s for s in args.sets if s not in EVAL_SETS]
    if unknown:
        p.error(f"--sets: got {unknown}, expected names of training.gnn_sets.EVAL_SETS: {list(EVAL_SETS)}")
    from pin_env.checks import check_int
    from pin_env.errors import ValidationError

    try:
        for option in ("--count", "--large-count", "--workers", "--threads", "--rotations"):
            value = getattr(args, option[2:].replace("-", "_"))
            if value is not None:  # --rotations None: each model's own
                check_int(value, option, 1)
    except ValidationError as exc:
        p.error(str(exc))
    # every --model given (a repeated option adds to the list), each comma-separated; a model named twice runs once
    args.models = list(dict.fromkeys(m for value in args.model for m in value.split(",") if m))
    if not args.models:
        got = ",".join(args.model)
        p.error(f"--model: got {got!r}, expected model.pt files or shipped model names, comma-separated")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.validate``; return the exit status."""
    from pin_env.cli.options import printable

    args = _arguments(argv)
    sets = args.sets

    import torch as th

    from pin_env.checks import check_output_path
    from pin_env.errors import ValidationError
    from pin_env.policies.agent import load_model
    from training.pretrain import evaluate

    th.set_num_threads(args.threads)
    models = {}
    try:
        if args.json:
            check_output_path(args.json, "--json", force=True)  # before the run, not after it
    except ValidationError as exc:
        print(f"validate: error: {printable(exc)}", file=sys.stderr)
        return 2
    for path in args.models:
        try:
            models[path] = load_model(path)
        except ValidationError as exc:
            print(f"validate: error: --model: {printable(exc)}", file=sys.stderr)
            return 2
    root = Path(args.labels)
    seeds = validation_seeds()
    table: dict[str, dict] = {m: {} for m in models}
    for name in sets:
        try:
            count = set_count(name, args.count, args.large_count)
            records = ensure_labels(name, count, root, args.workers, any(n.config.per_mode for n, _ in models.values()))
        except ValidationError as exc:
            print(f"validate: error: {printable(exc)}", file=sys.stderr)
            return 2
        for path, (net, meta) in models.items():
            rotations = args.rotations if args.rotations is not None else int(meta.get("rotations", 1))
            table[path][name] = {"scenarios": len(records), "seed": seeds[name], **evaluate(net, records, rotations)}
    for rows in table.values():
        rows["mean top-1"] = sum(r["top1"] for r in rows.values()) / len(rows)
    width = max(len(s) for s in sets)
    print(f"{'set':<{width}}  scenarios  " + "  ".join(f"{i:>7}" for i in range(len(models))))
    for name in sets:
        n = next(iter(table.values()))[name]["scenarios"]
        print(f"{name:<{width}}  {n:>9}  " + "  ".join(f"{table[m][name]['top1']:7.3f}" for m in models))
    print(f"{'mean':<{width}}  {'':>9}  " + "  ".join(f"{table[m]['mean top-1']:7.4f}" for m in models))
    for i, m in enumerate(models):
        print(f"  {i}: {m}")
    if args.json:
        Path(args.json).write_text(json.dumps({"seeds": seeds, "results": table}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
