"""pin_env.labels and ``pin-env label``: the labelled-dataset contract, reproducibility, exactness, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import brute_force_speed

from pin_env import label_scenarios, write_labels
from pin_env.cli import main
from pin_env.core.system import SwitchedSystem
from pin_env.errors import ValidationError
from pin_env.labels import labelled_scenario
from pin_env.scenarios.generate import generate_scenario, validate_spec

SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [4, 7],
    "num_topologies": 3,
    "edge_prob": 0.4,
    "period": {"uniform": [0.5, 8.0]},
    "gains": [1.0, 5.0],
}
GENERAL = {
    "family": "watts_strogatz",
    "num_nodes": 6,
    "num_topologies": 2,
    "k": 2,
    "beta": 0.3,
    "coupling": {"min_re_eig": 0.5, "scale": 1.0},
    "weights": [0.5, 1.5],
    "dwell": {"dirichlet": 2.0},
    "gains": [0.5, 20.0],
}


def _system_of(data: dict, c: int) -> SwitchedSystem:
    N = int(data["num_nodes"][c])
    p = data["dwell"].shape[1]
    return SwitchedSystem.from_adjacency(
        list(data["adjacency"][c, :p, :N, :N]),
        data["A"][c],
        data["coupling"][c],
        r=float(data["r"][c]),
        dwell=data["dwell"][c, :p],
        check_assumption=False,
    )


def test_contract_keys_shapes_and_padding():
    data = label_scenarios(SPEC, 12, seed=5)
    assert set(data) == {
        "speeds",
        "num_nodes",
        "adjacency",
        "dwell",
        "period",
        "r",
        "A",
        "coupling",
        "gains",
        "spec",
        "seed",
    }  # p is fixed: no topology_mask
    assert data["speeds"].shape == (12, 7, 2) and data["adjacency"].shape == (12, 3, 7, 7)
    assert data["dwell"].shape == (12, 3) and data["period"].shape == data["r"].shape == (12,)
    assert data["A"].shape == data["coupling"].shape == (12, 2, 2) and data["gains"].shape == (12, 2)
    assert data["num_nodes"].dtype == np.int64 and set(data["num_nodes"].tolist()) <= {4, 5, 6, 7}
    assert json.loads(str(data["spec"])) == validate_spec(SPEC) and int(data["seed"]) == 5
    for c, N in enumerate(data["num_nodes"]):
        assert np.isnan(data["speeds"][c, N:]).all() and np.isfinite(data["speeds"][c, :N]).all()
        assert not data["adjacency"][c, :, N:].any() and not data["adjacency"][c, :, :, N:].any()
    np.testing.assert_array_equal(data["gains"], np.tile([1.0, 5.0], (12, 1)))


def test_scenario_i_is_the_evaluation_stream_and_reproducible():
    data = label_scenarios(SPEC, 6, seed=11)
    again = label_scenarios(SPEC, 6, seed=11)
    for key in data:
        np.testing.assert_array_equal(data[key], again[key])
    for i in range(6):
        sc = generate_scenario(SPEC, np.random.default_rng([11, i]))
        assert labelled_scenario(SPEC, 11, i) == sc
        N = sc.system.num_nodes
        np.testing.assert_array_equal(data["adjacency"][i, :, :N, :N], sc.system.adjacency)
        assert data["period"][i] == sc.period and data["r"][i] == sc.system.r
    other = label_scenarios(SPEC, 6, seed=12)
    assert not np.array_equal(np.nan_to_num(other["speeds"]), np.nan_to_num(data["speeds"]))


@pytest.mark.parametrize("spec", [SPEC, GENERAL], ids=["identity", "general-coupling"])
def test_speeds_agree_with_brute_force(spec):
    data = label_scenarios(spec, 5, seed=3)
    for c in range(5):
        system, T = _system_of(data, c), float(data["period"][c])
        for a in range(system.num_nodes):
            for g, gain in enumerate(data["gains"][c]):
                w = np.zeros(system.num_nodes)
                w[a] = gain
                b = brute_force_speed(system, w, T)
                assert abs(data["speeds"][c, a, g] - b) <= 1e-10 * max(abs(b), 1.0 / T)


def test_progress_callback_and_bad_arguments():
    seen = []
    label_scenarios({"family": "ring", "num_nodes": 4}, 3, progress=seen.append)
    assert seen[-1] == 3
    with pytest.raises(ValidationError, match="count"):
        label_scenarios(SPEC, 0)
    with pytest.raises(ValidationError, match="seed"):
        label_scenarios(SPEC, 2, seed=-1)
    with pytest.raises(ValidationError, match="spec.family"):
        label_scenarios({"family": "lattice"}, 2)
    with pytest.raises(ValidationError, match="at most"):  # would need terabytes: refused up front
        label_scenarios({"family": "ring", "num_nodes": 5000}, 10**6)


def test_write_is_atomic_and_loads_without_pickle(tmp_path, monkeypatch):
    data = label_scenarios({"family": "ring", "num_nodes": 4}, 2)
    path = write_labels(tmp_path / "d.npz", data)
    with np.load(path, allow_pickle=False) as f:
        assert set(f.files) == set(data) and str(f["spec"]) == str(data["spec"])
    with pytest.raises(ValidationError, match="--force"):
        write_labels(path, data)

    def broken(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        write_labels(tmp_path / "e.npz", data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]  # no partial or temporary file


def test_cli_writes_the_file(capsys, tmp_path):
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    out = tmp_path / "labels.npz"
    assert main(["label", str(spec_file), "--count", "4", "--seed", "2", "--out", str(out), "--no-progress"]) == 0
    with np.load(out) as f:
        np.testing.assert_array_equal(f["speeds"], label_scenarios(SPEC, 4, 2)["speeds"])
    inline = tmp_path / "inline.npz"
    assert main(["label", json.dumps(SPEC), "--count", "2", "--out", str(inline), "--no-progress"]) == 0
    assert main(["label", json.dumps(SPEC), "--count", "3", "--out", str(inline), "--force", "--no-progress"]) == 0
    with np.load(inline) as f:
        assert f["speeds"].shape[0] == 3
    capsys.readouterr()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (['{"family": "lattice"}', "--count", "2"], "SPEC.family"),
        (["no-such-spec.json", "--count", "2"], "SPEC"),
        (['{"family": "ring"}', "--count", "0"], "--count"),
        (['{"family": "ring"}', "--count", "-3"], "--count"),
        (['{"family": "ring"}', "--count", "2", "--seed", "-1"], "--seed"),
        (
            [
                '{"family": "ring", "num_nodes": 6, "directed": true, "variation": "dropout", "dropout_prob": 0.99,'
                ' "num_topologies": 1, "max_attempts": 2}',
                "--count",
                "2",
            ],
            "spanning tree",
        ),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(capsys, tmp_path, argv, needle):
    out = tmp_path / "x.npz"
    status = main(["label", *argv, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1 and needle in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_unwritable_or_existing_output(capsys, tmp_path):
    spec = '{"family": "ring", "num_nodes": 4}'
    assert main(["label", spec, "--count", "2", "--out", str(tmp_path / "no" / "x.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    existing = tmp_path / "x.npz"
    existing.write_bytes(b"keep me")
    assert main(["label", spec, "--count", "2", "--out", str(existing)]) == 2
    assert "--force" in capsys.readouterr().err and existing.read_bytes() == b"keep me"
    assert main(["label", spec, "--count", "2", "--out", str(tmp_path)]) == 2
    assert "folder" in capsys.readouterr().err
    for wrong in ("x.txt", "x", "x.npz.tmp"):
        assert main(["label", spec, "--count", "2", "--out", str(tmp_path / wrong), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pin-env: error: --out") and ".npz" in err[0], err
        assert not (tmp_path / wrong).exists()


def test_loads_into_torch(tmp_path):
    torch = pytest.importorskip("torch")
    path = write_labels(tmp_path / "d.npz", label_scenarios(SPEC, 4, seed=1))
    with np.load(path) as f:
        speeds = torch.from_numpy(f["speeds"])
        mask = ~torch.isnan(speeds)
        best = torch.where(mask, speeds, torch.inf).flatten(1).argmin(1)
    assert speeds.shape == (4, 7, 2) and best.shape == (4,) and bool(mask.any(dim=(1, 2)).all())


def test_labels_do_not_depend_on_the_count():
    """Scenario i gets the same labels bit for bit whatever else is labelled with it (batched kernels)."""
    many = label_scenarios(SPEC, 9, seed=4)
    for count in (1, 4):
        few = label_scenarios(SPEC, count, seed=4)
        np.testing.assert_array_equal(few["speeds"], many["speeds"][:count])


@pytest.mark.parametrize(
    "spec",
    [
        SPEC,
        GENERAL,
        {"family": "erdos_renyi", "num_nodes": [3, 8], "num_topologies": 2, "gains": [0.0, 4.0]},
        {"family": "ring", "num_nodes": 5, "period": 1e-6},  # tiny T: every candidate declined by the kernel
    ],
    ids=["identity", "general-coupling", "mixed-sizes", "declined"],
)
def test_labels_are_rank_many_value_for_value(spec):
    """The stacked path from the generated arrays gives exactly rank_many's numbers on the scenarios."""
    from pin_env.core.ranking import rank_many

    data = label_scenarios(spec, 7, seed=9)
    scenarios = [labelled_scenario(spec, 9, i) for i in range(7)]
    expected = rank_many([(sc.system, sc.period, sc.gains) for sc in scenarios])
    for c, b in enumerate(expected):
        np.testing.assert_array_equal(data["speeds"][c, : b.shape[0]], b)
