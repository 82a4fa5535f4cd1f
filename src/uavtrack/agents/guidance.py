"""A classical, non-learning baseline: lead pursuit with speed regulation plus potential-field
avoidance from the range sensors (docs/model.md §4.4).

It reads only the 12-value observation, like the learned policies, so both run through the same
evaluation. Gains are ours, tuned by hand on the three tasks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError

VELOCITY_OBSERVATIONS = ("relative", "estimated", "estimated-imu")
"""Observation modes holding the target's velocity relative to the UAV (after the beams)."""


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
    speed_from_estimate: bool = False
    """Close in at the target speed the observation holds (its velocity relative to the UAV:
    observations 'relative', 'estimated', 'estimated-imu') instead of the world's nominal
    ``target_speed``: what an onboard computer knows."""

    def __post_init__(self) -> None:
        if self.speed_from_estimate and self.cfg.observation not in VELOCITY_OBSERVATIONS:
            raise ConfigError(f"the target's speed is read from the observation: it needs "
                              f"observation in {list(VELOCITY_OBSERVATIONS)}, got "
                              f"{self.cfg.observation!r}")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        obs = np.asarray(obs, dtype=np.float64)
        layout = cfg.observation_layout
        speed = own_speed(obs, cfg)
        phi_rel = obs[..., layout["bearing"].offset] * np.pi
        distance = obs[..., layout["distance"].offset] * cfg.detection_range
        closeness = 1.0 - obs[..., layout["ranges"].slice]  # 0 free .. 1 touching

        # Pursuit: turn toward the target; close in at target speed plus a distance term.
        yaw_rate = self.heading_gain * phi_rel
        target_speed = estimated_target_speed(obs, cfg) if self.speed_from_estimate else (
            cfg.target_speed)
        wanted_speed = target_speed + self.distance_gain * (distance - self.standoff)
        accel = self.speed_gain * (wanted_speed - speed)

        closeness, angles = self._seen(obs, closeness, np.asarray(cfg.sensor_angles))
        repulsion, front, threatened = potential_field(closeness, angles)
        yaw_rate = np.where(threatened, yaw_rate + self.avoid_gain * repulsion, yaw_rate)
        # Slow down in front of an obstacle: more time to turn away.
        accel = np.where(front > 0.25, -cfg.a_max, accel)

        action = np.stack([accel / cfg.a_max, yaw_rate / cfg.omega_max], axis=-1)
        return np.clip(action, -1.0, 1.0)


    def _seen(self, obs: np.ndarray, closeness: np.ndarray, angles: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """What the potential field pushes away from: (..., B) closeness in [0, 1] at angles
        (B,) or (..., B) from the heading; here the beams (a team adds its teammates)."""
        return closeness, angles


def potential_field(closeness: np.ndarray, angles: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each direction pushes the heading away from its side, squared so that far obstacles
    barely matter; a blocked front turns toward the freer side. Returns the repulsion (yaw
    direction, ...), the front's push and whether anything is near at all."""
    push = closeness**2
    side = -np.sign(angles) * push
    freer = np.sign((push * np.sign(angles)).sum(axis=-1) + 1e-9)
    front = np.where(np.abs(angles) < 1e-6, push, 0.0).sum(axis=-1)
    repulsion = side.sum(axis=-1) - freer * front
    return repulsion, front, push.max(axis=-1) > 0.0


def own_speed(obs: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """(...,) the UAV's speed [m/s] from its observation."""
    return obs[..., cfg.observation_layout["speed"].offset] * cfg.v_half + cfg.v_mid


def estimated_target_speed(obs: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """(...,) the target's speed from an observation that holds its velocity relative to the
    UAV (over v_max, body frame): the UAV's own velocity (its speed along its heading) plus
    that relative velocity [m/s]."""
    at = cfg.observation_layout["relative_velocity"].offset
    forward = obs[..., at] * cfg.v_max + own_speed(obs, cfg)
    return np.hypot(forward, obs[..., at + 1] * cfg.v_max)
