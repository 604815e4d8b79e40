"""Every public function, method and class of the installed package documents its parameters.

In the spirit of python-control's ``tests/docstrings_test.py``: walk every module of ``pin_env`` (the wheel,
``pin_env.agents`` included), take each public callable *defined* there (not re-exported), and check that its
numpydoc ``Parameters`` section names each of its parameters. A class documents its constructor's parameters in
the class docstring (numpydoc convention) or in ``__init__``'s own docstring. A method that overrides a base
class from another package (Gymnasium's ``step``, SB3's ``forward``) inherits that interface's documentation.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest
import tomllib

import pin_env

ROOT = Path(__file__).resolve().parents[1]

# BASELINE (issue 15, temporary): callables not yet documented. Remove names as they are fixed; the set must be
# empty when issue 15 lands.
BASELINE: set[str] = {
    "pin_env.cli.label.add_parser",
    "pin_env.cli.label.run",
    "pin_env.cli.rank.add_parser",
    "pin_env.cli.rank.run",
    "pin_env.cli.simulate.add_parser",
    "pin_env.cli.simulate.run",
    "pin_env.cli.sweep.add_parser",
    "pin_env.cli.sweep.parse_periods",
    "pin_env.cli.sweep.run",
    "pin_env.cli.threshold.add_parser",
    "pin_env.cli.threshold.run",
    "pin_env.core.average.average_best",
    "pin_env.core.backends.Backend.map",
    "pin_env.core.backends.ProcessBackend",
    "pin_env.core.backends.ProcessBackend.map",
    "pin_env.core.backends.RayBackend",
    "pin_env.core.backends.RayBackend.map",
    "pin_env.core.backends.SerialBackend.map",
    "pin_env.core.backends.check_backend",
    "pin_env.core.backends.default_shards",
    "pin_env.core.backends.make_backend",
    "pin_env.core.backends.map_shards",
    "pin_env.core.backends.run_task",
    "pin_env.core.backends.shard_ranges",
    "pin_env.core.backends.task_bar",
    "pin_env.core.backends.using_backend",
    "pin_env.core.batched.SingleNodeSpeeds.log_rho",
    "pin_env.core.batched.batched_pays",
    "pin_env.core.batched.candidate_stack",
    "pin_env.core.batched.dominant_log_modulus",
    "pin_env.core.batched.small_system_log_rho",
    "pin_env.core.batched.stack_size",
    "pin_env.core.near_identity.near_identity",
    "pin_env.core.near_identity.stiff",
    "pin_env.core.parallel.check_n_jobs",
    "pin_env.core.parallel.map_tasks",
    "pin_env.core.parallel.resolve_n_jobs",
    "pin_env.core.ranking.PinningSetResult",
    "pin_env.core.ranking.Ranking",
    "pin_env.core.ranking.argmin_lowest_index",
    "pin_env.core.ranking.best_pinning_set",
    "pin_env.core.ranking.optimal_gain",
    "pin_env.core.ranking.rank_pinnings",
    "pin_env.core.ranking.tie_tolerance",
    "pin_env.core.screening.Screening",
    "pin_env.core.simulate.ErrorTrajectory",
    "pin_env.core.simulate.ErrorTrajectory.decay_rate",
    "pin_env.core.simulate.max_samples",
    "pin_env.core.simulate.simulate_errors",
    "pin_env.core.sparse.dense_size",
    "pin_env.core.sparse.sparse_sync_speed",
    "pin_env.core.sparse.sparse_sync_speeds",
    "pin_env.core.sparse.use_dense",
    "pin_env.core.speed.balanced_system",
    "pin_env.core.speed.check_period",
    "pin_env.core.speed.monodromy",
    "pin_env.core.speed.spectral_radius",
    "pin_env.core.sweep.SpeedSweep",
    "pin_env.core.sweep.check_periods",
    "pin_env.core.sweep.period_grid",
    "pin_env.core.sweep.speed_sweep",
    "pin_env.core.system.Pinning.gain_vector",
    "pin_env.core.system.SwitchedSystem",
    "pin_env.core.system.SwitchedSystem.relabeled",
    "pin_env.core.system.as_positive_real",
    "pin_env.core.system.check_number_leaves",
    "pin_env.core.system.describe_value",
    "pin_env.core.system.has_spanning_tree",
    "pin_env.core.threshold.SpeedZero",
    "pin_env.core.threshold.Switch",
    "pin_env.core.threshold.SwitchPeriods",
    "pin_env.core.threshold.ThresholdEstimate",
    "pin_env.envs.budget.PinningBudgetEnv",
    "pin_env.envs.budget.PinningBudgetEnv.action_of",
    "pin_env.envs.budget.PinningBudgetEnv.observe",
    "pin_env.envs.budget.PinningBudgetEnv.pinning_of",
    "pin_env.envs.common.ObservationLayout",
    "pin_env.envs.common.ObservationLayout.flatten",
    "pin_env.envs.common.ObservationLayout.global_index",
    "pin_env.envs.common.ObservationLayout.node_column_indices",
    "pin_env.envs.common.ObservationLayout.space",
    "pin_env.envs.common.ObservationLayout.static_parts",
    "pin_env.envs.common.PinningEnvBase",
    "pin_env.envs.common.PinningEnvBase.action_mask_for",
    "pin_env.envs.common.PinningEnvBase.check_fits",
    "pin_env.envs.common.PinningEnvBase.observe",
    "pin_env.envs.common.PreparedScenario",
    "pin_env.envs.common.ScenarioSource.draw",
    "pin_env.envs.common.check_bool",
    "pin_env.envs.common.check_choice",
    "pin_env.envs.common.check_int",
    "pin_env.envs.common.check_nonneg",
    "pin_env.envs.common.info_pinning",
    "pin_env.envs.common.not_a_gymnasium_env",
    "pin_env.envs.common.single_real_pin",
    "pin_env.envs.common.suggest_arguments",
    "pin_env.envs.continuous.PinningContinuousEnv",
    "pin_env.envs.continuous.PinningContinuousEnv.action_of",
    "pin_env.envs.continuous.PinningContinuousEnv.decode",
    "pin_env.envs.continuous.PinningContinuousEnv.pinning_of",
    "pin_env.envs.multi_pinning.MultiPinningEnv",
    "pin_env.envs.multi_pinning.MultiPinningEnv.action_masks",
    "pin_env.envs.multi_pinning.MultiPinningScenarios",
    "pin_env.envs.multi_pinning.MultiPinningScenarios.draw",
    "pin_env.envs.multi_pinning.MultiPinningScenarios.joint_speed",
    "pin_env.envs.multi_pinning.MultiPinningScenarios.set_rendered",
    "pin_env.envs.multi_pinning.env",
    "pin_env.envs.multi_pinning.parallel_env",
    "pin_env.envs.multi_pinning.raw_env",
    "pin_env.envs.pinning.PinningEnv",
    "pin_env.envs.pinning.PinningEnv.action_of",
    "pin_env.envs.pinning.PinningEnv.pinning_of",
    "pin_env.errors.UnknownArgumentError",
    "pin_env.labels.check_output_path",
    "pin_env.labels.label_scenarios",
    "pin_env.labels.labelled_scenario",
    "pin_env.labels.write_labels",
    "pin_env.plots.new_figure",
    "pin_env.plots.save_figure",
    "pin_env.policies.agent.GraphPolicyAgent.candidate_scores",
    "pin_env.policies.agent.GraphPolicyAgent.reset",
    "pin_env.policies.agent.GraphPolicyAgent.select",
    "pin_env.policies.agent.GraphPolicyAgent.select_controllers",
    "pin_env.policies.agent.GraphPolicyAgent.select_set",
    "pin_env.policies.agent.load_model",
    "pin_env.policies.agent.save_model",
    "pin_env.policies.batch.ScenarioBatch",
    "pin_env.policies.batch.batch_from_records",
    "pin_env.policies.batch.batch_from_systems",
    "pin_env.policies.batch.mode_features",
    "pin_env.policies.batch.scenario_record",
    "pin_env.policies.controllers.greedy_chain",
    "pin_env.policies.network.NetConfig",
    "pin_env.policies.network.SwitchingGraphNet",
    "pin_env.policies.network.listwise_loss",
    "pin_env.policies.network.predict_scores",
    "pin_env.policies.network.rotate_topologies",
    "pin_env.policies.network.standardise",
    "pin_env.policies.network.to_tensors",
    "pin_env.policies.sb3.GraphActorCriticPolicy",
    "pin_env.policies.sb3.MultiControllerGraphPolicy",
    "pin_env.policies.sb3.pins_from_observation",
    "pin_env.policies.sb3.tensors_from_observation",
    "pin_env.scenarios.generate.SpecLimits",
    "pin_env.scenarios.generate.draw_real_param",
    "pin_env.scenarios.generate.is_generator_spec",
    "pin_env.scenarios.generate.load_spec",
    "pin_env.scenarios.generate.real_param_range",
    "pin_env.scenarios.generate.spec_limits",
    "pin_env.scenarios.generate.validate_real_param",
    "pin_env.scenarios.io.Scenario",
    "pin_env.scenarios.io.Scenario.require_period",
    "pin_env.scenarios.io.check_gains",
    "pin_env.scenarios.io.parse_json",
    "pin_env.scenarios.io.save_scenario",
    "pin_env.scenarios.io.scenario_from_dict",
}


def _mapped_packages() -> list[str]:
    """The subpackages of pin_env whose folders live elsewhere ([tool.setuptools.package-dir]: pin_env.agents)."""
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return sorted(tomllib.load(fh)["tool"]["setuptools"].get("package-dir", {}))


def _modules():
    names = ["pin_env"]
    roots = [("pin_env", pin_env.__path__)]
    for package in _mapped_packages():
        names.append(package)
        roots.append((package, importlib.import_module(package).__path__))
    for prefix, path in roots:
        for info in pkgutil.walk_packages(path, prefix + "."):
            if info.name.rsplit(".", 1)[-1].startswith("_") or info.name.endswith("__main__"):
                continue
            names.append(info.name)
    return sorted(set(names))


def _documented_names(doc: str) -> set[str] | None:
    """Parameter names listed in the numpydoc ``Parameters`` section of ``doc``; None when there is none."""
    lines = inspect.cleandoc(doc).splitlines()
    for i in range(len(lines) - 1):
        if lines[i].strip() in ("Parameters", "Other Parameters") and set(lines[i + 1].strip()) == {"-"}:
            break
    else:
        return None
    names: set[str] = set()
    heading = re.compile(r"^[A-Z][A-Za-z ]+$")
    for j in range(i + 2, len(lines)):
        line = lines[j]
        if j + 1 < len(lines) and heading.match(line.strip()) and set(lines[j + 1].strip()) == {"-"}:
            if line.strip() != "Other Parameters":
                break
            continue
        if line and not line[0].isspace() and not set(line.strip()) == {"-"}:
            head = line.split(" : ")[0] if " : " in line else line.strip()
            for name in head.split(","):
                names.add(name.strip().lstrip("*"))
    return names


def _parameters(obj) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [name for name, p in sig.parameters.items() if name not in ("self", "cls") and not name.startswith("_")]


def _overrides_foreign(cls, name: str) -> bool:
    """True when ``name`` overrides a method of a base class outside pin_env (Gymnasium's ``step``, SB3's
    ``forward``, ...): that base documents the interface."""
    return any(
        name in vars(base) and not base.__module__.startswith("pin_env")
        for base in cls.__mro__[1:]
        if base is not object
    )


def _public_callables():
    seen = set()
    for modname in _modules():
        module = importlib.import_module(modname)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != modname:
                continue
            if inspect.isfunction(obj):
                key = f"{modname}.{name}"
                if key not in seen:
                    seen.add(key)
                    yield key, obj, obj
            elif inspect.isclass(obj):
                key = f"{modname}.{name}"
                if key in seen:
                    continue
                seen.add(key)
                init = obj.__dict__.get("__init__")
                if init is not None:
                    yield key, init, obj
                for mname, member in obj.__dict__.items():
                    if mname.startswith("_") or not inspect.isfunction(member) or _overrides_foreign(obj, mname):
                        continue
                    yield f"{key}.{mname}", member, member


CALLABLES = list(_public_callables())


def test_the_walk_finds_the_package():
    keys = {key for key, _, _ in CALLABLES}
    assert "pin_env.core.ranking.rank_pinnings" in keys
    assert {"pin_env.agents.factory.make_agent", "pin_env.models.resolve_model"} <= keys
    assert len(keys) > 100


def test_parameter_parser_reads_numpydoc():
    doc = """Summary.

    Parameters
    ----------
    a, b : int
        Two numbers.
    *args : float
        More.

    Returns
    -------
    x : int
    """
    assert _documented_names(doc) == {"a", "b", "args"}
    assert _documented_names("Summary only.") is None


@pytest.mark.parametrize(("key", "func", "owner"), CALLABLES, ids=[key for key, _, _ in CALLABLES])
def test_public_callable_documents_its_parameters(key, func, owner):
    if key in BASELINE:
        pytest.skip("issue 15 baseline: not yet documented")
    params = _parameters(func)
    if not params:
        return
    docs = [d for d in (inspect.getdoc(owner), func.__doc__) if d]
    assert docs, f"{key} has parameters {params} and no docstring"
    documented = set()
    for doc in docs:
        documented |= _documented_names(doc) or set()
    missing = [p for p in params if p not in documented]
    assert not missing, f"{key}: parameters {missing} are not in its numpydoc 'Parameters' section"
