"""Before any work: whether a world's obstacles can be placed (:func:`check_placement`), by an
area bound and one trial draw of a world."""

from __future__ import annotations

import math

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.env.sensors import placement_problem
from uavtrack.env.team_world import TeamWorld
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ObstaclePlacementError

__all__ = ["check_placement"]


def check_placement(cfg: WorldConfig) -> None:
    """Before any work: an ObstaclePlacementError if ``cfg``'s obstacles cannot be placed.

    First an area bound that no placement can beat: the obstacles' discs grown by half the gap
    do not overlap and lie within ``obstacle_lateral`` + that radius of a path of length
    ``obstacle_along_max - obstacle_along_min`` (a tube of area at most 2 R L + pi R^2). Then
    one trial episode draw from a fixed generator (its own; no other stream is touched), as a
    training world draws it.
    """
    if cfg.num_obstacles <= 0:
        return
    rho = cfg.obstacle_radius_min + cfg.obstacle_gap / 2
    tube = cfg.obstacle_lateral + rho
    area = 2 * tube * (cfg.obstacle_along_max - cfg.obstacle_along_min) + math.pi * tube**2
    if cfg.num_obstacles * math.pi * rho**2 > area:
        raise ObstaclePlacementError(f"{placement_problem(cfg)} (they do not fit in that area)")
    (TeamWorld if cfg.is_team else TrackingWorld)(cfg, 1).reset_world(0, np.random.default_rng(0))
