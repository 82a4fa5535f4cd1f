"""The one rollout step and the episode statistics shared by training, evaluation, benchmarks."""

from __future__ import annotations

import numpy as np
import pytest

from uavtrack.config import world_config
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.env.world import TrackingWorld
from uavtrack.rollout import METRICS, EpisodeStats, StepOutcome, step_env, step_world

CFG = world_config("cv", max_steps=3)  # D_e = 20 m, a_max = 5 m/s^2


def _outcome(reward, distance, terminated=(False, False), truncated=(False, False),
             collided=(False, False), lost=(False, False)) -> StepOutcome:
    return StepOutcome(np.zeros((2, 12), np.float32), np.array(reward, float),
                       np.array(terminated), np.array(truncated), np.array(distance, float),
                       np.array(collided), np.array(lost))


def test_episode_stats_against_hand_computed_metrics():
    stats = EpisodeStats(2, CFG)
    live = np.array([True, True])
    # Step 1: world 0 at 10 m (tracking), world 1 at 30 m; accelerations |0.5| and |-2 -> -1|.
    stats.add(_outcome([1.0, -0.5], [10.0, 30.0]), np.array([[0.5, 0.0], [-2.0, 0.3]]), live)
    # Step 2: world 1 collides (terminated); world 0 tracks at 20 m (D <= D_e counts).
    stats.add(_outcome([1.0, -10.0], [20.0, 25.0], terminated=(False, True),
                       collided=(False, True)), np.array([[0.0, 0.0], [1.0, 0.0]]), live)
    # Step 3: world 1 is finished and masked out; world 0 reaches the time limit at 21 m.
    stats.add(_outcome([0.25, 99.0], [21.0, 1.0], truncated=(True, True)),
              np.array([[-0.2, 0.0], [0.9, 0.0]]), np.array([True, False]))
    m = stats.metrics()
    assert set(m) == set(METRICS)
    np.testing.assert_allclose(m["return"], [2.25, -10.5])
    np.testing.assert_array_equal(m["length"], [3, 2])
    np.testing.assert_array_equal(m["success"], [1.0, 0.0])
    np.testing.assert_allclose(m["tracking_ratio"], [2 / 3, 0.0])
    np.testing.assert_allclose(m["mean_distance"], [17.0, 27.5])
    np.testing.assert_array_equal(m["collided"], [0.0, 1.0])
    np.testing.assert_array_equal(m["lost"], [0.0, 0.0])
    np.testing.assert_allclose(m["mean_abs_accel"], [(2.5 + 0.0 + 1.0) / 3, (5.0 + 5.0) / 2])


def test_clear_and_state_round_trip():
    stats = EpisodeStats(2, CFG)
    stats.add(_outcome([1.0, 2.0], [5.0, 50.0], collided=(False, True)), np.zeros((2, 2)),
              np.array([True, True]))
    saved = stats.state()
    other = EpisodeStats(2, CFG)
    other.load_state(saved)
    for name in METRICS:
        np.testing.assert_array_equal(other.metrics()[name], stats.metrics()[name])
    stats.clear(np.array([False, True]))
    m = stats.metrics()
    assert m["return"].tolist() == [1.0, 0.0] and m["collided"].tolist() == [0.0, 0.0]
    assert m["length"].tolist() == [1.0, 0.0]
    # a checkpoint without the flags (saved between steps, where none is set) loads as False
    old = {n: saved[n] for n in EpisodeStats.SUMS}
    other.load_state(old)
    assert other.metrics()["collided"].tolist() == [0.0, 0.0]


def test_step_world_reports_the_worlds_values_after_the_step():
    world = TrackingWorld(CFG, 2)
    world.reset_worlds(np.arange(2), [np.random.default_rng(s) for s in (0, 1)])
    out = step_world(world, np.zeros((2, 2)))
    np.testing.assert_array_equal(out.next_obs, world.observation())
    np.testing.assert_array_equal(out.distance, world.distance)
    world.step(np.zeros((2, 2)))
    assert not np.array_equal(out.distance, world.distance)  # a copy, not a live view


def test_step_env_holds_the_ended_episode_while_obs_starts_the_next():
    env = UAVTrackingVectorEnv(2, config=CFG, autoreset_mode="SameStep")
    obs, _ = env.reset(seed=[3, 4])
    for t in range(CFG.max_steps):
        action = np.zeros((2, 2), np.float32)
        ref = UAVTrackingVectorEnv(2, config=CFG, autoreset_mode="SameStep")
        ref.reset(seed=[3, 4])
        for _ in range(t):
            ref.step(action)
        r_obs, r_rew, r_term, r_trunc, r_info = ref.step(action)
        obs, out = step_env(env, action)
        np.testing.assert_array_equal(obs, r_obs)
        np.testing.assert_array_equal(out.reward, r_rew)
        if t < CFG.max_steps - 1:
            assert not out.done.any()
            np.testing.assert_array_equal(out.next_obs, r_obs)
            np.testing.assert_array_equal(out.distance, r_info["distance"])
    # The last step truncates both episodes: obs is the new episodes' first observation, the
    # outcome the old episodes' last one.
    assert out.truncated.all() and not out.terminated.any()
    np.testing.assert_array_equal(out.next_obs, np.stack(r_info["final_obs"]))
    np.testing.assert_array_equal(out.distance, r_info["final_info"]["distance"])
    assert not np.array_equal(obs, out.next_obs)
    assert env.world.steps.tolist() == [0, 0]


@pytest.mark.parametrize("live", [np.array([True, True]), np.array([True, False])])
def test_masked_and_unmasked_paths_give_the_same_bits(live):
    rng = np.random.default_rng(5)
    a, b = EpisodeStats(2, CFG), EpisodeStats(2, CFG)
    for _ in range(20):
        out = _outcome(rng.normal(size=2), rng.uniform(0, 40, 2))
        action = rng.uniform(-1.5, 1.5, (2, 2)).astype(np.float32)
        a.add(out, action, live)
        b.add(out, action, np.array([True, True]) & live)
    for name in METRICS:
        assert np.array_equal(a.metrics()[name], b.metrics()[name]), name
