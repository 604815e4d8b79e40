"""What the pinning environments share beyond their parts: arguments, info, and the Gymnasium base.

An environment is composed of small parts that do no linear algebra, each in its own module:

* a :class:`~pin_env.envs.pool.ScenarioSource` and a :class:`~pin_env.envs.pool.ScenarioPool`
  (:mod:`pin_env.envs.pool`): where the scenarios come from and which one an episode gets;
* an :class:`~pin_env.envs.layout.ObservationLayout` (:mod:`pin_env.envs.layout`): the documented
  observation vector (or dict) and its finite bounds;
* an action codec (:mod:`pin_env.envs.actions`): space, decode, encode and mask;
* the rendering (:mod:`pin_env.envs.render`).

This module holds the arguments every environment takes (:class:`EnvOptions`, :func:`build_parts`,
:func:`suggest_arguments`), the info conventions (:func:`info_pinning`) and
:class:`PinningEnvBase`, the Gymnasium base of ``Pinning-v0``, ``PinningBudget-v0`` and
``PinningContinuous-v0`` (rewards, info, masks, rendering); the subclasses define their action codec,
what a scenario's step needs (``_prepare_tables``) and ``step``. Every speed comes from the core:
:func:`~pin_env.core.ranking.rank_pinnings`, :func:`~pin_env.core.speed.sync_speeds`,
:func:`~pin_env.core.ranking.best_pinning_set` or :func:`~pin_env.core.average.average_speeds`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from pin_env.checks import check_bool, check_choice, check_int, check_n_jobs, check_nonneg, check_period, short_repr
from pin_env.core.parallel import one_blas_thread
from pin_env.core.parallel import shutdown as shutdown_workers
from pin_env.core.speed import sync_speeds
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.envs.layout import NO_EXTRAS, Extras, ObservationLayout
from pin_env.envs.pool import DEFAULT_POOL_SIZE, DEFAULT_SCENARIO, PreparedScenario, ScenarioPool, ScenarioSource
from pin_env.envs.render import RENDER_MODES, Pins, render_frame
from pin_env.errors import PinEnvError, UnknownArgumentError, ValidationError

__all__ = [
    "MAX_ENV_NODES",
    "EnvOptions",
    "EpisodeViews",
    "WorkerAccount",
    "PinningEnvBase",
    "build_parts",
    "info_pinning",
    "not_a_gymnasium_env",
    "prepare_scenario",
    "suggest_arguments",
]

REWARDS = ("speed", "regret")
OBSERVATION_FORMATS = ("flat", "dict")
INVALID_ACTIONS = ("noop", "raise")
#: Largest N (and max_nodes) an environment accepts: observations hold p·N² adjacency entries and every
#: scenario is ranked exactly, which grows as N³ (the core itself has no such limit).
MAX_ENV_NODES = 512


@dataclass(frozen=True)
class EnvOptions:
    """The arguments every pinning environment takes, validated (the Arguments table of ``Pinning-v0``).

    Parameters
    ----------
    period : number or dict, optional
        Override T: a number, ``{"uniform": [lo, hi]}`` or ``{"log_uniform": [lo, hi]}``.
    gains : list of float, optional
        Override the gain grid.
    max_nodes : int, optional
        Pad to this many nodes (default: the largest N of the scenario).
    pool_size : int
        Distinct generated scenarios cycled through; 0: a fresh one every reset.
    n_jobs : int or None
        Processes per scenario ranking: 1 serial, None automatic, k, -1 all cores.
    observation_format : {"flat", "dict"}
        The observation's form.
    spectral_features : bool
        Include the average system's speed per node and gain.
    reward : {"speed", "regret"}
        −b, or b* − b.
    gain_cost : float
        Subtract gain_cost · w.
    oracle_in_info : bool
        Add the oracle's best pinning and b* to ``info``.
    invalid_action : {"noop", "raise"}
        What a padded node does.
    render_mode : {None, "ansi", "rgb_array"}
        Gymnasium's render mode.
    max_topologies : int, optional
        Pad the ``"dict"`` observation's topology axis to this many (default p).
    """

    period: object = None
    gains: object = None
    max_nodes: int | None = None
    pool_size: int = DEFAULT_POOL_SIZE
    n_jobs: int | None = 1
    observation_format: str = "flat"
    spectral_features: bool = True
    reward: str = "speed"
    gain_cost: float = 0.0
    oracle_in_info: bool = False
    invalid_action: str = "noop"
    render_mode: str | None = None
    max_topologies: int | None = None

    def __post_init__(self) -> None:
        checked = {
            "observation_format": check_choice(self.observation_format, "observation_format", OBSERVATION_FORMATS),
            "spectral_features": check_bool(self.spectral_features, "spectral_features"),
            "reward": check_choice(self.reward, "reward", REWARDS),
            "gain_cost": check_nonneg(self.gain_cost, "gain_cost"),
            "oracle_in_info": check_bool(self.oracle_in_info, "oracle_in_info"),
            "invalid_action": check_choice(self.invalid_action, "invalid_action", INVALID_ACTIONS),
            "pool_size": check_int(self.pool_size, "pool_size", 0, 2**31),  # a lazily filled pool: any size
            "n_jobs": check_n_jobs(self.n_jobs),
        }
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValidationError("render_mode", short_repr(self.render_mode), f"None or one of {list(RENDER_MODES)}")
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Return the argument names, in order.

        Returns
        -------
        tuple of str
            The field names.
        """
        return tuple(f.name for f in dataclasses.fields(cls))

    def apply(self, env: object) -> None:
        """Set the validated options as the environment's public attributes.

        Parameters
        ----------
        env : object
            The environment: it gets ``observation_format``, ``spectral_features``, ``reward_mode``,
            ``gain_cost``, ``oracle_in_info``, ``invalid_action``, ``pool_size``, ``n_jobs`` and ``render_mode``.
        """
        env.observation_format = self.observation_format
        env.spectral_features = self.spectral_features
        env.reward_mode = self.reward
        env.gain_cost = self.gain_cost
        env.oracle_in_info = self.oracle_in_info
        env.invalid_action = self.invalid_action
        env.pool_size = self.pool_size
        env.n_jobs = self.n_jobs
        env.render_mode = self.render_mode


def build_parts(
    scenario: object,
    options: EnvOptions,
    extras: Extras = NO_EXTRAS,
    feature_gains: Callable[[ScenarioSource], tuple[float, ...]] | None = None,
) -> tuple[ScenarioSource, ObservationLayout]:
    """Return the scenario source and the observation layout of an environment.

    Parameters
    ----------
    scenario : str or dict or None
        The ``scenario`` argument (None: :data:`~pin_env.envs.pool.DEFAULT_SCENARIO`).
    options : EnvOptions
        The validated shared arguments.
    extras : Extras
        The environment's own observation entries.
    feature_gains : callable, optional
        ``feature_gains(source)``: the gains of the observation (default the source's grid).

    Returns
    -------
    tuple
        ``(source, layout)``; ``layout.max_nodes`` is the checked ``max_nodes``.
    """
    source = ScenarioSource(DEFAULT_SCENARIO if scenario is None else scenario, options.period, options.gains)
    if not math.isfinite(options.gain_cost * max(source.gains)):
        raise ValidationError(
            "gain_cost",
            short_repr(options.gain_cost),
            f"a cost whose product with the largest gain ({max(source.gains)!r}) is finite",
        )
    need = source.limits.max_nodes
    if need > MAX_ENV_NODES:
        raise ValidationError(
            "scenario.num_nodes",
            need,
            f"at most {MAX_ENV_NODES} nodes in an environment (dense observations and an exact oracle per scenario)",
        )
    max_nodes = need if options.max_nodes is None else check_int(options.max_nodes, "max_nodes", need)
    if max_nodes > MAX_ENV_NODES:
        raise ValidationError("max_nodes", max_nodes, f"an integer in [{need}, {MAX_ENV_NODES}]")
    p = source.limits.num_topologies
    max_topologies = p if options.max_topologies is None else check_int(options.max_topologies, "max_topologies", p)
    gains = tuple(source.gains) if feature_gains is None else feature_gains(source)
    layout = ObservationLayout(source.limits, max_nodes, gains, options.spectral_features, extras, max_topologies)
    return source, layout


def prepare_scenario(system: SwitchedSystem, period: float, layout: ObservationLayout) -> PreparedScenario:
    """Return a drawn scenario's observation, node mask and unpinned b (without the environment's tables).

    Parameters
    ----------
    system : SwitchedSystem
        The scenario's system.
    period : float
        T.
    layout : ObservationLayout
        The environment's layout.

    Returns
    -------
    PreparedScenario
        The pool entry, ``tables`` empty.
    """
    N = system.num_nodes
    if N > layout.max_nodes:  # only possible for a bug in the limits
        raise PinEnvError(f"a scenario with N = {N} nodes does not fit max_nodes = {layout.max_nodes}")
    with one_blas_thread():
        parts = layout.static_parts(system, period)
        unpinned = float(sync_speeds(system, np.zeros((1, N)), period)[0])
    mask = np.zeros(layout.max_nodes, dtype=bool)
    mask[:N] = True
    return PreparedScenario(system, period, N, parts, layout.flatten(parts), mask, unpinned)


def single_real_pin(pinning: object, num_nodes: int) -> tuple[int, float]:
    """Return the node and gain of a one-node pinning of a real node (the argument of ``action_of``).

    Parameters
    ----------
    pinning : Pinning
        A pinning of exactly one node.
    num_nodes : int
        N; the node must be < N.

    Returns
    -------
    tuple
        ``(node, gain)``.
    """
    if not isinstance(pinning, Pinning) or len(pinning.nodes) != 1:
        raise ValidationError("pinning", short_repr(pinning), "a Pinning of exactly one node")
    node = pinning.nodes[0]
    if node >= num_nodes:
        raise ValidationError("pinning.nodes", node, f"a real node, an index in [0, {num_nodes - 1}]")
    return node, pinning.gains[0]


def padded(values: list, size: int, fill: float, dtype: type) -> np.ndarray:
    """``values`` padded with ``fill`` to ``size`` entries (the fixed-shape info arrays).

    Parameters
    ----------
    values : list
        The entries.
    size : int
        The length.
    fill : float
        The padding.
    dtype : type
        The array's dtype.

    Returns
    -------
    ndarray
        Shape (size,).
    """
    out = np.full(size, fill, dtype=dtype)
    out[: len(values)] = values
    return out


def info_pinning(info: dict[str, Any]) -> Pinning:
    """Return the pinning an environment's ``info`` reports.

    Parameters
    ----------
    info : dict
        The info of a Gymnasium pinning environment.

    Returns
    -------
    Pinning
        ``info["nodes"]`` and ``info["gains"]`` without the -1 padding; ``Pinning.none()`` at reset and
        after a no-op.
    """
    nodes = np.asarray(info["nodes"])
    real = nodes >= 0
    return Pinning(tuple(int(i) for i in nodes[real]), tuple(float(w) for w in np.asarray(info["gains"])[real]))


def suggest_arguments(init: Callable | None = None, *, exclude: tuple[str, ...] = ()):
    """Decorate an environment's ``__init__``: an unknown keyword argument says "did you mean".

    An unknown name raises :class:`~pin_env.errors.UnknownArgumentError` naming it, with the closest
    known names, instead of Python's bare TypeError. An ``__init__`` with ``**options`` accepts the
    :class:`EnvOptions` names there, less ``exclude``.

    Parameters
    ----------
    init : callable, optional
        The ``__init__`` (``@suggest_arguments`` or ``@suggest_arguments(exclude=...)``).
    exclude : tuple of str
        :class:`EnvOptions` names this environment does not take.

    Returns
    -------
    callable
        The checked ``__init__`` (or a decorator).
    """
    if init is None:
        return functools.partial(suggest_arguments, exclude=exclude)
    params = list(inspect.signature(init).parameters.values())[1:]
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    known = [p.name for p in params if p.kind in kinds]
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        known += [name for name in EnvOptions.names() if name not in exclude]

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
    """Refuse ``gym.make("pin_env/multi_pinning-v0")``: it is a PettingZoo environment.

    Parameters
    ----------
    **kwargs
        Ignored.

    Raises
    ------
    PinEnvError
        Always, saying how to make it.
    """
    raise PinEnvError(
        "pin_env/multi_pinning-v0 is a PettingZoo environment (several controllers), not a "
        'Gymnasium one: use pettingzoo.make("parallel", "pin_env/multi_pinning-v0", ...) or '
        "pin_env.envs.multi_pinning.parallel_env(...); for one controller use "
        'gym.make("pin_env/Pinning-v0") (see docs/multi_agent.md)'
    )


# --- the base environment ------------------------------------------------------------------------
class EpisodeViews:
    """Read-only views of the current episode's scenario (``self._entry``), shared by every environment."""

    _entry: PreparedScenario | None = None

    @property
    def entry(self) -> PreparedScenario | None:
        """The current episode's prepared scenario (None before the first reset)."""
        return self._entry

    @property
    def system(self) -> SwitchedSystem | None:
        """The current episode's system (None before the first reset)."""
        return None if self._entry is None else self._entry.system

    @property
    def period(self) -> float | None:
        """The current episode's period T (None before the first reset)."""
        return None if self._entry is None else self._entry.period


class WorkerAccount:
    """Count this process's open environments with ``n_jobs != 1``: closing the last one stops the core's workers."""

    _open_parallel = 0  # one count for every environment class
    _holds_workers = False

    def _hold_workers(self, n_jobs: int | None) -> None:
        if n_jobs != 1:  # may use the worker processes: counted until close()
            WorkerAccount._open_parallel += 1
            self._holds_workers = True

    def _release_workers(self) -> None:
        if self._holds_workers:  # the last open env with n_jobs != 1 stops the worker processes
            self._holds_workers = False
            WorkerAccount._open_parallel = max(0, WorkerAccount._open_parallel - 1)  # copies never counted
            if WorkerAccount._open_parallel == 0:
                shutdown_workers()


def full_signature(init: Any, excluded: tuple[str, ...] = ()) -> inspect.Signature:
    """Return ``init``'s signature with ``**options`` spelled out as the :class:`EnvOptions` arguments.

    ``help(PinningEnv)``, ``inspect.signature`` and editors then list every argument and its default, while
    the arguments themselves are declared once (:class:`EnvOptions`).

    Parameters
    ----------
    init : callable
        An environment's ``__init__(self, scenario=None, *, ..., **options)``.
    excluded : tuple of str
        :class:`EnvOptions` names the environment does not take.

    Returns
    -------
    inspect.Signature
    """
    sig = inspect.signature(init)
    own = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    names = {p.name for p in own} | set(excluded)
    shared = [
        p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
        for p in inspect.signature(EnvOptions).parameters.values()
        if p.name not in names
    ]
    return sig.replace(parameters=own + shared)


class PinningEnvBase(EpisodeViews, WorkerAccount, gym.Env):
    """Shared base of the Gymnasium pinning environments (see :class:`~pin_env.envs.pinning.PinningEnv`).

    Parameters
    ----------
    scenario : str or dict, optional
        A packaged name, a file path, a scenario dict, or a generator spec.
    **options
        The arguments of :class:`EnvOptions`.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1}
    #: The subclass's own observation entries.
    _extras = NO_EXTRAS

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        if "__init__" in cls.__dict__:  # every environment's own arguments get "did you mean"
            init = suggest_arguments(cls.__dict__["__init__"], exclude=cls._excluded_options)
            init.__signature__ = full_signature(init, cls._excluded_options)
            cls.__init__ = init

    #: :class:`EnvOptions` names the subclass does not take.
    _excluded_options: tuple[str, ...] = ()

    def __init__(self, scenario: object = None, **options: Any):
        opts = EnvOptions(**options)
        opts.apply(self)
        self._source, self._layout = build_parts(scenario, opts, self._extras, self._feature_gains)
        self.max_nodes = self._layout.max_nodes
        self.observation_space = self._layout.space(self.observation_format)
        self._pool = ScenarioPool(self._source, self.pool_size, self._prepare)
        self._entry: PreparedScenario | None = None
        self._done = True
        self._last: Pins | None = None
        self._hold_workers(self.n_jobs)

    # --- hooks for subclasses ------------------------------------------------------------------
    def _feature_gains(self, source: ScenarioSource) -> tuple[float, ...]:
        """Return the gains in the observation's ``gains`` and ``avg_speed`` entries."""
        return tuple(source.gains)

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
    def pool(self) -> ScenarioPool:
        """The scenario pool (``len(pool)``: the generated scenarios prepared so far)."""
        return self._pool

    # --- scenarios from outside: observations and masks for agents and evaluation -------------
    def check_fits(self, system: SwitchedSystem, period: float) -> float:
        """Check that an episode of this environment could hold ``(system, period)``.

        The system must have at most ``max_nodes`` nodes and the layout's number of
        topologies p and state dimension n. A period or weights outside the
        observation space's bounds still give an observation (outside the Box).

        Parameters
        ----------
        system : SwitchedSystem
            The system.
        period : float
            T.

        Returns
        -------
        float
            The checked T.
        """
        lay = self._layout
        if not isinstance(system, SwitchedSystem):
            raise ValidationError("system", short_repr(system), "a SwitchedSystem")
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
        """Return the observation an episode of this environment on ``(system, period)`` starts with.

        Built by the environment's own :class:`~pin_env.envs.layout.ObservationLayout`, exactly as
        ``reset`` builds it (with this environment's gain grid), without the tables a step needs and
        without touching the current episode. For agents that act on scenarios given from outside
        (``pin_env.agents.policy.PolicyAgent``).

        Parameters
        ----------
        system : SwitchedSystem
            The system (see :meth:`check_fits`).
        period : float
            T.

        Returns
        -------
        ndarray or dict of ndarray
            The observation, flat or dict as ``observation_format``.
        """
        T = self.check_fits(system, period)
        with one_blas_thread():
            parts = self._layout.static_parts(system, T)
        if self.observation_format == "flat":
            return self._layout.flatten(parts)
        return parts

    def action_mask_for(self, num_nodes: int) -> np.ndarray | None:
        """Return the valid actions at the start of an episode on a scenario with ``num_nodes`` real nodes.

        Parameters
        ----------
        num_nodes : int
            N.

        Returns
        -------
        ndarray of bool or None
            As ``action_masks()`` would give them; None for an environment without masks.
        """
        N = check_int(num_nodes, "num_nodes", 1, self.max_nodes)
        node_mask = np.zeros(self.max_nodes, dtype=bool)
        node_mask[:N] = True
        return self._mask_for_nodes(node_mask)

    def _mask_for_nodes(self, node_mask: np.ndarray) -> np.ndarray | None:
        """Return the action mask at the start of an episode, from the mask of real nodes."""
        return None

    def _prepare(self, system: SwitchedSystem, period: float) -> PreparedScenario:
        entry = prepare_scenario(system, period, self._layout)
        with one_blas_thread():
            self._prepare_tables(entry)
        return entry

    # --- the Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the next scenario (see the class docs); Gymnasium's ``reset``."""
        super().reset(seed=seed)
        if options:
            raise ValidationError("options", short_repr(options), "None or {} (reset takes no options)")
        self._entry = self._pool.next(self.np_random, seeded=seed is not None)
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
        """Build the info of a reset or a step: the same keys every time, numpy scalars and fixed-shape arrays.

        Documented in docs/environments.md, "Info".
        """
        e = self._entry
        info: dict[str, Any] = {
            "num_nodes": np.int64(e.num_nodes),
            "period": np.float64(e.period),
            "nodes": padded(nodes, self._info_slots, -1, np.int64),
            "gains": padded(gains, self._info_slots, 0.0, np.float64),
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
        """``info["action_mask"]`` from the flat bool mask: what ``action_space.sample(mask=...)`` takes."""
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
        info["oracle_nodes"] = padded(oracle["nodes"], self._info_slots, -1, np.int64)
        info["oracle_gains"] = padded(oracle["gains"], self._info_slots, 0.0, np.float64)
        info["oracle_speed"] = np.float64(oracle["speed"])

    def _action_mask(self) -> np.ndarray | None:
        return None

    def close(self) -> None:
        """Drop the pool and, with the last open ``n_jobs != 1`` environment, stop the worker processes."""
        self._pool.clear()
        self._release_workers()

    # --- rendering -----------------------------------------------------------------------------------
    def _render_lines(self) -> list[str]:
        """Extra text lines for the ansi rendering."""
        return []

    def render(self):
        """Render the episode: ``"ansi"`` a text table; ``"rgb_array"`` the p topologies, pinned nodes in red."""
        title = f"{type(self).__name__}: {self._source.name or 'scenario'}"
        return render_frame(self.render_mode, title, self._entry, self._last, self._render_lines)
