"""training/train.py never gets stuck and never loses what it wrote: SIGKILL at random points, then --resume.

After every kill: latest.json names complete checkpoints inside its folder, eval.csv parses with
strictly increasing steps, no truncated model. After the last resume: exactly one eval.csv row per
evaluation step, in order; the final model at the requested steps; no temporary files left; run.json's
time is the sum over every session. Also: resume of a finished run and --timesteps 0 (issue 18).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SPEC = {
    "family": "erdos_renyi",
    "num_nodes": 5,
    "num_topologies": 2,
    "edge_prob": 0.5,
    "period": {"uniform": [0.5, 4.0]},
    "gains": [1.0, 5.0],
}
TOTAL, CKPT, EVAL = 3072, 512, 256


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def _cmd(out: Path, timesteps: int = TOTAL) -> list[str]:
    return [
        sys.executable,
        "-m",
        "training.train",
        "--algo",
        "ppo",
        "--env-kwargs",
        json.dumps({"scenario": SPEC, "pool_size": 4}),
        "--timesteps",
        str(timesteps),
        "--seed",
        "0",
        "--out",
        str(out),
        "--checkpoint-freq",
        str(CKPT),
        "--eval-freq",
        str(EVAL),
        "--eval-episodes",
        "2",
        "--no-progress",
        "--resume",
    ]


def _eval_steps(out: Path) -> list[int]:
    path = out / "eval.csv"
    if not path.exists():
        return []
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:  # every row complete
        assert all(row[k] not in (None, "") for k in ("timesteps", "top1", "regret", "wall_time")), row
    return [int(r["timesteps"]) for r in rows]


def _temporaries(out: Path) -> list[Path]:
    return [p for folder in (out, out / "checkpoints") if folder.exists() for p in folder.glob(".*.tmp*")]


def _model_steps(path: Path) -> int:
    from stable_baselines3 import PPO

    return int(PPO.load(path, device="cpu").num_timesteps)


@pytest.mark.slow
def test_random_kills_then_resume(tmp_path):
    out = tmp_path / "run"
    rng = np.random.default_rng(20241215)
    started = 0
    for _ in range(4):
        began = time.time()
        proc = subprocess.Popen(_cmd(out), cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        started += 1
        if rng.random() < 0.2:  # during start-up
            time.sleep(float(rng.uniform(0.5, 3.0)))
        else:  # during training: once this session's clock has started
            clock = out / "sessions.json"
            deadline = time.monotonic() + 30
            while (
                (not clock.exists() or clock.stat().st_mtime < began)
                and time.monotonic() < deadline
                and proc.poll() is None
            ):
                time.sleep(0.02)
            time.sleep(float(rng.uniform(0.0, 1.5)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        steps = _eval_steps(out)
        assert steps == sorted(set(steps)), steps  # in order, no duplicates
        latest = out / "checkpoints" / "latest.json"
        if latest.exists():
            record = json.loads(latest.read_text())
            assert _model_steps(out / "checkpoints" / record["model"]) == record["timesteps"]
        if (out / "model.zip").exists():
            assert _model_steps(out / "model.zip") > 0
    done = subprocess.run(_cmd(out), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    expected = list(range(EVAL, TOTAL + 1, EVAL))
    assert _eval_steps(out) == expected
    assert _model_steps(out / "model.zip") == TOTAL
    assert _temporaries(out) == []
    sessions = json.loads((out / "sessions.json").read_text())
    info = json.loads((out / "run.json").read_text())
    assert 2 <= len(sessions) <= started + 1 and info["sessions"] == len(sessions)
    assert info["train_seconds_total"] == pytest.approx(sum(s["train_seconds"] for s in sessions), abs=0.06)
    assert info["train_seconds_total"] > info["train_seconds_this_session"]
    modes = {(out / name).stat().st_mode & 0o777 for name in ("model.zip", "run.json", "checkpoints/latest.json")}
    assert len(modes) == 1  # checkpoints and models alike: an ordinary file's mode

    # a finished run resumes (nothing left to train): no new row, no error
    again = subprocess.run(_cmd(out), cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert _eval_steps(out) == expected
    assert json.loads((out / "run.json").read_text())["sessions"] == len(sessions) + 1


def test_timesteps_zero_and_a_stale_temporary_file(tmp_path):
    from training.train import main

    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    stale = out / "checkpoints" / ".replay_buffer_64.pkl.abc123.tmp.pkl"
    stale.write_bytes(b"x" * 1000)
    argv = _cmd(out, timesteps=0)[3:]
    assert main(argv) == 0
    assert not stale.exists()
    assert _eval_steps(out) == [0]
    assert main(argv) == 0  # resumed with nothing to do: still one row
    assert _eval_steps(out) == [0]


def test_eval_log_drops_rows_of_lost_work_and_makes_the_missed_evaluation(tmp_path):
    """Kill points simulated on the CSV: rows after the resumed step go, the due row at it comes."""
    from training.callbacks import OracleEvalCallback

    cb = OracleEvalCallback(lambda: None, [0], 128, tmp_path / "eval.csv")
    row = {"top1": 1.0, "regret": 0.0, "median_regret": 0.0, "normalized_regret": 0.0, "episodes": 1, "wall_time": 0.0}
    cb._write([dict(row, timesteps=t) for t in (128, 256, 384)])
    assert cb.resume_at(256) is False  # the row of 256 is there; 384 was lost work
    assert [int(r["timesteps"]) for r in cb.rows()] == [128, 256]
    cb._write([dict(row, timesteps=128)])
    assert cb.resume_at(256) is True  # killed between the checkpoint at 256 and its evaluation
    assert cb.resume_at(200) is False


@pytest.mark.parametrize("out", ["/proc/forbidden/run", "{file}", "{file}/sub"])
def test_bad_out_paths_exit_2_with_one_line(tmp_path, capsys, out):
    from training.train import main

    file = tmp_path / "a-file"
    file.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["--algo", "ppo", "--timesteps", "0", "--out", out.format(file=file), "--no-progress"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("train: error: --out")
