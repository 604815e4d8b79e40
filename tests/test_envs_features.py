"""Observation features: the average-system speeds b̄_i and the observation bounds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from pin_env.core import Pinning, SwitchedSystem, sync_speeds
from pin_env.core.average import average_speed, average_speeds_of
from pin_env.scenarios import generate_scenario, load_scenario


def brute_force_average_speed(system: SwitchedSystem, w: np.ndarray) -> float:
    """max Re eig(I ⊗ A − (r L_av + W) ⊗ Λ), built with numpy.kron directly."""
    N = system.num_nodes
    M = np.kron(np.eye(N), system.A) - np.kron(system.r * system.average_laplacian + np.diag(w), system.coupling)
    return float(np.linalg.eigvals(M).real.max())


@pytest.mark.parametrize("name", ["paper-system-1", "paper-system-2", "paper-threshold-example"])
def test_average_speeds_match_brute_force(name):
    system = load_scenario(name).system
    w = np.vstack([np.eye(4) * 5.0, np.eye(4) * 0.5, np.zeros((1, 4)), np.full((1, 4), 2.0)])
    expected = [brute_force_average_speed(system, row) for row in w]
    np.testing.assert_allclose(average_speeds_of(system, w), expected, rtol=1e-10, atol=1e-12)
    assert average_speed(system, Pinning.single(2, 5.0)) == pytest.approx(expected[2], rel=1e-10)


def test_average_speed_fast_path_with_scalar_coupling_matches_brute_force():
    sc = generate_scenario(
        {"family": "erdos_renyi", "num_nodes": 6, "coupling": [[2.5, 0], [0, 2.5]], "weights": [0.5, 2.0]},
        np.random.default_rng(3),
    )
    assert sc.system.coupling_scalar == 2.5
    w = np.eye(6) * 3.0
    np.testing.assert_allclose(
        average_speeds_of(sc.system, w), [brute_force_average_speed(sc.system, r) for r in w], rtol=1e-10
    )


def test_average_system_is_the_fast_switching_limit():
    """b(T) → b̄ as T → 0 (the paper's Theorem 2)."""
    system = load_scenario("paper-threshold-example").system
    w = np.eye(4) * 5.0
    np.testing.assert_allclose(sync_speeds(system, w, 1e-4), average_speeds_of(system, w), atol=1e-3)


@pytest.mark.parametrize(
    "spec",
    [
        {
            "family": "barabasi_albert",
            "num_nodes": [4, 9],
            "weights": [0.1, 4.0],
            "r": {"uniform": [0.2, 3.0]},
            "A": {"max_re_eig": 1.0, "scale": 3.0},
            "coupling": {"min_re_eig": 0.1, "scale": 2.0},
            "state_dim": 3,
            "gains": [0.0, 20.0],
            "period": {"log_uniform": [0.05, 50.0]},
        },
        {
            "family": "complete",
            "num_nodes": 5,
            "weights": 3.0,
            "coupling": "paper-threshold",
            "gains": [50.0],
            "dwell": {"dirichlet": 0.3},
        },
    ],
)
def test_observations_stay_inside_the_finite_bounds(spec):
    for env_id in ("pin_env/Pinning-v0", "pin_env/PinningBudget-v0"):
        env = gym.make(env_id, scenario=spec, pool_size=0, observation_format="flat").unwrapped
        space = env.observation_space
        assert space.dtype == np.float32 and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        assert np.all(space.low < space.high)
        for seed in range(15):
            obs, info = env.reset(seed=seed)
            assert obs in space
            action = int(np.flatnonzero(info["action_mask"])[0]) if env_id.endswith("Budget-v0") else np.array([0, 0])
            assert env.step(action)[0] in space


def test_spectral_features_are_average_speeds_and_can_be_switched_off():
    on = gym.make("pin_env/Pinning-v0", scenario="paper-threshold-example", gains=[1.0, 5.0]).unwrapped
    off = gym.make(
        "pin_env/Pinning-v0", scenario="paper-threshold-example", gains=[1.0, 5.0], spectral_features=False
    ).unwrapped
    obs, _ = on.reset(seed=0)
    system = load_scenario("paper-threshold-example").system
    for g, w in enumerate([1.0, 5.0]):
        np.testing.assert_allclose(
            obs[on.layout.node_column_indices(f"avg_speed[{g}]")], average_speeds_of(system, np.eye(4) * w), rtol=1e-6
        )
    assert "avg_speed[0]" not in off.layout.node_columns
    assert off.observation_space.shape[0] == on.observation_space.shape[0] - 2 * 4


def test_dict_observation_parts_match_the_flat_one():
    spec = {"family": "ring", "num_nodes": [4, 6], "num_topologies": 2}
    flat = gym.make("pin_env/PinningBudget-v0", scenario=spec, pool_size=2, max_nodes=7).unwrapped
    parts = gym.make(
        "pin_env/PinningBudget-v0", scenario=spec, pool_size=2, max_nodes=7, observation_format="dict"
    ).unwrapped
    a, _ = flat.reset(seed=4)
    b, info = parts.reset(seed=4)
    node = int(np.flatnonzero(info["action_mask"])[0])
    a, b = flat.step(node)[0], parts.step(node)[0]
    np.testing.assert_array_equal(a, np.concatenate([b["globals"], b["nodes"].ravel(), b["adjacency"].ravel()]))
    assert b["nodes"].shape == (7, flat.layout.num_node_features) and b["adjacency"].shape == (2, 7, 7)
    assert b["nodes"][node, flat.layout.node_columns.index("pinned")] == 1.0
    np.testing.assert_array_equal(b["node_mask"], b["nodes"][:, 0])
