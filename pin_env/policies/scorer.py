r"""A permutation-equivariant, size-independent node-scoring policy for SB3 (the ``train`` extra).

:class:`NodeScoringPolicy` is an ``ActorCriticPolicy`` for the flat observation of the pinning
environments. It cuts the observation into its parts with the environment's own layout
(:class:`pin_env.envs.layout.FeatureLayout`: globals, one row per node, adjacency), builds a
feature vector for every candidate (node i, gain g), scores every candidate with **one shared
MLP** and takes a softmax over the candidates; padded nodes (``mask = 0``) and, in the budget
environment, already pinned nodes get a logit of −1e8, so plain PPO never picks them. The value
is read from a mean- and max-pooled summary of the candidates. Permuting the nodes permutes the
logits and leaves the value unchanged; no weight depends on N, so a policy trained at one N
scores any N (``pin_env.agents.scorer.NodeScoringAgent``).

Features of candidate (i, g) (all size-independent):

* degrees of node i per topology divided by the mean degree, and whether i hears nobody in a
  topology (in-degree 0);
* the average system's speed :math:`\bar b` of the pinned set S ∪ {i} at gain g
  (S = the nodes pinned so far, empty in ``Pinning-v0``) and the same speed of every single
  topology k alone (:math:`\max\operatorname{Re}\lambda(I\otimes A-(rL_k+W)\otimes\Lambda)`, the
  large-T proxy) and their dwell-weighted mean; each standardised over the real candidates
  ((x − min) / std); these come from :func:`pin_env.core.average.average_speeds_of` on systems
  rebuilt from the observation and are memoised per observation (a scenario pool repeats them);
* the gain relative to the largest gain; ln T, the dwell fractions, the log-scale of the spread
  of :math:`\bar b` and ln(T · spread); in the budget env the picks left and how much node i
  hears / is heard by the pinned nodes.

In the PettingZoo env ``pin_env/multi_pinning-v0`` (``controllers = k``; SuperSuit gives every controller
a slot and one shared policy), the one-hot agent id joins the globals and the scorer has one output per
controller (a shared trunk with separately initialised heads: with a single head, identical controllers
stay identical and pile onto the same node). With ``multi_round`` (the env's ``rounds > 1``) S is the
*other* controllers' pins (their gains; a pin on an already pinned node adds its gain), and the node
features add the others' gain on node i, whether i is this controller's own pin, and how much i hears /
is heard by the others' pins; so in a later round a controller can best-respond to where the others are.
``pin_env.agents.scorer.MultiControllerAgent`` plays a trained policy's controllers on any scenario.

Action spaces: ``Discrete(max_nodes · G)`` (``action_format="discrete"``: one logit per node and
gain), ``Discrete(max_nodes)`` (the budget env, G = 1) and ``MultiDiscrete([max_nodes, G])``
(node logits = logsumexp over gains, gain logits = logsumexp over nodes).

The shipped models ``training/models/ppo-*`` were saved with this module's classes. In a YAML file of
``training.train`` (``policy_kwargs`` is read by a literal grammar with ``dict``, ``nn`` and ``policies``)::

    policy: 'NodeScoringPolicy'
    policy_kwargs: "dict(num_topologies=4, state_dim=2, num_gains=3, hidden=64)"
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from pin_env.core.average import average_speeds_of
from pin_env.core.system import SwitchedSystem, laplacian_from_adjacency
from pin_env.envs.layout import BUDGET_EXTRAS, NO_EXTRAS, ROUNDS_EXTRAS, FeatureLayout, ObservationLayout
from pin_env.scenarios.generate import SpecLimits

__all__ = ["NodeScorer", "NodeScoringPolicy", "ObsSpec", "candidate_speeds", "observation_for"]

_NEG = -1e8


@dataclass(frozen=True)
class ObsSpec:
    """The environment a :class:`NodeScoringPolicy` reads: which flat observation layout, and its p, n, G.

    The entries' order is the environment's own :class:`~pin_env.envs.layout.FeatureLayout`
    (:attr:`features`, equal to ``env.unwrapped.layout.features``); the number of nodes M comes from the
    observation's size, so one policy reads any M.

    Parameters
    ----------
    num_topologies : int
        p.
    state_dim : int
        n.
    num_gains : int
        G (1 in the budget environment).
    budget : bool
        The layout of ``pin_env/PinningBudget-v0`` (:data:`~pin_env.envs.layout.BUDGET_EXTRAS`).
    controllers : int
        k > 0: ``pin_env/multi_pinning-v0`` with k controllers: k one-hot agent-id entries after the adjacency.
    multi_round : bool
        That environment with ``rounds > 1`` (:data:`~pin_env.envs.layout.ROUNDS_EXTRAS`).
    """

    num_topologies: int = 4
    state_dim: int = 2
    num_gains: int = 3
    budget: bool = False
    controllers: int = 0
    multi_round: bool = False

    def __post_init__(self) -> None:
        if self.budget and self.controllers:
            raise ValueError("ObsSpec: budget and controllers > 0 describe different environments")
        if self.multi_round and not self.controllers:
            raise ValueError("ObsSpec: multi_round needs controllers > 0 (the multi-controller env)")

    @classmethod
    def from_layout(cls, layout: ObservationLayout, controllers: int = 0) -> ObsSpec:
        """Return the spec of an environment's layout (``env.unwrapped.layout``).

        Parameters
        ----------
        layout : ObservationLayout
            The environment's layout (with spectral features).
        controllers : int
            k for ``pin_env/multi_pinning-v0``, else 0.

        Returns
        -------
        ObsSpec
            The spec, whose :attr:`features` equal ``layout.features``.
        """
        f = layout.features
        if not f.spectral_features or f.extras not in (NO_EXTRAS, BUDGET_EXTRAS, ROUNDS_EXTRAS):
            raise ValueError(f"ObsSpec: no node-scoring policy reads the layout {f}")
        spec = cls(
            f.num_topologies,
            f.state_dim,
            f.num_gains,
            f.extras == BUDGET_EXTRAS,
            controllers,
            f.extras == ROUNDS_EXTRAS,
        )
        return spec

    @functools.cached_property
    def features(self) -> FeatureLayout:
        """The environment's entry order (:class:`~pin_env.envs.layout.FeatureLayout`)."""
        extras = BUDGET_EXTRAS if self.budget else ROUNDS_EXTRAS if self.multi_round else NO_EXTRAS
        return FeatureLayout(self.num_topologies, self.state_dim, self.num_gains, True, extras)

    @property
    def num_globals(self) -> int:
        """The number of global entries."""
        return self.features.num_globals

    @property
    def num_node_features(self) -> int:
        """F, the number of node columns."""
        return self.features.num_node_features

    def max_nodes(self, size: int) -> int:
        """M from the flat size ``num_globals + M F + p M² + controllers``.

        Parameters
        ----------
        size : int
            The size of a flat observation.

        Returns
        -------
        int
            M (ValueError if the size does not fit).
        """
        return self.features.max_nodes_for(size, self.controllers)

    def split(self, obs):
        """Cut a batch of flat observations into ``(globals (B, ng), nodes (B, M, F), adjacency (B, p, M, M))``.

        Parameters
        ----------
        obs : array or tensor of shape (B, size)
            Flat observations of one size (any M).

        Returns
        -------
        tuple
            The three parts (the agent id dropped).
        """
        return self.features.split(obs, self.controllers)

    def agent_id(self, obs):
        """Return the one-hot agent id (B, k) of a batch of multi-controller observations.

        Parameters
        ----------
        obs : array or tensor of shape (B, size)
            Flat multi-controller observations.

        Returns
        -------
        array or tensor of shape (B, k)
            The trailing k entries.
        """
        return obs[:, obs.shape[1] - self.controllers :]

    def slices(self) -> dict[str, slice]:
        """Slices of the global groups (``"log_period"``, ``"r"``, ``"dwell"``, ``"A"``, ``"coupling"``, ``"gains"`` …).

        Returns
        -------
        dict of str to slice
            The layout's :attr:`~pin_env.envs.layout.FeatureLayout.global_slices`.
        """
        return self.features.global_slices

    def column(self, name: str) -> int:
        """Return the index of a one-entry node column (``"mask"``, ``"pinned"``, ``"pinned_gain"``, ``"own_gain"``).

        Parameters
        ----------
        name : str
            The column.

        Returns
        -------
        int
            Its index in a node row.
        """
        return self.features.column_slices[name].start

    def others_gain(self, nodes, gains_max):
        """Multi-round layout: the gain the *other* controllers put on each node.

        Parameters
        ----------
        nodes : array or tensor of shape (..., M, F)
            Node rows.
        gains_max : float or array
            The largest gain of the grid.

        Returns
        -------
        array or tensor of shape (..., M)
            From the node columns ``pinned_gain`` (total / (k · max gain)) and ``own_gain`` (own / max gain).
        """
        total = nodes[..., self.column("pinned_gain")] * self.controllers * gains_max
        own = nodes[..., self.column("own_gain")] * gains_max
        return (total - own).clip(min=0.0)


def candidate_speeds(row: np.ndarray, spec: ObsSpec) -> np.ndarray:
    r"""Average-system speeds of every candidate, from one flat observation.

    Returns ``out`` of shape (p + 1, M, G): ``out[0, i, g]`` is :math:`\bar b` of S ∪ {i} at gain g
    (S the pinned nodes, pinned at the observation's first gain; in the multi-round multi-controller
    env S is the other controllers' pins with their gains, and gains on one node add; in
    ``Pinning-v0`` S is empty and this is the observation's ``avg_speed``), ``out[1 + k, i, g]`` the
    same for topology k alone. Entries of padded or pinned nodes are those of S itself. Computed by the core
    (:func:`pin_env.core.average.average_speeds_of`).

    Parameters
    ----------
    row : ndarray
        One flat observation.
    spec : ObsSpec
        Its layout.
    """
    glob, nodes, adjacency = spec.split(np.asarray(row, dtype=np.float64)[None])
    glob, nodes, adjacency = glob[0], nodes[0], adjacency[0]
    sl = spec.slices()
    p, n, G = spec.num_topologies, spec.state_dim, spec.num_gains
    M = nodes.shape[0]
    N = int(round(nodes[:, spec.column("mask")].sum()))
    A = glob[sl["A"]].reshape(n, n)
    coupling = glob[sl["coupling"]].reshape(n, n)
    gains = glob[sl["gains"]]
    r = float(glob[sl["r"]][0])
    dwell = np.clip(glob[sl["dwell"]], 0.0, None)
    dwell = dwell / dwell.sum()
    adj = adjacency[:, :N, :N]
    laps = np.stack([laplacian_from_adjacency(a) for a in adj])
    pinned = nodes[:N, spec.column("pinned")] > 0.5 if spec.budget else np.zeros(N, dtype=bool)
    w = np.zeros((N * G + 1, N))
    w[:, pinned] = gains[0]
    if spec.multi_round:  # S = the other controllers' pins; a pin on a pinned node adds its gain
        w[:] = spec.others_gain(nodes[:N], float(gains.max()))
    for g in range(G):
        w[np.arange(N) * G + g, np.arange(N)] += gains[g]  # row i G + g: S ∪ {i} at gain g (last row: S)
    systems = [SwitchedSystem(A, coupling, r, laps, dwell=dwell, check_assumption=False)]
    systems += [SwitchedSystem(A, coupling, r, laps[k : k + 1], dwell=[1.0], check_assumption=False) for k in range(p)]
    out = np.empty((p + 1, M, G))
    for s, system in enumerate(systems):
        b = average_speeds_of(system, w)
        out[s] = b[-1]
        block = b[:-1].reshape(N, G)
        keep = ~pinned
        out[s, :N][keep] = block[keep]
    return out


class _Memo:
    """A memo of :func:`candidate_speeds` keyed by the observation's bytes.

    Bounded at ``size`` observations (the oldest entry is dropped first).
    """

    def __init__(self, size: int = 20_000):
        self.size = size
        self.data: OrderedDict[bytes, np.ndarray] = OrderedDict()

    def __call__(self, rows: np.ndarray, spec: ObsSpec) -> np.ndarray:
        out = []
        for row in rows:
            key = row.tobytes()
            value = self.data.get(key)
            if value is None:
                value = candidate_speeds(row, spec)
                self.data[key] = value
                if len(self.data) > self.size:
                    self.data.popitem(last=False)
            out.append(value)
        return np.stack(out)


_MEMO: dict[ObsSpec, _Memo] = {}


def _masked_stats(x: th.Tensor, valid: th.Tensor, dims: tuple[int, ...]):
    """Min and std of ``x`` over the valid entries along ``dims`` (kept as size-1 dims)."""
    big = th.finfo(x.dtype).max
    count = valid.sum(dim=dims, keepdim=True).clamp(min=1)
    mn = th.where(valid, x, th.full_like(x, big)).amin(dim=dims, keepdim=True)
    mean = th.where(valid, x, th.zeros_like(x)).sum(dim=dims, keepdim=True) / count
    var = th.where(valid, (x - mean) ** 2, th.zeros_like(x)).sum(dim=dims, keepdim=True) / count
    return mn, var.sqrt()


class NodeScorer(nn.Module):
    """The shared scorer: one MLP over every (node, gain) candidate, DeepSets context, pooled value.

    Used as the policy's ``mlp_extractor``: ``forward_actor`` returns the logits,
    ``forward_critic`` the value latent. :meth:`scores` works for any number of nodes.

    Parameters
    ----------
    spec : ObsSpec
        The observation layout.
    action_mode : {"flat", "multi"}
        One logit per (node, gain), or node logits then gain logits.
    hidden : int
        Width of the shared MLPs.
    topology_features : bool
        Include the per-topology average speeds.
    """

    def __init__(self, spec: ObsSpec, action_mode: str, hidden: int = 64, topology_features: bool = True):
        super().__init__()
        self.spec = spec
        self.action_mode = action_mode
        self.topology_features = topology_features
        p = spec.num_topologies
        d_node = 3 * p + (2 * p if spec.budget else 0) + ((2 + 2 * p) if spec.multi_round else 0)
        d_speed = 2 + ((p + 1) if topology_features else 0)
        d_glob = 1 + p + 2 + int(spec.budget) + int(spec.multi_round) + spec.controllers
        self.input_dim = d_node + d_speed + 2 + d_glob
        self.embed = nn.Sequential(nn.Linear(self.input_dim, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh())
        # one output per controller in the multi-controller env (the agent id picks it): a shared trunk
        # with separately initialised heads, so that identical controllers can learn different roles
        self.score = nn.Sequential(
            nn.Linear(3 * hidden, hidden), nn.Tanh(), nn.Linear(hidden, max(1, spec.controllers))
        )
        self.critic = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.Tanh())
        self.latent_dim_vf = hidden
        self.latent_dim_pi = 1  # set by the policy to the number of logits

    # features ---------------------------------------------------------------------------------
    def features(self, obs: th.Tensor):
        """(x (B, M, G, D), valid (B, M, G), context-free globals) for a batch of flat observations.

        Parameters
        ----------
        obs : Tensor, shape (B, size)
            Flat observations.
        """
        spec = self.spec
        G = spec.num_gains
        cs = spec.features.column_slices
        glob, nodes, adjacency = spec.split(obs)
        B, M, _ = nodes.shape
        real = nodes[:, :, spec.column("mask")] > 0.5
        pinned = nodes[:, :, spec.column("pinned")] > 0.5 if spec.budget else th.zeros_like(real)
        valid_node = real & ~pinned
        realf = real.to(obs.dtype)
        n_real = realf.sum(dim=1, keepdim=True).clamp(min=1)
        ins, outs = nodes[:, :, cs["in_degree"]], nodes[:, :, cs["out_degree"]]
        mean_deg = (ins * realf[..., None]).sum(dim=1, keepdim=True) / n_real[..., None]
        scale = mean_deg.clamp(min=1e-6)
        node_feats = [ins / scale, outs / scale, (ins <= 1e-9).to(obs.dtype)]
        if spec.budget:
            pin = pinned.to(obs.dtype)
            hears = th.einsum("bkij,bj->bik", adjacency, pin) / scale
            heard = th.einsum("bkij,bi->bjk", adjacency, pin) / scale
            node_feats += [hears, heard]
        if spec.multi_round:  # the other controllers' pins (gain / max gain) and this controller's own pin
            gmax_all = glob[:, spec.slices()["gains"]].amax(dim=1, keepdim=True).clamp(min=1e-9)
            others = spec.others_gain(nodes, gmax_all) / gmax_all
            own = (nodes[:, :, spec.column("own_gain")] > 1e-6).to(obs.dtype)
            hears = th.einsum("bkij,bj->bik", adjacency, others) / scale
            heard = th.einsum("bkij,bi->bjk", adjacency, others) / scale
            node_feats += [others[..., None], own[..., None], hears, heard]
        node_x = th.cat(node_feats, dim=-1) * realf[..., None]  # (B, M, dn)

        valid = valid_node[:, :, None].expand(B, M, G)
        if self.topology_features or spec.budget or spec.multi_round:
            memo = _MEMO.setdefault(spec, _Memo())
            speeds = th.as_tensor(memo(obs.detach().cpu().numpy(), spec), dtype=obs.dtype, device=obs.device)
            avg = speeds[:, 0]
        else:
            avg = nodes[:, :, cs["avg_speed"]]
        mn, sd = _masked_stats(avg, valid, (1, 2))
        sd = sd.clamp(min=1e-6)
        speed_x = [(avg - mn) / sd, th.tanh((avg - mn) / mn.abs().clamp(min=1e-6))]
        if self.topology_features:
            topo = speeds[:, 1:].permute(0, 2, 3, 1)  # (B, M, G, p)
            vk = valid[..., None].expand_as(topo)
            mnk, sdk = _masked_stats(topo, vk, (1, 2))
            speed_x.append((topo - mnk) / sdk.clamp(min=1e-6))
            sl = spec.slices()
            dwell = glob[:, sl["dwell"]].clamp(min=0)
            dwell = dwell / dwell.sum(dim=1, keepdim=True).clamp(min=1e-9)
            large = (topo * dwell[:, None, None, :]).sum(-1)
            mnl, sdl = _masked_stats(large, valid, (1, 2))
            speed_x.append((large - mnl) / sdl.clamp(min=1e-6))
        speed_x = [s if s.dim() == 4 else s[..., None] for s in speed_x]
        speed_x = th.cat(speed_x, dim=-1)
        sl = spec.slices()
        gains = glob[:, sl["gains"]]
        gmax = gains.amax(dim=1, keepdim=True).clamp(min=1e-9)
        gain_x = th.stack([gains / gmax, th.log(gains.clamp(min=1e-6) / gmax).clamp(min=-10)], dim=-1)  # (B, G, 2)
        log_t = glob[:, sl["log_period"]]
        spread = sd.reshape(B, 1)
        glob_x = [log_t, glob[:, sl["dwell"]], th.log(spread), log_t + th.log(spread)]
        if spec.budget or spec.multi_round:
            glob_x.append(glob[:, sl["picks_left" if spec.budget else "rounds_left"]])
        if spec.controllers:
            glob_x.append(spec.agent_id(obs))
        glob_x = th.cat(glob_x, dim=-1)
        x = th.cat(
            [
                node_x[:, :, None, :].expand(B, M, G, node_x.shape[-1]),
                speed_x,
                gain_x[:, None, :, :].expand(B, M, G, 2),
                glob_x[:, None, None, :].expand(B, M, G, glob_x.shape[-1]),
            ],
            dim=-1,
        )
        return x, valid

    def _embed(self, obs: th.Tensor):
        return self.embed_features(*self.features(obs))

    def embed_features(self, x: th.Tensor, valid: th.Tensor):
        """(per-candidate embeddings (B, M, G, H), valid, pooled context (B, 2H)) from :meth:`features`.

        Parameters
        ----------
        x : Tensor, shape (B, M, G, D)
            Candidate features (:meth:`features`).
        valid : Tensor of bool, shape (B, M, G)
            The valid candidates.
        """
        h = self.embed(x)  # (B, M, G, H)
        v = valid[..., None].to(h.dtype)
        count = v.sum(dim=(1, 2)).clamp(min=1)
        mean = (h * v).sum(dim=(1, 2)) / count
        mx = th.where(valid[..., None], h, th.full_like(h, -1e4)).amax(dim=(1, 2))
        return h, valid, th.cat([mean, mx], dim=-1)

    def scores(self, obs: th.Tensor) -> th.Tensor:
        """Logits of every (node, gain), shape (B, M, G); invalid candidates get −1e8.

        Parameters
        ----------
        obs : Tensor, shape (B, size)
            Flat observations.
        """
        return self.scores_from_features(*self.features(obs))

    def scores_from_features(self, x: th.Tensor, valid: th.Tensor) -> th.Tensor:
        """:meth:`scores` from precomputed :meth:`features` (they have no weights: compute them once).

        Parameters
        ----------
        x, valid : Tensor
            What :meth:`features` returned for the observations.
        """
        h, valid, ctx = self.embed_features(x, valid)
        return self._head(h, ctx, x).masked_fill(~valid, _NEG)

    def _head(self, h: th.Tensor, ctx: th.Tensor, x: th.Tensor) -> th.Tensor:
        """Score every candidate from the embeddings and the pooled context.

        Scores (B, M, G) from the embeddings and the pooled context; with k controllers, the output of
        the observation's controller (its one-hot id is the last k entries of every candidate's features).
        """
        B, M, G, H = h.shape
        out = self.score(th.cat([h, ctx[:, None, None, :].expand(B, M, G, 2 * H)], dim=-1))
        if not self.spec.controllers:
            return out.squeeze(-1)
        agent = x[:, :1, :1, -self.spec.controllers :]  # (B, 1, 1, k)
        return (out * agent).sum(dim=-1)

    def _logits(self, s: th.Tensor) -> th.Tensor:
        if self.action_mode == "multi":
            return th.cat([th.logsumexp(s, dim=2), th.logsumexp(s, dim=1)], dim=1)
        return s.reshape(s.shape[0], -1)

    def forward_actor(self, obs: th.Tensor) -> th.Tensor:
        """Return the logits of a batch of observations (SB3's ``mlp_extractor`` interface).

        Parameters
        ----------
        obs : Tensor, shape (B, size)
            Flat observations.
        """
        return self._logits(self.scores(obs))

    def forward_critic(self, obs: th.Tensor) -> th.Tensor:
        """Return the value latent of a batch of observations (SB3's ``mlp_extractor`` interface).

        Parameters
        ----------
        obs : Tensor, shape (B, size)
            Flat observations.
        """
        return self.critic(self._embed(obs)[2])

    def forward(self, obs: th.Tensor):
        """Return the logits and the value latent of a batch of observations."""
        x, valid = self.features(obs)
        h, valid, ctx = self.embed_features(x, valid)
        return self._logits(self._head(h, ctx, x).masked_fill(~valid, _NEG)), self.critic(ctx)


class NodeScoringPolicy(ActorCriticPolicy):
    """SB3 actor-critic policy whose actor is a :class:`NodeScorer` (see the module docstring).

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
        The environment's flat observation space (its size gives M).
    action_space : gymnasium.spaces.Discrete or gymnasium.spaces.MultiDiscrete
        ``Discrete(M · G)`` or ``MultiDiscrete([M, G])``.
    lr_schedule : callable
        SB3's learning-rate schedule.
    num_topologies, state_dim, num_gains : int
        p, n and G of the environment's layout (G = 1 in the budget env).
    budget : bool
        The layout of ``PinningBudget-v0`` (``picks_left``, ``pinned``).
    controllers : int
        k > 0: the layout of ``pin_env/multi_pinning-v0`` with k controllers (a trailing one-hot
        agent id, read as a global feature: one shared policy, parameter sharing).
    multi_round : bool
        That env with ``rounds > 1`` (``rounds_left``, ``pinned_gain``, ``own_gain``).
    hidden : int
        Width of the shared MLPs.
    topology_features : bool
        Include the per-topology average speeds (memoised core calls).
    **kwargs
        SB3's ``ActorCriticPolicy`` arguments (``policy_kwargs``: every argument above after ``lr_schedule``).
    """

    def __init__(
        self,
        observation_space,
        action_space,
        lr_schedule,
        num_topologies: int = 4,
        state_dim: int = 2,
        num_gains: int = 3,
        budget: bool = False,
        hidden: int = 64,
        topology_features: bool = True,
        controllers: int = 0,
        multi_round: bool = False,
        **kwargs,
    ):
        self.obs_spec = ObsSpec(num_topologies, state_dim, num_gains, budget, controllers, multi_round)
        self.hidden = hidden
        self.topology_features = topology_features
        M = self.obs_spec.max_nodes(int(np.prod(observation_space.shape)))
        if isinstance(action_space, spaces.MultiDiscrete):
            if list(action_space.nvec) != [M, num_gains]:
                raise ValueError(f"action space {action_space} is not MultiDiscrete([{M}, {num_gains}])")
            self.action_mode, self.num_logits = "multi", M + num_gains
        elif isinstance(action_space, spaces.Discrete) and int(action_space.n) == M * num_gains:
            self.action_mode, self.num_logits = "flat", M * num_gains
        else:
            raise ValueError(
                f"action space {action_space} is not Discrete({M * num_gains}) nor MultiDiscrete([{M}, {num_gains}])"
            )
        kwargs.setdefault("ortho_init", False)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = NodeScorer(self.obs_spec, self.action_mode, self.hidden, self.topology_features)
        self.mlp_extractor.latent_dim_pi = self.num_logits

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()  # the scorer's output already is the logits
        last = self.mlp_extractor.score[-1]
        nn.init.normal_(last.weight, std=0.01)
        nn.init.zeros_(last.bias)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        s = self.obs_spec
        data.update(
            num_topologies=s.num_topologies,
            state_dim=s.state_dim,
            num_gains=s.num_gains,
            budget=s.budget,
            hidden=self.hidden,
            topology_features=self.topology_features,
            controllers=s.controllers,
            multi_round=s.multi_round,
        )
        return data


# --- observations of scenarios given from outside -------------------------------------------------
def observation_for(
    system: SwitchedSystem,
    period: float,
    gains: Sequence[float],
    spectral: bool = True,
    pinned: Sequence[int] = (),
    picks_left: float | None = None,
) -> np.ndarray:
    """Return the flat observation of ``Pinning-v0`` or ``PinningBudget-v0`` for one scenario.

    The flat observation of ``Pinning-v0`` (or, with ``picks_left``, ``PinningBudget-v0``) for one
    scenario, padded to exactly N nodes (built by the environments' own layout).

    Parameters
    ----------
    system, period : SwitchedSystem, float
        The scenario to observe (padded to exactly its N).
    gains : sequence of float
        The gain grid (the one gain w in the budget layout).
    spectral : bool
        Include the average-system speeds.
    pinned : sequence of int
        Nodes already pinned (budget layout).
    picks_left : float, optional
        (k − picks made) / k: the budget layout.
    """
    N = system.num_nodes
    limits = SpecLimits(
        max_nodes=N,
        num_topologies=system.num_topologies,
        state_dim=system.state_dim,
        weight_max=max(float(system.adjacency.max()), 1.0),
        period=(period, period),
        r=(system.r, system.r),
        A_bound=float(np.abs(system.A).max()) + 1.0,
        coupling_bound=float(np.abs(system.coupling).max()) + 1.0,
    )
    budget = picks_left is not None
    layout = ObservationLayout(
        limits,
        N,
        tuple(float(g) for g in gains),
        spectral,
        BUDGET_EXTRAS if budget else NO_EXTRAS,
    )
    parts = layout.static_parts(system, period)
    if budget:
        parts["globals"][layout.global_index("picks_left")] = picks_left
        parts["nodes"][list(pinned), layout.node_columns.index("pinned")] = 1.0
    return layout.flatten(parts).astype(np.float32)
