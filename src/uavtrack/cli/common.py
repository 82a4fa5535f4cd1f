"""What several commands share: the parser's class and option types, the --config file
(``read_overrides``), run directories (``_check_out``), the policy's world (``_policy_world``),
the safety filter (``_shield``) and the guidance fallback (``_fallback``).

Nothing here imports torch at module level: the torch-free commands (demo, evaluate, animate)
load through it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, TypeAlias

from uavtrack.agents.config import ALGOS
from uavtrack.config import CONDITIONS
from uavtrack.errors import ConfigError, UsageError
from uavtrack.limits import MAX_COUNT, OPTIONS, TRAIN, Range
from uavtrack.options import (
    DEFAULT_THREADS,
    MAX_SEEDS,
    check_value_and_randomisation,
    checked_world,
    parse_seeds,
)

if TYPE_CHECKING:
    from uavtrack.config import WorldConfig
    from uavtrack.evaluation import Policy
    from uavtrack.policies.saved import SavedPolicy
    from uavtrack.safety import SafetyFilter

SHIPPED_CONDITIONS = ", ".join(f"'{c}'" for c in CONDITIONS)
ALGO_CHOICES = ALGOS  # the learners, in the order the help lists them
_CONFIG_TABLES = {"world", "learner", "train", "safety", "fallback", "team"}
TEAM_TABLE_KEYS = ("worlds", "eval_every", "eval_episodes", "separation")
"""The [team] table: what a team run (train --task multi) does besides [train] episodes and
seeds (uavtrack.multi.train.TeamTrainSettings)."""


# ----------------------------------------------------------------------------- arguments
def _int_in(rng: Range, what: str) -> Callable[[str], int]:
    """An argparse type: an integer in ``rng`` (uavtrack.limits), else "expected <what>, got
    '<text>'" (not an integer, or below the range) or "must be at most N, got '<text>'"."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        why = rng.problem(value)
        if why is not None:
            if rng.low is not None and value < rng.low:
                raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
            raise argparse.ArgumentTypeError(f"{why}, got {text!r}")
        return value

    return parse


_positive_int = _int_in(Range(1, MAX_COUNT, integer=True), "a positive integer")
_seed = _int_in(OPTIONS["--seed"], "a non-negative seed")  # an episode seed: 0 is one
_episodes = _int_in(OPTIONS["--episodes"], "a positive integer")  # evaluate, demo
_train_episodes = _int_in(TRAIN["episodes"], "a positive integer")
_interval = _int_in(TRAIN["eval_interval"], "a positive integer")  # TRAIN's, for both
_threads = _int_in(OPTIONS["--threads"], "a positive integer")
_cpus = _int_in(OPTIONS["--cpus"], "a positive integer")
_fps = _int_in(OPTIONS["--fps"], "a positive integer")
_seed_count = _int_in(Range(1, MAX_SEEDS, integer=True, why="one agent each"),
                      "a positive integer")


def _note_cpus(cpus: int | None, option: str = "--cpus") -> None:
    """A note (not an error) when ``cpus`` asks Ray for more CPUs than this machine has: Ray
    then runs more trials at once than there are cores, each slower, with the same results."""
    from uavtrack.limits import cpu_note

    note = cpu_note(cpus, option, "trials")
    if note is not None:
        print(f"note: {note}", file=sys.stderr)


def _seed_list(text: str) -> list[int]:
    """--seeds: ``parse_seeds`` as an argparse type."""
    try:
        return parse_seeds(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _existing_file(text: str) -> Path:
    """An existing file (an argparse type)."""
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
    """An existing file or directory (an argparse type)."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text!r} does not exist")
    return path


def _policy_source(text: str) -> Path:
    """An existing run or checkpoint path, 'pretrained:NAME' (a shipped policy), or the word
    'pursuit' (the guidance baseline)."""
    from uavtrack.policies import pretrained

    if pretrained.is_pretrained(text):
        name = text.removeprefix(pretrained.PREFIX)
        if name not in pretrained.NAMES:
            raise argparse.ArgumentTypeError(
                f"unknown pretrained policy {text!r}; shipped: "
                f"{', '.join(pretrained.PREFIX + n for n in pretrained.NAMES)}")
        return Path(text)
    return Path(text) if text == "pursuit" else _existing_path(text)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): ``uavtrack train: error: ...``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


Subparsers: TypeAlias = "argparse._SubParsersAction[_Parser]"
"""What each command's ``add_arguments`` adds its parser to."""

FALLBACK_HELP = ("hand the command to pursuit guidance while the target estimate is faster "
                 "than any the policy was trained on and no beam sees an obstacle "
                 "(uavtrack.fallback, docs/model.md §11; parameters: the [fallback] table of "
                 "--config, whose enabled = true also switches it on); adds fallback_share to "
                 "the metrics")
SEPARATION_HELP = ("teams: fly every UAV's command through the separation filter, which keeps it "
                   "clear of its observed teammates (uavtrack.multi.separation); with --shield "
                   "also the safety filter on its own beams; adds shield_interventions")
TRAIN_SEPARATION_HELP = ("teams: train through the separation filter, which keeps each UAV "
                         "clear of its observed teammates (uavtrack.multi.separation; with "
                         "--shield the safety filter after it): the transitions hold the command "
                         "the UAVs received, and validations fly through it too ([team] "
                         "separation = true) (default: off)")

THREADS_HELP = (f"torch CPU threads (default: {DEFAULT_THREADS}; 2 helps only many seeds on an "
                "idle machine)")


def field_default(cls: type, name: str) -> Any:
    """The default of dataclass ``cls``'s field ``name``: a default written once, in the
    dataclass, for the options and help texts that repeat it."""
    (field,) = (f for f in dataclasses.fields(cls) if f.name == name)
    return field.default


# ---------------------------------------------------------------------- the --config file
def read_overrides(path: Path | None) -> dict[str, dict[str, Any]]:
    """The tables of a --config file (none without one), each checked for unknown keys."""
    if path is None:
        return {}
    from uavtrack.storage.files import read_toml

    data = read_toml(path)
    unknown = set(data) - _CONFIG_TABLES
    if unknown:
        raise ConfigError(f"{path}: unknown tables {sorted(unknown)}; allowed: "
                          f"{sorted(_CONFIG_TABLES)}")
    for key, value in data.items():
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: [{key}] must be a table")
    check_value_and_randomisation(data.get("world"), str(path))
    _check_keys(data, path)
    return data


def _check_keys(data: dict[str, dict[str, Any]], path: Path) -> None:
    """Unknown keys of a --config [learner] or [train] table are errors in every command
    ([world] keys are checked by world_config)."""
    from uavtrack.agents.config import LearnerConfig
    from uavtrack.fallback import fallback_config
    from uavtrack.options import config_keys
    from uavtrack.safety import safety_config
    from uavtrack.train.settings import TrainSettings

    for table, cls in (("learner", LearnerConfig), ("train", TrainSettings)):
        unknown = set(data.get(table, {})) - config_keys(cls)
        if unknown:
            raise ConfigError(f"{path}: [{table}] has unknown keys {sorted(unknown)} for "
                              f"{cls.__name__}")
    unknown = set(data.get("team", {})) - set(TEAM_TABLE_KEYS)
    if unknown:
        raise ConfigError(f"{path}: [team] has unknown keys {sorted(unknown)}; allowed: "
                          f"{list(TEAM_TABLE_KEYS)}")
    if "safety" in data:
        safety_config(data["safety"], f"{path}: [safety]")
    if "fallback" in data:
        fallback_config(data["fallback"], f"{path}: [fallback]")


def _source(path: Path | None) -> str:
    """What a config error names: the --config file, else the command line."""
    return str(path) if path is not None else "command line"


def _table(data: dict[str, Any], key: str) -> dict[str, Any]:
    """``data[key]`` when it is a table (a dict), else an empty one."""
    value = data.get(key)
    return value if isinstance(value, dict) else {}


# ------------------------------------------------------------------------ run directories
def _check_out(out: Path, force: bool, sources: dict[str, Path | None] | None = None) -> None:
    """Lock ``out`` for this command; refuse to write over another run unless --force, and
    with --force remove only what uavtrack wrote there (refused if anything else is there, or
    if one of the command's ``sources``, option -> path, lies in ``out``)."""
    from uavtrack.limits import check_output_dir
    from uavtrack.storage import run_directory as rundir

    if force:  # every source is checked before anything is touched
        rundir.check_sources(out, sources or {})
    check_output_dir(out)  # a file, under a file, not writable: one line, before the lock
    rundir.acquire(out)  # one writer per run directory; released when the command ends
    if rundir.visible_entries(out) and not force:
        raise UsageError(f"{out} already holds files (another run?); choose another --out, "
                         "continue it with --resume, or pass --force to overwrite")
    if force:
        rundir.clear_run(out)


def _refuse_with_resume(args: argparse.Namespace, fixed: Sequence[str]) -> None:
    """A one-line UsageError naming the first option in ``fixed`` given with --resume."""
    for name in fixed:
        value = getattr(args, name, None)
        if value is not None and value is not False:
            option = "--" + name.replace("_", "-")
            raise UsageError(f"{option} cannot be used with --resume: a resumed run keeps the "
                             "settings it started with; start a new run (another --out) to "
                             "change them")


def _same_value(a: Any, b: Any) -> bool:
    """Equal as settings: the same type family and value (a list and a tuple alike)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


# ------------------------------------------------------------ policies, filter, fallback
def _policy_world(policy: SavedPolicy, task: str | None, overrides: dict[str, Any],
                  config: Path | None) -> WorldConfig:
    """The policy's training world as its tests fly it, with ``overrides`` (--config) on top
    (the world of ``LoadedPolicy.make_env`` too)."""
    from uavtrack.policies.saved import policy_world

    where = f"world of {policy.path}" + (f" with {config}" if config else "")
    return policy_world(policy, task, overrides, where)


def _shield(args: argparse.Namespace, cfg: WorldConfig, policy: Any = None
            ) -> SafetyFilter | None:
    """The safety filter ``evaluate`` flies through (``--shield`` or ``[safety] enabled``):
    the [safety] table of --config, else that of the run that trained ``policy`` through a
    filter, else the defaults."""
    from uavtrack.limits import check_safety
    from uavtrack.safety import SafetyFilter, safety_config

    given = read_overrides(args.config).get("safety")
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
    check_safety(cfg, safety, f"[safety] of {_source(args.config)}")  # before its table
    return SafetyFilter.for_world(cfg, safety)


def refuse_separation(args: argparse.Namespace) -> None:
    """``--separation`` keeps teammates apart: a single-UAV world has none."""
    if getattr(args, "separation", False):
        raise UsageError("--separation keeps the UAVs of a team apart: it needs a team world "
                         "(--task multi, or [world] num_uavs > 1)")


def _fallback(args: argparse.Namespace, cfg: WorldConfig, policy: Policy) -> Policy:
    """``policy`` behind the guidance fallback when ``--fallback`` or ``[fallback] enabled``
    asks for it (parameters: the [fallback] table of --config), else ``policy`` itself."""
    from uavtrack.fallback import GuidanceFallback, fallback_config

    config = fallback_config(read_overrides(args.config).get("fallback", {}),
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
    from uavtrack.policies.source import load_any_policy

    tables = read_overrides(args.config)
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

