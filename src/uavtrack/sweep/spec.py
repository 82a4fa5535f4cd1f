"""A sweep file: its base run, its parameter space, its seeds; expanded, validated and packed.

Everything here is plain Python (no Ray): a sweep file is read, every configuration it declares
is built as the trial would build it (WorldConfig, LearnerConfig, TrainSettings, or the whole
curriculum) so that their own validation speaks before any work, and the configurations are
packed into groups, one seed-batched training process each (see :func:`pack`). However many
agents a group holds, its trainer trains them as learners of the group size measured for the
machine (train/grouping.py); the numbers are the same however the agents are grouped.

File layout (TOML)::

    [sweep]
    seeds = [0, 1, 2]             # or "0-4"; every configuration trains each seed
    metrics = ["tracking_ratio", "collided"]   # default: all of uavtrack.rollout.METRICS
    samples = 4                   # random draws per grid point (needs a random dimension)
    seed = 0                      # of those draws
    pack = "seeds"                # or "shapes": configurations of equal network shapes too
    max_agents = 64               # "shapes": at most this many agents in one process
    cpus_per_trial = 1
    max_failures = 2              # retries of a trial lost to a crash or a lost node
    threshold = 200.0             # evaluation return for "episodes to threshold"
    scheduler = "asha"            # or "pbt": trials report every evaluation; stops or exploits
    search = "optuna"             # or "hyperopt", "grid" (default): an adaptive searcher
    objective = "validation_tracking_ratio"   # what schedulers and searchers compare

    [base]                        # a training run, as `uavtrack train` takes it ...
    task = "obstacles"
    algo = "mn-ddpg"
    config = "run.toml"           # a --config file (relative to the sweep file), optional
    [base.world]                  # ... with overrides on top of it
    [base.learner]
    [base.train]
    # or a curriculum: [base] curriculum = "quick" (a preset) or "path/to/curriculum.toml"

    [space]
    "learner.actor_lr" = [1e-4, 3e-4]                  # a grid (a list)
    "world.num_obstacles" = {grid = [3, 6]}            # the same, spelled out
    "learner.tau" = {loguniform = [0.001, 0.02]}       # random: uniform, loguniform,
    "world.target_omega_max" = {choice = [0.3, 0.6]}   #   randint [lo, hi], choice

A run base sweeps ``task``, ``algo``, ``world.F``, ``learner.F`` and ``train.F``; a curriculum
base ``algo``, ``eval_episodes``, ``world.F``, ``learner.F``, ``train.F`` (every stage) and
``stage.NAME.F`` / ``stage.NAME.world.F`` / ``stage.NAME.learner.F`` (one stage).

The [sweep] table is checked by uavtrack.sweep.options, the [space] by uavtrack.sweep.space.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError
from uavtrack.sweep import options as sweep_options
from uavtrack.sweep import space
from uavtrack.sweep.options import Adaptive, positive_int, prefixed_text
from uavtrack.sweep.space import FIXED_TRAIN, Configuration, Dimension
from uavtrack.train.settings import TrainSettings

__all__ = ["Adaptive", "Configuration", "Group", "SweepError", "SweepPlan", "load_sweep",
           "parse_sweep", "sampled_group"]

SEED_STRIDE = 100_000
"""pack = "shapes": configuration j of a group trains seed s as agent seed s + j * SEED_STRIDE
(agents of one process need distinct seeds; the offset keeps them apart and below the test
seeds, 1,000,000+)."""
_RUN_BASE_KEYS = {"task", "algo", "config", "world", "learner", "train"}


class SweepError(ConfigError):
    """A sweep file that cannot run; the message names the file and the key."""


@dataclass(frozen=True)
class Group:
    """What one Ray trial trains: one ordinary run (or curriculum) directory, seed-batched.

    ``payload`` is JSON: for a run ``{"kind": "run", "task", "world", "learners", "train"}``
    (the overrides the trial builds its configs from), for a curriculum ``{"kind":
    "curriculum", "data"}`` (the curriculum file's content with the overrides applied).
    ``labels[i]`` is the label of configuration ``configs[i]`` in the run's files.
    """

    name: str
    configs: tuple[str, ...]
    labels: tuple[str | None, ...]
    payload: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "configs": list(self.configs), "labels": list(self.labels),
                "payload": self.payload}


@dataclass(frozen=True)
class SweepPlan:
    source: dict[str, Any]
    """The sweep file's content, with a run base's --config file read into it."""
    where: str
    kind: str  # "run" or "curriculum"
    dimensions: tuple[Dimension, ...]
    configurations: tuple[Configuration, ...]
    groups: tuple[Group, ...]
    seeds: tuple[int, ...]
    metrics: tuple[str, ...]
    cpus_per_trial: float = 1.0
    max_failures: int = 2
    threshold: float = 200.0
    name: str = "sweep"
    pretrain_episodes: dict[str, dict[str, int]] = field(default_factory=dict)
    """Curriculum base: per configuration, each final stage's pre-training episodes (the
    stages along its init_from chain)."""
    adaptive: Adaptive | None = None
    """[sweep] scheduler or search given: trials report to Tune after every evaluation."""

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(d.path for d in self.dimensions)

    def to_dict(self) -> dict[str, Any]:
        return {"where": self.where, "source": self.source, "kind": self.kind,
                "configurations": [dataclasses.asdict(c) for c in self.configurations],
                "groups": [g.to_dict() for g in self.groups]}


def load_sweep(path: str | Path) -> SweepPlan:
    """Read, expand, validate and pack a sweep file (SweepError naming it on any problem)."""
    from uavtrack.storage.files import read_toml

    path = Path(path)
    data = read_toml(path)
    return parse_sweep(data, str(path), base_dir=path.parent)


def parse_sweep(data: dict[str, Any], where: str = "sweep",
                base_dir: Path | None = None) -> SweepPlan:
    """Validate a sweep's data (as read from TOML). A run base's ``config`` file is read
    (relative to ``base_dir``) and stored in the plan's source, so the plan stands alone."""
    def fail(msg: str) -> NoReturn:
        raise SweepError(f"{where}: {msg}")

    _no_unknown(data, {"sweep", "base", "space"}, "top level", fail)
    opts = _table(data, "sweep", fail)
    _no_unknown(opts, sweep_options.SWEEP_KEYS, "[sweep]", fail)
    kind, source = _source(data, base_dir, fail)
    seeds = sweep_options.seeds(opts.get("seeds", [0]), fail)
    metrics = sweep_options.metrics(opts, fail)
    dims = space.dimensions(_table(data, "space", fail), kind, fail)
    _swept_once(_table(data, "base", fail), dims, fail)
    search = sweep_options.search(opts, fail)
    # A searcher samples [space] itself, trial by trial: each sample is validated when its
    # trial starts (a bad one is a failed trial); here only the base is built.
    configs = (space.configurations(dims, opts, fail) if search == "grid"
               else (Configuration("base", {}),))
    payloads = {c.name: _payload(source["base"], kind, c, seeds, _prefixed(fail, c), base_dir)
                for c in configs}
    pack, max_agents = _packing(opts, kind, seeds, fail)
    groups = (pack_shapes(configs, payloads, max_agents) if pack == "shapes"
              else tuple(Group(c.name, (c.name,), (None,), payloads[c.name]) for c in configs))
    trial = sweep_options.trial_options(opts, where, fail)
    pretrain = ({c.name: _pretrain_episodes(payloads[c.name]) for c in configs}
                if kind == "curriculum" else {})
    adaptive = sweep_options.adaptive(
        opts, kind, pack, dims, payloads,
        lambda: _evaluation_bound(payloads.values(), dims), fail)
    if adaptive is not None and adaptive.sampled:  # built as the trials start
        groups = ()
        configs = configs if adaptive.search == "grid" else ()  # PBT's first population
    return SweepPlan(source, where, kind, dims, configs, groups, seeds, metrics, trial.cpus,
                     trial.failures, trial.threshold, trial.name, pretrain, adaptive)


def _swept_once(base: dict[str, Any], dims: Sequence[Dimension],
                fail: Callable[[str], NoReturn]) -> None:
    """A swept setting may not also be set inline in [base] (one value per setting; the
    base's --config file is a default that [space] overrides, as the guide says)."""
    for dim in dims:
        table, _, field = dim.path.rpartition(".")
        inline = base if not table else base.get(table)
        if isinstance(inline, dict) and field in inline:
            where = "[base]" if not table else f"[base.{table}]"
            fail(f"{dim.path} is set in {where} ({field} = {inline[field]!r}) and swept in "
                 "[space]: set it in one of them")


def _source(data: dict[str, Any], base_dir: Path | None,
            fail: Callable[[str], NoReturn]) -> tuple[str, dict[str, Any]]:
    """The base's kind ("run" or "curriculum") and the sweep's data with the base's files
    (a run's config, a curriculum) read into it."""
    base = _table(data, "base", fail)
    if not base:
        fail("needs a [base] table (a training run, or curriculum = ...)")
    source = copy.deepcopy(data)
    kind = "curriculum" if "curriculum" in base else "run"
    if kind == "run":
        source["base"] = _resolve_run_base(base, base_dir, fail)
    else:
        _no_unknown(base, {"curriculum"}, "[base] with curriculum", fail)
        source["base"] = {"curriculum": _read_curriculum(base["curriculum"], base_dir, fail)}
    return kind, source


def _packing(opts: dict[str, Any], kind: str, seeds: tuple[int, ...],
             fail: Callable[[str], NoReturn]) -> tuple[str, int]:
    """[sweep] pack and max_agents, checked."""
    pack = opts.get("pack", "seeds")
    if pack not in ("seeds", "shapes"):
        fail(f"[sweep] pack must be 'seeds' or 'shapes', got {pack!r}")
    if pack == "shapes" and kind == "curriculum":
        fail("[sweep] pack = 'shapes' needs a run base; a curriculum packs its seeds")
    max_agents = opts.get("max_agents", 10**9)
    if not positive_int(max_agents):
        fail(f"[sweep] max_agents must be a positive integer, got {max_agents!r}")
    if pack == "shapes" and max(seeds) >= SEED_STRIDE:
        fail(f"[sweep] pack = 'shapes' needs seeds below {SEED_STRIDE}, got {max(seeds)}")
    return pack, max_agents


def _evaluation_bound(payloads: Any, dims: Sequence[Dimension]) -> int:
    """The most reports one trial makes: every evaluation (each eval_interval env steps,
    episodes at their longest) and the last one."""
    if any(d.path in ("train.episodes", "train.eval_interval", "world.max_steps")
           for d in dims):
        return 10**6  # a searcher may draw any of them: no useful bound
    bound = 1
    for p in payloads:
        world, _, settings = build_run(p)
        bound = max(bound, math.ceil(settings.episodes * world.max_steps
                                     / settings.eval_interval) + 1)
    return bound


def sampled_group(plan: SweepPlan, name: str, params: dict[str, Any]) -> Group:
    """A searcher's sample as its trial's group, built and validated as a grid point is
    (SweepError naming the sample on a value a trial refuses)."""
    def fail(msg: str) -> NoReturn:
        raise SweepError(f"{plan.where}: {msg}")

    c = Configuration(name, params)
    return Group(name, (name,), (None,), _payload(plan.source["base"], plan.kind, c,
                                                  plan.seeds, _prefixed(fail, c), None))


# ------------------------------------------------------------------------------ the base
def _resolve_run_base(base: dict[str, Any], base_dir: Path | None,
                      fail: Callable[[str], NoReturn]) -> dict[str, Any]:
    """A run base with its ``config`` file merged in (inline tables win)."""
    from uavtrack.storage.files import read_toml

    _no_unknown(base, _RUN_BASE_KEYS, "[base]", fail)
    merged: dict[str, Any] = {"task": base.get("task", "cv"), "algo": base.get("algo", "mn-ddpg")}
    tables: dict[str, dict[str, Any]] = {"world": {}, "learner": {}, "train": {}}
    if "config" in base:
        if not isinstance(base["config"], str):
            fail(f"[base] config must be a file name, got {base['config']!r}")
        path = _relative(base["config"], base_dir)
        try:
            extra = read_toml(path)
        except ConfigError as e:
            fail(f"[base] config: {e}")
        _no_unknown(extra, set(tables), f"{path}", fail)
        for key, value in extra.items():
            if not isinstance(value, dict):
                fail(f"{path}: [{key}] must be a table")
            tables[key].update(value)
    for key in tables:
        tables[key].update(_table(base, key, fail))
    bad = FIXED_TRAIN & set(tables["train"])
    if bad:
        fail(f"[base.train] cannot set {sorted(bad)}: a sweep sets them ([sweep] seeds)")
    return {**merged, **tables}


def _relative(name: str, base_dir: Path | None) -> Path:
    path = Path(name)
    return path if path.is_absolute() or base_dir is None else base_dir / path


def _read_curriculum(spec: Any, base_dir: Path | None,
                     fail: Callable[[str], NoReturn]) -> dict[str, Any]:
    """A curriculum base: a shipped preset's name or a file; its content."""
    from uavtrack.storage.files import read_toml
    from uavtrack.train.curriculum import PRESETS, preset_path

    if isinstance(spec, dict):  # a plan's own source, already read
        return spec
    if not isinstance(spec, str):
        fail(f"[base] curriculum must be a preset {list(PRESETS)} or a file, got {spec!r}")
    path = preset_path(spec) if spec in PRESETS else _relative(spec, base_dir)
    try:
        return read_toml(path)
    except ConfigError as e:
        fail(f"[base] curriculum: {e}")


# ------------------------------------------------------------------- building the trials
def _payload(base: dict[str, Any], kind: str, c: Configuration, seeds: tuple[int, ...],
             fail: Callable[[str], NoReturn], base_dir: Path | None) -> dict[str, Any]:
    """The configuration's trial, built and validated as the trial will build it."""
    if kind == "run":
        run = copy.deepcopy({k: base[k] for k in ("task", "algo", "world", "learner", "train")})
        for path, value in c.params.items():
            head, _, name = path.partition(".")
            if name:
                run[head][name] = value
            else:
                run[head] = value
        payload = {"kind": "run", "task": run["task"], "world": run["world"],
                   "learners": [{"algo": run["algo"], **run["learner"]}],
                   "train": {**run["train"], "seeds": list(seeds)}}
        try:
            build_run(payload)
        except ConfigError as e:
            fail(str(e))
        return payload
    data = copy.deepcopy(base["curriculum"])
    for path, value in c.params.items():
        _set_curriculum(data, path, value, fail)
    data["seeds"] = list(seeds)
    payload = {"kind": "curriculum", "data": data}
    try:
        build_curriculum(payload)
    except ConfigError as e:
        fail(str(e))
    return payload


def _set_curriculum(data: dict[str, Any], path: str, value: Any,
                    fail: Callable[[str], NoReturn]) -> None:
    parts = path.split(".")
    if parts[0] != "stage":
        target = data
        for part in parts[:-1]:
            target = target.setdefault(part, {})
        target[parts[-1]] = value
        return
    raw = data.get("stage")
    stages: list[Any] = raw if isinstance(raw, list) else []
    names = [s.get("name", f"stage{i + 1}") for i, s in enumerate(stages) if isinstance(s, dict)]
    if parts[1] not in names:
        fail(f"{path!r}: the curriculum has no stage {parts[1]!r} (stages: {names})")
    stage = stages[names.index(parts[1])]
    if len(parts) == 4:
        stage.setdefault(parts[2], {})[parts[3]] = value
    else:
        stage[parts[2]] = value


def build_run(payload: dict[str, Any]) -> tuple[WorldConfig, list[LearnerConfig], TrainSettings]:
    """A run payload's configs (ConfigError naming what each refuses)."""
    from uavtrack.limits import check_run
    from uavtrack.options import checked_world, make_config
    from uavtrack.train.settings import check_device

    world = checked_world(payload["task"], payload["world"], "[world]")
    learners = [make_config(LearnerConfig, c, "[learner]") for c in payload["learners"]]
    settings = make_config(TrainSettings, {**payload["train"], "progress": False}, "[train]")
    if len(learners) == 1:  # one config for every seed, as `uavtrack train` gives it
        learners = learners * len(settings.seeds)
    check_device(settings.device)
    check_run(world, learners, settings, "[train]")
    return world, learners, settings


def build_curriculum(payload: dict[str, Any]) -> Any:
    """A curriculum payload's Curriculum, every stage checked (CurriculumError)."""
    from uavtrack.train.curriculum import check_curriculum, parse_curriculum

    curriculum = parse_curriculum(payload["data"], "curriculum")
    check_curriculum(curriculum, "curriculum")
    return curriculum


def _pretrain_episodes(payload: dict[str, Any]) -> dict[str, int]:
    curriculum = build_curriculum(payload)
    return {s.name: curriculum.pretraining_episodes(s.name) for s in curriculum.final_stages()}


def pack_shapes(configs: Sequence[Configuration], payloads: dict[str, dict[str, Any]],
                max_agents: int) -> tuple[Group, ...]:
    """Configurations that share the world, the training settings and the learner's network
    shapes (what every agent of one batched learner must share) train in one process: one
    agent per (configuration, seed), configuration j's seeds offset by j * SEED_STRIDE."""
    from uavtrack.agents.actor_critic import ActorCritic

    buckets: dict[str, list[Configuration]] = {}
    for c in configs:
        p = payloads[c.name]
        learner = LearnerConfig.from_dict(p["learners"][0]).to_dict()  # every family's fields
        key = repr((p["task"], sorted(p["world"].items()), sorted(p["train"].items()),
                    [learner[n] for n in ActorCritic.shared]))
        buckets.setdefault(key, []).append(c)
    groups: list[Group] = []
    for members in buckets.values():
        seeds = payloads[members[0].name]["train"]["seeds"]
        per = max(1, max_agents // len(seeds))
        for start in range(0, len(members), per):
            chunk = members[start:start + per]
            first = payloads[chunk[0].name]
            train = dict(first["train"])
            train["seeds"] = [s + j * SEED_STRIDE for j in range(len(chunk)) for s in seeds]
            train["labels"] = [c.name for c in chunk for _ in seeds]
            learners = [payloads[c.name]["learners"][0] for c in chunk for _ in seeds]
            payload = {**first, "learners": learners, "train": train}
            groups.append(Group(f"g{len(groups):03d}", tuple(c.name for c in chunk),
                                tuple(c.name for c in chunk), payload))
    for g in groups:  # the packed learner must accept them together
        build_run(g.payload)
    return tuple(groups)


# -------------------------------------------------------------------------------- helpers
def _table(data: dict[str, Any], key: str, fail: Callable[[str], NoReturn]) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        fail(f"[{key}] must be a table, got {value!r}")
    return dict(value)


def _no_unknown(data: dict[str, Any], allowed: set[str], what: str,
                fail: Callable[[str], NoReturn]) -> None:
    unknown = set(data) - allowed
    if unknown:
        fail(f"{what}: unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")


def _prefixed(fail: Callable[[str], NoReturn], c: Configuration) -> Callable[[str], NoReturn]:
    shown = ", ".join(f"{k}={v!r}" for k, v in c.params.items()) or "the base"
    return prefixed_text(fail, f"configuration {c.name} ({shown})")
