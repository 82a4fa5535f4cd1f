"""How long a run trains, how often it looks, and which policy it delivers (docs/model.md §4.5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uavtrack.config import CONDITIONS, world_config
from uavtrack.errors import ConfigError
from uavtrack.limits import SEED, TRAIN, check_range


@dataclass(frozen=True)
class TrainSettings:
    """How long to train and how often to look. [R] values are ours."""

    episodes: int = 300
    """Episodes per agent."""
    seeds: tuple[int, ...] = (0,)
    """One agent per seed; seeds the agent's world and its learner."""
    eval_interval: int = 10_000
    """Environment steps (of each world: loop iterations) between evaluations."""
    eval_episodes: int = 20
    """Test episodes per periodic evaluation."""
    final_eval_episodes: int = 100
    """Test episodes of the final evaluation."""
    keep_best: bool = False
    """The run's policy is, per agent, the best snapshot (actor, critic and targets) on the
    validation episodes, checked at every evaluation and after the last episode, as SB3's
    EvalCallback keeps a best model; off: the last weights. Best: the highest tracking ratio
    among the snapshots that collide in at most ``max_validation_collisions`` of the episodes
    (while none does: the fewest failed episodes, collisions plus lost targets, so that an
    untrained policy that loses the target instead of colliding is not kept). A policy
    trained at a constant learning rate swings between more tracking and more collisions from
    one evaluation to the next; this keeps the last swing from deciding the result."""
    validation_episodes: int = 300
    """Episodes per validation check (``keep_best``), on seeds disjoint from the test seeds.
    [R] (tuned with the limit below, docs/model.md §7.3)"""
    max_validation_collisions: float = 0.015
    """Collision rate on the validation episodes above which a snapshot is not kept while one
    below it exists. [R] (tuned, see docs/results, "Tuning for the quality target")"""
    validation_conditions: str | dict[str, Any] | None = None
    """keep_best: a shipped condition set (e.g. "field") or a table of world fields (e.g.
    ``{brake_max = 1.5, actuator_delay = 0.2}``) the validation episodes fly under, in place of
    the run's own world and its randomisation: snapshots are then chosen for the conditions the
    policy is meant for, and a collision is contact (no ``collision_margin``, unless the table
    sets one). None: the run's world."""
    checkpoint_interval: int = 20_000
    """Environment steps between resumable checkpoints."""
    keep_checkpoints: int = 2
    """Resumable checkpoints kept (older ones are deleted)."""
    device: str = "cpu"
    progress: bool = True
    """Show a progress bar."""
    labels: tuple[str, ...] = field(default=())
    """Optional name per agent for the metrics (default: its algo)."""
    tensorboard: bool = False
    """Also write live metrics for TensorBoard under ``<run_dir>/tensorboard/``, one run per
    agent (train/tensorboard.py; needs the tensorboard package). Results are the same."""

    def __post_init__(self) -> None:
        _take_seeds_and_labels(self)
        _check_flags_and_counts(self)
        _check_seeds(self.seeds)
        c = self.max_validation_collisions
        if TRAIN["max_validation_collisions"].problem(c) is not None:
            raise ConfigError(f"TrainSettings.max_validation_collisions must be a fraction in "
                             f"[0, 1], got {c!r}")
        _check_validation_conditions(self.validation_conditions)
        if self.labels and len(self.labels) != len(self.seeds):
            raise ConfigError(f"TrainSettings.labels needs one label per seed, got {self.labels}")

    def validation_score(self, means: dict[str, np.ndarray]) -> np.ndarray:
        """keep_best's ranking of snapshots from their validation means, (K,): the tracking
        ratio (in [0, 1]) where the collision rate is acceptable, else -1 - the rate of failed
        episodes (collided or lost)."""
        ok = means["collided"] <= self.max_validation_collisions
        return np.where(ok, means["tracking_ratio"], -1.0 - means["collided"] - means["lost"])


def _take_seeds_and_labels(settings: TrainSettings) -> None:
    """``seeds`` and ``labels`` as tuples, once they are lists of integers and of names."""
    seeds = settings.seeds
    if isinstance(seeds, str | bytes) or not hasattr(seeds, "__iter__") or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ConfigError(f"TrainSettings.seeds must be a list of integers, got {seeds!r}")
    object.__setattr__(settings, "seeds", tuple(int(s) for s in seeds))
    if not isinstance(settings.labels, tuple | list) or not all(
            isinstance(x, str) for x in settings.labels):
        raise ConfigError(f"TrainSettings.labels must be a list of names, got "
                          f"{settings.labels!r}")
    object.__setattr__(settings, "labels", tuple(settings.labels))


def _check_flags_and_counts(settings: TrainSettings) -> None:
    if not isinstance(settings.device, str):
        raise ConfigError(f"TrainSettings.device must be a string, got {settings.device!r}")
    for name in ("progress", "keep_best", "tensorboard"):
        if not isinstance(getattr(settings, name), bool):
            raise ConfigError(f"TrainSettings.{name} must be true or false, got "
                              f"{getattr(settings, name)!r}")
    for name in ("episodes", "eval_interval", "eval_episodes", "final_eval_episodes",
                 "validation_episodes", "checkpoint_interval", "keep_checkpoints"):
        value = getattr(settings, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"TrainSettings.{name} must be a positive integer, got {value!r}")
        check_range("TrainSettings", name, value, TRAIN[name])  # the upper bound


def _check_seeds(seeds: tuple[int, ...]) -> None:
    if not seeds:
        raise ConfigError("TrainSettings.seeds must hold at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"TrainSettings.seeds must be distinct, got {list(seeds)}")
    if any(s < 0 for s in seeds):
        raise ConfigError(f"TrainSettings.seeds must be non-negative integers, got "
                          f"{list(seeds)}")
    for seed in seeds:
        check_range("TrainSettings", "seeds", seed, SEED)


def check_device(device: str) -> None:
    """A ConfigError unless torch can parse ``device`` and, for CUDA, has CUDA here."""
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"device {device!r} is not a torch device: {msg}") from None
    if parsed.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r}: CUDA is not available here")
    if parsed.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"device {device!r}: uavtrack trains on cpu or cuda")
    if parsed.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device {device!r}: MPS is not available here")
    if parsed.type == "cuda" and (parsed.index or 0) >= torch.cuda.device_count():
        raise ConfigError(f"device {device!r}: this machine has {torch.cuda.device_count()} "
                          "CUDA device(s)")


def _check_validation_conditions(v: Any) -> None:
    """A shipped condition set's name, a table of valid world fields, or None."""
    if isinstance(v, dict):
        try:
            world_config(**v)
        except ConfigError as e:
            raise ConfigError(f"TrainSettings.validation_conditions: {e}") from None
    elif v is not None and (not isinstance(v, str) or v not in CONDITIONS):
        raise ConfigError(f"TrainSettings.validation_conditions must be one of "
                          f"{list(CONDITIONS)} or a table of world fields, got {v!r}")
