"""SB3 on the environments, with assertions: the checker passes, a short run learns, saved models reload.

* PPO on ``Pinning-v0`` for a few thousand steps beats a uniformly random (masked) policy on held-out seeds;
* DQN (flat discrete action), PPO (dict observation), MaskablePPO (budget env) and SAC (continuous env):
  SB3's ``check_env`` passes, ``learn`` runs, and the model saved to disk reloads and predicts the same
  deterministic actions as before saving;
* MaskablePPO's deterministic actions on the budget env are always valid.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401  (registers the IDs)

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 6,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
EVAL_SEEDS = range(1000, 1060)  # held-out scenarios: pool_size=0 draws a fresh one per seed

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def mean_reward(env_id: str, act, **kwargs) -> float:
    """Mean one-step reward of ``act(obs, info)`` on fresh scenarios, one per evaluation seed."""
    env = gym.make(env_id, scenario=SPEC, pool_size=0, **kwargs)
    total = 0.0
    for seed in EVAL_SEEDS:
        obs, info = env.reset(seed=seed)
        total += env.step(act(obs, info))[1]
    env.close()
    return total / len(EVAL_SEEDS)


def observations(env: gym.Env, count: int = 20) -> list:
    return [env.reset(seed=s)[0] for s in range(count)]


def assert_reloads_with_the_same_actions(model, cls, env, tmp_path, **predict_kwargs):
    obs = observations(env)
    before = [model.predict(o, deterministic=True, **predict_kwargs)[0] for o in obs]
    model.save(tmp_path / "model.zip")
    loaded = cls.load(tmp_path / "model.zip", device="cpu")
    after = [loaded.predict(o, deterministic=True, **predict_kwargs)[0] for o in obs]
    np.testing.assert_array_equal(np.asarray(before), np.asarray(after))
    assert all(env.action_space.contains(np.asarray(a, dtype=env.action_space.dtype)) for a in after)


@pytest.mark.slow
def test_ppo_beats_a_random_policy_after_a_short_run():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    kwargs = {"action_format": "discrete", "reward": "regret"}
    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=128, **kwargs)
    check_env(env.unwrapped)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=256,
        batch_size=64,
        n_epochs=4,
        gamma=0.0,
        learning_rate=3e-3,
        policy_kwargs={"net_arch": [32]},
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=4096)
    rng = np.random.default_rng(0)

    def random_action(obs, info):
        return rng.choice(np.flatnonzero(info["action_mask"]))

    trained = mean_reward("pin_env/Pinning-v0", lambda obs, info: model.predict(obs, deterministic=True)[0], **kwargs)
    random = mean_reward("pin_env/Pinning-v0", random_action, **kwargs)
    # regret rewards are ≤ 0; the trained policy must close a clear share of the random policy's gap to the oracle
    assert random < trained <= 0.0
    assert trained > 0.5 * random


def test_dqn_on_the_flat_discrete_action_reloads(tmp_path):
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=4, action_format="discrete")
    check_env(env.unwrapped)
    model = DQN(
        "MlpPolicy", env, learning_starts=50, buffer_size=500, policy_kwargs={"net_arch": [16]}, device="cpu", seed=0
    )
    model.learn(200)
    assert model.num_timesteps == 200
    assert_reloads_with_the_same_actions(model, DQN, env, tmp_path)


def test_ppo_on_the_dict_observation_reloads(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, pool_size=4, observation_format="dict")
    check_env(env.unwrapped, warn=False)  # warn=True only says that A and Λ are (n, n) entries, not vectors
    model = PPO(
        "MultiInputPolicy", env, n_steps=64, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [16]}, device="cpu"
    )
    model.learn(128)
    assert model.num_timesteps >= 128
    assert_reloads_with_the_same_actions(model, PPO, env, tmp_path)


def test_maskable_ppo_on_the_budget_env_picks_valid_nodes_and_reloads(tmp_path):
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make("pin_env/PinningBudget-v0", scenario=SPEC, pool_size=4, k=2).unwrapped)  # random actions
    env = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, pool_size=4, k=2, invalid_action="raise")
    model = MaskablePPO(
        "MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [16]}, device="cpu", seed=0
    )
    model.learn(256)  # masked actions only: a repeat would raise
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
            assert info["action_mask"][int(action)] == 1
            obs, _, done, _, info = env.step(action)
            assert info["valid"]
    env.reset(seed=0)
    assert_reloads_with_the_same_actions(model, MaskablePPO, env, tmp_path, action_masks=env.unwrapped.action_masks())


@pytest.mark.slow
def test_sac_on_the_continuous_env_reloads(tmp_path):
    from stable_baselines3 import SAC
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("pin_env/PinningContinuous-v0", scenario=SPEC, pool_size=4, gain_levels=5)
    check_env(env.unwrapped)
    model = SAC("MlpPolicy", env, learning_starts=32, batch_size=32, policy_kwargs={"net_arch": [16]}, device="cpu")
    model.learn(96)
    assert model.num_timesteps == 96
    assert_reloads_with_the_same_actions(model, SAC, env, tmp_path)
