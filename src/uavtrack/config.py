"""All parameters of the tracking world (docs/model.md §1-3) in one typed, validated place.

Values marked **[P]** are stated in the paper (Li et al., Defence Technology 17(2), 2021);
values marked **[R]** are *our reconstruction*: the paper's parameter tables were lost, so we
chose physically sensible, learnable values; docs/model.md gives each with its formula, and for
tuned values the measurement behind the change. Change them through keyword arguments,
:meth:`WorldConfig.replace`, or a TOML file (:func:`load_world_config`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from uavtrack.config_rules import (  # noqa: F401  (the choices re-exported)
    ASSIGNMENTS,
    ESTIMATORS,
    RULES,
    TARGET_MOTIONS,
)
from uavtrack.errors import ConfigError
from uavtrack.limits import WORLD, check_ranges
from uavtrack.observation_layout import (  # noqa: F401  (re-exported)
    NEIGHBOUR_VALUES,
    OBSERVATION_MODES,
    ObservationLayout,
    observation_layout,
)

TASKS: dict[str, dict[str, Any]] = {
    # docs/model.md §2: the task decomposition of the paper [P].
    "cv": {"target_motion": "cv", "num_obstacles": 0},
    "maneuver": {"target_motion": "random", "num_obstacles": 0},
    "obstacles": {"target_motion": "random", "num_obstacles": 3},
    # docs/model.md §12: the final task flown by a team (uavtrack.multi).
    "multi": {"target_motion": "random", "num_obstacles": 3, "num_uavs": 2, "num_targets": 2},
}
# Fields that [world.randomize] may draw per episode (all are used only at reset or through
# per-world values set there).
RANDOMIZABLE = ("wind_speed", "gust_intensity", "gnss_noise", "gnss_bias", "distance_noise",
                "bearing_noise", "miss_probability", "beam_noise", "beam_dropout",
                "actuator_lag", "actuator_delay", "target_omega_max", "target_accel_max")
_RANDOMIZE_RANK = {name: i for i, name in enumerate(RANDOMIZABLE)}  # unknown keys last


@dataclass(frozen=True)
class WorldConfig:
    """Parameters of the UAV tracking world. Units: metres, seconds, radians."""

    # --- UAV kinematics (docs/model.md §1.1) ---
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

    # --- target motion (docs/model.md §1.2) ---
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

    # --- obstacles (docs/model.md §1.3) ---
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
    """Centres are offset sideways from the target's path by up to +-this [m]. [R] (tuned: 20 m
    put nearly every obstacle across the target's path, and tracking within D_e past it was
    out of reach; see docs/results, "Tuning for the quality target")"""
    obstacle_gap: float = 10.0
    """Least free space between two obstacles, and between an obstacle and the UAV start [m]. [R]"""

    # --- range sensors (docs/model.md §1.3) ---
    sensor_angles_deg: tuple[float, ...] = (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0)
    """Beam directions relative to the UAV heading [deg]; 7 beams [P], angles [R]."""
    sensor_range: float = 50.0
    """Sensor range L_s [m]. [R]"""

    # --- initial conditions (docs/model.md §1.4) ---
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

    # --- reward (docs/model.md §3.3) ---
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

    # --- observation (docs/model.md §3.1) ---
    observation: str = "paper"
    """'paper': the 12 values of model §3.1; 'relative': those plus the target's velocity relative
    to the UAV in the UAV's body frame (14 values); 'estimated': D and phi_rel from the target
    estimate, its relative velocity and uncertainty (15 values, §8.2); 'estimated-imu': those
    plus the acceleration and yaw rate the airframe responds with, as an IMU measures them
    (17 values, §8.2)."""
    observed_commands: int = 0
    """The policy's last this-many actions (as sent, in [-1, 1], newest first) appended to the
    observation (2 values each): what is still on its way to an airframe with a dead time or a
    lag (``actuator_delay``, ``actuator_lag``); 0: none."""
    position_scale: float = 1000.0
    """x and y are divided by this in the observation [m]. [R]"""

    # --- harder evaluation conditions (docs/model.md §4.4; all off by default) ---
    wind_speed: float = 0.0
    """Constant wind drifting the UAV, random direction per episode [m/s]."""
    distance_noise: float = 0.0
    """Standard deviation of Gaussian noise on the observed D [m]."""
    bearing_noise: float = 0.0
    """Standard deviation of Gaussian noise on the observed phi_rel [rad]."""

    # --- disturbances and imperfect sensing (docs/model.md §8; all off by default) ---
    gust_intensity: float = 0.0
    """Gusts on top of the mean wind: standard deviation per axis of a first-order Gauss-Markov
    process [m/s]."""
    gust_time: float = 2.0
    """Correlation time of the gusts [s]."""
    gnss_noise: float = 0.0
    """White noise on the UAV's own observed position, standard deviation per axis [m]."""
    gnss_bias: float = 0.0
    """Slowly drifting bias of the observed position: stationary standard deviation per axis of
    a first-order Gauss-Markov process [m]."""
    gnss_bias_time: float = 60.0
    """Correlation time of the position bias [s]."""
    miss_probability: float = 0.0
    """Share of steps without a target measurement (missed detections), in [0, 1)."""
    miss_burst: float = 1.0
    """Mean length of a run of missed detections [steps] (two-state Gilbert-Elliott chain);
    1 with miss_probability p gives runs of exactly one step."""
    beam_noise: float = 0.0
    """Standard deviation of Gaussian noise on each observed range reading [m]."""
    beam_dropout: float = 0.0
    """Probability per beam and step that a reading is lost (reads L_s: no return)."""
    actuator_lag: float = 0.0
    """Time constant of a first-order response of acceleration and yaw rate to their commands
    [s]; 0: immediate."""
    actuator_delay: float = 0.0
    """Dead time between a command and the start of the airframe's response [s], rounded to
    whole steps (a fixed-wing's roll-in starts 0.2 s after the command, docs/model.md §9; or a
    companion computer's latency): the airframe flies the command of that many steps ago, and
    straight at constant speed over the first steps of an episode; 0: none."""
    brake_max: float = 0.0
    """Largest deceleration the airframe responds with [m/s^2] (a fixed-wing slows by drag:
    about 1.2-1.7 in the 3D world, docs/model.md §9); 0: a_max, as it accelerates."""
    collision_margin: float = 0.0
    """Clearance [m] the UAV's centre must keep from an obstacle's edge: a collision when it is
    nearer a centre than the radius plus this (a half wing span, or a margin to train with);
    0: the UAV is a point. The range readings still measure from the centre."""
    cost_clearance: float = 5.0
    """Near-miss clearance of ``info["cost"]`` [m]: 1 on a collision, else
    max(0, 1 - gap / cost_clearance) with gap the distance from the UAV to the nearest
    obstacle edge (the Safety-Gymnasium convention of a per-step cost; the reward ignores it)."""
    target_accel_max: float = 0.0
    """Agile targets: each CV/CT segment of the random target also accelerates at a rate
    uniform in +-this [m/s^2], its speed kept in [target_speed_min, target_speed_max]."""
    target_speed_min: float = 10.0
    """Lowest target speed of an accelerating target [m/s]."""
    target_speed_max: float = 30.0
    """Highest target speed of an accelerating target [m/s]."""
    estimator: str = "none"
    """'imm': an interacting-multiple-model filter estimates the target from the measurements
    (info ``target_estimate``); observation 'estimated' turns it on too."""
    randomize: dict[str, Any] = dataclasses.field(default_factory=dict, hash=False)
    """Domain randomisation: field -> ``{low = a, high = b}`` (uniform) or a list of values
    (one drawn uniformly), drawn per episode and world at reset from the world's generator.
    Fields: see ``RANDOMIZABLE``."""

    # --- teams (docs/model.md §12; the single-UAV world is 1 x 1) ---
    num_uavs: int = 1
    """UAVs flying in each world (uavtrack.multi; the single-UAV envs need 1)."""
    num_targets: int = 1
    """Ground targets in each world; each drives its own schedule, with ``num_obstacles``
    obstacles along its path."""
    separation: float = 5.0
    """Two UAVs nearer than this [m] collide (both are out); the range beams see a teammate as
    a disc of half this radius, and ``info["cost"]`` grows inside ``cost_clearance`` of it."""
    team_neighbours: int = 3
    """Each UAV observes its this-many nearest teammates (fewer in smaller teams): presence,
    relative position and relative velocity in its body frame, 5 values each."""
    assignment: str = "hungarian"
    """How a UAV is given a target: 'hungarian' (the least total distance from the UAVs to the
    team's last fix of each target, every step; UAVs beyond the targets' count share them
    evenly) or 'fixed' (UAV m keeps target m mod num_targets)."""
    reassign_margin: float = 10.0
    """'hungarian' changes the assignment only when that saves more than this total distance
    [m]: no switching back and forth between two near-equal assignments."""

    def __post_init__(self) -> None:
        for name in ("sensor_angles_deg", "reward_weights"):
            value = getattr(self, name)
            try:
                object.__setattr__(self, name, tuple(float(a) for a in value))
            except (TypeError, ValueError):
                raise ConfigError(
                    f"WorldConfig.{name} must be a list of numbers, got {value!r}") from None
        if isinstance(self.randomize, dict):
            # Episodes draw the fields in this order: RANDOMIZABLE's, not the order a file
            # lists them in (a saved config.json comes back with its keys sorted).
            object.__setattr__(self, "randomize", dict(sorted(
                self.randomize.items(),
                key=lambda item: _RANDOMIZE_RANK.get(item[0], len(_RANDOMIZE_RANK)))))
        _validate(self)

    # Derived quantities used by the physics, kept here so they have one definition.
    @functools.cached_property
    def observation_layout(self) -> ObservationLayout:
        """The observation's fields, offsets, scaling and bounds (uavtrack.observation_layout)."""
        return observation_layout(self)

    @property
    def obs_dim(self) -> int:
        return self.observation_layout.size

    @property
    def is_team(self) -> bool:
        """More than one UAV or target: a world of uavtrack.multi."""
        return self.num_uavs > 1 or self.num_targets > 1

    @property
    def neighbours(self) -> int:
        """Teammates each UAV observes (the team block ends its observation)."""
        return min(self.team_neighbours, self.num_uavs - 1)

    @property
    def uses_estimator(self) -> bool:
        return self.estimator == "imm" or self.estimated_observation

    @property
    def estimated_observation(self) -> bool:
        """The observation is built from the target estimate ('estimated', 'estimated-imu')."""
        return self.observation in ("estimated", "estimated-imu")

    def upper(self, name: str) -> float:
        """The largest value field ``name`` takes in any episode (its randomize bound)."""
        value = float(getattr(self, name))
        if name in self.randomize:
            return max(value, *randomize_bounds(name, self.randomize[name]))
        return value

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
        raise ConfigError(f"WorldConfig: unknown keys {sorted(unknown)}")


def _fail(c: WorldConfig, name: str, why: str) -> NoReturn:
    raise ConfigError(f"WorldConfig.{name} {why}, got {getattr(c, name)!r}")


def _type_problem(type_name: str, value: Any) -> str | None:
    """Why ``value`` does not fit a field annotated ``type_name``, or None if it fits."""
    if type_name in ("float", "int") and (
        isinstance(value, bool) or not isinstance(value, int | float)
    ):
        return f"must be a number ({type_name})"
    if type_name == "int" and not isinstance(value, int):
        return "must be an integer"
    if type_name == "str" and not isinstance(value, str):
        return "must be a string"
    if isinstance(value, float) and not math.isfinite(value):
        return "must be finite"
    return None


def _validate(c: WorldConfig) -> None:
    """Raise ConfigError naming the first invalid field: types, ranges (uavtrack.limits.WORLD),
    then the rules between fields."""
    for f in dataclasses.fields(c):
        why = _type_problem(str(f.type), getattr(c, f.name))
        if why is not None:
            _fail(c, f.name, why)
    check_ranges("WorldConfig", c, WORLD)
    if not isinstance(c.randomize, dict):  # before the rules, which read its ranges
        raise ConfigError(f"WorldConfig.randomize must be a table, got {c.randomize!r}")
    for name, is_bad, why in RULES:
        if is_bad(c):
            _fail(c, name, why.format(c=c))
    _validate_randomize(c)


def _validate_randomize(c: WorldConfig) -> None:
    """Each [world.randomize] entry: a RANDOMIZABLE field with a valid range or list; every
    value it can draw must give a valid config."""
    if not isinstance(c.randomize, dict):
        raise ConfigError(f"WorldConfig.randomize must be a table, got {c.randomize!r}")
    for name, spec in c.randomize.items():
        where = f"WorldConfig.randomize.{name}"
        if name not in RANDOMIZABLE:
            raise ConfigError(f"{where}: cannot be randomised; allowed: {list(RANDOMIZABLE)}")
        values = randomize_bounds(name, spec)
        for v in values:
            try:
                changes: dict[str, Any] = {"randomize": {}, name: v}
                dataclasses.replace(c, **changes)
            except ConfigError as e:
                raise ConfigError(f"{where}: the value {v!r} is invalid: {e}") from None


def randomize_bounds(name: str, spec: Any) -> list[float]:
    """The extreme values a randomize entry can draw (checking its form): [low, high] of a
    range, or every value of a list."""
    where = f"WorldConfig.randomize.{name}"

    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    if isinstance(spec, dict):
        if set(spec) != {"low", "high"} or not all(number(spec[k]) for k in ("low", "high")):
            raise ConfigError(f"{where} must be {{low = number, high = number}} or a list of "
                              f"numbers, got {spec!r}")
        if spec["low"] > spec["high"]:
            raise ConfigError(f"{where}: low {spec['low']} > high {spec['high']}")
        return [float(spec["low"]), float(spec["high"])]
    if isinstance(spec, list | tuple) and spec and all(number(v) for v in spec):
        return [float(v) for v in spec]
    raise ConfigError(f"{where} must be {{low = number, high = number}} or a non-empty list of "
                      f"numbers, got {spec!r}")


CONDITIONS = ("field", "airframe")
"""Shipped condition sets (``presets/conditions/<name>.toml``), e.g. ``--config field``."""


def conditions_path(name: str) -> Path:
    """The TOML file of a shipped condition set."""
    from importlib import resources

    if name not in CONDITIONS:
        raise ConfigError(f"unknown condition set {name!r}; shipped: {list(CONDITIONS)}")
    return Path(str(resources.files("uavtrack") / "presets" / "conditions" / f"{name}.toml"))


def conditions(name: str) -> dict[str, Any]:
    """The [world] fields of a shipped condition set."""
    from uavtrack.storage.files import read_toml

    return dict(read_toml(conditions_path(name))["world"])


def world_config(task: str | None = None, **overrides: Any) -> WorldConfig:
    """The config of a task ('cv', 'maneuver', 'obstacles') with keyword overrides."""
    base: dict[str, Any] = {}
    if task is not None:
        if not isinstance(task, str) or task not in TASKS:
            raise ConfigError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
        base.update(TASKS[task])
    base.update(overrides)
    _check_keys(base)
    return WorldConfig(**base)


def load_world_config(path: str | Path, task: str | None = None) -> WorldConfig:
    """Read a TOML file of WorldConfig fields (a top-level table ``[world]`` or bare keys).

    Errors are ``ConfigError`` messages that start with the file's path.
    """
    from uavtrack.storage.files import read_toml

    data = read_toml(path)
    data = data.get("world", data)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: [world] must be a table")
    try:
        return world_config(task, **data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
