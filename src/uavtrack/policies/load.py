"""Load a saved policy with torch: :func:`load_policy` reads a ``policy`` checkpoint of a run (all
its agents) as a :class:`LoadedPolicy`, a callable obs (K, E, obs_dim) -> actions (K, E, 2)
with SB3-style ``predict`` and the ``make_env`` of the world it was trained for. Without torch
the same policy loads as :class:`~uavtrack.onboard.NumpyPolicy`
(:func:`uavtrack.policies.source.load_any_policy` picks one).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from uavtrack.agents.networks import EnsembleMLP, actor_sizes
from uavtrack.errors import UsageError
from uavtrack.onboard import OBS_CLIP, frozen_normalizer
from uavtrack.policies.saved import policy_task, policy_world, resolve_policy_path
from uavtrack.train import checkpoint as ckpt

if TYPE_CHECKING:
    import gymnasium as gym

    from uavtrack.env.vector_env import UAVTrackingVectorEnv

__all__ = ["LoadedPolicy", "load_policy"]


@dataclass
class LoadedPolicy:
    """The deterministic actors of every agent of a checkpoint."""

    actor: EnsembleMLP
    meta: dict[str, Any]
    path: Path
    obs_norm: tuple[np.ndarray, np.ndarray] | None = None
    """(mean, std) float32 (K, obs_dim) of a policy trained on normalised observations (PPO):
    it acts on ``clip((obs - mean) / std, -10, 10)``; None: on the observations as they are."""
    _agents: dict[int, EnsembleMLP] = field(default_factory=dict, init=False, repr=False,
                                            compare=False)

    @property
    def num_agents(self) -> int:
        return self.actor.num_agents

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        k = self.num_agents
        x = torch.from_numpy(obs.reshape(k, -1, obs.shape[-1]))
        if self.obs_norm is not None:
            mean, std = (torch.from_numpy(a)[:, None] for a in self.obs_norm)
            x = torch.clamp((x - mean) / std, -OBS_CLIP, OBS_CLIP)
        return self.actor(x).numpy().reshape(*obs.shape[:-1], -1)

    @torch.no_grad()
    def predict(self, obs: Any, deterministic: bool = True, agent: int = 0
                ) -> tuple[np.ndarray, None]:
        """SB3-style: ``(action, None)`` of agent ``agent`` (the actor of the run's
        ``agent``-th seed) for one observation (obs_dim,) -> (act_dim,) or a batch
        (n, obs_dim) -> (n, act_dim), float32; None stands for SB3's recurrent state.

        The actors are deterministic, so ``deterministic=False`` (SB3's sampling) raises
        ValueError rather than quietly giving the same action. Agent k's action is bit for bit
        the one that ``self(obs)`` (and ``uavtrack evaluate``) computes for it.
        """
        if deterministic is not True:
            raise UsageError(f"deterministic must be True, got {deterministic!r}: a loaded "
                             "policy holds only its deterministic actors")
        net = self._agent_actor(agent)
        x = np.asarray(obs, dtype=np.float32)
        d = net.sizes[0]
        if x.ndim not in (1, 2) or x.shape[-1] != d:
            raise UsageError(f"obs must have shape ({d},) or (n, {d}), got shape {x.shape}")
        batch = torch.from_numpy(np.ascontiguousarray(x.reshape(1, -1, d)))
        if self.obs_norm is not None:
            mean, std = (torch.from_numpy(a[agent:agent + 1])[:, None] for a in self.obs_norm)
            batch = torch.clamp((batch - mean) / std, -OBS_CLIP, OBS_CLIP)
        action = net(batch).numpy()[0]
        return (action[0] if x.ndim == 1 else action), None

    def _agent_actor(self, agent: Any) -> EnsembleMLP:
        """Agent ``agent``'s actor on its own (made once): the same arithmetic as in the
        ensemble (agents/networks.py, ``_baddbmm``), without running the other agents."""
        k = self.num_agents
        if isinstance(agent, bool) or not isinstance(agent, int | np.integer) \
                or not 0 <= agent < k:
            raise UsageError(f"agent must be an integer in 0..{k - 1}, got {agent!r}")
        agent = int(agent)
        if agent not in self._agents:
            self._agents[agent] = self.actor.agent(agent)
        return self._agents[agent]

    def make_env(self, task: str | None = None, num_envs: int | None = None, *,
                 render_mode: str | None = None, **overrides: Any
                 ) -> gym.Env[np.ndarray, np.ndarray] | UAVTrackingVectorEnv:
        """The Gymnasium env this policy was trained and is tested for: the world of
        :func:`policy_world` (its task unless ``task``; its observation mode and the
        ``[world]`` fields of :func:`tested_world_fields`; ``overrides``, WorldConfig fields,
        on top), through ``gymnasium.make`` (TimeLimit at ``max_steps``), or with
        ``num_envs`` the :class:`~uavtrack.env.UAVTrackingVectorEnv` of that many worlds.
        A shipped condition set goes in as ``**uavtrack.config.conditions("field")``.

        Seeding convention of ``uavtrack evaluate`` (``--episodes E --first-seed S``, S =
        :data:`uavtrack.evaluation.TEST_SEED_OFFSET` by default): test episode i is the first
        episode after ``env.reset(seed=S + i)``; a vector env of E worlds reset with
        ``seed=S`` flies them all at once (world i gets seed S + i). Acting with
        ``predict(obs, agent=k)`` until each episode ends gives exactly agent k's
        ``evaluate`` metrics.
        """
        import gymnasium as gym

        from uavtrack.env import ENV_IDS

        task = policy_task(self, task)
        cfg = policy_world(self, task, overrides)
        if num_envs is None:
            return gym.make(ENV_IDS[task], config=cfg, render_mode=render_mode,
                            max_episode_steps=cfg.max_steps)
        from uavtrack.env.vector_env import UAVTrackingVectorEnv

        return UAVTrackingVectorEnv(num_envs, config=cfg, render_mode=render_mode)


def load_policy(path: str | Path, expect: dict[str, Any] | None = None) -> LoadedPolicy:
    """Load a saved policy; ``expect`` (e.g. obs_dim, observation) is checked against it."""
    state = ckpt.load_checkpoint(resolve_policy_path(path))
    meta = state.meta
    if expect:
        ckpt.check_compatible(meta, expect, checkpoint=str(state.path))
    try:
        sizes = actor_sizes(int(meta["obs_dim"]), int(meta["act_dim"]), meta["hidden"])
        k = int(meta["num_agents"])
    except (KeyError, TypeError, ValueError):
        raise ckpt.CheckpointError(f"{state.path} lacks the policy metadata (obs_dim, act_dim, "
                                   "hidden, num_agents): not a uavtrack policy") from None
    actor = EnsembleMLP(sizes, k, output="tanh")
    weights = {n.removeprefix("actor."): t for n, t in state.tensors.items()
               if n.startswith("actor.")}
    try:  # weights that do not fit the sizes its metadata names (an edited policy.json)
        actor.load_state_dict(weights, what=f"actor of {state.path}")
    except ValueError as e:
        raise ckpt.CheckpointError(f"{e}: the metadata does not match the weights") from None
    norm = None
    if "obs_norm.mean" in state.tensors:  # a PPO policy: its observation statistics
        norm = frozen_normalizer(state.tensors["obs_norm.mean"].numpy(),
                                 state.tensors["obs_norm.var"].numpy())
    return LoadedPolicy(actor, meta, state.path, norm)

