"""``uavtrack evaluate``: a saved policy (or pursuit guidance) on the fixed test seeds, in one
world or over E5's robustness grid (``--grid``). Runs without torch for a NumPy policy."""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from uavtrack.cli.common import (
    FALLBACK_HELP,
    SEPARATION_HELP,
    SHIPPED_CONDITIONS,
    _config_file,
    _episodes,
    _evaluation_subject,
    _fallback,
    _policy_source,
    _seed,
    _shield,
    refuse_separation,
)
from uavtrack.config import TASKS
from uavtrack.errors import UsageError
from uavtrack.evaluation import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET

if TYPE_CHECKING:
    import numpy as np

    from uavtrack.cli.common import Subparsers
    from uavtrack.config import WorldConfig
    from uavtrack.evaluation import Policy
    from uavtrack.safety import SafetyConfig

BAR_DELAY = 1.0
"""Seconds an evaluation runs before its progress bar appears (short ones stay quiet)."""


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack evaluate`` parser and its options, added to ``sub``."""
    tasks = sorted(TASKS)
    p = sub.add_parser("evaluate", help="evaluate a saved policy on the fixed test seeds")
    p.add_argument("checkpoint", type=_policy_source,
                   help="a run directory, its policy.json, a curriculum directory (its final "
                        "stage), pretrained:NAME, an exported actor card (STEM.json), an ONNX "
                        "file (.onnx, needs the onnx extra), a Stable-Baselines3 model (.zip, "
                        "needs the sb3 extra), or 'pursuit' for the classical guidance baseline")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task (default: the task the policy was trained on; needed for a model "
                        "that records none, e.g. a Stable-Baselines3 .zip)")
    p.add_argument("--episodes", type=_episodes, default=100,
                   help="test episodes (default: %(default)s)")
    p.add_argument("--first-seed", type=_seed, default=TEST_SEED_OFFSET,
                   help="seed of the first test episode; the episodes use FIRST, FIRST+1, ... "
                        "(default: %(default)s, the fixed test set; validation episodes use "
                        f"{VALIDATION_SEED_OFFSET}+, training worlds the run's own seeds)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file whose [world] table changes the test world (e.g. wind, "
                        "sensor noise, more obstacles), or a shipped condition set: "
                        f"{SHIPPED_CONDITIONS} (docs/model.md §8.3, §9)")
    p.add_argument("--flight3d", action="store_true",
                   help="fly the task in the 3D flight simulator (uavtrack/Flight3D-v0: PyFlyt "
                        "fixed-wing, same targets and obstacles; needs the flight extra)")
    p.add_argument("--shield", action="store_true",
                   help="fly every command through the safety filter (uavtrack.safety: a "
                        "backup-maneuver shield on the beams; its parameters: the [safety] "
                        "table of --config, whose enabled = true also switches it on); adds "
                        "shield_interventions and shield_change to the metrics")
    p.add_argument("--fallback", action="store_true", help=FALLBACK_HELP)
    p.add_argument("--separation", action="store_true", help=SEPARATION_HELP)
    p.add_argument("--grid", action="store_true",
                   help="fly E5's robustness grid instead of one world: wind, gusts, GNSS, "
                        "sensor noise, missed detections, beams, actuator lag, clutter, agile "
                        "targets and 'field', one at a time on top of the test world; one row "
                        "per condition")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (drawn on a terminal only: per condition with --grid, "
                        "else per step of an evaluation that lasts over a second)")


def run(args: argparse.Namespace) -> int:
    """Run ``uavtrack evaluate``; the exit code (errors are raised, as ``main`` handles them)."""
    import numpy as np

    from uavtrack.evaluation import METRICS, evaluate, test_seeds
    from uavtrack.limits import check_evaluation
    from uavtrack.policies.saved import curriculum_final_stage
    from uavtrack.progress import progress_bar
    from uavtrack.report import format_table, metrics_table

    if args.grid and args.flight3d:
        raise UsageError("--grid flies the 2D world's conditions; leave out --flight3d")
    learned, cfg, k, source, algos = _evaluation_subject(args)
    if cfg.is_team:
        from uavtrack.cli import team

        return team.evaluate(args, learned, cfg, k, source, algos)
    refuse_separation(args)
    shield = _shield(args, cfg, learned)
    policy = _fallback(args, cfg, learned)
    stage = curriculum_final_stage(args.checkpoint)  # None unless a curriculum directory
    check_evaluation(cfg, k, args.episodes, "--episodes")  # sizes that cannot fit in memory
    seeds = test_seeds(args.episodes, args.first_seed)
    groups = {a: np.array([i for i, b in enumerate(algos) if b == a]) for a in dict.fromkeys(algos)}
    if args.grid:
        return _evaluate_grid(args, learned, cfg, k, source, groups, seeds,
                              None if shield is None else shield.config)
    if args.flight3d:  # the same test seeds, flown by the fixed-wing through its autopilot
        from uavtrack.flight_evaluation import evaluate_flight

        result = evaluate_flight(policy, cfg, k, seeds, shield=shield)
    else:
        # one tick a step; drawn only past a second (a long evaluation) on a terminal
        with progress_bar(cfg.max_steps, not args.no_progress, unit="step", delay=BAR_DELAY,
                          desc="evaluate") as bar:
            result = evaluate(policy, cfg, k, seeds, shield=shield,
                              on_step=lambda: bar.update(1))
            bar.update(bar.total - bar.n)  # every episode ended: the bar is full
    per_agent = result.agent_means()
    shown = ((*METRICS, "shield_interventions", "shield_change") if shield else METRICS) + (
        ("fallback_share",) if policy is not learned else ())
    summaries = {a: metrics_table({m: v[idx] for m, v in per_agent.items()}, shown)
                 for a, idx in groups.items()}
    if args.json:
        print(json.dumps({"policy": source, "task_config": cfg.to_dict(),
                          "test_seeds": {"first": seeds[0], "count": len(seeds)},
                          "agents": algos,
                          "per_agent": {m: v.tolist() for m, v in per_agent.items()},
                          "summary": summaries[algos[0]] if len(groups) == 1 else summaries,
                          **({"curriculum_stage": stage.name} if stage else {}),
                          **({"world": "flight3d"} if args.flight3d else {}),
                          **({"safety": dataclasses.asdict(shield.config)} if shield else {}),
                          **_fallback_record(policy)},
                         indent=2))
    else:
        if stage is not None:
            print(f"{args.checkpoint} is a curriculum: evaluating its final stage '{stage.name}'")
        print(f"{source}: {k} agent(s) x {len(seeds)} test episodes"
              f"{' in the 3D flight simulator' if args.flight3d else ''} "
              f"(seeds {seeds[0]}..{seeds[-1]}); across agents: mean, 95% bootstrap CI, IQM")
        for algo, rows in summaries.items():
            if len(groups) > 1:
                print(f"\n{algo} ({len(groups[algo])} agents):")
            print(format_table(rows))
    return 0


def _fallback_record(policy: Policy) -> dict[str, Any]:
    """The fallback's parameters for a JSON result (none without a fallback)."""
    from uavtrack.fallback import GuidanceFallback

    if not isinstance(policy, GuidanceFallback):
        return {}
    return {"fallback": {"handover_speed": policy.handover_speed,
                         "clear_fraction": policy.clear_fraction}}


def _evaluate_grid(args: argparse.Namespace, policy: Policy, cfg: WorldConfig, k: int,
                   source: str, groups: dict[str, np.ndarray], seeds: list[int],
                   shield: SafetyConfig | None) -> int:
    """``evaluate --grid``: one row per E5 condition (on top of ``cfg``) and learner."""
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.experiments.e5_robustness import (
        FALLBACK_METRICS,
        METRICS,
        SHIELD_METRICS,
        condition_grid,
        fly_grid,
        grid_row,
    )
    from uavtrack.progress import progress_bar

    grid = condition_grid()
    rows: dict[str, dict[str, Any]] = {a: {} for a in groups}
    # Pursuit guidance is built for each condition's world; a learned policy is what it is.
    make: Callable[[WorldConfig], Policy] = (
        PursuitGuidance if isinstance(policy, PursuitGuidance)
        else lambda condition: _fallback(args, condition, policy))
    fallback = _fallback(args, cfg, policy) is not policy
    with progress_bar(len(grid), not args.no_progress, unit="condition",
                      desc="evaluate --grid") as bar:
        for name, metrics in fly_grid(make, cfg.to_dict(), k, seeds, grid, shield):
            for algo, idx in groups.items():
                rows[algo][name] = grid_row(metrics, idx)
            bar.set_postfix_str(name, refresh=False)
            bar.update(1)
    if args.json:
        print(json.dumps({"policy": source, "task_config": cfg.to_dict(),
                          "test_seeds": {"first": seeds[0], "count": len(seeds)},
                          "conditions": grid, "grid": rows if len(groups) > 1
                          else rows[next(iter(groups))],
                          **({"safety": dataclasses.asdict(shield)} if shield else {}),
                          **_fallback_record(make(cfg))},
                         indent=2))
        return 0
    shown = ((*METRICS, *SHIELD_METRICS) if shield else METRICS) + (
        FALLBACK_METRICS if fallback else ())
    print(f"{source}: {k} agent(s) x {len(seeds)} test episodes per condition (seeds "
          f"{seeds[0]}..{seeds[-1]}); mean [95% bootstrap CI] across agents (one agent: "
          "across episodes)")
    for algo, per in rows.items():
        if len(groups) > 1:
            print(f"\n{algo} ({len(groups[algo])} agents):")
        print("| condition | " + " | ".join(shown) + " |\n|---|" + "---|" * len(shown))
        for name, r in per.items():
            print(f"| {name} | " + " | ".join(
                f"{r[m]['mean']:.3f} [{r[m]['ci_low']:.3f}, {r[m]['ci_high']:.3f}]"
                for m in shown) + " |")
    return 0
