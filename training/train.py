r"""Train an SB3 policy on a pin_env environment, with atomic checkpoints and ``--resume``.

    python -m training.train --algo ppo --env pin_env/Pinning-v0 --env-kwargs '{"pool_size": 1024}' \
        --timesteps 100000 --seed 0 [--resume] [--out runs/ppo-pinning-s0]

Hyperparameters come from ``training/hyperparams/<algo>.yml`` (rl-zoo3's format: a top-level key per env id
or ``default``; ``n_envs``, ``n_timesteps``, ``policy``, ``policy_kwargs`` (a string in a small literal
grammar, :func:`parse_policy_kwargs`: never ``eval``), ``normalize``,
``env_kwargs``, and the algorithm's own arguments), so the same files work with
``python -m rl_zoo3.train --algo ppo --env pin_env/Pinning-v0 --gym-packages pin_env --conf-file ...``.

The run folder holds ``checkpoints/`` (atomic, see :mod:`training.checkpoints`), ``tb/`` (TensorBoard),
``eval.csv`` (top-1 agreement and regret against the oracle on held-out seeds, one row per evaluation),
``model.zip`` and ``vecnormalize.pkl`` (final, written atomically), ``sessions.json`` (training time of
every session, killed ones included) and ``run.json`` (command, seed, versions, wall time summed over
the sessions). A run killed at any point resumes with ``--resume``, also after its last checkpoint or
with ``--timesteps 0``; temporary files of a killed write are removed when the next session starts.

Trusted input only: ``--resume`` loads the checkpoint's model zip, ``vecnormalize.pkl`` and replay
buffer, which unpickle Python objects (SB3's format) and can run code; resume only folders you wrote.
Bad arguments exit with status 2 and one line on stderr.

``--env pin_env/multi_pinning-v0`` trains the PettingZoo multi-controller env through SuperSuit
(:func:`pin_env.policies.sb3_marl.make_sb3_vec_env`: one vector slot per controller, one shared
policy that tells the controllers apart by the observation's one-hot id); its oracle evaluation
compares the joint pinning after the last round with the exact best joint pinning.
"""

from __future__ import annotations

import argparse
import ast
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

from pin_env.agents.loading import ALGOS, algorithm_class, load_model, load_vecnormalize
from pin_env.checks import short_repr

ZOO_KEYS = {
    "n_envs",
    "n_timesteps",
    "policy",
    "policy_kwargs",
    "normalize",
    "normalize_kwargs",
    "env_kwargs",
    "env_wrapper",
    "callback",
    "frame_stack",
    "vec_env_wrapper",
}
HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"
#: PettingZoo environments, trained through SuperSuit (parameter sharing) instead of ``gym.make``.
MULTI_AGENT_ENVS = ("pin_env/multi_pinning-v0",)


def load_hyperparams(algo: str, env_id: str, path: str | None = None) -> dict[str, Any]:
    """Return the YAML section for ``env_id`` (or ``default``) of ``hyperparams/<algo>.yml``."""
    import yaml

    file = Path(path) if path else HYPERPARAMS / f"{algo}.yml"
    data = yaml.safe_load(file.read_text(encoding="utf-8")) or {}
    if env_id in data:
        return dict(data[env_id])
    if "default" in data:
        return dict(data["default"])
    raise SystemExit(f"train: error: {file} has no section for {env_id!r} (nor 'default')")


#: Largest nesting depth and length of a ``policy_kwargs`` string.
_KWARGS_MAX_DEPTH = 20
_KWARGS_MAX_CHARS = 10_000


def parse_policy_kwargs(text: str | dict | None) -> dict:
    """``policy_kwargs`` of a YAML file: a dict, or a string in a small whitelisted grammar (no ``eval``).

    The string is parsed with :func:`ast.parse` and only these are accepted: numbers, strings,
    ``True``/``False``/``None``, lists, tuples, dicts with string keys, ``dict(key=value, ...)``,
    ``nn.<activation>`` (a class of ``torch.nn.modules.activation``, e.g. ``nn.ReLU``) and
    ``policies.<name>`` (a name of :mod:`pin_env.policies.scorer`), e.g.
    ``"dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), activation_fn=nn.Tanh)"``. Anything else
    (attribute chains, other calls, names, operators) raises ``ValueError`` naming ``policy_kwargs``.
    """
    if text is None:
        return {}
    if isinstance(text, dict):
        return text
    if not isinstance(text, str) or len(text) > _KWARGS_MAX_CHARS:
        raise ValueError(
            f"policy_kwargs: got {short_repr(str(text))}; expected a dict or a string "
            f'"dict(...)" of at most {_KWARGS_MAX_CHARS} characters'
        )
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise ValueError(
            f"policy_kwargs: got {short_repr(text)} (not parsable: {exc.__class__.__name__}); "
            'expected a string "dict(...)"'
        ) from None
    result = _kwargs_value(tree.body, 0, text)
    if not isinstance(result, dict):
        raise ValueError(f"policy_kwargs: got {short_repr(text)}; expected a dict(...)")
    return result


def _kwargs_fail(text: str, node, why: str):
    """Raise the ValueError of a ``policy_kwargs`` string that leaves the grammar, quoting the offending part."""
    snippet = ast.get_source_segment(text, node) if hasattr(node, "lineno") else text
    raise ValueError(
        f"policy_kwargs: got {short_repr(str(snippet))} ({why}); expected literals, dict(...), "
        "nn.<activation> or policies.<name>"
    )


def _kwargs_value(node, depth: int, text: str):
    """Return the value of one node of a ``policy_kwargs`` string (the grammar of :func:`parse_policy_kwargs`)."""
    if depth > _KWARGS_MAX_DEPTH:
        _kwargs_fail(text, node, "nested too deeply")
    if isinstance(node, (ast.Constant, ast.UnaryOp)):
        return _kwargs_number(node, text)
    if isinstance(node, (ast.List, ast.Tuple)):
        items = [_kwargs_value(e, depth + 1, text) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    if isinstance(node, ast.Dict):
        if any(k is None or not (isinstance(k, ast.Constant) and isinstance(k.value, str)) for k in node.keys):
            _kwargs_fail(text, node, "a dict key that is not a string")
        return {k.value: _kwargs_value(v, depth + 1, text) for k, v in zip(node.keys, node.values, strict=True)}
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
        if node.args or any(k.arg is None for k in node.keywords):
            _kwargs_fail(text, node, "dict() takes only key=value arguments here")
        return {k.arg: _kwargs_value(k.value, depth + 1, text) for k in node.keywords}
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        return _kwargs_name(node, text)
    _kwargs_fail(text, node, "not in the accepted grammar")


def _kwargs_number(node, text: str):
    """Return a constant (None, a bool, a number, a string) or a signed number."""
    if isinstance(node, ast.Constant) and (node.value is None or isinstance(node.value, (bool, int, float, str))):
        return node.value
    if (
        isinstance(node, ast.UnaryOp)
        and isinstance(node.op, (ast.USub, ast.UAdd))
        and isinstance(node.operand, ast.Constant)
        and type(node.operand.value) in (int, float)
    ):
        return -node.operand.value if isinstance(node.op, ast.USub) else node.operand.value
    _kwargs_fail(text, node, "not in the accepted grammar")


def _kwargs_name(node: ast.Attribute, text: str):
    """Return ``nn.<activation>`` (torch) or ``policies.<name>`` (:mod:`pin_env.policies.scorer`)."""
    import torch.nn.modules.activation as activations  # torch and SB3: the train extra

    from pin_env.policies import scorer as policies

    if node.value.id == "nn" and node.attr in activations.__all__:
        return getattr(activations, node.attr)
    if node.value.id == "policies" and node.attr in policies.__all__:
        return getattr(policies, node.attr)
    _kwargs_fail(text, node, "not in the accepted grammar")


def _resolve_policy(name):
    """Resolve a policy name of a YAML file.

    An SB3 alias ("MlpPolicy") stays a string; a class of :mod:`pin_env.policies.scorer` or of
    :mod:`pin_env.policies.sb3` (``GraphActorCriticPolicy``, ``MultiControllerGraphPolicy``) is looked up.
    """
    from pin_env.policies import scorer as policies

    if isinstance(name, str) and name.split(".")[-1] in policies.__all__ and name.endswith("Policy"):
        return getattr(policies, name.split(".")[-1])
    if isinstance(name, str) and name.split(".")[-1] in ("GraphActorCriticPolicy", "MultiControllerGraphPolicy"):
        from pin_env.policies import sb3

        return getattr(sb3, name.split(".")[-1])
    return name


def package_versions() -> dict[str, str]:
    """Return the versions of the packages a run depends on (for run.json)."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("pin-env", "numpy", "scipy", "gymnasium", "stable-baselines3", "sb3-contrib", "torch"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of ``python -m training.train``."""
    p = argparse.ArgumentParser(prog="python -m training.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=tuple(ALGOS), required=True)
    p.add_argument("--env", default="pin_env/Pinning-v0", help="a registered env id (default pin_env/Pinning-v0)")
    p.add_argument("--env-kwargs", default="{}", help="JSON object of env kwargs (merged over the YAML's)")
    p.add_argument("--timesteps", type=int, default=None, help="total environment steps (default: the YAML's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>-<env>-s<seed>)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's last checkpoint")
    p.add_argument("--conf-file", default=None, help="hyperparameter YAML (default training/hyperparams/<algo>.yml)")
    p.add_argument("--checkpoint-freq", type=int, default=10_000, help="steps between checkpoints")
    p.add_argument("--eval-freq", type=int, default=10_000, help="steps between oracle evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=200, help="held-out scenarios per evaluation")
    p.add_argument("--eval-seed", type=int, default=10**6, help="first seed of the held-out scenarios")
    p.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        help="stop training after this many seconds of this session (a checkpoint is written)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: the env uses the other core)")
    p.add_argument(
        "--env-workers",
        type=int,
        default=0,
        help="processes stepping the envs (0 or 1: in this process; more: SB3's SubprocVecEnv, "
        "or SuperSuit's processes for the multi-controller env)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0)
    return p


def _fail(message: str) -> SystemExit:
    """Print one line ``train: error: ...`` to stderr; the SystemExit to raise (status 2)."""
    text = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in message)
    print(f"train: error: {text}", file=sys.stderr)
    return SystemExit(2)


def _run_folder(path: Path) -> Path:
    """Create the run folder (and its checkpoints/) or fail with one line."""
    try:
        (path / "checkpoints").mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except (OSError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise _fail(
            f"--out: got {str(path)[:200]!r} ({exc.__class__.__name__}: {why}); "
            "expected a folder that can be created and written"
        ) from None
    return path


def _cli_env_kwargs(args: argparse.Namespace) -> dict:
    """Check the numeric options and return ``--env-kwargs`` as a dict (a one-line error otherwise)."""
    try:
        env_kwargs_cli = json.loads(args.env_kwargs)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise _fail(f"--env-kwargs: invalid JSON ({getattr(exc, 'msg', 'nested too deeply')})") from None
    if not isinstance(env_kwargs_cli, dict):
        raise _fail("--env-kwargs: expected a JSON object")
    for name in ("timesteps", "checkpoint_freq", "eval_freq", "eval_episodes"):
        value = getattr(args, name)
        if value is not None and value < 0:
            raise _fail(f"--{name.replace('_', '-')}: got {value}; expected an integer ≥ 0")
    return env_kwargs_cli


def _settings(args: argparse.Namespace, env_kwargs_cli: dict) -> dict[str, Any]:
    """Read the run's settings from the hyperparameter YAML and the command line.

    Returns ``env_kwargs``, ``n_envs``, ``total``, ``policy``, ``policy_kwargs``, ``normalize``,
    ``normalize_kwargs`` and ``hp`` (the remaining keyword arguments of the algorithm).
    """
    hp = load_hyperparams(args.algo, args.env, args.conf_file)
    env_kwargs = dict(hp.pop("env_kwargs", {}) or {})
    env_kwargs.update(env_kwargs_cli)
    n_envs = int(hp.pop("n_envs", 1))
    total = int(args.timesteps if args.timesteps is not None else float(hp.pop("n_timesteps", 100_000)))
    hp.pop("n_timesteps", None)
    policy = _resolve_policy(hp.pop("policy", "MlpPolicy"))
    try:
        policy_kwargs = parse_policy_kwargs(hp.pop("policy_kwargs", None))
    except ValueError as exc:
        raise _fail(str(exc)) from None
    normalize = hp.pop("normalize", False)
    normalize_kwargs = hp.pop("normalize_kwargs", {}) or {}
    for key in ZOO_KEYS & set(hp):
        raise _fail(f"the YAML key {key!r} is not supported by this script")
    if args.algo == "dqn":
        env_kwargs.setdefault("action_format", "discrete")
    return {
        "env_kwargs": env_kwargs,
        "n_envs": n_envs,
        "total": total,
        "policy": policy,
        "policy_kwargs": policy_kwargs,
        "normalize": normalize,
        "normalize_kwargs": normalize_kwargs,
        "hp": hp,
    }


def _make_venv(args: argparse.Namespace, env_kwargs: dict, n_envs: int, multi_agent: bool):
    """Build the vectorized training env (SuperSuit for a PettingZoo env); bad kwargs fail before any worker."""
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env  # SB3: the train extra

    if multi_agent:
        if args.algo in ("dqn", "maskable_ppo"):
            raise _fail(f"--algo {args.algo} is not supported for {args.env} (use ppo or a2c)")
        from pin_env.envs import multi_pinning
        from pin_env.policies.sb3_marl import make_sb3_vec_env

        multi_pinning.parallel_env(**env_kwargs).close()  # fail fast on bad kwargs
        # SuperSuit: one vector slot per controller, one policy shared by all (n_envs copies of the env)
        return make_sb3_vec_env(n_envs, seed=args.seed, num_cpus=args.env_workers, **env_kwargs)
    gym.make(args.env, **env_kwargs).close()  # fail fast on bad kwargs, before any worker starts
    vec_env_cls = None
    if args.env_workers > 1:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        vec_env_cls = SubprocVecEnv
    return make_vec_env(
        args.env,
        n_envs=n_envs,
        seed=args.seed,
        env_kwargs=env_kwargs,
        vec_env_cls=vec_env_cls,
        vec_env_kwargs={"start_method": "fork"} if vec_env_cls is not None else None,
    )


def _build_model(args: argparse.Namespace, venv, record: dict | None, settings: dict, out: Path):
    """Build the model: resumed from the checkpoint ``record`` (with its VecNormalize and replay buffer) or new."""
    from stable_baselines3.common.vec_env import VecNormalize  # SB3: the train extra

    if settings["normalize"]:
        nk = {"norm_reward": False} | (
            settings["normalize_kwargs"] if isinstance(settings["normalize_kwargs"], dict) else {}
        )
        venv = (
            load_vecnormalize(record["vecnormalize"], venv)
            if record and "vecnormalize" in record
            else VecNormalize(venv, **nk)
        )
    cls = algorithm_class(args.algo)
    if record:
        model = load_model(cls, record["model"], env=venv)
        if "replay_buffer" in record:
            model.load_replay_buffer(record["replay_buffer"])
        print(f"resumed from {record['model']} at {model.num_timesteps} steps")
        return model
    return cls(
        settings["policy"],
        venv,
        seed=args.seed,
        device="cpu",
        tensorboard_log=str(out / "tb"),
        policy_kwargs=settings["policy_kwargs"],
        verbose=args.verbose,
        **settings["hp"],
    )


def _eval_callback(args: argparse.Namespace, env_kwargs: dict, out: Path, multi_agent: bool):
    """Build the oracle evaluation callback (None with ``--eval-freq 0`` or ``--eval-episodes 0``)."""
    import gymnasium as gym

    from training.callbacks import OracleEvalCallback

    if not (args.eval_freq > 0 and args.eval_episodes > 0):
        return None
    eval_kwargs = dict(env_kwargs, oracle_in_info=True)
    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    if multi_agent:
        from pin_env.envs import multi_pinning

        make_eval = lambda: multi_pinning.parallel_env(**eval_kwargs)
    else:
        make_eval = lambda: gym.make(args.env, **eval_kwargs)
    return OracleEvalCallback(
        make_eval,
        seeds,
        args.eval_freq,
        out / "eval.csv",
        masked=args.algo == "maskable_ppo",
        verbose=1,
        parallel=multi_agent,
    )


def _save(out: Path, model, eval_cb) -> None:
    """Save the model (and VecNormalize statistics) atomically, and evaluate the final model once."""
    from stable_baselines3.common.vec_env import VecNormalize  # SB3: the train extra

    from training.checkpoints import atomic_write

    atomic_write(out / "model.zip", lambda tmp: model.save(tmp))
    vecnorm = model.get_vec_normalize_env()
    if isinstance(vecnorm, VecNormalize):
        atomic_write(out / "vecnormalize.pkl", lambda tmp: vecnorm.save(tmp))
    if eval_cb is not None and not eval_cb.evaluated_at(int(model.num_timesteps)):
        eval_cb.evaluate(model)
    elif eval_cb is not None and eval_cb.last is None:
        eval_cb.last = {k: float(v) for k, v in eval_cb.rows()[-1].items() if k != "timesteps"}


def _run_info(args: argparse.Namespace, argv, settings: dict, model, clock, eval_cb) -> dict:
    """Return the run's ``run.json``."""
    policy = settings["policy"]
    info = {
        "command": "python -m training.train " + " ".join(sys.argv[1:] if argv is None else argv),
        "algo": args.algo,
        "env": args.env,
        "env_kwargs": settings["env_kwargs"],
        "seed": args.seed,
        "timesteps": int(model.num_timesteps),
        "train_seconds_this_session": round(clock.entry["train_seconds"], 1),
        "hyperparams": {
            k: (v if isinstance(v, (int, float, str, bool)) else str(v)) for k, v in settings["hp"].items()
        },
        "policy": getattr(policy, "__name__", str(policy)),
        "policy_kwargs": str(settings["policy_kwargs"]),
        "versions": package_versions(),
        "final_eval": eval_cb.last if eval_cb is not None else None,
    }
    info["train_seconds_total"] = round(clock.total_seconds, 1)  # every session of the run, kills included
    info["sessions"] = len(clock.sessions)
    return info


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.train``; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0; bad input raises ``SystemExit`` with one line.
    """
    args = build_parser().parse_args(argv)
    env_kwargs_cli = _cli_env_kwargs(args)

    import torch  # torch and SB3: the train extra
    from stable_baselines3.common.callbacks import CallbackList

    import pin_env  # noqa: F401  (registers the environments)
    from training.callbacks import StopAfterSeconds
    from training.checkpoints import (
        AtomicCheckpointCallback,
        SessionClock,
        atomic_write_text,
        latest_checkpoint,
        remove_temporaries,
    )

    torch.set_num_threads(max(1, args.threads))
    settings = _settings(args, env_kwargs_cli)
    env_kwargs = settings["env_kwargs"]
    short = args.env.split("/")[-1].split("-")[0].lower()
    out = _run_folder(Path(args.out or f"runs/{args.algo}-{short}-s{args.seed}"))
    ckpt_dir = out / "checkpoints"
    for folder in (out, ckpt_dir):  # what a killed atomic write left behind
        remove_temporaries(folder)
    try:
        record = latest_checkpoint(ckpt_dir) if args.resume else None
    except ValueError as exc:
        raise _fail(f"--resume: {exc}") from None
    multi_agent = args.env in MULTI_AGENT_ENVS
    venv = _make_venv(args, env_kwargs, settings["n_envs"], multi_agent)
    if args.resume and record is None:
        print(f"no checkpoint in {ckpt_dir}: starting from scratch")
    model = _build_model(args, venv, record, settings, out)
    remaining = settings["total"] - int(model.num_timesteps)

    clock = SessionClock(out, resume=args.resume)
    callbacks = [clock, AtomicCheckpointCallback(args.checkpoint_freq, ckpt_dir)]
    eval_cb = _eval_callback(args, env_kwargs, out, multi_agent)
    if eval_cb is not None:
        callbacks.append(eval_cb)
    if args.max_seconds is not None:
        callbacks.append(StopAfterSeconds(args.max_seconds))
    start = time.perf_counter()
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList(callbacks),
            reset_num_timesteps=record is None,
            tb_log_name="run",
            progress_bar=not args.no_progress,
        )
    else:  # finished already (or --timesteps 0): nothing to train
        clock.write()
        if eval_cb is not None:
            eval_cb.resume_at(int(model.num_timesteps))
    elapsed = time.perf_counter() - start
    _save(out, model, eval_cb)
    info = _run_info(args, argv, settings, model, clock, eval_cb)
    atomic_write_text(out / "run.json", json.dumps(info, indent=2) + "\n")
    print(f"saved {out / 'model.zip'} after {model.num_timesteps} steps ({elapsed:.0f} s)")
    if eval_cb is not None and eval_cb.last:
        print(
            f"oracle agreement {eval_cb.last['top1']:.3f}, "
            f"mean normalized regret {eval_cb.last['normalized_regret']:.4f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
