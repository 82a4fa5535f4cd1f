"""A safety filter between any policy and the airframe: a backup-maneuver shield on the beams.

The UAV cannot stop (at least ``v_min``, yaw rate at most ``omega_max``), so slowing down is not
a safe state. The filter keeps the command a policy proposes whenever, after it, a *backup
maneuver* (brake and turn at the full rate, left or right, for ``horizon`` seconds) still stays
clear of every obstacle the beams have seen; otherwise it sends the command nearest to the
proposal, on the straight line from it to a backup, that keeps one backup clear; with none, the
backup that meets the fewest seen obstacle points. This is the discrete form of a backup control
barrier function (Gurriet et al. 2020; Chen et al. 2021, "backup CBF" for systems that cannot
stop) and of a shield (Alshiekh et al. 2018): docs/model.md §10 gives the model and its numbers.

What the filter knows is what the onboard computer has: the observation vector (own speed,
the beam ranges) and the commands it sent itself. It keeps, per world, the obstacle points of
the last ``memory`` steps in a frame of its own dead reckoning (speed observed, heading from
the yaw rate its commands produce through the airframe model), never the world's state.

Each seen return at range d on beam angle b is taken as the near edge of a disc of radius
``assumed_radius`` whose centre lies on the beam, d + assumed_radius away; a backup is unsafe
when it passes within ``assumed_radius + margin`` of such a centre. The backup paths are
computed once, when the filter is built, as a table of the cells they sweep (per speed and
yaw-rate state, in the body frame); a step is a handful of array lookups, batched over worlds.

NumPy only (no torch, no training code): the onboard runtime (:mod:`uavtrack.onboard`) uses it
as it is, with the parameters an exported card carries (:meth:`SafetyFilter.to_card`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, NoReturn

import numpy as np

from uavtrack.errors import ConfigError

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

__all__ = ["CARD_FORMAT", "Airframe", "SafetyConfig", "SafetyFilter", "backup_table",
           "safety_config"]

CARD_FORMAT = "uavtrack-safety-filter"
WIND_STEPS = 10
"""Steps over which the ground velocity is measured for the wind estimate (1 s)."""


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
        for name in ("margin", "drift", "wind_window", "actuator_lag", "actuator_delay",
                     "brake_max", "range_tolerance", "max_speed"):
            value = getattr(self, name)
            if value is not None and value < 0:
                _bad(name, value, "must be >= 0")
        for name, low, high in (("assumed_radius", 1e-3, 1000.0), ("horizon", 1e-3, 60.0),
                                ("resolution", 0.05, 10.0), ("margin", 0.0, 1000.0),
                                ("drift", 0.0, 100.0)):
            if not low <= getattr(self, name) <= high:
                _bad(name, getattr(self, name), f"must lie in [{low:g}, {high:g}]")
        for name, low, high in (("memory", 1, 1000), ("blends", 1, 100)):
            value = getattr(self, name)
            if not isinstance(value, int) or not low <= value <= high:
                _bad(name, value, f"must be an integer in [{low}, {high}]")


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
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where} must be a table, got {table!r}")
    known = {f.name for f in dataclasses.fields(SafetyConfig)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known: {sorted(known)}")
    try:
        return SafetyConfig(**table)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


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
                   obs_dim=cfg.obs_dim, position_scale=cfg.position_scale)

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


class SafetyFilter:
    """``filter(obs, action) -> action``: the command to send instead of the proposed one.

    ``obs`` (N, obs_dim) and ``action`` (N, 2) for N worlds (or one world: (obs_dim,), (2,));
    the filter keeps per-world state between calls (remembered beam returns, its commands still
    on their way, its dead reckoning), so call :meth:`reset` for the worlds whose episode starts
    (a new filter, or a new batch size, starts every world fresh). After each call,
    :attr:`active` (N,) says where it changed the command and :attr:`change` (N,) by how much
    (Euclidean norm of the difference, in action units).
    """

    def __init__(self, airframe: Airframe, config: SafetyConfig | None = None) -> None:
        self.airframe = airframe
        self.config = config or SafetyConfig()
        a, c = airframe, self.config
        self.angles = np.deg2rad(np.asarray(a.sensor_angles_deg, dtype=np.float64))
        self._build_table()
        # Candidates after the proposal: steps from it toward each backup.
        self._lams = np.arange(1, c.blends + 1) / c.blends
        self.n = 0
        self.active = np.zeros(0, dtype=bool)
        self.change = np.zeros(0)

    @classmethod
    def for_world(cls, cfg: WorldConfig, config: SafetyConfig | None = None) -> SafetyFilter:
        """A filter for the worlds of ``cfg`` (its airframe and its observation layout)."""
        return cls(Airframe.of_world(cfg, config), config)

    def to_card(self) -> dict[str, Any]:
        """The filter as JSON values (an exported actor card's ``safety`` entry)."""
        return {"format": CARD_FORMAT, "airframe": dataclasses.asdict(self.airframe),
                "config": dataclasses.asdict(self.config)}

    @classmethod
    def from_card(cls, card: Mapping[str, Any]) -> SafetyFilter:
        """The filter :meth:`to_card` wrote; a damaged entry is a one-line ConfigError."""
        if not isinstance(card, Mapping) or card.get("format") != CARD_FORMAT:
            raise ConfigError(f"not a uavtrack safety filter entry: {card!r:.80}")
        try:
            fields = {f.name for f in dataclasses.fields(Airframe)}
            raw = dict(card["airframe"])
            unknown = sorted(set(raw) - fields)
            if unknown:
                raise ConfigError(f"safety filter entry: unknown airframe key {unknown[0]!r}")
            raw["sensor_angles_deg"] = tuple(float(x) for x in raw["sensor_angles_deg"])
            airframe = Airframe(**raw)
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, ConfigError):
                raise
            raise ConfigError(f"safety filter entry: bad airframe: {e}") from None
        return cls(airframe, safety_config(card.get("config", {}), "safety filter entry"))

    # ------------------------------------------------------------------ the table
    def _build_table(self) -> None:
        c = self.config
        tables = backup_table(self.airframe, c)
        self.table, self.when, self.low, self.shape, self.speeds, self.rates, self.cap = tables
        # The backups as (table, sign of the turn): left first, then right; straight once.
        self.backups = [(i, sign) for i, turn in enumerate(c.backup_turns)
                        for sign in ((1.0, -1.0) if turn > 0 else (1.0,))]
        self.backup_commands = np.array([[-1.0, sign * c.backup_turns[i]]
                                         for i, sign in self.backups])

    # ------------------------------------------------------------------ state
    def reset(self, worlds: np.ndarray | slice | None = None, n: int | None = None) -> None:
        """New episodes in ``worlds`` (all when None); ``n`` sets the number of worlds."""
        a, c = self.airframe, self.config
        if n is not None and n != self.n or not hasattr(self, "memory"):
            self.n = n if n is not None else max(self.n, 1)
            b = len(self.angles)
            self.memory = np.zeros((self.n, c.memory, b, 2))  # obstacle centres, odometry frame
            self.seen = np.zeros((self.n, c.memory, b), dtype=bool)
            self.pose = np.zeros((self.n, 3))  # x, y, heading of the dead reckoning
            self.actuator = np.zeros((self.n, 2))  # acceleration, yaw rate the airframe flies
            self.queue = np.zeros((self.n, a.delay_steps, 2))  # sent, not yet flown; oldest 1st
            self.steps = np.zeros(self.n, dtype=np.int64)
            self.air = np.zeros((self.n, 2))  # dead reckoning without the wind
            self.normal = np.zeros((self.n, 4, 4))  # the wind fit's normal equations
            self.rhs = np.zeros((self.n, 4))
            self.past_position = np.zeros((self.n, WIND_STEPS, 2))  # observed, world frame
            self.past_air = np.zeros((self.n, WIND_STEPS, 2))
            self.wind = np.zeros((self.n, 2))  # estimated, in the dead-reckoning frame
            self.side = np.ones(self.n)  # the side of the last fallback backup: +1 left
            self.active = np.zeros(self.n, dtype=bool)
            self.change = np.zeros(self.n)
            self.clearance = np.zeros(self.n)
            return
        rows = slice(None) if worlds is None else worlds
        for arr in (self.memory, self.seen, self.pose, self.actuator, self.queue, self.steps,
                    self.air, self.normal, self.rhs, self.wind, self.past_position,
                    self.past_air):
            arr[rows] = 0
        self.side[rows] = 1.0

    STATE = ("memory", "seen", "pose", "actuator", "queue", "steps", "air", "normal", "rhs",
             "past_position", "past_air", "wind", "side")
    """The arrays that hold the filter's per-world state (a training checkpoint saves them)."""

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Copies of the per-world state (:attr:`STATE`)."""
        if not hasattr(self, "memory"):
            self.reset()
        return {name: np.array(getattr(self, name)) for name in self.STATE}

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`state_arrays` (the number of worlds comes with them)."""
        self.reset(n=len(arrays["steps"]))
        for name in self.STATE:
            getattr(self, name)[...] = arrays[name]

    # ------------------------------------------------------------------ a step
    def __call__(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        single = obs.ndim == 1
        obs2, u = obs.reshape(-1, obs.shape[-1]), action.reshape(-1, 2)
        if obs2.shape[1] != self.airframe.obs_dim or u.shape[0] != obs2.shape[0]:
            raise ValueError(f"SafetyFilter: obs {obs.shape} and action {action.shape} must be "
                             f"(N, {self.airframe.obs_dim}) and (N, 2)")
        if obs2.shape[0] != self.n:
            self.reset(n=obs2.shape[0])
        out = self._step(obs2, np.clip(u, -1.0, 1.0))
        return out[0] if single else out.reshape(action.shape)

    def _step(self, obs: np.ndarray, asked: np.ndarray) -> np.ndarray:
        a, c = self.airframe, self.config
        n, b = obs.shape[0], len(self.angles)
        speed = obs[:, 2] * 0.5 * (a.v_max - a.v_min) + 0.5 * (a.v_max + a.v_min)
        proposal = asked
        if c.max_speed is not None:  # the governor first: the backups check what is left
            proposal = asked.copy()
            fast = speed >= c.max_speed
            proposal[fast, 0] = np.minimum(proposal[fast, 0], 0.0)
        # Dead reckoning: the position moves with the speed after the step (as the world).
        started = (self.steps > 0)[:, None]
        heading = self.pose[:, 2]
        flown = np.stack([speed * np.cos(heading), speed * np.sin(heading)], 1) * a.dt
        self.air += np.where(started, flown, 0.0)
        self.pose[:, :2] += np.where(started, flown + self.wind * a.dt, 0.0)
        if c.wind_window > 0:
            self._estimate_wind(obs[:, :2] * a.position_scale)
        # Remember this step's returns as disc centres behind the hit points.
        ranges = obs[:, a.beams_at:a.beams_at + b] * a.sensor_range
        slot = self.steps % c.memory
        hit = ranges < a.sensor_range * (1.0 - 1e-6) - a.range_tolerance
        bearing = heading[:, None] + self.angles
        centre = ranges + c.assumed_radius
        rows = np.arange(n)
        self.memory[rows, slot] = self.pose[:, None, :2] + np.stack(
            [centre * np.cos(bearing), centre * np.sin(bearing)], -1)
        self.seen[rows, slot] = hit
        # The remembered centres in the body frame (N, P, 2), P = memory * beams.
        rel = self.memory.reshape(n, -1, 2) - self.pose[:, None, :2]
        cos_h, sin_h = np.cos(heading)[:, None], np.sin(heading)[:, None]
        points = np.stack([cos_h * rel[..., 0] + sin_h * rel[..., 1],
                           -sin_h * rel[..., 0] + cos_h * rel[..., 1]], -1)
        seen = self.seen.reshape(n, -1)

        chosen = proposal.copy()
        # Only worlds that remember some return need a look (most steps, most worlds: none).
        self.clearance = np.full(n, self.cap - c.assumed_radius)
        look = np.flatnonzero(seen.any(1))
        if look.size:
            self.clearance[look] = self._clearance(look, points[look], seen[look], speed[look],
                                                   proposal[look, None, :])[:, 0]
        todo = np.flatnonzero(self.clearance < c.margin)
        if todo.size:
            chosen[todo] = self._nearest_clear(todo, points[todo], seen[todo], speed[todo],
                                               proposal[todo])
        diff = chosen - asked
        self.change = np.hypot(diff[:, 0], diff[:, 1])
        self.active = self.change > 0.0
        self._send(chosen)
        return chosen

    def _estimate_wind(self, position: np.ndarray) -> None:
        """The wind from the observed (GNSS) positions against the dead reckoning.

        Over each window of ``WIND_STEPS`` steps the ground velocity g (from the observed
        positions, world frame) is R(psi0) va + w, va the dead-reckoned air velocity and psi0
        the turn from the dead-reckoning frame into the world's: least squares with
        forgetting (``wind_window``) fits psi0 and the mean wind, and the wind kept is that of
        the last window, g - R(psi0) va (gusts included), in the dead-reckoning frame."""
        a, c = self.airframe, self.config
        m = WIND_STEPS
        slot = self.steps % m
        rows = np.arange(self.n)
        old_p, old_a = self.past_position[rows, slot], self.past_air[rows, slot]
        self.past_position[rows, slot], self.past_air[rows, slot] = position, self.air
        ready = self.steps >= m
        if not ready.any():
            return
        g = (position - old_p) / (m * a.dt)
        va = (self.air - old_a) / (m * a.dt)
        one, zero = np.ones(self.n), np.zeros(self.n)
        rx = np.stack([va[:, 0], -va[:, 1], one, zero], 1)
        ry = np.stack([va[:, 1], va[:, 0], zero, one], 1)
        keep = math.exp(-a.dt / c.wind_window)
        fresh = np.where(ready[:, None, None], rx[:, :, None] * rx[:, None]
                         + ry[:, :, None] * ry[:, None], 0.0)
        self.normal = keep * self.normal + fresh
        self.rhs = keep * self.rhs + np.where(ready[:, None], rx * g[:, :1] + ry * g[:, 1:], 0.0)
        # A weak prior: no wind, and the frames aligned, until the UAV has turned enough.
        prior = np.diag([1.0, 1.0, 1.0, 1.0])
        theta = np.linalg.solve(self.normal + prior, (self.rhs + [1.0, 0.0, 0.0, 0.0])[..., None])
        psi0 = np.arctan2(theta[:, 1, 0], theta[:, 0, 0])
        cos0, sin0 = np.cos(psi0)[:, None], np.sin(psi0)[:, None]
        # g in the dead-reckoning frame, less the air velocity: the wind of the last window.
        g_odo = np.concatenate([cos0 * g[:, :1] + sin0 * g[:, 1:],
                                -sin0 * g[:, :1] + cos0 * g[:, 1:]], 1)
        self.wind = np.where(ready[:, None], g_odo - va, 0.0)

    def _nearest_clear(self, rows: np.ndarray, points: np.ndarray, seen: np.ndarray,
                       speed: np.ndarray, proposal: np.ndarray) -> np.ndarray:
        """The candidate nearest to the proposal whose backup keeps ``margin``; where none
        does, the one that keeps the most clearance."""
        c = self.config
        m = len(rows)
        # (M, L, B, 2) -> (M, L B): each step toward every backup, the side last turned to
        # first, so that a turn does not chatter between the two.
        side = self.side[rows]
        backups = np.broadcast_to(self.backup_commands, (m, *self.backup_commands.shape))
        backups = backups * np.stack([np.ones(m), side], 1)[:, None, :]
        lams = self._lams[None, :, None, None]
        cand = proposal[:, None, None, :] + lams * (backups[:, None] - proposal[:, None, None, :])
        cand = np.concatenate([proposal[:, None, :], cand.reshape(m, -1, 2)], 1)
        clear = self._clearance(rows, points, seen, speed, cand)
        clear[:, 0] = self.clearance[rows]
        best = clear.max(1)
        first = np.argmax(clear >= np.minimum(c.margin, best)[:, None], axis=1)
        pick = cand[np.arange(m), first]
        pushed = np.sign(pick[:, 1] - proposal[:, 1])  # the side the turn was pushed to
        self.side[rows] = np.where(pushed != 0, pushed, side)
        return pick

    def _clearance(self, rows: np.ndarray | slice, points: np.ndarray, seen: np.ndarray,
                   speed: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """(M, C): after candidate ``cand`` (M, C, 2) in the worlds ``rows``, how near the
        better of the two backups comes to the edge of a seen disc (centres ``points``
        (M, P, 2) where ``seen``) [m]; the commands still on their way fly first."""
        a = self.airframe
        m, n_c = cand.shape[:2]
        queue = np.broadcast_to(self.queue[rows][:, None], (m, n_c, *self.queue.shape[1:]))
        flown = np.concatenate([queue, cand[:, :, None, :]], 2)  # (M, C, d + 1, 2)
        act = np.broadcast_to(self.actuator[rows][:, None], (m, n_c, 2)).copy()
        v = np.broadcast_to(speed[:, None], (m, n_c)).copy()
        x, y, psi = np.zeros((m, n_c)), np.zeros((m, n_c)), np.zeros((m, n_c))
        far = np.where(seen, 0.0, np.inf)[:, None]  # (M, 1, P): unseen slots never count
        before = np.full((m, n_c), np.inf)  # nearest approach on the way to the backup
        # The estimated wind in the body frame: it carries the UAV along every path.
        heading = self.pose[rows, 2]
        wind = self.wind[rows]
        wx = (np.cos(heading) * wind[:, 0] + np.sin(heading) * wind[:, 1])[:, None]
        wy = (-np.sin(heading) * wind[:, 0] + np.cos(heading) * wind[:, 1])[:, None]
        for k in range(flown.shape[2]):
            if k:
                d = np.hypot(points[:, None, :, 0] - x[..., None],
                             points[:, None, :, 1] - y[..., None])
                before = np.minimum(before, (d + far).min(-1))
            cmd_a = np.maximum(flown[:, :, k, 0] * a.a_max, -a.brake)
            act[..., 0] += a.alpha * (cmd_a - act[..., 0])
            act[..., 1] += a.alpha * (flown[:, :, k, 1] * a.omega_max - act[..., 1])
            v = np.clip(v + act[..., 0] * a.dt, a.v_min, a.v_max)
            psi = psi + act[..., 1] * a.dt
            x = x + (v * np.cos(psi) + wx) * a.dt
            y = y + (v * np.sin(psi) + wy) * a.dt
        # The seen points in each candidate's frame at the start of its backup, and the wind.
        cx, cy = np.cos(psi)[..., None], np.sin(psi)[..., None]
        dx, dy = points[:, None, :, 0] - x[..., None], points[:, None, :, 1] - y[..., None]
        px, py = cx * dx + cy * dy, -cy * dx + cx * dy  # (M, C, P)
        cwx, cwy = cx * wx[..., None] + cy * wy[..., None], -cy * wx[..., None] + cx * wy[..., None]
        vi = np.clip(np.rint(v - a.v_min), 0, len(self.speeds) - 1).astype(np.int64)
        best = np.full((m, n_c), -np.inf)
        for table, sign in self.backups:  # a right turn: the left table, mirrored
            w = sign * act[..., 1]
            if len(self.rates) > 1:
                step = self.rates[1] - self.rates[0]
                wi = np.clip(np.rint((w - self.rates[0]) / step), 0, len(self.rates) - 1)
            else:
                wi = np.zeros_like(w)
            wi = wi.astype(np.int64)
            # The wind carries the UAV toward a point by wind x (time of the nearest approach):
            # seen from the path, the point comes that much nearer against the wind.
            t = self._lookup(self.when, table, vi, wi, px, sign * py, 0.0)
            gap = self._lookup(self.table, table, vi, wi, px - cwx * t, sign * (py - cwy * t),
                               self.cap)
            best = np.maximum(best, (gap + far).min(-1))
        best = np.minimum(best, before)
        return np.minimum(best, self.cap) - self.config.assumed_radius

    def _lookup(self, values: np.ndarray, table: int, vi: np.ndarray, wi: np.ndarray,
                px: np.ndarray, py: np.ndarray, outside: float) -> np.ndarray:
        """(M, C, P): ``values`` (the distances or the times) of backup ``table`` at the
        points (px, py) for speeds and rates (vi, wi) (M, C); ``outside`` off the table."""
        res = self.config.resolution
        ix = np.floor((px - self.low[0]) / res).astype(np.int64)
        iy = np.floor((py - self.low[1]) / res).astype(np.int64)
        inside = (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        ix, iy = np.where(inside, ix, 0), np.where(inside, iy, 0)
        return np.where(inside, values[table, vi[..., None], wi[..., None], ix, iy], outside)

    def _send(self, chosen: np.ndarray) -> None:
        """Advance the airframe model with the command sent now: the one flown this step is
        the oldest on its way (or this one, without dead time)."""
        a = self.airframe
        if self.queue.shape[1]:
            flown = self.queue[:, 0].copy()
            self.queue = np.concatenate([self.queue[:, 1:], chosen[:, None]], 1)
        else:
            flown = chosen
        cmd_a = np.maximum(flown[:, 0] * a.a_max, -a.brake)
        self.actuator[:, 0] += a.alpha * (cmd_a - self.actuator[:, 0])
        self.actuator[:, 1] += a.alpha * (flown[:, 1] * a.omega_max - self.actuator[:, 1])
        self.pose[:, 2] += self.actuator[:, 1] * a.dt
        self.steps += 1
