"""Deterministic evaluation on a fixed list of test seeds, with the metrics of docs/model.md §5.

A policy maps observations of shape (K, E, obs_dim) to actions (K, E, 2): K agents (seeds of a
training run, or one) each evaluated on the same E test episodes. All K * E episodes run at
once in one :class:`TrackingWorld`, so evaluating five seeds on 200 episodes is one batch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from gymnasium.utils import seeding

from uavtrack.config import WorldConfig
from uavtrack.env.world import TrackingWorld
from uavtrack.rollout import METRICS, EpisodeStats, step_world

if TYPE_CHECKING:
    from uavtrack.safety import SafetyFilter

__all__ = ["METRICS", "TEST_SEED_OFFSET", "VALIDATION_SEED_OFFSET", "EvalResult", "Policy",
           "evaluate", "test_seeds", "validation_seeds"]

Policy = Callable[[np.ndarray], np.ndarray]

# Test episodes are seeded from this offset on; training worlds are seeded with the run's seeds
# (small integers) and continue from their own generators, so the two never share a seed.
TEST_SEED_OFFSET = 1_000_000
# Validation episodes (choosing among a run's snapshots, TrainSettings.keep_best) come from
# their own range, so that the test set never influences which policy a run keeps.
VALIDATION_SEED_OFFSET = 2_000_000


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
    'length' (K, E): rows past an episode's end repeat its last state; flown through a safety
    filter, 'shield_active' (K, E, T+1): the filter changed the command of the step that led
    to each state (False at the start and past the end)."""

    def agent_means(self) -> dict[str, np.ndarray]:
        """Mean over the test episodes, one value per agent: (K,) arrays."""
        return {k: v.mean(axis=1) for k, v in self.metrics.items()}


def evaluate(
    policy: Policy,
    cfg: WorldConfig,
    num_agents: int,
    seeds: list[int],
    record: bool = False,
    make_world: Callable[[WorldConfig, int], TrackingWorld] | None = None,
    shield: SafetyFilter | None = None,
    on_step: Callable[[], None] | None = None,
) -> EvalResult:
    """Run every agent on every test seed for one episode, without exploration noise.
    ``make_world(cfg, n)`` builds the n worlds (default :class:`TrackingWorld`; the 3D ones:
    env/flight3d.py). With ``shield``, every command goes through that safety filter first
    and the metrics add ``shield_interventions`` (share of an episode's steps where it changed
    the command) and ``shield_change`` (the mean change per step, action units). A policy
    that hands over to guidance (:class:`~uavtrack.fallback.GuidanceFallback`: after each
    call, ``fallback_active`` says where guidance flew) adds ``fallback_share``, the share of
    an episode's steps that guidance flew. ``on_step()`` is called once per step of every world
    (e.g. a progress bar)."""

    k, e = num_agents, len(seeds)
    n = k * e
    world = (make_world or TrackingWorld)(cfg, n)
    world.reset_worlds(np.arange(n), [seeding.np_random(seeds[i % e])[0] for i in range(n)])
    stats = EpisodeStats(n, cfg)
    alive = np.ones(n, dtype=bool)
    recorder = _Recorder(world, n) if record else None
    obs = world.observation()
    tally = None if shield is None else _ShieldTally(shield, n)
    monitored = hasattr(policy, "fallback_active")
    handed = np.zeros(n)
    for _ in range(cfg.max_steps):
        action = np.asarray(policy(obs.reshape(k, e, -1)), dtype=np.float64).reshape(n, 2)
        if on_step is not None:
            on_step()
        if monitored:
            handed += alive & policy.fallback_active.reshape(n)  # type: ignore[attr-defined]
        if tally is not None:
            action = tally.filter(obs, action, alive)
        # Finished worlds keep stepping (cheap, vectorized) but their results are masked out.
        out = step_world(world, action)
        stats.add(out, action, alive)
        if recorder is not None:
            recorder.add(world, out.distance, alive, shield)
        alive &= ~out.done
        if not alive.any():
            break
        obs = out.next_obs
    metrics = {name: v.reshape(k, e) for name, v in stats.metrics().items()}
    if monitored:
        metrics["fallback_share"] = (handed / np.maximum(stats.sums["length"], 1.0)).reshape(k, e)
    if tally is not None:
        metrics.update(tally.metrics(stats, k, e))
    traj = None if recorder is None else recorder.arrays(world, stats, k, e, shield is not None)
    return EvalResult(metrics, traj)


class _ShieldTally:
    """Where and by how much a safety filter changed the commands of the worlds in play."""

    def __init__(self, shield: SafetyFilter, n: int) -> None:
        shield.reset(n=n)
        self.shield = shield
        self.acted, self.changed = np.zeros(n), np.zeros(n)

    def filter(self, obs: np.ndarray, action: np.ndarray, alive: np.ndarray) -> np.ndarray:
        action = self.shield(obs, action)
        self.acted += alive & self.shield.active
        self.changed += np.where(alive, self.shield.change, 0.0)
        return action

    def metrics(self, stats: EpisodeStats, k: int, e: int) -> dict[str, np.ndarray]:
        steps = np.maximum(stats.sums["length"], 1.0)
        return {"shield_interventions": (self.acted / steps).reshape(k, e),
                "shield_change": (self.changed / steps).reshape(k, e)}


class _Recorder:
    """An evaluation's trajectories (``record``): a finished world repeats its last state."""

    def __init__(self, world: TrackingWorld, n: int) -> None:
        self.uav, self.target = [world.uav.copy()], [world.target.copy()]
        self.distance = [world.distance.copy()]
        self.active = [np.zeros(n, dtype=bool)]

    def add(self, world: TrackingWorld, distance: np.ndarray, alive: np.ndarray,
            shield: SafetyFilter | None) -> None:
        if shield is not None:
            self.active.append(alive & shield.active)
        self.uav.append(np.where(alive[:, None], world.uav, self.uav[-1]))
        self.target.append(np.where(alive[:, None], world.target, self.target[-1]))
        self.distance.append(np.where(alive, distance, self.distance[-1]))

    def arrays(self, world: TrackingWorld, stats: EpisodeStats, k: int, e: int,
               shielded: bool) -> dict[str, np.ndarray]:
        traj = {
            "uav": np.stack(self.uav, axis=1).reshape(k, e, -1, 4),
            "target": np.stack(self.target, axis=1).reshape(k, e, -1, 4),
            "distance": np.stack(self.distance, axis=1).reshape(k, e, -1),
            "obstacles": world.obstacles.reshape(k, e, -1, 3),
            "length": stats.sums["length"].astype(np.int64).reshape(k, e),
        }
        if shielded:
            traj["shield_active"] = np.stack(self.active, axis=1).reshape(k, e, -1)
        return traj
