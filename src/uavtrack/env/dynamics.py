"""Kinematics of the UAV and of the ground target, on batches of N worlds (leading axis N).

Both environments call these functions, so one world and a batch of worlds obey the same code.
"""

from __future__ import annotations

import numpy as np

from uavtrack.config import WorldConfig

# Column layout of the state arrays, shared with the ``info["uav"]`` / ``info["target"]`` contract.
X, Y, HEADING, SPEED = 0, 1, 2, 3


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to [-pi, pi)."""
    wrapped = np.asarray(np.add(angle, np.pi, dtype=np.float64))  # in place from here on
    np.remainder(wrapped, 2.0 * np.pi, out=wrapped)
    wrapped -= np.pi
    # The float modulo of a tiny negative number rounds up to 2 pi, which would give +pi.
    return np.subtract(wrapped, 2.0 * np.pi, out=wrapped, where=wrapped >= np.pi)


def uav_step(
    uav: np.ndarray, accel: np.ndarray, yaw_rate: np.ndarray, wind: np.ndarray, cfg: WorldConfig
) -> np.ndarray:
    """Semi-implicit Euler: x' = v cos(phi) + w_x, y' = v sin(phi) + w_y, phi' = omega, v' = a.

    Speed and heading are updated first and the position moves with the new ones (model §1.1).
    """
    dt = cfg.dt
    new = np.empty_like(uav)
    speed = np.maximum(uav[:, SPEED] + accel * dt, cfg.v_min, out=new[:, SPEED])
    np.minimum(speed, cfg.v_max, out=speed)  # np.clip, without its Python wrapper
    heading = new[:, HEADING] = wrap_angle(uav[:, HEADING] + yaw_rate * dt)
    new[:, X] = uav[:, X] + (speed * np.cos(heading) + wind[:, 0]) * dt
    new[:, Y] = uav[:, Y] + (speed * np.sin(heading) + wind[:, 1]) * dt
    return new


def target_step(target: np.ndarray, turn_rate: np.ndarray, dt: float) -> np.ndarray:
    """Exact constant-turn step (a straight line where ``turn_rate`` is 0) at constant speed.

    Integrating the arc exactly makes the path independent of dt: after any number of steps the
    target lies on the closed-form CV line or CT circle.
    """
    x, y, h, v = target[:, X], target[:, Y], target[:, HEADING], target[:, SPEED]
    h_new = h + turn_rate * dt
    turning = np.abs(turn_rate) > 1e-12
    dx, dy = v * np.cos(h) * dt, v * np.sin(h) * dt
    if turning.any():  # else every world drives straight: skip the arcs
        safe_rate = np.where(turning, turn_rate, 1.0)
        dx = np.where(turning, v / safe_rate * (np.sin(h_new) - np.sin(h)), dx)
        dy = np.where(turning, v / safe_rate * (np.cos(h) - np.cos(h_new)), dy)
    new = np.empty_like(target)
    new[:, X], new[:, Y], new[:, HEADING], new[:, SPEED] = x + dx, y + dy, wrap_angle(h_new), v
    return new


def accelerating_target_step(target: np.ndarray, turn_rate: np.ndarray, accel: np.ndarray,
                             dt: float, speed_min: float, speed_max: float) -> np.ndarray:
    """Agile targets: the speed changes first (clipped to [speed_min, speed_max]), then the
    target moves on the exact arc of the step at that speed (:func:`target_step`)."""
    moved = target.copy()
    speed = np.maximum(target[:, SPEED] + accel * dt, speed_min, out=moved[:, SPEED])
    np.minimum(speed, speed_max, out=speed)
    return target_step(moved, turn_rate, dt)


def sample_accelerations(rng: np.random.Generator, cfg: WorldConfig, count: int) -> np.ndarray:
    """Agile targets: one acceleration per segment of the schedule, uniform in
    +-target_accel_max (drawn at reset, after the turn schedule)."""
    return rng.uniform(-cfg.target_accel_max, cfg.target_accel_max, count)


def accelerating_target_path(target0: np.ndarray, seg_end: np.ndarray, rates: np.ndarray,
                             accels: np.ndarray, steps: int, cfg: WorldConfig) -> np.ndarray:
    """:func:`target_path` of an agile target: states (steps + 1, 4), step by step."""
    path = np.empty((steps + 1, 4))
    path[0] = target0
    state = target0[None, :].copy()
    for k in range(steps):
        segment = min(int(np.searchsorted(seg_end, k, side="right")), len(seg_end) - 1)
        state = accelerating_target_step(state, rates[segment:segment + 1],
                                         accels[segment:segment + 1], cfg.dt,
                                         cfg.target_speed_min, cfg.target_speed_max)
        path[k + 1] = state[0]
    return path


def sample_turn_schedule(
    rng: np.random.Generator, cfg: WorldConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The target's turn rate for a whole episode, drawn at reset: (segment end steps, rates).

    'cv': one straight segment. 'ct': one turn rate uniform in +-target_omega_max. 'random':
    segments of uniform length in [segment_min, segment_max] (whole steps), each CT with
    probability ct_probability (rate uniform in +-target_omega_max), else CV. Drawing the whole
    schedule at reset keeps ``step`` free of random draws, so a batch of worlds steps without a
    Python loop and still matches single worlds seeded alike.
    """
    horizon = cfg.max_steps
    if cfg.target_motion == "cv":
        return np.array([horizon]), np.zeros(1)
    if cfg.target_motion == "ct":
        rate = rng.uniform(-cfg.target_omega_max, cfg.target_omega_max)
        return np.array([horizon]), np.array([rate])
    lo, hi = round(cfg.segment_min / cfg.dt), round(cfg.segment_max / cfg.dt)
    count = schedule_length(cfg)
    lengths = rng.integers(lo, hi + 1, size=count)
    is_ct = rng.random(count) < cfg.ct_probability
    rates = np.where(is_ct, rng.uniform(-cfg.target_omega_max, cfg.target_omega_max, count), 0.0)
    return np.cumsum(lengths), rates


def schedule_length(cfg: WorldConfig) -> int:
    """Number of segments in a turn schedule: enough of the shortest ones to cover an episode."""
    if cfg.target_motion != "random":
        return 1
    return -(-cfg.max_steps // round(cfg.segment_min / cfg.dt))


def scheduled_turn_rate(seg_end: np.ndarray, rates: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Turn rate of each world at integer time step ``step`` (shape (N,)), from (N, S) schedules."""
    segment = (step[:, None] >= seg_end).sum(axis=1)
    segment = np.minimum(segment, seg_end.shape[1] - 1)
    return rates[np.arange(len(segment)), segment]


def target_path(
    target0: np.ndarray, seg_end: np.ndarray, rates: np.ndarray, steps: int, dt: float
) -> np.ndarray:
    """States (steps + 1, 4) of one target after 0, 1, ..., ``steps`` steps of its schedule.

    One exact arc per step, summed in order: equal to ``steps`` calls of :func:`target_step`
    up to rounding; the last segment goes on past the schedule's end, as in the env.
    Used to place obstacles along the path.
    """
    k = np.arange(steps)
    rate = rates[np.minimum(np.searchsorted(seg_end, k, side="right"), len(seg_end) - 1)]
    heading = target0[HEADING] + np.concatenate(([0.0], np.cumsum(rate * dt)))
    h0, h1 = heading[:-1], heading[1:]
    v = target0[SPEED]
    turning = np.abs(rate) > 1e-12
    safe_rate = np.where(turning, rate, 1.0)
    dx = np.where(turning, v / safe_rate * (np.sin(h1) - np.sin(h0)), v * np.cos(h0) * dt)
    dy = np.where(turning, v / safe_rate * (np.cos(h0) - np.cos(h1)), v * np.sin(h0) * dt)
    x = target0[X] + np.concatenate(([0.0], np.cumsum(dx)))
    y = target0[Y] + np.concatenate(([0.0], np.cumsum(dy)))
    return np.stack([x, y, wrap_angle(heading), np.full(steps + 1, v)], axis=1)
