"""training.validate: validation seeds apart from the test seeds, labels reused, top-1 against an independent count."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th

from pin_env.core.ranking import rank_pinnings
from pin_env.errors import ValidationError
from pin_env.evaluation.metrics import agrees
from pin_env.policies import batch_from_systems
from pin_env.policies.agent import save_model
from pin_env.policies.network import NetConfig, SwitchingGraphNet, predict_scores
from pin_env.scenarios.generate import generate_scenario

TINY_SET = {"family": "erdos_renyi", "num_nodes": 5, "num_topologies": 2, "edge_prob": 0.5, "gains": [1.0, 5.0]}


def test_validation_seeds_follow_eval_sets_and_avoid_test_and_training_seeds():
    from training import gnn_report, validate
    from training.gnn_sets import EVAL_SETS

    seeds = validate.validation_seeds()
    assert list(seeds) == list(EVAL_SETS) and list(seeds.values()) == list(range(7001, 7001 + len(EVAL_SETS)))
    assert not set(seeds.values()) & {seed for _, _, _, seed, _ in gnn_report.PLAN}
    assert validate.set_count("er-n50", 300, 400) == 400 and validate.set_count("p3", 300, 400) == 300


def test_validate_labels_once_and_scores_like_an_independent_count(tmp_path, monkeypatch, capsys):
    from training import gnn_sets, label, validate

    monkeypatch.setattr(gnn_sets, "EVAL_SETS", {"tiny": TINY_SET})
    th.manual_seed(4)
    net = SwitchingGraphNet(NetConfig(hidden=8, candidate_hidden=4)).eval()
    save_model(tmp_path / "m.pt", net, {"rotations": 1})
    argv = ["--model", str(tmp_path / "m.pt"), "--sets", "tiny", "--count", "12", "--labels", str(tmp_path / "val")]
    argv += ["--workers", "1", "--json", str(tmp_path / "out.json")]
    assert validate.main(argv) == 0
    assert json.loads((tmp_path / "val" / "tiny" / "spec.json").read_text())["seed"] == 7001
    # independent: draw scenario i with default_rng([7001, i]), rank exactly, pick the network's argmax
    scs = [generate_scenario(TINY_SET, np.random.default_rng([7001, i])) for i in range(12)]
    scores = predict_scores(
        net, batch_from_systems([s.system for s in scs], [s.period for s in scs], [s.gains for s in scs])
    )
    hits = 0
    for sc, sco in zip(scs, scores, strict=True):
        b = rank_pinnings(sc.system, sc.period, sc.gains, n_jobs=1).speeds.astype(np.float32)  # as in a batch
        pick = np.unravel_index(np.argmax(sco[: b.shape[0], : b.shape[1]]), b.shape)
        hits += bool(agrees(b[pick], b.min()))
    got = json.loads((tmp_path / "out.json").read_text())["results"][str(tmp_path / "m.pt")]["tiny"]
    assert got["scenarios"] == 12 and got["top1"] == pytest.approx(hits / 12)
    assert 0 < hits < 12  # a count that can disagree
    # a second call reuses the cached labels (no labelling): the labeller is not called
    monkeypatch.setattr(label, "main", lambda argv: pytest.fail("relabelled"))
    assert validate.main(argv[:-2]) == 0
    assert "tiny" in capsys.readouterr().out


def test_validate_bad_input(tmp_path, monkeypatch, capsys):
    from training import gnn_sets, validate

    with pytest.raises(SystemExit) as exc:
        validate.main(["--model", "x.pt", "--sets", "nope"])
    assert exc.value.code == 2 and "--sets" in capsys.readouterr().err
    assert validate.main(["--model", str(tmp_path / "missing.pt"), "--sets", "p3"]) == 2
    assert "--model" in capsys.readouterr().err
    # a repeated --model adds to the list (it kept only the last one): the missing first model is named
    assert validate.main(["--model", str(tmp_path / "missing.pt"), "--model", "gnn-mixed", "--sets", "p3"]) == 2
    assert "missing.pt" in capsys.readouterr().err
    assert validate.main(["--model", "gnn-mixed", "--sets", "p3", "--json", str(tmp_path / "no" / "out.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("validate: error: --json"), err
    for bad, option in (
        (["--model", ","], "--model"),
        (["--model", "gnn-mixed", "--threads", "0"], "--threads"),
        (["--model", "gnn-mixed", "--rotations", "0"], "--rotations"),
        (["--model", "gnn-mixed", "--large-count", "0"], "--large-count"),
        (["--model", "gnn-mixed", "--workers", "-1"], "--workers"),
    ):
        with pytest.raises(SystemExit) as exc:
            validate.main(bad)
        err = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(err) == 1 and err[0].startswith(f"validate: error: {option}"), err
    monkeypatch.setattr(gnn_sets, "EVAL_SETS", {"tiny": TINY_SET})
    folder = tmp_path / "val" / "tiny"
    folder.mkdir(parents=True)
    (folder / "spec.json").write_text(json.dumps({"spec": TINY_SET, "seed": 5}))
    with pytest.raises(ValidationError, match="another spec or seed"):
        validate.ensure_labels("tiny", 4, tmp_path / "val", 1)
    capsys.readouterr()
    argv = ["--model", str(tmp_path / "m.pt"), "--sets", "tiny", "--labels", str(tmp_path / "val"), "--workers", "1"]
    save_model(tmp_path / "m.pt", SwitchingGraphNet(NetConfig(hidden=8, candidate_hidden=4)).eval(), {"rotations": 1})
    assert validate.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("validate: error: --labels") and "another spec or seed" in err[0]
    with pytest.raises(SystemExit) as exc:
        validate.main(argv + ["--count", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and err[0].startswith("validate: error: --count"), err
