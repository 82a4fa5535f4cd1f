"""What the 3D world (env/flight3d.py) adds to a WorldConfig: the held altitude, the cylinders'
height, the controller rate, the altitude observation, the speed reference's limits, an airbrake
and the autopilot's gains. Plain data: it imports no flight simulator."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from uavtrack.env.autopilot import AutopilotGains
from uavtrack.errors import ConfigError


@dataclass(frozen=True)
class FlightConfig:
    """What the 3D world adds to a :class:`WorldConfig`."""

    altitude: float = 50.0
    """Altitude the autopilot holds [m]; the UAV starts there, level, at ``uav_speed0``."""
    obstacle_height: float = 200.0
    """Height of the cylinders [m]: above any altitude flown, so they are the 2D discs."""
    control_hz: int = 120
    """Flight-controller rate (PyFlyt's default; physics runs at 240 Hz)."""
    altitude_observation: bool = False
    """Append the altitude error / altitude_scale and the vertical speed / vz_scale (both
    clipped to +-1) to the observation; off: the 2D world's observation, so a 2D policy flies
    unchanged."""
    altitude_scale: float = 10.0
    vz_scale: float = 5.0
    speed_lead: float = 5.0
    """The speed reference stays at most this far above the airspeed [m/s] (full throttle
    from 4 m/s of error on) ..."""
    speed_lag: float = 2.0
    """... and at most this far below it: the airframe slows by its drag alone (1.2-1.7
    m/s^2), so a reference free to fall would run away from it."""
    airbrake_cda: float = 0.0
    """Drag area C_d A [m^2] of an airbrake fitted to the fixed-wing (PyFlyt's has none), fully
    open; 0: none. 0.03 (a 16 cm square plate, C_d 1.2) brakes the 2.35 kg airframe at about
    5 m/s^2 at 25 m/s, the 2D model's a_max."""
    gains: AutopilotGains = dataclasses.field(default_factory=AutopilotGains)

    def substeps(self, dt: float) -> int:
        """Control steps per world step; dt must be a whole number of them."""
        k = round(dt * self.control_hz)
        if k < 1 or abs(k - dt * self.control_hz) > 1e-9:
            raise ConfigError(f"FlightConfig.control_hz={self.control_hz} must fit a whole "
                              f"number of control steps in dt={dt}")
        return k

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "flight3d") -> FlightConfig:
        """The config ``dataclasses.asdict`` wrote (a run's config.json); ConfigError naming
        an unknown key."""
        names = {f.name for f in dataclasses.fields(cls)}
        gain_names = {f.name for f in dataclasses.fields(AutopilotGains)}
        gains = data.get("gains", {})
        bad = sorted(set(data) - names) + sorted(f"gains.{k}" for k in set(gains) - gain_names)
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad}")
        return cls(**{**data, "gains": AutopilotGains(**gains)})
