"""PPO for K independent agents, each acting in many worlds at once (docs/model.md §4.4, "PPO").

Read the one-agent version first: ``agents/reference/ppo.py`` (docs/model.md §4.8), which this
learner equals per agent to float32 rounding (tests/agents/test_reference_learners.py).

Modelled on Stable-Baselines3's ``ppo.py`` (and CleanRL's ``ppo_continuous_action.py``):

- policy: a Gaussian with a state-independent log-std, mean ``tanh(mu(s))`` (the actor of
  docs/model.md §4.1, 12-64-64-2, ReLU hidden, tanh output) so that the deterministic policy is
  the same kind of actor as DDPG's: ``policy.load_policy``, ``uavtrack evaluate`` and ``export``
  read it unchanged. SB3's mean is linear; actions sampled around either are clipped to [-1, 1]
  for the env, and the unclipped sample is what the log-probability is taken of, as SB3;
- value: a separate MLP obs-64-64-1 (ReLU);
- observations normalised by a running mean and variance per agent (``RunningMeanStd`` of
  ``agents/obs_normalization.py``, SB3's ``VecNormalize`` formula, epsilon 1e-8, clip 10),
  saved with the policy;
- :func:`gae` (SB3's ``RolloutBuffer.compute_returns_and_advantage``) and :func:`ppo_loss` (the
  clipped surrogate, optional value clipping, entropy; SB3's ``PPO.train``): the loss is in one
  place;
- orthogonal initialisation as SB3 (gain sqrt(2) hidden, 0.01 policy output, 1 value output,
  zero biases), Adam with eps 1e-5 (SB3's for its actor-critic policies), gradients clipped to
  ``max_grad_norm`` per agent.

All K agents' parameters sit in one (K, P) tensor (actor, value, log-std per row), the
networks being ``EnsembleMLP`` views of its columns with their explicit backward (autograd
only differentiates the loss w.r.t. the networks' outputs and the log-std); each agent's loss
is a mean over its own minibatch, so agent k's gradient is that of its own loss alone.
Agent k's streams: ``SeedSequence(seed).spawn(4)``: 0 actor init, 1 value init (torch
generators), 2 action sampling, 3 minibatch shuffling.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents.config import PPOConfig
from uavtrack.agents.losses import OnPolicyLosses
from uavtrack.agents.networks import EnsembleMLP, actor_sizes, check_shapes, num_params
from uavtrack.agents.obs_normalization import OBS_CLIP, RunningMeanStd
from uavtrack.agents.optim import BatchedAdam
from uavtrack.agents.state import LearnerState, restore_generators
from uavtrack.errors import ConfigError

PPO_PARTS = ("actor", "critic", "log_std", "obs_norm")
"""What a PPO policy file and a PPO-to-PPO transfer carry."""
PPO_OPTIM_PARTS = ("optim",)
"""What a PPO training checkpoint adds: Adam's moments and step counts."""
ADAM_EPS = 1e-5  # SB3's ActorCriticPolicy sets Adam's eps to 1e-5
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def value_sizes(obs_dim: int, hidden: Sequence[int]) -> tuple[int, ...]:
    """Value network obs -> hidden... -> 1."""
    return (obs_dim, *hidden, 1)


# --------------------------------------------------------------------- normalisation
def normalize(obs: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """clip((obs - mean) / std, -10, 10) in float32 (the same ops as ``onboard.NumpyActor``)."""
    return torch.clamp((obs - mean) / std, -OBS_CLIP, OBS_CLIP)


# --------------------------------------------------------------------- GAE and the loss
def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_values: np.ndarray,
        gamma: np.ndarray, gae_lambda: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and returns (T, N) float32 of a rollout of N worlds, as SB3's
    ``RolloutBuffer.compute_returns_and_advantage`` computes them (same float32 ops in the
    same order).

    ``rewards`` (T, N) already include the truncation bootstrap ``gamma V(final obs)``;
    ``dones`` (T, N): the episode ended at step t (the next value is not followed);
    ``last_values`` (N,): V of the observation after the last step; ``gamma``, ``gae_lambda``
    (N,) per world.
    """
    gamma = gamma.astype(np.float32)
    decay = (gamma.astype(np.float64) * gae_lambda).astype(np.float32)
    not_done = 1.0 - dones.astype(np.float32)
    advantages = np.zeros_like(rewards, dtype=np.float32)
    last = np.zeros(rewards.shape[1], dtype=np.float32)
    for t in reversed(range(rewards.shape[0])):
        next_values = last_values if t == rewards.shape[0] - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_values * not_done[t] - values[t]
        last = delta + decay * not_done[t] * last
        advantages[t] = last
    return advantages, advantages + values


class PPOLoss(NamedTuple):
    """One minibatch's loss per agent (K,) tensors; ``loss`` is what is minimised."""

    loss: Tensor
    policy_loss: Tensor
    value_loss: Tensor
    entropy_loss: Tensor
    clip_fraction: Tensor
    approx_kl: Tensor


class PPOGrad(NamedTuple):
    """d(loss)/d of the networks' outputs and the log-std."""

    mean: Tensor
    """(K, B, act_dim), w.r.t. the policy mean tanh(mu(s))."""
    values: Tensor
    """(K, B)."""
    log_std: Tensor
    """(K, act_dim)."""


def ppo_loss(actions: Tensor, mean: Tensor, log_std: Tensor, old_log_prob: Tensor,
             advantages: Tensor, values: Tensor, old_values: Tensor, returns: Tensor,
             clip_range: Tensor, clip_range_vf: Tensor | None, ent_coef: Tensor,
             vf_coef: Tensor) -> tuple[PPOLoss, PPOGrad]:
    """SB3's PPO loss (``PPO.train``) for K agents at once, and its gradient.

    actions, mean (K, B, act_dim); log_std (K, act_dim); the rest (K, B) but the coefficients
    (K, 1). Advantages are normalised within the minibatch (SB3's ``normalize_advantage``);
    ``clip_range_vf`` None: no value clipping. The gradient is written out (autograd's per-op
    bookkeeping cost more than these elementwise ops): where the two surrogate branches tie
    (the ratio inside the clip range) both pass the gradient, as torch's min and clamp do; it
    equals SB3's autograd gradient to float32 rounding (tests/agents/test_ppo.py).
    """
    b = advantages.shape[1]
    if b > 1:
        advantages = ((advantages - advantages.mean(1, keepdim=True))
                      / (advantages.std(1, keepdim=True) + 1e-8))
    log_prob = gaussian_log_prob(actions, mean, log_std[:, None])
    log_ratio = log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    low, high = 1 - clip_range, 1 + clip_range
    unclipped = advantages * ratio
    clipped = advantages * torch.clamp(ratio, low, high)
    policy_loss = -torch.min(unclipped, clipped).mean(1)
    predicted = values
    if clip_range_vf is not None:
        change = values - old_values
        predicted = old_values + torch.clamp(change, -clip_range_vf, clip_range_vf)
    error = returns - predicted
    value_loss = torch.square(error).mean(1)
    entropy_loss = -gaussian_entropy(log_std)  # the same for every sample
    loss = policy_loss + ent_coef[:, 0] * entropy_loss + vf_coef[:, 0] * value_loss
    clip_fraction = ((ratio - 1).abs() > clip_range).float().mean(1)
    approx_kl = ((ratio - 1) - log_ratio).mean(1)

    # d policy_loss / d log_prob: the unclipped branch's, where it is the smaller or the ratio
    # lies inside the clip range (tie), else 0.
    passes = (unclipped < clipped) | ((ratio >= low) & (ratio <= high))
    d_log_prob = -(advantages * ratio * passes) / b
    inv_var = torch.exp(-2 * log_std)[:, None]
    diff = actions - mean
    d_mean = d_log_prob[..., None] * diff * inv_var
    d_log_std = ((d_log_prob[..., None] * (diff * diff * inv_var - 1)).sum(1)
                 - ent_coef)  # entropy: d(-ent_coef * sum(log_std)) / d log_std
    d_values = -2 * vf_coef * error / b
    if clip_range_vf is not None:
        d_values = d_values * ((change >= -clip_range_vf) & (change <= clip_range_vf))
    return (PPOLoss(loss, policy_loss, value_loss, entropy_loss, clip_fraction, approx_kl),
            PPOGrad(d_mean, d_values, d_log_std))


def gaussian_log_prob(actions: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """Sum over action dimensions of the diagonal Gaussian's log-density (torch's Normal)."""
    std = torch.ones_like(mean) * log_std.exp()
    return (-((actions - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std: Tensor) -> Tensor:
    """Entropy of the diagonal Gaussian, summed over action dimensions: (K,)."""
    return (0.5 + 0.5 * math.log(2 * math.pi) + log_std).sum(-1)


# --------------------------------------------------------------------- networks
def _orthogonal_row(sizes: Sequence[int], gen: torch.Generator, out_gain: float) -> Tensor:
    """One member's flat parameters in ``layer_layout`` order, SB3's orthogonal init."""
    row = []
    last = len(sizes) - 2
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        w = torch.empty(n_out, n_in)
        torch.nn.init.orthogonal_(w, gain=out_gain if i == last else math.sqrt(2), generator=gen)
        row += [w.T.reshape(-1), torch.zeros(n_out)]
    return torch.cat(row)


@dataclass
class Rollout:
    """One rollout of K agents x W worlds over T steps, worlds flattened to N = K * W."""

    obs: np.ndarray
    """(T, N, obs_dim) float32, normalised as acted on."""
    actions: np.ndarray
    """(T, N, act_dim) float32: the Gaussian samples, before clipping."""
    log_probs: np.ndarray
    values: np.ndarray
    rewards: np.ndarray
    """(T, N) float32, with the truncation bootstrap added."""
    dones: np.ndarray
    """(T, N) bool."""

    @classmethod
    def empty(cls, steps: int, worlds: int, obs_dim: int, act_dim: int) -> Rollout:
        z = np.zeros
        return cls(z((steps, worlds, obs_dim), np.float32), z((steps, worlds, act_dim), np.float32),
                   z((steps, worlds), np.float32), z((steps, worlds), np.float32),
                   z((steps, worlds), np.float32), z((steps, worlds), bool))


class Acting(NamedTuple):
    """What acting on one observation per world gives, (N, ...) each."""

    action: np.ndarray
    """float32 in [-1, 1], for the env."""
    sample: np.ndarray
    """The unclipped Gaussian sample (what the log-probability is of)."""
    log_prob: np.ndarray
    value: np.ndarray
    obs: np.ndarray
    """The normalised observation."""


def _stack(cfgs: Sequence[PPOConfig], name: str, dtype: Any = np.float64) -> np.ndarray:
    return np.array([getattr(c, name) for c in cfgs], dtype=dtype)


class PPOLearner:
    """K PPO agents, each with ``n_worlds`` worlds; see the module docstring.

    Arrays over worlds are (N, ...) with N = K * n_worlds, agent k owning rows
    ``k * n_worlds : (k + 1) * n_worlds``.
    """

    def __init__(self, obs_dim: int, act_dim: int, configs: PPOConfig | Sequence[PPOConfig],
                 seeds: Sequence[int], device: str | torch.device = "cpu") -> None:
        seeds = [int(s) for s in seeds]
        k = len(seeds)
        cfgs = [configs] * k if isinstance(configs, PPOConfig) else list(configs)
        if k < 1 or len(cfgs) != k:
            raise ValueError(f"got {len(cfgs)} configs for {k} seeds: pass one or one per seed")
        if any(c.algo != "ppo" for c in cfgs):
            raise ConfigError(f"PPOLearner trains ppo agents only, got {[c.algo for c in cfgs]}")
        shapes = ("hidden", "n_worlds", "n_steps", "n_epochs", "minibatch_size", "normalize_obs")
        for name in shapes:
            values = [getattr(c, name) for c in cfgs]
            bad = next((i for i, v in enumerate(values) if v != values[0]), None)
            if bad is not None:
                raise ConfigError(f"all PPO agents must share PPOConfig.{name}: agent 0 has "
                                  f"{values[0]!r}, agent {bad} has {values[bad]!r}")
        c0 = cfgs[0]
        self.obs_dim, self.act_dim, self.num_agents = obs_dim, act_dim, k
        self.configs, self.seeds = cfgs, seeds
        self.device = torch.device(device)
        self.n_worlds, self.n_steps, self.n_epochs, self.minibatch_size = (
            int(_stack(cfgs, n)[0]) for n in shapes[1:5])
        self.normalize_obs = bool(c0.normalize_obs)
        a_sizes = actor_sizes(obs_dim, act_dim, c0.hidden)
        v_sizes = value_sizes(obs_dim, c0.hidden)
        n_actor, n_value = num_params(a_sizes), num_params(v_sizes)
        self._log_std = slice(n_actor + n_value, n_actor + n_value + act_dim)
        streams = [np.random.SeedSequence(s).spawn(4) for s in seeds]
        rows = []
        for log_std0, ss in zip(_stack(cfgs, "log_std_init"), streams, strict=True):
            gens = [torch.Generator().manual_seed(int(s.generate_state(1, np.uint64)[0]))
                    for s in ss[:2]]
            rows.append(torch.cat([_orthogonal_row(a_sizes, gens[0], 0.01),
                                   _orthogonal_row(v_sizes, gens[1], 1.0),
                                   torch.full((act_dim,), float(log_std0))]))
        # One (K, P) block [actor | value | log-std] per agent; the networks view its columns
        # and write their gradients (EnsembleMLP's explicit backward) into Adam's buffer.
        self.flat = torch.stack(rows).to(self.device)
        self.optim = BatchedAdam(self.flat, _stack(cfgs, "lr"), eps=ADAM_EPS)
        self.actor = EnsembleMLP(a_sizes, k, output="tanh", flat=self.flat[:, :n_actor])
        self.critic = EnsembleMLP(v_sizes, k, flat=self.flat[:, n_actor:self._log_std.start])
        self.actor.use_grad_buffer(self.optim.grad[:, :n_actor])
        self.critic.use_grad_buffer(self.optim.grad[:, n_actor:self._log_std.start])
        self.action_rngs = [np.random.default_rng(ss[2]) for ss in streams]
        self.minibatch_rngs = [np.random.default_rng(ss[3]) for ss in streams]
        self.obs_rms = RunningMeanStd(k, obs_dim)
        self.n_updates = np.zeros(k, dtype=np.int64)  # gradient steps taken
        col = {n: torch.tensor(_stack(cfgs, n), dtype=torch.float32, device=self.device).view(k, 1)
               for n in ("clip_range", "ent_coef", "vf_coef")}
        self._clip, self._ent, self._vf = col["clip_range"], col["ent_coef"], col["vf_coef"]
        vf = [c.clip_range_vf for c in cfgs]
        self._clip_vf = None if all(v is None for v in vf) else torch.tensor(
            [np.inf if v is None else v for v in vf], dtype=torch.float32,
            device=self.device).view(k, 1)
        self.max_grad_norm = torch.tensor(_stack(cfgs, "max_grad_norm"), dtype=torch.float32,
                                          device=self.device).view(k, 1)
        self.gamma = _stack(cfgs, "gamma")
        self.gae_lambda = _stack(cfgs, "gae_lambda")

    # --- networks -----------------------------------------------------------------------
    def exploration_scale(self) -> np.ndarray:
        """Each agent's exploration scale (K,): its mean policy std."""
        return self.log_std().exp().mean(1).cpu().numpy()

    def log_std(self) -> Tensor:
        """(K, act_dim), a view of the parameters."""
        return self.flat[:, self._log_std]

    def _normalizer(self) -> tuple[Tensor, Tensor] | None:
        if not self.normalize_obs:
            return None
        mean, std = self.obs_rms.frozen()
        return (torch.from_numpy(mean)[:, None].to(self.device),
                torch.from_numpy(std)[:, None].to(self.device))

    def _prepare(self, obs: np.ndarray) -> Tensor:
        """(K, B, obs_dim) float32 tensor, normalised with the current statistics."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)).to(self.device)
        norm = self._normalizer()
        return x if norm is None else normalize(x, *norm)

    def policy_numpy(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions tanh(mu(normalised s)), (K, ..., act_dim) for obs
        (K, ..., obs_dim)."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim < 2 or obs.shape[0] != self.num_agents or obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape ({self.num_agents}, ..., {self.obs_dim}), "
                             f"got {obs.shape}")
        x = self._prepare(obs.reshape(self.num_agents, -1, self.obs_dim))
        return self.actor(x).cpu().numpy().reshape(*obs.shape[:-1], self.act_dim)

    def values(self, obs: np.ndarray) -> np.ndarray:
        """V of already normalised observations (N, obs_dim) -> (N,) float32."""
        x = torch.from_numpy(obs.reshape(self.num_agents, -1, self.obs_dim)).to(self.device)
        return self.critic(x).reshape(-1).cpu().numpy()

    def normalized(self, obs: np.ndarray) -> np.ndarray:
        """Observations (N, obs_dim) normalised with the current statistics (no update)."""
        x = self._prepare(obs.reshape(self.num_agents, -1, self.obs_dim))
        return x.reshape(-1, self.obs_dim).cpu().numpy()

    def record_obs_statistics(self, obs: np.ndarray, active: np.ndarray) -> None:
        """Fold the observations (N, obs_dim) the env returned into the active agents'
        statistics (as VecNormalize does with every observation it returns)."""
        if self.normalize_obs:
            self.obs_rms.update(obs.reshape(self.num_agents, self.n_worlds, self.obs_dim),
                                active)

    observe = record_obs_statistics  # its old name (an off-policy ``observe`` stores a step)

    def act(self, obs: np.ndarray) -> Acting:
        """Exploring actions for ``obs`` (N, obs_dim), normalised with the current statistics,
        and what the rollout keeps of them (an off-policy ``act`` gives the actions alone)."""
        k, w = self.num_agents, self.n_worlds
        x = self._prepare(obs.reshape(k, w, self.obs_dim))
        mean, value = self.actor(x), self.critic(x)
        log_std = self.log_std()[:, None]
        eps = np.stack([g.standard_normal((w, self.act_dim), dtype=np.float32)
                        for g in self.action_rngs])
        sample = mean + log_std.exp() * torch.from_numpy(eps).to(self.device)
        log_prob = gaussian_log_prob(sample, mean, log_std)
        sample_np = sample.reshape(-1, self.act_dim).cpu().numpy()
        return Acting(np.clip(sample_np, -1.0, 1.0), sample_np,
                      log_prob.reshape(-1).cpu().numpy(), value.reshape(-1).cpu().numpy(),
                      x.reshape(-1, self.obs_dim).cpu().numpy())

    def episode_start(self, mask: np.ndarray | None = None,
                      episode_index: np.ndarray | None = None) -> None:
        """Nothing to do: PPO keeps no per-episode state (the trainer's hook)."""

    # --- learning -----------------------------------------------------------------------
    def advantages(self, rollout: Rollout, last_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GAE advantages and returns (T, N) of a rollout; ``last_obs`` normalised (N, obs_dim)."""
        per_world = np.repeat(np.arange(self.num_agents), self.n_worlds)
        return gae(rollout.rewards, rollout.values, rollout.dones, self.values(last_obs),
                   self.gamma[per_world], self.gae_lambda[per_world])

    def update(self, rollout: Rollout, advantages: np.ndarray, returns: np.ndarray,
               active: np.ndarray) -> OnPolicyLosses:
        """n_epochs passes over the rollout in shuffled minibatches, one Adam step each, for
        the active agents; returns the mean of each loss term per agent (K,)."""
        k, n = self.num_agents, self.n_steps * self.n_worlds

        def per_agent(a: np.ndarray) -> Tensor:  # (T, N, ...) -> (K, W * T, ...), world-major
            t = a.shape[0]
            a = a.reshape(t, k, self.n_worlds, *a.shape[2:]).swapaxes(0, 1).swapaxes(1, 2)
            return torch.from_numpy(np.ascontiguousarray(a).reshape(k, n, *a.shape[3:])).to(
                self.device)

        data = [per_agent(a) for a in (rollout.obs, rollout.actions, rollout.log_probs,
                                       rollout.values, advantages, returns)]
        rows = torch.arange(k, device=self.device)[:, None]
        sums: dict[str, Tensor] = {}
        steps = 0
        for _ in range(self.n_epochs):
            perm = torch.from_numpy(np.stack([g.permutation(n) for g in self.minibatch_rngs]))
            shuffled = [d[rows, perm.to(self.device)] for d in data]  # minibatches: slices
            for start in range(0, n, self.minibatch_size):
                obs, act, old_lp, old_v, adv, ret = (d[:, start:start + self.minibatch_size]
                                                     for d in shuffled)
                losses = self._step(obs, act, old_lp, old_v, adv, ret, active)
                for name, v in losses._asdict().items():
                    sums[name] = sums.get(name, 0) + v
                steps += 1
        return OnPolicyLosses(**{name: (v / steps).cpu().numpy().astype(np.float64)
                                 for name, v in sums.items()})

    def _step(self, obs: Tensor, actions: Tensor, old_log_prob: Tensor, old_values: Tensor,
              advantages: Tensor, returns: Tensor, active: np.ndarray) -> PPOLoss:
        """The loss of one minibatch (K, B, ...) and one Adam step on the active agents, each
        gradient clipped to its max norm (torch's clip_grad_norm_ per agent); the loss's
        gradient w.r.t. the networks' outputs goes through their explicit backward."""
        mean, actor_in = self.actor.forward_keep(obs)
        value, critic_in = self.critic.forward_keep(obs)
        losses, d = ppo_loss(actions, mean, self.log_std(), old_log_prob, advantages,
                             value[..., 0], old_values, returns, self._clip, self._clip_vf,
                             self._ent, self._vf)
        grad = self.optim.grad
        self.actor.backward(actor_in, mean, d.mean)
        self.critic.backward(critic_in, value, d.values[..., None])
        grad[:, self._log_std] = d.log_std
        norm = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
        grad.mul_(torch.clamp(self.max_grad_norm / (norm + 1e-6), max=1.0))
        self.optim.step(grad, active)
        self.n_updates += active
        return losses

    # --- state ----------------------------------------------------------------------------
    def _views(self, part: str) -> dict[str, Tensor]:
        """name -> live view (K leading) of a part's float tensors."""
        k = self.num_agents
        if part in ("actor", "critic"):
            net = self.actor if part == "actor" else self.critic
            return {f"{part}.{name}": v for name, v in net.named_views().items()}
        if part == "log_std":
            return {"log_std": self.log_std()}
        if part == "optim":
            return {"optim.exp_avg": self.optim.exp_avg.view(k, -1),
                    "optim.exp_avg_sq": self.optim.exp_avg_sq.view(k, -1)}
        raise ValueError(f"unknown PPO state part {part!r}; expected one of "
                         f"{PPO_PARTS + PPO_OPTIM_PARTS}")

    def state_dict(self, parts: Sequence[str] = PPO_PARTS) -> dict[str, Tensor]:
        """Flat name -> contiguous CPU copy, K leading: ``actor.l0.weight`` (K, in, out) ...
        (the layout of ``EnsembleMLP``), ``critic.*``, ``log_std`` (K, act_dim),
        ``obs_norm.mean``/``var`` (K, obs_dim) and ``obs_norm.count`` (K,) float64,
        ``optim.exp_avg``/``exp_avg_sq`` (K, P) and ``optim.step`` (K,)."""
        state: dict[str, Tensor] = {}
        for part in parts:
            if part == "obs_norm":
                rms = self.obs_rms
                state.update({"obs_norm.mean": torch.from_numpy(rms.mean.copy()),
                              "obs_norm.var": torch.from_numpy(rms.var.copy()),
                              "obs_norm.count": torch.from_numpy(rms.count.copy())})
                continue
            state.update({n: v.detach().cpu().clone(memory_format=torch.contiguous_format)
                          for n, v in self._views(part).items()})
            if part == "optim":
                state["optim.step"] = torch.from_numpy(self.optim.steps.copy())
        return state

    def _expected(self, part: str) -> dict[str, tuple[int, ...]]:
        k, d = self.num_agents, self.obs_dim
        if part == "obs_norm":
            return {"obs_norm.mean": (k, d), "obs_norm.var": (k, d), "obs_norm.count": (k,)}
        shapes = {n: tuple(v.shape) for n, v in self._views(part).items()}
        return {**shapes, "optim.step": (k,)} if part == "optim" else shapes

    def load_state_dict(self, state: Mapping[str, Tensor], parts: Sequence[str] = PPO_PARTS
                        ) -> None:
        """Load the given parts (names and shapes checked first; other names are ignored)."""
        for part in parts:
            expected = self._expected(part)
            prefix = "log_std" if part == "log_std" else part + "."
            given = {n: t for n, t in state.items() if n.startswith(prefix)}
            check_shapes(expected, given, f"PPOLearner.load_state_dict(part {part!r})")
        for part in parts:
            if part == "obs_norm":
                rms = self.obs_rms
                rms.mean, rms.var, rms.count = (
                    np.asarray(state[f"obs_norm.{n}"].cpu(), np.float64).copy()
                    for n in ("mean", "var", "count"))
                continue
            for n, view in self._views(part).items():
                view.copy_(torch.as_tensor(state[n]).to(view.device, view.dtype))
            if part == "optim":
                self.optim.steps[:] = np.asarray(state["optim.step"].cpu(), np.int64)

    def learner_state(self) -> LearnerState:
        """Counters and generator states for a training checkpoint (no replay, no noise)."""
        return LearnerState(
            counters={"n_updates": self.n_updates.copy()}, replay={}, noise={},
            generators={name: [dict(g.bit_generator.state) for g in gens]
                        for name, gens in self._generators().items()})

    def load_learner_state(self, state: LearnerState) -> None:
        """Restore :meth:`learner_state` (ValueError naming what does not fit)."""
        restore_generators(self._generators(), state.generators, self.num_agents,
                           "PPO learner state")
        self.n_updates[:] = state.counters["n_updates"]

    def _generators(self) -> dict[str, list[np.random.Generator]]:
        return {"actions": self.action_rngs, "minibatches": self.minibatch_rngs}
