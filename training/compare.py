r"""Compare agents with the exact oracle on held-out generated scenarios (single pin and k-sets).

The command line of the lean comparisons of :mod:`pin_env.evaluation.sets` (the full harness is
``pin-env evaluate``)::

    python -m training.compare --model training/models/gnn-n10/model.pt --spec SPEC --count 200 --seed 2024 \
        [--heuristics average_system,out_degree] [--verify-top K] [--json OUT]

SPEC is a generator spec (a JSON file or inline JSON) of any family, N or p; ``--model`` may also name a
shipped model (``gnn-n10``). Agreement and normalized regret: :mod:`pin_env.evaluation.metrics`; within 1 %:
b − b* ≤ 0.01 |b*|. Held-out scenarios come from ``numpy.random.default_rng([seed, i])``, a stream no
training pool uses.

``--verify-top K`` (K > 0, switching-graph networks and single pins only) plays the *verified shortlist*
(:class:`pin_env.policies.agent.GraphPolicyAgent`'s ``verify_top``): the exact b of the network's K best
candidates decides. The row is still ``policy``; the JSON's top level records ``"verify_top": K``. Without
the flag (K = 0) the output is unchanged.

The JSON (``--json``) is ``{"spec", "k", "results": {row: {"top1", "within_1pct", "normalized_regret",
"median_normalized_regret", "seconds_per_scenario", "scenarios"}}}`` with the rows ``oracle``, ``policy`` and
one per requested heuristic; for k > 1 the row ``average_system_set`` (the k-set of the best average-system
speed, :func:`pin_env.evaluation.sets.compare_sets`) is always there and stands for ``average_system``.
Bad input (a spec, an option, a model file that is not one or does not fit the spec) exits with status 2
and one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zipfile
from pathlib import Path

from pin_env.agents import make_agent, registered_agents
from pin_env.agents.loading import load_model
from pin_env.agents.scorer import MultiControllerAgent, NodeScoringAgent
from pin_env.checks import check_int, check_output_path, short_repr
from pin_env.cli.options import OneLineParser, check_plot_path, printable
from pin_env.errors import PinEnvError, ValidationError
from pin_env.evaluation.metrics import AGREE_RTOL
from pin_env.evaluation.sets import (
    HEURISTICS,
    SPEC,
    compare_sets,
    compare_single,
    format_table,
    held_out,
    plot_results,
)
from pin_env.models import resolve_model
from pin_env.policies.agent import GraphPolicyAgent
from pin_env.policies.agent import load_model as load_network
from pin_env.scenarios.generate import load_spec, validate_spec

__all__ = [
    "AGREE_RTOL",
    "HEURISTICS",
    "SPEC",
    "compare_sets",
    "compare_single",
    "format_table",
    "held_out",
    "load_scorer",
    "main",
    "plot_results",
    "read_spec",
]


def read_spec(text: str) -> dict:
    """Return a generator spec from a JSON file path or inline JSON, validated and normalised.

    Parameters
    ----------
    text : str
        A JSON file path or inline JSON (a ValidationError names ``--spec``).

    Returns
    -------
    dict
    """
    return validate_spec(load_spec(text, "--spec"), "spec")


class ModelMismatch(Exception):
    """A model file that does not fit the held-out scenarios (one line on stderr, exit status 2)."""


def _load_zip(path: Path):
    """Load the SB3 PPO model of a model.zip; a ValidationError naming ``--model`` for any other file."""
    expected = "a switching-graph network model.pt, an SB3 model.zip, or a folder holding one"
    if not path.is_file() or not zipfile.is_zipfile(path):
        raise ValidationError("--model", str(path), expected)
    try:
        return load_model("ppo", path)
    except Exception as exc:  # noqa: BLE001 - any unreadable zip is the same user error
        raise ValidationError("--model", str(path), f"{expected} ({exc.__class__.__name__})") from None


def load_scorer(path: str, spec: dict, k: int | None, verify_top: int = 0):
    """(agent, k) for a model file: a switching-graph network or a NodeScoringPolicy zip.

    A switching-graph network (``.pt``) takes any N, p, n and gain grid; a NodeScoringPolicy ``model.zip``
    fixed p, n and number of gains: a mismatch with ``spec`` is one clear error naming both.

    Parameters
    ----------
    path : str
        The model file, its folder, or a shipped model's name (:mod:`pin_env.models`).
    spec : dict
        The validated spec of the held-out scenarios.
    k : int or None
        Pinned nodes (None: the model's).
    verify_top : int
        K > 0: the verified shortlist of a switching-graph network (single pins only; a
        ``ModelMismatch`` for a NodeScoringPolicy zip or k > 1).

    Returns
    -------
    (agent, int)
        The agent (row ``policy``) and k.
    """
    path = resolve_model(path, "--model")
    if path.is_dir():
        path = path / ("model.pt" if (path / "model.pt").is_file() else "model.zip")
    if path.suffix == ".pt":
        net, meta = load_network(path)
        agent = GraphPolicyAgent(
            net,
            rotations=int(meta.get("rotations", 1)),
            name="policy",
            controllers=int(meta.get("controllers", 0)),
            rounds=int(meta.get("rounds", 1)),
            verify_top=verify_top,
        )
        if agent.controllers and k is not None and k != agent.controllers:
            raise ModelMismatch(f"--k {k}: {path} plays k = {agent.controllers} controllers")
        k = int(meta.get("k", 1)) if k is None else k
        if verify_top and k != 1:
            raise ModelMismatch(f"--verify-top {verify_top}: single pins only (k = {k})")
        return agent, k
    if verify_top:
        raise ModelMismatch(f"--verify-top {verify_top}: switching-graph networks (.pt) only, not {path}")
    model = _load_zip(path)
    spec = validate_spec(spec, "spec")  # the default spec is not normalised yet (its A, state_dim)
    obs_spec = getattr(model.policy, "obs_spec", None)
    if obs_spec is None:
        raise ModelMismatch(f"{path} is not a NodeScoringPolicy model (policy {type(model.policy).__name__})")
    n = (
        2
        if spec["A"] in ("paper", "paper-system-2")
        else len(spec["A"])
        if isinstance(spec["A"], list)
        else spec.get("state_dim", 2)
    )
    want = {
        "num_topologies": spec["num_topologies"],
        "state_dim": n,
        "num_gains": len(spec["gains"]) if (k or 1) == 1 and not obs_spec.controllers else 1,
    }
    have = {key: getattr(obs_spec, key) for key in want}
    if want != have:
        raise ModelMismatch(f"{path} was built for observations with {have}; the spec gives {want}")
    multi = obs_spec.controllers > 0
    if multi:
        if k is not None and k != obs_spec.controllers:
            raise ModelMismatch(f"--k {k}: {path} is a multi-controller policy for k = {obs_spec.controllers}")
        return MultiControllerAgent(model, name="policy"), obs_spec.controllers
    return NodeScoringAgent(model, name="policy"), 1 if k is None else k


def _checked_options(args: argparse.Namespace) -> tuple[dict, list[str], int]:
    """(spec, heuristic names, verify_top) of the command line; a ValidationError names a bad option."""
    spec = read_spec(args.spec) if args.spec else dict(SPEC, num_nodes=check_int(args.num_nodes, "--num-nodes", 2))
    check_int(args.count, "--count", 1)
    check_int(args.seed, "--seed", 0)
    names = [h for h in args.heuristics.split(",") if h]
    unknown = [h for h in names if h not in registered_agents()]
    if unknown:
        raise ValidationError("--heuristics", short_repr(unknown[0]), f"registered agents {registered_agents()}")
    return spec, names, check_int(args.verify_top, "--verify-top", 0)


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.compare``; return the exit status."""
    p = OneLineParser(prog="python -m training.compare", name="compare", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--model",
        required=True,
        help="a switching-graph network model.pt (pin_env.policies) or a "
        "NodeScoringPolicy model.zip (single pin, budget or multi-controller)",
    )
    p.add_argument(
        "--spec",
        default=None,
        help="a generator spec of the held-out scenarios: a JSON file or "
        "inline JSON, any family, N or p (default: the N = 10 set, with --num-nodes)",
    )
    p.add_argument("--num-nodes", type=int, default=10, help="N of the default set (without --spec)")
    p.add_argument("--count", type=int, default=200)
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument(
        "--k", type=int, default=None, help="pinned nodes (default: the model's; k > 1: k nodes at gain --gain)"
    )
    p.add_argument("--gain", type=float, default=None, help="the gain of k > 1 (default: the spec's largest)")
    p.add_argument("--heuristics", default=",".join(HEURISTICS))
    p.add_argument(
        "--verify-top",
        type=int,
        default=0,
        help="K > 0: verified shortlist, the exact b of the network's K best candidates decides "
        "(default 0: the network alone)",
    )
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--plot", default=None, help="write a bar chart here (PNG)")
    args = p.parse_args(argv)
    import torch  # the train extra

    torch.set_num_threads(1)
    try:
        spec, names, verify_top = _checked_options(args)
        check_plot_path(args.plot)  # a figure suffix, before the run (matplotlib refused it after the run)
        json_path, plot_path = (
            None if value is None else check_output_path(value, field, force=True)
            for value, field in ((args.json, "--json"), (args.plot, "--plot"))
        )
        scorer, k = load_scorer(args.model, spec, args.k, verify_top)
        start = time.perf_counter()
        scenarios = held_out(spec, args.count, args.seed)
        if k == 1:
            results = compare_single(scenarios, {"policy": scorer, **{n: make_agent(n) for n in names}})
        else:
            gain = args.gain if args.gain is not None else max(spec["gains"])
            results = compare_sets(
                scenarios, k, gain, {n: make_agent(n) for n in names if n != "average_system"}, scorer
            )
    except (PinEnvError, ModelMismatch) as exc:
        print(f"compare: error: {printable(exc)}", file=sys.stderr)
        return 2
    title = f"{args.count} held-out scenarios of {spec.get('family')} (k = {k}, seed {args.seed})"
    if verify_top:
        title += f"; policy = the network's top {verify_top} checked by the exact b"
    print(format_table(results, title))
    print(f"({time.perf_counter() - start:.0f} s)")
    if json_path:
        out = {"spec": spec, "k": k, "results": results} | ({"verify_top": verify_top} if verify_top else {})
        json_path.write_text(json.dumps(out, indent=2) + "\n")
    if plot_path:
        plot_results(results, plot_path, title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
