"""DDPG, MN-DDPG and TD3 as one learner, batched over K independent agents (model §4.1, §4.2).

Read the one-agent version first: ``agents/reference/td3.py`` (docs/model.md §4.8), which this
learner equals per agent to float32 rounding (tests/agents/test_reference_learners.py).

Follows Stable-Baselines3's td3.py (its DDPG is TD3 with one critic, policy_delay 1 and no
target smoothing); the structural difference is the leading agent dimension K on every tensor.
Agents never interact: each has its own seed, replay rows, noise, Adam state, counters and
possibly its own hyperparameters (learning rates, gamma, tau, noise). Every gradient is that of
one agent's own batch-mean loss, so an agent trained among others follows, bit for bit, the
trajectory it would follow alone (tests/agents/test_learner.py checks this).

Speed: the networks are tiny, so time goes into the number of tensor ops, not arithmetic. Hence
each network and its target share one storage and are evaluated in a single pass, gradients
come from an explicit backward (networks.py) instead of autograd, the optimiser and the soft
update work on flat (K, P) parameter blocks, and Adam keeps its moments out of the subnormal
range, where x86 arithmetic is several times slower (``BatchedAdam``; no weight changes).

Randomness: agent k's seed s_k feeds ``np.random.SeedSequence(s_k).spawn(5)``, one stream per use:
0 actor init (torch.Generator), 1 critic init (torch.Generator), 2 exploration noise (numpy;
``make_noise`` splits it into an OU and a Gaussian child), 3 replay sampling (numpy), 4 TD3 target
policy smoothing (numpy). Agents outside an ``active`` mask draw nothing, so agent k's whole
trajectory is a function of s_k, its config and the transitions it is fed.

Acting: SB3 takes uniform random actions until ``learning_starts``; we follow the paper and act
with policy + noise from the first step.

The parts live next door: what both off-policy learners share ``batched.py``, hyperparameters
``config.py``, networks ``networks.py``, optimiser ``optim.py``, replay ``replay.py``, noise
``noise.py``, losses ``losses.py``, and what a saved learner holds ``state.py``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents import state as saved
from uavtrack.agents.batched import BatchedLearner, build_noise, float32_array
from uavtrack.agents.config import OffPolicyConfig
from uavtrack.agents.losses import OffPolicyLosses
from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes, num_params
from uavtrack.agents.optim import BatchedAdam

Losses = OffPolicyLosses
"""The name of this learner's losses before both off-policy learners shared one type."""


def td_target(reward: Tensor, terminated: Tensor, next_q: Tensor, gamma: Tensor | float) -> Tensor:
    """y = r + gamma (1 - terminated) Q'(s', a'): no bootstrap through a terminal state.

    A truncated (time-limit) transition has terminated = 0 and is bootstrapped (docs/model.md §3.4).
    """
    return reward + gamma * (1.0 - terminated) * next_q


class ActorCritic(BatchedLearner[OffPolicyConfig]):
    """K independent DDPG / MN-DDPG / TD3 agents trained in lockstep with batched tensors.

    configs: one OffPolicyConfig for all agents or one per agent; network shapes, batch size and
    buffer size must agree (twin critics change shapes: TD3 and DDPG need separate learners).
    All array arguments have a leading agent dimension K = len(seeds); ``active``/``mask``
    arguments are (K,) bool arrays, None meaning all agents.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        configs: OffPolicyConfig | Sequence[OffPolicyConfig],
        seeds: Sequence[int],
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(obs_dim, act_dim, configs, seeds, device)
        k, cfgs, streams = self.num_agents, self.configs, self.streams
        c0 = cfgs[0]
        self.copies = 2 if c0.twin_critics else 1
        per_agent = self.per_agent
        # Each network and its target share one (2M, P) storage: rows [:M] online, [M:] target.
        # The `*_pair` ensembles view the whole block and evaluate both in one pass.
        a_sizes = actor_sizes(obs_dim, act_dim, c0.hidden)
        c_sizes = critic_sizes(obs_dim, act_dim, c0.hidden)
        nc, dev = self.copies, self.device
        a_store = torch.zeros(2 * k, num_params(a_sizes), device=dev)
        c_store = torch.zeros(2 * k * nc, num_params(c_sizes), device=dev)
        self.actor = EnsembleMLP.init(
            a_sizes, [s[0] for s in streams], output="tanh", flat=a_store[:k]
        )
        self.critic = EnsembleMLP.init(
            c_sizes, [s[1] for s in streams], copies=nc, flat=c_store[: k * nc]
        )
        self.actor_target = EnsembleMLP(a_sizes, k, output="tanh", flat=a_store[k:])
        self.critic_target = EnsembleMLP(c_sizes, k, copies=nc, flat=c_store[k * nc :])
        self.actor_target.flat.copy_(self.actor.flat)
        self.critic_target.flat.copy_(self.critic.flat)
        self.actor_pair = EnsembleMLP(a_sizes, 2 * k, output="tanh", flat=a_store)
        self.critic_pair = EnsembleMLP(c_sizes, 2 * k, copies=nc, flat=c_store)
        for net in (self.actor, self.critic, self.actor_target, self.critic_target,
                    self.actor_pair, self.critic_pair):
            net.set_thin_matmul(c0.thin_matmul)
        # d(actor loss)/d(Q1) for the batch mean: -1/B everywhere.
        self._dq1 = torch.full((k, c0.batch_size, 1), -1.0 / c0.batch_size, device=dev)
        self.actor_optim = BatchedAdam(self.actor.flat, per_agent("actor_lr"))
        self.critic_optim = BatchedAdam(self.critic.flat, np.repeat(per_agent("critic_lr"), nc))
        self.actor.use_grad_buffer(self.actor_optim.grad)
        self.critic.use_grad_buffer(self.critic_optim.grad)
        self.smoothing_rngs = [s[2][2] for s in streams]
        self.noise = build_noise(cfgs, act_dim, [s[2][0] for s in streams])

        # Per-agent hyperparameters: numpy for masks and counters, (K, 1, 1) / (M, 1) tensors
        # where they enter tensor maths.
        self.policy_delay = per_agent("policy_delay", np.int64)
        self.critic_warmup = per_agent("critic_warmup", np.int64)
        self.target_policy_noise = per_agent("target_policy_noise")
        self.target_noise_clip = per_agent("target_noise_clip")
        # Soft-update weights tau * [actor step] for the actor's K rows then the critic's M rows,
        # written into one buffer that the torch weights view (as in BatchedAdam).
        self._soft_index = np.concatenate([np.arange(k), np.repeat(np.arange(k), nc)])
        self._soft_tau = self.tau[self._soft_index].astype(np.float32)
        self._soft_np = np.zeros((k + k * nc, 1), dtype=np.float32)
        self._soft_cpu = torch.from_numpy(self._soft_np)
        self._soft = self._soft_cpu if dev.type == "cpu" else self._soft_cpu.to(dev)
        self._soft_actor, self._soft_critic = self._soft[:k], self._soft[k:]

    # --- acting -------------------------------------------------------------------------
    def policy(self, obs: Tensor) -> Tensor:
        """Deterministic actions mu(s) (K, B, act_dim) for obs of shape (K, B, obs_dim)."""
        return self.actor(obs)

    def act(
        self, obs: np.ndarray, explore: bool = True, active: np.ndarray | None = None
    ) -> np.ndarray:
        """Actions (K, act_dim) in [-1, 1]: mu(s), plus noise for the active agents if explore."""
        x = torch.from_numpy(float32_array(obs).reshape(self.num_agents, 1, self.obs_dim))
        mu = self.policy(x.to(self.device)).view(self.num_agents, self.act_dim).cpu().numpy()
        if not explore:
            return mu
        noise = self.noise.sample(None if active is None else self._mask(active))
        action = np.add(mu, noise)
        np.maximum(action, -1.0, out=action)  # np.clip, without its Python wrapper
        return np.minimum(action, 1.0, out=action).astype(np.float32)

    # --- learning -----------------------------------------------------------------------
    def target_values(
        self, reward: Tensor, terminated: Tensor, next_obs: Tensor, mask: np.ndarray | None = None
    ) -> Tensor:
        """Critic targets y (K, B, 1) from the target networks (min of twins, TD3 smoothing).

        ``update`` computes the same thing fused with the online pass; this is the readable
        reference (tests compare the two).
        """
        next_act = self._smooth(self.actor_target(next_obs), self._mask(mask))
        next_q = self.critic_target(torch.cat([next_obs, next_act], dim=-1))
        return td_target(reward, terminated, self._min_twins(next_q), self.gamma)

    def _smooth(self, next_act: Tensor, mask: np.ndarray) -> Tensor:
        """TD3 target policy smoothing: clip(mu'(s') + clip(N(0, sigma^2), -c, c), -1, 1)."""
        agents = np.flatnonzero(mask & (self.target_policy_noise > 0))
        if agents.size == 0:
            return next_act
        noise = np.zeros((self.num_agents, self.batch_size, self.act_dim), dtype=np.float32)
        for k in agents:  # each agent draws from its own generator
            eps = self.smoothing_rngs[k].standard_normal((self.batch_size, self.act_dim))
            c = self.target_noise_clip[k]
            noise[k] = np.clip(self.target_policy_noise[k] * eps, -c, c)
        return (next_act + torch.from_numpy(noise).to(self.device)).clamp_(-1.0, 1.0)

    def _min_twins(self, next_q: Tensor) -> Tensor:
        # Clipped double Q: the min over the twin targets.
        return next_q.amin(dim=1) if self.copies > 1 else next_q

    def update(self, active: np.ndarray | None = None) -> OffPolicyLosses:
        """One gradient step for every active agent that is ``ready()`` (SB3's TD3.train)."""
        k, m, n = self.num_agents, self.num_agents * self.copies, self.batch_size
        critic_loss, actor_loss = np.full(k, np.nan), np.full(k, np.nan)
        learn = self._mask(active) & self.ready()
        if not learn.any():
            return OffPolicyLosses(critic_loss, actor_loss)
        self.n_updates += learn
        # The targets follow at every policy step; the actor waits out the critic's warm-up.
        target_step = learn & (self.n_updates % self.policy_delay == 0)
        actor_step = learn & self.actor_step_due()

        b = self.buffer.sample(n, self.replay_rngs, learn, into=self.batch_scratch)
        # One pass of [actor; actor_target] over [s; s'], then one of [critic; critic_target]
        # over [(s, a); (s', mu'(s'))]: the online halves are kept for the backward passes.
        a_out, a_in = self.actor_pair.forward_keep(b.states)
        mu = a_out[:k]
        b.next_action.copy_(self._smooth(a_out[k:], learn))
        c_out, c_in = self.critic_pair.forward_keep(b.critic_input)
        # td_target with the buffer's gamma (1 - terminated), the same float32 product.
        q, y = c_out[:k], b.reward + b.discount * self._min_twins(c_out[k:])

        # Critic: per-agent batch-mean MSE (summed over twins, as SB3). Agents' losses are
        # independent, so each agent's gradient is the one it would get alone.
        diff = q - (y.unsqueeze(1) if self.copies > 1 else y)
        grad, _ = self.critic.backward([h[:m] for h in c_in], q, diff * (2.0 / n))
        self.critic_optim.step(grad, learn if self.copies == 1 else np.repeat(learn, self.copies))
        # The losses are only reported: numpy, in float64, is cheaper than more tensor ops
        # (np.add.reduce / n is what .mean() computes, without its Python-level overhead).
        sq = np.square(diff.cpu().numpy().reshape(k, self.copies, n), dtype=np.float64)
        critic_loss = np.where(learn, (np.add.reduce(sq, axis=2) / n).sum(axis=1), np.nan)

        if actor_step.any():
            # Actor: -Q1(s, mu(s)) with the just-updated critic, whose weights stay fixed here:
            # only dQ1/da flows back, then through the actor.
            # (s, mu(s)) into the batch's (s, a) half, which the critic backward is done with.
            b.action.copy_(mu)
            q1, q1_in = self.critic.forward_keep(b.obs_action, copy=0)
            _, d_mu = self.critic.backward(
                q1_in, q1, self._dq1, weight_grad=False, copy=0,
                input_cols=slice(self.obs_dim, None),
            )
            grad, _ = self.actor.backward([h[:k] for h in a_in], mu, d_mu)
            self.actor_optim.step(grad, actor_step)
            q1_sum = np.add.reduce(q1.cpu().numpy().reshape(k, n), axis=1, dtype=np.float64)
            actor_loss = np.where(actor_step, -(q1_sum / n), np.nan)
        if target_step.any():
            # Soft target update with the policy step (SB3's TD3; every step for DDPG); in the
            # critic's warm-up the actor target moves toward the held actor.
            np.multiply(self._soft_tau, target_step[self._soft_index], out=self._soft_np[:, 0])
            if self._soft is not self._soft_cpu:
                self._soft.copy_(self._soft_cpu)
            self.actor_target.flat.lerp_(self.actor.flat, self._soft_actor)
            self.critic_target.flat.lerp_(self.critic.flat, self._soft_critic)
        return OffPolicyLosses(critic_loss, actor_loss)

    # --- saved state (what it holds: agents/state.py) ------------------------------------
    def _optimizer(self, part: str) -> tuple[BatchedAdam, EnsembleMLP, int]:
        """The optimiser of a part, its network and its rows per agent (twins share a step
        count)."""
        if part == "actor_optim":
            return self.actor_optim, self.actor, 1
        return self.critic_optim, self.critic, self.copies

    def part_views(self, part: str) -> dict[str, Tensor]:
        nets = {"actor": self.actor, "critic": self.critic,
                "actor_target": self.actor_target, "critic_target": self.critic_target}
        if part in nets:
            return {f"{part}.{n}": v for n, v in nets[part].named_views().items()}
        if part in saved.OPTIM_PARTS:
            opt, net, _ = self._optimizer(part)
            return saved.moment_views(part, opt, net.named_views)
        return super().part_views(part)

    def part_integers(self, part: str) -> dict[str, np.ndarray]:
        if part in saved.OPTIM_PARTS:
            opt, _, copies = self._optimizer(part)
            return {f"{part}.step": opt.steps[::copies].copy()}
        return super().part_integers(part)

    def load_part_integers(self, part: str, ints: dict[str, np.ndarray]) -> None:
        if part in saved.OPTIM_PARTS:
            opt, _, copies = self._optimizer(part)
            opt.steps[:] = np.repeat(ints[f"{part}.step"], copies)
        else:
            super().load_part_integers(part, ints)

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {"replay": self.replay_rngs, "smoothing": self.smoothing_rngs,
                **{f"noise.{n}": g for n, g in self.noise.generators().items()}}


__all__ = ["ActorCritic", "BatchedLearner", "Losses", "td_target"]
