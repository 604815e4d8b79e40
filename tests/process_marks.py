"""Which processes a test's command started: those whose environment holds ``PIN_ENV_TEST_MARK=<mark>``.

Ray starts its processes in process groups of their own, so a command's process group does not find
them; its environment marker does (every Ray process inherits the driver's environment).
"""

from __future__ import annotations

import os
import time


def marked_processes(mark: str) -> list[int]:
    """PIDs of live (not zombie) processes whose environment holds ``PIN_ENV_TEST_MARK=mark``."""
    needle = f"PIN_ENV_TEST_MARK={mark}".encode()
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/environ", "rb") as f:
                if needle in f.read().split(b"\0"):
                    with open(f"/proc/{pid}/stat") as s:
                        if s.read().rsplit(")", 1)[1].split()[0] != "Z":
                            found.append(int(pid))
        except OSError:
            continue
    return found


def wait_gone(mark: str, seconds: float = 30.0) -> list[int]:
    """The marked processes still alive after waiting up to ``seconds`` for them to exit."""
    deadline = time.monotonic() + seconds
    while (left := marked_processes(mark)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left
