"""The one-world step of :class:`~uavtrack.safety.SafetyFilter` compiled with numba (the
``numba`` kernel, :mod:`uavtrack.safety.compiled`): :func:`start` and :func:`finish`, the twin of
:meth:`~uavtrack.safety.one_world.OneWorldPath._step_one` operation for operation (float64 as
there, the tables' float32 read as there, no fastmath, Python's ``min``/``max`` as written
below), on the filter's state packed into one float64 and one int64 array (layout: the ``F_``
and ``I_`` offsets here, the ``C_`` ones in the constants).

Between the two the caller solves the wind fit's 4 x 4 system and takes its ``np.arctan2``
in NumPy, into ``f[F_THETA:]`` and ``f[F_PSI0]`` (its LAPACK and its SIMD arctan2 are not
what numba would call: the same bits need the same functions). Imports numba: only
:mod:`uavtrack.safety.compiled` imports this module, and only when the kernel is asked for."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from uavtrack.safety.model import WIND_STEPS

# The float64 state (f): the per-world state arrays of world 0, then scratch kept between
# start and finish; the queue and the memory last (their sizes vary).
F_POSE, F_ACT, F_AIR, F_NORMAL, F_RHS = 0, 3, 5, 7, 23
F_PAST_POSITION = 27
F_PAST_AIR = F_PAST_POSITION + 2 * WIND_STEPS
F_WIND = F_PAST_AIR + 2 * WIND_STEPS
F_SIDE = F_WIND + 2
F_LHS = F_SIDE + 1  # the wind fit's system, solved by the caller: lhs (4, 4), rhs (4, 1)
F_LHS_RHS = F_LHS + 16
F_CHOSEN = F_LHS_RHS + 4  # the outputs: the command sent (2), its change, the clearance
F_CHANGE, F_CLEARANCE = F_CHOSEN + 2, F_CHOSEN + 3
F_SPEED, F_ASKED, F_PROPOSAL, F_WINDOW = F_CHOSEN + 4, F_CHOSEN + 5, F_CHOSEN + 7, F_CHOSEN + 9
F_THETA, F_PSI0 = F_WINDOW + 4, F_WINDOW + 8  # the caller's solve (4, 1), its arctan2
F_BEAMS = F_PSI0 + 1  # this step's beam readings (B), then the queue (d, 2), the memory
# The int64 state (ints): the step count, the backup tried first, then constants.
# The offsets into f of the queue and the memory, and into consts of its lists, are there too.
(I_STEPS, I_LEAD, I_BEAMS_AT, I_B, I_MEMORY, I_DELAY, I_NX, I_NY, I_SPEEDS, I_RATES, I_K,
 I_LAMS, I_GOVERNOR, I_WIND, I_QUEUE, I_MEMORY_AT, I_ANGLES, I_TABS, I_SIGNS, I_TURNS,
 I_LAM_AT, I_BOXES) = range(22)
# The float64 constants (consts); then its lists: the beam angles, each backup's table and
# sign, its turn command, the blends, the boxes of the cells that matter (relevant_boxes).
(C_DT, C_V_MIN, C_V_MAX, C_A_MAX, C_OMEGA_MAX, C_BRAKE, C_ALPHA, C_KEEP, C_HIT_BELOW, C_RANGE,
 C_POSITION_SCALE, C_RADIUS, C_MARGIN, C_CAP, C_CAP32, C_LOW_X, C_LOW_Y, C_RES, C_RATE0,
 C_RATE_STEP, C_MAX_SPEED, C_SPAN, C_MID, C_PER_CELL) = range(24)


@njit(cache=True)
def _min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``a`` unless ``b < a`` (signed zeros and NaN as there)."""
    return b if b < a else a


@njit(cache=True)
def _max(a: float, b: float) -> float:
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a


@njit(cache=True)
def _index(x: float, n: int) -> int:
    """``min(max(round(x), 0), n - 1)`` (round half to even, as ``np.rint``)."""
    return min(max(int(np.rint(x)), 0), n - 1)


@njit(cache=True)
def start(obs: np.ndarray, action: np.ndarray, f: np.ndarray, ints: np.ndarray,
          consts: np.ndarray) -> bool:
    """The step up to the wind fit's solve: the clipped and governed proposal, the dead
    reckoning, the wind fit's normal equations. True: the caller solves ``f[F_LHS:]``."""
    p0 = _min(_max(float(action[0]), -1.0), 1.0)
    p1 = _min(_max(float(action[1]), -1.0), 1.0)
    speed = float(obs[2]) * 0.5 * consts[C_SPAN] + consts[C_MID]
    f[F_ASKED], f[F_ASKED + 1] = p0, p1
    if ints[I_GOVERNOR] and speed >= consts[C_MAX_SPEED]:
        p0 = _min(p0, 0.0)
    f[F_PROPOSAL], f[F_PROPOSAL + 1], f[F_SPEED] = p0, p1, speed
    at = ints[I_BEAMS_AT]
    for j in range(ints[I_B]):
        f[F_BEAMS + j] = float(obs[at + j])
    dt, h = consts[C_DT], f[F_POSE + 2]
    if ints[I_STEPS] > 0:
        fx, fy = speed * math.cos(h) * dt, speed * math.sin(h) * dt
        f[F_AIR] += fx
        f[F_AIR + 1] += fy
        f[F_POSE] += fx + f[F_WIND] * dt
        f[F_POSE + 1] += fy + f[F_WIND + 1] * dt
    else:  # before the first step the batched path adds np.where's 0.0
        for i in (F_AIR, F_AIR + 1, F_POSE, F_POSE + 1):
            f[i] += 0.0
    if not ints[I_WIND]:
        return False
    scale = consts[C_POSITION_SCALE]
    return _wind_system(f, ints, consts, float(obs[0]) * scale, float(obs[1]) * scale)


@njit(cache=True)
def _wind_system(f: np.ndarray, ints: np.ndarray, consts: np.ndarray, pos_x: float,
                 pos_y: float) -> bool:
    """``_wind_one`` up to the solve: the window's ground and air velocities (kept for
    :func:`_wind`), the normal equations with forgetting, and the system with its prior."""
    m, steps = WIND_STEPS, ints[I_STEPS]
    pp, pa = F_PAST_POSITION + 2 * (steps % m), F_PAST_AIR + 2 * (steps % m)
    old_px, old_py, old_ax, old_ay = f[pp], f[pp + 1], f[pa], f[pa + 1]
    f[pp], f[pp + 1], f[pa], f[pa + 1] = pos_x, pos_y, f[F_AIR], f[F_AIR + 1]
    if steps < m:
        return False
    span = m * consts[C_DT]
    g0, g1 = (pos_x - old_px) / span, (pos_y - old_py) / span
    v0, v1 = (f[F_AIR] - old_ax) / span, (f[F_AIR + 1] - old_ay) / span
    f[F_WINDOW], f[F_WINDOW + 1], f[F_WINDOW + 2], f[F_WINDOW + 3] = g0, g1, v0, v1
    r, s, keep = (v0, -v1, 1.0, 0.0), (v1, v0, 0.0, 1.0), consts[C_KEEP]
    for i in range(4):
        for j in range(4):
            k = F_NORMAL + 4 * i + j
            f[k] = keep * f[k] + (r[i] * r[j] + s[i] * s[j])
            f[F_LHS + 4 * i + j] = f[k] + (1.0 if i == j else 0.0)  # + WIND_PRIOR
        f[F_RHS + i] = keep * f[F_RHS + i] + (r[i] * g0 + s[i] * g1)
        f[F_LHS_RHS + i] = f[F_RHS + i] + (1.0 if i == 0 else 0.0)
    return True


@njit(cache=True)
def finish(f: np.ndarray, ints: np.ndarray, seen: np.ndarray, pairs: np.ndarray,
           consts: np.ndarray) -> None:
    """The rest of the step: the wind from the fit's heading ``f[F_PSI0]`` (when :func:`start`
    asked for the solve), this step's returns into memory, the check of the proposal and the
    search, the outputs (``f[F_CHOSEN:]``) and the command sent into the airframe model."""
    if ints[I_WIND] and ints[I_STEPS] >= WIND_STEPS:
        g0, g1, v0, v1 = f[F_WINDOW], f[F_WINDOW + 1], f[F_WINDOW + 2], f[F_WINDOW + 3]
        cos0, sin0 = math.cos(f[F_PSI0]), math.sin(f[F_PSI0])
        f[F_WIND] = (cos0 * g0 + sin0 * g1) - v0
        f[F_WIND + 1] = (-sin0 * g0 + cos0 * g1) - v1
    _remember(f, ints, seen, consts)
    h = f[F_POSE + 2]
    cos_h, sin_h = math.cos(h), math.sin(h)
    bx, by = _points(f, ints, seen, cos_h, sin_h)
    clearance = consts[C_CAP] - consts[C_RADIUS]
    c0, c1 = f[F_PROPOSAL], f[F_PROPOSAL + 1]
    if len(bx):
        clearance, c0, c1 = _guard(f, ints, consts, pairs, bx, by, cos_h, sin_h)
    d0, d1 = c0 - f[F_ASKED], c1 - f[F_ASKED + 1]
    f[F_CHANGE] = 0.0 if d0 == 0.0 and d1 == 0.0 else np.hypot(d0, d1)
    f[F_CHOSEN], f[F_CHOSEN + 1], f[F_CLEARANCE] = c0, c1, clearance
    _send(f, ints, consts, c0, c1)


@njit(cache=True)
def _remember(f: np.ndarray, ints: np.ndarray, seen: np.ndarray, consts: np.ndarray) -> None:
    """This step's beam returns as disc centres into the memory slot (and the hit mask)."""
    b, slot = ints[I_B], ints[I_STEPS] % ints[I_MEMORY]
    at = ints[I_MEMORY_AT] + 2 * b * slot
    x, y, h = f[F_POSE], f[F_POSE + 1], f[F_POSE + 2]
    sensor_range, below, radius = consts[C_RANGE], consts[C_HIT_BELOW], consts[C_RADIUS]
    for j in range(b):
        reading = f[F_BEAMS + j] * sensor_range
        seen[0, slot, j] = reading < below
        centre = reading + radius
        bearing = h + consts[ints[I_ANGLES] + j]
        f[at + 2 * j] = x + centre * math.cos(bearing)
        f[at + 2 * j + 1] = y + centre * math.sin(bearing)


@njit(cache=True)
def _points(f: np.ndarray, ints: np.ndarray, seen: np.ndarray, cos_h: float, sin_h: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """The remembered centres the beams saw, in the body frame, in slot order."""
    b, memory, at = ints[I_B], ints[I_MEMORY], ints[I_MEMORY_AT]
    count = 0
    for slot in range(memory):
        for j in range(b):
            count += seen[0, slot, j]
    bx, by = np.empty(count), np.empty(count)
    x0, y0, minus_sin, i = f[F_POSE], f[F_POSE + 1], -sin_h, 0
    for slot in range(memory):
        for j in range(b):
            if seen[0, slot, j]:
                rx, ry = f[at + 2 * (slot * b + j)] - x0, f[at + 2 * (slot * b + j) + 1] - y0
                bx[i], by[i] = cos_h * rx + sin_h * ry, minus_sin * rx + cos_h * ry
                i += 1
    return bx, by


@njit(cache=True)
def _guard(f: np.ndarray, ints: np.ndarray, consts: np.ndarray, pairs: np.ndarray,
           bx: np.ndarray, by: np.ndarray, cos_h: float, sin_h: float
           ) -> tuple[float, float, float]:
    """``_guard_one``: the proposal's clearance, and the command sent (clearance, c0, c1)."""
    wind_x, wind_y = f[F_WIND], f[F_WIND + 1]
    wx, wy = cos_h * wind_x + sin_h * wind_y, -sin_h * wind_x + cos_h * wind_y
    rollout = _queue_rollout(f, ints, consts, bx, by, wx, wy)
    acc, rate, v, x, y, psi, before = rollout
    a_max, brake, alpha, dt = consts[C_A_MAX], consts[C_BRAKE], consts[C_ALPHA], consts[C_DT]
    p0, p1 = f[F_PROPOSAL], f[F_PROPOSAL + 1]
    acc = acc + alpha * (_max(p0 * a_max, -brake) - acc)
    rate = rate + alpha * (p1 * consts[C_OMEGA_MAX] - rate)
    v = _min(_max(v + acc * dt, consts[C_V_MIN]), consts[C_V_MAX])
    psi = psi + rate * dt
    cx, cy = math.cos(psi), math.sin(psi)
    q = np.empty((2, len(bx)))  # scratch: the points in a path's frame
    clearance, best = _clearance(ints, consts, pairs, bx, by, q, x + (v * cx + wx) * dt,
                                 y + (v * cy + wy) * dt, cx, cy, v, rate, wx, wy, before,
                                 -math.inf)
    if clearance < consts[C_MARGIN]:
        # The nearest points first: the backups' early exits come sooner (no result moves)
        order = np.argsort(bx * bx + by * by)
        c0, c1 = _nearest(f, ints, consts, pairs, bx[order], by[order], q, wx, wy,
                          clearance, best, rollout)
        return clearance, c0, c1
    return clearance, p0, p1


@njit(cache=True)
def _queue_rollout(f: np.ndarray, ints: np.ndarray, consts: np.ndarray, bx: np.ndarray,
                   by: np.ndarray, wx: float, wy: float
                   ) -> tuple[float, float, float, float, float, float, float]:
    """``_queue_rollout``: the commands on their way flown from the body frame; (acc, rate,
    speed, x, y, heading) then and the nearest approach to a seen point on the way."""
    a_max, brake, alpha, dt = consts[C_A_MAX], consts[C_BRAKE], consts[C_ALPHA], consts[C_DT]
    acc, rate, v = f[F_ACT], f[F_ACT + 1], f[F_SPEED]
    x = y = psi = 0.0
    before = math.inf
    queue = ints[I_QUEUE]
    for k in range(ints[I_DELAY]):
        if k:
            before = _min(before, _nearest_approach(bx, by, x, y))
        acc = acc + alpha * (_max(f[queue + 2 * k] * a_max, -brake) - acc)
        rate = rate + alpha * (f[queue + 2 * k + 1] * consts[C_OMEGA_MAX] - rate)
        v = _min(_max(v + acc * dt, consts[C_V_MIN]), consts[C_V_MAX])
        psi = psi + rate * dt
        x = x + (v * math.cos(psi) + wx) * dt
        y = y + (v * math.sin(psi) + wy) * dt
    if ints[I_DELAY]:
        before = _min(before, _nearest_approach(bx, by, x, y))
    return acc, rate, v, x, y, psi, before


@njit(cache=True)
def _nearest_approach(bx: np.ndarray, by: np.ndarray, x: float, y: float) -> float:
    """``np.hypot(bx - x, by - y).min()``."""
    nearest = np.hypot(bx[0] - x, by[0] - y)
    for i in range(1, len(bx)):
        d = np.hypot(bx[i] - x, by[i] - y)
        if d < nearest:
            nearest = d
    return nearest


@njit(cache=True, inline="always")
def _clearance(ints: np.ndarray, consts: np.ndarray, pairs: np.ndarray, bx: np.ndarray,
               by: np.ndarray, q: np.ndarray, x: float, y: float, cx: float,
               cy: float, v: float, w: float, wx: float, wy: float, before: float,
               floor: float) -> tuple[float, float]:
    """``_clear_floats``: the clearance of the backups after a command whose path ends at
    (x, y) heading (cx, cy) at speed ``v`` and yaw rate ``w``, and the best backup's nearest
    approach it comes from; the best backup so far first and its early exits (they change no
    result: see there). A backup counts only where it comes no nearer than ``floor``: where
    none does, the result is (that of ``floor``, ``floor``), else exact."""
    minus_cy = -cy
    cwx, cwy = cx * wx + cy * wy, minus_cy * wx + cx * wy
    px, py = q[0], q[1]
    for i in range(len(bx)):
        dx, dy = bx[i] - x, by[i] - y
        px[i], py[i] = cx * dx + cy * dy, minus_cy * dx + cx * dy
    vi = _index(v - consts[C_V_MIN], ints[I_SPEEDS])
    best, limit = floor, _min(before, consts[C_CAP])
    lead, backups = ints[I_LEAD], ints[I_K]
    for j in range(backups):
        k = lead if j == 0 else (j - 1 if j <= lead else j)
        sign = consts[ints[I_SIGNS] + k]
        wi = 0
        if ints[I_RATES] > 1:
            wi = _index((sign * w - consts[C_RATE0]) / consts[C_RATE_STEP], ints[I_RATES])
        slab = (int(consts[ints[I_TABS] + k]) * ints[I_SPEEDS] + vi) * ints[I_RATES] + wi
        nearest = _backup_nearest(ints, consts, pairs, px, py, cwx, cwy, sign, slab, best)
        if nearest > best:
            best = nearest
            ints[I_LEAD] = k
            if best >= limit:
                break
    return _min(_min(best, before), consts[C_CAP]) - consts[C_RADIUS], best


@njit(cache=True, inline="always")
def _backup_nearest(ints: np.ndarray, consts: np.ndarray, pairs: np.ndarray,
                    px: np.ndarray, py: np.ndarray, cwx: float, cwy: float, sign: float,
                    slab: int, best: float) -> float:
    """How near a backup (its table ``slab``, mirrored by ``sign``) comes to the points
    (px, py): their least distance, or the first at or under ``best`` (it cannot win)."""
    nx, ny, res, per_cell = ints[I_NX], ints[I_NY], consts[C_RES], consts[C_PER_CELL]
    low_x, low_y, cap32 = consts[C_LOW_X], consts[C_LOW_Y], consts[C_CAP32]
    row, box = slab * nx * ny, ints[I_BOXES] + 4 * slab
    x_low, x_high = consts[box], consts[box + 1]
    y_low, y_high = consts[box + 2], consts[box + 3]
    nearest = cap32
    for i in range(len(px)):
        qx, qy = px[i], sign * py[i]
        if not (x_low <= qx <= x_high and y_low <= qy <= y_high):
            continue  # off the box: the time 0, so the gap read at the same cell, the cap
        u, s = _cells(qx - low_x, res, per_cell), _cells(qy - low_y, res, per_cell)
        t = 0.0
        if 0 <= u < nx and 0 <= s < ny:
            t = float(pairs[2 * (row + int(u) * ny + int(s))])
        u = _cells(qx - cwx * t - low_x, res, per_cell)
        s = _cells(sign * (py[i] - cwy * t) - low_y, res, per_cell)
        gap = cap32
        if 0 <= u < nx and 0 <= s < ny:
            gap = float(pairs[2 * (row + int(u) * ny + int(s)) + 1])
        if gap < nearest:
            nearest = gap
            if nearest <= best:
                break
    return nearest


@njit(cache=True, inline="always")
def _cells(length: float, res: float, per_cell: float) -> float:
    """``length / res``; as ``length * per_cell`` where ``per_cell`` is 1 / res, exact (``res``
    a power of two: both round the same real number), else 0 (faster: no division)."""
    return length * per_cell if per_cell else length / res


@njit(cache=True)
def _nearest(f: np.ndarray, ints: np.ndarray, consts: np.ndarray, pairs: np.ndarray,
             bx: np.ndarray, by: np.ndarray, q: np.ndarray, wx: float, wy: float,
             clearance: float, best: float,
             rollout: tuple[float, float, float, float, float, float, float]
             ) -> tuple[float, float]:
    """``_nearest_one``: the first candidate (blends toward each backup) that keeps the
    margin, else the first that keeps the most, if more than the proposal (its
    ``clearance``, from the nearest approach ``best``). What cannot change the choice is
    not computed: the candidates after the first that keeps the margin, and the backups of
    a candidate that come nearer than those of the one that keeps the most so far (the
    clearance grows with the nearest approach: such a candidate keeps no more)."""
    acc, rate, v, x, y, psi, before = rollout
    a_max, brake, alpha, dt = consts[C_A_MAX], consts[C_BRAKE], consts[C_ALPHA], consts[C_DT]
    p0, p1, side = f[F_PROPOSAL], f[F_PROPOSAL + 1], f[F_SIDE]
    most, pick0, pick1, limit = clearance, p0, p1, _min(before, consts[C_CAP])
    for i in range(ints[I_LAMS]):
        lam = consts[ints[I_LAM_AT] + i]
        c0 = p0 + lam * (-1.0 * 1.0 - p0)  # every backup brakes: backup_commands * [1, side]
        acc_c = acc + alpha * (_max(c0 * a_max, -brake) - acc)
        v_c = _min(_max(v + acc_c * dt, consts[C_V_MIN]), consts[C_V_MAX])
        for k in range(ints[I_K]):
            c1 = p1 + lam * (consts[ints[I_TURNS] + k] * side - p1)
            rate_c = rate + alpha * (c1 * consts[C_OMEGA_MAX] - rate)
            psi_c = psi + rate_c * dt
            cx, cy = math.cos(psi_c), math.sin(psi_c)
            clear, nearest = _clearance(ints, consts, pairs, bx, by, q,
                                        x + (v_c * cx + wx) * dt, y + (v_c * cy + wy) * dt,
                                        cx, cy, v_c, rate_c, wx, wy, before, best)
            if nearest > best:  # else it keeps no more than the most so far
                best = nearest
                if clear >= consts[C_MARGIN]:
                    return _pushed(f, p1, side, c0, c1)
                if clear > most:  # the first of the most (Python's max of the list)
                    most, pick0, pick1 = clear, c0, c1
                if best >= limit:  # no candidate keeps more than min(before, cap) gives
                    return _pushed(f, p1, side, pick0, pick1)
    # bar = min(margin, max(clearance, most)): the first of the most, if more than the
    # proposal's; else the proposal (pick0, pick1 are still p0, p1)
    return _pushed(f, p1, side, pick0, pick1)


@njit(cache=True)
def _pushed(f: np.ndarray, p1: float, side: float, c0: float, c1: float
            ) -> tuple[float, float]:
    """The pick (c0, c1), with the side its turn was pushed to kept (``np.sign``)."""
    pushed = c1 - p1
    if pushed > 0.0:
        f[F_SIDE] = 1.0
    elif pushed < 0.0:
        f[F_SIDE] = -1.0
    elif pushed != pushed:  # NaN: np.sign's NaN is not 0
        f[F_SIDE] = pushed
    else:
        f[F_SIDE] = side
    return c0, c1


@njit(cache=True)
def _send(f: np.ndarray, ints: np.ndarray, consts: np.ndarray, c0: float, c1: float) -> None:
    """``_send_one``: the command flown now (the oldest on its way) into the airframe model."""
    queue, delay, alpha = ints[I_QUEUE], ints[I_DELAY], consts[C_ALPHA]
    flown0, flown1 = c0, c1
    if delay:
        flown0, flown1 = f[queue], f[queue + 1]
        for i in range(2 * delay - 2):
            f[queue + i] = f[queue + 2 + i]
        f[queue + 2 * delay - 2], f[queue + 2 * delay - 1] = c0, c1
    f[F_ACT] = f[F_ACT] + alpha * (_max(flown0 * consts[C_A_MAX], -consts[C_BRAKE]) - f[F_ACT])
    f[F_ACT + 1] = f[F_ACT + 1] + alpha * (flown1 * consts[C_OMEGA_MAX] - f[F_ACT + 1])
    f[F_POSE + 2] += f[F_ACT + 1] * consts[C_DT]
    ints[I_STEPS] += 1


@njit(cache=True)
def agrees(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(3, n): this kernel's cos, sin and hypot of samples ``x``, ``y`` (the caller compares
    them with NumPy's: where they differ, the kernel cannot give the NumPy path's bits)."""
    out = np.empty((3, len(x)))
    for i in range(len(x)):
        out[0, i], out[1, i], out[2, i] = math.cos(x[i]), math.sin(x[i]), np.hypot(x[i], y[i])
    return out
