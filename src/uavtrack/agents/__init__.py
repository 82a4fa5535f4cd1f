"""Learning core: DDPG / MN-DDPG / TD3, SAC and PPO batched over K independent agents
(docs/model.md §4). Their readable one-agent versions, to read first: ``agents/reference/``
(§4.8; not imported here)."""

# Names load on first use (PEP 562), so that `uavtrack.agents.guidance` and
# `uavtrack.agents.config` (NumPy only) import without torch: the torch-free install runs the
# CLI's demo, evaluate and animate (docs/guide/onboard.md).
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from uavtrack.agents.actor_critic import ActorCritic, Losses, td_target
    from uavtrack.agents.config import (
        ALGO_DEFAULTS,
        ALGOS,
        DDPGConfig,
        LearnerConfig,
        MNDDPGConfig,
        OffPolicyConfig,
        PPOConfig,
        ReplayConfig,
        SACConfig,
        TD3Config,
    )
    from uavtrack.agents.learners import Learner, make_learner
    from uavtrack.agents.losses import OffPolicyLosses, OnPolicyLosses
    from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes
    from uavtrack.agents.noise import (
        NOISE_KINDS,
        GaussianDecayNoise,
        MixedNoise,
        Noise,
        NoNoise,
        OrnsteinUhlenbeckNoise,
        make_noise,
        make_rngs,
    )
    from uavtrack.agents.optim import BatchedAdam
    from uavtrack.agents.ppo import PPO_PARTS, PPOLearner
    from uavtrack.agents.protocols import OffPolicyLearner, OnPolicyLearner
    from uavtrack.agents.replay import ReplayBatch, ReplayBuffer
    from uavtrack.agents.sac import SAC, SACLosses
    from uavtrack.agents.state import (
        ALL_PARTS,
        OPTIM_PARTS,
        PARTS,
        LearnerState,
        agent_state,
        learner_state,
        load_learner_state,
        stack_agent_states,
    )

_LAZY = {
    "ActorCritic": "uavtrack.agents.actor_critic",
    "Losses": "uavtrack.agents.actor_critic",
    "td_target": "uavtrack.agents.actor_critic",
    "ALGOS": "uavtrack.agents.config",
    "ALGO_DEFAULTS": "uavtrack.agents.config",
    "LearnerConfig": "uavtrack.agents.config",
    "DDPGConfig": "uavtrack.agents.config",
    "MNDDPGConfig": "uavtrack.agents.config",
    "OffPolicyConfig": "uavtrack.agents.config",
    "PPOConfig": "uavtrack.agents.config",
    "ReplayConfig": "uavtrack.agents.config",
    "SACConfig": "uavtrack.agents.config",
    "TD3Config": "uavtrack.agents.config",
    "Learner": "uavtrack.agents.learners",
    "make_learner": "uavtrack.agents.learners",
    "OffPolicyLosses": "uavtrack.agents.losses",
    "OnPolicyLosses": "uavtrack.agents.losses",
    "EnsembleMLP": "uavtrack.agents.networks",
    "actor_sizes": "uavtrack.agents.networks",
    "critic_sizes": "uavtrack.agents.networks",
    "GaussianDecayNoise": "uavtrack.agents.noise",
    "MixedNoise": "uavtrack.agents.noise",
    "NOISE_KINDS": "uavtrack.agents.noise",
    "NoNoise": "uavtrack.agents.noise",
    "Noise": "uavtrack.agents.noise",
    "OrnsteinUhlenbeckNoise": "uavtrack.agents.noise",
    "make_noise": "uavtrack.agents.noise",
    "make_rngs": "uavtrack.agents.noise",
    "BatchedAdam": "uavtrack.agents.optim",
    "PPOLearner": "uavtrack.agents.ppo",
    "PPO_PARTS": "uavtrack.agents.ppo",
    "OffPolicyLearner": "uavtrack.agents.protocols",
    "OnPolicyLearner": "uavtrack.agents.protocols",
    "ReplayBatch": "uavtrack.agents.replay",
    "ReplayBuffer": "uavtrack.agents.replay",
    "SAC": "uavtrack.agents.sac",
    "SACLosses": "uavtrack.agents.sac",
    "ALL_PARTS": "uavtrack.agents.state",
    "LearnerState": "uavtrack.agents.state",
    "OPTIM_PARTS": "uavtrack.agents.state",
    "PARTS": "uavtrack.agents.state",
    "agent_state": "uavtrack.agents.state",
    "learner_state": "uavtrack.agents.state",
    "load_learner_state": "uavtrack.agents.state",
    "stack_agent_states": "uavtrack.agents.state",
}

__all__ = [
    "ALGOS",
    "ALGO_DEFAULTS",
    "ALL_PARTS",
    "NOISE_KINDS",
    "OPTIM_PARTS",
    "PARTS",
    "PPO_PARTS",
    "SAC",
    "ActorCritic",
    "BatchedAdam",
    "DDPGConfig",
    "EnsembleMLP",
    "GaussianDecayNoise",
    "Learner",
    "LearnerConfig",
    "LearnerState",
    "Losses",
    "MNDDPGConfig",
    "MixedNoise",
    "NoNoise",
    "Noise",
    "OffPolicyConfig",
    "OffPolicyLearner",
    "OffPolicyLosses",
    "OnPolicyLearner",
    "OnPolicyLosses",
    "OrnsteinUhlenbeckNoise",
    "PPOConfig",
    "PPOLearner",
    "ReplayBatch",
    "ReplayBuffer",
    "ReplayConfig",
    "SACConfig",
    "SACLosses",
    "TD3Config",
    "actor_sizes",
    "agent_state",
    "critic_sizes",
    "learner_state",
    "load_learner_state",
    "make_learner",
    "make_noise",
    "make_rngs",
    "stack_agent_states",
    "td_target",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
