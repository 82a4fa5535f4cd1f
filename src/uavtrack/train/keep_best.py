"""``keep_best``: each agent's best snapshot on the validation seeds (:class:`KeepBest`), a
callback of the run's evaluations in the manner of Stable-Baselines3's ``EvalCallback`` with
``best_model_save_path``. After every periodic evaluation (and on the last weights) it flies the
policy on the validation seeds, in the validation world, and keeps the networks of every agent
whose score beat its best so far; the run then delivers the kept snapshots.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from uavtrack.agents.protocols import LearnerProtocol
from uavtrack.config import WorldConfig
from uavtrack.evaluation import EvalResult, validation_seeds
from uavtrack.train.recorder import RunRecorder
from uavtrack.train.settings import TrainSettings
from uavtrack.train.state import BestSnapshots

Fly = Callable[[list[int], WorldConfig | None], EvalResult]
"""The run's policy on these seeds, in this world (None: the run's)."""


class KeepBest:
    """The best snapshots so far (``best``: None before the first better one) and the check
    that updates them."""

    def __init__(self, settings: TrainSettings, world: WorldConfig, parts: Sequence[str]) -> None:
        self.settings = settings
        self.world = world
        """The validation world (train/run.py: the run's own or the chosen conditions)."""
        self.parts = tuple(parts)
        self.best: BestSnapshots | None = None

    def on_evaluation(self, fly: Fly, learner: LearnerProtocol, recorder: RunRecorder,
                      step: int, episodes: np.ndarray) -> None:
        """Snapshot every agent whose validation score beats its best so far."""
        result = fly(validation_seeds(self.settings.validation_episodes), self.world)
        means = result.agent_means()
        score = self.settings.validation_score(means)
        best = self.best
        better = score > (best.score if best is not None else -np.inf)
        recorder.validation(step, episodes, means, score, better)
        if not better.any():
            return
        state = learner.state_dict(self.parts)
        k = len(score)
        if best is None:
            best = self.best = BestSnapshots(state, np.full(k, -np.inf),
                                             np.full(k, -1, dtype=np.int64),
                                             np.full(k, -1, dtype=np.int64))
        else:
            rows = torch.from_numpy(better)
            for name, t in state.items():
                best.networks[name][rows] = t[rows]
        best.score[better] = score[better]
        best.env_step[better] = step
        best.episode[better] = episodes[better]

    def deliver(self, learner: LearnerProtocol, seeds: Sequence[int]) -> dict[str, Any]:
        """Load the kept snapshots into ``learner``; what final_eval.json says of them."""
        best = self.best
        if best is None:
            raise RuntimeError("keep_best: no snapshot was kept yet")
        learner.load_state_dict(best.networks, self.parts)
        return {
            "kept": [{"seed": seed, "env_step": int(best.env_step[i]),
                      "episode": int(best.episode[i]),
                      "validation_score": float(best.score[i])}
                     for i, seed in enumerate(seeds)],
            "validation_seeds": {"first": validation_seeds(1)[0],
                                 "count": self.settings.validation_episodes},
        }
