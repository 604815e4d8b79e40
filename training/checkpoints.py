"""Atomic checkpoints for SB3 training runs, and resuming from the last one.

A checkpoint is written to a temporary file in the same folder, flushed to disk and
renamed over its final name (``os.replace`` is atomic on POSIX), then ``latest.json``
is replaced the same way. A run killed at any moment leaves either the previous
checkpoint or the new one, never a truncated file; ``--resume`` reads ``latest.json``.
Temporary files a kill left behind are deleted by :func:`remove_temporaries` (``training/train.py``
calls it when it starts). Files get the permissions of an ordinary file (``0666`` less the umask).

Trusted input only: a checkpoint's ``model_*.zip`` (SB3's format holds cloudpickled Python
objects, and SB3 unpickles them on load), ``vecnormalize_*.pkl`` and ``replay_buffer_*.pkl``
(``pickle``) can run code when loaded. Resume only run folders you wrote yourself.
:func:`latest_checkpoint` accepts only file names inside the checkpoint folder itself, so a
``latest.json`` cannot point the loader anywhere else.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback

from pin_env.checks import short_repr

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


#: Temporary files of :func:`atomic_write` are named ``.<final name>.<random>.tmp<suffix>``.
_TEMPORARY_GLOB = ".*.tmp*"


def _file_mode() -> int:
    """0o666 less the process umask: the mode ``open()`` would give a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp_path)`` then atomically move the finished file to ``path``.

    The temporary file sits in the same folder (same file system, so ``os.replace`` is atomic),
    is fsynced before the rename and gets an ordinary file's mode; it is deleted if ``write`` fails.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def remove_temporaries(folder: Path) -> list[Path]:
    """Delete the temporary files of :func:`atomic_write` a killed run left in ``folder``; returns them."""
    folder = Path(folder)
    removed = []
    if folder.is_dir():
        for tmp in folder.glob(_TEMPORARY_GLOB):
            if tmp.is_file():
                tmp.unlink()
                removed.append(tmp)
    return removed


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
    """Return the record of the last complete checkpoint in ``folder`` (paths made absolute), or None.

    Every file ``latest.json`` names must be a plain file name inside ``folder`` (no ``/``,
    no ``..``, not absolute) that exists there; anything else raises ``ValueError``, so a
    crafted ``latest.json`` cannot make the resume load a file from elsewhere. The files
    themselves are still trusted input (see the module notes).
    """
    folder = Path(folder)
    path = folder / LATEST
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{path}: not a readable checkpoint record ({exc.__class__.__name__})") from None
    if (
        not isinstance(record, dict)
        or not isinstance(record.get("model"), str)
        or isinstance(record.get("timesteps"), bool)
        or not isinstance(record.get("timesteps"), int)
    ):
        raise ValueError(f'{path}: expected {{"timesteps": int, "model": file name, ...}}')
    root = folder.resolve()
    for key in ("model", "vecnormalize", "replay_buffer"):
        if key not in record:
            continue
        name = record[key]
        target = (folder / name).resolve() if isinstance(name, str) else None
        if (
            target is None
            or Path(name).name != name
            or name in ("", ".", "..")
            or target.parent != root
            or not target.is_file()
        ):
            raise ValueError(f"{path}: {key!r} is {short_repr(str(name))}; expected the name of a file inside {folder}")
        record[key] = str(folder / name)
    return record


class SessionClock(BaseCallback):
    """Wall time of training, summed over every session of a run, kills included.

    ``sessions.json`` in the run folder lists one entry per session (``start``, ``train_seconds``);
    the running session's entry is rewritten atomically at most every ``interval`` seconds and
    when training ends, so a killed session loses at most ``interval`` seconds of its time.
    """

    FILE = "sessions.json"

    def __init__(self, folder: Path, interval: float = 0.25, resume: bool = True):
        super().__init__(0)
        self.path = Path(folder) / self.FILE
        self.interval = float(interval)
        self.sessions = read_sessions(folder) if resume else []
        self.entry = {"start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "train_seconds": 0.0}
        self.sessions.append(self.entry)
        self._start: float | None = None
        self._written = -float("inf")

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self.write()

    def write(self) -> None:
        """Write the run file atomically (this session's training seconds updated)."""
        if self._start is not None:
            self.entry["train_seconds"] = round(time.perf_counter() - self._start, 3)
        atomic_write_text(self.path, json.dumps(self.sessions, indent=1) + "\n")
        self._written = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._written >= self.interval:
            self.write()
        return True

    def _on_training_end(self) -> None:
        self.write()

    @property
    def total_seconds(self) -> float:
        """Training seconds of every session of the run."""
        return float(sum(s["train_seconds"] for s in self.sessions))


def read_sessions(folder: Path) -> list[dict[str, Any]]:
    """Return the sessions recorded by :class:`SessionClock` in a run folder (empty if none or unreadable)."""
    path = Path(folder) / SessionClock.FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return []
    if not isinstance(data, list):
        return []
    return [
        s
        for s in data
        if isinstance(s, dict)
        and isinstance(s.get("train_seconds"), (int, float))
        and not isinstance(s.get("train_seconds"), bool)
    ]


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
