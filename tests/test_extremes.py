"""Numerical extremes against an independent high-precision reference (mpmath, 60 digits)."""

from __future__ import annotations

import warnings

import mpmath as mp
import numpy as np
import pytest

from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import SwitchedSystem
from pin_env.errors import AssumptionWarning, PinEnvError


def reference_speed(system: SwitchedSystem, w: np.ndarray, period: float, dps: int = 60) -> float:
    """b = ln ρ(R)/T with every expm, product and eigenvalue in mpmath at ``dps`` digits."""
    with mp.workdps(dps):
        N, n = system.num_nodes, system.state_dim
        R = mp.eye(N * n)
        for f, L in zip(system.dwell, system.laplacians):
            D = np.kron(np.eye(N), system.A) - np.kron(system.r * L + np.diag(w), system.coupling)
            R = mp.expm(mp.matrix(D.tolist()) * mp.mpf(float(f)) * mp.mpf(float(period))) * R
        eig = mp.eig(R, left=False, right=False)
        return float(mp.log(max(abs(e) for e in eig)) / mp.mpf(float(period)))


def assert_close(b, ref):
    assert abs(b - ref) <= max(1e-8 * abs(ref), 1e-10), (b, ref)


def test_random_two_node_systems_over_decades():
    """T from 1e-6 to 1e4, r from 1e-2 to 1e4, gains from 0 to 1e6, scalar and general Λ."""
    rng = np.random.default_rng(2024)
    extremes = {"bT": [], "T": [], "gain": [], "r": []}
    for _ in range(24):
        n = int(rng.integers(1, 3))
        adj = [rng.uniform(0, 1, (2, 2)) * (1 - np.eye(2)) for _ in range(2)]
        r = 10 ** rng.uniform(-2, 4)
        T = 10 ** rng.uniform(-6, 4)
        g = 0.0 if rng.random() < 0.2 else 10 ** rng.uniform(-3, 6)
        A = rng.normal(size=(n, n))
        lam = np.eye(n) if rng.random() < 0.5 else rng.normal(size=(n, n)) + 2 * np.eye(n)
        system = SwitchedSystem.from_adjacency(adj, A, lam, r=r, check_assumption=False)
        w = np.array([g, 0.0])
        ref = reference_speed(system, w, T)
        assert_close(sync_speeds(system, w, T)[0], ref)
        extremes["bT"].append(ref * T)
        extremes["T"].append(T)
        extremes["gain"].append(g)
        extremes["r"].append(r)
    print({k: (min(v), max(v)) for k, v in extremes.items()})


@pytest.mark.parametrize("T, gain, r", [(1e4, 1e6, 1e4), (1e-6, 1e6, 1e4), (1e4, 0.0, 1e4), (1e-6, 0.0, 1e-2)])
def test_corner_combinations(T, gain, r):
    adj = [[[0, 1.0], [0, 0]], [[0, 0], [0.3, 0]]]
    A = [[0.32, 0.304], [-0.544, 0.112]]
    for lam in (np.eye(2), np.array([[1.6, -1.0], [-0.6, 0.8]])):
        system = SwitchedSystem.from_adjacency(adj, A, lam, r=r)
        w = np.array([0.0, gain])
        assert_close(sync_speeds(system, w, T)[0], reference_speed(system, w, T))


@pytest.mark.parametrize("bT", [-1e4, -2000.0, -1.0, 1e-3, 1000.0])
def test_products_far_outside_double_range(bT):
    """Switched (non-commuting) 2-node system scaled so that ln ρ(R) = bT; reference in mpmath."""
    adj = [[[0, 1.0], [0, 0]], [[0, 0], [0.5, 0]]]
    base = SwitchedSystem.from_adjacency(adj, [[0.0]], [[1.0]], r=1.0)
    w = np.array([1.0, 0.0])
    T = 3.0
    b0 = sync_speeds(base, w, T)[0]
    system = SwitchedSystem.from_adjacency(adj, [[bT / T - b0]], [[1.0]], r=1.0)  # A shifts b additively
    got = sync_speeds(system, w, T)[0]
    assert_close(got, reference_speed(system, w, T, dps=80))
    assert got * T == pytest.approx(bT, rel=1e-9, abs=1e-9)


def test_nearly_defective_coupling_and_dynamics():
    eps = 1e-9
    A = np.array([[0.1, 1.0], [eps, 0.1]])  # a Jordan block, perturbed
    lam = np.array([[1.0, 1e3], [0.0, 1.0 + eps]])  # nearly defective, badly non-normal
    adj = [[[0, 1, 0], [0, 0, 1], [1, 0, 0]], [[0, 0, 1], [1, 0, 0], [0, 1, 0]]]
    system = SwitchedSystem.from_adjacency(adj, A, lam, r=0.7)
    for T in (0.01, 1.0, 10.0):
        w = np.array([0.0, 2.0, 0.0])
        assert_close(sync_speeds(system, w, T)[0], reference_speed(system, w, T, dps=80))


def test_disconnected_average_graph_does_not_synchronize():
    """Two separate pairs: pinning one pair leaves the other unsynchronized (b ≥ 0 with a neutral A)."""
    pair = np.zeros((4, 4))
    pair[0, 1] = pair[1, 0] = pair[2, 3] = pair[3, 2] = 1.0
    with pytest.warns(AssumptionWarning):
        system = SwitchedSystem.from_adjacency([pair, pair], np.zeros((1, 1)), np.eye(1))
    ranking = rank_pinnings(system, 2.0, [5.0])
    assert np.all(ranking.speeds >= -1e-12)
    assert not ranking.synchronizes.any()
    for node in range(4):
        w = np.eye(4)[node] * 5.0
        assert abs(ranking.speeds[node, 0] - reference_speed(system, w, 2.0)) <= 1e-10


def test_beyond_double_precision_range_is_a_clear_error():
    system = SwitchedSystem.from_adjacency([[[0, 1], [1, 0]]], [[0.0]], [[1.0]], r=1e300)
    with pytest.raises(PinEnvError, match="double precision"):
        sync_speeds(system, np.zeros(2), 1e4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(PinEnvError):
            sync_speeds(system, np.zeros(2), 1e300)


NEARLY_DEFECTIVE = np.array([[1.0, 1e3], [0.0, 1.0 + 1e-9]])
CYCLES = [[[0, 1, 0], [0, 0, 1], [1, 0, 0]], [[0, 0, 1], [1, 0, 0], [0, 1, 0]]]


@pytest.mark.parametrize(
    "A",
    [np.zeros((2, 2)), np.eye(2), np.array([[0.1, 1.0], [1e-9, 0.1]]), np.array([[0.32, 0.304], [-0.544, 0.112]])],
    ids=["zero", "eye", "jordan", "paper"],
)
@pytest.mark.parametrize("r, T", [(100.0, 300.0), (2.4e5, 2.7e3)])
def test_strongly_non_normal_coupling_at_large_r_T(A, r, T):
    """Λ = [[1, 1000], [0, 1 + 1e-9]] (issue 18: 11.64 for 3.938, 2.8e-3 at r = 100, T = 300), 200 digits."""
    from pin_env.scenarios import load_scenario

    for adj in (load_scenario("paper-system-1").system.adjacency, CYCLES):
        system = SwitchedSystem.from_adjacency(adj, A, NEARLY_DEFECTIVE, r=r, check_assumption=False)
        w = np.zeros(system.num_nodes)
        w[1] = 5.0
        assert_close(sync_speeds(system, w, T)[0], reference_speed(system, w, T, dps=200))


def test_gains_from_1e7_to_9e7():
    """Huge gains with a slow dominant mode (relative errors of up to 8e-7 before issue 18)."""
    rng = np.random.default_rng(1)
    for _ in range(16):
        n = int(rng.integers(1, 3))
        adj = [rng.uniform(0, 1, (2, 2)) * (1 - np.eye(2)) for _ in range(2)]
        r, T, g = 10 ** rng.uniform(-2, 4), 10 ** rng.uniform(-6, 4), 0.9 * 10 ** rng.uniform(7, 8)
        A = rng.normal(size=(n, n))
        lam = np.eye(n) if rng.random() < 0.5 else rng.normal(size=(n, n)) + 2 * np.eye(n)
        system = SwitchedSystem.from_adjacency(adj, A, lam, r=r, check_assumption=False)
        w = np.array([g, 0.0])
        assert_close(sync_speeds(system, w, T)[0], reference_speed(system, w, T, dps=80))


@pytest.mark.parametrize(
    "period, w_max",
    [(1.259940671497598e-241, 3.0964006070380634e154), (1.259940671497598e-241, 2.6053958182724444e114), (1.0, 1e-320)],
)
def test_optimal_gain_at_extreme_periods_and_gains(period, w_max):
    """Found by the fuzz harness after the merge of issues 13-18: overflow warnings inside R - I and Brent."""
    from pin_env.core.ranking import optimal_gain
    from pin_env.scenarios import load_scenario

    system = load_scenario("paper-system-1").system
    try:
        w, b = optimal_gain(system, 1, period, 0.0, w_max, grid=5)
    except PinEnvError as exc:  # a clear refusal is allowed; a warning or a non-finite answer is not
        assert "extreme" in str(exc) or "period" in str(exc), exc
    else:
        assert 0.0 <= w <= w_max and np.isfinite(b)
