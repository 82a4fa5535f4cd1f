"""W team worlds of M UAVs stepped at once in NumPy: the batched team env for training.

Arrays are (W, M, ...): world ``i`` is reset with seed ``seed + i`` (or ``seed[i]``) and flies
exactly as the PettingZoo env (:mod:`uavtrack.multi.parallel_env`) reset with that seed.

A UAV is *active* in a step when it was in play at its start: its row is a real transition
(``info["active"]``). A UAV that collides is terminated in that step and stays terminated (and
inactive) until its world restarts; a lost target terminates every UAV of its world. A world
restarts when all its UAVs are terminated or truncated, as the single vector env's worlds do
(``autoreset_mode`` "SameStep": in that step, with the last observation in
``info["final_obs"]``; "NextStep": in the step after, ignoring its actions).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode

from uavtrack.config import WorldConfig
from uavtrack.env.team_world import TeamWorld
from uavtrack.env.tracking_env import check_action
from uavtrack.env.vector_env import checked_autoreset, checked_num_envs, vector_config


class TeamVectorEnv:
    """``num_envs`` team worlds; see the module docstring."""

    def __init__(
        self,
        num_envs: int,
        task: str | None = "multi",
        config: WorldConfig | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.SAME_STEP,
        **overrides: Any,
    ) -> None:
        config = vector_config(num_envs, task, config, overrides)
        self.autoreset_mode = checked_autoreset(autoreset_mode)
        self.config = config
        self.num_envs = checked_num_envs(num_envs, config, "TeamVectorEnv")
        self.num_uavs = config.num_uavs
        self.world = TeamWorld(config, self.num_envs)
        high = self.world.obs_high
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._done = np.zeros((self.num_envs, self.num_uavs), dtype=bool)

    @property
    def np_random_list(self) -> list[np.random.Generator]:
        return self._rngs

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        seeds = [None] * n if seed is None else (
            [seed + i for i in range(n)] if isinstance(seed, int | np.integer) else list(seed))
        if len(seeds) != n:
            raise ValueError(f"reset got {len(seeds)} seeds for num_envs={n}")
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(s)[0]
        self._reset_worlds(np.ones(n, dtype=bool))
        return self._observation(), self._info(np.ones((n, self.num_uavs), dtype=bool))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """actions (W, M, 2) -> obs (W, M, d), reward, terminated, truncated (W, M), info."""
        if not self.world.ready:
            raise ResetNeeded("call reset() before step()")
        w, m = self.num_envs, self.num_uavs
        u = check_action(actions, (w, m, 2)).reshape(w * m, 2)
        active = ~self._done
        reward, terms, terminated, truncated = self.world.step(u)
        reward, terminated, truncated = (a.reshape(w, m) for a in (reward, terminated, truncated))
        self._done = terminated | truncated
        final: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            restart = self._needs_reset
            if restart.any():
                self._reset_worlds(restart)
                reward[restart] = 0.0
                terminated[restart] = truncated[restart] = False
                active[restart] = False
            self._needs_reset = self._done.all(axis=1)
        else:
            ended = self._done.all(axis=1)
            if ended.any():
                final = {"final_obs": self._observation(), "_final_obs": ended.copy(),
                         "final_info": self._info(active), "_final_info": ended.copy()}
                self._reset_worlds(ended)
        info = self._info(active)
        info["reward_terms"] = {k: v.reshape(w, m) for k, v in terms.items()}
        info.update(final)
        return self._observation(), reward, terminated, truncated, info

    def _reset_worlds(self, mask: np.ndarray) -> None:
        self.world.reset_worlds(np.flatnonzero(mask), self._rngs)
        self._done[mask] = False

    def _observation(self) -> np.ndarray:
        return self.world.observation().reshape(self.num_envs, self.num_uavs, -1)

    def _info(self, active: np.ndarray) -> dict[str, Any]:
        w, m = self.num_envs, self.num_uavs
        info: dict[str, Any] = {k: v.reshape(w, m, *v.shape[1:])
                                for k, v in self.world.info().items()}
        info.update(self.world.team_info())
        info["active"] = active.copy()
        return info

    def close(self) -> None:
        self.world.close()
