"""pin_env's math core: systems, monodromy, speeds and rankings. No RL imports here."""

from pin_env.core.ranking import (
    PinningSetResult,
    Ranking,
    best_pinning_set,
    optimal_gain,
    rank_pinnings,
)
from pin_env.core.speed import (
    log_spectral_radius,
    monodromy,
    segment_matrices,
    spectral_radius,
    sync_speed,
    sync_speeds,
)
from pin_env.core.system import Pinning, SwitchedSystem, has_spanning_tree, laplacian_from_adjacency

__all__ = [
    "Pinning",
    "PinningSetResult",
    "Ranking",
    "SwitchedSystem",
    "best_pinning_set",
    "has_spanning_tree",
    "laplacian_from_adjacency",
    "log_spectral_radius",
    "monodromy",
    "optimal_gain",
    "rank_pinnings",
    "segment_matrices",
    "spectral_radius",
    "sync_speed",
    "sync_speeds",
]
