"""Transfer learning by task decomposition (docs/model.md §4.3): a declared list of training stages.

A curriculum file (TOML, see ``presets/curriculum.toml``) lists stages; each names its task,
learner, episode budget and, for a transfer stage, the stage it starts from and what it takes
over (actor, critic, their targets). What is not taken over starts fresh: replay buffer,
optimiser state, Gaussian noise schedule, unless ``keep`` lists it. Each stage runs in its own
folder of the run directory; a stage whose policy and final evaluation exist is not run again,
so an interrupted curriculum continues where it stopped. A ``[safety]`` table (top level, or a
stage's own ``[stage.safety]`` over it) with ``enabled = true`` trains that stage through the
safety filter (docs/model.md §10), as ``uavtrack train --shield`` does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn, TypeGuard

from uavtrack.agents.config import ALGOS, LearnerConfig
from uavtrack.agents.ppo import PPO_PARTS
from uavtrack.agents.state import PARTS
from uavtrack.config import TASKS, WorldConfig, world_config
from uavtrack.env.placement_check import check_placement
from uavtrack.errors import CheckpointError, CurriculumError
from uavtrack.limits import SEED, TRAIN, Range, check_run, check_safety
from uavtrack.safety import SafetyConfig, safety_config
from uavtrack.storage.files import read_toml
from uavtrack.storage.run_directory import run_lock, write_marker
from uavtrack.train.entry import FinishedCheck, check_finished, plan_run
from uavtrack.train.settings import TrainSettings, check_device
from uavtrack.train.spec import RunOrigin, RunSpec
from uavtrack.train.transfer import KEEPABLE, stage_sources

PRESETS = ("curriculum", "quick", "field", "field-fast", "flight")
_STAGE_KEYS = {"name", "task", "episodes", "algo", "init_from", "transfer", "keep", "keep_best",
               "learner", "world", "safety"}
_TOP_KEYS = {"seeds", "algo", "eval_episodes", "learner", "world", "train", "stage", "safety"}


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
    safety: dict[str, Any] = field(default_factory=dict)
    """The [safety] table the stage trains under (the shared one, then the stage's own)."""

    def learner_config(self) -> LearnerConfig:
        return LearnerConfig(algo=self.algo, **self.learner)

    def safety_config(self) -> SafetyConfig | None:
        """The safety filter the stage trains through, or None (``enabled`` not set)."""
        config = safety_config(self.safety, "[safety]")
        return config if config.enabled else None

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

    def final_stages(self) -> tuple[Stage, ...]:
        """The stages no other stage starts from: the last one, and the ends of any branches
        (stages may start from any earlier one, so one pre-training can feed several)."""
        sources = {s.init_from for s in self.stages}
        return tuple(s for s in self.stages if s.name not in sources)

    def pretraining_episodes(self, name: str) -> int:
        """Episodes of the stages that stage ``name`` starts from, along its init_from chain."""
        by_name = {s.name: s for s in self.stages}
        total, source = 0, by_name[name].init_from
        while source is not None:
            total += by_name[source].episodes
            source = by_name[source].init_from
        return total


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
    """Validate a curriculum's data (as read from TOML); ``seeds`` overrides its seeds."""
    def fail(msg: str) -> NoReturn:
        raise CurriculumError(f"{where}: {msg}")

    _no_unknown(data, _TOP_KEYS, "", fail)
    stages_raw = data.get("stage")
    if not isinstance(stages_raw, list) or not stages_raw:
        fail("needs at least one [[stage]] table")
    shared = {"algo": data.get("algo", "mn-ddpg"), "learner": _table(data, "learner", fail),
              "world": _table(data, "world", fail), "safety": _table(data, "safety", fail)}
    stages: list[Stage] = []
    for i, raw in enumerate(stages_raw):
        label = f"stage {i + 1}" + (f" ({raw.get('name')})" if isinstance(raw, dict) else "")
        stages.append(_parse_stage(raw, i, stages, shared, _prefixed(fail, label)))
    seeds = seeds if seeds is not None else data.get("seeds", [0, 1, 2, 3, 4])
    if not isinstance(seeds, list | tuple) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        fail(f"seeds must be a non-empty list of integers, got {seeds!r}")
    eval_episodes = data.get("eval_episodes", 200)
    if not _positive_int(eval_episodes):
        fail(f"eval_episodes must be a positive integer, got {eval_episodes!r}")
    _in_range("eval_episodes", eval_episodes, TRAIN["final_eval_episodes"], fail)
    for seed in seeds:
        _in_range("seeds", seed, SEED, fail)
    curriculum = Curriculum(tuple(stages), tuple(seeds), eval_episodes,
                            _table(data, "train", fail))
    try:  # every stage's settings and device, before the first stage trains
        for stage in stages:
            check_device(stage_settings(curriculum, stage, progress=False).device)
    except (TypeError, ValueError) as e:
        fail(f"[train]: {e}")
    return curriculum


def _parse_stage(raw: Any, i: int, earlier: list[Stage], shared: dict[str, Any],
                 fail: Callable[[str], NoReturn]) -> Stage:
    """One [[stage]] table, checked against the stages before it."""
    if not isinstance(raw, dict):
        fail("must be a table")
    _no_unknown(raw, _STAGE_KEYS, "", fail)
    name = _stage_name(raw, i, earlier, fail)
    task = raw.get("task")
    if not isinstance(task, str) or task not in TASKS:
        fail(f"task must be one of {sorted(TASKS)}, got {task!r}")
    episodes = raw.get("episodes")
    if not _positive_int(episodes):
        fail(f"episodes must be a positive integer, got {episodes!r}")
    _in_range("episodes", episodes, TRAIN["episodes"], fail)
    algo = raw.get("algo", shared["algo"])
    if not isinstance(algo, str) or algo not in ALGOS:
        fail(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    init_from = raw.get("init_from")
    if init_from is not None and (not isinstance(init_from, str)
                                  or all(s.name != init_from for s in earlier)):
        fail(f"init_from {init_from!r} is not an earlier stage "
             f"(earlier: {[s.name for s in earlier]})")
    parts = PPO_PARTS if algo == "ppo" else PARTS  # PPO's networks are its own
    transfer = _choice_list(raw, "transfer", parts if init_from else (), parts, init_from, fail)
    keep = _choice_list(raw, "keep", (), () if algo == "ppo" else KEEPABLE, init_from, fail)
    keep_best = raw.get("keep_best")
    if keep_best is not None and not isinstance(keep_best, bool):
        fail(f"keep_best must be true or false, got {keep_best!r}")
    stage = Stage(name, task, episodes, algo, init_from, transfer, keep,
                  {**shared["learner"], **_table(raw, "learner", fail)},
                  {**shared["world"], **_table(raw, "world", fail)}, keep_best,
                  {**shared["safety"], **_table(raw, "safety", fail)})
    _check_stage(stage, earlier, fail)
    return stage


def _stage_name(raw: dict[str, Any], i: int, earlier: list[Stage],
                fail: Callable[[str], NoReturn]) -> str:
    """The stage's name (default ``stage<i + 1>``), unique among the stages before it."""
    name = raw.get("name", f"stage{i + 1}")
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        fail(f"name must be letters, digits, '-' or '_', got {name!r}")
    if any(s.name == name for s in earlier):
        fail(f"duplicate stage name {name!r}")
    return name


def _check_stage(stage: Stage, earlier: list[Stage], fail: Callable[[str], NoReturn]) -> None:
    """The stage's learner, world and safety settings now, not hours into the run, and the
    fit of the stage it starts from."""
    try:
        stage.learner_config()
        check_placement(stage.world_config())  # its obstacles can be placed
        stage.safety_config()
    except (TypeError, ValueError) as e:
        fail(str(e))
    if stage.init_from is not None:
        if not stage.transfer and not stage.keep:
            fail(f"init_from {stage.init_from!r} with transfer = [] and no keep takes nothing "
                 "from it: name what to transfer, or leave out init_from")
        _check_fits(stage, next(s for s in earlier if s.name == stage.init_from), fail)


def _check_fits(stage: Stage, source: Stage, fail: Callable[[str], NoReturn]) -> None:
    """The networks of ``source`` must fit ``stage``: else it fails after the earlier stage."""
    if (source.algo == "ppo") != (stage.algo == "ppo"):
        fail(f"cannot start from {source.name!r}: it trains {source.algo}, this stage "
             f"{stage.algo}, and PPO transfers only to and from PPO (other networks)")
    if (source.algo == "sac") != (stage.algo == "sac"):
        fail(f"cannot start from {source.name!r}: it trains {source.algo}, this stage "
             f"{stage.algo}, and SAC transfers only to and from SAC (a squashed-Gaussian actor "
             "without a target, soft critics)")
    sides = [(s.world_config(), s.learner_config()) for s in (source, stage)]
    for what, get in (("obs_dim", lambda w, _: w.obs_dim),
                      ("observation", lambda w, _: w.observation),
                      ("hidden", lambda _, lc: lc.hidden),
                      ("twin_critics", lambda _, lc: lc.twin_critics)):
        theirs, ours = (get(*side) for side in sides)
        if ours != theirs:
            fail(f"cannot start from {source.name!r}: its {what} is {theirs!r}, this stage's "
                 f"is {ours!r}")


def _prefixed(fail: Callable[[str], NoReturn], label: str) -> Callable[[str], NoReturn]:
    def fail_stage(msg: str) -> NoReturn:
        fail(f"{label}: {msg}")

    return fail_stage


def _in_range(key: str, value: object, rng: Range, fail: Callable[[str], NoReturn]) -> None:
    """``fail`` naming the curriculum key (not the TrainSettings field it becomes)."""
    why = rng.problem(value)
    if why is not None:
        fail(f"{key} {why}, got {value!r}")


def _positive_int(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _no_unknown(data: dict[str, Any], allowed: set[str], what: str,
                fail: Callable[[str], NoReturn]) -> None:
    unknown = set(data) - allowed
    if unknown:
        fail(f"{what}unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")


def _choice_list(raw: dict[str, Any], key: str, default: tuple[str, ...],
                 allowed: tuple[str, ...], init_from: str | None,
                 fail: Callable[[str], NoReturn]) -> tuple[str, ...]:
    """``transfer`` / ``keep``: a list of names from ``allowed``, only with ``init_from``."""
    value = raw.get(key, default)
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        fail(f"{key} must be a list of names, got {value!r}")
    bad = set(value) - set(allowed)
    if bad:
        fail(f"{key} may list {list(allowed)}, got {sorted(bad)}")
    if value and init_from is None:
        fail(f"{key} needs init_from")
    return tuple(value)


def _table(data: dict[str, Any], key: str, fail: Callable[[str], NoReturn]) -> dict[str, Any]:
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


def check_curriculum(curriculum: Curriculum, where: str) -> None:
    """:func:`~uavtrack.limits.check_run` for every stage of a curriculum, before its first
    stage trains."""
    for stage in curriculum.stages:
        check_run(stage.world_config(), [stage.learner_config()],
                  stage_settings(curriculum, stage, progress=False),
                  f"{where}: stage {stage.name}")
        safety = stage.safety_config()
        if safety is not None:
            check_safety(stage.world_config(), safety, f"{where}: stage {stage.name}")


def stage_spec(curriculum: Curriculum, stage: Stage, progress: bool = False) -> RunSpec:
    """The run a stage trains: its world, learner, settings and safety filter, and the stage
    and its curriculum as its config.json records them."""
    return RunSpec.of(stage.world_config(), stage.learner_config(),
                      stage_settings(curriculum, stage, progress), safety=stage.safety_config(),
                      origin=RunOrigin(stage=dataclasses.asdict(stage),
                                       curriculum=curriculum.to_dict()))


def _stage_check(stage: Stage, stage_dir: Path) -> FinishedCheck:
    return FinishedCheck(f"stage {stage.name} of the curriculum",
                         f"move {stage_dir} away, or run the curriculum into another directory")


def check_stage(curriculum: Curriculum, stage: Stage, stage_dir: Path) -> None:
    """A one-line ConfigError, naming the first differing field, when the finished run in
    ``stage_dir`` is not the one this curriculum trains there (train/identity.py: its policy
    file's identity, else its marker's; a stage written before the identity is not checked)."""
    check_finished(stage_spec(curriculum, stage), stage_dir, _stage_check(stage, stage_dir))


def run_curriculum(
    curriculum: Curriculum, out: str | Path, progress: bool = True, log: Any = print,
) -> dict[str, Path]:
    """Run every stage in order, skipping finished ones and resuming an interrupted one.

    The curriculum directory is locked for the whole run (one writer; each stage's own folder
    is locked too while it trains)."""
    out = Path(out)
    with run_lock(out):
        write_marker(out, "curriculum")
        return _run_stages(curriculum, out, progress, log)


def _run_stages(curriculum: Curriculum, out: Path, progress: bool, log: Any) -> dict[str, Path]:
    dirs: dict[str, Path] = {}
    for stage in curriculum.stages:
        stage_dir = out / stage.name
        dirs[stage.name] = stage_dir
        spec = stage_spec(curriculum, stage, progress)
        plan = plan_run(spec, stage_dir, check=_stage_check(stage, stage_dir))
        if plan.action == "skipped":  # finished, and the stage this curriculum trains
            log(f"[{stage.name}] finished earlier: skipped")
            continue
        init = carry = None
        if stage.init_from is not None:
            try:
                init, carry = stage_sources(dirs[stage.init_from], stage.keep)
            except CheckpointError as e:
                raise CurriculumError(f"stage {stage.name}: {e}") from None
        log(f"[{stage.name}] task {stage.task}, {stage.algo}, {stage.episodes} episodes x "
            f"{len(curriculum.seeds)} seeds" + (f", from {stage.init_from}" if init else "")
            + (", through the safety filter" if spec.safety else "")
            + (" (resuming)" if plan.action == "resumed" else ""))
        result = plan.run(init=init, init_parts=stage.transfer, carry=carry,
                          keep=stage.keep).result
        assert result is not None  # trained or resumed, not skipped
        means = result.final.agent_means()
        log(f"[{stage.name}] test return {means['return'].mean():.1f}, success "
            f"{means['success'].mean():.2f}, tracking {means['tracking_ratio'].mean():.2f}, "
            f"collisions {means['collided'].mean():.3f}")
    return dirs
