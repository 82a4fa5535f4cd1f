"""The names in a run directory that more than the trainer reads
(:mod:`uavtrack.storage.run_directory`, the plots, the sweeps): the columns of its metric files
and the folder of each agent's TensorBoard run. What a run directory holds:
docs/guide/run-directories.md."""

from __future__ import annotations

import re
from collections.abc import Sequence

from uavtrack.rollout import METRICS

__all__ = ["EPISODE_COLUMNS", "EVAL_COLUMNS", "VALIDATION_COLUMNS", "run_names"]

EPISODE_COLUMNS = ["agent", "seed", "algo", "episode", "env_step", "return", "length", "success",
                   "tracking_ratio", "mean_distance", "collided", "lost", "mean_abs_accel",
                   "wall_time"]
EVAL_COLUMNS = ["agent", "seed", "algo", "env_step", "episode"] + [f"eval_{m}" for m in METRICS]
VALIDATION_COLUMNS = (EVAL_COLUMNS[:5] + [f"validation_{m}" for m in METRICS]
                      + ["best_so_far"])


def run_names(labels: Sequence[str], seeds: Sequence[int]) -> list[str]:
    """One TensorBoard run name per agent, ``<label>-seed<seed>``, safe as a folder name."""
    return [f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', label)}-seed{seed}"
            for label, seed in zip(labels, seeds, strict=True)]
