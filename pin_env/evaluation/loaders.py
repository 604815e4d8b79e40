"""The rows of an evaluation from their command-line text: registered agents, saved and shipped policies.

``--policy`` takes ``NAME=PATH[:ALGO]`` (an SB3 model zip or run folder, or a switching-graph network
``model.pt`` or its folder; PATH may also be a shipped model's name, :mod:`pin_env.models`) or a shipped
model's name alone (the row is named after it). ``--pair-policy NAME=PATH`` takes a two-pin policy.
SB3 and torch are imported only when such a model is loaded (the ``train`` extra).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pin_env.agents import GraphNetAgent, PolicyAgent, make_agent, registered_agents
from pin_env.agents.base import Agent
from pin_env.agents.loading import ALGOS, load_model
from pin_env.checks import short_repr
from pin_env.errors import ValidationError
from pin_env.models import model_names, resolve_model

from .suites import DEFAULT_AGENTS

__all__ = ["build_agents", "graph_model", "pair_agent", "parse_policy"]


def parse_policy(text: str, field: str = "--policy") -> tuple[str, Path, str | None]:
    """(row name, model path, algorithm) of a ``--policy`` value.

    Parameters
    ----------
    text : str
        ``NAME=PATH[:ALGO]`` (PATH a file, a folder or a shipped model's name; ALGO a key of
        :data:`pin_env.agents.loading.ALGOS`), or a shipped model's name or an existing path alone.
    field : str
        The option a :class:`~pin_env.errors.ValidationError` names.

    Returns
    -------
    (str, pathlib.Path, str or None)
        The row name, the resolved path, and the algorithm (None: the run's ``run.json``).

    Raises
    ------
    ValidationError
        If the text is malformed or names neither an existing path nor a shipped model.
    """
    if "=" not in text:
        if text in model_names():
            return text, resolve_model(text, field), None
        if text and Path(text).exists():
            path = Path(text)
            return (path.parent.name if path.stem == "model" else path.stem) or text, path, None
        raise ValidationError(
            field, short_repr(text), f"a shipped model ({', '.join(model_names())}) or NAME=PATH[:ALGO]"
        )
    name, rest = text.split("=", 1)
    algo = None
    if ":" in rest and rest.rsplit(":", 1)[1] in ALGOS:
        rest, algo = rest.rsplit(":", 1)
    if not name or not rest:
        raise ValidationError(field, short_repr(text), "NAME=PATH[:ALGO] with a name and a path")
    return name, resolve_model(rest, field), algo


def graph_model(path: str | Path) -> Path | None:
    """Return the ``model.pt`` of a switching-graph network that ``path`` names, else None (an SB3 zip or run folder).

    Parameters
    ----------
    path : str or pathlib.Path
        The file, or a folder holding ``model.pt`` and no ``model.zip``.

    Returns
    -------
    pathlib.Path or None
    """
    file = Path(path)
    if file.is_dir() and (file / "model.pt").is_file() and not (file / "model.zip").is_file():
        file = file / "model.pt"
    return file if file.suffix == ".pt" else None


def build_agents(names: Sequence[str] | None = None, policies: Sequence[str] = ()) -> dict[str, Agent]:
    """Return Registered agents by name and saved or shipped policies, as the rows of an evaluation.

    Parameters
    ----------
    names : sequence of str, optional
        Registered agents (default :data:`pin_env.evaluation.suites.DEFAULT_AGENTS`).
    policies : sequence of str
        ``--policy`` values (:func:`parse_policy`).

    Returns
    -------
    dict of str to Agent
        Row name → agent, in order.
    """
    out: dict[str, Agent] = {}
    for n in DEFAULT_AGENTS if names is None else names:
        if n not in registered_agents():
            raise ValidationError("--agents", short_repr(n), f"registered agents {registered_agents()}")
        out[n] = make_agent(n)
    for text in policies:
        name, path, algo = parse_policy(text)
        if name in out:
            raise ValidationError("--policy", short_repr(name), "a name not used by another row")
        graph = graph_model(path)
        out[name] = GraphNetAgent(graph, name=name) if graph is not None else PolicyAgent.load(path, algo, name=name)
    return out


def pair_agent(text: str) -> tuple[str, Agent]:
    """Return a ``--pair-policy NAME=PATH``: a two-pin policy for the k = 2 section.

    A budget policy (greedy picks) or a multi-controller policy (an SB3 ``NodeScoringPolicy`` zip), or a
    switching-graph network ``model.pt`` (greedy picks, or its controllers if its meta has them).

    Parameters
    ----------
    text : str
        ``NAME=PATH`` (PATH a file, a folder or a shipped model's name), or a shipped model's name.

    Returns
    -------
    (str, Agent)
        The row name and an agent with ``select_set(system, period, gain, k)``.
    """
    name, path, _ = parse_policy(text, "--pair-policy")
    graph = graph_model(path)
    if graph is not None:
        agent = GraphNetAgent(graph, name=name)
        if agent.policy.controllers not in (0, 2):
            raise ValidationError(
                "--pair-policy",
                short_repr(text),
                f"a graph network for k = 2 (its model plays {agent.policy.controllers} controllers)",
            )
        return name, agent
    file = path / "model.zip" if path.is_dir() else path
    if not file.is_file():
        raise ValidationError("--pair-policy", short_repr(text), "NAME=PATH with PATH a model .zip or a run folder")
    model = load_model("ppo", file)
    spec = getattr(model.policy, "obs_spec", None)
    if spec is None or not (spec.budget or spec.controllers == 2):
        raise ValidationError(
            "--pair-policy",
            short_repr(text),
            "a NodeScoringPolicy trained on PinningBudget-v0 or on multi_pinning-v0 with 2 controllers",
        )
    from pin_env.agents.scorer import MultiControllerAgent, NodeScoringAgent  # torch: the train extra

    agent = MultiControllerAgent if spec.controllers else NodeScoringAgent
    return name, agent(model, name=name)
