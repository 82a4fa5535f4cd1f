"""The batched env against N single envs in Gymnasium's SyncVectorEnv, both autoreset modes."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import uavtrack  # noqa: F401  (registers the ids)
from uavtrack import UAVTrackingEnv, UAVTrackingVectorEnv

# Short episodes (truncation), a small detection range (losses) and obstacles close to the
# start (collisions), so that episodes end at different times and for every reason.
HARD = {"max_steps": 50, "detection_range": 100.0, "obstacle_along_min": 20.0,
        "obstacle_along_max": 250.0}
INFO_KEYS = ("uav", "target", "distance", "phi_rel", "tracking", "obstacles", "collided", "lost",
             "step")
TERMS = ("track", "course", "steady", "safety")


def make_pair(env_id, task, n, mode, **kwargs):
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                       autoreset_mode=mode, **kwargs)
    sync = SyncVectorEnv([lambda: UAVTrackingEnv(task=task, **kwargs)] * n,
                         autoreset_mode=AutoresetMode(mode))
    return vec, sync


def assert_info_equal(vi, si, n):
    for key in INFO_KEYS:
        mask = si[f"_{key}"]
        np.testing.assert_array_equal(vi[f"_{key}"], mask, err_msg=key)
        np.testing.assert_array_equal(np.asarray(vi[key])[mask], np.asarray(si[key])[mask],
                                      err_msg=key)
    if "reward_terms" in si:
        mask = si["_reward_terms"]
        np.testing.assert_array_equal(vi["_reward_terms"], mask)
        for term in TERMS:
            np.testing.assert_array_equal(vi["reward_terms"][term][mask],
                                          si["reward_terms"][term][mask], err_msg=term)
    else:
        assert not np.any(vi.get("_reward_terms", np.zeros(n, dtype=bool)))


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize(("env_id", "task"), [("uavtrack/ManeuverObstacles-v0", "obstacles"),
                                              ("uavtrack/Maneuver-v0", "maneuver")])
def test_matches_sync_vector_env(env_id, task, mode):
    n, steps = 5, 600
    vec, sync = make_pair(env_id, task, n, mode, **HARD)
    assert isinstance(vec, UAVTrackingVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode(mode)
    assert vec.observation_space == sync.observation_space
    assert vec.single_observation_space == sync.single_observation_space
    assert vec.single_action_space == sync.single_action_space
    vo, vi = vec.reset(seed=100)
    so, si = sync.reset(seed=100)
    np.testing.assert_array_equal(vo, so)
    assert_info_equal(vi, si, n)
    rng = np.random.default_rng(0)
    ends = {"collided": 0, "lost": 0, "truncated": 0, "final_obs": 0}
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n, 2))
        actions[:2] = (1.0, 1.0)  # worlds 0 and 1 circle at full speed: the target gets away
        actions = actions.astype(np.float32)
        vo, vr, vte, vtr, vi = vec.step(actions)
        so, sr, ste, str_, si = sync.step(actions)
        np.testing.assert_array_equal(vo, so)
        np.testing.assert_array_equal(vr, sr)
        np.testing.assert_array_equal(vte, ste)
        np.testing.assert_array_equal(vtr, str_)
        assert vo.dtype == np.float32 and vte.dtype == bool and vtr.dtype == bool
        assert_info_equal(vi, si, n)
        if mode == "SameStep" and "_final_obs" in si:
            mask = si["_final_obs"]
            np.testing.assert_array_equal(vi["_final_obs"], mask)
            np.testing.assert_array_equal(mask, vte | vtr)
            for i in np.flatnonzero(mask):
                np.testing.assert_array_equal(vi["final_obs"][i], si["final_obs"][i])
            assert_info_equal(vi["final_info"], si["final_info"], n)
            fi = vi["final_info"]
            ends["collided"] += int(fi["collided"][mask].sum())
            ends["lost"] += int(fi["lost"][mask].sum())
            ends["final_obs"] += int(mask.sum())
        elif mode == "SameStep":
            assert not np.any(vi.get("_final_obs", False))
        if mode == "NextStep":
            ends["collided"] += int((vte & vi["collided"]).sum())
            ends["lost"] += int((vte & vi["lost"]).sum())
        ends["truncated"] += int(vtr.sum())
    # Episodes ended for every reason, at different times, many times over.
    assert ends["truncated"] >= 10 and ends["lost"] >= 3
    if task == "obstacles":
        assert ends["collided"] >= 3
    if mode == "SameStep":
        assert ends["final_obs"] >= 20


def test_world_i_is_a_single_env_with_seed_plus_i():
    vec = gym.make_vec("uavtrack/ManeuverObstacles-v0", num_envs=3,
                       vectorization_mode="vector_entry_point")
    vo, vi = vec.reset(seed=7)
    for i in range(3):
        single = gym.make("uavtrack/ManeuverObstacles-v0").unwrapped
        so, si = single.reset(seed=7 + i)
        np.testing.assert_array_equal(vo[i], so)
        np.testing.assert_array_equal(vi["obstacles"][i], si["obstacles"])
    vo2, _ = vec.reset(seed=[9, 8, 7])
    np.testing.assert_array_equal(vo2[2], vo[0])


def test_nextstep_restart_ignores_the_action_and_returns_zero_reward():
    vec = UAVTrackingVectorEnv(2, task="cv", max_steps=3)
    vec.reset(seed=0)
    for _ in range(3):
        _, _, terminated, truncated, _ = vec.step(np.zeros((2, 2)))
    assert truncated.all() and not terminated.any()
    first, _ = UAVTrackingVectorEnv(2, task="cv", max_steps=3).reset(seed=0)
    # The restart draws the next episode from each world's stream, whatever the action.
    obs, reward, terminated, truncated, info = vec.step(np.full((2, 2), 1.0))
    np.testing.assert_array_equal(reward, [0.0, 0.0])
    assert not terminated.any() and not truncated.any()
    np.testing.assert_array_equal(info["step"], [0, 0])
    assert not info["_reward_terms"].any()
    assert not np.array_equal(obs, first)
    single = UAVTrackingEnv(task="cv", max_steps=3)
    single.reset(seed=0)
    np.testing.assert_array_equal(obs[0], single.reset()[0])


def test_reset_mask_resets_only_the_masked_worlds():
    vec = UAVTrackingVectorEnv(3, task="maneuver")
    vec.reset(seed=0)
    for _ in range(5):
        obs, *_ = vec.step(np.zeros((3, 2)))
    new, info = vec.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(new[[0, 2]], obs[[0, 2]])
    np.testing.assert_array_equal(info["step"], [5, 0, 5])
    np.testing.assert_array_equal(info["_step"], [False, True, False])
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.ones(2, dtype=bool)})


def test_max_episode_steps_and_kwargs_reach_the_worlds():
    vec = gym.make_vec("uavtrack/CV-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.config.max_steps == 400  # the registered TimeLimit
    vec = gym.make_vec("uavtrack/CV-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=30)
    assert vec.config.max_steps == 30
    vec = gym.make_vec("uavtrack/CV-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       max_steps=20, sensor_range=70.0)
    assert vec.config.max_steps == 20 and vec.config.sensor_range == 70.0
    assert vec.num_envs == 2 and vec.observation_space.shape == (2, 12)
    assert vec.action_space.shape == (2, 2)


@pytest.mark.parametrize("bad", [[[np.nan, 0.0], [0.0, 0.0]], [[0.0, 0.0], [np.inf, 0.0]]])
def test_non_finite_actions_rejected(bad):
    vec = UAVTrackingVectorEnv(2, task="cv")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step(np.array(bad))


@pytest.mark.parametrize("shape", [(2,), (3, 2), (2, 3), (1, 2)])
def test_wrong_action_shape_rejected(shape):
    vec = UAVTrackingVectorEnv(2, task="cv")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step(np.zeros(shape))


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="autoreset_mode"):
        UAVTrackingVectorEnv(2, task="cv", autoreset_mode="Sometimes")
    with pytest.raises(ValueError, match="Disabled"):
        UAVTrackingVectorEnv(2, task="cv", autoreset_mode="Disabled")
    with pytest.raises(ValueError, match="num_envs"):
        UAVTrackingVectorEnv(-1, task="cv")
    with pytest.raises(ValueError, match="seeds"):
        UAVTrackingVectorEnv(2, task="cv").reset(seed=[1, 2, 3])


def test_speed_and_heading_stay_in_range_for_a_large_batch():
    vec = UAVTrackingVectorEnv(256, task="obstacles", autoreset_mode="SameStep")
    vec.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(50):
        obs, reward, *_ , info = vec.step(rng.uniform(-3, 3, (256, 2)))
        assert vec.observation_space.contains(obs) and np.all(np.isfinite(reward))
        assert np.all((info["uav"][:, 3] >= 10) & (info["uav"][:, 3] <= 40))
        assert np.all((info["uav"][:, 2] >= -math.pi) & (info["uav"][:, 2] < math.pi))
