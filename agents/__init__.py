"""Agents that choose a driver node: the exact oracle, classical heuristics and SB3 policies.

Every agent implements :class:`agents.base.Agent`: ``select(system, period, gains) -> Pinning``,
so the evaluation harness treats them all the same way. This package is used from a checkout
(it is not installed by the pin-env wheel; see the README).
"""

from agents.base import Agent, make_agent, registered_agents
from agents.heuristics import (
    BetweennessAgent,
    ClosenessAgent,
    EigenvectorAgent,
    GroundedLaplacianAgent,
    LeftEigenvectorAgent,
    OutDegreeAgent,
    PageRankAgent,
    RandomAgent,
)
from agents.oracle import AverageSystemAgent, ContinuousOracleAgent, OracleAgent
from agents.policy import PolicyAgent, agent_action

__all__ = [
    "Agent",
    "AverageSystemAgent",
    "BetweennessAgent",
    "ClosenessAgent",
    "ContinuousOracleAgent",
    "EigenvectorAgent",
    "GroundedLaplacianAgent",
    "LeftEigenvectorAgent",
    "OracleAgent",
    "OutDegreeAgent",
    "PageRankAgent",
    "PolicyAgent",
    "RandomAgent",
    "agent_action",
    "make_agent",
    "registered_agents",
]
