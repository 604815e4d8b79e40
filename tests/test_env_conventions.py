"""The conventions RL clients rely on (issue 14): the documented info spec, masks Gymnasium's sampler
takes, same-step autoreset, TorchRL, "did you mean" for unknown arguments, n_jobs."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pin_env  # noqa: F401  (registers the environments)
from pin_env.core import parallel
from pin_env.envs.common import info_pinning
from pin_env.errors import PinEnvError, UnknownArgumentError, ValidationError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "environments.md"
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": [5, 8],
    "num_topologies": 2,
    "edge_prob": 0.4,
    "period": 3.0,
    "gains": [1.0, 5.0],
}
ENVS = [
    ("pin_env/Pinning-v0", {}),
    ("pin_env/Pinning-v0", {"action_format": "discrete"}),
    ("pin_env/PinningBudget-v0", {"k": 3}),
    ("pin_env/PinningContinuous-v0", {}),
]


def doc_example(marker: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOCS.read_text(), flags=re.S)
    found = [b for b in blocks if b.startswith(f"# example: {marker}\n")]
    assert len(found) == 1, f"docs/environments.md should hold one '# example: {marker}' block"
    return found[0]


def documented_info() -> dict[str, str]:
    """key -> the dtype column of the Info table in docs/environments.md."""
    section = DOCS.read_text().split("\n## Info\n", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("| `") and len(cells) == 3:
            for key in re.findall(r"`([a-z_]+)`", cells[0]):
                rows[key] = cells[1]
    return rows


@pytest.mark.parametrize(("env_id", "kwargs"), ENVS)
@pytest.mark.parametrize("oracle", [False, True])
def test_info_has_the_documented_fixed_keys_and_numpy_values(env_id, kwargs, oracle):
    documented = documented_info()
    env = gym.make(env_id, scenario=SPEC, max_nodes=9, oracle_in_info=oracle, **kwargs)
    K = kwargs.get("k", 1)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        infos = [info]
        done = False
        while not done:
            mask = info.get("action_mask")
            action = env.action_space.sample(mask=mask) if mask is not None else env.action_space.sample()
            _, _, terminated, truncated, info = env.step(action)
            infos.append(info)
            done = terminated or truncated
        keys = set(infos[0])
        assert all(set(i) == keys for i in infos), "the same keys at reset and every step"
        assert keys <= set(documented), keys - set(documented)
        assert ("oracle_speed" in keys) == oracle and ("action_mask" in keys) != env_id.endswith("Continuous-v0")
        for i in infos:
            for key, value in i.items():
                parts = value if isinstance(value, tuple) else (value,)
                for part in parts:
                    assert isinstance(part, (np.ndarray, np.generic)), (key, type(part))
                    assert part.dtype.name in documented[key], (key, part.dtype, documented[key])
            assert i["nodes"].shape == i["gains"].shape == (K,) and i["node_mask"].shape == (9,)
            assert i["num_nodes"] == i["node_mask"].sum()
            assert i["synchronizes"] == (i["speed"] < 0)
        assert info_pinning(infos[0]).nodes == ()  # nothing pinned at reset
        assert np.all(infos[0]["nodes"] == -1) and infos[0]["speed"] == env.unwrapped._entry.unpinned_speed


def test_multidiscrete_info_mask_is_what_the_sampler_takes():
    env = gym.make("pin_env/Pinning-v0", scenario=SPEC, max_nodes=9)
    env.action_space.seed(0)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        node_mask, gain_mask = info["action_mask"]
        flat = env.unwrapped.action_masks()  # MaskablePPO: one flat bool array
        assert flat.dtype == bool and np.array_equal(flat, np.concatenate([node_mask, gain_mask]).astype(bool))
        nodes = {int(env.action_space.sample(mask=info["action_mask"])[0]) for _ in range(60)}
        assert nodes <= set(range(int(info["num_nodes"]))) and len(nodes) > 1


def test_same_step_autoreset_example_runs():
    exec(compile(doc_example("same-step"), str(DOCS), "exec"), {})


def test_torchrl_example_runs():
    pytest.importorskip("torchrl")
    exec(compile(doc_example("torchrl"), str(DOCS), "exec"), {})


@pytest.mark.parametrize(
    ("env_id", "typo", "meant"),
    [
        ("pin_env/Pinning-v0", "pool_sise", "pool_size"),
        ("pin_env/PinningBudget-v0", "n_job", "n_jobs"),
        ("pin_env/PinningContinuous-v0", "gain_rnge", "gain_range"),
    ],
)
def test_unknown_arguments_suggest_the_closest(env_id, typo, meant):
    expected = f"{typo}: got an unexpected keyword argument '{typo}'.*did you mean '{meant}'"
    with pytest.raises(UnknownArgumentError, match=expected):
        gym.make(env_id, **{typo: 1})
    with pytest.raises(TypeError):  # still what Python raises for an unknown keyword
        gym.make(env_id, **{typo: 1})
    with pytest.raises(ValidationError, match="zzz: got an unexpected keyword argument 'zzz'") as err:
        gym.make(env_id, zzz=1)
    assert "did you mean" not in str(err.value)


def test_multi_agent_arguments_and_id():
    pytest.importorskip("pettingzoo")
    from pin_env.envs.multi_pinning import parallel_env

    with pytest.raises(UnknownArgumentError, match="did you mean 'num_controllers'"):
        parallel_env(num_controler=2)
    with pytest.raises(
        PinEnvError,
        match=r'PettingZoo environment.*pettingzoo\.make\("parallel", '
        r'"pin_env/multi_pinning-v0"',
    ):
        gym.make("pin_env:pin_env/multi_pinning-v0")


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "2"])
def test_n_jobs_is_checked(bad):
    with pytest.raises(ValidationError, match="n_jobs"):
        gym.make("pin_env/Pinning-v0", n_jobs=bad)


def test_n_jobs_gives_the_same_tables_and_close_stops_the_workers():
    spec = dict(SPEC, num_nodes=12)
    serial = gym.make("pin_env/PinningBudget-v0", scenario=spec, k=2, pool_size=2).unwrapped
    pooled = gym.make("pin_env/PinningBudget-v0", scenario=spec, k=2, pool_size=2, n_jobs=2).unwrapped
    for seed in range(2):
        serial.reset(seed=seed)
        pooled.reset(seed=seed)
        assert serial._entry.tables["sets"] == pooled._entry.tables["sets"]  # bit-identical
    assert parallel.running_workers() == 2
    pooled.close()
    assert parallel.running_workers() == 0
