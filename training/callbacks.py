"""Training callbacks: evaluation of the policy against the exact oracle."""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pin_env.evaluation.metrics import regret_summary
from training.checkpoints import atomic_write_text


def _oracle_scores(pairs: list[tuple[float, float]]) -> dict:
    """Summarize (b, b*) pairs, one per episode (:func:`pin_env.evaluation.metrics.regret_summary`).

    Top-1 agreement (b ≤ b* up to ``AGREE_RTOL``), mean / median regret b − b* and mean normalized
    regret (b − b*)/|b*|, and the number of episodes.
    """
    b, b_star = np.array(pairs, dtype=float).reshape(-1, 2).T
    return {**regret_summary(b, b_star), "episodes": len(pairs)}


def evaluate_on_env(model, make_env: Callable[[], gym.Env], seeds: list[int], masked: bool = False) -> dict:
    """Run the deterministic policy on one episode per seed; compare with the oracle in ``info``.

    The env must be built with ``oracle_in_info=True``. Returns top-1 agreement (b ≤ b* up to
    ``AGREE_RTOL``), mean regret b − b* and mean normalized regret (b − b*)/|b*|.
    """
    env = make_env()
    vecnorm = model.get_vec_normalize_env()
    pairs = []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            b_star = float(info["oracle_speed"])
            done = False
            while not done:
                o = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
                kwargs = {"action_masks": env.unwrapped.action_masks()} if masked else {}
                action, _ = model.predict(o, deterministic=True, **kwargs)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            pairs.append((float(info["speed"]), b_star))
    finally:
        env.close()
    return _oracle_scores(pairs)


def evaluate_on_parallel_env(model, make_env: Callable[[], object], seeds: list[int]) -> dict:
    """:func:`evaluate_on_env` for the PettingZoo env ``pin_env/multi_pinning-v0`` (one shared policy).

    Every controller acts with the deterministic policy on its own observation, every round; the joint
    pinning's b after the last round is compared with the exact best joint pinning b* in ``info``
    (the env must be built with ``oracle_in_info=True``).
    """
    env = make_env()
    pairs = []
    try:
        for seed in seeds:
            observations, infos = env.reset(seed=int(seed))
            first = env.possible_agents[0]
            b_star = float(infos[first]["oracle_speed"])
            while env.agents:
                actions = {a: model.predict(observations[a], deterministic=True)[0] for a in env.agents}
                observations, _, _, _, infos = env.step(actions)
            pairs.append((float(infos[first]["speed"]), b_star))
    finally:
        env.close()
    return _oracle_scores(pairs)


class OracleEvalCallback(BaseCallback):
    """Every ``eval_freq`` steps: top-1 agreement and regret against the oracle, to TensorBoard and a CSV.

    The CSV has exactly one row per evaluation, in step order, whatever kills and resumes happened:
    it is rewritten atomically after every evaluation (never a partial line); when training
    (re)starts at step s, rows after s (from a killed session whose work is redone) are dropped,
    and the evaluation due at s is made if the kill came between the checkpoint at s and its
    evaluation. :meth:`evaluate` works without training (``--timesteps 0``, a finished run).
    """

    FIELDS = ("timesteps", "top1", "regret", "median_regret", "normalized_regret", "episodes", "wall_time")

    def __init__(
        self,
        make_env: Callable[[], gym.Env],
        seeds: list[int],
        eval_freq: int,
        log_path: Path,
        masked: bool = False,
        verbose: int = 0,
        parallel: bool = False,
    ):
        super().__init__(verbose)
        self.parallel = parallel  # make_env builds a PettingZoo ParallelEnv
        self.make_env = make_env
        self.seeds = list(seeds)
        self.eval_freq = max(1, int(eval_freq))
        self.log_path = Path(log_path)
        self.masked = masked
        self._next = None
        self.last: dict | None = None
        self.last_timesteps: int | None = None

    # --- the CSV -----------------------------------------------------------------------------------
    def rows(self) -> list[dict]:
        """Return the rows of the CSV (those with a valid integer ``timesteps``), in file order."""
        try:
            with open(self.log_path, newline="", encoding="utf-8") as fh:
                rows = list(csv.DictReader(fh))
        except (OSError, UnicodeDecodeError, csv.Error):
            return []
        return [r for r in rows if str(r.get("timesteps", "")).isdigit() and all(r.get(k) for k in self.FIELDS)]

    def _write(self, rows: list[dict]) -> None:
        buffer = io.StringIO(newline="")
        writer = csv.DictWriter(buffer, fieldnames=self.FIELDS, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: row[k] for k in self.FIELDS})
        atomic_write_text(self.log_path, buffer.getvalue())

    def evaluated_at(self, timesteps: int) -> bool:
        """Whether the CSV has the row of step ``timesteps``."""
        return any(int(r["timesteps"]) == int(timesteps) for r in self.rows())

    def resume_at(self, timesteps: int) -> bool:
        """Drop the rows after ``timesteps``; True if the evaluation due at ``timesteps`` is missing.

        It is due when the last kept row lies in an earlier ``eval_freq`` interval than
        ``timesteps`` (the evaluation of the crossing step never got written).
        """
        rows = self.rows()
        keep = [r for r in rows if int(r["timesteps"]) <= timesteps]
        if len(keep) != len(rows):
            self._write(keep)
        if timesteps < self.eval_freq:
            return False
        last = int(keep[-1]["timesteps"]) if keep else 0
        return last // self.eval_freq < timesteps // self.eval_freq

    # --- evaluation --------------------------------------------------------------------------------
    def evaluate(self, model) -> dict:
        """Evaluate ``model`` now and append its row (whether or not training runs)."""
        result = (
            evaluate_on_parallel_env(model, self.make_env, self.seeds)
            if self.parallel
            else evaluate_on_env(model, self.make_env, self.seeds, self.masked)
        )
        steps = int(model.num_timesteps)
        self.last = result
        self.last_timesteps = steps
        if getattr(self, "model", None) is model:  # attached to a training run: TensorBoard too
            for key in ("top1", "regret", "normalized_regret"):
                self.logger.record(f"eval/{key}", result[key])
        row = dict(result, timesteps=steps, wall_time=time.time())
        rows = [r for r in self.rows() if int(r["timesteps"]) < steps]
        self._write(rows + [row])
        if self.verbose:
            print(f"eval at {steps}: top-1 {result['top1']:.3f}, normalized regret {result['normalized_regret']:.4f}")
        return result

    def _on_training_start(self) -> None:
        steps = int(self.model.num_timesteps)
        if self.resume_at(steps):
            self.evaluate(self.model)
        self._next = (steps // self.eval_freq + 1) * self.eval_freq

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next:
            self.evaluate(self.model)
            self._next = (self.model.num_timesteps // self.eval_freq + 1) * self.eval_freq
        return True


class StopAfterSeconds(BaseCallback):
    """Stop training once ``seconds`` of wall time have passed since training started."""

    def __init__(self, seconds: float, verbose: int = 0):
        super().__init__(verbose)
        self.seconds = float(seconds)
        self._start = None

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start >= self.seconds:
            if self.verbose:
                print(f"stopping after {self.seconds:.0f} s at {self.num_timesteps} steps")
            return False
        return True
