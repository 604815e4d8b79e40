"""Loading saved SB3 models and VecNormalize statistics: trusted input only.

An SB3 model zip stores some of its fields (``policy_kwargs``, schedules, spaces) as
cloudpickled Python objects, and ``BaseAlgorithm.load`` unpickles them; a
``vecnormalize.pkl`` (``VecNormalize.load``) and a replay buffer are plain pickles.
Unpickling runs whatever code the file names, so a model file from someone else can run
code on your machine (SB3's documentation says the same of its save format). Load only
files you made or trust.

:func:`load_model` and :func:`load_vecnormalize` are the loaders of the agents and the
training scripts. A file outside this checkout's own folders (see :data:`PROJECT_ROOT`:
``training/models``, ``runs/`` and the rest of the checkout) gets one
:class:`UntrustedFileWarning` per process, as a reminder; nothing is refused.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

__all__ = ["PROJECT_ROOT", "UntrustedFileWarning", "is_project_file", "load_model", "load_vecnormalize"]

#: The checkout that holds ``agents/`` and ``training/`` (its files are the project's own).
PROJECT_ROOT = Path(__file__).resolve().parents[1]

_warned = False


class UntrustedFileWarning(UserWarning):
    """A pickled model or statistics file is loaded from outside the project's own folders."""


def is_project_file(path: str | Path) -> bool:
    """Whether ``path`` lies inside :data:`PROJECT_ROOT` (symbolic links resolved)."""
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


def load_model(cls: Any, path: str | Path, **kwargs: Any) -> Any:
    """``cls.load(path, device="cpu", **kwargs)`` for an SB3 algorithm class; trusted input only (module notes)."""
    _warn_once(path)
    kwargs.setdefault("device", "cpu")
    return cls.load(str(path), **kwargs)


def load_vecnormalize(path: str | Path, venv: Any) -> Any:
    """``VecNormalize.load(path, venv)``; trusted input only (a pickle, see the module notes)."""
    from stable_baselines3.common.vec_env import VecNormalize

    _warn_once(path)
    return VecNormalize.load(str(path), venv)
