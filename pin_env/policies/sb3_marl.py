"""Stable-Baselines3 on the PettingZoo environment ``pin_env/multi_pinning-v0``, through SuperSuit.

:func:`make_sb3_vec_env` makes a SB3 VecEnv with one slot per controller (one policy shared by all
controllers: parameter sharing). It needs the ``train`` and ``marl`` extras (Stable-Baselines3,
SuperSuit, PettingZoo); :mod:`pin_env.envs.multi_pinning` itself needs only PettingZoo.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecMonitor
from supersuit import concat_vec_envs_v1, pettingzoo_env_to_vec_env_v1
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

from pin_env.checks import check_int
from pin_env.envs.multi_pinning import parallel_env

__all__ = ["SeededSB3VecEnvWrapper", "make_sb3_vec_env"]


class SeededSB3VecEnvWrapper(SB3VecEnvWrapper):
    """SuperSuit's SB3 VecEnv, fixed for SB3 2.x.

    * ``seed(s)``: SuperSuit's wrapper forwards ``seed`` to its Gymnasium vector env,
      which has none (AttributeError; SB3 calls it for ``PPO(..., seed=s)``). Here the
      seed is kept and passed to the next ``reset`` as ``reset(seed=s)``; SuperSuit's
      ``ConcatVecEnv`` then resets copy i with seed s + i, and all k controllers of a
      copy share that copy's parallel env.
    * ``step_wait``: SuperSuit merges terminations and truncations into ``dones``; here
      ``info["TimeLimit.truncated"]`` (truncated and not terminated) is added, so that
      SB3 bootstraps from ``info["terminal_observation"]`` (which SuperSuit's
      ``MarkovVectorEnv`` sets) on truncation.
    * ``get_attr("render_mode")`` answers (SuperSuit's raises AttributeError, and SB3's
      ``VecMonitor`` then warns).

    Parameters
    ----------
    venv : gymnasium vector env
        SuperSuit's concatenated vector env.
    num_controllers : int
        k: the slots of one copy of the parallel env.
    """

    def __init__(self, venv, num_controllers: int = 1):
        super().__init__(venv)
        self.num_controllers = num_controllers
        self._next_seed: int | None = None

    def get_attr(self, attr_name: str, indices=None) -> list:
        """Answer ``get_attr("render_mode")`` (SB3's VecMonitor asks it); else SuperSuit's ``get_attr``."""
        # SB3's VecEnvWrapper (VecMonitor, VecNormalize) asks for render_mode through
        # get_attr, which SuperSuit forwards to a vector env without get_attr.
        if attr_name == "render_mode":
            return [self.render_mode] * len(list(self._get_indices(indices)))
        return super().get_attr(attr_name, indices)

    def seed(self, seed: int | None = None):
        """Keep ``seed`` for the next ``reset`` (copy i gets seed + i); the seeds of every slot."""
        if seed is None:
            seed = int(np.random.default_rng().integers(np.iinfo(np.uint32).max))
        self._next_seed = int(seed)
        return [self._next_seed + i // self.num_controllers for i in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Reset every copy, with the kept seed if there is one; the observations."""
        if seed is not None:
            self._next_seed = int(seed)
        seed, self._next_seed = self._next_seed, None
        observations, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return observations

    def step_wait(self):
        """Step; ``dones`` are terminated or truncated, and ``info["TimeLimit.truncated"]`` is set."""
        observations, rewards, terminations, truncations, infos = self.venv.step_wait()
        terminations = np.asarray(terminations, dtype=bool)
        truncations = np.asarray(truncations, dtype=bool)
        dones = terminations | truncations
        for i, info in enumerate(infos):
            info["TimeLimit.truncated"] = bool(truncations[i] and not terminations[i])
        return observations, rewards, dones, infos


def make_sb3_vec_env(
    num_vec_envs: int = 1, *, seed: int | None = None, num_cpus: int = 0, monitor: bool = True, **env_kwargs: Any
):
    """Return a Stable-Baselines3 VecEnv of ``num_vec_envs`` copies of the parallel env, one slot per controller.

    SuperSuit's ``pettingzoo_env_to_vec_env_v1`` makes each controller a slot of a
    vector env (one policy shared by all controllers: parameter sharing, which the
    identical spaces allow; the one-hot id tells the controllers apart), and
    ``concat_vec_envs_v1(..., base_class="stable_baselines3")`` concatenates the copies:
    ``num_envs = num_vec_envs · num_controllers``. Two workarounds (see
    ``SeededSB3VecEnvWrapper``): ``seed()`` works (SuperSuit's raises AttributeError),
    and ``info["TimeLimit.truncated"]`` is set. With ``monitor`` the result is wrapped in
    SB3's ``VecMonitor`` (episode returns for the logger; an episode's return is counted
    per controller slot).

    Parameters
    ----------
    num_vec_envs : int
        Copies of the parallel env.
    seed : int, optional
        Seed of the first reset (copy i gets seed + i). Without it each copy seeds itself
        from the OS at its first reset; ``model = PPO(..., seed=s)`` seeds it too.
    num_cpus : int
        0 or 1: one process. More: SuperSuit's ``ProcConcatVec``, copies spread over
        processes; its seeds overlap between processes (process j's copy i gets
        seed + j + i), so give each process one copy (``num_cpus = num_vec_envs``).
    monitor : bool
        Wrap in ``VecMonitor``.
    **env_kwargs
        Arguments of :class:`MultiPinningEnv`.

    Examples
    --------
    >>> venv = make_sb3_vec_env(2, seed=0, scenario="paper-system-1", num_controllers=2)
    >>> venv.num_envs, venv.reset().shape
    (4, (4, 122))
    """
    copies = check_int(num_vec_envs, "num_vec_envs", 1)
    check_int(num_cpus, "num_cpus", 0)
    par_env = parallel_env(**env_kwargs)
    venv = pettingzoo_env_to_vec_env_v1(par_env)
    venv = concat_vec_envs_v1(venv, copies, num_cpus=num_cpus, base_class="stable_baselines3")
    venv = SeededSB3VecEnvWrapper(venv.venv, par_env.num_controllers)
    if seed is not None:
        venv.seed(seed)
    if monitor:
        venv = VecMonitor(venv)
    return venv
