"""Trained SB3 policies as agents, and any agent as an actor inside a pinning environment.

Two adapters connect the agent interface ``select(system, period, gains) -> Pinning`` with
the Gymnasium environments of :mod:`pin_env.envs`:

* :class:`PolicyAgent`: a saved Stable-Baselines3 model (PPO, A2C, DQN, sb3-contrib's
  MaskablePPO) that chooses for a scenario given from outside. The observation comes from
  the environment's own code (:meth:`~pin_env.envs.common.PinningEnvBase.observe`), the
  action mask (MaskablePPO) from
  :meth:`~pin_env.envs.common.PinningEnvBase.action_mask_for`, and the action is read back
  as a pinning by the environment's ``pinning_of``. The environment is never stepped.
* :func:`agent_action`: the action with which any agent carries out its choice for the
  current scenario of an environment (the environment's ``action_of``).

SB3, sb3-contrib and torch are imported only when a model is loaded.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from typing_extensions import override

from pin_env.checks import check_gains, short_repr
from pin_env.core.parallel import one_blas_thread
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.envs.budget import PinningBudgetEnv
from pin_env.envs.common import PinningEnvBase
from pin_env.envs.continuous import PinningContinuousEnv
from pin_env.envs.pinning import PinningEnv
from pin_env.errors import PinEnvError, ValidationError
from pin_env.models import resolve_model

from .base import Agent, NodeScoreAgent
from .loading import ALGOS, algorithm_class, load_model, load_vecnormalize

__all__ = ["PolicyAgent", "agent_action", "env_gains"]

#: The environment of a model without a ``run.json``.
DEFAULT_ENV_ID = "pin_env/Pinning-v0"


def _base_env(env: Any) -> PinningEnvBase:
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, PinningEnvBase):
        raise ValidationError("env", type(env).__name__, "a pin_env environment (e.g. gym.make('pin_env/Pinning-v0'))")
    return base


def env_gains(env: Any) -> tuple[float, ...]:
    """Return the gain grid an agent is offered inside ``env``.

    The grid of ``Pinning-v0``; the budget env's one gain w; the continuous env's levels (``gain_levels``)
    or else its oracle's grid of
    ``oracle_grid`` log-spaced gains in ``gain_range`` (so the oracle agent meets the env's b*).

    Parameters
    ----------
    env : gymnasium.Env
        A pin_env environment (wrapped or not).

    Returns
    -------
    tuple of float
    """
    base = _base_env(env)
    if isinstance(base, PinningEnv):
        return tuple(base.gains)
    if isinstance(base, PinningBudgetEnv):
        return (float(base.gain),)
    if isinstance(base, PinningContinuousEnv):
        n = base.gain_levels if base.gain_levels is not None else base.oracle_grid
        return tuple(float(w) for w in np.geomspace(*base.gain_range, n))
    raise ValidationError("env", type(base).__name__, "PinningEnv, PinningBudgetEnv or PinningContinuousEnv")


def agent_action(env: Any, agent: Agent) -> np.ndarray:
    """Return the action of ``env`` that carries out ``agent``'s choice for the env's current scenario.

    The agent sees ``(env.system, env.period, env_gains(env))`` and its pinning is encoded by
    the environment's ``action_of``. In ``PinningBudget-v0`` (one node per step) the agent must
    score nodes (a :class:`~agents.base.NodeScoreAgent`): the action is its best-scored node
    not pinned yet (ties to the lowest index).

    Parameters
    ----------
    env : gymnasium.Env
        A pin_env environment after ``reset()``.
    agent : Agent
        The agent whose choice is carried out.

    Returns
    -------
    numpy.ndarray
        The env's action.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import pin_env
    >>> from pin_env.agents import OracleAgent
    >>> env = gym.make("pin_env/Pinning-v0", scenario="paper-system-1")
    >>> _ = env.reset(seed=0)
    >>> agent_action(env, OracleAgent())
    array([1, 0])
    """
    base = _base_env(env)
    if base.system is None:
        raise PinEnvError("agent_action() called before reset()")
    with one_blas_thread():  # the agents' small eigenproblems are many times slower with a BLAS thread pool
        return _agent_action(base, agent)


def _agent_action(base: PinningEnvBase, agent: Agent) -> np.ndarray:
    system, period, N = base.system, base.period, base.system.num_nodes
    if isinstance(base, PinningBudgetEnv):
        if not isinstance(agent, NodeScoreAgent):
            raise ValidationError(
                "agent", type(agent).__name__, "an agent that scores nodes (a NodeScoreAgent) for PinningBudget-v0"
            )
        scores = np.asarray(agent.scores(system, period), dtype=float)[:N]
        scores = np.where(np.isfinite(scores) & base.action_masks()[:N], scores, -np.inf)
        best = scores.max()
        if not np.isfinite(best):  # nothing scored: the lowest free node
            node = int(np.flatnonzero(base.action_masks()[:N])[0])
        else:
            node = int(np.flatnonzero(scores >= best - 1e-12 * max(1.0, abs(best)))[0])
        return base.action_of(Pinning.single(node, base.gain), N)
    return base.action_of(agent.select(system, period, env_gains(base)), N)


def _read_run(folder: Path) -> dict:
    run = folder / "run.json"
    if not run.is_file():
        return {}
    try:
        data = json.loads(run.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValidationError("policy", str(run), f"a readable run.json ({exc})") from None
    return data if isinstance(data, dict) else {}


def _env_of_run(run: dict, folder: Path, algo: str, env_id: str | None, env_kwargs: dict | None) -> tuple[str, dict]:
    """Return the env id and kwargs of a saved model: the arguments, else its ``run.json``, else defaults."""
    env_id = env_id or run.get("env") or DEFAULT_ENV_ID
    if not isinstance(env_id, str):
        raise ValidationError(
            "policy", f"{folder / 'run.json'}: env = {short_repr(str(env_id), 60)}", "an env id string"
        )
    kwargs = (run.get("env_kwargs") or {}) if env_kwargs is None else env_kwargs
    if not isinstance(kwargs, dict):
        raise ValidationError(
            "policy",
            f"env_kwargs = {short_repr(str(kwargs), 60)} (from {folder / 'run.json'})",
            "a JSON object of env kwargs",
        )
    kwargs = dict(kwargs)
    if algo == "dqn" and env_id == DEFAULT_ENV_ID:
        kwargs.setdefault("action_format", "discrete")
    return env_id, kwargs


def _env_factory(env_id: str, kwargs: dict):
    """Return a function that makes the model's environment, and its first env (a clear error for a bad id)."""
    import gymnasium as gym

    import pin_env  # noqa: F401  (registers the environment ids)

    def make_env():
        return gym.make(env_id, **kwargs)

    try:
        env = make_env()
    except gym.error.Error as exc:
        raise ValidationError(
            "policy", f"env {env_id!r} ({exc.__class__.__name__})", "a registered environment id (run.json's 'env')"
        ) from None
    except TypeError as exc:
        raise ValidationError("policy", f"env_kwargs of {env_id!r} ({exc})", "the env's keyword arguments") from None
    return make_env, env


def _load_sb3(algo_cls: type, algo: str, model_path: Path):
    """Return the SB3 model of ``model_path``; an unreadable file is one ValidationError."""
    try:
        return load_model(algo_cls, model_path)
    except (ValidationError, PinEnvError):
        raise
    except Exception as exc:  # noqa: BLE001 - a broken file can fail anywhere inside SB3, torch or pickle
        raise ValidationError(
            "policy", f"{model_path} (unreadable: {exc.__class__.__name__})", f"a {algo} model zip saved by SB3"
        ) from None


def _load_stats(vec_path: Path, make_env):
    """Load VecNormalize statistics for inference (not updated, rewards not normalized)."""
    from stable_baselines3.common.vec_env import DummyVecEnv  # SB3: the train extra

    if not vec_path.is_file():
        raise ValidationError("vecnormalize", str(vec_path), "a VecNormalize statistics file")
    try:
        stats = load_vecnormalize(vec_path, DummyVecEnv([make_env]))
    except Exception as exc:  # noqa: BLE001 - a broken pickle can raise anything
        raise ValidationError(
            "vecnormalize",
            f"{vec_path} (unreadable: {exc.__class__.__name__})",
            "VecNormalize statistics saved by SB3",
        ) from None
    stats.training = False
    stats.norm_reward = False
    return stats


class PolicyAgent(Agent):
    """A trained SB3 policy, evaluated like every other agent.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        The policy (PPO, A2C, DQN or MaskablePPO, or any model with SB3's ``predict``).
    env : gymnasium.Env
        The pin_env environment the model was trained on (same kwargs: the observation
        layout, the action space and the gain grid come from it). It is never stepped.
    vecnormalize : stable_baselines3 VecNormalize, optional
        Observation statistics of a model trained with ``normalize: true``.
    deterministic : bool
        ``predict(deterministic=...)`` (default True).
    masked : bool, optional
        Pass ``action_masks`` to ``predict`` (default: if ``predict`` takes them, as MaskablePPO's).
    name : str, optional
        The row name (default ``"policy"``).

    Notes
    -----
    ``select`` builds the observation of ``(system, period)`` with ``env.observe`` and reads
    the predicted action with ``env.pinning_of``: exactly what the model would do in the
    first step of an episode on that scenario. The scenario must fit the env's layout (at most
    ``max_nodes`` nodes, its p and n); for ``Pinning-v0`` and ``PinningBudget-v0`` the gain
    grid must be the env's (the action picks a gain index); the continuous env takes any grid
    (its gain is continuous). :meth:`incompatibility` says why a scenario does not fit.
    A padded node chosen without a mask gives ``Pinning.none()``.
    """

    name = "policy"

    def __init__(
        self,
        model: Any,
        env: Any,
        *,
        vecnormalize: Any = None,
        deterministic: bool = True,
        masked: bool | None = None,
        name: str | None = None,
    ):
        self.model = model
        self.env = _base_env(env)
        self.vecnormalize = vecnormalize
        self.deterministic = bool(deterministic)
        if masked is None:
            masked = "action_masks" in inspect.signature(model.predict).parameters
        self.masked = bool(masked)
        if name is not None:
            self.name = name
        space = getattr(model, "observation_space", None)
        if space is not None and getattr(space, "shape", None) != self.env.observation_space.shape:
            raise ValidationError(
                "env",
                f"an observation of shape {self.env.observation_space.shape}",
                f"the model's observation shape {space.shape} (build the env with the "
                "kwargs the model was trained with)",
            )

    @classmethod
    def load(
        cls,
        path: str | Path,
        algo: str | None = None,
        *,
        env_id: str | None = None,
        env_kwargs: dict | None = None,
        vecnormalize: str | Path | None = None,
        deterministic: bool = True,
        name: str | None = None,
    ) -> PolicyAgent:
        """Load a saved model: a ``model.zip``, a run folder, or a shipped model's name.

        ``path`` is a ``model.zip`` (or checkpoint zip), a run folder of ``training/train.py``, or a
        shipped model's name (:mod:`pin_env.models`, e.g. ``"ppo-scorer-n10"``).

        A run folder (or the folder of the zip) may hold ``run.json`` (``algo``, ``env``,
        ``env_kwargs``, written by ``training/train.py``) and ``vecnormalize.pkl``; the
        arguments override them. Without either: ``env_id`` defaults to
        ``pin_env/Pinning-v0`` (with ``action_format="discrete"`` for DQN) and no normalization.

        Trusted input only: the model zip and ``vecnormalize.pkl`` unpickle Python objects
        (SB3's format) and can run code (see :mod:`pin_env.agents.loading`); a ``vecnormalize.pkl``
        beside the model is loaded automatically.

        Parameters
        ----------
        path : str or pathlib.Path
            The model zip, its run folder, or a shipped model's name.
        algo : str, optional
            A key of :data:`pin_env.agents.loading.ALGOS` (default: ``run.json``'s ``algo``).
        env_id : str, optional
            The environment id (default: ``run.json``'s ``env``, else ``pin_env/Pinning-v0``).
        env_kwargs : dict, optional
            The environment's kwargs (default: ``run.json``'s ``env_kwargs``).
        vecnormalize : str or pathlib.Path, optional
            VecNormalize statistics (default: ``vecnormalize.pkl`` beside the model, if present).
        deterministic : bool
            ``predict(deterministic=...)``.
        name : str, optional
            The agent's row name.

        Returns
        -------
        PolicyAgent
            The agent; ``agent.source`` records what was loaded.
        """
        path = resolve_model(path, "policy")
        folder, model_path = (path, path / "model.zip") if path.is_dir() else (path.parent, path)
        if not model_path.is_file():
            raise ValidationError("policy", str(path), "a saved SB3 model (.zip) or a run folder holding model.zip")
        run = _read_run(folder)
        algo = algo or run.get("algo")
        if algo is None:
            raise ValidationError("algo", "none (no run.json next to the model)", f"one of {sorted(ALGOS)}")
        algo_cls = algorithm_class(algo)
        env_id, kwargs = _env_of_run(run, folder, algo, env_id, env_kwargs)
        make_env, env = _env_factory(env_id, kwargs)
        model = _load_sb3(algo_cls, algo, model_path)
        vec_path = Path(vecnormalize) if vecnormalize is not None else folder / "vecnormalize.pkl"
        stats = _load_stats(vec_path, make_env) if vecnormalize is not None or vec_path.is_file() else None
        agent = cls(model, env, vecnormalize=stats, deterministic=deterministic, name=name)
        agent.source = {
            "path": str(model_path),
            "algo": algo,
            "env": env_id,
            "env_kwargs": kwargs,
            "vecnormalize": str(vec_path) if stats is not None else None,
        }
        return agent

    # --- the agent interface -------------------------------------------------------------------
    def _check_gains(self, gains: Sequence[float]) -> None:
        if isinstance(self.env, PinningContinuousEnv):
            check_gains(gains)
            return
        grid = tuple(check_gains(gains))
        own = env_gains(self.env)
        if len(grid) != len(own) or any(abs(a - b) > 1e-12 * max(1.0, abs(b)) for a, b in zip(grid, own)):
            raise ValidationError("gains", list(grid), f"the policy's gain grid {list(own)} (its actions index it)")

    def incompatibility(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> str | None:
        """Say why this policy cannot choose for the scenario (None if it can).

        Parameters
        ----------
        system : SwitchedSystem
            The switched system.
        period : float
            The switching period T.
        gains : sequence of float
            The gain grid.

        Returns
        -------
        str or None
        """
        try:
            self.env.check_fits(system, period)
            self._check_gains(gains)
        except ValidationError as exc:
            return str(exc)
        return None

    def predict(self, system: SwitchedSystem, period: float) -> np.ndarray:
        """Return the model's action for the first step of an episode on ``(system, period)``.

        Parameters
        ----------
        system : SwitchedSystem
            The switched system (it must fit the env's layout).
        period : float
            The switching period T.

        Returns
        -------
        numpy.ndarray
        """
        obs = self.env.observe(system, period)
        if self.vecnormalize is not None:
            obs = self.vecnormalize.normalize_obs(obs)
        kwargs = {}
        if self.masked:
            mask = self.env.action_mask_for(system.num_nodes)
            if mask is not None:
                kwargs["action_masks"] = mask
        action, _ = self.model.predict(obs, deterministic=self.deterministic, **kwargs)
        return action

    @override
    def select(self, system: SwitchedSystem, period: float, gains: Sequence[float]) -> Pinning:
        self._check_gains(gains)
        return self.env.pinning_of(self.predict(system, period), system.num_nodes)

    def __repr__(self) -> str:
        return f"PolicyAgent({type(self.model).__name__}, env={type(self.env).__name__})"
