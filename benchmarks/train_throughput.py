"""Training steps per second: our batched learners at K = 1, 4, 16 vs SB3 DDPG / TD3 / SAC.

A training step is one environment step plus one gradient update at batch 128, measured after
``learning_starts`` (the buffers are prefilled, so every timed step really updates):

- ours: ``ActorCritic`` (``SAC`` for the sac rows) with K agents on K worlds of
  ``UAVTrackingVectorEnv(K, "cv", autoreset_mode="SameStep")``, the trainer's
  ``rollout.learning_step`` (act, env step, final_obs fix-up, observe, update) and
  episode_start; K agent-steps per iteration (the trainer's episode statistics and CSV rows are
  left out).
- SB3: ``DDPG`` / ``TD3`` / ``SAC`` on ``gymnasium.make("uavtrack/CV-v0")``, net_arch [64, 64]
  for actor and critic, batch 128, buffer 100,000, train_freq 1, gradient_steps 1, OU noise
  (DDPG) / normal noise 0.1 (TD3) / SB3's SAC defaults otherwise (ent_coef "auto"), device cpu;
  the timed ``model.learn`` call follows a warm-up call (reset_num_timesteps=False) and is
  end-to-end: nothing is subtracted; a step counts once its gradient update has run.

Rows are measured in interleaved rounds (``--rounds``, each row ``--seconds / --rounds`` per
round) so that load from other processes on a shared machine falls on all rows alike; a row's
rate is its steps over its time, summed over the rounds.

Baseline: "SB3 DDPG", measured in the same run. Targets: ours (ddpg) K=1 >= 2.5x and K=16 >= 7x
the baseline in total agent-steps/s; ours (sac) K=1 >= 2.5x and K=16 >= 8x "SB3 SAC" (issue
17). Issue 37 (batching that scales): ours ddpg K=16 >= 8x SB3 DDPG and >= 1.5x the aggregate
agent-steps/s of ours ddpg K=4; ours td3 and sac K=16 >= 6x SB3 TD3 / SAC.

Scaling: ours (``--scaling-algo``, ddpg by default) is also measured at every K of ``--ks``
(default 1, 2, 4, 8, 16, 32), in the same interleaved rounds, and a second table gives the
aggregate and per-agent agent-steps/s per K, relative to K=1. The header names the CPU (model,
AVX2 / AVX-512 flags, cache sizes, from /proc/cpuinfo and sysfs) and torch's threading,
MKL / oneDNN and BLAS settings, so that numbers from different machines can be told apart.

Seed groups (``--grouped``): the group size the trainer would choose on this machine
(uavtrack.train.grouping: measured once and cached, or ``UAVTRACK_GROUP_SIZE``), its measured
update-only rates, and every K of ``--ks`` above it measured again as the trainer would train
it: K worlds, the learner as groups of at most that size (agents/grouped.py), in the same
interleaved rounds; the scaling table shows both.

The matrix-multiply rate of the machine is measured in the same run too (best short window,
in every round): batched float32 products shaped like our layers ((16, 128, 64) x (16, 64, 64),
the "practical ceiling") and one large 1024 x 1024 product ("peak").

Shared machine: with 2 torch threads and other processes busy on the cores, OpenMP's default
spin-waiting makes every parallel op wait for a scheduler slice, and all rows (SB3's too) drop
10-100x; run with ``OMP_WAIT_POLICY=PASSIVE`` in the environment (or ``--threads 1``) there.
The header prints the load average and the policy.

The process exits with status 1 when a target fails (not with --quick); a failure, or
--profile, adds a cProfile of our K=1 and K=16 loops.

    python benchmarks/train_throughput.py [--seconds 5] [--rounds 5] [--quick] [--skip-sb3]
                                          [--threads 2] [--profile] [--ks 1,2,4,8,16,32]
                                          [--scaling-algo ddpg] [--thin-matmul torch]
                                          [--grouped]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

import uavtrack
from uavtrack.agents import LearnerConfig
from uavtrack.agents.grouped import GroupedLearner
from uavtrack.agents.learners import Learner, make_learner
from uavtrack.agents.networks import actor_sizes, critic_sizes
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.rollout import learning_step

TASK, ENV_ID = "cv", "uavtrack/CV-v0"
BATCH, BUFFER, HIDDEN = 128, 100_000, (64, 64)
LEARNING_STARTS = BATCH  # small: the warm-up fills past it, then every step updates
WARMUP_UPDATES, WARMUP_SECONDS = 100, 2.0  # untimed updates after learning_starts, whichever
# ends first (allocator, caches, Adam state; the time cap bounds the run on a loaded machine)
BASELINE = "SB3 DDPG"
TARGETS = {1: 2.5, 16: 7.0}  # K -> minimum ratio of our ddpg agent-steps/s to the baseline's
SAC_TARGETS = {1: 2.5, 16: 8.0}  # the same for ours sac against SB3 SAC
OURS = [("ddpg", 1), ("ddpg", 4), ("ddpg", 16), ("td3", 1), ("td3", 16), ("sac", 1), ("sac", 16)]
KS = (1, 2, 4, 8, 16, 32)  # --ks default: the K of the scaling table
# Issue 37: K=16 against SB3 (algo -> ratio), and ours ddpg K=16 against ours ddpg K=4.
TARGETS_37 = {"ddpg": 8.0, "td3": 6.0, "sac": 6.0}
SCALING_TARGET = (16, 4, 1.5)  # aggregate agent-steps/s of K=16 >= 1.5x that of K=4
LEARNER_OPTIONS: dict[str, object] = {}  # extra LearnerConfig fields of our rows (--thin-matmul)


# --------------------------------------------------------------------------- arithmetic count
def _macs(sizes: Sequence[int]) -> list[int]:
    """Multiply-adds per batch row of each layer of an MLP with layer sizes ``sizes``."""
    return [a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True)]


def flop_per_row(obs_dim: int, act_dim: int, hidden: Sequence[int], algo: str) -> float:
    """Matrix-multiply flop (2 per multiply-add) per batch row of one update, averaged per step.

    Only the products are counted (biases, ReLU, tanh, the loss and Adam are O(P) or O(B*h) and
    left out). Per layer in -> out a forward is 2*in*out per row; a backward is 2*in*out for the
    weight gradient (h^T dz) plus 2*in*out for the input gradient (dz W^T), the latter skipped
    where nobody needs it. With A = actor layers, C = critic layers, c = critics per agent (2 for
    TD3), d = policy delay (2 for TD3):

    critic step, every update:
      target actor forward on s'                    sum_A 2*in*out
      critic forward on (s, a), c copies            c * sum_C 2*in*out
      target critic forward on (s', a'), c copies   c * sum_C 2*in*out
      critic backward, c copies: weight grads       c * sum_C 2*in*out
                                 input grads        c * sum_C[1:] 2*in*out (not of layer 0)
    actor step, every d-th update (so / d per step):
      actor forward on s                            sum_A 2*in*out
      Q1 forward on (s, mu(s))                      sum_C 2*in*out
      Q1 backward to the action (no weight grads)   sum_C[1:] 2*in*out + 2*act_dim*h1
      actor backward: weight grads                  sum_A 2*in*out
                      input grads                   sum_A[1:] 2*in*out

    With 12-64-64-2 / 14-64-64-1 networks this is 95,744 flop per row for DDPG and 110,848 for
    TD3 (the rough "110e3 per row" figure). Acting (one row per step) is not counted: < 0.1%.

    SAC (actor with 2 |A| outputs, twin critics, no delay): the actor forward on s and s' (2 A),
    the critic step as TD3's without the target actor, and every update an actor step through
    both twins: Q forward on (s, a~) and backward to the action (2 copies), actor backward.
    """
    a = _macs(actor_sizes(obs_dim, act_dim, hidden))
    c = _macs(critic_sizes(obs_dim, act_dim, hidden))
    if algo == "sac":
        a2 = _macs(actor_sizes(obs_dim, 2 * act_dim, hidden))
        critic_step = 2 * 2 * sum(a2) + 2 * (3 * 2 * sum(c) + 2 * sum(c[1:]))
        actor_step = (2 * (2 * sum(c) + 2 * sum(c[1:]) + 2 * act_dim * hidden[0])
                      + 2 * sum(a2) + 2 * sum(a2[1:]))
        return critic_step + actor_step
    copies, delay = (2, 2) if algo == "td3" else (1, 1)
    fwd_a, fwd_c = 2 * sum(a), 2 * sum(c)
    critic_step = fwd_a + copies * (2 * fwd_c + fwd_c + 2 * sum(c[1:]))
    actor_step = (fwd_a + fwd_c + (2 * sum(c[1:]) + 2 * act_dim * hidden[0])
                  + fwd_a + 2 * sum(a[1:]))
    return critic_step + actor_step / delay


# --------------------------------------------------------------------------- measurements
class Bench:
    """One row of the table: ``run(seconds)`` trains for about ``seconds`` and returns
    (agent-steps done, seconds taken); rows are measured in interleaved rounds."""

    name: str
    k: int
    algo: str

    def run(self, seconds: float) -> tuple[float, float]:
        raise NotImplementedError


class MatmulBench:
    """GFLOP/s of one float32 product, best window of a round (a ceiling, not an average)."""

    def __init__(self, name: str, fn: Callable[[], object], flop: float) -> None:
        self.name, self.fn, self.flop = name, fn, flop
        self.best = 0.0
        for _ in range(3):
            fn()

    def run(self, seconds: float, windows: int = 10) -> None:
        for _ in range(windows):
            calls, start = 0, time.perf_counter()
            deadline = start + seconds / windows
            while True:
                self.fn()
                calls += 1
                now = time.perf_counter()
                if now >= deadline:
                    break
            self.best = max(self.best, calls * self.flop / (now - start) / 1e9)


def matmul_benches() -> list[MatmulBench]:
    """Our layers' shape (batched, the practical ceiling), then a large square one (peak)."""
    g = torch.Generator().manual_seed(0)
    k, b, h, big = 16, BATCH, HIDDEN[0], 1024
    x, w = torch.randn(k, b, h, generator=g), torch.randn(k, h, h, generator=g)
    out = torch.empty(k, b, h)
    p, q = torch.randn(big, big, generator=g), torch.randn(big, big, generator=g)
    r = torch.empty(big, big)
    return [
        MatmulBench(f"torch.bmm ({k},{b},{h})x({k},{h},{h})",
                    lambda: torch.bmm(x, w, out=out), 2.0 * k * b * h * h),
        MatmulBench(f"torch.mm ({big}x{big})x({big}x{big})",
                    lambda: torch.mm(p, q, out=r), 2.0 * big**3),
    ]


@dataclass
class Loop:
    """Our training loop: ``OffPolicyLoop._iteration`` without the metric bookkeeping."""

    env: UAVTrackingVectorEnv
    learner: Learner | GroupedLearner
    obs: np.ndarray
    active: np.ndarray
    episodes: np.ndarray

    @classmethod
    def make(cls, algo: str, k: int, seed: int = 0, group: int | None = None) -> Loop:
        env = UAVTrackingVectorEnv(num_envs=k, task=TASK, autoreset_mode="SameStep")
        obs_dim = env.single_observation_space.shape[0]
        cfg = LearnerConfig(algo=algo, batch_size=BATCH, buffer_size=BUFFER,
                            learning_starts=LEARNING_STARTS, hidden=HIDDEN,
                            **LEARNER_OPTIONS)  # type: ignore[arg-type]
        seeds = list(range(seed, seed + k))
        learner: Learner | GroupedLearner = (
            make_learner(obs_dim, 2, cfg, seeds, device="cpu") if group is None
            else GroupedLearner(obs_dim, 2, cfg, seeds, group, device="cpu"))
        obs, _ = env.reset(seed=seeds)
        active = np.ones(k, dtype=bool)
        episodes = np.zeros(k, dtype=np.int64)
        learner.episode_start(active, episodes)
        return cls(env, learner, obs, active, episodes)

    def step(self) -> None:
        it = learning_step(self.learner, self.env, self.obs, self.active, 0)  # type: ignore[arg-type]
        done = it.outcome.done
        if done.any():
            self.episodes += done
            self.learner.episode_start(done, self.episodes)
        self.obs = it.obs

    def warm_up(self) -> None:
        """Fill the buffers past learning_starts (no updates yet), then a few untimed updates."""
        for _ in range(LEARNING_STARTS + 1):
            self.step()
        assert self.learner.ready().all(), "warm-up did not reach learning_starts"
        deadline = time.perf_counter() + WARMUP_SECONDS
        for _ in range(WARMUP_UPDATES):
            self.step()
            if time.perf_counter() >= deadline:
                break


class OursBench(Bench):
    """Our learner: K agents on K worlds; agent-steps = iterations * K. With ``group``: the
    learner as groups of at most that many agents (the trainer's seed groups)."""

    def __init__(self, algo: str, k: int, group: int | None = None) -> None:
        self.name, self.k, self.algo, self.group = f"ours {algo}", k, algo, group
        if group is not None:
            self.name += f" /{group}"
        self.loop = Loop.make(algo, k, group=group)
        self.loop.warm_up()

    def run(self, seconds: float) -> tuple[float, float]:
        loop = self.loop
        updates0 = loop.learner.n_updates.copy()
        iters = 0
        start = time.perf_counter()
        deadline = start + seconds
        while True:
            loop.step()
            iters += 1
            now = time.perf_counter()
            if now >= deadline:
                break
        assert np.all(loop.learner.n_updates - updates0 == iters), "a timed step did not update"
        return iters * self.k, now - start


def _deadline(seconds: float) -> object:
    """An SB3 callback that stops ``learn`` ``seconds`` after the call started training."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Deadline(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.deadline = float("inf")

        def _on_training_start(self) -> None:
            self.deadline = time.perf_counter() + seconds

        def _on_step(self) -> bool:
            return time.perf_counter() < self.deadline

    return Deadline()


class SB3Bench(Bench):
    """SB3 DDPG / TD3 / SAC on one gymnasium.make env; a step counts once its gradient update
    ran.

    Each round is one ``model.learn`` call (reset_num_timesteps=False) stopped by a callback
    after ``seconds``; the call is timed end to end.
    """

    def __init__(self, algo: str, seed: int = 0) -> None:
        from stable_baselines3 import DDPG, SAC, TD3
        from stable_baselines3.common.noise import (
            NormalActionNoise,
            OrnsteinUhlenbeckActionNoise,
        )

        self.name, self.k, self.algo = f"SB3 {algo.upper()}", 1, algo
        self.env = gym.make(ENV_ID)
        zeros, ones = np.zeros(2), np.ones(2)
        cls, noise = {"ddpg": (DDPG, OrnsteinUhlenbeckActionNoise(zeros, 0.2 * ones)),
                      "td3": (TD3, NormalActionNoise(zeros, 0.1 * ones)),
                      "sac": (SAC, None)}[algo]
        self.model = cls("MlpPolicy", self.env, buffer_size=BUFFER,
                         learning_starts=LEARNING_STARTS, batch_size=BATCH, train_freq=1,
                         gradient_steps=1, action_noise=noise,
                         policy_kwargs={"net_arch": list(HIDDEN)}, device="cpu", seed=seed,
                         verbose=0)
        self.model.learn(total_timesteps=LEARNING_STARTS + 1)  # prefill: random actions
        self.model.learn(total_timesteps=WARMUP_UPDATES, callback=_deadline(WARMUP_SECONDS),
                         reset_num_timesteps=False)
        assert self.model._n_updates > 0, "SB3 warm-up did not reach learning_starts"

    def run(self, seconds: float) -> tuple[float, float]:
        model = self.model
        updates0 = model._n_updates
        start = time.perf_counter()
        model.learn(total_timesteps=10**9, callback=_deadline(seconds), reset_num_timesteps=False)
        elapsed = time.perf_counter() - start
        # The stopping step's update is skipped by learn(): count completed updates only.
        return model._n_updates - updates0, elapsed


# --------------------------------------------------------------------------- profile
PHASES = [  # (label, file suffix, function name) of the cumulative times reported
    ("loop step (total)", "train_throughput.py", "step"),
    ("  learner.act", ("actor_critic.py", "sac.py"), "act"),
    ("    noise.sample", "noise.py", "sample"),
    ("  env.step", "vector_env.py", "step"),
    ("  learner.observe (replay add)", "actor_critic.py", "observe"),
    ("  learner.update", ("actor_critic.py", "sac.py"), "update"),
    ("    replay sample", "replay.py", "sample"),
    ("    forward_keep (all nets)", "networks.py", "forward_keep"),
    ("    backward (all nets)", "networks.py", "backward"),
    ("    BatchedAdam.step", "optim.py", "step"),
    ("    TD3 smoothing", "actor_critic.py", "_smooth"),
    ("  learner.episode_start", "actor_critic.py", "episode_start"),
]


def profile_loop(algo: str, k: int, seconds: float, top: int = 18) -> str:
    """cProfile of our loop for about ``seconds``: a phase table, then the top functions."""
    loop = Loop.make(algo, k)
    loop.warm_up()
    profiler = cProfile.Profile()
    steps, deadline = 0, time.perf_counter() + seconds
    profiler.enable()
    while time.perf_counter() < deadline:
        loop.step()
        steps += 1
    profiler.disable()
    stats = pstats.Stats(profiler)
    cum: dict[str, float] = {}
    for (path, _, name), (_, _, _, ct, _) in stats.stats.items():  # type: ignore[attr-defined]
        for label, suffix, fn in PHASES:
            if name == fn and path.endswith(suffix):
                cum[label] = cum.get(label, 0.0) + ct
    total = cum.get(PHASES[0][0], 0.0)
    lines = [f"## cProfile, ours {algo} K={k}, {steps} steps (the profiler inflates "
             "Python-heavy parts)",
             f"| {'phase (cumulative time)':<32} | {'us/step':>8} | {'share':>6} |",
             f"|{'-' * 34}|{'-' * 10}|{'-' * 8}|"]
    for label, _, _ in PHASES:
        if label in cum:
            lines.append(f"| {label:<32} | {cum[label] / steps * 1e6:>8.1f} | "
                         f"{cum[label] / max(total, 1e-12):>6.1%} |")
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(top)
    body = out.getvalue()
    body = body[body.find("   ncalls"):] if "   ncalls" in body else body
    return "\n".join(lines) + "\n\n" + body


# --------------------------------------------------------------------------- machine
CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx512_bf16",
             "amx_tile")  # the ones that decide which matmul kernels can run


def cpu_info() -> tuple[str, list[str]]:
    """(CPU model name, which of ``CPU_FLAGS`` it has) from /proc/cpuinfo ("unknown", [] off
    Linux)."""
    model, flags = "unknown", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and model == "unknown":
                    model = value.strip()
                elif key == "flags" and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    return model, [f for f in CPU_FLAGS if f in flags]


def cache_sizes() -> str:
    """Cache sizes of CPU 0 from sysfs, e.g. "L1d 48K, L1i 32K, L2 1024K, L3 32768K"."""
    root = "/sys/devices/system/cpu/cpu0/cache"
    parts = []
    try:
        for entry in sorted(os.listdir(root)):
            if not entry.startswith("index"):
                continue
            base = os.path.join(root, entry)
            with open(os.path.join(base, "level")) as f:
                level = f.read().strip()
            with open(os.path.join(base, "type")) as f:
                kind = f.read().strip()
            with open(os.path.join(base, "size")) as f:
                size = f.read().strip()
            suffix = {"Data": "d", "Instruction": "i"}.get(kind, "")
            parts.append(f"L{level}{suffix} {size}")
    except OSError:
        return "unknown"
    return ", ".join(parts) or "unknown"


def torch_settings() -> str:
    """torch's threading, CPU kernel capability, MKL / oneDNN and BLAS settings in one line."""
    info = torch.__config__.parallel_info()
    backend = next((ln.split(":", 1)[1].strip() for ln in info.splitlines()
                    if ln.startswith("ATen parallel backend")), "unknown")
    config = torch.__config__.show()
    blas = next((part.split("=", 1)[1] for part in config.replace(",", " ").split()
                 if part.startswith("BLAS_INFO=")), "unknown")
    try:
        np_blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]
    except Exception:  # numpy's config layout is not a stable API
        np_blas = "unknown"
    return (f"threads {torch.get_num_threads()} (interop {torch.get_num_interop_threads()}), "
            f"parallel backend {backend}, CPU capability "
            f"{torch.backends.cpu.get_cpu_capability()}, BLAS {blas} (MKL available "
            f"{torch.backends.mkl.is_available()}), oneDNN available "
            f"{torch.backends.mkldnn.is_available()} enabled {torch.backends.mkldnn.enabled}; "
            f"numpy BLAS {np_blas}")


# --------------------------------------------------------------------------- seed groups
def seed_group(algo: str, obs_dim: int) -> int:
    """The group size the trainer chooses for ``algo`` here (printed with its measurement;
    ``UAVTRACK_GROUP_SIZE=off``: no K is grouped)."""
    from uavtrack.train import grouping

    forced = grouping.override()
    if forced is not None:
        print(f"# seed groups: {grouping.ENV_VAR} = {forced or 'off'}")
        return forced or 10**9
    size = grouping.group_size(algo, HIDDEN, BATCH, "cpu", obs_dim)
    key = grouping.cache_key(algo, HIDDEN, BATCH, "cpu", obs_dim)
    entry = grouping._read_cache().get(key, {})
    rates = ", ".join(f"K={k} {float(r):,.0f}" for k, r in
                      sorted((int(k), r) for k, r in (entry.get("rates") or {}).items()))
    print(f"# seed groups (uavtrack.train.grouping, {grouping.cache_path()}, measured "
          f"{entry.get('measured', '?')}): group size {size}; synthetic update-only "
          f"agent-updates per CPU second: {rates}")
    return size


# --------------------------------------------------------------------------- main
def _load() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0,
                        help="timed seconds per row, split over the rounds (default 5)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="interleaved rounds: every row gets seconds/rounds per round, so "
                             "load from other processes hits all rows alike (default 5)")
    parser.add_argument("--quick", action="store_true",
                        help="fast smoke run (0.5 s per row, 1 round; exit 0 on a miss)")
    parser.add_argument("--skip-sb3", action="store_true", help="leave out the SB3 rows")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads (2)")
    parser.add_argument("--profile", action="store_true",
                        help="also cProfile our K=1 and K=16 loops (done anyway on a miss)")
    parser.add_argument("--ks", default=",".join(map(str, KS)),
                        help="comma-separated K of the scaling table (default 1,2,4,8,16,32; "
                             "'' for none)")
    parser.add_argument("--scaling-algo", default="ddpg", choices=("ddpg", "td3", "sac"),
                        help="the learner of the scaling table (default ddpg)")
    parser.add_argument("--thin-matmul", default="torch", choices=("torch", "numpy"),
                        help="LearnerConfig.thin_matmul of our rows (default torch)")
    parser.add_argument("--grouped", action="store_true",
                        help="also the trainer's seed groups: the group size it chooses here "
                             "and every K of --ks above it trained as such groups")
    args = parser.parse_args(argv)
    try:
        args.ks = sorted({int(k) for k in args.ks.split(",") if k.strip()})
    except ValueError:
        parser.error(f"--ks must be comma-separated integers, got {args.ks!r}")
    if any(k < 1 for k in args.ks):
        parser.error("--ks must be >= 1")
    if args.quick:
        args.seconds, args.rounds = 0.5, 1
    if args.seconds <= 0:
        parser.error("--seconds must be > 0")
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    if args.threads < 1:
        parser.error("--threads must be >= 1")
    return args


def _sb3_version(skip: bool) -> str | None:
    """stable-baselines3's version, or None (with a note) when it is skipped or missing."""
    if skip:
        return None
    try:
        import stable_baselines3
    except ImportError:
        print("# note: stable-baselines3 is not installed: its rows (and the ratios and "
              "targets, which need the SB3 DDPG baseline) are skipped")
        return None
    return str(stable_baselines3.__version__)


def _measure(benches: list[Bench], matmuls: list[MatmulBench], seconds: float,
             rounds: int) -> dict[int, float]:
    """Every row's rate over interleaved rounds, keyed by id(bench)."""
    done = {id(b): [0.0, 0.0] for b in benches}
    for _ in range(rounds):
        for m in matmuls:
            m.run(min(0.5, seconds) / rounds)
        for b in benches:
            steps, elapsed = b.run(seconds / rounds)
            done[id(b)][0] += steps
            done[id(b)][1] += elapsed
    return {id(b): done[id(b)][0] / done[id(b)][1] for b in benches}


def _check_targets(benches: list[Bench], rate: dict[int, float], algo: str,
                   targets: dict[int, float]) -> bool:
    """PASS/FAIL lines for ours ``algo`` against SB3's (``BASELINE`` for ddpg)."""
    ok = True
    ours_rate = {(b.algo, b.k): rate[id(b)] for b in benches
                 if isinstance(b, OursBench) and b.group is None}
    name = BASELINE if algo == "ddpg" else f"SB3 {algo.upper()}"
    base = next((rate[id(b)] for b in benches if b.name == name), None)
    for k, target in targets.items():
        what = f"ours {algo} K={k} >= {target:g}x {name} in agent-steps/s"
        if base is None or (algo, k) not in ours_rate:
            print(f"SKIP: {what} (not measured)")
            continue
        ratio = ours_rate[algo, k] / base
        passed = ratio >= target
        ok &= passed
        print(f"{'PASS' if passed else 'FAIL'}: {what}: {ratio:.2f}x (batch {BATCH}, "
              f"{torch.get_num_threads()} threads)")
    return ok


def scaling_table(benches: list[Bench], rate: dict[int, float], algo: str) -> str:
    """Aggregate and per-agent agent-steps/s of ours ``algo`` at every measured K."""
    ours = sorted((b.k, rate[id(b)]) for b in benches
                  if isinstance(b, OursBench) and b.algo == algo and b.group is None)
    grouped = {b.k: (b.group, rate[id(b)]) for b in benches
               if isinstance(b, OursBench) and b.algo == algo and b.group is not None}
    if not ours:
        return f"# scaling of ours {algo}: not measured"
    k1 = dict(ours).get(1)
    lines = [f"## scaling of ours {algo} (one process, {torch.get_num_threads()} torch "
             "thread(s)): aggregate = K x per-agent",
             f"| {'K':>3} | {'aggregate agent-steps/s':>23} | {'per agent':>9} | "
             f"{'aggregate / K=1':>15} | {'per agent / K=1':>15} |",
             f"|{'-' * 5}|{'-' * 25}|{'-' * 11}|{'-' * 17}|{'-' * 17}|"]
    for k, r in ours:
        rel = f"{r / k1:.2f}" if k1 else "-"
        per = f"{r / k / k1:.2f}" if k1 else "-"
        lines.append(f"| {k:>3} | {r:>23,.0f} | {r / k:>9,.0f} | {rel:>15} | {per:>15} |")
        if k in grouped:
            g, rg = grouped[k]
            rel = f"{rg / k1:.2f}" if k1 else "-"
            per = f"{rg / k / k1:.2f}" if k1 else "-"
            lines.append(f"| {f'{k}/{g}':>3} | {rg:>23,.0f} | {rg / k:>9,.0f} | {rel:>15} | "
                         f"{per:>15} |")
    if grouped:
        lines.append("(K/G: the K agents as groups of at most G, as the trainer trains them)")
    return "\n".join(lines)


def _check_scaling(benches: list[Bench], rate: dict[int, float]) -> bool:
    """PASS/FAIL of ours ddpg K=16 against ours ddpg K=4 in aggregate agent-steps/s."""
    big, small, target = SCALING_TARGET
    got = {b.k: rate[id(b)] for b in benches
           if isinstance(b, OursBench) and b.algo == "ddpg" and b.group is None}
    what = f"ours ddpg K={big} >= {target:g}x ours ddpg K={small} in aggregate agent-steps/s"
    if big not in got or small not in got:
        print(f"SKIP: {what} (not measured)")
        return True
    ratio = got[big] / got[small]
    print(f"{'PASS' if ratio >= target else 'FAIL'}: {what}: {ratio:.2f}x")
    return ratio >= target


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    seconds, rounds = args.seconds, args.rounds
    # The training settings of the CLI (oneDNN off), for all rows. OMP_WAIT_POLICY is left to
    # the caller: on an idle machine PASSIVE made every row ~3x slower (measured), on a loaded
    # one the default spin-waiting made multi-threaded rows 10-100x slower.
    wait_policy = os.environ.get("OMP_WAIT_POLICY", "not set")
    from uavtrack.options import set_threads

    set_threads(args.threads)
    if args.thin_matmul != "torch":
        LEARNER_OPTIONS["thin_matmul"] = args.thin_matmul
    sb3_version = _sb3_version(args.skip_sb3)
    skip_sb3 = sb3_version is None
    uavtrack.register_envs()
    obs_dim = UAVTrackingVectorEnv(1, task=TASK).single_observation_space.shape[0]
    flops = {algo: flop_per_row(obs_dim, 2, HIDDEN, algo) for algo in ("ddpg", "td3", "sac")}

    print(f"# {ENV_ID}, {seconds:g} s per row in {rounds} interleaved round(s), batch {BATCH}, "
          f"buffer {BUFFER:,}, hidden {list(HIDDEN)}, learning_starts {LEARNING_STARTS} + "
          f"<= {WARMUP_UPDATES} untimed updates")
    print(f"# torch {torch.__version__}, torch.get_num_threads() = {torch.get_num_threads()}, "
          f"numpy {np.__version__}, gymnasium {gym.__version__}, stable-baselines3 "
          f"{sb3_version or 'skipped'}")
    print(f"# training settings of the CLI (uavtrack.options.set_threads): "
          f"torch.backends.mkldnn.enabled = {torch.backends.mkldnn.enabled}")
    model, flags = cpu_info()
    print(f"# CPU {model}; flags {' '.join(flags) or 'none of ' + '/'.join(CPU_FLAGS)} "
          f"(AVX2 {'yes' if 'avx2' in flags else 'no'}, AVX-512 "
          f"{'yes' if 'avx512f' in flags else 'no'}); caches (per core unless shared) "
          f"{cache_sizes()}")
    print(f"# torch: {torch_settings()}")
    print(f"# ours: LearnerConfig.thin_matmul = {args.thin_matmul!r}")
    print(f"# load average {_load()} on {os.cpu_count()} cores before the run; "
          f"OMP_WAIT_POLICY {wait_policy}")
    busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if args.threads > 1 and busy > 1.0 and wait_policy.lower() != "passive":
        print("# warning: other processes are running. With several torch threads and OpenMP's "
              "default spin-waiting, every parallel op can stall for a scheduler slice: "
              "numbers may be 10-100x low. OMP_WAIT_POLICY=PASSIVE (set before the run) or "
              "--threads 1 avoids it.")
    print("# matmul flop per batch row per update (flop_per_row): "
          + ", ".join(f"{a} {f:,.0f}" for a, f in flops.items()))

    t0 = time.perf_counter()
    benches: list[Bench] = []
    if not skip_sb3:
        benches += [SB3Bench("ddpg"), SB3Bench("td3"), SB3Bench("sac")]
    rows = list(OURS) + [(args.scaling_algo, k) for k in args.ks]
    rows = sorted(set(rows), key=lambda r: (["ddpg", "td3", "sac"].index(r[0]), r[1]))
    benches += [OursBench(algo, k) for algo, k in rows]
    if args.grouped:
        group = seed_group(args.scaling_algo, obs_dim)
        benches += [OursBench(args.scaling_algo, k, group) for k in args.ks if k > group]
    matmuls = matmul_benches()
    print(f"# set-up and warm-up: {time.perf_counter() - t0:.1f} s")
    rate = _measure(benches, matmuls, seconds, rounds)
    ceiling, peak = (m.best for m in matmuls)
    print(f"# matrix-multiply rate (best window): {matmuls[0].name}: {ceiling:.1f} GFLOP/s "
          f"(practical ceiling); {matmuls[1].name}: {peak:.1f} GFLOP/s (peak)")

    base = next((rate[id(b)] for b in benches if b.name == BASELINE), None)
    print(f"| {'learner':<10} | {'K':>3} | {'batch':>5} | {'agent-steps/s':>13} | "
          f"{'x ' + BASELINE:>11} | {'GFLOP/s':>7} | {'% ceiling':>9} | {'% peak':>6} |")
    print(f"|{'-' * 12}|{'-' * 5}|{'-' * 7}|{'-' * 15}|{'-' * 13}|{'-' * 9}|{'-' * 11}|"
          f"{'-' * 8}|")
    for b in benches:
        r = rate[id(b)]
        gflops = r * BATCH * flops[b.algo] / 1e9
        ratio = f"{r / base:.2f}" if base else "-"
        print(f"| {b.name:<10} | {b.k:>3} | {BATCH:>5} | {r:>13,.0f} | {ratio:>11} | "
              f"{gflops:>7.2f} | {gflops / ceiling:>9.1%} | {gflops / peak:>6.1%} |")

    print(scaling_table(benches, rate, args.scaling_algo))

    ok_ddpg = _check_targets(benches, rate, "ddpg", TARGETS)
    ok_sac = _check_targets(benches, rate, "sac", SAC_TARGETS)
    print("# issue 37 (seed batching that scales):")
    ok_37 = all([_check_targets(benches, rate, algo, {16: target})
                 for algo, target in TARGETS_37.items()])
    ok_37 &= _check_scaling(benches, rate)
    ok = ok_ddpg and ok_sac and ok_37
    for algo, passed in (("ddpg", ok_ddpg), ("sac", ok_sac)):
        if args.profile or (not passed and not args.quick):
            for k in (1, 16):
                print()
                print(profile_loop(algo, k, min(seconds, 5.0)))
    print(f"# total {time.perf_counter() - t0:.0f} s, load average {_load()} after the run")
    return 0 if ok or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
