"""Experiment E7, sim-to-sim transfer (docs/model.md §9): the 2D curriculum's final policy in
the 3D flight simulator, zero-shot and fine-tuned there, against pursuit guidance flown through
the same autopilot and a policy trained in 3D from scratch with the same budget; and the 2D
policy trained for the airframe (``presets/flight.toml``: the robust preset in a 2D world that
brakes, responds and touches like the fixed-wing), zero-shot and fine-tuned with little
exploration.

Every policy flies the same test episodes (seeds 1,000,000+) of the final task in 3D:
``num_seeds`` agents (pursuit: one) x ``TEST_EPISODES`` (the 2D experiments fly 200; a 3D
episode costs about a thousand times a batched 2D one). The fine-tuned and the scratch runs are
ordinary 3D training runs (``uavtrack train --flight3d``), their last weights delivered (a
validation set in 3D would cost more than the training). Writes ``table.csv`` / ``table.md``
(mean and 95% bootstrap CI across seeds, pursuit across episodes), ``e7.json`` (every number,
the budgets, the wall times) and ``trajectory.png`` (test seed 1,000,000 in 3D, with distance,
speed and altitude against time).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.config import LearnerConfig, MNDDPGConfig
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import WorldConfig, world_config
from uavtrack.evaluation import Policy, test_seeds
from uavtrack.experiments.common import across_agents, ci_csv, ci_summary, format_ci
from uavtrack.experiments.runs import ensure_curriculum, scaled_preset
from uavtrack.plots import save_figure
from uavtrack.policies.load import load_policy
from uavtrack.storage.files import atomic_write_json, atomic_write_text, read_json
from uavtrack.train.curriculum import run_curriculum
from uavtrack.train.entry import plan_run
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunOrigin, RunSpec

TEST_EPISODES = 50
FINE_TUNE_EPISODES = 60
EVAL_EPISODES = 5  # the periodic evaluation during 3D training (every 10,000 env steps)
METRICS = ("success", "tracking_ratio", "collided", "lost", "return")
FIGURE_SEED = 1_000_000
COLORS = ("tab:blue", "tab:green", "tab:brown", "tab:purple")  # first: _draw_3d's UAV
AIRFRAME = "2D policy for the airframe"
LOW_NOISE = MNDDPGConfig(noise="gaussian", gauss_sigma0_sq=0.01, gauss_delta=0.0,
                         actor_lr=3e-5)
"""Fine-tuning a policy that already flies the airframe: constant Gaussian noise of std 0.1, no
OU noise, a third of the actor's learning rate (docs/results/e7/fine_tune_low_noise.toml)."""


def e7(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    """Train what is missing (the 2D curriculum, the 3D runs), fly every policy in 3D, write
    the table, the figure and the JSON."""
    from uavtrack.env.flight3d import FlightConfig, require_flight
    from uavtrack.flight_evaluation import evaluate_flight

    require_flight("E7")
    t0 = time.perf_counter()
    curriculum, directory = ensure_curriculum(out.parent, num_seeds, scale, progress)
    source = directory / curriculum.stages[-1].name
    matched = scaled_preset("flight", num_seeds, scale)
    run_curriculum(matched, out.parent / "curriculum-flight", progress=progress)
    matched_source = out.parent / "curriculum-flight" / matched.stages[-1].name
    world = world_config("obstacles")
    matched_world = world_config("obstacles",
                                 observation=matched.stages[-1].world_config().observation)
    flight = FlightConfig()
    episodes = max(1, round(FINE_TUNE_EPISODES * scale))
    tests = max(1, round(TEST_EPISODES * scale))
    # label -> (run, the 2D policy it starts from, its world, its learner)
    runs: dict[str, tuple[Path, Path | None, WorldConfig, LearnerConfig]] = {
        "fine-tuned in 3D": (out / "fine-tuned", source, world, LearnerConfig(algo="mn-ddpg")),
        "trained in 3D from scratch": (out / "scratch", None, world,
                                       LearnerConfig(algo="mn-ddpg")),
        f"{AIRFRAME}, fine-tuned in 3D": (out / "fine-tuned-airframe", matched_source,
                                          matched_world, LOW_NOISE)}
    for run, init, run_world, learner in runs.values():
        _train_3d(run, run_world, learner, flight, num_seeds, episodes, tests,
                  max(1, round(EVAL_EPISODES * scale)), init=init)
    t_train = time.perf_counter() - t0
    seeds = test_seeds(tests)
    zero_shot, matched_zero_shot = _loaded(source), _loaded(matched_source)
    policies: dict[str, tuple[Callable[[WorldConfig], Policy], int, WorldConfig]] = {
        "2D policy, zero-shot": (*zero_shot, world),
        "pursuit guidance": (PursuitGuidance, 1, world),
        f"{AIRFRAME}, zero-shot": (*matched_zero_shot, matched_world)}
    results: dict[str, dict[str, dict[str, float]]] = {}
    for label, (make, k, flown) in policies.items():
        metrics = evaluate_flight(make(flown), flown, k, seeds, flight).metrics
        results[label] = {m: ci_summary(across_agents(metrics[m]), count=True) for m in METRICS}
        if progress:
            print(f"[e7] {label}: {_line(results[label])}")
    for label, (run, *_) in runs.items():  # their final evaluation: the same test seeds in 3D
        rows = read_json(run / "final_eval.json")["agents"]
        results[label] = {m: ci_summary(np.array([float(r[m]) for r in rows]), count=True)
                          for m in METRICS}
        if progress:
            print(f"[e7] {label}: {_line(results[label])}")
    wall = {"training_s": round(t_train, 1),
            "evaluation_s": round(time.perf_counter() - t0 - t_train, 1)}
    record = {"test_seeds": {"first": seeds[0], "count": tests}, "num_seeds": num_seeds,
              "scale": scale, "budget_episodes": episodes, "source": str(source),
              "airframe_source": str(matched_source),
              "flight": dataclasses.asdict(flight), "results": results, "wall_time": wall,
              "runs": {k: str(v[0]) for k, v in runs.items()}, "order": list(results)}
    written = [atomic_write_json(out / "e7.json", record)]
    written += _tables(out, results, tests, episodes)
    figure: dict[str, tuple[Policy, WorldConfig]] = {
        "2D policy, zero-shot": (zero_shot[0](world), world),
        "fine-tuned in 3D": (_loaded(runs["fine-tuned in 3D"][0])[0](world), world),
        f"{AIRFRAME}, fine-tuned": (
            _loaded(runs[f"{AIRFRAME}, fine-tuned in 3D"][0])[0](matched_world), matched_world),
        "pursuit guidance": (PursuitGuidance(world), world)}
    written.append(trajectory_figure(out / "trajectory.png", figure, flight))
    return written


def _train_3d(run: Path, world: WorldConfig, learner: LearnerConfig, flight: Any,
              num_seeds: int, episodes: int, tests: int, eval_episodes: int,
              init: Path | None) -> None:
    """A 3D training run (trained unless finished; resumed from a checkpoint if there is one)."""
    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt

    settings = TrainSettings(episodes=episodes, seeds=tuple(range(num_seeds)),
                             eval_episodes=eval_episodes, final_eval_episodes=tests,
                             progress=False)
    spec = RunSpec.of(world, learner, settings, simulator=flight, origin=RunOrigin(
        task="obstacles", init=None if init is None else str(init), records_init=True))
    plan = plan_run(spec, run)
    if plan.action == "skipped":
        return
    start = None if init is None or plan.checkpoint is not None else ckpt.load_checkpoint(
        resolve_policy_path(init))
    plan.run(init=start)


def _loaded(run: Path) -> tuple[Callable[[WorldConfig], Policy], int]:
    policy = load_policy(run)
    return (lambda _cfg: policy), policy.num_agents


def _line(r: dict[str, dict[str, float]]) -> str:
    return ", ".join(f"{m} {r[m]['mean']:.3f}" for m in METRICS[:3])


def _tables(out: Path, results: dict[str, dict[str, dict[str, float]]], tests: int,
            episodes: int) -> list[Path]:
    csv = ["policy," + ",".join(f"{m},{m}_ci_low,{m}_ci_high" for m in METRICS)]
    md = ["| policy | n | " + " | ".join(METRICS) + " |", "|---|---|" + "---|" * len(METRICS)]
    for label, r in results.items():
        csv.append(f'"{label}",' + ",".join(ci_csv(r[m], ".4f") for m in METRICS))
        md.append(f"| {label} | {r['success']['n']} | "
                  + " | ".join(format_ci(r[m]) for m in METRICS) + " |")
    text = ("# E7: sim-to-sim transfer\n\nThe final task flown in the 3D simulator (PyFlyt "
            f"fixed-wing through the autopilot), {tests} test episodes per seed; mean [95% "
            "bootstrap CI] across seeds (n agents; pursuit: across the episodes). Fine-tuned "
            f"and scratch: {episodes} training episodes per seed in 3D, last weights.\n\n"
            + "\n".join(md) + "\n")
    return [atomic_write_text(out / "table.csv", "\n".join(csv) + "\n"),
            atomic_write_text(out / "table.md", text)]


def fly_episode(policy: Policy, world: WorldConfig, flight: Any, seed: int
                ) -> dict[str, np.ndarray]:
    """One 3D episode of the first agent of ``policy``, step by step: UAV and target
    positions, altitude, distance, speed."""
    from uavtrack.env.flight3d import Flight3DEnv

    env = Flight3DEnv(config=world, altitude=flight.altitude,
                      airbrake_cda=flight.airbrake_cda)
    try:
        obs, info = env.reset(seed=seed)
        rows = [info]
        done = False
        while not done:
            k = getattr(policy, "num_agents", 1)
            action = np.asarray(policy(np.repeat(obs[None, None], k, axis=0)))[0, 0]
            obs, _, terminated, truncated, info = env.step(action)
            rows.append(info)
            done = terminated or truncated
        obstacles = env.world.obstacles[0].copy()
    finally:
        env.close()
    return {"uav": np.array([r["uav"] for r in rows]),
            "target": np.array([r["target"] for r in rows]),
            "altitude": np.array([r["altitude"] for r in rows]),
            "distance": np.array([r["distance"] for r in rows]), "obstacles": obstacles,
            "collided": np.array(bool(rows[-1]["collided"]))}


def trajectory_figure(path: Path, policies: dict[str, tuple[Policy, WorldConfig]],
                      flight: Any, seed: int = FIGURE_SEED) -> Path:
    """Test seed ``seed`` in 3D for each (policy, its world: the observation it flies on):
    the flown tracks above the target's ground track among the cylinders, and distance, speed
    and altitude against time."""
    from matplotlib.figure import Figure

    from uavtrack.env.flight3d import _draw_3d

    flights = {label: fly_episode(p, w, flight, seed) for label, (p, w) in policies.items()}
    world = next(iter(policies.values()))[1]  # the task's fields are the same in each
    fig = Figure(figsize=(14, 8), dpi=90)
    grid = fig.add_gridspec(3, 2, width_ratios=(1.3, 1.0))
    ax3d = fig.add_subplot(grid[:, 0], projection="3d")
    panels = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    for i, ((label, f), color) in enumerate(zip(flights.items(), COLORS, strict=False)):
        t = np.arange(len(f["distance"])) * world.dt
        name = label + (" (collided)" if f["collided"] else "")
        if i == 0:  # the cylinders, the target's ground track and the first flight
            _draw_3d(ax3d, f["uav"], f["altitude"], f["target"], f["obstacles"],
                     flight.altitude, name)
        else:
            ax3d.plot(f["uav"][:, 0], f["uav"][:, 1], f["altitude"], color=color, label=name)
        for ax, values in zip(panels, (f["distance"], f["uav"][:, 3], f["altitude"]),
                              strict=True):
            ax.plot(t, values, color=color, label=label)
    ax3d.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"E7: test seed {seed} of the final task in the 3D simulator")
    for ax, name in zip(panels, ("distance to target [m]", "airspeed [m/s]", "altitude [m]"),
                        strict=True):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    panels[0].axhline(world.eligible_distance, color="grey", ls="--", lw=0.8)
    panels[-1].set_xlabel("time [s]")
    panels[0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
