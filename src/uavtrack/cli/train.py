"""``uavtrack train``: one learner on one task, one agent per seed; or ``--resume`` a run.

Options -> a :class:`~uavtrack.train.spec.RunSpec` ->
:func:`uavtrack.train.entry.run_or_resume`. The defaults the options share with
:class:`~uavtrack.train.settings.TrainSettings` and :class:`~uavtrack.agents.config.LearnerConfig`
are the dataclasses' own.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavtrack.agents.config import LearnerConfig
from uavtrack.cli.common import (
    ALGO_CHOICES,
    SHIPPED_CONDITIONS,
    THREADS_HELP,
    TRAIN_SEPARATION_HELP,
    _check_out,
    _config_file,
    _existing_path,
    _interval,
    _policy_source,
    _refuse_with_resume,
    _same_value,
    _seed_list,
    _source,
    _threads,
    _train_episodes,
    field_default,
    read_overrides,
)
from uavtrack.config import TASKS
from uavtrack.errors import ConfigError, UsageError
from uavtrack.options import checked_world, make_config, set_threads
from uavtrack.train.settings import TrainSettings

if TYPE_CHECKING:
    from uavtrack.cli.common import Subparsers
    from uavtrack.config import WorldConfig
    from uavtrack.env.flight_config import FlightConfig
    from uavtrack.safety import SafetyConfig
    from uavtrack.train.checkpoint import Checkpoint
    from uavtrack.train.spec import RunSpec

_TASK = "cv"
"""The task a new run trains on without --task: sub-task 1."""


# ----------------------------------------------------------------------------- arguments
def _distinct_names(text: str, allowed: Sequence[str]) -> list[str]:
    """Comma-separated distinct names from ``allowed`` (an argparse error otherwise)."""
    names = [n.strip() for n in text.split(",")]
    bad = [n for n in names if n not in allowed]
    if bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"expected distinct names from {', '.join(allowed)}, got {text!r}")
    return names


def _keep_list(text: str) -> list[str]:
    """'replay' or 'replay,optimizer': what train --keep carries over (train/transfer.py)."""
    from uavtrack.train.transfer import KEEPABLE

    return _distinct_names(text, KEEPABLE)


def _transfer_list(text: str) -> list[str]:
    """'actor' or 'actor,critic': the networks train --transfer takes from --init."""
    from uavtrack.agents.ppo import PPO_PARTS
    from uavtrack.agents.state import PARTS

    return _distinct_names(text, tuple(dict.fromkeys(PARTS + PPO_PARTS)))


def _policy_file(text: str) -> Path:
    """A saved policy: a run, a checkpoint or 'pretrained:NAME'."""
    if text == "pursuit":
        raise argparse.ArgumentTypeError("'pursuit' is a guidance law, not a saved policy")
    return _policy_source(text)


def _default(name: str) -> str:
    """A TrainSettings default as the help shows it (a list of seeds comma-separated)."""
    value = field_default(TrainSettings, name)
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def add_arguments(sub: Subparsers) -> None:
    """The ``uavtrack train`` parser and its options, added to ``sub``."""
    tasks = sorted(TASKS)
    p = sub.add_parser("train", help="train one learner on one task, one agent per seed")
    p.add_argument("--task", choices=tasks, default=None,
                   help="cv: sub-task 1, maneuver: sub-task 2, obstacles: final task "
                        f"(default: {_TASK})")
    p.add_argument("--algo", choices=ALGO_CHOICES, default=None,
                   help=f"learner (default: {field_default(LearnerConfig, 'algo')})")
    p.add_argument("--episodes", type=_train_episodes, default=None,
                   help="training episodes per agent (default: [train] episodes of --config, "
                        f"else {_default('episodes')})")
    p.add_argument("--seeds", type=_seed_list, default=None,
                   help="one agent per seed, trained side by side: '0,1,2' or '0-4' "
                        f"(default: [train] seeds of --config, else {_default('seeds')})")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default: runs/<task>-<algo>)")
    p.add_argument("--init", type=_policy_file, default=None,
                   help="start from a saved policy (a run directory, its policy.json, or "
                        "pretrained:NAME): actor, critic and targets (a shipped policy holds "
                        "the actor only: --transfer actor)")
    p.add_argument("--transfer", type=_transfer_list, default=None,
                   help="with --init: the networks it gives (comma-separated; default all of "
                        "the learner's: actor,critic,actor_target,critic_target, for PPO "
                        "actor,critic,log_std,obs_norm); 'actor' alone, e.g. from a shipped "
                        "policy, starts a fresh critic ([learner] critic_warmup: updates that "
                        "hold the actor while it learns)")
    p.add_argument("--keep", type=_keep_list, default=None,
                   help="with --init RUN: also carry over from RUN's last training checkpoint "
                        "(comma-separated) replay (its buffers; into a smaller buffer each "
                        "agent's newest transitions), optimizer (Adam's state), noise_schedule "
                        "(the Gaussian decay goes on), as a curriculum stage's keep (default: "
                        "none)")
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file with [world], [learner] and [train] tables of overrides, "
                        f"or a shipped condition set: {SHIPPED_CONDITIONS}")
    p.add_argument("--resume", type=_existing_path, default=None, metavar="RUN_DIR",
                   help="continue an interrupted run from its last good checkpoint; one "
                        "stopped before its first checkpoint starts again (all other options "
                        "are taken from the run's config.json)")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it holds another run (its files are replaced)")
    p.add_argument("--eval-interval", type=_interval, default=None,
                   help=f"environment steps between evaluations (default: "
                        f"{_default('eval_interval')})")
    p.add_argument("--checkpoint-interval", type=_interval, default=None,
                   help=f"environment steps between resumable checkpoints (default: "
                        f"{_default('checkpoint_interval')})")
    p.add_argument("--keep-best", action="store_true", default=None,
                   help="the run's policy is each agent's best snapshot on validation "
                        "episodes (seeds disjoint from the test seeds), checked at every "
                        "evaluation: the one that tracks best among those that collide rarely "
                        "enough ([train] validation_episodes, max_validation_collisions) "
                        "(default: the last weights)")
    p.add_argument("--tensorboard", action="store_true", default=None,
                   help="also log live metrics for TensorBoard under RUN_DIR/tensorboard, one "
                        "run per agent (needs the tensorboard package; [train] tensorboard; "
                        "with --resume: from the checkpoint on) (default: off)")
    p.add_argument("--flight3d", action="store_true", default=None,
                   help="train in the 3D flight simulator (uavtrack/Flight3D-v0: the task's "
                        "targets and obstacles, flown by the PyFlyt fixed-wing through its "
                        "autopilot; evaluations there too; needs the flight extra; about 150 "
                        "steps/s a world; a resumed run starts its interrupted episodes again) "
                        "(default: the 2D world)")
    p.add_argument("--shield", action="store_true", default=None,
                   help="train through the safety filter (docs/model.md §10; parameters: the "
                        "[safety] table of --config): the transitions hold the command the "
                        "world received (ppo: its own sample, the filter being part of its "
                        "environment), and evaluations fly through it too (default: off)")
    p.add_argument("--separation", action="store_true", default=None,
                   help=TRAIN_SEPARATION_HELP)
    p.add_argument("--device", default=None,
                   help=f"torch device, e.g. cpu or cuda (default: {_default('device')})")
    p.add_argument("--threads", type=_threads, default=None,
                   help=THREADS_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


# ------------------------------------------------------------------------------ the command
def run(args: argparse.Namespace) -> int:
    """``uavtrack train``: a new run, or ``--resume`` one."""
    set_threads(args.threads)
    if args.resume is not None:
        return _resume(args)
    return _new_run(args)


def _resume(args: argparse.Namespace) -> int:
    """``train --resume RUN_DIR``: on from the last good checkpoint, or the run again."""
    from uavtrack.limits import check_run
    from uavtrack.storage import run_directory as rundir
    from uavtrack.train.entry import plan_run
    from uavtrack.train.spec import RunSpec

    run_dir = args.resume
    config = _run_config(run_dir)
    _refuse_with_resume(args, _RESUME_FIXED)
    rundir.acquire(run_dir)  # before anything is read for the run: one writer
    where = str(run_dir / "config.json")
    spec = RunSpec.from_config(config, where)
    # logging can be switched on for the rest of a run
    settings = dataclasses.replace(spec.settings, progress=not args.no_progress,
                                   tensorboard=spec.settings.tensorboard or bool(args.tensorboard))
    spec = dataclasses.replace(spec, settings=settings)
    _check_device(settings.device, where)
    check_run(spec.world, spec.learners, settings, where)  # sizes that cannot fit in memory
    plan = plan_run(spec, run_dir, mode="resume")
    # Stopped before its first checkpoint: the whole run again, as its config.json says.
    latest = plan.checkpoint
    init = _restart_init(run_dir, spec) if latest is None else None
    _check_run_identity(run_dir, spec, latest)
    origin = spec.origin
    carry = None
    if latest is None:
        print(f"{run_dir}: no usable checkpoint (stopped before the first); starting the run "
              "again from its config.json")
        carry = _carry_source(origin.init, origin.keep, spec.learners[0].algo)
    outcome = plan.run(init=init, init_parts=origin.transfer or None, carry=carry,
                       keep=origin.keep)
    _print_final(outcome.result)
    return 0


def _train_settings(args: argparse.Namespace, overrides: dict[str, Any],
                    where: str) -> TrainSettings:
    """A setting comes from its option or from the --config [train] table (never both with
    different values: _check_conflicts), else its TrainSettings default."""
    train_over = dict(overrides.get("train", {}))
    for key in _TRAIN_OPTIONS:
        if getattr(args, key) is not None:
            train_over[key] = getattr(args, key)
    return make_config(TrainSettings, {**train_over, "progress": not args.no_progress}, where)


def _check_before_out(world: WorldConfig, learner: LearnerConfig, settings: TrainSettings,
                      safety: SafetyConfig | None, where: str) -> None:
    """The device, the sizes that cannot fit in memory, the safety filter's table and
    TensorBoard, checked before the run directory is made."""
    from uavtrack.limits import check_run, check_safety

    _check_device(settings.device, where)
    check_run(world, [learner], settings, where)
    if safety is not None:
        check_safety(world, safety, f"[safety] of {where}")
    if settings.tensorboard:
        from uavtrack.train.tensorboard import require_tensorboard

        require_tensorboard()


def _new_run(args: argparse.Namespace) -> int:
    """``train`` without --resume: options and --config -> world, learner, settings -> train."""
    from uavtrack.cli import team
    from uavtrack.limits import never_updates
    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.storage import run_directory as rundir
    from uavtrack.train import checkpoint as ckpt
    from uavtrack.train.entry import run_or_resume
    from uavtrack.train.transfer import check_init

    overrides = read_overrides(args.config)
    where = _source(args.config)
    code = team.train_if_team(args, overrides, where, _TASK)
    if code is not None:
        return code
    _check_conflicts(args, overrides, where)  # one value per setting, or an error
    args.task = args.task or _TASK
    safety = _train_safety(args, overrides, where)
    world = checked_world(args.task, overrides.get("world", {}), where)
    given = {} if args.algo is None else {"algo": args.algo}  # else LearnerConfig's default
    learner = make_config(LearnerConfig, {**given, **overrides.get("learner", {})}, where)
    args.algo = learner.algo  # the one it trains, also when [learner] algo names it
    settings = _train_settings(args, overrides, where)
    _check_before_out(world, learner, settings, safety, where)
    flight = _flight(args)  # before the run directory is made
    out = args.out or Path("runs") / f"{args.task}-{args.algo}{'-3d' if args.flight3d else ''}"
    init_path = (None if args.init is None or str(args.init).startswith("pretrained:")
                 else args.init)
    sources = {"--init": init_path, "--config": args.config}
    if args.force:  # a source inside --out is refused first, as _check_out would
        rundir.check_sources(out, sources)
    # What the run starts from, read and checked before --out is touched: a damaged or
    # unfitting --init must not cost --force the run it would replace.
    _check_transfer(args.transfer, args.init, args.algo)
    init = None
    if args.init is not None:
        init = ckpt.load_checkpoint(resolve_policy_path(args.init))
    carry = _carry_source(args.init, args.keep or [], args.algo)
    if init is not None:  # what train's load_init would refuse, after the --keep checks
        check_init(init, learner, len(settings.seeds), world)
    _check_out(out, args.force, sources)
    spec = _run_spec(args, world, learner, settings, flight, safety)
    idle = None if args.keep else never_updates(world, learner, settings)
    if idle is not None:  # said (once every check passed), not silently a run that learns nothing
        print(f"note: {where}: {idle}", file=sys.stderr)
    print(f"training {len(settings.seeds)} x {args.algo} on '{args.task}'"
          f"{' in 3D' if args.flight3d else ''} for {settings.episodes} episodes -> {out}")
    outcome = run_or_resume(spec, out, mode="fresh", init=init, init_parts=args.transfer,
                            carry=carry, keep=args.keep or ())
    _print_final(outcome.result)
    return 0


def _flight(args: argparse.Namespace) -> FlightConfig | None:
    """The 3D simulator's settings (--flight3d), else None."""
    if not args.flight3d:
        return None
    from uavtrack.env.flight3d import FlightConfig, require_flight

    require_flight("--flight3d")
    return FlightConfig()


def _run_spec(args: argparse.Namespace, world: WorldConfig, learner: LearnerConfig,
              settings: TrainSettings, flight: FlightConfig | None,
              safety: SafetyConfig | None) -> RunSpec:
    """The run a new ``train`` trains, with where it comes from (the task, --init, the
    command line, --transfer, --keep)."""
    from uavtrack.train.spec import RunOrigin, RunSpec

    origin = RunOrigin(task=args.task, init=str(args.init) if args.init else None,
                       records_init=True, command=("uavtrack", *args.argv),
                       transfer=tuple(args.transfer or ()), keep=tuple(args.keep or ()))
    return RunSpec.of(world, learner, settings, simulator=flight, safety=safety, origin=origin)


def _check_device(device: Any, where: str) -> None:
    """Refuse a torch device that cannot train here (``settings.check_device``), naming where
    it was given."""
    from uavtrack.train.settings import check_device

    try:
        check_device(device)
    except ConfigError as e:
        raise UsageError(f"{where}: {e}") from None


_TRAIN_OPTIONS = ("episodes", "seeds", "eval_interval", "checkpoint_interval", "keep_best",
                  "tensorboard", "device")
"""train options that are also [train] keys of --config."""


def _check_conflicts(args: argparse.Namespace, overrides: dict[str, dict[str, Any]],
                     where: str) -> None:
    """A one-line UsageError naming both places when a setting is given as an option and in
    the --config file with different values (the same value twice is fine; [world] keys
    refine the --task preset and conflict with nothing)."""
    pairs = [("algo", "learner", "algo"), *((k, "train", k) for k in _TRAIN_OPTIONS)]
    for option, table, key in pairs:
        given, tables = getattr(args, option), overrides.get(table, {})
        if given is None or key not in tables or _same_value(given, tables[key]):
            continue
        shown = ",".join(map(str, given)) if isinstance(given, list) else given
        flag = "--" + option.replace("_", "-")
        raise UsageError(f"{flag}{'' if given is True else f' {shown}'} on the command line and "
                         f"[{table}] {key} = {json.dumps(tables[key])} in {where} disagree; "
                         "give the setting in one place")
    enabled = overrides.get("safety", {}).get("enabled")
    if args.shield and enabled is False:
        raise UsageError(f"--shield on the command line and [safety] enabled = false in {where} "
                         "disagree; give the setting in one place")


def _train_safety(args: argparse.Namespace, overrides: dict[str, dict[str, Any]],
                  where: str) -> SafetyConfig | None:
    """The safety filter a new run trains through (``--shield`` or ``[safety] enabled``), or
    None."""
    if overrides.get("fallback"):  # said, not silently ignored
        raise UsageError(f"{where}: [fallback] hands a trained policy over to guidance in "
                         "evaluate and animate; train does not use it")
    from uavtrack.safety import safety_config

    safety = safety_config(overrides.get("safety", {}), f"[safety] of {where}")
    if not (args.shield or safety.enabled):
        return None
    return dataclasses.replace(safety, enabled=True)


_RESUME_FIXED = ("episodes", "seeds", "config", "algo", "task", "init", "transfer", "keep",
                 "eval_interval", "checkpoint_interval", "keep_best", "device", "out", "force",
                 "flight3d", "shield", "separation")
"""train options a resumed run takes from its config.json: given with --resume, refused.
--no-progress, --threads and --tensorboard apply (they do not change the run's results)."""


def _run_config(run_dir: Path) -> dict[str, Any]:
    """The config.json of a run to resume; ConfigError naming it if it is damaged."""
    from uavtrack.train.spec import read_config

    path = run_dir / "config.json"
    if not path.is_file():
        raise UsageError(f"{run_dir} is not a run directory (no config.json)")
    config = read_config(path)
    if "team_train" in config:
        raise UsageError(f"{run_dir} is a team run: team runs do not resume (train it again "
                         "with --force)")
    return config


def _check_run_identity(run_dir: Path, spec: RunSpec, latest: Checkpoint | None) -> None:
    """``train --resume``: refuse, naming the first differing field, a config.json that no
    longer describes the run its checkpoint (else its marker) was written for; a run from
    before the identity record resumes unchecked."""
    from uavtrack.storage import run_directory as rundir
    from uavtrack.train.identity import check_same

    current = spec.identity()
    where = str(run_dir / "config.json")
    fix = "restore config.json, or start a new run in another directory"
    if latest is not None:
        check_same(latest.meta.get("identity"), current, f"checkpoint {latest.path}", where, fix)
    marker = rundir.read_marker(run_dir) or {}
    check_same(marker.get("identity"), current, f"the run's marker {run_dir / rundir.MARKER}",
               where, fix)


def _restart_init(run_dir: Path, spec: RunSpec) -> Checkpoint | None:
    """The ``--init`` policy of a run to start again (None if it had none); a curriculum
    stage is refused, as its start (transfer, carried state) belongs to its curriculum."""
    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt

    if spec.origin.stage is not None:
        raise UsageError(f"{run_dir} is a curriculum stage without a usable checkpoint; "
                         "continue its curriculum with 'uavtrack curriculum --resume'")
    if not spec.origin.init:
        return None
    return ckpt.load_checkpoint(resolve_policy_path(spec.origin.init))


def _check_transfer(transfer: Sequence[str] | None, init: str | Path | None, algo: str
                    ) -> None:
    """A one-line UsageError for a --transfer that names no --init or another learner's
    networks."""
    from uavtrack.agents.ppo import PPO_PARTS
    from uavtrack.agents.state import PARTS

    if not transfer:
        return
    if init is None:
        raise UsageError(f"--transfer {','.join(transfer)} needs --init: the policy to take "
                         "the networks from")
    allowed = PPO_PARTS if algo == "ppo" else PARTS
    bad = [n for n in transfer if n not in allowed]
    if bad:
        raise UsageError(f"--transfer {','.join(bad)}: a {algo} learner's networks are "
                         f"{', '.join(allowed)}")


def _carry_source(init: str | Path | None, keep: Sequence[str], algo: str
                  ) -> Checkpoint | None:
    """The training checkpoint ``train --keep`` carries from: the latest good one of the
    --init run (None without --keep)."""
    from uavtrack.policies import pretrained
    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt

    if not keep:
        return None
    if init is None:
        raise UsageError(f"--keep {','.join(keep)} needs --init RUN: the run to carry it from")
    if algo == "ppo":
        raise UsageError("--keep carries an off-policy learner's replay, Adam state or noise "
                         "schedule; PPO keeps none of them between runs")
    if pretrained.is_pretrained(str(init)):
        raise UsageError(f"--keep needs a training run to carry from; {init} is a shipped "
                         "policy (its actor only)")
    source = resolve_policy_path(init).parent
    carry = ckpt.latest_good_checkpoint(source / "checkpoints")
    if carry is None:
        raise UsageError(f"--keep {','.join(keep)}: {source} has no usable training checkpoint "
                         f"in {source / 'checkpoints'}")
    return carry


def _print_final(result: Any) -> None:
    from uavtrack.report import format_table, metrics_table

    means = result.final.agent_means()
    print(f"final policy on {result.final.metrics['return'].shape[1]} test episodes "
          f"({len(means['return'])} agents):")
    print(format_table(metrics_table(means, ("return", "success", "tracking_ratio", "collided",
                                             "lost"))))
    print(f"run directory: {result.run_dir}")
