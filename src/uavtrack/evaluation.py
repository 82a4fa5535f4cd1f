"""Deterministic evaluation on a fixed list of test seeds, with the metrics of SPEC 5.

A policy maps observations of shape (K, E, obs_dim) to actions (K, E, 2): K agents (seeds of a
training run, or one) each evaluated on the same E test episodes. All K * E episodes run at
once in one :class:`TrackingWorld`, so evaluating five seeds on 200 episodes is one batch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding

from uavtrack.config import WorldConfig
from uavtrack.env.world import TrackingWorld

Policy = Callable[[np.ndarray], np.ndarray]

# Test episodes are seeded from this offset on; training worlds are seeded with the run's seeds
# (small integers) and continue from their own generators, so the two never share a seed.
TEST_SEED_OFFSET = 1_000_000
# Validation episodes (choosing among a run's snapshots, TrainSettings.keep_best) come from
# their own range, so that the test set never influences which policy a run keeps.
VALIDATION_SEED_OFFSET = 2_000_000
METRICS = ("return", "success", "tracking_ratio", "mean_distance", "collided", "lost",
           "mean_abs_accel", "length")


def test_seeds(episodes: int, offset: int = TEST_SEED_OFFSET) -> list[int]:
    """The fixed test-set seeds: ``offset, offset + 1, ...``."""
    return list(range(offset, offset + episodes))


def validation_seeds(episodes: int) -> list[int]:
    """The fixed validation seeds, disjoint from the test and the training seeds."""
    return test_seeds(episodes, VALIDATION_SEED_OFFSET)


@dataclass
class EvalResult:
    """Per-episode metrics, each an array (K, E), plus the recorded trajectories."""

    metrics: dict[str, np.ndarray]
    trajectories: dict[str, np.ndarray] | None = None
    """'uav', 'target' (K, E, T+1, 4), 'distance' (K, E, T+1), 'obstacles' (K, E, M, 3),
    'length' (K, E): rows past an episode's end repeat its last state."""

    def agent_means(self) -> dict[str, np.ndarray]:
        """Mean over the test episodes, one value per agent: (K,) arrays."""
        return {k: v.mean(axis=1) for k, v in self.metrics.items()}


def evaluate(
    policy: Policy,
    cfg: WorldConfig,
    num_agents: int,
    seeds: list[int],
    record: bool = False,
) -> EvalResult:
    """Run every agent on every test seed for one episode, without exploration noise."""
    k, e = num_agents, len(seeds)
    world = TrackingWorld(cfg, k * e)
    n = k * e
    world.reset_worlds(np.arange(n), [seeding.np_random(seeds[i % e])[0] for i in range(n)])
    alive = np.ones(n, dtype=bool)
    ret = np.zeros(n)
    length = np.zeros(n, dtype=np.int64)
    tracked = np.zeros(n)
    dist_sum = np.zeros(n)
    accel_sum = np.zeros(n)
    collided = np.zeros(n, dtype=bool)
    lost = np.zeros(n, dtype=bool)
    truncated = np.zeros(n, dtype=bool)
    if record:
        uav = [world.uav.copy()]
        target = [world.target.copy()]
        distance = [world.distance.copy()]
    for _ in range(cfg.max_steps):
        obs = world.observation().reshape(k, e, -1)
        action = np.asarray(policy(obs), dtype=np.float64).reshape(n, 2)
        # Finished worlds keep stepping (cheap, vectorized) but their results are masked out.
        reward, _, term, trunc = world.step(action)
        ret += np.where(alive, reward, 0.0)
        length += alive
        tracked += alive & (world.distance <= cfg.eligible_distance)
        dist_sum += np.where(alive, world.distance, 0.0)
        accel_sum += np.where(alive, np.abs(np.clip(action[:, 0], -1, 1)) * cfg.a_max, 0.0)
        collided |= alive & world.collided
        lost |= alive & world.lost
        truncated |= alive & trunc
        if record:
            uav.append(np.where(alive[:, None], world.uav, uav[-1]))
            target.append(np.where(alive[:, None], world.target, target[-1]))
            distance.append(np.where(alive, world.distance, distance[-1]))
        alive &= ~(term | trunc)
        if not alive.any():
            break
    steps = np.maximum(length, 1)
    metrics = {
        "return": ret,
        "success": (truncated & ~collided & ~lost).astype(float),
        "tracking_ratio": tracked / steps,
        "mean_distance": dist_sum / steps,
        "collided": collided.astype(float),
        "lost": lost.astype(float),
        "mean_abs_accel": accel_sum / steps,
        "length": length.astype(float),
    }
    metrics = {name: v.reshape(k, e) for name, v in metrics.items()}
    traj = None
    if record:
        traj = {
            "uav": np.stack(uav, axis=1).reshape(k, e, -1, 4),
            "target": np.stack(target, axis=1).reshape(k, e, -1, 4),
            "distance": np.stack(distance, axis=1).reshape(k, e, -1),
            "obstacles": world.obstacles.reshape(k, e, -1, 3),
            "length": length.reshape(k, e),
        }
    return EvalResult(metrics, traj)
