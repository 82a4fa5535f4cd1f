"""Observation normalisation (PPO's), as SB3's ``VecNormalize`` computes it: running statistics
per agent while training, frozen into float32 (mean, std) for acting, evaluation and the
exports. NumPy only: the onboard runtime (:mod:`uavtrack.onboard`) applies it too."""

from __future__ import annotations

import numpy as np

__all__ = ["OBS_CLIP", "OBS_EPSILON", "RunningMeanStd", "frozen_normalizer"]

OBS_EPSILON = 1e-8
"""Added to the running variance before the square root (SB3 VecNormalize's epsilon)."""
OBS_CLIP = 10.0
"""Normalised observations are clipped to +-this (SB3 VecNormalize's clip_obs)."""


def frozen_normalizer(mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) float32 of running statistics (float64): a policy trained with observation
    normalisation (PPO) acts on ``clip((obs - mean) / std, -OBS_CLIP, OBS_CLIP)``, computed in
    float32 by the trainer, the torch loader, :class:`~uavtrack.onboard.NumpyActor` and the
    ONNX graph alike."""
    return (np.asarray(mean, dtype=np.float32),
            np.sqrt(np.asarray(var, dtype=np.float64) + OBS_EPSILON).astype(np.float32))


class RunningMeanStd:
    """K running means and variances of (obs_dim,) vectors in float64: SB3's ``RunningMeanStd``
    (parallel-variance update, count starting at 1e-4), one per agent."""

    def __init__(self, num_agents: int, dim: int, epsilon: float = 1e-4) -> None:
        self.mean = np.zeros((num_agents, dim))
        self.var = np.ones((num_agents, dim))
        self.count = np.full(num_agents, epsilon)

    def update(self, x: np.ndarray, mask: np.ndarray) -> None:
        """Fold in the batch ``x`` (K, n, dim) of the agents in ``mask`` (K,)."""
        batch_mean, batch_var, n = x.mean(axis=1), x.var(axis=1), x.shape[1]
        delta = batch_mean - self.mean
        count = self.count[:, None]
        total = count + n
        m2 = self.var * count + batch_var * n + np.square(delta) * count * n / total
        keep = mask[:, None]
        self.mean = np.where(keep, self.mean + delta * n / total, self.mean)
        self.var = np.where(keep, m2 / total, self.var)
        self.count = np.where(mask, self.count + n, self.count)

    def frozen(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) float32 (K, dim): what acting, evaluation and the exports apply."""
        return frozen_normalizer(self.mean, self.var)
