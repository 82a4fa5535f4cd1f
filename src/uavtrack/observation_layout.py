"""The observation vector's layout in one place (docs/model.md §3.1, §8.2, §9, §12): which
values, in what order, their sizes, offsets, scaling and bounds.

Everything that knows the layout derives it from :func:`observation_layout`:
``WorldConfig.obs_dim``, the worlds' observation assembly and clipping (env/observation.py,
env/team_world.py, env/flight3d.py), the Gymnasium spaces, the env docstring and the exported
actor card's scaling table. It depends on the observation mode, the beams, ``observed_commands``
and, in team worlds, the teammates each UAV observes; the 3D world appends fields of its own
(:meth:`ObservationLayout.extended`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from uavtrack.config import WorldConfig

OBSERVATION_MODES = ("paper", "relative", "estimated", "estimated-imu")
TEAMMATE_VALUES = ("presence", "forward offset", "left offset", "forward velocity",
                   "left velocity")
"""What a UAV observes of each teammate, in order (its body frame)."""
NEIGHBOUR_VALUES = len(TEAMMATE_VALUES)
"""Per observed teammate: presence, relative position (2) and relative velocity (2)."""
_TEAMMATE_BOUNDS = (1.0, 1.0, 1.0, 2.0, 2.0)
CORE_FIELDS = ("position", "speed", "bearing", "distance", "ranges")
"""The fields every mode starts with (the "paper" observation of model §3.1)."""


@dataclass(frozen=True)
class ObservationField:
    """``size`` consecutive values of the observation, from index ``offset``."""

    name: str
    meaning: str
    scaling: str
    """How the values are scaled, as the env docstring writes it (``{c.field}``: the config)."""
    bounds: tuple[float, ...]
    """Per value: the observation space's high (the world clips to +-it)."""
    reads: tuple[str, ...] = ()
    """The WorldConfig fields the scaling reads (the actor card records them)."""
    offset: int = 0

    @property
    def size(self) -> int:
        return len(self.bounds)

    @property
    def slice(self) -> slice:
        return slice(self.offset, self.offset + self.size)

    def indices(self) -> str:
        """Its indices as the docs write them: "4", "0, 1", "5-11"."""
        first, last = self.offset, self.offset + self.size - 1
        if first == last:
            return str(first)
        return f"{first}, {last}" if last == first + 1 else f"{first}-{last}"


@dataclass(frozen=True)
class ObservationLayout:
    """The fields of an observation, in order, without gaps."""

    fields: tuple[ObservationField, ...]

    @property
    def size(self) -> int:
        return sum(f.size for f in self.fields)

    def __contains__(self, name: object) -> bool:
        return any(f.name == name for f in self.fields)

    def __getitem__(self, name: str) -> ObservationField:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"the observation has no field {name!r}; it has "
                       f"{[f.name for f in self.fields]}")

    @property
    def own_size(self) -> int:
        """The values before the team block: what a single-UAV policy observes."""
        return self["teammates"].offset if "teammates" in self else self.size

    def high(self) -> np.ndarray:
        """(size,) float32: the bound of every value, the observation space's high."""
        import numpy as np

        return np.array([b for f in self.fields for b in f.bounds], dtype=np.float32)

    def scaling_fields(self, names: tuple[str, ...] = CORE_FIELDS) -> tuple[str, ...]:
        """The WorldConfig fields the scaling of fields ``names`` reads, in order, once each."""
        return tuple(dict.fromkeys(r for name in names for r in self[name].reads))

    def extended(self, *fields: ObservationField) -> ObservationLayout:
        """This layout with ``fields`` appended (their offsets set)."""
        return _laid_out([*self.fields, *fields])


def observation_layout(cfg: WorldConfig) -> ObservationLayout:
    """The layout of ``cfg``'s observation: the core values, those of its mode, the last
    commands, then the team block."""
    fields = [*_core_fields(cfg), *_mode_fields(cfg)]
    k = cfg.observed_commands
    if k:
        fields.append(ObservationField(
            "commands", f"the last {k} actions sent, newest first", "as sent, in [-1, 1]",
            (1.0,) * (2 * k)))
    if cfg.neighbours:
        fields.append(ObservationField(
            "teammates", f"the {cfg.neighbours} nearest teammates: "
            f"{', '.join(TEAMMATE_VALUES)} in the body frame",
            "presence 0/1; positions / L_s (sensor_range), velocities / v_max (v_max)",
            _TEAMMATE_BOUNDS * cfg.neighbours, ("sensor_range", "v_max")))
    return _laid_out(fields)


def _laid_out(fields: list[ObservationField]) -> ObservationLayout:
    offset, placed = 0, []
    for f in fields:
        placed.append(dataclasses.replace(f, offset=offset))
        offset += f.size
    return ObservationLayout(tuple(placed))


def _core_fields(cfg: WorldConfig) -> list[ObservationField]:
    """Own position, speed, bearing and distance to the target, range readings."""
    beams = cfg.sensor_angles_deg
    reach, max_d = _reach_bounds(cfg)
    return [
        ObservationField("position", "UAV x, y",
                         "/ {c.position_scale:g} m (position_scale)", (reach, reach),
                         ("position_scale",)),
        ObservationField("speed", "UAV speed v", "(v - {c.v_mid:g}) / {c.v_half:g} (v_min, v_max)",
                         (1.0,), ("v_min", "v_max")),
        ObservationField("bearing", "phi_rel: bearing to target minus heading", "/ pi", (1.0,)),
        ObservationField("distance", "D: distance to the target",
                         "/ L_T = {c.detection_range:g} m (detection_range)", (max_d,),
                         ("detection_range",)),
        ObservationField("ranges", f"range readings ({beams[0]:g}..{beams[-1]:g} deg)",
                         "/ L_s = {c.sensor_range:g} m (sensor_range)", (1.0,) * len(beams),
                         ("sensor_range", "sensor_angles_deg")),
    ]


def _mode_fields(cfg: WorldConfig) -> list[ObservationField]:
    """What the observation mode adds to the core values."""
    if cfg.observation == "relative":
        target_speed = _target_speed_bound(cfg)
        return [ObservationField(
            "relative_velocity", "target velocity minus UAV velocity, body frame (forward, left)",
            "/ v_max (v_max)", ((cfg.v_max + target_speed) / cfg.v_max,) * 2, ("v_max",))]
    if not cfg.estimated_observation:
        return []
    fields = [
        ObservationField("relative_velocity", "estimated target velocity minus UAV velocity, "
                         "body frame (forward, left)", "/ v_max (v_max)", (2.0, 2.0), ("v_max",)),
        ObservationField("uncertainty", "sigma: the estimate's position std",
                         "sigma / (sigma + D_e) (eligible_distance)", (1.0,),
                         ("eligible_distance",)),
    ]
    if cfg.observation == "estimated-imu":
        fields.append(ObservationField(
            "response", "acceleration and yaw rate the airframe responds with (IMU)",
            "/ a_max, / omega_max (a_max, omega_max)", (1.0, 1.0), ("a_max", "omega_max")))
    return fields


def _target_speed_bound(cfg: WorldConfig) -> float:
    return cfg.target_speed_max if cfg.upper("target_accel_max") > 0 else cfg.target_speed


def _reach_bounds(cfg: WorldConfig) -> tuple[float, float]:
    """The bounds of the observed position (x / position_scale: as far as the UAV flies in an
    episode, wind and GNSS error included) and of D / L_T (one step past L_T, noise included)."""
    wind = cfg.upper("wind_speed") + 4 * cfg.upper("gust_intensity")
    reach = (cfg.v_max + wind) * cfg.dt * cfg.max_steps / cfg.position_scale
    reach += 6 * (cfg.upper("gnss_noise") + cfg.upper("gnss_bias")) / cfg.position_scale
    step_d = (cfg.v_max + _target_speed_bound(cfg) + wind) * cfg.dt
    max_d = (cfg.detection_range + step_d) / cfg.detection_range
    if cfg.upper("distance_noise") > 0:
        max_d += 6 * cfg.upper("distance_noise") / cfg.detection_range
    if cfg.estimated_observation:
        max_d = max(max_d, 2.0)  # an estimate coasting through misses may stray further
    return reach, max_d
