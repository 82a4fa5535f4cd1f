"""Training K agents side by side on K worlds: :func:`train_steps` trains a run (a
:class:`~uavtrack.train.spec.RunSpec`) in the loop :func:`trainer_class` picks: the off-policy
:class:`~uavtrack.train.off_policy.Trainer` or PPO's on-policy one (on_policy.py), both a
:class:`~uavtrack.train.run.TrainingRun` that writes the same run directory. Callers start,
resume or skip a run through :func:`uavtrack.train.entry.run_or_resume`; :func:`train` is the
older signature of the same.

Run directory::

    config.json          resolved world, learner and training settings, versions, seeds
    metrics.csv          one row per training episode and agent
    eval.csv             periodic deterministic evaluation on fixed test seeds
    validation.csv       with ``keep_best``: the same on the validation seeds, and which
                         snapshot became each agent's best so far
    checkpoints/         ckpt-<step>: everything needed to resume (weights, optimiser,
                         replay buffers, noise, every random generator, world state)
    policy.json/.safetensors   final actor, critic and targets of every agent (with
                         ``keep_best``: each agent's best snapshot on the validation seeds)
    final_eval.json      docs/model.md §5 metrics of that policy on the test seeds
    tensorboard/         with ``tensorboard``: live metrics, one TensorBoard run per agent
                         (train/tensorboard.py)
    .uavtrack-run        the marker: a run of uavtrack's, and its identity (train/identity.py)
    .uavtrack-files.json the manifest of the files written here (uavtrack/storage/manifest.py)
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from pathlib import Path
from typing import Any, cast

from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.protocols import OffPolicyLearner
from uavtrack.config import WorldConfig
from uavtrack.errors import CheckpointError, ConfigError
from uavtrack.storage import run_directory as rundir
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.off_policy import Trainer
from uavtrack.train.on_policy import PPOTrainer
from uavtrack.train.run import TrainingRun, TrainResult
from uavtrack.train.run_layout import EPISODE_COLUMNS, EVAL_COLUMNS, VALIDATION_COLUMNS
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec, resolved_config
from uavtrack.train.state import TrainingState
from uavtrack.train.transfer import carry_over

__all__ = ["EPISODE_COLUMNS", "EVAL_COLUMNS", "VALIDATION_COLUMNS", "TrainResult", "Trainer",
           "TrainingRun", "resolved_config", "train", "train_steps", "trainer_class"]


def trainer_class(learners: LearnerConfig | Sequence[LearnerConfig]) -> type[TrainingRun]:
    """The run of the loop that trains these learners: PPOTrainer, of PPO's on-policy loop
    (train/on_policy.py), or Trainer, of the off-policy one (train/off_policy.py); the two
    kinds cannot share a run."""
    algos = [c.algo for c in ([learners] if isinstance(learners, LearnerConfig) else learners)]
    if "ppo" not in algos:
        return Trainer
    if set(algos) != {"ppo"}:
        raise ConfigError(f"ppo agents cannot train side by side with off-policy ones, got "
                          f"{algos}: train them in separate runs")
    return PPOTrainer


def train(
    run_dir: str | Path,
    world: WorldConfig,
    learners: LearnerConfig | Sequence[LearnerConfig],
    settings: TrainSettings,
    init: ckpt.Checkpoint | None = None,
    init_parts: Sequence[str] | None = None,
    resume: bool = False,
    extra_config: dict[str, Any] | None = None,
    carry: ckpt.Checkpoint | None = None,
    keep: Sequence[str] = (),
    resume_from: ckpt.Checkpoint | None = None,
) -> TrainResult:
    """Train (or, with ``resume``, continue) a run in ``run_dir``; prefer
    ``run_or_resume(spec, dir)`` (train/entry.py), which takes the run as one
    :class:`~uavtrack.train.spec.RunSpec` and decides whether to start, resume or skip it.

    ``init``: a policy to start from (``init_parts`` of it, default all the learner's
    networks); ``carry`` + ``keep``: what else to
    take over from an earlier run's training checkpoint (train/transfer.py); ``resume_from``:
    the checkpoint to continue from when the caller has already loaded it (implies resume).
    A resumed run must be described as it started (``world``, ``learners``, ``settings`` and the
    ``extra_config`` entries that change its numbers, e.g. ``task``, ``init``, ``flight3d``): the
    checkpoint's identity (train/identity.py) is checked against that description.
    """
    spec = RunSpec.from_extra(world, learners, settings, extra_config)
    steps = train_steps(run_dir, spec, init=init, init_parts=init_parts, resume=resume,
                        carry=carry, keep=keep, resume_from=resume_from)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            result: TrainResult = done.value
            return result


def train_steps(
    run_dir: str | Path,
    spec: RunSpec,
    *,
    init: ckpt.Checkpoint | None = None,
    init_parts: Sequence[str] | None = None,
    resume: bool = False,
    carry: ckpt.Checkpoint | None = None,
    keep: Sequence[str] = (),
    resume_from: ckpt.Checkpoint | None = None,
) -> Generator[TrainingRun, None, TrainResult]:
    """:func:`train` of ``spec``, pausing after each periodic evaluation (it yields the
    trainer, whose files are flushed then); its return value is :func:`train`'s. Closing it
    stops the run there, its lock released and its worlds closed."""
    with rundir.run_lock(run_dir):  # one writer per run directory (re-entrant in a process)
        trainer = trainer_class(spec.learners)(run_dir, spec, init, init_parts)
        if resume or resume_from is not None:
            latest = resume_from or ckpt.latest_good_checkpoint(Path(run_dir) / "checkpoints",
                                                                "ckpt-*")
            if latest is None:
                raise CheckpointError(f"no usable checkpoint in {Path(run_dir) / 'checkpoints'}")
            trainer.restore(TrainingState.load(latest), latest.path)
        else:
            if carry is not None and keep:
                # what is carried (replay, the noise schedule) is an off-policy learner's
                learner = cast(OffPolicyLearner, trainer.learner)
                trainer.noise_offset = carry_over(learner, carry, keep)
            trainer.start()
        try:
            for _ in trainer.evaluations():
                yield trainer
            return trainer.finish()
        finally:
            trainer.env.close()  # the 3D worlds' simulators
