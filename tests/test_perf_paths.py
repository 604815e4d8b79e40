"""The fast paths (dominant-eigenvalue solver, commuting split, process pool, sparse path,
screening) against the naive brute force, closed forms and each other."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
from conftest import brute_force_speed, random_system

import pin_env.core.log_rho as log_rho_module
import pin_env.core.parallel as parallel_module
import pin_env.core.plan as plan_module
from pin_env.core.dominant import dominant_log_modulus
from pin_env.core.parallel import resolve_n_jobs
from pin_env.core.ranking import rank_pinnings
from pin_env.core.reduction import commuting_split
from pin_env.core.screening import screen_pinnings, screen_scores
from pin_env.core.sparse import (
    DENSE_MAX_SIZE,
    SparseSwitchedSystem,
    dense_size,
    sparse_log_spectral_radius,
    sparse_sync_speed,
    sparse_sync_speeds,
    use_dense,
)
from pin_env.core.speed import sync_speed, sync_speeds
from pin_env.core.system import Pinning, SwitchedSystem, has_spanning_tree
from pin_env.errors import PinEnvError, ValidationError

PAPER_A = np.array([[0.32, 0.304], [-0.544, 0.112]])
#: The sparse path's documented tolerance (relative in b, see pin_env.core.sparse).
SPARSE_RTOL = 1e-9


def random_sparse_adjacency(rng: np.random.Generator, N: int, degree: float, undirected: bool = False) -> np.ndarray:
    adj = rng.uniform(0.5, 1.5, size=(N, N)) * (rng.random((N, N)) < degree / N)
    np.fill_diagonal(adj, 0.0)
    if undirected:
        adj = np.triu(adj, 1)
        adj = adj + adj.T
    return adj


def relative(a: np.ndarray, b: np.ndarray, period: float = 1.0) -> float:
    """max |a - b| / max(|b|, 1/T): relative in b, absolute in ln ρ = bT where |bT| < 1 (near b = 0 no
    method is relatively accurate; ln ρ itself carries rounding errors of about 1e-14)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0 / period)))


# --- dense fast paths against the naive brute force ---------------------------------------------
@pytest.mark.parametrize("coupling", ["general", "identity", "scalar", "commuting-complex", "commuting-real"])
def test_dense_paths_equal_naive_brute_force(coupling, monkeypatch, seed=0):
    """Every dense path (Nn x Nn, N x N reduction, commuting split, the N x N single-node Padé updates,
    the n = 2 Cayley–Hamilton exponentials) equals expm/eigvals to 1e-10."""
    monkeypatch.setattr(plan_module, "RANK1_FROM", 4)  # exercise the fast paths on small N too
    monkeypatch.setattr(plan_module, "KRON2_FROM", 4)
    rng = np.random.default_rng(sum(map(ord, coupling)) + seed)
    for trial in range(4):
        N = int(rng.integers(4, 30))
        base = random_system(rng, N=N, n=2, p=int(rng.integers(1, 5)), density=0.3)
        A = base.A
        lam = {
            "general": base.coupling,
            "identity": np.eye(2),
            "scalar": 2.0 * np.eye(2),
            "commuting-complex": np.eye(2) + 0.3 * PAPER_A,
        }.get(coupling)
        if coupling == "commuting-real":
            A, lam = np.diag([0.2, -0.3]), np.diag([1.0, 0.5])
        if coupling == "commuting-complex":
            A = PAPER_A
        system = SwitchedSystem(A, lam, base.r, base.laplacians, base.dwell, check_assumption=False)
        assert (commuting_split(system.A, system.coupling) is None) == (coupling == "general")
        period = float(rng.choice([0.3, 2.0, 6.0]))
        w = np.zeros((N, N))
        w[np.arange(N), np.arange(N)] = rng.uniform(0.5, 8.0, N)
        expected = np.array([brute_force_speed(system, row, period) for row in w])
        got = sync_speeds(system, w, period, n_jobs=1)
        assert relative(got, expected, period) < 1e-10, (coupling, trial)


def test_rank1_pade_updates_equal_plain_path(monkeypatch):
    """N x N problems, single-node candidates: shared Padé + rank-13 updates against scipy's expm per candidate."""
    monkeypatch.setattr(plan_module, "RANK1_FROM", 4)
    rng = np.random.default_rng(59)
    for trial in range(10):
        N = int(rng.integers(4, 40))
        base = random_system(
            rng, N=N, n=2, p=int(rng.integers(1, 5)), identity_coupling=True, density=float(rng.uniform(0.05, 0.7))
        )
        coupling = (np.eye(2) + 0.3 * PAPER_A) if trial % 2 else 1.5 * np.eye(2)  # complex and real λ
        system = SwitchedSystem(PAPER_A, coupling, base.r, base.laplacians, base.dwell, check_assumption=False)
        period = float(rng.choice([0.1, 1.0, 6.0, 20.0]))
        w = np.diag(rng.choice([0.0, 0.5, 5.0, 50.0], N))
        fast = sync_speeds(system, w, period, n_jobs=1)
        monkeypatch.setattr(plan_module, "USE_RANK1", False)
        reference = sync_speeds(system, w, period, n_jobs=1)
        monkeypatch.setattr(plan_module, "USE_RANK1", True)
        assert relative(fast, reference, period) < 1e-11, trial


def test_rank1_values_do_not_depend_on_the_shard():
    """The rank-1 path gives every candidate the same bits whatever else is in its batch: shards of odd and
    even sizes against the whole batch (a batch-wide GEMM gave an odd-sized batch's last row other bits)."""
    rng = np.random.default_rng(61)
    N = 40
    base = random_system(rng, N=N, n=2, p=3, identity_coupling=True, density=0.2)
    w = np.concatenate([g * np.eye(N) for g in (1.0, 5.0, 10.0)])
    assert plan_module.plan_for(base, w, n_jobs=1).kernel == "rank1"
    whole = sync_speeds(base, w, 6.0, n_jobs=1)
    for size in (1, 7, 45, 91):
        parts = np.concatenate([sync_speeds(base, w[i : i + size], 6.0, n_jobs=1) for i in range(0, len(w), size)])
        assert np.array_equal(parts, whole), size


def test_kron2_exponential_equals_scipy_path(monkeypatch):
    """n = 2, Λ not commuting with A: the Cayley–Hamilton N x N exponentials against scipy's expm of Nn x Nn."""
    rng = np.random.default_rng(53)
    monkeypatch.setattr(plan_module, "KRON2_FROM", 2)
    for trial in range(12):
        N = int(rng.integers(3, 25))
        system = random_system(rng, N=N, n=2, p=int(rng.integers(1, 5)), density=float(rng.uniform(0.1, 0.8)))
        period = float(rng.choice([0.1, 1.0, 6.0, 20.0]))
        w = np.zeros((3, N))
        w[np.arange(3), rng.choice(N, 3)] = rng.choice([0.5, 5.0, 50.0], 3)
        fast = sync_speeds(system, w, period, n_jobs=1)
        monkeypatch.setattr(plan_module, "USE_KRON2", False)
        reference = sync_speeds(system, w, period, n_jobs=1)
        monkeypatch.setattr(plan_module, "USE_KRON2", True)
        assert relative(fast, reference, period) < 1e-11, trial


def real_with_spectrum(rng: np.random.Generator, pairs: list[complex], reals: list[float]) -> np.ndarray:
    """A real matrix V B V^-1 with eigenvalues ``pairs`` (and conjugates) and ``reals``."""
    blocks = [np.array([[z.real, -z.imag], [z.imag, z.real]]) for z in pairs] + [np.array([[x]]) for x in reals]
    B = scipy.linalg.block_diag(*blocks)
    V = rng.normal(size=B.shape)
    return V @ B @ np.linalg.inv(V)


def test_dominant_eigenvalue_solver_equals_eigvals():
    """Squaring + Rayleigh–Ritz: real and complex dominant pairs, clusters (fallback), Jordan block."""
    rng = np.random.default_rng(3)

    def noise(k: int) -> list[complex]:
        return list(rng.uniform(0.05, 0.5, k) * np.exp(1j * rng.uniform(0.1, 3.0, k)))

    cases = {
        "real": ([*noise(18)], [0.9, 0.3, -0.2, 0.1]),
        "complex pair": ([0.9 * np.exp(1j), *noise(17)], [0.3, 0.2, -0.1, 0.05]),
        "cluster of 12": ([0.8 * np.exp(2j * np.pi * k / 13) for k in range(1, 6)] + noise(13), [0.8, -0.8, 0.1, 0.2]),
        "tiny gap": ([*noise(18)], [0.9, 0.899, 0.3, 0.2]),
        "no gap": ([], list(rng.uniform(0.1, 0.2, 40))),
    }
    mats = [real_with_spectrum(rng, *spec) for spec in cases.values()]
    jordan = np.diag(np.full(40, 0.5)) + np.diag(np.full(39, 1.0), 1)
    mats.append(jordan)
    P = np.stack([M / np.abs(M).max() for M in mats])
    squarings = np.zeros(P.shape[0], dtype=int)
    got = dominant_log_modulus(P, squarings)
    expected = np.log(np.abs(np.linalg.eigvals(P)).max(axis=1))
    assert np.max(np.abs(got - expected)) < 1e-10
    assert squarings[0] > 0 and squarings[1] > 0  # certified by the subspace step
    assert squarings[2] == -1  # 12 eigenvalues of equal modulus: eigvals fallback


def test_parallel_equals_serial_exactly():
    rng = np.random.default_rng(5)
    system = random_system(rng, N=12, n=2, p=3, density=0.4)
    w = np.eye(12) * 3.0
    serial = sync_speeds(system, w, 2.0, n_jobs=1)
    parallel = sync_speeds(system, w, 2.0, n_jobs=2)
    assert np.array_equal(serial, parallel)
    ranking = rank_pinnings(system, 2.0, [1.0, 3.0], n_jobs=2)
    assert np.array_equal(ranking.speeds[:, 1], serial)


def test_n_jobs_resolution():
    assert resolve_n_jobs(None, 0.01, 100) == 1  # small work stays serial
    assert resolve_n_jobs(1, 100.0, 100) == 1
    assert resolve_n_jobs(3, 100.0, 2) == 2  # never more than the tasks
    assert resolve_n_jobs(None, 1e6, 100) == parallel_module.available_cores()
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(ValidationError, match="n_jobs"):
            resolve_n_jobs(bad, 1.0, 10)


@pytest.mark.parametrize("undirected", [False, True])
def test_extreme_speeds_stay_finite(undirected):
    """b*T far below the double range of ρ(R) (ρ < e^-900, not a double) on both paths.

    Directed: a 3-cycle (Taylor sub-steps on the sparse path); undirected: a 3-path (Chebyshev).
    """
    shape = [[0, 1, 0], [1, 0, 1], [0, 1, 0]] if undirected else [[0, 1, 0], [0, 0, 1], [1, 0, 0]]
    adj = 10.0 * np.array(shape)
    system = SwitchedSystem.from_adjacency([adj], A=[[0.0]], coupling=[[1.0]], r=1.0)
    pin = Pinning.single(0, 20.0)
    M = system.laplacians[0] + np.diag([20.0, 0.0, 0.0])
    closed = float(np.max(np.linalg.eigvals(-M).real))  # one topology: b = max Re eig(-(L + W))
    T = 900.0 / abs(closed)
    assert np.exp(closed * T) == 0.0
    assert sync_speed(system, pin, T, method="dense") == pytest.approx(closed, rel=1e-9)
    assert sparse_sync_speed(system, pin, T) == pytest.approx(closed, rel=1e-9)


# --- sparse path -----------------------------------------------------------------------------
@pytest.mark.parametrize("undirected", [False, True])
@pytest.mark.parametrize("identity", [True, False])
def test_sparse_equals_dense(undirected, identity):
    rng = np.random.default_rng(17 + 2 * undirected + identity)
    N = 90
    adj = [random_sparse_adjacency(rng, N, 4.0, undirected) for _ in range(3)]
    coupling = np.eye(2) if identity else np.array([[1.0, 0.3], [0.1, 0.8]])
    dense = SwitchedSystem.from_adjacency(adj, PAPER_A, coupling, r=1.3, dwell=[0.2, 0.5, 0.3], check_assumption=False)
    sparse = SparseSwitchedSystem.from_system(dense)
    nodes = rng.choice(N, 4, replace=False)
    w = np.zeros((4, N))
    w[np.arange(4), nodes] = [0.5, 3.0, 5.0, 20.0]
    for period in (0.5, 6.0):
        expected = sync_speeds(dense, w, period, method="dense", n_jobs=1)
        got = sparse_sync_speeds(sparse, w, period, n_jobs=1)
        assert relative(got, expected, period) < SPARSE_RTOL, period


def test_sparse_closed_forms_single_topology():
    """One topology: b = max Re eig(-c(rL + W)) + max Re eig(A), directed (Taylor) and undirected (Chebyshev)."""
    rng = np.random.default_rng(23)
    N = 150
    for undirected in (False, True):
        adj = random_sparse_adjacency(rng, N, 5.0, undirected)
        system = SparseSwitchedSystem.from_adjacency(
            [scipy.sparse.csr_array(adj)], A=PAPER_A, coupling=2.0 * np.eye(2), r=0.7, check_assumption=False
        )
        assert system.symmetric == (undirected,)
        w = np.zeros(N)
        w[[3, 40]] = [4.0, 1.0]
        M = 0.7 * (np.diag(adj.sum(axis=1)) - adj) + np.diag(w)
        closed = np.max(np.linalg.eigvals(-2.0 * M).real) + np.max(np.linalg.eigvals(PAPER_A).real)
        got = sparse_sync_speed(system, Pinning((3, 40), (4.0, 1.0)), 40.0)
        assert got == pytest.approx(closed, rel=SPARSE_RTOL), undirected


def test_sparse_system_matches_dense_system():
    rng = np.random.default_rng(29)
    for _ in range(5):
        adj = [random_sparse_adjacency(rng, 30, 1.2) for _ in range(2)]
        dense = SwitchedSystem.from_adjacency(adj, [[0.0]], [[1.0]], check_assumption=False)
        sparse = SparseSwitchedSystem.from_adjacency(
            [scipy.sparse.csr_array(a) for a in adj], [[0.0]], [[1.0]], check_assumption=False
        )
        assert sparse.has_spanning_tree() == dense.has_spanning_tree() == has_spanning_tree(sum(adj))
        np.testing.assert_allclose(sparse.to_dense().laplacians, dense.laplacians, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(sparse.average_laplacian.toarray(), dense.average_laplacian)
    g = nx.gnp_random_graph(20, 0.3, seed=1, directed=True)
    a = SparseSwitchedSystem.from_networkx([g], [[0.0]], [[1.0]], check_assumption=False).to_dense()
    b = SwitchedSystem.from_networkx([g], [[0.0]], [[1.0]], check_assumption=False)
    np.testing.assert_allclose(a.laplacians, b.laplacians, rtol=1e-15, atol=1e-15)


def test_sparse_validation():
    good = scipy.sparse.csr_array([[1.0, -1.0], [0.0, 0.0]])
    with pytest.raises(ValidationError, match=r"laplacians\[0\]\[0\]\[1\]"):
        SparseSwitchedSystem([[0.0]], [[1.0]], 1.0, [scipy.sparse.csr_array([[-1.0, 1.0], [0.0, 0.0]])])
    with pytest.raises(ValidationError, match="row sum"):
        SparseSwitchedSystem([[0.0]], [[1.0]], 1.0, [scipy.sparse.csr_array([[2.0, -1.0], [0.0, 0.0]])])
    with pytest.raises(ValidationError, match="self-loops"):
        SparseSwitchedSystem.from_adjacency([scipy.sparse.csr_array([[1.0, 0.0], [0.0, 0.0]])], [[0.0]], [[1.0]])
    with pytest.raises(ValidationError, match="dwell"):
        SparseSwitchedSystem([[0.0]], [[1.0]], 1.0, [good, good], dwell=[0.5, 0.6])
    system = SparseSwitchedSystem([[0.0]], [[1.0]], 1.0, [good])
    with pytest.raises(ValidationError, match="tol"):
        sparse_sync_speed(system, None, 1.0, tol=0.5)
    with pytest.raises(ValidationError, match="method"):
        sync_speed(system, None, 1.0, method="fast")


# --- automatic choice ----------------------------------------------------------------------------
def test_automatic_choice_of_path():
    rng = np.random.default_rng(31)
    small = SwitchedSystem.from_adjacency(
        [random_sparse_adjacency(rng, 20, 3.0)], PAPER_A, [[1.0, 0.3], [0.1, 0.8]], check_assumption=False
    )
    assert dense_size(small) == 40 and use_dense(small)
    assert not use_dense(small, "sparse") and not use_dense(small, dense_max=39)
    big = SparseSwitchedSystem.from_adjacency(
        [scipy.sparse.csr_array(random_sparse_adjacency(rng, 300, 3.0))], [[0.0]], [[1.0]], check_assumption=False
    )
    assert dense_size(big) == 300 > DENSE_MAX_SIZE and not use_dense(big)
    assert use_dense(big, dense_max=300) and use_dense(big, "dense")
    dense_graph = SwitchedSystem.from_adjacency([np.ones((300, 300)) - np.eye(300)], [[0.0]], [[1.0]])
    assert use_dense(dense_graph)  # dense graphs stay on the dense path up to DENSE_HARD_MAX
    with pytest.raises(ValidationError, match="dense_max"):
        use_dense(small, dense_max=-1)


def test_sparse_path_builds_no_dense_state_matrix(monkeypatch):
    """Above the threshold nothing of the dense path (generators, expm, products) runs."""

    def forbidden(*args, **kwargs):
        raise AssertionError("dense path used")

    for name in ("general_generators", "reduced_generators", "log_rho_products"):
        monkeypatch.setattr(log_rho_module, name, forbidden)
    monkeypatch.setattr(scipy.linalg, "expm", forbidden)
    rng = np.random.default_rng(37)
    N = 300
    adj = [scipy.sparse.csr_array(random_sparse_adjacency(rng, N, 4.0)) for _ in range(2)]
    system = SparseSwitchedSystem.from_adjacency(adj, PAPER_A, [[1.0, 0.3], [0.1, 0.8]], check_assumption=False)
    b = sync_speed(system, Pinning.single(0, 5.0), 1.0)
    assert np.isfinite(b)
    ranking = rank_pinnings(system, 1.0, [5.0], nodes=[0, 1], n_jobs=1)
    assert ranking.speeds[0, 0] == pytest.approx(b, rel=1e-12)


def test_rank_pinnings_sparse_equals_dense():
    rng = np.random.default_rng(41)
    adj = [random_sparse_adjacency(rng, 40, 3.0) for _ in range(3)]
    system = SwitchedSystem.from_adjacency(adj, PAPER_A, np.eye(2), check_assumption=False)
    nodes = [0, 3, 7, 11, 19, 23, 31, 39]
    dense = rank_pinnings(system, 4.0, [2.0, 6.0], nodes=nodes, method="dense", n_jobs=1)
    sparse = rank_pinnings(
        SparseSwitchedSystem.from_system(system), 4.0, [2.0, 6.0], nodes=nodes, method="sparse", n_jobs=1
    )
    assert relative(sparse.speeds, dense.speeds, 4.0) < SPARSE_RTOL
    assert sparse.best == dense.best


def test_sparse_rejects_exponents_out_of_range():
    system = SparseSwitchedSystem.from_adjacency([scipy.sparse.csr_array([[0.0, 1e20], [0.0, 0.0]])], [[0.0]], [[1.0]])
    with pytest.raises(PinEnvError, match="exponents"):
        sparse_log_spectral_radius(system, None, 1.0)


# --- screening -----------------------------------------------------------------------------------
def test_screening_returns_valid_nodes_and_exact_speeds():
    rng = np.random.default_rng(43)
    N = 60
    for undirected in (False, True):
        adj = [random_sparse_adjacency(rng, N, 4.0, undirected) for _ in range(3)]
        system = SwitchedSystem.from_adjacency(adj, PAPER_A, np.eye(2), check_assumption=False)
        res = screen_pinnings(system, 6.0, gain=5.0, top=6, n_jobs=1)
        assert res.kind == ("resistance" if undirected else "sensitivity")
        assert res.scores.shape == (N,) and np.all(np.isfinite(res.scores))
        assert res.candidates.size == 6 == np.unique(res.candidates).size
        assert np.all((0 <= res.candidates) & (res.candidates < N))
        assert list(res.candidates) == list(np.argsort(-res.scores, kind="stable")[:6])
        node = res.best.nodes[0]
        assert node in res.candidates
        assert res.best_speed == pytest.approx(sync_speed(system, Pinning.single(node, 5.0), 6.0), rel=1e-12)
        assert res.best_speed == res.speeds.min()
        full = screen_pinnings(system, 6.0, gain=5.0, top=N, n_jobs=1)  # top = N is exhaustive
        exhaustive = rank_pinnings(system, 6.0, [5.0], n_jobs=1)
        assert full.best == exhaustive.best


def test_directed_screen_finds_the_only_root():
    """On a directed path everybody listens to its predecessor: only node 0 can synchronize everyone."""
    N = 30
    adj = np.zeros((N, N))
    adj[np.arange(1, N), np.arange(N - 1)] = 1.0
    system = SparseSwitchedSystem.from_adjacency([scipy.sparse.csr_array(adj)] * 2, [[0.0]], [[1.0]])
    scores, kind = screen_scores(system, 2.0)
    assert kind == "sensitivity"
    assert int(np.argmax(scores)) == 0 and np.all(scores[1:] <= 1e-12 * scores[0])


def test_directed_sensitivity_matches_finite_differences():
    rng = np.random.default_rng(47)
    N = 25
    adj = [random_sparse_adjacency(rng, N, 5.0) + np.diag(np.ones(N - 1), -1) for _ in range(3)]
    system = SwitchedSystem.from_adjacency(adj, [[0.0]], [[1.0]], r=0.8, check_assumption=False)
    scores, _ = screen_scores(system, 3.0)
    h = 1e-6
    for node in (0, 7, 19):
        w = np.zeros(N)
        w[node] = h
        rho = np.exp(sync_speeds(system, w[None, :], 3.0, n_jobs=1)[0] * 3.0)
        assert -(rho - 1.0) / h == pytest.approx(scores[node], rel=1e-4, abs=1e-9)


def test_undirected_screen_prefers_the_hub():
    system = SparseSwitchedSystem.from_networkx([nx.star_graph(12), nx.star_graph(12)], [[0.0]], [[1.0]])
    scores, kind = screen_scores(system, 1.0, probes=16)
    assert kind == "resistance" and int(np.argmax(scores)) == 0
    with pytest.raises(ValidationError, match="top"):
        screen_pinnings(system, 1.0, top=0)


def test_rank1_skips_wide_segments_without_overflow(monkeypatch):
    """Stiff segments (r = 1e4 on a complete graph: Gershgorin span ~ 1e5) go to the plain batch; their rank-13
    factors, whose squarings overflow, are not computed (no RuntimeWarning; filterwarnings=error), and b is exact."""
    monkeypatch.setattr(plan_module, "RANK1_FROM", 4)
    N = 8
    rng = np.random.default_rng(5)
    adj = rng.uniform(2.7, 3.7, (2, N, N)) * (1 - np.eye(N))
    system = SwitchedSystem.from_adjacency(adj, PAPER_A, np.eye(2), 1e4, check_assumption=False)
    w = np.diag(np.full(N, 2.0))
    fast = sync_speeds(system, w, 6.0, n_jobs=1)
    expected = np.array([brute_force_speed(system, row, 6.0) for row in w])
    assert relative(fast, expected, 6.0) < 1e-9
