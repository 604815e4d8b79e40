"""The scenario generator: specs, validation, families, variations, Assumption 1, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pin_env.core.system import SwitchedSystem, has_spanning_tree
from pin_env.errors import PinEnvError, ValidationError
from pin_env.scenarios import FAMILIES, generate_scenario, load_scenario, spec_limits, validate_spec
from pin_env.scenarios.generate import generate_scenarios, validate_real_param


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def edges(adj: np.ndarray) -> set[tuple[int, int]]:
    """(i, j) pairs with adj[i, j] > 0: i listens to j."""
    return {(int(i), int(j)) for i, j in zip(*np.nonzero(adj), strict=True)}


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("directed", [True, False])
def test_every_family_generates_a_valid_scenario(family, directed):
    spec = {"family": family, "num_nodes": 7, "num_topologies": 3, "directed": directed}
    sc = generate_scenario(spec, rng(1))
    s = sc.system
    assert (s.num_nodes, s.num_topologies, s.state_dim) == (7, 3, 2)
    assert s.has_spanning_tree()
    assert np.all(np.diagonal(s.adjacency, axis1=1, axis2=2) == 0)
    if not directed:
        assert np.array_equal(s.adjacency, s.adjacency.transpose(0, 2, 1))
    assert sc.period == 6.0 and sc.gains == (5.0,)
    np.testing.assert_array_equal(s.A, load_scenario("paper-system-1").system.A)
    np.testing.assert_array_equal(s.coupling, np.eye(2))


def test_same_generator_state_same_scenario_and_different_seeds_differ():
    spec = {
        "family": "erdos_renyi",
        "num_nodes": [5, 9],
        "period": {"log_uniform": [0.5, 10]},
        "weights": [0.5, 2.0],
        "A": {"max_re_eig": 0.3},
        "dwell": {"dirichlet": 2.0},
    }
    a, b = generate_scenario(spec, rng(3)), generate_scenario(spec, rng(3))
    assert a == b and a.period == b.period
    c = generate_scenario(spec, rng(4))
    assert not (a == c and a.period == c.period)


def test_num_nodes_range_and_period_distributions():
    spec = {
        "family": "erdos_renyi",
        "num_nodes": [4, 6],
        "edge_prob": 0.6,
        "num_topologies": 2,
        "period": {"log_uniform": [0.1, 10.0]},
        "r": {"uniform": [0.5, 1.5]},
    }
    g = rng(5)
    draws = [generate_scenario(spec, g) for _ in range(60)]
    assert {d.system.num_nodes for d in draws} == {4, 5, 6}
    periods = np.array([d.period for d in draws])
    assert np.all((periods >= 0.1) & (periods <= 10.0))
    # log-uniform: ln T is uniform on [ln 0.1, ln 10], centred on 0, far from the uniform's centre 5.05
    assert abs(np.mean(np.log(periods))) < 0.8
    rs = np.array([d.system.r for d in draws])
    assert np.all((rs >= 0.5) & (rs <= 1.5)) and rs.std() > 0.1


def test_weights_fixed_and_range():
    fixed = generate_scenario({"family": "complete", "num_nodes": 4, "weights": 2.5}, rng())
    assert set(np.unique(fixed.system.adjacency)) == {0.0, 2.5}
    ranged = generate_scenario({"family": "complete", "num_nodes": 5, "weights": [0.5, 1.5], "directed": False}, rng())
    w = ranged.system.adjacency[ranged.system.adjacency > 0]
    assert w.min() >= 0.5 and w.max() <= 1.5 and w.std() > 0
    assert np.array_equal(ranged.system.adjacency, ranged.system.adjacency.transpose(0, 2, 1))


def test_directed_ring_and_star_structure():
    ring = generate_scenario({"family": "ring", "num_nodes": 6, "num_topologies": 2}, rng(2)).system
    for adj in ring.adjacency:
        assert np.all(adj.sum(axis=1) == 1) and np.all(adj.sum(axis=0) == 1)  # a directed cycle
    star = generate_scenario({"family": "star", "num_nodes": 6, "num_topologies": 3}, rng(2)).system
    for adj in star.adjacency:
        hub = int(np.argmax(adj.sum(axis=0)))  # the hub is listened to by every leaf
        assert adj[:, hub].sum() == 5 and adj.sum() == 5 and adj[hub].sum() == 0


def test_dropout_keeps_subsets_of_one_base_graph():
    spec = {
        "family": "erdos_renyi",
        "num_nodes": 8,
        "edge_prob": 0.5,
        "num_topologies": 4,
        "variation": "dropout",
        "dropout_prob": 0.4,
    }
    s = generate_scenario(spec, rng(7)).system
    union = set().union(*(edges(a) for a in s.adjacency))
    assert all(edges(a) <= union for a in s.adjacency)
    assert len({frozenset(edges(a)) for a in s.adjacency}) > 1
    same = generate_scenario(dict(spec, dropout_prob=0.0), rng(7)).system
    assert all(np.array_equal(a, same.adjacency[0]) for a in same.adjacency)


def test_rewiring_preserves_edge_counts_and_out_neighbour_counts():
    spec = {
        "family": "watts_strogatz",
        "num_nodes": 10,
        "k": 4,
        "beta": 0.0,
        "num_topologies": 3,
        "variation": "rewire",
        "rewire_prob": 0.5,
        "directed": True,
    }
    s = generate_scenario(spec, rng(8)).system
    # a rewired arc u -> v becomes u -> w: every node keeps its number of listeners
    counts = [(a > 0).sum(axis=0) for a in s.adjacency]
    assert all(np.array_equal(c, counts[0]) for c in counts)
    assert len({frozenset(edges(a)) for a in s.adjacency}) > 1
    undirected = generate_scenario(dict(spec, directed=False), rng(8)).system
    sizes = {int((a > 0).sum()) for a in undirected.adjacency}
    assert sizes == {40}  # 20 undirected edges, both ways


@pytest.mark.parametrize("family,key,value", [("barabasi_albert", "m", 3), ("watts_strogatz", "k", 2)])
def test_family_parameters_are_used(family, key, value):
    s = generate_scenario({"family": family, "num_nodes": 9, key: value, "directed": False}, rng()).system
    if family == "barabasi_albert":  # (N - m) new nodes bring m edges each
        assert (s.adjacency[0] > 0).sum() == 2 * (9 - 3) * 3
    else:
        assert (s.adjacency[0] > 0).sum() == 9 * 2  # k = 2: a ring, N edges, both ways


def test_random_A_and_coupling_hit_the_requested_eigenvalues():
    spec = {
        "family": "ring",
        "num_nodes": 4,
        "A": {"max_re_eig": -0.25, "scale": 2.0},
        "coupling": {"min_re_eig": 0.5},
        "state_dim": 3,
    }
    g = rng(9)
    for _ in range(5):
        s = generate_scenario(spec, g).system
        assert s.state_dim == 3
        assert math.isclose(np.linalg.eigvals(s.A).real.max(), -0.25, abs_tol=1e-9)
        assert math.isclose(np.linalg.eigvals(s.coupling).real.min(), 0.5, abs_tol=1e-9)


def test_named_and_explicit_matrices():
    s = generate_scenario(
        {"family": "ring", "num_nodes": 4, "A": "paper-system-2", "coupling": "paper-threshold"}, rng()
    ).system
    np.testing.assert_array_equal(s.A, load_scenario("paper-system-2").system.A)
    np.testing.assert_array_equal(s.coupling, load_scenario("paper-threshold-example").system.coupling)
    s = generate_scenario({"family": "ring", "num_nodes": 3, "A": [[0.1]], "coupling": [[2.0]]}, rng()).system
    assert s.A.tolist() == [[0.1]] and s.coupling.tolist() == [[2.0]]


def test_assumption_1_is_ensured_by_redrawing():
    spec = {"family": "erdos_renyi", "num_nodes": 8, "edge_prob": 0.08, "num_topologies": 2, "max_attempts": 1000}
    g = rng(10)
    for _ in range(10):
        assert generate_scenario(spec, g).system.has_spanning_tree()


def test_assumption_1_failure_is_a_clear_error_and_can_be_switched_off():
    spec = {"family": "erdos_renyi", "num_nodes": 12, "edge_prob": 0.01, "num_topologies": 1, "max_attempts": 3}
    with pytest.raises(PinEnvError, match="Assumption 1.*3 attempts|3 attempts.*Assumption 1"):
        generate_scenario(spec, rng())
    sc = generate_scenario(dict(spec, ensure_spanning_tree=False), rng())  # no AssumptionWarning either
    assert not has_spanning_tree(sc.system.adjacency.sum(axis=0))


@pytest.mark.parametrize(
    "spec,key",
    [
        ({"num_nodes": 5}, "spec.family"),
        ({"family": "lattice"}, "spec.family"),
        ({"family": "ring", "num_nodes": 1}, "spec.num_nodes"),
        ({"family": "ring", "num_nodes": [6, 4]}, "spec.num_nodes"),
        ({"family": "ring", "num_nodes": 4.0}, "spec.num_nodes"),
        ({"family": "ring", "num_topologies": 0}, "spec.num_topologies"),
        ({"family": "ring", "colour": "red"}, "spec.colour"),
        ({"family": "ring", "edge_prob": 0.3}, "spec.edge_prob"),
        ({"family": "erdos_renyi", "edge_prob": 1.5}, "spec.edge_prob"),
        ({"family": "barabasi_albert", "num_nodes": 4, "m": 4}, "spec.m"),
        ({"family": "watts_strogatz", "k": 1}, "spec.k"),
        ({"family": "watts_strogatz", "beta": -0.1}, "spec.beta"),
        ({"family": "ring", "directed": "yes"}, "spec.directed"),
        ({"family": "ring", "variation": "shuffle"}, "spec.variation"),
        ({"family": "ring", "dropout_prob": 0.2}, "spec.dropout_prob"),
        ({"family": "ring", "variation": "dropout", "dropout_prob": 1.0}, "spec.dropout_prob"),
        ({"family": "ring", "variation": "rewire", "rewire_prob": 2}, "spec.rewire_prob"),
        ({"family": "ring", "weights": 0}, "spec.weights"),
        ({"family": "ring", "weights": [2, 1]}, "spec.weights"),
        ({"family": "ring", "dwell": [0.5, 0.6, 0.1, 0.1]}, "spec.dwell"),
        ({"family": "ring", "dwell": {"dirichlet": 0}}, "spec.dwell.dirichlet"),
        ({"family": "ring", "period": -1}, "spec.period"),
        ({"family": "ring", "period": {"normal": [1, 2]}}, "spec.period"),
        ({"family": "ring", "r": {"uniform": [2, 1]}}, "spec.r"),
        ({"family": "ring", "A": "identity"}, "spec.A"),
        ({"family": "ring", "A": {"max_re_eig": "big"}}, "spec.A.max_re_eig"),
        ({"family": "ring", "A": {"max_re_eig": 0.1, "scale": 0}}, "spec.A.scale"),
        ({"family": "ring", "A": [[1, 2]]}, "spec.A"),
        ({"family": "ring", "coupling": [[1.0]]}, "spec.coupling"),
        ({"family": "ring", "state_dim": 3}, "spec.state_dim"),
        ({"family": "ring", "gains": []}, "spec.gains"),
        ({"family": "ring", "gains": [-1]}, "spec.gains"),
        ({"family": "ring", "ensure_spanning_tree": 1}, "spec.ensure_spanning_tree"),
        ({"family": "ring", "max_attempts": 0}, "spec.max_attempts"),
        ({"family": "ring", "name": 3}, "spec.name"),
    ],
)
def test_bad_specs_name_the_key(spec, key):
    with pytest.raises(ValidationError) as err:
        validate_spec(spec)
    assert err.value.field == key, str(err.value)
    assert str(err.value).startswith(f"{key}: got ")


def test_validate_is_idempotent_and_plain_json():
    import json

    spec = {
        "family": "watts_strogatz",
        "num_nodes": [6, 9],
        "k": 2,
        "variation": "rewire",
        "period": {"uniform": [1, 3]},
        "A": {"max_re_eig": 0.1},
        "coupling": "paper-threshold",
        "weights": [1, 2],
        "dwell": [0.5, 0.25, 0.125, 0.125],
    }
    out = validate_spec(spec)
    assert validate_spec(out) == out
    assert json.loads(json.dumps(out)) == out
    assert out["num_nodes"] == [6, 9] and out["rewire_prob"] == 0.2 and out["state_dim"] == 2
    assert validate_real_param(out["period"], "period") == {"uniform": [1.0, 3.0]}


def test_spec_limits_bound_every_generated_scenario():
    spec = {
        "family": "erdos_renyi",
        "num_nodes": [3, 7],
        "weights": [0.2, 3.0],
        "r": {"uniform": [0.5, 2]},
        "period": {"log_uniform": [0.2, 20]},
        "A": {"max_re_eig": 0.5, "scale": 1.5},
        "coupling": {"min_re_eig": 0.2, "scale": 0.7},
        "state_dim": 3,
        "edge_prob": 0.5,
    }
    lim = spec_limits(spec)
    assert (lim.max_nodes, lim.num_topologies, lim.state_dim) == (7, 4, 3)
    g = rng(11)
    for _ in range(30):
        sc = generate_scenario(spec, g)
        s = sc.system
        assert s.num_nodes <= lim.max_nodes
        assert s.adjacency.max() <= lim.weight_max
        assert lim.period[0] <= sc.period <= lim.period[1] and lim.r[0] <= s.r <= lim.r[1]
        assert np.abs(s.A).max() <= lim.A_bound and np.abs(s.coupling).max() <= lim.coupling_bound


@pytest.mark.parametrize("directed", [True, False])
def test_gnp_edges_are_networkx_draws(directed):
    """The erdos_renyi family draws exactly what networkx.gnp_random_graph draws from the same seed."""
    import networkx as nx

    from pin_env.scenarios.generate import _gnp_edges

    rng = np.random.default_rng(7)
    for _ in range(40):
        N, prob, seed = int(rng.integers(2, 15)), float(rng.choice([0.05, 0.3, 0.7, 1.0])), int(rng.integers(2**32))
        g = nx.gnp_random_graph(N, prob, seed=seed, directed=directed)
        expected = sorted(g.edges()) if directed else sorted(tuple(sorted(e)) for e in g.edges())
        assert sorted(_gnp_edges(N, prob, seed, directed)) == expected


def test_generated_laplacians_are_from_adjacency():
    sc = generate_scenario({"family": "erdos_renyi", "num_nodes": 8, "weights": [0.5, 2.0]}, np.random.default_rng(3))
    rebuilt = SwitchedSystem.from_adjacency(
        list(sc.system.adjacency),
        sc.system.A,
        sc.system.coupling,
        r=sc.system.r,
        dwell=sc.system.dwell,
        check_assumption=False,
    )
    assert rebuilt == sc.system
    assert not np.signbit(sc.system.laplacians[sc.system.laplacians == 0]).any()


def test_memoised_validation_still_rejects_what_validate_spec_rejects():
    good = {"family": "ring", "num_nodes": 5, "gains": [1.0, 5.0]}
    generate_scenario(good, np.random.default_rng(0))
    with pytest.raises(ValidationError, match="spec.gains"):
        generate_scenario(dict(good, gains=(1.0, 5.0)), np.random.default_rng(0))
    with pytest.raises(ValidationError, match="spec.num_nodes"):
        generate_scenario(dict(good, num_nodes=5.0), np.random.default_rng(0))


def test_generate_scenarios_equals_one_at_a_time():
    """The batch form (spec validated once) gives exactly generate_scenario's draws, and its errors."""
    spec = {"family": "erdos_renyi", "num_nodes": [6, 9], "edge_prob": 0.4, "dwell": {"dirichlet": 1.0}}
    batch = generate_scenarios(spec, (np.random.default_rng([7, i]) for i in range(6)))
    for i, sc in enumerate(batch):
        one = generate_scenario(spec, np.random.default_rng([7, i]))
        assert np.array_equal(sc.system.laplacians, one.system.laplacians)
        assert np.array_equal(sc.system.dwell, one.system.dwell) and sc.period == one.period
        assert sc.gains == one.gains and sc.system.r == one.system.r
    with pytest.raises(ValidationError, match="rng"):
        generate_scenarios(spec, [np.random.default_rng(0), 3])
    with pytest.raises(ValidationError):
        generate_scenarios({"family": "nope"}, [np.random.default_rng(0)])


def test_random_words_are_the_random_stream():
    """The bulk uniforms of the erdos_renyi draw are random.Random(seed).random()'s doubles, bit for bit."""
    import random

    from pin_env.scenarios.generate import _random_words, _uniform_words

    for seed in (0, 1, 12345, 2**31, 2**32 - 1):
        for count in (0, 1, 2, 45, 300):
            draw = random.Random(seed).random
            expected = np.array([draw() for _ in range(count)])
            got = _uniform_words(_random_words(seed, count))
            assert got.dtype == np.float64 and got.shape == (count,)
            np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize(
    "spec",
    [
        {"family": "erdos_renyi", "num_nodes": [3, 9], "num_topologies": 3},
        {"family": "erdos_renyi", "num_nodes": 6, "directed": False, "edge_prob": 0.5, "gains": [0, 2, 7]},
        {"family": "erdos_renyi", "num_nodes": 7, "edge_prob": 1.0, "dwell": {"dirichlet": 1.0}},
        {"family": "erdos_renyi", "num_nodes": 6, "weights": [0.5, 2.0], "variation": "dropout"},
        {"family": "ring", "num_nodes": 5, "num_topologies": 2, "period": {"uniform": [1, 3]}},
        {"family": "erdos_renyi", "num_nodes": [2, 6], "num_topologies": 2, "edge_prob": 0.15, "max_attempts": 999},
    ],
)
def test_generate_draws_are_the_scenarios_arrays(spec):
    """generate_draws gives the arrays generate_scenario's Scenario holds, and scenario_from_draw that Scenario."""
    from pin_env.scenarios.generate import generate_draws, scenario_from_draw

    rngs = lambda: [np.random.default_rng([8, i]) for i in range(12)]  # noqa: E731
    for draw, sc in zip(generate_draws(spec, rngs()), generate_scenarios(spec, rngs()), strict=True):
        s = sc.system
        assert scenario_from_draw(draw) == sc
        for got, want in (
            (draw.adjacency, s.adjacency),
            (draw.laplacians, s.laplacians),
            (draw.dwell, s.dwell),
            (draw.A, s.A),
            (draw.coupling, s.coupling),
        ):
            assert got.dtype == want.dtype and got.shape == want.shape
            np.testing.assert_array_equal(got, want)
        assert (draw.period, draw.r, draw.gains) == (sc.period, s.r, sc.gains)
        assert type(draw.period) is float and type(draw.r) is float
    with pytest.raises(ValidationError, match="rng"):
        generate_draws(spec, [0])


def test_spanning_tree_check_matches_networkx():
    """has_spanning_tree (path counts by repeated squaring) against networkx on random digraphs up to N = 64."""
    import networkx as nx

    rng = np.random.default_rng(5)
    for _ in range(60):
        N = int(rng.integers(2, 65))
        adj = (rng.random((N, N)) < rng.choice([0.3 / N, 1.0 / N, 2.0 / N])).astype(float)
        np.fill_diagonal(adj, 0.0)
        g = nx.DiGraph()
        g.add_nodes_from(range(N))
        g.add_edges_from((j, i) for i, j in zip(*np.nonzero(adj), strict=True))  # adj[i, j] > 0: j -> i
        expected = any(len(nx.descendants(g, root)) == N - 1 for root in range(N))
        assert has_spanning_tree(adj) == expected
    assert has_spanning_tree(np.diag(np.ones(63), -1))  # a chain of 64 nodes: the longest paths
