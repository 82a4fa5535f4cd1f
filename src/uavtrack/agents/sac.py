"""SAC batched over K independent agents (docs/model.md §4.4 "SAC").

Read the one-agent version first: ``agents/reference/sac.py`` (docs/model.md §4.8), which this
learner equals per agent to float32 rounding (tests/agents/test_reference_learners.py).

Follows Stable-Baselines3's sac.py (Haarnoja et al. 2018, v2: twin soft Q-functions, target
critics, no value network, entropy coefficient tuned toward a target entropy), with the leading
agent dimension K of ``ActorCritic`` and the same machinery: each network and its target in one
flat block evaluated in one pass, hand-written backward passes (networks.py), ``BatchedAdam``,
the shared ``ReplayBuffer``, and per-agent random streams, so that an agent trained among others
follows, bit for bit, the run it would follow alone (tests/agents/test_sac.py).

Actor: the MLP obs -> hidden... -> 2 |A| outputs [mean, raw log-std] (SB3's ``mu`` and
``log_std`` heads on one trunk, as one last layer); log_std = clamp(raw, -20, 2),
u = mean + exp(log_std) eps, a = tanh(u), and, as SB3's ``SquashedDiagGaussianDistribution``,
log pi(a|s) = sum_i [-eps_i^2 / 2 - log_std_i - log(2 pi) / 2 - log(1 - a_i^2 + 1e-6)].
The deterministic policy is tanh(mean).

One update, for a batch of B transitions (SB3's SAC.train with one gradient step):

    a~, log pi(a~|s) and a'~, log pi(a'~|s') from the current actor (noise eps, eps')
    alpha = exp(log_alpha)                           (the value before this step's update)
    entropy coefficient: minimise -mean_B log_alpha (log pi(a~|s) + target_entropy)
    y      = r + gamma (1 - terminated) (min_j Q'_j(s', a'~) - alpha log pi(a'~|s'))
    critic: minimise 1/2 sum_j mean_B (Q_j(s, a) - y)^2
    actor:  minimise mean_B (alpha log pi(a~|s) - min_j Q_j(s, a~)), with the critic just updated
    critic targets: theta' <- (1 - tau) theta' + tau theta

log_alpha sits in the actor's parameter block as one extra column, so one ``BatchedAdam`` steps
both (SAC uses one learning rate for actor, critic and alpha, as SB3): Adam is elementwise, so
this equals a separate optimiser for alpha, step counts included.

Randomness: agent k's five streams are ``ActorCritic``'s (``np.random.SeedSequence(s_k).spawn(5)``):
0 actor init, 1 critic init, 2 acting noise (eps of an exploring action: the "gaussian" noise
child at variance 1), 3 replay sampling, 4 the eps of the update's samples ("sampling": (2, B,
|A|) per update, [s; s']).

Saved state (agents/state.py names the parts), so that a policy file's ``actor.*`` is exactly a
tanh actor obs -> hidden -> |A| (policy.load_policy, export and onboard.NumpyActor read it as
they read DDPG's):

- ``actor``: ``actor.l0.weight`` ... ``actor.l<L>.bias`` (the mean head as the last layer),
  ``actor_log_std.weight`` (K, hidden, |A|), ``actor_log_std.bias`` (K, 1, |A|), and
  ``log_ent_coef`` (K, 1): alpha travels with the policy it was tuned for;
- ``critic``, ``critic_target``: ``critic.q0.*``, ``critic.q1.*`` as TD3's; ``actor_target``:
  nothing (SAC has no target actor);
- ``actor_optim``: Adam of the actor block, its layers named ``l0.weight`` ... (the last of width
  2 |A|) and ``log_ent_coef``; ``critic_optim`` as ``ActorCritic``'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents import state as saved
from uavtrack.agents.batched import BatchedLearner, float32_array
from uavtrack.agents.config import SACConfig
from uavtrack.agents.losses import OffPolicyLosses
from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes, num_params
from uavtrack.agents.noise import make_noise
from uavtrack.agents.optim import BatchedAdam
from uavtrack.errors import ConfigError

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""SB3's clamp of the actor's log-std output."""
TANH_EPS = 1e-6
"""SB3's SquashedDiagGaussianDistribution epsilon in log(1 - tanh(u)^2 + eps)."""
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


SACLosses = OffPolicyLosses
"""The name of this learner's losses before both off-policy learners shared one type (its
``ent_coef_loss`` and ``ent_coef`` are set)."""


def squash(out: Tensor, eps: Tensor) -> tuple[Tensor, Tensor]:
    """(a, log pi(a|s)) for actor outputs ``out`` (..., 2A) = [mean, raw log-std] and noise eps
    (..., A): SB3's squashed Gaussian (the module docstring). The reference form, with a
    (..., A) and log pi (..., 1); ``SAC.update`` computes the same fused with its backward."""
    act_dim = out.shape[-1] // 2
    mean, log_std = out[..., :act_dim], out[..., act_dim:].clamp(LOG_STD_MIN, LOG_STD_MAX)
    a = torch.tanh(mean + log_std.exp() * eps)
    log_prob = -0.5 * eps.square() - log_std - HALF_LOG_2PI - torch.log(1.0 - a.square() + TANH_EPS)
    return a, log_prob.sum(-1, keepdim=True)


class SAC(BatchedLearner[SACConfig]):
    """K independent SAC agents trained in lockstep with batched tensors (the interface of
    ``ActorCritic``: act, observe, update, episode_start, ready, policy_numpy, state_dict, ...).

    configs: one SACConfig for all agents or one per agent; shapes, batch size
    and buffer size must agree; lr, gamma, tau, the entropy settings and learning_starts may
    differ per agent.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        configs: SACConfig | Sequence[SACConfig],
        seeds: Sequence[int],
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(obs_dim, act_dim, configs, seeds, device)
        bad = next((c.algo for c in self.configs if c.algo != "sac"), None)
        if bad is not None:
            raise ConfigError(f"SAC trains algo 'sac' agents only, got {bad!r}")
        k, n, dev, streams = self.num_agents, self.batch_size, self.device, self.streams
        hidden = self.configs[0].hidden
        a_sizes = (obs_dim, *hidden, 2 * act_dim)
        c_sizes = critic_sizes(obs_dim, act_dim, hidden)
        pa = num_params(a_sizes)
        # Actor block (2K, P + 1): rows [:K] the actor with log_alpha as column P, rows [K:] a
        # copy of the actor made at each update, so that one pass evaluates it on [s; s'].
        self._a_store = torch.zeros(2 * k, pa + 1, device=dev)
        self.actor = EnsembleMLP.init(a_sizes, [s[0] for s in streams],
                                      flat=self._a_store[:k, :pa])
        self.actor_pair = EnsembleMLP(a_sizes, 2 * k, flat=self._a_store[:, :pa])
        self.log_alpha = self._a_store[:k, pa:]
        c_store = torch.zeros(4 * k, num_params(c_sizes), device=dev)
        self.critic = EnsembleMLP.init(c_sizes, [s[1] for s in streams], copies=2,
                                       flat=c_store[: 2 * k])
        self.critic_target = EnsembleMLP(c_sizes, k, copies=2, flat=c_store[2 * k :])
        self.critic_target.flat.copy_(self.critic.flat)
        self.critic_pair = EnsembleMLP(c_sizes, 2 * k, copies=2, flat=c_store)
        lr = self.per_agent("lr")
        self.actor_optim = BatchedAdam(self._a_store[:k], lr)
        self.critic_optim = BatchedAdam(self.critic.flat, np.repeat(lr, 2))
        self.actor.use_grad_buffer(self.actor_optim.grad[:, :pa])
        self.critic.use_grad_buffer(self.critic_optim.grad)
        self._alpha_grad = self.actor_optim.grad[:, pa:]
        # Exploring samples the policy with eps from the project's Gaussian noise at variance 1.
        self.noise = make_noise("gaussian", k, act_dim, [s[2][0] for s in streams],
                                sigma0_sq=np.ones(k), delta=np.zeros(k))
        self.sampling_rngs = [s[2][2] for s in streams]
        self.policy_delay = np.ones(k, dtype=np.int64)  # an actor step with every critic step
        self.critic_warmup = np.zeros(k, dtype=np.int64)

        # The deterministic policy tanh(mean) as a tanh actor obs -> hidden -> A: the saved
        # policy (``actor.*``) and the one ``policy`` evaluates, synchronised before use.
        self.policy_actor = EnsembleMLP(actor_sizes(obs_dim, act_dim, hidden), k,
                                        output="tanh", device=dev)
        for net in (self.actor, self.actor_pair, self.critic, self.critic_target,
                    self.critic_pair, self.policy_actor):
            net.set_thin_matmul(self.configs[0].thin_matmul)
        full = self.actor.named_views()
        last = f"l{len(a_sizes) - 2}"
        self._mean_views = {name: v[..., :act_dim] if name.startswith(last + ".") else v
                            for name, v in full.items()}
        self._log_std_views = {f"actor_log_std.{p}": full[f"{last}.{p}"][..., act_dim:]
                               for p in ("weight", "bias")}

        # Entropy coefficient: learned from log(ent_coef) where learn_ent_coef, else fixed.
        self.learn_ent_coef = self.per_agent("learn_ent_coef", bool)
        self._reset_fixed_alpha(np.ones(k, dtype=bool))
        target = [-float(act_dim) if c.target_entropy is None else c.target_entropy
                  for c in self.configs]
        self.target_entropy = torch.tensor(target, dtype=torch.float32, device=dev).view(k, 1)
        self._target_np = self.target_entropy.cpu().numpy().reshape(k).astype(np.float64)
        self._learn_alpha = torch.tensor(self.learn_ent_coef, dtype=torch.float32,
                                         device=dev).view(k, 1)
        # Update buffers: eps of [s; s'] (numpy, filled per agent), the actor's output gradient.
        self._eps_np = np.zeros((2 * k, n, act_dim), dtype=np.float32)
        self._eps_cpu = torch.from_numpy(self._eps_np)
        self._eps = self._eps_cpu if dev.type == "cpu" else self._eps_cpu.to(dev)
        self._half_log_2pi = torch.tensor(HALF_LOG_2PI, device=dev)
        self._ones = torch.ones(2 * k, n, act_dim, device=dev)
        self._grad_out = torch.empty(k, n, 2 * act_dim, device=dev)
        self._tau2 = np.repeat(self.tau, 2)
        self._soft_np = np.zeros((2 * k, 1), dtype=np.float32)
        self._soft_cpu = torch.from_numpy(self._soft_np)
        self._soft = self._soft_cpu if dev.type == "cpu" else self._soft_cpu.to(dev)

    def _reset_fixed_alpha(self, agents: np.ndarray) -> None:
        """log_alpha <- log(ent_coef): all the given agents' initial value, and, for the agents
        whose alpha is fixed, their configured value whatever a loaded state said."""
        value = torch.tensor(np.log(self.per_agent("ent_coef")), dtype=torch.float32)
        rows = torch.from_numpy(np.asarray(agents, dtype=bool))
        self.log_alpha[rows.to(self.device)] = value[rows].to(self.device)[:, None]

    # --- acting -------------------------------------------------------------------------
    def policy(self, obs: Tensor) -> Tensor:
        """Deterministic actions tanh(mean(s)) (K, B, act_dim) for obs (K, B, obs_dim)."""
        for name, view in self.policy_actor.named_views().items():
            view.copy_(self._mean_views[name])
        return self.policy_actor(obs)

    def act(
        self, obs: np.ndarray, explore: bool = True, active: np.ndarray | None = None
    ) -> np.ndarray:
        """Actions (K, act_dim) in (-1, 1): for the active agents if explore, a sample
        tanh(mean + std eps) of the policy; else tanh(mean)."""
        k, a_dim = self.num_agents, self.act_dim
        if not explore:
            return self.policy_numpy(float32_array(obs).reshape(k, self.obs_dim))
        x = torch.from_numpy(float32_array(obs).reshape(k, 1, self.obs_dim)).to(self.device)
        out = self.actor(x).view(k, 2 * a_dim).cpu().numpy().astype(np.float64)
        eps = self.noise.sample(None if active is None else self._mask(active))
        std = np.exp(np.clip(out[:, a_dim:], LOG_STD_MIN, LOG_STD_MAX))
        return np.tanh(out[:, :a_dim] + std * eps).astype(np.float32)

    # --- learning -----------------------------------------------------------------------
    def _draw_eps(self, learn: np.ndarray) -> None:
        """Each learning agent's eps for its samples on s and s', from its own stream."""
        k = self.num_agents
        shape = (2, self.batch_size, self.act_dim)
        for i in np.flatnonzero(learn):
            self._eps_np[i :: k] = self.sampling_rngs[i].standard_normal(shape, dtype=np.float32)
        if self._eps is not self._eps_cpu:
            self._eps.copy_(self._eps_cpu)

    def update(self, active: np.ndarray | None = None) -> OffPolicyLosses:
        """One gradient step for every active agent that is ``ready()`` (SB3's SAC.train)."""
        k, n, a_dim = self.num_agents, self.batch_size, self.act_dim
        nan = np.full(k, np.nan)
        learn = self._mask(active) & self.ready()
        if not learn.any():
            return OffPolicyLosses(nan, nan.copy(), nan.copy(), nan.copy())
        self.n_updates += learn
        b = self.buffer.sample(n, self.replay_rngs, learn, into=self.batch_scratch)
        self._draw_eps(learn)
        eps = self._eps

        # The actor on [s; s'] in one pass, then the squashed Gaussian of both halves.
        self._a_store[k:].copy_(self._a_store[:k])
        out, a_in = self.actor_pair.forward_keep(b.states)
        raw_log_std = out[..., a_dim:]
        log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std_eps = log_std.exp().mul_(eps)  # std * eps = u - mean
        a = torch.add(out[..., :a_dim], std_eps).tanh_()
        one_minus = torch.ops.aten.tanh_backward(self._ones, a)  # 1 - a^2
        denom = one_minus + TANH_EPS
        # -log pi per dimension, then summed: log_std + log(1 - a^2 + 1e-6) + eps^2/2 + log(2pi)/2
        neg_logp = torch.addcmul(self._half_log_2pi, eps, eps, value=0.5).add_(log_std)
        neg_logp = neg_logp.add_(torch.log(denom)).sum(-1, keepdim=True)  # (2K, B, 1)
        log_alpha = self.log_alpha.cpu().numpy().astype(np.float64)  # before this step's update
        alpha = self.log_alpha.exp()  # (K, 1)
        alpha3 = alpha.view(k, 1, 1)

        # Critic: one pass of [critic; critic_target] over [(s, a); (s', a'~)].
        b.next_action.copy_(a[k:])
        c_out, c_in = self.critic_pair.forward_keep(b.critic_input)
        q = c_out[:k]  # (K, 2, B, 1)
        next_q = torch.addcmul(c_out[k:].amin(dim=1), alpha3, neg_logp[k:])
        y = torch.addcmul(b.reward, b.discount, next_q)
        diff = q - y.unsqueeze(1)
        grad, _ = self.critic.backward([h[: 2 * k] for h in c_in], q, diff * (1.0 / n))
        learn2 = np.repeat(learn, 2)  # the twins' rows
        self.critic_optim.step(grad, learn2)

        # Actor: dL/da~ from min_j Q_j(s, a~) of the updated critic (the first twin on ties, as
        # torch.min), then through the squashing to [mean, raw log-std].
        b.action.copy_(a[:k])
        q_pi, q_in = self.critic.forward_keep(b.obs_action)  # (K, 2, B, 1)
        first = q_pi[:, :1] <= q_pi[:, 1:]
        dq = torch.cat([first, ~first], dim=1) * (-1.0 / n)
        _, d_a = self.critic.backward(q_in, q_pi, dq, weight_grad=False,
                                      input_cols=slice(self.obs_dim, None))
        d_a = d_a.view(k, 2, n, a_dim).sum(dim=1)
        # dL/du = alpha/B * dlogpi/du + dL/da (1 - a^2), dlogpi/du = 2 a (1 - a^2) / denom
        alpha_n = alpha3 * (1.0 / n)
        dlogp = torch.mul(a[:k], one_minus[:k]).div_(denom[:k])
        du = torch.addcmul(d_a.mul_(one_minus[:k]), dlogp, alpha_n, value=2.0,
                           out=self._grad_out[..., :a_dim])
        # dL/d(log_std) = dL/du std eps - alpha/B, zero where the clamp is active
        d_ls = torch.mul(du, std_eps[:k]).sub_(alpha_n)
        torch.ops.aten.hardtanh_backward.grad_input(
            d_ls, raw_log_std[:k], LOG_STD_MIN, LOG_STD_MAX, grad_input=self._grad_out[..., a_dim:])
        self.actor.backward([h[:k] for h in a_in], out[:k], self._grad_out)
        # d(entropy coefficient loss)/d(log_alpha) = mean_B(-log pi) - target_entropy
        torch.sub(neg_logp[:k].mean(dim=1), self.target_entropy, out=self._alpha_grad)
        if not self.learn_ent_coef.all():
            self._alpha_grad.mul_(self._learn_alpha)  # exactly 0: a fixed alpha stays put
        self.actor_optim.step(self.actor_optim.grad, learn)

        np.multiply(self._tau2, learn2, out=self._soft_np[:, 0])
        if self._soft is not self._soft_cpu:
            self._soft.copy_(self._soft_cpu)
        self.critic_target.flat.lerp_(self.critic.flat, self._soft)
        return self._losses(learn, diff, q_pi, neg_logp[:k], alpha, log_alpha)

    def _losses(self, learn: np.ndarray, diff: Tensor, q_pi: Tensor, neg_logp: Tensor,
                alpha: Tensor, log_alpha: np.ndarray) -> OffPolicyLosses:
        """The reported losses, in float64 numpy (cheaper than more tensor ops)."""
        k, n, f64 = self.num_agents, self.batch_size, np.float64
        out = np.empty((4, k))
        sq = np.square(diff.cpu().numpy().reshape(k, 2 * n), dtype=f64)
        np.multiply(np.add.reduce(sq, axis=1), 0.5 / n, out=out[0])
        q = q_pi.cpu().numpy().reshape(k, 2, n)
        nlp = np.add.reduce(neg_logp.cpu().numpy().reshape(k, n), axis=1, dtype=f64) / n
        out[3] = alpha.cpu().numpy().reshape(k)
        min_q = np.add.reduce(np.minimum(q[:, 0], q[:, 1]), axis=1, dtype=f64) / n
        out[1] = -out[3] * nlp - min_q
        out[2] = log_alpha.reshape(k) * (nlp - self._target_np)
        out[:, ~learn] = np.nan
        out[2, ~self.learn_ent_coef] = np.nan
        return OffPolicyLosses(*out)

    # --- saved state (the names: the module docstring) ----------------------------------
    def load_state_dict(self, state: dict[str, Tensor],
                        parts: Sequence[str] = saved.PARTS) -> None:
        super().load_state_dict(state, parts)
        self._reset_fixed_alpha(~self.learn_ent_coef)

    def part_views(self, part: str) -> dict[str, Tensor]:
        if part == "actor":
            return {**{f"actor.{n}": v for n, v in self._mean_views.items()},
                    **self._log_std_views, "log_ent_coef": self.log_alpha}
        if part in ("critic", "critic_target"):
            net = self.critic if part == "critic" else self.critic_target
            return {f"{part}.{n}": v for n, v in net.named_views().items()}
        if part == "actor_target":
            return {}
        if part == "actor_optim":
            pa = self.actor.num_params

            def named(buf: Tensor) -> dict[str, Tensor]:
                return {**self.actor.named_views(buf[:, :pa]), "log_ent_coef": buf[:, pa:]}

            return saved.moment_views(part, self.actor_optim, named)
        if part == "critic_optim":
            return saved.moment_views(part, self.critic_optim, self.critic.named_views)
        return super().part_views(part)

    def part_integers(self, part: str) -> dict[str, np.ndarray]:
        if part == "actor_optim":
            return {f"{part}.step": self.actor_optim.steps.copy()}
        if part == "critic_optim":
            return {f"{part}.step": self.critic_optim.steps[::2].copy()}
        return super().part_integers(part)

    def load_part_integers(self, part: str, ints: dict[str, np.ndarray]) -> None:
        if part == "actor_optim":
            self.actor_optim.steps[:] = ints[f"{part}.step"]
        elif part == "critic_optim":
            self.critic_optim.steps[:] = np.repeat(ints[f"{part}.step"], 2)
        else:
            super().load_part_integers(part, ints)

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {"replay": self.replay_rngs, "sampling": self.sampling_rngs,
                **{f"noise.{n}": g for n, g in self.noise.generators().items()}}


__all__ = ["SAC", "SACLosses", "squash"]
