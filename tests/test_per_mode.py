"""The per-mode (Λ-aware) stage of the switching-graph network: decoupled modes, the reduction to the plain
network for Λ = I, equivariance, padding, warm start and the label folders' regenerated modes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch as th

from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.policies import batch_from_systems
from pin_env.policies.agent import load_model, save_model
from pin_env.policies.batch import batch_from_records, decoupled_modes, decoupled_modes_batch, scenario_record
from pin_env.policies.network import NetConfig, SwitchingGraphNet, predict_scores, to_tensors
from tests.conftest import brute_force_speed, random_system

TINY = {"hidden": 8, "candidate_hidden": 4}
CONFIGS = [
    {"candidate_gains": True},
    {"candidate_gains": False, "marker_gain_from_head": True, "train_candidates": 3, "max_candidates": 4},
]


def _pair(seed: int = 0, **kw) -> tuple[SwitchingGraphNet, SwitchingGraphNet]:
    """A plain network and the per-mode one with the same weights (its mode scorers randomised, not zero)."""
    th.manual_seed(seed)
    plain = SwitchingGraphNet(NetConfig(**(TINY | kw))).eval()
    pm = SwitchingGraphNet(NetConfig(**(TINY | kw | {"per_mode": True}))).eval()
    missing, unexpected = pm.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith("mode_attn") for k in missing)
    with th.no_grad():
        for name, prm in pm.named_parameters():
            if name.startswith("mode_attn"):
                prm.normal_()
    return plain, pm


def test_decoupled_modes_identity_coupling_is_one_mode_with_the_growth_of_a(rng):
    A = rng.normal(size=(3, 3))
    modes = decoupled_modes(A, np.eye(3))
    assert modes.shape == (1, 3)
    np.testing.assert_allclose(modes[0], [1.0, 0.0, np.linalg.eigvals(A).real.max()], rtol=1e-5, atol=1e-6)


def test_decoupled_modes_are_unchanged_by_a_change_of_basis_and_count_a_complex_pair_once(rng):
    A = rng.normal(size=(3, 3))
    coupling = np.array([[0.7, -0.4, 0.0], [0.4, 0.7, 0.0], [0.0, 0.0, 2.0]])  # 0.7 ± 0.4i and 2
    S = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    Si = np.linalg.inv(S)
    modes = decoupled_modes(A, coupling)
    np.testing.assert_allclose(decoupled_modes(S @ A @ Si, S @ coupling @ Si), modes, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(modes[:, :2], [[0.7, 0.4], [2.0, 0.0]], atol=1e-6)
    # the pair's growth: the block of A in the pair's real invariant plane (first two coordinates)
    np.testing.assert_allclose(modes[0, 2], np.linalg.eigvals(A[:2, :2]).real.max(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(modes[1, 2], A[2, 2], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("period", [0.7, 3.0])
def test_decoupled_modes_split_the_speed_exactly_when_a_and_the_coupling_commute(rng, period):
    """b = max_j [a_j + λ_j g(λ_j T)], g: the scalar (Λ = I, A = 0) system's speed, against brute force."""
    V = rng.normal(size=(2, 2)) + 2 * np.eye(2)
    lam = np.array([0.4, 1.7])
    coupling = V @ np.diag(lam) @ np.linalg.inv(V)
    A = 0.3 * np.eye(2) - 0.5 * coupling  # a polynomial of Λ: commutes with it
    base = random_system(rng, N=5, p=3)
    adj = list(base.adjacency)
    system = SwitchedSystem.from_adjacency(adj, A, coupling, r=base.r, dwell=base.dwell, check_assumption=False)
    scalar = SwitchedSystem.from_adjacency(adj, [[0.0]], [[1.0]], r=base.r, dwell=base.dwell, check_assumption=False)
    modes = decoupled_modes(A, coupling)
    np.testing.assert_allclose(modes[:, 0], lam, rtol=1e-5)
    w = np.array([0.0, 3.0, 0.0, 0.0, 0.0])
    split = max(a + re * brute_force_speed(scalar, w, re * period) for re, _, a in modes.astype(float))
    assert split == pytest.approx(brute_force_speed(system, w, period), rel=1e-4, abs=1e-6)


def test_decoupled_modes_batch_pads_with_nan_rows():
    out = decoupled_modes_batch(np.zeros((2, 2, 2)), np.stack([np.eye(2), np.diag([1.0, 2.0])]))
    assert out.shape == (2, 2, 3)
    assert np.isnan(out[0, 1]).all() and not np.isnan(out[0, 0]).any() and not np.isnan(out[1]).any()


@pytest.mark.parametrize("config", CONFIGS)
def test_per_mode_network_is_the_plain_network_for_identity_coupling(rng, config):
    plain, pm = _pair(**config)
    same = [random_system(rng, N=6, p=3, identity_coupling=True), random_system(rng, N=4, p=2, identity_coupling=True)]
    coupled = random_system(rng, N=5, p=4)  # two modes: pads the others' mode axis
    systems = [*same, coupled]
    gains = [[1.0, 5.0]] * 3
    b = batch_from_systems(systems, [2.0, 1.0, 3.0], gains)
    assert b.mode_spectrum.shape[1] == 2
    for rotations in (1, 2):
        a, c = predict_scores(plain, b, rotations), predict_scores(pm, b, rotations)
        assert np.array_equal(a[:2], c[:2])  # exactly: one mode, weight 1
        assert not np.allclose(a[2], c[2])
    pm.train()
    plain.train()
    t = to_tensors(b)
    for x, y in zip(plain(t), pm(t), strict=True):
        assert th.equal(x[:2], y[:2])


@pytest.mark.parametrize("config", CONFIGS)
def test_per_mode_scores_permute_with_the_nodes(rng, config):
    _, pm = _pair(**config)
    system = random_system(rng, N=6, p=3)
    assert len(decoupled_modes(system.A, system.coupling)) >= 1
    perm = rng.permutation(6)
    s = predict_scores(pm, batch_from_systems([system], [3.0], [[1.0, 4.0]]))[0]
    s_perm = predict_scores(pm, batch_from_systems([system.relabeled(perm)], [3.0], [[1.0, 4.0]]))[0]
    np.testing.assert_allclose(s_perm, s[perm], rtol=1e-4, atol=1e-5)


def test_per_mode_padding_of_nodes_topologies_gains_and_modes_changes_nothing(rng):
    _, pm = _pair()
    small = random_system(rng, N=4, p=2, n=3)
    small = SwitchedSystem.from_adjacency(
        list(small.adjacency), small.A, np.diag([0.5, 0.5, 2.0]), r=small.r, dwell=small.dwell, check_assumption=False
    )  # two modes
    big = random_system(rng, N=7, p=5, n=3)
    big = SwitchedSystem.from_adjacency(
        list(big.adjacency), big.A, np.diag([0.5, 1.0, 2.0]), r=big.r, dwell=big.dwell, check_assumption=False
    )  # three modes
    alone = predict_scores(pm, batch_from_systems([small], [2.0], [[5.0]]))[0]
    b = batch_from_systems([small, big], [2.0, 1.0], [[5.0], [1.0, 2.0, 3.0]])
    assert b.mode_spectrum.shape == (2, 3, 3) and np.isnan(b.mode_spectrum[0, 2]).all()
    padded = predict_scores(pm, b)[0]
    np.testing.assert_allclose(padded[:4, :1], alone, rtol=1e-4, atol=1e-5)
    assert np.all(np.isneginf(padded[4:])) and np.all(np.isneginf(padded[:, 1:]))


def test_per_mode_network_refuses_inputs_without_modes(rng):
    _, pm = _pair()
    system = random_system(rng, N=4, p=2)
    rec = scenario_record(system, 1.0, [1.0])
    del rec["mode_spectrum"]
    b = batch_from_records([rec])
    with pytest.raises(ValidationError, match="mode_spectrum"):
        predict_scores(pm, b)
    assert np.isfinite(predict_scores(_pair()[0], b)).all()  # the plain network does not need them


def test_warm_start_of_a_per_mode_network_from_a_plain_model_file(rng, tmp_path):
    from training.pretrain import warm_start

    plain, _ = _pair(**CONFIGS[1])
    save_model(tmp_path / "model.pt", plain, {"k": 1})
    pm = SwitchingGraphNet(NetConfig(**(TINY | CONFIGS[1] | {"per_mode": True})))
    warm_start(pm, str(tmp_path / "model.pt"))
    b = batch_from_systems([random_system(rng, N=5, p=3, identity_coupling=True)], [2.0], [[1.0, 5.0]])
    assert np.array_equal(predict_scores(plain, b), predict_scores(pm, b))
    assert all(float(prm.detach().abs().sum()) == 0 for prm in pm.mode_attn[-1].parameters())  # uniform at start


def test_shipped_models_have_no_per_mode_stage():
    from pathlib import Path

    paths = sorted((Path(__file__).parents[1] / "training" / "models").glob("gnn-*/model.pt"))
    assert len(paths) >= 4
    for path in paths:
        net = load_model(path)[0]
        assert net.config.per_mode is False
        assert not any(k.startswith("mode_attn") for k in net.state_dict())


def test_attach_mode_spectrum_regenerates_the_modes_of_a_label_folder(tmp_path):
    from training import label

    spec = {
        "family": "erdos_renyi",
        "num_nodes": 5,
        "num_topologies": 2,
        "coupling": {"min_re_eig": 0.5, "scale": 1.0},
        "gains": [1.0, 5.0],
    }
    assert label.main(["--spec", json.dumps(spec), "--count", "3", "--seed", "5", "--out", str(tmp_path)]) == 0
    records = label.load_labels(tmp_path)
    want = [r.pop("mode_spectrum") for r in records]
    assert label.attach_mode_spectrum(records, tmp_path) is records
    for r, m in zip(records, want, strict=True):
        np.testing.assert_array_equal(r["mode_spectrum"], m.reshape(-1, 3))
    for r in records:
        del r["mode_spectrum"]
    info = json.loads((tmp_path / "spec.json").read_text())
    (tmp_path / "spec.json").write_text(json.dumps({**info, "seed": 6}))
    with pytest.raises(ValueError, match="record 0 does not match"):
        label.attach_mode_spectrum(records, tmp_path)


def test_sb3_inputs_carry_the_modes(rng):
    from pin_env.policies.sb3 import tensors_from_observation

    A = th.as_tensor(rng.normal(size=(2, 2, 2)))
    coupling = th.as_tensor(np.stack([np.eye(2), np.diag([0.5, 2.0])]))
    obs = {
        "globals": th.zeros(2, 3),
        "nodes": th.zeros(2, 3, 4),
        "adjacency": th.zeros(2, 2, 3, 3),
        "node_mask": th.ones(2, 3),
        "topology_mask": th.ones(2, 2),
        "dwell": th.full((2, 2), 0.5),
        "A": A,
        "coupling": coupling,
        "gains": th.ones(2, 1),
    }
    assert "mode_spectrum" not in tensors_from_observation(obs)  # only for a per-mode network (an eig per obs)
    t = tensors_from_observation(obs, modes=True)
    want = decoupled_modes_batch(A.numpy(), coupling.numpy())
    np.testing.assert_array_equal(t["mode_spectrum"].numpy(), want)
    assert dataclasses.is_dataclass(NetConfig()) and NetConfig().per_mode is False


def test_sb3_policy_with_the_per_mode_stage_acts_on_coupled_scenarios():
    """The SB3 policy gives a per-mode network its modes (and only such a network: the plain one needs none)."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from pin_env.policies.sb3 import GraphActorCriticPolicy

    spec = {
        "family": "erdos_renyi",
        "num_nodes": 5,
        "num_topologies": 2,
        "edge_prob": 0.5,
        "gains": [1.0, 5.0],
        "coupling": {"min_re_eig": 0.5, "scale": 1.0},
    }
    env = gym.make(
        "pin_env/Pinning-v0", scenario=spec, observation_format="dict", action_format="discrete", pool_size=2
    )
    model = PPO(
        GraphActorCriticPolicy,
        env,
        n_steps=4,
        batch_size=4,
        n_epochs=1,
        device="cpu",
        seed=0,
        policy_kwargs={"net_config": TINY | {"per_mode": True}},
    )
    assert model.policy.net.config.per_mode
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    model.learn(4)  # one rollout and one update through the per-mode stage
    env.close()
