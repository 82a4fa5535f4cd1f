"""The off-policy learner for a list of agent configs: ``ActorCritic`` or ``SAC``."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from uavtrack.agents.actor_critic import ActorCritic
from uavtrack.agents.config import OffPolicyConfig, ReplayConfig, SACConfig
from uavtrack.agents.sac import SAC
from uavtrack.errors import ConfigError

Learner = ActorCritic | SAC


def make_learner(
    obs_dim: int,
    act_dim: int,
    configs: ReplayConfig | Sequence[ReplayConfig],
    seeds: Sequence[int],
    device: str | torch.device = "cpu",
) -> Learner:
    """SAC for SACConfig agents, ActorCritic for OffPolicyConfig (ddpg / mn-ddpg / td3) ones
    (ConfigError for a mix: their networks differ, so they cannot share a learner)."""
    single = isinstance(configs, ReplayConfig)  # one config for every seed
    cfgs = [configs] if isinstance(configs, ReplayConfig) else list(configs)
    sac = [c for c in cfgs if isinstance(c, SACConfig)]
    actor_critic = [c for c in cfgs if isinstance(c, OffPolicyConfig)]
    if len(sac) + len(actor_critic) != len(cfgs):
        raise ConfigError(f"an off-policy learner trains ddpg, mn-ddpg, td3 or sac agents, got "
                          f"{[c.algo for c in cfgs]}")
    if sac and actor_critic:
        raise ConfigError(f"sac agents cannot train side by side with ddpg / mn-ddpg / td3 ones, "
                          f"got {[c.algo for c in cfgs]}: train them in separate runs")
    if sac:
        return SAC(obs_dim, act_dim, sac[0] if single else sac, seeds, device=device)
    return ActorCritic(obs_dim, act_dim, actor_critic[0] if single else actor_critic, seeds,
                       device=device)
