r"""PPO on RLlib (the new API stack): ``python -m training.rllib``.

::

    python -m training.rllib --env pin_env/Pinning-v0 --iterations 20 --out runs/rllib-pinning
    python -m training.rllib --env pin_env/multi_pinning-v0 --iterations 20 --out runs/rllib-multi \
        --num-env-runners 4 --ray-address 10.0.0.1:6379
    python -m training.rllib ... --resume          # continue from DIR/checkpoint to --iterations in all

Runs in the ``.venv-rllib`` environment (``bash scripts/setup.sh --rllib``: RLlib pins another
gymnasium than the main set-up; see the README). ``pin_env/Pinning-v0`` is the single-agent env
(its ``MultiDiscrete`` action has no mask in RLlib's default module: a padded node pins
nothing); ``pin_env/multi_pinning-v0`` goes through RLlib's ``ParallelPettingZooEnv`` with
one PPO module shared by every controller, and its action mask (``info["action_mask"]``)
moved into the observation (``{"action_mask", "observations"}``) for RLlib's action-masking
module, so that padded nodes are never chosen.

Writes to DIR: ``checkpoint/`` (``Algorithm.save_to_path``, replaced atomically after every
iteration: a killed run loses at most one iteration), ``progress.json`` (iterations done, env
steps), ``run.json`` (the arguments) and ``eval.csv`` (top-1 agreement and regret of the greedy
policy against the exact oracle on held-out seeds after every iteration, train.py's columns).
``--ray-address``: join a running cluster (default: ``RAY_ADDRESS``, else a local Ray with
``R + 1`` CPUs that is shut down at the end). A checkpoint is pickled: load only your own.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

from pin_env.core.backends import RayBackend
from pin_env.errors import PinEnvError, ValidationError

#: The envs this script trains, and the RLlib names they are registered under.
ENVS = {"pin_env/Pinning-v0": "pin_env_pinning", "pin_env/multi_pinning-v0": "pin_env_multi_pinning"}
#: The module id of the multi-controller env's shared policy.
SHARED = "shared"


def _masked_parallel_env(**kwargs):
    """multi_pinning-v0 with ``info["action_mask"]`` moved into a Dict observation (RLlib's masking module)."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    from pin_env.envs.multi_pinning import parallel_env

    class MaskInObservation(BaseParallelWrapper):
        def __init__(self, env):
            super().__init__(env)
            self._spaces = {
                a: gym.spaces.Dict(
                    {
                        "action_mask": gym.spaces.Box(0.0, 1.0, (env.action_space(a).n,), dtype=np.float32),
                        "observations": env.observation_space(a),
                    }
                )
                for a in env.possible_agents
            }

        def observation_space(self, agent):
            return self._spaces[agent]

        def _wrap(self, observations, infos):
            return {
                a: {"action_mask": np.asarray(infos[a]["action_mask"], dtype=np.float32), "observations": o}
                for a, o in observations.items()
            }

        def reset(self, seed=None, options=None):
            observations, infos = self.env.reset(seed=seed, options=options)
            return self._wrap(observations, infos), infos

        def step(self, actions):
            observations, rewards, terms, truncs, infos = self.env.step(actions)
            return self._wrap(observations, infos), rewards, terms, truncs, infos

    return MaskInObservation(parallel_env(**kwargs))


def make_env(env_id: str, **kwargs):
    """Return the env RLlib runs: the Gymnasium env, or the wrapped PettingZoo env."""
    if env_id == "pin_env/multi_pinning-v0":
        return _masked_parallel_env(**kwargs)
    import pin_env  # noqa: F401 - registers the Gymnasium ids

    return gym.make(env_id, **kwargs)


def _register(env_id: str) -> str:
    from ray.tune.registry import register_env

    name = ENVS[env_id]
    if env_id == "pin_env/multi_pinning-v0":
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

        register_env(name, lambda config: ParallelPettingZooEnv(make_env(env_id, **dict(config))))
    else:
        register_env(name, lambda config: make_env(env_id, **dict(config)))
    return name


def build_config(args: argparse.Namespace):
    """Return the PPOConfig (new API stack) of a run."""
    from ray.rllib.algorithms.ppo import PPOConfig

    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(_register(args.env), env_config={})
        .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=1)
        .training(
            train_batch_size_per_learner=args.batch_size,
            minibatch_size=min(args.minibatch_size, args.batch_size),
            num_epochs=args.epochs,
            lr=args.lr,
        )
        .debugging(seed=args.seed)
    )
    if args.env == "pin_env/multi_pinning-v0":
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
        from ray.rllib.core.rl_module.rl_module import RLModuleSpec
        from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule

        config = config.multi_agent(policies={SHARED}, policy_mapping_fn=lambda agent_id, *a, **k: SHARED)
        config = config.rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={
                    SHARED: RLModuleSpec(
                        module_class=ActionMaskingTorchRLModule, model_config={"head_fcnet_hiddens": [64, 64]}
                    )
                }
            )
        )
    return config


class GreedyPolicy:
    """An RLlib module seen as an SB3 model (``predict``, ``num_timesteps``) for training.callbacks' evaluation."""

    def __init__(self, module, num_timesteps: int, action_space: gym.Space):
        self.module = module
        self.num_timesteps = int(num_timesteps)
        self.nvec = action_space.nvec if isinstance(action_space, gym.spaces.MultiDiscrete) else None

    def get_vec_normalize_env(self):
        """Return None: RLlib policies have no VecNormalize statistics (SB3's interface)."""
        return None

    def predict(self, obs, deterministic: bool = True):
        """Return (action, None) for one observation, as SB3's ``predict``."""
        import torch
        from ray.rllib.core.columns import Columns

        if isinstance(obs, dict):
            batch = {k: torch.as_tensor(np.asarray(v)[None]) for k, v in obs.items()}
        else:
            batch = torch.as_tensor(np.asarray(obs)[None])
        with torch.no_grad():
            logits = self.module.forward_inference({Columns.OBS: batch})[Columns.ACTION_DIST_INPUTS][0].numpy()
        if self.nvec is None:
            return int(np.argmax(logits)), None
        parts = np.split(logits, np.cumsum(self.nvec)[:-1])
        return np.array([int(np.argmax(p)) for p in parts]), None


def _env_steps(result: dict) -> int:
    for key in ("num_env_steps_sampled_lifetime",):
        if key in result:
            return int(result[key])
        if key in result.get("env_runners", {}):
            return int(result["env_runners"][key])
    return 0


def _save_atomically(algo, out: Path) -> Path:
    """``algo.save_to_path`` into DIR/checkpoint, replacing the old one only once the new one is complete."""
    target, tmp, old = out / "checkpoint", out / f".checkpoint-{os.getpid()}", out / ".checkpoint-old"
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp.resolve()))
    shutil.rmtree(old, ignore_errors=True)
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)
    return target


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``python -m training.rllib``."""
    p = argparse.ArgumentParser(
        prog="python -m training.rllib",
        description="PPO on RLlib's new API stack for "
        "pin_env/Pinning-v0 or pin_env/multi_pinning-v0, with oracle evaluation.",
    )
    p.add_argument("--env", required=True, choices=sorted(ENVS))
    p.add_argument("--iterations", type=int, required=True, metavar="K", help="training iterations in all")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="join the Ray cluster at HOST:PORT (default: RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument("--num-env-runners", type=int, default=1, metavar="R", help="env runner actors (default 1)")
    p.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=2000, help="env steps per iteration (default 2000)")
    p.add_argument("--minibatch-size", type=int, default=128)
    p.add_argument("--epochs", type=int, default=10, help="passes over each batch (default 10)")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--eval-episodes", type=int, default=50, help="held-out scenarios per evaluation (0: none)")
    p.add_argument("--eval-seed", type=int, default=10**6, help="first seed of the held-out scenarios")
    args = p.parse_args(argv)
    for name, low in (
        ("iterations", 0),
        ("num_env_runners", 0),
        ("batch_size", 1),
        ("minibatch_size", 1),
        ("epochs", 1),
        ("eval_episodes", 0),
    ):
        if getattr(args, name) < low:
            raise ValidationError("--" + name.replace("_", "-"), getattr(args, name), f"an integer ≥ {low}")
    return args


def run(args: argparse.Namespace) -> dict:
    """Train (or resume) and evaluate; returns the last progress record."""
    from training.callbacks import OracleEvalCallback

    out = Path(args.out)
    progress_path = out / "progress.json"
    if args.resume:
        if not (out / "checkpoint").is_dir() or not progress_path.is_file():
            raise PinEnvError(f"--resume: no checkpoint in {out} (DIR/checkpoint and DIR/progress.json)")
        progress = json.loads(progress_path.read_text(encoding="utf-8"))
    else:
        if (out / "checkpoint").exists():
            raise PinEnvError(f"--out {out}: holds a checkpoint already (use --resume, or another DIR)")
        out.mkdir(parents=True, exist_ok=True)
        progress = {"iterations": 0, "env_steps": 0}
    _write_json(out / "run.json", {k: v for k, v in vars(args).items()})
    eval_kwargs = {"oracle_in_info": True}
    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    multi = args.env == "pin_env/multi_pinning-v0"
    evaluator = OracleEvalCallback(
        lambda: make_env(args.env, **eval_kwargs), seeds, 1, out / "eval.csv", parallel=multi
    )
    evaluator.resume_at(int(progress["env_steps"]))
    with RayBackend(address=args.ray_address, num_cpus=args.num_env_runners + 1):
        algo = build_config(args).build_algo()
        try:
            if args.resume:
                algo.restore_from_path(str((out / "checkpoint").resolve()))
                print(f"resumed from {out / 'checkpoint'} after {progress['iterations']} iterations")
            probe = make_env(args.env)
            action_space = probe.action_space(probe.possible_agents[0]) if multi else probe.action_space
            probe.close()
            while progress["iterations"] < args.iterations:
                start = time.perf_counter()
                result = algo.train()
                progress = {
                    "iterations": progress["iterations"] + 1,
                    "env_steps": _env_steps(result) or progress["env_steps"] + args.batch_size,
                }
                _save_atomically(algo, out)
                _write_json(progress_path, progress)
                line = (
                    f"iteration {progress['iterations']}: {progress['env_steps']} env steps, "
                    f"{time.perf_counter() - start:.1f} s"
                )
                if seeds:
                    module = algo.get_module(SHARED if multi else "default_policy")
                    score = evaluator.evaluate(GreedyPolicy(module, progress["env_steps"], action_space))
                    line += f"; top-1 {score['top1']:.3f}, mean regret {score['regret']:.4g}"
                print(line, flush=True)
        finally:
            algo.stop()
    return progress


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m training.rllib``; return the exit status."""
    try:
        run(parse_args(argv))
    except (PinEnvError, ValueError, OSError) as exc:
        print(f"training.rllib: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("training.rllib: interrupted (the last checkpoint is kept)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
