"""The ``uavtrack`` command line. Wrong input gets a one-line error and exit code 2.

Every option has a default; ``uavtrack COMMAND --help`` explains each. Options and config files
are validated before any work starts.

Exit codes: 0 done; 1 training stopped (:class:`~uavtrack.errors.TrainingError`); 2 bad input:
an argparse error, any other :class:`~uavtrack.errors.UavtrackError` (config, usage,
checkpoint, data) or an ``OSError`` (a path that cannot be read or written); 130 interrupted.
Anything else is a bug and keeps its traceback. ``UAVTRACK_DEBUG=1`` shows the traceback of the
exit-2 errors too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from uavtrack import __version__
from uavtrack.config import CONDITIONS, TASKS
from uavtrack.errors import ConfigError, CurriculumError, TrainingError, UavtrackError, UsageError
from uavtrack.evaluation import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET
from uavtrack.options import MAX_SEEDS, checked_world, make_config, parse_seeds, set_threads

SHIPPED_CONDITIONS = ", ".join(f"'{c}'" for c in CONDITIONS)

if TYPE_CHECKING:
    import numpy as np

    from uavtrack.config import WorldConfig
    from uavtrack.evaluation import Policy
    from uavtrack.policy_source import SavedPolicy
    from uavtrack.safety import SafetyConfig, SafetyFilter
    from uavtrack.train.checkpoint import Checkpoint

__all__ = ["UsageError", "build_parser", "main", "make_config"]

ALGO_CHOICES = ("ddpg", "mn-ddpg", "td3", "ppo", "sac")
_CONFIG_TABLES = {"world", "learner", "train", "safety", "fallback"}
_RUN_CONFIG_KEYS = ("world", "learners", "train")


# ----------------------------------------------------------------------------- arguments
def _int_at_least(minimum: int, what: str) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``, else "expected <what>, got '<text>'"."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1, "a positive integer")
_seed = _int_at_least(0, "a non-negative seed")  # an episode seed: 0 is one


def _seed_list(text: str) -> list[int]:
    """--seeds: ``parse_seeds`` as an argparse type."""
    try:
        return parse_seeds(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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


def _existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"file {text!r} does not exist")
    return path


def _config_file(text: str) -> Path:
    """A TOML file, or the name of a shipped condition set (e.g. 'field')."""
    from uavtrack.config import conditions_path

    path = Path(text)
    if not path.is_file() and text in CONDITIONS:
        return conditions_path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(
            f"file {text!r} does not exist (shipped condition sets: {', '.join(CONDITIONS)})")
    return path


def _existing_path(text: str) -> Path:
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text!r} does not exist")
    return path


def _policy_source(text: str) -> Path:
    """An existing run or checkpoint path, 'pretrained:NAME' (a shipped policy), or the word
    'pursuit' (the guidance baseline)."""
    from uavtrack import pretrained

    if pretrained.is_pretrained(text):
        name = text.removeprefix(pretrained.PREFIX)
        if name not in pretrained.NAMES:
            raise argparse.ArgumentTypeError(
                f"unknown pretrained policy {text!r}; shipped: "
                f"{', '.join(pretrained.PREFIX + n for n in pretrained.NAMES)}")
        return Path(text)
    return Path(text) if text == "pursuit" else _existing_path(text)


def _policy_file(text: str) -> Path:
    """A saved policy: a run, a checkpoint or 'pretrained:NAME'."""
    if text == "pursuit":
        raise argparse.ArgumentTypeError("'pursuit' is a guidance law, not a saved policy")
    return _policy_source(text)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): ``uavtrack train: error: ...``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


FALLBACK_HELP = ("hand the command to pursuit guidance while the target estimate is faster "
                 "than any the policy was trained on and no beam sees an obstacle "
                 "(uavtrack.fallback, docs/model.md §11; parameters: the [fallback] table of "
                 "--config, whose enabled = true also switches it on); adds fallback_share to "
                 "the metrics")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="uavtrack",
        description="UAV maneuvering-target tracking with DDPG, MN-DDPG, TD3 and transfer "
                    "learning by task decomposition.",
    )
    parser.add_argument("--version", action="version", version=f"uavtrack {__version__}",
                        help="print the package version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    tasks = sorted(TASKS)

    p = sub.add_parser("demo", help="fly the classical pursuit policy; write a trajectory PNG")
    p.add_argument("--out", default="demo", help="output directory (default: %(default)s)")
    p.add_argument("--task", choices=tasks, default="obstacles",
                   help="task to fly (default: %(default)s)")
    p.add_argument("--seed", type=_seed, default=0, help="first episode seed (default: 0)")
    p.add_argument("--episodes", type=_positive_int, default=50,
                   help="episodes to evaluate for the summary (default: %(default)s)")

    p = sub.add_parser("train", help="train one learner on one task, one agent per seed")
    p.add_argument("--task", choices=tasks, default=None,
                   help="cv: sub-task 1, maneuver: sub-task 2, obstacles: final task "
                        "(default: cv)")
    p.add_argument("--algo", choices=ALGO_CHOICES, default=None,
                   help="learner (default: mn-ddpg)")
    p.add_argument("--episodes", type=_positive_int, default=None,
                   help="training episodes per agent (default: [train] episodes of --config, "
                        "else 300)")
    p.add_argument("--seeds", type=_seed_list, default=None,
                   help="one agent per seed, trained side by side: '0,1,2' or '0-4' "
                        "(default: [train] seeds of --config, else 0)")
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
    p.add_argument("--eval-interval", type=_positive_int, default=None,
                   help="environment steps between evaluations (default: 10000)")
    p.add_argument("--checkpoint-interval", type=_positive_int, default=None,
                   help="environment steps between resumable checkpoints (default: 20000)")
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
    p.add_argument("--device", default=None, help="torch device, e.g. cpu or cuda (default: cpu)")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="torch CPU threads (default: 1; 2 helps only many seeds on an idle "
                        "machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("evaluate", help="evaluate a saved policy on the fixed test seeds")
    p.add_argument("checkpoint", type=_policy_source,
                   help="a run directory, its policy.json, a curriculum directory (its final "
                        "stage), pretrained:NAME, an exported actor card (STEM.json), an ONNX "
                        "file (.onnx, needs the onnx extra), a Stable-Baselines3 model (.zip, "
                        "needs the sb3 extra), or 'pursuit' for the classical guidance baseline")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task (default: the task the policy was trained on; needed for a model "
                        "that records none, e.g. a Stable-Baselines3 .zip)")
    p.add_argument("--episodes", type=_positive_int, default=100,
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
    p.add_argument("--grid", action="store_true",
                   help="fly E5's robustness grid instead of one world: wind, gusts, GNSS, "
                        "sensor noise, missed detections, beams, actuator lag, clutter, agile "
                        "targets and 'field', one at a time on top of the test world; one row "
                        "per condition")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (drawn on a terminal only: per condition with --grid, "
                        "else per step of an evaluation that lasts over a second)")

    p = sub.add_parser("plot", help="learning curves and a test episode of a run (PNG)")
    p.add_argument("run_dir", type=_existing_path, help="run directory")
    p.add_argument("--window", type=_positive_int, default=20,
                   help="moving-average window of the learning curve (default: %(default)s)")

    p = sub.add_parser("curriculum",
                       help="the main job: sub-task 1 -> N1 -> sub-task 2 -> N2 -> final task")
    p.add_argument("--config", type=_existing_file, default=None,
                   help="curriculum TOML (default: the shipped presets/curriculum.toml)")
    p.add_argument("--preset", choices=("curriculum", "quick", "field", "flight"), default=None,
                   help="shipped curriculum to run when --config is not given; 'quick' is a "
                        "few-minute first run, 'field' trains a policy robust to the field "
                        "conditions, 'flight' one for the 3D fixed-wing's limits (default: "
                        "curriculum)")
    p.add_argument("--seeds", type=_seed_list, default=None,
                   help="override the curriculum's seeds: '0,1,2' or '0-4'")
    p.add_argument("--out", type=Path, default=None,
                   help="run directory (default: runs/curriculum-<preset>)")
    p.add_argument("--resume", type=_existing_path, default=None, metavar="RUN_DIR",
                   help="continue an interrupted curriculum (finished stages are skipped)")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it holds another run")
    p.add_argument("--tensorboard", action="store_true",
                   help="also log live metrics for TensorBoard, one run per stage and agent "
                        "under OUT/<stage>/tensorboard (needs the tensorboard package; "
                        "[train] tensorboard): tensorboard --logdir OUT")
    p.add_argument("--shield", action="store_true",
                   help="train every stage through the safety filter (docs/model.md §10), as "
                        "a top-level [safety] enabled = true; a stage's own [stage.safety] "
                        "enabled = false leaves it out (default: as the file says)")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="torch CPU threads (default: 1; 2 helps only many seeds on an idle "
                        "machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("reproduce", help="the paper's experiments E1-E4; E5 robustness, E6 "
                                         "where noise and transfer pay off, E7 sim-to-sim "
                                         "transfer (figures, tables)")
    p.add_argument("experiment", choices=("e1", "e2", "e3", "e4", "e5", "e6", "e7", "e8",
                                          "all"),
                   help="e1-e4: the paper's experiments; e5: robustness (docs/model.md §8); "
                        "e6: learners x agility and clutter, on the sweep engine "
                        "(docs/results/e6); e7: the 2D policy in the 3D simulator, zero-shot "
                        "and fine-tuned (needs the flight extra); e8: safety and "
                        "generalisation, the shipped policies and pursuit guidance without and "
                        "through the safety filter ([safety] of --config) over E5's grid and "
                        "past the training ranges (docs/results/e8); all: e1-e4")
    p.add_argument("--seeds", type=_positive_int, default=None,
                   help="training seeds per learner (default: 5; e6: its sweep files' 10)")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce"),
                   help="output directory (default: %(default)s)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiply every episode budget (e.g. 0.1 for a quick look; "
                        "default: %(default)s)")
    p.add_argument("--transfer-algos", default="mn-ddpg,td3",
                   help="learners that E4 trains through the whole curriculum "
                        "(default: %(default)s)")
    p.add_argument("--scratch-algos", default="",
                   help="learners that E4 also trains from scratch on the final task besides "
                        "DDPG and MN-DDPG, one run each (e.g. sac,ppo; default: none); with e5, "
                        "E5 flies them over its grid too")
    p.add_argument("--config", type=_existing_file, default=None,
                   help="e8: a TOML file whose [safety] table sets the filter's parameters "
                        "(default: its defaults)")
    p.add_argument("--ray", action="store_true",
                   help="train the experiments' runs side by side on Ray first, one trial "
                        "each (the sweep engine; needs the sweep extra); the same results "
                        "(default: one after another in this process)")
    p.add_argument("--cpus", type=_positive_int, default=None,
                   help="with --ray or e6: CPUs of the local Ray (default: all of this "
                        "machine's)")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="with --ray or e6: join this Ray cluster instead (docs/sweeps.md)")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="torch CPU threads (default: 1; 2 helps only many seeds on an idle "
                        "machine)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("sweep", help="a sweep over world, learner, training or curriculum "
                                     "settings on Ray Tune (needs the sweep extra)")
    p.add_argument("sweep", nargs="?", default=None, metavar="SWEEP.toml",
                   help="the sweep file: [sweep] seeds, metrics, ...; [base] a run or a "
                        "curriculum; [space] the parameters (docs/sweeps.md); or a shipped "
                        "one: 'quick', or E6's e6-scratch, e6-curriculum, e6-fast-scratch, "
                        "e6-fast-curriculum")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep directory (default: runs/sweep-<name>)")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="join the Ray cluster whose head listens there (`ray start --head "
                        "--port PORT`) (default: start a local Ray on this machine)")
    p.add_argument("--cpus", type=_positive_int, default=None,
                   help="CPUs of the local Ray (default: all of this machine's)")
    p.add_argument("--resume", type=_existing_path, default=None, metavar="DIR",
                   help="continue an interrupted sweep: finished trials are kept, interrupted "
                        "ones continue from their checkpoints")

    p = sub.add_parser("export", help="write one agent's actor for onboard use (NumPy or ONNX)")
    p.add_argument("checkpoint", type=_policy_source,
                   help="a run directory, its policy.json, or pretrained:NAME")
    p.add_argument("--agent", type=int, default=0, help="agent index (default: 0)")
    p.add_argument("--out", type=Path, default=Path("actor"),
                   help="output stem: writes STEM.safetensors (or STEM.onnx) and STEM.json "
                        "(default: actor)")
    p.add_argument("--format", choices=("safetensors", "onnx"), default="safetensors",
                   help="safetensors: nn.Sequential state dict for NumpyActor or torch; onnx: "
                        "an ONNX model for onnxruntime, needs the onnx extra "
                        "(default: %(default)s)")
    p.add_argument("--shield", action="store_true",
                   help="put the safety filter's parameters (for the policy's test world, the "
                        "[safety] table of --config) into the card: "
                        "uavtrack.onboard.ShieldedActor flies the actor through it")
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file whose [world] table changes the world the filter is built "
                        "for and whose [safety] table sets its parameters")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task of the filter's world (default: the policy's)")

    p = sub.add_parser("animate", help="fly one test episode and write it as a GIF (or MP4): "
                                       "the world beside the distance to the target")
    p.add_argument("checkpoint", metavar="POLICY", type=_policy_source,
                   help="what 'uavtrack evaluate' takes: a run directory, its policy.json, a "
                        "curriculum directory (its final stage), pretrained:NAME, an exported "
                        "actor card, an ONNX file, a Stable-Baselines3 .zip, or 'pursuit'")
    p.add_argument("--task", choices=tasks, default=None,
                   help="task (default: the task the policy was trained on; obstacles for "
                        "pursuit; needed for a model that records none)")
    p.add_argument("--seed", type=int, default=TEST_SEED_OFFSET,
                   help="seed of the episode (default: %(default)s, the first test episode)")
    p.add_argument("--out", type=Path, default=Path("episode.gif"),
                   help="output file, .gif (needs imageio) or .mp4 (also imageio-ffmpeg) "
                        "(default: %(default)s)")
    p.add_argument("--config", type=_config_file, default=None,
                   help="TOML file whose [world] table changes the world, or a shipped "
                        f"condition set: {SHIPPED_CONDITIONS} (as for evaluate)")
    p.add_argument("--agent", type=int, default=0,
                   help="which agent of a multi-seed run flies (default: 0)")
    p.add_argument("--shield", action="store_true",
                   help="fly through the safety filter (parameters: the [safety] table of "
                        "--config) and mark where it changed the command")
    p.add_argument("--fallback", action="store_true", help=FALLBACK_HELP)
    p.add_argument("--every", type=_positive_int, default=2,
                   help="a frame every EVERY steps, and the last step (default: %(default)s)")
    p.add_argument("--fps", type=_positive_int, default=15,
                   help="frames per second (default: %(default)s)")
    return parser


# ------------------------------------------------------------------------------ commands
def _read_overrides(path: Path | None) -> dict[str, dict[str, Any]]:
    if path is None:
        return {}
    from uavtrack.io import read_toml

    data = read_toml(path)
    unknown = set(data) - _CONFIG_TABLES
    if unknown:
        raise ConfigError(f"{path}: unknown tables {sorted(unknown)}; allowed: "
                          f"{sorted(_CONFIG_TABLES)}")
    for key, value in data.items():
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: [{key}] must be a table")
    _check_keys(data, path)
    return data


def _check_keys(data: dict[str, dict[str, Any]], path: Path) -> None:
    """Unknown keys of a --config [learner] or [train] table are errors in every command
    ([world] keys are checked by world_config)."""
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.fallback import fallback_config
    from uavtrack.safety import safety_config
    from uavtrack.train.settings import TrainSettings

    for table, cls in (("learner", LearnerConfig), ("train", TrainSettings)):
        unknown = set(data.get(table, {})) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ConfigError(f"{path}: [{table}] has unknown keys {sorted(unknown)} for "
                              f"{cls.__name__}")
    if "safety" in data:
        safety_config(data["safety"], f"{path}: [safety]")
    if "fallback" in data:
        fallback_config(data["fallback"], f"{path}: [fallback]")


def _source(path: Path | None) -> str:
    """What a config error names: the --config file, else the command line."""
    return str(path) if path is not None else "command line"


def _check_out(out: Path, force: bool, sources: dict[str, Path | None] | None = None) -> None:
    """Lock ``out`` for this command; refuse to write over another run unless --force, and
    with --force remove only what uavtrack wrote there (refused if anything else is there, or
    if one of the command's ``sources``, option -> path, lies in ``out``)."""
    from uavtrack import rundir
    from uavtrack.limits import check_output_dir

    if force:  # every source is checked before anything is touched
        rundir.check_sources(out, sources or {})
    check_output_dir(out)  # a file, under a file, not writable: one line, before the lock
    rundir.acquire(out)  # one writer per run directory; released when the command ends
    if rundir.visible_entries(out) and not force:
        raise UsageError(f"{out} already holds files (another run?); choose another --out, "
                         "continue it with --resume, or pass --force to overwrite")
    if force:
        rundir.clear_run(out)


def _check_device(device: Any, where: str) -> None:
    """Refuse a torch device that cannot train here (``settings.check_device``), naming where
    it was given."""
    from uavtrack.train.settings import check_device

    try:
        check_device(device)
    except ConfigError as e:
        raise UsageError(f"{where}: {e}") from None


def cmd_train(args: argparse.Namespace) -> int:
    from uavtrack import rundir
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.config import WorldConfig
    from uavtrack.limits import check_run
    from uavtrack.policy import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt
    from uavtrack.train.settings import TrainSettings
    from uavtrack.train.trainer import train

    set_threads(args.threads)
    if args.resume is not None:
        run_dir = args.resume
        config = _run_config(run_dir)
        _refuse_with_resume(args, _RESUME_FIXED)
        rundir.acquire(run_dir)  # before anything is read for the run: one writer
        where = str(run_dir / "config.json")
        world = make_config(WorldConfig, config["world"], where)
        if not isinstance(config["learners"], list):
            raise ConfigError(f"{where}: 'learners' must be a list of tables")
        learners = [make_config(LearnerConfig, c, where) for c in config["learners"]]
        if not isinstance(config["train"], dict):
            raise ConfigError(f"{where}: 'train' must be a table")
        saved = {**config["train"], "progress": not args.no_progress}
        if args.tensorboard:  # logging can be switched on for the rest of a run
            saved["tensorboard"] = True
        settings = make_config(TrainSettings, saved, where)
        _check_device(settings.device, where)
        check_run(world, learners, settings, where)  # sizes that cannot fit in memory
        extra = {k: v for k, v in config.items() if k not in _RUN_CONFIG_KEYS}
        # Stopped before its first checkpoint: the whole run again, as its config.json says.
        latest = ckpt.latest_good_checkpoint(run_dir / "checkpoints", "ckpt-*")
        init = _restart_init(run_dir, config) if latest is None else None
        _check_run_identity(run_dir, config, latest)
        keep = [str(k) for k in config.get("keep") or []]
        carry = None
        if latest is None:
            print(f"{run_dir}: no usable checkpoint (stopped before the first); starting the run "
                  "again from its config.json")
            carry = _carry_source(config.get("init"), keep, learners[0].algo)
        result = train(run_dir, world, learners, settings, init=init,
                       init_parts=config.get("transfer"), resume_from=latest,
                       extra_config=extra, carry=carry, keep=keep)
        _print_final(result)
        return 0

    overrides = _read_overrides(args.config)
    where = _source(args.config)
    _check_conflicts(args, overrides, where)  # one value per setting, or an error
    args.task = args.task or "cv"
    safety = _train_safety(args, overrides, where)
    world = checked_world(args.task, overrides.get("world", {}), where)
    learner = make_config(LearnerConfig, {"algo": args.algo or "mn-ddpg",
                                          **overrides.get("learner", {})}, where)
    args.algo = learner.algo  # the one it trains, also when [learner] algo names it
    # A setting comes from its option or from the --config [train] table (never both with
    # different values: _check_conflicts), else its default.
    train_over = {"episodes": 300, "seeds": [0], **overrides.get("train", {})}
    for key in _TRAIN_OPTIONS:
        if getattr(args, key) is not None:
            train_over[key] = getattr(args, key)
    settings = make_config(TrainSettings, {**train_over, "progress": not args.no_progress},
                           where)
    _check_device(settings.device, where)
    check_run(world, [learner], settings, where)  # sizes that cannot fit in memory
    if settings.tensorboard:
        from uavtrack.train.tensorboard import require_tensorboard

        require_tensorboard()  # before the run directory is made
    flight = None
    if args.flight3d:  # before the run directory is made
        from uavtrack.env.flight3d import FlightConfig, require_flight

        require_flight("--flight3d")
        flight = dataclasses.asdict(FlightConfig())
    out = args.out or Path("runs") / f"{args.task}-{args.algo}{'-3d' if args.flight3d else ''}"
    init_path = (None if args.init is None or str(args.init).startswith("pretrained:")
                 else args.init)
    _check_out(out, args.force, {"--init": init_path, "--config": args.config})
    _check_transfer(args.transfer, args.init, args.algo)
    init = None
    if args.init is not None:
        init = ckpt.load_checkpoint(resolve_policy_path(args.init))
    carry = _carry_source(args.init, args.keep or [], args.algo)
    extra = {"task": args.task, "init": str(args.init) if args.init else None,
             "command": ["uavtrack", *args.argv]}
    if args.transfer:
        extra["transfer"] = args.transfer
    if args.keep:
        extra["keep"] = args.keep
    if flight is not None:
        extra["flight3d"] = flight
    if safety is not None:
        extra["safety"] = safety
    print(f"training {len(settings.seeds)} x {args.algo} on '{args.task}'"
          f"{' in 3D' if args.flight3d else ''} for {settings.episodes} episodes -> {out}")
    result = train(out, world, learner, settings, init=init, init_parts=args.transfer,
                   extra_config=extra, carry=carry, keep=args.keep or ())
    _print_final(result)
    return 0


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


def _same_value(a: Any, b: Any) -> bool:
    """Equal as settings: the same type family and value (a list and a tuple alike)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _train_safety(args: argparse.Namespace, overrides: dict[str, dict[str, Any]],
                  where: str) -> dict[str, Any] | None:
    """The safety filter a new run trains through (``--shield`` or ``[safety] enabled``), as
    its config.json records it, or None."""
    if overrides.get("fallback"):  # said, not silently ignored
        raise UsageError(f"{where}: [fallback] hands a trained policy over to guidance in "
                         "evaluate and animate; train does not use it")
    from uavtrack.safety import safety_config

    safety = safety_config(overrides.get("safety", {}), f"[safety] of {where}")
    if not (args.shield or safety.enabled):
        return None
    return {**dataclasses.asdict(safety), "enabled": True}


_RESUME_FIXED = ("episodes", "seeds", "config", "algo", "task", "init", "transfer", "keep",
                 "eval_interval", "checkpoint_interval", "keep_best", "device", "out", "force",
                 "flight3d", "shield")
"""train options a resumed run takes from its config.json: given with --resume, refused.
--no-progress, --threads and --tensorboard apply (they do not change the run's results)."""


def _refuse_with_resume(args: argparse.Namespace, fixed: Sequence[str]) -> None:
    """A one-line UsageError naming the first option in ``fixed`` given with --resume."""
    for name in fixed:
        value = getattr(args, name, None)
        if value is not None and value is not False:
            option = "--" + name.replace("_", "-")
            raise UsageError(f"{option} cannot be used with --resume: a resumed run keeps the "
                             "settings it started with; start a new run (another --out) to "
                             "change them")


def _run_config(run_dir: Path) -> dict[str, Any]:
    """The config.json of a run to resume; ConfigError naming it if it is damaged."""
    from uavtrack.io import read_json

    path = run_dir / "config.json"
    if not path.is_file():
        raise UsageError(f"{run_dir} is not a run directory (no config.json)")
    config = read_json(path, ConfigError)
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: not a run config (a JSON object)")
    missing = [k for k in _RUN_CONFIG_KEYS if k not in config]
    if missing:
        raise ConfigError(f"{path}: not a run config: it lacks {missing}")
    return config


def _check_run_identity(run_dir: Path, config: dict[str, Any], latest: Checkpoint | None
                        ) -> None:
    """``train --resume``: refuse, naming the first differing field, a config.json that no
    longer describes the run its checkpoint (else its marker) was written for; a run from
    before the identity record resumes unchecked."""
    from uavtrack import rundir
    from uavtrack.train.identity import check_same, identity

    current = identity(config)
    where = str(run_dir / "config.json")
    fix = "restore config.json, or start a new run in another directory"
    if latest is not None:
        check_same(latest.meta.get("identity"), current, f"checkpoint {latest.path}", where, fix)
    marker = rundir.read_marker(run_dir) or {}
    check_same(marker.get("identity"), current, f"the run's marker {run_dir / rundir.MARKER}",
               where, fix)


def _restart_init(run_dir: Path, config: dict[str, Any]) -> Checkpoint | None:
    """The ``--init`` policy of a run to start again (None if it had none); a curriculum
    stage is refused, as its start (transfer, carried state) belongs to its curriculum."""
    from uavtrack.policy import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt

    if "stage" in config:
        raise UsageError(f"{run_dir} is a curriculum stage without a usable checkpoint; "
                         "continue its curriculum with 'uavtrack curriculum --resume'")
    if not config.get("init"):
        return None
    return ckpt.load_checkpoint(resolve_policy_path(config["init"]))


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
    from uavtrack import pretrained
    from uavtrack.policy import resolve_policy_path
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


def _table(data: dict[str, Any], key: str) -> dict[str, Any]:
    """``data[key]`` when it is a table (a dict), else an empty one."""
    value = data.get(key)
    return value if isinstance(value, dict) else {}


def _policy_world(policy: SavedPolicy, task: str | None, overrides: dict[str, Any],
                  config: Path | None) -> WorldConfig:
    """The policy's training world as its tests fly it, with ``overrides`` (--config) on top
    (the world of ``LoadedPolicy.make_env`` too)."""
    from uavtrack.policy_source import policy_world

    where = f"world of {policy.path}" + (f" with {config}" if config else "")
    return policy_world(policy, task, overrides, where)


def _shield(args: argparse.Namespace, cfg: WorldConfig, policy: Any = None
            ) -> SafetyFilter | None:
    """The safety filter ``evaluate`` flies through (``--shield`` or ``[safety] enabled``):
    the [safety] table of --config, else that of the run that trained ``policy`` through a
    filter, else the defaults."""
    from uavtrack.safety import SafetyFilter, safety_config

    given = _read_overrides(args.config).get("safety")
    trained = _table(_table(getattr(policy, "meta", None) or {}, "config"), "safety")
    if given is not None:
        safety = safety_config(given, f"[safety] of {_source(args.config)}")
    else:  # the training's parameters; it never switches the filter on by itself
        safety = safety_config({k: v for k, v in trained.items() if k != "enabled"},
                               f"the safety table of {getattr(policy, 'path', 'the policy')}")
    if not (args.shield or safety.enabled):
        if trained:
            print(f"note: {policy.path} was trained through the safety filter; --shield flies "
                  "it as it was trained", file=sys.stderr)
        return None
    return SafetyFilter.for_world(cfg, safety)


def _fallback(args: argparse.Namespace, cfg: WorldConfig, policy: Policy) -> Policy:
    """``policy`` behind the guidance fallback when ``--fallback`` or ``[fallback] enabled``
    asks for it (parameters: the [fallback] table of --config), else ``policy`` itself."""
    from uavtrack.fallback import GuidanceFallback, fallback_config

    config = fallback_config(_read_overrides(args.config).get("fallback", {}),
                             f"[fallback] of {_source(args.config)}")
    if not (getattr(args, "fallback", False) or config.enabled):
        return policy
    meta = getattr(policy, "meta", None)
    if meta is None:
        raise UsageError("--fallback hands a learned policy over to pursuit guidance; "
                         "pursuit guidance itself has nothing to hand over")
    return GuidanceFallback.for_policy(policy, cfg, meta, config,
                                       str(getattr(policy, "path", "the policy")))


def _evaluation_subject(args: argparse.Namespace
                        ) -> tuple[Policy, WorldConfig, int, str, list[str]]:
    """What ``uavtrack evaluate`` flies: (policy, world, agents, source name, agent labels)."""
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.policy_source import load_any_policy

    tables = _read_overrides(args.config)
    overrides = tables.get("world", {})
    unused = sorted(t for t in tables if t not in ("world", "safety", "fallback") and tables[t])
    if unused:  # said, not silently ignored
        print(f"note: evaluate uses only the [world], [safety] and [fallback] tables of "
              f"{args.config}; its {', '.join(f'[{t}]' for t in unused)} table is not used",
              file=sys.stderr)
    if str(args.checkpoint) == "pursuit" and not Path("pursuit").exists():
        cfg = checked_world(args.task or "obstacles", overrides, _source(args.config))
        return PursuitGuidance(cfg), cfg, 1, "pursuit guidance", ["pursuit"]
    # torch's LoadedPolicy, else NumPy's (no torch); a card, ONNX or SB3 file: one agent
    policy = load_any_policy(args.checkpoint)
    cfg = _policy_world(policy, args.task, overrides, args.config)
    k = policy.num_agents
    # One summary per learner when a run trained several side by side (e.g. DDPG and MN-DDPG).
    algos = policy.meta.get("algos") or ["pursuit"] * k
    return policy, cfg, k, str(policy.path), list(algos)


def cmd_evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from uavtrack.evaluation import METRICS, evaluate, test_seeds
    from uavtrack.limits import check_evaluation
    from uavtrack.policy_source import curriculum_final_stage
    from uavtrack.progress import progress_bar
    from uavtrack.report import format_table, metrics_table

    if args.grid and args.flight3d:
        raise UsageError("--grid flies the 2D world's conditions; leave out --flight3d")
    learned, cfg, k, source, algos = _evaluation_subject(args)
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
        from uavtrack.env.flight3d import evaluate_flight

        result = evaluate_flight(policy, cfg, k, seeds, shield=shield)
    else:
        # one tick a step; drawn only past a second (a long evaluation) on a terminal
        with progress_bar(cfg.max_steps, not args.no_progress, unit="step", delay=1.0,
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
    from uavtrack.progress import progress_bar
    from uavtrack.robustness import (
        FALLBACK_METRICS,
        METRICS,
        SHIELD_METRICS,
        condition_grid,
        fly_grid,
        grid_row,
    )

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


def cmd_plot(args: argparse.Namespace) -> int:
    from uavtrack.report import plot_run

    for path in plot_run(args.run_dir, window=args.window):
        print(f"wrote {path}")
    return 0


def cmd_curriculum(args: argparse.Namespace) -> int:
    from uavtrack import rundir
    from uavtrack.io import atomic_write_json, read_toml
    from uavtrack.limits import check_curriculum
    from uavtrack.train.curriculum import parse_curriculum, preset_path, run_curriculum

    set_threads(args.threads)
    if args.resume is not None:
        out = args.resume
        saved = out / "curriculum.json"
        if not saved.is_file():
            raise UsageError(f"{out} is not a curriculum run (no curriculum.json)")
        _refuse_with_resume(args, ("config", "preset", "seeds", "out", "force", "shield"))
        rundir.acquire(out)
        curriculum = parse_curriculum(_saved_curriculum_source(saved), str(saved))
        if args.tensorboard:  # switched on for the stages still to run
            curriculum = dataclasses.replace(
                curriculum, train={**curriculum.train, "tensorboard": True})
    else:
        source = args.config or preset_path(args.preset or "curriculum")
        try:
            data = read_toml(source)
        except ValueError as e:
            raise CurriculumError(str(e)) from None
        _check_curriculum_conflicts(args, data, str(source))
        # Options that change the run are written into its source, so --resume keeps them.
        if args.seeds is not None:
            data["seeds"] = args.seeds
        if args.tensorboard:  # as a [train] key: every stage logs
            data["train"] = {**_table(data, "train"), "tensorboard": True}
        if args.shield:  # as a top-level [safety] key: every stage trains through the filter
            data["safety"] = {**_table(data, "safety"), "enabled": True}
        curriculum = parse_curriculum(data, str(source))
        check_curriculum(curriculum, str(source))  # sizes that cannot fit in memory
        if curriculum.train.get("tensorboard") is True:
            from uavtrack.train.tensorboard import require_tensorboard

            require_tensorboard()  # before the run directory is made
        name = "custom" if args.config else args.preset or "curriculum"
        out = args.out or Path("runs") / f"curriculum-{name}"
        # --force: finished stages would be skipped, not redone
        _check_out(out, args.force, {"--config": args.config})
        rundir.write_marker(out, "curriculum")
        try:
            atomic_write_json(out / "curriculum.json", {"file": str(source), "source": data,
                                                        "resolved": curriculum.to_dict()})
        except (TypeError, ValueError) as e:  # e.g. a TOML date, or nan: JSON holds neither
            raise CurriculumError(f"{source}: {e}") from None
    run_curriculum(curriculum, out, progress=not args.no_progress)
    from uavtrack.experiments import curriculum_report

    report = curriculum_report(curriculum, out)
    print(f"wrote {report}")
    return 0


def _check_curriculum_conflicts(args: argparse.Namespace, data: dict[str, Any],
                                source: str) -> None:
    """--seeds replaces the file's seeds (documented; said when they differ); --shield and
    --tensorboard against the file's top-level ``enabled = false`` / ``tensorboard = false``
    are errors naming both places."""
    for flag, table, key, given in (("--shield", "safety", "enabled", args.shield),
                                    ("--tensorboard", "train", "tensorboard",
                                     args.tensorboard)):
        if given and _table(data, table).get(key) is False:
            raise UsageError(f"{flag} on the command line and [{table}] {key} = false in "
                             f"{source} disagree; give the setting in one place")
    theirs = data.get("seeds")
    if args.seeds is not None and theirs is not None and not _same_value(args.seeds, theirs):
        print(f"note: --seeds {','.join(map(str, args.seeds))} replaces the seeds {theirs} of "
              f"{source}", file=sys.stderr)


def _saved_curriculum_source(saved: Path) -> dict[str, Any]:
    """The curriculum file's content as a run's curriculum.json recorded it."""
    from uavtrack.io import read_json

    record = read_json(saved, CurriculumError)
    source = record.get("source") if isinstance(record, dict) else None
    if not isinstance(source, dict):
        raise CurriculumError(f"{saved}: no 'source' table; not a curriculum run's record")
    return source


def _names(text: str) -> list[str]:
    """A comma-separated option's names, blanks dropped."""
    return [a.strip() for a in text.split(",") if a.strip()]


def cmd_reproduce(args: argparse.Namespace) -> int:
    from uavtrack.experiments import run_experiments

    set_threads(args.threads)
    if not 0 < args.scale <= 10:
        raise UsageError(f"--scale must be in (0, 10], got {args.scale}")
    if args.seeds is not None and args.seeds > MAX_SEEDS:
        raise UsageError(f"--seeds must be at most {MAX_SEEDS}, got {args.seeds}")
    algos = _names(args.transfer_algos)
    bad = [a for a in algos if a not in ALGO_CHOICES]
    if bad or not algos:
        raise UsageError(f"--transfer-algos must list some of {list(ALGO_CHOICES)}, "
                         f"got {args.transfer_algos!r}")
    scratch = _names(args.scratch_algos)
    more = [a for a in ALGO_CHOICES if a not in ("ddpg", "mn-ddpg")]
    if any(a not in more for a in scratch) or len(set(scratch)) < len(scratch):
        raise UsageError(f"--scratch-algos must list some of {more} (DDPG and MN-DDPG always "
                         f"train), each once, got {args.scratch_algos!r}")
    if scratch and args.experiment not in ("e4", "e5", "all"):
        raise UsageError(f"--scratch-algos goes with e4, e5 or all (E4's learners), not "
                         f"{args.experiment}")
    if args.cpus is not None and args.address is not None:
        raise UsageError("--cpus sizes a local Ray; a cluster (--address) has its own")
    if args.experiment == "e8":  # evaluations of shipped policies: nothing to train
        return _reproduce_e8(args)
    if args.config is not None:
        raise UsageError("--config goes with e8 (its [safety] table)")
    if args.experiment == "e6":  # always on the sweep engine
        from uavtrack.sweep.driver import import_ray, probe_address
        from uavtrack.sweep.e6 import e6

        if args.address is not None:
            probe_address(args.address)
        import_ray()
        for path in e6(args.out / "e6", args.seeds, args.scale, not args.no_progress,
                       cpus=args.cpus, address=args.address):
            print(f"wrote {path}")
        return 0
    if (args.cpus is not None or args.address is not None) and not args.ray:
        raise UsageError("--cpus and --address go with --ray (or e6)")
    num_seeds = 5 if args.seeds is None else args.seeds
    if args.ray:
        from uavtrack.sweep.reproduce import train_all

        train_all(args.experiment, args.out, num_seeds, args.scale, algos,
                  address=args.address, cpus=args.cpus, scratch_algos=scratch)
    for path in run_experiments(args.experiment, args.out, num_seeds=num_seeds,
                                scale=args.scale, progress=not args.no_progress,
                                transfer_algos=algos, scratch_algos=scratch):
        print(f"wrote {path}")
    return 0


def _reproduce_e8(args: argparse.Namespace) -> int:
    from uavtrack.safety import safety_config
    from uavtrack.safety_study import EPISODES, e8

    for option in ("seeds", "cpus", "address"):
        if getattr(args, option) is not None:
            raise UsageError(f"--{option} does not go with e8: it trains nothing (it flies the "
                             "shipped policies)")
    if args.ray or args.scratch_algos:
        raise UsageError("--ray and --scratch-algos do not go with e8: it trains nothing")
    tables = _read_overrides(args.config)
    shield = safety_config(tables.get("safety", {}), f"[safety] of {_source(args.config)}")
    episodes = max(1, round(EPISODES * args.scale))
    for path in e8(args.out / "e8", episodes, shield, progress=not args.no_progress):
        print(f"wrote {path}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from uavtrack.sweep.command import run_command

    return run_command(args)


def cmd_export(args: argparse.Namespace) -> int:
    from uavtrack.policy import export_actor, load_policy

    policy = load_policy(args.checkpoint)
    if not 0 <= args.agent < policy.num_agents:
        raise UsageError(f"--agent must be in 0..{policy.num_agents - 1} ({policy.path} holds "
                         f"{policy.num_agents} agents), got {args.agent}")
    shield = None
    if args.shield or args.config:
        cfg = _policy_world(policy, args.task, _read_overrides(args.config).get("world", {}),
                            args.config)
        shield = _shield(args, cfg, policy)
    card = export_actor(policy, args.agent, args.out, format=args.format, shield=shield)
    if args.format == "onnx":
        model = card.with_suffix(".onnx")
        print(f"wrote {model} and its card {card}; run it with "
              f"onnxruntime.InferenceSession({str(model)!r}) (input 'obs', output 'action')")
    else:
        runner = "ShieldedActor" if shield else "NumpyActor"
        print(f"wrote {card} and its weights; run them with "
              f"uavtrack.onboard.{runner}.load({str(card)!r})")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from uavtrack.animate import animate_episode, check_output

    check_output(args.out)  # extension, imageio and encoder, before any work
    if args.seed < 0:
        raise UsageError(f"--seed must be non-negative, got {args.seed}")
    policy, cfg, k, source, algos = _evaluation_subject(args)  # the policy evaluate flies
    if not 0 <= args.agent < k:
        raise UsageError(f"--agent must be in 0..{k - 1} ({source} holds {k} agents), "
                         f"got {args.agent}")
    shield = _shield(args, cfg, policy)
    path = animate_episode(_fallback(args, cfg, policy), cfg, args.seed, args.out,
                           agent=args.agent, every=args.every, fps=args.fps, num_agents=k,
                           label=algos[args.agent], shield=shield)
    print(f"wrote {path}: agent {args.agent} of {source}, episode seed {args.seed}, a frame "
          f"every {args.every} steps at {args.fps} fps")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "train": cmd_train, "evaluate": cmd_evaluate, "plot": cmd_plot,
    "curriculum": cmd_curriculum, "reproduce": cmd_reproduce, "export": cmd_export,
    "animate": cmd_animate, "sweep": cmd_sweep}


def _run(args: argparse.Namespace) -> int:
    if args.command == "demo":
        from uavtrack.demo import run_demo

        summary = run_demo(args.out, task=args.task, seed=args.seed, episodes=args.episodes)
        print(f"wrote {summary['png']}")
        print(f"pursuit guidance on '{args.task}', {args.episodes} episodes: "
              f"return {summary['return']:.1f}, success {summary['success']:.2f}, "
              f"tracking ratio {summary['tracking_ratio']:.2f}, "
              f"collisions {summary['collided']:.2f}")
        return 0
    from uavtrack.rundir import release_all

    try:
        return COMMANDS[args.command](args)
    finally:
        release_all()  # the run directories this command locked


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return _run(args)
    except TrainingError as e:
        print(f"uavtrack {args.command}: training stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"uavtrack {args.command}: interrupted; the last checkpoint is kept "
              "(continue with --resume)", file=sys.stderr)
        return 130
    except ImportError as e:  # ModuleNotFoundError where torch is not installed
        if (e.name or "").partition(".")[0] != "torch" or os.environ.get("UAVTRACK_DEBUG"):
            raise  # another missing module is a bug (optional ones have their own messages)
        print(f"uavtrack {args.command}: error: this command needs PyTorch, which is not "
              "installed: pip install torch (without it, demo, evaluate and animate run)",
              file=sys.stderr)
        return 2
    except (UavtrackError, OSError) as e:
        # Bad input: config, usage, checkpoint and data errors; paths that cannot be read or
        # written. Any other exception is a bug and keeps its traceback.
        if os.environ.get("UAVTRACK_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"uavtrack {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except MemoryError as e:  # a size the up-front checks (uavtrack.limits) did not foresee
        if os.environ.get("UAVTRACK_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else "an allocation failed"
        print(f"uavtrack {args.command}: error: out of memory ({msg}); ask for less: "
              "buffer_size, hidden, batch_size, episodes, max_steps", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

