"""Rankings, best sets and optimal gains."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import brute_force_speed, random_system

from pin_env.core import log_rho as log_rho_module
from pin_env.core import plan as plan_module
from pin_env.core.log_rho import log_spectral_radii
from pin_env.core.ranking import best_pinning_set, optimal_gain, rank_pinnings
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning, SwitchedSystem
from pin_env.errors import PinEnvError, ValidationError


def test_ranking_matches_brute_force_for_every_candidate():
    rng = np.random.default_rng(21)
    system = random_system(rng, N=5, n=2, p=3)
    gains = [0.5, 2.0, 8.0]
    ranking = rank_pinnings(system, 1.7, gains)
    assert ranking.speeds.shape == (5, 3)
    for node in range(5):
        for g, gain in enumerate(gains):
            w = np.zeros(5)
            w[node] = gain
            assert ranking.speeds[node, g] == pytest.approx(brute_force_speed(system, w, 1.7), rel=1e-9)
    a, g = ranking.best_index
    assert ranking.speeds[a, g] == ranking.speeds.min()
    assert ranking.best == Pinning.single(a, gains[g])
    np.testing.assert_array_equal(ranking.synchronizes, ranking.speeds < 0)


def test_ties_go_to_the_lowest_index():
    """Complete graph: every node is equivalent, so node 0 (and the lowest tied gain) wins."""
    N = 5
    complete = np.ones((N, N)) - np.eye(N)
    system = SwitchedSystem.from_adjacency([complete, complete], np.zeros((2, 2)), np.eye(2))
    ranking = rank_pinnings(system, 1.0, [3.0, 3.0])
    assert ranking.best_index == (0, 0)
    assert np.ptp(ranking.speeds) < 1e-12


def test_subset_of_nodes_and_json_shape():
    rng = np.random.default_rng(2)
    system = random_system(rng, N=6)
    ranking = rank_pinnings(system, 2.0, 4.0, nodes=[4, 1])
    assert ranking.nodes.tolist() == [4, 1]
    out = ranking.to_dict()
    assert set(out) == {"period", "candidates", "best"}
    assert [c["nodes"] for c in out["candidates"]] == [[4], [1]]
    assert set(out["candidates"][0]) == {"nodes", "gains", "speed", "spectral_radius", "synchronizes"}
    with pytest.raises(ValidationError, match="nodes"):
        rank_pinnings(system, 2.0, 4.0, nodes=[6])
    with pytest.raises(ValidationError, match="gains"):
        rank_pinnings(system, 2.0, [])


def test_best_pinning_set_is_exact_by_enumeration_and_greedy_beyond():
    rng = np.random.default_rng(8)
    system = random_system(rng, N=6)
    res = best_pinning_set(system, 2.0, k=2, gain=3.0)
    assert res.exact and res.evaluated == 15
    brute = {s: sync_speed(system, Pinning(s, (3.0, 3.0)), 2.0) for s in itertools.combinations(range(6), 2)}
    best = min(brute, key=brute.get)
    assert res.pinning.nodes == best
    assert res.speed == pytest.approx(brute[best], rel=1e-12)
    greedy = best_pinning_set(system, 2.0, k=2, gain=3.0, max_exact=10)
    assert not greedy.exact and greedy.evaluated == 6 + 5
    assert greedy.speed >= res.speed - 1e-12
    with pytest.raises(ValidationError, match="k"):
        best_pinning_set(system, 2.0, k=0)


def test_optimal_gain_beats_its_grid():
    rng = np.random.default_rng(13)
    system = random_system(rng, N=4)
    w, b = optimal_gain(system, 2, 3.0, 0.01, 20.0, grid=9)
    grid = np.geomspace(0.01, 20.0, 9)
    grid_b = [sync_speed(system, Pinning.single(2, g), 3.0) for g in grid]
    assert b <= min(grid_b) + 1e-15
    assert b == pytest.approx(sync_speed(system, Pinning.single(2, w), 3.0), rel=1e-12)
    assert 0.01 <= w <= 20.0
    with pytest.raises(ValidationError, match="w_max"):
        optimal_gain(system, 2, 3.0, 5.0, 1.0)


def _plan_path(system, period, gains, nodes=None, **kwargs):
    """ln ρ(R) of the same candidates through log_spectral_radii's plan (rank_pinnings before its lean path)."""
    cand = np.arange(system.num_nodes) if nodes is None else np.asarray(nodes)
    w = np.zeros((cand.size * len(gains), system.num_nodes))
    w[np.arange(w.shape[0]), np.repeat(cand, len(gains))] = np.tile(gains, cand.size)
    return log_spectral_radii(system, w, period, **kwargs).reshape(cand.size, len(gains))


@pytest.mark.parametrize(("N", "c", "period"), [(4, 1.0, 2.0), (16, 1.0, 6.0), (9, -0.7, 1.5), (32, 2.0, 3.0)])
def test_small_scalar_coupling_rankings_are_the_plans_values(N, c, period):
    """The lean path of one small Λ = cI system (no plan built) gives the plan's values bit for bit."""
    rng = np.random.default_rng(N)
    system = random_system(rng, N=N, identity_coupling=True, density=0.3)
    system = SwitchedSystem(system.A, c * np.eye(2), system.r, system.laplacians, dwell=system.dwell)
    gains = [0.0, 1.0, 7.5]
    for n_jobs in (None, 1):
        ranking = rank_pinnings(system, period, gains, n_jobs=n_jobs)
        np.testing.assert_array_equal(ranking.log_radius, _plan_path(system, period, gains, n_jobs=n_jobs))
    nodes = [N - 1, 0]
    np.testing.assert_array_equal(
        rank_pinnings(system, period, [3.0], nodes=nodes).log_radius, _plan_path(system, period, [3.0], nodes)
    )
    for w in (0.5, 4.0):
        assert rank_pinnings(system, period, [w]).speeds[1, 0] == pytest.approx(
            brute_force_speed(system, np.eye(N)[1] * w, period), rel=1e-10, abs=1e-12
        )


def test_small_scalar_coupling_path_builds_no_plan_and_hands_declines_on(monkeypatch):
    rng = np.random.default_rng(3)
    system = random_system(rng, N=6, identity_coupling=True)
    calls = []
    real_plan_for = plan_module.plan_for

    def counting_plan_for(*args, **kwargs):
        calls.append(args[1].shape[0])
        return real_plan_for(*args, **kwargs)

    monkeypatch.setattr(plan_module, "plan_for", counting_plan_for)
    monkeypatch.setattr(log_rho_module, "plan_for", counting_plan_for)
    rank_pinnings(system, 2.0, [1.0, 5.0], n_jobs=1)
    assert calls == []
    # T ||D|| tiny: the batched kernel declines every candidate; the plan's dense kernel (small-T path) takes them
    declined = rank_pinnings(system, 1e-6, [1.0, 5.0], n_jobs=1)
    assert calls == [12]
    np.testing.assert_array_equal(declined.log_radius, _plan_path(system, 1e-6, [1.0, 5.0], n_jobs=1))
    calls.clear()
    monkeypatch.setattr(plan_module, "USE_BATCHED", False)  # switched off: the plan's path
    rank_pinnings(system, 2.0, [1.0], n_jobs=1)
    assert calls == [6]


def test_small_scalar_coupling_path_keeps_every_check():
    rng = np.random.default_rng(4)
    system = random_system(rng, N=5, identity_coupling=True)
    for kwargs, field in (({"method": "fast"}, "method"), ({"dense_max": -1}, "dense_max"), ({"n_jobs": 0}, "n_jobs")):
        with pytest.raises(ValidationError, match=field) as lean:
            rank_pinnings(system, 2.0, [1.0], **kwargs)
        with pytest.raises(ValidationError, match=field) as planned:
            _plan_path(system, 2.0, [1.0], **kwargs)
        assert str(lean.value) == str(planned.value)
    with pytest.raises(PinEnvError) as lean:
        rank_pinnings(system, 2.0, [1e306])
    with pytest.raises(PinEnvError) as planned:
        _plan_path(system, 2.0, [1e306])
    assert str(lean.value) == str(planned.value)
    assert rank_pinnings(system, 2.0, [1.0], method="sparse").log_radius.shape == (5, 1)  # the sparse path
