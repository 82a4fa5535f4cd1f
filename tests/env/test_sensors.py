"""Range sensors, collisions and obstacle placement (model §1.3) against hand-placed circles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavtrack import UAVTrackingEnv, world_config
from uavtrack.env.sensors import collided, range_readings

L_S = 50.0
ANGLES = np.radians([-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0])
FRONT, RIGHT, LEFT = 3, 0, 6  # beam indices: 0 deg, -90 deg (right), +90 deg (left)


def read(circles, position=(0.0, 0.0), heading=0.0):
    obstacles = np.array(circles, dtype=float).reshape(1, -1, 3)
    out = range_readings(np.array([position], dtype=float), np.array([heading]), obstacles,
                         ANGLES, L_S)
    assert out.shape == (1, 7)
    return out[0]


def only(index, value):
    expected = np.full(7, L_S)
    expected[index] = value
    return expected


def test_hit_straight_ahead_reads_centre_distance_minus_radius():
    np.testing.assert_allclose(read([(30.0, 0.0, 5.0)]), only(FRONT, 25.0), atol=1e-12)


def test_hit_off_centre_reads_the_chord_entry():
    # Beam y = 0 meets the circle (x-30)^2 + (y-3)^2 = 25 at x = 30 - sqrt(25 - 9) = 26.
    np.testing.assert_allclose(read([(30.0, 3.0, 5.0)]), only(FRONT, 26.0), atol=1e-12)


def test_oblique_beam_hit():
    # A circle centred on the +30 deg beam, 40 m out, radius 10: that beam reads 30.
    c = (40 * math.cos(math.radians(30)), 40 * math.sin(math.radians(30)), 10.0)
    got = read([c])
    assert got[4] == pytest.approx(30.0, abs=1e-9)
    # The 0 deg beam passes 40 sin(30 deg) = 20 m from the centre: a miss; so do the others.
    np.testing.assert_allclose(np.delete(got, 4), L_S)


def test_miss_reads_range():
    # Centre (30, 10), r = 3: beam distances from the centre are 10, 6.3, 21, ... all > 3.
    np.testing.assert_array_equal(read([(30.0, 10.0, 3.0)]), np.full(7, L_S))


def test_tangent_beam_reads_the_along_distance():
    np.testing.assert_allclose(read([(30.0, 5.0, 5.0)]), only(FRONT, 30.0), atol=1e-12)
    np.testing.assert_allclose(read([(30.0, -5.0, 5.0)]), only(FRONT, 30.0), atol=1e-12)


def test_obstacle_behind_is_not_seen():
    np.testing.assert_array_equal(read([(-30.0, 0.0, 5.0)]), np.full(7, L_S))
    np.testing.assert_array_equal(read([(-30.0, 3.0, 5.0)]), np.full(7, L_S))


def test_hit_beyond_range_reads_range():
    np.testing.assert_array_equal(read([(60.0, 0.0, 5.0)]), np.full(7, L_S))
    # Entry exactly at L_s still reads L_s; just inside reads the distance.
    np.testing.assert_allclose(read([(55.0, 0.0, 5.0)]), np.full(7, L_S))
    np.testing.assert_allclose(read([(54.0, 0.0, 5.0)]), only(FRONT, 49.0), atol=1e-12)


def test_inside_a_circle_all_beams_read_zero():
    np.testing.assert_array_equal(read([(2.0, 0.0, 5.0)]), np.zeros(7))
    # Also when the circle we are in is not the first one and others are in view.
    np.testing.assert_array_equal(read([(30.0, 0.0, 5.0), (-1.0, -1.0, 2.0)]), np.zeros(7))


def test_two_circles_on_one_beam_nearest_wins():
    for circles in ([(40.0, 0.0, 5.0), (20.0, 0.0, 3.0)], [(20.0, 0.0, 3.0), (40.0, 0.0, 5.0)]):
        np.testing.assert_allclose(read(circles), only(FRONT, 17.0), atol=1e-12)


def test_side_beams():
    np.testing.assert_allclose(read([(0.0, 30.0, 5.0)]), only(LEFT, 25.0), atol=1e-12)
    np.testing.assert_allclose(read([(0.0, -30.0, 5.0)]), only(RIGHT, 25.0), atol=1e-12)
    # Heading north: left (+90 deg) is west, right is east; beams turn with the heading.
    np.testing.assert_allclose(read([(-30.0, 0.0, 5.0)], heading=math.pi / 2), only(LEFT, 25.0),
                               atol=1e-12)
    np.testing.assert_allclose(read([(30.0, 0.0, 5.0)], heading=math.pi / 2), only(RIGHT, 25.0),
                               atol=1e-12)
    np.testing.assert_allclose(read([(0.0, 30.0, 5.0)], heading=math.pi / 2), only(FRONT, 25.0),
                               atol=1e-12)


def test_translated_uav():
    got = read([(130.0, -200.0, 5.0)], position=(100.0, -200.0))
    np.testing.assert_allclose(got, only(FRONT, 25.0), atol=1e-9)


def test_no_obstacles_reads_range():
    out = range_readings(np.zeros((3, 2)), np.zeros(3), np.zeros((3, 0, 3)), ANGLES, L_S)
    np.testing.assert_array_equal(out, np.full((3, 7), L_S))


def test_batch_equals_one_by_one_and_scalar_reference(ref):
    cfg = world_config("obstacles")
    rng = np.random.default_rng(1)
    n = 200
    pos = rng.uniform(-60, 60, (n, 2))
    heading = rng.uniform(-math.pi, math.pi, n)
    obstacles = np.concatenate([rng.uniform(-110, 110, (n, 3, 2)),
                                rng.uniform(5, 25, (n, 3, 1))], axis=2)
    batched = range_readings(pos, heading, obstacles, ANGLES, L_S)
    assert np.all((batched >= 0) & (batched <= L_S))
    for i in range(n):
        alone = range_readings(pos[i:i + 1], heading[i:i + 1], obstacles[i:i + 1], ANGLES, L_S)
        np.testing.assert_array_equal(batched[i], alone[0])
        expected = ref.readings((pos[i, 0], pos[i, 1], heading[i]), obstacles[i], cfg)
        np.testing.assert_allclose(batched[i], expected, atol=1e-9)
    # The sample exercises every case: inside, hits and misses.
    assert (batched == 0).all(axis=1).any()
    assert ((batched > 0) & (batched < L_S)).any()
    assert (batched == L_S).any()
    assert (batched == L_S).all(axis=1).sum() > 10


def test_mixed_batch_far_near_inside():
    # World 0 sees nothing in range, world 1 sees its circle, world 2 is inside one; the batch
    # must read each world as if alone (the far worlds take a shortcut).
    obstacles = np.array([[[300.0, 0.0, 5.0], [0.0, -400.0, 25.0]],
                          [[300.0, 0.0, 5.0], [30.0, 0.0, 5.0]],
                          [[300.0, 0.0, 5.0], [1.0, 1.0, 3.0]]])
    pos, heading = np.zeros((3, 2)), np.zeros(3)
    out = range_readings(pos, heading, obstacles, ANGLES, L_S)
    np.testing.assert_array_equal(out[0], np.full(7, L_S))
    np.testing.assert_allclose(out[1], only(FRONT, 25.0), atol=1e-12)
    np.testing.assert_array_equal(out[2], np.zeros(7))
    for order in ([2, 0, 1], [1, 2, 0]):
        np.testing.assert_array_equal(
            range_readings(pos[order], heading[order], obstacles[order], ANGLES, L_S), out[order])


def test_collision_is_strictly_inside():
    obstacles = np.array([[[10.0, 0.0, 5.0]]] * 4)
    pos = np.array([[5.0, 0.0], [5.001, 0.0], [4.999, 0.0], [10.0, 4.9]])
    np.testing.assert_array_equal(collided(pos, obstacles), [False, True, False, True])
    assert not collided(np.zeros((2, 2)), np.zeros((2, 0, 3))).any()


def test_collision_margin_widens_every_obstacle_by_it():
    # a centre 5 m from an edge: clear of it with no margin or 4.9 m, touching with 5.1 m
    obstacles = np.array([[[10.0, 0.0, 5.0], [0.0, 30.0, 2.0]]])
    pos = np.array([[0.0, 0.0]])
    assert [collided(pos, obstacles, m)[0] for m in (0.0, 4.9, 5.1)] == [False, False, True]
    env = UAVTrackingEnv(task="obstacles", collision_margin=0.8)
    env.reset(seed=3)
    world = env.unwrapped.world
    x, y, heading = world.uav[0, :3]
    world.obstacles[0, 0] = [x + 10.5 * math.cos(heading), y + 10.5 * math.sin(heading), 10.0]
    readings, hit = world.range_and_collision(slice(None))
    assert hit[0]  # 0.5 m from the edge: inside the 0.8 m margin
    assert readings[0, FRONT] == pytest.approx(0.5, abs=1e-9)  # beams: from the centre


# ------------------------------------------------------------------------ obstacle placement
def _target_path(env, steps):
    """The target's states for ``steps`` steps (it ignores the UAV; the raw env keeps going)."""
    path = [env.world.target[0].copy()]
    for _ in range(steps):
        env.world.step(np.zeros((1, 2)))
        path.append(env.world.target[0].copy())
    return np.array(path)


@pytest.mark.parametrize("crowded", [False, True])
def test_obstacle_placement_no_overlap_with_start_or_each_other(crowded):
    # Crowded: centres may be drawn right next to the UAV start, so the gap rule must act.
    kwargs = {"obstacle_along_min": 0.0, "obstacle_along_max": 200.0} if crowded else {}
    env = UAVTrackingEnv(task="obstacles", **kwargs)
    cfg = env.config
    for seed in range(300):
        _, info = env.reset(seed=seed)
        obs = info["obstacles"]
        assert obs.shape == (3, 3)
        r = obs[:, 2]
        assert np.all((r >= cfg.obstacle_radius_min) & (r <= cfg.obstacle_radius_max))
        # Never on the UAV's start (with the gap), never on each other (with the gap).
        d_start = np.hypot(obs[:, 0] - info["uav"][0], obs[:, 1] - info["uav"][1])
        assert np.all(d_start >= r + cfg.obstacle_gap)
        for i in range(3):
            for j in range(i + 1, 3):
                d = math.hypot(obs[i, 0] - obs[j, 0], obs[i, 1] - obs[j, 1])
                assert d >= r[i] + r[j] + cfg.obstacle_gap
        assert not info["collided"]


def test_obstacles_lie_along_the_targets_path():
    """Centre = target position after s metres (100..600) + l * path normal there, |l| <= 20."""
    cfg = world_config("obstacles")
    env = UAVTrackingEnv(task="obstacles")
    lo = round(cfg.obstacle_along_min / (cfg.target_speed * cfg.dt))
    hi = round(cfg.obstacle_along_max / (cfg.target_speed * cfg.dt))
    for seed in range(20):
        _, info = env.reset(seed=seed)
        path = _target_path(env, hi)[lo:hi + 1]
        px, py, h = path[:, 0], path[:, 1], path[:, 2]
        for cx, cy, _ in info["obstacles"]:
            tangential = (cx - px) * np.cos(h) + (cy - py) * np.sin(h)
            normal = -(cx - px) * np.sin(h) + (cy - py) * np.cos(h)
            # Some path point has the centre exactly on its normal, within the lateral offset.
            ok = (np.abs(tangential) < 1e-6) & (np.abs(normal) <= cfg.obstacle_lateral + 1e-9)
            assert ok.any()


def test_no_obstacles_in_obstacle_free_tasks():
    for task in ("cv", "maneuver"):
        _, info = UAVTrackingEnv(task=task).reset(seed=0)
        assert info["obstacles"].shape == (0, 3)


def test_impossible_placement_raises():
    env = UAVTrackingEnv(task="obstacles", obstacle_along_min=0.0, obstacle_along_max=0.0,
                         obstacle_lateral=0.0, num_obstacles=2)
    with pytest.raises(RuntimeError, match="obstacles"):
        env.reset(seed=0)


def test_placement_does_not_depend_on_episode_length():
    # CV targets draw no schedule, so only the path length could change the placement: it must
    # not (obstacles up to 600 m ahead lie beyond a 50-step episode's 100 m of target path).
    long = UAVTrackingEnv(task="cv", num_obstacles=3)
    short = UAVTrackingEnv(task="cv", num_obstacles=3, max_steps=50)
    for seed in range(20):
        np.testing.assert_array_equal(long.reset(seed=seed)[1]["obstacles"],
                                      short.reset(seed=seed)[1]["obstacles"])
