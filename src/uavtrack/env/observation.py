"""The observation of N worlds (docs/model.md §3.1), assembled field by field into the world's
:class:`~uavtrack.observation_layout.ObservationLayout`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uavtrack.env.dynamics import HEADING, SPEED, wrap_angle

if TYPE_CHECKING:
    from uavtrack.env.world import TrackingWorld
    from uavtrack.estimation import IMMTracker


def observe(world: TrackingWorld) -> np.ndarray:
    """(N, size) float32 observation of ``world``, clipped to its observation space: the own
    values, the last commands, then what the world's hooks add (teammates, the 3D world's)."""
    layout = world.layout
    obs = np.empty((world.n, layout.size))  # float64 first, then one cast
    _own_values(world, obs)
    if "commands" in layout:
        obs[:, layout["commands"].slice] = world.past_actions.reshape(world.n, -1)
    if "teammates" in layout:
        world.observe_teammates(obs[:, layout["teammates"].slice])
    world.observe_extras(obs)
    obs = obs.astype(np.float32)
    np.maximum(obs, world.obs_low, out=obs)  # np.clip, without its Python wrapper
    return np.minimum(obs, world.obs_high, out=obs)


def _own_values(world: TrackingWorld, obs: np.ndarray) -> None:
    """The core values and those of the observation mode."""
    cfg, layout, uav = world.cfg, world.layout, world.uav
    distance, phi_rel = world.measured[:, 0], world.measured[:, 1]
    if cfg.estimated_observation:
        assert world.tracker is not None
        distance, phi_rel, rel_velocity, sigma = estimated_geometry(world.tracker, uav,
                                                                    world.position)
    np.divide(world.position, cfg.position_scale, out=obs[:, layout["position"].slice])
    obs[:, layout["speed"].offset] = (uav[:, SPEED] - cfg.v_mid) / cfg.v_half
    obs[:, layout["bearing"].offset] = phi_rel / np.pi
    obs[:, layout["distance"].offset] = distance / cfg.detection_range
    np.divide(world.observed_readings, cfg.sensor_range, out=obs[:, layout["ranges"].slice])
    if cfg.observation == "relative":
        at = layout["relative_velocity"].offset
        obs[:, at], obs[:, at + 1] = _relative_velocity(uav, world.target, cfg.v_max)
    elif cfg.estimated_observation:
        obs[:, layout["relative_velocity"].slice] = rel_velocity / cfg.v_max
        obs[:, layout["uncertainty"].offset] = sigma / (sigma + cfg.eligible_distance)
    if "response" in layout:  # without lag, the response is the last command
        at, response = layout["response"].offset, world.airframe_response()
        obs[:, at] = response[:, 0] / cfg.a_max
        obs[:, at + 1] = response[:, 1] / cfg.omega_max


def _relative_velocity(uav: np.ndarray, target: np.ndarray, v_max: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Target velocity minus UAV velocity, in the UAV's body frame (forward, left), / v_max."""
    h = uav[:, HEADING]
    rvx = target[:, SPEED] * np.cos(target[:, HEADING]) - uav[:, SPEED] * np.cos(h)
    rvy = target[:, SPEED] * np.sin(target[:, HEADING]) - uav[:, SPEED] * np.sin(h)
    return ((np.cos(h) * rvx + np.sin(h) * rvy) / v_max,
            (-np.sin(h) * rvx + np.cos(h) * rvy) / v_max)


def estimated_geometry(tracker: IMMTracker, uav: np.ndarray, position: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """From the estimate: distance and bearing seen from the observed UAV ``position``, the
    target's velocity relative to the UAV in the body frame (N, 2), and the position std [m]."""
    est, cov = tracker.x, tracker.P
    h, v = uav[:, HEADING], uav[:, SPEED]
    dx, dy = est[:, 0] - position[:, 0], est[:, 1] - position[:, 1]
    rvx, rvy = est[:, 2] - v * np.cos(h), est[:, 3] - v * np.sin(h)
    rel = np.empty((len(h), 2))
    rel[:, 0], rel[:, 1] = np.cos(h) * rvx + np.sin(h) * rvy, -np.sin(h) * rvx + np.cos(h) * rvy
    sigma = np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0))
    return np.hypot(dx, dy), wrap_angle(np.arctan2(dy, dx) - h), rel, sigma
