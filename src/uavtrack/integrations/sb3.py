"""The batched NumPy world as a Stable-Baselines3 ``VecEnv``.

SB3 trains on its own ``VecEnv`` API, not on Gymnasium's vector API, so it cannot take
:class:`~uavtrack.env.vector_env.UAVTrackingVectorEnv` directly; its ``DummyVecEnv`` steps N
single environments one after the other in Python. :class:`UAVTrackingSB3VecEnv` steps all N
worlds in one NumPy call and follows ``DummyVecEnv``'s contract step for step:

- ``reset()`` returns only the observations; the seeds set by ``seed(s)`` (world i: ``s + i``)
  are used by the next ``reset()`` only, as in SB3; each world's reset info is in
  ``reset_infos``.
- ``step_wait()`` returns ``(obs, rewards float32, dones, infos)``; ``infos[i]`` is the single
  environment's info dict plus ``"TimeLimit.truncated"`` (truncated and not terminated). A
  world whose episode ended restarts in the same step (the vector env's SameStep autoreset, no
  step is wasted): ``obs[i]`` is the next episode's first observation, the last one is in
  ``infos[i]["terminal_observation"]`` and ``infos[i]`` is that of the ending step.
- With the same seeds and actions, observations, rewards, dones, infos and terminal
  observations equal those of ``DummyVecEnv([lambda: gym.make(env_id, **kwargs)] * N)``.

The N worlds are one Python object: ``get_attr`` returns its attribute for every index (except
``"np_random"``: world i's generator); ``set_attr`` and ``env_method`` act on it once and accept
only all indices. ``env_is_wrapped`` is False (no Gymnasium wrappers). Reset options are
ignored, as the single environment ignores them. Rendering: ``render_mode="rgb_array"`` (off by
default, unlike SB3's ``make_vec_env``: it records every world's track on every step).

Stable-Baselines3 is an optional dependency (``pip install stable-baselines3``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

try:
    from stable_baselines3.common.vec_env import VecMonitor
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError:
    raise ImportError("uavtrack.integrations.sb3 needs Stable-Baselines3: "
                      "pip install stable-baselines3") from None

from uavtrack.env import ENV_IDS, UAVTrackingEnv
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.errors import ConfigError

__all__ = ["UAVTrackingSB3VecEnv", "make_vec_env"]

_SCALAR_KEYS = frozenset({"distance", "phi_rel", "tracking", "collided", "lost", "step", "cost"})


class UAVTrackingSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over one :class:`UAVTrackingVectorEnv` (SameStep autoreset); see the
    module docstring."""

    def __init__(self, venv: UAVTrackingVectorEnv) -> None:
        if not isinstance(venv, UAVTrackingVectorEnv):
            raise ConfigError(f"expected a UAVTrackingVectorEnv, got {type(venv).__name__}")
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ConfigError("the SB3 adapter needs autoreset_mode='SameStep', got "
                              f"{venv.autoreset_mode.value!r}")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.metadata = {**self.metadata, "render_fps": UAVTrackingEnv.metadata["render_fps"]}

    # ------------------------------------------------------------------ stepping
    def reset(self) -> VecEnvObs:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = _per_world_infos(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        done = terminated | truncated
        ended = np.flatnonzero(done).tolist()
        if ended:
            # info describes the new episodes there; the ending step's values are in final_info.
            start = _per_world_infos(info, self.num_envs, ended)
            for i, reset_info in zip(ended, start, strict=True):
                self.reset_infos[i] = reset_info
            final = info["final_info"]
            info = {**info, **{k: _merge(info[k], final[k], done) for k in _world_keys(info)}}
        timeout = (truncated & ~terminated).tolist()
        infos = _per_world_infos(info, self.num_envs, terms=info["reward_terms"],
                                 extra={"TimeLimit.truncated": timeout})
        for i in ended:
            infos[i]["terminal_observation"] = info["final_obs"][i]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------- attributes
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute once per index (``"np_random"``: each world's own)."""
        idx = list(self._get_indices(indices))
        if attr_name == "np_random":
            rngs = self.venv.np_random_list
            return [rngs[i] for i in idx]
        value = getattr(self.venv, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (all worlds share it: indices must cover all)."""
        self._require_all(indices, "set_attr")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the vector env once (indices must cover all worlds); its result is
        returned for every world."""
        idx = self._require_all(indices, "env_method")
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _require_all(self, indices: VecEnvIndices, what: str) -> list[int]:
        idx = list(self._get_indices(indices))
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise ValueError(f"{what}: the {self.num_envs} worlds are one object; "
                             f"pass indices=None (all worlds), got {indices!r}")
        return idx

    # -------------------------------------------------------------- rendering
    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(f"The render mode is {self.render_mode}, but get_images needs "
                          "render_mode='rgb_array'", stacklevel=2)
            return [None for _ in range(self.num_envs)]
        frames = self.venv.render()
        assert frames is not None
        return list(frames)


def make_vec_env(
    env_id: str, n_envs: int, seed: int | None = None, **env_kwargs: Any
) -> VecEnv:
    """N worlds of a registered uavtrack task as one SB3 ``VecEnv``, like SB3's ``make_vec_env``.

    ``env_id`` is a registered id (``"uavtrack/CV-v0"``, ...) or a task name (``"cv"``,
    ``"maneuver"``, ``"obstacles"``); ``env_kwargs`` go to the environment as in
    ``gym.make_vec`` (``max_steps=30``, ``config=...``, ``render_mode="rgb_array"``, ...).
    As SB3's ``make_vec_env`` does, world i is seeded with ``seed + i`` at the first reset (a
    random seed when None), the action space with ``seed``, and episode returns and lengths are
    reported in ``info["episode"]`` (here by one ``VecMonitor`` around the adapter: the
    adapter, with ``reset_infos``, is ``.unwrapped``).
    """
    env_id = ENV_IDS.get(env_id, env_id)
    if env_id not in ENV_IDS.values():
        raise ConfigError(f"env_id must be one of {sorted(ENV_IDS.values())} or a task name "
                          f"{sorted(ENV_IDS)}, got {env_id!r}")
    if env_kwargs.get("autoreset_mode", AutoresetMode.SAME_STEP) != AutoresetMode.SAME_STEP:
        raise ConfigError("make_vec_env always uses autoreset_mode='SameStep'")
    env_kwargs["autoreset_mode"] = AutoresetMode.SAME_STEP
    venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                        **env_kwargs)
    assert isinstance(venv, UAVTrackingVectorEnv)
    adapter = UAVTrackingSB3VecEnv(venv)
    if seed is not None:
        adapter.action_space.seed(seed)
    adapter.seed(seed)
    return VecMonitor(adapter)


# ------------------------------------------------------------------ info conversion
def _world_keys(info: dict[str, Any]) -> list[str]:
    """The per-world info keys of the vector env (not its masks, final_* or reward_terms)."""
    return [k for k in info if not k.startswith(("_", "final_")) and k != "reward_terms"]


def _merge(now: np.ndarray, final: np.ndarray, done: np.ndarray) -> np.ndarray:
    out = now.copy()
    out[done] = final[done]
    return out


def _per_world_infos(
    info: dict[str, Any], n: int, worlds: list[int] | None = None,
    terms: dict[str, np.ndarray] | None = None, extra: dict[str, list[Any]] | None = None,
) -> list[dict[str, Any]]:
    """Vector-env info arrays as the single environment's info dicts (same keys and Python
    types), for ``worlds`` (all when None), with ``reward_terms`` when ``terms`` is given and
    the per-world values of ``extra`` appended."""
    keys = _world_keys(info)
    # Python float / bool / int where the single env converts, else rows of the arrays.
    cols = [info[k].tolist() if k in _SCALAR_KEYS else list(info[k]) for k in keys]
    if extra:
        keys += list(extra)
        cols += list(extra.values())
    if worlds is not None:
        cols = [[col[i] for i in worlds] for col in cols]
    out = [dict(zip(keys, row, strict=True)) for row in zip(*cols, strict=True)]
    if terms is not None:
        names = list(terms)
        term_cols = [terms[k].tolist() for k in names]
        if worlds is not None:
            term_cols = [[col[i] for i in worlds] for col in term_cols]
        for inf, row in zip(out, zip(*term_cols, strict=True), strict=True):
            inf["reward_terms"] = dict(zip(names, row, strict=True))
    return out
