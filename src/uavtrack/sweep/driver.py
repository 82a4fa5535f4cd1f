"""The sweep driver on Ray Tune: one Tune trial per packed group, resumable, fault tolerant.

Why Tune drives a grid of groups rather than sampling the space itself: every configuration is
expanded and validated before Ray starts (uavtrack.sweep.spec), and configurations are packed
into seed-batched groups, which Tune's searchers know nothing of. Tune then does what a
distributed engine is for: placing trials on the cluster's nodes by their declared resources,
retrying a trial lost to a crash or a lost node (``FailureConfig(max_failures)``), and
restoring an interrupted experiment (``Tuner.restore``). Trials keep their own checkpoints
in their run directories (train/checkpoint.py), so a retried or restored trial continues from
its last checkpoint instead of starting again.

Sweep directory::

    sweep.json           the plan: the sweep file's content, every configuration and group
    runs/NAME/           one ordinary run (or curriculum) directory per group
    trials/NAME.json     each trial's record: status, attempts (node, pid, resumed from), error
    ray/                 Tune's experiment state (what --resume restores)
    results.csv, results.md, fig_*.png   the results (uavtrack.sweep.results)
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavtrack.errors import UsageError
from uavtrack.sweep.ray_session import (
    SESSION,
    check_fits,
    end_orphans,
    import_ray,
    init_ray,
    probe_address,
)
from uavtrack.sweep.spec import SweepPlan
from uavtrack.sweep.trial import read_record
from uavtrack.sweep.tune_progress import Log, progress_callback
from uavtrack.sweep.tune_search import adaptive_setup
from uavtrack.sweep.tune_trainable import trainable_class

EXPERIMENT = "tune"


@dataclass
class SweepOutcome:
    records: dict[str, dict[str, Any]]
    """Each group's trial record (status "done", "failed", "error" or "missing"; under a
    scheduler also "early-stopped", which is no failure)."""

    def failed(self) -> dict[str, str]:
        return {name: str(r.get("error") or r["status"]) for name, r in self.records.items()
                if r["status"] not in ("done", "early-stopped")}


def trial_name(trial: Any) -> str:
    """A trial's name and directory: its group's (Tune's default spells out the config)."""
    return str(trial.config["group"]["name"])


def sample_names(out: Path, experiment: str) -> Callable[[Any], str]:
    """A searcher's trial names: c000, c001, ... in the order Tune creates the trials (the
    same on every run of the same seeded search), after every name a trial of this sweep
    already has (a restored sweep's own trials keep theirs)."""
    taken = {p.stem for p in (out / "trials").glob("c*.json")}
    taken |= {p.name for p in (out / "ray" / experiment).glob("c*") if p.is_dir()}
    names: dict[str, str] = {}

    def name(trial: Any) -> str:
        if trial.trial_id not in names:  # Tune asks for the name and the directory alike
            n = 0
            while f"c{n:03d}" in taken:
                n += 1
            taken.add(f"c{n:03d}")
            names[trial.trial_id] = f"c{n:03d}"
        return names[trial.trial_id]

    return name


def run_sweep(plan: SweepPlan, out: str | Path, address: str | None = None,
              cpus: int | None = None, resume: bool = False, log: Log = print) -> SweepOutcome:
    """Run (``resume``: continue) ``plan`` in ``out`` on a local Ray with ``cpus`` CPUs, or
    on the cluster at ``address``. Finished groups are not trained again."""
    out = Path(out).resolve()
    errors = run_groups([g.to_dict() for g in plan.groups], out, address, cpus, resume,
                        plan.cpus_per_trial, plan.max_failures, log, plan=plan)
    if plan.adaptive is not None and plan.adaptive.sampled:
        return SweepOutcome(_sampled_records(out, errors))
    return SweepOutcome(_records(plan, out, errors))


def run_groups(groups: list[dict[str, Any]], out: Path, address: str | None = None,
               cpus: int | None = None, resume: bool = False, cpus_per_trial: float = 1.0,
               max_failures: int = 2, log: Log = print,
               experiment: str = EXPERIMENT, plan: SweepPlan | None = None) -> dict[str, str]:
    """One Tune trial per group (a Group as a dict; ``run_dir`` in it places its run
    directory, else ``out/runs/NAME``), records under ``out/trials``, Tune's state under
    ``out/ray/EXPERIMENT``; the Ray errors of the trials that ended in one, by group. A
    ``plan`` with a scheduler or searcher (``plan.adaptive``) runs its trials reporting every
    evaluation (a searcher's: sampled, ``groups`` unused)."""
    _check_address(address, cpus, cpus_per_trial)
    for pid in end_orphans(out):
        log(f"sweep: ended pid {pid}, left running by the killed driver's local Ray")
    ray = import_ray()
    from ray import tune

    trials = _trials(plan, tune, groups, out, threads=max(1, int(cpus_per_trial)))
    run = tune.with_resources(trials.trainable, {"cpu": cpus_per_trial})
    storage = out / "ray"
    with _ray_running(ray, storage, address) as temp_dir:
        init_ray(ray, address, cpus, temp_dir)
        check_fits(ray, cpus_per_trial, "the local Ray" if address is None else address)
        tuner = _tuner(tune, run, trials, out, storage / experiment, resume, max_failures, log)
        return _trial_errors(tuner.fit(), trials.searched)


def _check_address(address: str | None, cpus: int | None, cpus_per_trial: float) -> None:
    """A one-line UsageError before Ray starts: an unreachable cluster, or a local Ray too
    small for one trial."""
    if address is not None:
        probe_address(address)
    if address is None and cpus_per_trial > (cpus or os.cpu_count() or 1):
        raise UsageError(f"[sweep] cpus_per_trial = {cpus_per_trial:g} but the local Ray has "
                         f"{cpus or os.cpu_count() or 1} CPUs, so no trial could start; lower "
                         "cpus_per_trial or raise --cpus")


@dataclass
class _Trials:
    """What Tune runs: the trainable, its param space and TuneConfig arguments."""

    trainable: Any
    space: dict[str, Any]
    tune_kwargs: dict[str, Any]
    searched: bool  # sampled trials (c000, ...), named by their directories
    total: int  # the trials of the progress log
    adaptive: bool  # reporting every evaluation, each a Tune checkpoint


def _trials(plan: SweepPlan | None, tune: Any, groups: list[dict[str, Any]], out: Path,
            threads: int) -> _Trials:
    if plan is None or plan.adaptive is None:
        space = {"group": tune.grid_search(groups), "out": str(out), "threads": threads}
        return _Trials(trainable_class(), space, {}, False, len(groups), adaptive=False)
    trainable, space, tune_kwargs = adaptive_setup(plan, tune, groups, out, threads)
    a = plan.adaptive
    total = a.samples if a.search != "grid" else len(plan.configurations)
    return _Trials(trainable, space, tune_kwargs, a.sampled, total, adaptive=True)


@contextlib.contextmanager
def _ray_running(ray: Any, storage: Path, address: str | None) -> Iterator[str | None]:
    """While Ray runs: a local Ray's temp dir (None on a cluster), recorded in
    ``storage/SESSION`` for end_orphans; Ray shut down and the temp dir removed however the
    sweep ends."""
    # A short temp dir: Ray's socket paths must fit the 107-byte limit of Unix sockets.
    temp_dir = None if address is not None else tempfile.mkdtemp(prefix="uavtrack-ray-",
                                                                 dir="/tmp")
    try:
        if temp_dir is not None:
            from uavtrack.storage.files import atomic_write_json

            storage.mkdir(parents=True, exist_ok=True)
            atomic_write_json(storage / SESSION, {"temp_dir": temp_dir,
                                                  "driver_pid": os.getpid()})
        yield temp_dir
    finally:
        ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)
            (storage / SESSION).unlink(missing_ok=True)


def _tuner(tune: Any, run: Any, trials: _Trials, out: Path, path: Path, resume: bool,
           max_failures: int, log: Log) -> Any:
    """The Tuner of the experiment in ``path``: restored on ``resume`` where Tune saved a
    usable state, else a fresh one (whose finished runs skip)."""
    restore = resume and tune.Tuner.can_restore(str(path))
    if resume:
        log("sweep: restoring Tune's experiment state" if restore else
            "sweep: Tune saved no state before the driver stopped; every trial starts "
            "again, finished runs are kept and interrupted ones resume from their "
            "checkpoints")
    # Named before a damaged state is moved aside: a searcher's names skip those it holds.
    namer = sample_names(out, path.name) if trials.searched else trial_name
    tuner = _restored(tune, path, run, trials.searched, log) if restore else None
    if tuner is not None:
        return tuner
    return tune.Tuner(
        run,
        param_space=trials.space,
        tune_config=tune.TuneConfig(trial_name_creator=namer,
                                    trial_dirname_creator=namer, **trials.tune_kwargs),
        run_config=tune.RunConfig(
            name=path.name, storage_path=str(path.parent), verbose=0,
            failure_config=tune.FailureConfig(max_failures=max_failures),
            # a sweep trial's Tune checkpoints copy its run's: the newest few suffice
            checkpoint_config=tune.CheckpointConfig(num_to_keep=4 if trials.adaptive
                                                    else None),
            callbacks=[progress_callback(trials.total, log)]))


def _trial_errors(grid: Any, searched: bool) -> dict[str, str]:
    """The last line of each failed trial's Ray error, by group (a searcher's: by trial)."""
    errors = {}
    for i in range(len(grid)):
        result = grid[i]
        if result.error is not None and result.config:
            msg = str(result.error).strip().splitlines()
            name = Path(result.path).name if searched else result.config["group"]["name"]
            errors[name] = msg[-1] if msg else "trial error"
    return errors


def _restored(tune: Any, path: Path, run: Any, searched: bool, log: Log) -> Any:
    """Tune's experiment restored from ``path``; None after moving a damaged state aside (the
    sweep then starts its unfinished trials again, as without state), or a one-line
    UsageError for a searcher's sweep, whose samples would not be drawn again."""
    why = state_damage(path)
    if why is None:
        try:
            return tune.Tuner.restore(str(path), run, resume_unfinished=True,
                                      resume_errored=True)
        except Exception as e:  # noqa: BLE001  # Tune raises many kinds for a damaged state
            why = (str(e).strip().splitlines() or [type(e).__name__])[-1][:200]
    if searched:
        raise UsageError(f"Tune's saved state in {path} is damaged ({why}); a searcher's sweep "
                         "cannot continue without it: start a new sweep (the finished runs "
                         f"stay in {path.parent.parent / 'runs'})")
    aside = path.with_name(f"{path.name}.damaged-{int(time.time())}")
    path.rename(aside)
    log(f"sweep: Tune's saved state is damaged ({why}); moved to {aside.name}, every "
        "unfinished trial starts again (finished runs are kept, interrupted ones resume from "
        "their checkpoints)")
    return None


def state_damage(path: Path) -> str | None:
    """What is wrong with the Tune state files in ``path``, or None: every file Tune restores
    from is read here first, because Tune reads some of them only once the restored sweep
    runs, and a damaged one then ends it in a traceback (or trials without their config)."""
    import json
    import pickle

    for f in sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith(".")):
        try:
            if f.name.startswith("experiment_state-"):
                data = json.loads(f.read_text())
                if not isinstance(data, dict) or not isinstance(data.get("trial_data"), list) \
                        or not isinstance(data.get("runner_data"), dict):
                    return f"{f.name} is not Tune's experiment state"
            elif f.suffix == ".pkl" or "-state-" in f.name:
                with f.open("rb") as fh:
                    pickle.load(fh)  # noqa: S301  # Tune's own files, as Tune reads them
        except Exception as e:  # noqa: BLE001  # any failure to read is damage
            return f"{f.name}: {(str(e).strip().splitlines() or [type(e).__name__])[0][:160]}"
    return None


def _sampled_records(out: Path, errors: dict[str, str]) -> dict[str, dict[str, Any]]:
    """A searcher's trials, by name, from their records (Tune's error where one ended in it)."""
    records = {}
    for path in sorted((out / "trials").glob("*.json")):
        record = read_record(out, path.stem)
        if record is None:
            continue
        if path.stem in errors and record.get("status") != "done":
            record = {**record, "status": "error", "error": errors[path.stem]}
        records[path.stem] = record
    return records


def _records(plan: SweepPlan, out: Path, errors: dict[str, str]) -> dict[str, dict[str, Any]]:
    records = {}
    for g in plan.groups:
        record = read_record(out, g.name) or {"group": g.name, "attempts": [],
                                              "status": "missing"}
        if g.name in errors and record.get("status") != "done":
            record = {**record, "status": "error", "error": errors[g.name]}
        records[g.name] = record
    return records
