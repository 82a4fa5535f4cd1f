"""Transfer learning by task decomposition (SPEC 4.3): a declared list of training stages.

A curriculum file (TOML, see ``presets/curriculum.toml``) lists stages; each names its task,
learner, episode budget and, for a transfer stage, the stage it starts from and what it takes
over (actor, critic, their targets). What is not taken over starts fresh: replay buffer,
optimiser state, Gaussian noise schedule, unless ``keep`` lists it. Each stage runs in its own
folder of the run directory; a stage whose policy and final evaluation exist is not run again,
so an interrupted curriculum continues where it stopped.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from uavtrack.agents.actor_critic import ALGOS, PARTS, LearnerConfig
from uavtrack.config import TASKS, WorldConfig, world_config
from uavtrack.io import read_toml
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.trainer import TrainResult, TrainSettings, train

KEEPABLE = ("optimizer", "replay", "noise_schedule")
PRESETS = ("curriculum", "quick")
_STAGE_KEYS = {"name", "task", "episodes", "algo", "init_from", "transfer", "keep", "keep_best",
               "learner", "world"}
_TOP_KEYS = {"seeds", "algo", "eval_episodes", "learner", "world", "train", "stage"}


@dataclass(frozen=True)
class Stage:
    name: str
    task: str
    episodes: int
    algo: str
    init_from: str | None = None
    transfer: tuple[str, ...] = PARTS
    keep: tuple[str, ...] = ()
    learner: dict[str, Any] = field(default_factory=dict)
    world: dict[str, Any] = field(default_factory=dict)
    keep_best: bool | None = None
    """The stage's policy is each agent's best snapshot on the validation seeds
    (TrainSettings.keep_best); None: as the [train] table says (default off)."""

    def learner_config(self) -> LearnerConfig:
        return LearnerConfig(algo=self.algo, **self.learner)

    def world_config(self) -> WorldConfig:
        return world_config(self.task, **self.world)


@dataclass(frozen=True)
class Curriculum:
    stages: tuple[Stage, ...]
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    eval_episodes: int = 200
    train: dict[str, Any] = field(default_factory=dict)
    """Extra TrainSettings fields for every stage (eval_interval, checkpoint_interval, ...)."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class CurriculumError(ValueError):
    """A curriculum file that cannot be run; the message names the file, stage and key."""


def preset_path(name: str) -> Path:
    if name not in PRESETS:
        raise CurriculumError(f"unknown preset {name!r}; choose one of {list(PRESETS)}")
    return Path(str(resources.files("uavtrack") / "presets" / f"{name}.toml"))


def load_curriculum(path: str | Path, seeds: list[int] | None = None) -> Curriculum:
    """Read and validate a curriculum file; ``seeds`` overrides the file's seeds."""
    try:
        data = read_toml(path)
    except ValueError as e:
        raise CurriculumError(str(e)) from None
    return parse_curriculum(data, str(path), seeds)


def parse_curriculum(data: dict[str, Any], where: str = "curriculum",
                     seeds: list[int] | None = None) -> Curriculum:
    def fail(msg: str) -> None:
        raise CurriculumError(f"{where}: {msg}")

    unknown = set(data) - _TOP_KEYS
    if unknown:
        fail(f"unknown keys {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    stages_raw = data.get("stage")
    if not isinstance(stages_raw, list) or not stages_raw:
        fail("needs at least one [[stage]] table")
    default_algo = data.get("algo", "mn-ddpg")
    shared_learner = _table(data, "learner", fail)
    shared_world = _table(data, "world", fail)
    train_extra = _table(data, "train", fail)
    stages: list[Stage] = []
    for i, raw in enumerate(stages_raw):
        label = f"stage {i + 1}" + (f" ({raw.get('name')})" if isinstance(raw, dict) else "")
        if not isinstance(raw, dict):
            fail(f"{label} must be a table")
        unknown = set(raw) - _STAGE_KEYS
        if unknown:
            fail(f"{label}: unknown keys {sorted(unknown)}; allowed: {sorted(_STAGE_KEYS)}")
        name = raw.get("name", f"stage{i + 1}")
        if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
            fail(f"{label}: name must be letters, digits, '-' or '_', got {name!r}")
        if any(s.name == name for s in stages):
            fail(f"{label}: duplicate stage name {name!r}")
        task = raw.get("task")
        if not isinstance(task, str) or task not in TASKS:
            fail(f"{label}: task must be one of {sorted(TASKS)}, got {task!r}")
        episodes = raw.get("episodes")
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            fail(f"{label}: episodes must be a positive integer, got {episodes!r}")
        algo = raw.get("algo", default_algo)
        if not isinstance(algo, str) or algo not in ALGOS:
            fail(f"{label}: algo must be one of {list(ALGOS)}, got {algo!r}")
        init_from = raw.get("init_from")
        if init_from is not None and (not isinstance(init_from, str)
                                      or all(s.name != init_from for s in stages)):
            fail(f"{label}: init_from {init_from!r} is not an earlier stage "
                 f"(earlier: {[s.name for s in stages]})")
        transfer = _names(raw.get("transfer", PARTS if init_from else ()), "transfer", label,
                          fail)
        bad = set(transfer) - set(PARTS)
        if bad:
            fail(f"{label}: transfer may list {list(PARTS)}, got {sorted(bad)}")
        if transfer and init_from is None:
            fail(f"{label}: transfer needs init_from")
        keep = _names(raw.get("keep", ()), "keep", label, fail)
        bad = set(keep) - set(KEEPABLE)
        if bad:
            fail(f"{label}: keep may list {list(KEEPABLE)}, got {sorted(bad)}")
        if keep and init_from is None:
            fail(f"{label}: keep needs init_from")
        keep_best = raw.get("keep_best")
        if keep_best is not None and not isinstance(keep_best, bool):
            fail(f"{label}: keep_best must be true or false, got {keep_best!r}")
        stage = Stage(name, task, episodes, algo, init_from, transfer, keep,
                      {**shared_learner, **_table(raw, "learner", fail)},
                      {**shared_world, **_table(raw, "world", fail)}, keep_best)
        try:  # validate the learner and world settings now, not hours into the run
            stage.learner_config()
            stage.world_config()
        except (TypeError, ValueError) as e:
            fail(f"{label}: {e}")
        if init_from is not None:  # the networks must fit: else it fails after the earlier stage
            source = next(s for s in stages if s.name == init_from)
            for what, get in (("obs_dim", lambda s: s.world_config().obs_dim),
                              ("observation", lambda s: s.world_config().observation),
                              ("hidden", lambda s: s.learner_config().hidden),
                              ("twin_critics", lambda s: s.learner_config().twin_critics)):
                if get(stage) != get(source):
                    fail(f"{label}: cannot start from {init_from!r}: its {what} is "
                         f"{get(source)!r}, this stage's is {get(stage)!r}")
        stages.append(stage)
    seeds = seeds if seeds is not None else data.get("seeds", [0, 1, 2, 3, 4])
    if not isinstance(seeds, list | tuple) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        fail(f"seeds must be a non-empty list of integers, got {seeds!r}")
    eval_episodes = data.get("eval_episodes", 200)
    if isinstance(eval_episodes, bool) or not isinstance(eval_episodes, int) or eval_episodes < 1:
        fail(f"eval_episodes must be a positive integer, got {eval_episodes!r}")
    curriculum = Curriculum(tuple(stages), tuple(seeds), eval_episodes, train_extra)
    try:
        stage_settings(curriculum, stages[0], progress=False)
    except (TypeError, ValueError) as e:
        fail(f"[train]: {e}")
    return curriculum


def _names(value: Any, key: str, label: str, fail: Any) -> tuple[str, ...]:
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        fail(f"{label}: {key} must be a list of names, got {value!r}")
    return tuple(value)


def _table(data: dict[str, Any], key: str, fail: Any) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        fail(f"{key} must be a table, got {value!r}")
    return dict(value)


def stage_settings(c: Curriculum, stage: Stage, progress: bool) -> TrainSettings:
    """The training settings a stage runs with: the [train] table, then the stage's own."""
    train = dict(c.train)
    if stage.keep_best is not None:
        train["keep_best"] = stage.keep_best
    return TrainSettings(episodes=stage.episodes, seeds=c.seeds,
                         final_eval_episodes=c.eval_episodes, progress=progress, **train)


def stage_done(stage_dir: Path) -> bool:
    """A stage is finished once its policy and its final evaluation are on disk."""
    return (stage_dir / "final_eval.json").exists() and (stage_dir / "policy.json").exists()


def run_curriculum(
    curriculum: Curriculum, out: str | Path, progress: bool = True, log: Any = print,
) -> dict[str, Path]:
    """Run every stage in order, skipping finished ones and resuming an interrupted one."""
    out = Path(out)
    dirs: dict[str, Path] = {}
    for stage in curriculum.stages:
        stage_dir = out / stage.name
        dirs[stage.name] = stage_dir
        if stage_done(stage_dir):
            log(f"[{stage.name}] finished earlier: skipped")
            continue
        init = carry = None
        if stage.init_from is not None:
            init = ckpt.load_checkpoint(dirs[stage.init_from] / "policy")
            if stage.keep:
                carry = ckpt.latest_good_checkpoint(dirs[stage.init_from] / "checkpoints")
                if carry is None:
                    raise CurriculumError(f"stage {stage.name}: keep = {list(stage.keep)} needs "
                                          f"a training checkpoint of {stage.init_from}")
        resume = any((stage_dir / "checkpoints").glob("ckpt-*.json"))
        log(f"[{stage.name}] task {stage.task}, {stage.algo}, {stage.episodes} episodes x "
            f"{len(curriculum.seeds)} seeds" + (f", from {stage.init_from}" if init else "")
            + (" (resuming)" if resume else ""))
        result: TrainResult = train(
            stage_dir, stage.world_config(), stage.learner_config(),
            stage_settings(curriculum, stage, progress), init=init,
            init_parts=stage.transfer, resume=resume, carry=carry, keep=stage.keep,
            extra_config={"stage": dataclasses.asdict(stage),
                          "curriculum": curriculum.to_dict()})
        means = result.final.agent_means()
        log(f"[{stage.name}] test return {means['return'].mean():.1f}, success "
            f"{means['success'].mean():.2f}, tracking {means['tracking_ratio'].mean():.2f}, "
            f"collisions {means['collided'].mean():.3f}")
    return dirs
