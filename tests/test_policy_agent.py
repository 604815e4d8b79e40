"""PolicyAgent (saved SB3 models as agents), agent_action, and the env methods they use."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401  (registers the environments)
import pin_env.agents as agents
from pin_env.agents.policy import PolicyAgent, agent_action, env_gains
from pin_env.core.system import Pinning
from pin_env.envs.common import info_pinning
from pin_env.errors import ValidationError
from pin_env.evaluation import harness, suites
from pin_env.scenarios import load_scenario

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 5,
    "num_topologies": 2,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
#: N varies, so observations and actions are padded to 5 nodes and the masks matter.
PADDED = dict(SPEC, num_nodes=[3, 5])
ENV_ID = "pin_env/Pinning-v0"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _episode_choice(env, model, seed, masked=False, normalize=None):
    """What the model does inside the env: (the pinning of the step's info, the scenario)."""
    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    o = normalize(obs) if normalize is not None else obs
    kwargs = {"action_masks": u.action_masks()} if masked else {}
    action, _ = model.predict(o, deterministic=True, **kwargs)
    _, _, _, _, info = env.step(action)
    return info_pinning(info), u.system, u.period


def _train(cls, env_kwargs, steps, **kwargs):
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs=env_kwargs)
    model = cls("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [16]}, **kwargs)
    return model.learn(steps), venv


def test_ppo_round_trip_choice_equals_the_models_prediction_inside_the_env(tmp_path):
    env_kwargs = {"scenario": SPEC, "pool_size": 16}
    model, _ = _train(sb3.PPO, env_kwargs, 256, n_steps=64, batch_size=64, n_epochs=1)
    model.save(tmp_path / "model.zip")
    agent = PolicyAgent.load(tmp_path / "model.zip", "ppo", env_kwargs=env_kwargs)
    assert agent.masked is False
    env = gym.make(ENV_ID, **dict(env_kwargs, pool_size=0))
    loaded = sb3.PPO.load(tmp_path / "model.zip", device="cpu")
    for seed in range(12):
        inside, system, period = _episode_choice(env, loaded, seed)
        assert agent.select(system, period, SPEC["gains"]) == inside
    # a run folder with run.json (training/train.py's layout) names the algorithm and the env
    (tmp_path / "run.json").write_text(json.dumps({"algo": "ppo", "env": ENV_ID, "env_kwargs": env_kwargs}))
    from_run = PolicyAgent.load(tmp_path, name="ppo")
    assert from_run.name == "ppo" and from_run.source["algo"] == "ppo"
    assert from_run.select(system, period, SPEC["gains"]) == inside


def test_maskable_ppo_gets_masks_at_predict_time_and_never_pins_padding(tmp_path):
    from sb3_contrib import MaskablePPO

    env_kwargs = {"scenario": PADDED, "pool_size": 16}
    model, _ = _train(MaskablePPO, env_kwargs, 128, n_steps=64, batch_size=64, n_epochs=1)
    model.save(tmp_path / "mppo.zip")
    agent = PolicyAgent.load(tmp_path / "mppo.zip", "maskable_ppo", env_kwargs=env_kwargs)
    assert agent.masked is True
    env = gym.make(ENV_ID, **dict(env_kwargs, pool_size=0))
    sizes = set()
    for seed in range(12):
        inside, system, period = _episode_choice(env, agent.model, seed, masked=True)
        pin = agent.select(system, period, SPEC["gains"])
        assert pin == inside and pin.nodes[0] < system.num_nodes
        sizes.add(system.num_nodes)
    assert len(sizes) > 1


def test_dqn_with_discrete_actions_and_vecnormalize_statistics(tmp_path):
    from stable_baselines3.common.vec_env import VecNormalize

    env_kwargs = {"scenario": SPEC, "pool_size": 16, "action_format": "discrete"}
    from stable_baselines3.common.env_util import make_vec_env

    venv = VecNormalize(make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=env_kwargs), norm_reward=False)
    model = sb3.DQN(
        "MlpPolicy", venv, seed=0, device="cpu", learning_starts=32, buffer_size=500, policy_kwargs={"net_arch": [16]}
    ).learn(96)
    model.save(tmp_path / "model.zip")
    venv.save(str(tmp_path / "vecnormalize.pkl"))
    agent = PolicyAgent.load(tmp_path / "model.zip", "dqn", env_kwargs=env_kwargs)  # finds vecnormalize.pkl
    assert agent.vecnormalize is not None and agent.source["vecnormalize"].endswith("vecnormalize.pkl")
    env = gym.make(ENV_ID, **dict(env_kwargs, pool_size=0))
    for seed in range(8):
        inside, system, period = _episode_choice(env, agent.model, seed, normalize=venv.normalize_obs)
        assert agent.select(system, period, SPEC["gains"]) == inside


def test_a_policy_joins_the_evaluation_and_is_skipped_where_it_does_not_fit(tmp_path):
    env_kwargs = {"scenario": SPEC, "pool_size": 16}
    model, _ = _train(sb3.A2C, env_kwargs, 64, n_steps=8)
    model.save(tmp_path / "a2c.zip")
    policy = PolicyAgent.load(tmp_path / "a2c.zip", "a2c", env_kwargs=env_kwargs)
    fits = suites.generated_suite("same", SPEC, count=4, seed=9)
    result = harness.evaluate_agents({"oracle": agents.OracleAgent(), "a2c": policy}, fits, workers=2)
    assert result.agents == ["oracle", "a2c"] and len(result.of("a2c")) == 4
    sequential = harness.evaluate_agents({"oracle": agents.OracleAgent(), "a2c": policy}, fits)
    assert result.table(timing=False) == sequential.table(timing=False)
    both = {"oracle": agents.OracleAgent(), "a2c": policy}
    paper = harness.evaluate_agents(both, suites.make_suite("paper-system-1", count=2))
    assert paper.agents == ["oracle"] and "num_topologies" in paper.skipped["a2c"]
    sc = load_scenario("paper-system-1")
    assert "num_topologies" in policy.incompatibility(sc.system, 6.0, [1.0, 5.0])
    with pytest.raises(ValidationError, match="gains"):
        policy.select(fits.scenarios[0].system, 2.0, [1.0, 10.0])


def test_load_errors(tmp_path):
    with pytest.raises(ValidationError, match="policy"):
        PolicyAgent.load(tmp_path / "missing.zip", "ppo")
    (tmp_path / "model.zip").write_bytes(b"")
    with pytest.raises(ValidationError, match="algo"):
        PolicyAgent.load(tmp_path / "model.zip")
    with pytest.raises(ValidationError, match="algo"):
        PolicyAgent.load(tmp_path / "model.zip", "sac")


# --- the other direction: any agent acting inside an environment ---------------------------------
@pytest.mark.parametrize("kwargs", [{}, {"action_format": "discrete"}, {"observation_format": "dict"}])
def test_the_oracle_acting_in_pinning_v0_gets_the_best_reward(kwargs):
    env = gym.make(ENV_ID, scenario=PADDED, pool_size=0, oracle_in_info=True, **kwargs)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        _, reward, *_, info = env.step(agent_action(env, agents.OracleAgent()))
        assert info["speed"] == info["oracle_speed"] and reward == -info["speed"]


@pytest.mark.parametrize("levels", [None, 5])
def test_the_oracle_acting_in_the_continuous_env_meets_its_grid_oracle(levels):
    env = gym.make(
        "pin_env/PinningContinuous-v0",
        scenario=SPEC,
        pool_size=0,
        oracle_in_info=True,
        gain_range=[0.5, 20.0],
        gain_levels=levels,
        oracle_grid=5,
    )
    assert env_gains(env) == pytest.approx(np.geomspace(0.5, 20.0, 5).tolist())
    for seed in range(4):
        env.reset(seed=seed)
        action = agent_action(env, agents.OracleAgent())
        assert env.action_space.contains(action)
        _, _, _, _, info = env.step(action)
        assert info["nodes"] == info["oracle_nodes"]
        assert info["speed"] == pytest.approx(info["oracle_speed"], rel=1e-5, abs=1e-8)  # float32 gain


def test_a_node_scoring_agent_acts_in_the_budget_env_without_repeats():
    env = gym.make("pin_env/PinningBudget-v0", scenario=SPEC, pool_size=0, k=3)
    env.reset(seed=1)
    scores = agents.OutDegreeAgent().scores(env.unwrapped.system, env.unwrapped.period)
    picks = []
    for _ in range(3):
        action = agent_action(env, agents.OutDegreeAgent())
        picks.append(int(action))
        *_, info = env.step(action)
        assert info["valid"]
    assert len(set(picks)) == 3 and scores[picks[0]] == scores.max()
    env.reset(seed=1)
    with pytest.raises(ValidationError, match="agent"):
        agent_action(env, agents.OracleAgent())


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        (ENV_ID, {}),
        (ENV_ID, {"action_format": "discrete", "observation_format": "dict"}),
        ("pin_env/PinningBudget-v0", {"k": 2}),
        ("pin_env/PinningBudget-v0", {"observation_format": "dict"}),
        ("pin_env/PinningContinuous-v0", {}),
        ("pin_env/PinningContinuous-v0", {"gain_levels": 4}),
    ],
)
def test_observe_and_action_maps_agree_with_reset_and_step(env_id, kwargs):
    env = gym.make(env_id, scenario=PADDED, pool_size=0, **kwargs)
    u = env.unwrapped
    env.action_space.seed(0)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        mine = u.observe(u.system, u.period)
        if isinstance(obs, dict):
            assert all(np.array_equal(obs[k], mine[k]) and obs[k].dtype == mine[k].dtype for k in obs)
        else:
            assert np.array_equal(obs, mine) and obs.dtype == mine.dtype
        mask = u.action_mask_for(u.system.num_nodes)
        assert (mask is None) == ("action_mask" not in info)
        if mask is not None:
            assert np.array_equal(mask, u.action_masks())
        action = env.action_space.sample()
        pin = u.pinning_of(action, u.system.num_nodes)
        _, _, _, _, step = env.step(action)
        assert pin == info_pinning(step)
        if pin.nodes:
            again = u.pinning_of(u.action_of(pin, u.system.num_nodes), u.system.num_nodes)
            assert again.nodes == pin.nodes and again.gains == pytest.approx(pin.gains, rel=1e-5)


def test_observe_rejects_a_scenario_that_does_not_fit():
    env = gym.make(ENV_ID, scenario=SPEC).unwrapped
    big = suites.generated_suite("big", dict(SPEC, num_nodes=7), 1, 0).scenarios[0]
    with pytest.raises(ValidationError, match="num_nodes"):
        env.observe(big.system, 1.0)
    with pytest.raises(ValidationError, match="num_topologies"):
        env.observe(load_scenario("paper-system-1").system, 1.0)
    with pytest.raises(ValidationError, match="gains"):
        env.action_of(Pinning.single(0, 3.0), 5)
