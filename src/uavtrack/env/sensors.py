"""Circular threat zones: their placement, the range sensors that see them, and collisions."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.errors import ObstaclePlacementError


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
    if m == 0 or n == 0:
        return readings
    fx = obstacles[:, :, 0] - position[:, 0:1]  # (N, M): vector UAV -> centre
    fy = obstacles[:, :, 1] - position[:, 1:2]
    radius = obstacles[:, :, 2]
    centre2 = fx**2 + fy**2
    # Only (world, obstacle) pairs whose boundary is nearer than the range can cut a beam
    # short: the beams are intersected with those alone (usually a few of the N * M).
    rows, cols = np.nonzero(centre2 < (sensor_range + radius) ** 2)
    if rows.size == 0:
        return readings
    first = np.flatnonzero(np.diff(rows, prepend=-1))  # each row's first pair (rows sorted)
    near = rows[first]
    pairs = rows, cols
    fx, fy, radius, centre2 = fx[pairs], fy[pairs], radius[pairs], centre2[pairs]
    r2 = radius**2
    beam = heading[near][:, None] + angles[None, :]  # (K, B), K worlds with a pair
    owner = np.repeat(np.arange(near.size), np.diff(np.append(first, rows.size)))
    ux, uy = np.cos(beam)[owner], np.sin(beam)[owner]  # (P, B), each pair's world's beams
    # Projection of the centre on the beam, and squared distance of the centre to the beam's line.
    along = ux * fx[:, None] + uy * fy[:, None]  # (P, B)
    miss2 = centre2[:, None] - along**2
    half_chord = np.sqrt(np.maximum(r2[:, None] - miss2, 0.0))
    entry = along - half_chord
    hit = (miss2 <= r2[:, None]) & (entry >= 0.0)
    dist = np.minimum(np.minimum.reduceat(np.where(hit, entry, np.inf), first, axis=0),
                      float(sensor_range))
    dist[np.logical_or.reduceat(centre2 < r2, first)] = 0.0  # inside one: every beam reads 0
    readings[near] = dist
    return readings


def collided(position: np.ndarray, obstacles: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """True where the UAV is nearer an obstacle centre than its radius plus ``margin``. Shapes
    (N, 2), (N, M, 3)."""
    if obstacles.shape[1] == 0:
        return np.zeros(position.shape[0], dtype=bool)
    d2 = (obstacles[:, :, 0] - position[:, 0:1]) ** 2 + (obstacles[:, :, 1] - position[:, 1:2]) ** 2
    return (d2 < (obstacles[:, :, 2] + margin) ** 2).any(axis=1)  # r + 0.0 is r, bit for bit


def step_cost(position: np.ndarray, obstacles: np.ndarray, collided_now: np.ndarray,
              clearance: float) -> np.ndarray:
    """The per-step safety cost (N,): 1 where the UAV collided, else max(0, 1 - gap /
    clearance), gap its distance to the nearest obstacle edge (0 without obstacles)."""
    if obstacles.shape[1] == 0:
        return collided_now.astype(float)
    gap = (np.hypot(obstacles[:, :, 0] - position[:, 0:1], obstacles[:, :, 1] - position[:, 1:2])
           - obstacles[:, :, 2]).min(axis=1)
    return np.where(collided_now, 1.0, np.clip(1.0 - gap / clearance, 0.0, 1.0))


def place_obstacles(
    rng: np.random.Generator, cfg: WorldConfig, uav_xy: np.ndarray,
    target_at: Callable[[float], np.ndarray] | list[Callable[[float], np.ndarray]],
    max_tries: int = 10_000,
) -> np.ndarray:
    """``num_obstacles`` circles spread along the path the target will drive [R] (along each
    path of a list ``target_at``: a team world's targets, in order).

    ``target_at(s)`` gives the target state [x, y, heading, speed] after it has driven ``s``
    metres. Centre = that point + l * the path normal there, s uniform in
    [obstacle_along_min, obstacle_along_max], l uniform in +-obstacle_lateral, radius uniform in
    [obstacle_radius_min, obstacle_radius_max]; so the UAV must leave the target's track to get
    past them. A candidate is redrawn while it comes within ``obstacle_gap`` of the UAV start
    (every start of an (S, 2) ``uav_xy``) or of an obstacle already placed.
    """
    placed: list[tuple[float, float, float]] = []
    starts = [(float(x), float(y)) for x, y in np.asarray(uav_xy, dtype=float).reshape(-1, 2)]
    gap = cfg.obstacle_gap
    for path in target_at if isinstance(target_at, list) else [target_at]:
        tries, wanted = 0, len(placed) + cfg.num_obstacles
        while len(placed) < wanted:
            tries += 1
            if tries > max_tries:
                raise ObstaclePlacementError(f"{placement_problem(cfg)} (no room found in "
                                             f"{max_tries} tries)")
            s = rng.uniform(cfg.obstacle_along_min, cfg.obstacle_along_max)
            lateral = rng.uniform(-cfg.obstacle_lateral, cfg.obstacle_lateral)
            radius = rng.uniform(cfg.obstacle_radius_min, cfg.obstacle_radius_max)
            x, y, heading, _ = (float(a) for a in path(s))
            cx, cy = x - lateral * math.sin(heading), y + lateral * math.cos(heading)
            if any(math.hypot(cx - ux, cy - uy) < radius + gap for ux, uy in starts):
                continue
            if any(math.hypot(cx - px, cy - py) < radius + r + gap for px, py, r in placed):
                continue
            placed.append((cx, cy, float(radius)))
    return np.array(placed, dtype=np.float64).reshape(-1, 3)


def placement_problem(cfg: WorldConfig) -> str:
    """The message of a placement that cannot succeed, naming what was asked for."""
    return (f"cannot place {cfg.num_obstacles} obstacles of radius {cfg.obstacle_radius_min:g}-"
            f"{cfg.obstacle_radius_max:g} m with gap {cfg.obstacle_gap:g} m in "
            f"{cfg.obstacle_along_min:g}-{cfg.obstacle_along_max:g} m along the target's path, "
            f"+-{cfg.obstacle_lateral:g} m sideways; lower num_obstacles or the radii, or widen "
            "obstacle_along_min..obstacle_along_max or obstacle_lateral")
