"""``pin-env evaluate [--suite NAME ...] [--policy NAME | NAME=PATH[:ALGO] ...] [--out DIR]``.

Every agent (the exact oracle, the average system, the graph heuristics, saved or shipped policies)
against the exact oracle on held-out scenario sets: top-1 agreement, regret b − b*, normalized
regret, rank, synchronization and decision time. A Markdown table per set on stdout; with
``--out DIR`` also ``DIR/results.md``, CSVs under ``DIR/results/`` and figures under ``DIR/figures/``.
``python -m training.evaluate`` is the same command line. The harness is :mod:`pin_env.evaluation`.
"""

from __future__ import annotations

import argparse
import shlex
import time

from pin_env.checks import check_int
from pin_env.cli import add_backend_arguments, backend_from_args
from pin_env.errors import ValidationError
from pin_env.evaluation import (
    RESULTS_SUITES,
    SUITES,
    Suite,
    build_agents,
    default_workers,
    evaluate_agents,
    evaluate_pairs,
    generated_suite,
    make_suite,
    period_sweep_suite,
)
from pin_env.evaluation.report import pairs_table, write_report
from pin_env.scenarios.generate import load_spec

#: The scenario sets of ``--suite`` (:data:`pin_env.evaluation.suites.SUITES`).
SUITE_NAMES = tuple(SUITES)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the options of ``pin-env evaluate`` (and ``python -m training.evaluate``).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The parser to add them to.
    """
    p.add_argument(
        "--suite",
        action="append",
        metavar="NAME",
        help=f"a scenario set: one of {', '.join(SUITE_NAMES)}, or 'results' for all of them "
        "(repeatable; default: results, unless --spec or --scenario is given)",
    )
    p.add_argument(
        "--count", type=int, default=None, metavar="N", help="scenarios per set (default: each set's own, 200)"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="S",
        help="seed of every set (default: each set's own; written into the report)",
    )
    p.add_argument(
        "--spec",
        default=None,
        metavar="JSON",
        help="add a set drawn from this generator spec (a JSON object or a JSON file)",
    )
    p.add_argument(
        "--scenario",
        default=None,
        metavar="SCENARIO",
        help="add a period sweep of this scenario (a file or a packaged name)",
    )
    p.add_argument(
        "--periods",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="period range of the --scenario sweep, log-spaced (default 0.1 10)",
    )
    p.add_argument(
        "--agents",
        default=None,
        metavar="A,B,...",
        help="registered agents to evaluate, comma-separated (default: the oracle, the average system "
        "and every heuristic; add oracle_continuous for the continuous-gain oracle)",
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="NAME=PATH[:ALGO]",
        help="add a saved model as row NAME: an SB3 model .zip or a training run folder (ALGO one of "
        "ppo, a2c, dqn, maskable_ppo; default: the run's run.json), or a switching-graph network "
        "model.pt (pin_env.policies; any N, p, gain grid) or its folder; PATH, or the whole value, may "
        "be a shipped model's name (pin-env models lists them) (repeatable)",
    )
    p.add_argument(
        "--pair-policy",
        action="append",
        metavar="NAME=PATH",
        help="add a k = 2 section: this saved two-pin policy (a PinningBudget-v0 or multi_pinning-v0 "
        "node-scoring model .zip or run folder, or a switching-graph network model.pt) against the exact "
        "best pair, the average system's best "
        "pair and the heuristics' top two, on --pair-count directed Erdős–Rényi N = 10 scenarios "
        "(repeatable)",
    )
    p.add_argument(
        "--pair-count", type=int, default=100, metavar="N", help="scenarios of the k = 2 section (default 100)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="processes over scenarios (default: min(2, CPUs)); results do not depend on it; with "
        "--backend ray: the CPUs of a local Ray",
    )
    add_backend_arguments(p)
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write DIR/results.md, DIR/results/*.csv and DIR/figures/results_*.png",
    )
    p.add_argument("--no-plots", action="store_true", help="with --out: no figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``evaluate``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subcommands of ``pin-env``.
    """
    p = sub.add_parser(
        "evaluate",
        help="every agent against the exact oracle on held-out scenario sets",
        description="Top-1 agreement with the exact oracle, regret b - b*, normalized regret, rank, "
        "synchronization and decision time of every agent on held-out scenario sets drawn from "
        "seeded generators.",
    )
    add_arguments(p)
    p.set_defaults(run=run)


def suites_from_args(args: argparse.Namespace) -> list[Suite]:
    """Return the scenario sets a command line asks for (every argument is checked before any set is drawn).

    Parameters
    ----------
    args : argparse.Namespace
        ``--suite``, ``--count``, ``--seed``, ``--spec``, ``--scenario`` and ``--periods``.

    Returns
    -------
    list of Suite
    """
    count = None if args.count is None else check_int(args.count, "--count", 1)
    seed = None if args.seed is None else check_int(args.seed, "--seed", 0)
    if args.periods is not None and args.scenario is None:
        raise ValidationError("--periods", list(args.periods), "--scenario as well (it sets a sweep's range)")
    names = list(args.suite or [])
    if not names and args.spec is None and args.scenario is None:
        names = ["results"]
    wanted: list[str] = []
    for name in names:
        for n in RESULTS_SUITES if name == "results" else [name]:
            if n not in SUITES:
                raise ValidationError("--suite", repr(n), f"one of {list(SUITES)} or 'results'")
            if n not in wanted:
                wanted.append(n)
    spec = load_spec(args.spec, "--spec") if args.spec is not None else None
    out = [make_suite(n, count, seed) for n in wanted]
    if spec is not None:
        out.append(generated_suite("custom", spec, count or 200, 0 if seed is None else seed, "Scenarios of --spec"))
    if args.scenario is not None:
        periods = args.periods if args.periods is not None else (0.1, 10.0)
        out.append(
            period_sweep_suite(
                "sweep",
                args.scenario,
                periods,
                count or 200,
                0 if seed is None else seed,
                f"{args.scenario} across T in [{periods[0]:g}, {periods[1]:g}]",
            )
        )
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``pin-env evaluate``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options of :func:`add_arguments`.

    Returns
    -------
    int
        The exit status (0).
    """
    workers = default_workers() if args.workers is None else check_int(args.workers, "--workers", 1)
    names = None if args.agents is None else [a.strip() for a in args.agents.split(",") if a.strip()]
    agents = build_agents(names, args.policy or ())
    suites = suites_from_args(args)
    results = []
    total = time.perf_counter()
    backend = backend_from_args(args, workers=workers if args.backend != "ray" else args.workers)
    try:
        for suite in suites:
            result = evaluate_agents(agents, suite, workers=workers, progress=not args.no_progress, backend=backend)
            results.append(result)
            print(f"\n## {suite.title} ({len(suite)} scenarios, {result.wall_seconds:.1f} s)\n")
            print(result.table())
    finally:
        if backend is not None:
            backend.close()
    pairs = None
    if args.pair_policy:
        pairs = evaluate_pairs(args.pair_policy, check_int(args.pair_count, "--pair-count", 1))
        print(f"\n## {pairs['title']} ({pairs['count']} scenarios, {pairs['wall_seconds']:.1f} s)\n")
        print(pairs_table(pairs))
    elapsed = time.perf_counter() - total
    if args.out is not None:
        written = write_report(
            results,
            args.out,
            plots=not args.no_plots,
            wall_seconds=elapsed,
            workers=workers,
            command=command_line(args),
            pairs=pairs,
        )
        print("\nwrote " + ", ".join(str(p) for p in written))
    return 0


def command_line(args: argparse.Namespace) -> str:
    """Return the command that reproduces this run, rebuilt from the parsed arguments.

    Parameters
    ----------
    args : argparse.Namespace
        What ``pin-env evaluate`` was given.

    Returns
    -------
    str
        A ``python -m training.evaluate ...`` line, shell-quoted.
    """
    parts = ["python -m training.evaluate"]
    for name in args.suite or []:
        parts += ["--suite", name]
    for flag, value in (
        ("--count", args.count),
        ("--seed", args.seed),
        ("--spec", args.spec),
        ("--scenario", args.scenario),
        ("--agents", args.agents),
        ("--workers", args.workers),
        ("--backend", getattr(args, "backend", None)),
        ("--ray-address", getattr(args, "ray_address", None)),
    ):
        if value is not None:
            parts += [flag, str(value)]
    if args.periods is not None:
        parts += ["--periods", f"{args.periods[0]:g}", f"{args.periods[1]:g}"]
    for text in args.policy or []:
        parts += ["--policy", text]
    for text in args.pair_policy or []:
        parts += ["--pair-policy", text]
    if args.pair_policy and args.pair_count != 100:
        parts += ["--pair-count", str(args.pair_count)]
    if args.no_plots:
        parts.append("--no-plots")
    parts += ["--out", str(args.out)]
    return " ".join(parts[:1] + [shlex.quote(x) for x in parts[1:]])
