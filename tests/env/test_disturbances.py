"""Disturbances and imperfect sensing (docs/model.md §8) against closed forms and hand values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from test_vector_env import assert_info_equal

from uavtrack import UAVTrackingEnv, UAVTrackingVectorEnv
from uavtrack.cli import main
from uavtrack.config import RANDOMIZABLE, WorldConfig, world_config
from uavtrack.env import disturbances as dist
from uavtrack.env.dynamics import uav_step
from uavtrack.env.world import STATE_ARRAYS, TrackingWorld
from uavtrack.errors import ConfigError

ALL_ON = dict(wind_speed=3.0, gust_intensity=1.5, gnss_noise=0.5, gnss_bias=1.5,
              distance_noise=3.0, bearing_noise=0.035, miss_probability=0.2, miss_burst=5.0,
              beam_noise=1.0, beam_dropout=0.05, actuator_lag=0.2, actuator_delay=0.2,
              target_accel_max=1.0, target_omega_max=0.6, observed_commands=2)


def _world(n: int, seed: int = 0, **kw) -> TrackingWorld:
    world = TrackingWorld(world_config("obstacles", **kw), n)
    world.reset_worlds(np.arange(n), [np.random.default_rng(seed + i) for i in range(n)])
    return world


def _run(world: TrackingWorld, steps: int, action=(0.0, 0.0)) -> list[dict[str, np.ndarray]]:
    out = []
    for _ in range(steps):
        world.step(np.tile(np.asarray(action, float), (world.n, 1)))
        out.append(world.info() | {"obs": world.observation(), "gust": world.gust.copy(),
                                   "bias": world.gnss_bias.copy(),
                                   "missing": world.missing.copy()})
    return out


def test_gusts_are_a_gauss_markov_process_with_the_stated_std_and_correlation():
    world = _world(400, gust_intensity=2.0, gust_time=1.5, max_steps=300)
    gust = np.stack([r["gust"] for r in _run(world, 300)])  # (T, N, 2)
    phi = math.exp(-0.1 / 1.5)
    assert gust.std() == pytest.approx(2.0, rel=0.05)
    lag1 = np.mean(gust[1:] * gust[:-1]) / np.mean(gust**2)
    assert lag1 == pytest.approx(phi, abs=0.01)


def test_gusts_drift_the_uav_by_their_integral():
    calm, gusty = _world(3, max_steps=50), _world(3, max_steps=50, gust_intensity=1.0)
    drift = np.zeros((3, 2))
    for _ in range(50):
        calm.step(np.zeros((3, 2)))
        gusty.step(np.zeros((3, 2)))
        drift += gusty.gust * 0.1  # position moves by (v + wind + gust) dt
    np.testing.assert_allclose(gusty.uav[:, :2] - calm.uav[:, :2], drift, atol=1e-9)


def test_gnss_error_is_white_noise_on_a_drifting_bias():
    world = _world(500, gnss_noise=0.5, gnss_bias=1.5, gnss_bias_time=20.0, max_steps=200)
    rows = _run(world, 200)
    err = np.stack([r["uav_position_measured"] - r["uav"][:, :2] for r in rows])
    bias = np.stack([r["bias"] for r in rows])
    assert (err - bias).std() == pytest.approx(0.5, rel=0.05)
    assert bias.std() == pytest.approx(1.5, rel=0.05)
    lag1 = np.mean(bias[1:] * bias[:-1]) / np.mean(bias**2)
    assert lag1 == pytest.approx(math.exp(-0.1 / 20.0), abs=0.005)
    # the observation shows the measured position, not the true one
    np.testing.assert_allclose(rows[-1]["obs"][:, :2],
                               (rows[-1]["uav_position_measured"] / 1000.0).astype(np.float32))


def test_gilbert_elliott_rates_give_the_share_and_burst_length():
    enter, leave = dist.gilbert_elliott_rates(0.2, 5.0)
    assert leave == 0.2 and enter / (enter + leave) == pytest.approx(0.2)
    world = _world(300, miss_probability=0.2, miss_burst=5.0, max_steps=400)
    missing = np.stack([r["missing"] for r in _run(world, 400)])  # (T, N)
    assert missing.mean() == pytest.approx(0.2, abs=0.015)
    starts = (missing[1:] & ~missing[:-1]).sum()
    assert missing[1:].sum() / starts == pytest.approx(5.0, rel=0.08)  # mean burst length


def test_missed_detection_holds_the_last_measurement_and_reports_nan():
    world = _world(50, miss_probability=0.3, miss_burst=3.0, distance_noise=2.0, max_steps=60)
    previous = world.observation()
    for _ in range(60):
        world.step(np.zeros((50, 2)))
        obs, info = world.observation(), world.info()
        m = world.missing
        assert np.isnan(info["target_measurement"][m]).all()
        np.testing.assert_array_equal(obs[m, 3:5], previous[m, 3:5])  # held
        # a detection: the measured range is the true one plus this step's noise
        k = world.steps[~m]
        expect = np.maximum(world.distance[~m] + world.obs_noise[~m, k, 0], 0.0)
        np.testing.assert_array_equal(info["target_measurement"][~m, 0], expect)
        previous = obs


def test_beam_noise_and_dropouts_reach_the_observation_not_the_reward():
    kw = dict(num_obstacles=3, obstacle_along_min=20.0, obstacle_along_max=120.0, max_steps=80)
    clean, noisy = _world(40, **kw), _world(40, beam_noise=1.0, beam_dropout=0.2, **kw)
    lost = []
    for _ in range(80):
        r_clean, terms_clean, _, _ = clean.step(np.zeros((40, 2)))
        r_noisy, terms_noisy, _, _ = noisy.step(np.zeros((40, 2)))
        np.testing.assert_array_equal(terms_clean["safety"], terms_noisy["safety"])
        np.testing.assert_array_equal(clean.readings, noisy.readings)
        k = noisy.steps[0]
        lost.append(noisy.beam_lost[:, k])
        seen = noisy.observation()[:, 5:12] * 50.0
        np.testing.assert_allclose(seen[noisy.beam_lost[:, k]], 50.0, rtol=1e-6)
        expect = np.clip(noisy.readings + noisy.beam_noise[:, k], 0.0, 50.0)
        keep = ~noisy.beam_lost[:, k]
        np.testing.assert_allclose(seen[keep], expect[keep], rtol=1e-6, atol=1e-4)
    assert np.mean(lost) == pytest.approx(0.2, abs=0.02)


def test_actuator_lag_is_a_first_order_response():
    tau, dt = 0.2, 0.1
    world = _world(1, actuator_lag=tau, max_steps=30)
    v0 = world.uav[0, 3]
    alpha = 1.0 - math.exp(-dt / tau)
    speed = v0
    for k in range(1, 8):
        world.step(np.array([[1.0, 0.0]]))
        accel = 5.0 * (1.0 - (1.0 - alpha) ** k)  # step response after k steps
        assert world.actuator[0, 0] == pytest.approx(accel, rel=1e-12)
        speed = min(speed + accel * dt, 40.0)
        assert world.uav[0, 3] == pytest.approx(speed, rel=1e-12)


def test_actuator_delay_flies_the_command_of_that_many_steps_ago():
    delayed, plain = _world(1, actuator_delay=0.2, max_steps=30), _world(1, max_steps=30)
    expect = delayed.uav.copy()
    commands = [(1.0, 0.5), (-0.4, -1.0), (0.2, 0.3), (0.0, 0.0), (0.0, 0.0)]
    for k, command in enumerate(commands):
        delayed.step(np.array([command]))
        if k < 2:  # straight at constant speed until the first command arrives
            expect = uav_step(expect, np.zeros(1), np.zeros(1), np.zeros((1, 2)), delayed.cfg)
            np.testing.assert_array_equal(delayed.uav, expect)
        else:  # then the plain world's flight, two steps late
            plain.step(np.array([commands[k - 2]]))
            np.testing.assert_allclose(delayed.uav[:, 2:], plain.uav[:, 2:], rtol=1e-12)
    # a delay rounds to whole steps, and a lag follows the delayed command
    assert _world(1, actuator_delay=0.26).delay[0] == 3
    lagged = _world(1, actuator_delay=0.1, actuator_lag=0.2, max_steps=30)
    lagged.step(np.array([[1.0, 0.0]]))
    assert lagged.actuator[0, 0] == 0.0
    lagged.step(np.array([[0.0, 0.0]]))
    assert lagged.actuator[0, 0] == pytest.approx(5.0 * (1.0 - math.exp(-0.1 / 0.2)), rel=1e-12)


def test_actuator_delay_is_drawn_per_episode_in_whole_steps():
    cfg = world_config("obstacles", randomize={"actuator_delay": {"low": 0.1, "high": 0.3}})
    world = TrackingWorld(cfg, 200)
    world.reset_worlds(np.arange(200), [np.random.default_rng(i) for i in range(200)])
    assert world.commands.shape == (200, 3, 2)
    counts = np.bincount(world.delay, minlength=4)
    assert counts[0] == 0 and counts[2] == pytest.approx(100, abs=25)
    assert counts[1] == pytest.approx(50, abs=20) and counts[3] == pytest.approx(50, abs=20)


def test_observed_commands_are_the_last_actions_sent_newest_first():
    """``observed_commands = k`` appends the last k actions (clipped to [-1, 1]) to the
    observation, zeros at the start of an episode; the values before them are unchanged."""
    kw = dict(ALL_ON, max_steps=60, observation="estimated-imu", observed_commands=0)
    world, plain = _world(2, **dict(kw, observed_commands=3)), _world(2, **kw)
    assert world.cfg.obs_dim == 17 + 6 and world.obs_high.shape == (23,)
    np.testing.assert_array_equal(world.observation()[:, 17:], 0.0)
    sent = [np.array([[1.5, -0.5], [0.25, 1.0]]), np.array([[-0.3, 0.2], [0.0, -2.0]]),
            np.array([[0.7, 0.7], [-1.0, 0.4]]), np.array([[0.1, -0.9], [0.6, 0.6]])]
    for n, action in enumerate(sent, start=1):
        world.step(action)
        plain.step(action)
        obs = world.observation()
        np.testing.assert_array_equal(obs[:, :17], plain.observation())
        newest_first = [np.clip(a, -1.0, 1.0) for a in sent[:n][::-1][:3]]
        newest_first += [np.zeros((2, 2))] * (3 - len(newest_first))
        np.testing.assert_allclose(obs[:, 17:], np.concatenate(newest_first, 1), rtol=1e-6)
    # a new episode starts with none sent
    world.reset_worlds(np.array([1]), [np.random.default_rng(9)] * 2)
    np.testing.assert_array_equal(world.observation()[1, 17:], 0.0)
    assert np.any(world.observation()[0, 17:] != 0.0)


def test_brake_max_limits_the_deceleration_only():
    world = _world(1, brake_max=1.5, max_steps=30, uav_speed0=30.0)
    for _ in range(4):  # full brake: -1.5 m/s^2, not -a_max = -5
        world.step(np.array([[-1.0, 0.0]]))
    assert world.uav[0, 3] == pytest.approx(30.0 - 4 * 1.5 * 0.1, rel=1e-12)
    world.step(np.array([[1.0, 0.0]]))  # thrust is unchanged: +a_max
    assert world.uav[0, 3] == pytest.approx(29.4 + 5.0 * 0.1, rel=1e-12)
    # with a lag, the lag follows the deceleration the airframe can give
    lagged = _world(1, brake_max=1.5, actuator_lag=0.2, max_steps=30, observation="estimated-imu")
    lagged.step(np.array([[-1.0, 0.0]]))
    alpha = 1.0 - math.exp(-0.1 / 0.2)
    assert lagged.actuator[0, 0] == pytest.approx(-1.5 * alpha, rel=1e-12)
    assert lagged.observation()[0, -2] == pytest.approx(-1.5 * alpha / 5.0, rel=1e-6)


def test_brake_max_at_a_max_changes_nothing():
    plain, same = _world(3, seed=4, **ALL_ON), _world(3, seed=4, brake_max=5.0, **ALL_ON)
    for a, b in zip(_run(plain, 60, (-1.0, 0.5)), _run(same, 60, (-1.0, 0.5)), strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_agile_target_changes_speed_within_bounds():
    world = _world(30, target_accel_max=2.0, target_speed_min=12.0, target_speed_max=28.0,
                   max_steps=400, num_obstacles=0)
    speeds = np.stack([r["target"][:, 3] for r in _run(world, 400)])
    assert speeds.min() >= 12.0 and speeds.max() <= 28.0
    assert speeds.min() < 15.0 and speeds.max() > 25.0  # it does speed up and slow down
    dv = np.diff(speeds, axis=0)
    assert np.abs(dv).max() <= 2.0 * 0.1 + 1e-12


def test_randomize_draws_per_episode_within_the_ranges_and_reproducibly():
    cfg = world_config("obstacles", randomize={"wind_speed": {"low": 1.0, "high": 6.0},
                                               "miss_probability": [0.0, 0.3]})
    world = TrackingWorld(cfg, 200)
    rngs = [np.random.default_rng(i) for i in range(200)]
    world.reset_worlds(np.arange(200), rngs)
    speed = np.hypot(*world.wind.T)
    assert speed.min() >= 1.0 and speed.max() <= 6.0 and speed.std() > 1.0
    enter = world.miss_enter
    assert set(np.round(enter, 12)) == {0.0, round(dist.gilbert_elliott_rates(0.3, 1.0)[0], 12)}
    again = TrackingWorld(cfg, 200)
    again.reset_worlds(np.arange(200), [np.random.default_rng(i) for i in range(200)])
    np.testing.assert_array_equal(again.wind, world.wind)


def test_randomized_fields_draw_in_one_order_whatever_the_file_lists():
    """A config saved as JSON comes back with its randomize keys sorted: the episodes must
    draw the same, so that a resumed run trains on the episodes of the uninterrupted one."""
    ranges = {"wind_speed": {"low": 0.0, "high": 6.0}, "gnss_noise": {"low": 0.0, "high": 1.0},
              "actuator_lag": {"low": 0.1, "high": 0.5}, "actuator_delay": [0.0, 0.1, 0.2]}
    worlds = []
    for order in (list(ranges), sorted(ranges), sorted(ranges, reverse=True)):
        cfg = world_config("obstacles", randomize={k: ranges[k] for k in order})
        assert list(cfg.randomize) == ["wind_speed", "gnss_noise", "actuator_lag",
                                       "actuator_delay"]
        world = TrackingWorld(cfg, 20)
        world.reset_worlds(np.arange(20), [np.random.default_rng(i) for i in range(20)])
        worlds.append(world)
    for world in worlds[1:]:
        for name in ("wind", "lag_alpha", "delay", "gnss_drive", "obstacles"):
            np.testing.assert_array_equal(getattr(world, name), getattr(worlds[0], name))


@pytest.mark.parametrize(("changes", "match"), [
    ({"gnss_noise": -1.0}, r"WorldConfig\.gnss_noise must be >= 0, got -1\.0"),
    ({"miss_probability": 1.5}, r"WorldConfig\.miss_probability must be in \[0, 1\)"),
    ({"beam_dropout": -0.1}, r"WorldConfig\.beam_dropout must be in \[0, 1\]"),
    ({"actuator_delay": -0.1}, r"WorldConfig\.actuator_delay must be >= 0, got -0\.1"),
    ({"actuator_delay": 1e9}, r"WorldConfig\.actuator_delay must not exceed the episode"),
    ({"observed_commands": -1}, r"WorldConfig\.observed_commands must be >= 0, got -1"),
    ({"observed_commands": 2.5}, r"WorldConfig\.observed_commands"),
    ({"observed_commands": 500}, r"WorldConfig\.observed_commands must not exceed the episode"),
    ({"randomize": {"dt": [0.1]}}, r"WorldConfig\.randomize\.dt: cannot be randomised"),
    ({"randomize": {"wind_speed": {"low": 5, "high": 1}}},
     r"WorldConfig\.randomize\.wind_speed: low 5 > high 1"),
    ({"randomize": {"beam_noise": [1.0, -2.0]}}, r"randomize\.beam_noise: the value -2\.0"),
    ({"randomize": {"gust_intensity": "strong"}}, r"randomize\.gust_intensity must be"),
])
def test_bad_disturbance_settings_name_the_field(changes, match):
    with pytest.raises(ConfigError, match=match):
        world_config("obstacles", **changes)
    assert set(RANDOMIZABLE) <= {f for f in WorldConfig.__dataclass_fields__}


def test_bad_disturbance_in_a_config_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[world.randomize]\nwind_speed = {low = 6.0, high = 1.0}\n")
    assert main(["evaluate", "pursuit", "--episodes", "2", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "randomize.wind_speed: low 6.0 > high 1.0" in err[0]


def test_batched_worlds_with_every_disturbance_equal_single_envs():
    kw = dict(ALL_ON, max_steps=40, detection_range=120.0)
    n = 4
    vec = UAVTrackingVectorEnv(n, task="obstacles", autoreset_mode="SameStep", **kw)
    sync = SyncVectorEnv([lambda: UAVTrackingEnv(task="obstacles", **kw)] * n,
                         autoreset_mode=AutoresetMode.SAME_STEP)
    vo, vi = vec.reset(seed=7)
    so, si = sync.reset(seed=7)
    np.testing.assert_array_equal(vo, so)
    rng = np.random.default_rng(0)
    for _ in range(120):
        action = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        vo, vr, vt, vtr, vi = vec.step(action)
        so, sr, st, s_tr, si = sync.step(action)
        np.testing.assert_array_equal(vo, so)
        np.testing.assert_array_equal(vr, sr)
        np.testing.assert_array_equal(vt | vtr, st | s_tr)
        assert_info_equal(vi, si, n)
        np.testing.assert_array_equal(vi["target_measurement"], si["target_measurement"])


def test_world_state_round_trip_continues_exactly():
    a = _world(6, seed=3, **ALL_ON)
    _run(a, 24)
    _run(a, 1, (0.8, -0.6))  # a command the observation still holds after the load
    b = TrackingWorld(a.cfg, 6)
    b.load_state_arrays(a.state_arrays())
    ra, rb = _run(a, 40, (0.5, -0.3)), _run(b, 40, (0.5, -0.3))
    for x, y in zip(ra, rb, strict=True):
        for key in ("uav", "target", "obs", "target_measurement", "uav_position_measured"):
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)


# --- the target estimator in the world -------------------------------------------------------
def _fly_field(n: int, seed: int, observation: str = "estimated", steps: int = 300):
    """Pursuit guidance flying the field conditions on the given observation; per step the
    true target position, the estimate and the raw fix (the last measurement held)."""
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.config import conditions

    cfg = world_config("obstacles", **conditions("field"), observation=observation,
                       estimator="imm", max_steps=steps, num_obstacles=0)
    world = TrackingWorld(cfg, n)
    world.reset_worlds(np.arange(n), [np.random.default_rng(seed + i) for i in range(n)])
    policy = PursuitGuidance(cfg)
    truth, est, raw, alive = [], [], [], np.ones(n, bool)
    for _ in range(steps):
        world.step(policy(world.observation()))
        info = world.info()
        alive &= ~world.lost
        heading = world.uav[:, 2]
        r, b = world.measured[:, 0], world.measured[:, 1]  # held through misses
        raw.append(world.position + r[:, None] * np.stack([np.cos(heading + b),
                                                           np.sin(heading + b)], 1))
        truth.append(info["target"][:, :2])
        est.append(info["target_estimate"][:, :2])
        assert np.all(np.isfinite(info["target_estimate"]))
    keep = alive  # worlds that kept the target all episode
    return (np.stack(truth)[20:, keep], np.stack(est)[20:, keep], np.stack(raw)[20:, keep])


def test_estimate_beats_the_raw_measurement_on_the_field_conditions():
    truth, est, raw = _fly_field(60, seed=500)
    rmse_est = np.sqrt(np.mean(np.sum((est - truth) ** 2, axis=-1)))
    rmse_raw = np.sqrt(np.mean(np.sum((raw - truth) ** 2, axis=-1)))
    # measured 0.35-0.42 of the raw error (seeds 500, 700, 900); the issue asks for 30% less
    assert rmse_est <= 0.7 * rmse_raw, (rmse_est, rmse_raw)


def test_a_checkpoint_from_before_a_disturbance_existed_still_continues_exactly():
    """Arrays a checkpoint lacks (written before the dead time and the observed commands
    existed) keep their defaults; the others are restored. Without any disturbance arrays
    (the first checkpoints), the measurements are recomputed from the state."""
    kw = dict(ALL_ON, actuator_delay=0.0, observed_commands=0)
    a = _world(4, seed=5, **kw)
    _run(a, 20, (0.4, 0.7))
    older = {n: x for n, x in a.state_arrays().items()
             if n not in ("commands", "delay", "past_actions")}
    b = TrackingWorld(a.cfg, 4)
    b.load_state_arrays(older)
    for x, y in zip(_run(a, 30, (-0.2, 0.5)), _run(b, 30, (-0.2, 0.5)), strict=True):
        for key in ("uav", "target", "obs", "target_measurement", "uav_position_measured"):
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)
    clean = _world(3, seed=2)
    _run(clean, 15, (0.3, -0.4))
    first = TrackingWorld(clean.cfg, 3)
    first.load_state_arrays({n: x for n, x in clean.state_arrays().items() if n in STATE_ARRAYS})
    np.testing.assert_array_equal(first.observation(), clean.observation())


def test_estimated_observation_and_checkpoint_round_trip():
    cfg = world_config("obstacles", **dict(ALL_ON, observation="estimated", observed_commands=0),
                       max_steps=60)
    assert cfg.obs_dim == 15 and cfg.uses_estimator
    a = TrackingWorld(cfg, 3)
    a.reset_worlds(np.arange(3), [np.random.default_rng(i) for i in range(3)])
    _run(a, 20)
    obs = a.observation()
    assert obs.shape == (3, 15) and np.all(np.abs(obs) <= a.obs_high)
    b = TrackingWorld(cfg, 3)
    b.load_state_arrays(a.state_arrays())
    for x, y in zip(_run(a, 30), _run(b, 30), strict=True):
        np.testing.assert_array_equal(x["obs"], y["obs"])
        np.testing.assert_array_equal(x["target_estimate"], y["target_estimate"])


def test_imu_observation_reports_the_airframe_response():
    """'estimated-imu' = 'estimated' + [response accel / a_max, response yaw rate / omega_max]."""
    kw = dict(ALL_ON, max_steps=60, actuator_delay=0.0, observed_commands=0)
    lagged = _world(2, observation="estimated-imu", **kw)
    plain = _world(2, observation="estimated", **kw)
    assert lagged.cfg.obs_dim == 17 and lagged.obs_high.shape == (17,)
    action = np.array([[1.0, -0.5], [-0.25, 1.0]])
    tau, dt = kw["actuator_lag"], lagged.cfg.dt
    alpha = 1.0 - math.exp(-dt / tau)  # first-order lag, exact discretisation
    for n in range(1, 6):
        lagged.step(action)
        plain.step(action)
        np.testing.assert_array_equal(lagged.observation()[:, :15], plain.observation())
        response = action * (1.0 - (1.0 - alpha) ** n)
        np.testing.assert_allclose(lagged.observation()[:, 15:], response, rtol=1e-6)
    # Without lag the airframe responds at once: the last command.
    prompt = _world(2, observation="estimated-imu")
    prompt.step(action)
    np.testing.assert_allclose(prompt.observation()[:, 15:], action, rtol=1e-6)


def test_field_env_passes_gymnasium_checks():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from uavtrack.config import conditions

    env = gym.make("uavtrack/ManeuverObstaclesField-v0")
    assert env.unwrapped.config.miss_probability == conditions("field")["miss_probability"]
    check_env(env.unwrapped, skip_render_check=True)
    for observation in ("estimated", "estimated-imu"):
        check_env(UAVTrackingEnv(task="obstacles", **conditions("field"), observation=observation),
                  skip_render_check=True)
