r"""Random scenarios from a generator spec (plain JSON), seeded by a NumPy ``Generator``.

A *generator spec* is a dict of plain JSON types that describes a distribution over
scenarios: a networkx graph family, the number of agents N, the number p of
topologies and how they differ, weights, dwell fractions, the period T, the node
dynamics A, the inner coupling Λ, the coupling strength r and the gain grid.
:func:`generate_scenario` draws one :class:`~pin_env.scenarios.io.Scenario` from it;
every random choice comes from the ``rng`` passed in, so the same generator state
gives the same scenario (the environments pass their ``self.np_random``).

>>> import numpy as np
>>> spec = {"family": "erdos_renyi", "num_nodes": 6, "num_topologies": 3, "edge_prob": 0.4}
>>> sc = generate_scenario(spec, np.random.default_rng(0))
>>> sc.system.num_nodes, sc.system.num_topologies, sc.period, sc.gains
(6, 3, 6.0, (5.0,))
>>> sc.system.has_spanning_tree()
True
>>> generate_scenario(spec, np.random.default_rng(0)) == sc
True

Spec keys (every key but ``family`` has a default; unknown keys are errors):

=====================  ==========================================================  ==================
key                    value                                                       default
=====================  ==========================================================  ==================
family                 "erdos_renyi", "barabasi_albert", "watts_strogatz",        (required)
                       "ring", "star", "complete"
num_nodes              int ≥ 2, or [lo, hi] (uniform integer, inclusive)            10
num_topologies         int ≥ 1: p                                                  4
edge_prob              erdos_renyi: edge probability in (0, 1]                     0.3
m                      barabasi_albert: edges per new node, 1 ≤ m < N               2
k, beta                watts_strogatz: ring neighbours (2 ≤ k < N), rewiring prob   4, 0.2
directed               bool                                                        true
variation              "independent", "dropout" or "rewire"                        "independent"
dropout_prob           with "dropout": probability that an edge is dropped         0.3
rewire_prob            with "rewire": probability that an edge is rewired          0.2
weights                number > 0 (every edge), or [lo, hi] (uniform per edge)     1.0
dwell                  "equal", a list of p fractions, or {"dirichlet": alpha}    "equal"
period                 number, {"uniform": [lo, hi]} or {"log_uniform": [lo, hi]}  6.0
r                      as period                                                   1.0
A                      "paper" (A1), "paper-system-2" (A2), an n x n matrix, or    "paper"
                       {"max_re_eig": v, "scale": s}
coupling               "identity", "paper-threshold", an n x n matrix, or          "identity"
                       {"max_re_eig": v, "scale": s} / {"min_re_eig": v, ...}
state_dim              n (needed only when both A and coupling are random)        2
gains                  list of gains ≥ 0 (the candidate grid)                      [5.0]
ensure_spanning_tree   redraw until Assumption 1 holds                             true
max_attempts           redraws allowed before giving up                            100
name                   label of the generated scenarios                            "generated"
=====================  ==========================================================  ==================

How a scenario is drawn (in this order, all from ``rng``):

1. N, uniformly from ``num_nodes``.
2. The p topologies. ``"independent"``: p independent draws from the family.
   ``"dropout"``: one base draw; topology k keeps each edge of it with probability
   ``1 - dropout_prob``. ``"rewire"``: one base draw; in topology k each edge
   (u → v) is, with probability ``rewire_prob``, moved to (u → w) for a uniformly
   chosen w that is not yet a neighbour. Every draw from a family has its nodes
   relabelled by a uniform random permutation, so a node's index carries no
   information (and the deterministic families ring, star and complete still give
   p different graphs). ``directed: true`` keeps erdos_renyi's directed draw,
   makes ring a directed cycle and star a hub → leaves out-star (the hub is the
   root), keeps complete both ways, and orients every edge of barabasi_albert and
   watts_strogatz one way at random. ``directed: false`` makes every edge go both
   ways. Then the weights. If ``ensure_spanning_tree`` and the average graph has no
   directed spanning tree (the paper's Assumption 1), step 2 is repeated, at most
   ``max_attempts`` times in all, else :class:`~pin_env.errors.PinEnvError`.
3. The dwell fractions, the period T, r, A and Λ.

A random A is :math:`M - (\max \operatorname{Re} \lambda(M) - v) I` with the
entries of M uniform in [-s, s], so that :math:`\max \operatorname{Re} \lambda(A) = v`
exactly; a random Λ likewise (``max_re_eig`` or ``min_re_eig``).
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import random
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from pin_env.checks import check_gains, short_repr
from pin_env.core.system import SwitchedSystem, as_real_matrix, check_dwell, has_spanning_tree
from pin_env.errors import PinEnvError, ValidationError
from pin_env.scenarios.io import Scenario, load_scenario

if TYPE_CHECKING:
    from collections.abc import Iterable

    import networkx as nx

__all__ = [
    "DEFAULT_SPEC",
    "FAMILIES",
    "ScenarioDraw",
    "SpecLimits",
    "generate_draws",
    "generate_scenario",
    "generate_scenarios",
    "draw_real_param",
    "is_generator_spec",
    "load_spec",
    "read_json_arg",
    "real_param_range",
    "scenario_from_draw",
    "spec_limits",
    "validate_real_param",
    "validate_spec",
]

#: Graph families a spec may name (networkx generators).
FAMILIES = ("erdos_renyi", "barabasi_albert", "watts_strogatz", "ring", "star", "complete")
VARIATIONS = ("independent", "dropout", "rewire")

#: The defaults of every optional key (``family`` has none).
DEFAULT_SPEC: dict[str, Any] = {
    "num_nodes": 10,
    "num_topologies": 4,
    "directed": True,
    "variation": "independent",
    "weights": 1.0,
    "dwell": "equal",
    "period": 6.0,
    "r": 1.0,
    "A": "paper",
    "coupling": "identity",
    "gains": [5.0],
    "ensure_spanning_tree": True,
    "max_attempts": 100,
    "name": "generated",
}
#: Keys that belong to one family or one variation, with their defaults.
_FAMILY_KEYS = {
    "erdos_renyi": {"edge_prob": 0.3},
    "barabasi_albert": {"m": 2},
    "watts_strogatz": {"k": 4, "beta": 0.2},
    "ring": {},
    "star": {},
    "complete": {},
}
_VARIATION_KEYS = {"independent": {}, "dropout": {"dropout_prob": 0.3}, "rewire": {"rewire_prob": 0.2}}
#: Size limits of generated scenarios (memory and time stay bounded; larger systems can be built directly).
MAX_NODES = 100_000
MAX_TOPOLOGIES = 64
MAX_STATE_DIM = 16

_ALL_KEYS = (
    {"family", "state_dim"}
    | set(DEFAULT_SPEC)
    | {k for d in _FAMILY_KEYS.values() for k in d}
    | {k for d in _VARIATION_KEYS.values() for k in d}
)
_NAMED_A = {"paper": "paper-system-1", "paper-system-2": "paper-system-2"}
_NAMED_COUPLING = {"paper-threshold": "paper-threshold-example"}


def is_generator_spec(value: object) -> bool:
    """Whether ``value`` is a generator spec (a dict with a ``"family"`` key), not a scenario dict.

    Parameters
    ----------
    value : object
        The value to check.
    """
    return isinstance(value, dict) and "family" in value


# --- validation -------------------------------------------------------------------------
def _bad(field: str, key: str, got: object, expected: str) -> ValidationError:
    return ValidationError(f"{field}.{key}", short_repr(got), expected)


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) <= 1e308 and math.isfinite(x)


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _int_or_range(spec: dict, key: str, field: str, lo_min: int) -> list[int]:
    value = spec[key]
    if _is_int(value):
        if value < lo_min:
            raise _bad(field, key, value, f"an integer ≥ {lo_min}")
        return [value, value]
    if (
        isinstance(value, list)
        and len(value) == 2
        and all(_is_int(v) for v in value)
        and lo_min <= value[0] <= value[1]
    ):
        return list(value)
    raise _bad(field, key, value, f"an integer ≥ {lo_min} or a range [lo, hi] of integers with {lo_min} ≤ lo ≤ hi")


def _real_param(spec: dict, key: str, field: str) -> dict:
    return validate_real_param(spec[key], f"{field}.{key}")


def validate_real_param(value: object, field: str) -> dict:
    """Return a positive real parameter: a number, ``{"uniform": [lo, hi]}`` or ``{"log_uniform": [lo, hi]}``.

    Returns the normalised form ``{"fixed": x}``, ``{"uniform": [lo, hi]}`` or
    ``{"log_uniform": [lo, hi]}`` (which it also accepts).

    Parameters
    ----------
    value : object
        The parameter as the spec gives it.
    field : str
        Its name, for error messages (``"spec.period"``).

    Examples
    --------
    >>> validate_real_param(6, "period")
    {'fixed': 6.0}
    >>> validate_real_param({"log_uniform": [0.5, 10]}, "period")
    {'log_uniform': [0.5, 10.0]}
    """
    expected = 'a number > 0, {"uniform": [lo, hi]} or {"log_uniform": [lo, hi]} with 0 < lo ≤ hi'
    if _is_number(value) and value > 0:
        return {"fixed": float(value)}
    if isinstance(value, dict) and len(value) == 1:
        ((kind, bounds),) = value.items()
        if (
            kind in ("uniform", "log_uniform")
            and isinstance(bounds, list)
            and len(bounds) == 2
            and all(_is_number(b) for b in bounds)
            and 0 < bounds[0] <= bounds[1]
        ):
            return {kind: [float(bounds[0]), float(bounds[1])]}
        if kind == "fixed" and _is_number(bounds) and bounds > 0:
            return {"fixed": float(bounds)}
    raise ValidationError(field, short_repr(value), expected)


def real_param_range(param: dict) -> tuple[float, float]:
    """(lo, hi) of a normalised real parameter (see :func:`validate_spec`).

    Parameters
    ----------
    param : dict
        A normalised real parameter (:func:`validate_real_param`).
    """
    ((kind, value),) = param.items()
    return (value, value) if kind == "fixed" else (value[0], value[1])


def draw_real_param(param: dict, rng: np.random.Generator) -> float:
    """One draw of a normalised real parameter (no draw is made for a fixed value).

    Parameters
    ----------
    param : dict
        A normalised real parameter (:func:`validate_real_param`).
    rng : numpy.random.Generator
        The random generator.
    """
    ((kind, value),) = param.items()
    if kind == "fixed":
        return float(value)
    lo, hi = value
    if lo == hi:
        return float(lo)
    if kind == "uniform":
        return float(rng.uniform(lo, hi))
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _matrix_param(
    spec: dict, key: str, field: str, named: dict[str, str], extremes: tuple[str, ...], identity_ok: bool
) -> tuple[Any, int | None]:
    """Normalise A or coupling; returns (normalised value, its dimension or None if random)."""
    value = spec[key]
    names = (["identity"] if identity_ok else []) + sorted(named)
    expected = (
        f"one of {names}, an n x n matrix, or a dict "
        f"{{{' or '.join(repr(e) for e in extremes)}: v, 'scale': s > 0}} for a random matrix"
    )
    if isinstance(value, str):
        if value == "identity" and identity_ok:
            return "identity", None
        if value in named:
            return value, len(_named_matrix(named[value], key))
        raise _bad(field, key, value, expected)
    if isinstance(value, dict):
        extreme = [e for e in extremes if e in value]
        if len(extreme) != 1 or set(value) - {extreme[0], "scale"}:
            raise _bad(field, key, value, expected)
        v, scale = value[extreme[0]], value.get("scale", 1.0)
        if not _is_number(v):
            raise _bad(field, f"{key}.{extreme[0]}", v, "a finite real number")
        if not _is_number(scale) or scale <= 0:
            raise _bad(field, f"{key}.scale", scale, "a finite real number > 0")
        return {extreme[0]: float(v), "scale": float(scale)}, None
    if isinstance(value, list):
        try:
            arr = as_real_matrix(value, f"{field}.{key}")
        except ValidationError:
            raise _bad(field, key, value, expected) from None
        return arr.tolist(), arr.shape[0]
    raise _bad(field, key, value, expected)


def validate_spec(spec: object, field: str = "spec") -> dict[str, Any]:
    """Check a generator spec and return it normalised, with every default filled in.

    Parameters
    ----------
    spec : dict
        A generator spec (see the module docstring for its keys).
    field : str
        Prefix of the field names in error messages (the environments pass ``"scenario"``).

    Returns
    -------
    dict
        Plain JSON types only; ``validate_spec`` of the result returns it unchanged.
        Real parameters (``period``, ``r``) become ``{"fixed": x}``,
        ``{"uniform": [lo, hi]}`` or ``{"log_uniform": [lo, hi]}``; ``num_nodes`` and
        ``weights`` become ranges ``[lo, hi]``.

    Raises
    ------
    ValidationError
        Naming the key, e.g. ``spec.num_nodes: got 1; expected an integer ≥ 2 ...``.

    Examples
    --------
    >>> out = validate_spec({"family": "ring", "num_nodes": [5, 8], "period": {"log_uniform": [0.5, 10]}})
    >>> out["num_nodes"], out["period"], out["gains"]
    ([5, 8], {'log_uniform': [0.5, 10.0]}, [5.0])
    >>> validate_spec({"family": "lattice"})
    Traceback (most recent call last):
    ...
    pin_env.errors.ValidationError: spec.family: got 'lattice'; expected one of ('erdos_renyi', ...
    """
    family, variation = _spec_kinds(spec, field)
    full = {**DEFAULT_SPEC, **_FAMILY_KEYS[family], **_VARIATION_KEYS[variation], **copy.deepcopy(spec)}
    out: dict[str, Any] = {"family": family}
    out["num_nodes"] = _int_or_range(full, "num_nodes", field, 2)
    if out["num_nodes"][1] > MAX_NODES:
        raise _bad(field, "num_nodes", full["num_nodes"], f"at most {MAX_NODES} nodes")
    p = full["num_topologies"]
    if not _is_int(p) or not 1 <= p <= MAX_TOPOLOGIES:
        raise _bad(field, "num_topologies", p, f"an integer in [1, {MAX_TOPOLOGIES}]")
    out["num_topologies"] = p
    out.update(_family_params(full, family, out["num_nodes"][0], field))
    out["directed"] = _flag(full, "directed", field)
    out["variation"] = variation
    out.update(_variation_params(full, variation, field))
    out["weights"] = _weights(full["weights"], field)
    out["dwell"] = _dwell(full["dwell"], p, field)
    out["period"] = _real_param(full, "period", field)
    out["r"] = _real_param(full, "r", field)
    out["A"], dim_a = _matrix_param(full, "A", field, _NAMED_A, ("max_re_eig",), identity_ok=False)
    out["coupling"], dim_c = _matrix_param(
        full, "coupling", field, _NAMED_COUPLING, ("max_re_eig", "min_re_eig"), identity_ok=True
    )
    out["state_dim"] = _state_dim(spec, dim_a, dim_c, field)
    gains = full["gains"]
    if not isinstance(gains, list) or not gains or not all(_is_number(g) and g >= 0 for g in gains):
        raise _bad(field, "gains", gains, "a non-empty list of finite gains ≥ 0")
    out["gains"] = [float(g) for g in gains]
    out["ensure_spanning_tree"] = _flag(full, "ensure_spanning_tree", field)
    attempts = full["max_attempts"]
    if not _is_int(attempts) or not 1 <= attempts <= 10_000:
        raise _bad(field, "max_attempts", attempts, "an integer in [1, 10000]")
    out["max_attempts"] = attempts
    if not isinstance(full["name"], str):
        raise _bad(field, "name", full["name"], "a string")
    out["name"] = full["name"]
    return out


def _spec_kinds(spec: object, field: str) -> tuple[str, str]:
    """(family, variation) of a spec, after checking its keys belong to them."""
    if not isinstance(spec, dict):
        raise ValidationError(field, type(spec).__name__, "a generator spec: a dict with a 'family' key")
    for key in spec:
        if not isinstance(key, str) or key not in _ALL_KEYS:
            raise _bad(field, str(key), "an unknown key", f"only the keys {sorted(_ALL_KEYS)}")
    if "family" not in spec:
        raise ValidationError(f"{field}.family", "nothing (missing)", f"one of {FAMILIES}")
    family = spec["family"]
    if family not in FAMILIES:
        raise _bad(field, "family", family, f"one of {FAMILIES}")
    variation = spec.get("variation", DEFAULT_SPEC["variation"])
    if variation not in VARIATIONS:
        raise _bad(field, "variation", variation, f"one of {VARIATIONS}")
    for owner, table, what in ((family, _FAMILY_KEYS, "family"), (variation, _VARIATION_KEYS, "variation")):
        for other, keys in table.items():
            for key in keys:
                if key in spec and other != owner and key not in table[owner]:
                    raise _bad(field, key, spec[key], f"no {key!r} key: it belongs to {what} {other!r}")
    return family, variation


def _flag(full: dict, key: str, field: str) -> bool:
    if not isinstance(full[key], bool):
        raise _bad(field, key, full[key], "true or false")
    return full[key]


def _probability(full: dict, key: str, field: str, low_open: bool, high_open: bool) -> float:
    """``full[key]`` as a probability in the interval (or [ ... ]) the flags say."""
    q = full[key]
    ok = _is_number(q) and (0 < q if low_open else 0 <= q) and (q < 1 if high_open else q <= 1)
    if not ok:
        interval = ("(" if low_open else "[") + "0, 1" + (")" if high_open else "]")
        raise _bad(field, key, q, f"a probability in {interval}")
    return float(q)


def _family_params(full: dict, family: str, n_lo: int, field: str) -> dict[str, Any]:
    """Check the family's own keys (``n_lo``: the smallest num_nodes)."""
    if family == "erdos_renyi":
        return {"edge_prob": _probability(full, "edge_prob", field, True, False)}
    if family == "barabasi_albert":
        m = full["m"]
        if not _is_int(m) or not 1 <= m < n_lo:
            raise _bad(field, "m", m, f"an integer with 1 ≤ m < the smallest num_nodes ({n_lo})")
        return {"m": m}
    if family == "watts_strogatz":
        k = full["k"]
        if not _is_int(k) or not 2 <= k < n_lo:
            raise _bad(field, "k", k, f"an integer with 2 ≤ k < the smallest num_nodes ({n_lo})")
        return {"k": k, "beta": _probability(full, "beta", field, False, False)}
    return {}


def _variation_params(full: dict, variation: str, field: str) -> dict[str, Any]:
    """Check the variation's own keys."""
    if variation == "dropout":
        return {"dropout_prob": _probability(full, "dropout_prob", field, False, True)}
    if variation == "rewire":
        return {"rewire_prob": _probability(full, "rewire_prob", field, False, False)}
    return {}


def _weights(weights: object, field: str) -> list[float]:
    """``weights`` as a range [lo, hi] (a single weight w is [w, w])."""
    if _is_number(weights) and weights > 0:
        return [float(weights), float(weights)]
    if (
        isinstance(weights, list)
        and len(weights) == 2
        and all(_is_number(w) for w in weights)
        and 0 < weights[0] <= weights[1]
    ):
        return [float(weights[0]), float(weights[1])]
    raise _bad(field, "weights", weights, "a weight > 0 or a range [lo, hi] with 0 < lo ≤ hi")


def _dwell(dwell: object, p: int, field: str) -> object:
    """``dwell`` normalised: "equal", p fractions, or ``{"dirichlet": alpha}``."""
    if dwell == "equal":
        return "equal"
    if isinstance(dwell, dict) and set(dwell) == {"dirichlet"}:
        alpha = dwell["dirichlet"]
        if not _is_number(alpha) or alpha <= 0:
            raise _bad(field, "dwell.dirichlet", alpha, "a concentration > 0")
        return {"dirichlet": float(alpha)}
    if isinstance(dwell, list):
        if len(dwell) != p or not all(_is_number(f) and f > 0 for f in dwell) or abs(sum(dwell) - 1.0) > 1e-9:
            raise _bad(field, "dwell", dwell, f"{p} positive fractions summing to 1 (one per topology)")
        return [float(f) for f in dwell]
    raise _bad(field, "dwell", dwell, '"equal", a list of p fractions or {"dirichlet": alpha}')


def _state_dim(spec: dict, dim_a: int | None, dim_c: int | None, field: str) -> int:
    """n: the spec's ``state_dim`` (checked against the sizes of A and Λ) or the size they give (default 2)."""
    dims = {d for d in (dim_a, dim_c) if d is not None}
    if len(dims) > 1:
        raise _bad(field, "coupling", spec.get("coupling"), f"a {dim_a} x {dim_a} matrix, the size of A")
    if "state_dim" not in spec:
        return dims.pop() if dims else 2
    n = spec["state_dim"]
    if not _is_int(n) or not 1 <= n <= MAX_STATE_DIM or (dims and n not in dims):
        raise _bad(
            field,
            "state_dim",
            n,
            f"an integer in [1, {MAX_STATE_DIM}]{' equal to ' + str(dims.pop()) if dims else ''}",
        )
    return n


def read_json_arg(text: str, field: str) -> Any:
    """Return the JSON value of a command-line argument: inline JSON text or a JSON file's path (not validated).

    Raises :class:`ValidationError` naming ``field`` for text that is neither JSON nor a readable JSON file.

    Parameters
    ----------
    text : str
        The argument.
    field : str
        The field named in error messages.

    Examples
    --------
    >>> read_json_arg('{"mixture": []}', "--spec")
    {'mixture': []}
    """
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        try:
            with open(text, encoding="utf-8") as fh:
                return json.load(fh)
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise ValidationError(field, repr(text)[:80], f"a JSON generator spec or a JSON file ({reason})") from None


def load_spec(text: str, field: str = "spec") -> dict[str, Any]:
    """Return a generator spec from inline JSON text or from a JSON file's path, validated (for command lines).

    Returns the spec as given (not normalised). Raises :class:`ValidationError` naming
    ``field`` for text that is neither JSON nor a readable JSON file, or for a bad spec.

    Parameters
    ----------
    text : str
        The text to parse.
    field : str
        The field named in error messages.

    Examples
    --------
    >>> load_spec('{"family": "ring", "num_nodes": 5}')
    {'family': 'ring', 'num_nodes': 5}
    """
    spec = read_json_arg(text, field)
    validate_spec(spec, field)
    return spec


# --- limits (for observation bounds) -------------------------------------------------------
@dataclass(frozen=True)
class SpecLimits:
    """Bounds that hold for every scenario a spec can generate.

    Parameters
    ----------
    max_nodes, num_topologies, state_dim : int
    weight_max : float
        Largest edge weight.
    period, r : tuple of float
        (lo, hi) of T and of r.
    A_bound, coupling_bound : float
        Largest absolute entry of A and of Λ.
    """

    max_nodes: int
    num_topologies: int
    state_dim: int
    weight_max: float
    period: tuple[float, float]
    r: tuple[float, float]
    A_bound: float
    coupling_bound: float


def _matrix_bound(value: Any, n: int) -> float:
    if value == "identity":
        return 1.0
    if isinstance(value, str):
        which = "A" if value in _NAMED_A else "coupling"
        name = _NAMED_A[value] if which == "A" else _NAMED_COUPLING[value]
        return float(np.abs(np.array(_named_matrix(name, which))).max())
    if isinstance(value, dict):
        extreme = value.get("max_re_eig", value.get("min_re_eig"))
        # |M_ij| ≤ s and |Re λ(M)| ≤ n s (Gershgorin), so |shift| ≤ n s + |v|.
        return (n + 1) * value["scale"] + abs(extreme)
    return float(np.abs(np.asarray(value, dtype=float)).max())


def spec_limits(spec: dict) -> SpecLimits:
    """Bounds on every scenario that ``spec`` (validated) can generate; used for observation spaces.

    Parameters
    ----------
    spec : dict
        A generator spec (see docs/scenario-format.md).
    """
    spec = validate_spec(spec)
    n = spec["state_dim"]
    return SpecLimits(
        max_nodes=spec["num_nodes"][1],
        num_topologies=spec["num_topologies"],
        state_dim=n,
        weight_max=spec["weights"][1],
        period=real_param_range(spec["period"]),
        r=real_param_range(spec["r"]),
        A_bound=_matrix_bound(spec["A"], n),
        coupling_bound=_matrix_bound(spec["coupling"], n),
    )


# --- generation ------------------------------------------------------------------------------
def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(2**32))


@cache
def _pair_table(N: int, directed: bool) -> np.ndarray:
    """Ordered (directed) or unordered pairs of range(N) in lexicographic order, (pairs, 2) (read-only)."""
    pairs = np.array(list((itertools.permutations if directed else itertools.combinations)(range(N), 2)), dtype=np.intp)
    pairs = pairs.reshape(-1, 2)
    pairs.setflags(write=False)
    return pairs


def _gnp_pairs(N: int, prob: float, seed: int, directed: bool) -> np.ndarray:
    """Return the edges (E, 2) of a G(N, p) draw, without building a graph.

    Ordered (directed) or unordered pairs in lexicographic order, each kept when its uniform from
    ``random.Random(seed)`` is below p: the draw ``networkx.gnp_random_graph(N, p, seed=seed,
    directed=directed)`` makes (the tests check that they agree).
    """
    pairs = _pair_table(N, directed)
    if prob >= 1:
        return pairs
    return pairs[_uniform_words(_random_words(seed, len(pairs))) < prob]


def _random_words(seed: int, count: int) -> bytes:
    """Return the 32-bit outputs behind the first ``count`` ``random.Random(seed).random()`` values, as bytes.

    ``getrandbits(64 count)`` draws the same 2 ``count`` outputs of the Mersenne Twister as ``count`` calls of
    ``random()`` (two each), the first output in the least significant 32 bits; one call instead of ``count``.
    """
    if not count:
        return b""
    return random.Random(seed).getrandbits(64 * count).to_bytes(8 * count, "little")


def _uniform_words(words: bytes) -> np.ndarray:
    """Decode ``random.Random.random()`` doubles from its 32-bit outputs (:func:`_random_words`, concatenated).

    ``random()`` is (a >> 5) 2^26 + (b >> 6), over 2^53, of two consecutive outputs a, b: exact in float64,
    so these are the same doubles bit for bit.
    """
    raw = np.frombuffer(words, dtype="<u4").reshape(-1, 2)
    return ((raw[:, 0] >> 5) * 67108864.0 + (raw[:, 1] >> 6)) * (1.0 / 9007199254740992.0)


def _gnp_edges(N: int, prob: float, seed: int, directed: bool) -> list[tuple[int, int]]:
    """:func:`_gnp_pairs` as a list of tuples."""
    return list(map(tuple, _gnp_pairs(N, prob, seed, directed).tolist()))


def _family_graph(spec: dict, N: int, rng: np.random.Generator) -> nx.DiGraph:
    """One draw from the family, as a DiGraph (edge u → v: information flows u → v), nodes relabelled."""
    import networkx as nx  # on first use: it is slow to import (benchmarks/bench_import.py)

    family, directed = spec["family"], spec["directed"]
    if family == "erdos_renyi":
        g = nx.DiGraph() if directed else nx.Graph()
        g.add_nodes_from(range(N))
        g.add_edges_from(_gnp_edges(N, spec["edge_prob"], _seed(rng), directed))
    elif family == "barabasi_albert":
        g = nx.barabasi_albert_graph(N, spec["m"], seed=_seed(rng))
    elif family == "watts_strogatz":
        g = nx.watts_strogatz_graph(N, spec["k"], spec["beta"], seed=_seed(rng))
    elif family == "ring":
        g = nx.cycle_graph(N, create_using=nx.DiGraph if directed else nx.Graph)
    elif family == "star":
        g = nx.star_graph(N - 1)  # node 0 is the hub
        if directed:
            g = nx.DiGraph([(0, leaf) for leaf in range(1, N)])
    else:
        g = nx.complete_graph(N)
    if g.is_directed():
        dg = nx.DiGraph(g)
    else:
        dg = nx.DiGraph()
        dg.add_nodes_from(range(N))
        edges = sorted(tuple(sorted(e)) for e in g.edges())
        if directed:  # barabasi_albert, watts_strogatz: orient each edge one way at random
            flips = rng.random(len(edges)) < 0.5
            dg.add_edges_from((v, u) if f else (u, v) for (u, v), f in zip(edges, flips, strict=True))
        else:
            dg.add_edges_from(edges)
            dg.add_edges_from((v, u) for u, v in edges)
    perm = rng.permutation(N)
    return nx.relabel_nodes(dg, {i: int(perm[i]) for i in range(N)})


def _family_units(spec: dict, N: int, rng: np.random.Generator, ordered: bool = True) -> np.ndarray:
    """``_edge_units(_family_graph(spec, N, rng), directed)`` as an array (E, 2), the same draws.

    erdos_renyi without networkx: the pairs of :func:`_gnp_pairs` relabelled (and sorted, unless
    ``ordered`` is False: for callers to whom the order of the units does not matter) in NumPy.
    """
    directed = spec["directed"]
    if spec["family"] != "erdos_renyi":
        return np.array(_edge_units(_family_graph(spec, N, rng), directed), dtype=np.intp).reshape(-1, 2)
    edges = _gnp_pairs(N, spec["edge_prob"], _seed(rng), directed)
    units = rng.permutation(N)[edges]
    if not ordered:
        return units
    if not directed:
        units.sort(axis=1)
    return units[np.argsort(units[:, 0] * N + units[:, 1])]  # distinct keys: lexicographic order of (u, v)


def _edge_units(g: nx.DiGraph, directed: bool) -> list[tuple[int, int]]:
    """Edges as the units that are dropped, rewired or weighted: arcs, or undirected pairs u < v."""
    if directed:
        return sorted(g.edges())
    return sorted({(min(u, v), max(u, v)) for u, v in g.edges()})


def _to_adjacency(units: np.ndarray, weights: np.ndarray, N: int, directed: bool, out: np.ndarray) -> None:
    """out[v, u] = w for a unit u → v of ``units`` (E, 2) (v listens to u); both ways for undirected units."""
    u, v = units[:, 0], units[:, 1]
    out[v, u] = weights
    if not directed:
        out[u, v] = weights


def _rewire(
    units: list[tuple[int, int]], N: int, prob: float, directed: bool, rng: np.random.Generator
) -> list[tuple[int, int]]:
    present = set(units) if directed else set(units) | {(v, u) for u, v in units}
    out = []
    moves = rng.random(len(units)) < prob
    for (u, v), move in zip(units, moves, strict=True):
        if move:
            choices = [w for w in range(N) if w != u and (u, w) not in present]
            if choices:
                w = int(choices[int(rng.integers(len(choices)))])
                present.discard((u, v))
                present.add((u, w))
                if not directed:
                    present.discard((v, u))
                    present.add((w, u))
                v = w
        out.append((u, v) if directed else (min(u, v), max(u, v)))
    return out


def _independent_gnp(
    N: int, p: int, prob: float, directed: bool, weight: float, rng: np.random.Generator
) -> np.ndarray:
    """Draw p independent erdos_renyi graphs, equal weights, (p, N, N): :func:`_family_units` + :func:`_to_adjacency`.

    The same draws in the same order (:func:`_gnp_draws`); the uniforms of all p topologies are decoded, compared
    and scattered at once (:func:`_gnp_adjacency`).
    """
    perms, words = _gnp_draws(N, p, prob, directed, rng)
    return _gnp_adjacency(perms[None], words, prob, directed, weight)[0]


def _gnp_draws(N: int, p: int, prob: float, directed: bool, rng: np.random.Generator) -> tuple[np.ndarray, bytes]:
    """Draw what p independent erdos_renyi graphs take from ``rng``: relabellings (p, N) and the random words.

    Per topology, in order: the seed of its ``random.Random`` (whose outputs for the pairs are the words,
    :func:`_random_words`; none when prob ≥ 1), then the relabelling permutation.
    """
    count = len(_pair_table(N, directed))
    perms = np.empty((p, N), dtype=np.intp)
    words = []
    for k in range(p):
        seed = _seed(rng)
        if prob < 1:
            words.append(_random_words(seed, count))
        perms[k] = rng.permutation(N)
    return perms, b"".join(words)


def _gnp_adjacency(perms: np.ndarray, words: bytes, prob: float, directed: bool, weight: float) -> np.ndarray:
    """Adjacency (S, p, N, N) of S :func:`_gnp_draws` results (relabellings stacked (S, p, N), words joined)."""
    S, p, N = perms.shape
    pairs = _pair_table(N, directed)
    if prob < 1:
        keep = (_uniform_words(words) < prob).reshape(S, p, len(pairs))
    else:
        keep = np.ones((S, p, len(pairs)), dtype=bool)
    system, topology, pair = np.nonzero(keep)
    units = perms[system[:, None], topology[:, None], pairs[pair]]  # (E, 2): the relabelled (u, v) of each kept pair
    adjs = np.zeros((S, p, N, N))
    adjs[system, topology, units[:, 1], units[:, 0]] = weight  # v listens to u
    if not directed:
        adjs[system, topology, units[:, 0], units[:, 1]] = weight
    return adjs


def _draw_topologies(spec: dict, N: int, rng: np.random.Generator) -> np.ndarray:
    p, directed = spec["num_topologies"], spec["directed"]
    variation = spec["variation"]
    lo, hi = spec["weights"]
    if variation == "independent" and lo == hi and spec["family"] == "erdos_renyi":
        return _independent_gnp(N, p, spec["edge_prob"], directed, lo, rng)
    if variation == "independent":  # equal weights: the adjacency does not depend on the order of the units
        unit_lists = [_family_units(spec, N, rng, ordered=lo != hi) for _ in range(p)]
    else:
        base = _family_units(spec, N, rng)
        unit_lists = []
        for _ in range(p):
            if variation == "dropout":
                keep = rng.random(len(base)) >= spec["dropout_prob"]
                unit_lists.append(base[keep])
            else:
                rewired = _rewire(list(map(tuple, base.tolist())), N, spec["rewire_prob"], directed, rng)
                unit_lists.append(np.array(rewired, dtype=np.intp).reshape(-1, 2))
    adjs = np.zeros((p, N, N))
    for units, out in zip(unit_lists, adjs, strict=True):
        w = lo if lo == hi else rng.uniform(lo, hi, len(units))
        _to_adjacency(units, w, N, directed, out)
    return adjs


_VALIDATED: dict[str, dict[str, Any]] = {}


def _validated(spec: object) -> dict[str, Any]:
    """:func:`validate_spec` of ``spec``, memoised on its ``repr`` (a batch of draws validates once; read-only).

    Only specs that pass are kept; they hold plain JSON types only, whose repr is exact (it tells 1 from 1.0
    and a list from a tuple), so two specs share an entry only if validate_spec sees them alike.
    """
    key = repr(spec)
    out = _VALIDATED.get(key)
    if out is None:
        out = validate_spec(spec)
        if len(_VALIDATED) >= 64:
            _VALIDATED.clear()
        _VALIDATED[key] = out
    return out


@cache
def _named_matrix(name: str, which: str) -> tuple[tuple[float, ...], ...]:
    system = load_scenario(name).system
    return tuple(map(tuple, (system.A if which == "A" else system.coupling).tolist()))


def _draw_matrix(value: Any, n: int, rng: np.random.Generator, which: str) -> np.ndarray:
    if value == "identity":
        return np.eye(n)
    if isinstance(value, str):
        name = _NAMED_A[value] if which == "A" else _NAMED_COUPLING[value]
        return np.array(_named_matrix(name, which))
    if isinstance(value, dict):
        s = value["scale"]
        M = rng.uniform(-s, s, (n, n))
        re = np.linalg.eigvals(M).real
        if "max_re_eig" in value:
            return M - (re.max() - value["max_re_eig"]) * np.eye(n)
        return M - (re.min() - value["min_re_eig"]) * np.eye(n)
    return np.array(value, dtype=float)


def generate_scenario(spec: dict, rng: np.random.Generator) -> Scenario:
    """Draw one scenario from a generator spec.

    Parameters
    ----------
    spec : dict
        A generator spec (validated here; see the module docstring).
    rng : numpy.random.Generator
        The only source of randomness: the same state gives the same scenario.

    Returns
    -------
    Scenario
        With the drawn period and the spec's gain grid.

    Raises
    ------
    ValidationError
        On a bad spec.
    PinEnvError
        If ``ensure_spanning_tree`` and no draw satisfied Assumption 1 within
        ``max_attempts``.

    Examples
    --------
    >>> sc = generate_scenario({"family": "star", "num_nodes": 5, "num_topologies": 2},
    ...                        np.random.default_rng(1))
    >>> sc.system.adjacency.sum(axis=(1, 2)).tolist()  # an out-star has N - 1 edges
    [4.0, 4.0]
    """
    if not isinstance(rng, np.random.Generator):
        raise ValidationError("rng", type(rng).__name__, "a numpy.random.Generator")
    return _draw_scenario(_validated(spec), rng)


def generate_scenarios(spec: dict, rngs: Iterable[np.random.Generator]) -> list[Scenario]:
    """Draw one scenario per generator, the spec validated once.

    Scenario j is exactly ``generate_scenario(spec, rngs[j])``; a batch saves the spec's
    validation look-up (about 20 µs a scenario).

    Parameters
    ----------
    spec : dict
        A generator spec (validated here; see the module docstring).
    rngs : iterable of numpy.random.Generator
        One generator per scenario.

    Returns
    -------
    list of Scenario

    Raises
    ------
    ValidationError
        On a bad spec or an ``rngs`` item that is not a Generator.
    PinEnvError
        As :func:`generate_scenario`.

    Examples
    --------
    >>> spec = {"family": "ring", "num_nodes": 4, "num_topologies": 1}
    >>> [sc.system.num_nodes for sc in generate_scenarios(spec, [np.random.default_rng(i) for i in range(3)])]
    [4, 4, 4]
    """
    full = _validated(spec)
    return [_draw_scenario(full, rng) for rng in rngs]


class ScenarioDraw(NamedTuple):
    r"""The arrays of one drawn scenario, as its :class:`~pin_env.scenarios.io.Scenario` would hold them.

    :func:`scenario_from_draw` turns it into that Scenario (validated); :func:`generate_draws`
    returns these for callers that only need the arrays (labelled datasets).

    Parameters
    ----------
    adjacency : numpy.ndarray, shape (p, N, N)
        ``adjacency[k, i, j] > 0``: i listens to j in topology k.
    laplacians : numpy.ndarray, shape (p, N, N)
        :math:`L_k = \operatorname{diag}(\mathrm{Adj}_k \mathbf 1) - \mathrm{Adj}_k`.
    dwell : numpy.ndarray, shape (p,)
        Dwell fractions :math:`f_k`.
    period : float
        T.
    r : float
        Coupling strength.
    A : numpy.ndarray, shape (n, n)
        Node dynamics.
    coupling : numpy.ndarray, shape (n, n)
        Inner coupling Λ.
    gains : tuple of float
        The gain grid.
    name : str
        The spec's name.
    """

    adjacency: np.ndarray
    laplacians: np.ndarray
    dwell: np.ndarray
    period: float
    r: float
    A: np.ndarray
    coupling: np.ndarray
    gains: tuple[float, ...]
    name: str


def generate_draws(spec: dict, rngs: Iterable[np.random.Generator]) -> list[ScenarioDraw]:
    """Draw one scenario per generator as arrays: ``scenario_from_draw(d)`` is ``generate_scenario(spec, rng)``.

    The same draws as :func:`generate_scenarios`, without building (and validating) a
    :class:`~pin_env.core.system.SwitchedSystem` per scenario: the generator's output is
    valid by construction, and callers that only need the arrays (``pin-env label``) save
    that time.

    Parameters
    ----------
    spec : dict
        A generator spec (validated here).
    rngs : iterable of numpy.random.Generator
        One generator per scenario.

    Returns
    -------
    list of ScenarioDraw

    Raises
    ------
    ValidationError, PinEnvError
        As :func:`generate_scenarios`.

    Examples
    --------
    >>> spec = {"family": "ring", "num_nodes": 4, "num_topologies": 2}
    >>> draw = generate_draws(spec, [np.random.default_rng(3)])[0]
    >>> draw.laplacians.shape, scenario_from_draw(draw) == generate_scenario(spec, np.random.default_rng(3))
    ((2, 4, 4), True)
    """
    full = _validated(spec)
    gains = check_gains(full["gains"])
    rngs = list(rngs)
    lo, hi = full["weights"]
    if not (full["family"] == "erdos_renyi" and full["variation"] == "independent" and lo == hi):
        return [_draw_arrays(full, rng, gains) for rng in rngs]
    # erdos_renyi with equal weights: every scenario's first draw of the topologies is decoded in one batch per N
    # (each scenario has its own generator, so drawing them scenario by scenario first changes no stream)
    for rng in rngs:
        _check_rng(rng)
    p, prob, directed = full["num_topologies"], full["edge_prob"], full["directed"]
    sizes = [_draw_num_nodes(full, rng) for rng in rngs]
    parts = [_gnp_draws(N, p, prob, directed, rng) for N, rng in zip(sizes, rngs, strict=True)]
    first: list[np.ndarray | None] = [None] * len(rngs)
    for N in set(sizes):
        members = [i for i, size in enumerate(sizes) if size == N]
        perms = np.stack([parts[i][0] for i in members])
        adjs = _gnp_adjacency(perms, b"".join(parts[i][1] for i in members), prob, directed, lo)
        for i, adj in zip(members, adjs, strict=True):
            first[i] = adj
    return [_draw_arrays(full, rng, gains, N, adj) for rng, N, adj in zip(rngs, sizes, first, strict=True)]


def scenario_from_draw(draw: ScenarioDraw) -> Scenario:
    """Build the validated :class:`~pin_env.scenarios.io.Scenario` of a :func:`generate_draws` result.

    Parameters
    ----------
    draw : ScenarioDraw
        One draw.
    """
    system = SwitchedSystem(
        draw.A, draw.coupling, draw.r, draw.laplacians, dwell=draw.dwell, name=draw.name, check_assumption=False
    )
    return Scenario(system=system, period=draw.period, gains=draw.gains, name=draw.name)


def _draw_scenario(spec: dict[str, Any], rng: np.random.Generator) -> Scenario:
    """:func:`generate_scenario` of a validated spec."""
    return scenario_from_draw(_draw_arrays(spec, rng, tuple(spec["gains"])))


def _check_rng(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        raise ValidationError("rng", type(rng).__name__, "a numpy.random.Generator")


def _draw_num_nodes(spec: dict[str, Any], rng: np.random.Generator) -> int:
    lo, hi = spec["num_nodes"]
    return lo if lo == hi else int(rng.integers(lo, hi + 1))


def _draw_arrays(
    spec: dict[str, Any],
    rng: np.random.Generator,
    gains: tuple[float, ...],
    N: int | None = None,
    first: np.ndarray | None = None,
) -> ScenarioDraw:
    """Draw what :func:`generate_scenario` draws from a validated spec, as arrays (see the module notes).

    ``N`` and ``first`` (the first draw of the topologies) when the caller has drawn them from ``rng`` already.
    """
    if N is None:
        _check_rng(rng)
        N = _draw_num_nodes(spec, rng)
    p = spec["num_topologies"]
    # Assumption 1 is about the average graph; with positive dwell its edges are the union's.
    for attempt in range(spec["max_attempts"]):
        adjs = first if attempt == 0 and first is not None else _draw_topologies(spec, N, rng)
        if not spec["ensure_spanning_tree"] or has_spanning_tree(adjs.sum(axis=0)):
            break
    else:
        raise PinEnvError(
            f"generator spec {spec['name']!r} ({spec['family']}, N={N}, p={p}): no draw in "
            f"{spec['max_attempts']} attempts had an average graph with a directed spanning tree "
            "(the paper's Assumption 1); use denser graphs, more topologies, a larger max_attempts, "
            "or ensure_spanning_tree: false"
        )
    dwell = spec["dwell"]
    if dwell == "equal":
        fractions = None
    elif isinstance(dwell, dict):
        fractions = rng.dirichlet(np.full(p, dwell["dirichlet"]))
        fractions = np.maximum(fractions, 1e-12)
        fractions = fractions / fractions.sum()
    else:
        fractions = np.array(dwell)
    period = draw_real_param(spec["period"], rng)
    r = draw_real_param(spec["r"], rng)
    n = spec["state_dim"]
    A = _draw_matrix(spec["A"], n, rng, "A")
    coupling = _draw_matrix(spec["coupling"], n, rng, "coupling")
    laplacians = np.subtract(0.0, adjs)  # L_k = diag(Adj_k 1) - Adj_k, as from_adjacency builds it
    laplacians.reshape(p, N * N)[:, :: N + 1] = adjs.sum(axis=2)
    return ScenarioDraw(
        adjacency=adjs,
        laplacians=laplacians,
        dwell=check_dwell(fractions, p),
        period=float(period),
        r=float(r),
        A=np.asarray(A, dtype=float),
        coupling=np.asarray(coupling, dtype=float),
        gains=gains,
        name=spec["name"],
    )
