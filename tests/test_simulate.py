"""Error trajectories: exact stepping against independent computations, and the decay rate equals b."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from pin_env.core.simulate import (
    PAPER_INITIAL_STATES,
    decay_rate,
    initial_error,
    simulate_errors,
)
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.scenarios import load_scenario


def walk(system: SwitchedSystem, w: np.ndarray, period: float, t: float, e0: np.ndarray) -> np.ndarray:
    """e(t) by walking every switch from 0 to t, one expm per piece."""
    N = system.num_nodes
    D = [np.kron(np.eye(N), system.A) - np.kron(system.r * L + np.diag(w), system.coupling) for L in system.laplacians]
    e, k, m = e0.reshape(-1).copy(), 0, 0
    while True:
        start = m * period + period * float(np.sum(system.dwell[:k]))
        end = m * period + period * float(np.sum(system.dwell[: k + 1]))
        if t <= end:
            return (scipy.linalg.expm((t - start) * D[k]) @ e).reshape(N, -1)
        e = scipy.linalg.expm((end - start) * D[k]) @ e
        k += 1
        if k == system.num_topologies:
            k, m = 0, m + 1


def test_exact_stepping_matches_a_walk_through_every_switch():
    sc = load_scenario("paper-threshold-example")
    system = SwitchedSystem(sc.system.A, sc.system.coupling, 1.0, sc.system.laplacians, dwell=[0.1, 0.4, 0.3, 0.2])
    times = np.array([0.0, 0.05, 0.1, 0.7, 1.3, 1.3, 2.0, 5.55, 7.0])
    traj = simulate_errors(system, Pinning.single(3, 5.0), 1.3, times)
    e0 = initial_error(system)
    for s, t in enumerate(times):
        np.testing.assert_allclose(
            traj.errors[s], walk(system, np.array([0, 0, 0, 5.0]), 1.3, t, e0), rtol=1e-10, atol=1e-12
        )


def test_ode_option_agrees_with_exact_stepping():
    system = load_scenario("paper-system-1").system
    times = np.linspace(0.0, 15.0, 31)
    a = simulate_errors(system, Pinning.single(1, 5.0), 6.0, times)
    b = simulate_errors(system, Pinning.single(1, 5.0), 6.0, times, method="ode")
    np.testing.assert_allclose(b.errors, a.errors, rtol=1e-7, atol=1e-8)


def test_identical_topologies_have_a_closed_form():
    sc = load_scenario("paper-system-1")
    L = sc.system.laplacians[0]
    system = SwitchedSystem(sc.system.A, np.eye(2), 1.0, [L, L], check_assumption=False)
    W = np.diag([0.0, 0.0, 5.0, 0.0])
    D = np.kron(np.eye(4), system.A) - np.kron(L + W, np.eye(2))
    times = np.array([0.0, 0.4, 3.3, 10.0])
    traj = simulate_errors(system, Pinning.single(2, 5.0), 2.0, times)
    e0 = initial_error(system).reshape(-1)
    for s, t in enumerate(times):
        np.testing.assert_allclose(traj.errors[s].reshape(-1), scipy.linalg.expm(t * D) @ e0, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name, period, periods", [("paper-system-1", 6.0, 100), ("paper-threshold-example", 1.0, 300)])
def test_fitted_decay_rate_equals_b(name, period, periods):
    system = load_scenario(name).system
    times = np.arange(periods + 1) * period
    for node in range(system.num_nodes):
        pin = Pinning.single(node, 5.0)
        traj = simulate_errors(system, pin, period, times)
        assert traj.decay_rate() == pytest.approx(sync_speed(system, pin, period), abs=1e-3)


def test_paper_initial_states_and_norms():
    system = load_scenario("paper-system-1").system
    e0 = initial_error(system)
    np.testing.assert_array_equal(e0, np.array(PAPER_INITIAL_STATES) - 1.0)
    traj = simulate_errors(system, Pinning.single(0, 5.0), 6.0, [0.0, 1.0])
    np.testing.assert_allclose(traj.node_norms[0], np.linalg.norm(e0, axis=1))
    assert traj.total_norm[0] == pytest.approx(np.sqrt(76.0))
    custom = simulate_errors(
        system, Pinning.single(0, 5.0), 6.0, [0.0], initial_states=np.zeros((4, 2)), reference_state=[1.0, -1.0]
    )
    np.testing.assert_array_equal(custom.errors[0], np.tile([-1.0, 1.0], (4, 1)))
    lines = traj.to_csv().splitlines()
    assert lines[0].startswith("t,norm_node0,") and len(lines) == 3


def test_bad_input_is_named():
    system = load_scenario("paper-system-1").system
    pin = Pinning.single(0, 5.0)
    with pytest.raises(ValidationError, match="times"):
        simulate_errors(system, pin, 6.0, [2.0, 1.0])
    with pytest.raises(ValidationError, match="times"):
        simulate_errors(system, pin, 6.0, [-1.0])
    with pytest.raises(ValidationError, match="initial_states"):
        simulate_errors(system, pin, 6.0, [1.0], initial_states=np.zeros((3, 2)))
    with pytest.raises(ValidationError, match="reference_state"):
        simulate_errors(system, pin, 6.0, [1.0], reference_state=[1.0])
    with pytest.raises(ValidationError, match="method"):
        simulate_errors(system, pin, 6.0, [1.0], method="rk4")
    other = SwitchedSystem.from_adjacency([[[0, 1, 0], [0, 0, 1], [1, 0, 0]]], A=[[0.0]], coupling=[[1.0]])
    with pytest.raises(ValidationError, match="initial_states"):
        simulate_errors(other, pin, 1.0, [1.0])  # the paper's defaults fit only N = 4, n = 2
    with pytest.raises(ValidationError, match="norms"):
        decay_rate([0.0, 1.0], [1.0, 0.0])
