"""UAV-steps per second of the team world: the PettingZoo env vs the batched NumPy env.

Baseline: "PettingZoo ParallelEnv" (``uavtrack.multi.parallel_env``, one team world, a dict of
actions per step, reset when its UAVs are done). Batched: ``TeamVectorEnv(W)`` (SameStep
autoreset), random actions (short episodes: many resets), and flown by the team baseline (its
actions computed outside the timing: the long episodes of a training); a step of W worlds x M
UAVs counts as W * M UAV-steps. The target is judged on random actions. Both with
the estimator and the disturbances off (the ``multi`` task's defaults) and the assignment
layer on (``assignment = "hungarian"``, vectorised across worlds). CPU time of this process,
so another job on the machine does not count against it.

Target: 1,024 worlds x 2 UAVs >= 300,000 UAV-steps per second on one core. Exits with status 1
when it fails.

    OMP_NUM_THREADS=1 python benchmarks/team_throughput.py [--seconds 3] [--worlds 1,64,1024]
                                                          [--uavs 2] [--targets 2]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from uavtrack.multi import TeamVectorEnv, parallel_env
from uavtrack.multi.guidance import TeamPursuit

TARGET_WORLDS, TARGET_RATE = 1024, 300_000.0
BASELINE = "PettingZoo ParallelEnv"


def pettingzoo_rate(uavs: int, targets: int, seconds: float) -> float:
    env = parallel_env(num_uavs=uavs, num_targets=targets)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = 0
    start = time.process_time()
    while time.process_time() - start < seconds:
        for _ in range(100):
            if not env.agents:
                env.reset()
            actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            steps += len(actions)
            env.step(actions)
    return steps / (time.process_time() - start)


def batched_rate(worlds: int, uavs: int, targets: int, seconds: float,
                 flown: bool = False) -> float:
    """Random actions; ``flown``: the team baseline's actions, computed outside the timing
    (longer episodes, so fewer resets per step: the steady state of a training)."""
    env = TeamVectorEnv(worlds, num_uavs=uavs, num_targets=targets)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    chunk = rng.uniform(-1, 1, (16, worlds, uavs, 2)).astype(np.float32)
    guide = TeamPursuit(env.config)
    steps, k, spent = 0, 0, 0.0
    while spent < seconds:
        action = guide(obs) if flown else chunk[k % 16]
        start = time.process_time()
        obs, *_ = env.step(action)
        spent += time.process_time() - start
        k += 1
        steps += worlds * uavs
    return steps / spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--worlds", default="1,64,1024")
    parser.add_argument("--uavs", type=int, default=2)
    parser.add_argument("--targets", type=int, default=2)
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.worlds.split(",")]
    print(f"team throughput, {args.uavs} UAVs x {args.targets} targets, CPU time, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, numpy "
          f"{np.__version__}, {platform.processor() or platform.machine()}, load "
          f"{os.getloadavg()[0]:.2f}")
    base = pettingzoo_rate(args.uavs, args.targets, args.seconds)
    print("| env | UAV-steps/s | / baseline |")
    print("|---|---:|---:|")
    print(f"| {BASELINE} (baseline) | {base:,.0f} | 1.0 |")
    ok = True
    for w in sizes:
        flown = batched_rate(w, args.uavs, args.targets, args.seconds, flown=True)
        print(f"| TeamVectorEnv, {w} worlds, flown by the baseline | {flown:,.0f} | "
              f"{flown / base:,.1f} |")
        rate = batched_rate(w, args.uavs, args.targets, args.seconds)
        print(f"| TeamVectorEnv, {w} worlds, random actions | {rate:,.0f} | {rate / base:,.1f} |")
        if w == TARGET_WORLDS and args.uavs == 2:
            verdict = "PASS" if rate >= TARGET_RATE else "FAIL"
            ok &= rate >= TARGET_RATE
            print(f"{verdict}: {w} worlds x 2 UAVs {rate:,.0f} UAV-steps/s (target >= "
                  f"{TARGET_RATE:,.0f})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
