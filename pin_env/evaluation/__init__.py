"""The evaluation harness behind ``pin-env evaluate``: every agent against the exact oracle.

* :mod:`~pin_env.evaluation.metrics`: the one agreement and regret formula (:data:`AGREE_RTOL`) and the
  gain-grid match;
* :mod:`~pin_env.evaluation.suites`: the held-out scenario sets (:data:`SUITES`);
* :mod:`~pin_env.evaluation.harness`: :func:`evaluate_agents` and its records (:class:`Evaluation`);
* :mod:`~pin_env.evaluation.loaders`: the rows of an evaluation from their command-line text;
* :mod:`~pin_env.evaluation.sets`: single-pin and k-set comparisons (``python -m training.compare``, the
  report's k = 2 section);
* :mod:`~pin_env.evaluation.report`: the Markdown report, CSVs and figures (matplotlib: the plot extra).

The API for other scripts (the training work adds its policies as rows)::

    from pin_env.agents import OracleAgent, PolicyAgent
    from pin_env.evaluation import evaluate_agents, make_suite
    suite = make_suite("directed-erdos-renyi-10", count=100)
    result = evaluate_agents({"oracle": OracleAgent(), "ppo": PolicyAgent.load("ppo-scorer-n10")}, suite)
    print(result.table())
"""

from pin_env.evaluation.harness import (
    RECORD_COLUMNS,
    SUMMARY_COLUMNS,
    Evaluation,
    default_workers,
    evaluate_agents,
    score_choice,
)
from pin_env.evaluation.loaders import build_agents, pair_agent, parse_policy
from pin_env.evaluation.metrics import AGREE_RTOL, agrees, gain_index, normalized_regret, regret_summary
from pin_env.evaluation.sets import compare_sets, compare_single, evaluate_pairs, held_out
from pin_env.evaluation.suites import (
    DEFAULT_AGENTS,
    RESULTS_SUITES,
    SUITES,
    Suite,
    agent_seed,
    generated_suite,
    make_suite,
    period_sweep_suite,
)

__all__ = [
    "AGREE_RTOL",
    "DEFAULT_AGENTS",
    "RECORD_COLUMNS",
    "RESULTS_SUITES",
    "SUITES",
    "SUMMARY_COLUMNS",
    "Evaluation",
    "Suite",
    "agent_seed",
    "agrees",
    "build_agents",
    "compare_sets",
    "compare_single",
    "default_workers",
    "evaluate_agents",
    "evaluate_pairs",
    "gain_index",
    "generated_suite",
    "held_out",
    "make_suite",
    "normalized_regret",
    "pair_agent",
    "parse_policy",
    "period_sweep_suite",
    "regret_summary",
    "score_choice",
]
