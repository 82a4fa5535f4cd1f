"""The [space] table of a sweep file: its dimensions (a grid's values, or a random kind's
range), each path checked against the fields a trial's config has, and the configurations
they span (every grid point, times the random draws of the sweep's seed).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.options import config_keys
from uavtrack.sweep.options import Fail, number, positive_int, prefixed_text
from uavtrack.train.settings import TrainSettings

MAX_CONFIGURATIONS = 10_000
RANDOM_KINDS = ("uniform", "loguniform", "randint", "choice")
# A trial's seeds and labels come from the sweep; progress bars would fill a worker's log.
FIXED_TRAIN = {"seeds", "labels", "progress"}
_RUN_TOPS = {"task", "algo", "world", "learner", "train"}
_CURRICULUM_TOPS = {"algo", "eval_episodes", "world", "learner", "train", "stage"}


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


def dimensions(space: dict[str, Any], kind: str,
                fail: Fail) -> tuple[Dimension, ...]:
    dims = []
    for path, spec in _flatten(space).items():
        _check_path(path, kind, fail)
        dims.append(_dimension(path, spec, prefixed_text(fail, f"[space] {path!r}")))
    return tuple(dims)


def _check_path(path: str, kind: str, fail: Fail) -> None:
    """An error naming the path unless it names a field a trial's config has."""
    from uavtrack.train.curriculum import _STAGE_KEYS

    parts = path.split(".")
    tops = _RUN_TOPS if kind == "run" else _CURRICULUM_TOPS
    fields = {"world": config_keys(WorldConfig), "learner": config_keys(LearnerConfig),
              "train": config_keys(TrainSettings) - FIXED_TRAIN}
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


def _dimension(path: str, spec: Any, fail: Fail) -> Dimension:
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
    if len(values) != 2 or not all(number(v) for v in values) or not values[0] < values[1]:
        fail(f"{kind} needs [low, high] with low < high, got {values!r}")
    if kind == "loguniform" and values[0] <= 0:
        fail(f"loguniform needs low > 0, got {values!r}")
    if kind == "randint" and not all(isinstance(v, int) for v in values):
        fail(f"randint needs integers [low, high], got {values!r}")
    return Dimension(path, kind, tuple(values))


def configurations(dims: Sequence[Dimension], opts: dict[str, Any],
                    fail: Fail) -> tuple[Configuration, ...]:
    """Every grid point, times ``samples`` random draws where the space has random kinds."""
    grid = [d for d in dims if d.kind == "grid"]
    randoms = [d for d in dims if d.kind != "grid"]
    samples = opts.get("samples")
    if randoms and samples is None:
        fail(f"[sweep] samples is needed: {randoms[0].path!r} is random")
    if samples is not None and not positive_int(samples):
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
