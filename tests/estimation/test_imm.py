"""The IMM target estimator (uavtrack.estimation): against filterpy, batch = alone, NEES, RMSE.

The simulated tracks follow the world's random target (docs/model.md §1.2: CV/CT segments of
2-8 s, each CT with probability 0.5 at a rate uniform in +-0.3 rad/s, 20 m/s, exact arcs), seen
by a UAV at ranges 20-150 m with range noise 3 m, bearing noise 2 deg and GNSS white noise
1.5 m per axis, optionally with missed detections in Gilbert-Elliott bursts. The simulator is
written here (it does not import uavtrack.env) so these tests stand on their own.

``python tests/estimation/test_imm.py tune`` reruns the measurement behind the tracker's defaults
on the validation seeds ``TUNE_SEEDS`` (the tests use other seeds).
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from uavtrack.estimation import IMMTracker, polar_to_cartesian

DT = 0.1
SIGMA_R, SIGMA_B, SIGMA_GNSS = 3.0, np.deg2rad(2.0), 1.5
TUNE_SEEDS = (9000, 9001, 9002, 9003)
WARMUP = 20  # steps (2 s) left out of NEES and RMSE: the start from velocity 0


@dataclass
class Tracks:
    """Simulated episodes: ``truth`` (T+1, W, 4) [x, y, vx, vy]; ``z`` (T+1, W, 2) with NaN
    rows where missed; ``R`` (T+1, W, 2, 2); ``seen`` (T+1, W)."""

    truth: np.ndarray
    z: np.ndarray
    R: np.ndarray
    seen: np.ndarray


def simulate(seed: int, worlds: int, steps: int, miss: float = 0.0, burst: float = 5.0,
             omega_max: float = 0.3, speed: float = 20.0) -> Tracks:
    """Random CV/CT targets seen in range/bearing from a noisy UAV position (see the module
    docstring); ``miss`` is the stationary fraction of missed steps, ``burst`` the mean length
    of a burst of misses. Step 0 is always seen (the tracker starts there)."""
    rng = np.random.default_rng(seed)
    # Turn schedule: segments of 20-80 steps, CT with probability 0.5.
    seg = rng.integers(20, 81, size=(worlds, steps // 20 + 1))
    rate_seg = np.where(rng.random(seg.shape) < 0.5,
                        rng.uniform(-omega_max, omega_max, seg.shape), 0.0)
    seg_end = np.cumsum(seg, axis=1)
    rates = np.stack([rate_seg[np.arange(worlds), (k >= seg_end).sum(axis=1)]
                      for k in range(steps)])  # (T, W)
    pos = np.zeros((steps + 1, worlds, 2))
    heading = np.zeros((steps + 1, worlds))
    pos[0] = rng.uniform(-100.0, 100.0, (worlds, 2))
    heading[0] = rng.uniform(-np.pi, np.pi, worlds)
    for k in range(steps):
        h0, w = heading[k], rates[k]
        h1 = h0 + w * DT
        turning = np.abs(w) > 1e-12
        safe = np.where(turning, w, 1.0)
        dx = np.where(turning, speed / safe * (np.sin(h1) - np.sin(h0)), speed * np.cos(h0) * DT)
        dy = np.where(turning, speed / safe * (np.cos(h0) - np.cos(h1)), speed * np.sin(h0) * DT)
        pos[k + 1] = pos[k] + np.stack([dx, dy], axis=1)
        heading[k + 1] = h1
    truth = np.concatenate([pos, speed * np.stack([np.cos(heading), np.sin(heading)], -1)], -1)
    # The UAV: range sweeping 20-150 m, line of sight turning slowly, heading off the LOS.
    t = DT * np.arange(steps + 1)[:, None]
    dist = 85.0 + 65.0 * np.sin(2 * np.pi * t / rng.uniform(15, 60, worlds)
                                + rng.uniform(-np.pi, np.pi, worlds))
    los = rng.uniform(-np.pi, np.pi, worlds) + rng.uniform(-0.2, 0.2, worlds) * t
    uav_heading = los + rng.uniform(-1.0, 1.0, worlds)
    uav = truth[..., :2] - dist[..., None] * np.stack([np.cos(los), np.sin(los)], -1)
    r_meas = dist + SIGMA_R * rng.standard_normal(dist.shape)
    b_meas = los - uav_heading + SIGMA_B * rng.standard_normal(dist.shape)
    uav_hat = uav + SIGMA_GNSS * rng.standard_normal(uav.shape)
    # Gilbert-Elliott: good -> bad with p_gb, bad -> good with 1 / burst; every bad step missed.
    p_bg = 1.0 / burst
    p_gb = p_bg * miss / (1.0 - miss)
    bad = np.zeros((steps + 1, worlds), dtype=bool)
    bad[0] = rng.random(worlds) < miss
    u = rng.random((steps + 1, worlds))
    for k in range(1, steps + 1):
        bad[k] = np.where(bad[k - 1], u[k] >= p_bg, u[k] < p_gb)
    bad[0] = False
    r_meas = np.where(bad, np.nan, r_meas)
    z, R = polar_to_cartesian(uav_hat, uav_heading, r_meas, b_meas, SIGMA_R, SIGMA_B, SIGMA_GNSS)
    return Tracks(truth, z, R, ~bad)


def run(tracks: Tracks, **params: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tracker over ``tracks``: estimates (T+1, W, 4), covariances, model probabilities."""
    steps, worlds = tracks.z.shape[0] - 1, tracks.z.shape[1]
    trk = IMMTracker(worlds, DT, **params)
    trk.reset(np.arange(worlds), tracks.z[0], tracks.R[0])
    xs, Ps, mus = [trk.x], [trk.P], [trk.mu]
    for k in range(1, steps + 1):
        trk.step(tracks.z[k], tracks.R[k])
        xs.append(trk.x)
        Ps.append(trk.P)
        mus.append(trk.mu)
    return np.stack(xs), np.stack(Ps), np.stack(mus)


def position_nees(tracks: Tracks, x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Normalised position error squared (T+1, W): e^T P_pos^-1 e, chi-square(2) if consistent."""
    e = tracks.truth[..., :2] - x[..., :2]
    return np.einsum("...i,...ij,...j->...", e, np.linalg.inv(P[..., :2, :2]), e)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def held_measurement(tracks: Tracks) -> np.ndarray:
    """The raw position: the converted measurement, the last received one held while missed."""
    raw = tracks.z.copy()
    for k in range(1, len(raw)):
        raw[k] = np.where(tracks.seen[k][:, None], raw[k], raw[k - 1])
    return raw


# ------------------------------------------------------------------ measurement conversion
def test_polar_to_cartesian_matches_the_jacobian_formula():
    rng = np.random.default_rng(1)
    n = 6
    p, h = rng.normal(0, 50, (n, 2)), rng.uniform(-np.pi, np.pi, n)
    r, b = rng.uniform(20, 150, n), rng.uniform(-np.pi, np.pi, n)
    sr, sb, sg = rng.uniform(1, 4, n), rng.uniform(0.01, 0.05, n), 1.5
    z, R = polar_to_cartesian(p, h, r, b, sr, sb, sg)
    for i in range(n):
        th = h[i] + b[i]
        np.testing.assert_allclose(z[i], p[i] + r[i] * np.array([np.cos(th), np.sin(th)]))
        J = np.array([[np.cos(th), -r[i] * np.sin(th)], [np.sin(th), r[i] * np.cos(th)]])
        expected = J @ np.diag([sr[i] ** 2, sb[i] ** 2]) @ J.T + sg**2 * np.eye(2)
        np.testing.assert_allclose(R[i], expected, rtol=1e-12, atol=1e-12)
    r[2] = np.nan
    z, R = polar_to_cartesian(p, h, r, b, sr, sb, sg)
    assert np.isnan(z[2]).all() and np.isfinite(np.delete(z, 2, axis=0)).all()


# ------------------------------------------------------------------ 1. filterpy
def _filterpy_imm(trk: IMMTracker, x0: np.ndarray, P0: np.ndarray):
    kalman = pytest.importorskip("filterpy.kalman")
    filters = []
    for j in range(trk.num_models):
        kf = kalman.KalmanFilter(dim_x=4, dim_z=2)
        kf.F, kf.Q = trk.F[j].copy(), trk.Q[j].copy()
        kf.H = np.hstack([np.eye(2), np.zeros((2, 2))])
        kf.x, kf.P = x0.copy(), P0.copy()
        filters.append(kf)
    return kalman.IMMEstimator(filters, trk.mu0.copy(), trk.transition.copy())


def test_matches_filterpy_imm_estimator_at_every_step():
    """filterpy's IMMEstimator: predict() mixes with the mixing weights of the last update and
    predicts every KalmanFilter; update(z) updates them, sets mu = cbar * L / sum and recomputes
    the mixing weights and the combined estimate. It has no step for a missed detection
    (update(None) would weight the models by stale innovation covariances), so there the
    reference does what update does with L_j = 1 for every model, with filterpy's own methods:
    mu = cbar / sum(cbar), then _compute_mixing_probabilities and _compute_state_estimate.
    Non-default parameters, 4 worlds x 250 steps, 20 % misses in bursts."""
    tracks = simulate(seed=11, worlds=4, steps=250, miss=0.2)
    assert 0 < (~tracks.seen).sum() < tracks.seen.size
    trk = IMMTracker(4, DT, turn_rate=0.25, accel_noise=0.8, turn_accel_noise=1.5,
                     stay_probability=0.97, init_speed_std=15.0)
    trk.reset(np.arange(4), tracks.z[0], tracks.R[0])
    refs = [_filterpy_imm(trk, trk.x[i], trk.P[i]) for i in range(4)]
    worst = 0.0
    mu_range = [1.0, 0.0]
    for k in range(1, len(tracks.z)):
        trk.step(tracks.z[k], tracks.R[k])
        x, P, mu = trk.x, trk.P, trk.mu
        for i, imm in enumerate(refs):
            imm.predict()
            if tracks.seen[k, i]:
                for f in imm.filters:
                    f.R = tracks.R[k, i].copy()
                imm.update(tracks.z[k, i].copy())
            else:
                imm.mu = imm.cbar / np.sum(imm.cbar)
                imm._compute_mixing_probabilities()
                imm._compute_state_estimate()
            model_x = np.stack([f.x for f in imm.filters])
            model_P = np.stack([f.P for f in imm.filters])
            pairs = ((x[i], imm.x), (P[i], imm.P), (mu[i], imm.mu),
                     (trk.model_x[i], model_x), (trk.model_P[i], model_P))
            for name, (ours, theirs) in zip(("x", "P", "mu", "model_x", "model_P"), pairs,
                                            strict=True):
                # Relative to the array's largest entry (covariances have entries near 0).
                err = np.max(np.abs(ours - theirs)) / np.max(np.abs(theirs))
                worst = max(worst, err)
                assert err < 1e-9, (k, i, name, err)
            mu_range = [min(mu_range[0], imm.mu.min()), max(mu_range[1], imm.mu.max())]
    assert mu_range[0] < 0.05 and mu_range[1] > 0.9  # the models do switch
    print(f"worst relative difference to filterpy {worst:.1e}")  # measured: 1.7e-13


# ------------------------------------------------------------------ 2. batch = alone
def test_batch_equals_single_world_trackers_exactly():
    tracks = simulate(seed=12, worlds=5, steps=120, miss=0.2)
    batch = IMMTracker(5, DT)
    batch.reset(np.arange(5), tracks.z[0], tracks.R[0])
    alone = [IMMTracker(1, DT) for _ in range(5)]
    for i, trk in enumerate(alone):
        trk.reset(np.array([0]), tracks.z[0, i:i + 1], tracks.R[0, i:i + 1])
    for k in range(1, len(tracks.z)):
        if k == 60:  # worlds 1 and 3 restart mid-way (a boolean mask this time)
            mask = np.isin(np.arange(5), [1, 3]) & tracks.seen[k]
            batch.reset(mask, tracks.z[k, mask], tracks.R[k, mask])
            for i in np.flatnonzero(mask):
                alone[i].reset(np.array([0]), tracks.z[k, i:i + 1], tracks.R[k, i:i + 1])
        batch.step(tracks.z[k], tracks.R[k])
        state = batch.state()
        for i, trk in enumerate(alone):
            trk.step(tracks.z[k, i:i + 1], tracks.R[k, i:i + 1])
            for key, value in trk.state().items():
                np.testing.assert_array_equal(state[key][i], value[0], err_msg=key)


def test_state_round_trip_resumes_exactly():
    tracks = simulate(seed=13, worlds=3, steps=60, miss=0.2)
    a, b = IMMTracker(3, DT), IMMTracker(3, DT)
    a.reset(np.arange(3), tracks.z[0], tracks.R[0])
    for k in range(1, 30):
        a.step(tracks.z[k], tracks.R[k])
    b.load_state(a.state())
    for k in range(30, 61):
        a.step(tracks.z[k], tracks.R[k])
        b.step(tracks.z[k], tracks.R[k])
    for key, value in a.state().items():
        np.testing.assert_array_equal(b.state()[key], value)
    with pytest.raises(ValueError, match="shape"):
        IMMTracker(2, DT).load_state(a.state())


def test_missed_detection_coasts_and_grows_the_covariance():
    tracks = simulate(seed=14, worlds=2, steps=40)
    trk = IMMTracker(2, DT)
    trk.reset(np.arange(2), tracks.z[0], tracks.R[0])
    for k in range(1, 30):
        trk.step(tracks.z[k], tracks.R[k])
    x, P, mu = trk.x, trk.P, trk.mu
    z = tracks.z[30].copy()
    z[1] = np.nan
    R = tracks.R[30].copy()
    R[1] = np.nan  # ignored where missed
    trk.step(z, R)
    assert np.isfinite(trk.state()["model_P"]).all()
    np.testing.assert_allclose(trk.mu[1], mu[1] @ trk.transition)
    assert np.trace(trk.P[1, :2, :2]) > np.trace(P[1, :2, :2])
    # Coasting: the combined estimate moves by about v dt.
    np.testing.assert_allclose(trk.x[1, :2], x[1, :2] + DT * x[1, 2:], atol=0.05)
    with pytest.raises(ValueError, match="finite"):
        trk.reset(np.array([0]), z[1:], R[1:])
    with pytest.raises(ValueError, match="finite R"):
        trk.step(tracks.z[31], np.full((2, 2, 2), np.nan))


@pytest.mark.parametrize("bad", [{"num_worlds": 0}, {"dt": 0.0}, {"turn_rate": 0.0},
                                 {"accel_noise": -1.0}, {"stay_probability": 1.0},
                                 {"init_speed_std": 0.0}])
def test_bad_parameters_are_refused(bad):
    params = {"num_worlds": 2, "dt": DT, **bad}
    with pytest.raises(ValueError, match=next(iter(bad)).split("_")[0]):
        IMMTracker(**params)


# ------------------------------------------------------------------ 3. NEES, 4. RMSE
def test_position_nees_is_consistent():
    """Mean position NEES over 300 worlds x steps 20-400, no misses. A consistent filter gives
    chi-square(2) per world and step: the 95 % interval of a mean over 300 independent worlds
    at one step is [1.78, 2.23] (a mean over correlated steps as well varies less). The model
    mismatch (random turn rates in +-0.3 rad/s between the models' 0 and +-0.25, process noise
    on straight segments) leaves the filter slightly conservative: measured 1.74 (validation
    seeds: 1.72), so the interval is widened by a factor 1.2 each way, [1.42, 2.68]. The worst
    per-step mean over the worlds: measured 2.08 (bound 3)."""
    worlds = 300
    tracks = simulate(seed=21, worlds=worlds, steps=400)
    x, P, _ = run(tracks)
    nees = position_nees(tracks, x, P)[WARMUP:]
    lo, hi = 1.78, 2.23  # scipy.stats.chi2.ppf([0.025, 0.975], 2 * 300) / 300
    mean = float(nees.mean())
    assert lo / 1.2 < mean < hi * 1.2, mean
    assert nees.mean(axis=1).max() < 3.0, nees.mean(axis=1).max()


def test_estimate_rmse_beats_the_raw_measurement_with_missed_detections():
    """20 % missed detections in bursts (mean 5 steps), 200 worlds x steps 20-400; the raw
    position is the converted measurement, the last received one held while missed. Measured:
    miss rate 0.197, estimate RMSE 2.43 m, raw 7.73 m (ratio 0.31; other seeds 0.29-0.30);
    without misses 1.70 m against 4.98 m. Coasting keeps the covariance honest: mean position
    NEES 1.75, as without misses."""
    tracks = simulate(seed=22, worlds=200, steps=400, miss=0.2)
    miss_rate = 1.0 - tracks.seen[1:].mean()
    assert 0.17 < miss_rate < 0.23, miss_rate
    x, P, _ = run(tracks)
    truth = tracks.truth[WARMUP:, :, :2]
    est = rmse(x[WARMUP:, :, :2], truth)
    raw = rmse(held_measurement(tracks)[WARMUP:], truth)
    assert est < 0.7 * raw, (est, raw)
    nees = float(position_nees(tracks, x, P)[WARMUP:].mean())
    assert 1.78 / 1.2 < nees < 2.23 * 1.2, nees


# ------------------------------------------------------------------ the defaults' measurement
def _score(sets: list[Tracks], clean: list[Tracks], params: dict[str, float]
           ) -> tuple[float, float, float]:
    """(RMSE with misses, RMSE without, mean position NEES without), steps WARMUP on."""
    def sq_err(tr: Tracks, x: np.ndarray) -> np.ndarray:
        return np.sum((x[WARMUP:, :, :2] - tr.truth[WARMUP:, :, :2]) ** 2, -1)

    miss = [sq_err(tr, run(tr, **params)[0]) for tr in sets]
    sq, nees = [], []
    for tr in clean:
        x, P, _ = run(tr, **params)
        sq.append(sq_err(tr, x))
        nees.append(position_nees(tr, x, P)[WARMUP:])
    return (float(np.sqrt(np.mean(miss))), float(np.sqrt(np.mean(sq))), float(np.mean(nees)))


def tune() -> None:
    """Coordinate search over the tracker's parameters on the validation seeds; prints every
    point as (RMSE with 20 % bursty misses, RMSE without, NEES without, parameters)."""
    sets = [simulate(seed, 100, 400, miss=0.2) for seed in TUNE_SEEDS[:2]]
    clean = [simulate(seed, 100, 400) for seed in TUNE_SEEDS[2:]]
    raw = np.sqrt(np.mean([np.sum((held_measurement(tr)[WARMUP:] - tr.truth[WARMUP:, :, :2])
                                  ** 2, -1) for tr in sets]))
    print(f"raw (held) RMSE with misses {raw:.3f}", flush=True)
    best = {"turn_rate": 0.2, "accel_noise": 0.5, "turn_accel_noise": 1.0,
            "stay_probability": 0.95}
    stages = [
        {"turn_rate": (0.15, 0.2, 0.25, 0.3), "stay_probability": (0.9, 0.95, 0.98)},
        {"accel_noise": (0.25, 0.5, 1.0), "turn_accel_noise": (0.5, 1.0, 2.0)},
        {"turn_rate": (0.15, 0.2, 0.25, 0.3), "stay_probability": (0.8, 0.9, 0.95, 0.98, 0.99)},
    ]
    for stage in stages:
        results = []
        for values in itertools.product(*stage.values()):
            params = {**best, **dict(zip(stage, values, strict=True))}
            score = _score(sets, clean, params)
            results.append((score, params))
            print(f"{score[0]:.3f} {score[1]:.3f} {score[2]:.2f} {params}", flush=True)
        best = min(results, key=lambda r: r[0][0])[1]
        print(f"best so far {best}", flush=True)
    # Off the design point: agile targets (turn rates in +-0.6 rad/s).
    agile = [simulate(seed + 50, 100, 400, miss=0.2, omega_max=0.6) for seed in TUNE_SEEDS[:2]]
    agile_clean = [simulate(seed + 50, 100, 400, omega_max=0.6) for seed in TUNE_SEEDS[2:]]
    for w, qa, qc in ((0.25, 0.25, 0.5), (0.25, 0.5, 1.0), (0.5, 0.5, 1.0)):
        params = {"turn_rate": w, "accel_noise": qa, "turn_accel_noise": qc,
                  "stay_probability": 0.98}
        score = _score(agile, agile_clean, params)
        print(f"agile: {score[0]:.3f} {score[1]:.3f} {score[2]:.2f} {params}", flush=True)


if __name__ == "__main__":
    if sys.argv[1:] == ["tune"]:
        tune()
