"""Scenarios: scenario files (load, save, validate), the packaged examples, and the generator."""

from pin_env.scenarios.generate import (
    DEFAULT_SPEC,
    FAMILIES,
    ScenarioDraw,
    SpecLimits,
    generate_draws,
    generate_scenario,
    generate_scenarios,
    is_generator_spec,
    scenario_from_draw,
    spec_limits,
    validate_spec,
)
from pin_env.scenarios.io import (
    DEFAULT_GAINS,
    Scenario,
    load_scenario,
    packaged_scenarios,
    save_scenario,
    scenario_from_dict,
)

__all__ = [
    "DEFAULT_GAINS",
    "DEFAULT_SPEC",
    "FAMILIES",
    "Scenario",
    "ScenarioDraw",
    "SpecLimits",
    "generate_draws",
    "generate_scenario",
    "generate_scenarios",
    "is_generator_spec",
    "load_scenario",
    "packaged_scenarios",
    "save_scenario",
    "scenario_from_dict",
    "scenario_from_draw",
    "spec_limits",
    "validate_spec",
]
