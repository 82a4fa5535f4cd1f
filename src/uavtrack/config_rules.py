"""The checks between WorldConfig fields (uavtrack.config validates every config with them),
and the values its choice fields take."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from uavtrack.limits import REWARD_MAX
from uavtrack.observation_layout import OBSERVATION_MODES

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

TARGET_MOTIONS = ("cv", "ct", "random")
ESTIMATORS = ("none", "imm")
ASSIGNMENTS = ("hungarian", "fixed")
MAX_PATH_STEPS = 1_000_000
"""Most steps of the target's path that obstacle placement computes (obstacle_along_max /
(target_speed * dt); 300 by default): a slower target would need gigabytes for it."""
# Checks between fields, in order: (field named in the error, is_bad(config), why). ``why`` is
# formatted with the config as ``c``, e.g. "must be below v_max={c.v_max}".
RULES: tuple[tuple[str, Callable[[WorldConfig], bool], str], ...] = (
    ("v_min", lambda c: c.v_min >= c.v_max, "must be below v_max={c.v_max}"),
    ("uav_speed0", lambda c: not c.v_min <= c.uav_speed0 <= c.v_max,
     "must lie in [v_min, v_max] = [{c.v_min}, {c.v_max}]"),
    ("segment_max", lambda c: c.segment_max < c.segment_min,
     "must be >= segment_min={c.segment_min}"),
    ("segment_min", lambda c: round(c.segment_min / c.dt) < 1,
     "must last at least one step dt={c.dt}"),
    ("obstacle_radius_max", lambda c: c.obstacle_radius_max < c.obstacle_radius_min,
     "must be >= obstacle_radius_min={c.obstacle_radius_min}"),
    ("obstacle_along_max", lambda c: c.obstacle_along_max < c.obstacle_along_min,
     "must be >= obstacle_along_min={c.obstacle_along_min}"),
    ("sensor_angles_deg", lambda c: len(c.sensor_angles_deg) < 1, "must hold at least 1 sensor"),
    ("sensor_angles_deg",
     lambda c: any(not math.isfinite(a) or abs(a) > 180 for a in c.sensor_angles_deg),
     "must hold finite angles in [-180, 180]"),
    ("target_distance_max", lambda c: c.target_distance_max < c.target_distance_min,
     "must be >= target_distance_min={c.target_distance_min}"),
    ("eligible_distance", lambda c: c.eligible_distance >= c.detection_range,
     "must be below detection_range={c.detection_range}"),
    ("target_distance_max", lambda c: c.target_distance_max > c.detection_range,
     "must not exceed detection_range={c.detection_range}"),
    ("reward_weights",
     lambda c: len(c.reward_weights) != 4 or any(not math.isfinite(w) for w in c.reward_weights),
     "must be 4 finite numbers"),
    ("reward_weights", lambda c: any(abs(w) > REWARD_MAX for w in c.reward_weights),
     f"must be at most {REWARD_MAX:g} in magnitude (rewards must stay inside float32)"),
    # At v_min against the wind the ground speed must stay positive: every commanded speed
    # then makes headway, and the UAV can always close on a target that stands still.
    ("wind_speed", lambda c: c.wind_speed > 0 and c.wind_speed >= c.v_min,
     "must be below v_min={c.v_min} so that the UAV makes headway against it"),
    ("target_motion", lambda c: c.target_motion not in TARGET_MOTIONS,
     f"must be one of {TARGET_MOTIONS}"),
    ("observation", lambda c: c.observation not in OBSERVATION_MODES,
     f"must be one of {tuple(OBSERVATION_MODES)}"),
    ("observed_commands", lambda c: c.observed_commands > c.max_steps,
     "must not exceed the episode, max_steps = {c.max_steps}"),
    ("estimator", lambda c: c.estimator not in ESTIMATORS, f"must be one of {ESTIMATORS}"),
    ("miss_burst", lambda c: c.miss_probability / (1.0 - c.miss_probability) > c.miss_burst,
     "must be >= miss_probability / (1 - miss_probability) = "
     "{c.miss_probability}/(1 - {c.miss_probability}) for a Gilbert-Elliott chain"),
    ("actuator_delay", lambda c: round(c.actuator_delay / c.dt) > c.max_steps,
     "must not exceed the episode, max_steps * dt = {c.max_steps} * {c.dt} s"),
    ("target_speed_max", lambda c: c.target_speed_max < c.target_speed_min,
     "must be >= target_speed_min={c.target_speed_min}"),
    ("target_speed", lambda c: c.target_accel_max > 0
     and not c.target_speed_min <= c.target_speed <= c.target_speed_max,
     "must lie in [target_speed_min, target_speed_max] = [{c.target_speed_min}, "
     "{c.target_speed_max}] when target_accel_max > 0"),
    ("separation", lambda c: c.separation >= c.sensor_range,
     "must be below sensor_range={c.sensor_range} (the beams must see a teammate first)"),
    ("assignment", lambda c: c.assignment not in ASSIGNMENTS, f"must be one of {ASSIGNMENTS}"),
    ("max_steps", lambda c: _world_too_big(c, "max_steps"),
     "is too long: one world's per-step rows would not fit in this machine's memory"),
    ("num_obstacles", lambda c: _world_too_big(c, "num_obstacles"),
     "is too many: one world's obstacles would not fit in this machine's memory"),
    ("target_speed", lambda c: c.num_obstacles > 0 and c.upper("target_accel_max") == 0
     and c.obstacle_along_max > MAX_PATH_STEPS * c.target_speed * c.dt,
     "is too slow to place obstacles: driving obstacle_along_max={c.obstacle_along_max} m "
     f"takes more than {MAX_PATH_STEPS} steps of dt={{c.dt}} s"),
    # an agile target's path is laid out at its lowest speed (env/world.py, _path_of)
    ("target_speed_min", lambda c: c.num_obstacles > 0 and c.upper("target_accel_max") > 0
     and c.obstacle_along_max > MAX_PATH_STEPS * c.target_speed_min * c.dt,
     "is too slow to place obstacles behind an agile target: driving obstacle_along_max="
     f"{{c.obstacle_along_max}} m takes more than {MAX_PATH_STEPS} steps of dt={{c.dt}} s"),
)


def _world_too_big(c: WorldConfig, name: str) -> bool:
    """One world's rows for field ``name`` (max_steps: per-step schedules and noise;
    num_obstacles: its obstacles) need more than the machine's memory."""
    from uavtrack.limits import memory_limit, world_bytes

    return world_bytes(c)[name] > memory_limit()
