"""Atomic checkpoints for SB3 training runs, and resuming from the last one.

A checkpoint is written to a temporary file in the same folder, flushed to disk and
renamed over its final name (``os.replace`` is atomic on POSIX), then ``latest.json``
is replaced the same way. A run killed at any moment leaves either the previous
checkpoint or the new one, never a truncated file; ``--resume`` reads ``latest.json``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

LATEST = "latest.json"


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp_path)`` then atomically move the finished file to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write_text(path: Path, text: str) -> None:
    """Atomically write a text file."""

    def write(tmp: str) -> None:
        Path(tmp).write_text(text, encoding="utf-8")

    atomic_write(path, write)


def save_checkpoint(model: BaseAlgorithm, folder: Path, keep: int = 2) -> dict[str, Any]:
    """Save model (+ VecNormalize statistics, + replay buffer) atomically; update ``latest.json``."""
    folder = Path(folder)
    steps = int(model.num_timesteps)
    record: dict[str, Any] = {"timesteps": steps, "model": f"model_{steps}.zip"}
    # SB3 appends ".zip" to paths without it, so give the temporary file that suffix
    atomic_write(folder / record["model"], lambda tmp: model.save(tmp))
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        record["vecnormalize"] = f"vecnormalize_{steps}.pkl"
        atomic_write(folder / record["vecnormalize"], lambda tmp: vecnorm.save(tmp))
    if getattr(model, "replay_buffer", None) is not None:
        record["replay_buffer"] = f"replay_buffer_{steps}.pkl"
        atomic_write(folder / record["replay_buffer"], lambda tmp: model.save_replay_buffer(tmp))
    atomic_write_text(folder / LATEST, json.dumps(record, indent=2) + "\n")
    _prune(folder, keep)
    return record


def _prune(folder: Path, keep: int) -> None:
    """Delete all but the ``keep`` newest checkpoints (the one in latest.json always stays)."""
    steps = sorted({int(p.stem.split("_")[-1]) for p in folder.glob("model_*.zip")})
    for old in steps[:-keep] if keep > 0 else []:
        for pattern in (f"model_{old}.zip", f"vecnormalize_{old}.pkl", f"replay_buffer_{old}.pkl"):
            path = folder / pattern
            if path.exists():
                path.unlink()


def latest_checkpoint(folder: Path) -> dict[str, Any] | None:
    """The record of the last complete checkpoint in ``folder`` (paths made absolute), or None."""
    path = Path(folder) / LATEST
    if not path.exists():
        return None
    record = json.loads(path.read_text(encoding="utf-8"))
    for key in ("model", "vecnormalize", "replay_buffer"):
        if key in record:
            record[key] = str(Path(folder) / record[key])
    return record


class AtomicCheckpointCallback(BaseCallback):
    """Every ``save_freq`` environment steps (summed over the vector env), save a checkpoint."""

    def __init__(self, save_freq: int, folder: Path, keep: int = 2, verbose: int = 0):
        super().__init__(verbose)
        self.save_freq = max(1, int(save_freq))
        self.folder = Path(folder)
        self.keep = keep
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next:
            record = save_checkpoint(self.model, self.folder, self.keep)
            self._next = (self.model.num_timesteps // self.save_freq + 1) * self.save_freq
            if self.verbose:
                print(f"checkpoint at {record['timesteps']} steps")
        return True

    def _on_training_end(self) -> None:
        save_checkpoint(self.model, self.folder, self.keep)
