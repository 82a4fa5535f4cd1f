"""SB3 PPO training steps per second: the batched world through the SB3 adapter vs DummyVecEnv.

Rows, at each number of worlds N (``--sizes``, default 8 and 64):

- baseline "DummyVecEnv": SB3's ``make_vec_env(id, N)``: N single environments
  (``gymnasium.make``, Monitor-wrapped) stepped one after the other in Python.
- "adapter": ``uavtrack.integrations.sb3.make_vec_env(id, N)``: one NumPy ``TrackingWorld`` for
  the N worlds behind an SB3 ``VecEnv`` (SameStep autoreset, VecMonitor).

PPO("MlpPolicy") with SB3's default hyperparameters (batch 64, 10 epochs, [64, 64], ...) except
``n_steps = --iteration // N`` (2048 // N by default: one iteration collects 2048 steps, like the
default n_steps=2048 of one env, and then trains on them), device cpu, ``--threads`` torch
threads (1 by default). One untimed warm-up iteration per row, then ``--rounds`` interleaved
rounds of one ``learn`` iteration per row (each row in turn, so load from other processes on a
shared machine falls on all rows alike); a row's rate is its steps over its time, summed over
the rounds. "learn steps/s" is end to end (collection + PPO updates: nothing subtracted);
"rollout steps/s" times only the collection phase (from on_rollout_start to on_rollout_end:
policy forward passes, environment steps, rollout buffer), where the two environments differ.
The ratios are against "DummyVecEnv" at the same N, measured in the same run.

    python benchmarks/sb3_vec_env.py [--sizes 8,64] [--rounds 3] [--iteration 2048]
                                     [--task obstacles] [--threads 1] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

BASELINE = "DummyVecEnv"


def _rollout_timer() -> Any:
    """An SB3 callback summing the seconds spent collecting rollouts (in ``.seconds``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class RolloutTimer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.seconds = 0.0
            self._t0 = 0.0

        def _on_rollout_start(self) -> None:
            self._t0 = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.seconds += time.perf_counter() - self._t0

        def _on_step(self) -> bool:
            return True

    return RolloutTimer()


class Row:
    """One row: a PPO model on one VecEnv; ``run()`` does one learn iteration and returns
    (steps, learn seconds, rollout seconds)."""

    def __init__(self, name: str, n: int, env_id: str, iteration: int, seed: int = 0) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

        from uavtrack.integrations.sb3 import make_vec_env

        self.name, self.n = name, n
        if name == BASELINE:
            env = sb3_make_vec_env(env_id, n, seed=seed, env_kwargs={"render_mode": None})
        else:
            env = make_vec_env(env_id, n, seed=seed)
        self.steps = (iteration // n) * n
        self.model = PPO("MlpPolicy", env, n_steps=iteration // n, seed=seed, device="cpu")
        self.timer = _rollout_timer()
        self.model.learn(self.steps, callback=self.timer)  # warm-up, untimed
        self.timer.seconds = 0.0

    def run(self) -> tuple[int, float, float]:
        before = self.timer.seconds
        t0 = time.perf_counter()
        self.model.learn(self.steps, callback=self.timer, reset_num_timesteps=False)
        return self.steps, time.perf_counter() - t0, self.timer.seconds - before


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="8,64", help="numbers of worlds, comma-separated")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved timed rounds")
    parser.add_argument("--iteration", type=int, default=2048,
                        help="steps per PPO iteration (n_steps = this // N)")
    parser.add_argument("--task", default="obstacles", help="task name or registered id")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: 1 round, iteration 256")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.iteration = 1, 256
    args.sizes = [int(s) for s in args.sizes.split(",")]
    if args.rounds < 1 or args.threads < 1 or min(args.sizes) < 1:
        parser.error("--rounds, --threads and --sizes must be >= 1")
    if any(args.iteration // n < 2 for n in args.sizes):
        parser.error("--iteration must be at least 2 x the largest size")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    try:
        import stable_baselines3
    except ImportError:
        print("stable-baselines3 is not installed: pip install stable-baselines3")
        return 1
    import uavtrack

    env_id = uavtrack.ENV_IDS.get(args.task, args.task)
    torch.set_num_threads(args.threads)
    load = " ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    print(f"# PPO(MlpPolicy) on {env_id}, SB3 defaults except n_steps = {args.iteration} // N, "
          f"device cpu, {torch.get_num_threads()} torch thread(s); {args.rounds} interleaved "
          f"round(s) of one iteration per row after one warm-up iteration")
    print(f"# stable-baselines3 {stable_baselines3.__version__}, torch {torch.__version__}, "
          f"numpy {np.__version__}, gymnasium {gym.__version__}; load average {load} on "
          f"{os.cpu_count()} cores before the run (a shared machine: compare ratios, not rates)")
    t0 = time.perf_counter()
    rows = [Row(name, n, env_id, args.iteration)
            for n in args.sizes for name in (BASELINE, "adapter")]
    print(f"# set-up and warm-up: {time.perf_counter() - t0:.1f} s")
    totals = {id(r): [0, 0.0, 0.0] for r in rows}
    for _ in range(args.rounds):
        for r in rows:
            for j, v in enumerate(r.run()):
                totals[id(r)][j] += v
    print(f"| {'VecEnv':<11} | {'N':>4} | {'n_steps':>7} | {'learn steps/s':>13} | "
          f"{'x ' + BASELINE:>13} | {'rollout steps/s':>15} | {'x ' + BASELINE:>13} |")
    print(f"|{'-' * 13}|{'-' * 6}|{'-' * 9}|{'-' * 15}|{'-' * 15}|{'-' * 17}|{'-' * 15}|")
    base: dict[int, tuple[float, float]] = {}
    for r in rows:
        steps, learn_s, rollout_s = totals[id(r)]
        learn, rollout = steps / learn_s, steps / rollout_s
        if r.name == BASELINE:
            base[r.n] = (learn, rollout)
        bl, br = base[r.n]
        print(f"| {r.name:<11} | {r.n:>4} | {r.steps // r.n:>7} | {learn:>13,.0f} | "
              f"{learn / bl:>12.2f}x | {rollout:>15,.0f} | {rollout / br:>12.2f}x |")
    print(f"# total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
