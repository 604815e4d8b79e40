"""The oracle-vs-agent evaluation (pin_env.evaluation, pin-env evaluate, python -m training.evaluate)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import brute_force_speed

import pin_env.agents as agents
from pin_env.agents.base import Agent, NodeScoreAgent
from pin_env.cli import main as cli_main
from pin_env.core.system import Pinning
from pin_env.evaluation import harness, loaders, suites
from pin_env.scenarios import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SMALL_SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 5,
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"log_uniform": [0.5, 8.0]},
    "gains": [1.0, 4.0],
}
#: The agents of the reproducibility checks: the report's (the continuous-gain oracle is not among them).
FAST = list(suites.DEFAULT_AGENTS)


class NodeZero(NodeScoreAgent):
    """Always node 0 (the largest gain of the grid)."""

    def scores(self, system, period):
        s = np.zeros(system.num_nodes)
        s[0] = 1.0
        return s


def test_the_oracle_agrees_with_itself_and_has_no_regret():
    suite = suites.generated_suite("small", SMALL_SPEC, count=6, seed=3)
    result = harness.evaluate_agents({"oracle": agents.OracleAgent()}, suite)
    (row,) = result.summary()
    assert row["top1"] == 1.0 and row["scenarios"] == 6
    assert row["mean_regret"] == 0.0 and row["median_regret"] == 0.0 and row["mean_normalized_regret"] == 0.0
    assert row["mean_rank"] == 1.0
    assert all(r["speed"] == r["best_speed"] for r in result.records)


def test_on_the_paper_example_at_T6_the_oracle_picks_node_1():
    sc = load_scenario("paper-system-1")
    result = harness.evaluate_agents({"oracle": agents.OracleAgent()}, [Scenario(sc.system, 6.0, (5.0,))])
    (rec,) = result.records
    assert rec["nodes"] == "1" and rec["oracle_node"] == 1 and rec["gains"] == "5"
    # the period sweep of the report holds T = 6 exactly when asked for one period
    sweep = suites.period_sweep_suite("T6", "paper-system-1", (6.0, 6.0), count=1)
    assert harness.evaluate_agents({"oracle": agents.OracleAgent()}, sweep).records[0]["nodes"] == "1"


def test_a_node_zero_agent_gets_the_regret_computed_independently():
    suite = suites.generated_suite("small", SMALL_SPEC, count=5, seed=11)
    result = harness.evaluate_agents({"zero": NodeZero()}, suite)
    for sc, rec in zip(suite.scenarios, result.records):
        N, T = sc.system.num_nodes, sc.period
        # independent: expm of every segment, product, eigenvalues (tests/conftest.py), every candidate
        table = {
            (i, w): brute_force_speed(sc.system, Pinning.single(i, w).gain_vector(N), T)
            for i in range(N)
            for w in sc.gains
        }
        b_star = min(table.values())
        b = table[(0, max(sc.gains))]
        assert rec["nodes"] == "0"
        assert rec["speed"] == pytest.approx(b, abs=1e-9)
        assert rec["best_speed"] == pytest.approx(b_star, abs=1e-9)
        assert rec["regret"] == pytest.approx(b - b_star, abs=1e-9)
        assert rec["normalized_regret"] == pytest.approx((b - b_star) / abs(b_star), rel=1e-6, abs=1e-9)
        assert rec["rank"] == 1 + sum(v < b - 1e-7 for v in table.values())
        assert rec["agrees"] == (b - b_star < 1e-7)
        assert rec["synchronizes"] == (b < 0)
    assert result.summary()[0]["mean_regret"] > 0  # node 0 is not always best here


def test_the_evaluation_is_reproducible_from_its_seeds():
    first = harness.evaluate_agents(loaders.build_agents(FAST), suites.make_suite("directed-erdos-renyi-10", count=4))
    again = harness.evaluate_agents(loaders.build_agents(FAST), suites.make_suite("directed-erdos-renyi-10", count=4))
    forked = harness.evaluate_agents(
        loaders.build_agents(FAST), suites.make_suite("directed-erdos-renyi-10", count=4), workers=2
    )
    assert first.table(timing=False) == again.table(timing=False) == forked.table(timing=False)
    strip = lambda res: [{k: v for k, v in r.items() if k != "time_ms"} for r in res.records]
    assert strip(first) == strip(again) == strip(forked)
    other = harness.evaluate_agents(
        loaders.build_agents(FAST), suites.make_suite("directed-erdos-renyi-10", count=4, seed=1)
    )
    assert strip(other) != strip(first)


def test_suites_are_drawn_from_their_seed_and_described():
    a, b = suites.make_suite("erdos-renyi-10", count=3), suites.make_suite("erdos-renyi-10", count=3)
    assert a.scenarios == b.scenarios and a.seeds == b.seeds
    assert a.description["seed"] == suites.SUITES["erdos-renyi-10"]["seed"]
    assert a.description["spec"]["directed"] is False and "default_rng([603, i])" in a.description["draw"]
    sweep = suites.make_suite("paper-system-1", count=5)
    assert [s.period for s in sweep.scenarios] == pytest.approx(np.geomspace(0.1, 10.0, 5).tolist())
    assert sweep.base is not None and sweep.base.gains == (5.0,)
    assert all(len(suites.make_suite(n)) >= 200 for n in ("paper-system-1", "directed-erdos-renyi-10"))


def test_a_policy_that_does_not_fit_is_skipped_and_reported():
    class Picky(Agent):
        def incompatibility(self, system, period, gains):
            return "too many nodes" if system.num_nodes > 4 else None

        def select(self, system, period, gains):
            return Pinning.single(0, gains[0])

    suite = suites.generated_suite("small", SMALL_SPEC, count=2, seed=0)
    result = harness.evaluate_agents({"oracle": agents.OracleAgent(), "picky": Picky()}, suite)
    assert result.agents == ["oracle"] and "too many nodes" in result.skipped["picky"]
    assert "skipped" in result.table()
    with pytest.raises(ValueError, match="picky"):
        harness.evaluate_agents({"picky": Picky()}, suite, skip_incompatible=False)


def test_the_report_files(tmp_path):
    results = [
        harness.evaluate_agents(loaders.build_agents(["oracle", "average_system", "out_degree", "random"]), suite)
        for suite in (
            suites.make_suite("paper-threshold-example", count=6),
            suites.generated_suite("small", SMALL_SPEC, count=6, seed=2, title="Small directed ER"),
        )
    ]
    from pin_env.evaluation.report import write_report

    paths = write_report(results, tmp_path, command="python -m training.evaluate --test")
    names = {p.relative_to(tmp_path).as_posix() for p in paths}
    assert {
        "results.md",
        "results/summary.csv",
        "results/small.csv",
        "results/paper-threshold-example.csv",
        "figures/results_regret.png",
        "figures/results_period.png",
        "figures/results_paper-threshold-example.png",
    } <= names
    text = (tmp_path / "results.md").read_text()
    assert "python -m training.evaluate --test" in text and "default_rng([2, i])" in text
    assert '"edge_prob": 0.4' in text and "| `oracle` | 6 | 1.000 |" in text
    summary = (tmp_path / "results" / "summary.csv").read_text().splitlines()
    assert summary[0].startswith("suite,agent,scenarios,top1") and len(summary) == 1 + 2 * 4
    assert len((tmp_path / "results" / "small.csv").read_text().splitlines()) == 1 + 6 * 4


def test_the_k2_section_scores_both_kinds_of_two_pin_policy(tmp_path, capsys):
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    from pin_env.policies.scorer import NodeScoringPolicy

    torch.set_num_threads(1)
    models = ROOT / "training" / "models"
    # a small (untrained) greedy budget policy: the shipped one was dropped (gnn-budget-k2 replaces it)
    env = gym.make("pin_env/PinningBudget-v0", k=2, gain=10.0, pool_size=2)
    PPO(
        NodeScoringPolicy,
        env,
        device="cpu",
        n_steps=8,
        batch_size=8,
        policy_kwargs={"num_topologies": 4, "state_dim": 2, "num_gains": 1, "budget": True, "hidden": 8},
    ).save(tmp_path / "greedy.zip")
    rc = cli_main(
        [
            "evaluate",
            "--suite",
            "paper-system-1",
            "--count",
            "2",
            "--agents",
            "oracle",
            "--pair-policy",
            f"marl={models / 'ppo-marl-k2'}",
            "--pair-policy",
            f"greedy={tmp_path / 'greedy.zip'}",
            "--pair-count",
            "3",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    text = (tmp_path / "results.md").read_text()
    assert "## k = 2 pins (w = 10) against the exact best pair" in text and "default_rng([606, i])" in text
    assert "| `oracle` | 1.000 | 0.0000 |" in text and "`marl`" in text and "`greedy`" in text
    assert "--pair-policy" in text and "--pair-count 3" in text
    rows = (tmp_path / "results" / "pairs-k2.csv").read_text().splitlines()
    agents_seen = {line.split(",")[0] for line in rows[1:]}
    assert {"oracle", "marl", "greedy", "average_system_set", "out_degree"} <= agents_seen
    assert all(line.endswith(",3") for line in rows[1:])  # 3 scenarios each
    assert (tmp_path / "figures" / "results_pairs_k2.png").stat().st_size > 1000


def test_the_k2_section_refuses_a_single_pin_policy(capsys):
    model = ROOT / "training" / "models" / "ppo-scorer-n10"
    assert (
        cli_main(
            [
                "evaluate",
                "--suite",
                "paper-system-1",
                "--count",
                "1",
                "--agents",
                "oracle",
                "--pair-policy",
                f"x={model}",
                "--no-progress",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "--pair-policy" in err and "PinningBudget-v0" in err and "\n" not in err


def test_the_cli_runs_a_small_evaluation(capsys):
    rc = cli_main(
        [
            "evaluate",
            "--scenario",
            "paper-system-1",
            "--periods",
            "1",
            "10",
            "--count",
            "3",
            "--agents",
            "oracle,out_degree",
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "| `oracle` | 3 | 1.000 |" in out and "`out_degree`" in out


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--suite", "nope"], "--suite"),
        (["--count", "0"], "--count"),
        (["--agents", "oracle,nope"], "--agents"),
        (["--policy", "no-equals-sign"], "--policy"),
        (["--policy", "p=/nonexistent/model.zip:ppo"], "policy"),
        (["--periods", "1", "2"], "--periods"),
        (["--spec", '{"family": "lattice"}'], "--spec.family"),
        (["--scenario", "paper-system-1", "--periods", "5", "1"], "periods"),
        (["--workers", "0", "--suite", "paper-system-1"], "--workers"),
    ],
)
def test_the_cli_rejects_bad_input_with_exit_2_and_one_line(argv, field, capsys):
    assert cli_main(["evaluate", *argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pin-env: error: ") and field in err and "\n" not in err


def test_the_cli_needs_no_checkout(tmp_path):
    """pin-env evaluate runs with ``training`` unimportable, from a folder outside the checkout (the wheel's case)."""
    code = (
        "import sys; sys.modules['training'] = None; from pin_env.cli import main; "
        "raise SystemExit(main(['evaluate', '--suite', 'paper-system-1', '--count', '2', '--agents', 'oracle', "
        "'--no-progress']))"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| `oracle` | 2 | 1.000 |" in proc.stdout


def test_python_m_training_evaluate():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "training.evaluate",
            "--scenario",
            "paper-threshold-example",
            "--count",
            "2",
            "--agents",
            "oracle",
            "--no-progress",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| `oracle` | 2 | 1.000 |" in proc.stdout


def test_the_cli_lists_the_suites_of_training_evaluate():
    from pin_env.cli.evaluate import SUITE_NAMES

    assert SUITE_NAMES == suites.RESULTS_SUITES == tuple(suites.SUITES)


def test_policy_and_pair_policy_take_a_graph_network_model(tmp_path, capsys):
    """``--policy NAME=model.pt`` and ``--pair-policy NAME=model.pt``: a switching-graph network enters the
    harness as a row (the same picks as the network's own agent); a broken .pt is one line, exit 2."""
    import torch

    from pin_env.agents.graph import GraphNetAgent
    from pin_env.policies.agent import GraphPolicyAgent, save_model
    from pin_env.policies.network import NetConfig, SwitchingGraphNet

    torch.manual_seed(0)
    net = SwitchingGraphNet(NetConfig(hidden=8, candidate_hidden=4))
    save_model(tmp_path / "g" / "model.pt", net, {"k": 1})
    save_model(tmp_path / "m.pt", net, {"k": 2, "controllers": 2, "rounds": 2})
    built = loaders.build_agents(["oracle"], [f"gnn={tmp_path / 'g'}"])
    assert isinstance(built["gnn"], GraphNetAgent)
    own = GraphPolicyAgent.load(tmp_path / "g" / "model.pt")
    for sc in suites.make_suite("directed-erdos-renyi-10", count=3).scenarios:
        assert built["gnn"].select(sc.system, sc.period, sc.gains) == own.select(sc.system, sc.period, sc.gains)
    rc = cli_main(
        [
            "evaluate",
            "--suite",
            "paper-system-1",
            "--count",
            "2",
            "--agents",
            "oracle",
            "--policy",
            f"gnn={tmp_path / 'g' / 'model.pt'}",
            "--pair-policy",
            f"marl={tmp_path / 'm.pt'}",
            "--pair-count",
            "2",
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ]
    )
    assert rc == 0, capsys.readouterr().err
    text = (tmp_path / "out" / "results.md").read_text()
    assert "| `gnn` | 2 |" in text and "`marl`" in text
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    capsys.readouterr()
    assert (
        cli_main(
            [
                "evaluate",
                "--suite",
                "paper-system-1",
                "--count",
                "1",
                "--agents",
                "oracle",
                "--policy",
                f"x={tmp_path / 'bad.pt'}",
                "--no-progress",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "bad.pt" in err and "\n" not in err
