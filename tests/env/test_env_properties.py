"""Outside checks of the environment.

1. Independent recomputation: from the info contract alone (UAV and target before and after,
   the obstacles, the action) a scalar re-implementation of docs/model.md §1-3 (``conftest.Ref``)
   recomputes the new UAV state, the target's arc, distance, phi_rel, the range readings, the
   flags and the four reward terms of every step, on random seeds and random actions.
2. Property-based: any finite actions keep every state finite and inside its range.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uavtrack  # noqa: F401  (registers the ids)
from uavtrack import UAVTrackingEnv, UAVTrackingVectorEnv

TOL = 1e-6
# The observation is float32: reading / L_s rounds by up to half an ulp of 1.0 (2**-24), so the
# readings recovered as obs * L_s carry up to L_s * 2**-24 = 3e-6 m of rounding on top of TOL.
F32 = 2.0**-24


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def seek_obstacle(info, rng):
    ux, uy, h, _ = info["uav"]
    obs = info["obstacles"]
    if len(obs) == 0:
        return rng.uniform(-1.6, 1.6, 2)
    k = int(np.argmin(np.hypot(obs[:, 0] - ux, obs[:, 1] - uy)))
    err = wrap(math.atan2(obs[k, 1] - uy, obs[k, 0] - ux) - h)
    return np.array([rng.uniform(-0.5, 1.5), np.clip(4.0 * err + rng.normal(0, 0.5), -1.5, 1.5)])


def pursue(info, rng):
    wanted = 20.0 + 0.6 * (info["distance"] - 8.0)
    return np.array([np.clip(0.3 * (wanted - info["uav"][3]), -1.2, 1.2),
                     np.clip(4.0 * info["phi_rel"] + rng.normal(0, 0.2), -1.2, 1.2)])


POLICIES = {
    "uniform": lambda info, rng: rng.uniform(-1.6, 1.6, 2),
    "seek obstacle": seek_obstacle,
    "flee": lambda info, rng: np.array([rng.uniform(0, 1), 1.0]),
    "pursue": pursue,
}


def check_step(ref, cfg, before, action, obs, reward, terminated, truncated, info):
    """Recompute one step from (info before, action, info after) alone and compare."""
    # UAV: clip the action, semi-implicit Euler.
    uav, accel = ref.uav_step(before["uav"], action, cfg)
    np.testing.assert_allclose(info["uav"], uav, rtol=0, atol=TOL)
    assert -math.pi <= info["uav"][2] < math.pi

    # Target: constant speed; the heading change gives the turn rate of one exact arc.
    x0, y0, h0, v = before["target"]
    x1, y1, h1, v1 = info["target"]
    assert v1 == v == cfg.target_speed
    omega = wrap(h1 - h0) / cfg.dt
    assert abs(omega) <= cfg.target_omega_max + 1e-9
    if abs(omega) > 1e-12:
        ex = x0 + v / omega * (math.sin(h0 + omega * cfg.dt) - math.sin(h0))
        ey = y0 + v / omega * (math.cos(h0) - math.cos(h0 + omega * cfg.dt))
    else:
        ex, ey = x0 + v * math.cos(h0) * cfg.dt, y0 + v * math.sin(h0) * cfg.dt
    np.testing.assert_allclose([x1, y1], [ex, ey], rtol=0, atol=TOL)

    # Relative geometry, from the recomputed UAV and the reported target.
    distance, phi_rel = ref.relative(uav, info["target"])
    assert info["distance"] == pytest.approx(distance, abs=TOL)
    assert math.cos(info["phi_rel"]) == pytest.approx(math.cos(phi_rel), abs=TOL)
    assert math.sin(info["phi_rel"]) == pytest.approx(math.sin(phi_rel), abs=TOL)

    # Sensors and flags.
    circles = [tuple(c) for c in info["obstacles"]]
    readings = ref.readings(uav, circles, cfg)
    np.testing.assert_allclose(obs[5:12].astype(np.float64) * cfg.sensor_range, readings, rtol=0,
                               atol=TOL + cfg.sensor_range * F32)
    hit = ref.collided(uav, circles)
    lost = distance > cfg.detection_range
    assert info["collided"] == hit and info["lost"] == lost
    assert info["tracking"] == (distance <= cfg.eligible_distance)
    assert terminated == (hit or lost)
    assert truncated == (info["step"] >= cfg.max_steps and not terminated)
    assert info["step"] == before["step"] + 1

    # The rest of the observation (docs/model.md §3.1), unclipped.
    expected_obs = [uav[0] / 1000.0, uav[1] / 1000.0, (uav[3] - 25.0) / 15.0, phi_rel / math.pi,
                    distance / 200.0]
    np.testing.assert_allclose(obs[:5], expected_obs, rtol=0, atol=TOL)

    # Reward terms (docs/model.md §3.3) and the weighted total.
    terms = ref.terms(distance, before["distance"], phi_rel, accel, readings, hit, cfg)
    for key, value in terms.items():
        assert info["reward_terms"][key] == pytest.approx(value, abs=TOL), key
    assert reward == pytest.approx(ref.total(terms), abs=TOL)
    return readings, hit, lost


CASES = {
    "obstacles": ("uavtrack/ManeuverObstacles-v0", {}),
    "close obstacles": ("uavtrack/ManeuverObstacles-v0",
                        {"obstacle_along_min": 20.0, "obstacle_along_max": 250.0}),
    "maneuver": ("uavtrack/Maneuver-v0", {}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_independent_recomputation(ref, case):
    env_id, kwargs = CASES[case]
    env = gym.make(env_id, **kwargs)
    cfg = env.unwrapped.config
    rng = np.random.default_rng(sorted(CASES).index(case))
    seen = {"steps": 0, "partial": 0, "collided": 0, "lost": 0, "truncated": 0, "clipped": 0,
            "near": 0, "far": 0}
    for episode in range(12):
        seed = int(rng.integers(2**31))
        obs, info = env.reset(seed=seed)
        policy = list(POLICIES.values())[episode % len(POLICIES)]
        for _ in range(400):
            action = policy(info, rng).astype(np.float32)
            before = info
            obs, reward, terminated, truncated, info = env.step(action)
            readings, hit, lost = check_step(ref, cfg, before, action, obs, reward, terminated,
                                             truncated, info)
            seen["steps"] += 1
            seen["partial"] += any(0 < d < cfg.sensor_range for d in readings)
            seen["clipped"] += bool(np.any(np.abs(action) > 1))
            seen["near"] += info["distance"] <= cfg.eligible_distance
            seen["far"] += info["distance"] > cfg.eligible_distance
            if terminated or truncated:
                seen["collided"] += hit
                seen["lost"] += lost
                seen["truncated"] += truncated
                break
    # The sample covers what it claims to check: every reward branch and episode end.
    assert seen["clipped"] > 50 and seen["lost"] >= 1 and seen["far"] > 50
    if cfg.num_obstacles:
        assert seen["partial"] > 20 and seen["collided"] >= 1
    else:
        assert seen["near"] > 300 and seen["truncated"] >= 1


def test_independent_recomputation_relative_mode(ref):
    env = UAVTrackingEnv(task="maneuver", observation="relative")
    cfg = env.config
    rng = np.random.default_rng(5)
    obs, info = env.reset(seed=77)
    for _ in range(150):
        before = info
        action = rng.uniform(-1, 1, 2)
        obs, reward, terminated, truncated, info = env.step(action)
        check_step(ref, cfg, before, action, obs, reward, terminated, truncated, info)
        _, _, h, v = info["uav"]
        _, _, th, tv = info["target"]
        rvx, rvy = tv * math.cos(th) - v * math.cos(h), tv * math.sin(th) - v * math.sin(h)
        forward = (math.cos(h) * rvx + math.sin(h) * rvy) / cfg.v_max
        left = (-math.sin(h) * rvx + math.cos(h) * rvy) / cfg.v_max
        np.testing.assert_allclose(obs[12:14], [forward, left], rtol=0, atol=TOL)
        if terminated or truncated:
            break


def test_observation_noise_leaves_the_world_alone():
    clean = UAVTrackingEnv(task="cv")
    noisy = UAVTrackingEnv(task="cv", distance_noise=5.0, bearing_noise=0.1)
    o1, i1 = clean.reset(seed=3)
    o2, i2 = noisy.reset(seed=3)
    # Noise draws come after the episode draws: same world, different observation.
    np.testing.assert_array_equal(i1["target"], i2["target"])
    assert i1["distance"] == i2["distance"]
    assert o1[4] != o2[4] and o1[3] != o2[3]
    np.testing.assert_array_equal(o1[:3], o2[:3])
    _, r1, _, _, i1 = clean.step(np.zeros(2))
    _, r2, _, _, i2 = noisy.step(np.zeros(2))
    assert r1 == r2 and i1["distance"] == i2["distance"]


# ------------------------------------------------------------------- property-based (hypothesis)
finite = st.floats(allow_nan=False, allow_infinity=False)
actions_strategy = st.lists(st.tuples(finite, finite), min_size=1, max_size=120)
SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
_ENVS = {
    "obstacles": UAVTrackingEnv(task="obstacles", obstacle_along_min=20.0,
                                obstacle_along_max=250.0),
    "maneuver": UAVTrackingEnv(task="maneuver", observation="relative"),
}


def _assert_sane(env, obs, reward, info):
    cfg = env.config
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    assert env.observation_space.contains(obs)
    for key in ("uav", "target"):
        assert np.all(np.isfinite(info[key]))
        assert -math.pi <= info[key][2] < math.pi
    assert cfg.v_min <= info["uav"][3] <= cfg.v_max
    assert -math.pi <= info["phi_rel"] < math.pi and math.isfinite(info["distance"])
    readings = obs[5:5 + len(cfg.sensor_angles_deg)]
    assert np.all((readings >= 0.0) & (readings <= 1.0))
    assert np.all((env.world.readings >= 0.0) & (env.world.readings <= cfg.sensor_range))
    assert all(math.isfinite(v) for v in info["reward_terms"].values())
    assert -1.0 <= info["reward_terms"]["steady"] <= 0.0
    assert -1.0 <= info["reward_terms"]["course"] <= 0.0


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), actions=actions_strategy,
       task=st.sampled_from(sorted(_ENVS)))
def test_any_finite_actions_keep_the_state_in_range(seed, actions, task):
    env = _ENVS[task]
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(np.array(action))
        _assert_sane(env, obs, reward, info)
        if terminated or truncated:
            obs, info = env.reset()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1),
       actions=st.lists(st.lists(st.tuples(finite, finite), min_size=4, max_size=4),
                        min_size=1, max_size=30))
def test_any_finite_actions_vector_env(seed, actions):
    env = UAVTrackingVectorEnv(4, task="obstacles", autoreset_mode="SameStep", max_steps=20,
                               obstacle_along_min=20.0, obstacle_along_max=250.0)
    obs, _ = env.reset(seed=seed)
    for batch in actions:
        obs, reward, _, _, info = env.step(np.array(batch))
        assert env.observation_space.contains(obs) and np.all(np.isfinite(reward))
        assert np.all((info["uav"][:, 3] >= 10.0) & (info["uav"][:, 3] <= 40.0))
        assert np.all((info["uav"][:, 2] >= -math.pi) & (info["uav"][:, 2] < math.pi))
