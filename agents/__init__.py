"""Agents that choose a driver node: the exact oracle, classical heuristics, SB3 policies and graph networks.

Every agent implements :class:`pin_env.agents.base.Agent`: ``select(system, period, gains) -> Pinning``,
so the evaluation harness (:mod:`pin_env.evaluation`) treats them all the same way. The source folder is
the checkout's top-level ``agents/``; it is installed (wheel and editable install) as ``pin_env.agents``
only, so that one module identity exists: importing the folder as a top-level ``agents`` raises an
ImportError (README, "Packaging: what the wheel contains").
"""

if __name__ != "pin_env.agents":  # the folder imported as a top-level package: a second copy of every class
    raise ImportError(
        f"the agents/ folder is the package pin_env.agents: import pin_env.agents, not {__name__!r}", name=__name__
    )

from .base import Agent, NodeScoreAgent, registered_agents
from .factory import load_shipped, make_agent
from .graph import GraphNetAgent
from .heuristics import (
    BetweennessAgent,
    ClosenessAgent,
    EigenvectorAgent,
    GroundedLaplacianAgent,
    LeftEigenvectorAgent,
    OutDegreeAgent,
    PageRankAgent,
    RandomAgent,
)
from .oracle import AverageSystemAgent, ContinuousOracleAgent, OracleAgent
from .policy import PolicyAgent, agent_action

__all__ = [
    "Agent",
    "AverageSystemAgent",
    "BetweennessAgent",
    "ClosenessAgent",
    "ContinuousOracleAgent",
    "EigenvectorAgent",
    "GraphNetAgent",
    "GroundedLaplacianAgent",
    "LeftEigenvectorAgent",
    "NodeScoreAgent",
    "OracleAgent",
    "OutDegreeAgent",
    "PageRankAgent",
    "PolicyAgent",
    "RandomAgent",
    "agent_action",
    "load_shipped",
    "make_agent",
    "registered_agents",
]
