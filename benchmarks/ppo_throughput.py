"""PPO training throughput: env steps per second, training included, ours vs Stable-Baselines3.

- ours: ``PPOTrainer`` (train/on_policy.py), the real loop: K agents x W worlds of one batched
  ``UAVTrackingVectorEnv``, rollouts of ``n_steps``, ``n_epochs`` passes of minibatch updates,
  observation normalisation, episode statistics and metric rows (in memory; the timed window
  writes no checkpoint and runs no evaluation);
- SB3: ``PPO("MlpPolicy")`` on ``make_vec_env("uavtrack/CV-v0", n_envs=W)`` (its default
  ``DummyVecEnv``) wrapped in ``VecNormalize(norm_reward=False)`` (observation normalisation as
  ours), net_arch [64, 64], the same W, n_steps, n_epochs and minibatch size, device cpu.

Both sides are timed over whole iterations (rollout + update) after one untimed warm-up
iteration; rows are measured in interleaved rounds so that load from other processes falls on
all alike. A row's rate: env steps (transitions, all agents) over seconds. Target: ours K=1 >=
10x SB3 at the same W (issue 17). Exit status 1 on a miss (not with --quick).

    python benchmarks/ppo_throughput.py [--worlds 64] [--iterations 3] [--rounds 3] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import torch

import uavtrack
from uavtrack.agents.config import PPOConfig
from uavtrack.config import world_config
from uavtrack.train.on_policy import PPOTrainer
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec

TARGET = 10.0
ENV_ID = "uavtrack/CV-v0"


class _NoBar:
    def update(self, n: int) -> None: ...
    def set_postfix_str(self, s: str, refresh: bool = False) -> None: ...


class Ours:
    def __init__(self, k: int, cfg: PPOConfig, root: Path) -> None:
        self.name, self.k = "ours ppo", k
        settings = TrainSettings(episodes=10**6, seeds=tuple(range(k)), eval_interval=10**12,
                                 checkpoint_interval=10**12, progress=False)
        self.trainer = PPOTrainer(root / f"k{k}", RunSpec.of(world_config("cv"), cfg, settings))
        self.trainer.start()
        self.trainer.loop.advance(_NoBar(), 0.0)  # warm-up

    def run(self, iterations: int) -> tuple[float, float]:
        t = self.trainer
        before = t.step
        start = time.perf_counter()
        for _ in range(iterations):
            t.loop.advance(_NoBar(), 0.0)
        return (t.step - before) * self.k, time.perf_counter() - start


class SB3:
    def __init__(self, cfg: PPOConfig) -> None:
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        self.name, self.k = "SB3 PPO", 1
        env = VecNormalize(make_vec_env(ENV_ID, n_envs=cfg.n_worlds, seed=0), norm_reward=False)
        self.model = PPO("MlpPolicy", env, n_steps=cfg.n_steps, batch_size=cfg.minibatch_size,
                         n_epochs=cfg.n_epochs, policy_kwargs={"net_arch": [64, 64]},
                         device="cpu", seed=0, verbose=0)
        self.per_iteration = cfg.n_worlds * cfg.n_steps
        self.model.learn(self.per_iteration)  # warm-up

    def run(self, iterations: int) -> tuple[float, float]:
        before = self.model.num_timesteps
        start = time.perf_counter()
        self.model.learn(iterations * self.per_iteration, reset_num_timesteps=False)
        return self.model.num_timesteps - before, time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, default=64, help="worlds per agent (64)")
    parser.add_argument("--iterations", type=int, default=3, help="per row and round (3)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (3)")
    parser.add_argument("--agents", default="1,4", help="our K values (1,4)")
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument("--quick", action="store_true", help="1 iteration, 1 round")
    args = parser.parse_args(argv)
    if args.quick:
        args.iterations, args.rounds = 1, 1
    torch.set_num_threads(1)  # the CLI's training default
    torch.backends.mkldnn.enabled = False  # type: ignore[assignment]
    uavtrack.register_envs()
    cfg = PPOConfig(n_worlds=args.worlds)
    load = "/".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"# {ENV_ID}: W = {cfg.n_worlds} worlds per agent, n_steps {cfg.n_steps}, n_epochs "
          f"{cfg.n_epochs}, minibatch {cfg.minibatch_size}; {args.iterations} iteration(s) per "
          f"row in {args.rounds} round(s); torch {torch.__version__}, 1 thread; load average "
          f"{load} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        rows: list[Ours | SB3] = [] if args.skip_sb3 else [SB3(cfg)]
        rows += [Ours(int(k), cfg, Path(tmp)) for k in args.agents.split(",")]
        done = {id(r): [0.0, 0.0] for r in rows}
        for _ in range(args.rounds):
            for r in rows:
                steps, seconds = r.run(args.iterations)
                done[id(r)][0] += steps
                done[id(r)][1] += seconds
    rate = {id(r): done[id(r)][0] / done[id(r)][1] for r in rows}
    base = None if args.skip_sb3 else rate[id(rows[0])]
    print(f"| {'learner':<9} | {'K':>2} | {'W':>5} | {'env steps/s':>11} | {'x SB3 PPO':>9} |")
    print(f"|{'-' * 11}|{'-' * 4}|{'-' * 7}|{'-' * 13}|{'-' * 11}|")
    for r in rows:
        ratio = f"{rate[id(r)] / base:.1f}" if base else "-"
        print(f"| {r.name:<9} | {r.k:>2} | {cfg.n_worlds:>5} | {rate[id(r)]:>11,.0f} | "
              f"{ratio:>9} |")
    ok = True
    if base is not None:
        ours1 = next((rate[id(r)] for r in rows if isinstance(r, Ours) and r.k == 1), None)
        if ours1 is not None:
            ok = ours1 / base >= TARGET
            print(f"{'PASS' if ok else 'FAIL'}: ours ppo K=1 >= {TARGET:g}x SB3 PPO at W = "
                  f"{cfg.n_worlds}: {ours1 / base:.1f}x")
    print(f"# load average {'/'.join(f'{x:.2f}' for x in os.getloadavg())} after the run")
    return 0 if ok or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
