"""``pin_env/multi_pinning-v0``: k controllers pin nodes of one switched system at the same time (PettingZoo).

| | |
|---|---|
| Import | `from pin_env.envs import multi_pinning` |
| Registered ID | `pin_env/multi_pinning-v0` (`pettingzoo.make("parallel", ...)`, `pettingzoo.make("aec", ...)`) |
| Actions | Discrete (or MultiDiscrete) |
| Parallel API | Yes |
| Manual Control | No |
| Agents | `agents = ['controller_0', ..., 'controller_{k-1}']` |
| Agents | k = `num_controllers` (default 2) |
| Action Shape | `Discrete(max_nodes · G)`; `MultiDiscrete([max_nodes, G])` with `action_format="multi_discrete"` |
| Action Values | node a // G, gain index a % G |
| Observation Shape | `(S + k,)`: the `pin_env/Pinning-v0` observation (S entries) and a one-hot agent id |
| Observation Values | finite, documented per entry (`env.observation_names()`) |
| State Shape | `(S,)` |
| State Values | as the observation, without the agent id |
| Average Total Reward | −b of the joint pinning (minus gain costs) |

The paper (Zhang, Liu, Yu and Jalili, arXiv 2405.18712) pins one node and notes that the
method extends to several. This environment makes that extension a cooperative
multi-agent problem: k controllers each choose one node and one gain from the same
grid, simultaneously, and share the reward −b of the joint pinning.

Factories, in PettingZoo's layout:

* :func:`parallel_env` (``**kwargs``) → :class:`MultiPinningEnv`, the ParallelEnv;
* :func:`raw_env` → the AEC form (PettingZoo's ``parallel_to_aec``);
* :func:`env` → ``raw_env`` with PettingZoo's ``AssertOutOfBoundsWrapper`` and
  ``OrderEnforcingWrapper``;

A Stable-Baselines3 VecEnv of it (SuperSuit, one policy shared by all controllers) is
:func:`pin_env.policies.sb3_marl.make_sb3_vec_env` (the ``train`` and ``marl`` extras).

The environment is composed of the parts of the Gymnasium environments: a
:class:`~pin_env.envs.pool.ScenarioSource` and :class:`~pin_env.envs.pool.ScenarioPool`, an
:class:`~pin_env.envs.layout.ObservationLayout` and one :class:`~pin_env.envs.actions.GridActions`
codec per controller.

The environment does no linear algebra of its own: every b comes from
:func:`pin_env.core.speed.sync_speeds`. See docs/multi_agent.md.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

try:
    from pettingzoo import ParallelEnv
    from pettingzoo.utils import wrappers
    from pettingzoo.utils.conversions import parallel_to_aec
except ImportError as exc:  # pragma: no cover - exercised in a subprocess test
    raise ImportError(
        "pin_env.envs.multi_pinning needs PettingZoo: pip install 'pin-env[marl]' "
        "(importing pin_env itself works without it)"
    ) from exc

from pin_env.checks import check_bool, check_choice, check_int, short_repr
from pin_env.core.ranking import argmin_lowest_index
from pin_env.core.speed import sync_speeds
from pin_env.core.system import SwitchedSystem
from pin_env.envs.actions import GridActions
from pin_env.envs.common import (
    EnvOptions,
    EpisodeViews,
    WorkerAccount,
    build_parts,
    one_blas_thread,
    prepare_scenario,
    suggest_arguments,
)
from pin_env.envs.layout import NO_EXTRAS, ROUNDS_EXTRAS
from pin_env.envs.pool import PreparedScenario, ScenarioPool
from pin_env.envs.render import RENDER_MODES, Pins, render_frame
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "MAX_JOINT_ENUMERATION",
    "PRECOMPUTE_JOINT",
    "MultiPinningEnv",
    "env",
    "parallel_env",
    "raw_env",
]

ACTION_FORMATS = ("discrete", "multi_discrete")
GAIN_COST_MODES = ("own", "team")
#: The joint oracle (``reward="regret"``, ``oracle_in_info=True``) evaluates every joint
#: pinning, C(max_nodes·G + k − 1, k) of them; beyond this many the env refuses those options.
MAX_JOINT_ENUMERATION = 20_000
#: Most controllers (agents) the env accepts.
MAX_CONTROLLERS = 64
#: If a scenario has at most this many joint pinnings, all their speeds are computed in one
#: batched core call when the scenario is prepared (then every step is a lookup); otherwise
#: each joint pinning's b is computed the first time an episode reaches it, and memoised.
PRECOMPUTE_JOINT = 512


def _joint_weights(combos: list[tuple[int, ...]], num_nodes: int, gains: tuple[float, ...]) -> np.ndarray:
    """Return the pinning gains (rows) of joint flat actions (a = node · G + gain index); gains on one node add."""
    G = len(gains)
    w = np.zeros((len(combos), num_nodes))
    for row, combo in enumerate(combos):
        for a in combo:
            w[row, a // G] += gains[a % G]
    return w


def _check_enumerable(options: EnvOptions, precompute: bool | None, count: int, shape: str) -> None:
    """Refuse the options that need the joint oracle when there are too many joint pinnings."""
    if not (options.reward == "regret" or options.oracle_in_info or precompute) or count <= MAX_JOINT_ENUMERATION:
        return
    if options.reward == "regret":
        field, value = "reward", "'regret'"
    elif options.oracle_in_info:
        field, value = "oracle_in_info", "True"
    else:
        field, value = "precompute", "True"
    raise ValidationError(
        field,
        f"{value} with {shape} = {count} joint pinnings",
        f"at most {MAX_JOINT_ENUMERATION} joint pinnings for the oracle "
        "(fewer controllers, nodes or gains; or reward='speed')",
    )


class MultiPinningEnv(EpisodeViews, WorkerAccount, ParallelEnv):
    """k controllers pin nodes of one switched system at once and share the reward −b (PettingZoo).

    ## Description

    k controllers (`controller_0` … `controller_{k-1}`) pin nodes of the same
    periodically switched multi-agent system. A scenario (N agents with states in
    R^n, p topologies switched in turn within a period T, node dynamics A, inner
    coupling Λ, coupling strength r) is drawn at reset, as in `pin_env/Pinning-v0`;
    every controller then picks, simultaneously, a node i and a gain w from the
    shared grid. The joint pinning W = diag(w_1 … w_N) has, on every node, the sum of
    the gains of the controllers that chose it (two controllers on one node add their
    gains; that is :class:`pin_env.core.system.Pinning`'s convention for a repeated
    node). The shared reward is −b, b = ln ρ(R)/T the exact synchronization speed of
    e' = (I_N ⊗ A − (r L(t) + W) ⊗ Λ) e; smaller b is faster, b < 0 synchronizes.

    By default there is one decision per episode. With `rounds = R > 1` the
    controllers decide R times; in every round each controller chooses its pin
    again (the same action keeps it, another one moves it), seeing where all pins
    are.

    ## Action Space

    Every controller has the same action space: `Discrete(max_nodes · G)`, action
    a = node a // G with gain index a % G (default), or `MultiDiscrete([max_nodes, G])`
    (node, gain index) with `action_format="multi_discrete"`. A padded node
    (index ≥ N) pins nothing for that controller (`invalid_action="noop"`,
    `info["valid"] = False`) or raises (`"raise"`); an action outside the space, or an
    `actions` dict without exactly one action per live agent, raises
    `ValidationError`. `info["action_mask"]` (int8) marks the valid actions in
    Gymnasium's convention (`action_space.sample(mask=...)`): one entry per action
    for Discrete, a tuple (node mask, gain mask) for MultiDiscrete;
    `action_masks(agent)` gives a bool array (for MultiDiscrete the two masks
    concatenated, SB3's convention).

    ## Observation Space

    The same space for every controller (SuperSuit's parameter sharing needs it): a
    float32 `Box`, the flat observation of `pin_env/Pinning-v0` (globals, per-node
    features, adjacency; see docs/environments.md) followed by the controller's
    one-hot id (k entries, `agent_id[j]`). With `observation_format="dict"`, the
    `Dict` of `pin_env/Pinning-v0` plus a key `agent_id`. With `rounds > 1` the
    layout also has a global entry `rounds_left` ((R − rounds done) / R) after the
    gain grid and two node columns after the per-node features: `pinned_gain`
    (the total gain on the node / (k · max gain)) and `own_gain` (this controller's
    gain on its node / max gain). `env.observation_names()` names every entry.
    `state()` is the observation without the agent id (`own_gain` zero).

    ## Rewards

    Every round t gives each controller Φ_t − Φ_{t−1}, Φ_0 = 0, with the potential
    Φ_t = −b(W_t) (`reward="speed"`, default) or b* − b(W_t) (`reward="regret"`, b*
    the best joint pinning's b, see `oracle_in_info`), minus the gain cost:
    `gain_cost · w_i` (the controller's own gain, `gain_cost_mode="own"`, default) or
    `gain_cost · Σ_j w_j` (`"team"`). So one decision gives exactly −b (− cost), and
    an episode's return is the last round's potential, whatever R.

    `info` after a step, per controller: `nodes` and `gains` (the joint pinning, one
    entry per controller with a valid pin, in agent order), `speed` (b),
    `synchronizes` (b < 0), `node` and `gain` (this controller's pin; None and 0.0
    after a no-op), `valid`, `round` (rounds done), `action_mask`; with
    `oracle_in_info=True` also `oracle_nodes`, `oracle_gains`, `oracle_speed` (b*).
    The reset `info` has `num_nodes`, `period` and `action_mask` (and the oracle).

    ## Starting State

    A scenario from `scenario`, drawn with the environment's RNG
    (`gymnasium.utils.seeding.np_random`, seeded by `reset(seed=...)`): the same seed
    gives the same scenario, observations and rewards. Generated scenarios come from
    the pool of `pin_env/Pinning-v0` (`pool_size`). Nothing is pinned.

    ## Episode End

    `terminated=True` for every controller after `rounds` rounds (default 1);
    `truncated=True` instead if `max_cycles` < `rounds` rounds were played. Then
    `agents` is empty; a `step` before `reset()` or after the end raises `PinEnvError`.
    `reset` accepts `options` and ignores them (PettingZoo's API tests pass some).

    ## Arguments

    ```python
    >>> from pin_env.envs import multi_pinning
    >>> env = multi_pinning.parallel_env(scenario="paper-system-1", num_controllers=2)
    >>> obs, infos = env.reset(seed=0)
    >>> G = len(env.gains)
    >>> obs, rewards, terminations, truncations, infos = env.step(
    ...     {"controller_0": 1 * G + 0, "controller_1": 3 * G + 0})
    >>> infos["controller_0"]["nodes"], round(rewards["controller_0"], 4), terminations["controller_1"]
    ([1, 3], 0.4503, True)

    ```

    | Argument | Default | Meaning |
    |----------|---------|---------|
    | `scenario` | `DEFAULT_SCENARIO` | a packaged name, a file path, a scenario dict, or a generator spec |
    | `num_controllers` | 2 | k, the number of controllers (agents) |
    | `rounds` | 1 | decisions per episode |
    | `max_cycles` | `None` | truncate after this many rounds (PettingZoo's convention) |
    | `action_format` | `"discrete"` | or `"multi_discrete"` |
    | `period`, `gains`, `max_nodes` | | as `pin_env/Pinning-v0` |
    | `pool_size`, `n_jobs`, `observation_format`, `spectral_features` | | as `pin_env/Pinning-v0` |
    | `reward` | `"speed"` | or `"regret"` |
    | `gain_cost` | 0.0 | cost per unit of gain |
    | `gain_cost_mode` | `"own"` | `"own"`: controller i pays gain_cost · w_i; `"team"`: all pay gain_cost · Σ w |
    | `oracle_in_info` | `False` | add the best joint pinning and b* to `info` |
    | `precompute` | `None` | all joint speeds at once: `None` if ≤ 512 of them, `True` always, `False` never |
    | `invalid_action` | `"noop"` | or `"raise"`, for padded nodes |
    | `render_mode` | `None` | `"ansi"` or `"rgb_array"` |

    A scenario has C(N·G + k − 1, k) joint pinnings (465 for the default N = 10,
    G = 3, k = 2). With `precompute` (the default when there are at most
    `PRECOMPUTE_JOINT` = 512) all their speeds are computed in one batched core call
    when the scenario enters the pool (timings in docs/performance.md), and every later step is a
    lookup; otherwise each joint pinning's b is computed (one core call) the
    first time an episode reaches it, and memoised with the scenario. The oracle
    (`reward="regret"`, `oracle_in_info=True`, `joint_oracle()`) needs the full
    enumeration; those options and `precompute=True` are refused beyond
    `MAX_JOINT_ENUMERATION` (20,000) joint pinnings.

    ## Version History

    * v0: initial version.
    """

    metadata = {
        "name": "multi_pinning_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 1,
        "is_parallelizable": True,
    }

    @suggest_arguments(exclude=("max_topologies",))
    def __init__(
        self,
        scenario: object = None,
        *,
        num_controllers: int = 2,
        rounds: int = 1,
        max_cycles: int | None = None,
        action_format: str = "discrete",
        gain_cost_mode: str = "own",
        precompute: bool | None = None,
        **options: Any,
    ):
        """Make the environment (the Arguments table above has every argument and its default).

        Parameters
        ----------
        scenario : str or dict, optional
            A packaged name, a file path, a scenario dict, or a generator spec.
        num_controllers : int
            k, the number of controllers (agents).
        rounds : int
            Decisions per episode.
        max_cycles : int, optional
            Truncate after this many rounds.
        action_format : {"discrete", "multi_discrete"}
            Every controller's action space.
        gain_cost_mode : {"own", "team"}
            Who pays for which gain.
        precompute : bool, optional
            All joint speeds at once: None if ≤ 512 of them, True always, False never.
        **options
            The shared arguments of ``pin_env/Pinning-v0`` (:class:`~pin_env.envs.common.EnvOptions`)
            except ``max_topologies``.
        """
        k = check_int(num_controllers, "num_controllers", 1, MAX_CONTROLLERS)
        if precompute is not None:
            precompute = check_bool(precompute, "precompute")
        self.rounds = check_int(rounds, "rounds", 1)
        self.max_cycles = None if max_cycles is None else check_int(max_cycles, "max_cycles", 1)
        self.action_format = check_choice(action_format, "action_format", ACTION_FORMATS)
        self.gain_cost_mode = check_choice(gain_cost_mode, "gain_cost_mode", GAIN_COST_MODES)
        self.num_controllers, self.precompute = k, precompute
        opts = EnvOptions(**options)
        opts.apply(self)
        extras = ROUNDS_EXTRAS if self.rounds > 1 else NO_EXTRAS
        self._source, self.layout = build_parts(scenario, opts, extras)
        self.gains = tuple(self._source.gains)
        self.max_nodes = M = self.layout.max_nodes
        G = len(self.gains)
        _check_enumerable(opts, precompute, math.comb(M * G + k - 1, k), f"C({M}·{G} + {k} − 1, {k})")
        self._pool = ScenarioPool(self._source, self.pool_size, self._prepare)
        self._hold_workers(self.n_jobs)
        self.possible_agents = [f"controller_{i}" for i in range(k)]
        self.agents: list[str] = []
        self._agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self.state_space = self.layout.space("flat")
        self.observation_spaces = {a: self._agent_observation_space(self.layout) for a in self.possible_agents}
        self._codecs = {a: GridActions(M, G, self.action_format, f"actions[{a!r}]") for a in self.possible_agents}
        self.action_spaces = {a: codec.space for a, codec in self._codecs.items()}
        if self.rounds > 1:
            self._rounds_left_idx = self.layout.global_index("rounds_left")
            self._pinned_idx = self.layout.node_column_indices("pinned_gain")
            self._own_idx = self.layout.node_column_indices("own_gain")
            self._pinned_col = self.layout.node_columns.index("pinned_gain")
            self._own_col = self.layout.node_columns.index("own_gain")
        g_max = max(self.gains)
        self._gain_scale = g_max if g_max > 0 else 1.0
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._entry: PreparedScenario | None = None
        self._rendered: Pins | None = None
        self._lines: list[str] = []
        self._round = 0
        self._pins: dict[str, tuple[int, int] | None] = {}
        self._potential: dict[str, float] = {}

    # --- spaces ---------------------------------------------------------------------------------
    def _agent_observation_space(self, layout) -> spaces.Space:
        k = self.num_controllers
        f32 = np.float32
        scenario_space = layout.space(self.observation_format)
        if self.observation_format == "dict":
            parts = dict(scenario_space.spaces)
            parts["agent_id"] = spaces.Box(0.0, 1.0, (k,), dtype=f32)
            return spaces.Dict(parts)
        low = np.concatenate([scenario_space.low, np.zeros(k, dtype=f32)])
        high = np.concatenate([scenario_space.high, np.ones(k, dtype=f32)])
        return spaces.Box(low, high, dtype=f32)

    def observation_space(self, agent: str) -> spaces.Space:
        """Return the observation space of ``agent`` (the same object at every call; equal for every agent)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """Return the action space of ``agent`` (the same object at every call; equal for every agent)."""
        return self.action_spaces[agent]

    def observation_names(self) -> list[str]:
        """Return the name of every entry of a flat observation (the layout's names, then ``agent_id[j]``)."""
        return self.layout.names() + [f"agent_id[{j}]" for j in range(self.num_controllers)]

    # --- read-only views ---------------------------------------------------------------------------
    @property
    def np_random(self) -> np.random.Generator:
        """The environment's RNG (``gymnasium.utils.seeding.np_random``; seeded by ``reset(seed=...)``)."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @property
    def np_random_seed(self) -> int | None:
        """The seed of :attr:`np_random` (None if unseeded so far)."""
        return self._np_random_seed

    # --- scenarios and joint speeds ---------------------------------------------------------------------
    def _prepare(self, system: SwitchedSystem, period: float) -> PreparedScenario:
        entry = prepare_scenario(system, period, self.layout)
        entry.tables["joint_speeds"] = {}
        N, G, k = entry.num_nodes, len(self.gains), self.num_controllers
        if self.precompute or (self.precompute is None and math.comb(N * G + k - 1, k) <= PRECOMPUTE_JOINT):
            with one_blas_thread():
                self._enumerate(entry)
        return entry

    def _joint_speed(self, key: tuple[tuple[int, int], ...]) -> float:
        """B of the joint pinning ``key``: sorted (node, gain index) pairs, gains on one node added."""
        e = self._entry
        if not key:
            return e.unpinned_speed
        memo = e.tables["joint_speeds"]
        speed = memo.get(key)
        if speed is None:
            G = len(self.gains)
            w = _joint_weights([tuple(node * G + g for node, g in key)], e.num_nodes, self.gains)
            with one_blas_thread():
                speed = memo[key] = float(sync_speeds(e.system, w, e.period)[0])
        return speed

    def _oracle(self) -> dict[str, Any]:
        oracle = self._entry.tables.get("oracle")
        if oracle is None:
            with one_blas_thread():
                oracle = self._enumerate(self._entry)
        return oracle

    def _enumerate(self, entry: PreparedScenario) -> dict[str, Any]:
        """B of every joint pinning in one batched core call (memoised), and the best one."""
        N, G, k = entry.num_nodes, len(self.gains), self.num_controllers
        combos = list(itertools.combinations_with_replacement(range(N * G), k))
        speeds = sync_speeds(entry.system, _joint_weights(combos, N, self.gains), entry.period, n_jobs=self.n_jobs)
        memo = entry.tables["joint_speeds"]
        for combo, b in zip(combos, speeds, strict=True):
            memo.setdefault(tuple(divmod(a, G) for a in combo), float(b))
        best = combos[argmin_lowest_index(speeds)]
        oracle = entry.tables["oracle"] = {
            "nodes": [a // G for a in best],
            "gains": [self.gains[a % G] for a in best],
            "gain_indices": [a % G for a in best],
            "speed": float(memo[tuple(divmod(a, G) for a in best)]),
            "evaluated": len(combos),
        }
        return oracle

    def joint_oracle(self) -> dict[str, Any]:
        """Return the best joint pinning of the current scenario.

        ``{"nodes", "gains", "gain_indices", "speed", "evaluated"}``.

        Every joint choice (a multiset of k (node, gain) pairs, C(N·G + k − 1, k) of them)
        in one batched :func:`~pin_env.core.speed.sync_speeds` call, cached with the
        scenario; ties go to the first in lexicographic order.

        Returns
        -------
        dict
            A copy of the oracle.
        """
        if self._entry is None:
            raise PinEnvError("joint_oracle() called before reset()")
        return dict(self._oracle())

    # --- the PettingZoo API -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode on the next scenario; PettingZoo's ``reset`` (``options`` are ignored)."""
        if options is not None and not isinstance(options, dict):
            raise ValidationError("options", short_repr(options), "None or a dict (reset ignores options)")
        if seed is not None or self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._entry = entry = self._pool.next(self._np_random, seeded=seed is not None)
        self._rendered, self._lines = None, []
        self.agents = list(self.possible_agents)
        self._round = 0
        self._pins = dict.fromkeys(self.agents)
        self._potential = dict.fromkeys(self.agents, 0.0)
        oracle = self._oracle() if self.reward_mode == "regret" or self.oracle_in_info else None
        observations = {a: self._observe(a) for a in self.agents}
        infos = {}
        for a in self.agents:
            info: dict[str, Any] = {
                "num_nodes": entry.num_nodes,
                "period": entry.period,
                "action_mask": self._info_mask(),
            }
            if self.oracle_in_info:
                self._add_oracle(info, oracle)
            infos[a] = info
        return observations, infos

    def _decode_actions(self, actions: dict[str, object]) -> dict[str, tuple[int, int] | None]:
        """Every live controller's (node, gain index), None for a padded node (``invalid_action="noop"``)."""
        if not isinstance(actions, dict) or set(actions) != set(self.agents):
            got = sorted(map(str, actions)) if isinstance(actions, dict) else short_repr(actions)
            raise ValidationError("actions", got, f"a dict with one action for each of {self.agents}")
        N = self._entry.num_nodes
        pins: dict[str, tuple[int, int] | None] = {}
        for a in self.agents:
            node, g = self._codecs[a].decode(actions[a])
            if node < N:
                pins[a] = (node, g)
            elif self.invalid_action == "raise":
                raise ValidationError(
                    f"actions[{a!r}]",
                    short_repr(actions[a]),
                    f"a real node: index < N = {N} (nodes ≥ N are padding)",
                )
            else:
                pins[a] = None
        return pins

    def _rewards(self, speed: float) -> dict[str, float]:
        """Every controller's reward Φ_t − Φ_{t−1} (see Rewards); updates the potentials."""
        base = -speed
        if self.reward_mode == "regret":
            base += self._oracle()["speed"]
        pins = self._pins
        total_gain = sum(self.gains[p[1]] for p in pins.values() if p is not None)
        rewards: dict[str, float] = {}
        for a in self.agents:
            own = self.gains[pins[a][1]] if pins[a] is not None else 0.0
            potential = base - self.gain_cost * (own if self.gain_cost_mode == "own" else total_gain)
            rewards[a] = float(potential - self._potential[a])
            self._potential[a] = potential
        return rewards

    def _step_info(self, agent: str, nodes: list[int], gains: list[float], speed: float) -> dict[str, Any]:
        pin = self._pins[agent]
        info: dict[str, Any] = {
            "nodes": list(nodes),
            "gains": list(gains),
            "speed": speed,
            "synchronizes": speed < 0,
            "node": None if pin is None else pin[0],
            "gain": 0.0 if pin is None else self.gains[pin[1]],
            "valid": pin is not None,
            "round": self._round,
            "action_mask": self._info_mask(),
        }
        if self.oracle_in_info:
            self._add_oracle(info, self._oracle())
        return info

    def step(self, actions: dict[str, object]):
        """Pin every controller's choice, one round; PettingZoo's ``step``."""
        if not self.agents:
            raise PinEnvError("step() called before reset() or after the episode ended; call reset() first")
        self._pins = pins = self._decode_actions(actions)
        speed = self._joint_speed(tuple(sorted(p for p in pins.values() if p is not None)))
        self._round += 1
        rewards = self._rewards(speed)
        terminated = self._round >= self.rounds
        truncated = not terminated and self.max_cycles is not None and self._round >= self.max_cycles
        nodes = [pins[a][0] for a in self.agents if pins[a] is not None]
        gains = [self.gains[pins[a][1]] for a in self.agents if pins[a] is not None]
        observations = {a: self._observe(a) for a in self.agents}
        infos = {a: self._step_info(a, nodes, gains, speed) for a in self.agents}
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        self._rendered = Pins(nodes, gains, speed)
        self._lines = [
            f"{a}: " + ("nothing (invalid action)" if p is None else f"node {p[0]}, w = {self.gains[p[1]]:.4g}")
            for a, p in pins.items()
        ] + [f"round {self._round} of {self.rounds}"]
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    @staticmethod
    def _add_oracle(info: dict, oracle: dict) -> None:
        info["oracle_nodes"] = list(oracle["nodes"])
        info["oracle_gains"] = list(oracle["gains"])
        info["oracle_speed"] = oracle["speed"]

    # --- observations and masks -----------------------------------------------------------------------
    def _pin_columns(self) -> tuple[np.ndarray, dict[str, tuple[int, float]]]:
        """Total gain per node (scaled) and each controller's (node, scaled gain)."""
        total = np.zeros(self.max_nodes)
        own: dict[str, tuple[int, float]] = {}
        for a, pin in self._pins.items():
            if pin is not None:
                gain = self.gains[pin[1]] / self._gain_scale
                total[pin[0]] += gain / self.num_controllers
                own[a] = (pin[0], gain)
        return total, own

    def _scenario_observation(self, agent: str):
        e = self._entry
        obs = e.flat.copy() if self.observation_format == "flat" else {k: v.copy() for k, v in e.parts.items()}
        if self.rounds == 1:
            return obs
        total, own = self._pin_columns()
        left = (self.rounds - self._round) / self.rounds
        mine = own.get(agent)
        if self.observation_format == "flat":
            obs[self._rounds_left_idx] = left
            obs[self._pinned_idx] = total
            if mine is not None:
                obs[self._own_idx[mine[0]]] = mine[1]
        else:
            obs["globals"][self._rounds_left_idx] = left
            obs["nodes"][:, self._pinned_col] = total
            if mine is not None:
                obs["nodes"][mine[0], self._own_col] = mine[1]
        return obs

    def _observe(self, agent: str):
        obs = self._scenario_observation(agent)
        one_hot = np.zeros(self.num_controllers, dtype=np.float32)
        one_hot[self._agent_index[agent]] = 1.0
        if self.observation_format == "flat":
            return np.concatenate([obs, one_hot])
        obs["agent_id"] = one_hot
        return obs

    def state(self) -> np.ndarray:
        """Return the global state (``state_space``): the flat scenario observation with the pins, no agent id."""
        if self._entry is None:
            raise PinEnvError("state() called before reset()")
        obs = self._entry.flat.copy()
        if self.rounds > 1:
            total, _ = self._pin_columns()
            obs[self._rounds_left_idx] = (self.rounds - self._round) / self.rounds
            obs[self._pinned_idx] = total
        return obs

    def _info_mask(self):
        codec = self._codecs[self.possible_agents[0]]  # every controller has the same space and mask
        return codec.sampler_mask(codec.mask(self._entry.node_mask))

    def action_masks(self, agent: str) -> np.ndarray:
        """Return the valid actions of ``agent`` as a bool array: per flat action, or node mask then gain mask.

        Parameters
        ----------
        agent : str
            A controller, e.g. ``"controller_0"``.
        """
        if agent not in self._agent_index:
            raise ValidationError("agent", short_repr(agent), f"one of {self.possible_agents}")
        if self._entry is None:
            raise ValidationError("action_masks", "a call before reset()", "reset() first")
        return self._codecs[agent].mask(self._entry.node_mask)

    # --- rendering and closing ----------------------------------------------------------------------------
    def render(self):
        """``"ansi"``: a text table with every controller's pin; ``"rgb_array"``: the topologies, pins in red."""
        title = f"{type(self).__name__}: {self._source.name or 'scenario'}"
        return render_frame(self.render_mode, title, self._entry, self._rendered, lambda: self._lines)

    def close(self) -> None:
        """Drop the scenario pool and, with the last open ``n_jobs != 1`` environment, stop the worker processes."""
        self._pool.clear()
        self._release_workers()


# --- factories (PettingZoo's module layout) ----------------------------------------------------------------
def parallel_env(scenario: object = None, **kwargs: Any) -> MultiPinningEnv:
    """Return the ParallelEnv: ``MultiPinningEnv(scenario, **kwargs)``.

    Parameters
    ----------
    scenario : str or dict, optional
        A packaged name, a file path, a scenario dict, or a generator spec.
    **kwargs
        The other arguments of :class:`MultiPinningEnv`.
    """
    return MultiPinningEnv(scenario, **kwargs)


def raw_env(scenario: object = None, **kwargs: Any):
    """Return the AEC form: PettingZoo's ``parallel_to_aec(parallel_env(...))`` (controllers act in agent order).

    Parameters
    ----------
    scenario : str or dict, optional
        As :func:`parallel_env`.
    **kwargs
        As :func:`parallel_env`.
    """
    return parallel_to_aec(parallel_env(scenario, **kwargs))


def env(scenario: object = None, **kwargs: Any):
    """Return the AEC form with PettingZoo's ``AssertOutOfBoundsWrapper`` and ``OrderEnforcingWrapper``.

    Parameters
    ----------
    scenario : str or dict, optional
        As :func:`parallel_env`.
    **kwargs
        As :func:`parallel_env`.
    """
    aec = raw_env(scenario, **kwargs)
    aec = wrappers.AssertOutOfBoundsWrapper(aec)
    return wrappers.OrderEnforcingWrapper(aec)
