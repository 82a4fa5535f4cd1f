"""PPO for one agent acting in W worlds at once: the readable reference.

Mirrors ``uavtrack.agents.ppo.PPOLearner`` (K agents, stacked weights, the loss's gradient
written out) for a single agent; docs/model.md §4.4 "PPO" (the policy, value, normalisation,
defaults) and §4.6. As Stable-Baselines3's ppo.py (and CleanRL's ppo_continuous_action.py):

- policy: a Gaussian with mean tanh(mu(s)) (the actor 12-64-64-2 of §4.1, so that the
  deterministic policy is an actor like DDPG's) and a state-independent log-std; the env gets
  the sample clipped to [-1, 1], the log-probability is of the unclipped sample;
- value: a separate MLP obs -> hidden -> 1; orthogonal initialisation (gain sqrt 2 hidden,
  0.01 policy output, 1 value output, zero biases); one Adam (eps 1e-5) over actor, value and
  log-std, the gradient clipped to ``max_grad_norm``;
- observations normalised by a running mean and variance (SB3's VecNormalize: count from 1e-4,
  clip((obs - mean) / sqrt(var + 1e-8), -10, 10));
- GAE(lambda) advantages, then ``n_epochs`` passes over the rollout in shuffled minibatches,
  advantages normalised per minibatch, the clipped surrogate, optional value clipping, entropy.

Random streams: ``SeedSequence(seed).spawn(4)``: 0 actor init, 1 value init, 2 action sampling,
3 minibatch shuffling.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Normal

from uavtrack.agents.config import PPOConfig
from uavtrack.agents.obs_normalization import OBS_CLIP, OBS_EPSILON
from uavtrack.agents.reference.common import seed_streams, torch_generator

ADAM_EPS = 1e-5  # SB3's for its actor-critic policies


def orthogonal_mlp(sizes: tuple[int, ...], output: nn.Module, out_gain: float,
                   gen: torch.Generator) -> nn.Sequential:
    """Linear layers with ReLU between them, ``output`` last; SB3's orthogonal initialisation
    drawn from ``gen`` layer by layer (gain sqrt 2, ``out_gain`` on the last), zero biases."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        lin = nn.Linear(n_in, n_out)
        gain = out_gain if i == len(sizes) - 2 else math.sqrt(2)
        nn.init.orthogonal_(lin.weight, gain=gain, generator=gen)
        nn.init.zeros_(lin.bias)
        layers += [lin, nn.ReLU()]
    return nn.Sequential(*layers[:-1], output)


class Acting(NamedTuple):
    """One step in W worlds, (W, ...) each."""

    action: np.ndarray
    """The sample clipped to [-1, 1], for the env."""
    sample: np.ndarray
    log_prob: np.ndarray
    value: np.ndarray
    obs: np.ndarray
    """The normalised observation acted on."""


def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_values: np.ndarray,
        gamma: float, gae_lambda: float) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns (T, W) float32: A_t = delta_t + gamma lambda (1 - done_t) A_t+1,
    delta_t = r_t + gamma (1 - done_t) V_t+1 - V_t. ``dones`` (T, W): the episode ended at step
    t; ``rewards`` already hold gamma V(final obs) on a time-limit step (the bootstrap)."""
    advantages = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros(rewards.shape[1], dtype=np.float32)
    next_values = last_values
    for t in reversed(range(rewards.shape[0])):
        not_done = 1.0 - dones[t].astype(np.float32)
        delta = rewards[t] + gamma * next_values * not_done - values[t]
        last = delta + gamma * gae_lambda * not_done * last
        advantages[t] = last
        next_values = values[t]
    return advantages, advantages + values


class PPO:
    """One PPO agent (``cfg.algo`` "ppo") with ``cfg.n_worlds`` worlds."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig, seed: int) -> None:
        self.cfg, self.act_dim = cfg, act_dim
        self.n_epochs, self.minibatch_size = cfg.n_epochs, cfg.minibatch_size
        self.clip_range, self.clip_range_vf = cfg.clip_range, cfg.clip_range_vf
        self.ent_coef, self.vf_coef = cfg.ent_coef, cfg.vf_coef
        self.max_grad_norm, self.gae_lambda = cfg.max_grad_norm, cfg.gae_lambda
        self.normalize_obs = cfg.normalize_obs
        ss = seed_streams(seed, 4)
        self.actor = orthogonal_mlp((obs_dim, *cfg.hidden, act_dim), nn.Tanh(), 0.01,
                                    torch_generator(ss[0]))
        self.value = orthogonal_mlp((obs_dim, *cfg.hidden, 1), nn.Identity(), 1.0,
                                    torch_generator(ss[1]))
        self.log_std = nn.Parameter(torch.full((act_dim,), cfg.log_std_init))
        self.params = [*self.actor.parameters(), *self.value.parameters(), self.log_std]
        self.optim = torch.optim.Adam(self.params, lr=cfg.lr, eps=ADAM_EPS)
        self.action_rng, self.minibatch_rng = (np.random.default_rng(s) for s in ss[2:])
        self.obs_mean, self.obs_var, self.obs_count = np.zeros(obs_dim), np.ones(obs_dim), 1e-4

    # --- observation normalisation ----------------------------------------------------------
    def observe(self, obs: np.ndarray) -> None:
        """Fold the observations (W, obs_dim) the env returned into the running statistics."""
        if not self.normalize_obs:
            return
        mean, var, n = obs.mean(axis=0), obs.var(axis=0), obs.shape[0]
        delta, total = mean - self.obs_mean, self.obs_count + n
        m2 = self.obs_var * self.obs_count + var * n + delta**2 * self.obs_count * n / total
        self.obs_mean, self.obs_var = self.obs_mean + delta * n / total, m2 / total
        self.obs_count = total

    def normalized(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if not self.normalize_obs:
            return obs
        mean = self.obs_mean.astype(np.float32)
        std = np.sqrt(self.obs_var + OBS_EPSILON).astype(np.float32)
        return np.clip((obs - mean) / std, -OBS_CLIP, OBS_CLIP)

    # --- acting -----------------------------------------------------------------------------
    def act(self, obs: np.ndarray) -> Acting:
        """Sample actions for raw observations (W, obs_dim)."""
        x = self.normalized(obs)
        with torch.no_grad():
            xt = torch.from_numpy(x)
            mean, value = self.actor(xt), self.value(xt)[:, 0]
            eps = self.action_rng.standard_normal(mean.shape, dtype=np.float32)
            sample = mean + self.log_std.exp() * torch.from_numpy(eps)
            log_prob = Normal(mean, self.log_std.exp()).log_prob(sample).sum(-1)
        s = sample.numpy()
        return Acting(np.clip(s, -1.0, 1.0), s, log_prob.numpy(), value.numpy(), x)

    def values(self, normalized_obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.value(torch.from_numpy(normalized_obs))[:, 0].numpy()

    def advantages(self, rewards: np.ndarray, values: np.ndarray, dones: np.ndarray,
                   last_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GAE advantages and returns (T, W) of a rollout; ``last_obs`` raw (W, obs_dim)."""
        last_values = self.values(self.normalized(last_obs))
        return gae(rewards, values, dones, last_values, self.cfg.gamma, self.gae_lambda)

    # --- learning ---------------------------------------------------------------------------
    def loss(self, obs: Tensor, actions: Tensor, old_log_prob: Tensor, old_values: Tensor,
             advantages: Tensor, returns: Tensor) -> dict[str, Tensor]:
        """SB3's PPO loss of one minibatch (B, ...): the whole of PPO's objective."""
        if len(advantages) > 1:
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        dist = Normal(self.actor(obs), self.log_std.exp())
        log_ratio = dist.log_prob(actions).sum(-1) - old_log_prob
        ratio = log_ratio.exp()
        clipped = torch.clamp(ratio, 1 - self.clip_range, 1 + self.clip_range)
        policy_loss = -torch.min(advantages * ratio, advantages * clipped).mean()
        values = self.value(obs)[:, 0]
        if (clip_vf := self.clip_range_vf) is not None:
            change = torch.clamp(values - old_values, -clip_vf, clip_vf)
            values = old_values + change
        value_loss = ((returns - values) ** 2).mean()
        entropy_loss = -dist.entropy().sum(-1).mean()
        loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
        with torch.no_grad():
            clip_fraction = ((ratio - 1).abs() > self.clip_range).float().mean()
            approx_kl = ((ratio - 1) - log_ratio).mean()
        return dict(loss=loss, policy_loss=policy_loss, value_loss=value_loss,
                    entropy_loss=entropy_loss, clip_fraction=clip_fraction, approx_kl=approx_kl)

    def update(self, obs: np.ndarray, actions: np.ndarray, log_probs: np.ndarray,
               values: np.ndarray, advantages: np.ndarray, returns: np.ndarray
               ) -> dict[str, float]:
        """``n_epochs`` passes over a rollout (T, W, ...) in shuffled minibatches, one Adam step
        each; returns each loss term's mean over the steps."""
        def flat(a: np.ndarray) -> Tensor:  # (T, W, ...) -> (W * T, ...), world by world
            return torch.from_numpy(np.ascontiguousarray(a.swapaxes(0, 1)).reshape(
                -1, *a.shape[2:]))

        data = [flat(a) for a in (obs, actions, log_probs, values, advantages, returns)]
        n, size = len(data[0]), self.minibatch_size
        sums: dict[str, float] = {}
        steps = 0
        for _ in range(self.n_epochs):
            perm = torch.from_numpy(self.minibatch_rng.permutation(n))
            for start in range(0, n, size):
                idx = perm[start : start + size]
                losses = self.loss(*(d[idx] for d in data))
                self.optim.zero_grad()
                losses["loss"].backward()
                nn.utils.clip_grad_norm_(self.params, self.max_grad_norm)
                self.optim.step()
                for name, v in losses.items():
                    sums[name] = sums.get(name, 0.0) + v.item()
                steps += 1
        return {name: v / steps for name, v in sums.items()}
