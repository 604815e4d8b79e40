"""Training: train.py checkpoints and resume (also after SIGKILL), rl-zoo3 reads our YAML, the
node-scoring policy (equivariance, masking, any N), and the shipped models load and act validly."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401  (registers the IDs)

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted(p for p in (ROOT / "training" / "models").glob("*") if (p / "model.zip").exists())
TINY_SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 6,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def _tiny_args(out: Path, timesteps: int, *extra: str) -> list[str]:
    kwargs = json.dumps({"scenario": TINY_SPEC, "pool_size": 8})
    return [
        "--algo",
        "ppo",
        "--env",
        "pin_env/Pinning-v0",
        "--env-kwargs",
        kwargs,
        "--timesteps",
        str(timesteps),
        "--seed",
        "0",
        "--out",
        str(out),
        "--checkpoint-freq",
        "512",
        "--eval-freq",
        "512",
        "--eval-episodes",
        "4",
        "--no-progress",
        *extra,
    ]


def _rows(path: Path) -> list[dict]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _load_ppo(path):
    from stable_baselines3 import PPO

    return PPO.load(path, device="cpu")


def test_train_checkpoint_and_resume_continue_the_step_count(tmp_path, capsys):
    from training.train import main

    out = tmp_path / "run"
    assert main(_tiny_args(out, 512)) == 0
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert latest["timesteps"] == 512
    assert _load_ppo(out / "checkpoints" / latest["model"]).num_timesteps == 512
    capsys.readouterr()
    assert main(_tiny_args(out, 1024, "--resume")) == 0
    assert "resumed from" in capsys.readouterr().out
    assert _load_ppo(out / "model.zip").num_timesteps == 1024
    rows = _rows(out / "eval.csv")
    assert [int(r["timesteps"]) for r in rows] == [512, 1024]
    info = json.loads((out / "run.json").read_text())
    assert info["timesteps"] == 1024 and info["train_seconds_total"] >= info["train_seconds_this_session"]


def test_vecnormalize_statistics_are_checkpointed_saved_and_resumed(tmp_path):
    from stable_baselines3.common.vec_env import VecNormalize

    from training.train import main

    conf = tmp_path / "ppo.yml"
    conf.write_text(
        "pin_env/Pinning-v0:\n  n_envs: 2\n  policy: 'MlpPolicy'\n  n_steps: 64\n  batch_size: 64\n"
        "  n_epochs: 1\n  normalize: true\n"
    )
    out = tmp_path / "run"
    args = [*_tiny_args(out, 256), "--conf-file", str(conf)]
    assert main(args) == 0
    record = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert (out / "checkpoints" / record["vecnormalize"]).exists() and (out / "vecnormalize.pkl").exists()
    first = VecNormalize.load(str(out / "vecnormalize.pkl"), _dummy_venv())
    assert main([*_tiny_args(out, 512, "--resume"), "--conf-file", str(conf)]) == 0
    resumed = VecNormalize.load(str(out / "vecnormalize.pkl"), _dummy_venv())
    assert resumed.obs_rms.count > first.obs_rms.count  # the statistics continued, not restarted


def test_env_workers_step_the_envs_in_subprocesses(tmp_path):
    from training.train import main

    out = tmp_path / "run"
    assert main([*_tiny_args(out, 256), "--env-workers", "2", "--eval-freq", "0"]) == 0
    assert _load_ppo(out / "model.zip").num_timesteps >= 256  # one whole rollout of the YAML's n_envs


def _dummy_venv():
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env("pin_env/Pinning-v0", n_envs=1, env_kwargs={"scenario": TINY_SPEC, "pool_size": 8})


@pytest.mark.slow
def test_sigkill_then_resume(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "training.train", *_tiny_args(out, 10**6)]
    log = tmp_path / "stderr.txt"
    with log.open("wb") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=err)
    latest = out / "checkpoints" / "latest.json"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if latest.exists() and json.loads(latest.read_text())["timesteps"] >= 512:
                break
            time.sleep(0.05)
        assert proc.poll() is None, log.read_text()
        time.sleep(0.3)  # likely mid-way through the next rollout or checkpoint write
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    record = json.loads(latest.read_text())
    saved = record["timesteps"]
    assert saved >= 512
    for zip_path in (out / "checkpoints").glob("model_*.zip"):  # no truncated checkpoint
        assert _load_ppo(zip_path).num_timesteps == int(zip_path.stem.split("_")[1])
    rows = _rows(out / "eval.csv")
    assert rows and all(float(r["top1"]) >= 0 and r["episodes"] == "4" for r in rows)
    done = subprocess.run(
        [sys.executable, "-m", "training.train", *_tiny_args(out, saved + 512, "--resume")],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert f"at {saved} steps" in done.stdout
    assert _load_ppo(out / "model.zip").num_timesteps == saved + 512
    after = _rows(out / "eval.csv")
    assert after[: len(rows)] == rows and int(after[-1]["timesteps"]) == saved + 512


@pytest.mark.slow
def test_rl_zoo3_reads_our_yaml(tmp_path):
    cmd = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "ppo",
        "--env",
        "pin_env/Pinning-v0",
        "--gym-packages",
        "pin_env",
        "--conf-file",
        str(ROOT / "training" / "hyperparams" / "ppo.yml"),
        "-n",
        "512",
        "-f",
        str(tmp_path / "logs"),
        "--seed",
        "0",
        "--eval-freq",
        "-1",
        "--device",
        "cpu",
        "--n-eval-envs",
        "1",
    ]
    done = subprocess.run(cmd, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    assert list((tmp_path / "logs").rglob("*.zip"))


# --- the node-scoring policy -----------------------------------------------------------------------------
def _scorer_model(env_id="pin_env/Pinning-v0", **env_kwargs):
    from stable_baselines3 import PPO

    from pin_env.policies.scorer import NodeScoringPolicy

    env = gym.make(env_id, **env_kwargs)
    budget = env_id.endswith("Budget-v0")
    G = 1 if budget else len(env.unwrapped._source.gains)
    kwargs = dict(
        num_topologies=env.unwrapped.layout.num_topologies,
        state_dim=env.unwrapped.layout.state_dim,
        num_gains=G,
        budget=budget,
        hidden=16,
    )
    return PPO(
        NodeScoringPolicy, env, n_steps=32, batch_size=32, n_epochs=1, policy_kwargs=kwargs, device="cpu", seed=0
    ), env


def test_policy_kwargs_from_yaml_strings():
    from pin_env.policies.scorer import NodeScoringPolicy
    from training.train import _resolve_policy, load_hyperparams, parse_policy_kwargs

    hp = load_hyperparams("ppo", "pin_env/Pinning-v0", str(ROOT / "training" / "hyperparams" / "ppo_scorer.yml"))
    assert _resolve_policy(hp["policy"]) is NodeScoringPolicy
    assert parse_policy_kwargs(hp["policy_kwargs"])["num_gains"] == 3
    assert _resolve_policy("MlpPolicy") == "MlpPolicy"


def test_scorer_is_permutation_equivariant_and_masks_padding():
    import torch as th

    spec = dict(TINY_SPEC, num_nodes=[4, 6])
    model, env = _scorer_model(scenario=spec, action_format="discrete", max_nodes=7, pool_size=4)
    scorer = model.policy.mlp_extractor
    obs, info = env.reset(seed=3)
    N = info["num_nodes"]
    s = scorer.scores(th.as_tensor(obs[None]))[0].detach().numpy()
    assert np.all(s[N:] < -1e7) and np.all(s[:N] > -1e7)  # padded nodes can never be picked
    glob, nodes, adj = scorer.spec.split(obs[None])
    perm = np.r_[np.random.default_rng(0).permutation(N), np.arange(N, 7)]
    permuted = np.concatenate([glob[0], nodes[0][perm].ravel(), adj[0][:, perm][:, :, perm].ravel()])
    s_perm = scorer.scores(th.as_tensor(permuted[None]))[0].detach().numpy()
    np.testing.assert_allclose(s_perm[:N], s[perm][:N], rtol=1e-4, atol=1e-5)
    value = model.policy.predict_values(th.as_tensor(np.stack([obs, permuted]))).detach().numpy()
    np.testing.assert_allclose(value[0], value[1], rtol=1e-4, atol=1e-5)
    for _ in range(20):  # sampled actions are always real nodes
        action, _ = model.predict(obs, deterministic=False)
        assert int(action) // 2 < N


def test_candidate_speeds_match_the_observation_and_the_core():
    from pin_env.core.average import average_speeds
    from pin_env.core.system import SwitchedSystem
    from pin_env.policies.scorer import ObsSpec, candidate_speeds

    env = gym.make("pin_env/Pinning-v0", scenario=TINY_SPEC, pool_size=4)
    obs, _ = env.reset(seed=1)
    layout, system = env.unwrapped.layout, env.unwrapped.system
    out = candidate_speeds(obs, ObsSpec(3, 2, 2))
    avg = obs[[layout.names().index(f"nodes[{i}].avg_speed[{g}]") for i in range(6) for g in range(2)]]
    np.testing.assert_allclose(out[0].ravel(), avg, rtol=1e-4, atol=1e-4)
    one = SwitchedSystem(
        system.A, system.coupling, system.r, system.laplacians[1:2], dwell=[1.0], check_assumption=False
    )
    np.testing.assert_allclose(out[2], average_speeds(one, [1.0, 5.0]), rtol=1e-4, atol=1e-4)


def test_scoring_agent_works_at_any_size_and_agrees_with_the_env():
    from pin_env.agents.scorer import NodeScoringAgent
    from pin_env.scenarios.generate import generate_scenario

    model, env = _scorer_model(scenario=TINY_SPEC, action_format="discrete", pool_size=4)
    agent = NodeScoringAgent(model)
    obs, _ = env.reset(seed=2)
    action, _ = model.predict(obs, deterministic=True)
    pin = agent.select(env.unwrapped.system, env.unwrapped.period, [1.0, 5.0])
    assert (pin.nodes[0], [1.0, 5.0].index(pin.gains[0])) == divmod(int(action), 2)
    big = generate_scenario(dict(TINY_SPEC, num_nodes=15), np.random.default_rng(0))
    pin = agent.select(big.system, big.period, big.gains)
    assert 0 <= pin.nodes[0] < 15 and pin.gains[0] in big.gains


def test_budget_scorer_never_repeats_a_node():
    from pin_env.agents.scorer import NodeScoringAgent
    from pin_env.scenarios.generate import generate_scenario

    model, env = _scorer_model("pin_env/PinningBudget-v0", scenario=TINY_SPEC, k=3, pool_size=4)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        action, _ = model.predict(obs, deterministic=False)
        obs, _, terminated, _, info = env.step(action)
        assert info["valid"]
    assert terminated
    sc = generate_scenario(dict(TINY_SPEC, num_nodes=9), np.random.default_rng(1))
    pin = NodeScoringAgent(model).select_set(sc.system, sc.period, 5.0, 3)
    assert len(set(pin.nodes)) == 3 and max(pin.nodes) < 9


# --- the multi-controller (PettingZoo) policy -----------------------------------------------------------------
MARL_KWARGS = {"scenario": dict(TINY_SPEC, gains=[5.0]), "num_controllers": 2, "rounds": 2, "pool_size": 8}


def test_multi_controller_layout_and_candidate_speeds_match_the_env_and_the_core():
    from pin_env.core.average import average_speeds_of
    from pin_env.envs import multi_pinning
    from pin_env.policies.scorer import ObsSpec, candidate_speeds

    env = multi_pinning.parallel_env(**MARL_KWARGS)
    spec = ObsSpec(3, 2, 1, controllers=2, multi_round=True)
    obs, _ = env.reset(seed=4)
    names = env.observation_names()
    glob, nodes, adj = spec.split(obs["controller_1"][None])
    assert spec.max_nodes(len(names)) == 6 and glob.shape[1] == spec.num_globals
    assert names[spec.num_globals - 1] == "globals.rounds_left" and names[-2:] == ["agent_id[0]", "agent_id[1]"]
    np.testing.assert_array_equal(spec.agent_id(obs["controller_1"][None])[0], [0.0, 1.0])
    obs, *_ = env.step({"controller_0": 2, "controller_1": 2})  # both on node 2: gains add (w = 10 there)
    speeds = candidate_speeds(obs["controller_0"], spec)[0, :, 0]
    w = np.zeros((6, 6))
    w[:, 2] = 5.0  # the other controller's pin
    w[np.arange(6), np.arange(6)] += 5.0  # this controller's candidate i (i = 2: both there)
    np.testing.assert_allclose(speeds, average_speeds_of(env.system, w), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="controllers"):
        ObsSpec(3, 2, 1, budget=True, controllers=2)


def test_train_multi_agent_through_supersuit_resume_and_play(tmp_path):
    from pin_env.agents.scorer import MultiControllerAgent
    from pin_env.scenarios.generate import generate_scenario
    from training.compare import compare_sets
    from training.train import main

    out = tmp_path / "marl"
    conf = tmp_path / "marl.yml"
    conf.write_text(
        "pin_env/multi_pinning-v0:\n  n_envs: 2\n  policy: 'NodeScoringPolicy'\n  n_steps: 64\n"
        "  batch_size: 64\n  n_epochs: 1\n  gamma: 1.0\n"
        '  policy_kwargs: "dict(num_topologies=3, state_dim=2, num_gains=1, controllers=2, multi_round=True, '
        'hidden=8)"\n'
    )
    args = [
        "--algo",
        "ppo",
        "--env",
        "pin_env/multi_pinning-v0",
        "--conf-file",
        str(conf),
        "--env-kwargs",
        json.dumps(dict(MARL_KWARGS, reward="regret")),
        "--seed",
        "0",
        "--out",
        str(out),
        "--checkpoint-freq",
        "256",
        "--eval-freq",
        "256",
        "--eval-episodes",
        "3",
        "--no-progress",
    ]
    assert main([*args, "--timesteps", "256"]) == 0
    assert main([*args, "--timesteps", "512", "--resume"]) == 0
    model = _load_ppo(out / "model.zip")
    assert model.num_timesteps == 512 and model.n_envs == 4  # 2 copies x 2 controllers
    rows = _rows(out / "eval.csv")
    assert [int(r["timesteps"]) for r in rows] == [256, 512] and all(0 <= float(r["top1"]) <= 1 for r in rows)
    agent = MultiControllerAgent(model)
    sc = generate_scenario(dict(TINY_SPEC, num_nodes=8), np.random.default_rng(5))
    pin = agent.select_set(sc.system, sc.period, 5.0, 2)
    assert 1 <= len(set(pin.nodes)) <= 2 and max(pin.nodes) < 8 and sum(pin.gains) == 10.0
    with pytest.raises(ValueError, match="k = 3"):
        agent.select_set(sc.system, sc.period, 5.0, 3)
    results = compare_sets([sc], 2, 5.0, {}, agent)
    assert results["oracle"]["top1"] == 1.0 and results["policy"]["normalized_regret"] >= 0


def test_train_refuses_dqn_on_the_multi_agent_env(tmp_path, capsys):
    from training.train import main

    with pytest.raises(SystemExit) as exc:
        main(
            [
                "--algo",
                "dqn",
                "--env",
                "pin_env/multi_pinning-v0",
                "--out",
                str(tmp_path / "x"),
                "--conf-file",
                str(ROOT / "training" / "hyperparams" / "ppo_marl.yml"),
            ]
        )
    assert exc.value.code == 2 and "not supported" in capsys.readouterr().err


# --- shipped models ------------------------------------------------------------------------------------------
def _check_shipped_multi_agent(model, info):
    from pin_env.agents.scorer import MultiControllerAgent
    from pin_env.envs import multi_pinning

    env = multi_pinning.parallel_env(**dict(info["env_kwargs"], pool_size=4))
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            actions = {a: model.predict(obs[a], deterministic=True)[0] for a in env.agents}
            for a, action in actions.items():
                assert env.action_space(a).contains(action) and env.action_masks(a)[int(action)]
            obs, _, _, _, infos = env.step(actions)
            assert all(i["valid"] for i in infos.values())
    assert MultiControllerAgent(model).k == info["env_kwargs"]["num_controllers"]


@pytest.mark.parametrize("folder", MODELS, ids=[m.name for m in MODELS])
def test_shipped_model_loads_and_acts_validly(folder):
    from pin_env.agents.scorer import NodeScoringAgent
    from training.train import MULTI_AGENT_ENVS

    assert (folder / "model.zip").stat().st_size < 5 * 2**20
    info = json.loads((folder / "run.json").read_text())
    for key in ("command", "seed", "versions", "train_seconds_total"):
        assert key in info
    model = _load_ppo(folder / "model.zip")
    if info["env"] in MULTI_AGENT_ENVS:
        _check_shipped_multi_agent(model, info)
        return
    env = gym.make(info["env"], **dict(info["env_kwargs"], pool_size=4))
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            assert env.action_space.contains(action)
            assert env.unwrapped.action_masks().reshape(-1)[int(np.ravel(action)[0])]
            obs, _, done, _, step_info = env.step(action)
            assert step_info["valid"]
    assert NodeScoringAgent(model).name


def test_learning_curves_figure_from_the_shipped_eval_csvs(tmp_path, capsys):
    from training.curves import main, read_eval_csv

    data = read_eval_csv(ROOT / "training" / "models" / "ppo-marl-k2")
    assert data["timesteps"] == sorted(data["timesteps"]) and all(0 <= t <= 1 for t in data["top1"])
    out = tmp_path / "curves.png"
    assert (
        main(
            [
                f"marl={ROOT / 'training' / 'models' / 'ppo-marl-k2'}",
                str(ROOT / "training" / "models" / "ppo-scorer-n10" / "eval.csv"),
                "--reference",
                "ceiling=0.744",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert out.stat().st_size > 1000
    with pytest.raises(SystemExit):
        main([str(tmp_path / "nowhere"), "--out", str(out)])
    assert "no eval.csv" in capsys.readouterr().err
