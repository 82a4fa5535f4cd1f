"""The team baseline: each UAV flies pursuit guidance toward the target the assignment layer
gave it, and keeps its separation by the same potential field it uses for obstacles, with
every observed teammate as one more direction to push away from (docs/model.md §12); and
:func:`team_policy`, what flies every UAV of a team for a given policy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import NEIGHBOUR_VALUES, WorldConfig


@dataclass(frozen=True)
class TeamPursuit(PursuitGuidance):
    """obs (..., obs_dim) of a team world -> action (..., 2); the own observation comes first,
    so this is :class:`PursuitGuidance` plus the teammates."""

    def _seen(self, obs: np.ndarray, closeness: np.ndarray, angles: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.cfg
        k = cfg.neighbours
        if k == 0:
            return closeness, angles
        block = obs[..., cfg.observation_layout["teammates"].slice].reshape(
            *obs.shape[:-1], k, NEIGHBOUR_VALUES)
        present = block[..., 0] > 0.5
        dx, dy = block[..., 1] * cfg.sensor_range, block[..., 2] * cfg.sensor_range
        bearing = np.arctan2(dy, dx)
        edge = np.hypot(dx, dy) - cfg.separation / 2  # to the teammate's disc, as a beam sees it
        mates = np.where(present & (np.abs(bearing) <= np.pi / 2),
                         np.clip(1.0 - edge / cfg.sensor_range, 0.0, 1.0), 0.0)
        beams = np.broadcast_to(angles, closeness.shape)
        return (np.concatenate([closeness, mates], axis=-1),
                np.concatenate([beams, bearing], axis=-1))


def team_policy(policy: Any, cfg: WorldConfig) -> Any:
    """What flies every UAV: the team baseline for pursuit guidance; a single-UAV policy on
    each UAV's own observation (its teammate block left out); a team policy as it is."""
    if isinstance(policy, PursuitGuidance):
        return TeamPursuit(cfg)
    own = cfg.observation_layout.own_size
    if int(policy.meta.get("obs_dim", cfg.obs_dim)) == own and own != cfg.obs_dim:
        def single(obs: np.ndarray) -> np.ndarray:
            return np.asarray(policy(obs[..., :own]))

        return single
    return policy
