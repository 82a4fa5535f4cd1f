"""N tracking worlds stepped at once in NumPy, through Gymnasium's vector API.

``gymnasium.make_vec("uavtrack/CV-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns this class. World ``i`` behaves exactly like a :class:`UAVTrackingEnv` reset with seed
``seed + i`` (or ``seed[i]``): same trajectories, same ``info`` values, here as arrays.

Autoreset: ``autoreset_mode="NextStep"`` (Gymnasium's default) or ``"SameStep"``, as in
:class:`gymnasium.vector.SyncVectorEnv`:

- NextStep: the step after an episode ends resets that world, ignoring its action, and returns
  the first observation with reward 0 and both flags False.
- SameStep: the step that ends an episode already returns the next episode's first observation;
  the last observation and info are in ``info["final_obs"]`` / ``info["final_info"]`` (masked by
  ``info["_final_obs"]``). This is what the trainers use: no wasted steps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from uavtrack.config import WorldConfig, world_config
from uavtrack.env.render import draw_world, figure_to_rgb, new_figure
from uavtrack.env.tracking_env import check_action
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError
from uavtrack.limits import NUM_ENVS, check_bytes, check_value, eval_bytes


class UAVTrackingVectorEnv(VectorEnv):
    """A batch of ``num_envs`` independent tracking worlds; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        task: str | None = "obstacles",
        config: WorldConfig | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        make_world: Callable[[WorldConfig, int], TrackingWorld] | None = None,
        **overrides: Any,
    ) -> None:
        """``make_world(config, n)`` builds the n worlds (default :class:`TrackingWorld`; the
        3D ones: env/flight3d.py)."""
        if max_episode_steps is not None:
            overrides.setdefault("max_steps", max_episode_steps)
        config = vector_config(num_envs, task, config, overrides)
        self.autoreset_mode = checked_autoreset(autoreset_mode)
        if render_mode is not None and render_mode != "rgb_array":
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = config
        self.render_mode = render_mode
        self.num_envs = checked_num_envs(num_envs, config, "UAVTrackingVectorEnv")
        self.world = (make_world or TrackingWorld)(config, self.num_envs)
        high = self.world.obs_high
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [seeding.np_random()[0] for _ in range(num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        # Tracks of the current episodes, for rgb_array rendering only.
        self._tracks: list[list[np.ndarray]] = []

    def close_extras(self, **kwargs: Any) -> None:
        self.world.close()

    @property
    def np_random_list(self) -> list[np.random.Generator]:
        """The generator of each world (world i is seeded like a single env with seed + i)."""
        return self._rngs

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        seeds = [None] * n if seed is None else (
            [seed + i for i in range(n)] if isinstance(seed, int | np.integer) else list(seed))
        if len(seeds) != n:
            raise ValueError(f"reset got {len(seeds)} seeds for num_envs={n}")
        mask = np.ones(n, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            if mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must have shape ({n},), got {mask.shape}")
        for i in np.flatnonzero(mask):
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self.world.reset_worlds(np.flatnonzero(mask), self._rngs)
        self._needs_reset[mask] = False
        self._reset_tracks(np.flatnonzero(mask))
        return self.world.observation(), self._info(mask)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self.world.ready:
            raise ResetNeeded("call reset() before step()")
        u = check_action(actions, (self.num_envs, 2))
        reward, terms, terminated, truncated = self.world.step(u)
        self._record_tracks()
        has_terms = np.ones(self.num_envs, dtype=bool)
        final: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # Worlds whose episode ended on the previous step restart now, ignoring the action.
            restart = self._needs_reset
            if restart.any():
                self._reset_worlds(restart)
                reward[restart] = 0.0
                terminated[restart] = truncated[restart] = False
                has_terms = ~restart
            self._needs_reset = terminated | truncated
        else:
            done = terminated | truncated
            if done.any():
                last = self.world.observation()
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = last[i]
                final_info = self._info(done)
                final_info.update(reward_terms=terms, _reward_terms=done.copy())
                final = {"final_obs": final_obs, "_final_obs": done.copy(),
                         "final_info": final_info, "_final_info": done.copy()}
                self._reset_worlds(done)
                has_terms = ~done
        info = self._info(np.ones(self.num_envs, dtype=bool))
        info.update(reward_terms=terms, _reward_terms=has_terms, **final)
        return self.world.observation(), reward, terminated, truncated, info

    def _reset_worlds(self, mask: np.ndarray) -> None:
        self.world.reset_worlds(np.flatnonzero(mask), self._rngs)
        self._reset_tracks(np.flatnonzero(mask))

    def _info(self, mask: np.ndarray) -> dict[str, Any]:
        info: dict[str, Any] = self.world.info()
        info.update({f"_{k}": mask.copy() for k in list(info)})
        return info

    def _reset_tracks(self, worlds: np.ndarray) -> None:
        if self.render_mode is None:
            return
        if len(self._tracks) != self.num_envs:
            self._tracks = [[] for _ in range(self.num_envs)]
        for i in worlds:
            self._tracks[i] = [np.concatenate([self.world.uav[i], self.world.target[i]])]

    def _record_tracks(self) -> None:
        if self.render_mode is None:
            return
        for i in range(self.num_envs):
            self._tracks[i].append(np.concatenate([self.world.uav[i], self.world.target[i]]))

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One picture per world (rgb_array only; meant for small N)."""
        if self.render_mode is None:
            return None
        frames = []
        for i in range(self.num_envs):
            track = np.array(self._tracks[i])
            fig, ax = new_figure()
            draw_world(ax, track[:, :4], track[:, 4:], self.world.obstacles[i], self.world.angles,
                       self.world.readings[i], self.config.eligible_distance)
            frames.append(figure_to_rgb(fig))
        return tuple(frames)


def vector_config(num_envs: Any, task: str | None, config: WorldConfig | None,
                  overrides: dict[str, Any]) -> WorldConfig:
    """The worlds' config of a vector env: ``config`` or ``task``'s, ``overrides`` on top
    (``num_envs`` checked for its type first: the common mistake of a swapped argument)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
    if config is None:
        return world_config(task, **overrides)
    return config.replace(**overrides) if overrides else config


def checked_autoreset(mode: str | AutoresetMode) -> AutoresetMode:
    """NextStep or SameStep (the vector envs do not run without autoreset)."""
    try:
        autoreset = AutoresetMode(mode)
    except ValueError:
        raise ConfigError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                          f"got {mode!r}") from None
    if autoreset == AutoresetMode.DISABLED:
        raise ConfigError("autoreset_mode 'Disabled' is not supported; use NextStep/SameStep")
    return autoreset


def checked_num_envs(num_envs: int | np.integer, config: WorldConfig, owner: str) -> int:
    """``num_envs`` in its range and its worlds' rows in memory (a team world's rows are its
    UAVs)."""
    n = int(num_envs)
    check_value(f"{owner} num_envs", n, NUM_ENVS)
    check_bytes(eval_bytes(config, n * config.num_uavs), f"num_envs = {n} worlds", owner)
    return n


def final_next_obs(next_obs: np.ndarray, info: dict[str, Any], done: np.ndarray) -> np.ndarray:
    """The true next observation of every world after a SameStep step (for replay buffers):
    where an episode ended, ``next_obs`` already starts the next episode, so take
    ``info["final_obs"]`` there."""
    if not done.any():
        return next_obs
    real = next_obs.copy()
    real[done] = np.stack(info["final_obs"][done])
    return real
