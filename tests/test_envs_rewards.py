"""Rewards against the core, the paper's example, and what the observation carries."""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

from pin_env.core import Pinning, SwitchedSystem, best_pinning_set, sync_speed
from pin_env.scenarios import load_scenario

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [5, 7],
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
    "weights": [0.5, 1.5],
    "dwell": {"dirichlet": 3.0},
    "A": {"max_re_eig": 0.2},
    "r": {"uniform": [0.5, 1.5]},
}


def test_paper_system_1_best_action_has_the_largest_reward():
    env = gym.make("pin_env/Pinning-v0", scenario="paper-system-1")
    rewards = []
    for node in range(4):
        env.reset(seed=0)
        rewards.append(env.step(np.array([node, 0]))[1])
    # the paper: b_2 < b_4 < b_3 < 0 < b_1 (1-based), i.e. node 1 is the best driver
    assert int(np.argmax(rewards)) == 1
    assert list(np.argsort(rewards)[::-1]) == [1, 3, 2, 0]
    assert rewards[0] < 0 < rewards[2]
    assert rewards[1] == pytest.approx(-sync_speed(load_scenario("paper-system-1").system, Pinning.single(1, 5.0), 6.0))


@pytest.mark.parametrize("action_format", ["multi_discrete", "discrete"])
def test_reward_is_minus_b_from_the_core_for_every_action(action_format):
    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=0, action_format=action_format).unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        system, T = env.system, env.period
        for node, g in itertools.product(range(system.num_nodes), range(2)):
            env.reset(seed=seed)
            action = np.array([node, g]) if action_format == "multi_discrete" else node * 2 + g
            _, reward, terminated, truncated, info = env.step(action)
            expected = sync_speed(system, Pinning.single(node, SPEC["gains"][g]), T)
            assert reward == pytest.approx(-expected, rel=1e-9, abs=1e-12)
            assert info["speed"] == pytest.approx(expected, rel=1e-9, abs=1e-12)
            assert info["synchronizes"] == (expected < 0)
            assert info["nodes"] == [node] and info["gains"] == [SPEC["gains"][g]]
            assert terminated is True and truncated is False


def test_regret_gain_cost_and_oracle_info():
    kwargs = {"scenario": SPEC, "pool_size": 4, "oracle_in_info": True}
    speed_env = gym.make("pin_env/Pinning-v0", **kwargs)
    regret_env = gym.make("pin_env/Pinning-v0", reward="regret", gain_cost=0.02, **kwargs)
    for seed in range(4):
        _, info0 = speed_env.reset(seed=seed)
        regret_env.reset(seed=seed)
        system, T = speed_env.unwrapped.system, speed_env.unwrapped.period
        b_all = np.array(
            [[sync_speed(system, Pinning.single(i, w), T) for w in SPEC["gains"]] for i in range(system.num_nodes)]
        )
        assert info0["oracle_speed"] == pytest.approx(b_all.min(), rel=1e-9)
        a = np.array([seed % system.num_nodes, seed % 2])
        _, r_speed, _, _, info = speed_env.step(a)
        _, r_regret, _, _, _ = regret_env.step(a)
        best = np.unravel_index(np.argmin(b_all), b_all.shape)
        assert info["oracle_nodes"] == [int(best[0])] and info["oracle_gains"] == [SPEC["gains"][best[1]]]
        w = SPEC["gains"][a[1]]
        assert r_regret == pytest.approx(b_all.min() - b_all[a[0], a[1]] - 0.02 * w, rel=1e-9)
        assert r_speed == pytest.approx(-b_all[a[0], a[1]], rel=1e-9)
    regret_env.reset(seed=0)
    oracle = regret_env.unwrapped._oracle()
    assert regret_env.step(np.array([oracle["nodes"][0], SPEC["gains"].index(oracle["gains"][0])]))[1] == pytest.approx(
        -0.02 * oracle["gains"][0]
    )


def test_observation_carries_everything_the_reward_depends_on():
    """Rebuild the system from the observation alone; the core's b on it is the env's reward."""
    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=0, max_nodes=8).unwrapped
    lay = env.layout
    names = lay.names()
    assert len(names) == env.observation_space.shape[0]
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        value = dict(zip(names, obs.astype(float), strict=True))
        N = int(round(value["globals.num_nodes_frac"] * 8))
        n = 2
        A = [[value[f"globals.A[{i}][{j}]"] for j in range(n)] for i in range(n)]
        coupling = [[value[f"globals.coupling[{i}][{j}]"] for j in range(n)] for i in range(n)]
        dwell = np.array([value[f"globals.dwell[{k}]"] for k in range(3)])
        adj = [[[value[f"adjacency[{k}][{i}][{j}]"] for j in range(N)] for i in range(N)] for k in range(3)]
        T = math.exp(value["globals.log_period"])
        gains = [value[f"globals.gains[{g}]"] for g in range(2)]
        rebuilt = SwitchedSystem.from_adjacency(
            adj, A, coupling, value["globals.r"], dwell / dwell.sum(), check_assumption=False
        )
        _, reward, _, _, _ = env.step(np.array([1, 1]))
        assert reward == pytest.approx(-sync_speed(rebuilt, Pinning.single(1, gains[1]), T), rel=2e-4, abs=1e-5)
        degrees = obs[lay.node_column_indices("in_degree[0]")][:N]
        np.testing.assert_allclose(degrees, np.array(adj[0]).sum(axis=1), rtol=1e-6)


def test_budget_rewards_telescope_to_the_decrease_of_b():
    env = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, k=3, pool_size=0, oracle_in_info=True).unwrapped
    regret = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, k=3, pool_size=0, reward="regret").unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        regret.reset(seed=seed)
        system, T, w = env.system, env.period, env.gain
        assert w == 1.0  # the middle entry (index (G - 1) // 2) of [1, 5]
        picks = [(seed + 2 * i) % system.num_nodes for i in range(3)]
        total = total_regret = 0.0
        for t, node in enumerate(picks):
            _, r, terminated, _, info = env.step(node)
            total += r
            total_regret += regret.step(node)[1]
            b_set = sync_speed(system, Pinning(picks[: t + 1], [w] * (t + 1)), T)
            assert info["speed"] == pytest.approx(b_set, rel=1e-9)
            assert terminated == (t == 2)
        b0 = sync_speed(system, None, T)
        assert total == pytest.approx(b0 - info["speed"], rel=1e-9)
        best = best_pinning_set(system, T, 3, w)
        assert info["oracle_speed"] == pytest.approx(best.speed) and info["oracle_exact"] is np.True_
        assert total_regret == pytest.approx(best.speed - info["speed"], rel=1e-9, abs=1e-12)
        assert total_regret <= 1e-12


def test_budget_regret_return_closes_to_b_star_less_the_costs_of_valid_picks():
    env = gym.make(
        "pin_env/PinningBudget-v0",
        scenario=SPEC,
        k=3,
        pool_size=0,
        reward="regret",
        gain_cost=0.01,
        invalid_action="noop",
        oracle_in_info=True,
    ).unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        first = seed % env.system.num_nodes
        picks = [first, first, (first + 1) % env.system.num_nodes]  # the second pick is invalid (already pinned)
        total = 0.0
        for node in picks:
            _, r, _, _, info = env.step(node)
            total += r
        valid_picks = 2
        expected = info["oracle_speed"] - info["speed"] - valid_picks * 0.01 * env.gain
        assert total == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_budget_on_the_paper_system_prefers_the_best_pair():
    env = gym.make("pin_env/PinningBudget-v0", scenario="paper-system-1", k=2, reward="regret")
    returns = {}
    for pair in itertools.combinations(range(4), 2):
        env.reset(seed=0)
        returns[pair] = env.step(pair[0])[1] + env.step(pair[1])[1]
    best = best_pinning_set(load_scenario("paper-system-1").system, 6.0, 2, 5.0)
    assert max(returns, key=returns.get) == best.pinning.nodes
    assert max(returns.values()) == pytest.approx(0.0, abs=1e-12)


def test_continuous_action_mapping_and_exact_reward():
    env = gym.make("pin_env/PinningContinuous-v0", scenario="paper-system-1", gain_range=[0.5, 50.0]).unwrapped
    system = load_scenario("paper-system-1").system
    for a0, node in [(-1.0, 0), (-0.51, 0), (-0.49, 1), (0.0, 2), (0.49, 2), (0.5, 3), (1.0, 3)]:
        for a1, gain in [(-1.0, 0.5), (0.0, 5.0), (1.0, 50.0), (0.5, 50**0.75 * 0.5**0.25)]:
            env.reset(seed=0)
            _, reward, _, _, info = env.step(np.array([a0, a1], dtype=np.float32))
            assert info["nodes"] == [node]
            assert info["gains"][0] == pytest.approx(gain, rel=1e-6)
            assert reward == pytest.approx(-sync_speed(system, Pinning.single(node, info["gains"][0]), 6.0), rel=1e-9)


def test_continuous_gain_levels_use_the_table_and_regret_is_zero_at_the_oracle():
    env = gym.make(
        "pin_env/PinningContinuous-v0", scenario=SPEC, pool_size=2, gain_levels=5, reward="regret", oracle_in_info=True
    ).unwrapped
    env.reset(seed=0)
    system, T = env.system, env.period
    levels = np.geomspace(0.5, 50.0, 5)
    _, reward, _, _, info = env.step(np.array([0.0, 0.5], dtype=np.float32))
    assert info["gains"][0] == pytest.approx(levels[3])
    b = sync_speed(system, Pinning.single(info["nodes"][0], levels[3]), T)
    assert reward == pytest.approx(info["oracle_speed"] - b, rel=1e-9, abs=1e-12)
    node, gain = info["oracle_nodes"][0], info["oracle_gains"][0]
    env.reset(seed=0)
    a0 = -1 + 2 * (node + 0.5) / system.num_nodes
    a1 = -1 + 2 * int(np.argmin(np.abs(levels - gain))) / 4
    assert env.step(np.array([a0, a1], dtype=np.float32))[1] == pytest.approx(0.0, abs=1e-12)
