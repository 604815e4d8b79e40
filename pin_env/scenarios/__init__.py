"""Scenarios: scenario files (load, save, validate) and the packaged examples."""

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
    "Scenario",
    "load_scenario",
    "packaged_scenarios",
    "save_scenario",
    "scenario_from_dict",
]
