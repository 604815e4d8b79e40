"""Theorem 3's T0 and the exact switch periods, against the paper and brute force."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from conftest import brute_force_speed

from pin_env.core.average import average_speeds
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.core.threshold import switch_period_threshold, switch_periods
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario

PACKAGED = ["paper-system-1", "paper-system-2", "paper-threshold-example"]


def spectral_norm_bounds(system: SwitchedSystem, gain: float) -> np.ndarray:
    """d_i = max_k ||I ⊗ A - (r L_k + W_i) ⊗ Λ||_2, from the definition."""
    N = system.num_nodes
    out = []
    for i in range(N):
        W = np.zeros((N, N))
        W[i, i] = gain
        out.append(
            max(
                np.linalg.norm(np.kron(np.eye(N), system.A) - np.kron(system.r * L + W, system.coupling), 2)
                for L in system.laplacians
            )
        )
    return np.array(out)


def bounds(bbar, d, T):
    """The proof's upper bound for each node and lower bound for each node, with plain exp."""
    phi = np.exp(d * T) - 1 - d * T
    return np.exp(bbar * T) + 2 * phi, np.exp(bbar * T) - 2 * phi


def test_threshold_example_T0_matches_the_reconstruction():
    system = load_scenario("paper-threshold-example").system
    est = switch_period_threshold(system, [5.0])
    assert est.winner == Pinning.single(2, 5.0)
    assert 3.80e-4 < est.threshold < 3.95e-4  # ≈ 3.86e-4; the paper's 4.5e-4 within 15 %
    assert abs(est.threshold - 4.5e-4) / 4.5e-4 < 0.15
    d = spectral_norm_bounds(system, 5.0)
    np.testing.assert_allclose(est.norm_bounds[:, 0], d, rtol=1e-12)
    bbar = average_speeds(system, [5.0])[:, 0]
    np.testing.assert_allclose(est.average_speeds[:, 0], bbar, rtol=0, atol=0)
    # T0 solves the paper's equation, and the winner's bound is below every rival's before it
    upper, lower = bounds(bbar, d, est.threshold)
    rivals = [0, 1, 3]
    assert upper[2] == pytest.approx(lower[rivals].min(), abs=1e-13)
    assert est.rival.nodes == (rivals[int(np.argmin(lower[rivals]))],)
    for T in np.geomspace(est.threshold * 1e-4, est.threshold * 0.999, 40):
        upper, lower = bounds(bbar, d, T)
        assert upper[2] < lower[rivals].min()


@pytest.mark.parametrize("name", PACKAGED)
def test_T0_is_below_the_first_true_switch(name):
    system = load_scenario(name).system
    est = switch_period_threshold(system, [5.0])
    scan = switch_periods(system, [5.0], t_min=est.threshold, t_max=10.0)
    assert scan.best_at_t_min == est.winner
    assert scan.switches and est.threshold < scan.switches[0].period


def test_first_switch_on_the_threshold_example_is_1_557_to_1e_6():
    system = load_scenario("paper-threshold-example").system
    scan = switch_periods(system, [5.0], t_min=1e-3, t_max=10.0)
    first = scan.switches[0]
    assert first.before == Pinning.single(2, 5.0) and first.after == Pinning.single(1, 5.0)
    assert first.period == pytest.approx(1.557, abs=1e-3)  # the paper reads 1.57 off its figure
    # independent b just below and just above: the order flips within 1e-6 relative
    w2, w1 = 5.0 * np.eye(4)[2], 5.0 * np.eye(4)[1]
    below, above = first.period * (1 - 1e-6), first.period * (1 + 1e-6)
    assert brute_force_speed(system, w2, below) < brute_force_speed(system, w1, below)
    assert brute_force_speed(system, w1, above) < brute_force_speed(system, w2, above)
    assert [(s.before.nodes[0], s.after.nodes[0]) for s in scan.switches] == [(2, 1), (1, 2), (2, 1)]


def test_remark_variant_drops_A_and_needs_identity_coupling():
    system = load_scenario("paper-system-1").system  # Λ = I
    est = switch_period_threshold(system, [5.0], variant="remark")
    N = system.num_nodes
    for i in range(N):
        W = np.zeros((N, N))
        W[i, i] = 5.0
        M_av = system.r * system.average_laplacian + W
        assert est.average_speeds[i, 0] == pytest.approx(-np.linalg.eigvals(M_av).real.min(), abs=1e-12)
        d = max(np.linalg.norm(system.r * L + W, 2) for L in system.laplacians)
        assert est.norm_bounds[i, 0] == pytest.approx(d, rel=1e-12)
    # with Λ = I, the Remark's b̄ is the theorem's b̄ minus max Re eig(A): same winner
    theorem = switch_period_threshold(system, [5.0])
    shift = np.linalg.eigvals(system.A).real.max()
    np.testing.assert_allclose(est.average_speeds, theorem.average_speeds - shift, atol=1e-12)
    assert est.winner == theorem.winner and 0 < est.threshold < 1.0
    with pytest.raises(ValidationError, match="coupling"):
        switch_period_threshold(load_scenario("paper-threshold-example").system, variant="remark")
    with pytest.raises(ValidationError, match="variant"):
        switch_period_threshold(system, variant="paper")


def test_tied_average_winner_has_zero_threshold_and_no_spurious_switches():
    # nodes 0 and 1 are interchangeable in every topology (b_0(T) = b_1(T)), and node 2 drives nobody
    adj = [[[0, 0, 0], [0, 0, 0], [1, 1, 0]], [[0, 1, 0], [1, 0, 0], [0, 0, 0]]]
    system = SwitchedSystem.from_adjacency(adj, A=[[0.2, 0.5], [-0.5, 0.2]], coupling=np.eye(2))
    est = switch_period_threshold(system, [2.0])
    bbar = est.average_speeds[:, 0]
    assert bbar[0] == pytest.approx(bbar[1], abs=1e-13) and bbar[0] < bbar[2]
    assert est.threshold == 0.0 and est.winner.nodes == (0,)
    scan = switch_periods(system, [2.0], t_min=1e-2, t_max=20.0)
    assert scan.best_at_t_min.nodes == (0,) and scan.switches == ()


# --- random 6-node instances against a brute-force fine grid ------------------------------------------------


def random_instance(seed: int, n: int) -> SwitchedSystem:
    rng = np.random.default_rng(seed)
    N, p = 6, 4
    adj = (rng.random((p, N, N)) < 0.35) * rng.uniform(0.5, 1.5, (p, N, N))
    adj[:, np.arange(N), np.arange(N)] = 0.0
    theta, a = rng.uniform(0.2, 1.0), rng.uniform(0.0, 0.4)
    A = np.array([[a, theta], [-theta, a]]) if n == 2 else np.array([[a]])
    coupling = np.eye(2) + 0.4 * rng.normal(size=(2, 2)) if n == 2 else np.eye(1)
    return SwitchedSystem.from_adjacency(list(adj), A, coupling, r=1.0, check_assumption=False)


def brute_force_grid(system: SwitchedSystem, gain: float, periods: np.ndarray) -> np.ndarray:
    """b of every single-node pinning at every period: expm of every segment (batched over T), product, eigvals."""
    N, n = system.num_nodes, system.state_dim
    out = np.empty((periods.size, N))
    for i in range(N):
        W = np.zeros((N, N))
        W[i, i] = gain
        R = np.broadcast_to(np.eye(N * n), (periods.size, N * n, N * n))
        for f, L in zip(system.dwell, system.laplacians, strict=True):
            D = np.kron(np.eye(N), system.A) - np.kron(system.r * L + W, system.coupling)
            R = scipy.linalg.expm(f * periods[:, None, None] * D[None]) @ R
        out[:, i] = np.log(np.abs(np.linalg.eigvals(R)).max(axis=1)) / periods
    return out


@pytest.mark.parametrize("seed, n", [(2, 2), (6, 2), (3, 1), (9, 1)])
def test_switch_periods_agree_with_a_brute_force_grid(seed, n):
    system = random_instance(seed, n)
    t_min, t_max = 0.05, 10.0
    grid = np.geomspace(t_min, t_max, 1501)
    B = brute_force_grid(system, 5.0, grid)
    best = B.argmin(axis=1)
    changes = np.flatnonzero(best[:-1] != best[1:])
    scan = switch_periods(system, [5.0], t_min=t_min, t_max=t_max)
    assert len(changes) >= 1  # the instance is not vacuous
    assert len(scan.switches) == len(changes)
    for k, s in zip(changes, scan.switches, strict=True):
        assert grid[k] <= s.period <= grid[k + 1]
        assert (s.before.nodes[0], s.after.nodes[0]) == (best[k], best[k + 1])
    rows, cols = np.nonzero((B[:-1] < 0) != (B[1:] < 0))
    found = sorted((z.period, z.pinning.nodes[0], z.synchronizes_above) for z in scan.zero_crossings)
    expected = sorted(zip(rows, cols, B[rows + 1, cols] < 0, strict=True), key=lambda x: grid[x[0]])
    assert len(found) == len(expected)
    for (period, node, sync), (k, col, sync_bf) in zip(found, expected, strict=True):
        assert grid[k] <= period <= grid[k + 1] and node == col and sync == sync_bf


def test_switch_periods_validates_its_range():
    system = load_scenario("paper-system-1").system
    with pytest.raises(ValidationError, match="t_max"):
        switch_periods(system, t_min=2.0, t_max=1.0)
    with pytest.raises(ValidationError, match="t_min"):
        switch_periods(system, t_min=0.0, t_max=1.0)
