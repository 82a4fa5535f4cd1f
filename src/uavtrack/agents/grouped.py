"""K agents as consecutive groups of smaller batched learners: the same run, other products.

A batched learner of K agents (``ActorCritic``, ``SAC``) does one set of (K, B, .) products per
update. Where K agents in one set stop paying on a CPU (train/grouping.py measures where),
``GroupedLearner`` holds the same K agents as groups of at most G, one learner each, and runs
the groups one after another inside every call: the worlds, the evaluation and the run's
files stay those of one run of K agents.

Nothing an agent computes changes: agent k's trajectory is a function of its seed, its config
and the transitions it is fed, whatever agents share its learner (actor_critic.py), so each
group's agents follow bit for bit the run they would follow in one learner of K (tests
test_grouping.py). What the learner saves is the same too: every saved tensor and array has
the agent dimension first, and the groups' are concatenated in agent order, so a checkpoint
or policy file of a grouped run is the file of the ungrouped one (and either resumes the other).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents.config import ReplayConfig
from uavtrack.agents.learners import Learner, make_learner
from uavtrack.agents.losses import OffPolicyLosses
from uavtrack.agents.networks import check_shapes
from uavtrack.agents.state import (
    COUNTERS,
    PARTS,
    LearnerState,
    learner_state,
    load_learner_state,
)


def group_bounds(k: int, size: int) -> list[tuple[int, int]]:
    """Agents [a, b) of each group: ceil(k / size) consecutive groups of near-equal size (each
    at most ``size``), in agent order."""
    if k < 1 or size < 1:
        raise ValueError(f"need k >= 1 and size >= 1, got {k}, {size}")
    n = -(-k // size)
    edges = [i * k // n for i in range(n + 1)]
    return list(zip(edges[:-1], edges[1:], strict=True))


class GroupedBuffer:
    """The replay buffers of a :class:`GroupedLearner`'s groups, saved and loaded as one."""

    def __init__(self, learner: GroupedLearner) -> None:
        self._learner = learner

    @property
    def capacity(self) -> int:
        return self._learner.groups[0].buffer.capacity

    @property
    def size(self) -> np.ndarray:
        return np.concatenate([g.buffer.size for g in self._learner.groups])

    @property
    def full(self) -> np.ndarray:
        return np.concatenate([g.buffer.full for g in self._learner.groups])

    def state_dict(self) -> dict[str, np.ndarray]:
        return _concat([g.buffer.state_dict() for g in self._learner.groups])

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        for g, part in zip(self._learner.groups, self._learner.split_arrays(state), strict=True):
            g.buffer.load_state_dict(part)

    def load_newest(self, state: Mapping[str, np.ndarray]) -> None:
        for g, part in zip(self._learner.groups, self._learner.split_arrays(state), strict=True):
            g.buffer.load_newest(part)


class GroupedLearner:
    """K off-policy agents (one learner's configs and seeds) trained as groups of at most
    ``group_size`` agents: the interface of ``ActorCritic`` / ``SAC`` that the trainer, the
    evaluation, the checkpoints and transfer use, with (K, ...) arguments and results."""

    def __init__(self, obs_dim: int, act_dim: int,
                 configs: ReplayConfig | Sequence[ReplayConfig], seeds: Sequence[int],
                 group_size: int, device: str | torch.device = "cpu") -> None:
        seeds = [int(s) for s in seeds]
        k = len(seeds)
        cfgs = [configs] * k if isinstance(configs, ReplayConfig) else list(configs)
        if len(cfgs) != k:
            raise ValueError(f"got {len(cfgs)} configs for {k} seeds: pass one or one per seed")
        self.bounds = group_bounds(k, group_size)
        self.groups: list[Learner] = [make_learner(obs_dim, act_dim, cfgs[a:b], seeds[a:b],
                                                   device=device) for a, b in self.bounds]
        first = self.groups[0]
        self.obs_dim, self.act_dim, self.num_agents = obs_dim, act_dim, k
        self.configs, self.seeds = cfgs, seeds
        self.device, self.batch_size = first.device, first.batch_size
        self.buffer = GroupedBuffer(self)

    # --- splitting and joining (K, ...) arrays ------------------------------------------
    def split(self, x: Any) -> list[Any]:
        """A (K, ...) array (or None, or a scalar: every group gets it) per group."""
        if x is None or np.ndim(x) == 0:
            return [x] * len(self.groups)
        if np.shape(x)[0] != self.num_agents:
            raise ValueError(f"expected a leading agent dimension {self.num_agents}, got shape "
                             f"{np.shape(x)}")
        return [x[a:b] for a, b in self.bounds]

    def split_arrays(self, arrays: Mapping[str, Any]) -> list[dict[str, Any]]:
        """A dict of (K, ...) arrays or tensors as one dict per group."""
        out: list[dict[str, Any]] = [{} for _ in self.groups]
        for name, value in arrays.items():
            for part, piece in zip(out, self.split(value), strict=True):
                part[name] = piece
        return out

    def _join(self, fn: str, *args: Any) -> np.ndarray:
        return np.concatenate([getattr(g, fn)(*args) for g in self.groups])

    # --- acting -------------------------------------------------------------------------
    def act(self, obs: np.ndarray, explore: bool = True,
            active: np.ndarray | None = None) -> np.ndarray:
        return np.concatenate([g.act(o, explore, m) for g, o, m in
                               zip(self.groups, self.split(obs), self.split(active),
                                   strict=True)])

    def policy_numpy(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([g.policy_numpy(o) for g, o in
                               zip(self.groups, self.split(obs), strict=True)])

    def episode_start(self, mask: np.ndarray | None = None,
                      episode_index: np.ndarray | None = None) -> None:
        if episode_index is not None:
            episode_index = np.broadcast_to(np.asarray(episode_index, dtype=np.int64),
                                            (self.num_agents,))
        for g, m, e in zip(self.groups, self.split(mask), self.split(episode_index),
                           strict=True):
            g.episode_start(m, e)

    # --- learning -----------------------------------------------------------------------
    def observe(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
                next_obs: np.ndarray, terminated: np.ndarray,
                active: np.ndarray | None = None) -> None:
        pieces = [self.split(x) for x in (obs, action, reward, next_obs, terminated, active)]
        for g, *args in zip(self.groups, *pieces, strict=True):
            g.observe(*args)

    def update(self, active: np.ndarray | None = None) -> OffPolicyLosses:
        """Each group's update in turn; their losses joined in agent order."""
        losses = [g.update(m) for g, m in zip(self.groups, self.split(active), strict=True)]
        def joined(name: str) -> np.ndarray | None:
            parts = [getattr(x, name) for x in losses]
            return None if parts[0] is None else np.concatenate(parts)

        return OffPolicyLosses(np.concatenate([x.critic_loss for x in losses]),
                               np.concatenate([x.actor_loss for x in losses]),
                               joined("ent_coef_loss"), joined("ent_coef"))

    def ready(self) -> np.ndarray:
        return self._join("ready")

    def exploration_scale(self) -> np.ndarray:
        return self._join("exploration_scale")

    def actor_step_due(self) -> np.ndarray:
        return self._join("actor_step_due")

    @property
    def n_observed(self) -> np.ndarray:
        return np.concatenate([g.n_observed for g in self.groups])

    @property
    def n_updates(self) -> np.ndarray:
        return np.concatenate([g.n_updates for g in self.groups])

    @property
    def episode(self) -> np.ndarray:
        return np.concatenate([g.episode for g in self.groups])

    # --- saved state --------------------------------------------------------------------
    def state_dict(self, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
        states = [g.state_dict(parts) for g in self.groups]
        return {n: torch.cat([s[n] for s in states]) for n in states[0]}

    def load_state_dict(self, state: Mapping[str, Tensor], parts: Sequence[str] = PARTS) -> None:
        """As the ungrouped learner's: names and shapes are checked first (every group's),
        nothing is written unless every part fits."""
        names = self.state_dict(parts)
        check_shapes({n: tuple(t.shape) for n, t in names.items()},
                     {n: t for n, t in state.items()
                      if n in names or n.split(".")[0] in parts},
                     f"{type(self.groups[0]).__name__}.load_state_dict(parts {list(parts)})")
        for g, part in zip(self.groups, self.split_arrays({n: state[n] for n in names}),
                           strict=True):
            g.load_state_dict(part, parts)

    def learner_state(self) -> LearnerState:
        """The groups' :func:`~uavtrack.agents.state.learner_state`, joined in agent order."""
        states = [learner_state(g) for g in self.groups]
        return LearnerState(
            counters=_concat([s.counters for s in states]),
            replay=_concat([s.replay for s in states]),
            noise=_concat([s.noise for s in states]),
            generators={name: [st for s in states for st in s.generators[name]]
                        for name in states[0].generators})

    def load_learner_state(self, state: LearnerState) -> None:
        for name, gens in state.generators.items():
            if len(gens) != self.num_agents:
                raise ValueError(f"GroupedLearner.load_learner_state: {len(gens)} {name!r} "
                                 f"generator states for {self.num_agents} agents")
        counters = {n: state.counters[n] for n in COUNTERS if n in state.counters}
        parts = zip(self.split_arrays(counters), self.split_arrays(state.replay),
                    self.split_arrays(state.noise), strict=True)
        for (a, b), g, (c, r, z) in zip(self.bounds, self.groups, parts, strict=True):
            mine = {name: list(states[a:b]) for name, states in state.generators.items()}
            load_learner_state(g, LearnerState(c, r, z, mine))


def _concat(dicts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {n: np.concatenate([np.asarray(d[n]) for d in dicts]) for n in dicts[0]}


__all__ = ["GroupedLearner", "group_bounds"]
