"""E9: teams (``uavtrack reproduce e9``, docs/results/e9).

For each team shape (2 x 1, 2 x 2, 3 x 2, 4 x 4 UAVs x targets, on the final task's obstacles)
the learned team policies, transferred from the single-UAV ``pretrained:final`` and from
scratch, against the assignment + pursuit baseline and the single-UAV policy flown zero-shot
on every UAV (the zero-shot and the transferred policies also through the separation filter),
on the same test episodes (seeds 1,000,000+); K seeds x E test episodes with
bootstrap CIs across seeds; the learning curves (validation, seeds 2,000,000+) say after how
many team episodes each reaches the baseline's validation team tracking; a GIF of a 2 x 2
episode; the CPU and wall time of everything.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.config import world_config
from uavtrack.evaluation import test_seeds, validation_seeds
from uavtrack.experiments.common import ci_summary, format_ci
from uavtrack.multi.evaluation import evaluate_team
from uavtrack.multi.guidance import TeamPursuit, team_policy
from uavtrack.multi.separation import SeparationFilter, TeamFilter
from uavtrack.multi.train import TeamTrainSettings, train_team
from uavtrack.storage.files import atomic_write_json, atomic_write_text, read_csv

SHAPES = ((2, 1), (2, 2), (3, 2), (4, 4))
EPISODES = 300
"""Team episodes per seed of each learned run (times --scale)."""
TEST_EPISODES = 200
"""Test episodes per seed (times --scale)."""
VALIDATION_EPISODES = 50
"""Validation episodes of each check of a run's progress (times --scale, at least 4)."""
LEARNER = {"algo": "td3", "critic_warmup": 2000}
SEPARATED = ("pretrained:final zero-shot", "learned, transferred")
"""Subjects also flown through the separation filter (multi/separation.py)."""
SHOWN = ("team_tracking_ratio", "min_target_tracking", "collided", "uav_collided", "lost",
         "success")


def e9(out: Path, num_seeds: int = 5, scale: float = 1.0, progress: bool = True,
       shapes: tuple[tuple[int, int], ...] = SHAPES, gif: bool = True) -> list[Path]:
    """Train, evaluate and report E9 into ``out``; the files written (the GIF unless
    ``gif`` is False). A finished run (its policy present) is evaluated again, not trained
    again."""
    from uavtrack.policies.load import load_policy

    started_wall, started_cpu = time.time(), time.process_time()
    out.mkdir(parents=True, exist_ok=True)
    single = load_policy("pretrained:final")
    episodes = max(1, round(EPISODES * scale))
    tests = test_seeds(max(1, round(TEST_EPISODES * scale)))
    checks = max(4, round(VALIDATION_EPISODES * scale))
    rows: dict[str, Any] = {}
    for m, n in shapes:
        cfg = world_config("multi", num_uavs=m, num_targets=n)
        shape = f"{m}x{n}"
        subjects: dict[str, Any] = {"assignment + pursuit": (TeamPursuit(cfg), 1),
                                    "pretrained:final zero-shot": (team_policy(single, cfg),
                                                                   single.num_agents)}
        curves = {}
        for kind, init in (("transferred", single), ("scratch", None)):
            run = out / "runs" / f"{shape}-{kind}"
            if not (run / "policy.json").is_file():
                settings = TeamTrainSettings(episodes=episodes, seeds=tuple(range(num_seeds)),
                                             eval_every=max(1, episodes // 12),
                                             eval_episodes=checks, learner=LEARNER)
                train_team(cfg, settings, init=init, out=run,
                           log=(lambda s, shape=shape, kind=kind: print(
                               f"e9 {shape} {kind}: {s}", flush=True)) if progress else None)
            policy = load_policy(run)
            subjects[f"learned, {kind}"] = (policy, policy.num_agents)
            curves[kind] = _curve(run / "eval.csv")
        baseline_val = float(evaluate_team(TeamPursuit(cfg), cfg, 1, validation_seeds(checks))
                             .metrics["team_tracking_ratio"].mean())
        table = {}
        for label, (policy, k) in subjects.items():
            for filtered in ((False, True) if label in SEPARATED else (False,)):
                result = evaluate_team(policy, cfg, k, tests, command_filter=TeamFilter(
                    cfg, SeparationFilter(cfg)) if filtered else None)
                table[label + (" + separation" if filtered else "")] = {
                    name: ci_summary(v) for name, v in result.agent_means().items()}
        rows[shape] = {"subjects": table, "baseline_validation_tracking": baseline_val,
                       "episodes_to_baseline": {kind: _first_reaching(curve, baseline_val)
                                                for kind, curve in curves.items()}}
    record = {"shapes": rows, "seeds": num_seeds, "team_episodes": episodes,
              "test_episodes": len(tests), "scale": scale,
              "cpu": platform.processor() or platform.machine(),
              "cpu_seconds": time.process_time() - started_cpu,
              "wall_seconds": time.time() - started_wall}
    written = [atomic_write_json(out / "results.json", record),
               atomic_write_text(out / "results.md", _markdown(record))]
    return [*written, _gif(out, single)] if gif else written


def _curve(path: Path) -> list[tuple[int, float]]:
    """(team episodes, mean validation team tracking over seeds) of a run's eval.csv."""
    header, lines = read_csv(path)
    episodes, tracking = header.index("episodes"), header.index("team_tracking_ratio")
    by_episode: dict[int, list[float]] = {}
    for line in lines:
        by_episode.setdefault(int(float(line[episodes])), []).append(float(line[tracking]))
    return sorted((e, float(np.mean(v))) for e, v in by_episode.items())


def _first_reaching(curve: list[tuple[int, float]], level: float) -> int | None:
    return next((e for e, v in curve if v >= level), None)


def _gif(out: Path, single: Any) -> Path:
    from uavtrack.multi.animate import animate_team
    from uavtrack.policies.load import load_policy

    cfg = world_config("multi")
    run = out / "runs" / "2x2-transferred"
    if (run / "policy.json").is_file():
        policy, label = load_policy(run), "learned 2 x 2 (transferred)"
    else:
        policy, label = single, "pretrained:final zero-shot"
    return animate_team(team_policy(policy, cfg), cfg, test_seeds(1)[0], out / "team-2x2.gif",
                        every=4, num_agents=policy.num_agents, label=label)


def _markdown(record: dict[str, Any]) -> str:
    lines = ["# E9: teams", "",
             f"`uavtrack reproduce e9` ({record['seeds']} seeds x {record['test_episodes']} test "
             f"episodes, {record['team_episodes']} team episodes per learned seed, scale "
             f"{record['scale']}); CPU {record['cpu']}: {record['cpu_seconds']:.0f} s of CPU, "
             f"{record['wall_seconds']:.0f} s of wall time. Means across seeds with 95% "
             "bootstrap CIs.", ""]
    for shape, row in record["shapes"].items():
        lines += [f"## {shape.replace('x', ' UAVs x ')} targets", "",
                  "| policy | " + " | ".join(SHOWN) + " |",
                  "|---|" + "---|" * len(SHOWN)]
        for label, metrics in row["subjects"].items():
            lines.append(f"| {label} | " + " | ".join(format_ci(metrics[m]) for m in SHOWN) + " |")
        reach = row["episodes_to_baseline"]
        lines += ["", f"Team episodes until the validation team tracking reaches the baseline's "
                      f"({row['baseline_validation_tracking']:.3f}; transfer's pre-training "
                      f"not counted): transferred {reach['transferred']}, from scratch "
                      f"{reach['scratch']} (None: not within the run).", ""]
    return "\n".join(lines) + "\n"

