"""The parts the environments are composed of: action codecs, the observation layout, the pool."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import pin_env
from pin_env.envs.actions import ContinuousActions, GridActions
from pin_env.envs.layout import BUDGET_EXTRAS, ROUNDS_EXTRAS, FeatureLayout
from pin_env.errors import ValidationError

SPEC = {"family": "erdos_renyi", "num_nodes": [4, 7], "num_topologies": 3, "edge_prob": 0.4, "period": 2.0}


@pytest.mark.parametrize("action_format", ["discrete", "multi_discrete"])
def test_grid_codec_round_trips_every_action_and_masks_padding(action_format):
    codec = GridActions(5, 3, action_format)
    seen = set()
    for node, g in itertools.product(range(5), range(3)):
        action = codec.encode(node, g)
        assert codec.space.contains(action.astype(codec.space.dtype))
        assert codec.decode(action) == (node, g)
        seen.add(action.tobytes())
    assert len(seen) == 15
    mask = codec.mask(np.array([True, True, False, False, False]))
    sampler = codec.sampler_mask(mask)
    for _ in range(50):  # what Gymnasium's sampler draws under the mask decodes to a real node
        assert codec.decode(codec.space.sample(mask=sampler))[0] < 2
    with pytest.raises(ValidationError, match="^action: got"):
        codec.decode(codec.space.n if action_format == "discrete" else np.array([5, 0]))


def test_continuous_codec_inverts_on_bin_centres():
    codec = ContinuousActions((0.5, 50.0))
    for N in (1, 4, 9):
        for node in range(N):
            for gain in (0.5, 3.0, 50.0):
                got_node, got_gain = codec.decode(codec.encode(node, gain, N), N)
                assert got_node == node and got_gain == pytest.approx(gain, rel=1e-5)


def test_env_ids_are_defined_once():
    from pin_env import envs, registry

    assert pin_env.ENV_IDS is registry.ENV_IDS and envs.ENV_IDS is registry.ENV_IDS
    for env_id, entry_point in registry.ENV_IDS:
        assert gym.spec(env_id).entry_point == entry_point


def test_feature_layout_is_the_order_of_the_observation():
    env = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, k=2, pool_size=4).unwrapped
    layout = env.layout
    f = layout.features
    assert f == FeatureLayout(3, 2, 1, True, BUDGET_EXTRAS)
    names = layout.names()
    obs, _ = env.reset(seed=0)
    glob, nodes, adjacency = f.split(obs[None])
    M = layout.max_nodes
    assert f.max_nodes_for(obs.size) == M and nodes.shape == (1, M, f.num_node_features)
    for group, sl in f.global_slices.items():
        assert all(names[i].startswith(f"globals.{group}") for i in range(sl.start, sl.stop))
    np.testing.assert_array_equal(nodes[0, :, f.column_slices["mask"]].ravel(), info_mask := env.entry.node_mask)
    assert info_mask.sum() == env.entry.num_nodes
    np.testing.assert_array_equal(adjacency[0, :, : env.entry.num_nodes, : env.entry.num_nodes], env.system.adjacency)


def test_the_scorer_reads_the_layout_of_the_env():
    pytest.importorskip("stable_baselines3")
    from pin_env.policies.scorer import ObsSpec

    pinning = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=2).unwrapped
    budget = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, k=2, pool_size=2).unwrapped
    assert ObsSpec.from_layout(pinning.layout) == ObsSpec(3, 2, 1)
    assert ObsSpec(3, 2, 1).features == pinning.layout.features
    assert ObsSpec(3, 2, 1, budget=True).features == budget.layout.features
    assert ObsSpec.from_layout(budget.layout) == ObsSpec(3, 2, 1, budget=True)
    pytest.importorskip("pettingzoo")
    from pin_env.envs.multi_pinning import parallel_env

    multi = parallel_env(SPEC, num_controllers=2, rounds=2, pool_size=2)
    spec = ObsSpec(3, 2, 1, controllers=2, multi_round=True)
    assert spec.features == multi.layout.features and multi.layout.features.extras == ROUNDS_EXTRAS
    obs, _ = multi.reset(seed=0)
    row = obs["controller_0"]
    assert spec.max_nodes(row.size) == multi.max_nodes
    np.testing.assert_array_equal(spec.agent_id(row[None])[0], [1.0, 0.0])


def test_pool_counts_prepared_scenarios_and_clears_on_close():
    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=3).unwrapped
    env.reset(seed=0)
    for _ in range(40):
        env.reset()
    assert len(env.pool) == 3
    env.close()
    assert len(env.pool) == 0


def test_env_signatures_list_every_shared_argument():
    # the shared arguments are declared once (EnvOptions) but help() and editors see them all
    import dataclasses
    import inspect

    from pin_env.envs.budget import PinningBudgetEnv
    from pin_env.envs.common import EnvOptions
    from pin_env.envs.continuous import PinningContinuousEnv
    from pin_env.envs.pinning import PinningEnv

    shared = {f.name: f.default for f in dataclasses.fields(EnvOptions)}
    for cls in (PinningEnv, PinningBudgetEnv, PinningContinuousEnv):
        params = inspect.signature(cls).parameters
        assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        for name in set(shared) - set(cls._excluded_options):
            assert params[name].default == shared[name], (cls.__name__, name)
    assert "invalid_action" not in inspect.signature(PinningContinuousEnv).parameters
