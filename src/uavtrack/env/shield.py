"""The safety filter (:mod:`uavtrack.safety`) as wrappers of the single and the vector env.

``ShieldWrapper(gym.make("uavtrack/ManeuverObstacles-v0"))`` sends every action through a
:class:`~uavtrack.safety.SafetyFilter` built for the env's world; ``ShieldVectorWrapper`` does the
same for N worlds of a vector env (both autoreset modes). Each step's info gains
``shield_active`` (the filter changed the command), ``shield_change`` (by how much, action
units) and ``shield_action`` (the command the world received).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorActionWrapper, VectorEnv

from uavtrack.config import WorldConfig
from uavtrack.errors import UsageError
from uavtrack.safety import SafetyConfig, SafetyFilter

__all__ = ["ShieldVectorWrapper", "ShieldWrapper"]


def _world_config(env: gym.Env | VectorEnv) -> WorldConfig:
    cfg = getattr(env.unwrapped, "config", None)
    if not isinstance(cfg, WorldConfig):
        raise UsageError(f"the safety filter needs a uavtrack env, got {env.unwrapped!r}")
    return cfg


class ShieldWrapper(gym.ActionWrapper):
    """A single uavtrack env whose actions go through the safety filter first."""

    def __init__(self, env: gym.Env, config: SafetyConfig | None = None) -> None:
        super().__init__(env)
        self.shield = SafetyFilter.for_world(_world_config(env), config)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.shield.reset(n=1)
        self._obs = obs
        return obs, info

    def action(self, action: Any) -> np.ndarray:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        return self.shield(self._obs[None], np.asarray(action, dtype=np.float64)[None])[0]

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        sent = self.action(action)
        obs, reward, terminated, truncated, info = self.env.step(sent)
        self._obs = obs
        info.update(shield_active=bool(self.shield.active[0]),
                    shield_change=float(self.shield.change[0]), shield_action=sent)
        return obs, float(reward), terminated, truncated, info


class ShieldVectorWrapper(VectorActionWrapper):
    """N uavtrack worlds of a vector env whose actions go through the safety filter first."""

    def __init__(self, env: VectorEnv, config: SafetyConfig | None = None) -> None:
        super().__init__(env)
        self.shield = SafetyFilter.for_world(_world_config(env), config)
        self._obs: np.ndarray | None = None
        self._ended = np.zeros(env.num_envs, dtype=bool)
        self._next_step = env.metadata.get("autoreset_mode") == AutoresetMode.NEXT_STEP

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.shield.reset(n=self.num_envs)
        self._obs, self._ended[:] = obs, False
        return obs, info

    def actions(self, actions: Any) -> np.ndarray:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._next_step and self._ended.any():  # those worlds start a new episode now
            self.shield.reset(np.flatnonzero(self._ended))
        return self.shield(self._obs, np.asarray(actions, dtype=np.float64))

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        sent = self.actions(actions)
        obs, reward, terminated, truncated, info = self.env.step(sent)
        done = np.asarray(terminated) | np.asarray(truncated)
        info = {**info, "shield_active": self.shield.active.copy(),
                "shield_change": self.shield.change.copy(), "shield_action": sent}
        if self._next_step:
            self._ended = done
        elif done.any():  # SameStep: obs already starts the next episode
            self.shield.reset(np.flatnonzero(done))
        self._obs = obs
        return obs, reward, terminated, truncated, info
