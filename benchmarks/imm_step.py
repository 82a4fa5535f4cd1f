"""Microseconds per IMMTracker.step: the original step (uavtrack.estimation.imm_reference)
against the current one, which computes the same floats (tests/estimation/test_imm_fast.py).

Each size runs the two trackers on the same range/bearing measurements (20 % missed
detections, as in the field preset), alternating rounds of ``--steps`` steps and keeping each
tracker's fastest round, so a shared machine disturbs both alike. Run single-threaded:

    OMP_NUM_THREADS=1 python benchmarks/imm_step.py [--sizes 1,5,16,256,1500] [--rounds 7]
                                                    [--steps 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from uavtrack.estimation import IMMTracker, polar_to_cartesian
from uavtrack.estimation.imm_reference import ReferenceIMMTracker


def measurements(n: int, steps: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(steps + 1, n, 2) positions and (steps + 1, n, 2, 2) covariances of targets at 20-150 m,
    NaN rows where missed (step 0 always seen)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1)[:, None] * 0.1
    dist = rng.uniform(20.0, 150.0, n) + 0.0 * t
    bearing = rng.uniform(-np.pi, np.pi, n) + 0.05 * t + rng.normal(0.0, 0.035, dist.shape)
    dist = np.where(rng.random(dist.shape) < 0.2, np.nan, dist + rng.normal(0.0, 3.0, dist.shape))
    dist[0] = np.nan_to_num(dist[0], nan=50.0)
    uav = 2.0 * t[..., None] + rng.normal(0.0, 1.5, (steps + 1, n, 2))
    return polar_to_cartesian(uav, np.zeros_like(dist), dist, bearing, 3.0, 0.035, 1.5)


def time_round(trk: IMMTracker, z: np.ndarray, R: np.ndarray) -> float:
    """Seconds per step over the steps 1.. of z, from a reset at step 0."""
    trk.reset(np.arange(trk.n), z[0], R[0])
    start = time.process_time()
    for k in range(1, len(z)):
        trk.step(z[k], R[k])
    return (time.process_time() - start) / (len(z) - 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1,5,16,256,1500")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    print(f"{'N':>6} {'reference us':>13} {'current us':>11} {'speed-up':>9}")
    for n in (int(s) for s in args.sizes.split(",")):
        steps = max(10, min(args.steps, 100_000 // n))
        z, R = measurements(n, steps)
        best = {"reference": np.inf, "current": np.inf}
        trackers = {"reference": ReferenceIMMTracker(n, 0.1), "current": IMMTracker(n, 0.1)}
        for _ in range(args.rounds):
            for name, trk in trackers.items():
                best[name] = min(best[name], time_round(trk, z, R))
        ref, cur = best["reference"] * 1e6, best["current"] * 1e6
        print(f"{n:>6} {ref:>13.1f} {cur:>11.1f} {ref / cur:>8.2f}x", flush=True)


if __name__ == "__main__":
    main()
