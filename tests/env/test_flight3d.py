"""The 3D environment on PyFlyt (env/flight3d.py, env/autopilot.py): autopilot, ray casts,
collisions, the 2D world's draws, determinism, Gymnasium's checker, the missing-extra error.

All but the last two tests need the flight extra (marker ``flight``; ``make test-flight`` runs
them in .venv-flight); PyFlyt steps 100-200 world steps/s here, so every episode is short.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uavtrack  # noqa: F401  (registers the ids)
from uavtrack import UAVTrackingEnv, world_config
from uavtrack.env.sensors import range_readings
from uavtrack.errors import UsageError

HAVE_FLIGHT = all(importlib.util.find_spec(m) is not None for m in ("PyFlyt", "pybullet"))


def needs_flight(test):
    """Marker ``flight``, and skipped where the extra is not installed (the main venv)."""
    skip = pytest.mark.skipif(not HAVE_FLIGHT, reason="needs the flight extra (make test-flight)")
    return pytest.mark.flight(skip(test))


def fly(actions, **overrides):
    """Fly the obstacle-free 3D task with fixed actions; per step (airspeed, heading, altitude).
    The target may drift away: detection_range is stretched so that it is never lost."""
    from uavtrack.env.flight3d import Flight3DEnv

    env = Flight3DEnv(task="maneuver", detection_range=1e4, **overrides)
    env.reset(seed=0)
    rows = []
    for u in actions:
        _, _, terminated, _, info = env.step(np.array(u))
        assert not terminated
        rows.append((info["uav"][3], info["uav"][2], info["altitude"]))
    env.close()
    return np.array(rows)


def mean_yaw_rate(rows, first, last, dt=0.1):
    heading = np.unwrap(rows[first:last, 1])
    return (heading[-1] - heading[0]) / ((last - first - 1) * dt)


# ------------------------------------------------------------------------------- autopilot
@needs_flight
def test_autopilot_follows_speed_commands_and_holds_altitude():
    # +a_max for 2 s asks for 20 -> 30 m/s. Tolerances: 2 m/s behind the 2D integrator at the
    # end of the ramp (the airframe accelerates at about 4 m/s^2 there, not 5), then settled
    # within 1 m/s from 2 s after; altitude within 1 m of the 50 m held. Then -a_max: the
    # airframe slows by its drag alone, 1-2 m/s^2 (the 2D model's 5 is out of its reach).
    rows = fly([(1.0, 0.0)] * 20 + [(0.0, 0.0)] * 30 + [(-1.0, 0.0)] * 30)
    speed, altitude = rows[:, 0], rows[:, 2]
    assert 28.0 <= speed[19] <= 30.0
    assert np.all(np.abs(speed[40:50] - 30.0) < 1.0)
    assert np.all(np.abs(altitude - 50.0) < 1.0)
    decel = (speed[49] - speed[79]) / 3.0
    assert 1.0 < decel < 2.0


@needs_flight
def test_an_airbrake_brings_braking_near_the_2d_models():
    # airbrake_cda = 0.03 m^2 (off by default): -a_max from 30 m/s slows at 4-5.5 m/s^2 over
    # the first 1.5 s (measured 4.6-4.8; the 2D model: 5) and holds the altitude within 2 m.
    rows = fly([(0.0, 0.0)] * 5 + [(-1.0, 0.0)] * 20, uav_speed0=30.0, airbrake_cda=0.03)
    decel = (rows[9, 0] - rows[24, 0]) / 1.5
    assert 4.0 < decel < 5.5
    assert np.all(np.abs(rows[:, 2] - 50.0) < 2.0)
    held = fly([(0.0, 0.0)] * 20, uav_speed0=20.0, airbrake_cda=0.03)[:, 0]
    assert np.all(np.abs(held - 20.0) < 0.5)  # closed while the speed is held


@needs_flight
@pytest.mark.parametrize(("speed", "omega", "expected", "max_sink"), [
    (20.0, 0.3, 0.3, 2.0),                  # 31 deg of bank
    (35.0, 0.3, 0.3, 2.0),                  # 47 deg
    (20.0, math.pi / 4, math.pi / 4, 6.0),  # 58 deg
    (40.0, math.pi / 4, math.pi / 4, 4.0),  # 73 deg: the fastest turn of the 2D envelope
    # 1.2 rad/s at 40 m/s would need 78 deg: capped at 75, the turn is g tan(75 deg) / v
    (40.0, 1.2, 9.81 * math.tan(math.radians(75)) / 40.0, 6.0),
])
def test_autopilot_follows_yaw_rate_commands(speed, omega, expected, max_sink):
    # Mean yaw rate 2-6 s after the command (the roll-in takes about 1 s) within 8% of the
    # command (measured: +1%, -6%, +5%, -2%, +2%), the altitude at most ``max_sink`` metres
    # below the 50 m held.
    omega_max = max(omega, math.pi / 4)
    rows = fly([(0.0, omega / omega_max)] * 60, uav_speed0=speed, omega_max=omega_max)
    assert abs(mean_yaw_rate(rows, 20, 60) - expected) <= 0.08 * expected
    # The speed held through the turn (at 40 m/s, full throttle, the 3 g turns cost 1.9).
    assert np.all(np.abs(rows[:, 0] - speed) < 2.5)
    assert rows[:, 2].min() > 50.0 - max_sink


@needs_flight
def test_a_turn_command_starts_to_act_after_a_dead_time():
    # From straight flight at 20 m/s, a full-rate turn command: over the first two steps the
    # heading moves by less than a tenth of the commanded rate (the ailerons first build the
    # bank; measured -0.02, -0.02 of it), then the yaw rate builds up (measured 0.10, 0.35,
    # 0.59, 0.77 of the rate over the next four steps): the 0.2 s dead time that
    # ``actuator_delay`` gives the 2D world (docs/model.md §9).
    rows = fly([(0.0, 0.0)] * 20 + [(0.0, 1.0)] * 6, uav_speed0=20.0)
    rate = np.diff(np.unwrap(rows[19:, 1])) / 0.1 / (math.pi / 4)
    assert np.all(np.abs(rate[:2]) < 0.1)
    assert rate[3] > 0.2 and rate[5] > 0.6


@needs_flight
def test_mean_wind_blows_through_pyflyt_and_carries_the_airframe():
    # 5 m/s of wind from the episode's draw (the 2D world's). Flying straight for 4 s, the
    # ground track minus the air track (airspeed along the heading) is the wind: within
    # 0.5 m/s per axis (it starts with the airframe moving at its airspeed over the ground).
    from uavtrack.env.flight3d import Flight3DEnv

    env = Flight3DEnv(task="maneuver", wind_speed=5.0, detection_range=1e4)
    _, info = env.reset(seed=4)
    wind, start, air = env.world.wind[0].copy(), info["uav"][:2].copy(), np.zeros(2)
    for _ in range(40):
        _, _, _, _, info = env.step(np.zeros(2))
        heading, speed = info["uav"][2], info["uav"][3]
        air += 0.1 * speed * np.array([math.cos(heading), math.sin(heading)])
    np.testing.assert_allclose((info["uav"][:2] - start - air) / 4.0, wind, atol=0.5)
    assert np.hypot(*wind) == pytest.approx(5.0)
    env.close()


# ------------------------------------------------------------------------- ray casts
def hand_world(obstacles, heading=0.0):
    """A 3D world whose UAV sits at the origin with ``heading``, among hand-placed cylinders."""
    from uavtrack.env.flight3d import FlightWorld

    cfg = world_config("obstacles", num_obstacles=len(obstacles))
    world = FlightWorld(cfg, 1)
    rng = np.random.default_rng(0)
    world.reset_world(0, rng)
    world.uav[0] = (0.0, 0.0, heading, 20.0)
    world.obstacles[0] = np.array(obstacles, dtype=float)
    world._build_scene(0, rng)
    world._sense(np.array([0]), new_episode=True)
    return world


@needs_flight
def test_ray_casts_against_hand_placed_cylinders():
    # Beams at -90..90 deg by 30 deg, L_s = 50 m, UAV at the origin heading east.
    # (30, 0) r 10: the 0 deg beam enters at 30 - 10 = 20 m.
    # (0, -40) r 5: the -90 deg beam at 40 - 5 = 35 m.
    # (40, 20) r 8 on the 30 deg beam: along = 40 cos30 + 20 sin30 = 44.641, miss^2 = 2000 -
    # 44.641^2 = 7.180, entry = 44.641 - sqrt(64 - 7.180) = 37.103 m.
    # (0, 60) r 5: the 90 deg beam would enter at 55 m, beyond L_s: reads 50.
    world = hand_world([(30.0, 0.0, 10.0), (0.0, -40.0, 5.0), (40.0, 20.0, 8.0),
                        (0.0, 60.0, 5.0)])
    expected = [35.0, 50.0, 50.0, 20.0, 37.103, 50.0, 50.0]
    np.testing.assert_allclose(world.readings[0], expected, atol=0.05)
    # The 2D world's exact ray-circle intersection agrees.
    flat = range_readings(np.zeros((1, 2)), np.zeros(1), world.obstacles, world.angles, 50.0)
    np.testing.assert_allclose(world.readings[0], flat[0], atol=0.05)
    # Turned to face north, the beams turn with the UAV: the 0 deg beam meets (0, 60) at 55 m
    # (beyond range), the -90 deg beam meets (30, 0) at 20 m.
    turned = hand_world([(30.0, 0.0, 10.0), (0.0, 60.0, 5.0)], heading=math.pi / 2)
    np.testing.assert_allclose(turned.readings[0], [20.0] + [50.0] * 6, atol=0.05)
    world.close()
    turned.close()


@needs_flight
def test_ray_casts_agree_with_the_2d_geometry_in_a_banked_turn():
    # A full left turn at 20 m/s (58 deg of bank) circles (0, 25) with a radius of about
    # 25 m, among cylinders 15-20 m outside the circle that the right-hand beams sweep. The
    # rays see the cylinders alone: in a bank they would otherwise hit the airframe's wings.
    world = hand_world([(45.0, 25.0, 5.0), (0.0, -25.0, 8.0), (-45.0, 25.0, 5.0),
                        (0.0, 75.0, 8.0)])
    seen = 0
    for _ in range(40):
        _, _, terminated, _ = world.step(np.array([[0.0, 1.0]]))
        assert not terminated[0]
        flat = range_readings(world.uav[:, :2], world.uav[:, 2], world.obstacles, world.angles,
                              50.0)
        np.testing.assert_allclose(world.readings, flat, atol=0.05)
        seen += int((flat < 50.0).any())
    assert seen >= 20
    assert abs(world.attitude[0, 0]) > math.radians(45)  # banked while the rays were cast
    world.close()


@needs_flight
def test_flying_into_a_cylinder_ends_the_episode_with_the_collision_penalty():
    # A cylinder of radius 10 m centred 60 m ahead: flying straight at 20 m/s the wing touches
    # it after about (60 - 10 - 0.8) / 20 = 2.5 s.
    world = hand_world([(60.0, 0.0, 10.0)])
    cfg = world.cfg
    for _ in range(40):
        _, terms, terminated, truncated = world.step(np.zeros((1, 2)))
        if terminated[0]:
            break
    step = int(world.steps[0])
    assert terminated[0] and not truncated[0] and world.collided[0] and not world.crashed[0]
    assert 22 <= step <= 28
    assert terms["safety"][0] == cfg.collision_penalty
    assert np.all(world.readings[0] == 0.0)
    x, y = world.uav[0, :2]
    assert math.hypot(x - 60.0, y) < 10.0 + 1.0  # the centre is within a wing of the wall
    world.close()


# ------------------------------------------------------------ the 2D world's draws, seeds
@needs_flight
@pytest.mark.parametrize("seed", [0, 7])
def test_same_seed_same_target_path_and_obstacles_as_the_2d_world(seed):
    flat, solid = UAVTrackingEnv(), gym.make("uavtrack/Flight3D-v0").unwrapped
    obs2, info2 = flat.reset(seed=seed)
    obs3, info3 = solid.reset(seed=seed)
    np.testing.assert_array_equal(info3["obstacles"], info2["obstacles"])
    np.testing.assert_array_equal(obs3, obs2)  # same start, same 12 values
    for k in range(15):
        u = np.array([0.3, math.sin(k / 3)])
        _, _, _, _, info2 = flat.step(u)
        _, _, _, _, info3 = solid.step(u)
        np.testing.assert_array_equal(info3["target"], info2["target"])
    # A second episode without a seed: the streams still agree (the 3D world's motor noise
    # comes from a spawned child, which draws nothing from the episode's generator).
    _, info2 = flat.reset()
    _, info3 = solid.reset()
    np.testing.assert_array_equal(info3["obstacles"], info2["obstacles"])
    np.testing.assert_array_equal(info3["target"], info2["target"])
    solid.close()


@needs_flight
def test_deterministic_under_a_seed():
    from uavtrack.env.flight3d import Flight3DEnv

    actions = np.random.default_rng(3).uniform(-1, 1, (25, 2))

    def episode(env):
        obs, _ = env.reset(seed=11)
        out = [obs]
        for u in actions:
            obs, reward, _, _, info = env.step(u)
            out += [obs, np.array([reward, info["altitude"], *info["attitude"]])]
        return np.concatenate(out)

    a, b = Flight3DEnv(), Flight3DEnv()
    first = episode(a)
    np.testing.assert_array_equal(first, episode(b))  # two simulations
    np.testing.assert_array_equal(first, episode(a))  # the same one, rebuilt by reset
    assert not np.array_equal(first[:12], Flight3DEnv().reset(seed=12)[0])
    a.close()
    b.close()


@needs_flight
def test_2d_stand_ins_leave_the_airframe_alone():
    """A policy trained with brake_max and collision_margin flies the 3D airframe as it brakes
    and touches by itself."""
    from uavtrack.env.flight3d import Flight3DEnv

    def episode(env):
        env.reset(seed=5)
        return np.array([env.step(np.array([-1.0, 0.3]))[4]["uav"] for _ in range(15)])

    plain, limited = Flight3DEnv(), Flight3DEnv(brake_max=1.5, collision_margin=0.8)
    np.testing.assert_array_equal(episode(plain), episode(limited))
    assert limited.unwrapped.world.cfg.collision_margin == 0.0
    plain.close()
    limited.close()


@needs_flight
def test_the_imu_observation_reads_the_airframe_not_the_command():
    """observation "estimated-imu" in 3D: the last two values are the airframe's change of
    airspeed and heading over the step (an IMU-aided filter's reading), which lags the command;
    in 2D without lag they would be the command itself."""
    from uavtrack.env.flight3d import Flight3DEnv

    env = Flight3DEnv(task="maneuver", observation="estimated-imu", detection_range=1e4)
    obs, info = env.reset(seed=3)
    np.testing.assert_array_equal(obs[-2:], [0.0, 0.0])
    cfg, command = env.unwrapped.world.cfg, np.array([0.6, -0.8])
    rows = [info["uav"]]
    for _ in range(12):
        obs, _, _, _, info = env.step(command)
        rows.append(info["uav"])
        before, after = rows[-2], rows[-1]
        accel = (after[3] - before[3]) / cfg.dt
        yaw_rate = np.angle(np.exp(1j * (after[2] - before[2]))) / cfg.dt
        np.testing.assert_allclose(obs[-2:], np.clip([accel / cfg.a_max,
                                                      yaw_rate / cfg.omega_max], -1, 1),
                                   atol=1e-6)
    env.close()
    assert abs(obs[-1] - command[1]) < 0.2  # settled in the commanded turn after 1.2 s ...
    first = np.angle(np.exp(1j * (rows[1][2] - rows[0][2]))) / cfg.dt / cfg.omega_max
    assert abs(first) < 0.5 * abs(command[1])  # ... which the airframe rolled into


@needs_flight
def test_observed_commands_come_before_the_altitude_values():
    """observed_commands in 3D: the commands sent, newest first, between the 2D world's values
    and the altitude error and vertical speed."""
    from uavtrack.env.flight3d import Flight3DEnv

    env = Flight3DEnv(task="maneuver", observation="estimated-imu", observed_commands=2,
                      altitude_observation=True, detection_range=1e4)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (17 + 4 + 2,) == env.observation_space.shape
    np.testing.assert_array_equal(obs[17:21], 0.0)
    first, second = np.array([0.6, -0.8]), np.array([-0.2, 0.4])
    env.step(first)
    obs, *_ = env.step(second)
    np.testing.assert_allclose(obs[17:21], np.concatenate([second, first]), rtol=1e-6)
    assert abs(obs[21]) < 0.1  # altitude held within 10% of its scale
    env.close()


# ----------------------------------------------------------------------- Gymnasium, info
@needs_flight
def test_gymnasium_checker_render_and_info():
    env = gym.make("uavtrack/Flight3D-v0", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
    assert env.observation_space.shape == (12,)  # a 2D policy flies it unchanged
    assert gym.spec("uavtrack/Flight3D-v0").max_episode_steps == 400
    assert gym.make("uavtrack/Flight3D-v0", max_episode_steps=50).unwrapped.config.max_steps == 50
    _, info = env.reset(seed=1)
    assert {"altitude", "vertical_speed", "attitude", "crashed", "uav", "target", "distance",
            "obstacles", "collided", "lost", "tracking", "step"} <= set(info)
    assert info["altitude"] == 50.0 and info["attitude"].shape == (3,)
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([0.0, 0.5]))
    assert set(info["reward_terms"]) == {"track", "course", "steady", "safety"}
    picture = env.render()
    assert picture.dtype == np.uint8 and picture.ndim == 3 and picture.shape[2] == 3
    assert picture.shape[1] > picture.shape[0]  # the top-down view beside the 3D view
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 20
    env.close()

    free = gym.make("uavtrack/Flight3DManeuver-v0", altitude_observation=True)
    obs, info = free.reset(seed=2)
    assert obs.shape == (14,) and free.observation_space.shape == (14,)
    assert len(info["obstacles"]) == 0
    np.testing.assert_array_equal(obs[12:], [0.0, 0.0])  # level, at the held altitude
    free.close()


# ------------------------------------------------------------------------------ evaluation
@needs_flight
def test_evaluation_in_3d_equals_the_env_and_does_not_depend_on_batching(capsys, tmp_path):
    import json

    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.cli import main
    from uavtrack.env.flight3d import Flight3DEnv
    from uavtrack.flight_evaluation import evaluate_flight

    cfg = world_config("obstacles", max_steps=40)
    policy = PursuitGuidance(cfg)
    one = evaluate_flight(policy, cfg, 1, [5, 6], batch=1).metrics
    both = evaluate_flight(policy, cfg, 1, [5, 6], batch=2).metrics
    for name in one:
        np.testing.assert_array_equal(one[name], both[name])
    env = Flight3DEnv(config=cfg)  # seed 6 flown by hand: the same return
    obs, _ = env.reset(seed=6)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs[None, None])[0, 0])
        total, done = total + reward, terminated or truncated
    assert one["return"][0, 1] == pytest.approx(total, rel=1e-12)
    env.close()
    # The command line: the same test seeds, said to be flown in 3D.
    (tmp_path / "short.toml").write_text("[world]\nmax_steps = 40\n")
    assert main(["evaluate", "pursuit", "--flight3d", "--episodes", "1", "--json",
                 "--config", str(tmp_path / "short.toml")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["world"] == "flight3d" and out["test_seeds"] == {"first": 1_000_000, "count": 1}


# ------------------------------------------------------------------------- training in 3D
@needs_flight
def test_training_in_3d_from_a_2d_run_resumes_deterministically(tmp_path):
    import shutil

    from uavtrack.agents.config import LearnerConfig
    from uavtrack.cli import main
    from uavtrack.storage.files import read_csv, read_json
    from uavtrack.train import checkpoint as ckpt
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.trainer import train

    (tmp_path / "short.toml").write_text("[world]\nmax_steps = 60\n[train]\neval_episodes = 1"
                                         "\nfinal_eval_episodes = 2\n")
    common = ["--task", "obstacles", "--seeds", "0,1", "--config", str(tmp_path / "short.toml"),
              "--no-progress"]
    assert main(["train", *common, "--episodes", "2", "--out", str(tmp_path / "2d")]) == 0
    assert main(["train", *common, "--episodes", "4", "--flight3d", "--init",
                 str(tmp_path / "2d"), "--checkpoint-interval", "50", "--eval-interval", "100",
                 "--out", str(tmp_path / "3d")]) == 0
    run = tmp_path / "3d"
    config = read_json(run / "config.json")
    assert config["flight3d"]["altitude"] == 50.0 and config["init"] == str(tmp_path / "2d")
    head, rows = read_csv(run / "metrics.csv")
    assert sorted((r[0], r[3]) for r in rows) == [(a, e) for a in "01" for e in "0123"]
    first = sorted((run / "checkpoints").glob("ckpt-*.json"))[0]
    # Resumed from its first checkpoint, twice: the interrupted episodes start again, and the
    # same checkpoint gives the same rest of the run.
    again = []
    for copy in ("a", "b"):
        shutil.copytree(run, tmp_path / copy)
        latest = ckpt.latest_good_checkpoint(tmp_path / copy / "checkpoints", first.stem)
        assert latest is not None
        world = world_config("obstacles", max_steps=60)
        settings = TrainSettings(episodes=4, seeds=(0, 1), eval_interval=100,
                                 checkpoint_interval=10**9, eval_episodes=1,
                                 final_eval_episodes=2, progress=False)
        train(tmp_path / copy, world, LearnerConfig(algo="mn-ddpg"), settings,
              resume_from=latest,  # described as the command line started it
              extra_config={k: config[k] for k in ("task", "init", "flight3d")})
        again.append(read_csv(tmp_path / copy / "metrics.csv")[1])
    strip = [[r[:-1] for r in rows] for rows in again]  # wall_time aside
    assert strip[0] == strip[1] and len(strip[0]) == 8
    # PPO's many worlds per agent do not fly in 3D: one line, before any file is written.
    assert main(["train", *common, "--algo", "ppo", "--flight3d", "--out",
                 str(tmp_path / "ppo")]) == 2
    assert not (tmp_path / "ppo" / "config.json").exists()


@needs_flight
def test_e7_flies_every_policy_in_3d(tmp_path):
    from uavtrack.cli import main
    from uavtrack.evaluation import test_seeds
    from uavtrack.flight_evaluation import evaluate_flight
    from uavtrack.policies.load import load_policy
    from uavtrack.storage.files import read_json

    assert main(["reproduce", "e7", "--seeds", "2", "--scale", "0.04", "--out", str(tmp_path),
                 "--no-progress"]) == 0
    record = read_json(tmp_path / "e7" / "e7.json")
    assert record["order"] == ["2D policy, zero-shot", "pursuit guidance",
                               "2D policy for the airframe, zero-shot", "fine-tuned in 3D",
                               "trained in 3D from scratch",
                               "2D policy for the airframe, fine-tuned in 3D"]
    # the airframe's policy: the flight preset in 2D, fine-tuned on its own observation
    airframe = read_json(tmp_path / "e7" / "fine-tuned-airframe" / "config.json")
    assert airframe["init"].endswith("curriculum-flight/final")
    assert airframe["world"]["observation"] == "estimated-imu"
    assert airframe["learners"][0]["noise"] == "gaussian"
    flight_stage = read_json(tmp_path / "curriculum-flight" / "final" / "config.json")
    assert flight_stage["world"]["brake_max"] == 1.5
    assert flight_stage["world"]["collision_margin"] == 3.0
    assert record["test_seeds"] == {"first": 1_000_000, "count": 2}
    run = tmp_path / "e7" / "fine-tuned"
    config = read_json(run / "config.json")
    assert config["init"].endswith("curriculum-mn-ddpg/final") and "flight3d" in config
    # The run's final evaluation flew in 3D: the same numbers as flying its policy there.
    world = world_config("obstacles")
    again = evaluate_flight(load_policy(run), world, 2, test_seeds(2)).agent_means()
    tracking = [a["tracking_ratio"] for a in read_json(run / "final_eval.json")["agents"]]
    np.testing.assert_allclose(tracking, again["tracking_ratio"], rtol=1e-12)
    assert record["results"]["fine-tuned in 3D"]["tracking_ratio"]["mean"] == pytest.approx(
        float(np.mean(tracking)))
    assert (tmp_path / "e7" / "trajectory.png").stat().st_size > 20_000
    assert (tmp_path / "e7" / "table.md").read_text().count("| ") >= 4


# ----------------------------------------------------------------------- without the extra
def test_missing_extra_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet", None)  # import pybullet now fails
    with pytest.raises(UsageError) as caught:
        gym.make("uavtrack/Flight3D-v0")
    message = str(caught.value)
    assert "\n" not in message
    assert "uavtrack/Flight3D-v0 needs the flight extra: pip install 'uavtrack[flight]'" in message


def test_missing_extra_on_the_command_line(monkeypatch, capsys, tmp_path):
    from uavtrack.cli import main

    monkeypatch.setitem(sys.modules, "pybullet", None)
    assert main(["evaluate", "pursuit", "--flight3d", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("uavtrack evaluate: error: the 3D environment needs the flight extra")
    assert main(["train", "--flight3d", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--flight3d needs the flight extra" in err
    assert not (tmp_path / "run").exists()
