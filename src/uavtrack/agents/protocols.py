"""The learners as the trainers see them (Stable-Baselines3's ``type_aliases.py`` style): what
train/ calls on an off-policy learner (:class:`OffPolicyLearner`: ``ActorCritic``, ``SAC``,
``GroupedLearner``) and on an on-policy one (:class:`OnPolicyLearner`: ``PPOLearner``).

One meaning per name across both families:

- ``act``: exploring actions for the observations (the off-policy learners: the actions, with
  ``explore=False`` the deterministic ones; PPO: an :class:`~uavtrack.agents.ppo.Acting` that
  also holds what its rollout keeps);
- ``observe``: store one transition per agent (off-policy only; PPO's rollout is the
  trainer's, and PPO's ``record_obs_statistics`` folds observations into its normaliser);
- ``update``: the gradient steps of the active agents from what was observed, returning the
  family's losses (agents/losses.py);
- ``episode_start``: new episodes began for the masked agents (PPO: nothing to do);
- ``policy_numpy``: the deterministic policy, as evaluation runs it;
- ``exploration_scale``: each agent's exploration scale (TensorBoard's ``noise_scale``);
- ``state_dict`` / ``load_state_dict``: the networks and optimisers, by part;
  ``learner_state`` / ``load_learner_state``: the rest a resumed run continues from (replay,
  noise, counters, generators).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
from torch import Tensor

from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.losses import OffPolicyLosses, OnPolicyLosses
from uavtrack.agents.ppo import Acting, Rollout
from uavtrack.agents.state import LearnerState


class LearnerProtocol(Protocol):
    """What every learner of K agents has (both families)."""

    num_agents: int
    obs_dim: int
    act_dim: int

    @property
    def configs(self) -> Sequence[LearnerConfig]:
        """Each agent's config (of the learner's family)."""
        ...
    seeds: list[int]

    def policy_numpy(self, obs: np.ndarray) -> np.ndarray: ...

    def episode_start(self, mask: np.ndarray | None = None,
                      episode_index: np.ndarray | None = None) -> None: ...

    def exploration_scale(self) -> np.ndarray: ...

    def state_dict(self, parts: Sequence[str]) -> dict[str, Tensor]: ...

    def load_state_dict(self, state: dict[str, Tensor], parts: Sequence[str]) -> None: ...

    def learner_state(self) -> LearnerState: ...

    def load_learner_state(self, state: LearnerState) -> None: ...


class ReplayStore(Protocol):
    """An off-policy learner's replay buffers as a transfer between runs sees them."""

    def load_newest(self, state: Mapping[str, np.ndarray]) -> None: ...


class OffPolicyLearner(LearnerProtocol, Protocol):
    """One environment step and one gradient step per iteration (rollout.learning_step)."""

    @property
    def buffer(self) -> ReplayStore: ...

    def act(self, obs: np.ndarray, explore: bool = True,
            active: np.ndarray | None = None) -> np.ndarray: ...

    def observe(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
                next_obs: np.ndarray, terminated: np.ndarray,
                active: np.ndarray | None = None) -> None: ...

    def update(self, active: np.ndarray | None = None) -> OffPolicyLosses: ...

    def ready(self) -> np.ndarray:
        """(K,) bool: the agent's updates take gradient steps (past learning_starts)."""
        ...

    def actor_step_due(self) -> np.ndarray:
        """(K,) bool: the latest update took an actor step."""
        ...


class OnPolicyLearner(LearnerProtocol, Protocol):
    """A rollout of ``n_steps`` in ``n_worlds`` worlds per agent, then its update
    (train/on_policy.py)."""

    n_worlds: int
    n_steps: int
    gamma: np.ndarray

    def act(self, obs: np.ndarray) -> Acting: ...

    def record_obs_statistics(self, obs: np.ndarray, active: np.ndarray) -> None: ...

    def normalized(self, obs: np.ndarray) -> np.ndarray: ...

    def values(self, obs: np.ndarray) -> np.ndarray: ...

    def advantages(self, rollout: Rollout,
                   last_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def update(self, rollout: Rollout, advantages: np.ndarray, returns: np.ndarray,
               active: np.ndarray) -> OnPolicyLosses: ...


__all__ = ["LearnerProtocol", "OffPolicyLearner", "OnPolicyLearner", "ReplayStore"]
