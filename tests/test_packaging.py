"""The wheel boundary: pin_env.agents and pin_env.models mapped from agents/ and training/models/, the shipped
models by name, one agreement formula, the version from package metadata."""

from __future__ import annotations

import doctest
import importlib
import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import tomllib

import pin_env
import pin_env.agents
import pin_env.models
from pin_env.cli import main as cli_main
from pin_env.errors import ValidationError
from pin_env.evaluation import metrics

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_the_package_list_names_every_package_folder():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    mapped = PYPROJECT["tool"]["setuptools"]["package-dir"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "pin_env").rglob("__init__.py")}
    assert found | set(mapped) == listed
    assert mapped == {"pin_env.agents": "agents", "pin_env.models": "training/models"}


def test_the_mapped_packages_resolve_to_their_folders():
    assert Path(pin_env.agents.__file__).parent == ROOT / "agents"
    assert Path(pin_env.models.__file__).parent == ROOT / "training" / "models"
    assert pin_env.models.models_folder() == ROOT / "training" / "models"


def test_the_folder_as_a_top_level_agents_package_fails_clearly():
    """One module identity: ``import agents`` from the checkout's root is an ImportError naming pin_env.agents."""
    code = "import agents"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "ImportError" in proc.stderr and "import pin_env.agents" in proc.stderr


def test_the_version_comes_from_the_package_metadata():
    assert pin_env.__version__ == metadata.version("pin-env") == PYPROJECT["project"]["version"]


def test_the_shipped_models_are_listed_by_name():
    models = pin_env.models.shipped_models()
    assert {"gnn-n10", "gnn-budget-k2", "gnn-marl-k2", "ppo-scorer-n10", "ppo-marl-k2"} <= set(models)
    gnn = models["gnn-n10"]
    assert gnn.path == ROOT / "training" / "models" / "gnn-n10" / "model.pt"
    assert (gnn.kind, gnn.env) == ("graph network", "pin_env/Pinning-v0")
    assert "top-1 0.924" in gnn.summary  # training/models/gnn-n10/run.json: pretrain.final_eval.top1 = 0.9245
    ppo = models["ppo-scorer-n10"]
    assert (ppo.kind, ppo.env) == ("SB3 PPO", "pin_env/Pinning-v0") and "top-1 0.705" in ppo.summary
    assert pin_env.models.resolve_model("gnn-n10") == gnn.path
    assert pin_env.models.resolve_model(ROOT / "README.md") == ROOT / "README.md"  # a path wins
    with pytest.raises(ValidationError, match=r"--policy: got 'nope'; expected a shipped model \(gnn-budget-k2, "):
        pin_env.models.resolve_model("nope", "--policy")


def test_pin_env_models_prints_one_model_a_line_name_first(capsys):
    assert cli_main(["models"]) == 0
    lines = capsys.readouterr().out.splitlines()
    models = pin_env.models.shipped_models()
    assert [line.split()[0] for line in lines] == list(models)
    assert cli_main(["models", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["gnn-n10"]["kind"] == "graph network" and data["gnn-n10"]["path"].endswith("model.pt")


def test_evaluate_takes_a_shipped_name_and_refuses_an_unknown_one(capsys):
    args = ["evaluate", "--suite", "paper-system-1", "--count", "2", "--agents", "oracle", "--no-progress"]
    assert cli_main([*args, "--policy", "gnn-n10"]) == 0
    out = capsys.readouterr().out
    assert "| `gnn-n10` | 2 |" in out and "| `oracle` | 2 | 1.000 |" in out
    assert cli_main([*args, "--policy", "nosuchname"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--policy: got 'nosuchname'" in err
    assert all(name in err for name in pin_env.models.model_names())


def test_make_agent_and_policy_agent_load_shipped_models_by_name():
    from pin_env.agents import GraphNetAgent, PolicyAgent, make_agent
    from pin_env.scenarios import load_scenario

    sc = load_scenario("paper-system-1")
    gnn = make_agent("gnn-n10")
    assert isinstance(gnn, GraphNetAgent) and gnn.name == "gnn-n10"
    assert gnn.select(sc.system, sc.period, sc.gains).nodes[0] in range(4)
    ppo = PolicyAgent.load("ppo-scorer-n10")
    assert ppo.source["path"].endswith("ppo-scorer-n10/model.zip") and ppo.source["env"] == "pin_env/Pinning-v0"
    with pytest.raises(ValidationError, match="agent: got 'nope'"):
        make_agent("nope")


def test_one_agreement_formula():
    b_star = np.array([-0.5, -2.0, 1e-15, 3.0])
    b = b_star + np.array([0.0, 1.9e-9, 5e-10, 3e-8])
    assert metrics.agrees(b, b_star).tolist() == [True, True, True, False]  # slack 1e-9·max(1, |b*|)
    np.testing.assert_allclose(metrics.normalized_regret(b, b_star), (b - b_star) / np.maximum(np.abs(b_star), 1e-12))
    summary = metrics.regret_summary(b, b_star)
    assert summary["top1"] == 0.75 and summary["median_regret"] == pytest.approx(np.median(b - b_star))
    assert metrics.gain_index((1.0, 5.0, 10.0), 10.0 * (1 + 1e-13)) == 2 and metrics.gain_index((1.0,), 1.1) is None
    import training.callbacks
    import training.compare

    assert training.compare.AGREE_RTOL is metrics.AGREE_RTOL == 1e-9
    assert training.callbacks.regret_summary is metrics.regret_summary


@pytest.mark.parametrize("module", ["pin_env.agents.factory", "pin_env.agents.policy", "pin_env.models"])
def test_doctests_of_the_mapped_packages(module):
    """pytest's doctest collection walks the pin_env/ folder; the mapped packages are run here."""
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
