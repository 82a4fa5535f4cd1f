"""Deterministic evaluation on the fixed test seeds (model §5), checked against single envs."""

from __future__ import annotations

import numpy as np
import pytest

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import world_config
from uavtrack.env import UAVTrackingEnv
from uavtrack.evaluation import METRICS, TEST_SEED_OFFSET, evaluate
from uavtrack.evaluation import test_seeds as eval_seeds

CV = world_config("cv")


@pytest.fixture(scope="module")
def pursuit_cv():
    return evaluate(PursuitGuidance(CV), CV, 1, eval_seeds(20), record=True)


def _fly(policy, cfg, seed):
    """One episode in a single Gymnasium env: the docs/model.md §5 metrics computed step by step."""
    env = UAVTrackingEnv(config=cfg)
    obs, info = env.reset(seed=seed)
    ret, steps, tracked, dist, accel = 0.0, 0, 0, 0.0, 0.0
    uav = [info["uav"].copy()]
    while True:
        action = np.asarray(policy(obs[None, None]))[0, 0]
        obs, reward, terminated, truncated, info = env.step(action)
        ret += reward
        steps += 1
        tracked += info["distance"] <= cfg.eligible_distance
        dist += info["distance"]
        accel += abs(float(np.clip(action[0], -1, 1))) * cfg.a_max
        uav.append(info["uav"].copy())
        if terminated or truncated:
            break
    return {"return": ret, "length": steps, "tracking_ratio": tracked / steps,
            "mean_distance": dist / steps, "mean_abs_accel": accel / steps,
            "success": float(truncated and not terminated), "collided": float(info["collided"]),
            "lost": float(info["lost"]), "uav": np.array(uav)}


def test_test_seeds_are_fixed_and_far_from_training_seeds():
    seeds = eval_seeds(200)
    assert seeds == list(range(TEST_SEED_OFFSET, TEST_SEED_OFFSET + 200))
    assert eval_seeds(5) == seeds[:5]  # a shorter test set is a prefix of a longer one
    assert TEST_SEED_OFFSET >= 1_000_000  # training seeds are small integers: 0-4, 1000+i
    assert set(seeds).isdisjoint(range(10_000))


def test_pursuit_tracks_the_cv_target(pursuit_cv):
    means = pursuit_cv.agent_means()
    assert set(means) == set(METRICS)
    assert pursuit_cv.metrics["return"].shape == (1, 20)
    assert means["success"][0] == 1.0
    assert means["tracking_ratio"][0] > 0.8
    assert means["collided"][0] == means["lost"][0] == 0.0
    assert (pursuit_cv.metrics["length"] == CV.max_steps).all()


@pytest.mark.parametrize("episode", [0, 13])
def test_an_episode_recomputed_in_a_single_env(pursuit_cv, episode):
    ref = _fly(PursuitGuidance(CV), CV, eval_seeds(20)[episode])
    for m in ("return", "tracking_ratio", "mean_distance", "mean_abs_accel", "length",
              "success", "collided", "lost"):
        assert pursuit_cv.metrics[m][0, episode] == pytest.approx(ref[m], abs=1e-9), m
    traj = pursuit_cv.trajectories
    np.testing.assert_allclose(traj["uav"][0, episode], ref["uav"], rtol=0, atol=1e-9)


def test_terminated_episodes_are_masked_and_agents_kept_apart():
    """Agent 0 flies pursuit, agent 1 turns away and loses the target: each agent's numbers
    are its own, and a lost episode stops counting at its last step."""
    cfg = world_config("cv", max_steps=120)
    pursuit = PursuitGuidance(cfg)

    def two_agents(obs):
        out = np.empty((*obs.shape[:-1], 2))
        out[0] = pursuit(obs[0])
        out[1] = (-1.0, 1.0)  # slow down, circle
        return out

    seeds = eval_seeds(4)
    both = evaluate(two_agents, cfg, 2, seeds, record=True)
    alone = evaluate(pursuit, cfg, 1, seeds)
    for m in METRICS:
        np.testing.assert_array_equal(both.metrics[m][0], alone.metrics[m][0])
    assert (both.metrics["lost"][1] == 1.0).all() and (both.metrics["success"][1] == 0.0).all()
    assert (both.metrics["length"][1] < cfg.max_steps).all()

    def circle(obs):
        return np.broadcast_to(np.array([-1.0, 1.0]), (*obs.shape[:-1], 2))

    for j, seed in enumerate(seeds):
        ref = _fly(circle, cfg, seed)
        assert ref["lost"] == 1.0
        for m in ("return", "length", "tracking_ratio", "mean_distance", "success", "lost"):
            assert both.metrics[m][1, j] == pytest.approx(ref[m], abs=1e-9), m
        # the recorded trajectory stops moving after the episode's end
        n = int(both.trajectories["length"][1, j])
        uav = both.trajectories["uav"][1, j]
        np.testing.assert_allclose(uav[: n + 1], ref["uav"], rtol=0, atol=1e-9)
        assert (uav[n + 1:] == uav[n]).all()
