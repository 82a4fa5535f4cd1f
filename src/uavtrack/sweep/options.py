"""The [sweep] table of a sweep file: its seeds, metrics, the resources and name of its trials,
and the adaptive options (scheduler, search, objective, ...) checked into an :class:`Adaptive`.

Each check fails through the ``fail`` of uavtrack.sweep.spec, which names the file.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from uavtrack.rollout import METRICS

if TYPE_CHECKING:
    from uavtrack.sweep.space import Dimension

Fail = Callable[[str], NoReturn]

SWEEP_KEYS = {"seeds", "metrics", "samples", "seed", "pack", "max_agents", "cpus_per_trial",
              "max_failures", "threshold", "name", "scheduler", "search", "objective", "mode",
              "grace_period", "reduction_factor", "perturbation_interval"}
SCHEDULERS = ("asha", "pbt")
SEARCHES = ("grid", "optuna", "hyperopt")
OBJECTIVES = tuple(f"validation_{m}" for m in METRICS) + ("validation_score",)
"""What a scheduler or searcher may compare: a metric of the validation check (keep_best's,
on the validation seeds; never the test seeds), averaged over the trial's seeds."""
_HIGHER_IS_BETTER = {"validation_return", "validation_success", "validation_tracking_ratio",
                     "validation_length", "validation_score"}
_ADAPTIVE_KEYS = {"objective", "mode", "grace_period", "reduction_factor",
                  "perturbation_interval"}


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
class TrialOptions:
    """[sweep] cpus_per_trial, max_failures, threshold and name, checked."""

    cpus: float
    failures: int
    threshold: float
    name: str


def metrics(opts: dict[str, Any], fail: Fail) -> tuple[str, ...]:
    value = opts.get("metrics", list(METRICS))
    if not isinstance(value, list) or not value or not all(m in METRICS for m in value):
        fail(f"[sweep] metrics must be a non-empty list of {list(METRICS)}, got {value!r}")
    return tuple(value)


def search(opts: dict[str, Any], fail: Fail) -> str:
    value = opts.get("search", "grid")
    if value not in SEARCHES:
        fail(f"[sweep] search must be one of {list(SEARCHES)}, got {value!r}")
    return str(value)


def trial_options(opts: dict[str, Any], where: str, fail: Fail) -> TrialOptions:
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
    return TrialOptions(float(cpus), failures, float(threshold), name)


def adaptive(opts: dict[str, Any], kind: str, pack: str, dims: Sequence[Dimension],
             payloads: dict[str, dict[str, Any]], max_evaluations: Callable[[], int],
             fail: Fail) -> Adaptive | None:
    """[sweep] scheduler / search / objective / ...: checked; None when neither is given
    (the sweep runs as a grid of one-step trials, as it always did). ``max_evaluations``
    bounds a trial's reports once the options pass."""
    scheduler, searcher = opts.get("scheduler"), opts.get("search", "grid")
    if scheduler is None and searcher == "grid":
        given = sorted(_ADAPTIVE_KEYS & set(opts))
        if given:
            fail(f"[sweep] {given[0]} needs scheduler = {' | '.join(map(repr, SCHEDULERS))} or "
                 "search = 'optuna' | 'hyperopt'")
        return None
    if scheduler is not None and scheduler not in SCHEDULERS:
        fail(f"[sweep] scheduler must be one of {list(SCHEDULERS)}, got {scheduler!r}")
    what = f"scheduler = {scheduler!r}" if scheduler is not None else f"search = {searcher!r}"
    _check_adaptive_base(what, kind, pack, payloads, fail)
    objective, mode = _objective(opts, fail)
    samples = _samples(opts, searcher, dims, fail)
    grace, factor, interval = _schedule_options(opts, fail)
    if scheduler == "pbt":
        _check_pbt(searcher, dims, fail)
    return Adaptive(scheduler, searcher, objective, mode, samples, opts.get("seed", 0), grace,
                    factor, interval, max_evaluations())


def _check_adaptive_base(what: str, kind: str, pack: str,
                         payloads: dict[str, dict[str, Any]], fail: Fail) -> None:
    if kind == "curriculum":
        fail(f"[sweep] {what} needs a run base; a curriculum base runs as a grid")
    if pack != "seeds":
        fail(f"[sweep] {what} needs pack = 'seeds': a trial stopped or exploited must be one "
             "configuration")
    first = next(iter(payloads.values()))
    if not first["train"].get("keep_best", False):
        fail(f"[sweep] {what} compares validation checks: set [base.train] keep_best = true "
             "(the periodic evaluation flies the test seeds, which nothing may tune on)")


def _objective(opts: dict[str, Any], fail: Fail) -> tuple[str, str]:
    objective = opts.get("objective", "validation_tracking_ratio")
    if objective not in OBJECTIVES:
        fail(f"[sweep] objective must be one of {list(OBJECTIVES)}, got {objective!r}")
    mode = opts.get("mode", "max" if objective in _HIGHER_IS_BETTER else "min")
    if mode not in ("max", "min"):
        fail(f"[sweep] mode must be 'max' or 'min', got {mode!r}")
    return objective, mode


def _samples(opts: dict[str, Any], searcher: str, dims: Sequence[Dimension], fail: Fail) -> Any:
    samples = opts.get("samples", 1)
    if searcher != "grid":
        if not dims:
            fail(f"[sweep] search = {searcher!r} needs a [space] to sample")
        if not positive_int(samples):
            fail(f"[sweep] samples (the searcher's trials) must be a positive integer, got "
                 f"{samples!r}")
    return samples


def _schedule_options(opts: dict[str, Any],
                      fail: Fail) -> tuple[int, float, int]:
    grace = opts.get("grace_period", 1)
    if not positive_int(grace):
        fail(f"[sweep] grace_period must be a positive integer (evaluations), got {grace!r}")
    factor = opts.get("reduction_factor", 3)
    if not number(factor) or factor <= 1:
        fail(f"[sweep] reduction_factor must be a number > 1, got {factor!r}")
    interval = opts.get("perturbation_interval", 2)
    if not positive_int(interval):
        fail(f"[sweep] perturbation_interval must be a positive integer (evaluations), got "
             f"{interval!r}")
    return grace, float(factor), interval


def _check_pbt(search: str, dims: Sequence[Dimension], fail: Fail) -> None:
    if search != "grid":
        fail("[sweep] scheduler = 'pbt' explores its own values: leave search = 'grid'")
    if not dims or any(not d.path.startswith("learner.") or not all(number(v) for v in d.values)
                       for d in dims):
        fail("[sweep] scheduler = 'pbt' mutates learner fields of numbers only "
             "([space] learner.F); the world and training settings stay fixed")


def seeds(value: Any, fail: Fail) -> tuple[int, ...]:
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


def positive_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def prefixed_text(fail: Fail, label: str) -> Fail:
    def prefixed(msg: str) -> NoReturn:
        fail(f"{label}: {msg}")

    return prefixed
