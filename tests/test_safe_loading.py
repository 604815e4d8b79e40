"""Loading is safe by default (issue 18, item 3): no eval of YAML policy_kwargs, latest.json confined to
its folder, one warning for pickled files from outside the checkout."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
import torch.nn as nn
import yaml

import pin_env.agents.loading
from pin_env.policies import scorer as policies
from training.checkpoints import latest_checkpoint
from training.train import main, parse_policy_kwargs

ROOT = Path(__file__).resolve().parents[1]
PAYLOADS = [
    "().__class__.__base__.__subclasses__()",
    "dict(x=__import__('os').system('touch {marker}'))",
    "[c for c in ().__class__.__bases__]",
    "dict(a=nn.Module.__subclasses__())",
    "dict(a=nn.ReLU.__init__.__globals__)",
    "dict(a=policies.np)",
    "dict(**{{'a': 1}})",
    "(lambda: 0)()",
    "dict(a=1 + 2)",
    "open('{marker}', 'w')",
    "[" * 100 + "]" * 100,
    "dict(a=",
]


def test_shipped_yaml_strings_parse_as_eval_would_have():
    """The grammar reads every policy_kwargs string the project ships exactly as eval() read it."""
    seen = 0
    for file in sorted((ROOT / "training" / "hyperparams").glob("*.yml")):
        for section in (yaml.safe_load(file.read_text()) or {}).values():
            text = section.get("policy_kwargs") if isinstance(section, dict) else None
            if isinstance(text, str):
                seen += 1
                reference = eval(text, {"__builtins__": {}}, {"dict": dict, "nn": nn, "policies": policies})  # noqa: S307
                assert parse_policy_kwargs(text) == reference, (file, text)
    assert seen >= 4
    assert parse_policy_kwargs("dict(activation_fn=nn.Tanh, net_arch=[64, -1.5], x=(1, 'a'), y={'k': None})") == {
        "activation_fn": nn.Tanh,
        "net_arch": [64, -1.5],
        "x": (1, "a"),
        "y": {"k": None},
    }


@pytest.mark.parametrize("payload", PAYLOADS)
def test_payloads_are_refused_by_the_grammar(payload, tmp_path):
    marker = tmp_path / "pwned"
    with pytest.raises(ValueError, match="policy_kwargs"):
        parse_policy_kwargs(payload.format(marker=marker))
    assert not marker.exists()


def test_train_cli_refuses_a_payload_in_the_conf_file(tmp_path, capsys):
    marker = tmp_path / "pwned"
    conf = tmp_path / "evil.yml"
    conf.write_text(
        yaml.safe_dump(
            {
                "default": {
                    "policy": "MlpPolicy",
                    "policy_kwargs": f"dict(net_arch=[().__class__.__base__.__subclasses__(), open('{marker}', 'w')])",
                }
            }
        )
    )
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "--algo",
                "ppo",
                "--conf-file",
                str(conf),
                "--timesteps",
                "0",
                "--out",
                str(tmp_path / "run"),
                "--no-progress",
            ]
        )
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "policy_kwargs" in err[0]
    assert not marker.exists()


@pytest.mark.parametrize("name", ["/etc/passwd", "../model_1.zip", "sub/model_1.zip", "..", "", 5, None])
def test_latest_json_may_name_only_files_in_its_own_folder(tmp_path, name):
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    (folder / "model_1.zip").write_bytes(b"PK")
    (tmp_path / "model_1.zip").write_bytes(b"PK")
    (folder / "sub").mkdir()
    (folder / "sub" / "model_1.zip").write_bytes(b"PK")
    (folder / "latest.json").write_text(json.dumps({"timesteps": 1, "model": name}))
    with pytest.raises(ValueError, match="latest.json"):
        latest_checkpoint(folder)
    (folder / "latest.json").write_text(json.dumps({"timesteps": 1, "model": "model_1.zip", "vecnormalize": name}))
    with pytest.raises(ValueError, match="latest.json"):
        latest_checkpoint(folder)
    (folder / "latest.json").write_text(json.dumps({"timesteps": 1, "model": "model_1.zip"}))
    assert latest_checkpoint(folder)["model"] == str(folder / "model_1.zip")


def test_resume_from_a_crafted_latest_json_exits_2(tmp_path, capsys):
    folder = tmp_path / "run" / "checkpoints"
    folder.mkdir(parents=True)
    (folder / "latest.json").write_text(json.dumps({"timesteps": 1, "model": str(tmp_path / "evil.zip")}))
    with pytest.raises(SystemExit) as exc:
        main(["--algo", "ppo", "--timesteps", "0", "--out", str(tmp_path / "run"), "--resume", "--no-progress"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "latest.json" in err[0]


def test_loading_from_outside_the_checkout_warns_once(tmp_path, monkeypatch):
    class Loader:
        @staticmethod
        def load(path, **kwargs):
            return path

    monkeypatch.setattr(pin_env.agents.loading, "_warned", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pin_env.agents.loading.load_model(Loader, ROOT / "training" / "models" / "x" / "model.zip")  # the project's own
        assert not caught
        pin_env.agents.loading.load_model(Loader, tmp_path / "model.zip")
        pin_env.agents.loading.load_model(Loader, tmp_path / "other.zip")
    assert [w.category for w in caught] == [pin_env.agents.loading.UntrustedFileWarning]
    assert "trust" in str(caught[0].message)


def test_trusted_input_only_is_documented():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "trusted input only" in readme.lower() and "vecnormalize.pkl" in readme
    for module in (
        pin_env.agents.loading,
        __import__("training.checkpoints").checkpoints,
        __import__("training.train").train,
    ):
        assert "trusted input only" in module.__doc__.lower()
