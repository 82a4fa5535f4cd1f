"""The team (``num_uavs`` / ``num_targets`` > 1, ``--task multi``) branches of ``train``,
``evaluate`` and ``animate``: the team world of uavtrack.multi, its baseline and its metrics."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavtrack.cli.common import _check_out, refuse_separation
from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError, UsageError
from uavtrack.multi.guidance import team_policy

if TYPE_CHECKING:
    from uavtrack.multi.separation import SeparationConfig, TeamFilterSpec

TEAM_UNSUPPORTED = ("grid", "flight3d", "shield", "fallback", "resume", "transfer", "keep",
                    "tensorboard", "keep_best", "eval_interval", "checkpoint_interval",
                    "device")
"""Options of the single-UAV commands that team runs do not have (yet): each refused in one
line rather than ignored."""


def refuse_unsupported(args: argparse.Namespace, allowed: tuple[str, ...] = ()) -> None:
    for name in TEAM_UNSUPPORTED:
        if name not in allowed and getattr(args, name, None) not in (None, False):
            raise UsageError(f"--{name.replace('_', '-')} is not available for teams "
                             "(num_uavs or num_targets > 1)")


def command_filter(args: argparse.Namespace, policy: Any, cfg: WorldConfig) -> Any:
    """The filters ``--separation`` and ``--shield`` put between the team and its UAVs (the
    safety filter on each UAV's own observation, its [safety] table as for one UAV), or
    None."""
    from uavtrack.cli.common import _shield
    from uavtrack.multi.separation import SeparationFilter, TeamFilter, one_uav_world

    refuse_unsupported(args, allowed=("shield",))
    shield = _shield(args, one_uav_world(cfg), policy)
    trained = trained_separation(args, policy)
    separation = SeparationFilter(cfg, trained) if args.separation else None
    if shield is None and separation is None:
        return None
    return TeamFilter(cfg, separation, shield)


def trained_separation(args: argparse.Namespace, policy: Any) -> SeparationConfig | None:
    """The separation filter's parameters of the run that trained ``policy`` through it
    (None: the defaults); a note when it was and ``--separation`` is not given."""
    from uavtrack.multi.separation import SeparationConfig

    config = (getattr(policy, "meta", None) or {}).get("config")
    table = config.get("separation") if isinstance(config, dict) else None
    if not isinstance(table, dict):
        return None
    if not args.separation:
        print(f"note: {policy.path} was trained through the separation filter; --separation "
              "flies it as it was trained", file=sys.stderr)
    return SeparationConfig(**table)


def evaluate(args: argparse.Namespace, policy: Any, cfg: WorldConfig, k: int, source: str,
             algos: list[str]) -> int:
    """``uavtrack evaluate`` of a team world: the team metrics over the test seeds."""
    from uavtrack.evaluation import test_seeds
    from uavtrack.multi.evaluation import TEAM_METRICS, evaluate_team
    from uavtrack.report import format_table, metrics_table

    filters = command_filter(args, policy, cfg)
    seeds = test_seeds(args.episodes, args.first_seed)
    result = evaluate_team(team_policy(policy, cfg), cfg, k, seeds, command_filter=filters)
    per_agent = result.agent_means()
    shown = TEAM_METRICS if filters is None else (*TEAM_METRICS, "shield_interventions")
    rows = metrics_table(per_agent, shown)
    per_target = result.target_tracking.mean(axis=1)  # (K, N)
    if args.json:
        print(json.dumps({"policy": source, "task_config": cfg.to_dict(),
                          "test_seeds": {"first": seeds[0], "count": len(seeds)},
                          "agents": algos,
                          "per_agent": {m: v.tolist() for m, v in per_agent.items()},
                          "per_target_tracking": per_target.tolist(),
                          "summary": rows}, indent=2))
        return 0
    print(f"{source}: {k} agent(s) x {len(seeds)} test episodes of {cfg.num_uavs} UAVs x "
          f"{cfg.num_targets} targets (seeds {seeds[0]}..{seeds[-1]}); across agents: mean, "
          "95% bootstrap CI, IQM")
    print(format_table(rows))
    print("tracking per target: " + ", ".join(f"{i}: {v:.3f}"
                                             for i, v in enumerate(per_target.mean(axis=0))))
    return 0


def animate(args: argparse.Namespace, policy: Any, cfg: WorldConfig, k: int, source: str,
            algos: list[str]) -> int:
    """``uavtrack animate`` of a team world."""
    from uavtrack.multi.animate import animate_team

    filters = command_filter(args, policy, cfg)
    path = animate_team(team_policy(policy, cfg), cfg, args.seed, args.out, agent=args.agent,
                        num_agents=k, every=args.every, fps=args.fps, label=algos[args.agent],
                        command_filter=filters)
    print(f"wrote {path}: agent {args.agent} of {source} on every UAV, episode seed "
          f"{args.seed}")
    return 0


def train_if_team(args: argparse.Namespace, overrides: dict[str, dict[str, Any]], where: str,
                  default_task: str) -> int | None:
    """``uavtrack train``'s dispatch: a team world's run (its exit code), else None once what
    only teams take (``--separation``, a [team] table) has been refused."""
    from uavtrack.options import checked_world

    world_table = overrides.get("world", {})
    if args.task == "multi" or "num_uavs" in world_table or "num_targets" in world_table:
        args.task = args.task or default_task
        world = checked_world(args.task, world_table, where)
        if world.is_team:
            return train(args, world, overrides, where)
    refuse_separation(args)
    if "team" in overrides:
        raise ConfigError(f"{where}: [team] sets a team run; this world has one UAV and one "
                          "target (--task multi, or [world] num_uavs / num_targets > 1)")
    return None


def train(args: argparse.Namespace, world: WorldConfig, overrides: dict[str, dict[str, Any]],
          where: str) -> int:
    """``uavtrack train`` of a team world: a parameter-shared actor per seed."""
    from uavtrack.multi.train import TeamTrainSettings, train_team
    from uavtrack.policies.load import load_policy

    refuse_unsupported(args, allowed=("shield",))
    table = dict(overrides.get("train", {}))
    for key in ("episodes", "seeds"):
        given = getattr(args, key)
        if given is not None and key in table and list(np.atleast_1d(table[key])) != list(
                np.atleast_1d(given)):
            raise UsageError(f"--{key} {given} and [train] {key} = {table[key]} in {where} "
                             "disagree: give it once")
        if given is not None:
            table[key] = given
    unknown = sorted(set(table) - {"episodes", "seeds", "progress"})
    if unknown:
        raise ConfigError(f"{where}: [train] {unknown[0]} is not a team training setting; "
                          f"team runs take [train] episodes, seeds and a [team] table")
    table.pop("progress", None)
    table.update(overrides.get("team", {}))
    filters = train_filters(args, world, overrides, table.pop("separation", None), where)
    if "seeds" in table:
        table["seeds"] = tuple(table["seeds"])
    learner = dict(overrides.get("learner", {}))
    if args.algo is not None and learner.get("algo", args.algo) != args.algo:
        raise UsageError(f"--algo {args.algo} and [learner] algo = {learner['algo']!r} in "
                         f"{where} disagree: give it once")
    if args.algo is not None:
        learner["algo"] = args.algo
    settings = TeamTrainSettings(**table, learner=learner)
    settings.learner_config()  # bad learner values: one line, before the run directory
    out = args.out or Path("runs") / f"{args.task}-{learner.get('algo', 'td3')}"
    _check_out(out, args.force, {"--config": args.config})
    init = None if args.init is None else load_policy(args.init)
    print(f"training {len(settings.seeds)} x {learner.get('algo', 'td3')} (one actor shared by "
          f"{world.num_uavs} UAVs) on '{args.task}' for {settings.episodes} team episodes "
          f"{'' if filters is None else 'through ' + ' and '.join(filters.record()) + ' '}"
          f"-> {out}")
    result = train_team(world, settings, init=init, out=out, task=args.task,
                        log=None if args.no_progress else print, filters=filters)
    best = np.mean([b["team_tracking_ratio"] for b in result.best])
    print(f"done in {result.seconds:.0f} s CPU: best validation team tracking {best:.3f} "
          f"(mean over seeds); policy: {out / 'policy.json'}")
    return 0


def train_filters(args: argparse.Namespace, world: WorldConfig,
                  overrides: dict[str, dict[str, Any]], separation: Any, where: str
                  ) -> TeamFilterSpec | None:
    """The filters a team run trains through: ``--separation`` or ``[team] separation =
    true`` (the filter's defaults), ``--shield`` or ``[safety] enabled = true`` (its parameters:
    the [safety] table), or None; each checked against the world before the run starts."""
    from uavtrack.limits import check_safety
    from uavtrack.multi.separation import SeparationConfig, TeamFilterSpec, one_uav_world
    from uavtrack.safety import safety_config

    if separation is not None and not isinstance(separation, bool):
        raise ConfigError(f"{where}: [team] separation must be true or false, got "
                          f"{separation!r}")
    table = overrides.get("safety", {})
    for flag, key, given in (("separation", "[team] separation", separation),
                             ("shield", "[safety] enabled", table.get("enabled"))):
        if getattr(args, flag) and given is False:
            raise UsageError(f"--{flag} on the command line and {key} = false in {where} "
                             "disagree; give the setting in one place")
    safety = safety_config(table, f"[safety] of {where}")
    shield = args.shield or safety.enabled
    if not (args.separation or separation or shield):
        return None
    spec = TeamFilterSpec(SeparationConfig() if args.separation or separation else None,
                          safety if shield else None)
    if spec.safety is not None:
        check_safety(one_uav_world(world), spec.safety, f"[safety] of {where}")
    spec.build(world)  # a world the filters cannot fly (no teammates observed): one line now
    return spec
