"""Steps per second of the 3D environment (PyFlyt) next to the 2D one, and where the 3D time goes.

Both are one env through ``gymnasium.make`` (``uavtrack/Flight3D-v0`` and the same task in 2D,
``uavtrack/ManeuverObstacles-v0``), the same stream of random actions, reset when an episode
ends (the resets count: rebuilding a 3D scene is part of the cost). Then a second 3D run
with timers around the parts splits its time:

- physics: ``Aviary.step`` (PyFlyt's aerodynamics and motor models in Python, pybullet's
  ``stepSimulation``; 12 of them per world step: 120 Hz control, 240 Hz physics);
- ray casts: pybullet's ``rayTestBatch`` (7 beams, one call per world step);
- scene rebuild: ``FlightWorld._build_scene`` at each reset (pybullet reset, URDF load,
  cylinders);
- autopilot: ``Autopilot.control`` (ours, 12 calls per world step);
- the rest: ours too (the 2D world's target, reward, observation; the glue in
  ``FlightWorld``; Gymnasium's wrappers).

Needs the flight extra (make test-flight builds .venv-flight):

    .venv-flight/bin/python benchmarks/flight3d_throughput.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import uavtrack  # noqa: F401  (registers the ids)
from uavtrack.env.flight3d import require_flight

ID_2D, ID_3D = "uavtrack/ManeuverObstacles-v0", "uavtrack/Flight3D-v0"


def rate(env_id: str, seconds: float, seed: int = 0) -> tuple[float, int]:
    """(env steps per second, episodes begun) of one env made by gymnasium.make."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    chunk = np.random.default_rng(seed).uniform(-1.0, 1.0, (4096, 2)).astype(np.float32)
    steps, episodes = 0, 1
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(16):
            _, _, terminated, truncated, _ = env.step(chunk[steps % len(chunk)])
            steps += 1
            if terminated or truncated:
                env.reset()
                episodes += 1
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed, episodes


def timed(name: str, totals: dict[str, float], fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[name] += time.perf_counter() - t0

    return wrapper


def shares(seconds: float) -> tuple[dict[str, float], float, int]:
    """Seconds spent in each part during a 3D run of about ``seconds``, the total, steps."""
    import pybullet
    from PyFlyt.core import Aviary

    from uavtrack.env.autopilot import Autopilot
    from uavtrack.env.flight3d import FlightWorld

    totals: dict[str, float] = defaultdict(float)
    patched = {(Aviary, "step"): Aviary.step, (Autopilot, "control"): Autopilot.control,
               (FlightWorld, "_build_scene"): FlightWorld._build_scene}
    Aviary.step = timed("physics", totals, Aviary.step)
    Autopilot.control = timed("autopilot", totals, Autopilot.control)
    FlightWorld._build_scene = timed("scene rebuild", totals, FlightWorld._build_scene)
    # BulletClient reaches pybullet's functions through __getattr__; a class attribute wins.
    Aviary.rayTestBatch = timed(  # type: ignore[attr-defined]
        "ray casts", totals,
        lambda self, *a, **k: pybullet.rayTestBatch(*a, physicsClientId=self._client, **k))
    try:
        start = time.perf_counter()
        steps_per_s, _ = rate(ID_3D, seconds)
        total = time.perf_counter() - start
    finally:
        for (cls, name), fn in patched.items():
            setattr(cls, name, fn)
        del Aviary.rayTestBatch  # type: ignore[attr-defined]
    return dict(totals), total, round(steps_per_s * total)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per measurement")
    args = parser.parse_args()
    require_flight("benchmarks/flight3d_throughput.py")
    rate(ID_3D, 1.0)  # warm up: numba compiles PyFlyt's aerodynamics on first use
    r2, e2 = rate(ID_2D, args.seconds)
    r3, e3 = rate(ID_3D, args.seconds)
    print(f"{'env (one, via gymnasium.make)':34} {'steps/s':>10} {'episodes':>9}")
    print(f"{'2D ' + ID_2D:34} {r2:10.0f} {e2:9d}")
    print(f"{'3D ' + ID_3D:34} {r3:10.1f} {e3:9d}")
    print(f"the 2D env is {r2 / r3:.0f}x faster; one 400-step 3D episode takes about "
          f"{400 / r3:.1f} s")
    parts, total, steps = shares(args.seconds)
    parts["the rest (ours)"] = total - sum(parts.values())
    parts["ours in all (autopilot + rest)"] = parts["autopilot"] + parts["the rest (ours)"]
    print(f"\nwhere the 3D time goes ({steps} steps in {total:.1f} s, with timers):")
    print(f"  {'part':32} {'share':>7} {'us/step':>9}")
    for name, seconds in parts.items():
        print(f"  {name:32} {100 * seconds / total:6.1f}% {1e6 * seconds / steps:9.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
