"""One team world as a PettingZoo ``ParallelEnv``: its agents are the UAVs.

``parallel_env(num_uavs=2, num_targets=2, ...)`` (any :class:`~uavtrack.config.WorldConfig`
field as a keyword) flies one :class:`~uavtrack.env.team_world.TeamWorld`. Agent ``"uav_m"``
observes its own observation toward its target and its nearest teammates, acts with
[acceleration, yaw rate] in [-1, 1] and earns the single world's reward. A UAV that collides
(an obstacle, or a teammate nearer than ``separation``) is terminated and leaves ``agents``;
the others fly on. A lost target terminates every UAV; the time limit truncates them all.
``infos[agent]`` holds the single world's info toward its target, plus ``uav_collided``,
``assigned_target``, and the team's ``target_tracked`` / ``target_lost``.

(The CLI's ``--agent k`` means something else: the policy of a run's k-th seed.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from uavtrack.config import WorldConfig, world_config
from uavtrack.env.render import draw_team, figure_to_rgb, new_figure
from uavtrack.env.team_world import TeamWorld
from uavtrack.env.tracking_env import check_action
from uavtrack.errors import ConfigError


class TeamParallelEnv(ParallelEnv):
    """A team world of ``config.num_uavs`` UAVs; see the module docstring."""

    metadata: dict[str, Any] = {"name": "uavtrack_multi_v0", "render_modes": ["rgb_array"],
                                "is_parallelizable": True}

    def __init__(self, config: WorldConfig, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.world = TeamWorld(config, 1)
        self.possible_agents = [f"uav_{m}" for m in range(config.num_uavs)]
        self.agents: list[str] = []
        high = self.world.obs_high
        self._observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
                               for a in self.possible_agents}
        self._rng = seeding.np_random()[0]
        self._tracks: list[np.ndarray] = []

    def observation_space(self, agent: str) -> spaces.Box:
        self._index(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        self._index(agent)
        return self._action_spaces[agent]

    def _index(self, agent: str) -> int:
        if agent not in self.possible_agents:
            raise ConfigError(f"unknown agent {agent!r}; this team has {self.possible_agents}")
        return self.possible_agents.index(agent)

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng = seeding.np_random(seed)[0]
            for i, space in enumerate(self._action_spaces.values()):
                space.seed(seed + i)
        self.world.reset_world(0, self._rng)
        self.agents = list(self.possible_agents)
        self._tracks = [self._snapshot()]
        obs = self.world.observation()
        return ({a: obs[m] for m, a in enumerate(self.agents)},
                self._infos(self.agents))

    def step(self, actions: dict[str, Any]) -> tuple[
            dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        if not self.agents:
            raise ConfigError("every UAV is done: call reset() before step()")
        u = np.zeros((len(self.possible_agents), 2))
        for agent in self.agents:
            if agent not in actions:
                raise ConfigError(f"no action for {agent!r} (agents in play: {self.agents})")
            u[self._index(agent)] = check_action(actions[agent], (2,))
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ConfigError(f"actions for agents not in play: {sorted(unknown)}")
        reward, _, terminated, truncated = self.world.step(u)
        self._tracks.append(self._snapshot())
        obs = self.world.observation()
        playing = self.agents
        out = (
            {a: obs[self._index(a)] for a in playing},
            {a: float(reward[self._index(a)]) for a in playing},
            {a: bool(terminated[self._index(a)]) for a in playing},
            {a: bool(truncated[self._index(a)]) for a in playing},
            self._infos(playing),
        )
        self.agents = [a for a in playing if not (out[2][a] or out[3][a])]
        return out

    def _infos(self, agents: list[str]) -> dict[str, dict[str, Any]]:
        info = self.world.info()
        team = self.world.team_info()
        infos = {}
        for agent in agents:
            m = self._index(agent)
            infos[agent] = {k: v[m] for k, v in info.items()}
            infos[agent].update(target_tracked=team["target_tracked"][0],
                                target_lost=team["target_lost"][0])
        return infos

    def _snapshot(self) -> np.ndarray:
        return np.concatenate([self.world.uav.ravel(), self.world.world_targets.ravel()])

    def render(self) -> np.ndarray | None:
        """A top-down picture of the episode so far (rgb_array)."""
        if self.render_mode is None:
            return None
        m, k = self.config.num_uavs, self.config.num_targets
        track = np.array(self._tracks)
        uavs = track[:, : 4 * m].reshape(-1, m, 4).transpose(1, 0, 2)
        targets = track[:, 4 * m :].reshape(-1, k, 4).transpose(1, 0, 2)
        fig, ax = new_figure()
        draw_team(ax, uavs, targets, self.world.obstacles[0], self.world.out,
                  self.config.eligible_distance)
        ax.set_title(f"step {int(self.world.steps[0])}")
        return figure_to_rgb(fig)

    def close(self) -> None:
        self.world.close()

    def state(self) -> np.ndarray:
        """The global state: every UAV's and target's [x, y, heading, speed]."""
        return self._snapshot()


def parallel_env(num_uavs: int = 2, num_targets: int = 2, task: str = "multi",
                 render_mode: str | None = None, **overrides: Any) -> TeamParallelEnv:
    """A PettingZoo ParallelEnv of one team world (``task``'s fields, then ``overrides``)."""
    cfg = world_config(task, **{"num_uavs": num_uavs, "num_targets": num_targets, **overrides})
    return TeamParallelEnv(cfg, render_mode=render_mode)
