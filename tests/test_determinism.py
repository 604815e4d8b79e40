"""Determinism: the same seeds give bit-identical scenarios, observations, rewards and first rollouts,
across processes and across ``gym.make`` and ``gym.make_vec``."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401
from pin_env.scenarios import generate_scenario

ROOT = Path(__file__).resolve().parents[1]
ENV_IDS = ["pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0"]
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [6, 9],
    "num_topologies": 3,
    "directed": True,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}

DIGEST_SCRIPT = r"""
import hashlib, json, sys
import gymnasium as gym
import numpy as np
import pin_env
from pin_env.scenarios import generate_scenario
spec = json.loads(sys.argv[1])
h = hashlib.sha256()
for seed in range(5):
    sc = generate_scenario(spec, np.random.default_rng(seed))
    h.update(json.dumps(sc.to_dict(), sort_keys=True).encode())
for env_id in ("pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0"):
    env = gym.make(env_id, scenario=spec, pool_size=8)
    env.action_space.seed(0)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        h.update(np.ascontiguousarray(obs).tobytes())
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            h.update(np.ascontiguousarray(obs).tobytes())
            h.update(np.float64(reward).tobytes())
            done = terminated or truncated
print(h.hexdigest())
"""


def run_digest(hash_seed: int) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONHASHSEED=str(hash_seed))  # different hash seeds
    proc = subprocess.run(
        [sys.executable, "-c", DIGEST_SCRIPT, json.dumps(SPEC)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_scenarios_observations_and_rewards_are_bit_identical_across_processes():
    first, second = run_digest(1), run_digest(2)
    assert first == second and len(first) == 64


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_and_make_vec_agree_bit_for_bit(env_id):
    """A vector env reset with seed s seeds its sub-env i with s + i: the same as gym.make's env with s + i."""
    num = 3
    vec = gym.make_vec(env_id, num_envs=num, vectorization_mode="sync", scenario=SPEC, pool_size=8)
    vec_obs, _ = vec.reset(seed=10)
    single = gym.make(env_id, scenario=SPEC, pool_size=8)
    actions = [single.action_space.sample() for _ in range(num)]
    vec_next, vec_rew, *_ = vec.step(np.stack(actions))
    for i in range(num):
        obs, _ = single.reset(seed=10 + i)
        assert np.array_equal(obs, vec_obs[i])
        nxt, rew, *_ = single.step(actions[i])
        assert rew == vec_rew[i]
    vec.close()
    single.close()


def test_generated_scenarios_depend_only_on_the_seed():
    a = generate_scenario(SPEC, np.random.default_rng(3))
    b = generate_scenario(SPEC, np.random.default_rng(3))
    c = generate_scenario(SPEC, np.random.default_rng(4))
    digest = lambda sc: hashlib.sha256(json.dumps(sc.to_dict(), sort_keys=True).encode()).hexdigest()  # noqa: E731
    assert digest(a) == digest(b) != digest(c)


ROLLOUT_SCRIPT = r"""
import hashlib, sys
import numpy as np, torch
import gymnasium as gym
import pin_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
torch.set_num_threads(1)
venv = make_vec_env("pin_env/Pinning-v0", n_envs=2, seed=5, env_kwargs={"pool_size": 16})
model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=5, device="cpu")
model.learn(64)
buf = model.rollout_buffer
h = hashlib.sha256()
for arr in (buf.observations, buf.actions, buf.rewards, buf.log_probs):
    h.update(np.ascontiguousarray(arr).tobytes())
for p in model.policy.parameters():
    h.update(p.detach().numpy().tobytes())
print(h.hexdigest())
"""


def test_training_with_the_same_seed_reproduces_its_first_rollouts():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    digests = []
    for _ in range(2):
        proc = subprocess.run(
            [sys.executable, "-c", ROLLOUT_SCRIPT], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300
        )
        assert proc.returncode == 0, proc.stderr
        digests.append(proc.stdout.strip().splitlines()[-1])
    assert digests[0] == digests[1]
