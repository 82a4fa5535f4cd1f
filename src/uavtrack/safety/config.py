"""The safety filter's parameters: :class:`SafetyConfig`, the ``[safety]`` table of a config
file, checked when it is built."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NoReturn

from uavtrack.errors import ConfigError
from uavtrack.limits import SAFETY, check_ranges
from uavtrack.tables import from_table

__all__ = ["SafetyConfig", "safety_config"]


@dataclass(frozen=True)
class SafetyConfig:
    """The filter's parameters: the ``[safety]`` table of a config file."""

    enabled: bool = False
    """Switch the filter on (a ``[safety]`` table that only tunes it leaves it off)."""
    margin: float = 4.0
    """Clearance the backup keeps from the edge of an assumed obstacle disc [m]."""
    assumed_radius: float = 10.0
    """Radius of the disc behind each beam return [m] (the world's smallest obstacle: 10 m)."""
    horizon: float = 3.0
    """How long the backup maneuver is checked for [s]."""
    memory: int = 10
    """Steps of beam returns remembered (dead-reckoned into the current body frame)."""
    backup_turns: tuple[float, ...] = (1.0, 0.5, 0.0)
    """Turn rates of the backup maneuvers, as fractions of omega_max in (0, 1] (each to the
    left and to the right) or 0 (straight on); every backup brakes."""
    blends: int = 4
    """Commands tried between the proposal and each backup (at 1/blends, 2/blends, ..., 1)."""
    resolution: float = 1.0
    """Cell size of the backup table [m]."""
    drift: float = 1.5
    """How fast the UAV may drift off its predicted backup path [m/s] (wind the filter does
    not know): the clearance asked of the path grows by this each second."""
    wind_window: float = 60.0
    """The wind is estimated from the observed (GNSS) positions against the dead reckoning,
    by least squares with this time constant of forgetting [s]; 0: no wind estimate."""
    range_tolerance: float | None = None
    """Readings within this of the sensor range are taken as no return [m] (a noisy beam
    reads short of its range with nothing in sight); None: 3 x the world's beam noise."""
    actuator_lag: float | None = None
    """The airframe's first-order lag [s] the backup is predicted with; None: the world's."""
    actuator_delay: float | None = None
    """The airframe's dead time [s]; None: the world's."""
    brake_max: float | None = None
    """The largest deceleration [m/s^2] (0: a_max); None: the world's."""
    max_speed: float | None = None
    """A speed governor [m/s]: at or above it a command to speed up is cut to hold the speed
    (an airframe that cannot stop turns away from what its beams first see only when its turn
    radius is short enough); None: no governor."""

    def __post_init__(self) -> None:
        turns = self.backup_turns
        if (not isinstance(turns, list | tuple) or not turns
                or any(isinstance(t, bool) or not isinstance(t, int | float)
                       or not 0.0 <= t <= 1.0 for t in turns)):
            _bad("backup_turns", turns, "must be a non-empty list of numbers in [0, 1]")
        object.__setattr__(self, "backup_turns", tuple(float(t) for t in turns))
        for f in dataclasses.fields(self):
            if f.name == "backup_turns":
                continue
            _check_type(f.name, getattr(self, f.name), str(f.type))
        check_ranges("SafetyConfig", self, SAFETY)  # uavtrack.limits: one range per field


def _check_type(name: str, value: Any, annotation: str) -> None:
    if annotation == "bool":
        if not isinstance(value, bool):
            _bad(name, value, "must be true or false")
        return
    if value is None and "None" in annotation:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        _bad(name, value, "must be a number")
    if not math.isfinite(value):
        _bad(name, value, "must be finite")


def _bad(name: str, value: Any, why: str) -> NoReturn:
    raise ConfigError(f"SafetyConfig.{name} {why}, got {value!r}")


def safety_config(table: Mapping[str, Any], where: str = "[safety]") -> SafetyConfig:
    """A :class:`SafetyConfig` from a ``[safety]`` table; unknown keys are a one-line error."""
    return from_table(SafetyConfig, table, where)
