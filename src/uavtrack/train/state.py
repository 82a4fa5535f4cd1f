"""What a run saves: the resumable training checkpoint and the policy file, declared as types.

A training checkpoint (``checkpoints/ckpt-<step>``, in the file format of ``checkpoint.py``)
holds a :class:`TrainingState`; this module is the one place that maps its fields to names in
the checkpoint's three files (tensors, arrays, JSON meta):

- ``networks`` -> tensors ``actor.*``, ``critic.*``, their targets, ``*_optim.*``
  (agents/state.py); PPO's: ``actor.*``, ``critic.*`` (its value network), ``log_std``,
  ``obs_norm.*``, ``optim.*`` (agents/ppo.py);
- ``best`` -> tensors ``best.<network name>``; scores, steps and episodes in ``meta["best"]``;
- ``learner`` -> arrays ``counters.*``, ``replay.*``, ``noise.*``; generators in
  ``meta["learner_rngs"]``;
- ``world`` -> arrays ``world.<TrackingWorld array>``; generators in ``meta["env_rngs"]``;
- ``progress`` -> arrays ``trainer.obs``, ``trainer.episodes``, ``trainer.active``,
  ``trainer.acc.*``; meta ``step``, ``wall``, ``noise_offset``, ``metrics_rows``,
  ``eval_rows``, ``validation_rows``, ``csv_files`` (size and sha256 of the CSV rows it
  covers);
- ``policy`` -> meta ``obs_dim``, ``act_dim``, ``observation``, ``hidden``, ..., ``config``
  and ``identity`` (:func:`policy_meta`).

A policy file (``policy.json`` + ``policy.safetensors``) holds the networks (``PARTS``; PPO's
``PPO_PARTS``) of every agent and the same policy meta.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uavtrack.agents.protocols import LearnerProtocol
from uavtrack.agents.state import PARTS, LearnerState
from uavtrack.train import checkpoint as ckpt

KIND = "training-state"


@dataclass
class BestSnapshots:
    """``keep_best``: each agent's best snapshot so far and when it was taken."""

    networks: dict[str, torch.Tensor]
    """``PARTS`` tensors, (K, ...)."""
    score: np.ndarray
    """(K,) validation score (``TrainSettings.validation_score``)."""
    env_step: np.ndarray
    episode: np.ndarray


@dataclass
class Progress:
    """The training loop's own state."""

    step: int
    """Environment steps taken (every agent's world steps once per step)."""
    wall: float
    """Seconds of training so far."""
    noise_offset: int
    """Gaussian schedule index of episode 0 (a continued schedule, curriculum ``keep``)."""
    episodes: np.ndarray
    """(K,) episodes finished per agent."""
    active: np.ndarray
    """(K,) bool: the agent still trains."""
    obs: np.ndarray
    """(K, obs_dim): what each agent acts on next."""
    stats: dict[str, np.ndarray]
    """``EpisodeStats.state()`` of the running episodes."""
    metrics_rows: int
    eval_rows: int
    validation_rows: int
    """Rows of metrics.csv / eval.csv / validation.csv this state has written: later rows are
    dropped on resume, since they will be produced again."""
    csv_files: dict[str, dict[str, Any]] | None = None
    """File name -> ``AtomicCsvWriter.record()`` (rows, bytes, sha256) of each CSV this state
    covers, checked on resume; None in checkpoints written before the record existed."""


@dataclass
class TrainingState:
    """Everything needed to continue a run exactly."""

    networks: dict[str, torch.Tensor]
    """``learner.state_dict(PARTS + OPTIM_PARTS)``."""
    learner: LearnerState
    world: dict[str, np.ndarray]
    """``TrackingWorld.state_arrays()`` of the training worlds."""
    env_rngs: list[dict[str, Any]]
    """Each training world's generator state."""
    progress: Progress
    best: BestSnapshots | None
    policy: dict[str, Any]
    """:func:`policy_meta` of the run."""

    def save(self, path: Path) -> Path:
        """Write the checkpoint (``checkpoint.save_checkpoint``); returns its manifest path."""
        p = self.progress
        tensors = dict(self.networks)
        if self.best is not None:
            tensors.update({f"best.{n}": t for n, t in self.best.networks.items()})
        arrays = self.learner.arrays()
        arrays.update({f"world.{n}": np.ascontiguousarray(a) for n, a in self.world.items()})
        arrays.update({"trainer.obs": p.obs, "trainer.episodes": p.episodes,
                       "trainer.active": p.active})
        arrays.update({f"trainer.acc.{n}": a for n, a in p.stats.items()})
        meta = {
            "kind": KIND,
            "step": p.step,
            "wall": p.wall,
            "metrics_rows": p.metrics_rows,
            "noise_offset": p.noise_offset,
            "eval_rows": p.eval_rows,
            "validation_rows": p.validation_rows,
            **({} if p.csv_files is None else {"csv_files": p.csv_files}),
            "best": None if self.best is None else {
                "score": self.best.score.tolist(), "env_step": self.best.env_step.tolist(),
                "episode": self.best.episode.tolist()},
            "env_rngs": self.env_rngs,
            "learner_rngs": self.learner.generators,
            **self.policy,
        }
        return ckpt.save_checkpoint(path, tensors, meta, arrays)

    @classmethod
    def load(cls, state: ckpt.Checkpoint) -> TrainingState:
        """Read a checkpoint written by :meth:`save` (CheckpointError if it is another kind)."""
        meta, arrays = state.meta, state.arrays or {}
        if meta.get("kind") != KIND:
            raise ckpt.CheckpointError(f"{state.path} is not a resumable training checkpoint")
        try:
            return cls._from_parts(state.tensors, meta, arrays)
        except KeyError as e:
            raise ckpt.CheckpointError(f"{state.path}: training checkpoint lacks {e}") from None

    @classmethod
    def _from_parts(cls, tensors: dict[str, torch.Tensor], meta: dict[str, Any],
                    arrays: dict[str, np.ndarray]) -> TrainingState:
        def prefixed(prefix: str, source: dict[str, Any]) -> dict[str, Any]:
            return {n.removeprefix(prefix): v for n, v in source.items() if n.startswith(prefix)}

        best = None
        if meta.get("best") is not None:
            best = BestSnapshots(
                {n: t.clone() for n, t in prefixed("best.", tensors).items()},
                np.array(meta["best"]["score"], dtype=np.float64),
                np.array(meta["best"]["env_step"], dtype=np.int64),
                np.array(meta["best"]["episode"], dtype=np.int64))
        progress = Progress(
            step=int(meta["step"]), wall=float(meta["wall"]),
            noise_offset=int(meta.get("noise_offset", 0)),
            episodes=arrays["trainer.episodes"].copy(), active=arrays["trainer.active"].copy(),
            obs=arrays["trainer.obs"].copy(), stats=prefixed("trainer.acc.", arrays),
            metrics_rows=int(meta["metrics_rows"]), eval_rows=int(meta["eval_rows"]),
            validation_rows=int(meta.get("validation_rows", 0)),
            csv_files=meta.get("csv_files"))
        return cls(
            networks={n: t for n, t in tensors.items() if not n.startswith("best.")},
            learner=LearnerState.from_arrays(arrays, meta["learner_rngs"]),
            world=prefixed("world.", arrays),
            env_rngs=list(meta["env_rngs"]),
            progress=progress, best=best,
            policy={n: meta[n] for n in POLICY_META if n in meta})


# --- policy files -----------------------------------------------------------------------------
POLICY_META = ("obs_dim", "act_dim", "observation", "hidden", "twin_critics", "num_agents",
               "seeds", "algos", "config", "identity")


def policy_meta(learner: LearnerProtocol, config: dict[str, Any]) -> dict[str, Any]:
    """What a loader needs to rebuild and check the networks, and the run's identity
    (train/identity.py: what a resume or a curriculum checks the run against)."""
    from uavtrack.train.identity import identity

    return {
        "obs_dim": learner.obs_dim,
        "act_dim": learner.act_dim,
        "observation": config["world"]["observation"],
        "hidden": list(learner.configs[0].hidden),
        "twin_critics": bool(learner.configs[0].twin_critics),
        "num_agents": learner.num_agents,
        "seeds": list(learner.seeds),
        "algos": [c.algo for c in learner.configs],
        "config": config,
        "identity": identity(config),
    }


def save_policy(path: str | Path, learner: LearnerProtocol, config: dict[str, Any],
                parts: Sequence[str] = PARTS) -> Path:
    """The networks (``parts``: actor, critic and targets; PPO's: actor, value, log-std and
    observation statistics) of every agent, as safetensors + JSON (no pickle)."""
    meta = {"kind": "policy", **policy_meta(learner, config)}
    return ckpt.save_checkpoint(path, learner.state_dict(parts), meta)
