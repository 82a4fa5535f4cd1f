"""Gymnasium environment: a fixed-altitude UAV tracks a ground target among circular obstacles."""

from __future__ import annotations

import sys
from types import FrameType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uavtrack.config import TASKS, WorldConfig, world_config
from uavtrack.env.render import draw_world, figure_to_rgb, new_figure, show_human
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError

# The class docstring, Gymnasium-style, with every number taken from the WorldConfig defaults
# (the ``{c.field}`` placeholders name the field), so documentation and model cannot drift; the
# model itself is documented in docs/model.md §1-3.
_DOC = r"""UAV tracking of a (maneuvering) ground target with obstacle avoidance (Li et al., 2021).

    ## Description
    The UAV flies at a fixed altitude with state (x, y, heading phi, speed v) and is steered by
    acceleration and yaw rate. A ground target moves at {c.target_speed:g} m/s on a straight
    line (CV), a constant turn (CT) or random CV/CT segments. Circular threat zones (only in
    the final task) must be avoided; {n_beams} range sensors see them. Registered ids:

    | id                             | target motion | obstacles | role (model §2) |
    |--------------------------------|---------------|-----------|-----------------|
    | `uavtrack/CV-v0`               | CV            | 0         | sub-task 1      |
    | `uavtrack/Maneuver-v0`         | random CV/CT  | 0         | sub-task 2      |
    | `uavtrack/ManeuverObstacles-v0`| random CV/CT  | {n_obstacles:<9} | final task      |

    ## Action space
    `Box(-1, 1, (2,), float32)`; values outside are clipped, NaN/inf raise `ValueError`.

    | idx | action       | physical value                                   |
    |-----|--------------|--------------------------------------------------|
    | 0   | acceleration | a = u_0 a_max (a_max = {c.a_max:g} m/s^2)              |
    | 1   | yaw rate     | omega = u_1 omega_max (omega_max = {c.omega_max:.4g} rad/s) |

    ## Observation space
    `Box({obs_dim},)` float32 (observation ``"paper"``), each about in [-1, 1]:

    | idx | observation | scaling (field) |
    |-----|-------------|-----------------|
{observation_rows}

    Observation ``"relative"`` appends the target's velocity relative to the UAV in the UAV's
    body frame (forward, left), / v_max: `Box({obs_dim_relative},)`.

    ## Rewards
    r = {w[0]:g} track + {w[1]:g} course + {w[2]:g} steady + {w[3]:g} safety (reward_weights),
    all after the step:

    - track: {c.lost_penalty:g} if D > L_T (lost_penalty); +1 if D <= D_e
      ({c.eligible_distance:g} m, eligible_distance); else
      xi1 (D_prev - D)/(v_max dt) - xi2 (D - D_e)/(L_T - D_e), xi1 = {c.xi1:g}, xi2 = {c.xi2:g}
    - course: -|phi_rel| / pi; steady: -|a| / a_max
    - safety: {c.collision_penalty:g} on collision (collision_penalty), else
      -max_n (1 - d_n / L_s)

    ## Starting state
    UAV at the origin, heading uniform in +-{c.uav_heading_spread_deg:g} deg around east,
    {c.uav_speed0:g} m/s. Target {c.target_distance_min:g}-{c.target_distance_max:g} m away,
    bearing within +-{c.target_bearing_spread_deg:g} deg and heading within
    +-{c.target_heading_spread_deg:g} deg of the UAV heading. Obstacles (radius
    {c.obstacle_radius_min:g}-{c.obstacle_radius_max:g} m) lie along the target's path
    {c.obstacle_along_min:g}-{c.obstacle_along_max:g} m ahead, up to +-{c.obstacle_lateral:g} m
    sideways. All draws come from `self.np_random`.

    ## Episode end
    Terminated on collision (closer to an obstacle centre than its radius) or when the target is
    lost (D > L_T). Truncated after `max_steps` ({c.max_steps} steps of {c.dt:g} s, the fuel
    limit); `gym.make(id, max_episode_steps=N)` sets `max_steps = N` as well.

    ## Info
    `uav`, `target` ([x, y, heading, speed]), `distance`, `phi_rel`, `tracking` (D <= D_e),
    `obstacles` ((n, 3) rows [cx, cy, r]), `collided`, `lost`, `step`, `cost` (1 on a
    collision, else max(0, 1 - gap / {c.cost_clearance:g} m), gap to the nearest obstacle
    edge: the Safety-Gymnasium per-step cost), and on `step` also
    `reward_terms` (unweighted `track`, `course`, `steady`, `safety`); `target_measurement`
    ([range, bearing] as measured, NaN on a missed detection), `uav_position_measured`, and
    with the estimator `target_estimate` ([x, y, vx, vy]) and `target_estimate_cov_trace`.

    ## Disturbances
    Off by default: gusts, GNSS error, range/bearing noise, missed detections, beam noise and
    dropouts, actuator lag, agile targets, domain randomisation, and the IMM target estimator
    with observation ``"estimated"`` ({obs_dim_estimated} values; ``"estimated-imu"`` adds the
    airframe's response, {obs_dim_imu} values), all WorldConfig fields
    (docs/model.md §8); `uavtrack/ManeuverObstaclesField-v0` is the final task under the
    "field" conditions.

    ## Arguments
    `task` ("cv", "maneuver", "obstacles"), `config` (a :class:`WorldConfig`), `render_mode`, and
    any :class:`WorldConfig` field as a keyword. Every value above is a WorldConfig default;
    docs/model.md marks which the paper states [P] and which are our reconstruction [R].
    """


def _doc() -> str:
    c = WorldConfig()
    rows = "\n".join(f"    | {f.indices()} | {f.meaning} | {f.scaling.format(c=c)} |"
                     for f in c.observation_layout.fields)
    return _DOC.format(
        c=c, w=c.reward_weights, n_beams=len(c.sensor_angles_deg), observation_rows=rows,
        obs_dim=c.obs_dim,
        obs_dim_relative=c.replace(observation="relative").obs_dim,
        obs_dim_estimated=c.replace(observation="estimated").obs_dim,
        obs_dim_imu=c.replace(observation="estimated-imu").obs_dim,
        n_obstacles=TASKS["obstacles"]["num_obstacles"])


class UAVTrackingEnv(gym.Env):
    __doc__ = _doc()

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str | None = "obstacles",
        config: WorldConfig | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        **overrides: Any,
    ) -> None:
        if max_episode_steps is None:
            max_episode_steps = _time_limit_of_make()
        if max_episode_steps is not None:  # as the vector env: the world ends episodes there
            overrides.setdefault("max_steps", max_episode_steps)
        if config is None:
            config = world_config(task, **overrides)
        elif overrides:
            config = config.replace(**overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be one of {self.metadata['render_modes']}, "
                              f"got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.world = self._make_world(config)
        high = self.world.obs_high
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._uav_track: list[np.ndarray] = []
        self._target_track: list[np.ndarray] = []
        self._window: dict = {}

    def _make_world(self, config: WorldConfig) -> TrackingWorld:
        """The one world this env holds (the 3D env, env/flight3d.py, flies another kind)."""
        return TrackingWorld(config, 1)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.world.reset_world(0, self.np_random)
        self._uav_track = [self.world.uav[0].copy()]
        self._target_track = [self.world.target[0].copy()]
        if self.render_mode == "human":
            self.render()
        return self.world.observation()[0], self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.world.ready:
            raise gym.error.ResetNeeded("call reset() before step()")
        u = check_action(action, (2,))
        reward, terms, terminated, truncated = self.world.step(u[None, :])
        self._uav_track.append(self.world.uav[0].copy())
        self._target_track.append(self.world.target[0].copy())
        info = self._info()
        info["reward_terms"] = {k: float(v[0]) for k, v in terms.items()}
        if self.render_mode == "human":
            self.render()
        return (self.world.observation()[0], float(reward[0]), bool(terminated[0]),
                bool(truncated[0]), info)

    def _info(self) -> dict[str, Any]:
        info = {k: v[0] for k, v in self.world.info().items()}
        for key in ("distance", "phi_rel", "cost"):
            info[key] = float(info[key])
        for key in ("tracking", "collided", "lost"):
            info[key] = bool(info[key])
        info["step"] = int(info["step"])
        return info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        fig, ax = new_figure()
        draw_world(ax, np.array(self._uav_track), np.array(self._target_track),
                   self.world.obstacles[0], self.world.angles, self.world.readings[0],
                   self.config.eligible_distance)
        ax.set_title(f"step {int(self.world.steps[0])}  D = {self.world.distance[0]:.1f} m")
        if self.render_mode == "rgb_array":
            return figure_to_rgb(fig)
        show_human(fig, self._window)
        return None

    def close(self) -> None:
        if self._window:
            import matplotlib.pyplot as plt

            plt.close(self._window.pop("window"))


def _time_limit_of_make() -> int | None:
    """The ``max_episode_steps`` of the ``gymnasium.make`` call now constructing this env, if any.

    ``gym.make`` keeps that argument for its ``TimeLimit`` wrapper and does not pass it to the
    environment, whose world would still end every episode at ``max_steps`` (and draw its turn
    schedule for that many steps). It is read from ``make``'s frame (the class is its own
    creator, so ``make`` calls ``__init__`` directly); anything else, -1 included, is None.
    """
    from gymnasium.envs.registration import make

    frame: FrameType | None = sys._getframe(1)
    for _ in range(4):  # _time_limit_of_make <- __init__ (<- a subclass's __init__) <- make
        frame = frame.f_back if frame is not None else None
        if frame is None:
            return None
        if frame.f_code is make.__code__:
            value = frame.f_locals.get("max_episode_steps")
            return value if isinstance(value, int) and value > 0 else None
    return None


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as a float64 array of ``shape``; NaN/inf or a wrong shape raise ValueError."""
    try:
        u = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numeric with shape {shape}, got {action!r}") from None
    if u.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {u.shape}: {action!r}")
    if not np.isfinite(u).all():
        raise ValueError(f"action must be finite, got {action!r}")
    return u
