"""IMMTracker.step against the original step (uavtrack.estimation.imm_reference), bit for bit.

The step was rewritten for speed at small N (fewer, larger NumPy operations); it must give the
same floats, not merely close ones, so training runs and checkpoints reproduce exactly. Every
state array is compared bitwise (as unsigned integers: -0.0 differs from +0.0, NaN payloads
count) after every step, on random tracks with missed detections and resets, several N, the
world's tracker parameters, M = 2..4 models and degenerate inputs; and a whole world stepped
with either tracker gives bitwise-equal observations.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_imm import DT, simulate

from uavtrack.config import world_config
from uavtrack.env.world import TrackingWorld
from uavtrack.estimation import IMMTracker, markov_matrix, process_noise, transition_matrix
from uavtrack.estimation.imm_reference import ReferenceIMMTracker

STATE_ATTRS = ("_mx", "_mP", "_mu", "_x", "_P")


def assert_same_bits(new: IMMTracker, ref: IMMTracker, where: str) -> None:
    for attr in STATE_ATTRS:
        a, b = getattr(new, attr), getattr(ref, attr)
        assert a.shape == b.shape and a.dtype == b.dtype == np.float64, (where, attr)
        same = a.view(np.uint64) == b.view(np.uint64)
        if not same.all():
            idx = np.argwhere(~same)[0]
            pytest.fail(f"{where} {attr}{tuple(idx)}: {a[tuple(idx)]!r} vs {b[tuple(idx)]!r}")


def pair(n: int, **params: float) -> tuple[IMMTracker, IMMTracker]:
    return IMMTracker(n, DT, **params), ReferenceIMMTracker(n, DT, **params)


def run_pair(n: int, seed: int, steps: int, miss: float, params: dict[str, float],
             omega_max: float = 0.3) -> int:
    """Both trackers over the same simulated tracks, with resets of random worlds at random
    steps (index arrays and boolean masks); returns how many steps had a miss."""
    tracks = simulate(seed=seed, worlds=n, steps=steps, miss=miss, omega_max=omega_max)
    new, ref = pair(n, **params)
    for trk in (new, ref):
        trk.reset(np.arange(n), tracks.z[0], tracks.R[0])
    assert_same_bits(new, ref, "reset")
    rng = np.random.default_rng(seed + 1000)
    missed_steps = 0
    for k in range(1, steps + 1):
        seen = tracks.seen[k]
        if rng.random() < 0.05 and seen.any():  # restart some seen worlds before the step
            chosen = seen & (rng.random(n) < 0.5)
            worlds = chosen if rng.random() < 0.5 else np.flatnonzero(chosen)
            for trk in (new, ref):
                trk.reset(worlds, tracks.z[k, chosen], tracks.R[k, chosen])
        missed_steps += int(not seen.all())
        for trk in (new, ref):
            trk.step(tracks.z[k], tracks.R[k])
        assert_same_bits(new, ref, f"step {k}")
    return missed_steps


@pytest.mark.parametrize("n", [1, 2, 5, 16, 64])
def test_step_is_bit_identical_to_the_reference_with_misses_and_resets(n):
    steps = 300 if n <= 16 else 150
    missed = run_pair(n, seed=100 + n, steps=steps, miss=0.3, params={})
    assert missed > 0  # misses were exercised (all-missed steps too at small N)


@pytest.mark.parametrize("omega_max", [0.3, 0.6, 1.0])
def test_step_is_bit_identical_with_the_worlds_tracker_parameters(omega_max):
    """The world builds its tracker with turn_rate = max(0.25, 0.8 * target_omega_max)."""
    params = {"turn_rate": max(0.25, 0.8 * omega_max)}
    run_pair(5, seed=7, steps=300, miss=0.2, params=params, omega_max=omega_max)


def test_step_is_bit_identical_with_other_parameters_and_no_misses():
    params = {"turn_rate": 0.4, "accel_noise": 0.8, "turn_accel_noise": 1.5,
              "stay_probability": 0.999, "init_speed_std": 15.0}
    run_pair(8, seed=3, steps=400, miss=0.0, params=params)


def test_every_detection_missed_and_every_detection_seen():
    tracks = simulate(seed=5, worlds=4, steps=80)
    new, ref = pair(4)
    for trk in (new, ref):
        trk.reset(np.arange(4), tracks.z[0], tracks.R[0])
    for k in range(1, 81):
        z = tracks.z[k].copy()
        if (k // 10) % 2:  # ten steps blind, ten steps seeing everything
            z[:] = np.nan
        for trk in (new, ref):
            trk.step(z, tracks.R[k])
        assert_same_bits(new, ref, f"step {k}")


def test_degenerate_probabilities_and_signed_zeros():
    """A state loaded with exact zeros (model probabilities 0, -0.0 estimates, zero spread):
    the order of the sums and the zero starts of the accumulators show in the signs."""
    new, ref = pair(3)
    state = new.state()
    state["mu"][:] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.0]]
    state["model_x"][:] = -0.0
    state["model_x"][2, 1] = [-1.0, 2.0, -0.0, 0.0]
    for trk in (new, ref):
        trk.load_state(state)
    z = np.array([[0.0, -0.0], [np.nan, np.nan], [-1.0, 1.0]])
    R = np.broadcast_to(np.eye(2), (3, 2, 2))
    for k in range(20):
        for trk in (new, ref):
            trk.step(z, R)
        assert_same_bits(new, ref, f"step {k}")


def _with_models(trk: IMMTracker, rates: tuple[float, ...], noises: tuple[float, ...],
                 stay: float) -> IMMTracker:
    """The tracker rebuilt with M = len(rates) models (the constructor always makes 3)."""
    m = len(rates)
    trk.num_models = m
    trk.F = np.stack([transition_matrix(trk.dt, w) for w in rates])
    trk.FT = np.ascontiguousarray(trk.F.transpose(0, 2, 1))
    trk.Q = np.stack([process_noise(trk.dt, s) for s in noises])
    trk.transition = markov_matrix(m, stay)
    trk.mu0 = np.full(m, 1.0 / m)
    trk._mx = np.zeros((trk.n, m, 4))
    trk._mP = np.broadcast_to(np.eye(4), (trk.n, m, 4, 4)).copy()
    trk._mu = np.broadcast_to(trk.mu0, (trk.n, m)).copy()
    return trk


@pytest.mark.parametrize("rates", [(0.0, 0.3), (0.0, 0.25, -0.25, 0.6)])
def test_other_numbers_of_models(rates):
    n, steps = 6, 150
    tracks = simulate(seed=len(rates), worlds=n, steps=steps, miss=0.2)
    noises = (0.5,) + (1.0,) * (len(rates) - 1)
    new = _with_models(IMMTracker(n, DT), rates, noises, 0.95)
    ref = _with_models(ReferenceIMMTracker(n, DT), rates, noises, 0.95)
    for trk in (new, ref):
        trk.reset(np.arange(n), tracks.z[0], tracks.R[0])
    for k in range(1, steps + 1):
        for trk in (new, ref):
            trk.step(tracks.z[k], tracks.R[k])
        assert_same_bits(new, ref, f"step {k}")


def test_bad_measurement_covariance_is_still_refused():
    new = IMMTracker(2, DT)
    new.reset(np.arange(2), np.zeros((2, 2)), np.broadcast_to(np.eye(2), (2, 2, 2)))
    z = np.array([[1.0, 1.0], [np.nan, np.nan]])
    R = np.stack([np.full((2, 2), np.nan), np.eye(2)])
    with pytest.raises(ValueError, match="finite R"):
        new.step(z, R)
    R[0], R[1] = np.eye(2), np.nan  # ignored where missed
    new.step(z, R)
    assert np.isfinite(new.state()["model_P"]).all()


@pytest.mark.parametrize("observation", ["estimated", "estimated-imu"])
def test_a_world_steps_identically_with_either_tracker(observation):
    """The field disturbances, agile targets and a randomised miss rate; worlds are re-drawn
    when their episodes end, as the vector env does."""
    kw = dict(wind_speed=3.0, gust_intensity=1.5, gnss_noise=0.5, gnss_bias=1.5,
              distance_noise=3.0, bearing_noise=0.035, miss_probability=0.2, miss_burst=5.0,
              actuator_lag=0.2, target_accel_max=1.0, target_omega_max=0.6, max_steps=80,
              observation=observation,
              randomize={"miss_probability": {"low": 0.0, "high": 0.4}})
    n = 5
    worlds = [TrackingWorld(world_config("obstacles", **kw), n) for _ in range(2)]
    worlds[1].tracker = ReferenceIMMTracker(n, worlds[0].tracker.dt,
                                            turn_rate=worlds[0].tracker.turn_rate)
    rngs = [[np.random.default_rng(i) for i in range(n)] for _ in range(2)]
    for world, gens in zip(worlds, rngs, strict=True):
        world.reset_worlds(np.arange(n), gens)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (200, n, 2))
    for k in range(200):
        out = []
        for world, gens in zip(worlds, rngs, strict=True):
            _, _, terminated, truncated = world.step(actions[k])
            done = np.flatnonzero(terminated | truncated)
            if len(done):
                world.reset_worlds(done, gens)
            out.append(world.observation())
        assert np.array_equal(out[0].view(np.uint32), out[1].view(np.uint32)), k
        assert_same_bits(worlds[0].tracker, worlds[1].tracker, f"world step {k}")


def test_model_sums_start_from_zero_as_the_reference_loops_did():
    """0.0 + (-0.0) is +0.0: the sums over the models keep the reference's zero start (the
    state arrays rarely show it, as the BLAS products after the mixing drop the sign)."""
    from uavtrack.estimation.imm import _sum_over_axis1

    terms = np.array([[[-0.0], [-0.0], [-0.0]], [[1e-300], [-0.0], [2.5]]])
    reference = np.zeros((2, 1))
    for i in range(3):
        reference += terms[:, i]
    total = _sum_over_axis1(terms, 3)
    assert np.array_equal(total.view(np.uint64), reference.view(np.uint64))
    assert total.flags.c_contiguous and not np.signbit(total[0, 0])
