"""The switching-graph network as the k controllers of pin_env/multi_pinning-v0 (SuperSuit, SB3 PPO)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from pin_env.errors import ValidationError
from pin_env.policies.agent import GraphPolicyAgent, save_model
from pin_env.policies.network import NetConfig, SwitchingGraphNet
from tests.conftest import random_system

pytest.importorskip("supersuit")

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 6,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "directed": True,
    "period": {"uniform": [0.5, 6.0]},
    "gains": [5.0],
}
ENV = {
    "num_controllers": 2,
    "rounds": 2,
    "reward": "regret",
    "pool_size": 8,
    "observation_format": "dict",
    "scenario": SPEC,
    "oracle_in_info": True,
}


def _net(seed: int = 0) -> SwitchingGraphNet:
    th.manual_seed(seed)
    return SwitchingGraphNet(NetConfig(hidden=8, candidate_hidden=4, candidate_gains=False)).eval()


def _ppo(tmp_path, controllers: int = 2, rounds: int = 2):
    from stable_baselines3 import PPO

    from pin_env.policies.sb3 import MultiControllerGraphPolicy

    save_model(tmp_path / "pre.pt", _net(1))
    from pin_env.policies.sb3_marl import make_sb3_vec_env

    venv = make_sb3_vec_env(2, seed=0, **dict(ENV, rounds=rounds, num_controllers=controllers))
    return PPO(
        MultiControllerGraphPolicy,
        venv,
        n_steps=8,
        batch_size=16,
        n_epochs=1,
        device="cpu",
        seed=0,
        policy_kwargs={"pretrained": str(tmp_path / "pre.pt"), "controllers": controllers, "rounds": rounds},
    )


def test_controllers_in_the_env_play_what_the_agent_plays(tmp_path):
    """The SB3 policy acting through the PettingZoo env gives the agent's joint pinning on the same system
    (env path = system path), every round; the two controllers never share a node; the second round is one
    move of controller 0 given controller 1's pin, which stays."""
    from pin_env.envs import multi_pinning

    model = _ppo(tmp_path)
    net = _net(1)
    agent = GraphPolicyAgent(net, controllers=2, rounds=2)
    env = multi_pinning.parallel_env(**ENV)
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        e = env.unwrapped.entry
        _, history = agent.select_controllers(e.system, e.period, [5.0], 2, rounds=2)
        for r in range(2):
            actions = {a: int(model.predict(o, deterministic=True)[0]) for a, o in obs.items()}
            obs, _, _, _, infos = env.step(actions)
            assert [actions["controller_0"], actions["controller_1"]] == [n for n, _ in history[r]]
        assert len(set(infos["controller_0"]["nodes"])) == 2
        assert history[1][1] == history[0][1]
        # round 1 is the network's greedy chain: the greedy budget picks of the same network
        greedy = GraphPolicyAgent(net).select_set(e.system, e.period, 5.0, 2)
        assert tuple(n for n, _ in history[0]) == greedy.nodes


def test_second_round_is_a_best_response_to_the_other_pin(rng):
    """Controller 0's second-round node is the network's best node given controller 1's pin."""
    net = _net(2)
    system = random_system(rng, N=7, p=3)
    agent = GraphPolicyAgent(net, controllers=2, rounds=2)
    pin, history = agent.select_controllers(system, 2.0, [5.0], 2, rounds=2)
    other = history[0][1][0]
    w = np.zeros(7)
    w[other] = 5.0
    s = GraphPolicyAgent(net).candidate_scores(system, 2.0, [5.0], pinned=w)[:, 0]
    s[other] = -np.inf
    assert history[1][0][0] == int(np.argmax(s))
    assert pin.nodes == (history[1][0][0], other)
    assert pin.gains == (5.0, 5.0)


def test_ppo_fine_tunes_and_the_model_file_plays_the_controllers(tmp_path):
    model = _ppo(tmp_path)
    before = {k: v.clone() for k, v in model.policy.net.state_dict().items()}
    model.learn(32)
    after = model.policy.net.state_dict()
    assert any(not th.equal(before[k], after[k]) for k in before)
    model.save(tmp_path / "ppo.zip")
    from stable_baselines3 import PPO

    again = PPO.load(tmp_path / "ppo.zip", device="cpu")
    assert again.policy.controllers == 2 and again.policy.rounds == 2
    save_model(tmp_path / "marl.pt", again.policy.net, {"k": 2, "controllers": 2, "rounds": 2})
    agent = GraphPolicyAgent.load(tmp_path / "marl.pt")
    system = random_system(np.random.default_rng(0), N=6, p=3)
    pin = agent.select_set(system, 2.0, 5.0, 2)
    assert len(set(pin.nodes)) == 2 and all(0 <= n < 6 for n in pin.nodes)
    with pytest.raises(ValidationError, match="controllers"):
        agent.select_set(system, 2.0, 5.0, 3)


def test_multi_controller_policy_refuses_other_spaces(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    import pin_env  # noqa: F401
    from pin_env.policies.sb3 import MultiControllerGraphPolicy

    env = gym.make(
        "pin_env/Pinning-v0", scenario=SPEC, observation_format="dict", action_format="discrete", pool_size=4
    )
    with pytest.raises(ValidationError, match="agent_id"):
        PPO(MultiControllerGraphPolicy, env, device="cpu")
    from pin_env.policies.sb3_marl import make_sb3_vec_env

    venv = make_sb3_vec_env(1, seed=0, **ENV)
    with pytest.raises(ValidationError, match="controllers"):
        PPO(MultiControllerGraphPolicy, venv, device="cpu", policy_kwargs={"controllers": 3, "rounds": 2})


def test_finetune_cli_on_the_multi_controller_env(tmp_path, monkeypatch):
    """training.finetune --env pin_env/multi_pinning-v0: PPO through training.train and SuperSuit, then a
    model.pt whose meta makes the agent play the controllers, and eval.csv with the step-0 row."""
    import yaml

    from training import compare, finetune, pretrain

    pre = tmp_path / "pre"
    pre.mkdir()
    save_model(pre / "model.pt", _net(3), {"k": 2})
    (pre / "run.json").write_text(json.dumps({"train_seconds_total": 1.0}))
    (pre / "eval.csv").write_text(",".join(pretrain.EVAL_FIELDS) + "\n")
    conf = yaml.safe_load(finetune.MARL_CONF.read_text())
    section = conf["pin_env/multi_pinning-v0"]
    section.update(n_envs=1, n_steps=8, batch_size=8)
    section["env_kwargs"] = {k: v for k, v in ENV.items() if k != "oracle_in_info"}
    (tmp_path / "conf.yml").write_text(yaml.safe_dump(conf))
    monkeypatch.setattr(finetune, "MARL_CONF", tmp_path / "conf.yml")
    out = tmp_path / "out"
    assert (
        finetune.main(
            [
                "--pretrained",
                str(pre),
                "--out",
                str(out),
                "--env",
                "pin_env/multi_pinning-v0",
                "--timesteps",
                "16",
                "--eval-freq",
                "16",
                "--eval-episodes",
                "3",
                "--no-progress",
            ]
        )
        == 0
    )
    agent = GraphPolicyAgent.load(out / "model.pt")
    assert (agent.controllers, agent.rounds) == (2, 2)
    rows = (out / "eval.csv").read_text().splitlines()
    assert len(rows) >= 3 and rows[1].startswith("ppo,0,")
    spec = dict(SPEC, gains=[1.0, 5.0])
    js = tmp_path / "k2.json"
    assert (
        compare.main(
            [
                "--model",
                str(out / "model.pt"),
                "--spec",
                json.dumps(spec),
                "--count",
                "2",
                "--heuristics",
                "out_degree",
                "--json",
                str(js),
            ]
        )
        == 0
    )
    result = json.loads(js.read_text())
    assert result["k"] == 2 and set(result["results"]) == {"oracle", "policy", "average_system_set", "out_degree"}
    assert compare.main(["--model", str(out / "model.pt"), "--spec", json.dumps(spec), "--count", "2", "--k", "3"]) == 2
