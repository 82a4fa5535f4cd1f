"""A run's resumable checkpoints in ``checkpoints/`` (:class:`Checkpointer`): saving one
atomically as ``ckpt-<step>`` after checking the weights, keeping the newest
``keep_checkpoints``, and naming what a stopped run leaves to resume from. What a checkpoint
holds: train/state.py; the file format: train/checkpoint.py.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch

from uavtrack.errors import TrainingError
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.state import TrainingState


class Checkpointer:
    """The checkpoints of the run in ``run_dir``."""

    def __init__(self, run_dir: Path, keep: int) -> None:
        self.directory = run_dir / "checkpoints"
        self.keep = keep

    def check_finite(self, networks: Mapping[str, torch.Tensor], step: int) -> None:
        """TrainingError on the first non-finite parameter: no checkpoint of broken weights."""
        for name, t in networks.items():
            if not torch.isfinite(t).all():
                raise TrainingError(f"non-finite parameter {name} at env step {step}; "
                                    f"{self.kept()}")

    def save(self, state: TrainingState) -> Path:
        """``state`` as ``ckpt-<step>``; the older ones beyond ``keep`` are removed."""
        path = state.save(self.directory / f"ckpt-{state.progress.step:09d}")
        self._prune()
        return path

    def _prune(self) -> None:
        manifests = sorted(self.directory.glob("ckpt-*.json"))
        for old in manifests[: -self.keep]:
            stem = ckpt.checkpoint_stem(old)
            for suffix in (".json", ".safetensors", ".state.safetensors"):
                stem.with_name(stem.name + suffix).unlink(missing_ok=True)

    def kept(self) -> str:
        """What a stopped run leaves to resume from: its last good checkpoint, or none yet."""
        latest = ckpt.latest_good_checkpoint(self.directory, "ckpt-*")
        if latest is None:
            return "no checkpoint exists yet (--resume starts the run again)"
        return f"the last good checkpoint {latest.path} is kept"
