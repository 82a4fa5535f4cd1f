"""The Gymnasium environments: registration, episode ends, seeding, start states, info, errors."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import uavtrack
from uavtrack import ENV_IDS, UAVTrackingEnv, world_config

IDS = list(ENV_IDS.values())


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def pursuit(info, cfg):
    """A plain pursuit controller, ours: turn toward the target, hold a speed that closes in."""
    yaw = np.clip(3.0 * info["phi_rel"] / cfg.omega_max, -1, 1)
    wanted = cfg.target_speed + 0.6 * (info["distance"] - 8.0)
    accel = np.clip(1.5 * (wanted - info["uav"][3]) / cfg.a_max, -1, 1)
    return np.array([accel, yaw], dtype=np.float32)


def seek_obstacle(info, cfg):
    """Fly full speed at the nearest obstacle centre."""
    ux, uy, h, _ = info["uav"]
    obs = info["obstacles"]
    k = np.argmin(np.hypot(obs[:, 0] - ux, obs[:, 1] - uy))
    err = wrap(math.atan2(obs[k, 1] - uy, obs[k, 0] - ux) - h)
    return np.array([1.0, np.clip(4.0 * err, -1, 1)], dtype=np.float32)


# ------------------------------------------------------------------------------ registration
def test_ids_registered_with_time_limit_400():
    assert uavtrack.ENV_IDS == {"cv": "uavtrack/CV-v0", "maneuver": "uavtrack/Maneuver-v0",
                                "obstacles": "uavtrack/ManeuverObstacles-v0"}
    expected = {"uavtrack/CV-v0": ("cv", 0), "uavtrack/Maneuver-v0": ("random", 0),
                "uavtrack/ManeuverObstacles-v0": ("random", 3)}
    for env_id in IDS:
        assert gym.spec(env_id).max_episode_steps == 400
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, UAVTrackingEnv)
        cfg = env.unwrapped.config
        assert (cfg.target_motion, cfg.num_obstacles) == expected[env_id]
        assert cfg.max_steps == 400
        assert env.observation_space.shape == (12,) and env.observation_space.dtype == np.float32
        assert env.action_space.shape == (2,)
        np.testing.assert_array_equal(env.action_space.low, [-1, -1])
        np.testing.assert_array_equal(env.action_space.high, [1, 1])


def test_constructor_keywords_reach_the_config():
    env = gym.make("uavtrack/CV-v0", sensor_range=80.0, max_steps=50)
    assert env.unwrapped.config.sensor_range == 80.0 and env.unwrapped.config.max_steps == 50
    cfg = world_config("cv", dt=0.05)
    assert UAVTrackingEnv(config=cfg).config.dt == 0.05
    assert UAVTrackingEnv(config=cfg, dt=0.2).config.dt == 0.2


# ------------------------------------------------------------------------------- episode end
def test_lost_target_terminates_with_minus_ten():
    env = gym.make("uavtrack/CV-v0")
    for seed in range(3):
        _, info = env.reset(seed=seed)
        for _ in range(400):
            # Circle tightly at full speed: the target drives away at 20 m/s.
            _, reward, terminated, truncated, info = env.step(np.array([1.0, 1.0]))
            if terminated or truncated:
                break
        assert terminated and not truncated and info["step"] < 400
        assert info["lost"] and not info["collided"] and info["distance"] > 200.0
        assert info["reward_terms"]["track"] == -10.0
        total = (info["reward_terms"]["track"] + 0.3 * info["reward_terms"]["course"]
                 + 0.1 * info["reward_terms"]["steady"] + info["reward_terms"]["safety"])
        assert reward == pytest.approx(total, abs=1e-12)


def test_collision_terminates_with_the_collision_penalty():
    env = gym.make("uavtrack/ManeuverObstacles-v0", detection_range=1e4)
    cfg = env.unwrapped.config
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        for _ in range(400):
            obs, reward, terminated, truncated, info = env.step(seek_obstacle(info, cfg))
            if terminated or truncated:
                break
        assert terminated and not truncated and info["step"] < 400
        assert info["collided"] and not info["lost"]
        assert info["reward_terms"]["safety"] == cfg.collision_penalty == -33.3
        np.testing.assert_array_equal(obs[5:12], np.zeros(7))  # inside: all beams read 0
        ux, uy = info["uav"][:2]
        assert any(math.hypot(ux - cx, uy - cy) < r for cx, cy, r in info["obstacles"])


def test_truncated_after_400_steps_through_gym_make():
    env = gym.make("uavtrack/CV-v0")
    assert env.spec.max_episode_steps == 400
    cfg = env.unwrapped.config
    for seed in range(2):
        _, info = env.reset(seed=seed)
        tracked, ret = 0, 0.0
        for t in range(1, 401):
            _, reward, terminated, truncated, info = env.step(pursuit(info, cfg))
            ret += reward
            tracked += info["tracking"]
            assert not terminated
            assert truncated == (t == 400)
            assert info["step"] == t
        # model §3.3: holding the target within D_e nearly all episode earns roughly +300..+400.
        assert tracked > 300 and 200 < ret < 400


def test_truncation_honours_max_steps_without_time_limit():
    env = UAVTrackingEnv(task="cv", max_steps=50)
    _, info = env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, info = env.step(pursuit(info, env.config))
        assert truncated == (t == 50) and not terminated


def test_terminal_step_is_not_also_truncated():
    """A world lost exactly on its last step reports terminated, not truncated."""
    env = UAVTrackingEnv(task="cv")
    env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, _, info = env.step(np.array([1.0, 1.0]))
        if terminated:
            break
    assert terminated
    env = UAVTrackingEnv(task="cv", max_steps=info["step"])
    env.reset(seed=0)
    for _ in range(env.config.max_steps):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 1.0]))
    assert terminated and not truncated and info["lost"]


# ------------------------------------------------------------------------------- determinism
def _rollout(env, seed, steps=120, action_seed=0):
    rng = np.random.default_rng(action_seed)
    out = [env.reset(seed=seed)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            out.append(env.reset())
    return out


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    a = _rollout(gym.make(env_id).unwrapped, seed=42)
    b = _rollout(gym.make(env_id).unwrapped, seed=42)
    assert _same(a, b)
    c = _rollout(gym.make(env_id).unwrapped, seed=43)
    assert not np.array_equal(a[0][0], c[0][0])
    assert not _same(a, c)


def test_reset_without_seed_continues_the_stream():
    e1, e2 = UAVTrackingEnv(task="obstacles"), UAVTrackingEnv(task="obstacles")
    o1, _ = e1.reset(seed=9)
    o2, _ = e2.reset(seed=9)
    p1, _ = e1.reset()
    p2, _ = e2.reset()
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(o1, p1)


# -------------------------------------------------------------------------- initial conditions
def test_initial_conditions_within_spec_ranges():
    env = UAVTrackingEnv(task="maneuver")
    headings, dists, bearings, t_headings = [], [], [], []
    for seed in range(500):
        obs, info = env.reset(seed=seed)
        x, y, h, v = info["uav"]
        assert (x, y, v) == (0.0, 0.0, 20.0)
        tx, ty, th, tv = info["target"]
        assert tv == 20.0
        d = math.hypot(tx, ty)
        headings.append(math.degrees(h))
        dists.append(d)
        bearings.append(math.degrees(wrap(math.atan2(ty, tx) - h)))
        t_headings.append(math.degrees(wrap(th - h)))
        assert info["distance"] == pytest.approx(d, abs=1e-12)
        assert info["step"] == 0 and not info["lost"] and not info["collided"]
        np.testing.assert_allclose(obs[:3], [0.0, 0.0, (20.0 - 25.0) / 15.0], atol=1e-7)
    for values, lo, hi in ((headings, -30, 30), (dists, 30, 80), (bearings, -45, 45),
                           (t_headings, -45, 45)):
        values = np.array(values)
        assert values.min() >= lo - 1e-9 and values.max() <= hi + 1e-9
        # Uniform over the whole range: the sample reaches near both ends.
        span = hi - lo
        assert values.min() < lo + 0.03 * span and values.max() > hi - 0.03 * span


# ------------------------------------------------------------------------------ info contract
def _check_info(info, n_obstacles, after_step):
    expected = {"uav", "target", "distance", "phi_rel", "tracking", "obstacles", "collided",
                "lost", "step"}
    if after_step:
        expected.add("reward_terms")
    assert expected <= set(info)
    if not after_step:
        assert "reward_terms" not in info
    for key in ("uav", "target"):
        assert isinstance(info[key], np.ndarray) and info[key].shape == (4,)
        assert info[key].dtype == np.float64 and np.all(np.isfinite(info[key]))
    assert isinstance(info["obstacles"], np.ndarray)
    assert info["obstacles"].shape == (n_obstacles, 3)
    for key in ("distance", "phi_rel"):
        assert type(info[key]) is float
    for key in ("tracking", "collided", "lost"):
        assert type(info[key]) is bool
    assert type(info["step"]) is int
    assert info["tracking"] == (info["distance"] <= 20.0)
    if after_step:
        terms = info["reward_terms"]
        assert set(terms) == {"track", "course", "steady", "safety"}
        assert all(type(v) is float for v in terms.values())


@pytest.mark.parametrize(("env_id", "n_obstacles"), list(zip(IDS, (0, 0, 3), strict=True)))
def test_info_contract(env_id, n_obstacles):
    env = gym.make(env_id)
    _, info = env.reset(seed=1)
    _check_info(info, n_obstacles, after_step=False)
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())
        _check_info(info, n_obstacles, after_step=True)


def test_info_is_a_copy():
    env = UAVTrackingEnv(task="obstacles")
    _, info = env.reset(seed=0)
    before = info["uav"].copy()
    env.step(np.array([1.0, 1.0]))
    np.testing.assert_array_equal(info["uav"], before)
    info["obstacles"][:] = 0.0
    assert np.any(env.world.obstacles != 0.0)


# ----------------------------------------------------------------------------------- errors
@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [-np.inf, 1.0]])
def test_non_finite_action_rejected(bad):
    env = UAVTrackingEnv(task="cv")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array(bad))
    with pytest.raises(ValueError, match="action"):
        env.step(bad)  # a plain list too


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((1, 2)), 0.5, [], "ab", [[0.0], [1.0]]])
def test_wrong_shape_or_type_rejected(bad):
    env = UAVTrackingEnv(task="cv")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)


def test_errors_through_gym_make():
    env = gym.make("uavtrack/CV-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        UAVTrackingEnv(task="cv", render_mode="ascii")


def test_rgb_array_render():
    env = UAVTrackingEnv(task="obstacles", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(2))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()


# ---------------------------------------------------------------------------- env checkers
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(gym.make(env_id).unwrapped)
        gym_check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_env_checker(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(env_id).unwrapped)


def test_relative_observation_mode_checks():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("uavtrack/ManeuverObstacles-v0", observation="relative").unwrapped
        gym_check_env(env)
        sb3_check_env(env)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (14,)


def test_stepping_before_reset_is_refused():
    import gymnasium as gym

    from uavtrack.env.tracking_env import UAVTrackingEnv
    from uavtrack.env.vector_env import UAVTrackingVectorEnv

    with pytest.raises(gym.error.ResetNeeded):
        UAVTrackingEnv(task="obstacles").step(np.zeros(2))
    venv = UAVTrackingVectorEnv(3, "obstacles")
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((3, 2)))
    venv.reset(seed=0)
    venv.step(np.zeros((3, 2)))  # after reset: fine


def test_every_env_and_wrapper_refuses_a_step_before_reset():
    """Gymnasium's ResetNeeded from the single env, the vector env, both safety wrappers and
    the SB3 adapter (and the 3D env, which steps through the 2D env's step)."""
    import gymnasium as gym

    from uavtrack.env.shield import ShieldVectorWrapper, ShieldWrapper
    from uavtrack.env.tracking_env import UAVTrackingEnv
    from uavtrack.env.vector_env import UAVTrackingVectorEnv

    steps = [lambda: UAVTrackingEnv(task="cv").step(np.zeros(2)),
             lambda: gym.make("uavtrack/CV-v0").step(np.zeros(2)),
             lambda: UAVTrackingVectorEnv(2, "cv").step(np.zeros((2, 2))),
             lambda: ShieldWrapper(UAVTrackingEnv(task="obstacles")).step(np.zeros(2)),
             lambda: ShieldVectorWrapper(UAVTrackingVectorEnv(2, "obstacles")).step(
                 np.zeros((2, 2)))]
    try:
        from uavtrack.integrations.sb3 import UAVTrackingSB3VecEnv
    except ImportError:
        pass
    else:
        steps.append(lambda: UAVTrackingSB3VecEnv(UAVTrackingVectorEnv(
            2, "cv", autoreset_mode="SameStep")).step(np.zeros((2, 2))))
    for step in steps:
        with pytest.raises(gym.error.ResetNeeded):
            step()
