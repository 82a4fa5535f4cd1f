"""The filter's model of the airframe and of its backup maneuvers: :class:`Airframe`, the table
of the cells each backup sweeps (:func:`backup_table`), built once per airframe and
configuration, and the constants of the wind estimate."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from uavtrack.safety.config import SafetyConfig

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

__all__ = ["WIND_PRIOR", "WIND_STEPS", "Airframe", "BackupTable", "backup_table", "radius_of",
           "relevant_boxes"]

WIND_STEPS = 10
"""Steps over which the ground velocity is measured for the wind estimate (1 s)."""
WIND_PRIOR = np.diag([1.0, 1.0, 1.0, 1.0])
"""The wind fit's weak prior: no wind, the frames aligned (:meth:`SafetyFilter._estimate_wind`)."""


@dataclass(frozen=True)
class Airframe:
    """What the filter knows of the airframe and of the observation layout."""

    dt: float
    v_min: float
    v_max: float
    a_max: float
    omega_max: float
    brake: float
    """Largest deceleration [m/s^2]."""
    lag: float
    """First-order lag of acceleration and yaw rate [s]."""
    delay_steps: int
    sensor_angles_deg: tuple[float, ...]
    sensor_range: float
    range_tolerance: float
    """Readings above sensor_range - this count as no return [m]."""
    obs_dim: int
    position_scale: float = 1000.0
    """The observed position (indices 0, 1) is metres divided by this."""
    beams_at: int = 5
    """Index of the first beam reading in the observation (speed is at index 2)."""

    @classmethod
    def of_world(cls, cfg: WorldConfig, safety: SafetyConfig | None = None) -> Airframe:
        """The airframe of ``cfg``, with the lag, dead time and brake ``safety`` overrides."""
        safety = safety or SafetyConfig()
        lag = cfg.actuator_lag if safety.actuator_lag is None else safety.actuator_lag
        delay = cfg.actuator_delay if safety.actuator_delay is None else safety.actuator_delay
        brake = cfg.brake_max if safety.brake_max is None else safety.brake_max
        tolerance = (3.0 * cfg.upper("beam_noise") if safety.range_tolerance is None
                     else safety.range_tolerance)
        return cls(dt=cfg.dt, v_min=cfg.v_min, v_max=cfg.v_max, a_max=cfg.a_max,
                   omega_max=cfg.omega_max, brake=min(brake, cfg.a_max) if brake > 0
                   else cfg.a_max, lag=float(lag), delay_steps=round(delay / cfg.dt),
                   sensor_angles_deg=tuple(cfg.sensor_angles_deg),
                   sensor_range=cfg.sensor_range, range_tolerance=float(tolerance),
                   obs_dim=cfg.obs_dim, position_scale=cfg.position_scale,
                   beams_at=cfg.observation_layout["ranges"].offset)

    @property
    def alpha(self) -> float:
        """The lag's step factor, 1 without lag (as the world's ``lag_alpha``)."""
        return 1.0 if self.lag <= 0 else 1.0 - math.exp(-self.dt / self.lag)


class BackupTable(NamedTuple):
    """The cells each backup sweeps: see :func:`backup_table`."""

    table: np.ndarray
    """(backups, speeds, rates, nx, ny) float32 [m]."""
    when: np.ndarray
    """The same shape: when the backup comes nearest to the cell [s]."""
    low: np.ndarray
    """The corner of cell (0, 0) in the body frame [m]."""
    shape: np.ndarray
    speeds: np.ndarray
    rates: np.ndarray
    cap: float
    """Distances are at most this."""


def radius_of(c: SafetyConfig) -> float:
    """How near a backup may come to a seen disc centre: its radius plus the margin [m]."""
    return c.assumed_radius + c.margin


@functools.lru_cache(maxsize=8)
def backup_table(a: Airframe, c: SafetyConfig) -> BackupTable:
    """``table[b, v, w, ix, iy]``: how near backup ``b`` (turning left at
    ``backup_turns[b]`` omega_max), started at speed ``speeds[v]`` and yaw-rate state
    ``rates[w]`` from the origin heading +x, comes to cell (ix, iy) [m], less ``drift``
    times the time it gets there, at most ``cap``; a right turn is the mirror image."""
    speeds = np.arange(a.v_min, a.v_max + 0.5, 1.0)
    lagged = a.alpha < 1.0
    rates = np.linspace(-a.omega_max, a.omega_max, 9) if lagged else np.zeros(1)
    turns = np.asarray(c.backup_turns)
    b, v, w = np.meshgrid(turns, speeds, rates, indexing="ij")
    b, v, w = b.ravel() * a.omega_max, v.ravel(), w.ravel()
    acc = np.zeros_like(v)
    x, y, psi = np.zeros_like(v), np.zeros_like(v), np.zeros_like(v)
    steps = max(1, round(c.horizon / a.dt))
    path = [np.stack([x, y], -1)]
    for _ in range(steps):
        acc = acc + a.alpha * (-a.brake - acc)
        w = w + a.alpha * (b - w)
        v = np.clip(v + acc * a.dt, a.v_min, a.v_max)
        psi = psi + w * a.dt
        x = x + v * np.cos(psi) * a.dt
        y = y + v * np.sin(psi) * a.dt
        path.append(np.stack([x, y], -1))
    pts = np.stack(path, 1)  # (tables, steps + 1, 2)
    cap = radius_of(c) + 2.0 * c.resolution
    low = np.floor((pts.reshape(-1, 2).min(0) - cap) / c.resolution) * c.resolution
    high = pts.reshape(-1, 2).max(0) + cap
    high[1] = max(high[1], -low[1])  # symmetric in y: the mirror images fit too
    low[1] = -high[1]
    shape = np.ceil((high - low) / c.resolution).astype(np.int64)
    start, seg = pts[:, :-1], pts[:, 1:] - pts[:, :-1]
    seg2 = np.maximum((seg**2).sum(-1), 1e-12)
    # Each segment changes only the cells within cap of it: a square stencil around its
    # start, one segment of every table at a time (no cell twice in one assignment).
    r = math.ceil((cap + a.v_max * a.dt) / c.resolution) + 1
    off = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij"),
                   -1).reshape(-1, 2)
    table = np.full((len(v), *shape), cap, dtype=np.float32)
    when = np.zeros((len(v), *shape), dtype=np.float32)  # time of the nearest approach [s]
    rows = np.arange(len(v))[:, None]
    for k in range(steps):
        cell = np.floor((start[:, k] - low) / c.resolution).astype(np.int64)
        idx = cell[:, None, :] + off  # (tables, stencil, 2)
        inside = ((idx >= 0) & (idx < shape)).all(-1)
        idx = np.where(inside[..., None], idx, 0)
        centre = low + (idx + 0.5) * c.resolution
        f = centre - start[:, k, None]
        along = np.clip((f * seg[:, k, None]).sum(-1) / seg2[:, k, None], 0.0, 1.0)
        gap = np.hypot(*(f - along[..., None] * seg[:, k, None]).transpose(2, 0, 1))
        gap = np.where(inside, gap - c.drift * a.dt * (k + along), cap)
        ix, iy = idx[..., 0], idx[..., 1]
        nearer = gap < table[rows, ix, iy]
        table[rows, ix, iy] = np.where(nearer, gap, table[rows, ix, iy])
        when[rows, ix, iy] = np.where(nearer, (k + along) * a.dt, when[rows, ix, iy])
    table = table.reshape(len(turns), len(speeds), len(rates), *shape)
    when = when.reshape(table.shape)
    table.flags.writeable = when.flags.writeable = False
    return BackupTable(table, when, low, shape, speeds, rates, cap)


@functools.lru_cache(maxsize=8)
def relevant_boxes(a: Airframe, c: SafetyConfig) -> np.ndarray:
    """(backups, speeds, rates, 4): for each slice of :func:`backup_table`, the box (x low,
    x high, y low, y high [m], a cell wider on every side) of its cells that matter, where
    the distance is under the cap or the time is not 0. At a point off it, both lookups of
    :meth:`SafetyFilter._clearance` give what they give off the table: the time 0, so the
    distance is read at the same point, the cap."""
    tables = backup_table(a, c)
    matter = (tables.table < np.float32(tables.cap)) | (tables.when != 0)
    box = []
    # (backups, speeds, rates, nx): a column of cells with one that matters; then the rows
    for hit, low in ((matter.any(axis=-1), tables.low[0]), (matter.any(axis=-2), tables.low[1])):
        first = hit.argmax(-1)
        last = hit.shape[-1] - 1 - hit[..., ::-1].argmax(-1)  # none: the whole table
        box += [low + (first - 1) * c.resolution, low + (last + 2) * c.resolution]
    return np.stack(box, -1)
