"""The scenario distributions of the switching-graph models: training mixtures and held-out sets.

The one source of truth for ``gnn-n10`` and ``gnn-mixed`` (labels, pretraining, PPO and the results
tables). Mean degree is held fixed across N (Erdős–Rényi edge probability 3 / (N − 1): about 3 neighbours;
Barabási–Albert m = 2; Watts–Strogatz k = 4). A coupling Λ with an eigenvalue of negative real part
(``{"min_re_eig": -0.3, "scale": 1.0}``) reverses the gain order, so in ``gnn-mixed`` the gain is a real
decision (the share of scenarios whose best gain is not the largest is stated per set in docs/results.md).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EVAL_SETS",
    "MEAN_DEGREE",
    "N10_SPEC",
    "er_spec",
    "mixed_focus_mixture",
    "mixed_large_mixture",
    "mixed_mixture",
    "mixed_coupled_mixture",
    "er_large_mixture",
    "er_coupled_mixture",
]

MEAN_DEGREE = 3.0
PERIOD = {"uniform": [0.5, 8.0]}
GAINS = [1.0, 5.0, 10.0]
#: ppo-scorer-n10's distribution (the issue's gnn-n10 target).
N10_SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 10,
    "num_topologies": 4,
    "edge_prob": 0.3,
    "directed": True,
    "period": PERIOD,
    "gains": GAINS,
}
REVERSING = {"min_re_eig": -0.3, "scale": 1.0}
POSITIVE = {"min_re_eig": 0.5, "scale": 1.0}


def er_spec(N: int, directed: bool = True, **extra) -> dict:
    """Erdős–Rényi at mean degree :data:`MEAN_DEGREE` (edge probability 3 / (N − 1), at most 0.6)."""
    return {
        "family": "erdos_renyi",
        "num_nodes": N,
        "num_topologies": 4,
        "edge_prob": round(min(0.6, MEAN_DEGREE / (N - 1)), 6),
        "directed": directed,
        "period": PERIOD,
        "gains": GAINS,
        **extra,
    }


def _family(kind: str, N: int) -> dict:
    if kind == "er_directed":
        return er_spec(N, True)
    if kind == "er_undirected":
        return er_spec(N, False)
    if kind == "barabasi_albert":
        return {"family": "barabasi_albert", "num_nodes": N, "m": 2, "directed": True, "period": PERIOD, "gains": GAINS}
    return {
        "family": "watts_strogatz",
        "num_nodes": N,
        "k": 4,
        "beta": 0.2,
        "directed": True,
        "period": PERIOD,
        "gains": GAINS,
    }


_KINDS = ("er_directed", "er_undirected", "barabasi_albert", "watts_strogatz")


def _draw_mixture(count: int, seed: int, nodes: tuple[int, int], topologies: tuple[int, int], couplings: tuple) -> dict:
    """Draw ``count`` specs of the gnn-mixed families.

    Family uniform over the four kinds, N and p uniform in the closed ranges, equal or Dirichlet(2) dwell, Λ
    uniform over ``couplings`` (repeat an entry to weight it).
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        spec = _family(_KINDS[rng.integers(4)], int(rng.integers(nodes[0], nodes[1] + 1)))
        spec["num_topologies"] = int(rng.integers(topologies[0], topologies[1] + 1))
        spec["dwell"] = "equal" if rng.random() < 0.5 else {"dirichlet": 2.0}
        spec["coupling"] = couplings[rng.integers(len(couplings))]
        out.append(spec)
    return {"mixture": out}


def mixed_mixture(count: int = 240, seed: int = 13) -> dict:
    """Draw the ``{"mixture": [...]}`` of ``count`` generator specs of gnn-mixed.

    Family (directed / undirected ER, BA, WS), N ∈ {6..30}, p ∈ {2..6}, equal or Dirichlet(2) dwell,
    Λ = I (half), reversing or positive random Λ.
    """
    return _draw_mixture(count, seed, (6, 30), (2, 6), ("identity", "identity", REVERSING, POSITIVE))


def mixed_focus_mixture(count: int = 240, seed: int = 14) -> dict:
    """Draw the extra labels of gnn-mixed: the same families, weighted to the harder parts of the mix.

    Family (directed / undirected ER, BA, WS) uniform, N ∈ {10..30}, p ∈ {3..6}, equal or Dirichlet(2)
    dwell, Λ = I (a quarter), reversing Λ (three eighths) or positive Λ (three eighths). gnn-mixed's
    second label set (its labels are those of :func:`mixed_mixture` plus these).
    """
    couplings = ("identity", "identity", REVERSING, REVERSING, REVERSING, POSITIVE, POSITIVE, POSITIVE)
    return _draw_mixture(count, seed, (10, 30), (3, 6), couplings)


def mixed_large_mixture(count: int = 240, seed: int = 15) -> dict:
    """Draw gnn-mixed's labels at large N: the distribution of :func:`mixed_mixture` at N ∈ {40..100}.

    Family (directed / undirected ER, BA, WS), p ∈ {2..6}, equal or Dirichlet(2) dwell, Λ = I (half),
    reversing or positive random Λ; mean degree fixed as everywhere (labels cost about 0.1 s at N = 50 and
    0.8 s at N = 100 on one core).
    """
    return _draw_mixture(count, seed, (40, 100), (2, 6), ("identity", "identity", REVERSING, POSITIVE))


def mixed_coupled_mixture(count: int = 240, seed: int = 17) -> dict:
    """Draw gnn-mixed's labels weighted to non-identity Λ: the families of :func:`mixed_mixture`, N ∈ {6..30}.

    Family (directed / undirected ER, BA, WS) uniform, p ∈ {2..6}, equal or Dirichlet(2) dwell, positive Λ
    (half), reversing Λ (a third) or Λ = I (a sixth). Issue 13j's extra labels (the positive and reversing
    held-out sets are where gnn-mixed is furthest from its targets).
    """
    couplings = (POSITIVE, POSITIVE, POSITIVE, REVERSING, REVERSING, "identity")
    return _draw_mixture(count, seed, (6, 30), (2, 6), couplings)


def er_large_mixture(count: int = 51, seed: int = 18, nodes: tuple[int, int] = (50, 100)) -> dict:
    """Draw directed Erdős–Rényi specs at large N: Λ = I, p = 4, equal dwell, N uniform in ``nodes``.

    The distribution of the N = 50 / 100 held-out sets between and around them (mean degree fixed as
    everywhere); not their seeds.
    """
    rng = np.random.default_rng(seed)
    return {"mixture": [er_spec(int(rng.integers(nodes[0], nodes[1] + 1)), True) for _ in range(count)]}


def er_coupled_mixture(count: int = 60, seed: int = 19, nodes: tuple[int, int] = (8, 14)) -> dict:
    """Draw directed Erdős–Rényi specs with non-identity Λ: N uniform in ``nodes``, p ∈ {3, 4, 5}, equal dwell.

    Positive Λ (two thirds) or reversing Λ (a third): the distribution of the two non-identity-Λ held-out sets
    around their N and p (mean degree fixed), not their seeds.
    """
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        spec = er_spec(int(rng.integers(nodes[0], nodes[1] + 1)), True)
        spec["num_topologies"] = int(rng.integers(3, 6))
        spec["coupling"] = (POSITIVE, POSITIVE, REVERSING)[rng.integers(3)]
        out.append(spec)
    return {"mixture": out}


#: Held-out sets of the results tables (name → spec); seeds differ from every training seed.
EVAL_SETS = {
    "er-directed-n10": er_spec(10, True),
    "er-undirected-n10": er_spec(10, False),
    "ba-n20": _family("barabasi_albert", 20) | {"num_topologies": 4},
    "ws-n20": _family("watts_strogatz", 20) | {"num_topologies": 4},
    "p3": er_spec(12, True) | {"num_topologies": 3},
    "p6": er_spec(12, True) | {"num_topologies": 6},
    "dirichlet-dwell": er_spec(15, True) | {"dwell": {"dirichlet": 2.0}},
    "reversing-coupling": er_spec(10, True) | {"coupling": REVERSING},
    "positive-coupling": er_spec(10, True) | {"coupling": POSITIVE},
    "er-n50": er_spec(50, True),
    "er-n100": er_spec(100, True),
}
