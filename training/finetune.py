r"""PPO fine-tuning of a pretrained switching-graph network in SB3, then one model folder for both phases.

    python -m training.finetune --pretrained runs/gnn-n10-pre --out runs/gnn-n10 --timesteps 200000 \
        --max-seconds 600 [--env pin_env/Pinning-v0] [--resume]

The PPO run is :mod:`training.train` (``--algo ppo``, hyperparameters from ``training/hyperparams/ppo_gnn.yml``
with ``policy_kwargs.pretrained`` set to the pretrained ``model.pt``; its checkpoints, ``--resume``, oracle
evaluation into TensorBoard and ``eval.csv``, ``run.json`` and progress bar) in ``OUT/ppo``. Then ``OUT``
gets ``model.pt`` (the fine-tuned network, loadable by :mod:`pin_env.policies.agent` without SB3),
``eval.csv`` (the pretraining rows, then the PPO rows: ``phase`` pretrain / ppo) and ``run.json``
(``{"pretrain": ..., "ppo": ..., "train_seconds_total": ...}``), so the docs can say what RL adds.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from pin_env.agents.loading import load_model as load_sb3_model
from training.pretrain import EVAL_FIELDS

CONF = Path(__file__).resolve().parent / "hyperparams" / "ppo_gnn.yml"
#: ``--env pin_env/multi_pinning-v0``: the k controllers (MultiControllerGraphPolicy), through SuperSuit.
MARL_CONF = Path(__file__).resolve().parent / "hyperparams" / "gnn_marl.yml"
BUDGET_ENVS = ("pin_env/PinningBudget-v0",)


def pretrained_baseline(model, pretrained: Path, env_id: str, ppo_run: Path, episodes: int) -> dict:
    """Evaluate the pretrained network before any PPO update: the step-0 row of the PPO phase.

    The PPO run's oracle evaluation (same env kwargs, same held-out seeds) of the pretrained network.
    """
    import gymnasium as gym

    from pin_env.policies.agent import load_model
    from training.callbacks import evaluate_on_env, evaluate_on_parallel_env
    from training.train import MULTI_AGENT_ENVS

    info = json.loads(ppo_run.read_text())
    kwargs = dict(info["env_kwargs"], oracle_in_info=True)
    seeds = list(range(10**6, 10**6 + episodes))  # training.train's default --eval-seed
    net, _ = load_model(pretrained)
    trained = {k: v.clone() for k, v in model.policy.net.state_dict().items()}
    model.policy.net.load_state_dict(net.state_dict())
    try:
        if env_id in MULTI_AGENT_ENVS:
            from pin_env.envs import multi_pinning

            return evaluate_on_parallel_env(model, lambda: multi_pinning.parallel_env(**kwargs), seeds)
        return evaluate_on_env(model, lambda: gym.make(env_id, **kwargs), seeds)
    finally:
        model.policy.net.load_state_dict(trained)


def _read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def merged_eval_rows(
    pretrain_csv: Path, ppo_csv: Path, pretrain_seconds: float, baseline: dict | None = None
) -> list[dict]:
    """Merge the pretraining rows and then the PPO rows, in the same columns.

    ``samples``: env steps after pretraining's samples; ``seconds``: wall time since PPO started plus the
    pretraining time; ``baseline`` (the pretrained network on PPO's evaluation seeds) is PPO's step-0 row.
    """
    rows = _read_csv(pretrain_csv) if pretrain_csv.exists() else []
    base = int(rows[-1]["samples"]) if rows else 0
    if baseline is not None:
        rows.append(
            {
                "phase": "ppo",
                "step": 0,
                "samples": base,
                "seconds": pretrain_seconds,
                "top1": baseline["top1"],
                "within_1pct": "",
                "normalized_regret": baseline["normalized_regret"],
                "median_normalized_regret": "",
                "loss": "",
            }
        )
    if ppo_csv.exists():
        ppo = _read_csv(ppo_csv)
        t0 = float(ppo[0]["wall_time"]) if ppo else 0.0
        for r in ppo:
            rows.append(
                {
                    "phase": "ppo",
                    "step": r["timesteps"],
                    "samples": base + int(r["timesteps"]),
                    "seconds": round(pretrain_seconds + float(r["wall_time"]) - t0, 1),
                    "top1": r["top1"],
                    "within_1pct": "",
                    "normalized_regret": r["normalized_regret"],
                    "median_normalized_regret": "",
                    "loss": "",
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m training.finetune``; return the exit status."""
    import yaml

    from pin_env.policies.agent import load_model, save_model
    from training import train
    from training.checkpoints import atomic_write_text

    p = argparse.ArgumentParser(prog="python -m training.finetune", description=__doc__.split("\n\n")[0])
    p.add_argument("--pretrained", required=True, help="a training.pretrain run folder (model.pt, run.json)")
    p.add_argument("--out", required=True)
    p.add_argument("--env", default="pin_env/Pinning-v0")
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--max-seconds", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-freq", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=200)
    p.add_argument("--env-kwargs", default="{}")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    pre = Path(args.pretrained)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _, meta = load_model(pre / "model.pt")
    multi = args.env in train.MULTI_AGENT_ENVS
    section = dict(yaml.safe_load((MARL_CONF if multi else CONF).read_text())[args.env])
    budget = args.env in BUDGET_ENVS
    if multi:  # the controllers and rounds of the env section
        env_kwargs = section["env_kwargs"]
        k, rounds = int(env_kwargs.get("num_controllers", 2)), int(env_kwargs.get("rounds", 1))
        section["policy_kwargs"] = (
            f"dict(pretrained={str(pre / 'model.pt')!r}, controllers={k}, rounds={rounds}, temperature=0.25)"
        )
        extra = {"k": k, "controllers": k, "rounds": rounds}
    else:
        section["policy_kwargs"] = f"dict(pretrained={str(pre / 'model.pt')!r}, budget={budget})"
        extra = {"k": 2 if budget else meta.get("k", 1)}
    conf = out / "ppo_conf.yml"
    conf.write_text(yaml.safe_dump({args.env: section}, sort_keys=False))
    cmd = [
        "--algo",
        "ppo",
        "--env",
        args.env,
        "--conf-file",
        str(conf),
        "--timesteps",
        str(args.timesteps),
        "--seed",
        str(args.seed),
        "--out",
        str(out / "ppo"),
        "--eval-freq",
        str(args.eval_freq),
        "--eval-episodes",
        str(args.eval_episodes),
        "--env-kwargs",
        args.env_kwargs,
        "--checkpoint-freq",
        str(args.eval_freq),
    ]
    if args.max_seconds is not None:
        cmd += ["--max-seconds", str(args.max_seconds)]
    if args.resume:
        cmd.append("--resume")
    if args.no_progress:
        cmd.append("--no-progress")
    code = train.main(cmd)
    if code:
        return code
    model = load_sb3_model("ppo", out / "ppo" / "model.zip")
    baseline = pretrained_baseline(model, pre / "model.pt", args.env, out / "ppo" / "run.json", args.eval_episodes)
    save_model(out / "model.pt", model.policy.net, dict(meta, **extra, trained_on="supervised oracle labels, then PPO"))
    pre_info = json.loads((pre / "run.json").read_text())
    ppo_info = json.loads((out / "ppo" / "run.json").read_text())
    rows = merged_eval_rows(pre / "eval.csv", out / "ppo" / "eval.csv", pre_info["train_seconds_total"], baseline)
    with (out / "eval.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=EVAL_FIELDS)
        w.writeheader()
        w.writerows(rows)
    info = {
        "command": "python -m training.finetune " + " ".join(sys.argv[1:] if argv is None else argv),
        "pretrain": pre_info,
        "ppo": ppo_info,
        "train_seconds_total": round(pre_info["train_seconds_total"] + ppo_info["train_seconds_total"], 1),
    }
    atomic_write_text(out / "run.json", json.dumps(info, indent=2) + "\n")
    print(
        f"saved {out / 'model.pt'} (pretraining {pre_info['train_seconds_total']:.0f} s + PPO "
        f"{ppo_info['train_seconds_total']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
