"""The PettingZoo multi-controller environment ``pin_env/multi_pinning-v0``.

PettingZoo's own checkers (parallel, AEC, seeds, max_cycles), rewards against the core
and against an independent expm computation, the best joint pinning against the core's
exact best pair, registration (and importing pin_env without PettingZoo), and SB3
training through SuperSuit.
"""

from __future__ import annotations

import functools
import itertools
import os
import pickle
import subprocess
import sys
import types
import warnings
from pathlib import Path

import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")

from conftest import brute_force_speed  # noqa: E402
from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    seed_test,
)

import pin_env  # noqa: E402
from pin_env.core.ranking import best_pinning_set, rank_pinnings  # noqa: E402
from pin_env.core.speed import sync_speed, sync_speeds  # noqa: E402
from pin_env.core.system import Pinning  # noqa: E402
from pin_env.envs import multi_pinning as mp  # noqa: E402
from pin_env.errors import PinEnvError, ValidationError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 6,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
SPEC8 = {
    "family": "erdos_renyi",
    "num_nodes": 8,
    "num_topologies": 3,
    "edge_prob": 0.35,
    "period": {"log_uniform": [0.5, 8.0]},
}
RANGE_SPEC = dict(SPEC, num_nodes=[4, 7])
ID = "pin_env/multi_pinning-v0"


@pytest.fixture(autouse=True)
def one_blas_thread():
    """The core's batched kernels on small matrices are many times slower with a BLAS thread pool."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def joint_actions(env: mp.MultiPinningEnv, flat_actions) -> dict:
    return dict(zip(env.possible_agents, (int(a) for a in flat_actions), strict=True))


# --- PettingZoo's checkers ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"rounds": 3},
        {"rounds": 2, "action_format": "multi_discrete", "num_controllers": 3},
        {"observation_format": "dict", "rounds": 2},
        {"scenario": RANGE_SPEC, "num_controllers": 3},
    ],
    ids=["one-shot", "rounds", "multi-discrete", "dict", "padded"],
)
def test_parallel_api_test(kwargs):
    kwargs = {"scenario": SPEC, "pool_size": 8, **kwargs}
    parallel_api_test(mp.parallel_env(**kwargs), num_cycles=50)


@pytest.mark.parametrize("kwargs", [{}, {"rounds": 3, "num_controllers": 3}, {"scenario": RANGE_SPEC}])
def test_parallel_seed_test(kwargs):
    kwargs = {"scenario": SPEC, "pool_size": 8, **kwargs}
    parallel_seed_test(functools.partial(mp.parallel_env, **kwargs))


@pytest.mark.parametrize("kwargs", [{}, {"rounds": 3}, {"scenario": RANGE_SPEC, "num_controllers": 3}])
def test_api_test_and_seed_test_on_the_aec_form(kwargs):
    kwargs = {"scenario": SPEC, "pool_size": 8, **kwargs}
    api_test(mp.env(**kwargs), num_cycles=50)
    seed_test(functools.partial(mp.env, **kwargs), num_cycles=20)


def test_api_test_with_multi_discrete_warns_only_about_the_action_space_class():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        api_test(mp.env(SPEC, pool_size=4, action_format="multi_discrete"), num_cycles=10)
    messages = {str(w.message) for w in caught}
    assert messages == {
        "Action space for each agent probably should be gymnasium.spaces.box or gymnasium.spaces.discrete"
    }


def test_max_cycles_test_with_enough_rounds():
    # max_cycles_test needs episodes longer than max_cycles = 4 rounds; the one-shot default
    # (rounds=1) always ends after one round, so the layout allows it only with rounds > 4.
    module = types.SimpleNamespace(
        parallel_env=functools.partial(mp.parallel_env, SPEC, rounds=10, pool_size=4),
        env=functools.partial(mp.env, SPEC, rounds=10, pool_size=4),
    )
    max_cycles_test(module)


def test_env_wraps_raw_env_with_pettingzoos_wrappers():
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper
    from pettingzoo.utils.wrappers import AssertOutOfBoundsWrapper, OrderEnforcingWrapper

    aec = mp.env(SPEC, pool_size=4)
    assert isinstance(aec, OrderEnforcingWrapper)
    assert isinstance(aec.env, AssertOutOfBoundsWrapper)
    raw = mp.raw_env(SPEC, pool_size=4)
    assert isinstance(raw, OrderEnforcingWrapper) and isinstance(raw.env, parallel_to_aec_wrapper)
    assert isinstance(aec.unwrapped, mp.MultiPinningEnv)
    aec.reset(seed=0)
    with pytest.raises(AssertionError, match="action is not in action space"):
        aec.step(10_000)


# --- spaces and observations ------------------------------------------------------------------------------
def test_spaces_are_cached_identical_for_every_agent_and_carry_the_gymnasium_layout():
    from gymnasium.envs.registration import make as gym_make

    env = mp.parallel_env(SPEC, num_controllers=3, pool_size=4)
    single = gym_make("pin_env/Pinning-v0", scenario=SPEC, pool_size=4, action_format="discrete").unwrapped
    first = env.possible_agents[0]
    assert env.possible_agents == ["controller_0", "controller_1", "controller_2"]
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.observation_space(a) == env.observation_space(first)
        assert env.action_space(a) == single.action_space
    assert env.observation_space(first).shape == (single.observation_space.shape[0] + 3,)
    assert env.observation_names()[:-3] == single.layout.names()
    obs, _ = env.reset(seed=3)
    single_obs, _ = single.reset(seed=3)  # the same seed draws the same scenario
    for j, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(obs[a][:-3], single_obs)
        np.testing.assert_array_equal(obs[a][-3:], np.eye(3)[j])
        assert env.observation_space(a).contains(obs[a])
    assert env.state_space.contains(env.state())
    np.testing.assert_array_equal(env.state(), single_obs)


def test_dict_observations_add_the_agent_id():
    env = mp.parallel_env(SPEC, pool_size=4, observation_format="dict", rounds=2)
    obs, _ = env.reset(seed=0)
    for j, a in enumerate(env.possible_agents):
        assert set(obs[a]) == {
            "globals",
            "nodes",
            "adjacency",
            "node_mask",
            "topology_mask",
            "dwell",
            "A",
            "coupling",
            "gains",
            "agent_id",
        }
        np.testing.assert_array_equal(obs[a]["agent_id"], np.eye(2)[j])
        assert env.observation_space(a).contains(obs[a])
    assert env.state_space.contains(env.state())


def test_seeding_uses_gymnasium_np_random():
    from gymnasium.utils import seeding

    env = mp.parallel_env(SPEC, pool_size=4)
    env.reset(seed=7)
    assert env.np_random_seed == 7
    ref, _ = seeding.np_random(7)
    assert env.np_random.bit_generator.state != ref.bit_generator.state  # it has drawn the scenario
    a, _ = env.reset(seed=11)
    b, _ = mp.parallel_env(SPEC, pool_size=4).reset(seed=11)
    for agent in env.possible_agents:
        np.testing.assert_array_equal(a[agent], b[agent])


def test_packaged_scenarios_and_padding():
    for name in pin_env.packaged_scenarios():
        kwargs = {"period": 3.0} if name == "paper-threshold-example" else {}
        env = mp.parallel_env(name, **kwargs)
        obs, infos = env.reset(seed=0)
        assert infos["controller_0"]["num_nodes"] == env.system.num_nodes
    env = mp.parallel_env(RANGE_SPEC, pool_size=8)
    for seed in range(5):
        _, infos = env.reset(seed=seed)
        N, G = infos["controller_0"]["num_nodes"], len(env.gains)
        expected = np.repeat(np.arange(env.max_nodes) < N, G)
        np.testing.assert_array_equal(infos["controller_1"]["action_mask"], expected.astype(np.int8))
        np.testing.assert_array_equal(env.action_masks("controller_1"), expected)


# --- rewards ------------------------------------------------------------------------------------------------
def test_reward_is_minus_b_of_the_joint_pinning_from_the_core():
    env = mp.parallel_env(SPEC, num_controllers=3, pool_size=8)
    rng = np.random.default_rng(0)
    G = len(env.gains)
    for seed in range(6):
        env.reset(seed=seed)
        system, T, N = env.system, env.period, env.system.num_nodes
        flat = rng.integers(N * G, size=3)
        if seed % 2:  # two controllers on one node, other gains
            flat[1] = (flat[0] // G) * G + (G - 1 - flat[0] % G)
        actions = joint_actions(env, flat)
        _, rewards, terminations, truncations, infos = env.step(actions)
        nodes = [int(a) // G for a in flat]
        gains = [env.gains[int(a) % G] for a in flat]
        b = sync_speed(system, Pinning(nodes, gains), T)  # Pinning adds the gains of a repeated node
        info = infos["controller_2"]
        assert info["nodes"] == nodes and info["gains"] == gains
        assert info["speed"] == pytest.approx(b, rel=1e-10, abs=1e-12)
        w = np.zeros(N)
        np.add.at(w, nodes, gains)
        assert info["speed"] == pytest.approx(brute_force_speed(system, w, T), rel=1e-6, abs=1e-9)
        for a in env.possible_agents:
            assert rewards[a] == pytest.approx(-b, rel=1e-10, abs=1e-12)
            assert terminations[a] is True and truncations[a] is False
        assert env.agents == []


def test_choices_on_the_same_node_add_their_gains():
    env = mp.parallel_env("paper-system-1", gains=[2.0, 3.0])
    env.reset(seed=0)
    _, rewards, *_ = env.step({"controller_0": 1 * 2 + 0, "controller_1": 1 * 2 + 1})  # node 1, w = 2 and 3
    single = rank_pinnings(env.system, env.period, [5.0], nodes=[1]).speeds[0, 0]
    assert rewards["controller_0"] == pytest.approx(-single, rel=1e-10)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_cores_exact_best_pair_gets_the_highest_reward(seed):
    """k = 2, one gain w, 8 nodes: every joint action through the env against the core.

    The joint actions are the pairs {i, j} of distinct nodes (best_pinning_set enumerates
    them exactly) and the doubled pins i = j, gain 2w (rank_pinnings at 2w).
    """
    w = 5.0
    env = mp.parallel_env(SPEC8, gains=[w], pool_size=4)
    env.reset(seed=seed)
    system, T, N = env.system, env.period, env.system.num_nodes
    assert N == 8
    rewards = np.empty((N, N))
    for i, j in itertools.product(range(N), repeat=2):
        env.reset(seed=seed)
        rewards[i, j] = env.step({"controller_0": i, "controller_1": j})[1]["controller_0"]
    np.testing.assert_allclose(rewards, rewards.T, rtol=1e-12)
    best_pair = best_pinning_set(system, T, 2, w)
    assert best_pair.exact
    i, j = best_pair.pinning.nodes
    off_diagonal = rewards[~np.eye(N, dtype=bool)]
    assert rewards[i, j] == pytest.approx(off_diagonal.max(), rel=1e-10)
    assert rewards[i, j] == pytest.approx(-best_pair.speed, rel=1e-10)
    doubled = rank_pinnings(system, T, [2 * w])
    np.testing.assert_allclose(np.diag(rewards), -doubled.speeds[:, 0], rtol=1e-10)
    assert rewards.max() == pytest.approx(-min(best_pair.speed, doubled.best_speed), rel=1e-10)
    oracle = env.joint_oracle()
    assert oracle["speed"] == pytest.approx(-rewards.max(), rel=1e-10)
    assert oracle["evaluated"] == N * (N + 1) // 2


@pytest.mark.parametrize("seed", [3, 4])
def test_best_joint_action_over_pairs_and_gains_by_exhaustive_enumeration(seed):
    gains = [1.0, 4.0]
    env = mp.parallel_env(SPEC8, gains=gains, pool_size=4)
    env.reset(seed=seed)
    system, T, N, G = env.system, env.period, env.system.num_nodes, len(gains)
    choices = [(i, g) for i in range(N) for g in range(G)]
    pinnings = [Pinning((a[0], b[0]), (gains[a[1]], gains[b[1]])) for a, b in itertools.product(choices, repeat=2)]
    core = sync_speeds(system, pinnings, T).reshape(N * G, N * G)
    rewards = np.empty((N * G, N * G))
    for a, b in itertools.product(range(N * G), repeat=2):
        env.reset(seed=seed)
        rewards[a, b] = env.step({"controller_0": a, "controller_1": b})[1]["controller_1"]
    np.testing.assert_allclose(rewards, -core, rtol=1e-10, atol=1e-12)
    oracle = env.joint_oracle()
    assert oracle["speed"] == pytest.approx(core.min(), rel=1e-10)
    a, b = (n * G + g for n, g in zip(oracle["nodes"], oracle["gain_indices"], strict=True))
    assert rewards[a, b] == pytest.approx(rewards.max(), rel=1e-12)


def test_precomputed_and_lazy_joint_speeds_agree():
    lazy = mp.parallel_env(SPEC, num_controllers=3, pool_size=4, precompute=False)
    eager = mp.parallel_env(SPEC, num_controllers=3, pool_size=4, precompute=True)
    rng = np.random.default_rng(3)
    for seed in range(8):
        actions = joint_actions(lazy, rng.integers(6 * 2, size=3))
        lazy.reset(seed=seed)
        eager.reset(seed=seed)
        a, b = lazy.step(actions)[1], eager.step(actions)[1]
        assert a["controller_0"] == pytest.approx(b["controller_0"], rel=1e-10, abs=1e-13)
    with pytest.raises(ValidationError, match="^precompute: .*joint pinnings"):
        mp.parallel_env(SPEC, precompute=True, num_controllers=10)


def test_gain_costs_own_and_team():
    gains = [1.0, 5.0]
    for mode in ("own", "team"):
        env = mp.parallel_env(SPEC, gain_cost=0.01, gain_cost_mode=mode, pool_size=4)
        env.reset(seed=1)
        _, rewards, _, _, infos = env.step({"controller_0": 0 * 2 + 0, "controller_1": 3 * 2 + 1})
        b = infos["controller_0"]["speed"]
        if mode == "own":
            assert rewards["controller_0"] == pytest.approx(-b - 0.01 * gains[0])
            assert rewards["controller_1"] == pytest.approx(-b - 0.01 * gains[1])
        else:
            for a in env.possible_agents:
                assert rewards[a] == pytest.approx(-b - 0.01 * sum(gains))


def test_regret_and_oracle_in_info():
    env = mp.parallel_env(SPEC, reward="regret", oracle_in_info=True, pool_size=4)
    _, infos = env.reset(seed=2)
    oracle = infos["controller_0"]
    G = len(env.gains)
    best = {
        a: n * G + env.gains.index(g)
        for a, n, g in zip(env.possible_agents, oracle["oracle_nodes"], oracle["oracle_gains"], strict=True)
    }
    _, rewards, _, _, infos = env.step(best)
    assert rewards["controller_0"] == pytest.approx(0.0, abs=1e-12)
    assert infos["controller_0"]["speed"] == pytest.approx(oracle["oracle_speed"], rel=1e-12)
    rng = np.random.default_rng(1)
    for _ in range(10):
        env.reset(seed=2)
        _, rewards, *_ = env.step(joint_actions(env, rng.integers(6 * G, size=2)))
        assert rewards["controller_0"] <= 1e-12
    with pytest.raises(ValidationError, match="reward: .*joint pinnings"):
        mp.parallel_env(SPEC, reward="regret", num_controllers=12)


def test_rounds_move_pins_and_the_return_is_the_last_potential():
    env = mp.parallel_env(SPEC, rounds=3, gain_cost=0.02, pool_size=4)
    obs, _ = env.reset(seed=5)
    layout = env.layout
    left = layout.global_index("rounds_left")
    pinned = layout.node_column_indices("pinned_gain")
    own = layout.node_column_indices("own_gain")
    assert obs["controller_0"][left] == 1.0 and not obs["controller_0"][pinned].any()
    G = len(env.gains)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    plan = [(0, 3), (2, 3), (2, 2)]  # node choices per round; gain index 1 (w = 5)
    for t, (n0, n1) in enumerate(plan, start=1):
        obs, rewards, terminations, truncations, infos = env.step(
            {"controller_0": n0 * G + 1, "controller_1": n1 * G + 1}
        )
        for a in env.possible_agents:
            returns[a] += rewards[a]
        assert infos["controller_0"]["round"] == t
        assert terminations["controller_0"] is (t == 3) and truncations["controller_0"] is False
        o0 = obs["controller_0"]
        assert o0[left] == pytest.approx((3 - t) / 3)
        expected = np.zeros(env.max_nodes)
        expected[n0] += 0.5
        expected[n1] += 0.5  # w / (k · max gain) each
        np.testing.assert_allclose(o0[pinned], expected)
        assert o0[own][n0] == 1.0 and o0[own].sum() == 1.0
    b_final = sync_speed(env.system, Pinning((2, 2), (5.0, 5.0)), env.period)
    for a in env.possible_agents:
        assert returns[a] == pytest.approx(-b_final - 0.02 * 5.0, rel=1e-10)


def test_max_cycles_truncates_before_the_last_round():
    env = mp.parallel_env(SPEC, rounds=5, max_cycles=2, pool_size=4)
    env.reset(seed=0)
    for _ in range(2):
        _, _, terminations, truncations, _ = env.step({"controller_0": 0, "controller_1": 1})
    assert truncations == {"controller_0": True, "controller_1": True}
    assert terminations == {"controller_0": False, "controller_1": False}
    assert env.agents == []


# --- bad input ------------------------------------------------------------------------------------------------
def test_invalid_actions_and_calls():
    env = mp.parallel_env(RANGE_SPEC, pool_size=8)
    with pytest.raises(PinEnvError, match="before reset"):
        env.step({})
    for seed in range(20):
        _, infos = env.reset(seed=seed)
        if infos["controller_0"]["num_nodes"] < env.max_nodes:
            break
    N, G = infos["controller_0"]["num_nodes"], len(env.gains)
    _, rewards, _, _, infos = env.step({"controller_0": N * G, "controller_1": 0})  # padded node: no-op
    assert infos["controller_0"]["valid"] is False and infos["controller_0"]["node"] is None
    assert infos["controller_1"]["nodes"] == [0]
    b = sync_speed(env.system, Pinning.single(0, env.gains[0]), env.period)
    assert rewards["controller_0"] == pytest.approx(-b, rel=1e-10)
    with pytest.raises(PinEnvError, match="after the episode ended"):
        env.step({"controller_0": 0, "controller_1": 0})
    env.reset(seed=seed)
    with pytest.raises(ValidationError, match="actions: .*one action for each"):
        env.step({"controller_0": 0})
    with pytest.raises(ValidationError, match=r"actions\['controller_1'\]: got 99"):
        env.step({"controller_0": 0, "controller_1": 99})
    with pytest.raises(ValidationError, match=r"actions\['controller_1'\]"):
        env.step({"controller_0": 0, "controller_1": 1.5})
    raising = mp.parallel_env(RANGE_SPEC, pool_size=8, invalid_action="raise")
    raising.reset(seed=seed)
    with pytest.raises(ValidationError, match="a real node"):
        raising.step({"controller_0": N * G, "controller_1": 0})
    with pytest.raises(ValidationError, match="options"):
        env.reset(options=3)
    for kwargs, field in [
        ({"num_controllers": 0}, "num_controllers"),
        ({"rounds": 0}, "rounds"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"action_format": "box"}, "action_format"),
        ({"gain_cost_mode": "x"}, "gain_cost_mode"),
        ({"reward": "time"}, "reward"),
        ({"precompute": "yes"}, "precompute"),
        ({"scenario": dict(SPEC, num_nodes=1)}, "scenario.num_nodes"),
    ]:
        with pytest.raises(ValidationError, match=f"^{field}: "):
            mp.parallel_env(**{"scenario": SPEC, **kwargs})


def test_multi_discrete_actions_and_masks():
    env = mp.parallel_env(RANGE_SPEC, action_format="multi_discrete", pool_size=8)
    _, infos = env.reset(seed=0)
    node_mask, gain_mask = infos["controller_0"]["action_mask"]
    N = infos["controller_0"]["num_nodes"]
    np.testing.assert_array_equal(node_mask, (np.arange(env.max_nodes) < N).astype(np.int8))
    np.testing.assert_array_equal(gain_mask, np.ones(2, dtype=np.int8))
    np.testing.assert_array_equal(env.action_masks("controller_0"), np.concatenate([node_mask, gain_mask]) == 1)
    _, _, _, _, infos = env.step({"controller_0": np.array([1, 1]), "controller_1": np.array([1, 0])})
    assert infos["controller_0"]["nodes"] == [1, 1] and infos["controller_0"]["gains"] == [5.0, 1.0]


# --- rendering, pickling ---------------------------------------------------------------------------------------
def test_render_and_pickle():
    env = mp.parallel_env(SPEC, pool_size=4, render_mode="ansi")
    env.reset(seed=0)
    env.step({"controller_0": 0, "controller_1": 3})
    text = env.render()
    assert text.startswith("MultiPinningEnv: ")
    assert "controller_0: node 0, w = 1" in text and "controller_1: node 1, w = 5" in text
    rgb = mp.parallel_env(SPEC, pool_size=4, render_mode="rgb_array")
    rgb.reset(seed=0)
    image = rgb.render()
    assert image.ndim == 3 and image.shape[2] == 3
    fresh = mp.parallel_env(SPEC, pool_size=4)
    fresh.reset(seed=4)
    copy = pickle.loads(pickle.dumps(fresh))
    a = fresh.step({"controller_0": 2, "controller_1": 5})
    b = copy.step({"controller_0": 2, "controller_1": 5})
    assert a[1] == b[1]


# --- registration ------------------------------------------------------------------------------------------------
def test_registered_in_pettingzoos_registry_idempotently():
    assert ID in pettingzoo.parallel_registry and ID in pettingzoo.aec_registry
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pin_env.registry.register_multi_agent_envs()  # registering again would warn "Overriding environment"
    par = pettingzoo.make("parallel", ID, scenario="paper-system-1")
    assert isinstance(par, mp.MultiPinningEnv)
    aec = pettingzoo.make("aec", ID, scenario="paper-system-1", rounds=10, max_cycles=3)
    assert isinstance(aec.unwrapped, mp.MultiPinningEnv) and aec.unwrapped.max_cycles == 3
    parallel_api_test(pettingzoo.make("parallel", ID, scenario=SPEC, pool_size=4), num_cycles=10)


def run_python(code: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120
    )


def test_pin_env_imports_without_pettingzoo():
    code = (
        "import sys\n"
        "sys.modules['pettingzoo'] = None  # any 'import pettingzoo' now raises ImportError\n"
        "import pin_env, pin_env.envs, gymnasium as gym\n"
        "env = gym.make('pin_env/Pinning-v0', scenario='paper-system-1')\n"
        "env.reset(seed=0)\n"
        "try:\n"
        "    import pin_env.envs.multi_pinning\n"
        "except ImportError as exc:\n"
        "    print('ImportError:', exc)\n"
    )
    out = run_python(code)
    assert out.returncode == 0, out.stderr
    assert "ImportError: pin_env.envs.multi_pinning needs PettingZoo" in out.stdout


def test_pettingzoo_make_in_a_fresh_process():
    out = run_python(
        "import pin_env, pettingzoo\n"
        "env = pettingzoo.make('parallel', 'pin_env/multi_pinning-v0', scenario='paper-system-1')\n"
        "obs, infos = env.reset(seed=0)\n"
        "print(sorted(obs))\n"
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['controller_0', 'controller_1']"


# --- SuperSuit and Stable-Baselines3 -------------------------------------------------------------------------------


def supersuit_sb3_env(copies: int, **kwargs):
    ss = pytest.importorskip("supersuit")
    venv = ss.pettingzoo_env_to_vec_env_v1(mp.parallel_env(**{"scenario": SPEC, "pool_size": 16, **kwargs}))
    return ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")


def test_supersuits_sb3_vec_env_needs_the_workarounds():
    """What make_sb3_vec_env works around (fails once SuperSuit fixes it: then drop the workaround)."""
    venv = supersuit_sb3_env(2, rounds=3, max_cycles=1)
    with pytest.raises(AttributeError, match="seed"):
        venv.seed(0)  # what SB3 calls for PPO(..., seed=s)
    venv.reset()
    _, _, dones, infos = venv.step(np.zeros(venv.num_envs, dtype=np.int64))
    assert dones.all()  # truncated by max_cycles
    assert all("terminal_observation" in info for info in infos)  # SuperSuit 3.11's MarkovVectorEnv sets it
    assert not any("TimeLimit.truncated" in info for info in infos)  # so SB3 would not bootstrap


def test_make_sb3_vec_env_seeds_and_flags_truncation():
    pytest.importorskip("supersuit")
    from pin_env.policies.sb3_marl import make_sb3_vec_env

    a = make_sb3_vec_env(2, seed=5, scenario=SPEC, pool_size=4, rounds=3, max_cycles=2)
    b = make_sb3_vec_env(2, seed=5, scenario=SPEC, pool_size=4, rounds=3, max_cycles=2)
    assert a.num_envs == 4
    oa, ob = a.reset(), b.reset()
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(oa[0, :-2], oa[1, :-2])  # the two controllers of copy 0: one scenario
    assert not np.array_equal(oa[0, :-2], oa[2, :-2])  # copy 1 has seed 6
    for _ in range(2):
        _, rewards, dones, infos = a.step(np.arange(4))
    assert dones.all()
    assert all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == oa.shape[1:] for info in infos)
    assert all("episode" in info for info in infos)  # VecMonitor
    ref = mp.parallel_env(SPEC, pool_size=4, rounds=3, max_cycles=2)
    obs, _ = ref.reset(seed=5)
    np.testing.assert_array_equal(oa[0], obs["controller_0"])
    c = make_sb3_vec_env(1, scenario=SPEC, pool_size=4)
    _, _, dones, infos = (c.reset(), *c.step(np.zeros(2, dtype=np.int64)))[1:]
    assert dones.all() and not any(info["TimeLimit.truncated"] for info in infos)  # terminated


@pytest.mark.slow
def test_ppo_learns_through_supersuit_for_2000_steps(one_torch_thread):
    pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    from pin_env.policies.sb3_marl import make_sb3_vec_env

    kwargs = dict(
        n_steps=100,
        batch_size=100,
        n_epochs=2,
        learning_rate=1e-3,
        policy_kwargs={"net_arch": [16]},
        device="cpu",
        verbose=0,
    )
    # the plain SuperSuit path of PettingZoo's tutorials (no seed: SuperSuit's vec env has no seed())
    model = PPO("MlpPolicy", supersuit_sb3_env(2), **kwargs)
    model.learn(total_timesteps=2000)
    assert model.num_timesteps >= 2000
    # the helper: seeded, a few rounds
    venv = make_sb3_vec_env(2, seed=0, scenario=SPEC, pool_size=16, rounds=2)
    model = PPO("MlpPolicy", venv, seed=0, **kwargs)
    model.learn(total_timesteps=2000)
    assert model.num_timesteps >= 2000
    assert len(model.ep_info_buffer) > 0
    env = mp.parallel_env(SPEC, pool_size=16, rounds=2)
    obs, _ = env.reset(seed=1)
    while env.agents:
        actions = {a: int(model.predict(obs[a], deterministic=True)[0]) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        assert all(np.isfinite(r) for r in rewards.values())
