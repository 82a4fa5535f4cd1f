"""DDPG, MN-DDPG and TD3 as one learner, batched over K independent agents (SPEC 4.1, 4.2).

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
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents.networks import (
    EnsembleMLP,
    actor_sizes,
    check_shapes,
    critic_sizes,
    num_params,
)
from uavtrack.agents.noise import (
    NOISE_KINDS,
    GaussianDecayNoise,
    MixedNoise,
    Noise,
    OrnsteinUhlenbeckNoise,
    make_noise,
)
from uavtrack.agents.replay import ReplayBuffer

ALGOS = ("ddpg", "mn-ddpg", "td3")

# Values of the config fields left as None, per algorithm. [P] paper, [R] our reconstruction.
# - ddpg: OU noise only, the classic DDPG choice [R]; the Gaussian values are the paper's, used if
#   noise is switched to "gaussian"/"mixed".
# - mn-ddpg: OU + decaying Gaussian, sigma2(0)^2 = 0.5, delta = 0.001 [P].
# - td3: twin critics, policy delay 2, target smoothing 0.2 clipped at 0.5 (Fujimoto et al., SB3
#   defaults) and constant Gaussian exploration with std 0.1 (sigma0_sq 0.01, delta 0, the
#   usual SB3 setup) [R].
ALGO_DEFAULTS: dict[str, dict[str, Any]] = {
    "ddpg": dict(noise="ou", gauss_sigma0_sq=0.5, gauss_delta=0.001, twin_critics=False,
                 policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0),
    "mn-ddpg": dict(noise="mixed", gauss_sigma0_sq=0.5, gauss_delta=0.001, twin_critics=False,
                    policy_delay=1, target_policy_noise=0.0, target_noise_clip=0.0),
    "td3": dict(noise="gaussian", gauss_sigma0_sq=0.01, gauss_delta=0.0, twin_critics=True,
                policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5),
}

# State parts: the networks (what transfer learning carries over), the Adam state, and the
# per-agent counters (transitions stored, updates, episode index) needed to resume a run.
PARTS = ("actor", "critic", "actor_target", "critic_target")
OPTIM_PARTS = ("actor_optim", "critic_optim")
COUNTERS = ("n_observed", "n_updates", "episode")
ALL_PARTS = (*PARTS, *OPTIM_PARTS, "counters")


@dataclass(frozen=True)
class LearnerConfig:
    """Hyperparameters of one agent. Fields left None take ``ALGO_DEFAULTS[algo]``.

    The defaults are resolved in ``__post_init__``, so ``dataclasses.replace(cfg, algo="td3")``
    keeps the resolved values of the old algo: build a new config to change the algorithm.
    Defaults [R] unless noted: lr, gamma, tau, batch, buffer, learning_starts (SPEC 4.1);
    networks 64-64 [P]; OU beta 0.1, sigma 0.2 [P], mean 0 [R].
    """

    algo: str = "mn-ddpg"
    hidden: tuple[int, ...] = (64, 64)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 128
    buffer_size: int = 100_000
    learning_starts: int = 2000  # updates once the buffer holds more than this (as SB3)
    start_when_full: bool = False  # the paper's option: updates start once the buffer is full
    noise: str | None = None  # "ou" | "gaussian" | "mixed" | "none"
    ou_beta: float = 0.1
    ou_sigma: float = 0.2
    ou_mean: float = 0.0
    gauss_sigma0_sq: float | None = None
    gauss_delta: float | None = None
    twin_critics: bool | None = None
    policy_delay: int | None = None
    target_policy_noise: float | None = None
    target_noise_clip: float | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            _fail("algo", f"one of {ALGOS}", self.algo)
        for name, value in ALGO_DEFAULTS[self.algo].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        hidden = self.hidden
        if isinstance(hidden, list):
            hidden = tuple(hidden)
            object.__setattr__(self, "hidden", hidden)
        if (
            not isinstance(hidden, tuple)
            or not hidden
            or not all(_is_int(h) and h >= 1 for h in hidden)
        ):
            _fail("hidden", "a non-empty tuple of positive ints", hidden)
        _check(self, "actor_lr", lambda v: v > 0, "> 0")
        _check(self, "critic_lr", lambda v: v > 0, "> 0")
        _check(self, "gamma", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "tau", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "batch_size", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "buffer_size", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "learning_starts", lambda v: v >= 0, ">= 0", integer=True)
        if not isinstance(self.start_when_full, bool):
            _fail("start_when_full", "a bool", self.start_when_full)
        if self.noise not in NOISE_KINDS:
            _fail("noise", f"one of {NOISE_KINDS}", self.noise)
        _check(self, "ou_beta", lambda v: 0 < v <= 1, "in (0, 1]")
        _check(self, "ou_sigma", lambda v: v >= 0, ">= 0")
        _check(self, "ou_mean", lambda v: True, "finite")
        _check(self, "gauss_sigma0_sq", lambda v: v >= 0, ">= 0")
        _check(self, "gauss_delta", lambda v: v >= 0, ">= 0")
        if not isinstance(self.twin_critics, bool):
            _fail("twin_critics", "a bool", self.twin_critics)
        _check(self, "policy_delay", lambda v: v >= 1, ">= 1", integer=True)
        _check(self, "target_policy_noise", lambda v: v >= 0, ">= 0")
        _check(self, "target_noise_clip", lambda v: v >= 0, ">= 0")


def _fail(name: str, what: str, value: object) -> None:
    raise ValueError(f"LearnerConfig.{name} must be {what}, got {value!r}")


def _is_int(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def _check(cfg: LearnerConfig, name: str, ok: Any, what: str, integer: bool = False) -> None:
    v = getattr(cfg, name)
    kind_ok = _is_int(v) if integer else (_is_int(v) or isinstance(v, float | np.floating))
    if not kind_ok or not math.isfinite(v) or not ok(v):
        _fail(name, ("an int " if integer else "") + what, v)


def td_target(reward: Tensor, terminated: Tensor, next_q: Tensor, gamma: Tensor | float) -> Tensor:
    """y = r + gamma (1 - terminated) Q'(s', a'): no bootstrap through a terminal state.

    A truncated (time-limit) transition has terminated = 0 and is bootstrapped (SPEC 3.4).
    """
    return reward + gamma * (1.0 - terminated) * next_q


_LARGEST_SUBNORMAL = float(np.nextafter(np.finfo(np.float32).smallest_normal, 0, dtype=np.float32))


@functools.lru_cache(maxsize=4)
def _adam_table(beta1: float, beta2: float, eps: float, size: int = 1 << 15) -> np.ndarray:
    """Adam's per-step scalars by step count t, as rows (float64).

    Row t >= 1: [1 - b1, 1 - b2, eps sqrt(bc2), -sqrt(bc2) / bc1], bc_i = 1 - b_i^t; row 0 (no
    step) is [0, 0, eps, 0], an exact no-op. Beyond ``size`` the rows no longer change in float32.
    """
    t = np.arange(size, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        bc1, bc2 = 1.0 - beta1**t, 1.0 - beta2**t
        table = np.stack(
            [np.full(size, 1.0 - beta1), np.full(size, 1.0 - beta2), eps * np.sqrt(bc2),
             -np.sqrt(bc2) / bc1],
            axis=1,
        )
    table[0] = [0.0, 0.0, eps, 0.0]
    saturated = np.array([1.0 - beta1, 1.0 - beta2, eps, -1.0], dtype=np.float32)
    assert np.array_equal(table[-1].astype(np.float32), saturated), "Adam table too short"
    return table


class BatchedAdam:
    """Adam on a flat (M, P) parameter tensor: one learning rate and one step count per member.

    torch.optim.Adam cannot do this: its lr and step count belong to a parameter group, shared by
    all K agents stacked in one tensor, and it cannot leave some rows untouched. Here a member
    outside the mask keeps its parameters, moments and step count bit for bit (its update
    weights are exact zeros). Arithmetic: PyTorch's Adam (betas (0.9, 0.999), eps 1e-8, no
    weight decay, no amsgrad), with the bias corrections folded into two per-member scalars:
    p -= lr sqrt(bc2)/bc1 * m / (sqrt(v) + eps sqrt(bc2)), equal to torch's
    p -= lr/bc1 * m / (sqrt(v)/sqrt(bc2) + eps) up to rounding.

    Subnormal moments are set to zero after every step (as flush-to-zero hardware would). The
    moments of a unit whose gradient is exactly zero (a dead ReLU) decay geometrically into the
    subnormal range, where x86 arithmetic takes a microcode assist per element, ~6x slower per
    op: a fifth of the critic's moments sat there at the end of the curriculum. A subnormal
    m moves a weight by less than 1e-28 (lr <= 1), far below a float32 ulp of any weight, so
    the weights do not change: trained weights were bit for bit the same with and without the
    flush (tests/test_learner.py, and the shipped curriculum retrained).
    """

    def __init__(
        self,
        params: Tensor,
        lr: np.ndarray,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.params = params
        self.lr = np.broadcast_to(np.asarray(lr, dtype=np.float64), (params.shape[0],)).copy()
        self.beta1, self.beta2 = betas
        self.eps = eps
        # m and v in one (2, M, P) block and g, g^2 in another, so that one lerp updates both
        # moments and one op flushes both. ``grad`` is where a backward pass may write the
        # gradient directly (EnsembleMLP.use_grad_buffer), sparing step() a copy.
        self._moments = torch.zeros((2, *params.shape), device=params.device)
        self.exp_avg, self.exp_avg_sq = self._moments.unbind(0)
        self._work = torch.empty_like(self._moments)
        self.grad = self._work[0]
        m = params.shape[0]
        self.steps = np.zeros(m, dtype=np.int64)
        # Per-step scalars: a (4, T, 1) table lookup times (4, M, 1) constants (lr on the step
        # size) written into one (4, M, 1) buffer that the torch coefficients view (and copy,
        # off the CPU), so a step costs a few numpy calls and no tensor creation.
        self._table = np.ascontiguousarray(_adam_table(self.beta1, self.beta2, eps).T[..., None])
        self._scale = np.ones((4, m, 1))
        self._scale[3, :, 0] = self.lr
        self._row = np.zeros(m, dtype=np.int64)
        self._coef = np.zeros((4, m, 1), dtype=np.float32)
        self._coef_cpu = torch.from_numpy(self._coef)
        on_cpu = params.device.type == "cpu"
        self._coef_dev = self._coef_cpu if on_cpu else self._coef_cpu.to(params.device)
        self._weights = self._coef_dev[:2]  # (2, M, 1): the lerp weights of m and v
        self._eps, self._step = self._coef_dev[2], self._coef_dev[3]

    def step(self, grad: Tensor, mask: np.ndarray) -> None:
        """Apply one Adam step to the members in ``mask`` (M,) using ``grad`` (M, P) (best
        ``self.grad`` itself, filled in place)."""
        self.steps += mask
        np.minimum(self.steps, self._table.shape[1] - 1, out=self._row)
        self._row *= mask  # row 0: no update
        np.multiply(self._table[:, self._row], self._scale, out=self._coef)
        if self._coef_dev is not self._coef_cpu:
            self._coef_dev.copy_(self._coef_cpu)
        work = self._work
        if grad is not self.grad:
            self.grad.copy_(grad)
        torch.mul(work[0], work[0], out=work[1])
        # m <- m + (1 - b1)(g - m), v <- v + (1 - b2)(g^2 - v): exact no-ops where the weight is 0.
        self._moments.lerp_(work, self._weights)
        torch.ops.aten.hardshrink.out(self._moments, _LARGEST_SUBNORMAL, out=self._moments)
        # sqrt(v + 1e-32), not sqrt(v): torch's CPU sqrt is ~20x slower on exact zeros (v of
        # dead units); 1e-32 vanishes in v or in eps sqrt(bc2) ~ 1e-8, so the step is unchanged.
        tmp = work[1]  # g^2 is spent: scratch for the elementwise chain
        torch.add(self.exp_avg_sq, 1e-32, out=tmp).sqrt_().add_(self._eps)
        self.params.addcmul_(torch.div(self.exp_avg, tmp, out=tmp), self._step)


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


class ActorCritic:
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
        seeds = [int(s) for s in seeds]
        k = len(seeds)
        if k < 1:
            raise ValueError("need at least one seed (one per agent)")
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        cfgs = [configs] * k if isinstance(configs, LearnerConfig) else list(configs)
        if len(cfgs) != k:
            raise ValueError(f"got {len(cfgs)} configs for {k} seeds: pass one or one per seed")
        for name in ("hidden", "batch_size", "buffer_size", "twin_critics"):
            values = [getattr(c, name) for c in cfgs]
            bad = next((i for i, v in enumerate(values) if v != values[0]), None)
            if bad is not None:
                hint = " (TD3 and DDPG need separate learners)" if name == "twin_critics" else ""
                raise ValueError(
                    f"all agents must share LearnerConfig.{name}{hint}: agent 0 has "
                    f"{values[0]!r}, agent {bad} has {values[bad]!r}"
                )
        self.obs_dim, self.act_dim, self.num_agents = obs_dim, act_dim, k
        self.configs, self.seeds = cfgs, seeds
        self.device = torch.device(device)
        c0 = cfgs[0]
        self.batch_size = c0.batch_size
        self.copies = 2 if c0.twin_critics else 1

        def per_agent(name: str, dtype: Any = np.float64) -> np.ndarray:
            return np.array([getattr(c, name) for c in cfgs], dtype=dtype)

        streams = [_seed_streams(s) for s in seeds]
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
        # d(actor loss)/d(Q1) for the batch mean: -1/B everywhere.
        self._dq1 = torch.full((k, c0.batch_size, 1), -1.0 / c0.batch_size, device=dev)
        self.actor_optim = BatchedAdam(self.actor.flat, per_agent("actor_lr"))
        self.critic_optim = BatchedAdam(self.critic.flat, np.repeat(per_agent("critic_lr"), nc))
        self.actor.use_grad_buffer(self.actor_optim.grad)
        self.critic.use_grad_buffer(self.critic_optim.grad)
        self.buffer = ReplayBuffer(k, c0.buffer_size, obs_dim, act_dim, device=self.device,
                                   gamma=per_agent("gamma"))
        self.replay_rngs = [s[2][1] for s in streams]
        self.smoothing_rngs = [s[2][2] for s in streams]
        self.noise = _build_noise(cfgs, act_dim, [s[2][0] for s in streams])

        # Per-agent hyperparameters: numpy for masks and counters, (K, 1, 1) / (M, 1) tensors
        # where they enter tensor maths.
        self.gamma = torch.tensor(per_agent("gamma"), dtype=torch.float32,
                                  device=self.device).view(k, 1, 1)
        self.tau = per_agent("tau")
        self.learning_starts = per_agent("learning_starts", np.int64)
        self.start_when_full = per_agent("start_when_full", bool)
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
        # Counters: transitions stored, critic updates, episodes started (-1: none yet).
        self.n_observed = np.zeros(k, dtype=np.int64)
        self.n_updates = np.zeros(k, dtype=np.int64)
        self.episode = np.full(k, -1, dtype=np.int64)

    # --- acting -------------------------------------------------------------------------
    def _mask(self, mask: np.ndarray | None) -> np.ndarray:
        if mask is None:
            return np.ones(self.num_agents, dtype=bool)
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.num_agents,):
            raise ValueError(f"mask must have shape ({self.num_agents},), got {mask.shape}")
        return mask

    def policy(self, obs: Tensor) -> Tensor:
        """Deterministic actions mu(s) (K, B, act_dim) for obs of shape (K, B, obs_dim)."""
        return self.actor(obs)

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

    def update(self, active: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One gradient step for every active agent that is ``ready()`` (SB3's TD3.train).

        Returns per-agent ``critic_loss`` (sum over twin critics of the MSE, as SB3) and
        ``actor_loss`` (-Q1(s, mu(s)) batch mean), float64 arrays (K,), NaN where the agent did
        not take that step.
        """
        k, m, n = self.num_agents, self.num_agents * self.copies, self.batch_size
        out = {"critic_loss": np.full(k, np.nan), "actor_loss": np.full(k, np.nan)}
        learn = self._mask(active) & self.ready()
        if not learn.any():
            return out
        self.n_updates += learn
        actor_step = learn & (self.n_updates % self.policy_delay == 0)

        b = self.buffer.sample(n, self.replay_rngs, learn)
        # One pass of [actor; actor_target] over [s; s'], then one of [critic; critic_target]
        # over [(s, a); (s', mu'(s'))]: the online halves are kept for the backward passes.
        a_out, a_in = self.actor_pair.forward_keep(b["states"])
        mu = a_out[:k]
        b["next_action"].copy_(self._smooth(a_out[k:], learn))
        c_out, c_in = self.critic_pair.forward_keep(b["critic_input"])
        # td_target with the buffer's gamma (1 - terminated), the same float32 product.
        q, y = c_out[:k], b["reward"] + b["discount"] * self._min_twins(c_out[k:])

        # Critic: per-agent batch-mean MSE (summed over twins, as SB3). Agents' losses are
        # independent, so each agent's gradient is the one it would get alone.
        diff = q - (y.unsqueeze(1) if self.copies > 1 else y)
        grad, _ = self.critic.backward([h[:m] for h in c_in], q, diff * (2.0 / n))
        self.critic_optim.step(grad, learn if self.copies == 1 else np.repeat(learn, self.copies))
        # The losses are only reported: numpy, in float64, is cheaper than more tensor ops
        # (np.add.reduce / n is what .mean() computes, without its Python-level overhead).
        sq = np.square(diff.cpu().numpy().reshape(k, self.copies, n), dtype=np.float64)
        out["critic_loss"] = np.where(learn, (np.add.reduce(sq, axis=2) / n).sum(axis=1), np.nan)

        if actor_step.any():
            # Actor: -Q1(s, mu(s)) with the just-updated critic, whose weights stay fixed here:
            # only dQ1/da flows back, then through the actor.
            # (s, mu(s)) into the batch's (s, a) half, which the critic backward is done with.
            b["action"].copy_(mu)
            q1, q1_in = self.critic.forward_keep(b["obs_action"], copy=0)
            _, d_mu = self.critic.backward(
                q1_in, q1, self._dq1, weight_grad=False, copy=0,
                input_cols=slice(self.obs_dim, None),
            )
            grad, _ = self.actor.backward([h[:k] for h in a_in], mu, d_mu)
            self.actor_optim.step(grad, actor_step)
            q1_sum = np.add.reduce(q1.cpu().numpy().reshape(k, n), axis=1, dtype=np.float64)
            out["actor_loss"] = np.where(actor_step, -(q1_sum / n), np.nan)
            # Soft target update with the actor step (SB3's TD3; every step for DDPG).
            np.multiply(self._soft_tau, actor_step[self._soft_index], out=self._soft_np[:, 0])
            if self._soft is not self._soft_cpu:
                self._soft.copy_(self._soft_cpu)
            self.actor_target.flat.lerp_(self.actor.flat, self._soft_actor)
            self.critic_target.flat.lerp_(self.critic.flat, self._soft_critic)
        return out

    # --- checkpoints ----------------------------------------------------------------------
    def _named(self, part: str) -> dict[str, Tensor]:
        """name -> live view (K leading) for one part of the state."""
        nets = {"actor": self.actor, "critic": self.critic,
                "actor_target": self.actor_target, "critic_target": self.critic_target}
        if part in nets:
            return {f"{part}.{n}": v for n, v in nets[part].named_views().items()}
        if part in OPTIM_PARTS:
            net, opt = (self.actor, self.actor_optim) if part == "actor_optim" else (
                self.critic, self.critic_optim)
            out = {}
            for moment, buf in (("exp_avg", opt.exp_avg), ("exp_avg_sq", opt.exp_avg_sq)):
                out.update({f"{part}.{moment}.{n}": v for n, v in net.named_views(buf).items()})
            return out
        if part == "counters":
            return {}
        raise ValueError(f"unknown state part {part!r}; expected one of {ALL_PARTS}")

    def _integers(self, part: str) -> dict[str, np.ndarray]:
        """name -> (K,) int64 array of the part's counters (copies)."""
        if part == "counters":
            return {f"counters.{n}": getattr(self, n).copy() for n in COUNTERS}
        if part in OPTIM_PARTS:  # Adam step counts, one per agent (twin critics share theirs)
            opt, copies = ((self.actor_optim, 1) if part == "actor_optim"
                           else (self.critic_optim, self.copies))
            return {f"{part}.step": opt.steps[::copies].copy()}
        return {}

    def state_dict(self, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
        """Flat name -> tensor, contiguous CPU copies ready for safetensors.

        parts: any of ALL_PARTS. Networks give "actor.l0.weight" (K, in, out), ... (twin critics
        "critic.q0.l0.weight", ...); optimiser parts give the Adam moments
        "actor_optim.exp_avg.l0.weight", ... and "actor_optim.step" (K,); "counters" gives
        "counters.n_observed", "counters.n_updates", "counters.episode" (K,), int64.
        """
        state = {}
        for part in parts:
            for n, v in self._named(part).items():
                state[n] = v.cpu().clone(memory_format=torch.contiguous_format)
            state.update({n: torch.from_numpy(a) for n, a in self._integers(part).items()})
        return state

    def load_state_dict(self, state: Mapping[str, Tensor], parts: Sequence[str] = PARTS) -> None:
        """Load the given parts from ``state`` (other keys are ignored).

        Names and shapes are checked first; nothing is written unless every part fits.
        """
        plan = []
        for part in parts:
            target = self._named(part)
            expected = {n: tuple(v.shape) for n, v in target.items()}
            expected.update({n: (self.num_agents,) for n in self._integers(part)})
            given = {n: t for n, t in state.items() if n.startswith(part + ".")}
            check_shapes(expected, given, f"ActorCritic.load_state_dict(part {part!r})")
            plan.append((part, target))
        for part, target in plan:
            for n, view in target.items():
                view.copy_(torch.as_tensor(state[n]).to(view.device, view.dtype))
            ints = {n: np.asarray(torch.as_tensor(state[n]).cpu(), np.int64)
                    for n in self._integers(part)}
            if part == "counters":
                for n in COUNTERS:
                    getattr(self, n)[:] = ints[f"counters.{n}"]
                self.noise.set_episode(np.maximum(self.episode, 0))
            elif part in OPTIM_PARTS:
                opt, copies = ((self.actor_optim, 1) if part == "actor_optim"
                               else (self.critic_optim, self.copies))
                opt.steps[:] = np.repeat(ints[f"{part}.step"], copies)

    def _noise_parts(self) -> list[tuple[str, Any]]:
        noise = self.noise
        if isinstance(noise, MixedNoise):
            return [("ou", noise.ou), ("gaussian", noise.gaussian)]
        if isinstance(noise, OrnsteinUhlenbeckNoise):
            return [("ou", noise)]
        if isinstance(noise, GaussianDecayNoise):
            return [("gaussian", noise)]
        return []

    def _generators(self) -> dict[str, list[np.random.Generator]]:
        gens = {"replay": self.replay_rngs, "smoothing": self.smoothing_rngs}
        gens.update({f"noise.{name}": part.rngs for name, part in self._noise_parts()})
        return gens

    def training_state(self) -> tuple[dict[str, np.ndarray], dict[str, list[dict[str, Any]]]]:
        """What ``state_dict(ALL_PARTS)`` lacks to continue a run exactly.

        Returns (numpy arrays: the replay buffer "replay.*", the counters "counters.*" and the
        OU state "noise.ou_state"; JSON-able states of every generator, by stream, one per
        agent). Restore with ``load_training_state``.
        """
        arrays = {f"replay.{n}": a for n, a in self.buffer.state_dict().items()}
        arrays.update(self._integers("counters"))
        for name, part in self._noise_parts():
            if name == "ou":
                arrays["noise.ou_state"] = part.state.copy()
        rngs = {name: [g.bit_generator.state for g in gens]
                for name, gens in self._generators().items()}
        return arrays, rngs

    def load_training_state(
        self, arrays: Mapping[str, np.ndarray], rngs: Mapping[str, Sequence[Mapping[str, Any]]]
    ) -> None:
        """Restore what ``training_state`` returned (ValueError if anything is missing)."""
        what = "ActorCritic.load_training_state"
        self.buffer.load_state_dict(
            {n.removeprefix("replay."): a for n, a in arrays.items() if n.startswith("replay.")}
        )
        counters = {n: a for n, a in arrays.items() if n.startswith("counters.")}
        check_shapes({n: (self.num_agents,) for n in self._integers("counters")}, counters, what)
        self.load_state_dict({n: torch.as_tensor(np.asarray(a)) for n, a in counters.items()},
                             ["counters"])
        for name, part in self._noise_parts():
            if name == "ou":
                check_shapes({"noise.ou_state": part.state.shape},
                             {k: arrays[k] for k in ("noise.ou_state",) if k in arrays}, what)
                part.state = np.array(arrays["noise.ou_state"], dtype=np.float64)
        gens = self._generators()
        if set(rngs) != set(gens):
            raise ValueError(f"{what}: generator streams {sorted(rngs)}, expected {sorted(gens)}")
        for name, states in rngs.items():
            if len(states) != self.num_agents:
                raise ValueError(f"{what}: {len(states)} {name!r} generator states for "
                                 f"{self.num_agents} agents")
            for g, st in zip(gens[name], states, strict=True):
                g.bit_generator.state = dict(st)

    def agent_state(self, k: int, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
        """Agent k's state as a K=1 dict (same names, leading dimension 1)."""
        if not 0 <= k < self.num_agents:
            raise IndexError(f"agent {k} out of range for {self.num_agents} agents")
        return {n: t[k : k + 1].clone() for n, t in self.state_dict(parts).items()}

    @classmethod
    def from_agent_states(
        cls,
        obs_dim: int,
        act_dim: int,
        configs: LearnerConfig | Sequence[LearnerConfig],
        seeds: Sequence[int],
        states: Sequence[Mapping[str, Tensor]],
        parts: Sequence[str] = PARTS,
        device: str | torch.device = "cpu",
    ) -> ActorCritic:
        """A learner whose agent k starts from ``states[k]`` (e.g. transfer from N1 to N2)."""
        learner = cls(obs_dim, act_dim, configs, seeds, device=device)
        learner.load_state_dict(stack_agent_states(states), parts)
        return learner


def stack_agent_states(states: Sequence[Mapping[str, Tensor]]) -> dict[str, Tensor]:
    """Concatenate per-agent state dicts (each with leading dimension K_i) along agents."""
    if not states:
        raise ValueError("stack_agent_states needs at least one state dict")
    names = list(states[0])
    for i, s in enumerate(states):
        if set(s) != set(names):
            diff = sorted(set(s) ^ set(names))
            raise ValueError(f"state {i} and state 0 hold different tensors: {diff}")
    return {n: torch.cat([torch.as_tensor(s[n]) for s in states]) for n in names}


def _build_noise(
    cfgs: Sequence[LearnerConfig], act_dim: int, rngs: Sequence[np.random.Generator]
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


__all__ = [
    "ALGOS",
    "ALL_PARTS",
    "ALGO_DEFAULTS",
    "OPTIM_PARTS",
    "PARTS",
    "ActorCritic",
    "BatchedAdam",
    "LearnerConfig",
    "stack_agent_states",
    "td_target",
]
