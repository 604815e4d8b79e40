"""Many small systems at once: the exact speeds of every single-node candidate of many scenarios."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pin_env.core.ranking import rank_pinnings
from pin_env.core.system import SwitchedSystem

__all__ = ["rank_many"]


def rank_many(problems: Sequence[tuple[SwitchedSystem, float, Sequence[float]]]) -> list[np.ndarray]:
    """b of every single-node pinning of many scenarios: one (N, G) array per (system, period, gains)."""
    return [rank_pinnings(system, period, gains, n_jobs=1).speeds for system, period, gains in problems]
