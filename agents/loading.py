"""The algorithm table and the loaders of saved SB3 models and VecNormalize statistics: trusted input only.

:data:`ALGOS` is the one table of the SB3 algorithms the project trains and loads (``training/train.py
--algo``, :meth:`pin_env.agents.policy.PolicyAgent.load`, the training scripts); :func:`load_model` the one
loader of an SB3 model zip.

An SB3 model zip stores some of its fields (``policy_kwargs``, schedules, spaces) as
cloudpickled Python objects, and ``BaseAlgorithm.load`` unpickles them; a
``vecnormalize.pkl`` (``VecNormalize.load``) and a replay buffer are plain pickles.
Unpickling runs whatever code the file names, so a model file from someone else can run
code on your machine (SB3's documentation says the same of its save format). Load only
files you made or trust.

A file outside the project's own folders (:data:`PROJECT_ROOT`: the checkout, or the installed
``pin_env`` package with its shipped models) gets one :class:`UntrustedFileWarning` per process,
as a reminder; nothing is refused.

SB3, sb3-contrib and torch are imported only when a model is loaded (the ``train`` extra).
"""

from __future__ import annotations

import importlib
import warnings
from pathlib import Path
from typing import Any

from pin_env.checks import short_repr
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "ALGOS",
    "PROJECT_ROOT",
    "UntrustedFileWarning",
    "algorithm_class",
    "is_project_file",
    "load_model",
    "load_vecnormalize",
]

#: Algorithm name → (module, class) of every SB3 algorithm the project trains and loads.
ALGOS: dict[str, tuple[str, str]] = {
    "ppo": ("stable_baselines3", "PPO"),
    "a2c": ("stable_baselines3", "A2C"),
    "dqn": ("stable_baselines3", "DQN"),
    "maskable_ppo": ("sb3_contrib", "MaskablePPO"),
}

#: The folder above this package: a checkout's root (``agents/``, ``training/``), or the installed
#: ``pin_env`` package (this package and :mod:`pin_env.models`); files inside it are the project's own.
PROJECT_ROOT = Path(__file__).resolve().parents[1]

_warned = False


class UntrustedFileWarning(UserWarning):
    """A pickled model or statistics file is loaded from outside the project's own folders."""


def algorithm_class(algo: str) -> type:
    """Return the SB3 algorithm class of a name of :data:`ALGOS` (imports SB3 or sb3-contrib).

    Parameters
    ----------
    algo : str
        A key of :data:`ALGOS` (``"ppo"``, ``"a2c"``, ``"dqn"``, ``"maskable_ppo"``).

    Returns
    -------
    type
        The algorithm class, e.g. ``stable_baselines3.PPO``.

    Raises
    ------
    ValidationError
        If ``algo`` is not a key of :data:`ALGOS`.
    PinEnvError
        If its package is not installed.
    """
    if algo not in ALGOS:
        raise ValidationError("algo", short_repr(algo), f"one of {sorted(ALGOS)}")
    module, name = ALGOS[algo]
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as exc:
        raise PinEnvError(f"loading a {algo} policy needs {module} (pip install 'pin-env[train]'): {exc}") from None


def is_project_file(path: str | Path) -> bool:
    """Whether ``path`` lies inside :data:`PROJECT_ROOT` (symbolic links resolved).

    Parameters
    ----------
    path : str or pathlib.Path
        A file.

    Returns
    -------
    bool
        True for a file of the checkout or of the installed package.
    """
    try:
        return Path(path).resolve().is_relative_to(PROJECT_ROOT)
    except (OSError, RuntimeError, ValueError):
        return False


def _warn_once(path: str | Path) -> None:
    global _warned
    if _warned or is_project_file(path):
        return
    _warned = True
    warnings.warn(
        f"loading {str(path)[:200]}: SB3 model zips and .pkl files unpickle Python objects, which can "
        "run code; load only files you trust (this warning is shown once)",
        UntrustedFileWarning,
        stacklevel=3,
    )


def load_model(algo: str | type, path: str | Path, **kwargs: Any) -> Any:
    """``cls.load(path, device="cpu", **kwargs)`` of an SB3 algorithm; trusted input only (module notes).

    Parameters
    ----------
    algo : str or type
        A key of :data:`ALGOS` or an SB3 algorithm class.
    path : str or pathlib.Path
        The model zip.
    **kwargs
        Passed to ``cls.load`` (``device`` defaults to ``"cpu"``).

    Returns
    -------
    stable_baselines3.common.base_class.BaseAlgorithm
        The loaded model.
    """
    cls = algorithm_class(algo) if isinstance(algo, str) else algo
    _warn_once(path)
    kwargs.setdefault("device", "cpu")
    return cls.load(str(path), **kwargs)


def load_vecnormalize(path: str | Path, venv: Any) -> Any:
    """``VecNormalize.load(path, venv)``; trusted input only (a pickle, see the module notes).

    Parameters
    ----------
    path : str or pathlib.Path
        A ``vecnormalize.pkl`` saved by SB3.
    venv : stable_baselines3.common.vec_env.VecEnv
        The vectorized environment to wrap.

    Returns
    -------
    stable_baselines3.common.vec_env.VecNormalize
        The statistics, wrapping ``venv``.
    """
    from stable_baselines3.common.vec_env import VecNormalize  # SB3: the train extra

    _warn_once(path)
    return VecNormalize.load(str(path), venv)
