"""The safety filter: :class:`SafetyFilter`, batched over N worlds (the reference step), its
per-world state, and its entry in an exported actor card."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from uavtrack.errors import ConfigError
from uavtrack.safety.compiled import CompiledStep, check_kernel
from uavtrack.safety.config import SafetyConfig, safety_config
from uavtrack.safety.model import (
    WIND_PRIOR,
    WIND_STEPS,
    Airframe,
    backup_table,
    relevant_boxes,
)
from uavtrack.safety.one_world import OneWorldPath, _One

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig

__all__ = ["CARD_FORMAT", "SafetyFilter"]

CARD_FORMAT = "uavtrack-safety-filter"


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
            if self.state and type(one) is _One:  # the numba kernel's state is the arrays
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


class SafetyFilter(OneWorldPath):
    """``filter(obs, action) -> action``: the command to send instead of the proposed one.

    ``obs`` (N, obs_dim) and ``action`` (N, 2) for N worlds (or one world: (obs_dim,), (2,));
    the filter keeps per-world state between calls (remembered beam returns, its commands still
    on their way, its dead reckoning), so call :meth:`reset` for the worlds whose episode starts
    (a new filter, or a new batch size, starts every world fresh). After each call,
    :attr:`active` (N,) says where it changed the command and :attr:`change` (N,) by how much
    (Euclidean norm of the difference, in action units).

    One world (N == 1) takes a fast path, :meth:`_step_one`, with the same outputs and the
    same state bit for bit; :meth:`_step` is the reference it must match. ``kernel="numba"``
    runs that path compiled (:class:`~uavtrack.safety.compiled.CompiledStep`, the ``fast``
    extra), bit for bit too.
    """

    # The per-world state (STATE) and the outputs: plain arrays, except that the fast path
    # may hold them as Python values between its steps (written back when read: _Synced).
    memory, seen, pose, actuator, queue = _Synced(), _Synced(), _Synced(), _Synced(), _Synced()
    steps, air, normal, rhs, wind, side = (_Synced(), _Synced(), _Synced(), _Synced(),
                                           _Synced(), _Synced())
    past_position, past_air = _Synced(), _Synced()
    active, change, clearance = _Synced(state=False), _Synced(state=False), _Synced(state=False)

    def __init__(self, airframe: Airframe, config: SafetyConfig | None = None,
                 kernel: str = "numpy") -> None:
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
        self._boxes = relevant_boxes(a, c).tolist()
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
        self.kernel = check_kernel(kernel)
        """What runs the one-world step: "numpy" (:meth:`_step_one`) or "numba" (the same
        step compiled, bit for bit: :mod:`uavtrack.safety.compiled`)."""
        self._fast_step = self._step_one if kernel == "numpy" else CompiledStep(self).step

    def __getstate__(self) -> dict[str, Any]:
        """The filter to pickle or copy: the numba kernel's state (views of one array, which a
        copy would not keep shared) left for the next step to pack again from the arrays."""
        state = self.__dict__.copy()
        one = state.get("_one")
        if one is not None and not isinstance(one, _One):
            self._write_back(one, False)  # its outputs into the arrays first
            state.update(self.__dict__, _one=None)
        return state

    @classmethod
    def for_world(cls, cfg: WorldConfig, config: SafetyConfig | None = None,
                  kernel: str = "numpy") -> SafetyFilter:
        """A filter for the worlds of ``cfg`` (its airframe and its observation layout)."""
        return cls(Airframe.of_world(cfg, config), config, kernel)

    def to_card(self) -> dict[str, Any]:
        """The filter as JSON values (an exported actor card's ``safety`` entry); the kernel
        only where it is not the default (a card of the default reads as before)."""
        kernel = {} if self.kernel == "numpy" else {"kernel": self.kernel}
        return {"format": CARD_FORMAT, "airframe": dataclasses.asdict(self.airframe),
                "config": dataclasses.asdict(self.config), **kernel}

    @classmethod
    def from_card(cls, card: Mapping[str, Any], kernel: str | None = None) -> SafetyFilter:
        """The filter :meth:`to_card` wrote, with its kernel or ``kernel``; a damaged entry
        is a one-line ConfigError."""
        if not isinstance(card, Mapping) or card.get("format") != CARD_FORMAT:
            raise ConfigError(f"not a uavtrack safety filter entry: {card!r:.80}")
        kernel = check_kernel(card.get("kernel", "numpy") if kernel is None else kernel,
                              "safety filter entry: kernel")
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
        return cls(airframe, safety_config(card.get("config", {}), "safety filter entry"),
                   kernel)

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
                return self._fast_step(obs, action)
            if obs.shape == self._row_shape and action.shape == (1, 2):
                return self._fast_step(obs[0], action[0]).reshape(1, 2)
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
            one = self._fast_step(obs2[0], u[0])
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
        theta = np.linalg.solve(self.normal + WIND_PRIOR,
                                (self.rhs + [1.0, 0.0, 0.0, 0.0])[..., None])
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
