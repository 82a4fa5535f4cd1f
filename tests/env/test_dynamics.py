"""UAV kinematics (model §1.1, §3.2) and target motion (model §1.2) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavtrack import UAVTrackingEnv, world_config
from uavtrack.env.dynamics import (
    sample_turn_schedule,
    scheduled_turn_rate,
    target_path,
    target_step,
    uav_step,
    wrap_angle,
)

CFG = world_config("cv")
NO_WIND = np.zeros((1, 2))


# A segment-by-segment reference for target_path (one exact arc per segment).
def target_state_at(
    target0: np.ndarray, seg_end: np.ndarray, rates: np.ndarray, step: int, dt: float
) -> np.ndarray:
    """State (4,) of one target after ``step`` steps of its turn schedule, segment by segment.

    Each segment is one exact arc, so this equals ``step`` calls of :func:`target_step`. As in
    :func:`scheduled_turn_rate`, the last segment goes on past the schedule's end.
    """
    state = target0[None, :].copy()
    start = 0
    last = len(seg_end) - 1
    for k, (end, rate) in enumerate(zip(seg_end, rates, strict=True)):
        n = (step if k == last else min(int(end), step)) - start
        if n <= 0:
            break
        state = target_step(state, np.array([rate]), n * dt)
        start += n
    return state[0]



def step1(state, accel, yaw_rate, cfg=CFG):
    out = uav_step(np.array([state], dtype=float), np.array([accel]), np.array([yaw_rate]),
                   NO_WIND, cfg)
    assert out.shape == (1, 4)
    return out[0]


# ----------------------------------------------------------------------------- UAV kinematics
def test_straight_step_by_hand():
    # v: 20 + 5 * 0.1 = 20.5, heading stays 0, x moves 20.5 * 0.1 = 2.05.
    np.testing.assert_allclose(step1([0.0, 0.0, 0.0, 20.0], 5.0, 0.0), [2.05, 0.0, 0.0, 20.5],
                               atol=1e-12)


def test_turning_step_uses_new_speed_and_new_heading():
    # From (10, -3) heading pi/2 at 30 m/s, a = -5, omega = pi/4: v = 29.5, phi = pi/2 + pi/40.
    out = step1([10.0, -3.0, math.pi / 2, 30.0], -5.0, math.pi / 4)
    v, phi = 29.5, math.pi / 2 + math.pi / 40
    expected = [10.0 + v * math.cos(phi) * 0.1, -3.0 + v * math.sin(phi) * 0.1, phi, v]
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # Explicit Euler (old speed 30, old heading pi/2) would land on (10, 0): clearly different.
    assert abs(out[0] - 10.0) > 0.2 and abs(out[1] - 0.0) > 0.05


@pytest.mark.parametrize(
    ("v0", "accel", "v_expected"),
    [(39.8, 5.0, 40.0), (40.0, 5.0, 40.0), (10.2, -5.0, 10.0), (10.0, -5.0, 10.0),
     (25.0, 3.0, 25.3)],
)
def test_speed_clipping(v0, accel, v_expected):
    out = step1([0.0, 0.0, 0.0, v0], accel, 0.0)
    assert out[3] == pytest.approx(v_expected, abs=1e-12)
    # The position moves with the clipped speed.
    assert out[0] == pytest.approx(v_expected * 0.1, abs=1e-12)


def test_heading_wraps_across_pi():
    # pi - 0.01 + (pi/4) * 0.1 = pi + 0.0685398... -> -pi + 0.0685398...
    out = step1([0.0, 0.0, math.pi - 0.01, 20.0], 0.0, math.pi / 4)
    expected_phi = -math.pi + (math.pi / 40 - 0.01)
    assert out[2] == pytest.approx(expected_phi, abs=1e-12)
    assert out[0] == pytest.approx(20.0 * math.cos(expected_phi) * 0.1, abs=1e-12)
    assert out[1] == pytest.approx(20.0 * math.sin(expected_phi) * 0.1, abs=1e-12)
    out = step1([0.0, 0.0, -math.pi + 0.01, 20.0], 0.0, -math.pi / 4)
    assert out[2] == pytest.approx(math.pi - (math.pi / 40 - 0.01), abs=1e-12)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi, -math.pi),
     (2 * math.pi + 0.5, 0.5), (-2 * math.pi - 0.5, -0.5), (7.0, 7.0 - 2 * math.pi),
     (-4.0, -4.0 + 2 * math.pi)],
)
def test_wrap_angle_values(angle, expected):
    assert float(wrap_angle(angle)) == pytest.approx(expected, abs=1e-12)


def test_wrap_angle_half_open_at_the_float_edge():
    # Just below -pi: the float modulo rounds (angle + pi) % 2pi up to 2pi; must not give +pi.
    just_below = np.nextafter(-np.pi, -np.inf)
    angles = np.array([just_below, np.pi, np.nextafter(np.pi, np.inf), -np.pi, -1e-300,
                       np.nextafter(np.pi, 0.0)])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -np.pi) and np.all(wrapped < np.pi)
    assert wrapped[0] == pytest.approx(-np.pi, abs=1e-15)


def test_wrap_angle_bulk_against_math(ref):
    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-50, 50, 2000), np.arange(-8, 9) * np.pi])
    wrapped = wrap_angle(angles)
    assert np.all((wrapped >= -np.pi) & (wrapped < np.pi))
    expected = np.array([ref.wrap(a) for a in angles])
    # Same angle modulo 2 pi (compare on the circle, robust at the +-pi seam).
    np.testing.assert_allclose(np.cos(wrapped), np.cos(expected), atol=1e-9)
    np.testing.assert_allclose(np.sin(wrapped), np.sin(expected), atol=1e-9)
    np.testing.assert_allclose(np.round((wrapped - angles) / (2 * np.pi)),
                               (wrapped - angles) / (2 * np.pi), atol=1e-9)


def test_action_clipping_in_the_env():
    """u = (2, -3) behaves exactly like (1, -1): same state, same reward, steady term -1."""
    results = []
    for action in ([2.0, -3.0], [1.0, -1.0]):
        env = UAVTrackingEnv(task="cv")
        env.reset(seed=3)
        obs, reward, _, _, info = env.step(np.array(action))
        results.append((obs, reward, info))
    (obs_a, r_a, info_a), (obs_b, r_b, info_b) = results
    np.testing.assert_array_equal(obs_a, obs_b)
    assert r_a == r_b
    np.testing.assert_array_equal(info_a["uav"], info_b["uav"])
    assert info_a["reward_terms"]["steady"] == -1.0


def test_env_action_maps_to_a_and_omega():
    env = UAVTrackingEnv(task="cv")
    _, info0 = env.reset(seed=11)
    _, _, _, _, info1 = env.step(np.array([0.5, -0.25]))
    # a = 0.5 * 5 = 2.5 m/s^2; omega = -0.25 * pi/4.
    v = 20.0 + 2.5 * 0.1
    phi = info0["uav"][2] - 0.25 * math.pi / 4 * 0.1
    np.testing.assert_allclose(info1["uav"], [v * math.cos(phi) * 0.1, v * math.sin(phi) * 0.1,
                                              phi, v], atol=1e-12)
    assert info1["reward_terms"]["steady"] == pytest.approx(-0.5)


# ----------------------------------------------------------------------------- target motion
def closed_form_cv(p0, h0, v, t):
    return p0[0] + v * t * math.cos(h0), p0[1] + v * t * math.sin(h0)


def closed_form_ct(p0, h0, v, omega, t):
    r = v / omega
    cx, cy = p0[0] - r * math.sin(h0), p0[1] + r * math.cos(h0)
    h = h0 + omega * t
    return cx + r * math.sin(h), cy - r * math.cos(h), (cx, cy, abs(r))


def test_target_step_cv_100_steps_closed_form():
    state = np.array([[5.0, -7.0, 0.7, 20.0]])
    for k in range(1, 101):
        state = target_step(state, np.array([0.0]), 0.1)
        x, y = closed_form_cv((5.0, -7.0), 0.7, 20.0, 0.1 * k)
        assert state[0, 0] == pytest.approx(x, abs=1e-9)
        assert state[0, 1] == pytest.approx(y, abs=1e-9)
        assert state[0, 2] == pytest.approx(0.7, abs=1e-12)
        assert state[0, 3] == 20.0
    assert math.hypot(state[0, 0] - 5.0, state[0, 1] + 7.0) == pytest.approx(200.0)


@pytest.mark.parametrize("omega", [0.3, -0.17, 0.05])
def test_target_step_ct_100_steps_on_the_circle(omega, ref):
    p0, h0, v = (12.0, 40.0), -2.5, 20.0
    state = np.array([[p0[0], p0[1], h0, v]])
    for k in range(1, 101):
        state = target_step(state, np.array([omega]), 0.1)
        x, y, (cx, cy, radius) = closed_form_ct(p0, h0, v, omega, 0.1 * k)
        assert state[0, 0] == pytest.approx(x, abs=1e-8)
        assert state[0, 1] == pytest.approx(y, abs=1e-8)
        assert math.hypot(state[0, 0] - cx, state[0, 1] - cy) == pytest.approx(radius, abs=1e-8)
        assert state[0, 2] == pytest.approx(ref.wrap(h0 + omega * 0.1 * k), abs=1e-9)
        assert -math.pi <= state[0, 2] < math.pi


def test_target_step_batches_mixed_rates():
    states = np.array([[0.0, 0.0, 0.0, 20.0], [1.0, 2.0, 1.0, 20.0], [0.0, 0.0, -1.0, 15.0]])
    rates = np.array([0.0, 0.3, -0.2])
    batched = target_step(states, rates, 0.1)
    for i in range(3):
        np.testing.assert_array_equal(batched[i], target_step(states[i:i + 1], rates[i:i + 1],
                                                              0.1)[0])
    assert not np.allclose(batched[1], target_step(states[1:2], np.array([0.0]), 0.1)[0])


def test_env_ct_target_follows_closed_form_circle():
    env = UAVTrackingEnv(task="cv", target_motion="ct")
    _, info = env.reset(seed=5)
    omega = float(env.world.turn_rates[0, 0])
    assert 0.0 < abs(omega) <= 0.3
    x0, y0, h0, v = info["target"]
    assert v == 20.0
    for k in range(1, 101):
        _, _, terminated, _, info = env.step(np.zeros(2))
        x, y, _ = closed_form_ct((x0, y0), h0, v, omega, 0.1 * k)
        np.testing.assert_allclose(info["target"][:2], [x, y], atol=1e-8)
        if terminated:
            break


def test_env_cv_target_is_a_straight_line():
    env = UAVTrackingEnv(task="cv")
    _, info = env.reset(seed=8)
    x0, y0, h0, v = info["target"]
    for k in range(1, 101):
        _, _, _, _, info = env.step(np.array([0.3, 0.1]))
        np.testing.assert_allclose(info["target"][:2], closed_form_cv((x0, y0), h0, v, 0.1 * k),
                                   atol=1e-9)
        assert info["target"][2] == pytest.approx(h0, abs=1e-12)


def test_random_schedule_segments_and_rates():
    cfg = world_config("maneuver")
    lengths, rates, ct_count, total = [], [], 0, 0
    for seed in range(300):
        seg_end, seg_rates = sample_turn_schedule(np.random.default_rng(seed), cfg)
        assert seg_end[-1] >= cfg.max_steps  # the schedule covers the whole episode
        assert np.all(np.diff(seg_end) > 0)
        lengths.extend(np.diff(np.concatenate([[0], seg_end])))
        rates.extend(seg_rates)
        ct_count += int(np.count_nonzero(seg_rates))
        total += len(seg_rates)
    lengths, rates = np.array(lengths), np.array(rates)
    # 2..8 s in whole steps of 0.1 s, both ends reachable, roughly uniform.
    assert lengths.min() == 20 and lengths.max() == 80
    assert abs(lengths.mean() - 50.0) < 1.5
    assert np.all(np.abs(rates) <= 0.3)
    assert np.abs(rates).max() > 0.29
    assert 0.45 < ct_count / total < 0.55  # CV or CT with equal probability


def test_cv_and_ct_schedules():
    cfg_cv, cfg_ct = world_config("cv"), world_config("cv", target_motion="ct")
    seg_end, rates = sample_turn_schedule(np.random.default_rng(0), cfg_cv)
    assert list(seg_end) == [400] and list(rates) == [0.0]
    ct_rates = [sample_turn_schedule(np.random.default_rng(s), cfg_ct)[1][0] for s in range(200)]
    assert np.all(np.abs(ct_rates) <= 0.3) and min(ct_rates) < -0.25 and max(ct_rates) > 0.25


def test_scheduled_turn_rate_switches_at_segment_ends():
    seg_end = np.array([[3, 5, 9]])
    rates = np.array([[0.1, 0.0, -0.2]])
    got = [float(scheduled_turn_rate(seg_end, rates, np.array([k]))[0]) for k in range(12)]
    assert got == [0.1] * 3 + [0.0] * 2 + [-0.2] * 7


def test_target_state_at_equals_repeated_steps():
    seg_end, rates = np.array([30, 55, 400]), np.array([0.2, 0.0, -0.3])
    start = np.array([3.0, -4.0, 2.0, 20.0])
    state = start[None, :].copy()
    for k in range(120):
        rate = scheduled_turn_rate(seg_end[None, :], rates[None, :], np.array([k]))
        state = target_step(state, rate, 0.1)
    np.testing.assert_allclose(target_state_at(start, seg_end, rates, 120, 0.1), state[0],
                               atol=1e-9)


def test_env_random_target_turn_rate_is_piecewise_constant():
    """Black box: heading change per step gives segments of 20..80 steps and |rate| <= 0.3."""
    env = UAVTrackingEnv(task="maneuver", detection_range=1e6)  # never lost: watch 400 steps
    saw_ct = saw_cv = False
    for seed in range(6):
        _, info = env.reset(seed=seed)
        headings = [info["target"][2]]
        for _ in range(400):
            _, _, terminated, truncated, info = env.step(np.zeros(2))
            headings.append(info["target"][2])
            assert info["target"][3] == 20.0
        h = np.array(headings)
        rate = wrap_angle(np.diff(h)) / 0.1
        assert np.all(np.abs(rate) <= 0.3 + 1e-9)
        change = np.flatnonzero(np.abs(np.diff(rate)) > 1e-9) + 1
        bounds = np.concatenate([[0], change, [len(rate)]])
        seg = np.diff(bounds)
        # A segment may be cut by the episode end; every finished one lasts 2..8 s. Two adjacent
        # segments with the same rate (both CV) merge, so a run can be longer than 80 steps.
        assert np.all(seg[:-1] >= 20)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if np.abs(rate[a:b]).max() > 1e-9:
                saw_ct = True
                assert b - a <= 80 or b == len(rate)
            else:
                saw_cv = True
        assert truncated and not terminated
    assert saw_ct and saw_cv


def test_target_state_at_continues_past_the_schedule():
    # The env keeps the last rate after the schedule's end; so must target_state_at.
    seg_end, rates = np.array([10, 20]), np.array([0.0, 0.25])
    start = np.array([0.0, 0.0, 0.0, 20.0])
    at_20 = target_state_at(start, seg_end, rates, 20, 0.1)
    at_70 = target_state_at(start, seg_end, rates, 70, 0.1)
    x, y, _ = closed_form_ct(at_20[:2], at_20[2], 20.0, 0.25, 5.0)
    np.testing.assert_allclose(at_70[:2], [x, y], atol=1e-9)
    assert at_70[2] == pytest.approx(wrap_angle(at_20[2] + 0.25 * 5.0), abs=1e-12)


def test_target_path_equals_target_state_at():
    cfg = world_config("maneuver")
    for seed in range(5):
        seg_end, rates = sample_turn_schedule(np.random.default_rng(seed), cfg)
        start = np.array([10.0, -20.0, 2.9, 20.0])
        path = target_path(start, seg_end, rates, 450, 0.1)  # past the 400-step schedule
        assert path.shape == (451, 4)
        for k in (0, 1, 37, 150, 299, 400, 450):
            expected = target_state_at(start, seg_end, rates, k, 0.1)
            np.testing.assert_allclose(path[k, :2], expected[:2], atol=1e-8)
            assert math.cos(path[k, 2] - expected[2]) == pytest.approx(1.0, abs=1e-12)
            assert -math.pi <= path[k, 2] < math.pi and path[k, 3] == 20.0
