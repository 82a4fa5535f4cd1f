"""Exploration noise for K independent agents (docs/model.md §4.2).

Every noise object is batched over K agents and holds **one numpy Generator per agent**, so the
noise of agent k depends only on agent k's generator: changing K, or the other agents' seeds,
never shifts agent k's stream. Samples have shape (K, action_dim), in normalised action units.

All samplers take an optional boolean ``mask`` (K,): agents outside it draw nothing (their
generator and state do not move) and get zero noise. This keeps an agent's stream a function of
its own history only, whatever the other agents do.

``make_noise`` spawns two child generators from each agent's generator (``Generator.spawn``):
child 0 feeds the OU process, child 1 the Gaussian. The OU part of "mixed" is thus the same
sequence as the noise of kind "ou" from the same generator, and changing one component's
parameters never shifts the other's draws.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np

NOISE_KINDS = ("ou", "gaussian", "mixed", "none")

ArrayLike = float | Sequence[float] | np.ndarray


class Noise(Protocol):
    """Exploration noise of K agents, (K, action_dim) per step; what the learner needs of it."""

    num_agents: int
    action_dim: int

    def sample(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Noise for every agent, zero (and no draw) outside ``mask``."""
        ...

    def reset(self, mask: np.ndarray | None = None) -> None:
        """A new episode starts for the masked agents."""
        ...

    def set_episode(self, episode: np.ndarray) -> None:
        """Each agent's episode index (K,) within the training stage (decaying schedules)."""
        ...

    def generators(self) -> dict[str, list[np.random.Generator]]:
        """The noise's random streams by name, one generator per agent (for checkpoints)."""
        ...

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Internal state beyond the generators and the episode index (for checkpoints)."""
        ...

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore what :meth:`state_arrays` returned."""
        ...


def make_rngs(seeds: Sequence[int]) -> list[np.random.Generator]:
    """One independent numpy Generator per seed."""
    return [np.random.default_rng(int(s)) for s in seeds]


def _per_agent(value: ArrayLike, num_agents: int, name: str) -> np.ndarray:
    """Broadcast a scalar or (K,) parameter to a float64 array of shape (K, 1)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(num_agents, float(arr))
    if arr.shape != (num_agents,):
        raise ValueError(f"{name} must be a scalar or have shape ({num_agents},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr[:, None]


def _check_rngs(rngs: Sequence[np.random.Generator], num_agents: int) -> list[np.random.Generator]:
    rngs = list(rngs)
    if len(rngs) != num_agents:
        raise ValueError(f"need one Generator per agent: {num_agents} agents, {len(rngs)} rngs")
    if not all(isinstance(r, np.random.Generator) for r in rngs):
        raise TypeError("rngs must be numpy.random.Generator instances")
    return rngs


def _agents(mask: np.ndarray | None, num_agents: int) -> np.ndarray:
    """Indices of the agents selected by a boolean mask (all when mask is None)."""
    if mask is None:
        return np.arange(num_agents)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (num_agents,):
        raise ValueError(f"mask must have shape ({num_agents},), got {mask.shape}")
    return np.flatnonzero(mask)


def _all_agents(mask: np.ndarray, num_agents: int) -> bool:
    """A (K,) mask that selects every agent (the common case, worth a shortcut)."""
    mask = np.asarray(mask, dtype=bool)
    return mask.shape == (num_agents,) and bool(mask.all())


def _mean_array(mean: ArrayLike, num_agents: int, action_dim: int) -> np.ndarray:
    """OU mean as (K, action_dim) from a scalar, a (K,) per-agent value or a (K, A) array."""
    arr = np.asarray(mean, dtype=np.float64)
    if arr.shape == (num_agents,):
        arr = arr[:, None]
    elif arr.ndim not in (0, 2):
        raise ValueError(
            f"mean must be a scalar, ({num_agents},) or ({num_agents}, {action_dim}), "
            f"got {arr.shape}"
        )
    try:
        arr = np.broadcast_to(arr, (num_agents, action_dim)).copy()
    except ValueError:
        raise ValueError(
            f"mean must be a scalar, ({num_agents},) or ({num_agents}, {action_dim}), "
            f"got {arr.shape}"
        ) from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"mean must be finite, got {arr}")
    return arr


class NoNoise:
    """Zero noise (deterministic exploration)."""

    def __init__(self, num_agents: int, action_dim: int) -> None:
        self.num_agents = num_agents
        self.action_dim = action_dim

    def sample(self, mask: np.ndarray | None = None) -> np.ndarray:
        return np.zeros((self.num_agents, self.action_dim))

    def reset(self, mask: np.ndarray | None = None) -> None:
        pass

    def set_episode(self, episode: np.ndarray) -> None:
        pass

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {}

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {}

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        pass


class OrnsteinUhlenbeckNoise:
    """Discrete OU process n <- n + beta (m - n) + sigma eps, eps ~ N(0, I), per agent.

    beta, sigma and mean may be scalars or (K,) arrays; mean may also be (K, action_dim) (the
    paper's "mean of sampled actions" option is set by the caller through ``mean``).
    Stationary law: mean m, variance sigma^2 / (1 - (1 - beta)^2), lag-1 autocorrelation 1 - beta.
    """

    def __init__(
        self,
        num_agents: int,
        action_dim: int,
        beta: ArrayLike = 0.1,
        sigma: ArrayLike = 0.2,
        mean: ArrayLike = 0.0,
        rngs: Sequence[np.random.Generator] = (),
    ) -> None:
        self.num_agents = num_agents
        self.action_dim = action_dim
        self.rngs = _check_rngs(rngs, num_agents)
        self.beta = _per_agent(beta, num_agents, "beta")
        self.sigma = _per_agent(sigma, num_agents, "sigma")
        if np.any(self.beta <= 0) or np.any(self.beta > 1):
            raise ValueError(f"beta must be in (0, 1], got {self.beta.ravel()}")
        if np.any(self.sigma < 0):
            raise ValueError(f"sigma must be >= 0, got {self.sigma.ravel()}")
        self.mean = _mean_array(mean, num_agents, action_dim)
        self.state = np.zeros((num_agents, action_dim))

    def sample(self, mask: np.ndarray | None = None) -> np.ndarray:
        eps = np.empty((self.num_agents, self.action_dim))
        if mask is None or _all_agents(mask, self.num_agents):  # fast path: every agent steps
            for r, e in zip(self.rngs, eps, strict=True):
                r.standard_normal(out=e)
            n = self.state
            self.state = n + self.beta * (self.mean - n) + self.sigma * eps
            return self.state.copy()
        idx = _agents(mask, self.num_agents)
        out = np.zeros_like(self.state)
        if idx.size:
            for k in idx:
                self.rngs[k].standard_normal(out=eps[k])
            n = self.state[idx]
            self.state[idx] = (
                n + self.beta[idx] * (self.mean[idx] - n) + self.sigma[idx] * eps[idx]
            )
            out[idx] = self.state[idx]
        return out

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Zero the state of the agents whose episode starts (all when mask is None)."""
        self.state[_agents(mask, self.num_agents)] = 0.0

    def set_episode(self, episode: np.ndarray) -> None:
        pass

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {"ou": self.rngs}

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"ou_state": self.state.copy()}

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        if "ou_state" not in arrays:
            raise ValueError("OU noise state: missing array 'ou_state'")
        state = np.asarray(arrays["ou_state"], dtype=np.float64)
        if state.shape != self.state.shape:
            raise ValueError(f"OU noise state: 'ou_state' has shape {state.shape}, expected "
                             f"{self.state.shape}")
        self.state = state.copy()


class GaussianDecayNoise:
    """n ~ N(0, sigma2(e)^2 I) with sigma2(e)^2 = sigma0_sq * exp(-delta * e), per agent.

    e is each agent's episode index within the current training stage (``set_episode``); the
    schedule restarts when the caller sets e back to 0 at a new transfer stage.
    delta = 0 gives constant Gaussian noise (the TD3 default uses that).
    """

    def __init__(
        self,
        num_agents: int,
        action_dim: int,
        sigma0_sq: ArrayLike = 0.5,
        delta: ArrayLike = 0.001,
        rngs: Sequence[np.random.Generator] = (),
    ) -> None:
        self.num_agents = num_agents
        self.action_dim = action_dim
        self.rngs = _check_rngs(rngs, num_agents)
        self.sigma0_sq = _per_agent(sigma0_sq, num_agents, "sigma0_sq")[:, 0]
        self.delta = _per_agent(delta, num_agents, "delta")[:, 0]
        if np.any(self.sigma0_sq < 0):
            raise ValueError(f"sigma0_sq must be >= 0, got {self.sigma0_sq}")
        if np.any(self.delta < 0):
            raise ValueError(f"delta must be >= 0, got {self.delta}")
        self.episode = np.zeros(num_agents, dtype=np.int64)
        self._std = np.sqrt(self.variance())

    def variance(self) -> np.ndarray:
        """sigma2(e)^2 for each agent, shape (K,)."""
        return self.sigma0_sq * np.exp(-self.delta * self.episode)

    def set_episode(self, episode: np.ndarray) -> None:
        episode = np.broadcast_to(np.asarray(episode, dtype=np.int64), (self.num_agents,))
        if np.any(episode < 0):
            raise ValueError(f"episode index must be >= 0, got {episode}")
        self.episode = episode.copy()
        self._std = np.sqrt(self.variance())

    def sample(self, mask: np.ndarray | None = None) -> np.ndarray:
        out = np.zeros((self.num_agents, self.action_dim))
        every = mask is None or _all_agents(mask, self.num_agents)
        for k in range(self.num_agents) if every else _agents(mask, self.num_agents):
            self.rngs[k].standard_normal(out=out[k])
        return out * self._std[:, None]

    def reset(self, mask: np.ndarray | None = None) -> None:
        pass

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {"gaussian": self.rngs}

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {}  # the schedule's only state is the episode index, which the learner counts

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        pass


class MixedNoise:
    """MN-DDPG noise: the sum of an OU process and a decaying Gaussian (docs/model.md §4.2)."""

    def __init__(self, ou: OrnsteinUhlenbeckNoise, gaussian: GaussianDecayNoise) -> None:
        if (ou.num_agents, ou.action_dim) != (gaussian.num_agents, gaussian.action_dim):
            raise ValueError("OU and Gaussian parts must have the same (num_agents, action_dim)")
        self.ou = ou
        self.gaussian = gaussian
        self.num_agents = ou.num_agents
        self.action_dim = ou.action_dim

    def sample(self, mask: np.ndarray | None = None) -> np.ndarray:
        return self.ou.sample(mask) + self.gaussian.sample(mask)

    def reset(self, mask: np.ndarray | None = None) -> None:
        self.ou.reset(mask)

    def set_episode(self, episode: np.ndarray) -> None:
        self.gaussian.set_episode(episode)

    def generators(self) -> dict[str, list[np.random.Generator]]:
        return {**self.ou.generators(), **self.gaussian.generators()}

    def state_arrays(self) -> dict[str, np.ndarray]:
        return self.ou.state_arrays()

    def load_state_arrays(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.ou.load_state_arrays(arrays)


def make_noise(
    kind: str,
    num_agents: int,
    action_dim: int,
    rngs: Sequence[np.random.Generator],
    *,
    ou_beta: ArrayLike = 0.1,
    ou_sigma: ArrayLike = 0.2,
    ou_mean: ArrayLike = 0.0,
    sigma0_sq: ArrayLike = 0.5,
    delta: ArrayLike = 0.001,
) -> Noise:
    """Build noise of ``kind`` in {"ou", "gaussian", "mixed", "none"}.

    Each agent's generator spawns two children, [OU stream, Gaussian stream], whatever the kind,
    so "ou" and the OU part of "mixed" draw the same numbers (see the module docstring).
    """
    if kind not in NOISE_KINDS:
        raise ValueError(f"noise kind must be one of {NOISE_KINDS}, got {kind!r}")
    rngs = _check_rngs(rngs, num_agents)
    children = [r.spawn(2) for r in rngs]
    ou_rngs = [c[0] for c in children]
    g_rngs = [c[1] for c in children]
    if kind == "none":
        return NoNoise(num_agents, action_dim)
    ou = OrnsteinUhlenbeckNoise(num_agents, action_dim, ou_beta, ou_sigma, ou_mean, ou_rngs)
    if kind == "ou":
        return ou
    gaussian = GaussianDecayNoise(num_agents, action_dim, sigma0_sq, delta, g_rngs)
    if kind == "gaussian":
        return gaussian
    return MixedNoise(ou, gaussian)


def noise_scale(noise: Noise) -> np.ndarray:
    """Each agent's exploration scale (K,): its Gaussian standard deviation where it has one,
    else its OU sigma; 0 without noise."""
    k = noise.num_agents
    gaussian = noise.gaussian if isinstance(noise, MixedNoise) else noise
    ou = noise.ou if isinstance(noise, MixedNoise) else noise
    std = (np.sqrt(gaussian.variance()) if isinstance(gaussian, GaussianDecayNoise)
           else np.zeros(k))
    sigma = ou.sigma[:, 0] if isinstance(ou, OrnsteinUhlenbeckNoise) else np.zeros(k)
    return np.where(std > 0, std, sigma)
