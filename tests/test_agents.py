"""Agents: the oracle, heuristics, and the common interface."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from conftest import random_system

import pin_env.agents as agents
from pin_env.agents.base import NodeScoreAgent
from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario

A1 = [[0.32, 0.304], [-0.544, 0.112]]


def test_oracle_picks_node_1_on_the_paper_example_at_T6():
    sc = load_scenario("paper-system-1")
    assert agents.OracleAgent().select(sc.system, 6.0, [5.0]) == Pinning.single(1, 5.0)


def test_continuous_oracle_is_at_least_as_good_as_the_grid_oracle():
    rng = np.random.default_rng(3)
    system = random_system(rng, N=4)
    grid = [0.5, 2.0, 8.0]
    exact = agents.OracleAgent().select(system, 2.0, grid)
    cont = agents.ContinuousOracleAgent(grid=9).select(system, 2.0, grid)
    assert 0.5 <= cont.gains[0] <= 8.0
    assert sync_speed(system, cont, 2.0) <= sync_speed(system, exact, 2.0) + 1e-12


def test_grounded_laplacian_picks_the_hub_of_a_star_at_large_gain():
    star = nx.relabel_nodes(nx.star_graph(6), {0: 4, 4: 0})  # the hub is node 4
    system = SwitchedSystem.from_networkx([star, star], A1, np.eye(2), nodelist=range(7))
    assert agents.GroundedLaplacianAgent().select(system, 1.0, [1000.0]).nodes == (4,)
    # and the exact oracle agrees at that gain
    assert agents.OracleAgent().select(system, 1.0, [1000.0]).nodes == (4,)


def test_left_eigenvector_rule_prefers_the_root_of_a_chain():
    chain = nx.DiGraph([(2, 0), (0, 1), (1, 3)])  # information flows 2 -> 0 -> 1 -> 3: node 2 is the root
    system = SwitchedSystem.from_networkx([chain], A1, np.eye(2), nodelist=range(4))
    scores = agents.LeftEigenvectorAgent().scores(system, 1.0)
    assert int(np.argmax(scores)) == 2
    assert np.allclose(np.delete(scores, 2), 0.0, atol=1e-12)


def test_out_degree_counts_who_listens():
    adj = np.array([[0, 1, 1], [0, 0, 1], [0, 0, 0]], dtype=float)  # nodes 0 and 1 listen to node 2
    system = SwitchedSystem.from_adjacency([adj], A1, np.eye(2))
    np.testing.assert_array_equal(agents.OutDegreeAgent().scores(system, 1.0), [0, 1, 2])
    assert agents.OutDegreeAgent().select(system, 1.0, [1.0, 3.0]) == Pinning.single(2, 3.0)


@pytest.mark.parametrize("name", agents.registered_agents())
def test_every_agent_returns_a_valid_pinning_from_the_grid(name):
    rng = np.random.default_rng(5)
    system = random_system(rng, N=6, density=0.4)
    grid = [1.0, 4.0]
    pin = agents.make_agent(name).select(system, 2.0, grid)
    assert len(pin.nodes) == 1 and 0 <= pin.nodes[0] < 6
    if name != "oracle_continuous":
        assert pin.gains[0] in grid


def test_a_fixed_node_agent_gets_the_regret_computed_independently():
    class NodeZero(NodeScoreAgent):
        def scores(self, system, period):
            s = np.zeros(system.num_nodes)
            s[0] = 1.0
            return s

    rng = np.random.default_rng(8)
    system = random_system(rng, N=5)
    grid = [2.0, 6.0]
    pin = NodeZero().select(system, 3.0, grid)
    assert pin == Pinning.single(0, 6.0)  # the largest gain by default
    b_star = rank_pinnings(system, 3.0, grid).best_speed
    regret = sync_speed(system, pin, 3.0) - b_star
    # independent: brute force over the grid with the public single-candidate function
    brute = min(sync_speed(system, Pinning.single(i, g), 3.0) for i in range(5) for g in grid)
    assert regret == pytest.approx(sync_speed(system, Pinning.single(0, 6.0), 3.0) - brute, abs=1e-12)
    assert regret >= 0


def test_gain_option_and_errors():
    system = random_system(np.random.default_rng(1), N=4)
    assert agents.OutDegreeAgent(gain=1.0).select(system, 1.0, [1.0, 5.0]).gains == (1.0,)
    with pytest.raises(ValidationError, match="gain"):
        agents.OutDegreeAgent(gain=2.0).select(system, 1.0, [1.0, 5.0])
    with pytest.raises(ValidationError, match="agent"):
        agents.make_agent("nope")


def test_random_agent_is_seeded():
    system = random_system(np.random.default_rng(1), N=8)
    a, b = agents.RandomAgent(seed=4), agents.RandomAgent(seed=4)
    picks_a = [a.select(system, 1.0, [1.0]).nodes for _ in range(10)]
    picks_b = [b.select(system, 1.0, [1.0]).nodes for _ in range(10)]
    assert picks_a == picks_b and len(set(picks_a)) > 1


def test_average_system_agent_picks_the_average_winner():
    sc = load_scenario("paper-threshold-example")
    assert agents.AverageSystemAgent().select(sc.system, 1.0, [5.0]) == Pinning.single(2, 5.0)
    # at a tiny period the exact oracle agrees (Theorem 3)
    assert agents.OracleAgent().select(sc.system, 1e-4, [5.0]) == Pinning.single(2, 5.0)


def test_eigenvector_rule_takes_two_nodes_without_arpack():
    """N = 2 (ARPACK needs N ≥ 3; scipy warned, then raised TypeError): a dense Perron vector, no warning."""
    system = SwitchedSystem.from_adjacency([[[0, 1], [3, 0]]], A1, np.eye(2), check_assumption=False)
    scores = agents.make_agent("eigenvector").scores(system, 1.0)
    # reversed flow graph: edge i -> j of weight Adj[i, j]; its Perron vector of M^T with M = Adj
    vals, vecs = np.linalg.eig(np.array([[0.0, 1.0], [3.0, 0.0]]).T)
    v = np.abs(vecs[:, np.argmax(vals.real)].real)
    np.testing.assert_allclose(scores, v / np.linalg.norm(v), rtol=1e-12)


def test_eigenvector_rule_survives_arpack_without_convergence(monkeypatch):
    """ARPACK may not converge (a directed ring: N eigenvalues of modulus 1): the dense solver gives the same."""
    import scipy.sparse.linalg

    rng = np.random.default_rng(4)
    adj = rng.uniform(0.5, 2.0, (1, 6, 6)) * (rng.random((1, 6, 6)) < 0.6) * (1 - np.eye(6))
    adj[0][np.arange(6), (np.arange(6) + 1) % 6] = 1.0  # a ring inside: strongly connected
    system = SwitchedSystem.from_adjacency(adj, A1, np.eye(2))
    expected = agents.make_agent("eigenvector").scores(system, 1.0)

    def no_convergence(*args, **kwargs):
        raise scipy.sparse.linalg.ArpackNoConvergence("no convergence", np.zeros(0), np.zeros((6, 0)))

    monkeypatch.setattr(nx, "eigenvector_centrality_numpy", no_convergence)
    np.testing.assert_allclose(agents.make_agent("eigenvector").scores(system, 1.0), expected, rtol=1e-8)
    ring = nx.cycle_graph(6, create_using=nx.DiGraph)
    ring_system = SwitchedSystem.from_networkx([ring], A1, np.eye(2), nodelist=range(6))
    np.testing.assert_allclose(agents.make_agent("eigenvector").scores(ring_system, 1.0), np.full(6, 6**-0.5))
