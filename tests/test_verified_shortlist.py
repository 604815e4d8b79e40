"""GraphPolicyAgent(verify_top=K): the network's K best candidates checked by the exact b."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pin_env.core.ranking import rank_pinnings, tie_tolerance
from pin_env.core.speed import sync_speed
from pin_env.core.system import Pinning
from pin_env.errors import ValidationError
from pin_env.policies.agent import GraphPolicyAgent
from pin_env.policies.network import NetConfig, SwitchingGraphNet
from tests.conftest import random_system

th = pytest.importorskip("torch")

pytestmark = pytest.mark.usefixtures("one_torch_thread")

GAINS = [1.0, 5.0, 10.0]


def _net(seed: int = 0) -> SwitchingGraphNet:
    th.manual_seed(seed)
    return SwitchingGraphNet(NetConfig(hidden=8, candidate_hidden=4)).eval()


def _cases(rng, count=6):
    for _ in range(count):
        N = int(rng.integers(3, 8))
        yield random_system(rng, N=N, p=int(rng.integers(1, 4))), float(rng.uniform(0.5, 4.0))


def test_checking_every_candidate_is_the_oracles_choice(rng):
    net = _net()
    unique = 0
    for system, T in _cases(rng, 10):
        ranking = rank_pinnings(system, T, GAINS, n_jobs=1)
        b = ranking.speeds
        tied = {
            Pinning.single(i, GAINS[g]) for i, g in zip(*np.nonzero(b <= ranking.best_speed + tie_tolerance(b.min())))
        }
        for K in (system.num_nodes * len(GAINS), 10_000):
            pick = GraphPolicyAgent(net, rotations=2, verify_top=K).select(system, T, GAINS)
            assert pick in tied  # the oracle's speed exactly; ties go to the network's order
            if len(tied) == 1:
                assert pick == ranking.best
        unique += len(tied) == 1
    assert unique >= 5


def test_one_candidate_is_the_plain_network(rng):
    for seed, (system, T) in enumerate(_cases(rng)):
        net = _net(seed)
        plain = GraphPolicyAgent(net, rotations=2).select(system, T, GAINS)
        assert GraphPolicyAgent(net, rotations=2, verify_top=1).select(system, T, GAINS) == plain


def test_the_pick_is_the_smallest_exact_b_of_the_networks_top_k(rng):
    net = _net(3)
    for system, T in _cases(rng):
        agent = GraphPolicyAgent(net, verify_top=4)
        s = agent.candidate_scores(system, T, GAINS)
        top = sorted(((i, g) for i in range(system.num_nodes) for g in range(3)), key=lambda c: -s[c])[:4]
        b = np.array([sync_speed(system, Pinning.single(i, GAINS[g]), T) for i, g in top])
        pick = agent.select(system, T, GAINS)
        at = top.index((pick.nodes[0], GAINS.index(pick.gains[0])))
        assert b[at] <= b.min() + 1e-9 * abs(b.min())  # the smallest exact b of the shortlist
        assert np.all(b[:at] > b[at] + 1e-13 * abs(b[at]))  # ties: the network's order
        # a longer shortlist never picks a slower pinning
        speeds = [
            sync_speed(system, GraphPolicyAgent(net, verify_top=K).select(system, T, GAINS), T) for K in (1, 2, 4, 8)
        ]
        assert all(later <= earlier + 1e-9 * abs(earlier) for earlier, later in zip(speeds, speeds[1:]))


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
def test_bad_shortlist_sizes_name_the_field(bad):
    with pytest.raises(ValidationError, match="verify_top") as err:
        GraphPolicyAgent(_net(), verify_top=bad)
    assert err.value.field == "verify_top"


def test_k_pin_picks_refuse_the_shortlist(rng):
    system = random_system(rng, N=5, p=2)
    agent = GraphPolicyAgent(_net(), verify_top=3)
    with pytest.raises(ValidationError, match="single pins only"):
        agent.select_set(system, 2.0, 5.0, 2)
    with pytest.raises(ValidationError, match="single pins only"):
        agent.select_controllers(system, 2.0, GAINS, 2)
    assert len(GraphPolicyAgent(agent.net).select_set(system, 2.0, 5.0, 2).nodes) == 2


def test_load_and_the_compare_flag(tmp_path, capsys):
    from training import compare

    agent = GraphPolicyAgent.load("gnn-n10", verify_top=3)
    assert agent.verify_top == 3 and GraphPolicyAgent.load("gnn-n10").verify_top == 0
    spec = json.dumps({"family": "erdos_renyi", "num_nodes": 6, "num_topologies": 2, "gains": GAINS})
    base = ["--model", "gnn-n10", "--spec", spec, "--count", "3", "--seed", "9", "--heuristics", "average_system"]
    out = tmp_path / "out.json"
    assert compare.main(base + ["--json", str(out)]) == 0
    plain = json.loads(out.read_text())
    assert set(plain) == {"spec", "k", "results"}
    # every candidate checked: the policy row is the oracle's
    assert compare.main(base + ["--verify-top", "18", "--json", str(out)]) == 0
    checked = json.loads(out.read_text())
    assert set(checked) == {"spec", "k", "results", "verify_top"} and checked["verify_top"] == 18
    assert set(checked["results"]) == set(plain["results"])
    assert checked["results"]["policy"]["top1"] == 1.0
    assert checked["results"]["policy"]["normalized_regret"] == 0.0
    capsys.readouterr()
    assert compare.main(base + ["--verify-top", "-2"]) == 2
    assert "--verify-top" in capsys.readouterr().err
    assert compare.main(base + ["--verify-top", "2", "--k", "2"]) == 2
    assert "single pins only" in capsys.readouterr().err
    assert (
        compare.main(["--model", "training/models/ppo-scorer-n10/model.zip", "--verify-top", "2", "--count", "2"]) == 2
    )
    assert "switching-graph" in capsys.readouterr().err
