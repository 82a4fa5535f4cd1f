"""The one way a run is trained: :func:`run_or_resume` (a :class:`~uavtrack.train.spec.RunSpec`
into a directory) skips a finished run, resumes an interrupted one from its last good
checkpoint, or starts it; :func:`plan_run` says which first (a caller that logs it, or loads
what a fresh start needs only then), and :meth:`RunPlan.run` / :meth:`RunPlan.steps` do it.
Every caller (``uavtrack train`` and ``--resume``, a curriculum's stages, sweep trials, the
experiments' runs) goes through here, so "start, resume or skip" has one meaning.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from uavtrack.errors import ConfigError
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.run import TrainingRun, TrainResult
from uavtrack.train.spec import RunSpec
from uavtrack.train.trainer import train_steps

__all__ = ["Action", "FinishedCheck", "Mode", "RunOutcome", "RunPlan", "check_finished",
           "plan_run", "run_finished", "run_or_resume"]

Action = Literal["trained", "resumed", "skipped"]
Mode = Literal["continue", "resume", "fresh"]
"""``continue``: skip a finished run, else resume, else start; ``resume``: resume (a finished
run too: its end again), else start; ``fresh``: start (``train`` without ``--resume``)."""


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_or_resume` did."""

    action: Action
    resumed_from: Path | None = None
    """The checkpoint a resumed run continued from (its manifest)."""
    result: TrainResult | None = None
    """The trained run's final evaluation (None: skipped)."""


@dataclass(frozen=True)
class FinishedCheck:
    """How the refusal of a finished run that is not the spec's names it: ``label``, the run
    the caller trains there (``stage a of the curriculum``), and ``fix``, what to do."""

    label: str
    fix: str


def run_finished(directory: Path) -> bool:
    """A run is finished once its policy and its final evaluation are on disk."""
    return (directory / "final_eval.json").exists() and (directory / "policy.json").exists()


def check_finished(spec: RunSpec, directory: Path, check: FinishedCheck) -> None:
    """A one-line ConfigError, naming the first differing field, when the finished run in
    ``directory`` is not ``spec``'s (train/identity.py: its policy file's identity, else its
    marker's; a run written before the identity is not checked)."""
    from uavtrack.storage.files import read_json
    from uavtrack.storage.run_directory import MARKER, read_marker
    from uavtrack.train.identity import check_same

    try:
        policy = read_json(directory / "policy.json", ConfigError)
    except OSError:
        policy = None
    meta = policy.get("meta") if isinstance(policy, dict) else None
    stored = meta.get("identity") if isinstance(meta, dict) else None
    where = directory / "policy.json"
    if stored is None:
        stored, where = (read_marker(directory) or {}).get("identity"), directory / MARKER
    check_same(stored, spec.identity(), str(where), check.label, check.fix)


@dataclass(frozen=True)
class RunPlan:
    """What :func:`plan_run` found: the run, its directory, the action and the checkpoint a
    resumed run continues from."""

    spec: RunSpec
    directory: Path
    action: Action
    checkpoint: ckpt.Checkpoint | None = None

    def steps(self, *, init: ckpt.Checkpoint | None = None,
              init_parts: Sequence[str] | None = None, carry: ckpt.Checkpoint | None = None,
              keep: Sequence[str] = ()) -> Generator[TrainingRun, None, RunOutcome]:
        """Do it, pausing after each periodic evaluation (:func:`~uavtrack.train.trainer.
        train_steps`). A fresh start begins from ``init`` (``init_parts`` of it) and carries
        ``keep`` from ``carry`` (train/transfer.py)."""
        if self.action == "skipped":
            return RunOutcome("skipped")
        result = yield from train_steps(self.directory, self.spec, init=init,
                                        init_parts=init_parts, carry=carry, keep=keep,
                                        resume_from=self.checkpoint)
        return RunOutcome(self.action, None if self.checkpoint is None else self.checkpoint.path,
                          result)

    def run(self, *, init: ckpt.Checkpoint | None = None,
            init_parts: Sequence[str] | None = None, carry: ckpt.Checkpoint | None = None,
            keep: Sequence[str] = ()) -> RunOutcome:
        """Do it (:meth:`steps` to its end)."""
        steps = self.steps(init=init, init_parts=init_parts, carry=carry, keep=keep)
        while True:
            try:
                next(steps)
            except StopIteration as done:
                outcome: RunOutcome = done.value
                return outcome


def plan_run(spec: RunSpec, directory: str | Path, mode: Mode = "continue",
             check: FinishedCheck | None = None) -> RunPlan:
    """What training ``spec`` into ``directory`` does (``mode``); with ``check``, a finished
    run found there must be the spec's (:func:`check_finished`)."""
    directory = Path(directory)
    if mode == "continue" and run_finished(directory):
        if check is not None:
            check_finished(spec, directory, check)
        return RunPlan(spec, directory, "skipped")
    latest = (None if mode == "fresh"
              else ckpt.latest_good_checkpoint(directory / "checkpoints", "ckpt-*"))
    return RunPlan(spec, directory, "trained" if latest is None else "resumed", latest)


def run_or_resume(spec: RunSpec, directory: str | Path, *, mode: Mode = "continue",
                  check: FinishedCheck | None = None, init: ckpt.Checkpoint | None = None,
                  init_parts: Sequence[str] | None = None, carry: ckpt.Checkpoint | None = None,
                  keep: Sequence[str] = ()) -> RunOutcome:
    """Train ``spec`` into ``directory``: skip it if finished, resume it from its last good
    checkpoint, or start it (``mode``, ``check``: :func:`plan_run`; ``init``,
    ``init_parts``, ``carry``, ``keep``: what a fresh start begins from, :meth:`RunPlan.steps`).
    """
    return plan_run(spec, directory, mode, check).run(init=init, init_parts=init_parts,
                                                      carry=carry, keep=keep)
