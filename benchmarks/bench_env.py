"""Environment throughput: reset + step per second, against a plain Gymnasium SyncVectorEnv.

Run from the repository root::

    python benchmarks/bench_env.py            # about a minute
    python benchmarks/bench_env.py --quick    # a few seconds, smaller counts

For each environment (default kwargs: generated directed Erdős–Rényi scenarios,
N = 10, p = 4) it times, in this one process:

* ``fill``: a default env (pool of 256 scenarios) from its first reset until its
  pool is full: seconds, resets, and milliseconds per new scenario (one exact
  ranking each: the price of a fresh scenario);
* ``single``: a ``gym.make`` env (Gymnasium's default wrappers included), pool
  full, transitions per second (a transition is one ``step``; every episode also
  pays its ``reset``);
* ``sync``: ``gym.make_vec(..., vectorization_mode="sync")`` of 8 copies of the
  same env (pools full), transitions per second, with Gymnasium's default
  autoreset (``next``: the step after ``terminated`` only resets; those slots are
  not counted) and with same-step autoreset (``same``);
* ``fresh``: ``pool_size=0``, a new scenario at every reset.

The ``single`` and ``sync`` figures use ``pool_size=32`` so that eight pools fill
quickly; a full pool of any size costs the same per step (a dict lookup). It prints
the ratio single / sync. Timings on a shared machine vary; ratios come from the same
run.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import pin_env  # noqa: F401  (registers the IDs)

IDS = ("pin_env/Pinning-v0", "pin_env/PinningBudget-v0", "pin_env/PinningContinuous-v0")


def fill_pool(env: gym.Env, seed: int | None) -> tuple[float, int]:
    """Reset until the pool is full; (seconds, resets)."""
    base = env.unwrapped
    start = time.perf_counter()
    env.reset(seed=seed)
    resets = 1
    while len(base._pool) < base.pool_size:
        env.reset()
        resets += 1
    return time.perf_counter() - start, resets


def valid_action(env: gym.Env, info: dict, rng: np.random.Generator):
    mask = info.get("action_mask")
    if isinstance(env.action_space, gym.spaces.Discrete) and mask is not None:
        return int(rng.choice(np.flatnonzero(mask)))
    return env.action_space.sample()


def time_single(env: gym.Env, transitions: int, seed: int) -> float:
    """Transitions per second of one env (each episode's reset included)."""
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    obs, info = env.reset()
    actions = (
        [valid_action(env, info, rng) for _ in range(64)]
        if not isinstance(env.action_space, gym.spaces.Discrete)
        else None
    )
    start = time.perf_counter()
    for t in range(transitions):
        action = actions[t % 64] if actions is not None else valid_action(env, info, rng)
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
    return transitions / (time.perf_counter() - start)


def time_vector(env_id: str, num_envs: int, transitions: int, seed: int, mode, **kwargs) -> float:
    """Transitions per second of a SyncVectorEnv (autoreset-only sub-steps not counted)."""
    venv = gym.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kwargs
    )
    obs, info = venv.reset(seed=seed)
    for sub in venv.envs:  # fill every copy's pool (a reset without a seed keeps the pool)
        fill_pool(sub, None)
    obs, info = venv.reset()
    rng = np.random.default_rng(seed)
    space = venv.single_action_space
    resetting = np.zeros(num_envs, dtype=bool)
    done = 0
    start = time.perf_counter()
    while done < transitions:
        if isinstance(space, gym.spaces.Discrete) and "action_mask" in info:
            actions = np.array([rng.choice(np.flatnonzero(m)) if m.any() else 0 for m in info["action_mask"]])
        else:
            actions = venv.action_space.sample()
        obs, reward, terminated, truncated, info = venv.step(actions)
        done += int((~resetting).sum())
        if mode == gym.vector.AutoresetMode.NEXT_STEP:
            resetting = terminated | truncated
    rate = done / (time.perf_counter() - start)
    venv.close()
    return rate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transitions", type=int, default=20000)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--quick", action="store_true", help="small counts and pools")
    args = parser.parse_args(argv)
    n = 3000 if args.quick else args.transitions
    fill_pool_size = 32 if args.quick else 256
    timing = {"pool_size": 8 if args.quick else 32}
    modes = (gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP)
    print(f"transitions per second (one process), {n} per figure; sync: {args.num_envs} copies")
    print(
        f"{'environment':<28s} {'fill (pool ' + str(fill_pool_size) + ')':>24s} {'single':>8s} "
        f"{'sync next':>10s} {'ratio':>6s} {'sync same':>10s} {'ratio':>6s} {'fresh':>7s}"
    )
    # (the environments limit BLAS to one thread around their core calls themselves)
    for env_id, extra in [(i, {}) for i in IDS] + [(IDS[2], {"gain_levels": 33})]:
        fill_env = gym.make(env_id, pool_size=fill_pool_size, **extra)
        fill_s, fill_resets = fill_pool(fill_env, 0)
        env = gym.make(env_id, **timing, **extra)
        fill_pool(env, 0)
        single = time_single(env, n, 1)
        vec = [time_vector(env_id, args.num_envs, n, 2, mode, **timing, **extra) for mode in modes]
        fresh_env = gym.make(env_id, **extra, pool_size=0)
        fresh_env.reset(seed=3)
        fresh = time_single(fresh_env, max(100, n // 100), 3)
        label = env_id.split("/")[1] + ("" if not extra else " " + ",".join(f"{k}={v}" for k, v in extra.items()))
        fill_text = f"{fill_s:5.1f} s {fill_resets:5d} r {1e3 * fill_s / fill_pool_size:5.1f} ms"
        print(
            f"{label:<28s} {fill_text:>24s} {single:8.0f} {vec[0]:10.0f} {single / vec[0]:6.2f} "
            f"{vec[1]:10.0f} {single / vec[1]:6.2f} {fresh:7.0f}"
        )
    print(
        "fill: seconds and resets until the pool was full, and ms per scenario; "
        "ratio: single / SyncVectorEnv (same run)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
