"""pin_env.core.batched: batched kernels for many small systems against the brute force and the core."""

from __future__ import annotations

import dataclasses
import gc
import math
import weakref
from fractions import Fraction

import mpmath
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.special
from conftest import brute_force_speed, random_system
from hypothesis import given
from hypothesis import strategies as st

import pin_env.core.batched as batched
import pin_env.core.log_rho as log_rho_module
import pin_env.core.plan as plan_module
from pin_env.core.ranking import rank_many, rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.system import SwitchedSystem
from pin_env.core.taylor import TAYLOR18_TABLE, scaling_squarings, taylor18, taylor_theta, taylor_thetas
from pin_env.scenarios.generate import generate_scenario

PAPER_A = np.array([[0.32, 0.304], [-0.544, 0.112]])


def relative(a, b, period: float = 1.0) -> float:
    """max |a - b| / max(|b|, 1/T): relative in b, absolute in bT where |bT| < 1 (the suite's convention)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0 / period)))


def test_taylor_theta_bounds_the_remainder():
    for degree in (8, 12, 18):
        theta = taylor_theta(degree)
        remainder = math.exp(theta) - sum(theta**j / math.factorial(j) for j in range(degree + 1))
        assert remainder == pytest.approx(2.0**-53, rel=1e-3)


@pytest.mark.parametrize("tol", [2.0**-53, 1e-10])
def test_taylor_theta_solves_the_incomplete_gamma_equation(tol):
    """Independent closed form: theta_K solves e^x P(K + 1, x) = tol (P the regularised lower gamma)."""
    thetas = taylor_thetas(tol, 30)
    for degree in range(3, 31):

        def excess(x: float, degree: int = degree) -> float:
            return math.log(scipy.special.gammainc(degree + 1, x)) + x - math.log(tol)

        expected = scipy.optimize.brentq(excess, 1e-8, 50.0, xtol=1e-15)
        assert thetas[degree] == taylor_theta(degree, tol)
        assert thetas[degree] == pytest.approx(expected, rel=1e-12)


def test_taylor18_table_expands_to_the_taylor_polynomial():
    """The table's formula, expanded in exact rational arithmetic, is sum_{j <= 18} x^j / j! to the last bits."""

    def poly(row):  # a row of the table on (1, x, x^2, x^3, x^6)
        out = [Fraction(0)] * 7
        for power, c in zip((0, 1, 2, 3, 6), row, strict=True):
            out[power] = Fraction(float(c))
        return out

    def times(a, b):
        out = [Fraction(0)] * (len(a) + len(b) - 1)
        for i, x in enumerate(a):
            for j, y in enumerate(b):
                out[i + j] += x * y
        return out

    def plus(a, b):
        size = max(len(a), len(b))
        return [x + y for x, y in zip(a + [0] * (size - len(a)), b + [0] * (size - len(b)), strict=True)]

    b1, b2, b3, b4, b5 = (poly(row) for row in TAYLOR18_TABLE)
    a9 = plus(times(b1, b5), b4)
    total = plus(b2, times(plus(b3, a9), a9))
    assert not any(total[19:])  # degree 18
    for j, c in enumerate(total[:19]):
        assert abs(float(c * math.factorial(j)) - 1.0) < 4e-16, j


def test_taylor18_against_mpmath_and_a_long_double_sum():
    """Random matrices up to ||Y||_1 = theta_18: T_18 within rounding of the exact sum, e^Y within 2^-53 e^||Y||."""
    rng = np.random.default_rng(18)
    theta = taylor_theta(18)
    Y = rng.standard_normal((40, 9, 9)) * rng.choice([0.1, 1.0, 3.0], (40, 1, 1))
    Y[::4] = np.triu(Y[::4])  # non-normal ones too
    Y *= theta * rng.uniform(0.3, 1.0, (40, 1, 1)) / np.abs(Y).sum(axis=1).max(axis=1)[:, None, None]
    got = taylor18(Y)
    exact = np.broadcast_to(np.eye(9, dtype=np.longdouble), Y.shape).copy()
    for j in range(18, 0, -1):  # Horner in long double
        exact = np.eye(9, dtype=np.longdouble) + (Y.astype(np.longdouble) @ exact) / j
    scale = np.abs(exact.astype(float)).sum(axis=1).max(axis=1)
    err = np.abs((got.astype(np.longdouble) - exact).astype(float)).sum(axis=1).max(axis=1) / scale
    assert err.max() < 2e-15
    mpmath.mp.dps = 30
    for c in range(0, 40, 8):
        expm = np.array(mpmath.expm(mpmath.matrix(Y[c].tolist())).tolist(), dtype=float)
        bound = 2.0**-53 * math.exp(np.abs(Y[c]).sum(axis=0).max()) + 4e-16 * np.abs(expm).sum(axis=0).max()
        assert np.abs(got[c] - expm).sum(axis=0).max() <= bound


def test_exponentials_equal_scipy_expm():
    rng = np.random.default_rng(3)
    X = rng.standard_normal((50, 7, 7)) * rng.choice([0.01, 0.5, 3.0, 20.0], 50)[:, None, None]
    F, log_scale, declined = batched._factors(X[:, None])
    assert not declined.any()
    for c in range(50):
        expected = scipy.linalg.expm(X[c])
        got = F[c, 0] * math.exp(log_scale[c])
        assert np.abs(got - expected).max() <= 1e-13 * np.abs(expected).max() * max(1.0, np.abs(X[c]).sum(0).max())


@pytest.mark.parametrize("coupling", ["identity", "scalar", "negative", "general"])
def test_small_systems_agree_with_brute_force(coupling):
    rng = np.random.default_rng({"identity": 1, "scalar": 2, "negative": 4, "general": 3}[coupling])
    computed = total = 0
    for trial in range(12):
        N = int(rng.integers(2, 13))
        base = random_system(
            rng,
            N=N,
            n=2,
            p=int(rng.integers(1, 5)),
            identity_coupling=coupling != "general",
            density=float(rng.uniform(0.1, 0.8)),
        )
        lam = {
            "identity": np.eye(2),
            "scalar": 2.5 * np.eye(2),
            "negative": -0.3 * np.eye(2),
            "general": base.coupling,
        }[coupling]
        system = SwitchedSystem(PAPER_A, lam, base.r, base.laplacians, base.dwell, check_assumption=False)
        period = float(rng.choice([0.2, 1.0, 6.0, 20.0]))
        w = np.zeros((N + 2, N))
        w[np.arange(N), np.arange(N)] = rng.choice([0.0, 0.5, 5.0, 50.0], N)
        w[N:] = rng.uniform(0.0, 5.0, (2, N))  # multi-node pinnings too
        got = batched.small_system_log_rho(system, w, period)
        assert got is not None
        done = ~np.isnan(got)  # declined: wide segments (large T w)
        computed, total = computed + done.sum(), total + done.size
        if done.any():
            expected = np.array([brute_force_speed(system, row, period) for row in w[done]])
            assert relative(got[done] / period, expected, period) < 1e-10, trial
    assert computed >= 0.6 * total


@given(st.integers(0, 2**32 - 1))
def test_property_batched_equals_core_dense_path(seed):
    """Random directed weighted systems, both couplings: the dispatching sync_speeds against the dense path."""
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 11))
    system = random_system(
        rng,
        N=N,
        n=int(rng.integers(1, 3)),
        p=int(rng.integers(1, 5)),
        identity_coupling=bool(rng.integers(2)),
        density=float(rng.uniform(0.1, 0.9)),
    )
    period = float(np.exp(rng.uniform(np.log(0.05), np.log(30.0))))
    w = np.diag(rng.uniform(0.0, 20.0, N))
    fast = sync_speeds(system, w, period, n_jobs=1)
    plan = dataclasses.replace(plan_module.plan_for(system, w, n_jobs=1), batched=False)
    reference = log_rho_module.run_plan(plan, w, period) / period
    assert relative(fast, reference, period) < 1e-10


def test_tiny_exponents_and_wide_segments_are_declined():
    system = random_system(np.random.default_rng(5), N=6, identity_coupling=True)
    w = np.eye(6) * 2.0
    assert np.isnan(batched.small_system_log_rho(system, w, 1e-6)).all()  # rho(R) -> 1: the core's path
    assert np.isnan(batched.small_system_log_rho(system, w * 1e4, 10.0)).all()  # Gershgorin width > 600
    assert not np.isnan(batched.small_system_log_rho(system, w, 1.0)).any()
    # the dispatching core still answers them, and agrees with the brute force
    for T, scale in ((1e-6, 1.0), (10.0, 1e4)):
        got = sync_speeds(system, w * scale, T, n_jobs=1)
        expected = [brute_force_speed(system, row, T) for row in w * scale]
        assert relative(got, expected, T) < 1e-9


def test_dominant_eigenvalue_certificate_against_mpmath():
    """Non-normal products with clustered, complex and nearly equal dominant eigenvalues."""
    rng = np.random.default_rng(11)
    mpmath.mp.dps = 40
    cases = []
    for kind in range(6):
        m = 8
        V = rng.standard_normal((m, m))
        lam = rng.uniform(0.1, 0.5, m)
        if kind == 1:
            lam[:2] = [0.9, 0.9 * (1 - 1e-9)]  # a tiny gap
        elif kind == 2:
            lam[:3] = 0.9  # a cluster
        P = V @ np.diag(lam) @ np.linalg.inv(V)
        if kind == 3:  # a dominant complex pair
            P[:2, :2] = [[0.6, -0.7], [0.7, 0.6]]
        if kind == 4:  # strongly non-normal: rho << ||P||
            P = np.triu(rng.standard_normal((m, m)) * 50, 1) + np.diag(lam)
        cases.append(P / np.abs(P).max())
    P = np.stack(cases)
    got = batched.dominant_log_modulus(P)
    for c in range(P.shape[0]):
        ev = mpmath.eig(mpmath.matrix(P[c].tolist()))[0]
        expected = float(mpmath.log(max(abs(e) for e in ev)))
        assert abs(got[c] - expected) < 1e-11 * max(1.0, abs(expected)), c


def test_commuting_nonscalar_coupling_is_left_to_the_core():
    system = SwitchedSystem(
        np.diag([0.2, -0.3]),
        np.diag([1.0, 0.5]),
        1.0,
        random_system(np.random.default_rng(2), N=4).laplacians,
        check_assumption=False,
    )
    assert batched.stack_size(system) is None and not batched.batched_pays(system)
    assert batched.small_system_log_rho(system, np.eye(4), 1.0) is None


def test_results_do_not_depend_on_the_batch():
    rng = np.random.default_rng(8)
    system = random_system(rng, N=9, identity_coupling=False)
    w = np.diag(rng.uniform(0.5, 9.0, 9))
    whole = batched.small_system_log_rho(system, w, 3.0)
    parts = np.concatenate([batched.small_system_log_rho(system, w[i : i + 2], 3.0) for i in range(0, 9, 2)])
    np.testing.assert_array_equal(whole, parts)


def test_rank_many_equals_rank_pinnings():
    spec = {
        "family": "erdos_renyi",
        "num_nodes": [3, 9],
        "num_topologies": 3,
        "period": {"uniform": [0.5, 8.0]},
        "gains": [1.0, 5.0, 10.0],
    }
    problems = []
    for i in range(20):
        sc = generate_scenario(spec, np.random.default_rng([1, i]))
        problems.append((sc.system, sc.period, sc.gains))
    general = generate_scenario(dict(spec, coupling={"min_re_eig": 0.5, "scale": 1.0}), np.random.default_rng(4))
    problems.append((general.system, general.period, general.gains))
    big = generate_scenario(dict(spec, num_nodes=40), np.random.default_rng(5))  # not batched: the core path
    problems.append((big.system, big.period, big.gains))
    for (system, T, gains), got in zip(problems, rank_many(problems), strict=True):
        expected = rank_pinnings(system, T, gains).speeds
        assert got.shape == expected.shape and relative(got, expected, T) < 1e-10


def test_single_node_speeds_memo_and_fallback():
    system = random_system(np.random.default_rng(4), N=7, identity_coupling=True)
    speeds = batched.SingleNodeSpeeds(system, 2.0)
    w = np.zeros(7)
    w[3] = 4.5
    value = speeds.log_rho(3, 4.5)
    assert abs(value / 2.0 - brute_force_speed(system, w, 2.0)) < 1e-10 * max(1.0, abs(value / 2.0))
    assert speeds.log_rho(3, 4.5) == value and len(speeds._memo) == 1
    commuting = SwitchedSystem(
        np.diag([0.2, -0.3]), np.diag([1.0, 0.5]), 1.0, system.laplacians, check_assumption=False
    )
    assert math.isnan(batched.SingleNodeSpeeds(commuting, 2.0).log_rho(0, 1.0))


def test_continuous_env_exact_reward_is_the_exact_speed():
    import gymnasium as gym

    env = gym.make("pin_env/PinningContinuous-v0", scenario="paper-system-1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        _, reward, _, _, info = env.step(action)
        system = env.unwrapped.system
        w = np.zeros(system.num_nodes)
        w[info["nodes"][0]] = info["gains"][0]
        b = brute_force_speed(system, w, env.unwrapped.period)
        assert abs(info["speed"] - b) < 1e-10 * max(1.0, abs(b)) and reward == -info["speed"]
        env.reset()
    env.close()


def test_continuous_env_large_system_runs_with_one_blas_thread(monkeypatch):
    """N = 40 (above the batched sizes): the exact step's core call runs with one BLAS thread, whatever the host set."""
    import gymnasium as gym
    from threadpoolctl import ThreadpoolController, threadpool_limits

    import pin_env.envs.continuous as continuous_module

    seen = []

    def recording_sync_speeds(*args, **kwargs):
        seen.append([info["num_threads"] for info in ThreadpoolController().info() if info["user_api"] == "blas"])
        return sync_speeds(*args, **kwargs)

    monkeypatch.setattr(continuous_module, "sync_speeds", recording_sync_speeds)
    spec = {"family": "erdos_renyi", "num_nodes": 40, "edge_prob": 0.1, "num_topologies": 2, "period": 2.0}
    env = gym.make("pin_env/PinningContinuous-v0", scenario=spec, pool_size=1)
    env.reset(seed=0)
    system = env.unwrapped.system
    assert not batched.SingleNodeSpeeds(system, env.unwrapped.period).supported
    with threadpool_limits(limits=2, user_api="blas"):
        _, _, _, _, info = env.step(np.array([0.3, 0.1], dtype=np.float32))
    env.close()
    assert seen and all(threads == [1] * len(threads) for threads in seen)
    w = np.zeros(system.num_nodes)
    w[info["nodes"][0]] = info["gains"][0]
    b = brute_force_speed(system, w, env.unwrapped.period)
    assert abs(info["speed"] - b) < 1e-10 * max(1.0, abs(b))


def brute_force_log_rho(X: np.ndarray) -> float:
    """ln rho(e^{X_p} ... e^{X_1}) by scipy.linalg.expm and eigvals."""
    R = np.eye(X.shape[-1])
    for Xk in X:
        R = scipy.linalg.expm(Xk) @ R
    return float(np.log(np.abs(np.linalg.eigvals(R)).max()))


@given(st.integers(0, 2**32 - 1))
def test_property_diagonal_candidates_equal_brute_force(seed):
    """diagonal_log_rho: shared off-diagonals, per-candidate diagonals, Metzler (Perron path) or not (Ritz path)."""
    rng = np.random.default_rng(seed)
    S, C, p, m = int(rng.integers(1, 4)), int(rng.integers(1, 5)), int(rng.integers(1, 4)), int(rng.integers(2, 9))
    metzler = bool(rng.integers(2))
    X0 = rng.uniform(0.0, 1.5, (S, p, m, m)) * (rng.random((S, p, m, m)) < 0.6)
    if not metzler:
        X0 *= rng.choice([-1.0, 1.0], X0.shape)
    diagonals = -rng.uniform(0.0, 1.0, (S, C, p, m)) * rng.choice([0.5, 3.0, 20.0])
    got = batched.diagonal_log_rho(X0, diagonals, metzler)
    assert got.shape == (S, C)
    idx = np.arange(m)
    for s in range(S):
        for c in range(C):
            X = X0[s].copy()
            X[:, idx, idx] = diagonals[s, c]
            declined = np.isnan(got[s, c])
            assert not declined or np.abs(X).sum(axis=1).max(axis=1).sum() < 1e-3 or np.abs(X).max() > 100
            if not declined:
                expected = brute_force_log_rho(X)
                assert abs(got[s, c] - expected) < 1e-11 * max(1.0, abs(expected))


def test_perron_bounds_against_mpmath():
    """Positive, reducible, periodic and non-normal non-negative matrices; a negative entry is not certified."""
    rng = np.random.default_rng(21)
    mpmath.mp.dps = 40
    m = 6
    cases = [rng.random((m, m)) for _ in range(3)]
    reducible = rng.random((m, m))
    reducible[3:, :3] = 0.0  # block triangular: rho of the larger diagonal block
    cases.append(reducible)
    cases.append(np.roll(np.eye(m), 1, axis=1))  # a cyclic permutation: eigenvalues on the unit circle
    non_normal = np.triu(rng.random((m, m)) * 40, 1) + np.diag(rng.uniform(0.1, 0.5, m))
    non_normal[m - 1, 0] = 1e-6  # irreducible, rho far below the norm
    cases.append(non_normal)
    P = np.stack([c / c.max() for c in cases])
    got = batched.perron_log_rho(P)
    for c in range(P.shape[0]):
        expected = float(mpmath.log(max(abs(e) for e in mpmath.eig(mpmath.matrix(P[c].tolist()))[0])))
        assert np.isnan(got[c]) or abs(got[c] - expected) < 1e-12 * max(1.0, abs(expected)), c
    assert not np.isnan(got[:3]).any() and not np.isnan(got[4])
    signed = P[0].copy()
    signed[0, 1] = -0.1
    assert np.isnan(batched.perron_log_rho(signed[None]))[0]


def test_single_node_log_rho_equals_rank_pinnings():
    rng = np.random.default_rng(9)
    systems, periods = [], []
    for c in (1.0, 2.0, -0.4, 1.0):
        base = random_system(rng, N=6, p=3, identity_coupling=True)
        systems.append(
            SwitchedSystem(PAPER_A, c * np.eye(2), base.r, base.laplacians, base.dwell, check_assumption=False)
        )
        periods.append(float(rng.uniform(0.5, 8.0)))
    gains = np.array([[1.0, 5.0], [0.5, 10.0], [1.0, 2.0], [0.0, 3.0]])
    got = batched.single_node_log_rho(systems, periods, gains)
    assert got.shape == (4, 6, 2)
    for s, (system, T) in enumerate(zip(systems, periods, strict=True)):
        expected = rank_pinnings(system, T, gains[s]).log_radius
        done = ~np.isnan(got[s])
        assert done.mean() > 0.5 and np.abs(got[s][done] - expected[done]).max() < 1e-10 * max(1.0, T)
    general = SwitchedSystem(PAPER_A, [[1.0, 0.3], [0.0, 1.0]], 1.0, systems[0].laplacians, check_assumption=False)
    assert batched.single_node_log_rho([general], [1.0], gains[:1]) is None


def test_uninfluenced_candidates_have_rho_one_exactly():
    """Nodes no pinned node reaches: rho(R) = 1 (brute force within rounding), reported as exactly ln rho = 0."""
    rng = np.random.default_rng(31)
    for _ in range(6):
        N = int(rng.integers(3, 9))
        split = int(rng.integers(1, N))  # nodes >= split never listen to nodes < split
        adj = rng.uniform(0.2, 2.0, (3, N, N)) * (rng.random((3, N, N)) < 0.5)
        adj[:, split:, :split] = 0.0
        adj[:, np.arange(N), np.arange(N)] = 0.0
        system = SwitchedSystem.from_adjacency(list(adj), PAPER_A, 1.5 * np.eye(2), r=1.0, check_assumption=False)
        w = np.diag(rng.uniform(0.5, 8.0, N))
        got = batched.small_system_log_rho(system, w, 2.0)
        exact = batched.uninfluenced(system.laplacians[None], w[None] > 0)[0]
        assert exact[:split].all()  # a pin among the first nodes never reaches the rest
        offset = 2.0 * np.linalg.eigvals(PAPER_A).real.max()
        np.testing.assert_array_equal(got[exact], offset)
        for a in range(N):
            expected = brute_force_speed(system, w[a], 2.0) * 2.0
            assert abs(got[a] - expected) < 1e-10 * max(1.0, abs(expected))
    ranked = rank_many([(system, 2.0, [0.0, 5.0])])[0]
    assert (ranked[:, 0] == offset / 2.0).all()  # gain 0: nothing pinned, rho = 1 exactly


def test_strongly_connected_union_unpinned_rows_only_are_exact():
    """Every node hears every node: exactly the candidates with no positive pin are rho = 1 (as the general rule)."""
    rng = np.random.default_rng(32)
    N = 7
    adj = rng.uniform(0.2, 2.0, (3, N, N)) * (rng.random((3, N, N)) < 0.4)
    adj[0] += np.roll(np.eye(N), 1, axis=1)  # a directed cycle: the union graph is strongly connected
    adj[:, np.arange(N), np.arange(N)] = 0.0
    system = SwitchedSystem.from_adjacency(list(adj), PAPER_A, 1.5 * np.eye(2), r=1.0, check_assumption=False)
    assert system.union_reach.all()
    w = np.zeros((N + 2, N))
    w[np.arange(N), np.arange(N)] = rng.uniform(0.5, 8.0, N)  # rows N and N + 1 pin nothing
    got = batched.small_system_log_rho(system, w, 2.0)
    exact = batched.uninfluenced(system.laplacians[None], w[None] > 0)[0]
    assert exact.tolist() == [False] * N + [True, True]
    offset = 2.0 * np.linalg.eigvals(PAPER_A).real.max()
    np.testing.assert_array_equal(got[N:], offset)
    for a in range(N):
        assert abs(got[a] - brute_force_speed(system, w[a], 2.0) * 2.0) < 1e-10


def test_squarings_are_the_least_that_reach_theta():
    """s = max(0, ceil(log2(nu / theta_18))): the least s >= 0 with nu 2^-s <= theta, powers of two included."""
    theta = taylor_theta(18)
    rng = np.random.default_rng(33)
    norms = np.concatenate([np.exp(rng.uniform(-10.0, 12.0, 5000)), theta * 2.0 ** np.arange(-3, 30), [0.0]])
    s = scaling_squarings(norms, theta)
    assert (norms * np.exp2(-s.astype(float)) <= theta).all()
    assert ((s == 0) | (norms * np.exp2(1.0 - s) > theta)).all()
    assert s[5000:5003].tolist() == [0, 0, 0] and s[5003:-1].tolist() == list(range(30)) and s[-1] == 0
    assert [scaling_squarings(float(x), theta) for x in norms] == s.tolist()  # the scalar path agrees


@pytest.mark.parametrize("scale", [1.0, 150.0])
def test_diagonal_products_renormalise_where_the_norm_bound_needs_it(monkeypatch, scale):
    """Small exponents: one renormalisation at the end; large ones (θ Σ 2^s > 300): after every factor. Both exact."""
    rng = np.random.default_rng(7)
    S, C, p, m = 2, 3, 3, 6
    X0 = rng.uniform(0.0, scale / m, (S, p, m, m))
    diagonals = -rng.uniform(0.0, scale, (S, C, p, m))
    seen = []
    product = batched._product

    def spy(F, log_acc, renormalise=None):
        seen.extend(renormalise.tolist())
        return product(F, log_acc, renormalise)

    monkeypatch.setattr(batched, "_product", spy)
    got = batched.diagonal_log_rho(X0, diagonals, True)
    assert seen and set(seen) == {scale > 10}
    idx = np.arange(m)
    for s in range(S):
        for c in range(C):
            X = X0[s].copy()
            X[:, idx, idx] = diagonals[s, c]
            expected = brute_force_log_rho(X)
            assert abs(got[s, c] - expected) < 1e-11 * max(1.0, abs(expected))


def test_diagonal_log_rho_of_a_system_does_not_depend_on_its_batch_mates():
    """Renormalisation is decided per candidate: mixing small and large exponents changes no bit."""
    rng = np.random.default_rng(11)
    p, m = 3, 6
    parts = []
    for scale in (1.0, 150.0, 2.0):
        parts.append((rng.uniform(0.0, scale / m, (1, p, m, m)), -rng.uniform(0.0, scale, (1, 4, p, m))))
    alone = [batched.diagonal_log_rho(X0, d, True) for X0, d in parts]
    together = batched.diagonal_log_rho(
        np.concatenate([X0 for X0, _ in parts]), np.concatenate([d for _, d in parts]), True
    )
    assert np.array_equal(np.concatenate(alone), together)


def test_stacked_single_node_log_rho_is_single_node_log_rho():
    """The array entry point gives single_node_log_rho's values bit for bit, and None unless Λ = cI."""
    spec = {"family": "erdos_renyi", "num_nodes": 7, "num_topologies": 3, "dwell": {"dirichlet": 1.0}}
    scenarios = [generate_scenario(spec, np.random.default_rng([2, i])) for i in range(5)]
    systems = [sc.system for sc in scenarios]
    periods = [0.5 + i for i in range(5)]
    gains = np.tile([0.0, 1.0, 6.0], (5, 1))
    stacked = [np.stack([getattr(s, key) for s in systems]) for key in ("laplacians", "dwell", "r", "A", "coupling")]
    laplacians, dwell, r, A, coupling = stacked
    got = batched.stacked_single_node_log_rho(laplacians, dwell, periods, r, A, coupling, gains)
    np.testing.assert_array_equal(got, batched.single_node_log_rho(systems, periods, gains))
    general = coupling.copy()
    general[0, 0, 1] = 0.5
    assert batched.stacked_single_node_log_rho(laplacians, dwell, periods, r, A, general, gains) is None


def test_diagonal_log_rho_threads_keep_their_own_buffers():
    """Concurrent calls (each thread reuses its own exponential buffers) give the serial values bit for bit."""
    from concurrent.futures import ThreadPoolExecutor

    spec = {"family": "erdos_renyi", "num_nodes": [6, 6], "num_topologies": 2}
    problems = []
    for i in range(6):
        sc = generate_scenario(spec, np.random.default_rng([3, i]))
        X0, diagonals, _, metzler = batched.reduced_stack(sc.system, np.eye(6) * (1.0 + i), 2.0 + i)
        problems.append((np.repeat(X0[None], 1 + i % 3, axis=0), np.repeat(diagonals[None], 1 + i % 3, axis=0)))
    serial = [batched.diagonal_log_rho(X0, d, True) for X0, d in problems]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(3):
            parallel = list(pool.map(lambda args: batched.diagonal_log_rho(*args, True), problems))
            for a, b in zip(serial, parallel, strict=True):
                np.testing.assert_array_equal(a, b)
    X0, diagonals, _, _ = batched.reduced_stack(
        generate_scenario(spec, np.random.default_rng(9)).system, np.eye(6), 2.0
    )
    kept = batched._work_buffers()
    layout = kept["layout"]
    big = np.repeat(diagonals, 200, axis=0)[None]  # one system with 1,200 candidates: its stack is not kept
    batched.diagonal_log_rho(X0[None], big, True)
    assert kept["layout"] == layout and kept["arena"].nbytes <= 10 * batched.MAX_CACHED_STACK_BYTES


def test_one_system_invariants_follow_the_object_and_do_not_keep_it_alive():
    """max Re λ(A) and the reach closure are kept per system object (cached properties): the same values on every
    call, a different object (another A, another graph) gets its own, and a system that goes away takes them."""
    rng = np.random.default_rng(41)
    first = random_system(rng, N=6, identity_coupling=True)
    w = np.eye(6) * 3.0
    once = batched.small_system_log_rho(first, w, 2.0)
    np.testing.assert_array_equal(batched.small_system_log_rho(first, w, 2.0), once)
    adj = first.adjacency.copy()
    adj[:, :, 0] = 0.0  # nobody listens to node 0 any more: pinning it alone leaves rho = 1 exactly
    second = SwitchedSystem.from_adjacency(list(adj), 2.0 * first.A, first.coupling, r=first.r, check_assumption=False)
    got = batched.small_system_log_rho(second, w, 2.0)
    assert got[0] == 2.0 * float(np.linalg.eigvals(second.A).real.max())  # ln rho(R) = 0 exactly, plus T max Re a
    for a in range(6):
        assert got[a] == pytest.approx(2.0 * brute_force_speed(second, w[a], 2.0), rel=1e-10, abs=1e-12)
    assert second.spectral_abscissa == float(np.linalg.eigvals(second.A).real.max())
    assert not second.union_reach.flags.writeable and (second.union_reach[:, 0] > 0).tolist() == [True] + [False] * 5
    alive = weakref.ref(second)
    del second
    gc.collect()
    assert alive() is None
