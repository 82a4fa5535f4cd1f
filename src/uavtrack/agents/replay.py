"""Replay buffers of K agents in one preallocated numpy block.

Agent k owns row k of every array (shape (K, capacity, dim)), its own write pointer and size;
rows never mix. One transition is stored per field as float32. All fields sit side by side in a
single (K, capacity, D) array, so one gather fetches a whole batch; ``obs``, ``action``, ... are
views of it. A last, derived column holds each transition's TD discount gamma_k (1 - terminated),
the factor of Q(s', a') in the target, so that the update needs no tensor ops for it; it is
recomputed on load, not saved.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import torch

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


class ReplayBatch(NamedTuple):
    """One sampled batch of K agents x B transitions: float32 tensor views of the storage of a
    :class:`BatchScratch`, laid out for the learner's fused passes (SB3's
    ``ReplayBufferSamples`` with the agent dimension).

    ``critic_input`` (2K, B, obs_dim + act_dim) holds (s, a) in rows [:K] and (s', a') in rows
    [K:]; the other tensors of that shape family are views of it. Two views are slots that the
    owner of the scratch may fill: ``next_action`` (a' = the target actor's action, zero when
    sampled) and ``action``, which a learner's actor step overwrites with mu(s) once its critic
    step is done with the batch. A learner samples into a scratch of its own, so no batch that
    someone else holds is written.
    """

    critic_input: torch.Tensor
    """(2K, B, obs_dim + act_dim): [(s, a); (s', a')]."""
    states: torch.Tensor
    """(2K, B, obs_dim): [s; s'], the input of the actor and its target in one pass."""
    obs_action: torch.Tensor
    """(K, B, obs_dim + act_dim): (s, a)."""
    obs: torch.Tensor
    """(K, B, obs_dim): s."""
    action: torch.Tensor
    """(K, B, act_dim): a (a slot: see above)."""
    next_obs: torch.Tensor
    """(K, B, obs_dim): s'."""
    next_action: torch.Tensor
    """(K, B, act_dim): a' (a slot: see above)."""
    reward: torch.Tensor
    """(K, B, 1)."""
    terminated: torch.Tensor
    """(K, B, 1): 1.0 where the episode ended by termination (not by the time limit)."""
    discount: torch.Tensor
    """(K, B, 1): gamma_k (1 - terminated), the factor of Q(s', a') in the TD target."""


class BatchScratch:
    """The storage one sampler reuses from batch to batch (:meth:`ReplayBuffer.new_scratch`):
    the gathered rows, the critic-input pairs (host numpy), their copies on a GPU, and the
    :class:`ReplayBatch` views of them."""

    def __init__(self, num_agents: int, batch_size: int, obs_dim: int, act_dim: int,
                 width: int, slices: dict[str, slice], device: torch.device) -> None:
        k, o = num_agents, obs_dim
        self.rows = np.empty((k * batch_size, width), dtype=np.float32)
        self.pairs = np.empty((2, k * batch_size, o + act_dim), dtype=np.float32)
        x_host = torch.from_numpy(self.pairs).view(2 * k, batch_size, -1)
        rest_host = torch.from_numpy(self.rows).view(k, batch_size, width)
        x, rest = x_host, rest_host
        self.device_copy: tuple[torch.Tensor, ...] = ()
        if device.type != "cpu":
            x, rest = x_host.to(device), rest_host.to(device)
            self.device_copy = (x, x_host, rest, rest_host)
        self.batch = ReplayBatch(
            critic_input=x, states=x[..., :o], obs_action=x[:k], obs=x[:k, :, :o],
            action=x[:k, :, o:], next_obs=x[k:, :, :o], next_action=x[k:, :, o:],
            reward=rest[..., slices["reward"]], terminated=rest[..., slices["terminated"]],
            discount=rest[..., slices["discount"]],
        )


class ReplayBuffer:
    """Uniform replay, with replacement over each agent's filled part (as SB3's ReplayBuffer)."""

    def __init__(
        self,
        num_agents: int,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        device: str | torch.device = "cpu",
        gamma: float | Sequence[float] | np.ndarray = 1.0,
    ) -> None:
        if min(num_agents, capacity, obs_dim, act_dim) < 1:
            raise ValueError(
                f"num_agents, capacity, obs_dim, act_dim must be >= 1, "
                f"got {num_agents}, {capacity}, {obs_dim}, {act_dim}"
            )
        self.num_agents = num_agents
        self.capacity = capacity
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.device = torch.device(device)
        self.gamma = np.broadcast_to(np.asarray(gamma, dtype=np.float32), (num_agents,)).copy()
        dims = {"obs": obs_dim, "action": act_dim, "reward": 1, "next_obs": obs_dim,
                "terminated": 1, "discount": 1}
        self.slices: dict[str, slice] = {}
        start = 0
        for name in (*FIELDS, "discount"):
            self.slices[name] = slice(start, start + dims[name])
            start += dims[name]
        self.data = np.zeros((num_agents, capacity, start), dtype=np.float32)
        self.pos = np.zeros(num_agents, dtype=np.int64)  # next write index per agent
        self.size = np.zeros(num_agents, dtype=np.int64)  # filled entries per agent
        self._agents = np.arange(num_agents)
        self._rows = self._agents[:, None] * capacity  # row offsets in the flat view

    # Field views, (K, capacity, dim), of the one `data` array.
    @property
    def obs(self) -> np.ndarray:
        return self.data[:, :, self.slices["obs"]]

    @property
    def action(self) -> np.ndarray:
        return self.data[:, :, self.slices["action"]]

    @property
    def reward(self) -> np.ndarray:
        return self.data[:, :, self.slices["reward"]]

    @property
    def next_obs(self) -> np.ndarray:
        return self.data[:, :, self.slices["next_obs"]]

    @property
    def terminated(self) -> np.ndarray:
        return self.data[:, :, self.slices["terminated"]]

    @property
    def full(self) -> np.ndarray:
        """(K,) bool: the agent's buffer holds ``capacity`` transitions."""
        return self.size >= self.capacity

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        active_mask: np.ndarray | None = None,
    ) -> None:
        """Store one transition for each active agent (inputs have a leading K dimension)."""
        k = self.num_agents
        every = active_mask is None or bool(np.all(active_mask))
        idx = self._agents if active_mask is None or every else np.flatnonzero(active_mask)
        if idx.size == 0:
            return
        terminated = np.asarray(terminated, dtype=np.float32).reshape(k, 1)
        row = np.concatenate(
            [
                np.asarray(obs, dtype=np.float32).reshape(k, self.obs_dim),
                np.asarray(action, dtype=np.float32).reshape(k, self.act_dim),
                np.asarray(reward, dtype=np.float32).reshape(k, 1),
                np.asarray(next_obs, dtype=np.float32).reshape(k, self.obs_dim),
                terminated,
                self._discount(terminated),
            ],
            axis=1,
        )
        if every:  # the common case, without fancy indexing
            self.data[idx, self.pos] = row
            self.pos += 1
            self.pos %= self.capacity
            np.minimum(self.size + 1, self.capacity, out=self.size)
            return
        self.data[idx, self.pos[idx]] = row[idx]
        self.pos[idx] = (self.pos[idx] + 1) % self.capacity
        self.size[idx] = np.minimum(self.size[idx] + 1, self.capacity)

    def _discount(self, terminated: np.ndarray) -> np.ndarray:
        """gamma_k (1 - terminated) for terminated of shape (K, ...), in float32: exactly gamma_k
        or 0, as the same product in torch."""
        gamma = self.gamma.reshape(-1, *([1] * (terminated.ndim - 1)))
        return gamma * (np.float32(1.0) - terminated)

    def sample_indices(
        self,
        batch_size: int,
        rngs: Sequence[np.random.Generator],
        mask: np.ndarray | None = None,
    ) -> np.ndarray:
        """(K, B) indices, agent k's drawn from rngs[k] over its filled part.

        Agents outside ``mask`` (and agents with an empty buffer) draw nothing and get index 0,
        so their generators do not move.
        """
        idx = np.zeros((self.num_agents, batch_size), dtype=np.int64)
        agents = range(self.num_agents) if mask is None else np.flatnonzero(mask).tolist()
        for k in agents:
            if self.size[k] > 0:
                idx[k] = rngs[k].integers(0, self.size[k], size=batch_size)
        return idx

    def new_scratch(self, batch_size: int) -> BatchScratch:
        """Storage to sample batches of ``batch_size`` into (its owner reuses it each step)."""
        return BatchScratch(self.num_agents, batch_size, self.obs_dim, self.act_dim,
                            self.data.shape[2], self.slices, self.device)

    def sample(
        self,
        batch_size: int,
        rngs: Sequence[np.random.Generator],
        mask: np.ndarray | None = None,
        into: BatchScratch | None = None,
    ) -> ReplayBatch:
        """A batch on the buffer's device (see :class:`ReplayBatch`), written into ``into`` (a
        scratch of :meth:`new_scratch`, whose batch the next call overwrites) or, by default,
        into new storage."""
        idx = self.sample_indices(batch_size, rngs, mask)
        out = self.new_scratch(batch_size) if into is None else into
        rows, pairs = out.rows, out.pairs
        flat = self.data.reshape(-1, self.data.shape[2])
        np.take(flat, (idx + self._rows).ravel(), axis=0, out=rows)
        oa = self.obs_dim + self.act_dim
        pairs[0] = rows[:, :oa]  # obs then action: the first two fields
        pairs[1, :, : self.obs_dim] = rows[:, self.slices["next_obs"]]
        pairs[1, :, self.obs_dim :] = 0.0
        if out.device_copy:
            out.device_copy[0].copy_(out.device_copy[1], non_blocking=True)
            out.device_copy[2].copy_(out.device_copy[3], non_blocking=True)
        return out.batch

    # --- checkpointing ------------------------------------------------------------------
    def state_dict(self) -> dict[str, np.ndarray]:
        """Copies of every field (K, capacity, dim) plus ``pos`` and ``size`` (K,)."""
        state: dict[str, np.ndarray] = {
            name: self.data[:, :, self.slices[name]].copy() for name in FIELDS}
        state["pos"] = self.pos.copy()
        state["size"] = self.size.copy()
        return state

    def _state_shapes(self, capacity: int) -> dict[str, tuple[int, ...]]:
        """The arrays of a :meth:`state_dict` of a buffer like this one of ``capacity``."""
        shapes: dict[str, tuple[int, ...]] = {
            name: (self.num_agents, capacity, self.slices[name].stop - self.slices[name].start)
            for name in FIELDS}
        shapes["pos"] = shapes["size"] = (self.num_agents,)
        return shapes

    def load_newest(self, state: Mapping[str, np.ndarray]) -> None:
        """Load another buffer's :meth:`state_dict` of any capacity: each agent keeps its
        newest ``min(size, capacity)`` transitions, oldest first from index 0. A state of this
        buffer's capacity is loaded as it was, ring position included (:meth:`load_state_dict`)."""
        obs = state.get("obs")
        theirs = int(np.shape(obs)[1]) if obs is not None and np.ndim(obs) == 3 else None
        if theirs is None or theirs == self.capacity:
            self.load_state_dict(state)  # also names what is missing or mis-shaped
            return
        _check_state(state, self._state_shapes(theirs), theirs)
        pos, size = (np.asarray(state[n], dtype=np.int64) for n in ("pos", "size"))
        kept = np.minimum(size, self.capacity)
        self.data[:] = 0.0
        for k in range(self.num_agents):
            order = (pos[k] - kept[k] + np.arange(kept[k])) % theirs  # oldest kept first
            for name in FIELDS:
                self.data[k, : kept[k], self.slices[name]] = np.asarray(state[name][k])[order]
        self.data[:, :, self.slices["discount"]] = self._discount(self.terminated)
        self.size[:] = kept
        self.pos[:] = kept % self.capacity

    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None:
        _check_state(state, self._state_shapes(self.capacity), self.capacity)
        pos = np.asarray(state["pos"], dtype=np.int64)
        size = np.asarray(state["size"], dtype=np.int64)
        for name in FIELDS:
            self.data[:, :, self.slices[name]] = state[name]
        self.data[:, :, self.slices["discount"]] = self._discount(self.terminated)
        self.pos[:] = pos
        self.size[:] = size


def _check_state(state: Mapping[str, np.ndarray], expected: Mapping[str, tuple[int, ...]],
                 capacity: int) -> None:
    """ValueError naming the first missing or mis-shaped array, or pointers out of range."""
    for name, shape in expected.items():
        if name not in state:
            raise ValueError(f"ReplayBuffer state: missing array {name!r}")
        got = tuple(np.shape(state[name]))
        if got != shape:
            raise ValueError(
                f"ReplayBuffer state: array {name!r} has shape {got}, expected {shape}"
            )
    pos = np.asarray(state["pos"], dtype=np.int64)
    size = np.asarray(state["size"], dtype=np.int64)
    if np.any(pos < 0) or np.any(pos >= capacity) or np.any(size < 0) or np.any(size > capacity):
        raise ValueError(f"ReplayBuffer state: pos {pos} / size {size} out of range")
