"""The environment ids of pin_env and their registration (run when :mod:`pin_env` is imported).

Entry points are strings, so registering imports no environment module (and PettingZoo only if it is
installed).
"""

from __future__ import annotations

__all__ = ["ENV_IDS", "MULTI_AGENT_ENV_IDS", "register_envs", "register_multi_agent_envs"]

#: (id, entry point) of every Gymnasium environment.
ENV_IDS = (
    ("pin_env/Pinning-v0", "pin_env.envs.pinning:PinningEnv"),
    ("pin_env/PinningBudget-v0", "pin_env.envs.budget:PinningBudgetEnv"),
    ("pin_env/PinningContinuous-v0", "pin_env.envs.continuous:PinningContinuousEnv"),
)
#: (PettingZoo env type, id, entry point) of the multi-agent environments.
MULTI_AGENT_ENV_IDS = (
    ("parallel", "pin_env/multi_pinning-v0", "pin_env.envs.multi_pinning:parallel_env"),
    ("aec", "pin_env/multi_pinning-v0", "pin_env.envs.multi_pinning:env"),
)
#: The Gymnasium entry of the PettingZoo id: ``gym.make`` of it says so and points to ``pettingzoo.make``.
NOT_A_GYMNASIUM_ENV = ("pin_env/multi_pinning-v0", "pin_env.envs.common:not_a_gymnasium_env")


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent: an id already in the registry is left alone)."""
    import gymnasium  # imported here: pin_env's core needs no Gymnasium until registration

    for env_id, entry_point in (*ENV_IDS, NOT_A_GYMNASIUM_ENV):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


def register_multi_agent_envs() -> None:
    """Register the PettingZoo ids in PettingZoo's registry, if there is one (idempotent).

    PettingZoo is optional: without it, or with a PettingZoo older than 1.27 (which has
    no ``pettingzoo.register``), nothing is registered and pin_env imports as usual; the
    module factories (``pin_env.envs.multi_pinning.parallel_env`` / ``env``) need no registry.
    """
    try:
        import pettingzoo  # optional extra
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
