"""Scenario files: read, write and validate (format: docs/scenario-format.md).

A scenario is one :class:`~pin_env.core.system.SwitchedSystem` plus the defaults
that tools need: a switching period and a grid of candidate gains. Files are JSON::

    {"name": "...", "A": [[...]], "coupling": [[...]], "r": 1.0,
     "adjacency": [N x N, ...]   (or "laplacians": [...]),
     "dwell": [...], "period": 6.0, "gains": [5.0]}

``save_scenario(load_scenario(f))`` writes the same content back, and
``load_scenario`` of that file gives an equal scenario (exact round trip).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pin_env.checks import check_gains, check_positive_real, short_repr
from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError

__all__ = [
    "DEFAULT_GAINS",
    "Scenario",
    "load_scenario",
    "packaged_scenarios",
    "save_scenario",
    "scenario_from_dict",
]

#: Gains used when a scenario file gives none.
DEFAULT_GAINS: tuple[float, ...] = (5.0,)
_FIELDS = {"name", "A", "coupling", "r", "adjacency", "laplacians", "dwell", "period", "gains"}
_DATA = "pin_env.scenarios.data"


@dataclass(frozen=True)
class Scenario:
    """A switched system with a default period and gain grid.

    Attributes
    ----------
    system : SwitchedSystem
    period : float or None
        Default switching period T (None if the file gives none).
    gains : tuple of float
        Candidate pinning gains w (default ``(5.0,)``).
    name : str or None
    topology_format : {"adjacency", "laplacians"}
        How the file gave the topologies; :func:`save_scenario` writes the same.
    """

    system: SwitchedSystem
    period: float | None = None
    gains: tuple[float, ...] = DEFAULT_GAINS
    name: str | None = None
    topology_format: str = field(default="adjacency")

    def __post_init__(self) -> None:
        if not isinstance(self.system, SwitchedSystem):
            raise ValidationError("system", type(self.system).__name__, "a SwitchedSystem")
        if self.period is not None:
            object.__setattr__(self, "period", check_positive_real(self.period, "period"))
        object.__setattr__(self, "gains", check_gains(self.gains))
        if self.topology_format not in ("adjacency", "laplacians"):
            raise ValidationError("topology_format", repr(self.topology_format), '"adjacency" or "laplacians"')

    def require_period(self, period: float | None = None) -> float:
        """``period`` if given, else the scenario's, else a clear error."""
        if period is not None:
            return check_positive_real(period, "period")
        if self.period is None:
            raise ValidationError(
                "period", "none (the scenario has no default period)", "a period T > 0 (pass --period)"
            )
        return self.period

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain JSON types, in the file format."""
        s = self.system
        out: dict[str, Any] = {}
        if self.name is not None:
            out["name"] = self.name
        out["A"] = _plain(s.A)
        out["coupling"] = _plain(s.coupling)
        out["r"] = _plain(s.r)
        if self.topology_format == "adjacency":
            out["adjacency"] = _plain(s.adjacency)
        else:
            out["laplacians"] = _plain(s.laplacians)
        out["dwell"] = _plain(s.dwell)
        if self.period is not None:
            out["period"] = _plain(self.period)
        out["gains"] = _plain(list(self.gains))
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return (
            self.system == other.system
            and self.period == other.period
            and self.gains == other.gains
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]


def _plain(value: Any) -> Any:
    """Nested lists of Python numbers; integral floats are written as ints (exact either way)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        x = float(arr)
        return int(x) if x.is_integer() and abs(x) < 2**53 else x
    return [_plain(v) for v in arr]


def scenario_from_dict(data: object, source: str = "scenario", check_assumption: bool = True) -> Scenario:
    """Validate a scenario given as a dict in the file format.

    Raises
    ------
    ValidationError
        Naming the field: a missing or unknown field, or any check of
        :class:`~pin_env.core.system.SwitchedSystem`.
    """
    if not isinstance(data, dict):
        raise ValidationError(source, type(data).__name__, "a JSON object with the scenario fields")
    unknown = sorted(set(map(str, data)) - _FIELDS)
    if unknown:
        raise ValidationError(
            f"{source}: field {unknown[0]!r}", "an unknown field", f"only the fields {sorted(_FIELDS)}"
        )
    for key in ("A", "coupling", "r"):
        if key not in data:
            raise ValidationError(f"{source}: {key}", "nothing (missing)", f"the required field {key!r}")
    has_adj, has_lap = "adjacency" in data, "laplacians" in data
    if has_adj == has_lap:
        raise ValidationError(
            f"{source}: adjacency/laplacians",
            "both" if has_adj else "neither",
            "exactly one of 'adjacency' and 'laplacians'",
        )
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        raise ValidationError(f"{source}: name", short_repr(name), "a string")
    if name is not None:
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:
            raise ValidationError(f"{source}: name", short_repr(name), "text without lone surrogates") from None
    kwargs = dict(
        A=data["A"],
        coupling=data["coupling"],
        r=data["r"],
        dwell=data.get("dwell"),
        name=name,
        check_assumption=check_assumption,
    )
    if has_adj:
        system = SwitchedSystem.from_adjacency(data["adjacency"], **kwargs)
    else:
        system = SwitchedSystem(laplacians=data["laplacians"], **kwargs)
    return Scenario(
        system=system,
        period=data.get("period"),
        gains=data.get("gains", DEFAULT_GAINS),
        name=name,
        topology_format="adjacency" if has_adj else "laplacians",
    )


def packaged_scenarios() -> list[str]:
    """Names of the scenarios shipped with pin_env (``load_scenario`` accepts them)."""
    return sorted(p.name[:-5] for p in resources.files(_DATA).iterdir() if p.name.endswith(".json"))


def load_scenario(source: str | os.PathLike | dict, check_assumption: bool = True) -> Scenario:
    """Load a scenario from a file path, a packaged scenario's name, or a dict.

    Parameters
    ----------
    source : str, path or dict
        A JSON file, one of :func:`packaged_scenarios` (e.g. ``"paper-system-1"``),
        or a dict in the file format.
    check_assumption : bool
        Warn (:class:`~pin_env.errors.AssumptionWarning`) if the average graph has no
        spanning tree.

    Examples
    --------
    >>> sc = load_scenario("paper-system-1")
    >>> sc.system.num_nodes, sc.period, sc.gains
    (4, 6.0, (5.0,))
    """
    if isinstance(source, dict):
        return scenario_from_dict(source, check_assumption=check_assumption)
    if not isinstance(source, (str, os.PathLike)):
        raise ValidationError("scenario", type(source).__name__, "a file path, a packaged name or a dict")
    path = Path(source)
    if path.is_file():
        text, label = _read(path), str(path)
    elif str(source) in packaged_scenarios():
        text = resources.files(_DATA).joinpath(f"{source}.json").read_text(encoding="utf-8")
        label = str(source)
    else:
        raise ValidationError(
            "scenario",
            repr(str(source)),
            f"an existing scenario file or a packaged name, one of {packaged_scenarios()}",
        )
    data = parse_json(text, label)
    return scenario_from_dict(data, source=label, check_assumption=check_assumption)


#: Largest JSON text :func:`parse_json` reads (characters).
MAX_JSON_CHARS = 64 * 2**20


def _parse_int(text: str) -> int | float:
    """JSON integers: exact up to 18 digits, else a float (inf beyond double range, refused by the field check)."""
    return int(text) if len(text) <= 18 else float(text)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValidationError(f"field {short_repr(key)}", "twice in one object", "each field at most once")
        out[key] = value
    return out


def parse_json(text: str, label: str = "JSON") -> Any:
    """``json.loads`` for user files: duplicate keys, deep nesting and huge input are clear errors.

    Integers of more than 18 digits become floats (so one beyond double range is refused by
    the field it is in, which is named), ``NaN``/``Infinity`` literals are read as such and
    refused by the field checks too.

    Raises
    ------
    ValidationError
        Naming ``label``: invalid JSON, nesting deeper than Python's parser allows, a key
        given twice, more than :data:`MAX_JSON_CHARS` characters.
    """
    if len(text) > MAX_JSON_CHARS:
        raise ValidationError(label, f"{len(text)} characters", f"a JSON text of at most {MAX_JSON_CHARS}")
    try:
        return json.loads(text, parse_int=_parse_int, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise ValidationError(
            label, f"invalid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})", "a JSON scenario file"
        ) from None
    except RecursionError:
        raise ValidationError(
            label, "JSON nested too deeply", "a scenario file (nesting depth of a few levels)"
        ) from None
    except ValidationError as exc:
        raise ValidationError(f"{label}: {exc.field}", exc.got, exc.expected) from None


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValidationError(
            str(path), f"an unreadable file ({exc.__class__.__name__})", "a readable UTF-8 JSON file"
        ) from None


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write ``scenario`` as JSON (exact: loading the file gives an equal scenario)."""
    text = json.dumps(scenario.to_dict(), indent=2)
    Path(path).write_text(text + "\n", encoding="utf-8")
