"""Small periods: b keeps full relative accuracy as T -> 0 (issue 18, item 1), checked against mpmath."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from test_extremes import reference_speed

from pin_env.checks import MIN_PERIOD
from pin_env.cli import main as cli_main
from pin_env.core.average import average_speeds_of
from pin_env.core.near_identity import NEAR_IDENTITY_NORM, log_rho_near_identity
from pin_env.core.ranking import argmin_lowest_index, rank_pinnings
from pin_env.core.speed import segment_matrices, sync_speeds
from pin_env.core.sweep import speed_sweep
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario

PAPER = ["paper-system-1", "paper-system-2", "paper-threshold-example"]
PERIODS = [1e-15, 1e-12, 1e-9, 1e-6, 1e-3, 1e-1, 1.0, 1e2, 1e4]


def relative_error(b, ref):
    return abs(b - ref) / abs(ref)


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenarios_against_mpmath_from_1e_15_to_1e4(name):
    system = load_scenario(name).system
    N = system.num_nodes
    w = np.eye(N) * 5.0
    for T in PERIODS if name == "paper-system-1" else PERIODS[::2]:
        b = sync_speeds(system, w, T)
        for node in range(N):
            ref = reference_speed(system, w[node], T, dps=100 if T < 1e-9 else 60)
            assert relative_error(b[node], ref) <= 1e-8, (name, T, node, b[node], ref)


def test_random_systems_against_mpmath_at_small_periods():
    """Scalar, commuting and general Λ, n = 1 and 2: the near-identity path and its neighbours."""
    rng = np.random.default_rng(18)
    for case in range(6):
        N, n = 3, 1 + case % 2
        adj = [rng.uniform(0, 1, (N, N)) * (rng.random((N, N)) < 0.7) * (1 - np.eye(N)) for _ in range(2)]
        lam = np.eye(n) if case < 2 else rng.normal(size=(n, n)) + 2 * np.eye(n)
        system = SwitchedSystem.from_adjacency(
            adj, rng.normal(size=(n, n)), lam, r=float(10 ** rng.uniform(-1, 1)), check_assumption=False
        )
        w = np.array([float(10 ** rng.uniform(-1, 1)), 0.0, 0.0])
        for T in (1e-15, 1e-8, 1e-3):
            ref = reference_speed(system, w, T, dps=100)
            assert relative_error(sync_speeds(system, w, T)[0], ref) <= 1e-8, (case, T)


def test_tends_to_the_average_system():
    system = load_scenario("paper-system-1").system
    w = np.eye(4) * 5.0
    np.testing.assert_allclose(sync_speeds(system, w, 1e-200), average_speeds_of(system, w), rtol=1e-12)


def test_continuous_across_the_switch_to_the_scaled_product():
    """Just below and above the near-identity bound the two methods agree to about 1e-13."""
    system = load_scenario("paper-system-1").system
    D = segment_matrices(system, Pinning.single(2, 5.0))
    total = sum(f * np.abs(Dk).sum(axis=0).max() for f, Dk in zip(system.dwell, D, strict=True))
    T_switch = NEAR_IDENTITY_NORM / total
    w = np.eye(4)[2] * 5.0
    below = sync_speeds(system, w, T_switch * (1 - 1e-9))[0]
    above = sync_speeds(system, w, T_switch * (1 + 1e-9))[0]
    assert relative_error(below, above) <= 1e-11


def test_near_identity_kernel_matches_expm_product():
    """The public kernel against the plain product at a moderate period (both exact there)."""
    import scipy.linalg

    rng = np.random.default_rng(3)
    G = rng.normal(size=(2, 3, 4, 4))
    taus = np.array([0.02, 0.05, 0.03])
    got = log_rho_near_identity(G, taus)
    for c in range(2):
        R = np.eye(4)
        for k in range(3):
            R = scipy.linalg.expm(taus[k] * G[c, k]) @ R
        assert got[c] == pytest.approx(np.log(np.abs(np.linalg.eigvals(R)).max()), rel=1e-12)


def test_best_node_and_ties_at_tiny_periods():
    """T = 1e-18: node 2 is best (b < 0) — the tie rule is relative, not absolute in ln ρ."""
    system = load_scenario("paper-system-1").system
    ranking = rank_pinnings(system, 1e-18, [5.0])
    assert ranking.best.nodes == (2,)
    assert ranking.synchronizes.all()
    assert argmin_lowest_index(np.array([3e-13, 1e-13, 2e-13])) == 1
    assert argmin_lowest_index(np.array([1.0, 1.0 - 1e-13])) == 0  # a relative tie still ties


def test_cli_rank_at_1e_18(capsys):
    assert cli_main(["rank", "paper-system-1", "--period", "1e-18", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["best"]["nodes"] == [2]
    assert all(c["speed"] < 0 for c in data["candidates"])


def test_threshold_reports_no_spurious_switches(capsys):
    """The switch periods found from t_min = 1e-15 are those found from 1e-6 (none below it)."""
    assert cli_main(["threshold", "paper-system-1", "--t-min", "1e-15", "--json"]) == 0
    tiny = json.loads(capsys.readouterr().out)
    assert cli_main(["threshold", "paper-system-1", "--t-min", "1e-6", "--json"]) == 0
    usual = json.loads(capsys.readouterr().out)
    assert len(tiny["switch_periods"]) == len(usual["switch_periods"]) <= 3
    assert tiny["best_at_t_min"]["nodes"] == tiny["average_best"]["nodes"]


def test_sweep_at_tiny_periods_is_flat():
    system = load_scenario("paper-system-1").system
    sweep = speed_sweep(system, np.geomspace(1e-15, 1e-9, 7), [5.0])
    speeds = sweep.speeds[:, :, 0]
    np.testing.assert_allclose(speeds, np.broadcast_to(speeds[0], speeds.shape), rtol=1e-8)
    assert {p.nodes for p in sweep.best()} == {(2,)}


@pytest.mark.parametrize("env_id", ["pin_env/Pinning-v0", "pin_env/PinningBudget-v0"])
def test_regret_reward_never_positive_at_tiny_periods(env_id):
    env = gym.make(env_id, scenario="paper-system-1", period=1e-12, reward="regret").unwrapped
    for seed in range(12):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        assert total <= 0.0


def test_periods_below_the_limit_are_refused(capsys):
    system = load_scenario("paper-system-1").system
    with pytest.raises(ValidationError, match="period"):
        sync_speeds(system, np.eye(4), MIN_PERIOD / 10)
    assert cli_main(["rank", "paper-system-1", "--period", "1e-320"]) == 2
    assert "period" in capsys.readouterr().err
