"""The average system (T -> 0): L_av, b̄, the average winner, and the limit of the exact b."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_system

from pin_env.core.average import average_best, average_generator, average_speed, average_speeds
from pin_env.core.ranking import rank_pinnings
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario

PACKAGED = ["paper-system-1", "paper-system-2", "paper-threshold-example"]


def kron_average_speed(system: SwitchedSystem, w: np.ndarray) -> float:
    """b̄ written from the paper's definition: max Re eig of I ⊗ A - (r Σ f_k L_k + W) ⊗ Λ."""
    N = system.num_nodes
    L_av = sum(f * L for f, L in zip(system.dwell, system.laplacians, strict=True))
    D = np.kron(np.eye(N), system.A) - np.kron(system.r * L_av + np.diag(w), system.coupling)
    return float(np.linalg.eigvals(D).real.max())


def test_threshold_example_average_winner_is_paper_node_3():
    system = load_scenario("paper-threshold-example").system
    best, b = average_best(system, [5.0])
    assert best == Pinning.single(2, 5.0)  # the paper's node 3
    bbar = average_speeds(system, [5.0])[:, 0]
    expected = [kron_average_speed(system, 5.0 * np.eye(4)[i]) for i in range(4)]
    np.testing.assert_allclose(bbar, expected, rtol=0, atol=1e-12)
    assert b == pytest.approx(bbar.min(), abs=0)
    assert np.argsort(bbar).tolist() == [2, 1, 0, 3]


@pytest.mark.parametrize("name", PACKAGED)
def test_exact_speed_tends_to_the_average_speed(name):
    """|b(T = 1e-4) - b̄| < 1e-3 for every node, and the winner at T -> 0 is the average winner."""
    system = load_scenario(name).system
    bbar = average_speeds(system, [5.0])[:, 0]
    ranking = rank_pinnings(system, 1e-4, [5.0])
    assert np.max(np.abs(ranking.speeds[:, 0] - bbar)) < 1e-3
    assert ranking.best == average_best(system, [5.0])[0]


@pytest.mark.parametrize("coupling_scale", [None, 1.0, 2.5, -0.7])
def test_fast_path_and_general_path_agree_with_the_definition(coupling_scale):
    rng = np.random.default_rng(7)
    system = random_system(rng, N=5, n=2, p=3)
    if coupling_scale is not None:  # Λ = c I takes the N x N path
        system = SwitchedSystem(
            system.A, coupling_scale * np.eye(2), system.r, system.laplacians, system.dwell, check_assumption=False
        )
        assert system.coupling_scalar == coupling_scale
    gains = [0.5, 3.0]
    got = average_speeds(system, gains, nodes=[0, 3, 4])
    for a, node in enumerate([0, 3, 4]):
        for g, gain in enumerate(gains):
            w = np.zeros(5)
            w[node] = gain
            assert got[a, g] == pytest.approx(kron_average_speed(system, w), abs=1e-11)
            assert average_speed(system, Pinning.single(node, gain)) == pytest.approx(got[a, g], abs=1e-12)


def test_average_generator_uses_the_average_laplacian():
    system = load_scenario("paper-threshold-example").system
    D = average_generator(system, Pinning.single(1, 5.0))
    L_av = np.mean(system.laplacians, axis=0)
    np.testing.assert_allclose(system.average_laplacian, L_av, atol=1e-15)
    W = np.diag([0.0, 5.0, 0.0, 0.0])
    np.testing.assert_allclose(D, np.kron(np.eye(4), system.A) - np.kron(L_av + W, system.coupling), atol=1e-14)


def test_ties_go_to_the_lowest_node():
    # nodes 0 and 1 play symmetric roles in every topology
    adj = [[[0, 0, 1], [0, 0, 1], [0, 0, 0]], [[0, 1, 0], [1, 0, 0], [1, 1, 0]]]
    system = SwitchedSystem.from_adjacency(adj, A=[[0.1]], coupling=[[1.0]])
    bbar = average_speeds(system, [2.0])[:, 0]
    assert bbar[0] == pytest.approx(bbar[1], abs=1e-14)
    best, _ = average_best(system, [2.0])
    assert best.nodes != (1,)  # node 1 ties with node 0, which comes first


def test_bad_gains_and_nodes_are_named():
    system = load_scenario("paper-system-1").system
    with pytest.raises(ValidationError, match="gains"):
        average_speeds(system, [-1.0])
    with pytest.raises(ValidationError, match="nodes"):
        average_speeds(system, [5.0], nodes=[7])
