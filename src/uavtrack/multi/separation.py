"""A separation filter for teams: between any team policy and its UAVs, it keeps each UAV
clear of its teammates, from the teammate block of that UAV's own observation alone.

Each UAV predicts, over ``horizon`` seconds, its own flight under a command (its observed
speed, the command's acceleration and yaw rate held, the world's speed limits) and each
observed teammate's (its observed relative velocity held). A command is clear when the two
stay at least ``separation + margin`` apart. The proposed command is kept when it is clear;
otherwise the filter sends the clear command nearest to it among a grid of candidates (the
accelerations -1, 0, +1 times the turn rates of ``turns`` evenly spaced values in [-1, 1],
normalised units), and with none clear the candidate that keeps the largest distance. This is
the velocity-obstacle idea (Fiorini and Shiller 1998) with constant-velocity neighbours, each
UAV filtering itself (so each does its part of the avoidance, as in reciprocal velocity
obstacles). What it cannot see: teammates beyond the k observed, or beyond the beams' range
(their observed offset is clipped there); the obstacles (the single-UAV safety filter's job).
Stateless, NumPy only, batched over every UAV of every world.

:class:`TeamFilter` puts it in series with the single-UAV safety filter
(:class:`uavtrack.safety.SafetyFilter`, on each UAV's own observation: the obstacles), which
has the last word: an obstacle ends a UAV's flight as surely as a teammate does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError
from uavtrack.safety import SafetyConfig, SafetyFilter

__all__ = ["SeparationConfig", "SeparationFilter", "TeamFilter", "TeamFilterSpec",
           "one_uav_world"]


@dataclass(frozen=True)
class SeparationConfig:
    """The filter's parameters (docs/model.md §12.6)."""

    margin: float = 5.0
    """Distance kept beyond the world's ``separation`` [m]."""
    horizon: float = 1.0
    """How far ahead each command is predicted [s]."""
    turns: int = 9
    """Yaw-rate values of the candidate grid, evenly spaced in [-1, 1] (odd: 0 is one)."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.margin <= 100.0):
            raise ConfigError(f"SeparationConfig.margin must be in [0, 100] m, got "
                              f"{self.margin!r}")
        if not (0.1 <= self.horizon <= 10.0):
            raise ConfigError(f"SeparationConfig.horizon must be in [0.1, 10] s, got "
                              f"{self.horizon!r}")
        if not (isinstance(self.turns, int) and 3 <= self.turns <= 41 and self.turns % 2):
            raise ConfigError(f"SeparationConfig.turns must be an odd integer in [3, 41], got "
                              f"{self.turns!r}")


class SeparationFilter:
    """``filter(obs, action) -> action`` for the UAVs of team worlds: ``obs`` (..., obs_dim),
    ``action`` (..., 2). After each call, ``active`` (...,) says where it changed the command
    and ``change`` (...,) by how much (the Euclidean distance, normalised units)."""

    def __init__(self, cfg: WorldConfig, config: SeparationConfig | None = None) -> None:
        if cfg.neighbours == 0:
            raise ConfigError("the separation filter needs teammates in the observation "
                              "(team_neighbours > 0 and num_uavs > 1)")
        self.cfg = cfg
        self.config = config or SeparationConfig()
        turns = np.linspace(-1.0, 1.0, self.config.turns)
        accels = np.array([-1.0, 0.0, 1.0])
        self.grid = np.stack(np.meshgrid(accels, turns, indexing="ij"), -1).reshape(-1, 2)
        steps = max(1, round(self.config.horizon / cfg.dt))
        self.times = cfg.dt * np.arange(1, steps + 1)  # (T,)
        self.active: np.ndarray = np.zeros(0, dtype=bool)
        self.change: np.ndarray = np.zeros(0)

    def clearance(self, obs: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """(N,) observations, (N, C, 2) commands -> (N, C) the least distance to an observed
        teammate over the horizon under each command [m] (inf with none observed)."""
        cfg, t = self.cfg, self.times
        k = cfg.neighbours
        block = obs[:, cfg.observation_layout["teammates"].slice].reshape(len(obs), k, 5)
        present = block[..., 0] > 0.5
        speed = obs[:, cfg.observation_layout["speed"].offset] * cfg.v_half + cfg.v_mid
        mate_at = block[..., 1:3] * cfg.sensor_range  # (N, k, 2) in the UAV's body frame
        mate_v = block[..., 3:5] * cfg.v_max  # relative velocity, body frame
        mate_v[..., 0] += speed[:, None]  # the teammate's own velocity, body frame
        # Own flight in the body frame of now: speed and heading under the held command.
        v = np.clip(speed[:, None, None] + commands[..., :1] * cfg.a_max * t, cfg.v_min,
                    cfg.v_max)  # (N, C, T)
        heading = commands[..., 1:] * cfg.omega_max * t
        x = np.cumsum(v * np.cos(heading), axis=-1) * cfg.dt
        y = np.cumsum(v * np.sin(heading), axis=-1) * cfg.dt
        mx = mate_at[:, None, None, :, 0] + mate_v[:, None, None, :, 0] * t[:, None]
        my = mate_at[:, None, None, :, 1] + mate_v[:, None, None, :, 1] * t[:, None]
        gap = np.hypot(mx - x[..., None], my - y[..., None])  # (N, C, T, k)
        gap = np.where(present[:, None, None, :], gap, np.inf)
        now = np.where(present, np.hypot(mate_at[..., 0], mate_at[..., 1]), np.inf).min(-1)
        return np.minimum(gap.min(axis=(2, 3)), now[:, None])

    def __call__(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        shape = action.shape
        obs2 = np.asarray(obs, dtype=np.float64).reshape(-1, obs.shape[-1])
        proposal = np.clip(np.asarray(action, dtype=np.float64).reshape(-1, 2), -1.0, 1.0)
        n = len(proposal)
        candidates = np.concatenate(
            [proposal[:, None], np.broadcast_to(self.grid, (n, *self.grid.shape))], axis=1)
        clear_of = self.clearance(obs2, candidates)  # (N, 1 + G)
        need = self.cfg.separation + self.config.margin
        clear = clear_of >= need
        distance = np.sum((candidates - proposal[:, None]) ** 2, axis=-1)
        nearest_clear = np.argmin(np.where(clear, distance, np.inf), axis=1)
        pick = np.where(clear[:, 0], 0,
                        np.where(clear.any(axis=1), nearest_clear, np.argmax(clear_of, axis=1)))
        sent = candidates[np.arange(n), pick]
        self.active = (pick != 0).reshape(shape[:-1])
        self.change = np.sqrt(distance[np.arange(n), pick]).reshape(shape[:-1])
        return sent.reshape(shape)


class TeamFilter:
    """The filters between a team policy and its UAVs, in order: the separation filter, then
    the safety filter on each UAV's own observation (either may be left out). ``active`` after
    each call: where either changed the command."""

    def __init__(self, cfg: WorldConfig, separation: SeparationFilter | None = None,
                 shield: SafetyFilter | None = None) -> None:
        if separation is None and shield is None:
            raise ValueError("TeamFilter needs a separation filter, a safety filter or both")
        self.separation, self.shield = separation, shield
        self.own = cfg.observation_layout.own_size
        self._worlds = -1  # the safety filter's state is per UAV: reset on a new batch
        self.active: np.ndarray = np.zeros(0, dtype=bool)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget the safety filter's memory: of every UAV (a new set of episodes), or of the
        UAV rows ``rows`` (their worlds started new episodes)."""
        if rows is None or self._worlds < 0:
            self._worlds = -1
        elif self.shield is not None:
            self.shield.reset(rows)

    def __call__(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        shape = action.shape
        sent = np.asarray(action, dtype=np.float64).reshape(-1, 2)
        active = np.zeros(len(sent), dtype=bool)
        if self.separation is not None:
            sent = self.separation(obs, sent)
            active |= self.separation.active.reshape(-1)
        if self.shield is not None:
            own = np.asarray(obs, dtype=np.float64).reshape(len(sent), -1)[:, :self.own]
            if self._worlds != len(sent):
                self.shield.reset(n=len(sent))
                self._worlds = len(sent)
            sent = self.shield(own, sent)
            active |= self.shield.active
        self.active = active.reshape(shape[:-1])
        return sent.reshape(shape)


def one_uav_world(cfg: WorldConfig) -> WorldConfig:
    """``cfg`` with one UAV and one target: the world of a UAV's own observation, which the
    single-UAV safety filter of a team is built for."""
    return dataclasses.replace(cfg, num_uavs=1, num_targets=1)


@dataclass(frozen=True)
class TeamFilterSpec:
    """Which filters a team flies through, with their parameters: what a run trained through
    them records (:meth:`record`) and builds afresh for training and validation."""

    separation: SeparationConfig | None = None
    safety: SafetyConfig | None = None
    """The single-UAV safety filter's parameters, for each UAV's own observation."""

    def __post_init__(self) -> None:
        if self.separation is None and self.safety is None:
            raise ValueError("TeamFilterSpec needs a separation filter, a safety filter or both")

    def build(self, cfg: WorldConfig) -> TeamFilter:
        """A fresh :class:`TeamFilter` for ``cfg``'s teams."""
        shield = (None if self.safety is None
                  else SafetyFilter.for_world(one_uav_world(cfg), self.safety))
        separation = None if self.separation is None else SeparationFilter(cfg, self.separation)
        return TeamFilter(cfg, separation, shield)

    def record(self) -> dict[str, Any]:
        """The run's config.json keys: ``separation`` and ``safety`` (as ``train --shield``
        records it), each only when that filter is on."""
        record: dict[str, Any] = {}
        if self.separation is not None:
            record["separation"] = dataclasses.asdict(self.separation)
        if self.safety is not None:
            record["safety"] = {**dataclasses.asdict(self.safety), "enabled": True}
        return record
