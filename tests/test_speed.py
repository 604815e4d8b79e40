"""Exact speeds against independent computations and closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from conftest import brute_force_speed, random_system
from hypothesis import given
from hypothesis import strategies as st

from pin_env.core.speed import (
    log_spectral_radius,
    monodromy,
    segment_matrices,
    spectral_radius,
    sync_speed,
    sync_speeds,
)
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError


@pytest.mark.parametrize("identity", [False, True])
def test_matches_brute_force_on_random_directed_weighted(identity):
    rng = np.random.default_rng(7)
    for trial in range(6):
        system = random_system(
            rng, N=int(rng.integers(2, 7)), n=2, p=int(rng.integers(1, 5)), identity_coupling=identity
        )
        period = float(rng.uniform(0.2, 5.0))
        w = rng.uniform(0.0, 4.0, size=system.num_nodes) * (rng.random(system.num_nodes) < 0.5)
        expected = brute_force_speed(system, w, period)
        got = sync_speeds(system, w[None, :], period)[0]
        assert got == pytest.approx(expected, rel=1e-9, abs=1e-12), trial


def test_identity_fast_path_equals_general_path():
    """Proposition 1's N x N reduction equals the Nn x Nn computation to 1e-10 relative."""
    rng = np.random.default_rng(11)
    for _ in range(8):
        fast = random_system(rng, N=6, n=3, p=4, identity_coupling=True)
        assert fast.coupling_scalar == 1.0
        # the same system with a coupling that is I but not recognised as scalar: perturb-free copy via 1x1 trick
        general_b = []
        for node in range(fast.num_nodes):
            w = np.zeros(fast.num_nodes)
            w[node] = 3.0
            general_b.append(brute_force_speed(fast, w, 2.5))
        got = sync_speeds(fast, np.eye(fast.num_nodes) * 3.0, 2.5)
        np.testing.assert_allclose(got, general_b, rtol=1e-10, atol=1e-13)


def test_scalar_coupling_fast_path():
    rng = np.random.default_rng(3)
    base = random_system(rng, N=5, n=2, p=3, identity_coupling=True)
    scaled = SwitchedSystem(base.A, 0.7 * np.eye(2), base.r, base.laplacians, base.dwell, check_assumption=False)
    assert scaled.coupling_scalar == pytest.approx(0.7)
    w = np.array([0.0, 2.0, 0.0, 1.0, 0.0])
    assert sync_speeds(scaled, w, 1.7)[0] == pytest.approx(brute_force_speed(scaled, w, 1.7), rel=1e-10)


def test_identical_topologies_equal_static_case_for_any_dwell():
    rng = np.random.default_rng(5)
    single = random_system(rng, N=5, n=2, p=1)
    L = single.laplacians[0]
    for dwell in ([0.5, 0.5], [0.1, 0.2, 0.7], [0.9, 0.1]):
        system = SwitchedSystem(single.A, single.coupling, single.r, [L] * len(dwell), dwell, check_assumption=False)
        w = np.array([0.0, 0.0, 4.0, 0.0, 0.0])
        D = np.kron(np.eye(5), single.A) - np.kron(single.r * L + np.diag(w), single.coupling)
        expected = np.linalg.eigvals(D).real.max()
        for period in (0.01, 1.0, 30.0):
            assert sync_speeds(system, w, period)[0] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_commuting_laplacians_give_the_average_generator():
    """Circulant Laplacians commute; with W = wI and A = aI + cΛ every D_k commutes, so R = exp(T D_av)."""
    N = 6
    shift = np.roll(np.eye(N), 1, axis=1)
    adjs = [shift, shift @ shift + shift.T, shift.T * 2.0]
    lam = np.array([[1.2, 0.4], [-0.3, 0.9]])
    A = 0.3 * np.eye(2) + 0.5 * lam
    dwell = [0.2, 0.5, 0.3]
    system = SwitchedSystem.from_adjacency(adjs, A, lam, r=1.3, dwell=dwell)
    w = np.full(N, 0.8)
    D_av = np.kron(np.eye(N), A) - np.kron(1.3 * system.average_laplacian + np.diag(w), lam)
    expected = np.linalg.eigvals(D_av).real.max()
    for period in (0.5, 3.0, 20.0):
        assert sync_speeds(system, w, period)[0] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("bT", [-2000.0, 2000.0, -1e4])
@pytest.mark.parametrize("coupling", ["scalar", "general"])
def test_speed_is_finite_and_exact_where_rho_under_or_overflows(bT, coupling):
    """Static 2-node complete graph: closed form. rho(R) = exp(bT) is not a double here."""
    period = 100.0
    b_expected = bT / period
    lam = np.eye(2) if coupling == "scalar" else np.array([[1.0, 0.5], [0.0, 1.0]])
    # D = I⊗A − (L + wI)⊗Λ; Λ's eigenvalues are 1 (Jordan for "general"), L's are 0 and 2.
    # With W = wI the slowest mode is a − w (L's eigenvalue 0) when a is the eigenvalue of A = aI.
    w = 5.0
    a = b_expected + w
    system = SwitchedSystem.from_adjacency([[[0, 1], [1, 0]]] * 2, a * np.eye(2), lam, r=1.0)
    got = sync_speeds(system, np.full(2, w), period)[0]
    assert np.isfinite(got)
    assert got == pytest.approx(b_expected, rel=1e-8)
    rho = spectral_radius(system, Pinning((0, 1), (w, w)), period)
    assert rho == (0.0 if bT < -745 else np.inf) or np.isclose(np.log(rho), bT)


def test_large_gains_and_long_periods_stay_finite():
    rng = np.random.default_rng(9)
    system = random_system(rng, N=4, n=2, p=3)
    for gain in (0.0, 1e3, 1e6):
        for period in (1e-6, 1e-2, 1e2, 1e4):
            b = sync_speeds(system, np.array([gain, 0, 0, 0.0]), period)[0]
            assert np.isfinite(b)


def test_monodromy_is_the_ordered_product():
    rng = np.random.default_rng(2)
    system = random_system(rng, N=3, n=2, p=3)
    pin = Pinning.single(1, 2.0)
    D = segment_matrices(system, pin)
    T = 1.3
    expected = np.eye(6)
    for f, Dk in zip(system.dwell, D):
        expected = scipy.linalg.expm(f * T * Dk) @ expected
    np.testing.assert_allclose(monodromy(system, pin, T), expected, rtol=1e-12, atol=1e-14)
    # and the order matters: the reversed product differs in general
    reversed_prod = np.eye(6)
    for f, Dk in zip(system.dwell[::-1], D[::-1]):
        reversed_prod = scipy.linalg.expm(f * T * Dk) @ reversed_prod
    assert not np.allclose(reversed_prod, expected)
    rho = np.abs(np.linalg.eigvals(expected)).max()
    assert log_spectral_radius(system, pin, T) == pytest.approx(np.log(rho), rel=1e-10)
    assert sync_speed(system, pin, T) == pytest.approx(np.log(rho) / T, rel=1e-10)


def test_segment_matrix_layout():
    system = SwitchedSystem.from_adjacency(
        [[[0, 2.0], [0, 0]]], A=[[1.0, 0], [0, 2.0]], coupling=[[1.0, 1.0], [0, 1.0]], r=0.5
    )
    D = segment_matrices(system, Pinning.single(0, 3.0))[0]
    L = np.array([[2.0, -2.0], [0, 0]])
    expected = np.kron(np.eye(2), system.A) - np.kron(0.5 * L + np.diag([3.0, 0.0]), system.coupling)
    np.testing.assert_array_equal(D, expected)


def test_gains_of_a_repeated_node_add():
    rng = np.random.default_rng(4)
    system = random_system(rng, N=4)
    twice = sync_speed(system, Pinning((2, 2), (1.5, 2.5)), 2.0)
    once = sync_speed(system, Pinning.single(2, 4.0), 2.0)
    assert twice == pytest.approx(once, rel=1e-13)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "x", None, True])
def test_bad_period_is_rejected(bad):
    system = random_system(np.random.default_rng(0), N=3)
    with pytest.raises(ValidationError, match="period"):
        sync_speed(system, None, bad)


def test_bad_pinning_is_rejected():
    system = random_system(np.random.default_rng(0), N=3)
    with pytest.raises(ValidationError, match=r"pinning.nodes.*\[0, 2\]"):
        sync_speed(system, Pinning.single(3, 1.0), 1.0)
    with pytest.raises(ValidationError, match="pinning.gains"):
        Pinning.single(0, -1.0)
    with pytest.raises(ValidationError, match="gains"):
        sync_speeds(system, np.ones((2, 4)), 1.0)


# --- properties ----------------------------------------------------------------------------

systems = st.builds(
    lambda seed, N, p, identity: random_system(np.random.default_rng(seed), N=N, n=2, p=p, identity_coupling=identity),
    st.integers(0, 2**31),
    st.integers(2, 6),
    st.integers(1, 4),
    st.booleans(),
)


@given(systems, st.floats(0.05, 20.0), st.integers(0, 2**31))
def test_relabeling_nodes_permutes_speeds(system, period, seed):
    perm = np.random.default_rng(seed).permutation(system.num_nodes)
    relabeled = system.relabeled(perm)
    b = sync_speeds(system, np.eye(system.num_nodes) * 2.0, period)
    b_rel = sync_speeds(relabeled, np.eye(system.num_nodes) * 2.0, period)
    np.testing.assert_allclose(b_rel, b[perm], rtol=1e-8, atol=1e-10)


@given(systems, st.floats(0.05, 20.0), st.floats(-3.0, 3.0))
def test_adding_cI_to_A_shifts_every_speed_by_c(system, period, c):
    """I⊗(A + cI) = I⊗A + cI commutes with everything, for any Λ: an additive shift (Prop. 1)."""
    shifted = SwitchedSystem(
        system.A + c * np.eye(system.state_dim),
        system.coupling,
        system.r,
        system.laplacians,
        system.dwell,
        check_assumption=False,
    )
    w = np.eye(system.num_nodes) * 1.5
    np.testing.assert_allclose(
        sync_speeds(shifted, w, period), sync_speeds(system, w, period) + c, rtol=1e-8, atol=1e-9
    )


@given(systems, st.floats(0.05, 20.0), st.integers(1, 3))
def test_cyclic_rotation_of_the_switching_order_keeps_speeds(system, period, k):
    """eig(F_p ... F_1) = eig(F_1 F_p ... F_2): starting the period elsewhere changes nothing."""
    k = k % system.num_topologies
    rotated = SwitchedSystem(
        system.A,
        system.coupling,
        system.r,
        np.roll(system.laplacians, k, axis=0),
        np.roll(system.dwell, k),
        check_assumption=False,
    )
    w = np.eye(system.num_nodes) * 2.0
    np.testing.assert_allclose(sync_speeds(rotated, w, period), sync_speeds(system, w, period), rtol=1e-7, atol=1e-9)


@given(systems, st.floats(0.01, 50.0))
def test_speed_is_finite(system, period):
    b = sync_speeds(system, np.eye(system.num_nodes) * 3.0, period)
    assert np.all(np.isfinite(b))
