"""All parameters of the tracking world (SPEC sections 1-3) in one typed, validated place.

Every default is the SPEC's. Values marked **[P]** are stated in the paper (Li et al., Defence
Technology 17(2), 2021); values marked **[R]** are *our reconstruction*: the paper's parameter
tables were lost, so we chose physically sensible, learnable values. Change them through keyword
arguments, :meth:`WorldConfig.replace`, or a TOML file (:func:`load_world_config`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

TASKS: dict[str, dict[str, Any]] = {
    # SPEC section 2: the task decomposition of the paper [P].
    "cv": {"target_motion": "cv", "num_obstacles": 0},
    "maneuver": {"target_motion": "random", "num_obstacles": 0},
    "obstacles": {"target_motion": "random", "num_obstacles": 3},
}
TARGET_MOTIONS = ("cv", "ct", "random")
OBSERVATION_MODES = {"paper": 12, "relative": 14}


@dataclass(frozen=True)
class WorldConfig:
    """Parameters of the UAV tracking world. Units: metres, seconds, radians."""

    # --- UAV kinematics (SPEC 1.1) ---
    dt: float = 0.1
    """Integration step [s]. [P]"""
    max_steps: int = 400
    """Episode length in steps (40 s fuel limit); the episode is truncated after it. [P]"""
    uav_speed0: float = 20.0
    """Initial UAV speed [m/s]. [P]"""
    v_min: float = 10.0
    """Lowest UAV speed [m/s]. [R]"""
    v_max: float = 40.0
    """Highest UAV speed [m/s]. [R]"""
    a_max: float = 5.0
    """Largest acceleration magnitude [m/s^2]; action u_0 = 1 maps to it. [R]"""
    omega_max: float = math.pi / 4
    """Largest yaw rate [rad/s]; action u_1 = 1 maps to it. [R]"""

    # --- target motion (SPEC 1.2) ---
    target_motion: str = "random"
    """'cv' (straight line), 'ct' (one turn rate per episode) or 'random' (CV/CT segments)."""
    target_speed: float = 20.0
    """Ground target speed [m/s]. [P]"""
    segment_min: float = 2.0
    """Shortest CV/CT segment of the random target [s]. [R]"""
    segment_max: float = 8.0
    """Longest CV/CT segment of the random target [s]. [R]"""
    target_omega_max: float = 0.3
    """Turn rates of CT segments are uniform in +-this [rad/s]. [R]"""
    ct_probability: float = 0.5
    """Probability that a random segment is CT rather than CV. [R]"""

    # --- obstacles (SPEC 1.3) ---
    num_obstacles: int = 3
    """Number of circular threat zones. [P] (3 in the final task)"""
    obstacle_radius_min: float = 10.0
    """Smallest obstacle radius [m]. [R]"""
    obstacle_radius_max: float = 25.0
    """Largest obstacle radius [m]. [R]"""
    obstacle_along_min: float = 100.0
    """Obstacle centres lie this far or farther along the path the target drives [m]. [R]"""
    obstacle_along_max: float = 600.0
    """... and at most this far along it [m]. [R]"""
    obstacle_lateral: float = 40.0
    """Centres are offset sideways from the nominal path by up to +-this [m]. [R] (tuned: 20 m
    put nearly every obstacle across the target's path, and tracking within D_e past it was
    out of reach; see docs/results, "Tuning for the quality target")"""
    obstacle_gap: float = 10.0
    """Least free space between two obstacles, and between an obstacle and the UAV start [m]. [R]"""

    # --- range sensors (SPEC 1.3) ---
    sensor_angles_deg: tuple[float, ...] = (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0)
    """Beam directions relative to the UAV heading [deg]; 7 beams [P], angles [R]."""
    sensor_range: float = 50.0
    """Sensor range L_s [m]. [R]"""

    # --- initial conditions (SPEC 1.4) ---
    uav_heading_spread_deg: float = 30.0
    """UAV heading is uniform in +-this around east [deg]. [R]"""
    target_distance_min: float = 30.0
    """Initial UAV-target distance, lower bound [m]. [R]"""
    target_distance_max: float = 80.0
    """Initial UAV-target distance, upper bound [m]. [R]"""
    target_bearing_spread_deg: float = 45.0
    """Target bearing within +-this of the UAV heading [deg]. [R]"""
    target_heading_spread_deg: float = 45.0
    """Target heading within +-this of the UAV heading [deg]. [R]"""

    # --- reward (SPEC 3.3) ---
    detection_range: float = 200.0
    """L_T: beyond it the target is lost and the episode terminates [m]. [R]"""
    eligible_distance: float = 20.0
    """D_e: within it the UAV is tracking and earns +1 [m]. [R]"""
    xi1: float = 1.0
    """Weight of the closing-speed part of the track reward. [R]"""
    xi2: float = 0.5
    """Weight of the distance part of the track reward. [R]"""
    lost_penalty: float = -10.0
    """Track reward when the target is lost. [R]"""
    collision_penalty: float = -33.3
    """Safety reward on collision, before lambda_4: a collision costs lambda_4 * 33.3 = 10. [R]
    (tuned with lambda_4, see below)"""
    reward_weights: tuple[float, float, float, float] = (1.0, 0.3, 0.1, 0.3)
    """lambda_1..4 for the track, course, steady-flight and safety terms. [R] (tuned:
    lambda_4 = 1.0 made the proximity term outweigh tracking near obstacles; with 0.3, and the
    collision penalty raised so that a collision still costs 10, tracking rose with no more
    collisions; see docs/results, "Tuning for the quality target")"""

    # --- observation (SPEC 3.1) ---
    observation: str = "paper"
    """'paper': the 12 values of SPEC 3.1; 'relative': those plus the target's velocity relative
    to the UAV in the UAV's body frame (14 values)."""
    position_scale: float = 1000.0
    """x and y are divided by this in the observation [m]. [R]"""

    # --- harder evaluation conditions (SPEC 4.4; all off by default) ---
    wind_speed: float = 0.0
    """Constant wind drifting the UAV, random direction per episode [m/s]."""
    distance_noise: float = 0.0
    """Standard deviation of Gaussian noise on the observed D [m]."""
    bearing_noise: float = 0.0
    """Standard deviation of Gaussian noise on the observed phi_rel [rad]."""

    def __post_init__(self) -> None:
        for name in ("sensor_angles_deg", "reward_weights"):
            value = getattr(self, name)
            try:
                object.__setattr__(self, name, tuple(float(a) for a in value))
            except (TypeError, ValueError):
                raise ValueError(
                    f"WorldConfig.{name} must be a list of numbers, got {value!r}") from None
        _validate(self)

    # Derived quantities used by the physics, kept here so they have one definition.
    @property
    def obs_dim(self) -> int:
        # [x, y, v, phi_rel, D] + one reading per beam (+ 2 relative-velocity values).
        extra = OBSERVATION_MODES[self.observation] - OBSERVATION_MODES["paper"]
        return 5 + len(self.sensor_angles_deg) + extra

    @property
    def v_mid(self) -> float:
        return 0.5 * (self.v_min + self.v_max)

    @property
    def v_half(self) -> float:
        return 0.5 * (self.v_max - self.v_min)

    @property
    def sensor_angles(self) -> tuple[float, ...]:
        return tuple(math.radians(a) for a in self.sensor_angles_deg)

    def replace(self, **changes: Any) -> WorldConfig:
        """A copy with ``changes`` applied (validated)."""
        _check_keys(changes)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check_keys(keys: Any) -> None:
    unknown = set(keys) - {f.name for f in dataclasses.fields(WorldConfig)}
    if unknown:
        raise ValueError(f"WorldConfig: unknown keys {sorted(unknown)}")


def _validate(c: WorldConfig) -> None:
    def fail(name: str, why: str) -> None:
        raise ValueError(f"WorldConfig.{name} {why}, got {getattr(c, name)!r}")

    for f in dataclasses.fields(c):
        value = getattr(c, f.name)
        if f.type in ("float", "int") and (
            isinstance(value, bool) or not isinstance(value, int | float)
        ):
            fail(f.name, f"must be a number ({f.type})")
        if f.type == "int" and not isinstance(value, int):
            fail(f.name, "must be an integer")
        if f.type == "str" and not isinstance(value, str):
            fail(f.name, "must be a string")
        if isinstance(value, float) and not math.isfinite(value):
            fail(f.name, "must be finite")

    positive = ["dt", "uav_speed0", "v_max", "a_max", "omega_max", "target_speed", "segment_min",
                "sensor_range", "detection_range", "eligible_distance", "position_scale",
                "target_distance_min"]
    for name in positive:
        if getattr(c, name) <= 0:
            fail(name, "must be > 0")
    non_negative = ["v_min", "target_omega_max", "obstacle_radius_min", "obstacle_gap",
                    "obstacle_lateral", "obstacle_along_min", "xi1", "xi2", "wind_speed",
                    "distance_noise", "bearing_noise", "uav_heading_spread_deg",
                    "target_bearing_spread_deg", "target_heading_spread_deg", "num_obstacles"]
    for name in non_negative:
        if getattr(c, name) < 0:
            fail(name, "must be >= 0")
    if c.max_steps < 1:
        fail("max_steps", "must be >= 1")
    if c.v_min >= c.v_max:
        fail("v_min", f"must be below v_max={c.v_max}")
    if not c.v_min <= c.uav_speed0 <= c.v_max:
        fail("uav_speed0", f"must lie in [v_min, v_max] = [{c.v_min}, {c.v_max}]")
    if c.segment_max < c.segment_min:
        fail("segment_max", f"must be >= segment_min={c.segment_min}")
    if round(c.segment_min / c.dt) < 1:
        fail("segment_min", f"must last at least one step dt={c.dt}")
    if not 0.0 <= c.ct_probability <= 1.0:
        fail("ct_probability", "must be in [0, 1]")
    if c.obstacle_radius_max < c.obstacle_radius_min:
        fail("obstacle_radius_max", f"must be >= obstacle_radius_min={c.obstacle_radius_min}")
    if c.obstacle_along_max < c.obstacle_along_min:
        fail("obstacle_along_max", f"must be >= obstacle_along_min={c.obstacle_along_min}")
    if len(c.sensor_angles_deg) < 1:
        fail("sensor_angles_deg", "must hold at least 1 sensor")
    if any(not math.isfinite(a) or abs(a) > 180 for a in c.sensor_angles_deg):
        fail("sensor_angles_deg", "must hold finite angles in [-180, 180]")
    if c.target_distance_max < c.target_distance_min:
        fail("target_distance_max", f"must be >= target_distance_min={c.target_distance_min}")
    if c.eligible_distance >= c.detection_range:
        fail("eligible_distance", f"must be below detection_range={c.detection_range}")
    if c.target_distance_max > c.detection_range:
        fail("target_distance_max", f"must not exceed detection_range={c.detection_range}")
    if len(c.reward_weights) != 4 or any(not math.isfinite(w) for w in c.reward_weights):
        fail("reward_weights", "must be 4 finite numbers")
    if c.target_motion not in TARGET_MOTIONS:
        fail("target_motion", f"must be one of {TARGET_MOTIONS}")
    if c.observation not in OBSERVATION_MODES:
        fail("observation", f"must be one of {tuple(OBSERVATION_MODES)}")


def world_config(task: str | None = None, **overrides: Any) -> WorldConfig:
    """The config of a task ('cv', 'maneuver', 'obstacles') with keyword overrides."""
    base: dict[str, Any] = {}
    if task is not None:
        if task not in TASKS:
            raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
        base.update(TASKS[task])
    base.update(overrides)
    _check_keys(base)
    return WorldConfig(**base)


def load_world_config(path: str | Path, task: str | None = None) -> WorldConfig:
    """Read a TOML file of WorldConfig fields (a top-level table ``[world]`` or bare keys)."""
    from uavtrack.io import read_toml

    data = read_toml(path)
    data = data.get("world", data)
    return world_config(task, **data)
