"""The switching-graph network (pin_env.policies): equivariance, padding, any p, the SB3 policy, files, CLIs."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import pin_env  # noqa: F401  (registers the environments)
from pin_env.errors import ValidationError
from pin_env.policies import batch_from_systems
from pin_env.policies.agent import GraphPolicyAgent, load_model, save_model
from pin_env.policies.batch import PENCIL_MU, pencil_features
from pin_env.policies.network import (
    NetConfig,
    SwitchingGraphNet,
    listwise_loss,
    predict_scores,
    rotate_topologies,
    standardise,
    to_tensors,
)
from tests.conftest import random_system

TINY = {"hidden": 8, "candidate_hidden": 4}


def _net(seed: int = 0, **kw) -> SwitchingGraphNet:
    th.manual_seed(seed)
    return SwitchingGraphNet(NetConfig(**(TINY | kw))).eval()


@pytest.mark.parametrize(
    "config",
    [{"candidate_gains": True}, {"candidate_gains": False}, {"candidate_gains": False, "marker_gain_from_head": True}],
)
def test_scores_permute_with_the_nodes(rng, config):
    net = _net(**config)
    system = random_system(rng, N=6, p=3)
    perm = rng.permutation(6)
    gains = [1.0, 4.0]
    s = predict_scores(net, batch_from_systems([system], [3.0], [gains]))[0]
    s_perm = predict_scores(net, batch_from_systems([system.relabeled(perm)], [3.0], [gains]))[0]
    np.testing.assert_allclose(s_perm, s[perm], rtol=1e-4, atol=1e-5)


def test_padding_of_nodes_topologies_and_gains_changes_nothing(rng):
    net = _net()
    small = random_system(rng, N=4, p=2)
    big = random_system(rng, N=7, p=5)
    alone = predict_scores(net, batch_from_systems([small], [2.0], [[5.0]]))[0]
    padded = predict_scores(net, batch_from_systems([small, big], [2.0, 1.0], [[5.0], [1.0, 2.0, 3.0]]))[0]
    assert padded.shape == (7, 3)
    np.testing.assert_allclose(padded[:4, :1], alone, rtol=1e-4, atol=1e-5)
    assert np.all(np.isneginf(padded[4:])) and np.all(np.isneginf(padded[:, 1:]))


@pytest.mark.parametrize(("N", "p", "n"), [(2, 1, 1), (5, 6, 2), (9, 3, 3)])
def test_any_size_any_p_any_state_dim(rng, N, p, n):
    system = random_system(rng, N=N, p=p, n=n)
    agent = GraphPolicyAgent(_net(), rotations=p)
    s = agent.candidate_scores(system, 1.5, [1.0, 5.0, 10.0])
    assert s.shape == (N, 3) and np.all(np.isfinite(s))
    pin = agent.select(system, 1.5, [1.0, 5.0, 10.0])
    assert 0 <= pin.nodes[0] < N and pin.gains[0] in (1.0, 5.0, 10.0)
    pair = agent.select_set(system, 1.5, 5.0, 2)
    assert len(set(pair.nodes)) == min(2, N)


def test_large_n_scores_only_the_best_candidates_in_the_candidate_stage(rng):
    net = _net(max_candidates=4)
    system = random_system(rng, N=12, p=2, density=0.3)
    s = predict_scores(net, batch_from_systems([system], [2.0], [[1.0, 5.0]]))[0]
    assert s.shape == (12, 2) and np.all(np.isfinite(s))


def test_rotating_the_topologies_p_times_is_the_identity(rng):
    b = batch_from_systems([random_system(rng, N=4, p=3), random_system(rng, N=3, p=2)], [1.0, 2.0], [[1.0], [1.0]])
    t = to_tensors(b)
    once = rotate_topologies(t, 1)
    assert not th.equal(once["adjacency"][0], t["adjacency"][0])
    np.testing.assert_array_equal(once["adjacency"][0, 0], t["adjacency"][0, 1])
    np.testing.assert_array_equal(once["adjacency"][1, 1], t["adjacency"][1, 0])  # p = 2 wraps within its own p
    np.testing.assert_array_equal(once["adjacency"][1, 2], t["adjacency"][1, 2])  # padding stays padding


def test_listwise_loss_is_smallest_at_the_target():
    speeds = th.tensor([[[0.3, 0.1], [0.2, -0.4]]])
    valid = th.ones_like(speeds, dtype=th.bool)
    z = standardise(speeds, valid)
    assert abs(float(z.mean())) < 1e-6 and abs(float(z.std(unbiased=False)) - 1) < 1e-5
    best = listwise_loss(z, speeds, valid)
    assert best < listwise_loss(z + 0.3 * th.tensor([[[1.0, -1.0], [0.0, 1.0]]]), speeds, valid)
    assert best < listwise_loss(-z, speeds, valid)


def test_best_column_term_sees_the_node_order_where_the_gains_dominate():
    # gain 1 is far worse than gain 0; at gain 0 the nodes differ by about 2 % of the std (reversing Λ)
    speeds = th.tensor([[[0.0, 10.0], [0.1, 10.5], [0.2, 9.5], [0.5, 11.0]]])
    valid = th.ones_like(speeds, dtype=th.bool)
    z = standardise(speeds, valid)
    swapped = z.clone()
    swapped[0, 0, 0], swapped[0, 1, 0] = z[0, 1, 0], z[0, 0, 0]  # best two nodes at the best gain exchanged
    plain = float(listwise_loss(swapped, speeds, valid) - listwise_loss(z, speeds, valid))
    cw = float(
        listwise_loss(swapped, speeds, valid, column_weight=1.0) - listwise_loss(z, speeds, valid, column_weight=1.0)
    )
    assert 0 <= plain < 2e-3  # the whole-vector loss barely notices the wrong node
    assert cw > 20 * plain  # the best gain's column term does
    assert float(listwise_loss(z, speeds, valid, column_weight=0.0)) == float(listwise_loss(z, speeds, valid))


def test_pencil_features_closed_form_basis_invariance_and_batching(rng):
    A = rng.normal(size=(2, 2))
    mu = np.asarray(PENCIL_MU)
    expected = (np.linalg.eigvals(A).real.max() - mu) / (1 + mu)  # Λ = I: A − μI shifts every eigenvalue by −μ
    np.testing.assert_allclose(pencil_features(A, np.eye(2)), expected, rtol=1e-5, atol=1e-6)
    L = rng.normal(size=(2, 2)) + 1.5 * np.eye(2)
    V = rng.normal(size=(2, 2)) + 2 * np.eye(2)
    Vi = np.linalg.inv(V)
    f = pencil_features(A, L)
    np.testing.assert_allclose(pencil_features(Vi @ A @ V, Vi @ L @ V), f, rtol=1e-4, atol=1e-5)
    brute = [max(np.linalg.eigvals(A - m * L).real) / (1 + m) for m in mu]
    np.testing.assert_allclose(f, brute, rtol=1e-5, atol=1e-6)
    batch = pencil_features(np.stack([A, 2 * A, A]), np.stack([L, L, np.eye(2)]))
    assert batch.shape == (3, len(PENCIL_MU))
    np.testing.assert_allclose(batch[0], f, rtol=1e-6)
    np.testing.assert_allclose(batch[2], pencil_features(A, np.eye(2)), rtol=1e-6)


def test_pencil_input_warm_starts_unchanged_and_is_required(rng):
    plain = _net(5)
    with_pencil = SwitchingGraphNet(NetConfig(**(TINY | {"pencil": True}))).eval()
    missing, unexpected = with_pencil.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and sorted(missing) == ["pencil.bias", "pencil.weight"]
    systems = [random_system(rng, N=5, p=3), random_system(rng, N=4, p=2)]
    b = batch_from_systems(systems, [2.0, 3.0], [[1.0, 5.0]] * 2)
    np.testing.assert_array_equal(predict_scores(with_pencil, b), predict_scores(plain, b))  # zero-initialised map
    with th.no_grad():
        with_pencil.pencil.weight.normal_()
    assert not np.allclose(predict_scores(with_pencil, b), predict_scores(plain, b))
    b.pencil[:] = np.nan  # a record labelled before pencil_features existed
    with pytest.raises(ValidationError, match="pencil"):
        predict_scores(with_pencil, b)
    predict_scores(plain, b)  # a network without the input ignores it


def test_model_file_round_trip_and_clear_errors(tmp_path, rng):
    net = _net(3)
    save_model(tmp_path / "m.pt", net, {"k": 1, "rotations": 2})
    loaded, meta = load_model(tmp_path / "m.pt")
    assert meta == {"k": 1, "rotations": 2}
    b = batch_from_systems([random_system(rng)], [1.0], [[5.0]])
    np.testing.assert_array_equal(predict_scores(net, b), predict_scores(loaded, b))
    with pytest.raises(ValidationError, match="model"):
        load_model(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_text("not a model")
    with pytest.raises(ValidationError, match="model"):
        load_model(tmp_path / "bad.pt")
    th.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValidationError, match="format"):
        load_model(tmp_path / "other.pt")


SPEC = {"family": "erdos_renyi", "num_nodes": [4, 6], "num_topologies": 3, "edge_prob": 0.5, "gains": [1.0, 5.0]}


def _dict_env(env_id="pin_env/Pinning-v0", **kw):
    base = {"scenario": SPEC, "observation_format": "dict", "pool_size": 4, "max_topologies": 5}
    if env_id == "pin_env/Pinning-v0":
        base["action_format"] = "discrete"
    return gym.make(env_id, **(base | kw))


def test_dict_observation_with_a_topology_axis_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import make_vec_env

    env = _dict_env()
    obs, _ = env.reset(seed=0)
    assert obs["adjacency"].shape == (5, 6, 6)
    np.testing.assert_array_equal(obs["topology_mask"], [1, 1, 1, 0, 0])
    assert obs["dwell"][3:].sum() == 0 and abs(obs["dwell"].sum() - 1) < 1e-6
    assert obs["adjacency"][3:].sum() == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(unconventional shape|image).*")
        sb3_check_env(env.unwrapped)
    venv = make_vec_env(
        "pin_env/Pinning-v0",
        n_envs=2,
        env_kwargs={"scenario": SPEC, "observation_format": "dict", "max_topologies": 5, "pool_size": 4},
    )
    assert venv.reset()["topology_mask"].shape == (2, 5)
    with pytest.raises(ValidationError, match="max_topologies"):
        gym.make("pin_env/Pinning-v0", scenario=SPEC, max_topologies=2)


def test_sb3_policy_scores_equal_the_agent_scores_and_ppo_learns(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from pin_env.policies.sb3 import GraphActorCriticPolicy, tensors_from_observation

    net = _net(1)
    save_model(tmp_path / "pre.pt", net)
    env = _dict_env()
    obs, _ = env.reset(seed=3)
    base = env.unwrapped
    venv = make_vec_env(
        "pin_env/Pinning-v0",
        n_envs=2,
        env_kwargs={
            "scenario": SPEC,
            "observation_format": "dict",
            "action_format": "discrete",
            "max_topologies": 5,
            "pool_size": 4,
            "reward": "regret",
        },
    )
    model = PPO(
        GraphActorCriticPolicy,
        venv,
        n_steps=8,
        batch_size=8,
        n_epochs=1,
        device="cpu",
        seed=0,
        policy_kwargs={"pretrained": str(tmp_path / "pre.pt")},
    )
    with th.no_grad():
        t = tensors_from_observation({k: th.as_tensor(v)[None] for k, v in obs.items()})
        s_env = -model.policy.net(t)[0][0].numpy()
    s_agent = GraphPolicyAgent(net).candidate_scores(base.system, base.period, [1.0, 5.0])
    N = base.system.num_nodes
    np.testing.assert_allclose(
        t["pencil"][0].numpy(), pencil_features(base.system.A, base.system.coupling), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(s_env[:N], s_agent, rtol=1e-4, atol=1e-4)
    model.learn(16)
    model.save(tmp_path / "ppo.zip")
    again = PPO.load(tmp_path / "ppo.zip", device="cpu")
    action, _ = again.predict(obs, deterministic=True)
    assert int(action) // 2 < N  # never a padded node


def test_sb3_policy_refuses_a_flat_observation():
    from stable_baselines3 import PPO

    from pin_env.policies.sb3 import GraphActorCriticPolicy

    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, action_format="discrete", pool_size=4)
    with pytest.raises(ValidationError, match="observation_space"):
        PPO(GraphActorCriticPolicy, env, device="cpu")


def test_label_pretrain_resume_and_compare_contract(tmp_path, capsys):
    from training import compare, label, pretrain

    spec = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "edge_prob": 0.5, "gains": [1.0, 5.0]}
    assert (
        label.main(["--spec", json.dumps(spec), "--count", "24", "--shard", "10", "--out", str(tmp_path / "lab")]) == 0
    )
    records = label.load_labels(tmp_path / "lab")
    assert len(records) == 24 and records[0]["speeds"].shape == (5 * 2,)
    run = tmp_path / "run"
    args = [
        "--labels",
        str(tmp_path / "lab"),
        "--out",
        str(run),
        "--minutes",
        "0.01",
        "--val",
        "8",
        "--batch",
        "8",
        "--config",
        json.dumps(TINY),
        "--eval-every",
        "0.2",
        "--no-progress",
        "--rotations",
        "2",
    ]
    assert pretrain.main(args) == 0
    info = json.loads((run / "run.json").read_text())
    assert info["train_scenarios"] == 16 and 0 <= info["final_eval"]["top1"] <= 1
    assert (run / "eval.csv").read_text().startswith("phase,step")
    steps = info["steps"]
    assert pretrain.main(args[:5] + ["0.02"] + args[6:] + ["--resume"]) == 0
    assert json.loads((run / "run.json").read_text())["steps"] > steps
    # the contract: any family, N or p; a JSON file or inline JSON
    other = {"family": "watts_strogatz", "num_nodes": 7, "num_topologies": 5, "k": 2, "gains": [1.0, 5.0, 10.0]}
    (tmp_path / "spec.json").write_text(json.dumps(other))
    out = tmp_path / "out.json"
    assert (
        compare.main(
            [
                "--model",
                str(run / "model.pt"),
                "--spec",
                str(tmp_path / "spec.json"),
                "--count",
                "3",
                "--seed",
                "5",
                "--heuristics",
                "average_system,out_degree",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert set(result) == {"spec", "k", "results"} and result["k"] == 1
    assert set(result["results"]) == {"oracle", "policy", "average_system", "out_degree"}
    for row in result["results"].values():
        assert {"top1", "normalized_regret", "median_normalized_regret"} <= set(row)
    assert (
        compare.main(
            [
                "--model",
                str(run / "model.pt"),
                "--spec",
                json.dumps(spec),
                "--count",
                "2",
                "--k",
                "2",
                "--heuristics",
                "",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(out.read_text())["k"] == 2
    capsys.readouterr()
    assert (
        compare.main(
            ["--model", "training/models/ppo-scorer-n10/model.zip", "--spec", json.dumps(other), "--count", "2"]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "num_topologies" in err and "ppo-scorer-n10" in err and "'num_topologies': 5" in err
    assert compare.main(["--model", str(tmp_path / "nothing.pt"), "--spec", json.dumps(spec), "--count", "2"]) == 2


def test_pair_labels_are_the_best_pair_through_each_node(rng):
    from pin_env.core.ranking import best_pinning_set
    from training.label import pair_records

    system = random_system(rng, N=5, p=2, identity_coupling=True)
    records = pair_records(system, 2.0, 5.0, np.random.default_rng(0))
    best = best_pinning_set(system, 2.0, 2, 5.0)
    first = records[0]
    assert "pinned" not in first and first["speeds"].shape == (5,)
    np.testing.assert_allclose(first["speeds"].min(), best.speed, rtol=1e-9)
    assert set(np.flatnonzero(np.isclose(first["speeds"], best.speed, rtol=1e-9))) >= set(best.pinning.nodes)
    for rec in records[1:]:
        i = int(np.flatnonzero(rec["pinned"])[0])
        assert np.isnan(rec["speeds"][i]) and np.all(np.isfinite(np.delete(rec["speeds"], i)))
    assert {int(np.flatnonzero(r["pinned"])[0]) for r in records[1:3]} == set(best.pinning.nodes)
    # NaN labels are left out of the loss
    from pin_env.policies import batch_from_records

    t = to_tensors(batch_from_records(records))
    valid = t["node_mask"][:, :, None] & t["gain_mask"][:, None, :] & ~th.isnan(t["speeds"])
    s, _ = _net().train()(t)
    assert th.isfinite(listwise_loss(s, t["speeds"], valid))


def test_graph_net_agent_in_the_evaluation_harness(tmp_path):
    from pin_env.agents.graph import GraphNetAgent
    from pin_env.evaluation.harness import evaluate_agents
    from pin_env.evaluation.suites import make_suite

    save_model(tmp_path / "m.pt", _net(2), {"rotations": 2})
    agent = GraphNetAgent(tmp_path / "m.pt", name="gnn")
    assert agent.policy.rotations == 2
    result = evaluate_agents({"gnn": agent}, make_suite("directed-erdos-renyi-10", count=3))
    assert "gnn" in result.table()


def test_gnn_mixtures_are_valid_specs_in_their_ranges():
    from pin_env.scenarios.generate import validate_spec
    from training.gnn_sets import REVERSING, mixed_focus_mixture, mixed_large_mixture, mixed_mixture

    for draw, (lo, hi), p_lo in [
        (mixed_mixture, (6, 30), 2),
        (mixed_focus_mixture, (10, 30), 3),
        (mixed_large_mixture, (40, 100), 2),
    ]:
        specs = draw()["mixture"]
        assert len(specs) == 240 and draw() == draw()  # seeded: the same specs every call
        for spec in specs:
            validate_spec(spec)
            assert lo <= spec["num_nodes"] <= hi and p_lo <= spec["num_topologies"] <= 6
        assert 0.1 < np.mean([s["coupling"] == REVERSING for s in specs]) < 0.5


def test_coupled_and_large_er_mixtures_weight_what_they_say():
    from pin_env.scenarios.generate import validate_spec
    from training.gnn_sets import EVAL_SETS, POSITIVE, REVERSING, er_large_mixture, mixed_coupled_mixture

    specs = mixed_coupled_mixture()["mixture"]
    assert len(specs) == 240 and mixed_coupled_mixture() == mixed_coupled_mixture()
    for spec in specs:
        validate_spec(spec)
        assert 6 <= spec["num_nodes"] <= 30 and 2 <= spec["num_topologies"] <= 6
    kinds = {"identity": "identity", "positive": POSITIVE, "reversing": REVERSING}
    share = {k: np.mean([s["coupling"] == c for s in specs]) for k, c in kinds.items()}
    assert 0.4 < share["positive"] < 0.6 and 0.25 < share["reversing"] < 0.42 and 0.08 < share["identity"] < 0.25
    large = er_large_mixture()["mixture"]
    assert {s["num_nodes"] for s in large} <= set(range(50, 101)) and len({s["num_nodes"] for s in large}) > 20
    for spec in large:  # the held-out sets' distribution at other N
        validate_spec(spec)
        assert spec == EVAL_SETS["er-n50"] | {"num_nodes": spec["num_nodes"], "edge_prob": spec["edge_prob"]}
        assert spec["edge_prob"] == pytest.approx(3 / (spec["num_nodes"] - 1), abs=1e-6)


def test_er_coupled_mixture_is_directed_er_with_non_identity_coupling():
    from pin_env.scenarios.generate import validate_spec
    from training.gnn_sets import POSITIVE, REVERSING, er_coupled_mixture

    specs = er_coupled_mixture()["mixture"]
    assert len(specs) == 60 and er_coupled_mixture() == er_coupled_mixture()
    for spec in specs:
        validate_spec(spec)
        assert spec["family"] == "erdos_renyi" and spec["directed"] and 8 <= spec["num_nodes"] <= 14
        assert 3 <= spec["num_topologies"] <= 5 and spec["coupling"] in (POSITIVE, REVERSING)
    assert 0.5 < np.mean([s["coupling"] == POSITIVE for s in specs]) < 0.85


def test_pretrain_repeat_weights_a_folder_and_rejects_bad_counts(tmp_path, capsys):
    from training import label, pretrain

    spec = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "edge_prob": 0.5, "gains": [1.0, 5.0]}
    for name, seed in [("a", "1"), ("b", "2")]:
        argv = ["--spec", json.dumps(spec), "--count", "12", "--seed", seed, "--out", str(tmp_path / name)]
        assert label.main(argv) == 0
    folders = [str(tmp_path / "a"), str(tmp_path / "b")]
    train, val, _, distinct, times = pretrain.load_folders(folders, "1,3", 8)
    assert (len(train), len(val), distinct, times) == (8 + 3 * 8, 8, 16, [1, 3])
    assert sum(r is train[8] for r in train) == 3  # folder b's records, three times each
    for bad in ["2", "1,0", "1,x"]:
        with pytest.raises(ValueError, match="--repeat"):
            pretrain.load_folders(folders, bad, 8)
    argv = ["--labels", ",".join(folders), "--out", str(tmp_path / "run"), "--repeat", "1", "--val", "8"]
    with pytest.raises(SystemExit) as exc:
        pretrain.main(argv)
    assert exc.value.code == 2 and "--repeat" in capsys.readouterr().err


def test_label_runs_the_oracle_in_its_own_process(monkeypatch):
    import pin_env.core.ranking as ranking
    from training import label

    seen = []
    real = ranking.rank_pinnings

    def spy(*args, **kwargs):
        seen.append(kwargs.get("n_jobs"))
        return real(*args, **kwargs)

    monkeypatch.setattr(ranking, "rank_pinnings", spy)
    spec = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "edge_prob": 0.5, "gains": [1.0, 5.0]}
    arrays = label.label_shard(spec, 3, 0, 2)
    assert seen == [1, 1] and len(arrays["num_nodes"]) == 2


def test_top_set_term_sees_the_order_of_near_ties_among_the_best():
    # one gain, 12 nodes: the best three are within 1 % of the spread of b (large-N near-ties)
    speeds = th.tensor([[[-1.0], [-0.998], [-0.99], *[[x] for x in np.linspace(0.0, 3.0, 9)]]])
    valid = th.ones_like(speeds, dtype=th.bool)
    z = standardise(speeds, valid)
    swapped = z.clone()
    swapped[0, 0, 0], swapped[0, 1, 0] = z[0, 1, 0], z[0, 0, 0]
    plain = float(listwise_loss(swapped, speeds, valid) - listwise_loss(z, speeds, valid))
    top = float(
        listwise_loss(swapped, speeds, valid, top_weight=1.0, top_count=3)
        - listwise_loss(z, speeds, valid, top_weight=1.0, top_count=3)
    )
    assert 0 <= plain < 1e-3
    assert top > 20 * plain
    assert float(listwise_loss(z, speeds, valid, top_weight=0.0)) == float(listwise_loss(z, speeds, valid))


def test_top_set_term_against_an_independent_computation():
    rng = np.random.default_rng(3)
    speeds = th.tensor(rng.normal(size=(1, 5, 2)))
    valid = th.ones_like(speeds, dtype=th.bool)
    valid[0, 4, 1] = False
    pred = th.tensor(rng.normal(size=(1, 5, 2)))
    got = float(listwise_loss(pred, speeds, valid, top_weight=1.0, top_count=3) - listwise_loss(pred, speeds, valid))
    # by hand: the 3 best valid candidates, ρ = clip(1 / std of their standardised b, 1, 50), CE at τ / ρ over ρ
    b = speeds.numpy().ravel()
    v = valid.numpy().ravel()
    z = (b - b[v].mean()) / b[v].std()
    idx = [i for i in np.argsort(np.where(v, z, np.inf))[:3]]
    zt, pt = z[idx], pred.numpy().ravel()[idx]
    rho = np.clip(1 / zt.std(), 1, 50)
    goal = np.exp(-zt * rho / 0.25 - np.max(-zt * rho / 0.25))
    goal /= goal.sum()
    logit = -pt * rho / 0.25
    logp = logit - (np.max(logit) + np.log(np.exp(logit - np.max(logit)).sum()))
    assert got == pytest.approx(-(goal * logp).sum() / rho, rel=1e-6)


@pytest.mark.parametrize("value", ["1", "x"])
def test_pretrain_refuses_a_top_set_of_fewer_than_two(tmp_path, capsys, value):
    from training import pretrain

    with pytest.raises(SystemExit) as exc:
        pretrain.main(["--labels", str(tmp_path), "--out", str(tmp_path / "run"), "--top-count", value])
    assert exc.value.code == 2
    assert "--top-count" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_pretrain_bad_input_is_one_line_and_status_2_before_any_work(tmp_path, capsys):
    from training import label, pretrain

    spec = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "edge_prob": 0.5, "gains": [1.0, 5.0]}
    folder = tmp_path / "labels"
    assert label.main(["--spec", json.dumps(spec), "--count", "6", "--seed", "1", "--out", str(folder)]) == 0
    capsys.readouterr()  # the labeller's progress bar
    save_model(tmp_path / "small.pt", _net(0))  # TINY sizes: does not fit the default NetConfig
    (tmp_path / "a-file").write_text("")
    run = tmp_path / "run"
    cases = [
        (["--config", "{bad"], "--config"),
        (["--config", '{"hiden": 3}'], "--config"),
        (["--config", '{"hidden": true}'], "--config"),
        (["--config", '{"train_candidates": -1}'], "--config"),
        (["--minutes", "0"], "--minutes"),
        (["--lr", "-1"], "--lr"),
        (["--eval-every", "nan"], "--eval-every"),
        (["--batch", "0"], "--batch"),
        (["--threads", "0"], "--threads"),
        (["--rotations", "0"], "--rotations"),
        (["--limit", "0"], "--limit"),
        (["--top-weight", "-1"], "--top-weight"),
        (["--column-weight", "inf"], "--column-weight"),
        (["--val", "0"], "--val"),
        (["--val", "6"], "--val"),  # holds out all six: nothing left to train on (it crashed in max())
        (["--labels", str(tmp_path / "missing")], "--labels"),  # (a FileNotFoundError traceback)
        (["--labels", ","], "--labels"),
        (["--init", str(tmp_path / "missing.pt")], "--init"),
        (["--init", str(tmp_path / "small.pt")], "--init"),  # other sizes (a RuntimeError traceback)
        (["--out", str(tmp_path / "a-file")], "--out"),
    ]
    for extra, option in cases:
        argv = ["--labels", str(folder), "--out", str(run), "--val", "2", "--minutes", "0.001", "--no-progress"]
        with pytest.raises(SystemExit) as exc:
            pretrain.main(argv + extra)
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2, extra
        assert len(err) == 1 and err[0].startswith(f"pretrain: error: {option}"), (extra, err)
        assert not run.exists(), extra  # refused before the run folder was made


def test_label_bad_input_is_one_line_and_status_2(tmp_path, capsys):
    from training import label

    spec = json.dumps({"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "gains": [1.0, 5.0]})
    (tmp_path / "a-file").write_text("")
    cases = [
        (["--spec", "{bad"], "--spec"),  # (a JSONDecodeError traceback)
        (["--spec", '{"mixture": []}'], "--spec"),
        (["--spec", '{"family": "er"}'], "spec.family"),
        (["--count", "0"], "--count"),  # (wrote an empty folder, status 0)
        (["--seed", "-1"], "--seed"),
        (["--workers", "0"], "--workers"),  # (accepted)
        (["--shard", "0"], "--shard"),
        (["--pairs", "0"], "--pairs"),
        (["--out", str(tmp_path / "a-file" / "x")], "--out"),
    ]
    for extra, field in cases:
        argv = ["--spec", spec, "--count", "2", "--out", str(tmp_path / "out")] + extra
        with pytest.raises(SystemExit) as exc:
            label.main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and err[0].startswith(f"label: error: {field}"), (extra, err)
        assert not (tmp_path / "out").exists(), extra


def test_label_resumes_only_its_own_folder_and_completes_a_short_last_shard(tmp_path, capsys):
    from training import label

    spec = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "gains": [1.0, 5.0]}
    argv = ["--spec", json.dumps(spec), "--seed", "1", "--shard", "2", "--out", str(tmp_path / "g")]
    assert label.main(argv + ["--count", "3"]) == 0  # shards [0, 2) and [2, 3)
    assert label.main(argv + ["--count", "4"]) == 0  # the second shard must grow to [2, 4)
    fresh = ["--spec", json.dumps(spec), "--seed", "1", "--shard", "2", "--out", str(tmp_path / "h"), "--count", "4"]
    assert label.main(fresh) == 0
    resumed, once = label.load_labels(tmp_path / "g"), label.load_labels(tmp_path / "h")
    assert len(resumed) == len(once) == 4  # the old resume kept the short shard: 3 records
    for a, b in zip(resumed, once, strict=True):
        np.testing.assert_array_equal(a["speeds"], b["speeds"])
    capsys.readouterr()
    for other in (["--seed", "2"], ["--shard", "3"], ["--spec", json.dumps(spec | {"num_nodes": 6})]):
        with pytest.raises(SystemExit) as exc:
            label.main(argv + ["--count", "4"] + other)
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and err[0].startswith("label: error: --out"), (other, err)
    assert len(label.load_labels(tmp_path / "g")) == 4  # untouched


def test_model_meta_summarises_a_mixture_spec_and_keeps_a_plain_one():
    from pin_env.scenarios import validate_spec
    from training.gnn_sets import mixed_mixture
    from training.pretrain import meta_spec

    mixture = mixed_mixture()
    short = meta_spec(mixture)
    nodes = [s["num_nodes"] for s in mixture["mixture"]]
    assert short["mixture"].startswith(f"{len(mixture['mixture'])} specs")
    assert short["num_nodes"] == [min(nodes), max(nodes)]
    assert len(json.dumps(short)) < len(json.dumps(mixture)) / 100
    plain = {"family": "erdos_renyi", "num_nodes": 10, "edge_prob": 0.3}
    assert meta_spec(plain) == plain
    normalised = {"mixture": [validate_spec(s) for s in mixture["mixture"]]}  # as spec.json holds it
    assert meta_spec(normalised)["num_nodes"] == [min(nodes), max(nodes)]
