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
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError
from uavtrack.rollout import METRICS
from uavtrack.train.settings import TrainSettings

__all__ = ["Adaptive", "Configuration", "Group", "SweepError", "SweepPlan", "load_sweep",
           "parse_sweep", "sampled_group"]

SEED_STRIDE = 100_000
"""pack = "shapes": configuration j of a group trains seed s as agent seed s + j * SEED_STRIDE
(agents of one process need distinct seeds; the offset keeps them apart and below the test
seeds, 1,000,000+)."""
MAX_CONFIGURATIONS = 10_000
RANDOM_KINDS = ("uniform", "loguniform", "randint", "choice")
_SWEEP_KEYS = {"seeds", "metrics", "samples", "seed", "pack", "max_agents", "cpus_per_trial",
               "max_failures", "threshold", "name", "scheduler", "search", "objective", "mode",
               "grace_period", "reduction_factor", "perturbation_interval"}
SCHEDULERS = ("asha", "pbt")
SEARCHES = ("grid", "optuna", "hyperopt")
OBJECTIVES = tuple(f"validation_{m}" for m in METRICS) + ("validation_score",)
"""What a scheduler or searcher may compare: a metric of the validation check (keep_best's,
on the validation seeds; never the test seeds), averaged over the trial's seeds."""
_HIGHER_IS_BETTER = {"validation_return", "validation_success", "validation_tracking_ratio",
                     "validation_length", "validation_score"}
_RUN_BASE_KEYS = {"task", "algo", "config", "world", "learner", "train"}
# A trial's seeds and labels come from the sweep; progress bars would fill a worker's log.
_FIXED_TRAIN = {"seeds", "labels", "progress"}
_RUN_TOPS = {"task", "algo", "world", "learner", "train"}
_CURRICULUM_TOPS = {"algo", "eval_episodes", "world", "learner", "train", "stage"}


class SweepError(ConfigError):
    """A sweep file that cannot run; the message names the file and the key."""


@dataclass(frozen=True)
class Dimension:
    path: str
    kind: str  # "grid" or one of RANDOM_KINDS
    values: tuple[Any, ...]


@dataclass(frozen=True)
class Configuration:
    """One point of the space: every swept path with its value."""

    name: str
    params: dict[str, Any]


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
class Adaptive:
    """[sweep] scheduler / search: trials that report every evaluation to Tune."""

    scheduler: str | None
    search: str  # "grid": the plan's configurations; else a searcher samples [space]
    objective: str
    mode: str  # "max" or "min"
    samples: int  # a searcher's trials
    seed: int  # the searcher's seed
    grace_period: int  # asha: evaluations before a trial may be stopped
    reduction_factor: float
    perturbation_interval: int  # pbt: evaluations between exploit / explore
    max_evaluations: int
    """An upper bound on one trial's reports (ASHA's max_t): its evaluations and the last."""

    @property
    def sampled(self) -> bool:
        """Trials built from their values as they start (a searcher's samples; PBT's, whose
        values change): named c000, c001, ... by Tune's order, results from their records."""
        return self.search != "grid" or self.scheduler == "pbt"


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
    from uavtrack.io import read_toml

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
    _no_unknown(opts, _SWEEP_KEYS, "[sweep]", fail)
    base = _table(data, "base", fail)
    if not base:
        fail("needs a [base] table (a training run, or curriculum = ...)")
    source = copy.deepcopy(data)
    kind = "curriculum" if "curriculum" in base else "run"
    if kind == "run":
        base = _resolve_run_base(base, base_dir, fail)
        source["base"] = base
    else:
        _no_unknown(base, {"curriculum"}, "[base] with curriculum", fail)
        source["base"] = {"curriculum": _read_curriculum(base["curriculum"], base_dir, fail)}
    seeds = _seeds(opts.get("seeds", [0]), fail)
    metrics = opts.get("metrics", list(METRICS))
    if not isinstance(metrics, list) or not metrics or not all(m in METRICS for m in metrics):
        fail(f"[sweep] metrics must be a non-empty list of {list(METRICS)}, got {metrics!r}")
    dims = _dimensions(_table(data, "space", fail), kind, fail)
    search = opts.get("search", "grid")
    if search not in SEARCHES:
        fail(f"[sweep] search must be one of {list(SEARCHES)}, got {search!r}")
    # A searcher samples [space] itself, trial by trial: each sample is validated when its
    # trial starts (a bad one is a failed trial); here only the base is built.
    configs = (_configurations(dims, opts, fail) if search == "grid"
               else (Configuration("base", {}),))
    payloads = {c.name: _payload(source["base"], kind, c, seeds, _prefixed(fail, c), base_dir)
                for c in configs}
    pack = opts.get("pack", "seeds")
    if pack not in ("seeds", "shapes"):
        fail(f"[sweep] pack must be 'seeds' or 'shapes', got {pack!r}")
    if pack == "shapes" and kind == "curriculum":
        fail("[sweep] pack = 'shapes' needs a run base; a curriculum packs its seeds")
    max_agents = opts.get("max_agents", 10**9)
    if not _positive_int(max_agents):
        fail(f"[sweep] max_agents must be a positive integer, got {max_agents!r}")
    if pack == "shapes" and max(seeds) >= SEED_STRIDE:
        fail(f"[sweep] pack = 'shapes' needs seeds below {SEED_STRIDE}, got {max(seeds)}")
    groups = (pack_shapes(configs, payloads, max_agents) if pack == "shapes"
              else tuple(Group(c.name, (c.name,), (None,), payloads[c.name]) for c in configs))
    cpus = opts.get("cpus_per_trial", 1)
    if isinstance(cpus, bool) or not isinstance(cpus, int | float) or not 0 < cpus <= 1024:
        fail(f"[sweep] cpus_per_trial must be a number in (0, 1024], got {cpus!r}")
    failures = opts.get("max_failures", 2)
    if isinstance(failures, bool) or not isinstance(failures, int) or failures < 0:
        fail(f"[sweep] max_failures must be a non-negative integer, got {failures!r}")
    threshold = opts.get("threshold", 200.0)
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) \
            or not math.isfinite(threshold):
        fail(f"[sweep] threshold must be a number, got {threshold!r}")
    name = opts.get("name", Path(where).stem or "sweep")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        fail(f"[sweep] name must be letters, digits, '.', '-' or '_', got {name!r}")
    pretrain = ({c.name: _pretrain_episodes(payloads[c.name]) for c in configs}
                if kind == "curriculum" else {})
    adaptive = _adaptive(opts, kind, pack, dims, payloads, fail)
    if adaptive is not None and adaptive.sampled:  # built as the trials start
        groups = ()
        configs = configs if adaptive.search == "grid" else ()  # PBT's first population
    return SweepPlan(source, where, kind, dims, configs, groups, seeds, tuple(metrics),
                     float(cpus), failures, float(threshold), name, pretrain, adaptive)


def _adaptive(opts: dict[str, Any], kind: str, pack: str, dims: Sequence[Dimension],
              payloads: dict[str, dict[str, Any]],
              fail: Callable[[str], NoReturn]) -> Adaptive | None:
    """[sweep] scheduler / search / objective / ...: checked; None when neither is given
    (the sweep runs as a grid of one-step trials, as it always did)."""
    keys = {"objective", "mode", "grace_period", "reduction_factor", "perturbation_interval"}
    scheduler, search = opts.get("scheduler"), opts.get("search", "grid")
    if scheduler is None and search == "grid":
        given = sorted(keys & set(opts))
        if given:
            fail(f"[sweep] {given[0]} needs scheduler = {' | '.join(map(repr, SCHEDULERS))} or "
                 "search = 'optuna' | 'hyperopt'")
        return None
    if scheduler is not None and scheduler not in SCHEDULERS:
        fail(f"[sweep] scheduler must be one of {list(SCHEDULERS)}, got {scheduler!r}")
    what = f"scheduler = {scheduler!r}" if scheduler is not None else f"search = {search!r}"
    if kind == "curriculum":
        fail(f"[sweep] {what} needs a run base; a curriculum base runs as a grid")
    if pack != "seeds":
        fail(f"[sweep] {what} needs pack = 'seeds': a trial stopped or exploited must be one "
             "configuration")
    first = next(iter(payloads.values()))
    if not first["train"].get("keep_best", False):
        fail(f"[sweep] {what} compares validation checks: set [base.train] keep_best = true "
             "(the periodic evaluation flies the test seeds, which nothing may tune on)")
    objective = opts.get("objective", "validation_tracking_ratio")
    if objective not in OBJECTIVES:
        fail(f"[sweep] objective must be one of {list(OBJECTIVES)}, got {objective!r}")
    mode = opts.get("mode", "max" if objective in _HIGHER_IS_BETTER else "min")
    if mode not in ("max", "min"):
        fail(f"[sweep] mode must be 'max' or 'min', got {mode!r}")
    samples = opts.get("samples", 1)
    if search != "grid":
        if not dims:
            fail(f"[sweep] search = {search!r} needs a [space] to sample")
        if not _positive_int(samples):
            fail(f"[sweep] samples (the searcher's trials) must be a positive integer, got "
                 f"{samples!r}")
    grace, factor, interval = _schedule_options(opts, fail)
    if scheduler == "pbt":
        _check_pbt(search, dims, fail)
    return Adaptive(scheduler, search, objective, mode, samples, opts.get("seed", 0), grace,
                    factor, interval, _evaluation_bound(payloads.values(), dims))


def _schedule_options(opts: dict[str, Any],
                      fail: Callable[[str], NoReturn]) -> tuple[int, float, int]:
    grace = opts.get("grace_period", 1)
    if not _positive_int(grace):
        fail(f"[sweep] grace_period must be a positive integer (evaluations), got {grace!r}")
    factor = opts.get("reduction_factor", 3)
    if not _number(factor) or factor <= 1:
        fail(f"[sweep] reduction_factor must be a number > 1, got {factor!r}")
    interval = opts.get("perturbation_interval", 2)
    if not _positive_int(interval):
        fail(f"[sweep] perturbation_interval must be a positive integer (evaluations), got "
             f"{interval!r}")
    return grace, float(factor), interval


def _check_pbt(search: str, dims: Sequence[Dimension], fail: Callable[[str], NoReturn]) -> None:
    if search != "grid":
        fail("[sweep] scheduler = 'pbt' explores its own values: leave search = 'grid'")
    if not dims or any(not d.path.startswith("learner.") or not all(_number(v) for v in d.values)
                       for d in dims):
        fail("[sweep] scheduler = 'pbt' mutates learner fields of numbers only "
             "([space] learner.F); the world and training settings stay fixed")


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
    from uavtrack.io import read_toml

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
    bad = _FIXED_TRAIN & set(tables["train"])
    if bad:
        fail(f"[base.train] cannot set {sorted(bad)}: a sweep sets them ([sweep] seeds)")
    return {**merged, **tables}


def _relative(name: str, base_dir: Path | None) -> Path:
    path = Path(name)
    return path if path.is_absolute() or base_dir is None else base_dir / path


def _read_curriculum(spec: Any, base_dir: Path | None,
                     fail: Callable[[str], NoReturn]) -> dict[str, Any]:
    """A curriculum base: a shipped preset's name or a file; its content."""
    from uavtrack.io import read_toml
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


# ----------------------------------------------------------------------------- the space
def _flatten(space: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested tables ([space.learner] actor_lr = ...) as dotted paths. A table is a level
    only where a path can go on (world, learner, train, stage, stage.NAME, stage.NAME.world,
    stage.NAME.learner); anywhere else it is a value ({grid = ...}, {uniform = ...})."""
    out: dict[str, Any] = {}
    for key, value in space.items():
        path = f"{prefix}{key}"
        parts = path.split(".")
        level = (parts[0] in ("world", "learner", "train", "stage") and len(parts) == 1) or (
            parts[0] == "stage" and (len(parts) == 2 or (
                len(parts) == 3 and parts[2] in ("world", "learner"))))
        if isinstance(value, dict) and level:
            out.update(_flatten(value, path + "."))
        else:
            out[path] = value
    return out


def _dimensions(space: dict[str, Any], kind: str,
                fail: Callable[[str], NoReturn]) -> tuple[Dimension, ...]:
    dims = []
    for path, spec in _flatten(space).items():
        _check_path(path, kind, fail)
        dims.append(_dimension(path, spec, _prefixed_text(fail, f"[space] {path!r}")))
    return tuple(dims)


def _check_path(path: str, kind: str, fail: Callable[[str], NoReturn]) -> None:
    """An error naming the path unless it names a field a trial's config has."""
    from uavtrack.train.curriculum import _STAGE_KEYS

    parts = path.split(".")
    tops = _RUN_TOPS if kind == "run" else _CURRICULUM_TOPS
    fields = {"world": _fields(WorldConfig), "learner": _fields(LearnerConfig),
              "train": _fields(TrainSettings) - _FIXED_TRAIN}
    head = parts[0]
    if head not in tops:
        fail(f"[space] {path!r}: unknown field; a {kind} base sweeps "
             + ", ".join(f"{t}.FIELD" if t in fields or t == "stage" else t
                         for t in sorted(tops)))
    if head in fields:
        if len(parts) != 2 or parts[1] not in fields[head]:
            fail(f"[space] {path!r}: unknown field of [{head}] (fields: "
                 f"{', '.join(sorted(fields[head]))})")
    elif head == "stage":
        if len(parts) < 3:
            fail(f"[space] {path!r}: write stage.NAME.FIELD")
        key = parts[2]
        ok = (len(parts) == 3 and key in _STAGE_KEYS - {"name", "world", "learner"}) or (
            len(parts) == 4 and key in ("world", "learner")
            and parts[3] in fields[key])
        if not ok:
            fail(f"[space] {path!r}: unknown stage field (stage.NAME.F for F in "
                 f"{sorted(_STAGE_KEYS - {'name', 'world', 'learner'})}, stage.NAME.world.F, "
                 "stage.NAME.learner.F)")
    elif len(parts) != 1:
        fail(f"[space] {path!r}: unknown field")


def _fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _dimension(path: str, spec: Any, fail: Callable[[str], NoReturn]) -> Dimension:
    if isinstance(spec, list):
        spec = {"grid": spec}
    if not isinstance(spec, dict) or len(spec) != 1:
        fail(f"must be a list of values or one of {{grid, {', '.join(RANDOM_KINDS)}}} = [...], "
             f"got {spec!r}")
    (kind, values), = spec.items()
    if kind not in ("grid", *RANDOM_KINDS):
        fail(f"unknown kind {kind!r}; use grid, {', '.join(RANDOM_KINDS)}")
    if not isinstance(values, list) or not values:
        fail(f"{kind} needs a non-empty list, got {values!r}")
    if kind in ("grid", "choice"):
        if len({repr(v) for v in values}) != len(values):
            fail(f"{kind} lists a value twice: {values!r}")
        return Dimension(path, kind, tuple(values))
    if len(values) != 2 or not all(_number(v) for v in values) or not values[0] < values[1]:
        fail(f"{kind} needs [low, high] with low < high, got {values!r}")
    if kind == "loguniform" and values[0] <= 0:
        fail(f"loguniform needs low > 0, got {values!r}")
    if kind == "randint" and not all(isinstance(v, int) for v in values):
        fail(f"randint needs integers [low, high], got {values!r}")
    return Dimension(path, kind, tuple(values))


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _configurations(dims: Sequence[Dimension], opts: dict[str, Any],
                    fail: Callable[[str], NoReturn]) -> tuple[Configuration, ...]:
    """Every grid point, times ``samples`` random draws where the space has random kinds."""
    grid = [d for d in dims if d.kind == "grid"]
    randoms = [d for d in dims if d.kind != "grid"]
    samples = opts.get("samples")
    if randoms and samples is None:
        fail(f"[sweep] samples is needed: {randoms[0].path!r} is random")
    if samples is not None and not _positive_int(samples):
        fail(f"[sweep] samples must be a positive integer, got {samples!r}")
    if samples is not None and not randoms:
        fail("[sweep] samples needs a random dimension in [space] (uniform, loguniform, "
             "randint, choice); a grid alone lists every point once")
    seed = opts.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        fail(f"[sweep] seed must be a non-negative integer, got {seed!r}")
    points = math.prod(len(d.values) for d in grid) * (samples or 1)
    if points > MAX_CONFIGURATIONS:
        fail(f"the space holds {points} configurations; at most {MAX_CONFIGURATIONS}")
    rng = np.random.default_rng(seed)
    out: list[Configuration] = []
    for values in itertools.product(*(d.values for d in grid)):
        for _ in range(samples or 1):
            params = dict(zip((d.path for d in grid), values, strict=True))
            params.update({d.path: _draw(d, rng) for d in randoms})
            out.append(Configuration(f"c{len(out):03d}", params))
    return tuple(out)


def _draw(d: Dimension, rng: np.random.Generator) -> Any:
    lo, hi = d.values[0], d.values[-1]
    if d.kind == "choice":
        return d.values[int(rng.integers(len(d.values)))]
    if d.kind == "randint":
        return int(rng.integers(lo, hi + 1))
    if d.kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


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
        learner = LearnerConfig(**p["learners"][0])
        key = repr((p["task"], sorted(p["world"].items()), sorted(p["train"].items()),
                    [getattr(learner, n) for n in ActorCritic.shared]))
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
def _seeds(value: Any, fail: Callable[[str], NoReturn]) -> tuple[int, ...]:
    from uavtrack.options import parse_seeds

    if isinstance(value, str):
        try:
            value = parse_seeds(value)
        except ValueError as e:
            fail(f"[sweep] seeds: {e}")
    if not isinstance(value, list) or not value or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value):
        fail(f"[sweep] seeds must be a non-empty list of non-negative integers, got {value!r}")
    if len(set(value)) != len(value):
        fail(f"[sweep] seeds must be distinct, got {value!r}")
    return tuple(value)


def _positive_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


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
    return _prefixed_text(fail, f"configuration {c.name} ({shown})")


def _prefixed_text(fail: Callable[[str], NoReturn], label: str) -> Callable[[str], NoReturn]:
    def prefixed(msg: str) -> NoReturn:
        fail(f"{label}: {msg}")

    return prefixed
