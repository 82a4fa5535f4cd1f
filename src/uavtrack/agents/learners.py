"""The off-policy learner for a list of agent configs: ``ActorCritic`` or ``SAC``."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from uavtrack.agents.actor_critic import ActorCritic
from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.sac import SAC
from uavtrack.errors import ConfigError

Learner = ActorCritic | SAC


def is_sac(algo: str) -> bool:
    return algo == "sac"


def make_learner(
    obs_dim: int,
    act_dim: int,
    configs: LearnerConfig | Sequence[LearnerConfig],
    seeds: Sequence[int],
    device: str | torch.device = "cpu",
) -> Learner:
    """SAC for algo "sac" agents, ActorCritic for ddpg / mn-ddpg / td3 ones (ConfigError for a
    mix: their networks differ, so they cannot share a learner)."""
    cfgs = [configs] if isinstance(configs, LearnerConfig) else list(configs)
    kinds = {is_sac(c.algo) for c in cfgs}
    if len(kinds) > 1:
        raise ConfigError(f"sac agents cannot train side by side with ddpg / mn-ddpg / td3 ones, "
                          f"got {[c.algo for c in cfgs]}: train them in separate runs")
    cls = SAC if kinds == {True} else ActorCritic
    return cls(obs_dim, act_dim, configs, seeds, device=device)
