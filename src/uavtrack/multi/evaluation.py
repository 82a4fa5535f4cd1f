"""Deterministic team evaluation on fixed test seeds: the team metrics of docs/model.md §12.

A policy maps observations (K, E * M, obs_dim) to actions (K, E * M, 2): K agents (seeds of a
run, with one actor shared by every UAV of a team) on the same E test episodes of M UAVs each;
all K * E team worlds run at once in one :class:`~uavtrack.env.team_world.TeamWorld`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding

from uavtrack.config import WorldConfig
from uavtrack.env.team_world import TeamWorld
from uavtrack.multi.separation import TeamFilter

TEAM_METRICS = ("team_tracking_ratio", "min_target_tracking", "success", "collided",
                "uav_collided", "lost", "near_misses", "return", "length")
"""Per episode: team_tracking_ratio (share of target-steps with some UAV within D_e);
min_target_tracking (the least tracked target's share of steps); success (the time limit with
every UAV in play and no target lost); collided (a UAV hit an obstacle); uav_collided (two UAVs
came nearer than the separation); lost (a target was lost); near_misses (share of UAV-steps in
play with a cost in (0, 1): inside the clearance of an obstacle or a teammate without a
collision); return (the UAVs' mean summed reward); length (steps)."""

TeamPolicy = Callable[[np.ndarray], np.ndarray]


@dataclass
class TeamEvalResult:
    """Per-episode metrics (K, E); ``target_tracking`` (K, E, N); the recorded flights."""

    metrics: dict[str, np.ndarray]
    target_tracking: np.ndarray
    trajectories: dict[str, np.ndarray] | None = None
    """'uav' (K, E, T+1, M, 4), 'targets' (K, E, T+1, N, 4), 'out' (K, E, T+1, M),
    'obstacles' (K, E, O, 3), 'length' (K, E); rows past an episode's end repeat its last."""

    def agent_means(self) -> dict[str, np.ndarray]:
        return {k: v.mean(axis=1) for k, v in self.metrics.items()}


class _TeamFlights:
    """The recorded flights of :func:`evaluate_team`: every step's rows of its worlds, a
    finished world's repeated from its last step."""

    def __init__(self, world: TeamWorld) -> None:
        self.world = world
        self.uav = [world.uav.copy()]
        self.targets = [world.world_targets.copy()]
        self.out = [world.out.copy()]

    def add(self, alive: np.ndarray) -> None:
        w, m, nt = self.world, self.world.m, self.world.cfg.num_targets
        self.uav.append(np.where(np.repeat(alive, m)[:, None], w.uav, self.uav[-1]))
        self.targets.append(np.where(np.repeat(alive, nt)[:, None], w.world_targets,
                                     self.targets[-1]))
        self.out.append(np.where(np.repeat(alive, m), w.out, self.out[-1]))

    def arrays(self, k: int, e: int, length: np.ndarray) -> dict[str, np.ndarray]:
        n, m, nt = k * e, self.world.m, self.world.cfg.num_targets

        def per_world(rows: list[np.ndarray], width: int) -> np.ndarray:
            """(T+1, n * width, ...) steps of rows -> (K, E, T+1, width, ...)."""
            steps = np.stack(rows)
            steps = steps.reshape(len(rows), n, width, *steps.shape[2:]).swapaxes(0, 1)
            return steps.reshape(k, e, *steps.shape[1:])

        return {"uav": per_world(self.uav, m), "targets": per_world(self.targets, nt),
                "out": per_world(self.out, m),
                "obstacles": self.world.obstacles[::m].reshape(k, e, -1, 3),
                "length": length.astype(np.int64).reshape(k, e)}


def evaluate_team(policy: TeamPolicy, cfg: WorldConfig, num_agents: int, seeds: list[int],
                  record: bool = False, command_filter: TeamFilter | None = None
                  ) -> TeamEvalResult:
    """Fly every agent's team on every test seed for one episode. With ``command_filter``
    (multi/separation.py: teammates, obstacles or both), every command goes through it first
    and the metrics add ``shield_interventions``: the share of UAV-steps in play where it
    changed the command."""
    k, e, m, nt = num_agents, len(seeds), cfg.num_uavs, cfg.num_targets
    n = k * e
    world = TeamWorld(cfg, n)
    world.reset_worlds(np.arange(n), [seeding.np_random(seeds[i % e])[0] for i in range(n)])
    alive = np.ones(n, dtype=bool)  # the world's episode goes on
    in_play = np.ones(n * m, dtype=bool)
    length, uav_steps, near, filtered = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    tracked = np.zeros((n, nt))
    returns = np.zeros(n * m)
    hit_obstacle, hit_uav, lost, success = (np.zeros(n, dtype=bool) for _ in range(4))
    flights = _TeamFlights(world) if record else None
    if command_filter is not None:
        command_filter.reset()
    obs = world.observation()
    for _ in range(cfg.max_steps):
        action = np.asarray(policy(obs.reshape(k, e * m, -1)), dtype=np.float64).reshape(-1, 2)
        rows = in_play & np.repeat(alive, m)
        if command_filter is not None:
            action = command_filter(obs, action)
            filtered += (rows & command_filter.active).reshape(n, m).sum(axis=1)
        reward, _, terminated, truncated = world.step(action)
        info = world.info()
        returns += np.where(rows, reward, 0.0)
        cost = info["cost"]
        near += (rows & (cost > 0) & (cost < 1)).reshape(n, m).sum(axis=1)
        uav_steps += rows.reshape(n, m).sum(axis=1)
        length += alive
        tracked += alive[:, None] & world.target_tracked
        hit_uav |= (rows & info["uav_collided"]).reshape(n, m).any(axis=1)
        hit_obstacle |= (rows & info["collided"] & ~info["uav_collided"]).reshape(n, m).any(1)
        lost |= alive & world.target_lost.any(axis=1)
        done = (terminated | truncated).reshape(n, m).all(axis=1)
        success |= alive & done & ~lost & ~hit_uav & ~hit_obstacle
        in_play &= ~terminated
        if flights is not None:
            flights.add(alive)
        alive &= ~done
        if not alive.any():
            break
        obs = world.observation()
    per_target = tracked / np.maximum(length, 1.0)[:, None]
    metrics = {
        "team_tracking_ratio": per_target.mean(axis=1),
        "min_target_tracking": per_target.min(axis=1),
        "success": success.astype(float),
        "collided": hit_obstacle.astype(float),
        "uav_collided": hit_uav.astype(float),
        "lost": lost.astype(float),
        "near_misses": near / np.maximum(uav_steps, 1.0),
        "return": returns.reshape(n, m).mean(axis=1),
        "length": length,
    }
    if command_filter is not None:
        metrics["shield_interventions"] = filtered / np.maximum(uav_steps, 1.0)
    return TeamEvalResult({name: v.reshape(k, e) for name, v in metrics.items()},
                          per_target.reshape(k, e, nt),
                          None if flights is None else flights.arrays(k, e, length))
