"""Test helper: closed-loop training of any batched learner (ActorCritic, SAC) on random
transitions or on independent copies of a linear system, shared by the learner tests."""

from __future__ import annotations

import numpy as np

from uavtrack.agents import ALL_PARTS
from uavtrack.agents.actor_critic import BatchedLearner

OBS, ACT = 12, 2


def _fill(ac: BatchedLearner, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    k = ac.num_agents
    for _ in range(n):
        ac.observe(rng.normal(size=(k, OBS)), rng.uniform(-1, 1, (k, ACT)), rng.normal(size=k),
                   rng.normal(size=(k, OBS)), rng.random(k) < 0.1)


def _linear_system(seed: int = 0):
    rng = np.random.default_rng(seed)
    a = 0.9 * np.eye(OBS) + 0.02 * rng.normal(size=(OBS, OBS))
    b = 0.3 * rng.normal(size=(OBS, ACT))
    return a.astype(np.float32), b.astype(np.float32)


def _train(ac: BatchedLearner, steps: int, active_until: np.ndarray,
           snapshot_at: int | None = None):
    """Closed loop on independent copies of a linear system; returns a snapshot if asked."""
    a_mat, b_mat = _linear_system()
    k = ac.num_agents
    obs = np.tile(np.linspace(-1, 1, OBS, dtype=np.float32), (k, 1))
    snap = None
    ac.episode_start()
    for t in range(steps):
        active = t < active_until
        if t == snapshot_at:
            snap = ac.state_dict(ALL_PARTS)
        act = ac.act(obs, active=active)
        # Row by row (not a matmul, whose rounding depends on the number of rows), so each
        # agent's system evolves exactly as it would alone.
        nxt = ((obs[:, None] * a_mat).sum(-1) + (act[:, None] * b_mat).sum(-1)).astype(np.float32)
        rew = -(obs**2).sum(1)
        ac.observe(obs, act, rew, nxt, np.zeros(k), active)
        ac.update(active)
        obs = nxt
        if t % 100 == 99:  # new episode: OU reset, Gaussian schedule advances
            obs = np.tile(np.linspace(-1, 1, OBS, dtype=np.float32), (k, 1))
            ac.episode_start(active)
    return snap
