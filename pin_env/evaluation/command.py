"""The ``pin-env evaluate`` command: its arguments → scenario sets → the evaluation → tables and report.

The options are defined in :mod:`pin_env.cli.evaluate`; :func:`pin_env.cli.main` runs :func:`run`.
"""

from __future__ import annotations

import argparse
import shlex
import time

from pin_env.checks import check_int
from pin_env.cli.options import backend_from_args
from pin_env.errors import ValidationError
from pin_env.scenarios.generate import load_spec

from .harness import default_workers, evaluate_agents
from .loaders import build_agents
from .report import pairs_table, write_report
from .sets import evaluate_pairs
from .suites import RESULTS_SUITES, SUITES, Suite, generated_suite, make_suite, period_sweep_suite

__all__ = ["command_line", "run", "suites_from_args"]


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
