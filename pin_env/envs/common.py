"""Shared machinery of the pinning environments.

* :class:`ScenarioSource`: where an environment's scenarios come from (a packaged
  name, a file, a scenario dict, or a generator spec), with optional overrides of
  the period and the gain grid, and bounds that hold for every scenario it gives.
* :class:`ObservationLayout`: the documented observation vector (or dict) and its
  finite bounds.
* :class:`PinningEnvBase`: kwargs validation, the scenario pool, rewards, info,
  action masks and rendering. The subclasses define the action space, what a
  scenario's step needs (``_prepare_tables``) and ``step``.

The environments do no linear algebra of their own: every speed comes from
:func:`~pin_env.core.ranking.rank_pinnings`, :func:`~pin_env.core.speed.sync_speeds`,
:func:`~pin_env.core.ranking.best_pinning_set` or
:func:`~pin_env.core.average.average_speeds`.

Scenario pool
-------------
The exact ranking of a 10-node, 4-topology scenario costs a few milliseconds, about
a hundred times a Gymnasium step. With ``pool_size = K > 0`` (the default, 256) an
environment therefore cycles through K scenarios: each reset draws a slot
``j ~ U{0..K-1}`` from ``self.np_random`` and, the first time slot j is drawn,
generates its scenario from ``numpy.random.default_rng([pool_key, j])`` and caches
the scenario with everything its steps need (ranking table, observation). The
``pool_key`` is drawn from ``self.np_random`` at every seeded reset (and at the first
reset), so the pool, like everything else, is a function of the seed; a seeded reset
with a new seed starts a new pool (the same seed again keeps it). The pool fills
lazily: the first resets cost a generation each, later ones almost nothing.
Trade-off: a policy trained on one pool sees K distinct scenarios, not an endless
stream; evaluate generalisation on fresh scenarios (``pool_size=0``: a new scenario
every reset, exact, several milliseconds per reset) or with a different seed. A
fixed scenario with a fixed period needs no pool.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import inspect
import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pin_env.core.average import average_speeds
from pin_env.core.parallel import check_n_jobs
from pin_env.core.parallel import shutdown as shutdown_workers
from pin_env.core.speed import check_period, sync_speeds
from pin_env.core.system import Pinning, SwitchedSystem, describe_value
from pin_env.errors import PinEnvError, UnknownArgumentError, ValidationError
from pin_env.scenarios.generate import (
    SpecLimits,
    draw_real_param,
    generate_scenario,
    is_generator_spec,
    real_param_range,
    spec_limits,
    validate_real_param,
    validate_spec,
)
from pin_env.scenarios.io import check_gains, load_scenario

__all__ = [
    "DEFAULT_POOL_SIZE",
    "DEFAULT_SCENARIO",
    "ObservationLayout",
    "PinningEnvBase",
    "PreparedScenario",
    "ScenarioSource",
    "info_pinning",
    "not_a_gymnasium_env",
    "suggest_arguments",
]

#: The scenario of every environment unless ``scenario`` is given: random directed
#: Erdős–Rényi graphs, N = 10, p = 4, T log-uniform on [0.5, 10], gains {1, 5, 10}.
DEFAULT_SCENARIO: dict[str, Any] = {
    "family": "erdos_renyi",
    "num_nodes": 10,
    "num_topologies": 4,
    "edge_prob": 0.3,
    "directed": True,
    "period": {"log_uniform": [0.5, 10.0]},
    "gains": [1.0, 5.0, 10.0],
}
#: Default number of distinct scenarios an environment cycles through.
DEFAULT_POOL_SIZE = 256

REWARDS = ("speed", "regret")
OBSERVATION_FORMATS = ("flat", "dict")
INVALID_ACTIONS = ("noop", "raise")


_controller = None


def one_blas_thread():
    """A context limiting BLAS to one thread around the environments' core calls.

    The core's batched kernels work on many small matrices (10 x 10 for N = 10);
    with the default BLAS thread pool they ran 20-30 times slower on the 2-core
    development machine than with one thread. The threadpoolctl controller is
    cached (entering the context costs ~30 µs).
    """
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


# --- kwarg checks -----------------------------------------------------------------------------
_describe = describe_value


def single_real_pin(pinning: object, num_nodes: int) -> tuple[int, float]:
    """(node, gain) of a one-node pinning of a real node (index < ``num_nodes``), the argument of the
    environments' ``action_of``; a ``ValidationError`` naming the field otherwise."""
    if not isinstance(pinning, Pinning) or len(pinning.nodes) != 1:
        raise ValidationError("pinning", _describe(pinning), "a Pinning of exactly one node")
    node = pinning.nodes[0]
    if node >= num_nodes:
        raise ValidationError("pinning.nodes", node, f"a real node, an index in [0, {num_nodes - 1}]")
    return node, pinning.gains[0]


def check_choice(value: object, field_name: str, choices: tuple) -> Any:
    if not isinstance(value, str) or value not in choices:
        raise ValidationError(field_name, _describe(value), f"one of {list(choices)}")
    return value


def check_bool(value: object, field_name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValidationError(field_name, _describe(value), "True or False")
    return bool(value)


def check_int(value: object, field_name: str, lo: int, hi: int | None = None) -> int:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or value < lo
        or (hi is not None and value > hi)
    ):
        expected = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer ≥ {lo}"
        raise ValidationError(field_name, _describe(value), expected)
    return int(value)


#: Largest N (and max_nodes) an environment accepts: observations hold p·N² adjacency entries and every
#: scenario is ranked exactly, which grows as N³ (the core itself has no such limit).
MAX_ENV_NODES = 512


def check_nonneg(value: object, field_name: str) -> float:
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, float, np.integer, np.floating))
        or abs(value) > 1e308
        or not math.isfinite(value)
        or value < 0
    ):
        raise ValidationError(field_name, _describe(value), "a finite real number ≥ 0")
    return float(value)


def _padded(values: list, size: int, fill: float, dtype: type) -> np.ndarray:
    out = np.full(size, fill, dtype=dtype)
    out[: len(values)] = values
    return out


def info_pinning(info: dict[str, Any]) -> Pinning:
    """The pinning an environment's ``info`` reports (``info["nodes"]`` and ``info["gains"]`` without the
    -1 padding); ``Pinning.none()`` at reset and after a no-op."""
    nodes = np.asarray(info["nodes"])
    real = nodes >= 0
    return Pinning(tuple(int(i) for i in nodes[real]), tuple(float(w) for w in np.asarray(info["gains"])[real]))


def suggest_arguments(init):
    """Decorator of an environment's ``__init__``: an unknown keyword argument raises
    :class:`~pin_env.errors.UnknownArgumentError` naming it, with "did you mean" (the closest
    known names), instead of Python's bare TypeError."""
    params = list(inspect.signature(init).parameters.values())[1:]
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return init
    known = [
        p.name for p in params if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    ]

    @functools.wraps(init)
    def checked(self, *args, **kwargs):
        for name in kwargs:
            if name not in known:
                owner = init.__qualname__.split(".")[0]
                close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
                hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
                # Python's own wording is kept: clients match "unexpected keyword argument 'x'" (TorchRL does)
                raise UnknownArgumentError(
                    name,
                    f"an unexpected keyword argument {name!r} for {owner}",
                    f"one of its arguments ({', '.join(known)}){hint}",
                )
        return init(self, *args, **kwargs)

    return checked


def not_a_gymnasium_env(**kwargs: Any):
    """The Gymnasium entry point of ``pin_env/multi_pinning-v0``: it is a PettingZoo environment, so this
    raises a :class:`~pin_env.errors.PinEnvError` saying how to make it."""
    raise PinEnvError(
        "pin_env/multi_pinning-v0 is a PettingZoo environment (several controllers), not a "
        'Gymnasium one: use pettingzoo.make("parallel", "pin_env/multi_pinning-v0", ...) or '
        "pin_env.envs.multi_pinning.parallel_env(...); for one controller use "
        'gym.make("pin_env/Pinning-v0") (see docs/multi_agent.md)'
    )


# --- scenarios ----------------------------------------------------------------------------------
class ScenarioSource:
    """The scenarios of an environment: one fixed scenario or a generator spec.

    Parameters
    ----------
    scenario : str or dict
        A packaged scenario's name, a scenario file's path, a scenario dict (the file
        format) or a generator spec (a dict with a ``"family"`` key).
    period : number or dict, optional
        Overrides the scenario's period: a number, ``{"uniform": [lo, hi]}`` or
        ``{"log_uniform": [lo, hi]}``.
    gains : list of float, optional
        Overrides the scenario's gain grid.
    """

    def __init__(self, scenario: object, period: object = None, gains: object = None):
        self.spec: dict | None = None
        self.fixed_system: SwitchedSystem | None = None
        self.name: str | None = None
        if is_generator_spec(scenario):
            spec = copy.deepcopy(scenario)
            if period is not None:
                spec["period"] = validate_real_param(period, "period")
            if gains is not None:
                spec["gains"] = list(check_gains(gains, "gains"))
            self.spec = validate_spec(spec, "scenario")
            self.period = self.spec["period"]
            self.gains = tuple(self.spec["gains"])
            self.limits = spec_limits(self.spec)
            self.name = self.spec["name"]
        elif isinstance(scenario, (str, dict)):
            sc = load_scenario(scenario)
            system = sc.system
            self.fixed_system = system
            self.name = sc.name
            if period is not None:
                self.period = validate_real_param(period, "period")
            elif sc.period is not None:
                self.period = {"fixed": sc.period}
            else:
                raise ValidationError(
                    "period",
                    "none (the scenario gives no period)",
                    'a period: a number > 0, {"uniform": [lo, hi]} or {"log_uniform": [lo, hi]}',
                )
            self.gains = check_gains(gains, "gains") if gains is not None else tuple(sc.gains)
            adj_max = float(system.adjacency.max())
            self.limits = SpecLimits(
                max_nodes=system.num_nodes,
                num_topologies=system.num_topologies,
                state_dim=system.state_dim,
                weight_max=adj_max if adj_max > 0 else 1.0,
                period=real_param_range(self.period),
                r=(system.r, system.r),
                A_bound=float(np.abs(system.A).max()),
                coupling_bound=float(np.abs(system.coupling).max()),
            )
        else:
            raise ValidationError(
                "scenario",
                _describe(scenario),
                "a packaged scenario name, a scenario file path, a scenario dict, "
                "or a generator spec (a dict with a 'family' key)",
            )
        self.limits = dataclasses.replace(self.limits, period=real_param_range(self.period))

    @property
    def varies(self) -> bool:
        """Whether different draws can give different scenarios."""
        return self.spec is not None or "fixed" not in self.period

    @property
    def min_nodes(self) -> int:
        """The smallest N a draw can have."""
        return self.spec["num_nodes"][0] if self.spec is not None else self.limits.max_nodes

    def draw(self, rng: np.random.Generator) -> tuple[SwitchedSystem, float]:
        """One (system, period) pair; every random choice from ``rng``."""
        if self.spec is not None:
            sc = generate_scenario(self.spec, rng)
            return sc.system, float(sc.period)
        return self.fixed_system, draw_real_param(self.period, rng)


# --- observations -------------------------------------------------------------------------------
class ObservationLayout:
    """The observation: its parts, their order, their bounds.

    The flat observation is ``concat(globals, nodes.ravel(), adjacency.ravel())``:

    * ``globals`` (``num_globals``,): ``num_nodes_frac`` (N / max_nodes),
      ``log_period`` (ln T), ``r``, ``dwell[k]`` (p), ``A[i][j]`` (n², row-major),
      ``coupling[i][j]`` (Λ, n²), ``gains[g]`` (G), then any environment extras;
    * ``nodes`` (max_nodes, F), one row per node (rows ≥ N are zero padding):
      ``mask`` (1 for a real node), ``in_degree[k]`` (p; weighted, how much node i
      listens in topology k: the row sum of Adj_k), ``out_degree[k]`` (p; the column
      sum), ``avg_speed[g]`` (G; if ``spectral_features``: the average system's
      :math:`\\bar b_i` with node i pinned at gain g), then any extras;
    * ``adjacency`` (p, max_nodes, max_nodes): ``adjacency[k][i][j] > 0`` when node i
      listens to node j in topology k (zero padding beyond N).

    Every bound is finite and holds for every scenario the source can give (the
    ``avg_speed`` bound is Gershgorin's on the average system).

    The ``"dict"`` observation also carries the raw scenario with a **topology axis** of
    ``max_topologies`` ≥ p entries (default p), so that one observation space fits scenarios with
    any number of topologies up to it: ``adjacency`` (max_topologies, max_nodes, max_nodes),
    ``topology_mask`` (1 for the p real topologies, in switching order, then 0), ``dwell``
    (f_k, 0 on padding), ``A`` (n, n), ``coupling`` (Λ, n × n) and ``gains`` (G,).
    """

    def __init__(
        self,
        limits: SpecLimits,
        max_nodes: int,
        gains: tuple[float, ...],
        spectral_features: bool,
        extra_globals: tuple[str, ...] = (),
        extra_node_columns: tuple[str, ...] = (),
        max_topologies: int | None = None,
    ):
        M, p, n, G = max_nodes, limits.num_topologies, limits.state_dim, len(gains)
        self.max_nodes, self.num_topologies, self.state_dim = M, p, n
        self.max_topologies = p if max_topologies is None else max_topologies
        self._A_bound, self._coupling_bound = limits.A_bound, limits.coupling_bound
        self.gains = np.array(gains, dtype=float)
        self.spectral_features = spectral_features
        wmax = limits.weight_max
        degree_max = (M - 1) * wmax
        g_max = float(self.gains.max())
        # |Re λ| ≤ ||I⊗A − (r L_av + W)⊗Λ||_∞ ≤ n a + (2 r (M−1) w + g) n c
        speed_bound = n * limits.A_bound + (2 * limits.r[1] * degree_max + g_max) * n * limits.coupling_bound
        speed_bound = 1.01 * speed_bound + 1e-6
        glob: list[tuple[str, float, float]] = [("num_nodes_frac", 0.0, 1.0)]
        glob.append(("log_period", math.log(limits.period[0]), math.log(limits.period[1])))
        glob.append(("r", limits.r[0], limits.r[1]))
        glob += [(f"dwell[{k}]", 0.0, 1.0) for k in range(p)]
        glob += [(f"A[{i}][{j}]", -limits.A_bound, limits.A_bound) for i in range(n) for j in range(n)]
        glob += [
            (f"coupling[{i}][{j}]", -limits.coupling_bound, limits.coupling_bound) for i in range(n) for j in range(n)
        ]
        glob += [(f"gains[{g}]", 0.0, g_max) for g in range(G)]
        glob += [(name, 0.0, 1.0) for name in extra_globals]
        cols: list[tuple[str, float, float]] = [("mask", 0.0, 1.0)]
        cols += [(f"in_degree[{k}]", 0.0, degree_max) for k in range(p)]
        cols += [(f"out_degree[{k}]", 0.0, degree_max) for k in range(p)]
        if spectral_features:
            cols += [(f"avg_speed[{g}]", -speed_bound, speed_bound) for g in range(G)]
        cols += [(name, 0.0, 1.0) for name in extra_node_columns]
        self.global_names = [c[0] for c in glob]
        self.node_columns = [c[0] for c in cols]
        self.num_globals, self.num_node_features = len(glob), len(cols)
        self._glob_bounds = _widen(np.array([c[1:] for c in glob], dtype=float).T)
        self._col_bounds = _widen(np.array([c[1:] for c in cols], dtype=float).T)
        self._wmax = wmax
        limit = float(np.finfo(np.float32).max) / 2
        named = [("globals." + c[0], b) for c, b in zip(glob, self._glob_bounds.T)]
        named += [("nodes." + c[0], b) for c, b in zip(cols, self._col_bounds.T)] + [("adjacency", [0.0, wmax])]
        for name, bound in named:
            if not np.all(np.abs(bound) < limit):
                raise ValidationError(
                    f"observation entry {name}",
                    f"a bound of {max(map(abs, bound)):.3g}",
                    "values that fit a float32 observation (below 1.7e38): use smaller gains, "
                    "weights, r, A or coupling",
                )
        self.nodes_offset = self.num_globals
        self.adjacency_offset = self.num_globals + M * self.num_node_features
        self.size = self.adjacency_offset + p * M * M

    # bounds ---------------------------------------------------------------------------------
    def _part_spaces(self) -> dict[str, spaces.Box]:
        M, p = self.max_nodes, self.num_topologies
        f32 = np.float32
        return {
            "globals": spaces.Box(self._glob_bounds[0].astype(f32), self._glob_bounds[1].astype(f32), dtype=f32),
            "nodes": spaces.Box(
                np.tile(self._col_bounds[0], (M, 1)).astype(f32),
                np.tile(self._col_bounds[1], (M, 1)).astype(f32),
                dtype=f32,
            ),
            "adjacency": spaces.Box(0.0, self._wmax, (p, M, M), dtype=f32),
            "node_mask": spaces.Box(0.0, 1.0, (M,), dtype=f32),
        }

    def _dict_spaces(self) -> dict[str, spaces.Box]:
        """The dict observation's parts: :meth:`_part_spaces` with the topology axis padded, and the raw
        scenario (topology mask, dwell, A, Λ, gains)."""
        parts = self._part_spaces()
        M, P, n, G = self.max_nodes, self.max_topologies, self.state_dim, self.gains.size
        f32 = np.float32
        a, c = max(self._A_bound, 1e-3), max(self._coupling_bound, 1e-3)
        parts["adjacency"] = spaces.Box(0.0, self._wmax, (P, M, M), dtype=f32)
        parts["topology_mask"] = spaces.Box(0.0, 1.0, (P,), dtype=f32)
        parts["dwell"] = spaces.Box(0.0, 1.0, (P,), dtype=f32)
        parts["A"] = spaces.Box(-a, a, (n, n), dtype=f32)
        parts["coupling"] = spaces.Box(-c, c, (n, n), dtype=f32)
        parts["gains"] = spaces.Box(0.0, max(float(self.gains.max()), 1.0), (G,), dtype=f32)
        return parts

    def space(self, observation_format: str) -> spaces.Space:
        """The observation space: a float32 Box (``"flat"``) or a Dict of float32 Boxes (``"dict"``)."""
        parts = self._part_spaces()
        if observation_format == "dict":
            return spaces.Dict(self._dict_spaces())
        low = np.concatenate([parts[k].low.ravel() for k in ("globals", "nodes", "adjacency")])
        high = np.concatenate([parts[k].high.ravel() for k in ("globals", "nodes", "adjacency")])
        return spaces.Box(low, high, dtype=np.float32)

    def names(self) -> list[str]:
        """The name of every entry of the flat observation, e.g. ``"nodes[3].in_degree[1]"``."""
        M, p = self.max_nodes, self.num_topologies
        out = [f"globals.{g}" for g in self.global_names]
        out += [f"nodes[{i}].{c}" for i in range(M) for c in self.node_columns]
        out += [f"adjacency[{k}][{i}][{j}]" for k in range(p) for i in range(M) for j in range(M)]
        return out

    def node_column_indices(self, column: str) -> np.ndarray:
        """Flat indices of one node column, shape (max_nodes,)."""
        c = self.node_columns.index(column)
        return self.nodes_offset + np.arange(self.max_nodes) * self.num_node_features + c

    def global_index(self, name: str) -> int:
        """Flat index of one global entry."""
        return self.global_names.index(name)

    # values ---------------------------------------------------------------------------------
    def static_parts(self, system: SwitchedSystem, period: float) -> dict[str, np.ndarray]:
        """The parts that do not change during an episode (extras zero), as float32 arrays."""
        M, p, n = self.max_nodes, self.num_topologies, self.state_dim
        N = system.num_nodes
        G = self.gains.size
        glob = np.zeros(self.num_globals)
        glob[0] = N / M
        glob[1] = math.log(period)
        glob[2] = system.r
        glob[3 : 3 + p] = system.dwell
        glob[3 + p : 3 + p + n * n] = system.A.ravel()
        glob[3 + p + n * n : 3 + p + 2 * n * n] = system.coupling.ravel()
        glob[3 + p + 2 * n * n : 3 + p + 2 * n * n + G] = self.gains
        adj = system.adjacency
        nodes = np.zeros((M, self.num_node_features))
        nodes[:N, 0] = 1.0
        nodes[:N, 1 : 1 + p] = adj.sum(axis=2).T
        nodes[:N, 1 + p : 1 + 2 * p] = adj.sum(axis=1).T
        if self.spectral_features:
            nodes[:N, 1 + 2 * p : 1 + 2 * p + G] = average_speeds(system, self.gains)
        P = self.max_topologies
        adjacency = np.zeros((P, M, M))
        adjacency[:p, :N, :N] = adj
        mask = np.zeros(M)
        mask[:N] = 1.0
        topology_mask, dwell = np.zeros(P), np.zeros(P)
        topology_mask[:p] = 1.0
        dwell[:p] = system.dwell
        f32 = np.float32
        return {
            "globals": glob.astype(f32),
            "nodes": nodes.astype(f32),
            "adjacency": adjacency.astype(f32),
            "node_mask": mask.astype(f32),
            "topology_mask": topology_mask.astype(f32),
            "dwell": dwell.astype(f32),
            "A": system.A.astype(f32),
            "coupling": system.coupling.astype(f32),
            "gains": self.gains.astype(f32),
        }

    def flatten(self, parts: dict[str, np.ndarray]) -> np.ndarray:
        adjacency = parts["adjacency"][: self.num_topologies]
        return np.concatenate([parts["globals"], parts["nodes"].ravel(), adjacency.ravel()])


def _widen(bounds: np.ndarray) -> np.ndarray:
    """Give every constant entry (low == high) a margin of half its size (at least 0.5) on each side.

    Gymnasium's checker warns about a Box entry with equal bounds; an entry that is
    constant for this environment (a fixed period, r or A) still lies well inside.
    """
    low, high = bounds.copy()
    same = high - low <= 0
    pad = 0.5 * np.maximum(1.0, np.abs(low))
    low[same] -= pad[same]
    high[same] += pad[same]
    return np.stack([low, high])


@dataclass
class PreparedScenario:
    """A scenario with everything its episodes need, computed once (a pool entry).

    Attributes
    ----------
    system : SwitchedSystem
    period : float
    num_nodes : int
    parts : dict of ndarray
        The static observation parts (see :class:`ObservationLayout`).
    flat : ndarray
        The static flat observation.
    node_mask : ndarray of bool, shape (max_nodes,)
    unpinned_speed : float
        b with no pinned node.
    tables : dict
        What the environment's steps need (ranking table, memoised set speeds, oracle).
    """

    system: SwitchedSystem
    period: float
    num_nodes: int
    parts: dict[str, np.ndarray]
    flat: np.ndarray
    node_mask: np.ndarray
    unpinned_speed: float
    tables: dict[str, Any] = field(default_factory=dict)


# --- the base environment ------------------------------------------------------------------------
class PinningEnvBase(gym.Env):
    """Shared base of the pinning environments (see :class:`~pin_env.envs.pinning.PinningEnv`)."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 1}
    #: Open environments (in this process) with ``n_jobs != 1``; ``close()`` of the last one stops the workers.
    _parallel_envs = 0
    _holds_workers = False

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:  # every environment's own arguments get "did you mean"
            cls.__init__ = suggest_arguments(cls.__dict__["__init__"])

    #: Extra global entries and node columns of the subclass's observation (all in [0, 1]).
    _extra_globals: tuple[str, ...] = ()
    _extra_node_columns: tuple[str, ...] = ()

    def __init__(
        self,
        scenario: object = None,
        *,
        period: object = None,
        gains: object = None,
        max_nodes: int | None = None,
        pool_size: int = DEFAULT_POOL_SIZE,
        n_jobs: int | None = 1,
        observation_format: str = "flat",
        spectral_features: bool = True,
        reward: str = "speed",
        gain_cost: float = 0.0,
        oracle_in_info: bool = False,
        invalid_action: str = "noop",
        render_mode: str | None = None,
        max_topologies: int | None = None,
    ):
        self._source = ScenarioSource(DEFAULT_SCENARIO if scenario is None else scenario, period, gains)
        self.observation_format = check_choice(observation_format, "observation_format", OBSERVATION_FORMATS)
        self.spectral_features = check_bool(spectral_features, "spectral_features")
        self.reward_mode = check_choice(reward, "reward", REWARDS)
        self.gain_cost = check_nonneg(gain_cost, "gain_cost")
        if not math.isfinite(self.gain_cost * max(self._source.gains)):
            raise ValidationError(
                "gain_cost",
                _describe(gain_cost),
                f"a cost whose product with the largest gain ({max(self._source.gains)!r}) is finite",
            )
        self.oracle_in_info = check_bool(oracle_in_info, "oracle_in_info")
        self.invalid_action = check_choice(invalid_action, "invalid_action", INVALID_ACTIONS)
        self.pool_size = check_int(pool_size, "pool_size", 0, 2**31)  # a lazily filled pool: any size up to this
        self.n_jobs = check_n_jobs(n_jobs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValidationError(
                "render_mode", _describe(render_mode), f"None or one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        need = self._source.limits.max_nodes
        if need > MAX_ENV_NODES:
            raise ValidationError(
                "scenario.num_nodes",
                need,
                f"at most {MAX_ENV_NODES} nodes in an environment "
                "(dense observations and an exact oracle per scenario)",
            )
        self.max_nodes = need if max_nodes is None else check_int(max_nodes, "max_nodes", need)
        if self.max_nodes > MAX_ENV_NODES:
            raise ValidationError("max_nodes", self.max_nodes, f"an integer in [{need}, {MAX_ENV_NODES}]")
        p = self._source.limits.num_topologies
        max_topologies = p if max_topologies is None else check_int(max_topologies, "max_topologies", p)
        self._layout = ObservationLayout(
            self._source.limits,
            self.max_nodes,
            self._feature_gains(),
            self.spectral_features,
            self._extra_globals,
            self._extra_node_columns,
            max_topologies,
        )
        self.observation_space = self._layout.space(self.observation_format)
        self._pool: dict[int, PreparedScenario] = {}
        self._pool_key: int | None = None
        self._single: PreparedScenario | None = None
        self._entry: PreparedScenario | None = None
        self._done = True
        self._last: dict[str, Any] | None = None
        if self.n_jobs != 1:  # may use the worker processes: counted until close()
            PinningEnvBase._parallel_envs += 1
            self._holds_workers = True

    # --- hooks for subclasses ------------------------------------------------------------------
    def _feature_gains(self) -> tuple[float, ...]:
        """The gains in the observation's ``gains`` and ``avg_speed`` entries."""
        return tuple(self._source.gains)

    def _prepare_tables(self, entry: PreparedScenario) -> None:
        """Fill ``entry.tables`` with what the steps need."""

    def _begin_episode(self) -> None:
        """Reset the per-episode state (after ``self._entry`` is set)."""

    def _oracle(self) -> dict[str, Any]:
        """``{"nodes", "gains", "speed"}`` of the best action for the current scenario."""
        raise NotImplementedError

    # --- scenarios and the pool ------------------------------------------------------------------
    @property
    def layout(self) -> ObservationLayout:
        """The observation layout (names, offsets, bounds)."""
        return self._layout

    @property
    def system(self) -> SwitchedSystem | None:
        """The current episode's system (None before the first reset)."""
        return None if self._entry is None else self._entry.system

    @property
    def period(self) -> float | None:
        """The current episode's period T (None before the first reset)."""
        return None if self._entry is None else self._entry.period

    # --- scenarios from outside: observations and masks for agents and evaluation -------------
    def check_fits(self, system: SwitchedSystem, period: float) -> float:
        """Check that an episode of this environment could hold ``(system, period)``; returns T.

        The system must have at most ``max_nodes`` nodes and the layout's number of
        topologies p and state dimension n. A period or weights outside the
        observation space's bounds still give an observation (outside the Box).
        """
        lay = self._layout
        if not isinstance(system, SwitchedSystem):
            raise ValidationError("system", _describe(system), "a SwitchedSystem")
        if system.num_nodes > self.max_nodes:
            raise ValidationError(
                "system.num_nodes",
                system.num_nodes,
                f"at most max_nodes = {self.max_nodes} (this environment's observation size)",
            )
        if system.num_topologies != lay.num_topologies:
            raise ValidationError(
                "system.num_topologies",
                system.num_topologies,
                f"p = {lay.num_topologies}, as in this environment's observation",
            )
        if system.state_dim != lay.state_dim:
            raise ValidationError(
                "system.state_dim", system.state_dim, f"n = {lay.state_dim}, as in this environment's observation"
            )
        return check_period(period)

    def observe(self, system: SwitchedSystem, period: float) -> np.ndarray | dict[str, np.ndarray]:
        """The observation an episode of this environment on ``(system, period)`` starts with.

        Built by the environment's own :class:`ObservationLayout`, exactly as ``reset``
        builds it (with this environment's gain grid), without the tables a step needs and
        without touching the current episode. For agents that act on scenarios given from
        outside (``pin_env.agents.policy.PolicyAgent``).
        """
        T = self.check_fits(system, period)
        with one_blas_thread():
            parts = self._layout.static_parts(system, T)
        if self.observation_format == "flat":
            return self._layout.flatten(parts)
        return parts

    def action_mask_for(self, num_nodes: int) -> np.ndarray | None:
        """The valid actions (bool) at the start of an episode on a scenario with ``num_nodes``
        real nodes, as ``action_masks()`` would give them; None for an environment without masks."""
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node_mask = np.zeros(self.max_nodes, dtype=bool)
        node_mask[:N] = True
        return self._mask_for_nodes(node_mask)

    def _mask_for_nodes(self, node_mask: np.ndarray) -> np.ndarray | None:
        """The action mask at the start of an episode, from the mask of real nodes."""
        return None

    def _prepare(self, system: SwitchedSystem, period: float) -> PreparedScenario:
        with one_blas_thread():
            return self._prepare_unlimited(system, period)

    def _prepare_unlimited(self, system: SwitchedSystem, period: float) -> PreparedScenario:
        N = system.num_nodes
        if N > self.max_nodes:  # only possible for a bug in the limits
            raise PinEnvError(f"a scenario with N = {N} nodes does not fit max_nodes = {self.max_nodes}")
        parts = self._layout.static_parts(system, period)
        mask = np.zeros(self.max_nodes, dtype=bool)
        mask[:N] = True
        unpinned = float(sync_speeds(system, np.zeros((1, N)), period)[0])
        entry = PreparedScenario(
            system=system,
            period=period,
            num_nodes=N,
            parts=parts,
            flat=self._layout.flatten(parts),
            node_mask=mask,
            unpinned_speed=unpinned,
        )
        self._prepare_tables(entry)
        return entry

    def _next_entry(self, seeded: bool) -> PreparedScenario:
        source = self._source
        if not source.varies:
            if self._single is None:
                self._single = self._prepare(*source.draw(self.np_random))
            return self._single
        if self.pool_size == 0:
            return self._prepare(*source.draw(self.np_random))
        if seeded or self._pool_key is None:
            key = int(self.np_random.integers(2**63))
            if key != self._pool_key:  # the same seed again keeps its pool
                self._pool_key = key
                self._pool = {}
        slot = int(self.np_random.integers(self.pool_size))
        entry = self._pool.get(slot)
        if entry is None:
            entry = self._prepare(*source.draw(np.random.default_rng([self._pool_key, slot])))
            self._pool[slot] = entry
        return entry

    # --- the Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise ValidationError("options", _describe(options), "None or {} (reset takes no options)")
        self._entry = self._next_entry(seeded=seed is not None)
        self._done = False
        self._last = None
        self._begin_episode()
        return self._observation(), self._info([], [], self._entry.unpinned_speed, True, **self._reset_info_extra())

    # --- info: fixed keys, numpy values ------------------------------------------------------
    #: Entries of ``info["nodes"]`` and ``info["gains"]`` (pinned nodes padded with -1, gains with 0).
    _info_slots = 1

    def _reset_info_extra(self) -> dict[str, Any]:
        """Entries a subclass adds to the reset info (the same keys its steps add)."""
        return {}

    def _info(self, nodes: list[int], gains: list[float], speed: float, valid: bool, **extra: Any) -> dict[str, Any]:
        """The info of a reset or a step: the same keys every time, numpy scalars and fixed-shape arrays
        (documented in docs/environments.md, "Info")."""
        e = self._entry
        info: dict[str, Any] = {
            "num_nodes": np.int64(e.num_nodes),
            "period": np.float64(e.period),
            "nodes": _padded(nodes, self._info_slots, -1, np.int64),
            "gains": _padded(gains, self._info_slots, 0.0, np.float64),
            "speed": np.float64(speed),
            "synchronizes": np.bool_(speed < 0),
            "valid": np.bool_(valid),
            "node_mask": e.node_mask.copy(),
        }
        info.update(extra)
        mask = self._action_mask()
        if mask is not None:
            info["action_mask"] = self._sampler_mask(mask)
        if self.oracle_in_info:
            self._add_oracle(info)
        return info

    def _sampler_mask(self, mask: np.ndarray) -> np.ndarray | tuple[np.ndarray, ...]:
        """``info["action_mask"]`` from the flat bool mask: what ``action_space.sample(mask=...)`` takes
        (int8, Gymnasium's dtype; a subclass with a MultiDiscrete space returns a tuple)."""
        return mask.astype(np.int8)

    def _check_running(self) -> None:
        if self._entry is None:
            raise PinEnvError("step() called before reset()")
        if self._done:
            raise PinEnvError("step() called after the episode ended (terminated=True); call reset() first")

    def _observation(self) -> np.ndarray | dict[str, np.ndarray]:
        if self.observation_format == "flat":
            return self._entry.flat.copy()
        return {k: v.copy() for k, v in self._entry.parts.items()}

    def _reward(self, speed: float, gain: float) -> float:
        value = -speed
        if self.reward_mode == "regret":
            value = self._oracle()["speed"] - speed
        value = float(value - self.gain_cost * gain)
        if not math.isfinite(value):
            raise PinEnvError(
                f"the reward overflows: gain_cost * w = {self.gain_cost!r} * {gain!r}; use a smaller gain_cost"
            )
        return value

    def _add_oracle(self, info: dict) -> None:
        oracle = self._oracle()
        info["oracle_nodes"] = _padded(oracle["nodes"], self._info_slots, -1, np.int64)
        info["oracle_gains"] = _padded(oracle["gains"], self._info_slots, 0.0, np.float64)
        info["oracle_speed"] = np.float64(oracle["speed"])

    def _action_mask(self) -> np.ndarray | None:
        return None

    def close(self) -> None:
        self._pool = {}
        self._single = None
        if self._holds_workers:  # the last open env with n_jobs != 1 stops the worker processes
            self._holds_workers = False
            PinningEnvBase._parallel_envs = max(0, PinningEnvBase._parallel_envs - 1)  # copies never counted
            if PinningEnvBase._parallel_envs == 0:
                shutdown_workers()

    # --- rendering -----------------------------------------------------------------------------------
    def _pinned(self) -> tuple[list[int], list[float]]:
        """(nodes, gains) pinned now (after the last step)."""
        if self._last is None:
            return [], []
        return list(self._last["nodes"]), list(self._last["gains"])

    def _render_lines(self) -> list[str]:
        """Extra text lines for the ansi rendering."""
        return []

    def render(self):
        """``"ansi"``: a text table; ``"rgb_array"``: the p topologies, pinned nodes in red."""
        if self.render_mode is None:
            return None
        if self._entry is None:
            raise PinEnvError("render() called before reset()")
        if self.render_mode == "ansi":
            return self._render_ansi()
        return self._render_rgb()

    def _render_ansi(self) -> str:
        e = self._entry
        s = e.system
        nodes, gains = self._pinned()
        head = (
            f"{type(self).__name__}: {self._source.name or 'scenario'}  N={e.num_nodes} p={s.num_topologies} "
            f"n={s.state_dim} T={e.period:.4g} r={s.r:.4g}  b(unpinned)={e.unpinned_speed:+.5f}"
        )
        adj = s.adjacency
        rows = [head, "node  in-degree per topology   out-degree per topology   pinned"]
        for i in range(e.num_nodes):
            ins = " ".join(f"{x:4.3g}" for x in adj[:, i, :].sum(axis=1))
            outs = " ".join(f"{x:4.3g}" for x in adj[:, :, i].sum(axis=1))
            pin = ", ".join(f"w={g:.4g}" for n_, g in zip(nodes, gains, strict=True) if n_ == i)
            rows.append(f"{i:4d}  {ins:<24s}  {outs:<24s}  {pin}")
        rows += self._render_lines()
        if self._last is not None:
            rows.append(f"b = {self._last['speed']:+.6f}  synchronizes: {self._last['synchronizes']}")
        return "\n".join(rows) + "\n"

    def _render_rgb(self) -> np.ndarray:
        import networkx as nx
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        e = self._entry
        s = e.system
        p, N = s.num_topologies, e.num_nodes
        nodes, _ = self._pinned()
        fig = Figure(figsize=(2.6 * p, 3.1), dpi=80)
        FigureCanvasAgg(fig)
        pos = nx.circular_layout(range(N))
        colors = ["tab:red" if i in nodes else "tab:blue" for i in range(N)]
        for k in range(p):
            ax = fig.add_subplot(1, p, k + 1)
            adj = s.adjacency[k]
            g = nx.DiGraph()
            g.add_nodes_from(range(N))
            g.add_edges_from((j, i) for i, j in zip(*np.nonzero(adj), strict=True))  # information flows j -> i
            nx.draw_networkx(
                g,
                pos=pos,
                ax=ax,
                node_color=colors,
                node_size=180,
                font_size=7,
                font_color="white",
                arrowsize=8,
                width=0.8,
            )
            ax.set_title(f"topology {k} (f={s.dwell[k]:.2f})", fontsize=8)
            ax.set_axis_off()
        if self._last is not None:
            title = f"T = {e.period:.3g}   pinned {nodes}   b = {self._last['speed']:+.4f}"
        else:
            title = f"T = {e.period:.3g}   nothing pinned   b = {e.unpinned_speed:+.4f}"
        fig.suptitle(title, fontsize=9)
        fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.8, wspace=0.1)
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
        return image
