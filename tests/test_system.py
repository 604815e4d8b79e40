"""SwitchedSystem construction and validation."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from pin_env.core.system import Pinning, SwitchedSystem, has_spanning_tree, laplacian_from_adjacency
from pin_env.errors import AssumptionWarning, ValidationError

A = [[0.32, 0.304], [-0.544, 0.112]]
I2 = np.eye(2)
CHAIN = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]  # 0 -> 1 -> 2


def make(adjacency=(CHAIN,), **kw):
    args = dict(A=A, coupling=I2, r=1.0)
    args.update(kw)
    return SwitchedSystem.from_adjacency(list(adjacency), **args)


def test_laplacian_rows_sum_to_zero_and_adjacency_round_trips():
    adj = np.array([[0, 2.5, 0], [1, 0, 3], [0, 0.5, 0]])
    L = laplacian_from_adjacency(adj)
    np.testing.assert_array_equal(L.sum(axis=1), 0)
    system = SwitchedSystem.from_adjacency([adj], A, I2)
    np.testing.assert_array_equal(system.adjacency[0], adj)


def test_shapes_and_defaults():
    system = make([CHAIN, CHAIN, CHAIN])
    assert (system.num_nodes, system.state_dim, system.num_topologies) == (3, 2, 3)
    np.testing.assert_allclose(system.dwell, [1 / 3] * 3)
    assert system.coupling_scalar == 1.0
    assert make(coupling=[[1, 0.1], [0, 1]]).coupling_scalar is None
    with pytest.raises(ValueError):
        system.laplacians[0, 0, 0] = 5.0  # read-only


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(A=[[1, 2, 3]]), "A"),
        (dict(A=[[np.nan, 0], [0, 0]]), "A"),
        (dict(coupling=np.eye(3)), "coupling"),
        (dict(coupling=[[np.inf, 0], [0, 1]]), "coupling"),
        (dict(r=0.0), "r"),
        (dict(r=-1.0), "r"),
        (dict(r=float("nan")), "r"),
        (dict(adjacency=([[0, -1, 0], [0, 0, 0], [0, 0, 0]],)), r"adjacency\[0\]\[0\]\[1\]"),
        (dict(adjacency=([[1, 0, 0], [1, 0, 0], [0, 1, 0]],)), r"adjacency\[0\]\[0\]\[0\]"),
        (dict(adjacency=([[0, 1], [1, 0]], CHAIN)), r"adjacency\[1\]"),
        (dict(adjacency=([[0]],)), "laplacians"),
        (dict(adjacency=()), "adjacency"),
        (dict(adjacency=([[0, 1, 0], [0, 0, 1]],)), r"adjacency\[0\]"),
        (dict(dwell=[0.5, 0.6]), "dwell"),
        (dict(dwell=[1.0, 0.0]), "dwell"),
        (dict(dwell=[1.0]), "dwell"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    adjacency = kwargs.pop("adjacency", (CHAIN, CHAIN))
    with pytest.raises(ValidationError, match=field):
        make(adjacency, **kwargs)


def test_bad_laplacians_are_rejected():
    good = laplacian_from_adjacency(CHAIN)
    with pytest.raises(ValidationError, match=r"laplacians\[0\]\[0\]\[1\].*≤ 0"):
        SwitchedSystem(A, I2, 1.0, [good + np.array([[0, 0.5, -0.5], [0, 0, 0], [0, 0, 0]])])
    with pytest.raises(ValidationError, match="row 1"):
        SwitchedSystem(A, I2, 1.0, [good + np.diag([0, 0.1, 0])])


def _error(laplacians):
    try:
        SwitchedSystem(A, I2, 1.0, laplacians, check_assumption=False)
    except ValidationError as exc:
        return exc.field, str(exc)
    return None


def test_laplacian_stack_is_checked_like_a_list():
    """A (p, N, N) array (the generators' form, checked at once) gives the list's arrays and errors."""
    good = laplacian_from_adjacency(CHAIN)
    rng = np.random.default_rng(3)
    weighted = laplacian_from_adjacency(rng.uniform(0, 2, (3, 3)) * (1 - np.eye(3)))
    stack = np.stack([good, weighted])
    from_array = SwitchedSystem(A, I2, 1.0, stack, check_assumption=False)
    from_list = SwitchedSystem(A, I2, 1.0, list(stack), check_assumption=False)
    assert np.array_equal(from_array.laplacians, from_list.laplacians)
    assert not from_array.laplacians.flags.writeable
    integers = np.stack([good, good]).astype(int)
    assert np.array_equal(SwitchedSystem(A, I2, 1.0, integers, check_assumption=False).laplacians, integers)
    stack[0, 0, 0] = 99.0  # the system holds its own copy
    assert from_array.laplacians[0, 0, 0] == good[0, 0]
    bad_entries = [
        (1, 0, 1, 0.5),  # a positive off-diagonal entry
        (1, 2, 2, 0.1),  # a row that does not sum to 0
        (0, 1, 0, np.nan),
        (1, 2, 0, np.inf),
    ]
    for k, i, j, value in bad_entries:
        bad = np.stack([good, weighted])
        bad[k, i, j] = value if not np.isfinite(value) or i != j else bad[k, i, j] + value
        expected = _error(list(bad))
        assert expected is not None and expected[0].startswith(f"laplacians[{k}]")
        assert _error(bad) == expected
    for shape in [(0, 3, 3), (2, 1, 1), (2, 3, 2)]:
        assert _error(np.zeros(shape)) is not None
    assert _error(np.zeros((2, 3, 2))) == _error(list(np.zeros((2, 3, 2))))
    assert _error(np.zeros((2, 3, 3), dtype=bool)) is not None


def test_message_says_what_it_got_and_expects():
    with pytest.raises(ValidationError) as info:
        make(dwell=[0.5, 0.6], adjacency=(CHAIN, CHAIN))
    assert info.value.field == "dwell"
    assert "sum" in str(info.value) and "summing to 1" in str(info.value)


def test_spanning_tree_check_and_warning():
    assert has_spanning_tree(CHAIN)
    split = [[0, 0, 0], [1, 0, 0], [0, 0, 0]]  # node 2 hears nobody and nobody hears it... two roots
    assert not has_spanning_tree(split)
    with pytest.warns(AssumptionWarning, match="spanning tree"):
        make([split])
    # the union over topologies matters, not each topology
    half1 = [[0, 0, 0], [1, 0, 0], [0, 0, 0]]
    half2 = [[0, 0, 0], [0, 0, 0], [0, 1, 0]]
    assert make([half1, half2]).has_spanning_tree()
    make([split], check_assumption=False)  # no warning


def test_from_networkx_matches_adjacency_convention():
    g = nx.DiGraph()
    g.add_nodes_from(range(3))
    g.add_edge(0, 1, weight=2.0)  # information flows 0 -> 1: node 1 listens to node 0
    g.add_edge(1, 2)
    system = SwitchedSystem.from_networkx([g], A, I2)
    expected = np.array([[0, 0, 0], [2.0, 0, 0], [0, 1.0, 0]])
    np.testing.assert_array_equal(system.adjacency[0], expected)
    undirected = SwitchedSystem.from_networkx([nx.path_graph(3)], A, I2, weight=None)
    np.testing.assert_array_equal(undirected.adjacency[0], [[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    other = nx.path_graph(4)
    with pytest.raises(ValidationError, match=r"graphs\[1\]"):
        SwitchedSystem.from_networkx([nx.path_graph(3), other], A, I2)


def test_pinning_gain_vector_and_validation():
    np.testing.assert_array_equal(Pinning((0, 2, 0), (1.0, 2.0, 3.0)).gain_vector(3), [4.0, 0, 2.0])
    with pytest.raises(ValidationError, match="pinning.nodes"):
        Pinning((-1,), (1.0,))
    with pytest.raises(ValidationError, match="pinning.gains"):
        Pinning((0, 1), (1.0,))
    with pytest.raises(ValidationError, match="pinning.nodes"):
        Pinning.single(5, 1.0).gain_vector(3)


def test_relabeled_and_equality():
    system = make([CHAIN])
    assert system == make([CHAIN])
    moved = system.relabeled([2, 1, 0])
    np.testing.assert_array_equal(moved.adjacency[0], [[0, 1, 0], [0, 0, 1], [0, 0, 0]])
    with pytest.raises(ValidationError, match="perm"):
        system.relabeled([0, 0, 1])


def test_largest_entries_are_the_max_abs_entries_and_read_only():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((2, 2))
    coupling = rng.standard_normal((2, 2))
    adjacency = [rng.uniform(0, 3, (5, 5)) * (rng.random((5, 5)) < 0.6) * (1 - np.eye(5)) for _ in range(3)]
    system = SwitchedSystem.from_adjacency(adjacency, A, coupling, check_assumption=False)
    a, c, lap = system.largest_entries
    assert a == np.abs(A).max() and c == np.abs(coupling).max()
    expected = [max(abs(x) for row in L for x in row) for L in system.laplacians.tolist()]
    assert lap.tolist() == expected
    assert not lap.flags.writeable
    assert system.largest_entries is system.largest_entries  # computed once per object


def test_spanning_tree_warning_names_the_system_or_none():
    split = [[0, 0, 0], [1, 0, 0], [0, 0, 0]]
    with pytest.warns(AssumptionWarning, match=r"^system: the average graph"):
        SwitchedSystem.from_adjacency([split], np.eye(1), np.eye(1))
    with pytest.warns(AssumptionWarning, match=r"^system toy: the average graph"):
        SwitchedSystem.from_adjacency([split], np.eye(1), np.eye(1), name="toy")
