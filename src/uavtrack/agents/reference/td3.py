"""TD3 for one agent, with DDPG and MN-DDPG as its settings: the readable reference.

Mirrors ``uavtrack.agents.actor_critic.ActorCritic`` (K agents, stacked weights, hand-derived
gradients) for a single agent; docs/model.md §4.1 (networks, acting, replay, the update), §4.2
(the noise), §4.4 (TD3), §4.6 (the random streams). As Stable-Baselines3's td3.py, DDPG is TD3
with the extras off; the algorithm's config class (``DDPGConfig``, ``MNDDPGConfig``,
``TD3Config``) sets them:

=========  ============  ===================  ============  =================================
algo       twin critics  target smoothing     policy delay  exploration noise
=========  ============  ===================  ============  =================================
ddpg       no            no                   1             Ornstein-Uhlenbeck
mn-ddpg    no            no                   1             OU + decaying Gaussian (the paper)
td3        yes           0.2, clipped at 0.5  2             Gaussian, std 0.1
=========  ============  ===================  ============  =================================

The noise processes are the project's (``agents/noise.py``), built for one agent.
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from uavtrack.agents.config import OffPolicyConfig
from uavtrack.agents.noise import Noise, make_noise
from uavtrack.agents.reference.common import (
    mlp,
    seed_streams,
    soft_update,
    torch_generator,
)
from uavtrack.agents.reference.replay import ReplayBuffer


class Losses(NamedTuple):
    critic_loss: float
    """Sum over the (twin) critics of the batch-mean squared TD error."""
    actor_loss: float
    """-mean_B Q_1(s, mu(s)); NaN where this update took no actor step."""


class TD3:
    """One DDPG / MN-DDPG / TD3 agent (``cfg.algo``): act, observe, update."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: OffPolicyConfig, seed: int) -> None:
        self.cfg, self.act_dim = cfg, act_dim
        ss = seed_streams(seed)
        # Actor obs -> hidden -> act (tanh); critic (obs, act) -> hidden -> 1; TD3 has two.
        self.actor = mlp((obs_dim, *cfg.hidden, act_dim), nn.Tanh(), torch_generator(ss[0]))
        critic_gen = torch_generator(ss[1])
        n_critics = 2 if cfg.twin_critics else 1
        self.critics = nn.ModuleList([mlp((obs_dim + act_dim, *cfg.hidden, 1), nn.Identity(),
                                          critic_gen) for _ in range(n_critics)])
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_targets = copy.deepcopy(self.critics)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_optim = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr)
        noise_rng, self.replay_rng, self.smoothing_rng = (np.random.default_rng(s)
                                                          for s in ss[2:])
        self.noise: Noise = make_noise(
            cfg.noise, 1, act_dim, [noise_rng], ou_beta=cfg.ou_beta, ou_sigma=cfg.ou_sigma,
            ou_mean=cfg.ou_mean, sigma0_sq=cfg.gauss_sigma0_sq, delta=cfg.gauss_delta)
        self.replay = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
        self.n_observed, self.n_updates, self.episode = 0, 0, -1
        self.policy_delay = cfg.policy_delay
        self.smoothing, self.smoothing_clip = cfg.target_policy_noise, cfg.target_noise_clip

    # --- acting ---------------------------------------------------------------------------
    def episode_start(self) -> None:
        """A new episode: the OU state resets, the decaying Gaussian moves to this episode."""
        self.episode += 1
        self.noise.reset()
        self.noise.set_episode(np.array([self.episode]))

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """clip(mu(s) + noise, -1, 1) from the first step (no uniform warm-up), or mu(s)."""
        with torch.no_grad():
            mu = self.actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        if not explore:
            return mu
        return np.clip(mu + self.noise.sample()[0], -1.0, 1.0).astype(np.float32)

    # --- learning -------------------------------------------------------------------------
    def observe(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
                terminated: bool) -> None:
        """Store a transition; ``terminated`` excludes the time limit (that one is bootstrapped)."""
        self.replay.add(obs, action, reward, next_obs, terminated)
        self.n_observed += 1

    def ready(self) -> bool:
        if self.cfg.start_when_full:
            return self.replay.size >= self.replay.capacity
        return self.n_observed > self.cfg.learning_starts

    def update(self) -> Losses | None:
        """One gradient step (SB3's TD3.train with one step), once ``ready``."""
        cfg = self.cfg
        if not self.ready():
            return None
        self.n_updates += 1
        b = self.replay.sample(cfg.batch_size, self.replay_rng)

        # Critic target: y = r + gamma (1 - terminated) min_j Q'_j(s', a'), with TD3's target
        # policy smoothing a' = clip(mu'(s') + clip(sigma eps, -c, c), -1, 1).
        with torch.no_grad():
            next_action = self.actor_target(b.next_obs)
            if self.smoothing > 0:
                eps = self.smoothing_rng.standard_normal((cfg.batch_size, self.act_dim))
                c = self.smoothing_clip
                smoothing = np.clip(self.smoothing * eps, -c, c).astype(np.float32)
                next_action = (next_action + torch.from_numpy(smoothing)).clamp(-1.0, 1.0)
            next_sa = torch.cat([b.next_obs, next_action], dim=1)
            next_q = torch.stack([q(next_sa) for q in self.critic_targets]).min(dim=0).values
            y = b.reward + cfg.gamma * (1.0 - b.terminated) * next_q

        # Critic: the batch-mean squared TD error, summed over the twins.
        sa = torch.cat([b.obs, b.action], dim=1)
        critic_loss = sum((F.mse_loss(q(sa), y) for q in self.critics), torch.zeros(()))
        self.critic_optim.zero_grad()
        critic_loss.backward()
        self.critic_optim.step()

        # Actor, every policy_delay-th update once the critic's warm-up is over: maximise
        # Q_1(s, mu(s)) under the critic just updated (only the actor's optimiser steps).
        policy_step = self.n_updates % self.policy_delay == 0
        actor_loss = math.nan
        if policy_step and self.n_updates > cfg.critic_warmup:
            loss = -self.critics[0](torch.cat([b.obs, self.actor(b.obs)], dim=1)).mean()
            self.actor_optim.zero_grad()
            loss.backward()
            self.actor_optim.step()
            actor_loss = loss.item()
        # Targets follow at every policy step (in the warm-up the actor target moves toward the
        # held actor).
        if policy_step:
            soft_update(self.actor_target, self.actor, cfg.tau)
            soft_update(self.critic_targets, self.critics, cfg.tau)
        return Losses(critic_loss.item(), actor_loss)
