"""The state of N tracking worlds and the step that advances them all at once.

:class:`~uavtrack.env.tracking_env.UAVTrackingEnv` holds one world and
:class:`~uavtrack.env.vector_env.UAVTrackingVectorEnv` holds N; both delegate here, so a batch
of worlds is exactly N single worlds. Everything random in an episode is drawn at reset from
that world's generator, so ``step`` has no random draws and no Python loop over worlds.

The disturbances of docs/model.md §8 (gusts, GNSS error, missed detections, beam noise and
dropouts, actuator lag, agile targets, domain randomisation) are each off unless their
WorldConfig field is set; a disturbance that is off draws nothing and changes nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from uavtrack.config import WorldConfig, randomize_bounds
from uavtrack.env import disturbances as dist
from uavtrack.env.dynamics import (
    HEADING,
    accelerating_target_path,
    accelerating_target_step,
    sample_accelerations,
    sample_turn_schedule,
    schedule_length,
    scheduled_turn_rate,
    target_path,
    target_step,
    uav_step,
    wrap_angle,
)
from uavtrack.env.observation import observe
from uavtrack.env.reward import reward_terms, total_reward
from uavtrack.env.sensors import collided, place_obstacles, range_readings, step_cost
from uavtrack.errors import ConfigError

if TYPE_CHECKING:
    from uavtrack.estimation import IMMTracker
    from uavtrack.observation_layout import ObservationField

# The arrays that hold a world's state (checkpoints save them; everything else is derived).
STATE_ARRAYS = ("uav", "target", "obstacles", "wind", "seg_end", "turn_rates", "obs_noise",
                "steps", "distance", "phi_rel", "readings", "collided", "lost")
DISTURBANCE_ARRAYS = ("gust", "gust_drive", "gnss_bias", "gnss_drive", "position", "missing",
                      "miss_u", "miss_enter", "miss_leave", "beam_noise", "beam_lost",
                      "observed_readings", "actuator", "lag_alpha", "commands", "delay",
                      "target_accels", "measured", "past_actions")


class TrackingWorld:
    """Arrays of N worlds: ``uav`` and ``target`` are (N, 4) rows [x, y, heading, speed]."""

    team = False
    """Rows are the UAVs of team worlds (uavtrack.multi.TeamWorld): a team config is theirs."""

    def __init__(self, cfg: WorldConfig, num_worlds: int) -> None:
        if cfg.is_team and not self.team:
            raise ConfigError(f"num_uavs={cfg.num_uavs}, num_targets={cfg.num_targets}: a team "
                              "world; fly it with uavtrack.multi (parallel_env, TeamVectorEnv)")
        self.cfg = cfg
        self.n = num_worlds
        self.angles = np.asarray(cfg.sensor_angles)
        segments = schedule_length(cfg)
        n, t, b = num_worlds, cfg.max_steps + 1, len(self.angles)
        self.uav = np.zeros((n, 4))
        self.target = np.zeros((n, 4))
        self.obstacles = np.zeros((n, cfg.num_obstacles, 3))
        self.wind = np.zeros((n, 2))
        self.seg_end = np.zeros((n, segments), dtype=np.int64)
        self.turn_rates = np.zeros((n, segments))
        self.obs_noise = np.zeros((n, t, 2))
        self.steps = np.zeros(n, dtype=np.int64)
        self.distance = np.zeros(n)
        self.phi_rel = np.zeros(n)
        self.readings = np.full((n, b), cfg.sensor_range)
        self.collided = np.zeros(n, dtype=bool)
        self.lost = np.zeros(n, dtype=bool)
        self._rows = np.arange(n)

        # Disturbances: a process that can never be on gets zero-length noise rows.
        self.gusty = cfg.upper("gust_intensity") > 0
        self.gnss_on = cfg.upper("gnss_noise") > 0 or cfg.upper("gnss_bias") > 0
        self.misses = cfg.upper("miss_probability") > 0
        self.noisy_beams = cfg.upper("beam_noise") > 0 or cfg.upper("beam_dropout") > 0
        self.lagged = cfg.upper("actuator_lag") > 0
        delay_max = round(cfg.upper("actuator_delay") / cfg.dt)
        self.imu = cfg.observation == "estimated-imu"
        self.agile = cfg.upper("target_accel_max") > 0
        self.gust_phi = dist.gauss_markov_factor(cfg.dt, cfg.gust_time)
        self.gnss_phi = dist.gauss_markov_factor(cfg.dt, cfg.gnss_bias_time)
        self.gust = np.zeros((n, 2))
        self.gust_drive = np.zeros((n, t if self.gusty else 0, 2))
        self.gnss_bias = np.zeros((n, 2))
        self.gnss_drive = np.zeros((n, t if self.gnss_on else 0, 4))  # bias drive, white noise
        self.position = np.zeros((n, 2))  # the UAV's own observed position
        self.missing = np.zeros(n, dtype=bool)
        self.miss_u = np.zeros((n, t if self.misses else 0))
        self.miss_enter = np.zeros(n)
        self.miss_leave = np.ones(n)
        self.beam_noise = np.zeros((n, t if self.noisy_beams else 0, b))
        self.beam_lost = np.zeros((n, t if self.noisy_beams else 0, b), dtype=bool)
        self.observed_readings = self.readings.copy()
        self.actuator = np.zeros((n, 2))  # acceleration and yaw rate as the airframe responds
        self.lag_alpha = np.ones(n)
        # The commands of the last delay_max steps, oldest first, and each world's delay [steps].
        self.commands = np.zeros((n, delay_max, 2))
        self.delay = np.zeros(n, dtype=np.int64)
        self.past_actions = np.zeros((n, cfg.observed_commands, 2))  # newest first, observed
        self.target_accels = np.zeros((n, segments if self.agile else 0))
        self.measured = np.zeros((n, 2))  # [D, phi_rel] as last measured (held through misses)
        self.tracker = _make_tracker(cfg, n) if cfg.uses_estimator else None
        self.layout = cfg.observation_layout.extended(*self.observation_extras())
        self.obs_high = self.layout.high()
        self.obs_low = -self.obs_high
        self._drawn = np.zeros(n, dtype=bool)  # each world's episode drawn (or restored)

    # ------------------------------------------------------------------ reset
    def reset_world(self, i: int, rng: np.random.Generator, sense: bool = True) -> None:
        """Draw a new episode for world ``i`` (model §1.4) from ``rng``; ``sense=False`` leaves
        the readings, distance and flags to a later :meth:`_sense` (batched resets)."""
        cfg = self._episode_config(rng) if self.cfg.randomize else self.cfg
        self._drawn[i] = True
        heading = np.deg2rad(rng.uniform(-cfg.uav_heading_spread_deg, cfg.uav_heading_spread_deg))
        self.uav[i] = (0.0, 0.0, heading, cfg.uav_speed0)
        dist_ = rng.uniform(cfg.target_distance_min, cfg.target_distance_max)
        bearing = heading + np.deg2rad(
            rng.uniform(-cfg.target_bearing_spread_deg, cfg.target_bearing_spread_deg))
        t_heading = wrap_angle(heading + np.deg2rad(
            rng.uniform(-cfg.target_heading_spread_deg, cfg.target_heading_spread_deg)))
        self.target[i] = (dist_ * np.cos(bearing), dist_ * np.sin(bearing), t_heading,
                          cfg.target_speed)
        seg_end, rates = sample_turn_schedule(rng, cfg)
        self.seg_end[i], self.turn_rates[i] = seg_end, rates
        if self.agile:
            self.target_accels[i] = sample_accelerations(rng, cfg, len(rates))
        if cfg.num_obstacles > 0:
            self.obstacles[i] = place_obstacles(rng, cfg, self.uav[i, :2], path_of(
                self.target[i], self.seg_end[i], self.turn_rates[i],
                self.target_accels[i] if self.agile else None, cfg))
        # Optional disturbances draw only when switched on, so the default stream is unchanged.
        if cfg.wind_speed > 0:
            w_dir = rng.uniform(-np.pi, np.pi)
            self.wind[i] = cfg.wind_speed * np.array([np.cos(w_dir), np.sin(w_dir)])
        elif self.cfg.randomize:
            self.wind[i] = 0.0
        if cfg.distance_noise > 0 or cfg.bearing_noise > 0:
            self.obs_noise[i] = rng.standard_normal((cfg.max_steps + 1, 2)) * (
                cfg.distance_noise, cfg.bearing_noise)
        elif self.cfg.randomize:
            self.obs_noise[i] = 0.0
        self._draw_disturbances(i, rng, cfg)
        self.steps[i] = 0
        self.collided[i] = False
        self.lost[i] = False
        if sense:
            self._sense(np.array([i]), new_episode=True)

    def _episode_config(self, rng: np.random.Generator) -> WorldConfig:
        """Domain randomisation: this episode's values of the [world.randomize] fields."""
        drawn: dict[str, Any] = {"randomize": {}}
        for name, spec in self.cfg.randomize.items():
            if isinstance(spec, dict):
                lo, hi = randomize_bounds(name, spec)
                drawn[name] = float(rng.uniform(lo, hi))
            else:
                drawn[name] = float(spec[int(rng.integers(len(spec)))])
        return dataclasses.replace(self.cfg, **drawn)

    def _draw_disturbances(self, i: int, rng: np.random.Generator, cfg: WorldConfig) -> None:
        """Noise rows of the episode's gusts, position error, detections and beams, drawn in
        that order (each only when it can be on); actuator and detection-chain parameters."""
        t = cfg.max_steps + 1
        if self.gusty:
            self.gust[i] = cfg.gust_intensity * rng.standard_normal(2)  # stationary start
            self.gust_drive[i] = dist.gauss_markov_drive(self.gust_phi, cfg.gust_intensity,
                                                         rng.standard_normal((t, 2)))
        if self.gnss_on:
            self.gnss_bias[i] = cfg.gnss_bias * rng.standard_normal(2)
            white = rng.standard_normal((t, 4))
            self.gnss_drive[i, :, :2] = dist.gauss_markov_drive(self.gnss_phi, cfg.gnss_bias,
                                                                white[:, :2])
            self.gnss_drive[i, :, 2:] = cfg.gnss_noise * white[:, 2:]
        if self.misses:
            self.miss_u[i] = rng.random(t)
            self.miss_enter[i], self.miss_leave[i] = dist.gilbert_elliott_rates(
                cfg.miss_probability, cfg.miss_burst)
        if self.noisy_beams:
            self.beam_noise[i] = cfg.beam_noise * rng.standard_normal((t, len(self.angles)))
            self.beam_lost[i] = rng.random((t, len(self.angles))) < cfg.beam_dropout
        self.missing[i] = False  # the target is in sight when the episode starts
        self.actuator[i] = 0.0
        self.lag_alpha[i] = dist.lag_alpha(cfg.dt, cfg.actuator_lag)
        self.commands[i] = 0.0  # straight at constant speed until the first command arrives
        self.delay[i] = round(cfg.actuator_delay / cfg.dt)
        self.past_actions[i] = 0.0

    def reset_worlds(self, worlds: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """:meth:`reset_world` for each index in ``worlds`` (with ``rngs[i]``), sensing once."""
        for i in worlds:
            self.reset_world(int(i), rngs[i], sense=False)
        self._sense(np.asarray(worlds, dtype=np.int64), new_episode=True)


    @property
    def ready(self) -> bool:
        """Every world has drawn an episode (or been restored from a checkpoint): stepping is
        defined."""
        return bool(self._drawn.all())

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
        k = np.minimum(self.steps, cfg.max_steps)  # this step's row of the noise
        if cfg.observed_commands:
            self.past_actions = np.concatenate([u[:, None], self.past_actions[:, :-1]], 1)

        response_accel, response_yaw = accel, yaw_rate
        if self.commands.shape[1]:  # the airframe flies the commands of ``delay`` steps ago
            queue = np.concatenate([self.commands, _columns(accel, yaw_rate)[:, None]], 1)
            response_accel, response_yaw = queue[self._rows, -1 - self.delay].T
            self.commands = queue[:, 1:]
        if cfg.brake_max > 0:  # an airframe that slows by drag alone brakes less than it pushes
            response_accel = np.maximum(response_accel, -cfg.brake_max)
        if self.lagged:  # the airframe follows its commands with a first-order lag
            self.actuator = dist.first_order_lag(
                self.actuator, _columns(response_accel, response_yaw),
                self.lag_alpha[:, None])
            response_accel, response_yaw = self.actuator[:, 0], self.actuator[:, 1]
        elif self.imu:
            self.actuator[:, 0], self.actuator[:, 1] = response_accel, response_yaw
        wind = self.wind
        if self.gusty:
            self.gust = self.gust_phi * self.gust + self.gust_drive[self._rows, k]
            wind = wind + self.gust
        self.uav = self.fly(response_accel, response_yaw, wind)
        self._advance_targets()
        if self.gnss_on:
            self.gnss_bias = self.gnss_phi * self.gnss_bias + self.gnss_drive[self._rows, k, :2]
        if self.misses:
            self.missing = dist.gilbert_elliott_step(self.missing, self.miss_u[self._rows, k],
                                                     self.miss_enter, self.miss_leave)
        self.steps += 1
        self._sense(slice(None), new_episode=False)

        # The steady-flight term weighs the commanded acceleration (the policy's effort).
        terms = reward_terms(self.distance, prev_distance, self.phi_rel, accel, self.readings,
                             self.collided, cfg)
        terminated = self.collided | self.lost
        truncated = (self.steps >= cfg.max_steps) & ~terminated
        return total_reward(terms, cfg), terms, terminated, truncated

    def _advance_targets(self) -> None:
        """Every target drives one step of its schedule (before the step count moves on)."""
        self.target = drive_targets(self.target, self.seg_end, self.turn_rates,
                                    self.target_accels if self.agile else None, self.steps,
                                    self.cfg)

    def _sense(self, idx: np.ndarray | slice, new_episode: bool) -> None:
        """Distance, bearing, sensor readings, collision and loss after a reset or a step, then
        what the UAV measures of them."""
        uav, target = self.uav[idx], self.target[idx]
        dx, dy = target[:, 0] - uav[:, 0], target[:, 1] - uav[:, 1]
        self.distance[idx] = np.hypot(dx, dy)
        self.phi_rel[idx] = wrap_angle(np.arctan2(dy, dx) - uav[:, HEADING])
        self.readings[idx], self.collided[idx] = self.range_and_collision(idx)
        self.lost[idx] = self.distance[idx] > self.cfg.detection_range
        rows = self._rows[idx]
        self._measure(rows)
        if self.tracker is not None:
            self._estimate(rows, new_episode)

    # ------------------------------------------------------------------ hooks
    # What a kind of world declares: the 2D point airframe and its geometry here; the team
    # world (env/team_world.py) adds teammates, the 3D world (env/flight3d.py) a flight
    # simulator, its ray casts and observation values of its own.
    def fly(self, accel: np.ndarray, yaw_rate: np.ndarray, wind: np.ndarray) -> np.ndarray:
        """The UAV states (N, 4) after one step flying ``accel`` and ``yaw_rate`` in ``wind``."""
        return uav_step(self.uav, accel, yaw_rate, wind, self.cfg)

    def range_and_collision(self, idx: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Range readings (K, B) and collision flags (K,) of the worlds ``idx``, now."""
        uav = self.uav[idx]
        return (range_readings(uav[:, :2], uav[:, HEADING], self.obstacles[idx], self.angles,
                               self.cfg.sensor_range),
                collided(uav[:, :2], self.obstacles[idx], self.cfg.collision_margin))

    def airframe_response(self) -> np.ndarray:
        """(N, 2): the acceleration and yaw rate the airframe responds with, as an IMU measures
        them; the point airframe responds with its (lagged) commands."""
        return self.actuator

    def observation_extras(self) -> tuple[ObservationField, ...]:
        """Fields this kind of world appends to the config's observation layout (none)."""
        return ()

    def observe_extras(self, obs: np.ndarray) -> None:
        """Write the :meth:`observation_extras` fields of ``obs`` (N, obs_dim), float64."""

    def observe_teammates(self, out: np.ndarray) -> None:
        """Fill ``out`` (N, 5 k) with what each UAV observes of its k nearest teammates (team
        worlds only)."""
        raise NotImplementedError("a single-UAV world has no teammates")

    def _measure(self, rows: np.ndarray) -> None:
        """The UAV's measurements in ``rows``: target range and bearing (noisy, held through
        missed detections), its own position (GNSS), the range readings (noise, dropouts)."""
        cfg = self.cfg
        k = np.minimum(self.steps[rows], cfg.max_steps)
        noise = self.obs_noise[rows, k]
        fresh = _columns(np.maximum(self.distance[rows] + noise[:, 0], 0.0),
                         wrap_angle(self.phi_rel[rows] + noise[:, 1]))
        if self.misses:
            fresh = np.where(self.missing[rows, None], self.measured[rows], fresh)
        self.measured[rows] = fresh
        self.position[rows] = self.uav[rows, :2]
        if self.gnss_on:
            self.position[rows] += self.gnss_bias[rows] + self.gnss_drive[rows, k, 2:]
        if self.noisy_beams:
            noisy = np.minimum(np.maximum(self.readings[rows] + self.beam_noise[rows, k], 0.0),
                               cfg.sensor_range)
            self.observed_readings[rows] = np.where(self.beam_lost[rows, k], cfg.sensor_range,
                                                    noisy)
        else:
            self.observed_readings[rows] = self.readings[rows]

    def _estimate(self, rows: np.ndarray, new_episode: bool) -> None:
        """Feed the measurements of ``rows`` to the target estimator."""
        assert self.tracker is not None
        z, cov = self._target_fix(rows)
        if new_episode:
            self.tracker.reset(rows, z, cov)
            return
        z[self.missing[rows]] = np.nan  # missed detection: the estimate coasts
        self.tracker.step(z, cov)

    def _target_fix(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured target position in world coordinates, from the observed UAV position,
        its heading and the measured range and bearing, with its covariance."""
        from uavtrack.estimation import polar_to_cartesian

        cfg = self.cfg
        return polar_to_cartesian(
            self.position[rows], self.uav[rows, HEADING], self.measured[rows, 0],
            self.measured[rows, 1], _sensor_std(cfg.distance_noise, 0.5),
            _sensor_std(cfg.bearing_noise, np.deg2rad(0.5)),
            _sensor_std(float(np.hypot(cfg.gnss_noise, cfg.gnss_bias)), 0.1))

    # ------------------------------------------------------------ observation
    def observation(self) -> np.ndarray:
        """(N, obs_dim) float32 observation of model §3.1, clipped to the observation space
        (its layout: ``self.layout``)."""
        return observe(self)

    # ------------------------------------------------------------------- info
    def info(self) -> dict[str, np.ndarray]:
        """Per-world info arrays; the single environment takes row 0 of each."""
        info = {
            "uav": self.uav.copy(),
            "target": self.target.copy(),
            "distance": self.distance.copy(),
            "phi_rel": self.phi_rel.copy(),
            "tracking": self.distance <= self.cfg.eligible_distance,
            "obstacles": self.obstacles.copy(),
            "collided": self.collided.copy(),
            "cost": step_cost(self.uav[:, :2], self.obstacles, self.collided,
                              self.cfg.cost_clearance),
            "lost": self.lost.copy(),
            "step": self.steps.copy(),
            "target_measurement": np.where(self.missing[:, None], np.nan, self.measured),
            "uav_position_measured": self.position.copy(),
        }
        if self.tracker is not None:
            info["target_estimate"] = self.tracker.x.copy()
            p = self.tracker.P
            info["target_estimate_cov_trace"] = p[:, 0, 0] + p[:, 1, 1]
        return info

    # ------------------------------------------------------------ checkpoints
    def close(self) -> None:
        """Free what the worlds hold outside Python (nothing here; the 3D worlds' simulators)."""

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Copies of every array that holds the worlds' state (for checkpoints)."""
        arrays = {n: np.array(getattr(self, n)) for n in (*STATE_ARRAYS, *DISTURBANCE_ARRAYS)}
        if self.tracker is not None:
            arrays.update({f"estimator.{n}": a for n, a in self.tracker.state().items()})
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_arrays`. A checkpoint from before a disturbance existed lacks
        its arrays: their defaults stand (and, from before any, the measurements are
        recomputed)."""
        for n in STATE_ARRAYS:
            getattr(self, n)[...] = arrays[n]
        for n in DISTURBANCE_ARRAYS:
            if n in arrays:
                getattr(self, n)[...] = arrays[n]
        if "measured" not in arrays:
            self._measure(self._rows)
        if self.tracker is not None:
            self.tracker.load_state({n.removeprefix("estimator."): a for n, a in arrays.items()
                                     if n.startswith("estimator.")})
        self._drawn[:] = True


def path_of(target: np.ndarray, seg_end: np.ndarray, turn_rates: np.ndarray,
            accels: np.ndarray | None, cfg: WorldConfig) -> Callable[[float], np.ndarray]:
    """target_at(metres): the state of a target starting at ``target`` [x, y, heading, speed]
    with this turn schedule (and ``accels``: an agile one) after driving that far (obstacle
    placement)."""
    if accels is None:
        horizon = round(cfg.obstacle_along_max / (cfg.target_speed * cfg.dt))
        path = target_path(target, seg_end, turn_rates, horizon, cfg.dt)

        def target_at(metres: float) -> np.ndarray:
            return path[min(round(metres / (cfg.target_speed * cfg.dt)), horizon)]

        return target_at
    horizon = round(cfg.obstacle_along_max / (cfg.target_speed_min * cfg.dt))
    path = accelerating_target_path(target, seg_end, turn_rates, accels, horizon, cfg)
    driven = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(path[:, :2], axis=0).T))))

    def target_at_agile(metres: float) -> np.ndarray:
        return path[min(int(np.searchsorted(driven, metres)), horizon)]

    return target_at_agile


def drive_targets(target: np.ndarray, seg_end: np.ndarray, turn_rates: np.ndarray,
                  accels: np.ndarray | None, steps: np.ndarray, cfg: WorldConfig) -> np.ndarray:
    """Targets (N, 4) after one step of their schedules (N, S) at step counts ``steps`` (N,);
    ``accels``: agile targets' accelerations per segment."""
    turn = scheduled_turn_rate(seg_end, turn_rates, steps)
    if accels is not None:
        target_accel = scheduled_turn_rate(seg_end, accels, steps)
        return accelerating_target_step(target, turn, target_accel, cfg.dt,
                                        cfg.target_speed_min, cfg.target_speed_max)
    return target_step(target, turn, cfg.dt)


def _columns(*columns: np.ndarray) -> np.ndarray:
    """``np.stack(columns, axis=1)`` of 1-D arrays (the same array), without np.stack's Python
    overhead, which at a few worlds costs more than the step's arithmetic."""
    out = np.empty((len(columns[0]), len(columns)), dtype=np.result_type(*columns))
    for j, column in enumerate(columns):
        out[:, j] = column
    return out


def _sensor_std(value: float, floor: float) -> float:
    """The standard deviation the estimator assumes: the configured one, at least ``floor``."""
    return max(float(value), floor)


def _make_tracker(cfg: WorldConfig, n: int) -> IMMTracker:
    """The target estimator; its CT models turn at 0.8 x the largest target turn rate (tuned:
    docs/model.md §8.2), at least its default 0.25 rad/s."""
    from uavtrack.estimation import IMMTracker

    return IMMTracker(n, cfg.dt, turn_rate=max(0.25, 0.8 * cfg.upper("target_omega_max")))
