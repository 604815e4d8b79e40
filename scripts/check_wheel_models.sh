#!/usr/bin/env bash
# Build the wheel, install it (no deps; they come from .venv) into a folder outside the checkout, and load
# and play every shipped switching-graph model from there (no checkout on sys.path, `training` not importable).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
.venv/bin/python -m pip wheel . --no-deps -q -w "$tmp/dist" >/dev/null 2>&1
.venv/bin/python -m pip install -q --no-deps --target "$tmp/site" "$tmp"/dist/*.whl >/dev/null 2>&1
for m in training/models/gnn-*/model.pt; do cp "$m" "$tmp/$(basename "$(dirname "$m")").pt"; done
cd "$tmp"
PYTHONPATH="$tmp/site" "$root/.venv/bin/python" - <<'PY'
import glob, importlib.util
import numpy as np
import gymnasium as gym
import pin_env
from pin_env.policies.agent import GraphPolicyAgent, load_model
from pin_env.scenarios.generate import generate_scenario
assert pin_env.__file__.startswith(glob.os.getcwd()), pin_env.__file__
assert importlib.util.find_spec("training") is None
spec = {"family": "erdos_renyi", "num_nodes": 12, "num_topologies": 3, "edge_prob": 0.3, "gains": [1.0, 5.0, 10.0]}
sc = generate_scenario(spec, np.random.default_rng(0))
for path in sorted(glob.glob("*.pt")):
    agent = GraphPolicyAgent.load(path)
    k = load_model(path)[1].get("k", 1)
    pick = agent.select(sc.system, sc.period, sc.gains) if k == 1 else agent.select_set(sc.system, sc.period, 10.0, k)
    print(f"{path}: k = {k}, picks {pick}")
from stable_baselines3 import PPO
from pin_env.policies.sb3 import GraphActorCriticPolicy
env = gym.make("pin_env/Pinning-v0", scenario=spec, observation_format="dict", action_format="discrete", pool_size=2)
model = PPO(GraphActorCriticPolicy, env, policy_kwargs={"pretrained": sorted(glob.glob("gnn-n10.pt"))[0]},
            device="cpu", n_steps=8, batch_size=8)
obs, _ = env.reset(seed=0)
print("SB3 policy from the wheel plays action", int(model.predict(obs, deterministic=True)[0]))
PY
