"""Build an agent by name: a registered agent (the oracle, a heuristic) or a shipped model.

Examples
--------
>>> from pin_env.agents import make_agent
>>> make_agent("oracle")
OracleAgent()
"""

from __future__ import annotations

from pin_env.checks import short_repr
from pin_env.errors import ValidationError
from pin_env.models import model_names, shipped_model

from . import heuristics, oracle  # noqa: F401  (they register the named agents)
from .base import Agent, agent_class, registered_agents
from .graph import GraphNetAgent
from .policy import PolicyAgent

__all__ = ["load_shipped", "make_agent"]


def load_shipped(name: str, **kwargs) -> Agent:
    """Return a shipped model (:mod:`pin_env.models`) as an agent.

    Parameters
    ----------
    name : str
        A shipped model's name (``pin-env models`` lists them).
    **kwargs
        Passed to :class:`~pin_env.agents.graph.GraphNetAgent` (a ``model.pt``) or
        :meth:`PolicyAgent.load <pin_env.agents.policy.PolicyAgent.load>` (an SB3 ``model.zip``).

    Returns
    -------
    Agent
        Named ``name``.
    """
    model = shipped_model(name, "agent")
    kwargs.setdefault("name", name)
    if model.path.suffix == ".pt":
        return GraphNetAgent(model.path, **kwargs)
    if model.env == "pin_env/multi_pinning-v0":
        raise ValidationError(
            "agent",
            repr(name),
            "a single-pin model (this SB3 policy plays the k controllers of multi_pinning-v0: "
            "pin-env evaluate --pair-policy takes it)",
        )
    return PolicyAgent.load(model.path, **kwargs)


def make_agent(name: str, **kwargs) -> Agent:
    """Build an agent by name.

    Parameters
    ----------
    name : str
        A registered agent (``"oracle"``, ``"out_degree"``, ...; :func:`registered_agents`) or a shipped
        model (``"gnn-n10"``, ...; :func:`pin_env.models.model_names`).
    **kwargs
        The agent's keyword arguments.

    Returns
    -------
    Agent

    Raises
    ------
    ValidationError
        If ``name`` is neither.
    """
    cls = agent_class(name)
    if cls is not None:
        return cls(**kwargs)
    if isinstance(name, str) and name in model_names():
        return load_shipped(name, **kwargs)
    raise ValidationError("agent", short_repr(name), f"one of {registered_agents()} or a shipped model {model_names()}")
