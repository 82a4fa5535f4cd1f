"""One sweep trial: train one packed group into its run directory, resuming where it stopped.

This is what a Ray worker runs (uavtrack.sweep.tune_trainable wraps it); it needs no Ray itself,
so the same function trains a group in the driver's process too. A group's run directory is an
ordinary run (or curriculum) directory: ``uavtrack evaluate``, ``plot`` and ``train --resume``
(``curriculum --resume``) work on it. What the sweep adds lives beside it: ``trials/NAME.json``,
the trial's record (status, every attempt with its node, the checkpoint it resumed from, the
error of a failed one).
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavtrack.errors import TrainingError, UavtrackError, UsageError
from uavtrack.storage.files import atomic_write_json, read_json

if TYPE_CHECKING:
    from uavtrack.train.entry import FinishedCheck
    from uavtrack.train.spec import RunSpec

LOCK_WAIT_S = 120.0
"""How long a trial waits for its run directory's lock: a worker of a driver that was killed
(its Ray cluster going down with it) may take a few seconds to exit and drop it."""


def run_dir(out: Path, group: dict[str, Any]) -> Path:
    """``out/runs/NAME``, or where the group's ``run_dir`` says (``reproduce --ray``)."""
    return Path(group["run_dir"]) if group.get("run_dir") else out / "runs" / group["name"]


def record_path(out: Path, name: str) -> Path:
    return out / "trials" / f"{name}.json"


def read_record(out: Path, name: str) -> dict[str, Any] | None:
    path = record_path(out, name)
    if not path.is_file():
        return None
    try:
        record = read_json(path)
    except UavtrackError:  # a record is only a log: a damaged one starts again
        return None
    return record if isinstance(record, dict) else None


def run_group(group: dict[str, Any], out: str | Path, node: dict[str, Any] | None = None,
              threads: int = 1, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Train ``group`` (a :class:`~uavtrack.sweep.spec.Group` as a dict) under ``out``; its
    trial record. A finished run is not trained again; a run with a checkpoint resumes from
    it. A :class:`UavtrackError` of the run (a non-finite loss, a damaged checkpoint) is
    recorded as the trial's failure and returned, not raised: it would fail the same way
    again, and retries are for crashes and lost nodes, which raise."""
    from uavtrack.options import set_threads
    from uavtrack.storage import run_directory as rundir

    out = Path(out)
    directory = run_dir(out, group)
    record = read_record(out, group["name"]) or {"group": group["name"],
                                                 "configs": group["configs"], "attempts": []}
    attempt: dict[str, Any] = {"started": time.time(), "pid": os.getpid(),
                               "host": socket.gethostname(), **(node or {})}
    record["attempts"].append(attempt)
    record_path(out, group["name"]).parent.mkdir(parents=True, exist_ok=True)
    record.update(status="running", error=None, run_dir=os.path.relpath(directory, out))
    atomic_write_json(record_path(out, group["name"]), record)
    set_threads(threads)
    t0 = time.perf_counter()
    try:
        _lock(directory)
        try:
            attempt.update(_train(group["payload"], directory, log))
        finally:
            rundir.release(directory)
        record["status"] = "done"
    except TrainingError as e:
        record.update(status="failed", error=f"training stopped: {_first_line(e)}")
    except UavtrackError as e:
        record.update(status="failed", error=_first_line(e))
    attempt["wall_s"] = round(time.perf_counter() - t0, 3)
    atomic_write_json(record_path(out, group["name"]), record)
    return record


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def _lock(directory: Path) -> None:
    from uavtrack.storage import run_directory as rundir

    deadline = time.monotonic() + LOCK_WAIT_S
    while True:
        try:
            rundir.acquire(directory)
            return
        except UsageError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)


def _train(payload: dict[str, Any], directory: Path,
           log: Callable[[str], None] | None) -> dict[str, Any]:
    """Train (or continue) the run; what this attempt did."""
    from uavtrack.train.entry import run_or_resume

    if payload["kind"] == "curriculum":
        return _train_curriculum(payload, directory, log)
    outcome = run_or_resume(trial_spec(payload, directory), directory,
                            check=_trial_check(directory))  # the trial's own run if finished
    return _attempt(outcome.action, outcome.resumed_from)


def _attempt(action: str, resumed_from: Path | None) -> dict[str, Any]:
    """What an attempt did, as its record says it."""
    if action == "skipped":
        return {"action": "finished earlier"}
    return {"action": action, "resumed_from": None if resumed_from is None else resumed_from.name}


def trial_spec(payload: dict[str, Any], directory: Path) -> RunSpec:
    """What a run trial trains: its world, learners and settings, recorded as the sweep's
    group (with what the payload adds, e.g. the experiment of ``reproduce --ray``)."""
    from uavtrack.sweep.spec import build_run
    from uavtrack.train.spec import RunSpec

    world, learners, settings = build_run(payload)
    records = {"task": payload["task"], "init": None, "sweep": {"group": directory.name},
               **payload.get("extra", {})}
    return RunSpec.from_extra(world, learners, settings, records, "the sweep's payload")


def _trial_check(directory: Path) -> FinishedCheck:
    from uavtrack.train.entry import FinishedCheck

    return FinishedCheck(f"trial {directory.name} of the sweep",
                         f"move {directory} away and resume the sweep")


def check_done(payload: dict[str, Any], directory: Path) -> None:
    """A one-line UavtrackError unless ``directory`` holds the trial's finished run (a
    curriculum: every finished stage its own, the final stages finished): missing or
    unfinished ("retrain"), or another run's (the first differing field; not retrained)."""
    from uavtrack.train.curriculum import check_stage
    from uavtrack.train.entry import check_finished, run_finished

    if payload["kind"] == "curriculum":
        from uavtrack.sweep.spec import build_curriculum

        curriculum = build_curriculum(payload)
        for stage in curriculum.stages:
            if run_finished(directory / stage.name):
                check_stage(curriculum, stage, directory / stage.name)
        unfinished = [s.name for s in curriculum.final_stages()
                      if not run_finished(directory / s.name)]
        if unfinished:
            raise MissingRun(f"{directory}: stage {unfinished[0]} is missing or unfinished")
        return
    if not run_finished(directory):
        raise MissingRun(f"{directory} holds no finished run (missing or unfinished)")
    check_finished(trial_spec(payload, directory), directory, _trial_check(directory))


class MissingRun(UavtrackError):
    """A trial recorded as done whose run is not (or no longer) on disk: train it again."""


def _train_curriculum(payload: dict[str, Any], directory: Path,
                      log: Callable[[str], None] | None) -> dict[str, Any]:
    from uavtrack.storage import run_directory as rundir
    from uavtrack.sweep.spec import build_curriculum
    from uavtrack.train.curriculum import run_curriculum
    from uavtrack.train.entry import run_finished

    curriculum = build_curriculum(payload)
    final = directory / curriculum.stages[-1].name
    if run_finished(final):
        return {"action": "finished earlier"}
    resumed = [p.name for p in directory.glob("*/checkpoints/ckpt-*.json")]
    done = [s.name for s in curriculum.stages if run_finished(directory / s.name)]
    rundir.write_marker(directory, "curriculum")
    record = directory / "curriculum.json"
    if not record.is_file():  # as `uavtrack curriculum` writes it: --resume and evaluate read it
        atomic_write_json(record, {"file": "sweep", "source": payload["data"],
                                   "resolved": curriculum.to_dict()})
    # No report.md (its figures and animation cost minutes): `uavtrack curriculum --resume
    # DIR` on the finished directory writes it.
    run_curriculum(curriculum, directory, progress=False, log=log or (lambda _: None))
    return {"action": "resumed" if resumed or done else "trained",
            "stages_done_before": done, "resumed_from": sorted(resumed)[-1] if resumed else None}


# ------------------------------------------------------- trials under a scheduler / searcher
def validation_report(directory: Path, settings: Any) -> dict[str, Any]:
    """A run's last validation check (the validation.csv rows of its last env step) as one
    Tune report: each validation metric and keep_best's score averaged over the run's agents
    (the trial's seeds), and the env steps and training episodes (all agents) so far."""
    import numpy as np

    from uavtrack.rollout import METRICS
    from uavtrack.storage.files import read_csv

    header, rows = read_csv(directory / "validation.csv")
    col = {name: i for i, name in enumerate(header)}
    last = max(int(r[col["env_step"]]) for r in rows)
    latest = [r for r in rows if int(r[col["env_step"]]) == last]
    means = {m: np.array([float(r[col[f"validation_{m}"]]) for r in latest]) for m in METRICS}
    report: dict[str, Any] = {f"validation_{m}": float(means[m].mean()) for m in METRICS}
    report["validation_score"] = float(settings.validation_score(means).mean())
    report["env_steps"] = last
    report["episodes"] = sum(int(r[col["episode"]]) for r in latest)
    return report


def failed_report(error: str) -> dict[str, Any]:
    """The one report of a trial that could not train: NaN metrics (a searcher records it as
    failed), done."""
    from uavtrack.rollout import METRICS

    return {**{f"validation_{m}": math.nan for m in (*METRICS, "score")}, "env_steps": 0,
            "episodes": 0, "done": True, "status": "failed", "error": error}


def failed_sample(out: Path, name: str, params: dict[str, Any] | None,
                  error: str) -> dict[str, Any]:
    """A sampled configuration a trial refuses: recorded as the failed trial ``name`` with
    its one-line reason; the trial's one report."""
    record = read_record(out, name) or {"group": name, "configs": [name], "attempts": []}
    record.update(params=params, status="failed", error=error)
    record_path(out, name).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(record_path(out, name), record)
    return failed_report(error)


class ReportingRun:
    """A group trained under a Tune scheduler or searcher: :meth:`reports` yields one report
    per evaluation of the run (:func:`validation_report`) and a last one, with ``done``, when
    it ends. Closing the generator between two reports (the scheduler stopped the trial)
    records the trial as early-stopped with the steps and episodes it used; its run directory
    keeps its last checkpoint. The same record, lock and resume rules as :func:`run_group`."""

    def __init__(self, group: dict[str, Any], out: str | Path, node: dict[str, Any] | None = None,
                 threads: int = 1, params: dict[str, Any] | None = None) -> None:
        self.group, self.out, self.node, self.threads = group, Path(out), node, threads
        self.params = params
        self.directory = run_dir(self.out, group)
        self.trainer: Any = None
        """The trainer while it is paused at a report (None before and after)."""

    def _record(self, record: dict[str, Any]) -> None:
        atomic_write_json(record_path(self.out, self.group["name"]), record)

    def reports(self) -> Iterator[dict[str, Any]]:
        from uavtrack.options import set_threads
        from uavtrack.storage import run_directory as rundir

        name = self.group["name"]
        record = read_record(self.out, name) or {"group": name, "configs": self.group["configs"],
                                                 "attempts": []}
        if self.params is not None:
            record["params"] = self.params
        attempt: dict[str, Any] = {"started": time.time(), "pid": os.getpid(),
                                   "host": socket.gethostname(), **(self.node or {})}
        record["attempts"].append(attempt)
        record_path(self.out, name).parent.mkdir(parents=True, exist_ok=True)
        record.update(status="running", error=None, run_dir=os.path.relpath(self.directory,
                                                                            self.out))
        self._record(record)
        set_threads(self.threads)
        t0 = time.perf_counter()
        last: dict[str, Any] = {}
        try:
            _lock(self.directory)
            train = self._train(attempt)
            try:
                for report in train:
                    last = report
                    record.update(env_steps=report["env_steps"], episodes=report["episodes"])
                    self._record(record)
                    yield report
            finally:
                train.close()  # closed before the lock is released
                rundir.release(self.directory)
            record["status"] = "done"
        except GeneratorExit:  # stopped by the scheduler after its last report
            attempt["wall_s"] = round(time.perf_counter() - t0, 3)
            record["status"] = "early-stopped"
            self._record(record)
            raise
        except TrainingError as e:
            record.update(status="failed", error=f"training stopped: {_first_line(e)}")
        except UavtrackError as e:
            record.update(status="failed", error=_first_line(e))
        attempt["wall_s"] = round(time.perf_counter() - t0, 3)
        if record["status"] == "done":
            settings = trial_spec(self.group["payload"], self.directory).settings
            last = validation_report(self.directory, settings)
            record.update(env_steps=last["env_steps"], episodes=last["episodes"])
            final = {**last, "done": True, "status": "done", "error": ""}
        else:
            final = {**failed_report(record["error"]), **{k: v for k, v in last.items()
                                                           if k in ("env_steps", "episodes")}}
        self._record(record)
        yield final

    def _train(self, attempt: dict[str, Any]) -> Generator[dict[str, Any], None, None]:
        from uavtrack.train.entry import plan_run

        directory = self.directory
        spec = trial_spec(self.group["payload"], directory)
        plan = plan_run(spec, directory, check=_trial_check(directory))
        attempt.update(_attempt(plan.action, None if plan.checkpoint is None
                                else plan.checkpoint.path))
        steps = plan.steps()
        try:
            for trainer in steps:
                self.trainer = trainer
                yield validation_report(directory, spec.settings)
        finally:
            self.trainer = None
            steps.close()  # a stopped trial: its lock and worlds go now, not at collection

    def save_checkpoint(self) -> str | None:
        """The run's checkpoint at the paused trainer's step (written unless the run's own
        cadence just wrote it), by name; None when no trainer is paused."""
        trainer = self.trainer
        if trainer is None:
            return None
        path = self.directory / "checkpoints" / f"ckpt-{trainer.step:09d}.json"
        if not path.is_file():
            trainer.save_checkpoint()
        return path.name


def adopt_run(donor: Path, checkpoint: str, group: dict[str, Any], out: Path,
              donor_name: str | None = None) -> None:
    """PBT's exploit: the trial's run directory becomes the donor trial's run at
    ``checkpoint`` (its metric files and that checkpoint, copied from ``donor``: a run
    directory, or a Tune checkpoint laid out as one), described by the trial's
    own new configuration, so that the trial continues the donor's training with its
    perturbed values: the checkpoint's and the marker's identity become the trial's (the
    learning rates live in the learner, built from the configuration, not in the
    checkpoint's optimiser moments)."""
    import shutil

    from uavtrack.storage import run_directory as rundir
    from uavtrack.storage.files import read_json
    directory = run_dir(out, group)
    spec = trial_spec(group["payload"], directory)
    config = spec.config()
    stem = checkpoint.removesuffix(".json")
    sources = [donor / n for n in ("metrics.csv", "eval.csv", "validation.csv")]
    sources += sorted((donor / "checkpoints").glob(f"{stem}.*"))
    if not (donor / "checkpoints" / f"{stem}.json").is_file():
        raise UavtrackError(f"PBT: {donor_name or donor} no longer holds checkpoint {stem}")
    with rundir.run_lock(directory):
        rundir.clear_run(directory)
        (directory / "checkpoints").mkdir(parents=True, exist_ok=True)
        for path in sources:
            if path.is_file():
                target = directory / path.relative_to(donor)
                shutil.copyfile(path, target)
                rundir.record_written(target, target.read_bytes())
        manifest_path = directory / "checkpoints" / f"{stem}.json"
        manifest = read_json(manifest_path)
        manifest["meta"].update(identity=spec.identity(), config=config)
        atomic_write_json(manifest_path, manifest)
        atomic_write_json(directory / "config.json", config)
        rundir.write_marker(directory, "run", spec.identity())
    record = read_record(out, group["name"])
    if record is not None:  # where its history came from
        record.setdefault("exploited", []).append(
            {"from": str(donor_name or donor), "checkpoint": checkpoint})
        atomic_write_json(record_path(out, group["name"]), record)
