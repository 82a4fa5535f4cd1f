"""SAC for one agent: the readable reference.

Mirrors ``uavtrack.agents.sac.SAC`` (K agents, stacked weights, hand-derived gradients) for a
single agent; docs/model.md §4.4 "SAC" (networks, the update, the defaults) and §4.6 (the
random streams). As Stable-Baselines3's sac.py (Haarnoja et al. 2018, v2): twin soft
Q-functions and their targets, no value network and no target actor, one learning rate for
actor, critics and the entropy coefficient alpha, alpha tuned toward the target entropy -|A|.

The actor is one MLP obs -> hidden -> 2|A| = [mean, raw log-std]; log_std = clamp(raw, -20, 2),
a = tanh(mean + exp(log_std) eps), eps ~ N(0, I); the deterministic policy is tanh(mean).
"""

from __future__ import annotations

import copy
import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from uavtrack.agents.config import SACConfig
from uavtrack.agents.noise import make_noise
from uavtrack.agents.reference.common import (
    mlp,
    seed_streams,
    soft_update,
    torch_generator,
)
from uavtrack.agents.reference.replay import ReplayBuffer

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
TANH_EPS = 1e-6  # in log(1 - tanh(u)^2 + eps), as SB3's SquashedDiagGaussianDistribution


def squashed_sample(out: Tensor, eps: Tensor) -> tuple[Tensor, Tensor]:
    """(a, log pi(a|s)) of actor outputs ``out`` (B, 2A) and noise ``eps`` (B, A): a = tanh(u),
    u = mean + std eps, log pi = sum_i [log N(u_i; mean_i, std_i) - log(1 - a_i^2 + 1e-6)],
    with log N written through eps (u - mean = std eps)."""
    mean, raw_log_std = out.chunk(2, dim=-1)
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    a = torch.tanh(mean + log_std.exp() * eps)
    log_prob = (-0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
                - torch.log(1.0 - a.square() + TANH_EPS))
    return a, log_prob.sum(dim=-1, keepdim=True)


class Losses(NamedTuple):
    critic_loss: float
    """1/2 sum over the twin critics of the batch-mean squared TD error."""
    actor_loss: float
    """mean_B (alpha log pi(a~|s) - min_j Q_j(s, a~))."""
    ent_coef_loss: float
    """-mean_B log_alpha (log pi(a~|s) + target_entropy); NaN where alpha is fixed."""
    ent_coef: float
    """alpha used in this update."""


class SAC:
    """One SAC agent (``cfg.algo`` "sac"): act, observe, update."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: SACConfig, seed: int) -> None:
        self.cfg, self.act_dim = cfg, act_dim
        lr, ent_coef = cfg.lr, cfg.ent_coef
        ss = seed_streams(seed)
        self.actor = mlp((obs_dim, *cfg.hidden, 2 * act_dim), nn.Identity(),
                         torch_generator(ss[0]))
        critic_gen = torch_generator(ss[1])
        self.critics = nn.ModuleList([mlp((obs_dim + act_dim, *cfg.hidden, 1), nn.Identity(),
                                          critic_gen) for _ in range(2)])
        self.critic_targets = copy.deepcopy(self.critics)
        # alpha = exp(log_alpha), learned from log(ent_coef) (or fixed at ent_coef).
        self.log_alpha = torch.tensor([math.log(ent_coef)], requires_grad=True)
        self.target_entropy = (-float(act_dim) if cfg.target_entropy is None
                               else cfg.target_entropy)
        self.actor_optim = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic_optim = torch.optim.Adam(self.critics.parameters(), lr=lr)
        self.alpha_optim = torch.optim.Adam([self.log_alpha], lr=lr)
        noise_rng, self.replay_rng, self.sampling_rng = (np.random.default_rng(s)
                                                         for s in ss[2:])
        # Exploring samples the policy with eps from the project's Gaussian noise at variance 1.
        self.noise = make_noise("gaussian", 1, act_dim, [noise_rng], sigma0_sq=1.0, delta=0.0)
        self.replay = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim)
        self.n_observed, self.n_updates = 0, 0

    # --- acting ---------------------------------------------------------------------------
    def episode_start(self) -> None:
        """Nothing changes: the exploration eps has a constant variance."""

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """A sample tanh(mean + std eps) of the policy if ``explore``, else tanh(mean)."""
        with torch.no_grad():
            out = self.actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        if not explore:
            return np.tanh(out[: self.act_dim])
        mean, raw_log_std = out.astype(np.float64)[: self.act_dim], out[self.act_dim :]
        std = np.exp(np.clip(raw_log_std.astype(np.float64), LOG_STD_MIN, LOG_STD_MAX))
        return np.tanh(mean + std * self.noise.sample()[0]).astype(np.float32)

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
        """One gradient step (SB3's SAC.train with one step), once ``ready``."""
        cfg = self.cfg
        if not self.ready():
            return None
        self.n_updates += 1
        b = self.replay.sample(cfg.batch_size, self.replay_rng)
        eps, next_eps = torch.from_numpy(self.sampling_rng.standard_normal(
            (2, cfg.batch_size, self.act_dim), dtype=np.float32))

        # Entropy coefficient: minimise -mean_B log_alpha (log pi(a~|s) + target_entropy).
        action_pi, log_prob = squashed_sample(self.actor(b.obs), eps)
        alpha = self.log_alpha.detach().exp()  # this update uses alpha before its own step
        ent_coef_loss = math.nan
        if cfg.learn_ent_coef:
            loss = -(self.log_alpha * (log_prob + self.target_entropy).detach()).mean()
            self.alpha_optim.zero_grad()
            loss.backward()
            self.alpha_optim.step()
            ent_coef_loss = loss.item()

        # Critics: y = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s')),
        # a' sampled from the current actor; minimise 1/2 sum_j mean_B (Q_j(s, a) - y)^2.
        with torch.no_grad():
            next_action, next_log_prob = squashed_sample(self.actor(b.next_obs), next_eps)
            next_sa = torch.cat([b.next_obs, next_action], dim=1)
            next_q = torch.stack([q(next_sa) for q in self.critic_targets]).min(dim=0).values
            y = b.reward + cfg.gamma * (1.0 - b.terminated) * (next_q - alpha * next_log_prob)
        sa = torch.cat([b.obs, b.action], dim=1)
        critic_loss = 0.5 * sum((F.mse_loss(q(sa), y) for q in self.critics), torch.zeros(()))
        self.critic_optim.zero_grad()
        critic_loss.backward()
        self.critic_optim.step()

        # Actor: minimise mean_B (alpha log pi(a~|s) - min_j Q_j(s, a~)) under the critics just
        # updated (the first twin takes the gradient on ties, as torch.min).
        sa_pi = torch.cat([b.obs, action_pi], dim=1)
        min_q_pi = torch.cat([q(sa_pi) for q in self.critics], dim=1).min(dim=1).values
        actor_loss = (alpha * log_prob[:, 0] - min_q_pi).mean()
        self.actor_optim.zero_grad()
        actor_loss.backward()
        self.actor_optim.step()

        soft_update(self.critic_targets, self.critics, cfg.tau)
        return Losses(critic_loss.item(), actor_loss.item(), ent_coef_loss, alpha.item())
