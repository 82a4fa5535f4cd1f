"""DDPG, MN-DDPG and TD3 as one learner, batched over K independent agents (model §4.1, §4.2).

Read the one-agent version first: ``agents/reference/td3.py`` (docs/model.md §4.8), which this
learner equals per agent to float32 rounding (tests/test_reference_learners.py).

Follows Stable-Baselines3's td3.py (its DDPG is TD3 with one critic, policy_delay 1 and no
target smoothing); the structural difference is the leading agent dimension K on every tensor.
Agents never interact: each has its own seed, replay rows, noise, Adam state, counters and
possibly its own hyperparameters (learning rates, gamma, tau, noise). Every gradient is that of
one agent's own batch-mean loss, so an agent trained among others follows, bit for bit, the
trajectory it would follow alone (tests/test_learner.py checks this).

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

The parts live next door: hyperparameters ``config.py``, networks ``networks.py``, optimiser
``optim.py``, replay ``replay.py``, noise ``noise.py``, and what a saved learner holds ``state.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents import state as saved
from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.heap import retain_freed_memory
from uavtrack.agents.networks import EnsembleMLP, actor_sizes, critic_sizes, num_params
from uavtrack.agents.noise import Noise, NoNoise, make_noise
from uavtrack.agents.optim import BatchedAdam
from uavtrack.agents.replay import ReplayBuffer
from uavtrack.agents.state import PARTS
from uavtrack.errors import ConfigError


class Losses(NamedTuple):
    """Per-agent losses of one ``update``, float64 (K,), NaN where the agent took no such step."""

    critic_loss: np.ndarray
    """Sum over the (twin) critics of the batch-mean squared TD error, as SB3."""
    actor_loss: np.ndarray
    """-Q1(s, mu(s)), batch mean."""


def td_target(reward: Tensor, terminated: Tensor, next_q: Tensor, gamma: Tensor | float) -> Tensor:
    """y = r + gamma (1 - terminated) Q'(s', a'): no bootstrap through a terminal state.

    A truncated (time-limit) transition has terminated = 0 and is bootstrapped (docs/model.md §3.4).
    """
    return reward + gamma * (1.0 - terminated) * next_q


def _float32(x: np.ndarray) -> np.ndarray:
    """x as a writable float32 array (torch.from_numpy warns on read-only ones)."""
    x = np.asarray(x, dtype=np.float32)
    return x if x.flags.writeable else x.copy()


def _seed_streams(seed: int) -> tuple[torch.Generator, torch.Generator, list[np.random.Generator]]:
    """The five per-agent streams (see the module docstring)."""
    ss = np.random.SeedSequence(int(seed)).spawn(5)
    actor_g = torch.Generator().manual_seed(int(ss[0].generate_state(1, np.uint64)[0]))
    critic_g = torch.Generator().manual_seed(int(ss[1].generate_state(1, np.uint64)[0]))
    return actor_g, critic_g, [np.random.default_rng(s) for s in ss[2:]]


class BatchedLearner:
    """What every learner of K agents shares (ActorCritic here, SAC in sac.py): the checks of
    the configs and seeds, the per-agent random streams, the replay buffer, the counters, and
    the acting / storing / readiness interface the trainer drives.

    configs: one LearnerConfig for all agents or one per agent; the fields in ``shared`` (network
    shapes, batch size, buffer size) must agree. Array arguments have a leading agent dimension
    K = len(seeds); ``active``/``mask`` arguments are (K,) bool arrays, None meaning all agents.
    """

    shared = ("hidden", "batch_size", "buffer_size", "twin_critics", "thin_matmul")
    policy_delay: np.ndarray
    """(K,) critic updates per actor update (set by the subclass)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        configs: LearnerConfig | Sequence[LearnerConfig],
        seeds: Sequence[int],
        device: str | torch.device = "cpu",
    ) -> None:
        seeds = [int(s) for s in seeds]
        k = len(seeds)
        if k < 1:
            raise ValueError("need at least one seed (one per agent)")
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        cfgs = [configs] * k if isinstance(configs, LearnerConfig) else list(configs)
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
        self.streams = [_seed_streams(s) for s in seeds]
        self.buffer = ReplayBuffer(k, cfgs[0].buffer_size, obs_dim, act_dim, device=self.device,
                                   gamma=self.per_agent("gamma"))
        self.replay_rngs = [s[2][1] for s in self.streams]
        self.gamma = torch.tensor(self.per_agent("gamma"), dtype=torch.float32,
                                  device=self.device).view(k, 1, 1)
        self.tau = self.per_agent("tau")
        self.learning_starts = self.per_agent("learning_starts", np.int64)
        self.critic_warmup = self.per_agent("critic_warmup", np.int64)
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
        obs = _float32(obs)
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

    def generators(self) -> dict[str, list[np.random.Generator]]:
        """The numpy streams a resumed run must continue, by name, one per agent."""
        return {"replay": self.replay_rngs,
                **{f"noise.{n}": g for n, g in self.noise.generators().items()}}


class ActorCritic(BatchedLearner):
    """K independent DDPG / MN-DDPG / TD3 agents trained in lockstep with batched tensors.

    configs: one LearnerConfig for all agents or one per agent; network shapes, batch size and
    buffer size must agree (twin critics change shapes: TD3 and DDPG need separate learners).
    All array arguments have a leading agent dimension K = len(seeds); ``active``/``mask``
    arguments are (K,) bool arrays, None meaning all agents.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        configs: LearnerConfig | Sequence[LearnerConfig],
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
        self.noise = _build_noise(cfgs, act_dim, [s[2][0] for s in streams])

        # Per-agent hyperparameters: numpy for masks and counters, (K, 1, 1) / (M, 1) tensors
        # where they enter tensor maths.
        self.policy_delay = per_agent("policy_delay", np.int64)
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
        x = torch.from_numpy(_float32(obs).reshape(self.num_agents, 1, self.obs_dim))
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

    def update(self, active: np.ndarray | None = None) -> Losses:
        """One gradient step for every active agent that is ``ready()`` (SB3's TD3.train)."""
        k, m, n = self.num_agents, self.num_agents * self.copies, self.batch_size
        critic_loss, actor_loss = np.full(k, np.nan), np.full(k, np.nan)
        learn = self._mask(active) & self.ready()
        if not learn.any():
            return Losses(critic_loss, actor_loss)
        self.n_updates += learn
        # The targets follow at every policy step; the actor waits out the critic's warm-up.
        target_step = learn & (self.n_updates % self.policy_delay == 0)
        actor_step = learn & self.actor_step_due()

        b = self.buffer.sample(n, self.replay_rngs, learn)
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
        return Losses(critic_loss, actor_loss)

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


def _build_noise(
    cfgs: Sequence[LearnerConfig], act_dim: int, rngs: Sequence[np.random.Generator]
) -> Noise:
    """Exploration noise for all agents, with per-agent parameters.

    Agents of different noise kinds share one MixedNoise in which the missing component has zero
    scale: an OU part with sigma 0 and mean 0 stays exactly 0, a Gaussian part with variance 0 is
    exactly 0, so each agent gets bit for bit the noise of its own kind (``make_noise`` gives
    every kind the same OU and Gaussian child streams).
    """
    kinds = {str(c.noise) for c in cfgs}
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


__all__ = ["ActorCritic", "BatchedLearner", "Losses", "td_target"]
