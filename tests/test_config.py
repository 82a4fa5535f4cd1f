"""WorldConfig: the defaults of docs/model.md, validation errors that name the field, TOML."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import pytest

import uavtrack  # noqa: F401  (registers the ids)
from uavtrack import UAVTrackingEnv, UAVTrackingVectorEnv, WorldConfig, load_world_config
from uavtrack import world_config as make_config


def test_spec_defaults():
    c = WorldConfig()
    assert (c.dt, c.max_steps, c.uav_speed0, c.v_min, c.v_max) == (0.1, 400, 20.0, 10.0, 40.0)
    assert (c.a_max, c.omega_max) == (5.0, math.pi / 4)
    assert (c.target_speed, c.segment_min, c.segment_max, c.target_omega_max) == (20, 2, 8, 0.3)
    assert (c.num_obstacles, c.obstacle_radius_min, c.obstacle_radius_max) == (3, 10.0, 25.0)
    assert c.sensor_angles_deg == (-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0)
    assert c.sensor_range == 50.0
    assert (c.detection_range, c.eligible_distance, c.xi1, c.xi2) == (200.0, 20.0, 1.0, 0.5)
    # Tuned [R] values (docs/results): lambda_4 0.3 and a collision penalty of -33.3, so
    # that a collision still costs lambda_4 * 33.3 = 10.
    assert (c.lost_penalty, c.collision_penalty) == (-10.0, -33.3)
    assert c.reward_weights == (1.0, 0.3, 0.1, 0.3)
    assert (c.v_mid, c.v_half, c.obs_dim) == (25.0, 15.0, 12)
    assert c.replace(observation="relative").obs_dim == 14
    assert c.sensor_angles == pytest.approx(tuple(math.radians(a) for a in c.sensor_angles_deg))


def test_tasks():
    assert make_config("cv").target_motion == "cv" and make_config("cv").num_obstacles == 0
    assert make_config("maneuver").target_motion == "random"
    assert make_config("maneuver").num_obstacles == 0
    assert make_config("obstacles").num_obstacles == 3
    assert make_config("cv", num_obstacles=2).num_obstacles == 2  # overrides win
    with pytest.raises(ValueError, match="task"):
        make_config("nope")


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"v_min": 40.0, "uav_speed0": 40.0}, "v_min"),  # v_min == v_max
        ({"v_min": 50.0}, "v_min"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"obstacle_radius_min": -1.0}, "obstacle_radius_min"),
        ({"obstacle_radius_max": 5.0}, "obstacle_radius_max"),
        ({"sensor_angles_deg": ()}, "sensor_angles_deg"),
        ({"sensor_angles_deg": (0.0, 270.0)}, "sensor_angles_deg"),
        ({"sensor_angles_deg": ("left",)}, "sensor_angles_deg"),
        ({"dt": "fast"}, "dt"),
        ({"dt": None}, "dt"),
        ({"max_steps": 10.5}, "max_steps"),
        ({"max_steps": 0}, "max_steps"),
        ({"num_obstacles": True}, "num_obstacles"),
        ({"num_obstacles": -1}, "num_obstacles"),
        ({"sensor_range": 0.0}, "sensor_range"),
        ({"a_max": math.inf}, "a_max"),
        ({"omega_max": math.nan}, "omega_max"),
        ({"uav_speed0": 5.0}, "uav_speed0"),
        ({"ct_probability": 1.5}, "ct_probability"),
        ({"segment_max": 1.0}, "segment_max"),
        ({"eligible_distance": 300.0}, "eligible_distance"),
        ({"target_distance_max": 250.0}, "target_distance_max"),
        ({"reward_weights": (1.0, 0.3, 0.1)}, "reward_weights"),
        ({"target_motion": "zigzag"}, "target_motion"),
        ({"observation": "pixels"}, "observation"),
    ],
)
def test_invalid_values_name_the_field(changes, field):
    pattern = rf"WorldConfig\.{field}\b"  # the message starts with the offending field
    with pytest.raises(ValueError, match=pattern):
        WorldConfig(**changes)
    with pytest.raises(ValueError, match=pattern):
        WorldConfig().replace(**changes)
    with pytest.raises(ValueError, match=pattern):
        UAVTrackingEnv(task="obstacles", **changes)


def test_invalid_values_through_gymnasium():
    with pytest.raises(ValueError, match="v_min"):
        gym.make("uavtrack/CV-v0", v_min=45.0)
    with pytest.raises(ValueError, match="dt"):
        gym.make_vec("uavtrack/CV-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     dt=-1.0)
    with pytest.raises(ValueError, match="num_envs"):
        UAVTrackingVectorEnv(0, task="cv")


def test_unknown_keys():
    with pytest.raises(ValueError, match="speed_max"):
        make_config("cv", speed_max=3.0)
    with pytest.raises(ValueError, match="speed_max"):
        WorldConfig().replace(speed_max=3.0)
    with pytest.raises(ValueError, match="speed_max"):
        UAVTrackingEnv(task="cv", speed_max=3.0)


def test_config_is_frozen_and_replace_copies():
    c = WorldConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.dt = 0.2  # type: ignore[misc]
    d = c.replace(dt=0.05)
    assert d.dt == 0.05 and c.dt == 0.1


def _toml_value(value):
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def test_toml_round_trip(tmp_path):
    cfg = make_config("maneuver", dt=0.05, max_steps=250, sensor_angles_deg=(-45.0, 0.0, 45.0),
                      sensor_range=60.0, reward_weights=(1.0, 0.5, 0.2, 2.0),
                      observation="relative")
    path = tmp_path / "world.toml"
    body = [f"{k} = {_toml_value(v)}" for k, v in cfg.to_dict().items()]
    lines = ["# a world", "[world]", *body]
    path.write_text("\n".join(lines) + "\n")
    loaded = load_world_config(path)
    assert loaded == cfg
    assert loaded.sensor_angles_deg == (-45.0, 0.0, 45.0)
    # 5 + 3 readings + 2 relative-velocity values; an env built from it agrees.
    assert loaded.obs_dim == 10
    env = UAVTrackingEnv(config=loaded)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (10,) == env.observation_space.shape


def test_toml_bare_keys_and_task(tmp_path):
    path = tmp_path / "bare.toml"
    path.write_text("dt = 0.2\nnum_obstacles = 1\n")
    cfg = load_world_config(path, task="obstacles")
    assert cfg.dt == 0.2 and cfg.num_obstacles == 1 and cfg.target_motion == "random"
    # Ints are accepted for float fields.
    path.write_text("[world]\nv_max = 35\n")
    assert load_world_config(path).v_max == 35


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[world]\nspeed_max = 3.0\n", "speed_max"),
        ("[world]\ndt = 'fast'\n", "dt"),
        ("[world]\nv_min = 40.0\n", "v_min"),
        ("[world]\nsensor_angles_deg = []\n", "sensor_angles_deg"),
        ("[world\ndt = 0.1\n", "TOML"),
    ],
)
def test_toml_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_world_config(path)


def test_missing_toml_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_world_config(tmp_path / "nope.toml")
