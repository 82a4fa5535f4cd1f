"""The four reward terms and the weighted total (model §3.3) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavtrack import world_config
from uavtrack.env.reward import TERMS, reward_terms, total_reward

CFG = world_config("obstacles")
FREE = np.full(7, 50.0)


def terms(distance, prev_distance=None, phi_rel=0.0, accel=0.0, readings=FREE, hit=False,
          cfg=CFG):
    prev_distance = distance if prev_distance is None else prev_distance
    out = reward_terms(np.array([distance], dtype=float), np.array([prev_distance], dtype=float),
                       np.array([phi_rel]), np.array([accel]),
                       np.asarray(readings, dtype=float)[None, :], np.array([hit]), cfg)
    assert set(out) == set(TERMS)
    return {k: float(v[0]) for k, v in out.items()}


def test_lost_target():
    assert terms(200.5, 199.0)["track"] == -10.0
    assert terms(1e4, 50.0)["track"] == -10.0


def test_at_detection_range_is_not_lost():
    # D = L_T exactly: shaping, -0.5 (180/180) + closing 0.
    assert terms(200.0, 200.0)["track"] == pytest.approx(-0.5, abs=1e-12)


@pytest.mark.parametrize("distance", [0.0, 5.0, 19.999, 20.0])
def test_within_eligible_distance(distance):
    assert terms(distance, 60.0)["track"] == 1.0


@pytest.mark.parametrize(
    ("distance", "prev", "expected"),
    [
        # closing 2 m in one step: 2 / (40 * 0.1) = 0.5; distance part 0.5 * 78/180.
        (98.0, 100.0, 0.5 - 0.5 * 78.0 / 180.0),
        # opening 1 m: -0.25; distance part 0.5 * 130/180.
        (150.0, 149.0, -0.25 - 0.5 * 130.0 / 180.0),
        # just outside D_e, closing 4 m (the most at v_max): 1 - 0.5 * 0.001/180.
        (20.001, 24.001, 1.0 - 0.5 * 0.001 / 180.0),
    ],
)
def test_shaping_branch(distance, prev, expected):
    assert terms(distance, prev)["track"] == pytest.approx(expected, abs=1e-12)


def test_course_term():
    assert terms(50.0, phi_rel=math.pi / 2)["course"] == pytest.approx(-0.5)
    assert terms(50.0, phi_rel=-math.pi / 4)["course"] == pytest.approx(-0.25)
    assert terms(50.0, phi_rel=-math.pi)["course"] == pytest.approx(-1.0)
    assert terms(50.0, phi_rel=0.0)["course"] == 0.0


def test_steady_term():
    assert terms(50.0, accel=2.5)["steady"] == pytest.approx(-0.5)
    assert terms(50.0, accel=-5.0)["steady"] == pytest.approx(-1.0)
    assert terms(50.0, accel=0.0)["steady"] == 0.0


def test_safety_term():
    assert terms(50.0)["safety"] == 0.0  # nothing seen
    readings = [50.0, 40.0, 10.0, 50.0, 30.0, 50.0, 50.0]
    assert terms(50.0, readings=readings)["safety"] == pytest.approx(-(1 - 10 / 50))
    assert terms(50.0, readings=np.zeros(7))["safety"] == pytest.approx(-1.0)
    # Our tuned default [R]: -33.3 before lambda_4 = 0.3, so a collision still costs 10, as
    # the first reconstruction's -10 did (docs/model.md §7.1).
    assert terms(50.0, readings=np.zeros(7), hit=True)["safety"] == -33.3
    assert terms(50.0, readings=readings, hit=True)["safety"] == -33.3
    assert CFG.reward_weights[3] * -33.3 == pytest.approx(-10.0, abs=0.02)


def test_total_with_weights():
    readings = [50.0, 50.0, 25.0, 50.0, 50.0, 50.0, 50.0]
    t = terms(98.0, 100.0, phi_rel=math.pi / 2, accel=2.5, readings=readings)
    track = 0.5 - 0.5 * 78.0 / 180.0
    expected = 1.0 * track + 0.3 * (-0.5) + 0.1 * (-0.5) + 0.3 * (-0.5)
    total = total_reward({k: np.array([v]) for k, v in t.items()}, CFG)
    assert float(total[0]) == pytest.approx(expected, abs=1e-12)
    # Other weights are honoured term by term.
    cfg = CFG.replace(reward_weights=(2.0, 0.0, 1.0, 0.5))
    total = total_reward({k: np.array([v]) for k, v in t.items()}, cfg)
    assert float(total[0]) == pytest.approx(2 * track - 0.5 - 0.25, abs=1e-12)


def test_constants_from_config():
    cfg = CFG.replace(lost_penalty=-3.0, collision_penalty=-7.0, eligible_distance=10.0,
                      detection_range=150.0, xi1=2.0, xi2=1.0, target_distance_max=80.0)
    assert terms(151.0, cfg=cfg)["track"] == -3.0
    assert terms(15.0, 15.0, cfg=cfg)["track"] == pytest.approx(-1.0 * 5.0 / 140.0)
    assert terms(15.0, 17.0, cfg=cfg)["track"] == pytest.approx(2.0 * 0.5 - 5.0 / 140.0)
    assert terms(50.0, hit=True, cfg=cfg)["safety"] == -7.0


def test_batch_against_scalar_reference(ref):
    rng = np.random.default_rng(7)
    n = 500
    d = rng.uniform(0, 260, n)
    prev = d + rng.uniform(-6, 6, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    accel = rng.uniform(-5, 5, n)
    readings = np.where(rng.random((n, 7)) < 0.7, 50.0, rng.uniform(0, 50, (n, 7)))
    hit = rng.random(n) < 0.1
    out = reward_terms(d, prev, phi, accel, readings, hit, CFG)
    total = total_reward(out, CFG)
    for i in range(n):
        expected = ref.terms(d[i], prev[i], phi[i], accel[i], readings[i], hit[i], CFG)
        for k in TERMS:
            assert out[k][i] == pytest.approx(expected[k], abs=1e-12), k
        assert total[i] == pytest.approx(ref.total(expected), abs=1e-12)
