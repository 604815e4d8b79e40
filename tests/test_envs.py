"""The Gymnasium environments: checkers, registration, seeding, pickling, specs, vector envs, errors."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env, data_equivalence

import pin_env
from pin_env.errors import PinEnvError, ValidationError

ROOT = Path(__file__).resolve().parents[1]
IDS = ["pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0"]
SMALL = {
    "family": "erdos_renyi",
    "num_nodes": [5, 7],
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}

#: (id, kwargs) variants that every checker runs on.
VARIANTS = [
    ("pin_env/Pinning-v0", {}),
    ("pin_env/Pinning-v0", {"action_format": "discrete", "scenario": SMALL, "reward": "regret"}),
    ("pin_env/Pinning-v0", {"observation_format": "dict", "scenario": SMALL, "spectral_features": False}),
    ("pin_env/Pinning-v0", {"scenario": "paper-system-1", "oracle_in_info": True, "gain_cost": 0.01}),
    (
        "pin_env/Pinning-v0",
        {"scenario": "paper-threshold-example", "period": {"log_uniform": [0.1, 10.0]}, "gains": [1.0, 5.0]},
    ),
    ("pin_env/PinningBudget-v0", {}),
    ("pin_env/PinningBudget-v0", {"scenario": SMALL, "k": 3, "reward": "regret", "observation_format": "dict"}),
    ("pin_env/PinningContinuous-v0", {}),
    ("pin_env/PinningContinuous-v0", {"scenario": SMALL, "gain_levels": 5, "reward": "regret", "oracle_in_info": True}),
]
VARIANT_IDS = [f"{i.split('/')[1]}-{n}" for n, (i, _) in enumerate(VARIANTS)]


def env_subprocess(code: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


# --- registration -------------------------------------------------------------------------------
def test_ids_are_registered_and_registration_is_idempotent():
    for env_id in IDS:
        assert env_id in gym.registry
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pin_env.registry.register_envs()  # a second registration would warn "Overriding environment"


def test_make_with_module_prefix_in_a_fresh_subprocess():
    code = (
        "import gymnasium as gym, numpy as np\n"
        "for i in ['Pinning-v0', 'PinningBudget-v0', 'PinningContinuous-v0']:\n"
        "    env = gym.make('pin_env:pin_env/' + i)\n"
        "    obs, info = env.reset(seed=0)\n"
        "    out = env.step(env.action_space.sample())\n"
        "    print(i, obs.shape[0], type(out[1]).__name__)\n"
    )
    lines = env_subprocess(code).split("\n")
    assert [line.split()[0] for line in lines if line] == ["Pinning-v0", "PinningBudget-v0", "PinningContinuous-v0"]
    assert all(line.split()[2] == "float" for line in lines if line)


# --- checkers --------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id,kwargs", VARIANTS, ids=VARIANT_IDS)
def test_gymnasium_check_env_with_warnings_as_errors(env_id, kwargs):
    env = gym.make(env_id, pool_size=8, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)  # also renders both modes through env.spec


@pytest.mark.parametrize("env_id,kwargs", VARIANTS, ids=VARIANT_IDS)
def test_sb3_check_env(env_id, kwargs):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, pool_size=8, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if kwargs.get("observation_format") == "dict":
            # SB3 advises 1-D or image Boxes; the Dict format keeps (N, F) and (p, N, N) for graph networks
            warnings.filterwarnings("ignore", message=".*(unconventional shape|image).*")
        sb3_check_env(env.unwrapped)


# --- seeding and determinism ----------------------------------------------------------------------
def rollout(env: gym.Env, seed: int, episodes: int) -> list:
    """Observations, rewards and infos of ``episodes`` episodes, actions from the masked or plain space."""
    env.action_space.seed(seed)
    out = []
    obs, info = env.reset(seed=seed)
    for _ in range(episodes):
        done = False
        while not done:
            mask = info.get("action_mask")
            if mask is not None:  # what the sampler takes: a tuple per dimension for MultiDiscrete
                action = env.action_space.sample(mask=mask)
            else:
                action = env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            out.append((obs, reward, info.get("nodes"), info.get("speed")))
            done = terminated or truncated
        obs, info = env.reset()
        out.append(obs)
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episodes_and_other_seed_differs(env_id):
    a = rollout(gym.make(env_id, scenario=SMALL, pool_size=4), 3, 12)
    b = rollout(gym.make(env_id, scenario=SMALL, pool_size=4), 3, 12)
    c = rollout(gym.make(env_id, scenario=SMALL, pool_size=4), 4, 12)
    assert data_equivalence(a, b, exact=True)
    assert not data_equivalence(a, c)


def test_determinism_across_two_processes():
    code = (
        "import gymnasium as gym, numpy as np, hashlib, json\n"
        "res = {}\n"
        "for i in ['Pinning-v0', 'PinningBudget-v0', 'PinningContinuous-v0']:\n"
        "    env = gym.make('pin_env:pin_env/' + i, pool_size=0)\n"
        "    env.action_space.seed(5)\n"
        "    h = hashlib.sha256()\n"
        "    obs, info = env.reset(seed=5)\n"
        "    rewards = []\n"
        "    for _ in range(6):\n"
        "        h.update(obs.tobytes())\n"
        "        obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "        rewards.append(r)\n"
        "        if term: obs, info = env.reset()\n"
        "    res[i] = [h.hexdigest(), rewards]\n"
        "print(json.dumps(res))\n"
    )
    first, second = json.loads(env_subprocess(code)), json.loads(env_subprocess(code))
    assert first == second
    assert all(len(set(v[1])) > 1 for v in first.values())  # six different scenarios, not one repeated


def test_pool_semantics():
    one = gym.make("pin_env/Pinning-v0", scenario=SMALL, pool_size=1).unwrapped
    one.reset(seed=0)
    systems = [one.system]
    for _ in range(3):
        one.reset()
        systems.append(one.system)
    assert all(s is systems[0] for s in systems)  # one slot: the same cached scenario
    fresh = gym.make("pin_env/Pinning-v0", scenario=SMALL, pool_size=0).unwrapped
    fresh.reset(seed=0)
    first = fresh.system
    fresh.reset()
    assert not (fresh.system == first)
    pooled = gym.make("pin_env/Pinning-v0", scenario=SMALL, pool_size=3).unwrapped
    pooled.reset(seed=1)
    for _ in range(30):
        pooled.reset()
    assert len(pooled.pool) == 3
    fixed = gym.make("pin_env/Pinning-v0", scenario="paper-system-1").unwrapped
    fixed.reset(seed=0)
    fixed.reset(seed=1)
    assert len(fixed.pool) == 0 and fixed.period == 6.0


# --- pickling, specs, vector envs ------------------------------------------------------------------
@pytest.mark.parametrize("env_id", IDS)
def test_pickle_round_trip(env_id):
    env = gym.make(env_id, scenario=SMALL, pool_size=4)
    env.reset(seed=2)
    clone = pickle.loads(pickle.dumps(env))
    env.action_space.seed(0)
    action = env.action_space.sample()
    a, b = env.step(action), clone.step(action)
    assert data_equivalence(a, b, exact=True)
    assert data_equivalence(env.reset(), clone.reset(), exact=True)  # the RNG state travelled too


@pytest.mark.parametrize("env_id", IDS)
def test_spec_json_round_trip(env_id):
    kwargs = {"scenario": SMALL, "reward": "regret", "pool_size": 4, "gains": [2.0, 6.0]}
    env = gym.make(env_id, **kwargs)
    text = env.spec.to_json()
    spec = EnvSpec.from_json(text)
    assert spec.kwargs == json.loads(json.dumps(env.spec.kwargs))
    env2 = gym.make(spec)
    env.action_space.seed(1)
    action = env.action_space.sample()
    r1 = env.reset(seed=9), env.step(action)
    r2 = env2.reset(seed=9), env2.step(action)
    assert data_equivalence(r1, r2, exact=True)


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("env_id", IDS)
def test_make_vec(env_id, mode):
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, scenario=SMALL, pool_size=4)
    try:
        obs, info = venv.reset(seed=0)
        assert obs.shape == (2, *venv.single_observation_space.shape)
        for _ in range(5):
            obs, reward, terminated, truncated, info = venv.step(venv.action_space.sample())
            assert obs in venv.observation_space and reward.shape == (2,)
            assert not truncated.any()
    finally:
        venv.close()


def test_sync_vector_env_matches_single_envs():
    venv = gym.make_vec(
        "pin_env/Pinning-v0",
        num_envs=3,
        vectorization_mode="sync",
        scenario=SMALL,
        pool_size=4,
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
    )
    singles = [gym.make("pin_env/Pinning-v0", scenario=SMALL, pool_size=4) for _ in range(3)]
    obs, _ = venv.reset(seed=10)
    single_obs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    venv.action_space.seed(0)
    for _ in range(4):
        actions = venv.action_space.sample()
        obs, rewards, *_ = venv.step(actions)
        expected = [e.step(a)[1] for e, a in zip(singles, actions, strict=True)]
        np.testing.assert_array_equal(rewards, expected)
        np.testing.assert_array_equal(obs, np.stack([e.reset()[0] for e in singles]))
    venv.close()


# --- bad kwargs and bad actions --------------------------------------------------------------------
@pytest.mark.parametrize(
    "env_id,kwargs,field",
    [
        ("pin_env/Pinning-v0", {"scenario": 5}, "scenario"),
        ("pin_env/Pinning-v0", {"scenario": "no-such-scenario"}, "scenario"),
        ("pin_env/Pinning-v0", {"scenario": {"family": "grid"}}, "scenario.family"),
        ("pin_env/Pinning-v0", {"scenario": {"family": "ring", "num_nodes": 1}}, "scenario.num_nodes"),
        ("pin_env/Pinning-v0", {"action_format": "box"}, "action_format"),
        ("pin_env/Pinning-v0", {"observation_format": "graph"}, "observation_format"),
        ("pin_env/Pinning-v0", {"reward": "time"}, "reward"),
        ("pin_env/Pinning-v0", {"pool_size": -1}, "pool_size"),
        ("pin_env/Pinning-v0", {"pool_size": 2.5}, "pool_size"),
        ("pin_env/Pinning-v0", {"gain_cost": -0.1}, "gain_cost"),
        ("pin_env/Pinning-v0", {"max_nodes": 4}, "max_nodes"),
        ("pin_env/Pinning-v0", {"spectral_features": "yes"}, "spectral_features"),
        ("pin_env/Pinning-v0", {"oracle_in_info": 1}, "oracle_in_info"),
        ("pin_env/Pinning-v0", {"invalid_action": "ignore"}, "invalid_action"),
        ("pin_env/Pinning-v0", {"render_mode": "video"}, "render_mode"),
        ("pin_env/Pinning-v0", {"period": -1.0}, "period"),
        ("pin_env/Pinning-v0", {"scenario": "paper-system-1", "period": {"log_uniform": [3, 1]}}, "period"),
        ("pin_env/Pinning-v0", {"scenario": "paper-system-1", "gains": []}, "gains"),
        ("pin_env/PinningBudget-v0", {"k": 0}, "k"),
        ("pin_env/PinningBudget-v0", {"k": 11}, "k"),
        ("pin_env/PinningBudget-v0", {"scenario": SMALL, "k": 6}, "k"),
        ("pin_env/PinningBudget-v0", {"gain": -1}, "gain"),
        ("pin_env/PinningContinuous-v0", {"gain_range": [0.0, 10.0]}, "gain_range"),
        ("pin_env/PinningContinuous-v0", {"gain_range": 5}, "gain_range"),
        ("pin_env/PinningContinuous-v0", {"gain_levels": 1}, "gain_levels"),
        ("pin_env/PinningContinuous-v0", {"oracle_grid": 0}, "oracle_grid"),
    ],
)
def test_invalid_kwargs_raise_at_make(env_id, kwargs, field):
    with pytest.raises(ValidationError) as err, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*not in the possible render_modes")  # gym.make's own warning
        gym.make(env_id, **kwargs)
    assert err.value.field == field, str(err.value)


@pytest.mark.parametrize(
    "env_id,kwargs,action",
    [
        ("pin_env/Pinning-v0", {}, np.array([10, 0])),
        ("pin_env/Pinning-v0", {}, np.array([0, 3])),
        ("pin_env/Pinning-v0", {}, np.array([-1, 0])),
        ("pin_env/Pinning-v0", {}, np.array([0.5, 0.0])),
        ("pin_env/Pinning-v0", {}, np.array([1, 2, 0])),
        ("pin_env/Pinning-v0", {}, 3),
        ("pin_env/Pinning-v0", {"action_format": "discrete"}, 30),
        ("pin_env/Pinning-v0", {"action_format": "discrete"}, -1),
        ("pin_env/Pinning-v0", {"action_format": "discrete"}, 1.0),
        ("pin_env/Pinning-v0", {"action_format": "discrete"}, True),
        ("pin_env/PinningBudget-v0", {}, 10),
        ("pin_env/PinningBudget-v0", {}, "a"),
        ("pin_env/PinningContinuous-v0", {}, np.array([1.5, 0.0], dtype=np.float32)),
        ("pin_env/PinningContinuous-v0", {}, np.array([np.nan, 0.0])),
        ("pin_env/PinningContinuous-v0", {}, np.zeros(3)),
    ],
)
def test_actions_outside_the_space_raise(env_id, kwargs, action):
    env = gym.make(env_id, pool_size=2, **kwargs).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValidationError, match="^action: got "):
        env.step(action)


def test_step_order_is_enforced():
    env = gym.make("pin_env/Pinning-v0", scenario="paper-system-1").unwrapped
    with pytest.raises(PinEnvError, match="before reset"):
        env.step(np.array([0, 0]))
    env.reset(seed=0)
    env.step(np.array([0, 0]))
    with pytest.raises(PinEnvError, match="after the episode ended"):
        env.step(np.array([0, 0]))
    with pytest.raises(ValidationError, match="options"):
        env.reset(options={"scenario": "x"})


# --- padding, masks, rendering -------------------------------------------------------------------------
def test_variable_n_is_padded_and_masked():
    spec = dict(SMALL, num_nodes=[4, 7])
    env = gym.make("pin_env/Pinning-v0", scenario=spec, pool_size=0, max_nodes=9).unwrapped
    seen = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        N = env.system.num_nodes
        seen.add(N)
        mask_col = obs[env.layout.node_column_indices("mask")]
        np.testing.assert_array_equal(mask_col, (np.arange(9) < N).astype(np.float32))
        node_mask, gain_mask = info["action_mask"]  # one mask per MultiDiscrete dimension
        np.testing.assert_array_equal(node_mask, (np.arange(9) < N).astype(np.int8))
        assert node_mask.dtype == gain_mask.dtype == np.int8 and gain_mask.tolist() == [1, 1]
        np.testing.assert_array_equal(info["node_mask"], np.arange(9) < N)
        np.testing.assert_array_equal(env.action_masks(), np.concatenate(info["action_mask"]).astype(bool))
        assert env.action_space.sample(mask=info["action_mask"])[0] < N
        _, reward, _, _, info = env.step(np.array([8, 1]))  # a padded node: pins nothing
        assert not info["valid"] and info["nodes"].tolist() == [-1] and info["gains"].tolist() == [0.0]
        assert reward == pytest.approx(-env._entry.unpinned_speed)
    assert len(seen) > 1
    strict = gym.make("pin_env/Pinning-v0", scenario=spec, max_nodes=9, invalid_action="raise").unwrapped
    strict.reset(seed=0)
    with pytest.raises(ValidationError, match="padding"):
        strict.step(np.array([8, 0]))


def test_budget_masks_forbid_repeats():
    env = gym.make("pin_env/PinningBudget-v0", scenario="paper-system-1", k=3).unwrapped
    _, info = env.reset(seed=0)
    assert info["action_mask"].tolist() == [1, 1, 1, 1]
    _, _, _, _, info = env.step(2)
    assert info["action_mask"].tolist() == [1, 1, 0, 1] and env.action_masks().tolist() == [True, True, False, True]
    _, reward, terminated, _, info = env.step(2)  # a repeat pins nothing but uses a pick
    assert reward == 0.0 and not info["valid"] and info["nodes"].tolist() == [2, -1, -1] and not terminated
    assert info["pick"] == 2
    _, _, terminated, _, info = env.step(0)
    assert terminated and info["nodes"].tolist() == [2, 0, -1]


def test_render_modes():
    env = gym.make("pin_env/Pinning-v0", scenario="paper-system-1", render_mode="ansi")
    env.reset(seed=0)
    env.step(np.array([1, 0]))
    text = env.render()
    assert "best: node 1" in text and "b = -0.14" in text
    env = gym.make("pin_env/PinningBudget-v0", scenario="paper-system-1", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.step(1)
    assert not np.array_equal(env.render(), frame)  # the pinned node is highlighted
    assert gym.make("pin_env/Pinning-v0", scenario="paper-system-1").unwrapped.render() is None
