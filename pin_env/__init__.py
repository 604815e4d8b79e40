"""pin_env: which node to pin, with what gain, so a switched multi-agent system synchronizes fastest.

The math core (:mod:`pin_env.core`) has no RL imports; the Gymnasium environments are
registered on import (see :mod:`pin_env.envs`).
"""

from importlib import metadata as _metadata

from pin_env.core import (
    Pinning,
    Ranking,
    SwitchedSystem,
    best_pinning_set,
    log_spectral_radius,
    monodromy,
    optimal_gain,
    rank_pinnings,
    segment_matrices,
    spectral_radius,
    sync_speed,
    sync_speeds,
)
from pin_env.errors import AssumptionWarning, PinEnvError, ValidationError
from pin_env.labels import label_scenarios, write_labels
from pin_env.registry import ENV_IDS, MULTI_AGENT_ENV_IDS, register_envs, register_multi_agent_envs
from pin_env.scenarios import Scenario, load_scenario, packaged_scenarios, save_scenario

try:  # the one source of the version is pyproject.toml, read back from the installed metadata
    __version__ = _metadata.version("pin-env")
except _metadata.PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"

register_envs()
register_multi_agent_envs()

__all__ = [
    "ENV_IDS",
    "MULTI_AGENT_ENV_IDS",
    "AssumptionWarning",
    "PinEnvError",
    "Pinning",
    "Ranking",
    "Scenario",
    "SwitchedSystem",
    "ValidationError",
    "__version__",
    "best_pinning_set",
    "label_scenarios",
    "load_scenario",
    "log_spectral_radius",
    "monodromy",
    "optimal_gain",
    "packaged_scenarios",
    "rank_pinnings",
    "save_scenario",
    "segment_matrices",
    "spectral_radius",
    "sync_speed",
    "sync_speeds",
    "write_labels",
]
