"""The Tune trainables of a sweep trial: a grid's (train the group, :func:`trainable_class`)
and a scheduler's or searcher's (report every evaluation, :func:`reporting_trainable_class`),
with the export of a trial's checkpoint into Tune's and its restore (PBT's exploit).

Ray is imported inside the functions: only a sweep's driver and workers need it.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uavtrack.sweep.trial import run_group

_STANDARD_RESOURCES = ("CPU", "GPU", "memory", "object_store_memory", "accelerator_type")


def _custom_resources(ray: Any, node_id: str) -> list[str]:
    """The node's resources other than Ray's own (labels such as {"node_b": 1})."""
    for node in ray.nodes():
        if node.get("NodeID") == node_id:
            return sorted(k for k in node.get("Resources", {})
                          if k not in _STANDARD_RESOURCES and not k.startswith("node:"))
    return []


def train_group(config: dict[str, Any]) -> dict[str, Any]:
    """What one Tune trial does: train its group (``config["group"]``), record the node."""
    node = _node()
    record = run_group(config["group"], config["out"], node, threads=config["threads"])
    return {"status": record["status"], "error": record.get("error") or "",
            "node_id": node["node_id"], "done": True}


def trainable_class() -> type:
    """Tune's class trainable around :func:`train_group`: a class, not a function trainable,
    because a class trainable's ``step`` runs in the actor's main thread, where training may
    install its Ctrl-C handler (a function trainable runs in a thread of its own)."""
    from ray import tune

    class SweepTrial(tune.Trainable):
        def setup(self, config: dict[str, Any]) -> None:
            self.group_config = config

        def step(self) -> dict[str, Any]:
            return train_group(self.group_config)

        # The run directory holds the trial's checkpoints (train/checkpoint.py): a restarted
        # trial continues from them, so Tune's own checkpoint of a trial is empty.
        def save_checkpoint(self, checkpoint_dir: str) -> dict[str, Any]:
            return {}

        def load_checkpoint(self, checkpoint: Any) -> None:
            pass

    return SweepTrial


def _node() -> dict[str, Any]:
    import ray

    node_id = ray.get_runtime_context().get_node_id()
    return {"node_id": node_id, "node_ip": ray.util.get_node_ip_address(),
            "node_resources": _custom_resources(ray, node_id)}


def reporting_trainable_class() -> type:
    """The trainable of a sweep under a scheduler or searcher: each ``step`` trains the group
    to its next evaluation and reports it (trial.ReportingRun), so the scheduler can stop it
    there; a searcher's trial first builds its sampled configuration (a value a trial refuses:
    a failed trial with the one-line reason). A class trainable for the reason above."""
    from ray import tune

    from uavtrack.sweep.trial import ReportingRun

    class ReportingTrial(tune.Trainable):
        def setup(self, config: dict[str, Any]) -> None:
            self.trial_config = config
            self.run: ReportingRun | None = None
            self.reports: Any = None
            self.checkpoints: str | None = None

        def step(self) -> dict[str, Any]:
            return _next_report(self)

        def _group(self) -> dict[str, Any]:
            return trial_group(self.trial_config, self.trial_name)

        def save_checkpoint(self, checkpoint_dir: str) -> None:
            # The run directory's checkpoint at this evaluation and its metric files, copied
            # into Tune's checkpoint: the run prunes its own (keep_checkpoints), and PBT may
            # hand this one to another trial later.
            if self.run is not None:
                export_checkpoint(self.run, Path(checkpoint_dir))

        def load_checkpoint(self, checkpoint: Any) -> None:
            _load_exported(self, checkpoint)

        def cleanup(self) -> None:
            if self.reports is not None:  # stopped between reports: recorded early-stopped
                self.reports.close()

    return ReportingTrial


def _next_report(trial: Any) -> dict[str, Any]:
    """A reporting trial's next result: its run trained to the next evaluation."""
    if trial.reports is None:
        trial.reports = _reports(trial)
    result = dict(next(trial.reports))
    # The run's own checkpoint cadence: Tune records each new one as the trial's.
    latest = None if trial.run is None else _newest_checkpoint(trial.run.directory)
    if latest is not None and latest != trial.checkpoints and not result.get("done"):
        trial.checkpoints = latest
        result["should_checkpoint"] = True
    return result


def _reports(trial: Any) -> Iterator[dict[str, Any]]:
    """A reporting trial's results, one per evaluation of its run (``trial.run``, set once its
    group is built)."""
    from uavtrack.errors import UavtrackError
    from uavtrack.sweep.trial import ReportingRun, failed_sample

    config, out = trial.trial_config, Path(trial.trial_config["out"])
    params = config.get("params")
    try:
        group = trial._group()
    except UavtrackError as e:  # a searcher's sample: failed as a grid point would
        yield failed_sample(out, trial.trial_name, params, str(e).splitlines()[0])
        return
    trial.run = ReportingRun(group, out, _node(), config["threads"], params)
    yield from trial.run.reports()


EXPORT = "uavtrack-checkpoint.json"
"""In a Tune checkpoint of a sweep trial: the run directory and checkpoint it copies."""


def _newest_checkpoint(directory: Path) -> str | None:
    names = sorted((directory / "checkpoints").glob("ckpt-*.json"))
    return names[-1].name if names else None


def trial_group(config: dict[str, Any], name: str) -> dict[str, Any]:
    """A trial's group: the grid's, or built from its (sampled) values; a value a trial
    refuses raises the SweepError naming it."""
    from uavtrack.sweep.plan_record import saved_plan
    from uavtrack.sweep.spec import sampled_group

    if config.get("group") is not None:
        return dict(config["group"])
    return sampled_group(saved_plan(Path(config["out"])), name,
                         dict(config.get("params") or {})).to_dict()


def _load_exported(trial: Any, checkpoint: Any) -> None:
    """A sweep trial's Tune checkpoint restored: another trial's is PBT's exploit, and the
    trial continues that run with its own new values (adopted now, while Tune's copy is sure
    to exist); its own needs nothing: the trial resumes from its run's newest good one."""
    from uavtrack.storage.files import read_json
    from uavtrack.sweep.trial import adopt_run, run_dir

    if not isinstance(checkpoint, str | os.PathLike):
        return
    where = Path(checkpoint) / EXPORT
    if not where.is_file():
        return
    export = read_json(where)
    group = trial._group()
    out = Path(trial.trial_config["out"])
    if Path(export["run_dir"]) != run_dir(out, group):
        adopt_run(Path(checkpoint), export["checkpoint"], group, out,
                  donor_name=export["run_dir"])


def export_checkpoint(run: Any, directory: Path) -> None:
    """The paused run's checkpoint (written now unless its cadence just did) and its metric
    files, laid out as in a run directory, into ``directory``; nothing when none is paused."""
    from uavtrack.storage.files import atomic_write_json

    name = run.save_checkpoint()
    if name is None:
        return
    stem = name.removesuffix(".json")
    (directory / "checkpoints").mkdir(parents=True, exist_ok=True)
    for path in [*(run.directory / n for n in ("metrics.csv", "eval.csv", "validation.csv")),
                 *(run.directory / "checkpoints").glob(f"{stem}.*")]:
        if path.is_file():
            shutil.copyfile(path, directory / path.relative_to(run.directory))
    atomic_write_json(directory / EXPORT, {"run_dir": str(run.directory), "checkpoint": name})
