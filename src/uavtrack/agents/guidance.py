"""A classical, non-learning baseline: lead pursuit with speed regulation plus potential-field
avoidance from the range sensors (docs/model.md §4.4).

It reads only the 12-value observation, like the learned policies, so both run through the same
evaluation. Gains are ours, tuned by hand on the three tasks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavtrack.config import WorldConfig


@dataclass(frozen=True)
class PursuitGuidance:
    """obs (..., obs_dim) -> action (..., 2) in [-1, 1]."""

    cfg: WorldConfig
    heading_gain: float = 2.0
    """Yaw rate command per radian of bearing error [1/s]."""
    standoff: float = 8.0
    """Distance the speed loop aims for [m], inside D_e."""
    distance_gain: float = 0.6
    """Extra speed per metre of distance beyond the standoff [1/s]."""
    speed_gain: float = 1.5
    """Acceleration per m/s of speed error [1/s]."""
    avoid_gain: float = 3.0
    """Yaw rate command from the obstacle potential field [rad/s]."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        obs = np.asarray(obs, dtype=np.float64)
        speed = obs[..., 2] * cfg.v_half + cfg.v_mid
        phi_rel = obs[..., 3] * np.pi
        distance = obs[..., 4] * cfg.detection_range
        closeness = 1.0 - obs[..., 5:5 + len(cfg.sensor_angles)]  # 0 free .. 1 touching

        # Pursuit: turn toward the target; close in at target speed plus a distance term.
        yaw_rate = self.heading_gain * phi_rel
        wanted_speed = cfg.target_speed + self.distance_gain * (distance - self.standoff)
        accel = self.speed_gain * (wanted_speed - speed)

        # Potential field: each beam pushes the heading away from its side, squared so that far
        # obstacles barely matter; a blocked front beam turns toward the freer side.
        angles = np.asarray(cfg.sensor_angles)
        push = closeness**2
        side = -np.sign(angles) * push
        freer = np.sign((push * np.sign(angles)).sum(axis=-1) + 1e-9)
        front = push[..., np.abs(angles) < 1e-6].sum(axis=-1)
        repulsion = side.sum(axis=-1) - freer * front
        threatened = push.max(axis=-1) > 0.0
        yaw_rate = np.where(threatened, yaw_rate + self.avoid_gain * repulsion, yaw_rate)
        # Slow down in front of an obstacle: more time to turn away.
        accel = np.where(front > 0.25, -cfg.a_max, accel)

        action = np.stack([accel / cfg.a_max, yaw_rate / cfg.omega_max], axis=-1)
        return np.clip(action, -1.0, 1.0)
