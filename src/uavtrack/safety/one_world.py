"""The single-world fast path of :class:`~uavtrack.safety.SafetyFilter` (the onboard computer's
case): :class:`OneWorldPath`, the twin of the batched step in Python floats, with the same
results bit for bit, and the state it keeps as Python values between its steps (:class:`_One`,
written back into the filter's arrays when they are read)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from uavtrack.safety.config import SafetyConfig
from uavtrack.safety.model import WIND_PRIOR, WIND_STEPS, Airframe

try:  # np.linalg.solve's own gufunc (LAPACK gesv), without its ~3 us of argument checks
    from numpy.linalg import _umath_linalg

    _solve: Callable[[np.ndarray, np.ndarray], np.ndarray] = _umath_linalg.solve
except (ImportError, AttributeError):  # a NumPy that moved it: the public function
    _solve = np.linalg.solve

__all__ = ["OneWorldPath"]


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


class OneWorldPath:
    """The fast path's methods of :class:`~uavtrack.safety.SafetyFilter`, which sets the
    attributes below (``__init__``, ``_build_table``) and calls :meth:`_step_one` for one
    world."""

    airframe: Airframe
    config: SafetyConfig
    angles: np.ndarray
    cap: float
    speeds: np.ndarray
    rates: np.ndarray
    backups: list[tuple[int, float]]
    _one: _One | None
    _alpha: float
    _keep: float
    _hit_below: float
    _signs: np.ndarray
    _first_row: np.ndarray
    _cells: int
    _low4: np.ndarray
    _shape4: np.ndarray
    _flat_table: np.ndarray
    _flat_when: np.ndarray
    _cap32: float
    _low_x: float
    _low_y: float
    _shape2: tuple[int, int]
    _rate0: float
    _rate_step: float
    _boxes: Any
    _lam_list: list[float]
    _backup_turn_list: list[float]

    def _step_one(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """:meth:`_step` for a single world (N == 1), bit for bit: the same float operations
        in the same order on the same values, the same outputs and the same state
        (:meth:`state_arrays`). ``obs`` (obs_dim,), ``action`` (2,) unclipped. Python floats
        for the scalars and for the proposal's check (:meth:`_clear_floats`), NumPy for the
        search among the other candidates (:meth:`_nearest_one`). It must stay the twin of
        :meth:`_step`, :meth:`_estimate_wind`, :meth:`_nearest_clear`, :meth:`_clearance` and
        :meth:`_send` (here with :meth:`_remember_one` and :meth:`_guard_one`):
        tests/safety/test_safety_fast_path.py flies both side by side and compares every step.
        (``math.cos`` stands for ``np.cos`` only where they agree: ``_cos``.)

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
        dt = a.dt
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
        self._remember_one(one, o, h)
        clearance, chosen = self.cap - c.assumed_radius, (p0, p1)
        if one.points:
            clearance, chosen = self._guard_one(one, one.points, speed, cos_h, sin_h, chosen)
        d0, d1 = chosen[0] - asked[0], chosen[1] - asked[1]
        change = 0.0 if d0 == 0.0 and d1 == 0.0 else float(np.hypot(d0, d1))
        one.active, one.change, one.clearance, one.written = change > 0.0, change, clearance, False
        self._send_one(one, chosen)
        return np.array(chosen)

    def _remember_one(self, one: _One, o: list[float], h: float) -> None:
        """This step's returns into the one world's memory slot: their centres now where a
        beam saw something, else later (:class:`_Synced`); the seen centres
        (``one.points``) gathered again when they changed."""
        a = self.airframe
        slot = one.steps % self.config.memory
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

    def _guard_one(self, one: _One, points: list[list[float]], speed: float, cos_h: float,
                   sin_h: float, proposal: tuple[float, float]
                   ) -> tuple[float, tuple[float, float]]:
        """The clearance of the (governed, clipped) ``proposal`` among the seen centres
        ``points`` (``one.points``), and the command sent: the proposal where it clears the
        margin, else the nearest clear candidate (:meth:`_nearest_one`)."""
        a = self.airframe
        dt, alpha, (p0, p1) = a.dt, self._alpha, proposal
        # The seen centres in the body frame, and the wind there.
        x0, y0, minus_sin = one.x, one.y, -sin_h
        bx, by = [], []
        for px, py in points:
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
        if clearance < self.config.margin:
            return clearance, self._nearest_one(one, proposal, clearance,
                                                (np.array(bx), np.array(by), wx, wy), start)
        return clearance, proposal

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
        lhs = np.array(n).reshape(4, 4) + WIND_PRIOR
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
        (:func:`~uavtrack.safety.model.relevant_boxes`) is as far as the cap; a backup stops at
        a point nearer than the best backup so far (the best cannot change); the backups stop
        once the best reaches min(before, cap) (the result is that). The backup that was best
        goes first."""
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
        if not isinstance(one, _One):  # the numba kernel's (safety/compiled.py): it shares
            one.write_back(d)  # the arrays, so only the outputs are written
            return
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
