"""RLlib PPO (new API stack) on both envs: one short iteration each, a checkpoint, --resume, the oracle evaluation.

Runs only in .venv-rllib (``bash scripts/setup.sh --rllib``; scripts/test.sh builds it and runs this
directory there). Each run is a subprocess with its own local Ray (2 CPUs) in its own session; none of
its processes may outlive it.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from tests.process_marks import wait_gone

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "--num-env-runners",
    "1",
    "--batch-size",
    "64",
    "--minibatch-size",
    "32",
    "--epochs",
    "1",
    "--eval-episodes",
    "4",
]


def _train(*args: str) -> subprocess.CompletedProcess:
    mark = uuid.uuid4().hex
    env = dict(os.environ, PIN_ENV_TEST_MARK=mark, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    env.pop("RAY_ADDRESS", None)
    out = subprocess.run(
        [sys.executable, "-m", "training.rllib", *args, *SMALL],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
        start_new_session=True,
    )
    assert wait_gone(mark) == [], "Ray processes outlived training.rllib"
    return out


def _eval_rows(run: Path) -> list[dict]:
    with open(run / "eval.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("env_id", ["pin_env/Pinning-v0", "pin_env/multi_pinning-v0"])
def test_ppo_trains_checkpoints_and_evaluates(env_id, tmp_path):
    run = tmp_path / "run"
    done = _train("--env", env_id, "--iterations", "1", "--out", str(run))
    assert done.returncode == 0, done.stderr[-3000:]
    assert (run / "checkpoint" / "rllib_checkpoint.json").is_file()
    assert json.loads((run / "progress.json").read_text())["iterations"] == 1
    rows = _eval_rows(run)
    assert len(rows) == 1 and int(rows[0]["episodes"]) == 4
    assert 0.0 <= float(rows[0]["top1"]) <= 1.0 and float(rows[0]["regret"]) >= 0.0  # b ≥ b*: the oracle is best
    if env_id == "pin_env/multi_pinning-v0":  # resume: one more iteration from the checkpoint
        again = _train("--env", env_id, "--iterations", "2", "--out", str(run), "--resume")
        assert again.returncode == 0, again.stderr[-3000:]
        assert "resumed from" in again.stdout
        progress = json.loads((run / "progress.json").read_text())
        assert progress["iterations"] == 2 and progress["env_steps"] >= 128
        assert [int(r["timesteps"]) for r in _eval_rows(run)] == [64, progress["env_steps"]]


def test_bad_input_is_one_line_and_status_2(tmp_path):
    done = _train("--env", "pin_env/Pinning-v0", "--iterations", "1", "--out", str(tmp_path / "x"), "--resume")
    assert done.returncode == 2 and "no checkpoint" in done.stderr
    done = _train(
        "--env", "pin_env/Pinning-v0", "--iterations", "1", "--out", str(tmp_path / "y"), "--ray-address", "127.0.0.1:1"
    )
    assert done.returncode == 2 and "--ray-address '127.0.0.1:1'" in done.stderr.strip().splitlines()[-1]
