"""PPO over a Gymnasium async vector env of Pinning-v0 at N = 60: it runs, learns a little, and stops cleanly.

A hand-written PPO (clipped objective, masked categorical policy, value baseline) in plain torch, as a
client outside Stable-Baselines3 would write it, over ``gym.make_vec(..., vectorization_mode="async")``
with same-step autoreset (every step is a decision; docs/environments.md). The envs get ``n_jobs=2``,
which would start pin_env's worker pool where that is allowed; the async workers are daemonic, so each
computes its scenarios serially there (before issue 14 this crashed: "daemonic processes are not
allowed to have children"). At the end the script closes the vector env and checks that no process it
started is left (``/proc``), and prints the wall times.

Run: ``python benchmarks/ppo_async_example.py [--envs 4] [--iterations 40] [--steps 16]``
(about a minute on the 2-core development machine, most of it preparing the N = 60 scenarios).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 60,
    "edge_prob": 0.1,
    "num_topologies": 4,
    "period": {"log_uniform": [0.5, 10.0]},
    "gains": [1.0, 5.0, 10.0],
}


def descendants(pid: int) -> list[int]:
    """Live processes below ``pid`` (from /proc; Linux)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                fields = stat[stat.rindex(")") + 2 :].split()
                if fields[0] != "Z":
                    parents[int(entry.name)] = int(fields[1])
            except (OSError, ValueError):
                continue
    found, frontier = [], [pid]
    while frontier:
        frontier = [p for p, parent in parents.items() if parent in frontier]
        found += frontier
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--steps", type=int, default=16, help="vector steps per iteration")
    parser.add_argument("--pool-size", type=int, default=8, help="scenarios each env cycles through")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    start = time.perf_counter()
    envs = gym.make_vec(
        "pin_env:pin_env/Pinning-v0",
        num_envs=args.envs,
        vectorization_mode="async",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        scenario=SPEC,
        action_format="discrete",
        pool_size=args.pool_size,
        n_jobs=2,
        oracle_in_info=True,
    )
    obs_dim, n_actions = envs.single_observation_space.shape[0], envs.single_action_space.n
    print(
        f"async vector env: {args.envs} x Pinning-v0, N = 60, observation {obs_dim} floats, {n_actions} actions, "
        f"{len(descendants(os.getpid()))} worker processes"
    )
    policy = torch.nn.Sequential(torch.nn.Linear(obs_dim, 64), torch.nn.Tanh(), torch.nn.Linear(64, n_actions))
    value = torch.nn.Sequential(torch.nn.Linear(obs_dim, 64), torch.nn.Tanh(), torch.nn.Linear(64, 1))
    optimizer = torch.optim.Adam([*policy.parameters(), *value.parameters()], lr=1e-3)

    def distribution(o: torch.Tensor, m: torch.Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=policy(o).masked_fill(~m, -1e9))

    obs, infos = envs.reset(seed=args.seed)
    for iteration in range(args.iterations):
        batch: dict[str, list] = {"obs": [], "mask": [], "action": [], "logp": [], "reward": [], "regret": []}
        for _ in range(args.steps):
            o = torch.as_tensor(obs)
            m = torch.as_tensor(infos["action_mask"]).bool()
            with torch.no_grad():
                d = distribution(o, m)
                action = d.sample()
            obs, reward, terminated, truncated, infos = envs.step(action.numpy())
            assert terminated.all()  # same-step autoreset: no dead reset steps
            final = infos["final_info"]
            batch["obs"].append(o)
            batch["mask"].append(m)
            batch["action"].append(action)
            batch["logp"].append(d.log_prob(action))
            batch["reward"].append(torch.as_tensor(reward, dtype=torch.float32))
            batch["regret"].append(final["speed"] - final["oracle_speed"])  # b - b* >= 0
        o, m, a, logp_old, r = (torch.cat(batch[k]) for k in ("obs", "mask", "action", "logp", "reward"))
        # one-step episodes: the return is the reward; the advantage is the reward minus the value baseline
        for _ in range(4):
            v = value(o).squeeze(-1)
            advantage = (r - v).detach()
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
            d = distribution(o, m)
            ratio = torch.exp(d.log_prob(a) - logp_old)
            policy_loss = -torch.min(ratio * advantage, ratio.clamp(0.8, 1.2) * advantage).mean()
            loss = policy_loss + 0.5 * ((v - r) ** 2).mean() - 0.01 * d.entropy().mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        regret = np.concatenate(batch["regret"])
        if iteration % 4 and iteration + 1 < args.iterations:
            continue
        print(
            f"iteration {iteration + 1:2d}: {r.numel():4d} transitions, mean reward {r.mean().item():+.4f}, "
            f"mean regret b - b* {regret.mean():.4f}, optimal {np.mean(regret <= 1e-12):.2f}, "
            f"{time.perf_counter() - start:6.1f} s"
        )
    closing = time.perf_counter()
    envs.close()
    closed = time.perf_counter() - closing
    left = descendants(os.getpid())
    print(f"closed in {closed:.2f} s; processes left: {left or 'none'}; total {time.perf_counter() - start:.1f} s")
    if left:
        raise SystemExit("processes were left behind")
    print("stopped cleanly")


if __name__ == "__main__":
    main()
