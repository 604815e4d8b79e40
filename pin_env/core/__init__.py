"""pin_env's math core: systems, monodromy, speeds and rankings. No RL imports here."""

from pin_env.core.average import average_best, average_generator, average_speed, average_speeds, average_speeds_of
from pin_env.core.ranking import (
    PinningSetResult,
    Ranking,
    best_pinning_set,
    optimal_gain,
    rank_pinnings,
)
from pin_env.core.screening import Screening, screen_pinnings, screen_scores
from pin_env.core.simulate import ErrorTrajectory, decay_rate, simulate_errors
from pin_env.core.sparse import SparseSwitchedSystem, sparse_sync_speed, sparse_sync_speeds
from pin_env.core.speed import (
    log_spectral_radius,
    monodromy,
    segment_matrices,
    spectral_radius,
    sync_speed,
    sync_speeds,
)
from pin_env.core.sweep import SpeedSweep, period_grid, speed_sweep
from pin_env.core.system import Pinning, SwitchedSystem, has_spanning_tree, laplacian_from_adjacency
from pin_env.core.threshold import (
    SpeedZero,
    Switch,
    SwitchPeriods,
    ThresholdEstimate,
    switch_period_threshold,
    switch_periods,
)

__all__ = [
    "ErrorTrajectory",
    "Pinning",
    "PinningSetResult",
    "Ranking",
    "Screening",
    "SparseSwitchedSystem",
    "SpeedSweep",
    "SpeedZero",
    "Switch",
    "SwitchPeriods",
    "SwitchedSystem",
    "ThresholdEstimate",
    "average_best",
    "average_generator",
    "average_speed",
    "average_speeds",
    "average_speeds_of",
    "best_pinning_set",
    "decay_rate",
    "has_spanning_tree",
    "laplacian_from_adjacency",
    "log_spectral_radius",
    "monodromy",
    "optimal_gain",
    "period_grid",
    "rank_pinnings",
    "screen_pinnings",
    "screen_scores",
    "segment_matrices",
    "simulate_errors",
    "sparse_sync_speed",
    "sparse_sync_speeds",
    "spectral_radius",
    "speed_sweep",
    "switch_period_threshold",
    "switch_periods",
    "sync_speed",
    "sync_speeds",
]
