"""E5, robustness: moved to :mod:`uavtrack.experiments.e5_robustness`; its names, as before."""

from uavtrack.experiments.e5_robustness import (
    CONDITIONS,
    FALLBACK_METRICS,
    FINAL_TEST_EPISODES,
    METRICS,
    SHIELD_METRICS,
    GridRow,
    condition_grid,
    constant_policy,
    e5,
    fly_grid,
    grid_row,
    scaled_preset,
)

__all__ = ["CONDITIONS", "FALLBACK_METRICS", "FINAL_TEST_EPISODES", "METRICS", "SHIELD_METRICS",
           "GridRow", "condition_grid", "constant_policy", "e5", "fly_grid", "grid_row",
           "scaled_preset"]
