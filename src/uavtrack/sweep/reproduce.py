"""``uavtrack reproduce --ray``: E1-E4's training runs side by side on the sweep engine.

The experiments' runs (uavtrack.experiments.runs.trainings: the curricula, the runs from scratch)
are independent of each other; here each becomes one Ray trial in the directory where the
experiments look for it, so the experiments that follow find them finished and only evaluate
and draw. Each run trains exactly as it would in sequence (same seeds, same settings, one
torch thread): the results are the same, only the wall time differs.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavtrack.errors import TrainingError
from uavtrack.sweep.driver import Log, run_groups
from uavtrack.sweep.trial import read_record
from uavtrack.train.curriculum import Curriculum

if TYPE_CHECKING:
    from uavtrack.experiments.runs import ScratchRun


def curriculum_data(curriculum: Curriculum) -> dict[str, Any]:
    """A Curriculum as the data of a curriculum file (what parse_curriculum reads)."""
    return {"seeds": list(curriculum.seeds), "eval_episodes": curriculum.eval_episodes,
            "train": dict(curriculum.train),
            "stage": [dataclasses.asdict(s) for s in curriculum.stages]}


def groups(which: str, out: Path, num_seeds: int, scale: float,
           transfer_algos: Sequence[str], scratch_algos: Sequence[str] = ()
           ) -> list[dict[str, Any]]:
    """The experiments' training runs as sweep groups (uavtrack.sweep.spec.Group dicts)."""
    from uavtrack.experiments.runs import trainings

    result = []
    for directory, run in trainings(which, out, num_seeds, scale, transfer_algos,
                                    scratch_algos).items():
        if isinstance(run, Curriculum):
            payload: dict[str, Any] = {"kind": "curriculum", "data": curriculum_data(run)}
        else:
            train = {k: v for k, v in dataclasses.asdict(run.settings).items()
                     if k != "progress"}
            payload = {"kind": "run", "task": run.task, "world": {},
                       "learners": [c.to_dict() for c in run.learners],
                       "train": train, "extra": run.extra}
        name = os.path.relpath(directory, out).replace(os.sep, "-")
        result.append({"name": name, "configs": [name], "labels": [None], "payload": payload,
                       "run_dir": str(directory.resolve()), "cost": _cost(run)})
    # Longest first: Ray starts trials in this order, and on few CPUs the run started last
    # decides the wall time (the curricula take longest, then E4's pair, then E2's).
    return sorted(result, key=lambda g: -g["cost"])


def _cost(run: Curriculum | ScratchRun) -> float:
    """A run's relative training time: episodes x agents ** 0.25 (one iteration of 10 agents
    costs about 1.2x one of 5: benchmarks/reproduce_profile.py)."""
    if isinstance(run, Curriculum):
        return float(sum(s.episodes for s in run.stages) * len(run.seeds) ** 0.25)
    return float(run.settings.episodes * len(run.settings.seeds) ** 0.25)


def train_all(which: str, out: str | Path, num_seeds: int, scale: float,
              transfer_algos: Sequence[str], address: str | None = None,
              cpus: int | None = None, log: Log = print,
              scratch_algos: Sequence[str] = ()) -> None:
    """Train every run of ``which`` on Ray (records under ``out/sweep``); a TrainingError
    naming the runs that failed."""
    out = Path(out).resolve()
    todo = groups(which, out, num_seeds, scale, transfer_algos, scratch_algos)
    if not todo:  # E5: its own runs train in sequence
        log(f"reproduce: {which} has no runs for --ray; they train one after another")
        return
    log(f"reproduce: {len(todo)} training runs side by side on "
        f"{address or 'a local Ray'}: {', '.join(g['name'] for g in todo)}")
    root = out / "sweep"
    errors = run_groups(todo, root, address=address, cpus=cpus, log=log,
                        experiment=f"reproduce-{time.strftime('%Y%m%d-%H%M%S')}")
    failed = {}
    for g in todo:
        record = read_record(root, g["name"]) or {}
        if record.get("status") != "done":
            failed[g["name"]] = errors.get(g["name"]) or record.get("error") or "not finished"
    if failed:
        raise TrainingError("; ".join(f"{name}: {why}" for name, why in failed.items()))
