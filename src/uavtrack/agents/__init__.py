"""Learning core: DDPG / MN-DDPG / TD3, SAC and PPO batched over K independent agents
(docs/model.md §4). Their readable one-agent versions, to read first: ``agents/reference/``
(§4.8; not imported here)."""

from uavtrack.agents.actor_critic import ActorCritic, Losses, td_target
from uavtrack.agents.config import ALGO_DEFAULTS, ALGOS, LearnerConfig
from uavtrack.agents.learners import Learner, make_learner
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

__all__ = [
    "ALGOS",
    "ALGO_DEFAULTS",
    "ALL_PARTS",
    "NOISE_KINDS",
    "OPTIM_PARTS",
    "PARTS",
    "PPO_PARTS",
    "ActorCritic",
    "BatchedAdam",
    "EnsembleMLP",
    "GaussianDecayNoise",
    "Learner",
    "LearnerConfig",
    "LearnerState",
    "Losses",
    "MixedNoise",
    "NoNoise",
    "Noise",
    "OrnsteinUhlenbeckNoise",
    "PPOLearner",
    "ReplayBatch",
    "ReplayBuffer",
    "SAC",
    "SACLosses",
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
