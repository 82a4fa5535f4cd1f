"""Learning core: DDPG / MN-DDPG / TD3 batched over K independent agents (SPEC 4)."""

from uavtrack.agents.actor_critic import (
    ALGO_DEFAULTS,
    ALGOS,
    ALL_PARTS,
    OPTIM_PARTS,
    PARTS,
    ActorCritic,
    BatchedAdam,
    LearnerConfig,
    stack_agent_states,
    td_target,
)
from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes
from uavtrack.agents.noise import (
    NOISE_KINDS,
    GaussianDecayNoise,
    MixedNoise,
    NoNoise,
    OrnsteinUhlenbeckNoise,
    make_noise,
    make_rngs,
)
from uavtrack.agents.replay import ReplayBuffer

__all__ = [
    "ALGOS",
    "ALGO_DEFAULTS",
    "ALL_PARTS",
    "NOISE_KINDS",
    "OPTIM_PARTS",
    "PARTS",
    "ActorCritic",
    "BatchedAdam",
    "EnsembleMLP",
    "GaussianDecayNoise",
    "LearnerConfig",
    "MixedNoise",
    "NoNoise",
    "OrnsteinUhlenbeckNoise",
    "ReplayBuffer",
    "actor_sizes",
    "critic_sizes",
    "make_noise",
    "make_rngs",
    "stack_agent_states",
    "td_target",
]
