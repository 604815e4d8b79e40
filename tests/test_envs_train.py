"""Training smoke tests: SB3 algorithms run on every environment (CPU, tiny networks)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401  (registers the IDs)

IDS = ["pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0"]
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 6,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_ppo_learns_for_2000_steps(env_id):
    from stable_baselines3 import PPO

    env = gym.make(env_id, scenario=SPEC, pool_size=16)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=250,
        batch_size=50,
        n_epochs=2,
        learning_rate=1e-3,
        policy_kwargs={"net_arch": [16]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=2000)
    assert model.num_timesteps >= 2000
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    assert np.isfinite(env.step(action)[1])


def test_dqn_on_the_flat_discrete_action_and_dict_observation_with_ppo():
    from stable_baselines3 import DQN, PPO

    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=4, action_format="discrete")
    DQN(
        "MlpPolicy", env, learning_starts=50, buffer_size=500, policy_kwargs={"net_arch": [16]}, device="cpu", seed=0
    ).learn(200)
    dict_env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=4, observation_format="dict")
    PPO(
        "MultiInputPolicy",
        dict_env,
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        policy_kwargs={"net_arch": [16]},
        device="cpu",
        seed=0,
    ).learn(128)


def test_maskable_ppo_on_the_budget_env():
    from sb3_contrib import MaskablePPO

    env = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, pool_size=4, k=2, invalid_action="raise")
    model = MaskablePPO(
        "MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [16]}, device="cpu", seed=0
    )
    model.learn(256)  # masked actions only: a repeat would raise
    obs, info = env.reset(seed=0)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
    assert info["action_mask"][int(action)] == 1
