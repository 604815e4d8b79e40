"""Hostile files and arguments (issue 18, items 5, 6, 8, 9): exit status 2 and one line naming the field."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from pin_env.cli import main as cli_main
from pin_env.core.system import SwitchedSystem
from pin_env.errors import PinEnvError, ValidationError
from pin_env.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = json.loads(json.dumps(load_scenario("paper-system-1").to_dict()))


def _run(capsys, argv):
    status = cli_main(argv)
    out = capsys.readouterr()
    return status, out.out, out.err.strip().splitlines()


def _file(tmp_path, text: str, name: str = "s.json") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    return str(path)


def _variant(**changes) -> str:
    data = dict(PAPER)
    data.update(changes)
    return json.dumps(data)


BAD_FILES = {
    "huge int r": (json.dumps(PAPER).replace('"r": 1', '"r": 1' + "0" * 400), "r"),
    "5000-digit int": (json.dumps(PAPER).replace('"r": 1', '"r": ' + "1" * 5000), "r"),
    "deep nesting": ("[" * 100_000 + "]" * 100_000, "nested"),
    "scalar dwell": (_variant(dwell=0.5), "dwell"),
    "2-D dwell": (_variant(dwell=[[0.25, 0.25], [0.25, 0.25]]), "dwell"),
    "duplicate key": (json.dumps(PAPER)[:-1] + ', "r": 2.0}', "'r'"),
    "numeric string": (_variant(r="1.0"), "r"),
    "boolean in a matrix": (_variant(A=[[True, 0.304], [-0.544, 0.112]]), "A"),
    "dict as gains": (_variant(gains={"a": 5.0}), "gains"),
    "too many gains": (_variant(gains=[1.0] * 20_000), "gains"),
    "huge int in adjacency": (_variant(adjacency=[[[0, 10**400], [0, 0]]], dwell=[1.0]), "adjacency"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_scenario_files_exit_2_naming_the_field(case, tmp_path, capsys):
    text, field = BAD_FILES[case]
    status, _, err = _run(capsys, ["rank", _file(tmp_path, text)])
    assert status == 2 and len(err) == 1, err
    assert field in err[0] and "Traceback" not in err[0]


def test_surrogates_in_the_name(tmp_path, capsys):
    text = json.dumps(dict(PAPER, name="x\ud800"))  # json escapes it: "x\\ud800"
    status, _, err = _run(capsys, ["rank", _file(tmp_path, text)])
    assert status == 2 and len(err) == 1 and "name" in err[0]


def test_control_characters_in_the_name_are_escaped(tmp_path, capsys):
    text = json.dumps(dict(PAPER, name="evil\x1b[31mred\u202e"))
    status, out, _ = _run(capsys, ["rank", _file(tmp_path, text)])
    assert status == 0
    assert "\x1b" not in out and "\u202e" not in out and "evil\\x1b[31mred\\u202e" in out


@pytest.mark.parametrize(
    "argv, field",
    [
        (["sweep", "paper-system-1", "--periods", "1:2:10000000000000"], "periods count"),
        (["simulate", "paper-system-1", "--node", "1", "--samples", "10000000000000"], "--samples"),
        (["simulate", "paper-system-1", "--node", "0", "--t-end", "1e5"], "t_end"),
        (["rank", "paper-system-1", "--period", "1e-320"], "period"),
    ],
)
def test_huge_counts_and_overflowing_simulations(argv, field, capsys):
    status, out, err = _run(capsys, argv)
    assert status == 2 and len(err) == 1 and field in err[0], err
    assert "nan" not in out


def test_json_output_is_strict_json(capsys):
    status, out, _ = _run(capsys, ["rank", "paper-system-1", "--period", "1e4", "--json"])
    assert status == 0 and "Infinity" not in out and "NaN" not in out
    data = json.loads(out)
    assert any(c["spectral_radius"] is None for c in data["candidates"])  # rho(R) = e^880 is not a double
    assert all(math.isfinite(c["speed"]) for c in data["candidates"])


def test_no_warning_lines_before_an_error(tmp_path, capsys):
    """A scenario without a spanning tree warns; with a bad period the error line is all that is printed."""
    text = _variant(adjacency=[np.zeros((4, 4)).tolist()] * 4)
    status, _, err = _run(capsys, ["rank", _file(tmp_path, text), "--period", "-1"])
    assert status == 2 and len(err) == 1 and err[0].startswith("pin-env: error:")
    status, _, err = _run(capsys, ["rank", _file(tmp_path, text)])
    assert status == 0 and all(line.startswith("pin-env: warning:") for line in err) and err


def test_python_api_errors_name_the_field():
    with pytest.raises(ValidationError, match="^r: "):
        SwitchedSystem.from_adjacency([[[0, 1], [0, 0]]], [[0.0]], [[1.0]], r=10**400)
    with pytest.raises(ValidationError, match="^A: .*finite"):
        SwitchedSystem.from_adjacency([[[0, 1], [0, 0]]], [[10**5000]], [[1.0]])
    with pytest.raises(ValidationError, match="^dwell"):
        SwitchedSystem.from_adjacency([[[0, 1], [0, 0]]], [[0.0]], [[1.0]], dwell=1.0)
    with pytest.raises(ValidationError, match="^coupling"):
        SwitchedSystem.from_adjacency([[[0, 1], [0, 0]]], [[0.0]], [[np.True_]])


def test_budget_env_counts_subsets_before_listing_them():
    """N = 64, k = 8: 5e9 subsets are never listed (MemoryError before issue 18)."""
    env = gym.make("pin_env/PinningBudget-v0", scenario={"family": "erdos_renyi", "num_nodes": 64}, k=8)
    env.reset(seed=0)
    _, reward, *_ = env.step(0)
    assert math.isfinite(reward)


@pytest.mark.parametrize(
    "env_id, kwargs, field",
    [
        ("pin_env/PinningContinuous-v0", {"gain_levels": 10**9}, "gain_levels"),
        ("pin_env/PinningContinuous-v0", {"oracle_grid": 10**12}, "oracle_grid"),
        ("pin_env/PinningContinuous-v0", {"gain_levels": 10**5000}, "gain_levels"),
    ],
)
def test_env_size_limits(env_id, kwargs, field):
    with pytest.raises(ValidationError, match=f"^{field}"):
        gym.make(env_id, **kwargs)


def test_multi_pinning_controller_limit():
    from pin_env.envs.multi_pinning import parallel_env

    with pytest.raises(ValidationError, match="^num_controllers"):
        parallel_env(num_controllers=10**6)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A tiny finished training run (model.zip + run.json) to break in various ways."""
    from training.train import main

    out = tmp_path_factory.mktemp("runs") / "ok"
    kwargs = json.dumps(
        {
            "scenario": {
                "family": "erdos_renyi",
                "num_nodes": 5,
                "num_topologies": 2,
                "period": {"uniform": [0.5, 4.0]},
                "gains": [1.0, 5.0],
            },
            "pool_size": 2,
        }
    )
    assert (
        main(
            [
                "--algo",
                "ppo",
                "--env-kwargs",
                kwargs,
                "--timesteps",
                "0",
                "--out",
                str(out),
                "--eval-freq",
                "0",
                "--no-progress",
            ]
        )
        == 0
    )
    return out


@pytest.mark.parametrize(
    "damage, field",
    [
        ("truncated zip", "policy"),
        ("garbage vecnormalize.pkl", "vecnormalize"),
        ("unknown env id", "policy"),
        ("env_kwargs a list", "policy"),
    ],
)
def test_evaluate_with_a_broken_run_folder(damage, field, run_folder, tmp_path, capsys):
    folder = tmp_path / "run"
    shutil.copytree(run_folder, folder)
    run = json.loads((folder / "run.json").read_text())
    if damage == "truncated zip":
        (folder / "model.zip").write_bytes((folder / "model.zip").read_bytes()[:1000])
    elif damage == "garbage vecnormalize.pkl":
        (folder / "vecnormalize.pkl").write_bytes(b"garbage")
    elif damage == "unknown env id":
        (folder / "run.json").write_text(json.dumps(dict(run, env="pin_env/Nope-v0")))
    else:
        (folder / "run.json").write_text(json.dumps(dict(run, env_kwargs=[1, 2])))
    status, _, err = _run(
        capsys,
        [
            "evaluate",
            "--policy",
            f"x={folder}",
            "--count",
            "2",
            "--no-plots",
            "--no-progress",
            "--out",
            str(tmp_path / "ev"),
        ],
    )
    assert status == 2 and len(err) == 1 and err[0].startswith(f"pin-env: error: {field}"), err


def test_pin_env_error_for_nan_free_simulation():
    from pin_env.core.simulate import simulate_errors
    from pin_env.core.system import Pinning

    system = load_scenario("paper-system-1").system
    with pytest.raises(PinEnvError, match="overflows"):
        simulate_errors(system, Pinning.single(0, 5.0), 6.0, np.linspace(0, 1e5, 11))
