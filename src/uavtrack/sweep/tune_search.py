"""A sweep under a scheduler or searcher ([sweep] scheduler / search): the trainable, the
param space and the TuneConfig arguments Tune gets (ASHA, PBT, Optuna, HyperOpt).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError
from uavtrack.sweep.spec import SweepPlan
from uavtrack.sweep.tune_trainable import reporting_trainable_class


def require_searcher(plan: SweepPlan) -> None:
    """A one-line UsageError unless the package of the plan's searcher imports."""
    search = plan.adaptive.search if plan.adaptive is not None else "grid"
    if search == "grid":
        return
    import importlib

    try:
        importlib.import_module(search)
    except ImportError as e:
        raise UsageError(f"[sweep] search = {search!r} needs the {search} package ({e}); "
                         "install it with pip install 'uavtrack[tune]'") from None


def _domain(tune: Any, d: Any) -> Any:
    """A [space] dimension as a searcher's domain (a grid's values: a choice among them)."""
    lo, hi = d.values[0], d.values[-1]
    if d.kind in ("grid", "choice"):
        return tune.choice(list(d.values))
    if d.kind == "randint":
        return tune.randint(lo, hi + 1)  # Tune's upper bound is exclusive; ours inclusive
    return (tune.loguniform if d.kind == "loguniform" else tune.uniform)(lo, hi)


def adaptive_setup(plan: SweepPlan, tune: Any, groups: list[dict[str, Any]], out: Path,
                    threads: int) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """The trainable, the param space and the TuneConfig arguments of a sweep under a
    scheduler or searcher."""
    a = plan.adaptive
    assert a is not None
    kwargs: dict[str, Any] = {"metric": a.objective, "mode": a.mode}
    space: dict[str, Any] = {"out": str(out), "threads": threads}
    if a.scheduler == "pbt":  # the grid's points as the first population, built as they start
        space["params"] = tune.grid_search([dict(c.params) for c in plan.configurations])
    elif a.search == "grid":
        space["group"] = tune.grid_search(groups)
    else:
        space["params"] = {d.path: _domain(tune, d) for d in plan.dimensions}
        kwargs["num_samples"] = a.samples
        if a.search == "optuna":
            import optuna
            from ray.tune.search.optuna import OptunaSearch

            optuna.logging.set_verbosity(optuna.logging.WARNING)  # a line per study otherwise

            kwargs["search_alg"] = OptunaSearch(seed=a.seed)
        else:
            from ray.tune.search.hyperopt import HyperOptSearch

            kwargs["search_alg"] = HyperOptSearch(random_state_seed=a.seed)
    if a.scheduler == "asha":
        from ray.tune.schedulers import ASHAScheduler

        kwargs["scheduler"] = ASHAScheduler(time_attr="training_iteration",
                                            max_t=a.max_evaluations,
                                            grace_period=a.grace_period,
                                            reduction_factor=a.reduction_factor)
    elif a.scheduler == "pbt":
        kwargs["scheduler"] = _pbt(plan, tune)
    return reporting_trainable_class(), space, kwargs


def _pbt(plan: SweepPlan, tune: Any) -> Any:
    """Population based training over the [space]'s learner fields: every
    ``perturbation_interval`` evaluations a trial in the bottom quarter takes over a top
    trial's run (its checkpoint and history) and perturbs the values (x0.8 / x1.2, or a new
    draw)."""
    import warnings

    from ray.tune.schedulers import PopulationBasedTraining

    # Tune suggests reuse_actors + reset_config: a trial's trainer is rebuilt from its run
    # directory on every exploit anyway, so a reused actor would save only its start-up.
    warnings.filterwarnings("ignore", message="Consider boosting PBT performance")
    a = plan.adaptive
    assert a is not None
    return PopulationBasedTraining(
        time_attr="training_iteration", perturbation_interval=a.perturbation_interval,
        hyperparam_mutations={"params": {d.path: _domain(tune, d) for d in plan.dimensions}},
        quantile_fraction=0.25, resample_probability=0.25, log_config=False,
        require_attrs=True)
