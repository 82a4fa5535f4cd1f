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
One world (the onboard computer's case) takes a fast path with the same results bit for bit:
Python floats for its scalars and for the check of the proposed command, the remembered points
only where the beams saw something, NumPy for the search among the other candidate commands
(:meth:`SafetyFilter._step_one`).

NumPy only (no torch, no training code): the onboard runtime (:mod:`uavtrack.onboard`) uses it
as it is, with the parameters an exported card carries (:meth:`SafetyFilter.to_card`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, NoReturn, overload

import numpy as np

from uavtrack.errors import ConfigError
from uavtrack.limits import SAFETY, check_ranges
from uavtrack.tables import from_table

try:  # np.linalg.solve's own gufunc (LAPACK gesv), without its ~3 us of argument checks
    from numpy.linalg import _umath_linalg

    _solve: Callable[[np.ndarray, np.ndarray], np.ndarray] = _umath_linalg.solve
except (ImportError, AttributeError):  # a NumPy that moved it: the public function
    _solve = np.linalg.solve

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

__all__ = ["CARD_FORMAT", "Airframe", "SafetyConfig", "SafetyFilter", "backup_table",
           "safety_config"]

CARD_FORMAT = "uavtrack-safety-filter"
WIND_STEPS = 10
"""Steps over which the ground velocity is measured for the wind estimate (1 s)."""
_PRIOR = np.diag([1.0, 1.0, 1.0, 1.0])
"""The wind fit's weak prior: no wind, the frames aligned (:meth:`SafetyFilter._estimate_wind`)."""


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


@functools.lru_cache(maxsize=8)
def _relevant_boxes(a: Airframe, c: SafetyConfig) -> np.ndarray:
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


def _math_trig_is_numpy() -> bool:
    """Whether ``math.cos``/``math.sin`` return what ``np.cos``/``np.sin`` do (on a sample
    of angles): the one-world fast path needs the batched path's bits, so this is checked
    where it runs, not assumed (a SIMD variant in NumPy may round differently)."""
    x = np.concatenate([np.linspace(-40.0, 40.0, 1601), np.linspace(-1e-3, 1e-3, 101),
                        np.arange(-64, 65) * (math.pi / 8)])
    listed = x.tolist()
    return (np.cos(x).tolist() == [math.cos(v) for v in listed]
            and np.sin(x).tolist() == [math.sin(v) for v in listed])


# The fast path's scalar trigonometry: the C library's through math (no array made), or
# NumPy's on a scalar where the two differ.
_cos: Callable[[float], float]
_sin: Callable[[float], float]
_cos, _sin = (math.cos, math.sin) if _math_trig_is_numpy() else (np.cos, np.sin)


class _Synced:
    """An attribute of :class:`SafetyFilter` the one-world fast path may hold as Python values
    (:class:`_One`) instead: reading or setting it writes those back first. A per-world state
    array (``state=True``) also drops them (the caller may change the array in place: the
    next fast step reads the arrays again); an output (``active``, ``change``,
    ``clearance``) is made an array once per step, when read."""

    def __init__(self, state: bool = True) -> None:
        self.state = state
        self.slot = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = "_arr_" + name  # not "_" + name: _clearance is a method

    @overload
    def __get__(self, obj: None, objtype: type | None = None) -> _Synced: ...
    @overload
    def __get__(self, obj: SafetyFilter, objtype: type | None = None) -> np.ndarray: ...

    def __get__(self, obj: SafetyFilter | None, objtype: type | None = None
                ) -> np.ndarray | _Synced:
        if obj is None:
            return self
        one = obj.__dict__.get("_one")
        if one is not None:
            obj._write_back(one, self.state)
            if self.state:
                obj.__dict__["_one"] = None
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(self.slot[1:]) from None

    def __set__(self, obj: SafetyFilter, value: np.ndarray) -> None:
        one = obj.__dict__.get("_one")
        if one is not None:
            obj._write_back(one, self.state)
            if self.state:
                obj.__dict__["_one"] = None
        obj.__dict__[self.slot] = value


class _One:
    """The state of a filter's single world as Python values (the fast path's own copy):
    the arrays' values, with each memory slot either its centres (B, 2) or, where the beams
    saw nothing, what makes them (x, y, heading, beam readings), computed only when the
    arrays are written back (no step reads them)."""

    __slots__ = ("x", "y", "h", "acc", "rate", "queue", "steps", "air_x", "air_y", "normal",
                 "rhs", "past_position", "past_air", "wind_x", "wind_y", "side", "rows",
                 "raw", "seen", "hits", "points", "lead", "active", "change", "clearance",
                 "written")

    def __init__(self) -> None:
        self.x = self.y = self.h = self.acc = self.rate = 0.0
        self.air_x = self.air_y = self.wind_x = self.wind_y = 0.0
        self.side = 1.0
        self.steps = 0
        self.queue: list[tuple[float, float]] = []
        self.normal: list[float] = []  # 16, row-major
        self.rhs: list[float] = []
        self.past_position: list[tuple[float, float]] = []
        self.past_air: list[tuple[float, float]] = []
        self.rows: list[np.ndarray | None] = []  # per slot: its centres, or None: see raw
        self.raw: list[tuple[float, float, float, list[float]] | None] = []
        self.seen: list[np.ndarray | None] = []  # per slot: the hit mask (B,), None: none
        self.hits: list[np.ndarray | None] = []  # per slot: the centres of its hits (h, 2)
        self.points: list[list[float]] | None = None  # every slot's hits in slot order
        self.lead = 0  # the backup that kept the most clearance last (tried first)
        self.active = False
        self.change = self.clearance = 0.0
        self.written = True  # the outputs are in the arrays already


class SafetyFilter:
    """``filter(obs, action) -> action``: the command to send instead of the proposed one.

    ``obs`` (N, obs_dim) and ``action`` (N, 2) for N worlds (or one world: (obs_dim,), (2,));
    the filter keeps per-world state between calls (remembered beam returns, its commands still
    on their way, its dead reckoning), so call :meth:`reset` for the worlds whose episode starts
    (a new filter, or a new batch size, starts every world fresh). After each call,
    :attr:`active` (N,) says where it changed the command and :attr:`change` (N,) by how much
    (Euclidean norm of the difference, in action units).

    One world (N == 1) takes a fast path, :meth:`_step_one`, with the same outputs and the
    same state bit for bit; :meth:`_step` is the reference it must match.
    """

    # The per-world state (STATE) and the outputs: plain arrays, except that the fast path
    # may hold them as Python values between its steps (written back when read: _Synced).
    memory, seen, pose, actuator, queue = _Synced(), _Synced(), _Synced(), _Synced(), _Synced()
    steps, air, normal, rhs, wind, side = (_Synced(), _Synced(), _Synced(), _Synced(),
                                           _Synced(), _Synced())
    past_position, past_air = _Synced(), _Synced()
    active, change, clearance = _Synced(state=False), _Synced(state=False), _Synced(state=False)

    def __init__(self, airframe: Airframe, config: SafetyConfig | None = None) -> None:
        self._one: _One | None = None  # the fast path's copy of the state (before any array)
        self.airframe = airframe
        self.config = config or SafetyConfig()
        a, c = airframe, self.config
        self.angles = np.deg2rad(np.asarray(a.sensor_angles_deg, dtype=np.float64))
        self._build_table()
        # Candidates after the proposal: steps from it toward each backup.
        self._lams = np.arange(1, c.blends + 1) / c.blends
        # The fast path's constants, computed as _step computes them.
        self._alpha = a.alpha
        self._keep = math.exp(-a.dt / c.wind_window) if c.wind_window > 0 else 0.0
        self._hit_below = a.sensor_range * (1.0 - 1e-6) - a.range_tolerance
        self._signs = np.array([sign for _, sign in self.backups])[:, None, None]  # (K, 1, 1)
        # Each backup's first row of the table flattened to (backups speeds rates, cells).
        self._first_row = (np.array([t for t, _ in self.backups], dtype=np.int64)
                           * len(self.speeds))[:, None, None]
        self._cells = int(self.shape[0] * self.shape[1])
        self._low4 = self.low.reshape(2, 1, 1, 1)
        self._shape4 = self.shape.astype(np.uint64).reshape(2, 1, 1, 1)
        self._flat_table, self._flat_when = self.table.reshape(-1), self.when.reshape(-1)
        self._cap32 = float(np.float32(self.cap))  # what np.where(inside, table, cap) gives
        self._low_x, self._low_y = (float(v) for v in self.low)
        self._shape2 = int(self.shape[0]), int(self.shape[1])
        self._rate0 = float(self.rates[0])
        self._rate_step = float(self.rates[1] - self.rates[0]) if len(self.rates) > 1 else 1.0
        self._boxes = _relevant_boxes(a, c).tolist()
        self._one_shape, self._row_shape = (a.obs_dim,), (1, a.obs_dim)
        self._lam_list = self._lams.tolist()
        self._backup_turn_list = self.backup_commands[:, 1].tolist()
        assert (self.backup_commands[:, 0] == -1.0).all()  # _nearest_one relies on it
        self.fast_path = True
        """One world goes through :meth:`_step_one`; False: through :meth:`_step` too (the
        reference, for tests and benchmarks: the same results, slower)."""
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
        if not hasattr(self, "_arr_memory"):
            self.reset()
        if self._one is not None:  # written back, kept: the fast path goes on with its copy
            self._write_back(self._one)
        return {name: np.array(self.__dict__["_arr_" + name]) for name in self.STATE}

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`state_arrays` (the number of worlds comes with them)."""
        self.reset(n=len(arrays["steps"]))
        for name in self.STATE:
            getattr(self, name)[...] = arrays[name]

    # ------------------------------------------------------------------ a step
    def __call__(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        if (self.n == 1 and self.fast_path and type(obs) is np.ndarray
                and type(action) is np.ndarray and obs.dtype.char in "fd"
                and action.dtype.char in "fd"):  # the onboard loop's call, checked in short
            if obs.shape == self._one_shape and action.shape == (2,):
                return self._step_one(obs, action)
            if obs.shape == self._row_shape and action.shape == (1, 2):
                return self._step_one(obs[0], action[0]).reshape(1, 2)
        obs = np.asarray(obs, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        single = obs.ndim == 1
        obs2, u = obs.reshape(-1, obs.shape[-1]), action.reshape(-1, 2)
        if obs2.shape[1] != self.airframe.obs_dim or u.shape[0] != obs2.shape[0]:
            raise ValueError(f"SafetyFilter: obs {obs.shape} and action {action.shape} must be "
                             f"(N, {self.airframe.obs_dim}) and (N, 2)")
        if obs2.shape[0] != self.n:
            self.reset(n=obs2.shape[0])
        if self.n == 1 and self.fast_path:
            one = self._step_one(obs2[0], u[0])
            return one if single else one.reshape(action.shape)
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
        theta = np.linalg.solve(self.normal + _PRIOR, (self.rhs + [1.0, 0.0, 0.0, 0.0])[..., None])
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

    # ------------------------------------------------------------------ one world, fast
    def _step_one(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """:meth:`_step` for a single world (N == 1), bit for bit: the same float operations
        in the same order on the same values, the same outputs and the same state
        (:meth:`state_arrays`). ``obs`` (obs_dim,), ``action`` (2,) unclipped. Python floats
        for the scalars and for the proposal's check (:meth:`_clear_floats`), NumPy for the
        search among the other candidates (:meth:`_nearest_one`). It must stay the twin of
        :meth:`_step`, :meth:`_estimate_wind`, :meth:`_nearest_clear`, :meth:`_clearance` and
        :meth:`_send`: tests/test_safety_fast_path.py flies both side by side and compares
        every step. (``math.cos`` stands for ``np.cos`` only where they agree: ``_cos``.)

        What it leaves out changes no bit of either: the remembered slots the beams saw
        nothing in (the batched path adds inf to their distances), the centres of those
        slots until the arrays are read (:class:`_Synced`), the proposal among the
        candidates (its clearance is known), the rollout of the commands still on their way
        (the same for every candidate: done once), and the lookups whose result cannot
        change the outcome (:meth:`_clear_floats`)."""
        one = self._one
        if one is None:
            one = self._one = self._load_one()
        a, c = self.airframe, self.config
        dt, alpha = a.dt, self._alpha
        o = obs.tolist()
        p0, p1 = action.tolist()
        p0, p1 = min(max(p0, -1.0), 1.0), min(max(p1, -1.0), 1.0)  # np.clip (NaN stays)
        speed = o[2] * 0.5 * (a.v_max - a.v_min) + 0.5 * (a.v_max + a.v_min)
        asked = p0, p1
        if c.max_speed is not None and speed >= c.max_speed:  # the governor, as in _step
            p0 = min(p0, 0.0)
        # Dead reckoning; before the first step _step adds np.where's 0.0.
        h = one.h
        cos_h, sin_h = _cos(h), _sin(h)
        if one.steps > 0:
            fx, fy = speed * cos_h * dt, speed * sin_h * dt
            one.air_x += fx
            one.air_y += fy
            one.x += fx + one.wind_x * dt
            one.y += fy + one.wind_y * dt
        else:
            one.air_x += 0.0
            one.air_y += 0.0
            one.x += 0.0
            one.y += 0.0
        if c.wind_window > 0:
            self._wind_one(one, o[0] * a.position_scale, o[1] * a.position_scale)
        # This step's returns: their centres now where a beam saw something, else later.
        slot = one.steps % c.memory
        beams = o[a.beams_at:a.beams_at + len(self.angles)]
        below, sensor_range = self._hit_below, a.sensor_range
        flags = [r * sensor_range < below for r in beams]
        if True in flags:
            row, hit = self._centres(one.x, one.y, h, beams), np.array(flags)
            one.rows[slot], one.raw[slot], one.seen[slot], one.hits[slot] = row, None, hit, row[hit]
            one.points = None
        else:
            if one.hits[slot] is not None:
                one.points = None
            one.rows[slot], one.raw[slot] = None, (one.x, one.y, h, beams)
            one.seen[slot] = one.hits[slot] = None
        if one.points is None:
            live = [p for p in one.hits if p is not None]
            one.points = (np.concatenate(live) if live else np.zeros((0, 2))).tolist()

        clearance, chosen = self.cap - c.assumed_radius, (p0, p1)
        if one.points:
            # The seen centres in the body frame, and the wind there.
            x0, y0, minus_sin = one.x, one.y, -sin_h
            bx, by = [], []
            for px, py in one.points:
                rx, ry = px - x0, py - y0
                bx.append(cos_h * rx + sin_h * ry)
                by.append(minus_sin * rx + cos_h * ry)
            wx = cos_h * one.wind_x + sin_h * one.wind_y
            wy = minus_sin * one.wind_x + cos_h * one.wind_y
            start = self._queue_rollout(one, speed, wx, wy, bx, by)
            acc, rate, v, x, y, psi, before = start
            # The proposal: the last step of its rollout, in floats.
            acc = acc + alpha * (max(p0 * a.a_max, -a.brake) - acc)
            rate = rate + alpha * (p1 * a.omega_max - rate)
            v = min(max(v + acc * dt, a.v_min), a.v_max)
            psi = psi + rate * dt
            cos_p, sin_p = _cos(psi), _sin(psi)
            path = (x + (v * cos_p + wx) * dt, y + (v * sin_p + wy) * dt, cos_p, sin_p, v, rate)
            clearance = self._clear_floats(one, bx, by, path, wx, wy, before)
            if clearance < c.margin:
                chosen = self._nearest_one(one, chosen, clearance,
                                           (np.array(bx), np.array(by), wx, wy), start)
        d0, d1 = chosen[0] - asked[0], chosen[1] - asked[1]
        change = 0.0 if d0 == 0.0 and d1 == 0.0 else float(np.hypot(d0, d1))
        one.active, one.change, one.clearance, one.written = change > 0.0, change, clearance, False
        self._send_one(one, chosen)
        return np.array(chosen)

    def _centres(self, x: float, y: float, heading: float, beams: list[float]) -> np.ndarray:
        """(B, 2): the disc centres behind the readings ``beams`` seen from pose (x, y,
        heading), as :meth:`_step` writes them into :attr:`memory`."""
        a, b = self.airframe, len(self.angles)
        bearing = heading + self.angles
        centre = np.array(beams) * a.sensor_range + self.config.assumed_radius
        row = np.empty((b, 2))
        row[:, 0] = x + centre * np.cos(bearing)
        row[:, 1] = y + centre * np.sin(bearing)
        return row

    def _wind_one(self, one: _One, pos_x: float, pos_y: float) -> None:
        """:meth:`_estimate_wind` for the one world, in floats; the solve is the one
        np.linalg.solve runs (its gufunc), once."""
        a, m = self.airframe, WIND_STEPS
        slot = one.steps % m
        (old_px, old_py), (old_ax, old_ay) = one.past_position[slot], one.past_air[slot]
        one.past_position[slot], one.past_air[slot] = (pos_x, pos_y), (one.air_x, one.air_y)
        if one.steps < m:
            return
        span = m * a.dt
        g0, g1 = (pos_x - old_px) / span, (pos_y - old_py) / span
        v0, v1 = (one.air_x - old_ax) / span, (one.air_y - old_ay) / span
        # _estimate_wind's rows rx, ry (their 0s and 1s multiplied too, as there) and its
        # keep * normal + rx rx^T + ry ry^T, written out: fresh[j][i] == fresh[i][j] bit for bit
        r0, r1, r2, r3, s0, s1, s2, s3 = v0, -v1, 1.0, 0.0, v1, v0, 0.0, 1.0
        f01, f02, f03 = r0 * r1 + s0 * s1, r0 * r2 + s0 * s2, r0 * r3 + s0 * s3
        f12, f13, f23 = r1 * r2 + s1 * s2, r1 * r3 + s1 * s3, r2 * r3 + s2 * s3
        keep = self._keep
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11, n12, n13, n14, n15 = one.normal
        one.normal = n = [
            keep * n0 + (r0 * r0 + s0 * s0), keep * n1 + f01, keep * n2 + f02, keep * n3 + f03,
            keep * n4 + f01, keep * n5 + (r1 * r1 + s1 * s1), keep * n6 + f12, keep * n7 + f13,
            keep * n8 + f02, keep * n9 + f12, keep * n10 + (r2 * r2 + s2 * s2), keep * n11 + f23,
            keep * n12 + f03, keep * n13 + f13, keep * n14 + f23, keep * n15 + (r3 * r3 + s3 * s3)]
        b0, b1, b2, b3 = one.rhs
        one.rhs = [keep * b0 + (r0 * g0 + s0 * g1), keep * b1 + (r1 * g0 + s1 * g1),
                   keep * b2 + (r2 * g0 + s2 * g1), keep * b3 + (r3 * g0 + s3 * g1)]
        b0, b1, b2, b3 = one.rhs
        lhs = np.array(n).reshape(4, 4) + _PRIOR
        rhs = np.array([b0 + 1.0, b1 + 0.0, b2 + 0.0, b3 + 0.0]).reshape(4, 1)
        theta = _solve(lhs, rhs)
        t0, t1 = theta[0, 0], theta[1, 0]
        if t0 != t0 or t1 != t1:  # NaN: a singular system; np.linalg.solve says so
            theta = np.linalg.solve(lhs, rhs)
            t0, t1 = theta[0, 0], theta[1, 0]
        psi0 = np.arctan2(t1, t0)
        cos0, sin0 = _cos(psi0), _sin(psi0)
        one.wind_x = (cos0 * g0 + sin0 * g1) - v0
        one.wind_y = (-sin0 * g0 + cos0 * g1) - v1

    def _queue_rollout(self, one: _One, speed: float, wx: float, wy: float, bx_list: list[float],
                       by_list: list[float]
                       ) -> tuple[float, float, float, float, float, float, float]:
        """The commands on their way flown from the body frame (as in :meth:`_clearance`,
        the same for every candidate): (acceleration, yaw rate, speed, x, y, heading) then,
        and the nearest approach to a seen point (bx, by) on the way [m] (inf: none)."""
        a, alpha, dt = self.airframe, self._alpha, self.airframe.dt
        acc, rate, v = one.acc, one.rate, speed
        x = y = psi = 0.0
        before = math.inf
        if one.queue:  # np.hypot, as _clearance (math.hypot rounds differently)
            bx, by = np.array(bx_list), np.array(by_list)
        for k, (q0, q1) in enumerate(one.queue):
            if k:
                before = min(before, float(np.hypot(bx - x, by - y).min()))
            acc = acc + alpha * (max(q0 * a.a_max, -a.brake) - acc)
            rate = rate + alpha * (q1 * a.omega_max - rate)
            v = min(max(v + acc * dt, a.v_min), a.v_max)
            psi = psi + rate * dt
            x = x + (v * _cos(psi) + wx) * dt
            y = y + (v * _sin(psi) + wy) * dt
        if one.queue:
            before = min(before, float(np.hypot(bx - x, by - y).min()))
        return acc, rate, v, x, y, psi, before

    def _nearest_one(self, one: _One, proposal: tuple[float, float], clearance: float,
                     seen: tuple[np.ndarray, np.ndarray, float, float],
                     start: tuple[float, float, float, float, float, float, float]
                     ) -> tuple[float, float]:
        """:meth:`_nearest_clear` for the one world: the candidates after the proposal and
        the last step of their rollouts in floats, their clearance in one
        :meth:`_clear_one`."""
        a, c, alpha, dt = self.airframe, self.config, self._alpha, self.airframe.dt
        acc, rate, v, x, y, psi, before = start
        bx, by, wx, wy = seen
        p0, p1 = proposal
        side, n_speeds, v_min = one.side, len(self.speeds), a.v_min
        stride = len(self.rates) * self._cells
        cands: list[tuple[float, float]] = []
        path: list[tuple[float, ...]] = []  # per candidate: the rows of _clear_one's path
        rows = []
        for lam in self._lam_list:  # (blends, backups), as _nearest_clear's reshape
            # Every backup brakes (command -1): the speed depends on the blend alone.
            c0 = p0 + lam * (-1.0 * 1.0 - p0)  # backup_commands * [1, side]
            acc_c = acc + alpha * (max(c0 * a.a_max, -a.brake) - acc)
            v_c = min(max(v + acc_c * dt, v_min), a.v_max)
            row = min(max(round(v_c - v_min), 0), n_speeds - 1) * stride
            for turn in self._backup_turn_list:
                c1 = p1 + lam * (turn * side - p1)
                cands.append((c0, c1))
                rate_c = rate + alpha * (c1 * a.omega_max - rate)
                psi_c = psi + rate_c * dt
                cx, cy = _cos(psi_c), _sin(psi_c)
                path.append((x + (v_c * cx + wx) * dt, y + (v_c * cy + wy) * dt, cx, cy,
                             cx * wx + cy * wy, -cy * wx + cx * wy, rate_c))
                rows.append(row)
        clear = self._clear_one(bx, by, before, np.array(path).T, rows).tolist()
        bar = min(c.margin, max(clearance, max(clear)))
        pick = proposal
        if clearance < bar:  # the first candidate that keeps the most (or the margin)
            pick = cands[next(i for i, value in enumerate(clear) if value >= bar)]
        pushed = np.sign(pick[1] - p1)  # the side the turn was pushed to
        one.side = float(pushed) if pushed != 0 else side
        return pick

    def _clear_floats(self, one: _One, bx: list[float], by: list[float],
                      path: tuple[float, float, float, float, float, float], wx: float, wy: float,
                      before: float) -> float:
        """:meth:`_clear_one` of the proposal alone, in floats, cut short where the rest
        cannot change the result: a point off a backup's box of cells that matter
        (:func:`_relevant_boxes`) is as far as the cap; a backup stops at a point nearer than
        the best backup so far (the best cannot change); the backups stop once the best
        reaches min(before, cap) (the result is that). The backup that was best goes first."""
        x, y, cx, cy, v, w = path
        cap32, low_x, low_y, res = self._cap32, self._low_x, self._low_y, self.config.resolution
        nx, ny, cells, n_speeds, n_rates = (*self._shape2, self._cells, len(self.speeds),
                                            len(self.rates))
        minus_cy = -cy
        cwx, cwy = cx * wx + cy * wy, minus_cy * wx + cx * wy
        points = []
        for px, py in zip(bx, by, strict=True):
            dx, dy = px - x, py - y
            points.append((cx * dx + cy * dy, minus_cy * dx + cx * dy))
        vi = min(max(round(v - self.airframe.v_min), 0), n_speeds - 1)  # np.rint: half to even
        when, table, boxes = self._flat_when.item, self._flat_table.item, self._boxes
        best, limit, lead = -math.inf, min(before, self.cap), one.lead
        for k in (lead, *range(lead), *range(lead + 1, len(self.backups))):
            tab, sign = self.backups[k]
            wi = 0
            if n_rates > 1:
                wi = min(max(round((sign * w - self._rate0) / self._rate_step), 0), n_rates - 1)
            row = ((tab * n_speeds + vi) * n_rates + wi) * cells
            x_low, x_high, y_low, y_high = boxes[tab][vi][wi]
            nearest = cap32
            for px, py in points:
                qy = sign * py
                if not (x_low <= px <= x_high and y_low <= qy <= y_high):
                    continue  # when 0, so the gap is read at the same cell: the cap
                u, s = (px - low_x) / res, (qy - low_y) / res
                t = when(row + int(u) * ny + int(s)) if 0 <= u < nx and 0 <= s < ny else 0.0
                u, s = (px - cwx * t - low_x) / res, (sign * (py - cwy * t) - low_y) / res
                gap = table(row + int(u) * ny + int(s)) if 0 <= u < nx and 0 <= s < ny else cap32
                if gap < nearest:
                    nearest = gap
                    if nearest <= best:
                        break
            if nearest > best:
                best, one.lead = nearest, k
                if best >= limit:
                    break
        return min(min(best, before), self.cap) - self.config.assumed_radius

    def _clear_one(self, bx: np.ndarray, by: np.ndarray, before: float, path: np.ndarray,
                   rows: list[int]) -> np.ndarray:
        """(C,): :meth:`_clearance` of C candidates of the one world, given where each starts
        its backups (``path`` (7, C): x, y, cos and sin of the heading, the wind there (x, y),
        the yaw rate; ``rows``: the offset of its speed's slice in the flattened table), the
        seen points (bx, by) (S,) in the body frame and the nearest approach on the way;
        every backup at once, (K, C, S)."""
        x, y, cx, cy, cwx, cwy, w = path[:, :, None]  # (C, 1) each
        dx, dy = bx - x, by - y
        px, py = cx * dx + cy * dy, -cy * dx + cx * dy  # (C, S)
        signs, rates = self._signs, self.rates
        row = self._first_row * (len(rates) * self._cells) + np.array(rows)[:, None]
        if len(rates) > 1:
            wi = np.clip(np.rint((signs * w - rates[0]) / (rates[1] - rates[0])), 0,
                         len(rates) - 1).astype(np.int64)
            row = row + wi * self._cells
        q = np.empty((2, len(signs), *px.shape))  # (x, y) of the lookups, (2, K, C, S)
        q[0] = px
        np.multiply(signs, py, out=q[1])  # a right turn: the left table, mirrored
        t = self._take(self._flat_when, row, q, 0.0)
        np.subtract(px, np.multiply(cwx, t, out=q[0]), out=q[0])
        np.multiply(signs, np.subtract(py, np.multiply(cwy, t, out=q[1]), out=q[1]), out=q[1])
        gap = self._take(self._flat_table, row, q, self.cap)
        best = gap.min(-1).max(0).astype(np.float64)
        return np.minimum(np.minimum(best, before), self.cap) - self.config.assumed_radius

    def _take(self, flat: np.ndarray, row: np.ndarray, q: np.ndarray, outside: float
              ) -> np.ndarray:
        """:meth:`_lookup` of the points ``q`` (2, K, C, S) (overwritten) in ``flat`` (a
        table flattened) from the cell offsets ``row`` (K, C, 1) on: one index for all."""
        q -= self._low4
        q /= self.config.resolution
        cell = np.floor(q, out=q).astype(np.int64)
        # _lookup's 0 <= cell < shape on the int64, as one unsigned comparison.
        inside = cell.view(np.uint64) < self._shape4
        index = cell[0] * self._shape2[1]
        index += cell[1]
        index += row
        return np.where(inside[0] & inside[1], flat.take(index, mode="clip"), outside)

    def _send_one(self, one: _One, chosen: tuple[float, float]) -> None:
        """:meth:`_send` for the one world."""
        a, alpha = self.airframe, self._alpha
        if one.queue:
            one.queue.append(chosen)
            flown = one.queue.pop(0)
        else:
            flown = chosen
        one.acc = one.acc + alpha * (max(flown[0] * a.a_max, -a.brake) - one.acc)
        one.rate = one.rate + alpha * (flown[1] * a.omega_max - one.rate)
        one.h += one.rate * a.dt
        one.steps += 1

    def _load_one(self) -> _One:
        """The fast path's copy of the (single) world's state arrays."""
        d = self.__dict__
        one = _One()
        one.x, one.y, one.h = d["_arr_pose"][0].tolist()
        one.acc, one.rate = d["_arr_actuator"][0].tolist()
        one.queue = [(q0, q1) for q0, q1 in d["_arr_queue"][0].tolist()]
        one.steps = int(d["_arr_steps"][0])
        one.air_x, one.air_y = d["_arr_air"][0].tolist()
        one.normal, one.rhs = d["_arr_normal"][0].ravel().tolist(), d["_arr_rhs"][0].tolist()
        one.past_position = [(p, q) for p, q in d["_arr_past_position"][0].tolist()]
        one.past_air = [(p, q) for p, q in d["_arr_past_air"][0].tolist()]
        one.wind_x, one.wind_y = d["_arr_wind"][0].tolist()
        one.side = float(d["_arr_side"][0])
        for row, seen in zip(d["_arr_memory"][0], d["_arr_seen"][0], strict=True):
            one.rows.append(row.copy())
            one.raw.append(None)
            one.seen.append(seen.copy() if seen.any() else None)
            one.hits.append(row[seen] if seen.any() else None)
        one.active = bool(d["_arr_active"][0])
        one.change, one.clearance = float(d["_arr_change"][0]), float(d["_arr_clearance"][0])
        return one

    def _write_back(self, one: _One, state: bool = True) -> None:
        """Write the fast path's outputs (new arrays, once a step) and, with ``state``, its
        copy of the state into the arrays."""
        d = self.__dict__
        if not one.written:
            d["_arr_active"] = np.array([one.active])
            d["_arr_change"] = np.array([one.change])
            d["_arr_clearance"] = np.array([one.clearance])
            one.written = True
        if not state or d["_arr_steps"][0] == one.steps:  # no step since they were equal
            return
        d["_arr_pose"][0] = one.x, one.y, one.h
        d["_arr_actuator"][0] = one.acc, one.rate
        if one.queue:
            d["_arr_queue"][0] = one.queue
        d["_arr_steps"][0] = one.steps
        d["_arr_air"][0] = one.air_x, one.air_y
        d["_arr_normal"][0] = np.reshape(one.normal, (4, 4))
        d["_arr_rhs"][0] = one.rhs
        d["_arr_past_position"][0], d["_arr_past_air"][0] = one.past_position, one.past_air
        d["_arr_wind"][0] = one.wind_x, one.wind_y
        d["_arr_side"][0] = one.side
        for i in range(self.config.memory):
            row, raw, seen = one.rows[i], one.raw[i], one.seen[i]
            d["_arr_memory"][0, i] = row if raw is None else self._centres(*raw)
            d["_arr_seen"][0, i] = False if seen is None else seen
