"""Environment steps per second: one env through ``gymnasium.make`` vs the batched NumPy env.

Baseline: "single env via gymnasium.make" (the registered id, with Gymnasium's TimeLimit,
OrderEnforcing and PassiveEnvChecker wrappers), random actions, reset when an episode ends.
Batched: ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point",
autoreset_mode="SameStep")``, random actions; a batched step counts as N env steps.

Target: batched N=1024 >= 50x the single env. The process exits with status 1 when it fails.

    python benchmarks/env_throughput.py [--seconds 3] [--task obstacles] [--sizes 1,64,1024]
                                        [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time

import gymnasium as gym
import numpy as np

import uavtrack

TARGET_N, TARGET_RATIO = 1024, 50.0
BASELINE = "single env via gymnasium.make"


def env_id(task: str) -> str:
    if task in uavtrack.ENV_IDS:
        return uavtrack.ENV_IDS[task]
    if task in uavtrack.ENV_IDS.values():
        return task
    raise SystemExit(f"unknown task {task!r}; choose one of {sorted(uavtrack.ENV_IDS)} or an id")


def single_env_rate(eid: str, seconds: float, seed: int = 0) -> float:
    """Env steps per second of one env made by gymnasium.make."""
    env = gym.make(eid)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    chunk = rng.uniform(-1.0, 1.0, (4096, 2)).astype(np.float32)
    steps, k = 0, 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        for _ in range(256):
            _, _, terminated, truncated, _ = env.step(chunk[k])
            k = (k + 1) % len(chunk)
            if terminated or truncated:
                env.reset()
        steps += 256
        now = time.perf_counter()
        if now >= deadline:
            break
    env.close()
    return steps / (now - start)


def make_batched(eid: str, n: int, seed: int = 0):
    env = gym.make_vec(eid, num_envs=n, vectorization_mode="vector_entry_point",
                       autoreset_mode="SameStep")
    env.reset(seed=seed)
    return env


def batched_rate(eid: str, n: int, seconds: float, seed: int = 0) -> float:
    """Env steps per second (N per batched step) of the batched env."""
    env = make_batched(eid, n, seed)
    rng = np.random.default_rng(seed)
    for _ in range(10):  # warm-up, and let episodes desynchronise a little
        env.step(rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32))
    steps = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        env.step(rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32))
        steps += 1
        now = time.perf_counter()
        if now >= deadline:
            break
    env.close()
    return steps * n / (now - start)


def profile_batched(eid: str, n: int, steps: int = 300, top: int = 20) -> str:
    env = make_batched(eid, n)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, 1.0, (steps, n, 2)).astype(np.float32)
    profiler = cProfile.Profile()
    profiler.enable()
    for a in actions:
        env.step(a)
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement [s]")
    parser.add_argument("--task", default="obstacles",
                        help="cv, maneuver, obstacles (default) or a registered id")
    parser.add_argument("--sizes", default="1,64,1024", help="batch sizes, comma-separated")
    parser.add_argument("--profile", action="store_true",
                        help=f"also cProfile the batched step at N={TARGET_N}")
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error("--seconds must be > 0")
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if TARGET_N not in sizes:
        sizes.append(TARGET_N)
    eid = env_id(args.task)

    print(f"# {eid}, {args.seconds:g} s per measurement, numpy {np.__version__}, "
          f"gymnasium {gym.__version__}")
    base = single_env_rate(eid, args.seconds)
    rows = [(BASELINE, "-", base)]
    rates = {}
    for n in sizes:
        rates[n] = batched_rate(eid, n, args.seconds)
        rows.append(("batched make_vec (SameStep)", str(n), rates[n]))

    print(f"| {'env':<30} | {'N':>5} | {'steps/s':>12} | {'x single':>8} |")
    print(f"|{'-' * 32}|{'-' * 7}|{'-' * 14}|{'-' * 10}|")
    for name, n, rate in rows:
        print(f"| {name:<30} | {n:>5} | {rate:>12,.0f} | {rate / base:>8.1f} |")
    ratio = rates[TARGET_N] / base
    ok = ratio >= TARGET_RATIO
    print(f"{'PASS' if ok else 'FAIL'}: batched N={TARGET_N} is {ratio:.1f}x the {BASELINE} "
          f"(target >= {TARGET_RATIO:g}x)")
    if args.profile or not ok:
        print(f"\n# cProfile of the batched step, N={TARGET_N} (by own time)")
        print(profile_batched(eid, TARGET_N))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
