"""Agents that play a trained PPO node-scoring policy (:mod:`pin_env.policies.scorer`) on any scenario.

* :class:`NodeScoringAgent`: the single-pin and budget policies, for a system of **any** size N
  (the scorer's weights do not depend on N).
* :class:`MultiControllerAgent`: the k controllers of a policy trained on ``pin_env/multi_pinning-v0``.

The shipped models ``training/models/ppo-*`` load with them (trusted input only: :mod:`pin_env.agents.loading`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from typing_extensions import override

from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.policies.scorer import observation_for
from pin_env.scenarios.io import Scenario

from .base import Agent
from .loading import load_model

__all__ = ["MultiControllerAgent", "NodeScoringAgent"]


def _load_ppo(model):
    """Return a PPO model: loaded on the CPU from a path or shipped name (trusted input only), or as given."""
    if isinstance(model, (str, bytes)) or hasattr(model, "__fspath__"):
        from stable_baselines3 import PPO  # the train extra, imported when a model is loaded

        return load_model(PPO, model)
    return model


class NodeScoringAgent(Agent):
    """An agent that pins the best-scored candidate of a trained node-scoring policy, for any N.

    An :class:`pin_env.agents.base.Agent` that pins the best-scored candidate of a trained
    :class:`NodeScoringPolicy`, for a system of **any** size N (the scorer's weights do not depend on N).

    ``select(system, period, gains)`` returns a :class:`~pin_env.core.system.Pinning`; with a
    budget policy, ``select_set(system, period, gain, k)`` picks k nodes greedily by the scorer.

    Parameters
    ----------
    model : str, Path or stable_baselines3.PPO
        A trained PPO model with a :class:`~pin_env.policies.scorer.NodeScoringPolicy`, or the path of its
        model.zip (trusted input only: :mod:`pin_env.agents.loading`).
    name : str, optional
        The agent's name in evaluation tables.
    """

    name = "node_scorer"

    def __init__(self, model, name: str | None = None):
        self.model = _load_ppo(model)
        self.policy = self.model.policy
        if name:
            self.name = name

    def _scores(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return self.policy.mlp_extractor.scores(th.as_tensor(obs[None]))[0].numpy()

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]):
        gains = [float(g) for g in gains]
        s = self._scores(observation_for(system, period, gains))
        i, g = np.unravel_index(int(np.argmax(s)), s.shape)
        return Pinning.single(int(i), gains[int(g)])

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int):
        """Pick ``k`` nodes at ``gain`` greedily, each scored with the earlier picks pinned (a budget policy).

        Parameters
        ----------
        system : SwitchedSystem
            The switched system.
        period : float
            T.
        gain : float
            The pinning gain w of every pick.
        k : int
            The number of nodes to pin.

        Returns
        -------
        Pinning
        """
        chosen: list[int] = []
        for t in range(k):
            obs = observation_for(system, period, [gain], pinned=chosen, picks_left=(k - t) / k)
            s = self._scores(obs)[:, 0]
            chosen.append(int(np.argmax(s)))
        return Pinning(tuple(chosen), tuple([float(gain)] * k))

    @override
    def reset(self, seed=None) -> None:  # the policy is deterministic
        return None

    def __repr__(self) -> str:
        return f"NodeScoringAgent({self.name})"


class MultiControllerAgent:
    """The k controllers of a node-scoring policy trained on ``pin_env/multi_pinning-v0``, on any scenario.

    k controllers of a :class:`NodeScoringPolicy` trained on ``pin_env/multi_pinning-v0``, applied to one
    scenario: ``select_set(system, period, gain, k)`` plays the environment's rounds with every controller
    acting on its own observation (deterministic policy) and returns the joint pinning of the last round.

    The env is built with ``precompute=False``: only the speeds of the pinnings the controllers reach are
    computed (for the env's reward), never the joint oracle. Two controllers on one node add their gains
    (the env's convention), so the result may pin fewer than k distinct nodes.

    Parameters
    ----------
    model : str, Path or stable_baselines3.PPO
        A PPO model trained on ``pin_env/multi_pinning-v0``, or the path of its model.zip (trusted input only).
    rounds : int, optional
        The env's rounds (default: 2 for a multi-round policy, else 1); must match the policy's layout.
    name : str, optional
        The agent's name in evaluation tables.
    """

    name = "multi_controller"

    def __init__(self, model, rounds: int | None = None, name: str | None = None):
        self.model = _load_ppo(model)
        spec = self.model.policy.obs_spec
        if not spec.controllers:
            raise ValueError(
                "MultiControllerAgent needs a policy trained on pin_env/multi_pinning-v0 "
                f"(its ObsSpec has controllers = 0: {spec})"
            )
        self.k = spec.controllers
        self.rounds = int(rounds) if rounds is not None else (2 if spec.multi_round else 1)
        if spec.multi_round != (self.rounds > 1):
            raise ValueError(
                f"rounds = {self.rounds} does not match the policy's layout (multi_round = {spec.multi_round})"
            )
        if name:
            self.name = name

    def _act(self, obs: np.ndarray) -> int:
        """Return the best-scored candidate's flat action for an observation of any N.

        The deterministic action (flat index node · G + gain) for an observation of any N: the
        best-scored candidate (SB3's ``predict`` would insist on the training N's shape).
        """
        with th.no_grad():
            s = self.model.policy.mlp_extractor.scores(th.as_tensor(obs[None]))[0].numpy()
        return int(np.argmax(s))

    def select_set(self, system: SwitchedSystem, period: float, gain: float, k: int):
        """Play the environment's rounds with the k controllers; the joint pinning of the last round.

        Parameters
        ----------
        system : SwitchedSystem
            The switched system.
        period : float
            T.
        gain : float
            The pinning gain w of every controller.
        k : int
            The number of controllers (must equal the policy's).

        Returns
        -------
        Pinning
        """
        from pin_env.envs.multi_pinning import parallel_env  # PettingZoo: the marl extra

        if int(k) != self.k:
            raise ValueError(f"k = {k}: this policy was trained for k = {self.k} controllers")
        scenario = Scenario(system, float(period), (float(gain),)).to_dict()
        env = parallel_env(scenario=scenario, num_controllers=self.k, rounds=self.rounds, precompute=False)
        try:
            observations, _ = env.reset(seed=0)
            infos: dict = {}
            while env.agents:
                actions = {a: self._act(observations[a]) for a in env.agents}
                observations, _, _, _, infos = env.step(actions)
            info = infos[env.possible_agents[0]]
        finally:
            env.close()
        return Pinning(tuple(info["nodes"]), tuple(info["gains"]))

    def __repr__(self) -> str:
        return f"MultiControllerAgent({self.name}, k={self.k}, rounds={self.rounds})"
