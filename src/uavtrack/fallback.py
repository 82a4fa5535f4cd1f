"""Graceful degradation past a policy's training envelope (docs/model.md §11).

A learned policy is reliable for the targets it was trained on and can collapse behind a faster
one, while pursuit guidance only degrades. :class:`GuidanceFallback` is a run-time monitor in
the Simplex pattern (an unverified controller with a simple one it hands over to, Sha 2001;
Schierman et al. 2015, run-time assurance): while the target estimate in the observation is
faster than any target of the policy's training (plus a margin for the estimate's noise) and
no beam sees an obstacle, pursuit guidance flies; otherwise the policy does. Near obstacles the
policy keeps the command, since it avoids them better than the guidance's potential field.

Like the safety filter, it reads only the observation vector (the onboard runtime's inputs):
the UAV's speed, the beams and the target's velocity relative to the UAV, so it needs an
observation that holds that velocity ('relative', 'estimated', 'estimated-imu').
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.agents.guidance import (
    VELOCITY_OBSERVATIONS,
    PursuitGuidance,
    estimated_target_speed,
)
from uavtrack.config import WorldConfig, world_config
from uavtrack.errors import ConfigError
from uavtrack.limits import FALLBACK, check_ranges
from uavtrack.tables import from_table


@dataclass(frozen=True)
class FallbackConfig:
    """The monitor's parameters: the ``[fallback]`` table of a config file."""

    enabled: bool = False
    """Switch the monitor on (a ``[fallback]`` table that only tunes it leaves it off)."""
    handover_speed: float | None = None
    """Estimated target speed above which pursuit guidance flies [m/s]; None: the fastest
    target of the policy's training plus ``margin``."""
    margin: float = 3.0
    """Added to the fastest trained target speed [m/s]: the estimate's noise under the field
    conditions stays below it (docs/model.md §11)."""
    clear_fraction: float = 0.9
    """Guidance flies only while every beam reads at least this share of its range."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            _bad("enabled", self.enabled, "must be true or false")
        check_ranges("FallbackConfig", self, FALLBACK)  # uavtrack.limits: one range per field


def _bad(name: str, value: Any, why: str) -> None:
    raise ConfigError(f"FallbackConfig.{name} {why}, got {value!r}")


def fallback_config(table: Mapping[str, Any], where: str = "[fallback]") -> FallbackConfig:
    """A :class:`FallbackConfig` from a ``[fallback]`` table; unknown keys are a one-line error."""
    return from_table(FallbackConfig, table, where)


def trained_target_speed(training_world: WorldConfig) -> float:
    """The fastest target of a training world [m/s]: the upper speed of an agile target (in
    any episode: its randomised acceleration included), else the target speed."""
    if training_world.upper("target_accel_max") > 0:
        return float(training_world.target_speed_max)
    return float(training_world.target_speed)


def training_world(meta: Mapping[str, Any], where: str = "the policy") -> WorldConfig:
    """The world a saved policy was trained in, from its metadata (``LoadedPolicy.meta``)."""
    config = meta.get("config")
    world = config.get("world") if isinstance(config, Mapping) else None
    if not isinstance(world, Mapping):
        raise ConfigError(f"{where} does not record its training world: the fallback needs it "
                          "(or a [fallback] handover_speed)")
    try:
        return world_config(**world)
    except ConfigError as e:
        raise ConfigError(f"the training world of {where}: {e}") from None


class GuidanceFallback:
    """``fallback(obs) -> action``: the policy's action, or pursuit guidance's past the
    policy's envelope with nothing in sight. ``obs`` (..., obs_dim), as the policy takes it;
    after each call :attr:`fallback_active` (...,) says where guidance flew. Stateless: each step
    decides on its own observation."""

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], cfg: WorldConfig,
                 handover_speed: float, clear_fraction: float = 0.9) -> None:
        if cfg.observation not in VELOCITY_OBSERVATIONS:
            raise ConfigError(f"the fallback reads the target's speed from the observation: it "
                              f"needs observation in {list(VELOCITY_OBSERVATIONS)}, got "
                              f"{cfg.observation!r}")
        self.guidance = PursuitGuidance(cfg, speed_from_estimate=True)
        self.policy = policy
        self.cfg = cfg
        self.handover_speed = float(handover_speed)
        self.clear_fraction = float(clear_fraction)
        self.fallback_active = np.zeros(0, dtype=bool)

    @classmethod
    def for_policy(cls, policy: Callable[[np.ndarray], np.ndarray], cfg: WorldConfig,
                   meta: Mapping[str, Any], config: FallbackConfig | None = None,
                   where: str = "the policy") -> GuidanceFallback:
        """The monitor of a saved ``policy`` (its metadata ``meta``) flying in ``cfg``."""
        config = config or FallbackConfig()
        speed = config.handover_speed
        if speed is None:
            speed = trained_target_speed(training_world(meta, where)) + config.margin
        return cls(policy, cfg, speed, config.clear_fraction)

    def to_card(self) -> dict[str, float]:
        """The parameters an exported actor card carries (``fallback``)."""
        return {"handover_speed": self.handover_speed, "clear_fraction": self.clear_fraction}

    @classmethod
    def from_card(cls, actor: Callable[[np.ndarray], np.ndarray], card: Mapping[str, Any],
                  where: str = "the card") -> GuidanceFallback:
        """``actor`` behind the fallback an exported card's ``fallback`` entry describes,
        in the card's own test world (its ``world`` entry)."""
        entry, world = card.get("fallback"), card.get("world")
        if not isinstance(entry, Mapping) or not isinstance(world, Mapping):
            raise ConfigError(f"{where} has no fallback (and world) entry; export it with "
                              "'uavtrack export --fallback'")
        try:
            config = fallback_config(entry, f"the fallback of {where}")
            if config.handover_speed is None:
                raise ConfigError("its fallback entry lacks handover_speed")
            return cls(actor, world_config(**world), config.handover_speed,
                       config.clear_fraction)
        except (ConfigError, TypeError) as e:
            raise ConfigError(f"{where}: {e}") from None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action = np.asarray(self.policy(obs), dtype=np.float64)
        obs = np.asarray(obs, dtype=np.float64)
        ranges = self.cfg.observation_layout["ranges"].slice
        clear = (obs[..., ranges] >= self.clear_fraction).all(axis=-1)
        self.fallback_active = clear & (estimated_target_speed(obs, self.cfg) > self.handover_speed)
        if not self.fallback_active.any():
            return action
        return np.where(self.fallback_active[..., None], self.guidance(obs), action)
