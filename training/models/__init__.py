"""The shipped trained models, installed as the package ``pin_env.models`` (package data of the wheel).

In a checkout this folder is ``training/models/``; ``pyproject.toml`` maps it to ``pin_env.models``
(``[tool.setuptools.package-dir]``), so an installed wheel and an editable install read the same files.
Import it as :mod:`pin_env.models`. Each shipped model is a folder holding ``model.pt`` (a switching-graph
network of :mod:`pin_env.policies`) or ``model.zip`` (an SB3 model), with its ``run.json`` and
``eval.csv``; a two-stage run keeps its PPO stage in ``<name>/ppo/`` (listed as ``<name>/ppo``). The
folder's README describes how each was trained.

The files are found with :func:`importlib.resources.files`, so this works from the wheel, an editable
install and a checkout alike. SB3 zips unpickle Python objects: they are trusted input (see
:mod:`pin_env.agents.loading`); these are the project's own files.

Examples
--------
>>> from pin_env.models import model_names, shipped_model
>>> "gnn-n10" in model_names()
True
>>> shipped_model("gnn-n10").kind
'graph network'
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from pin_env.checks import short_repr
from pin_env.errors import ValidationError

__all__ = ["ShippedModel", "model_names", "models_folder", "resolve_model", "shipped_model", "shipped_models"]

#: The weight files a model folder may hold, with the kind of model each is.
WEIGHT_FILES = (("model.pt", "graph network"), ("model.zip", "SB3"))


@dataclass(frozen=True)
class ShippedModel:
    """One shipped model.

    Parameters
    ----------
    name : str
        Its folder under :func:`models_folder` (``gnn-n10``, ``gnn-n10/ppo``, ...).
    kind : str
        ``"graph network"`` (``model.pt``) or ``"SB3 <algo>"`` (``model.zip``).
    env : str
        The environment it was trained on (``run.json``), or ``"any"`` for a network trained on labels alone.
    summary : str
        One line: the headline evaluation of its ``run.json``.
    path : pathlib.Path
        Its weight file (``model.pt`` or ``model.zip``).
    """

    name: str
    kind: str
    env: str
    summary: str
    path: Path

    def line(self) -> str:
        """Return the line of ``pin-env models``: name, kind, env and summary, tab-separated.

        Returns
        -------
        str
            ``"name<TAB>kind<TAB>env<TAB>summary"``.
        """
        return "\t".join((self.name, self.kind, self.env, self.summary))


def models_folder() -> Path:
    """Return the folder of the shipped models (inside the installed package, or ``training/models`` of a checkout).

    Returns
    -------
    pathlib.Path
        The folder that holds one subfolder per model.
    """
    return Path(str(resources.files(__name__)))


def _read_run(folder: Path) -> dict[str, Any]:
    try:
        data = json.loads((folder / "run.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def _headline(run: dict[str, Any]) -> str:
    """Return the evaluation ``run.json`` reports last, as one line (top-1 agreement with the exact oracle)."""
    validation = run.get("validation")
    if isinstance(validation, dict):
        for key, ev in validation.items():
            if isinstance(ev, dict) and "top1" in ev:
                n = validation.get("scenarios", "?")
                return f"validation ({key.replace('_', ' ')}): top-1 {ev['top1']:.3f} on {n} held-out scenarios"
    stages = [("final", run)] + [(key, run[key]) for key in ("pretrain", "stage_2") if isinstance(run.get(key), dict)]
    for stage, data in stages:
        ev = data.get("final_eval")
        if isinstance(ev, dict) and "top1" in ev:
            where = f"{int(ev['episodes'])} env episodes" if "episodes" in ev else "held-out labelled scenarios"
            extra = f", mean normalized regret {ev['normalized_regret']:.4f}" if "normalized_regret" in ev else ""
            label = "final evaluation" if stage == "final" else f"{stage.replace('_', ' ')} evaluation"
            return f"{label}: top-1 {ev['top1']:.3f} on {where}{extra}"
    return "no evaluation recorded"


def _describe(name: str, folder: Path, parent_stage: dict[str, Any] | None = None) -> ShippedModel | None:
    """Describe the model of ``folder`` (None without weights); a PPO stage without run.json reads its parent's."""
    for filename, kind in WEIGHT_FILES:
        path = folder / filename
        if path.is_file():
            run = _read_run(folder) or (parent_stage if isinstance(parent_stage, dict) else {})
            if filename == "model.zip":
                kind = f"SB3 {str(run.get('algo', 'model')).upper()}"
            env = run.get("env") or (run.get("ppo") or {}).get("env") or "any"
            return ShippedModel(name, kind, str(env), _headline(run), path)
    return None


def shipped_models() -> dict[str, ShippedModel]:
    """Every shipped model by name, sorted by name.

    Returns
    -------
    dict of str to ShippedModel
        A model folder's name (a nested PPO stage as ``<name>/ppo``) → its description.
    """
    root = models_folder()
    out: dict[str, ShippedModel] = {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(("_", "."))):
        model = _describe(folder.name, folder)
        if model is not None:
            out[folder.name] = model
        stage = folder / "ppo"
        model = _describe(f"{folder.name}/ppo", stage, _read_run(folder).get("ppo")) if stage.is_dir() else None
        if model is not None:
            out[model.name] = model
    return out


def model_names() -> list[str]:
    """Return the names of the shipped models, sorted.

    Returns
    -------
    list of str
        The names :func:`shipped_model` accepts.
    """
    return list(shipped_models())


def shipped_model(name: str, field: str = "model") -> ShippedModel:
    """Return a shipped model by name.

    Parameters
    ----------
    name : str
        One of :func:`model_names`.
    field : str
        The field a :class:`~pin_env.errors.ValidationError` names (e.g. ``"--policy"``).

    Returns
    -------
    ShippedModel

    Raises
    ------
    ValidationError
        If no shipped model has that name (the message lists the names).
    """
    models = shipped_models()
    if name not in models:
        raise ValidationError(field, short_repr(name), f"a shipped model ({', '.join(models)}) or a path")
    return models[name]


def resolve_model(source: str | Path, field: str = "model") -> Path:
    """Return a model path: ``source`` itself if it exists, else the weight file of the shipped model of that name.

    Parameters
    ----------
    source : str or pathlib.Path
        A file or folder, or the name of a shipped model (:func:`model_names`).
    field : str
        The field a :class:`~pin_env.errors.ValidationError` names.

    Returns
    -------
    pathlib.Path
        ``source`` as a path if it exists; else the shipped model's ``model.pt`` or ``model.zip``.

    Raises
    ------
    ValidationError
        If ``source`` is neither an existing path nor a shipped model's name.
    """
    path = Path(source)
    if path.exists():
        return path
    return shipped_model(str(source), field).path
