"""What the off-policy learners of K agents share (:class:`BatchedLearner`: ``ActorCritic`` in
actor_critic.py, ``SAC`` in sac.py), and the helpers both build with: the per-agent random
streams (:func:`seed_streams`), the exploration noise of a list of configs (:func:`build_noise`)
and the float32 input arrays (:func:`float32_array`). The seed streams are described in
actor_critic.py's docstring.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Generic, TypeVar

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents import state as saved
from uavtrack.agents.config import OffPolicyConfig, ReplayConfig
from uavtrack.agents.heap import retain_freed_memory
from uavtrack.agents.noise import Noise, NoNoise, make_noise, noise_scale
from uavtrack.agents.replay import ReplayBuffer
from uavtrack.agents.state import PARTS
from uavtrack.errors import ConfigError


def float32_array(x: np.ndarray) -> np.ndarray:
    """x as a writable float32 array (torch.from_numpy warns on read-only ones)."""
    x = np.asarray(x, dtype=np.float32)
    return x if x.flags.writeable else x.copy()


def seed_streams(seed: int) -> tuple[torch.Generator, torch.Generator, list[np.random.Generator]]:
    """The five per-agent streams (see the module docstring)."""
    ss = np.random.SeedSequence(int(seed)).spawn(5)
    actor_g = torch.Generator().manual_seed(int(ss[0].generate_state(1, np.uint64)[0]))
    critic_g = torch.Generator().manual_seed(int(ss[1].generate_state(1, np.uint64)[0]))
    return actor_g, critic_g, [np.random.default_rng(s) for s in ss[2:]]


C = TypeVar("C", bound=ReplayConfig)
"""The config class of a learner's agents (OffPolicyConfig, SACConfig)."""


class BatchedLearner(Generic[C]):
    """What every learner of K agents shares (ActorCritic here, SAC in sac.py): the checks of
    the configs and seeds, the per-agent random streams, the replay buffer, the counters, and
    the acting / storing / readiness interface the trainer drives.

    configs: one config for all agents or one per agent; the fields in ``shared`` (network
    shapes, batch size, buffer size) must agree. Array arguments have a leading agent dimension
    K = len(seeds); ``active``/``mask`` arguments are (K,) bool arrays, None meaning all agents.
    """

    shared = ("hidden", "batch_size", "buffer_size", "twin_critics", "thin_matmul")
    policy_delay: np.ndarray
    """(K,) critic updates per actor update (set by the subclass)."""
    critic_warmup: np.ndarray
    """(K,) critic updates before the first actor update (set by the subclass)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        configs: C | Sequence[C],
        seeds: Sequence[int],
        device: str | torch.device = "cpu",
    ) -> None:
        seeds = [int(s) for s in seeds]
        k = len(seeds)
        if k < 1:
            raise ValueError("need at least one seed (one per agent)")
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        cfgs: list[C] = [configs] * k if isinstance(configs, ReplayConfig) else list(configs)
        if len(cfgs) != k:
            raise ValueError(f"got {len(cfgs)} configs for {k} seeds: pass one or one per seed")
        for name in self.shared:
            values = [getattr(c, name) for c in cfgs]
            bad = next((i for i, v in enumerate(values) if v != values[0]), None)
            if bad is not None:
                hint = " (TD3 and DDPG need separate learners)" if name == "twin_critics" else ""
                raise ConfigError(
                    f"all agents must share LearnerConfig.{name}{hint}: agent 0 has "
                    f"{values[0]!r}, agent {bad} has {values[bad]!r}"
                )
        self.obs_dim, self.act_dim, self.num_agents = obs_dim, act_dim, k
        self.configs, self.seeds = cfgs, seeds
        self.device = torch.device(device)
        if self.device.type == "cpu":
            retain_freed_memory()  # no page faults from the update's tensors (agents/heap.py)
        self.batch_size = cfgs[0].batch_size
        self.streams = [seed_streams(s) for s in seeds]
        self.buffer = ReplayBuffer(k, cfgs[0].buffer_size, obs_dim, act_dim, device=self.device,
                                   gamma=self.per_agent("gamma"))
        # The learner's own storage for sampled batches: its update writes into their slots.
        self.batch_scratch = self.buffer.new_scratch(self.batch_size)
        self.replay_rngs = [s[2][1] for s in self.streams]
        self.gamma = torch.tensor(self.per_agent("gamma"), dtype=torch.float32,
                                  device=self.device).view(k, 1, 1)
        self.tau = self.per_agent("tau")
        self.learning_starts = self.per_agent("learning_starts", np.int64)
        self.start_when_full = self.per_agent("start_when_full", bool)
        # Counters: transitions stored, critic updates, episodes started (-1: none yet).
        self.n_observed = np.zeros(k, dtype=np.int64)
        self.n_updates = np.zeros(k, dtype=np.int64)
        self.episode = np.full(k, -1, dtype=np.int64)
        self.noise: Noise = NoNoise(k, act_dim)  # the subclass sets its exploration noise

    def per_agent(self, name: str, dtype: Any = np.float64) -> np.ndarray:
        """A config field of every agent as a (K,) array."""
        return np.array([getattr(c, name) for c in self.configs], dtype=dtype)

    # --- acting -------------------------------------------------------------------------
    def _mask(self, mask: np.ndarray | None) -> np.ndarray:
        if mask is None:
            return np.ones(self.num_agents, dtype=bool)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_agents,):
            raise ValueError(f"mask must have shape ({self.num_agents},), got {mask.shape}")
        return mask

    def policy(self, obs: Tensor) -> Tensor:
        """Deterministic actions (K, B, act_dim) for obs of shape (K, B, obs_dim)."""
        raise NotImplementedError

    def policy_numpy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (K, ..., act_dim) for obs (K, ..., obs_dim), e.g. (K, E, 12)
        for E evaluation episodes per agent: no noise."""
        obs = float32_array(obs)
        if obs.ndim < 2 or obs.shape[0] != self.num_agents or obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"obs must have shape ({self.num_agents}, ..., {self.obs_dim}), got {obs.shape}"
            )
        x = torch.from_numpy(obs.reshape(self.num_agents, -1, self.obs_dim)).to(self.device)
        return self.policy(x).cpu().numpy().reshape(*obs.shape[:-1], self.act_dim)

    def episode_start(
        self, mask: np.ndarray | None = None, episode_index: np.ndarray | None = None
    ) -> None:
        """Start an episode for the masked agents: reset their OU state, set the Gaussian index.

        episode_index (K,): each agent's episode index within the current training stage (only
        the masked entries are used); by default the learner counts the episodes it was told
        about, from 0.
        """
        mask = self._mask(mask)
        self.episode[mask] += 1
        if episode_index is not None:
            e = np.broadcast_to(np.asarray(episode_index, dtype=np.int64), (self.num_agents,))
            self.episode[mask] = e[mask]
        self.noise.reset(mask)
        self.noise.set_episode(np.maximum(self.episode, 0))

    # --- learning -----------------------------------------------------------------------
    def observe(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        active: np.ndarray | None = None,
    ) -> None:
        """Store one transition per active agent. ``terminated`` excludes time-limit truncation."""
        mask = self._mask(active)
        self.buffer.add(obs, action, reward, next_obs, terminated, mask)
        self.n_observed += mask

    def ready(self) -> np.ndarray:
        """(K,) bool: the agent has passed learning_starts (or has a full buffer if asked)."""
        past_start = self.n_observed > self.learning_starts
        if not self.start_when_full.any():
            return past_start
        return np.where(self.start_when_full, self.buffer.full, past_start)

    def actor_step_due(self) -> np.ndarray:
        """(K,) bool: the agents' latest update count calls for an actor step (the policy delay
        has come round and the critic's warm-up is over)."""
        n = self.n_updates
        return (n % self.policy_delay == 0) & (n > self.critic_warmup)

    # --- saved state (what it holds: agents/state.py) ------------------------------------
    def state_dict(self, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
        """Flat name -> tensor copies of ``parts`` (see agents/state.py)."""
        return saved.state_dict(self, parts)

    def load_state_dict(self, state: dict[str, Tensor], parts: Sequence[str] = PARTS) -> None:
        """Load ``parts`` from ``state``; nothing is written unless every part fits."""
        saved.load_state_dict(self, state, parts)

    def part_views(self, part: str) -> dict[str, Tensor]:
        """name -> live view (K leading) of one saved part's tensors (agents/state.py)."""
        if part == "counters":
            return {}
        raise ValueError(f"unknown state part {part!r}; expected one of {saved.ALL_PARTS}")

    def part_integers(self, part: str) -> dict[str, np.ndarray]:
        """name -> (K,) int64 copy of one saved part's integers (counters, step counts)."""
        if part == "counters":
            return {f"counters.{n}": getattr(self, n).copy() for n in saved.COUNTERS}
        return {}

    def load_part_integers(self, part: str, ints: dict[str, np.ndarray]) -> None:
        """Set what :meth:`part_integers` returns from ``ints`` (checked by the caller)."""
        if part == "counters":
            for n in saved.COUNTERS:
                getattr(self, n)[:] = ints[f"counters.{n}"]
            self.noise.set_episode(np.maximum(self.episode, 0))

    def learner_state(self) -> saved.LearnerState:
        """Copies of the replay buffers, noise state and generator states (agents/state.py)."""
        return saved.learner_state(self)

    def load_learner_state(self, state: saved.LearnerState) -> None:
        """Restore :meth:`learner_state` (ValueError naming what does not fit)."""
        saved.load_learner_state(self, state)

    def exploration_scale(self) -> np.ndarray:
        """Each agent's exploration scale (K,): its noise's (agents/noise.py)."""
        return noise_scale(self.noise)

    def generators(self) -> dict[str, list[np.random.Generator]]:
        """The numpy streams a resumed run must continue, by name, one per agent."""
        return {"replay": self.replay_rngs,
                **{f"noise.{n}": g for n, g in self.noise.generators().items()}}


def build_noise(
    cfgs: Sequence[OffPolicyConfig], act_dim: int, rngs: Sequence[np.random.Generator]
) -> Noise:
    """Exploration noise for all agents, with per-agent parameters.

    Agents of different noise kinds share one MixedNoise in which the missing component has zero
    scale: an OU part with sigma 0 and mean 0 stays exactly 0, a Gaussian part with variance 0 is
    exactly 0, so each agent gets bit for bit the noise of its own kind (``make_noise`` gives
    every kind the same OU and Gaussian child streams).
    """
    kinds = {c.noise for c in cfgs}
    kind = kinds.pop() if len(kinds) == 1 else "mixed"
    has_ou = np.array([c.noise in ("ou", "mixed") for c in cfgs])
    has_g = np.array([c.noise in ("gaussian", "mixed") for c in cfgs])
    return make_noise(
        kind, len(cfgs), act_dim, rngs,
        ou_beta=np.array([c.ou_beta for c in cfgs]),
        ou_sigma=np.array([c.ou_sigma for c in cfgs]) * has_ou,
        ou_mean=np.array([c.ou_mean for c in cfgs]) * has_ou,
        sigma0_sq=np.array([c.gauss_sigma0_sq for c in cfgs]) * has_g,
        delta=np.array([c.gauss_delta for c in cfgs]),
    )


__all__ = ["BatchedLearner", "build_noise", "float32_array", "seed_streams"]
