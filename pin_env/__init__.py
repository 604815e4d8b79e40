"""pin_env: which node to pin, with what gain, so a periodically switched multi-agent
system synchronizes fastest.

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
from pin_env.scenarios import Scenario, load_scenario, packaged_scenarios, save_scenario

try:  # the one source of the version is pyproject.toml, read back from the installed metadata
    __version__ = _metadata.version("pin-env")
except _metadata.PackageNotFoundError:  # a checkout that was never installed
    __version__ = "0+unknown"


def _register_envs() -> None:
    """Register the Gymnasium IDs (idempotent: an ID already in the registry is left alone)."""
    import gymnasium

    # Entry points are strings: registering imports no environment module.
    for env_id, entry_point in (
        ("pin_env/Pinning-v0", "pin_env.envs.pinning:PinningEnv"),
        ("pin_env/PinningBudget-v0", "pin_env.envs.budget:PinningBudgetEnv"),
        ("pin_env/PinningContinuous-v0", "pin_env.envs.continuous:PinningContinuousEnv"),
        # a PettingZoo env: gym.make of its id says so and points to pettingzoo.make
        ("pin_env/multi_pinning-v0", "pin_env.envs.common:not_a_gymnasium_env"),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


#: (PettingZoo env type, id, entry point) of the multi-agent environments.
MULTI_AGENT_ENV_IDS = (
    ("parallel", "pin_env/multi_pinning-v0", "pin_env.envs.multi_pinning:parallel_env"),
    ("aec", "pin_env/multi_pinning-v0", "pin_env.envs.multi_pinning:env"),
)


def _register_multi_agent_envs() -> None:
    """Register the PettingZoo IDs in PettingZoo's registry, if there is one (idempotent).

    PettingZoo is optional: without it, or with a PettingZoo older than 1.27 (which has
    no ``pettingzoo.register``), nothing is registered and pin_env imports as usual; the
    module factories (``pin_env.envs.multi_pinning.parallel_env`` / ``env``) need no registry.
    """
    try:
        import pettingzoo
    except ImportError:
        return
    register = getattr(pettingzoo, "register", None)
    registries = {
        "parallel": getattr(pettingzoo, "parallel_registry", None),
        "aec": getattr(pettingzoo, "aec_registry", None),
    }
    if register is None or any(r is None for r in registries.values()):
        return
    for env_type, env_id, entry_point in MULTI_AGENT_ENV_IDS:
        if env_id not in registries[env_type]:
            register(env_type, env_id, entry_point=entry_point)


_register_envs()
_register_multi_agent_envs()

__all__ = [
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
