"""The outside contract of ``python -m training.compare`` (issue 13): valid specs run, bad input is one line."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("torch")
from training import compare  # noqa: E402  (torch: the train extra)

RING = json.dumps({"family": "ring", "num_nodes": 4, "num_topologies": 2, "gains": [1.0, 5.0]})


def run(capsys, *args: str) -> tuple[int, list[str]]:
    """Exit status and stderr lines of one ``compare.main`` call."""
    capsys.readouterr()
    try:
        rc = compare.main(list(args))
    except SystemExit as exc:  # argparse
        rc = exc.code
    return rc, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--count", "0"], "--count"),
        (["--count", "-3"], "--count"),
        (["--count", "many"], "--count"),
        (["--seed", "-1"], "--seed"),
        (["--heuristics", "average_system,no_such_rule"], "--heuristics"),
        (["--num-nodes", "1", "--spec", ""], "--num-nodes"),
        (["--plot", "bars.txt"], "--plot"),
    ],
)
def test_bad_options_are_one_line_with_status_2(capsys, args, field):
    rc, err = run(capsys, "--model", "gnn-n10", "--spec", RING, "--count", "2", *args)
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("compare: error:") and field in err[0], err


def test_files_that_are_not_models_are_one_line_naming_the_model(capsys, tmp_path):
    (tmp_path / "garbage.zip").write_bytes(b"PK not a zip")
    (tmp_path / "spec.json").write_text(RING)
    (tmp_path / "empty").mkdir()
    for model in ("garbage.zip", "spec.json", "empty"):
        rc, err = run(capsys, "--model", str(tmp_path / model), "--spec", RING, "--count", "2")
        assert rc == 2 and len(err) == 1 and "--model" in err[0] and "model.zip" in err[0], (model, err)


def test_an_unwritable_json_path_fails_before_the_run(capsys, tmp_path):
    rc, err = run(
        capsys, "--model", "gnn-n10", "--spec", RING, "--count", "2", "--json", str(tmp_path / "no" / "o.json")
    )
    assert rc == 2 and len(err) == 1 and "--json" in err[0], err


@pytest.mark.parametrize("model", ["gnn-n10", "gnn-budget-k2", "gnn-marl-k2"])
def test_two_nodes_with_every_heuristic_keep_the_json_shape(capsys, tmp_path, model):
    """N = 2 (k = 2 models: k = N) with every default heuristic (eigenvector crashed at N = 2)."""
    spec = json.dumps({"family": "ring", "num_nodes": 2, "num_topologies": 3, "directed": False, "gains": [1.0, 5.0]})
    out = tmp_path / "out.json"
    rc, err = run(capsys, "--model", model, "--spec", spec, "--count", "2", "--seed", "3", "--json", str(out))
    assert rc == 0, err
    data = json.loads(out.read_text())
    assert {"spec", "k", "results"} <= set(data) and "policy" in data["results"]
    for row in data["results"].values():
        for key in ("top1", "normalized_regret", "median_normalized_regret"):
            assert math.isfinite(row[key])
