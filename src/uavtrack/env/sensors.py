"""Circular threat zones: their placement, the range sensors that see them, and collisions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uavtrack.config import WorldConfig


def range_readings(
    position: np.ndarray, heading: np.ndarray, obstacles: np.ndarray, angles: np.ndarray,
    sensor_range: float,
) -> np.ndarray:
    """Distance along each beam to the first obstacle boundary, by exact ray-circle intersection.

    position (N, 2), heading (N,), obstacles (N, M, 3) rows [cx, cy, r], angles (B,) relative to
    the heading. Returns (N, B): the hit distance, ``sensor_range`` when nothing is hit within
    range, and 0 on every beam when the UAV is inside an obstacle.
    """
    n, m = obstacles.shape[0], obstacles.shape[1]
    readings = np.full((n, angles.shape[0]), float(sensor_range))
    if m == 0:
        return readings
    beam = heading[:, None] + angles[None, :]  # (N, B)
    ux, uy = np.cos(beam), np.sin(beam)
    fx = obstacles[:, :, 0] - position[:, 0:1]  # (N, M): vector UAV -> centre
    fy = obstacles[:, :, 1] - position[:, 1:2]
    r2 = obstacles[:, :, 2] ** 2
    # Projection of the centre on the beam, and squared distance of the centre to the beam's line.
    along = ux[:, :, None] * fx[:, None, :] + uy[:, :, None] * fy[:, None, :]  # (N, B, M)
    centre2 = (fx**2 + fy**2)[:, None, :]
    miss2 = centre2 - along**2
    half_chord = np.sqrt(np.maximum(r2[:, None, :] - miss2, 0.0))
    entry = along - half_chord
    hit = (miss2 <= r2[:, None, :]) & (entry >= 0.0)
    dist = np.where(hit, entry, np.inf).min(axis=2)
    readings = np.minimum(readings, dist)
    inside = (fx**2 + fy**2 < r2).any(axis=1)
    readings[inside] = 0.0
    return readings


def collided(position: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """True where the UAV is nearer an obstacle centre than its radius. Shapes (N, 2), (N, M, 3)."""
    if obstacles.shape[1] == 0:
        return np.zeros(position.shape[0], dtype=bool)
    d2 = (obstacles[:, :, 0] - position[:, 0:1]) ** 2 + (obstacles[:, :, 1] - position[:, 1:2]) ** 2
    return (d2 < obstacles[:, :, 2] ** 2).any(axis=1)


def place_obstacles(
    rng: np.random.Generator, cfg: WorldConfig, uav_xy: np.ndarray,
    target_at: Callable[[float], np.ndarray], max_tries: int = 10_000,
) -> np.ndarray:
    """``num_obstacles`` circles spread along the path the target will drive [R].

    ``target_at(s)`` gives the target state [x, y, heading, speed] after it has driven ``s``
    metres. Centre = that point + l * the path normal there, s uniform in
    [obstacle_along_min, obstacle_along_max], l uniform in +-obstacle_lateral, radius uniform in
    [obstacle_radius_min, obstacle_radius_max]; so the UAV must leave the target's track to get
    past them. A candidate is redrawn while it comes within ``obstacle_gap`` of the UAV start or
    of an obstacle already placed.
    """
    placed: list[tuple[float, float, float]] = []
    tries = 0
    while len(placed) < cfg.num_obstacles:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(
                f"could not place {cfg.num_obstacles} obstacles without overlap in {max_tries} "
                "tries; widen obstacle_along_min..obstacle_along_max or shrink the radii"
            )
        s = rng.uniform(cfg.obstacle_along_min, cfg.obstacle_along_max)
        lateral = rng.uniform(-cfg.obstacle_lateral, cfg.obstacle_lateral)
        radius = rng.uniform(cfg.obstacle_radius_min, cfg.obstacle_radius_max)
        x, y, heading, _ = target_at(s)
        centre = np.array([x - lateral * np.sin(heading), y + lateral * np.cos(heading)])
        if np.hypot(*(centre - uav_xy)) < radius + cfg.obstacle_gap:
            continue
        if any(np.hypot(centre[0] - cx, centre[1] - cy) < radius + r + cfg.obstacle_gap
               for cx, cy, r in placed):
            continue
        placed.append((float(centre[0]), float(centre[1]), float(radius)))
    return np.array(placed, dtype=np.float64).reshape(-1, 3)
