"""Time to a good policy: wall-clock seconds until a final-task policy first reaches the quality.

Quality (issue 17): on 100 validation episodes of the final task (``validation_seeds(100)``,
disjoint from the test seeds), success >= 0.95, tracking ratio >= 0.85, collisions <= 0.02.

Jobs, each one process with one torch thread, ``--workers`` (default 2: one per core) at a
time, so every job shares the machine with one other job:

- ours, one job per learner (``--learners``): all ``--seeds`` batched in one learner, trained
  from scratch on the final task; "curriculum" is MN-DDPG after the shipped curriculum's
  pre-training stages N1 and N2 (presets/curriculum.toml), whose training time is counted;
- SB3 (``--sb3``), one job per learner and seed: SAC on one env, PPO on SB3's default
  ``make_vec_env`` with ``--sb3-ppo-envs`` envs (8), both with SB3 defaults except net_arch
  [64, 64]; DDPG/TD3 on request with the settings of benchmarks/train_throughput.py.

The clock counts training only: every ``--check`` seconds of it the policy is validated
(deterministic actions) with the clock stopped, the same for both sides; an agent that
reaches the quality stops learning, a job stops when all its seeds have or at ``--budget``
seconds. A seed's time is its own job's clock: for ours that clock is shared by all the
batched seeds, for SB3 each seed has its own process (a core to itself), which favours SB3.
Per learner: the median over the seeds (not reached if more than half never reach it within
the budget), and the ratio of each SB3 learner's median to its uavtrack counterpart's; where
SB3's median is not reached but ours is, the ratio's lower bound budget / ours (SB3's median
seed needs more than the budget).
Goals: some uavtrack learner under 300 s from scratch; each uavtrack learner >= 3x faster than
its SB3 counterpart.

Each finished job is written to ``--out``/jobs/<job>.json, so a killed run continues with
``--resume`` (finished jobs are kept; an interrupted job starts again). The summary goes to
``--out``/summary.json and summary.md.

    python benchmarks/time_to_quality.py [--budget 600] [--seeds 0-4] [--check 10]
        [--learners ddpg,mn-ddpg,td3,sac,ppo,curriculum] [--sb3 sac,ppo] [--workers 2]
        [--out runs/time_to_quality] [--resume] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

QUALITY = {"success": 0.95, "tracking_ratio": 0.85, "collided": 0.02}
VALIDATION_EPISODES = 100
TASK, ENV_ID = "obstacles", "uavtrack/ManeuverObstacles-v0"
OURS = ("ddpg", "mn-ddpg", "td3", "sac", "ppo", "curriculum")
SB3 = ("sac", "ppo", "ddpg", "td3")
COUNTERPART = {"sac": "sac", "ppo": "ppo", "ddpg": "ddpg", "td3": "td3"}
GOAL_SECONDS, GOAL_RATIO = 300.0, 3.0


def meets_quality(means: dict[str, np.ndarray]) -> np.ndarray:
    """(K,) bool: the validation means reach every quality threshold."""
    return ((means["success"] >= QUALITY["success"])
            & (means["tracking_ratio"] >= QUALITY["tracking_ratio"])
            & (means["collided"] <= QUALITY["collided"]))


class Clock:
    """Training seconds with validation excluded, and when to validate next."""

    def __init__(self, check: float) -> None:
        self.check, self.seconds, self.next_check = check, 0.0, check
        self._t0 = time.perf_counter()

    def tick(self) -> bool:
        """Add the time since the last tick; True when a validation is due."""
        now = time.perf_counter()
        self.seconds += now - self._t0
        self._t0 = now
        return self.seconds >= self.next_check

    def validated(self) -> None:
        """A validation just ran: its time does not count."""
        self.next_check += self.check
        self._t0 = time.perf_counter()


@dataclasses.dataclass
class Record:
    """What a job found, one entry per seed."""

    seeds: list[int]
    reached_s: list[float | None]
    env_steps: list[int | None]
    best: list[dict[str, float]]
    """Per seed, the validation means of the check with the most tracking among those that
    met success and collisions (else the last check)."""
    checks: int = 0
    seconds: float = 0.0
    pretrain_s: float = 0.0

    @classmethod
    def empty(cls, seeds: Sequence[int]) -> Record:
        return cls(list(seeds), [None] * len(seeds), [None] * len(seeds), [{}] * len(seeds))

    def validated(self, means: dict[str, np.ndarray], clock: Clock, steps: Sequence[int],
                  learning: np.ndarray) -> np.ndarray:
        """Record one validation of the agents in ``learning``; returns who reached it now."""
        self.checks += 1
        ok = meets_quality(means) & learning
        for i in np.flatnonzero(learning):
            row = {m: float(means[m][i]) for m in ("success", "tracking_ratio", "collided")}
            prev = self.best[i]
            if not prev or _rank(row) >= _rank(prev):
                self.best[i] = row
            if ok[i]:
                self.reached_s[i] = round(self.pretrain_s + clock.seconds, 2)
                self.env_steps[i] = int(steps[i])
        return ok


def _rank(row: dict[str, float]) -> tuple[bool, float]:
    return (row["success"] >= QUALITY["success"] and row["collided"] <= QUALITY["collided"],
            row["tracking_ratio"])


# ------------------------------------------------------------------------ ours
def _world() -> Any:
    from uavtrack.config import world_config

    return world_config(TASK)


def _validate(policy: Callable[[np.ndarray], np.ndarray], k: int) -> dict[str, np.ndarray]:
    from uavtrack.evaluation import evaluate, validation_seeds

    return evaluate(policy, _world(), k, validation_seeds(VALIDATION_EPISODES)).agent_means()


def run_ours(algo: str, seeds: Sequence[int], budget: float, check: float, out: Path,
             init: Any = None, pretrain_s: float = 0.0) -> Record:
    """Our learner (all seeds batched) in the trainer ``uavtrack train`` runs (a run directory
    under ``out``, no periodic evaluation or checkpoint), until every agent reaches the quality
    or the budget ends; an agent that reaches it stops learning."""
    import shutil

    from uavtrack.agents.config import LearnerConfig
    from uavtrack.train.on_policy import PPOTrainer
    from uavtrack.train.run import _progress
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.spec import RunSpec
    from uavtrack.train.trainer import trainer_class

    shutil.rmtree(out, ignore_errors=True)  # an interrupted job starts again
    cfg = LearnerConfig(algo=algo)
    never = 10**12
    settings = TrainSettings(episodes=100_000, seeds=tuple(seeds), eval_interval=never,
                             checkpoint_interval=never, eval_episodes=1, progress=False)
    trainer = trainer_class(cfg)(out, RunSpec.of(_world(), cfg, settings), init=init)
    trainer.start()
    bar, t0 = _progress(0, 0, False), time.perf_counter()
    record = Record.empty(seeds)
    record.pretrain_s = pretrain_s
    clock = Clock(check)
    # The trainer's own loop step: a rollout and its update (PPO), or one env step with its
    # gradient step (200 of them between looks at the clock).
    steps_per_look = 1 if isinstance(trainer, PPOTrainer) else 200
    while trainer.active.any() and clock.seconds < budget:
        for _ in range(steps_per_look):
            trainer._advance(bar, t0)
        if clock.tick():
            learning = trainer.active.copy()
            steps = np.full(len(seeds), trainer.step)
            means = _validate(trainer.learner.policy_numpy, len(seeds))
            trainer.active &= ~record.validated(means, clock, steps, learning)
            clock.validated()
    record.seconds = round(clock.seconds, 2)
    return record


def run_curriculum(seeds: Sequence[int], budget: float, check: float, out: Path) -> Record:
    """MN-DDPG on the final task after the shipped curriculum's N1 and N2 (their training
    seconds, as the trainer counts them, are added to the time and to the budget)."""
    import csv

    from uavtrack.train import curriculum as cur
    from uavtrack.train.transfer import stage_sources

    full = cur.load_curriculum(cur.preset_path("curriculum"), seeds=list(seeds))
    pre = dataclasses.replace(full, stages=full.stages[:-1])
    dirs = cur.run_curriculum(pre, out, progress=False, log=lambda *_: None)
    pretrain = 0.0
    for stage_dir in dirs.values():
        with open(stage_dir / "metrics.csv", newline="") as f:
            pretrain += max(float(r["wall_time"]) for r in csv.DictReader(f))
    init, _ = stage_sources(dirs[pre.stages[-1].name], ())
    return run_ours(full.stages[-1].algo, seeds, budget - pretrain, check, out / "final-timed",
                    init=init, pretrain_s=round(pretrain, 2))


# ------------------------------------------------------------------------ SB3
def run_sb3(algo: str, seed: int, budget: float, check: float, ppo_envs: int) -> Record:
    """One SB3 model on the gymnasium env, validated with the same batched evaluation."""
    import gymnasium as gym
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    import uavtrack  # noqa: F401  (registers the gymnasium ids)

    kwargs: dict[str, Any] = {"policy_kwargs": {"net_arch": [64, 64]}, "seed": seed,
                              "device": "cpu", "verbose": 0}
    if algo == "ppo":
        env: Any = make_vec_env(ENV_ID, n_envs=ppo_envs, seed=seed)
    else:
        env = gym.make(ENV_ID)
    if algo in ("ddpg", "td3"):  # as benchmarks/train_throughput.py
        noise = (OrnsteinUhlenbeckActionNoise(np.zeros(2), 0.2 * np.ones(2)) if algo == "ddpg"
                 else NormalActionNoise(np.zeros(2), 0.1 * np.ones(2)))
        kwargs.update(batch_size=128, buffer_size=100_000, action_noise=noise)
    model = getattr(sb3, algo.upper())("MlpPolicy", env, **kwargs)
    record = Record.empty([seed])
    clock = Clock(check)

    def policy(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(obs.reshape(-1, obs.shape[-1]), deterministic=True)
        return action.reshape(1, -1, 2)

    class Quality(BaseCallback):
        def _on_step(self) -> bool:
            if clock.tick():
                reached = record.validated(_validate(policy, 1), clock, [self.num_timesteps],
                                           np.ones(1, dtype=bool))
                clock.validated()
                if reached[0]:
                    return False
            return clock.seconds < budget

    model.learn(total_timesteps=10**9, callback=Quality())
    record.seconds = round(clock.seconds, 2)
    return record


# ------------------------------------------------------------------------ driver
def _job(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one job in a fresh process with one thread; returns its record as a dict."""
    import torch

    torch.set_num_threads(1)
    side, algo, seeds = spec["side"], spec["algo"], spec["seeds"]
    budget, check = spec["budget"], spec["check"]
    t0 = time.perf_counter()
    if side == "sb3":
        rec = run_sb3(algo, seeds[0], budget, check, spec["ppo_envs"])
    elif algo == "curriculum":
        rec = run_curriculum(seeds, budget, check, Path(spec["out"]) / "curriculum-pretrain")
    else:
        rec = run_ours(algo, seeds, budget, check, Path(spec["out"]) / f"ours-{algo}")
    result = {**spec, **dataclasses.asdict(rec), "wall_s": round(time.perf_counter() - t0, 1)}
    from uavtrack.storage.files import atomic_write_json

    atomic_write_json(Path(spec["out"]) / "jobs" / f"{spec['name']}.json", result)
    return result


def _specs(args: argparse.Namespace) -> list[dict[str, Any]]:
    base = {"budget": args.budget, "check": args.check, "out": str(args.out),
            "ppo_envs": args.sb3_ppo_envs}
    specs = [{**base, "name": f"ours-{a}", "side": "ours", "algo": a, "seeds": args.seeds}
             for a in args.learners]
    specs += [{**base, "name": f"sb3-{a}-seed{s}", "side": "sb3", "algo": a, "seeds": [s]}
              for a in args.sb3 for s in args.seeds]
    return specs


def _median_time(times: Sequence[float | None]) -> float | None:
    """The median seed's time; None when it never reached the quality (more than half did not)."""
    m = float(np.median([np.inf if t is None else t for t in times]))
    return m if np.isfinite(m) else None


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per learner and side: seeds reached, median time, per-seed times; the goals."""
    rows: dict[str, dict[str, Any]] = {}
    for r in results:
        key = f"{r['side']} {r['algo']}"
        row = rows.setdefault(key, {"side": r["side"], "algo": r["algo"], "seeds": [],
                                    "reached_s": [], "env_steps": [], "best": [],
                                    "pretrain_s": r["pretrain_s"], "job_wall_s": []})
        for name in ("seeds", "reached_s", "env_steps", "best"):
            row[name] += r[name]
        row["job_wall_s"].append(r["wall_s"])
    for row in rows.values():
        row["median_s"] = _median_time(row["reached_s"])
        row["n_reached"] = sum(t is not None for t in row["reached_s"])
    ratios, at_least = {}, {}
    for key, row in rows.items():
        if row["side"] != "sb3":
            continue
        ours = rows.get(f"ours {COUNTERPART[row['algo']]}")
        if ours is None:
            continue
        ratios[row["algo"]] = (None if ours["median_s"] is None or row["median_s"] is None
                               else round(row["median_s"] / ours["median_s"], 2))
        if ours["median_s"] is not None and row["median_s"] is None:
            # SB3's median seed had not reached the quality after the whole budget: its time
            # exceeds the budget, so the ratio exceeds budget / ours.
            budget = min(r["budget"] for r in results if f"{r['side']} {r['algo']}" == key)
            at_least[row["algo"]] = round(budget / ours["median_s"], 2)
    fastest = min((r["median_s"] for r in rows.values()
                   if r["side"] == "ours" and r["algo"] != "curriculum"
                   and r["median_s"] is not None), default=None)
    return {"quality": QUALITY, "validation_episodes": VALIDATION_EPISODES, "rows": rows,
            "sb3_over_ours": ratios, "sb3_over_ours_at_least": at_least,
            "fastest_ours_from_scratch_s": fastest,
            "goal_under_300s": fastest is not None and fastest < GOAL_SECONDS}


def markdown(summary: dict[str, Any], header: str) -> str:
    lines = [header, "", "| learner | seeds reached | median s | per-seed s | env steps | "
             "best validation (success / tracking / collisions) |", "|---|---|---|---|---|---|"]
    for row in summary["rows"].values():
        med = "not reached" if row["median_s"] is None else f"{row['median_s']:.0f}"
        times = ", ".join("-" if t is None else f"{t:.0f}" for t in row["reached_s"])
        steps = ", ".join("-" if s is None else str(s) for s in row["env_steps"])
        best = "; ".join(f"{b['success']:.2f}/{b['tracking_ratio']:.3f}/{b['collided']:.2f}"
                         for b in row["best"] if b)
        pre = f" (incl. {row['pretrain_s']:.0f} s pre-training)" if row["pretrain_s"] else ""
        lines.append(f"| {row['side']} {row['algo']}{pre} | {row['n_reached']}/"
                     f"{len(row['seeds'])} | {med} | {times} | {steps} | {best} |")
    bound = summary.get("sb3_over_ours_at_least", {})

    def ratio(algo: str, v: float | None) -> str:
        if v is not None:
            return f"{v:.2f}x"
        return f"> {bound[algo]:.2f}x (SB3 not reached by the median)" if algo in bound else "n/a"

    lines += ["", "SB3 median / ours median: " + (", ".join(
        f"{a}: {ratio(a, v)}" for a, v in summary["sb3_over_ours"].items())
        or "none measured"),
        f"Fastest uavtrack learner from scratch: {summary['fastest_ours_from_scratch_s']} s "
        f"(goal < {GOAL_SECONDS:.0f} s: {'met' if summary['goal_under_300s'] else 'not met'})"]
    return "\n".join(lines) + "\n"


def _seed_list(text: str) -> list[int]:
    if "-" in text:
        lo, hi = (int(x) for x in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",")]


def _names(allowed: Sequence[str]) -> Callable[[str], list[str]]:
    def parse(text: str) -> list[str]:
        names = [x for x in text.split(",") if x]
        bad = [x for x in names if x not in allowed]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {bad}; choose from {list(allowed)}")
        return names
    return parse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget", type=float, default=600.0, help="training seconds per job")
    p.add_argument("--check", type=float, default=10.0, help="training seconds between checks")
    p.add_argument("--seeds", type=_seed_list, default=[0, 1, 2, 3, 4])
    p.add_argument("--learners", type=_names(OURS), default=list(OURS))
    p.add_argument("--sb3", type=_names(SB3), default=["sac", "ppo"])
    p.add_argument("--sb3-ppo-envs", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("runs/time_to_quality"))
    p.add_argument("--resume", action="store_true", help="keep the finished jobs in --out")
    p.add_argument("--quick", action="store_true", help="smoke run: 20 s budget, 2 seeds")
    args = p.parse_args(argv)
    if args.quick:
        args.budget, args.check, args.seeds = 20.0, 5.0, args.seeds[:2]
    os.environ["OMP_NUM_THREADS"] = "1"  # inherited by the spawned jobs
    specs = _specs(args)
    done = {}
    if args.resume:
        for spec in specs:
            path = args.out / "jobs" / f"{spec['name']}.json"
            if path.exists():
                done[spec["name"]] = json.loads(path.read_text())
    elif (args.out / "jobs").exists() and any((args.out / "jobs").iterdir()):
        print(f"{args.out} holds an earlier run: pass --resume or another --out", file=sys.stderr)
        return 2
    todo = [s for s in specs if s["name"] not in done]
    earlier = len(done)
    (args.out / "jobs").mkdir(parents=True, exist_ok=True)
    print(f"time to quality: {len(todo)} jobs ({len(done)} done earlier), {args.workers} at a "
          f"time, budget {args.budget:.0f} s, seeds {args.seeds}, load {os.getloadavg()[0]:.1f}",
          flush=True)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
        for result in pool.imap_unordered(_job, todo):
            done[result["name"]] = result
            print(f"  {result['name']}: reached {result['reached_s']} "
                  f"(job {result['wall_s']:.0f} s)", flush=True)
    summary = summarize([done[s["name"]] for s in specs])
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    summary["command"] = shlex.join(["python", "benchmarks/time_to_quality.py", *sys.argv[1:]])
    from uavtrack.storage.files import atomic_write_json, atomic_write_text

    summary["jobs"] = {"run": len(todo), "finished_earlier": earlier}
    atomic_write_json(args.out / "summary.json", summary)
    ran = f"{summary['wall_s']:.0f} s for {len(todo)} jobs" + (
        f", {earlier} finished earlier (their times: job_wall_s)" if earlier else "")
    text = markdown(summary, f"Time to quality ({summary['command']}; {ran})")
    atomic_write_text(args.out / "summary.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
