"""How well the 2D world's actuator models predict the 3D airframe's response to a policy.

A policy (default ``pretrained:flight``) flies the final task in 3D (``FlightWorld``, its own
observation mode, validation seeds); every world step gives the airframe's heading rate and
change of airspeed. The same command sequences are then run through the 2D world's actuator
model (docs/model.md §8: dead time ``actuator_delay``, first-order lag ``actuator_lag``,
``brake_max``; the functions of ``env/disturbances.py``), and each model's per-step error
against the 3D response is printed as an rms over all steps, next to two named baselines in
the same run: no model (the 2D world's default, the command at once) and the shipped condition
set "airframe" (lag 0.4 s, brake 1.5 m/s^2). A grid search gives the best-fitting dead time and
lag. Steps after a collision are left out.

Needs the flight extra (make test-flight builds .venv-flight):

    .venv-flight/bin/python benchmarks/flight3d_response.py [--policy pretrained:flight]
        [--episodes 4] [--first-seed 2000100]
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from uavtrack.config import WorldConfig, conditions, world_config
from uavtrack.env.disturbances import first_order_lag, lag_alpha
from uavtrack.env.dynamics import HEADING, SPEED, wrap_angle
from uavtrack.env.flight3d import FlightWorld, require_flight
from uavtrack.evaluation import evaluate, test_seeds
from uavtrack.policies.load import load_policy
from uavtrack.policies.saved import tested_world_fields

DELAYS = (0, 1, 2, 3)  # steps of dead time
LAGS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)  # s
BRAKES = (1.0, 1.5, 2.0, 3.0)  # m/s^2


def fly(policy_path: str, episodes: int, first_seed: int
        ) -> tuple[WorldConfig, list[np.ndarray], list[np.ndarray]]:
    """Per episode and agent: the commands (T, 2) in physical units and the 3D response (T, 2):
    [change of airspeed / dt, change of heading / dt], up to the episode's end."""
    policy = load_policy(policy_path)
    cfg = world_config("obstacles", **tested_world_fields(policy))  # as `evaluate` flies it
    k = policy.num_agents
    sent: list[np.ndarray] = []

    def recording(obs: np.ndarray) -> np.ndarray:
        action = np.clip(np.asarray(policy(obs)), -1.0, 1.0)
        sent.append(action.reshape(-1, 2) * [cfg.a_max, cfg.omega_max])
        return action

    worlds: list[FlightWorld] = []

    def make_world(c: WorldConfig, n: int) -> FlightWorld:
        worlds.append(FlightWorld(c, n))
        return worlds[-1]

    try:
        result = evaluate(recording, cfg, k, test_seeds(episodes, first_seed), record=True,
                          make_world=make_world)
    finally:
        for world in worlds:
            world.close()
    assert result.trajectories is not None
    uav = result.trajectories["uav"].reshape(k * episodes, -1, 4)
    lengths = result.trajectories["length"].reshape(-1)
    collided = result.metrics["collided"].reshape(-1) > 0
    commands, responses = [], []
    for i, n in enumerate(lengths.tolist()):
        n -= int(collided[i])  # the step into a cylinder is not flight
        commands.append(np.array([a[i] for a in sent[:n]]))
        responses.append(np.column_stack([
            np.diff(uav[i, : n + 1, SPEED]) / cfg.dt,
            wrap_angle(np.diff(uav[i, : n + 1, HEADING])) / cfg.dt]))
    return cfg, commands, responses


def predicted(command: np.ndarray, dt: float, delay: int, lag: float, floor: float | None
              ) -> np.ndarray:
    """The 2D world's response to one command sequence (T,): delayed, floored, lagged."""
    q = np.concatenate([np.zeros(delay), command])[: len(command)]
    if floor is not None:
        q = np.maximum(q, -floor)
    alpha, state, out = lag_alpha(dt, lag), np.zeros(1), np.empty(len(q))
    for t, c in enumerate(q):
        state = first_order_lag(state, np.array([c]), np.array([alpha]))
        out[t] = state[0]
    return out


def rms(commands: list[np.ndarray], responses: list[np.ndarray], column: int, dt: float,
        delay: int, lag: float, floor: float | None = None) -> float:
    err = np.concatenate([predicted(c[:, column], dt, delay, lag, floor) - r[:, column]
                          for c, r in zip(commands, responses, strict=True)])
    return float(np.sqrt(np.mean(err**2)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="pretrained:flight")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per agent (4)")
    parser.add_argument("--first-seed", type=int, default=2_000_100,
                        help="first episode seed (2000100: validation seeds)")
    args = parser.parse_args(argv)
    require_flight("benchmarks/flight3d_response.py")
    t0 = time.perf_counter()
    cfg, commands, responses = fly(args.policy, args.episodes, args.first_seed)
    steps = sum(len(c) for c in commands)
    airframe = conditions("airframe")
    lag_a, brake_a = float(airframe["actuator_lag"]), float(airframe["brake_max"])
    dt = cfg.dt
    both = np.concatenate(responses)
    print(f"# {args.policy}: {len(commands)} episodes in 3D, {steps} steps "
          f"({time.perf_counter() - t0:.0f} s); rms of the response itself: heading rate "
          f"{np.sqrt(np.mean(both[:, 1] ** 2)):.3f} rad/s, acceleration "
          f"{np.sqrt(np.mean(both[:, 0] ** 2)):.3f} m/s^2")
    print("| 2D model | heading-rate rms error [rad/s] | acceleration rms error [m/s^2] |")
    print("|---|---|---|")
    rows = {"none (the command at once)": (0, 0.0, None),
            f"\"airframe\" (lag {lag_a:g} s, brake {brake_a:g})": (0, lag_a, brake_a),
            f"\"airframe\" + dead time {2 * dt:g} s": (2, lag_a, brake_a)}
    for name, (delay, lag, brake) in rows.items():
        print(f"| {name} | {rms(commands, responses, 1, dt, delay, lag):.3f} | "
              f"{rms(commands, responses, 0, dt, delay, lag, brake):.3f} |")
    turn = min((rms(commands, responses, 1, dt, d, lag), d, lag)
               for d, lag in itertools.product(DELAYS, LAGS))
    speed = min((rms(commands, responses, 0, dt, d, lag, b), d, lag, b)
                for d, lag, b in itertools.product(DELAYS, LAGS, BRAKES))
    print(f"| best fit, heading: dead time {turn[1] * dt:g} s, lag {turn[2]:g} s | "
          f"{turn[0]:.3f} | |")
    print(f"| best fit, speed: dead time {speed[1] * dt:g} s, lag {speed[2]:g} s, brake "
          f"{speed[3]:g} | | {speed[0]:.3f} |")
    # What no lag model explains: the error where the turn command has been steady for 1 s.
    hold = round(1.0 / dt)
    err, n = 0.0, 0
    for c, r in zip(commands, responses, strict=True):
        u = c[:, 1]
        steady = np.array([t >= hold and np.ptp(u[t - hold:t + 1]) < 0.02 * cfg.omega_max
                           for t in range(len(u))], dtype=bool)
        e = predicted(u, dt, turn[1], turn[2], None)[steady] - r[steady, 1]
        err, n = err + float(np.sum(e**2)), n + int(steady.sum())
    if n:
        print(f"# steps whose turn command was steady for {hold * dt:g} s: {n}; the best "
              f"heading fit's rms error there {np.sqrt(err / n):.3f} rad/s (the airframe's "
              "own oscillation in a held turn)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
