"""The state of N tracking worlds and the step that advances them all at once.

:class:`~uavtrack.env.tracking_env.UAVTrackingEnv` holds one world and
:class:`~uavtrack.env.vector_env.UAVTrackingVectorEnv` holds N; both delegate here, so a batch
of worlds is exactly N single worlds. Everything random in an episode is drawn at reset from
that world's generator, so ``step`` has no random draws and no Python loop over worlds.
"""

from __future__ import annotations

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.env.dynamics import (
    HEADING,
    SPEED,
    sample_turn_schedule,
    schedule_length,
    scheduled_turn_rate,
    target_path,
    target_step,
    uav_step,
    wrap_angle,
)
from uavtrack.env.reward import reward_terms, total_reward
from uavtrack.env.sensors import collided, place_obstacles, range_readings


class TrackingWorld:
    """Arrays of N worlds: ``uav`` and ``target`` are (N, 4) rows [x, y, heading, speed]."""

    def __init__(self, cfg: WorldConfig, num_worlds: int) -> None:
        self.cfg = cfg
        self.n = num_worlds
        self.angles = np.asarray(cfg.sensor_angles)
        segments = schedule_length(cfg)
        self.uav = np.zeros((num_worlds, 4))
        self.target = np.zeros((num_worlds, 4))
        self.obstacles = np.zeros((num_worlds, cfg.num_obstacles, 3))
        self.wind = np.zeros((num_worlds, 2))
        self.seg_end = np.zeros((num_worlds, segments), dtype=np.int64)
        self.turn_rates = np.zeros((num_worlds, segments))
        self.obs_noise = np.zeros((num_worlds, cfg.max_steps + 1, 2))
        self.steps = np.zeros(num_worlds, dtype=np.int64)
        self.distance = np.zeros(num_worlds)
        self.phi_rel = np.zeros(num_worlds)
        self.readings = np.full((num_worlds, len(self.angles)), cfg.sensor_range)
        self.collided = np.zeros(num_worlds, dtype=bool)
        self.lost = np.zeros(num_worlds, dtype=bool)
        self.obs_high = self._observation_bound()
        self._obs_low = -self.obs_high

    # ------------------------------------------------------------------ reset
    def reset_world(self, i: int, rng: np.random.Generator, sense: bool = True) -> None:
        """Draw a new episode for world ``i`` (model §1.4) from ``rng``; ``sense=False`` leaves
        the readings, distance and flags to a later :meth:`_sense` (batched resets)."""
        cfg = self.cfg
        heading = np.deg2rad(rng.uniform(-cfg.uav_heading_spread_deg, cfg.uav_heading_spread_deg))
        self.uav[i] = (0.0, 0.0, heading, cfg.uav_speed0)
        dist = rng.uniform(cfg.target_distance_min, cfg.target_distance_max)
        bearing = heading + np.deg2rad(
            rng.uniform(-cfg.target_bearing_spread_deg, cfg.target_bearing_spread_deg))
        t_heading = wrap_angle(heading + np.deg2rad(
            rng.uniform(-cfg.target_heading_spread_deg, cfg.target_heading_spread_deg)))
        self.target[i] = (dist * np.cos(bearing), dist * np.sin(bearing), t_heading,
                          cfg.target_speed)
        seg_end, rates = sample_turn_schedule(rng, cfg)
        self.seg_end[i], self.turn_rates[i] = seg_end, rates
        if cfg.num_obstacles > 0:
            # The target's path, step by step, as far as obstacles may lie along it.
            horizon = round(cfg.obstacle_along_max / (cfg.target_speed * cfg.dt))
            path = target_path(self.target[i], seg_end, rates, horizon, cfg.dt)

            def target_at(metres: float) -> np.ndarray:
                return path[min(round(metres / (cfg.target_speed * cfg.dt)), horizon)]

            self.obstacles[i] = place_obstacles(rng, cfg, self.uav[i, :2], target_at)
        # Optional disturbances draw only when switched on, so the default stream is unchanged.
        if cfg.wind_speed > 0:
            w_dir = rng.uniform(-np.pi, np.pi)
            self.wind[i] = cfg.wind_speed * np.array([np.cos(w_dir), np.sin(w_dir)])
        if cfg.distance_noise > 0 or cfg.bearing_noise > 0:
            self.obs_noise[i] = rng.standard_normal((cfg.max_steps + 1, 2)) * (
                cfg.distance_noise, cfg.bearing_noise)
        self.steps[i] = 0
        self.collided[i] = False
        self.lost[i] = False
        if sense:
            self._sense(np.array([i]))

    def reset_worlds(self, worlds: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """:meth:`reset_world` for each index in ``worlds`` (with ``rngs[i]``), sensing once."""
        for i in worlds:
            self.reset_world(int(i), rngs[i], sense=False)
        self._sense(np.asarray(worlds, dtype=np.int64))

    # ------------------------------------------------------------------- step
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Advance every world by one step with ``action`` (N, 2), already finite.

        Returns (reward, unweighted reward terms, terminated, truncated). Actions outside
        [-1, 1] are clipped.
        """
        cfg = self.cfg
        u = np.minimum(np.maximum(action, -1.0), 1.0)  # np.clip, without its Python wrapper
        accel, yaw_rate = u[:, 0] * cfg.a_max, u[:, 1] * cfg.omega_max
        prev_distance = self.distance.copy()

        self.uav = uav_step(self.uav, accel, yaw_rate, self.wind, cfg)
        turn = scheduled_turn_rate(self.seg_end, self.turn_rates, self.steps)
        self.target = target_step(self.target, turn, cfg.dt)
        self.steps += 1
        self._sense(slice(None))

        terms = reward_terms(self.distance, prev_distance, self.phi_rel, accel, self.readings,
                             self.collided, cfg)
        terminated = self.collided | self.lost
        truncated = (self.steps >= cfg.max_steps) & ~terminated
        return total_reward(terms, cfg), terms, terminated, truncated

    def _sense(self, idx: np.ndarray | slice) -> None:
        """Distance, bearing, sensor readings, collision and loss after a reset or a step."""
        uav, target = self.uav[idx], self.target[idx]
        dx, dy = target[:, 0] - uav[:, 0], target[:, 1] - uav[:, 1]
        self.distance[idx] = np.hypot(dx, dy)
        self.phi_rel[idx] = wrap_angle(np.arctan2(dy, dx) - uav[:, HEADING])
        self.readings[idx] = range_readings(uav[:, :2], uav[:, HEADING], self.obstacles[idx],
                                            self.angles, self.cfg.sensor_range)
        self.collided[idx] = collided(uav[:, :2], self.obstacles[idx])
        self.lost[idx] = self.distance[idx] > self.cfg.detection_range

    # ------------------------------------------------------------ observation
    def observation(self) -> np.ndarray:
        """(N, obs_dim) float32 observation of model §3.1, clipped to the observation space."""
        cfg = self.cfg
        noise = self.obs_noise[np.arange(self.n), np.minimum(self.steps, cfg.max_steps)]
        distance = np.maximum(self.distance + noise[:, 0], 0.0)
        phi_rel = wrap_angle(self.phi_rel + noise[:, 1])
        n_beams = self.readings.shape[1]
        obs = np.empty((self.n, self.obs_high.shape[0]))  # float64 first, then one cast
        np.divide(self.uav[:, :2], cfg.position_scale, out=obs[:, :2])
        obs[:, 2] = (self.uav[:, SPEED] - cfg.v_mid) / cfg.v_half
        obs[:, 3] = phi_rel / np.pi
        obs[:, 4] = distance / cfg.detection_range
        np.divide(self.readings, cfg.sensor_range, out=obs[:, 5 : 5 + n_beams])
        if cfg.observation == "relative":
            # Target velocity minus UAV velocity, in the UAV's body frame, over v_max.
            h = self.uav[:, HEADING]
            rvx = (self.target[:, SPEED] * np.cos(self.target[:, HEADING])
                   - self.uav[:, SPEED] * np.cos(h))
            rvy = (self.target[:, SPEED] * np.sin(self.target[:, HEADING])
                   - self.uav[:, SPEED] * np.sin(h))
            obs[:, 5 + n_beams] = (np.cos(h) * rvx + np.sin(h) * rvy) / cfg.v_max
            obs[:, 6 + n_beams] = (-np.sin(h) * rvx + np.cos(h) * rvy) / cfg.v_max
        obs = obs.astype(np.float32)
        np.maximum(obs, self._obs_low, out=obs)  # np.clip, without its Python wrapper
        return np.minimum(obs, self.obs_high, out=obs)

    def _observation_bound(self) -> np.ndarray:
        cfg = self.cfg
        reach = (cfg.v_max + cfg.wind_speed) * cfg.dt * cfg.max_steps / cfg.position_scale
        step_d = (cfg.v_max + cfg.target_speed + cfg.wind_speed) * cfg.dt
        max_d = (cfg.detection_range + step_d) / cfg.detection_range
        if cfg.distance_noise > 0:
            max_d += 6 * cfg.distance_noise / cfg.detection_range
        high = [reach, reach, 1.0, 1.0, max_d] + [1.0] * len(self.angles)
        if cfg.observation == "relative":
            high += [(cfg.v_max + cfg.target_speed) / cfg.v_max] * 2
        return np.array(high, dtype=np.float32)

    # ------------------------------------------------------------------- info
    def info(self) -> dict[str, np.ndarray]:
        """Per-world info arrays; the single environment takes row 0 of each."""
        return {
            "uav": self.uav.copy(),
            "target": self.target.copy(),
            "distance": self.distance.copy(),
            "phi_rel": self.phi_rel.copy(),
            "tracking": self.distance <= self.cfg.eligible_distance,
            "obstacles": self.obstacles.copy(),
            "collided": self.collided.copy(),
            "lost": self.lost.copy(),
            "step": self.steps.copy(),
        }
