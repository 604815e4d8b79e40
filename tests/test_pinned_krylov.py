"""The Arnoldi kernel for single-node candidates of a general Λ (pin_env.core.pinned_krylov) against
brute force (scipy.linalg.expm of every segment, product, eigvals), its certificate and its fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from conftest import brute_force_speed, random_system
from hypothesis import given, settings
from hypothesis import strategies as st

import pin_env.core.pinned_krylov as krylov
import pin_env.core.plan as plan_module
from pin_env.core.plan import plan_for
from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import monodromy, sync_speeds
from pin_env.core.system import Pinning, SwitchedSystem

PAPER_A = np.array([[0.32, 0.304], [-0.544, 0.112]])
GENERAL = np.array([[1.0, 0.3], [0.1, 0.8]])


def relative(a: np.ndarray, b: np.ndarray, period: float) -> float:
    """max |a - b| / max(|b|, 1/T) (relative in b; absolute in ln ρ where |bT| < 1)."""
    return float(np.max(np.abs(np.asarray(a) - b) / np.maximum(np.abs(b), 1.0 / period)))


def paper_like(rng: np.random.Generator, N: int, p: int = 3, coupling: np.ndarray = GENERAL) -> SwitchedSystem:
    adj = rng.uniform(0.5, 1.5, size=(p, N, N)) * (rng.random((p, N, N)) < 3.0 / N)
    adj[:, np.arange(N), np.arange(N)] = 0.0
    return SwitchedSystem.from_adjacency(list(adj), PAPER_A, coupling, r=1.0, check_assumption=False)


def single_node_w(N: int, gains: np.ndarray) -> np.ndarray:
    return np.diag(np.asarray(gains, dtype=float))


@pytest.fixture
def krylov_everywhere(monkeypatch):
    """The kernel on small systems too (its default threshold is 26 nodes)."""
    monkeypatch.setattr(plan_module, "KRYLOV_FROM", 2)


def test_kernel_equals_brute_force_and_certifies():
    """Random general-Λ systems (n = 2, 3), periods and gains: every certified value within 1e-10 of brute force,
    and on these well-separated spectra every candidate certifies."""
    rng = np.random.default_rng(171)
    for trial in range(8):
        N = int(rng.integers(5, 18))
        n = 2 + trial % 2
        system = random_system(rng, N=N, n=n, p=int(rng.integers(1, 5)), density=0.3)
        period = float(rng.choice([0.5, 2.0, 6.0]))
        w = single_node_w(N, rng.uniform(0.5, 8.0, N))
        got = krylov.log_rho_single_node_krylov(system, w, system.dwell * period) / period
        expected = np.array([brute_force_speed(system, row, period) for row in w])
        ok = np.isfinite(got)
        assert ok.mean() >= 0.75, (trial, ok)
        assert relative(got[ok], expected[ok], period) < 1e-10, trial


def test_complex_dominant_pair():
    """The benchmark's coupling gives R a complex dominant pair: the Ritz value of a conjugate pair is exact."""
    rng = np.random.default_rng(5)
    system = paper_like(rng, 20)
    period = 6.0
    R = monodromy(system, Pinning.single(3, 5.0), period)
    eig = np.linalg.eigvals(R)
    assert abs(eig[np.argmax(np.abs(eig))].imag) > 1e-3  # the case this test is about
    w = single_node_w(20, np.full(20, 5.0))
    got = krylov.log_rho_single_node_krylov(system, w, system.dwell * period) / period
    expected = np.array([brute_force_speed(system, row, period) for row in w])
    assert np.all(np.isfinite(got))
    assert relative(got, expected, period) < 1e-10


def test_apply_period_map_is_the_shifted_monodromy():
    """The operator itself: e^{-Σ τ_k μ_k} R V against the dense monodromy (expm per segment)."""
    rng = np.random.default_rng(9)
    system = random_system(rng, N=7, n=2, p=3, density=0.4)
    period = 3.0
    nodes, gains = np.array([0, 4, 6]), np.array([2.0, 0.0, 7.5])
    taus = system.dwell * period
    segments = [krylov.pinned_segment(system, k, float(t), nodes, gains) for k, t in enumerate(taus)]
    V = rng.standard_normal((3, 14, 2))
    got = krylov.apply_period_map(segments, V)
    shift = sum(seg.log_shift for seg in segments)
    for c, (i, g) in enumerate(zip(nodes, gains)):
        R = monodromy(system, Pinning.single(int(i), float(g)), period) * np.exp(-shift)
        assert np.allclose(got[c], R @ V[c], rtol=1e-12, atol=1e-12 * np.abs(R).max())


@pytest.mark.parametrize("nodes", [[0, 3, 5], [4, 1, 4, 2, 0, 6, 3, 5, 7, 6]])
def test_sub_step_factor_equals_the_exponential_of_each_candidate(nodes):
    """F_c = e^{Y_0} + L_c R_c (rank d n, Gauss quadrature of the Duhamel integral) against scipy's expm of the
    pinned sub-step exponent Y_c, for a few nodes (row recursions) and for repeated, unsorted nodes covering
    every node (full powers), n = 2 and 3, gains 0 to 30."""
    rng = np.random.default_rng(23)
    for n in (2, 3):
        system = random_system(rng, N=8, n=n, p=2, density=0.4)
        nodes_a = np.array(nodes)
        gains = rng.uniform(0.0, 30.0, nodes_a.size)
        gains[0] = 0.0
        tau = float(system.dwell[1] * 4.0)
        seg = krylov.pinned_segment(system, 1, tau, nodes_a, gains)
        D0 = np.kron(np.eye(8), system.A) - system.r * np.kron(system.laplacians[1], system.coupling)
        assert seg.rows.shape[1] == seg.left.shape[1] and seg.rows.shape[1] % n == 0
        for c, (i, g) in enumerate(zip(nodes_a, gains)):
            D = D0.copy()
            D[i * n : (i + 1) * n, i * n : (i + 1) * n] -= g * system.coupling
            exact = scipy.linalg.expm(tau * (D - np.trace(D0) / (8 * n) * np.eye(8 * n)) / seg.repeats)
            got = seg.expm0 + seg.left[c].T @ seg.rows[c]
            assert np.linalg.norm(got - exact, 2) <= 1e-13 * np.linalg.norm(exact, 2), (n, c)


def test_quadrature_plan_grows_with_the_norms():
    """More nodes and degree for larger sub-steps; none for gain 0 beyond one node; None past the limits."""
    small, large = krylov.quadrature_plan(1.0, 0.8, 0.2), krylov.quadrature_plan(4.0, 2.0, 2.0)
    assert small is not None and large is not None
    assert small[0] <= large[0] and small[1] <= large[1]
    assert krylov.quadrature_plan(1.0, 1.0, 0.0)[0] == 1
    assert krylov.quadrature_plan(500.0, 400.0, 100.0) is None


def test_near_tie_between_two_components_is_right():
    """Two nearly identical disconnected components: two dominant eigenvalues of almost equal modulus with
    different eigenvectors. Whatever the kernel certifies is right; the rest goes to the exact kernels."""
    rng = np.random.default_rng(77)
    N = 8
    half = rng.uniform(0.5, 1.5, size=(2, N, N)) * (rng.random((2, N, N)) < 0.5)
    half[:, np.arange(N), np.arange(N)] = 0.0
    adj = np.zeros((2, 2 * N, 2 * N))
    adj[:, :N, :N] = half
    adj[:, N:, N:] = half * (1.0 + 1e-9)
    system = SwitchedSystem.from_adjacency(list(adj), PAPER_A, GENERAL, r=1.0, check_assumption=False)
    period = 4.0
    w = single_node_w(2 * N, np.full(2 * N, 3.0))
    direct = krylov.log_rho_single_node_krylov(system, w, system.dwell * period) / period
    expected = np.array([brute_force_speed(system, row, period) for row in w])
    ok = np.isfinite(direct)
    assert relative(direct[ok], expected[ok], period) < 1e-10


@pytest.mark.usefixtures("krylov_everywhere")
def test_declined_and_uncertified_candidates_fall_back(monkeypatch):
    """Tiny T (near the identity), a huge gain (total exponent above MAX_TOTAL_NORM), and a certificate nobody
    passes: the kernel returns NaN, and sync_speeds still equals brute force through the exact kernels."""
    rng = np.random.default_rng(31)
    system = random_system(rng, N=6, n=2, p=2, density=0.5)
    for period, gain in ((1e-3, 2.0), (2.0, 500.0)):
        w = single_node_w(6, np.full(6, gain))
        direct = krylov.log_rho_single_node_krylov(system, w, system.dwell * period)
        assert np.all(np.isnan(direct)), period
        assert plan_for(system, w, n_jobs=1).kernel == "krylov"
        expected = np.array([brute_force_speed(system, row, period) for row in w])
        assert relative(sync_speeds(system, w, period, n_jobs=1), expected, period) < 1e-10, period
    period = 2.0
    w = single_node_w(6, np.full(6, 2.0))
    expected = np.array([brute_force_speed(system, row, period) for row in w])
    for name, value in (("RESIDUAL_TOL", 0.0), ("MAX_STEPS", 3)):
        with monkeypatch.context() as patch:
            patch.setattr(krylov, name, value)
            assert np.all(np.isnan(krylov.log_rho_single_node_krylov(system, w, system.dwell * period))), name
            assert relative(sync_speeds(system, w, period, n_jobs=1), expected, period) < 1e-10, name


def test_plan_chooses_it_only_for_single_node_general_coupling(monkeypatch):
    rng = np.random.default_rng(2)
    general = paper_like(rng, 50)
    identity = paper_like(rng, 50, coupling=np.eye(2))
    single = single_node_w(50, np.full(50, 5.0))
    assert plan_for(general, single, n_jobs=1).kernel == "krylov"
    assert plan_for(general, single, n_jobs=1).fallback == "kron2"
    assert plan_for(identity, single, n_jobs=1).kernel != "krylov"  # the N x N reduction is better
    pair = np.zeros((1, 50))
    pair[0, :2] = 5.0
    assert plan_for(general, pair, n_jobs=1).kernel != "krylov"
    with pytest.raises(ValueError, match="single-node"):
        krylov.log_rho_single_node_krylov(general, pair, general.dwell)
    monkeypatch.setattr(plan_module, "USE_KRYLOV", False)
    assert plan_for(general, single, n_jobs=1).kernel != "krylov"


def test_n3_systems_take_it_from_17_nodes():
    """n = 3 at N = 18 (Nn = 54, above the batched kernels' sizes): the plan takes this kernel, and the
    ranking equals brute force."""
    rng = np.random.default_rng(8)
    system = random_system(rng, N=18, n=3, p=3, density=0.15)
    w = single_node_w(18, np.full(18, 3.0))
    assert plan_for(system, w, n_jobs=1).kernel == "krylov"
    got = sync_speeds(system, w, 4.0, n_jobs=1)
    expected = np.array([brute_force_speed(system, row, 4.0) for row in w])
    assert relative(got, expected, 4.0) < 1e-10


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    N=st.integers(3, 9),
    period=st.sampled_from([0.7, 3.0, 9.0]),
    gain=st.floats(0.0, 20.0),
)
def test_property_equals_the_exact_dense_kernels(seed, N, period, gain):
    """Whatever the kernel certifies equals the exact product kernel; the unpinned row (gain 0) included."""
    rng = np.random.default_rng(seed)
    system = random_system(rng, N=N, n=2, p=int(rng.integers(1, 4)), density=0.4)
    w = single_node_w(N, np.full(N, gain))
    w[0, 0] = 0.0
    got = krylov.log_rho_single_node_krylov(system, w, system.dwell * period) / period
    expected = sync_speeds(system, w, period, n_jobs=1, method="dense")  # N < KRYLOV_FROM: the exact kernels
    ok = np.isfinite(got)
    if ok.any():
        assert relative(got[ok], expected[ok], period) < 1e-10


@pytest.mark.usefixtures("krylov_everywhere")
def test_gain_grid_ranking_equals_brute_force():
    """A ranking over a gain grid (one batch per gain, each its own sub-step counts) against brute force."""
    rng = np.random.default_rng(44)
    system = paper_like(rng, 12)
    period, gains = 5.0, [0.5, 5.0, 40.0]
    assert plan_for(system, np.diag(np.full(12, 5.0)), n_jobs=1).kernel == "krylov"
    got = rank_pinnings(system, period, gains, n_jobs=1).speeds
    for i in range(12):
        for j, g in enumerate(gains):
            w = np.zeros(12)
            w[i] = g
            assert relative(got[i, j], brute_force_speed(system, w, period), period) < 1e-10, (i, g)


def test_balancing_with_a_tiny_coupling_entry_does_not_warn():
    """Regression (found by tests/test_fuzz_inputs.py): scipy's matrix_balance warned while casting its unused
    permutation for Λ with an entry of 5.5e-148; the general-Λ dense path balances first (these kernels' input)."""
    rng = np.random.default_rng(3)
    system = paper_like(rng, 4, coupling=np.array([[1.0, 5.5005461512239424e-148], [1.0, 0.0]]))
    system = SwitchedSystem(np.diag([1.0, 0.0]), system.coupling, 1.0, system.laplacians, check_assumption=False)
    got = sync_speeds(system, np.diag(np.full(4, 5.0)), 6.0, n_jobs=1)
    expected = np.array([brute_force_speed(system, row, 6.0) for row in np.diag(np.full(4, 5.0))])
    assert relative(got, expected, 6.0) < 1e-10


def test_taylor_remainder_bound_holds_and_is_tight():
    """The bound of sum_{j>K} x^j / j! (the smaller of Lagrange's and the geometric majorant) against mpmath's
    tail summed at 60 digits: never below it, and within 12 % of it wherever x < K + 2 by a margin."""
    import mpmath

    mpmath.mp.dps = 60
    for x in (0.3, 1.0, 2.5, 3.66, 8.0, 30.0):
        for K in (3, 10, 17, 24, 31, 60):
            exact = float(mpmath.nsum(lambda j, x=x: mpmath.mpf(x) ** j / mpmath.factorial(j), [K + 1, mpmath.inf]))
            got = float(np.exp(krylov._log_remainder(np.array(x), np.array(K))))
            assert got >= exact * (1 - 1e-12), (x, K)
            if x < 0.5 * (K + 2):
                assert got <= 1.12 * exact, (x, K, got / exact)


def test_termwise_quadrature_bound_covers_the_actual_error():
    """The term-by-term bound of the Gauss–Legendre error on Duhamel's integrand is at least the error measured
    with exact exponentials (random non-normal Y_0, a pinned block E), and the plan's d is the smallest it allows."""
    rng = np.random.default_rng(31)
    for trial in range(6):
        m, n = 10, 2
        Y0 = rng.standard_normal((m, m)) * rng.uniform(0.1, 0.35)
        E = np.zeros((m, m))
        E[:n, :n] = rng.standard_normal((n, n)) * rng.uniform(0.2, 1.0)
        Yc = Y0 + E
        nu_y, nu_0, e = (np.linalg.norm(M, 2) for M in (Yc, Y0, E))
        exact = scipy.linalg.expm(Yc) - scipy.linalg.expm(Y0)  # the integral of the integrand
        for d in (2, 3, 4, 5, 6):
            s, w = krylov._gauss(d)
            quad = sum(wj * scipy.linalg.expm((1 - sj) * Yc) @ E @ scipy.linalg.expm(sj * Y0) for sj, wj in zip(s, w))
            error = np.linalg.norm(quad - exact, 2)
            bound = krylov._termwise_quadrature_bound(d, nu_y, nu_0, e)
            assert bound >= error or error < 1e-14, (trial, d, bound, error)
    for args in [(3.66, 2.25, 1.41), (1.0, 0.8, 0.2), (4.5, 2.9, 1.41), (0.5, 0.5, 3.0)]:
        d, _ = krylov.quadrature_plan(*args)
        assert krylov._termwise_quadrature_bound(d - 1, *args) > krylov.FACTOR_TOL / 4, args  # d is the smallest
    assert krylov.quadrature_plan(3.66, 2.25, 1.41) == (11, 29)  # a benchmark sub-step (12 and 31 before)


def test_shards_and_chunks_agree_to_rounding_not_bit_for_bit():
    """The kernel plans per batch (the sub-step count is the largest its candidates need, the Ritz checks are
    scheduled on the batch), so a ranking sharded over candidates, or chunked over processes, agrees with the
    one-call ranking to rounding: the ≤ 1e-13 the docstrings of rank_pinnings, sync_speeds and
    pin_env.core.backends state. Every shard is also within 1e-10 of brute force."""
    rng = np.random.default_rng(1717)
    system = paper_like(rng, 30, p=4)
    gains = [1.0, 5.0, 10.0]
    assert plan_for(system, np.diag(np.full(30, 5.0)), n_jobs=1).kernel == "krylov"
    whole = rank_pinnings(system, 6.0, gains, n_jobs=1)
    expected = np.array([[brute_force_speed(system, 5.0 * np.eye(30)[i], 6.0) for i in range(30)]])
    for shards in (2, 7):
        got = rank_pinnings(system, 6.0, gains, backend="serial", shards=shards)
        assert relative(got.log_radius, whole.log_radius, 6.0) < 1e-13, shards
        assert got.best == whole.best
    assert relative(whole.speeds[:, 1][None], expected, 6.0) < 1e-10
