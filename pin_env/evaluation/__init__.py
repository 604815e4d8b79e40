"""The evaluation harness behind ``pin-env evaluate``: every agent against the exact oracle.

* :mod:`~pin_env.evaluation.metrics`: the one agreement and regret formula (:data:`AGREE_RTOL`) and the
  gain-grid match;
* :mod:`~pin_env.evaluation.suites`: the held-out scenario sets (:data:`SUITES`);
* :mod:`~pin_env.evaluation.harness`: :func:`evaluate_agents` and its records (:class:`Evaluation`);
* :mod:`~pin_env.evaluation.loaders`: the rows of an evaluation from their command-line text;
* :mod:`~pin_env.evaluation.sets`: single-pin and k-set comparisons (``python -m training.compare``, the
  report's k = 2 section);
* :mod:`~pin_env.evaluation.report`: the Markdown report, CSVs and figures (matplotlib: the plot extra);
* :mod:`~pin_env.evaluation.command`: the ``pin-env evaluate`` command.

Import the modules (the package itself imports none of them, so that ``pin-env``'s other subcommands stay
light). The API for other scripts (the training work adds its policies as rows)::

    from pin_env.agents import OracleAgent, PolicyAgent
    from pin_env.evaluation.harness import evaluate_agents
    from pin_env.evaluation.suites import make_suite
    suite = make_suite("directed-erdos-renyi-10", count=100)
    result = evaluate_agents({"oracle": OracleAgent(), "ppo": PolicyAgent.load("ppo-scorer-n10")}, suite)
    print(result.table())
"""
