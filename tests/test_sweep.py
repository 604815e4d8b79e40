"""Speed sweeps b_i(T): agreement with the core, flat on identical topologies, Proposition 1's shift."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_force_speed, random_system

from pin_env.core.ranking import rank_pinnings
from pin_env.core.speed import sync_speeds
from pin_env.core.sweep import SpeedSweep, period_grid, speed_sweep
from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario


@pytest.mark.parametrize("identity_coupling", [False, True])
def test_sweep_matches_brute_force_and_the_batched_core(identity_coupling):
    rng = np.random.default_rng(3)
    system = random_system(rng, N=4, n=2, p=3, identity_coupling=identity_coupling)
    periods = np.array([0.05, 0.7, 3.0, 11.0])
    gains = [0.5, 4.0]
    sweep = speed_sweep(system, periods, gains)
    assert sweep.speeds.shape == (4, 4, 2)
    for t, T in enumerate(periods):
        for a in range(4):
            for g, gain in enumerate(gains):
                w = np.zeros(4)
                w[a] = gain
                assert sweep.speeds[t, a, g] == pytest.approx(brute_force_speed(system, w, T), abs=1e-9)
        W = np.zeros((8, 4))
        W[np.arange(8), np.repeat(np.arange(4), 2)] = np.tile(gains, 4)
        np.testing.assert_allclose(sweep.speeds[t].ravel(), sync_speeds(system, W, T), rtol=0, atol=1e-12)
        assert sweep.best()[t] == rank_pinnings(system, T, gains).best


@pytest.mark.parametrize("coupling", [np.eye(2), np.array([[1.6, -1.0], [-0.6, 0.8]])])
def test_identical_topologies_give_a_flat_sweep(coupling):
    """With L_k = L for all k, R = exp(T D) and b = max Re eig(D) for every T."""
    sc = load_scenario("paper-threshold-example")
    L = sc.system.laplacians[1]
    system = SwitchedSystem(sc.system.A, coupling, 1.0, [L, L, L], dwell=[0.2, 0.5, 0.3], check_assumption=False)
    periods = period_grid(1e-3, 50.0, 60, log=True)
    sweep = speed_sweep(system, periods, [5.0])
    for a in range(4):
        W = np.zeros((4, 4))
        W[a, a] = 5.0
        closed = np.linalg.eigvals(np.kron(np.eye(4), system.A) - np.kron(L + W, coupling)).real.max()
        np.testing.assert_allclose(sweep.speeds[:, a, 0], closed, rtol=0, atol=1e-9)


def test_system2_is_system1_shifted_at_every_period():
    periods = period_grid(0.1, 10.0, 50, log=True)
    b1 = speed_sweep(load_scenario("paper-system-1").system, periods).speeds
    b2 = speed_sweep(load_scenario("paper-system-2").system, periods).speeds
    np.testing.assert_allclose(b2 - b1, 0.184, rtol=0, atol=1e-10)


def test_paper_system_1_at_T6():
    sweep = speed_sweep(load_scenario("paper-system-1").system, [6.0])
    b = sweep.speeds[0, :, 0]
    assert b[1] < b[3] < b[2] < 0 < b[0]


def test_csv_and_dict_forms():
    sweep = speed_sweep(load_scenario("paper-system-1").system, [1.0, 2.0, 6.0], [1.0, 5.0], nodes=[1, 3])
    lines = sweep.to_csv().splitlines()
    assert lines[0] == "period,b_node1_gain1,b_node1_gain5,b_node3_gain1,b_node3_gain5"
    assert len(lines) == 4
    row = [float(x) for x in lines[3].split(",")]
    assert row[0] == 6.0 and row[2] == sweep.speeds[2, 0, 1]
    data = sweep.to_dict()
    assert data["candidates"][1] == {"nodes": [1], "gains": [5.0]}
    assert np.array(data["speeds"]).shape == (3, 4)
    assert isinstance(sweep, SpeedSweep)


def test_period_grid_and_validation():
    assert period_grid(1.0, 3.0, 3).tolist() == [1.0, 2.0, 3.0]
    assert period_grid(2.0, 2.0, 1).tolist() == [2.0]
    np.testing.assert_allclose(period_grid(0.01, 100.0, 5, log=True), [0.01, 0.1, 1.0, 10.0, 100.0])
    system = load_scenario("paper-system-1").system
    for bad in ([], [1.0, -2.0], [np.nan], [[1.0]]):
        with pytest.raises(ValidationError, match="periods"):
            speed_sweep(system, bad)
    with pytest.raises(ValidationError, match="count"):
        period_grid(1.0, 2.0, 0)
    with pytest.raises(ValidationError, match="stop"):
        period_grid(2.0, 1.0, 5)
