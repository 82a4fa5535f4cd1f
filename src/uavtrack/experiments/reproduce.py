"""``uavtrack reproduce``: every experiment by name (:data:`EXPERIMENTS`), the options each
takes, and running one (its training runs first on Ray with ``--ray``).

Each experiment's module is imported only when it runs: E8 and E9 need no more than the
policies they fly, E6 the sweep engine, E7 the flight extra.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from uavtrack.errors import UsageError

if TYPE_CHECKING:
    from uavtrack.safety import SafetyConfig

__all__ = ["DEFAULT_SEEDS", "EXPERIMENTS", "Experiment", "Request", "check", "reproduce"]

DEFAULT_SEEDS = 5
"""Training seeds per learner without --seeds (E6: its sweep files')."""


@dataclasses.dataclass(frozen=True)
class Request:
    """What ``uavtrack reproduce`` asks of an experiment: its options as given (None: not
    given)."""

    out: Path
    seeds: int | None = None
    scale: float = 1.0
    progress: bool = True
    transfer_algos: tuple[str, ...] = ("mn-ddpg", "td3")
    scratch_algos: tuple[str, ...] = ()
    ray: bool = False
    cpus: int | None = None
    address: str | None = None
    config: Path | None = None
    safety: SafetyConfig | None = None
    """E8's filter parameters, from the [safety] table of ``config`` (None: the defaults)."""

    @property
    def num_seeds(self) -> int:
        return DEFAULT_SEEDS if self.seeds is None else self.seeds


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One experiment of ``uavtrack reproduce``: how it runs, what it refuses."""

    run: Callable[[Request], list[Path]]
    refusal: Callable[[Request], str | None]
    """The option of a request that does not go with the experiment, as an error; or None."""
    ray: bool = False
    """Whether --ray trains its runs on the sweep engine first."""


# --------------------------------------------------------------------------- the runs
def _paper(name: str) -> Callable[[Request], list[Path]]:
    """E1, E2 or E3 (uavtrack.experiments.paper) into ``out/NAME``."""
    def run(r: Request) -> list[Path]:
        from uavtrack.experiments import paper

        experiment: Callable[[Path, int, float, bool], list[Path]] = getattr(paper, name)
        return experiment(r.out / name, r.num_seeds, r.scale, r.progress)

    return run


def _e4(r: Request) -> list[Path]:
    from uavtrack.experiments.paper import e4

    return e4(r.out / "e4", r.num_seeds, r.scale, r.progress, r.transfer_algos,
              r.scratch_algos)


def _e5(r: Request) -> list[Path]:
    from uavtrack.experiments.e5_robustness import e5

    return e5(r.out / "e5", r.num_seeds, r.scale, r.progress, r.scratch_algos)


def _e6(r: Request) -> list[Path]:
    from uavtrack.experiments.e6_curricula import e6
    from uavtrack.sweep.driver import import_ray, probe_address

    if r.address is not None:
        probe_address(r.address)
    import_ray()
    return e6(r.out / "e6", r.seeds, r.scale, r.progress, cpus=r.cpus, address=r.address)


def _e7(r: Request) -> list[Path]:
    from uavtrack.experiments.e7_sim_to_sim import e7

    return e7(r.out / "e7", r.num_seeds, r.scale, r.progress)


def _e8(r: Request) -> list[Path]:
    from uavtrack.experiments.e8_safety import EPISODES, e8

    return e8(r.out / "e8", max(1, round(EPISODES * r.scale)), r.safety, progress=r.progress)


def _e9(r: Request) -> list[Path]:
    from uavtrack.experiments.e9_teams import e9

    return e9(r.out / "e9", r.num_seeds, r.scale, progress=r.progress)


def _all(r: Request) -> list[Path]:
    """The paper's experiments, one after another."""
    from uavtrack.experiments.runs import PAPER_EXPERIMENTS

    return [path for name in PAPER_EXPERIMENTS for path in EXPERIMENTS[name].run(r)]


# ------------------------------------------------------------------- what each refuses
def _in_process(r: Request) -> str | None:
    """The experiments trained in this process (or with --ray on Ray first)."""
    if r.config is not None:
        return "--config goes with e8 (its [safety] table)"
    if (r.cpus is not None or r.address is not None) and not r.ray:
        return "--cpus and --address go with --ray (or e6)"
    return None


def _on_the_sweep_engine(r: Request) -> str | None:
    """E6: always on Ray."""
    return "--config goes with e8 (its [safety] table)" if r.config is not None else None


def _trains_nothing(r: Request) -> str | None:
    """E8: the shipped policies' evaluations."""
    for option in ("seeds", "cpus", "address"):
        if getattr(r, option) is not None:
            return (f"--{option} does not go with e8: it trains nothing (it flies the shipped "
                    "policies)")
    if r.ray or r.scratch_algos:
        return "--ray and --scratch-algos do not go with e8: it trains nothing"
    return None


def _team_runs(r: Request) -> str | None:
    """E9: team runs, trained in this process."""
    for option in ("config", "cpus", "address"):
        if getattr(r, option) is not None:
            return f"--{option} does not go with e9"
    if r.ray or r.scratch_algos:
        return ("--ray and --scratch-algos do not go with e9: its team runs train in this "
                "process")
    return None


EXPERIMENTS: dict[str, Experiment] = {
    "e1": Experiment(_paper("e1"), _in_process, ray=True),
    "e2": Experiment(_paper("e2"), _in_process, ray=True),
    "e3": Experiment(_paper("e3"), _in_process, ray=True),
    "e4": Experiment(_e4, _in_process, ray=True),
    "e5": Experiment(_e5, _in_process, ray=True),
    "e6": Experiment(_e6, _on_the_sweep_engine),
    "e7": Experiment(_e7, _in_process, ray=True),
    "e8": Experiment(_e8, _trains_nothing),
    "e9": Experiment(_e9, _team_runs),
    "all": Experiment(_all, _in_process, ray=True),
}
"""The experiments by name (``all``: E1-E4)."""

SCRATCH_EXPERIMENTS = ("e4", "e5", "all")
"""Those that train E4's learners, which --scratch-algos adds to."""


def check(name: str, request: Request) -> None:
    """Refuse (UsageError) a request with options that do not go with the experiment
    ``name`` or with each other."""
    if request.scratch_algos and name not in SCRATCH_EXPERIMENTS:
        raise UsageError(f"--scratch-algos goes with e4, e5 or all (E4's learners), not {name}")
    if request.cpus is not None and request.address is not None:
        raise UsageError("--cpus sizes a local Ray; a cluster (--address) has its own")
    problem = EXPERIMENTS[name].refusal(request)
    if problem is not None:
        raise UsageError(problem)


def reproduce(name: str, request: Request) -> list[Path]:
    """Run the experiment ``name`` (after :func:`check`): its training runs on Ray first
    when ``request.ray``, then the experiment itself; the files written."""
    experiment = EXPERIMENTS[name]
    if request.ray and experiment.ray:
        from uavtrack.sweep.reproduce import train_all

        train_all(name, request.out, request.num_seeds, request.scale, request.transfer_algos,
                  address=request.address, cpus=request.cpus,
                  scratch_algos=request.scratch_algos)
    return experiment.run(request)
