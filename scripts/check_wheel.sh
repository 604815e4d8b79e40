#!/usr/bin/env bash
# The wheel as a user gets it: build it, check what it holds, install it into a clean venv outside the checkout
# (dependencies at the pinned versions of requirements/constraints.txt, torch==2.13.0 for the shipped graph
# networks, stable-baselines3 for the SB3 policy classes), and from a folder outside the checkout run the
# commands a user runs first. Called by scripts/test.sh (so by CI). About a minute with a warm pip cache.
#   PIN_ENV_KEEP_WHEEL_VENV=1 keeps the temporary folder (its path is printed).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
PYTHON=${PYTHON:-python3}
tmp=$(mktemp -d)
if [ "${PIN_ENV_KEEP_WHEEL_VENV:-0}" = "1" ]; then echo "wheel check folder: $tmp"; else trap 'rm -rf "$tmp"' EXIT; fi
start=$(date +%s)

echo "== build the wheel (from the files git tracks or would track: what a clean clone builds)"
mkdir "$tmp/src"
git ls-files -co --exclude-standard -z | xargs -0 tar -cf - | tar -xf - -C "$tmp/src"
.venv/bin/python -m pip wheel "$tmp/src" --no-deps --quiet -w "$tmp/dist" 2>"$tmp/build.log" || { cat "$tmp/build.log"; exit 1; }
wheel=$(ls "$tmp"/dist/*.whl)
ls -l "$wheel" | awk '{printf "%s: %.0f KiB\n", $NF, $5 / 1024}'

echo "== what the wheel holds"
.venv/bin/python - "$wheel" <<'PY'
import collections, sys, zipfile
names = zipfile.ZipFile(sys.argv[1]).namelist()
tops = sorted({n.split("/")[0] for n in names})
print("top level:", ", ".join(tops))
assert [t for t in tops if not t.endswith(".dist-info")] == ["pin_env"], tops  # no top-level agents or training
packages = collections.Counter(n.rsplit("/", 1)[0] for n in names if n.endswith(".py"))
assert "pin_env/agents" in packages and "pin_env/evaluation" in packages, packages
models = sorted(n for n in names if n.startswith("pin_env/models/") and n.endswith(("model.pt", "model.zip")))
print(f"{len(models)} shipped models:", ", ".join(m.split("/", 2)[2].rsplit("/", 1)[0] for m in models))
assert "pin_env/models/gnn-n10/model.pt" in models, models
banned = [n for n in names if any(part in ("tb", "checkpoints", "runs") for part in n.split("/")) or "tfevents" in n
          or n.endswith((".pkl", "replay_buffer.pkl"))]
assert not banned, banned  # no tensorboard log, no checkpoints, no pickles beside the model zips
size = sum(i.file_size for i in zipfile.ZipFile(sys.argv[1]).infolist())
print(f"{len(names)} files, {size / 1024:.0f} KiB uncompressed")
PY

echo "== a clean venv outside the checkout"
"$PYTHON" -m venv "$tmp/venv"
"$tmp/venv/bin/python" -m pip install --quiet -c requirements/constraints.txt torch==2.13.0 stable-baselines3 "$wheel" \
  >"$tmp/install.log" 2>&1 || { cat "$tmp/install.log"; exit 1; }
"$tmp/venv/bin/python" -m pip list 2>/dev/null | grep -i -E "^(pin-env|torch|numpy|gymnasium|stable.baselines3) "
mkdir "$tmp/run"
cd "$tmp/run"
export PATH="$tmp/venv/bin:$PATH" MPLBACKEND=Agg OMP_NUM_THREADS=1
run() { echo "\$ $*"; "$@"; }
run python -c "import gymnasium as gym, pin_env; gym.make('pin_env/Pinning-v0'); print('pin_env', pin_env.__version__, 'from', pin_env.__file__)"
run pin-env rank paper-system-1
run python -c "from pin_env.agents import make_agent; print(make_agent('oracle'))"
run pin-env models
run pin-env evaluate --suite paper-system-1 --count 5 --policy gnn-n10 --no-progress
# an SB3 zip (PPO + pin_env.policies.scorer) plays with no training/ on the path: its row must be scored, not skipped
run pin-env evaluate --suite directed-erdos-renyi-10 --count 5 --agents oracle --policy ppo-scorer-n10 --no-progress | tee "$tmp/ppo.txt"
grep -q '^| `ppo-scorer-n10` | 5 |' "$tmp/ppo.txt"
status=0
pin-env evaluate --suite paper-system-1 --count 5 --policy nosuchname --no-progress 2>"$tmp/err" || status=$?
echo "\$ pin-env evaluate --policy nosuchname -> exit $status: $(cat "$tmp/err")"
[ "$status" = 2 ] && [ "$(wc -l <"$tmp/err")" = 1 ]

echo "== no checkout on the path; every shipped model plays from the installed package"
python - "$root" <<'PY'
import importlib.util, sys
import numpy as np
import gymnasium as gym
import pin_env
from pin_env.agents import make_agent
from pin_env.models import shipped_models
from pin_env.policies.agent import GraphPolicyAgent, load_model
from pin_env.scenarios.generate import generate_scenario

root = sys.argv[1]
assert not pin_env.__file__.startswith(root), pin_env.__file__
for name in ("agents", "training"):
    assert importlib.util.find_spec(name) is None, f"a top-level {name!r} is importable"
try:
    import pin_env.agents as agents
except ImportError as exc:
    raise SystemExit(f"pin_env.agents: {exc}")
assert agents.__file__.startswith(pin_env.__path__[0]), agents.__file__
spec = {"family": "erdos_renyi", "num_nodes": 12, "num_topologies": 3, "edge_prob": 0.3, "gains": [1.0, 5.0, 10.0]}
sc = generate_scenario(spec, np.random.default_rng(0))
for name, model in shipped_models().items():
    if model.path.suffix != ".pt":
        continue
    agent = GraphPolicyAgent.load(name)
    k = load_model(name)[1].get("k", 1)
    pick = agent.select(sc.system, sc.period, sc.gains) if k == 1 else agent.select_set(sc.system, sc.period, 10.0, k)
    print(f"{name}: k = {k}, picks {pick}")
print("make_agent('gnn-n10') ->", make_agent("gnn-n10").select(sc.system, sc.period, sc.gains))
from stable_baselines3 import PPO
from pin_env.policies.sb3 import GraphActorCriticPolicy
env = gym.make("pin_env/Pinning-v0", scenario=spec, observation_format="dict", action_format="discrete", pool_size=2)
pretrained = str(shipped_models()["gnn-n10"].path)
model = PPO(GraphActorCriticPolicy, env, policy_kwargs={"pretrained": pretrained}, device="cpu", n_steps=8, batch_size=8)
obs, _ = env.reset(seed=0)
print("SB3 policy from the wheel plays action", int(model.predict(obs, deterministic=True)[0]))
PY
echo "== wheel check passed in $(( $(date +%s) - start )) s"
