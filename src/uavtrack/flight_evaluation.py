"""The evaluation protocol (uavtrack.evaluation) in the 3D world (env/flight3d.py): the same test
seeds give the same targets and obstacles as in 2D."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.env.flight3d import FlightConfig, FlightWorld
from uavtrack.env.world import TrackingWorld
from uavtrack.evaluation import EvalResult, Policy, evaluate

if TYPE_CHECKING:
    from uavtrack.safety import SafetyFilter


def evaluate_flight(policy: Policy, cfg: WorldConfig, num_agents: int, seeds: list[int],
                    flight: FlightConfig | None = None, batch: int = 16,
                    shield: SafetyFilter | None = None) -> EvalResult:
    """:func:`uavtrack.evaluation.evaluate` in the 3D world: the same test seeds give the same
    targets and obstacles as in 2D. The episodes run ``batch`` at a time (each simulation
    holds about 30 MB), in simulations reused from one batch to the next; ``shield``: the
    safety filter the commands to the autopilot go through."""
    per = max(1, batch // num_agents)
    worlds: dict[int, FlightWorld] = {}

    def make_world(config: WorldConfig, n: int) -> TrackingWorld:
        if n not in worlds:
            worlds[n] = FlightWorld(config, n, flight)
        return worlds[n]

    try:
        parts = [evaluate(policy, cfg, num_agents, seeds[i:i + per], make_world=make_world,
                          shield=shield)
                 for i in range(0, len(seeds), per)]
    finally:
        for world in worlds.values():
            world.close()
    return EvalResult({m: np.concatenate([part.metrics[m] for part in parts], axis=1)
                       for m in parts[0].metrics})
