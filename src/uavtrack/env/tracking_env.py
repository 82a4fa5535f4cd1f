"""Gymnasium environment: a fixed-altitude UAV tracks a ground target among circular obstacles."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uavtrack.config import WorldConfig, world_config
from uavtrack.env.render import draw_world, figure_to_rgb, new_figure, show_human
from uavtrack.env.world import TrackingWorld


class UAVTrackingEnv(gym.Env):
    r"""UAV tracking of a (maneuvering) ground target with obstacle avoidance (Li et al., 2021).

    ## Description
    The UAV flies at a fixed altitude with state (x, y, heading phi, speed v) and is steered by
    acceleration and yaw rate. A ground target moves at 20 m/s on a straight line (CV), a constant
    turn (CT) or random CV/CT segments. Circular threat zones (only in the final task) must be
    avoided; seven range sensors see them. Registered ids:

    | id                             | target motion | obstacles | SPEC role      |
    |--------------------------------|---------------|-----------|----------------|
    | `uavtrack/CV-v0`               | CV            | 0         | sub-task 1     |
    | `uavtrack/Maneuver-v0`         | random CV/CT  | 0         | sub-task 2     |
    | `uavtrack/ManeuverObstacles-v0`| random CV/CT  | 3         | final task     |

    ## Action space
    `Box(-1, 1, (2,), float32)`; values outside are clipped, NaN/inf raise `ValueError`.

    | idx | action              | physical value              |
    |-----|---------------------|-----------------------------|
    | 0   | acceleration        | a = u_0 a_max (5 m/s^2)     |
    | 1   | yaw rate            | omega = u_1 omega_max (pi/4)|

    ## Observation space
    `Box(12,)` float32 (mode ``"paper"``), each about in [-1, 1]:

    | idx  | observation                                  | scaling              |
    |------|----------------------------------------------|----------------------|
    | 0, 1 | UAV x, y                                     | / 1000 m             |
    | 2    | UAV speed v                                  | (v - 25) / 15        |
    | 3    | phi_rel: bearing to target minus heading     | / pi                 |
    | 4    | D: distance to the target                    | / L_T (200 m)        |
    | 5-11 | range readings d_1..d_7 (beams -90..90 deg)  | / L_s (50 m)         |

    Mode ``"relative"`` appends the target's velocity relative to the UAV in the UAV's body frame
    (forward, left), / v_max: `Box(14,)`.

    ## Rewards
    r = 1.0 track + 0.3 course + 0.1 steady + 0.3 safety, all after the step (lambda_4 = 0.3 and
    the collision penalty -33.3 are our tuned [R] values; a collision costs 0.3 x 33.3 = 10):

    - track: -10 if D > L_T; +1 if D <= D_e (20 m); else
      xi1 (D_prev - D)/(v_max dt) - xi2 (D - D_e)/(L_T - D_e)
    - course: -|phi_rel| / pi; steady: -|a| / a_max
    - safety: -33.3 on collision, else -max_n (1 - d_n / L_s)

    ## Starting state
    UAV at the origin, heading uniform in +-30 deg around east, 20 m/s. Target 30-80 m away,
    bearing and heading each within +-45 deg of the UAV heading. Obstacles spread along the
    target's path 100-600 m ahead, up to +-40 m sideways. All draws come from `self.np_random`.

    ## Episode end
    Terminated on collision (closer to an obstacle centre than its radius) or when the target is
    lost (D > L_T). Truncated after `max_steps` (400 steps = 40 s, the fuel limit).

    ## Info
    `uav`, `target` ([x, y, heading, speed]), `distance`, `phi_rel`, `tracking` (D <= D_e),
    `obstacles` ((n, 3) rows [cx, cy, r]), `collided`, `lost`, `step`, and on `step` also
    `reward_terms` (unweighted `track`, `course`, `steady`, `safety`).

    ## Arguments
    `task` ("cv", "maneuver", "obstacles"), `config` (a :class:`WorldConfig`), `render_mode`, and
    any :class:`WorldConfig` field as a keyword. Defaults marked [R] in `uavtrack.config` are our
    reconstruction of values the paper lost.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str | None = "obstacles",
        config: WorldConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if config is None:
            config = world_config(task, **overrides)
        elif overrides:
            config = config.replace(**overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.world = TrackingWorld(config, 1)
        high = self.world.obs_high
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._uav_track: list[np.ndarray] = []
        self._target_track: list[np.ndarray] = []
        self._window: dict = {}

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
        for key in ("distance", "phi_rel"):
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
