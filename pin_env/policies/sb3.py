"""The switching-graph network as a Stable-Baselines3 actor-critic policy (the ``train`` extra).

:class:`GraphActorCriticPolicy` acts on the ``observation_format="dict"`` observation of
``pin_env/Pinning-v0`` (``action_format="discrete"``: action a = node · G + gain index) and of
``pin_env/PinningBudget-v0`` (action = node; the earlier picks, the node column ``pinned``, enter the
network as gains already on those nodes). The logits are −ŝ / ``temperature`` of
:class:`~pin_env.policies.network.SwitchingGraphNet` (ŝ: the predicted standardised b, so a
pretrained network's softmax is the one it was fitted with); padded nodes and already pinned nodes get
−1e8. The value is an MLP of the logits' max, mean, spread and ln T. ``pretrained``: a model.pt
(:func:`~pin_env.policies.agent.save_model`) whose weights initialise the network.

    model = PPO(GraphActorCriticPolicy, env, policy_kwargs={"pretrained": "runs/gnn-n10-pre/model.pt"})
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from pin_env.errors import ValidationError
from pin_env.policies.agent import load_model
from pin_env.policies.batch import decoupled_modes_batch, pencil_features
from pin_env.policies.controllers import controller_scores
from pin_env.policies.network import NetConfig, SwitchingGraphNet

__all__ = ["GraphActorCriticPolicy", "MultiControllerGraphPolicy", "tensors_from_observation"]

REQUIRED_KEYS = ("globals", "nodes", "adjacency", "node_mask", "topology_mask", "dwell", "A", "coupling", "gains")
_NEG = -1e8


def _modes(A: th.Tensor, coupling: th.Tensor) -> th.Tensor:
    """Return the eigenvalue summary of :func:`pin_env.policies.batch.mode_features`, batched in torch."""
    a, c = th.linalg.eigvals(A.double()), th.linalg.eigvals(coupling.double())
    feats = [
        a.real.amax(-1),
        a.real.amin(-1),
        a.imag.abs().amax(-1),
        c.real.amin(-1),
        c.real.amax(-1),
        c.real.mean(-1),
        c.imag.abs().amax(-1),
        c.real.amin(-1).clamp(max=0.0),
    ]
    return th.stack(feats, -1).float()


def tensors_from_observation(
    obs: dict[str, th.Tensor], budget: bool = False, modes: bool = False
) -> dict[str, th.Tensor]:
    """Return the network's inputs from a batch of dict observations.

    The network's inputs from a batch of dict observations (see ``ObservationLayout``): ln T and r
    are ``globals[:, 1]`` and ``globals[:, 2]``; in the budget env the last node column marks the picks.

    Parameters
    ----------
    obs : dict of Tensor
        A batch of ``observation_format="dict"`` observations.
    budget : bool
        The observations are ``PinningBudget-v0``'s.
    modes : bool
        Also return ``"mode_spectrum"`` (:func:`~pin_env.policies.batch.decoupled_modes` of each (A, Λ): a
        per-observation eigen-decomposition, so only for a network with ``NetConfig.per_mode``).
    """
    gains = obs["gains"]
    pinned = th.zeros_like(obs["node_mask"])
    if budget:
        pinned = obs["nodes"][..., -1] * gains[:, :1]
    t = {
        "adjacency": obs["adjacency"],
        "node_mask": obs["node_mask"] > 0.5,
        "topology_mask": obs["topology_mask"] > 0.5,
        "dwell": obs["dwell"],
        "period": th.exp(obs["globals"][:, 1]),
        "r": obs["globals"][:, 2],
        "modes": _modes(obs["A"], obs["coupling"]),
        "pencil": th.as_tensor(
            pencil_features(obs["A"].detach().cpu().double().numpy(), obs["coupling"].detach().cpu().double().numpy()),
            device=obs["A"].device,
        ),
        "gains": gains,
        "gain_mask": th.ones_like(gains, dtype=th.bool),
        "pinned": pinned,
    }
    if modes:
        t["mode_spectrum"] = th.as_tensor(
            decoupled_modes_batch(
                obs["A"].detach().cpu().double().numpy(), obs["coupling"].detach().cpu().double().numpy()
            ),
            device=obs["A"].device,
        )
    return t


class GraphActorCriticPolicy(ActorCriticPolicy):
    """See the module docstring. ``net_config``: :class:`NetConfig` fields (ignored with ``pretrained``).

    Parameters
    ----------
    observation_space : gymnasium.spaces.Dict
        The environment's dict observation space.
    action_space : gymnasium.spaces.Discrete
        Its action space.
    lr_schedule : callable
        SB3's learning-rate schedule.
    net_config : dict or NetConfig, optional
        The network's sizes.
    pretrained : str, optional
        A model.pt whose weights initialise the network.
    temperature : float
        Logits are −ŝ / temperature.
    budget : bool
        The budget environment's observations.
    **kwargs
        SB3's ``ActorCriticPolicy`` arguments.
    """

    def __init__(
        self,
        observation_space,
        action_space,
        lr_schedule,
        net_config: dict | None = None,
        pretrained: str | None = None,
        temperature: float = 0.25,
        budget: bool = False,
        **kwargs,
    ):
        if not isinstance(observation_space, spaces.Dict) or any(
            k not in observation_space.spaces for k in REQUIRED_KEYS
        ):
            raise ValidationError(
                "observation_space",
                type(observation_space).__name__,
                f"a Dict space with keys {list(REQUIRED_KEYS)} (observation_format='dict')",
            )
        M = observation_space["node_mask"].shape[0]
        G = observation_space["gains"].shape[0]
        if not isinstance(action_space, spaces.Discrete) or int(action_space.n) != M * G:
            raise ValidationError(
                "action_space",
                str(action_space),
                f"Discrete({M * G}) = max_nodes · G (Pinning-v0 with action_format='discrete', or PinningBudget-v0)",
            )
        self._pretrained_state = None
        if pretrained is not None:
            net, _ = load_model(pretrained)
            net_config = net.config.to_dict()
            self._pretrained_state = net.state_dict()
        self.net_config = dict(net_config or {})
        self.temperature = float(temperature)
        self.budget = bool(budget)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule) -> None:
        self.net = SwitchingGraphNet(NetConfig(**self.net_config))
        if self._pretrained_state is not None:
            self.net.load_state_dict(self._pretrained_state)
            self._pretrained_state = None
        self.value_head = nn.Sequential(nn.Linear(5, 32), nn.Tanh(), nn.Linear(32, 1))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data.update(net_config=self.net_config, pretrained=None, temperature=self.temperature, budget=self.budget)
        return data

    def _logits_values(self, obs) -> tuple[th.Tensor, th.Tensor]:
        t = tensors_from_observation(obs, self.budget, modes=self.net.config.per_mode)
        s, _ = self.net(t)
        B = s.shape[0]
        valid = t["node_mask"][:, :, None] & t["gain_mask"][:, None, :]
        if self.budget:
            valid = valid & (t["pinned"] <= 0)[:, :, None]
        logits = th.where(valid, -s / self.temperature, th.full_like(s, _NEG)).reshape(B, -1)
        return logits, self._value(logits, valid, obs)

    def _value(self, logits: th.Tensor, valid: th.Tensor, obs) -> th.Tensor:
        B = logits.shape[0]
        v = valid.reshape(B, -1).float()
        n = v.sum(1).clamp(min=1)
        x = th.where(v > 0, logits, th.zeros_like(logits))
        mean = x.sum(1) / n
        std = (((x - mean[:, None]) * v) ** 2).sum(1).div(n).sqrt()
        feats = th.stack(
            [
                logits.amax(1) * self.temperature,
                mean * self.temperature,
                std * self.temperature,
                obs["globals"][:, 1],
                n.log(),
            ],
            -1,
        )
        return self.value_head(feats).squeeze(-1)

    def forward(self, obs, deterministic: bool = False):
        """Sample actions; SB3's ``forward`` (actions, values, log-probabilities)."""
        logits, values = self._logits_values(obs)
        dist = self.action_dist.proba_distribution(action_logits=logits)
        actions = dist.get_actions(deterministic=deterministic)
        return actions, values[:, None], dist.log_prob(actions)

    def evaluate_actions(self, obs, actions):
        """Return values, log-probabilities and entropies of ``actions``; SB3's ``evaluate_actions``."""
        logits, values = self._logits_values(obs)
        dist = self.action_dist.proba_distribution(action_logits=logits)
        return values[:, None], dist.log_prob(actions), dist.entropy()

    def get_distribution(self, obs):
        """Return the action distribution; SB3's ``get_distribution``."""
        logits, _ = self._logits_values(obs)
        return self.action_dist.proba_distribution(action_logits=logits)

    def predict_values(self, obs):
        """Return the value estimates; SB3's ``predict_values``."""
        return self._logits_values(obs)[1][:, None]


class MultiControllerGraphPolicy(GraphActorCriticPolicy):
    """The switching-graph network as the shared policy of the k controllers of ``multi_pinning-v0``.

    The switching-graph network as the shared policy of the k controllers of ``pin_env/multi_pinning-v0``
    (``observation_format="dict"``, SuperSuit's parameter sharing: one vector slot per controller).

    The controller id (``agent_id``) and the round choose the pinned context the network scores with
    (:mod:`pin_env.policies.controllers`): in the first round controller j plays step j of the network's
    greedy chain; in a later round one controller best-responds to the others' pins (``pinned_gain`` minus
    ``own_gain``) and the others keep theirs (their logit is the kept pin's). ``rounds`` must be the env's
    (its ``rounds_left`` entry counts the rounds); with ``rounds > 1`` the layout's last node columns are
    ``pinned_gain``, ``own_gain`` and its last global is ``rounds_left``. Logits −ŝ / ``temperature``; the
    value as :class:`GraphActorCriticPolicy`.

        PPO(MultiControllerGraphPolicy, venv, policy_kwargs={"pretrained": "gnn-budget-k2/model.pt",
                                                             "controllers": 2, "rounds": 2})

    Parameters
    ----------
    observation_space : gymnasium.spaces.Dict
        The multi-controller env's dict observation space.
    action_space : gymnasium.spaces.Discrete
        A controller's action space.
    lr_schedule : callable
        SB3's learning-rate schedule.
    controllers : int
        k.
    rounds : int
        The environment's rounds.
    **kwargs
        The arguments of :class:`GraphActorCriticPolicy`.
    """

    def __init__(self, observation_space, action_space, lr_schedule, controllers: int = 2, rounds: int = 1, **kwargs):
        if not isinstance(observation_space, spaces.Dict) or "agent_id" not in observation_space.spaces:
            raise ValidationError(
                "observation_space",
                type(observation_space).__name__,
                "the Dict observation of pin_env/multi_pinning-v0 (observation_format='dict', with the key 'agent_id')",
            )
        if observation_space["agent_id"].shape != (int(controllers),):
            raise ValidationError(
                "controllers",
                int(controllers),
                f"the env's number of controllers, {observation_space['agent_id'].shape[0]}",
            )
        if int(rounds) < 1:
            raise ValidationError("rounds", rounds, "the env's rounds, an integer ≥ 1")
        self.controllers = int(controllers)
        self.rounds = int(rounds)
        kwargs.pop("budget", None)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data.pop("budget", None)
        data.update(controllers=self.controllers, rounds=self.rounds)
        return data

    def _logits_values(self, obs) -> tuple[th.Tensor, th.Tensor]:
        t = tensors_from_observation(obs, modes=self.net.config.per_mode)
        own, others, done = pins_from_observation(obs, self.controllers, self.rounds)
        controller = obs["agent_id"].argmax(1)
        s = controller_scores(lambda x: self.net(x)[0], t, controller, own, others, done, self.controllers)
        B = s.shape[0]
        valid = t["node_mask"][:, :, None] & t["gain_mask"][:, None, :]
        logits = th.where(valid, -s / self.temperature, th.full_like(s, _NEG)).reshape(B, -1)
        # the value reads the candidates still open (a kept pin's row has none: a constant value)
        return logits, self._value(logits, valid & (s.abs() < 1e5), obs)


def pins_from_observation(obs: dict[str, th.Tensor], controllers: int, rounds: int):
    """Return the pins a multi_pinning-v0 dict observation shows.

    (own (B, M), others (B, M), rounds done (B,)) from a multi_pinning-v0 dict observation: the node
    columns ``pinned_gain`` (total gain / (k · max gain)) and ``own_gain`` (own gain / max gain), the global
    ``rounds_left`` ((R − done) / R); all zero with ``rounds == 1``.

    Parameters
    ----------
    obs : dict of Tensor
        A batch of multi_pinning-v0 dict observations.
    controllers : int
        k.
    rounds : int
        R.
    """
    nodes = obs["nodes"]
    B, M = nodes.shape[:2]
    if rounds == 1:
        zero = th.zeros(B, M)
        return zero, zero, th.zeros(B, dtype=th.long)
    wmax = obs["gains"].amax(1, keepdim=True)
    own = nodes[..., -1] * wmax
    others = nodes[..., -2] * controllers * wmax - own
    tiny = 1e-3 * wmax
    own = th.where(own > tiny, own, th.zeros_like(own))
    others = th.where(others > tiny, others, th.zeros_like(others))
    done = th.round(rounds * (1 - obs["globals"][:, -1])).long()
    return own, others, done
