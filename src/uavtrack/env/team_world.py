"""W team worlds of M UAVs and N ground targets, on the single-UAV world's core.

:class:`TeamWorld` is a :class:`~uavtrack.env.world.TrackingWorld` whose rows are the W * M
UAVs (row ``w * M + m``): every UAV flies, senses, is disturbed and estimates exactly as the
single UAV does, through the same code. What a team adds (docs/model.md §12):

- N targets per world, each with its own start, turn schedule and ``num_obstacles`` obstacles
  along its path; each UAV row follows the target it is assigned (``assignment``), so its
  observation, reward and estimator are the single world's toward that target;
- the range beams see the other UAVs (discs of radius ``separation / 2``); two UAVs nearer than
  ``separation`` collide; a UAV that collides is out (terminated; its row frozen, invisible to
  the others) and the others fly on;
- a target is tracked when some UAV is within D_e and lost when none is within L_T; a lost
  target ends the team's episode (every UAV terminated), as a lost target ends the single one;
- each UAV observes its k nearest teammates after its own observation.

With M = N = 1 it draws, flies and observes the single world bit for bit.
"""

from __future__ import annotations

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.env.assignment import (
    assignment_cost,
    hungarian_solver,
    injective_maps,
    optimal_assignment,
)
from uavtrack.env.dynamics import (
    HEADING,
    SPEED,
    sample_accelerations,
    sample_turn_schedule,
    wrap_angle,
)
from uavtrack.env.sensors import collided, place_obstacles, range_readings
from uavtrack.env.world import TrackingWorld, drive_targets, path_of
from uavtrack.observation_layout import NEIGHBOUR_VALUES

TEAM_ARRAYS = ("world_targets", "target_seg_end", "target_turn_rates", "target_accel_rates",
               "assigned", "picture", "out", "uav_collided", "target_lost", "target_tracked")
"""The arrays a team world adds to a checkpoint."""
START_SPACING = 4.0
"""UAVs start abreast on the team's heading, this many separation radii apart (20 m by
default): a formation that has just taken over the targets."""
_FAR = 1e9  # where an absent teammate's disc is put: out of every beam's range


class TeamWorld(TrackingWorld):
    """``num_worlds`` worlds of ``cfg.num_uavs`` UAVs and ``cfg.num_targets`` targets."""

    team = True

    def __init__(self, cfg: WorldConfig, num_worlds: int) -> None:
        self.num_worlds, self.m, self.k = num_worlds, cfg.num_uavs, cfg.num_targets
        super().__init__(cfg, num_worlds * self.m)
        w, m, k = num_worlds, self.m, self.k
        segments = self.seg_end.shape[1]
        self.obstacles = np.zeros((self.n, cfg.num_obstacles * k, 3))
        self.world_targets = np.zeros((w * k, 4))
        self.target_seg_end = np.zeros((w * k, segments), dtype=np.int64)
        self.target_turn_rates = np.zeros((w * k, segments))
        self.target_accel_rates = np.zeros((w * k, segments if self.agile else 0))
        self.assigned = np.zeros((w, m), dtype=np.int64)
        self.picture = np.zeros((w, k, 2))  # the team's last fix of each target
        self.out = np.zeros(self.n, dtype=bool)
        self.uav_collided = np.zeros(self.n, dtype=bool)
        self.target_lost = np.zeros((w, k), dtype=bool)
        self.target_tracked = np.zeros((w, k), dtype=bool)
        self._maps = injective_maps(m, k)
        if self._maps is None and cfg.assignment == "hungarian":
            hungarian_solver()  # before any episode: a one-line error if scipy is missing
        # Row j's teammates (local indices, j left out).
        self._mates = np.array([[i for i in range(m) if i != j] for j in range(m)],
                               dtype=np.int64).reshape(m, m - 1)

    # ------------------------------------------------------------------ reset
    def reset_world(self, i: int, rng: np.random.Generator, sense: bool = True) -> None:
        """Draw a new episode for team world ``i``: the team's heading, the targets' starts,
        their schedules, the obstacles along every path, the wind, then each UAV's noise rows
        and disturbances; with one UAV and one target, in the single world's order."""
        cfg = self._episode_config(rng) if self.cfg.randomize else self.cfg
        m, k = self.m, self.k
        rows = i * m + np.arange(m)
        targets = i * k + np.arange(k)
        self._drawn[rows] = True
        self._draw_starts(cfg, rows, targets, rng)
        for t in targets:
            self.target_seg_end[t], self.target_turn_rates[t] = sample_turn_schedule(rng, cfg)
            if self.agile:
                self.target_accel_rates[t] = sample_accelerations(
                    rng, cfg, self.target_turn_rates.shape[1])
        if cfg.num_obstacles > 0:
            paths = [path_of(self.world_targets[t], self.target_seg_end[t],
                             self.target_turn_rates[t],
                             self.target_accel_rates[t] if self.agile else None, cfg)
                     for t in targets]
            self.obstacles[rows] = place_obstacles(rng, cfg, self.uav[rows, :2], paths)
        self._draw_wind_and_noise(cfg, rows, rng)
        for row in rows:
            self._draw_disturbances(int(row), rng, cfg)
        self.steps[rows] = 0
        self.collided[rows] = self.lost[rows] = False
        self.out[rows] = self.uav_collided[rows] = False
        # The mission briefing: where the targets start is known to the team.
        self.picture[i] = self.world_targets[targets, :2]
        self.assigned[i] = self._best_assignment(np.array([i]), self.uav[rows, :2])[0]
        self.target[rows] = self.world_targets[i * k + self.assigned[i]]
        if sense:
            self._sense(rows, new_episode=True)
            self._team_flags()

    def _draw_starts(self, cfg: WorldConfig, rows: np.ndarray, targets: np.ndarray,
                     rng: np.random.Generator) -> None:
        """The team's heading and formation, then each target's start around it."""
        m = self.m
        spread = cfg.uav_heading_spread_deg
        lead = np.deg2rad(rng.uniform(-spread, spread))  # the team's heading: in formation
        offsets = (np.arange(m) - (m - 1) / 2) * START_SPACING * cfg.separation
        for row, offset in zip(rows, offsets, strict=True):
            self.uav[row] = (-offset * np.sin(lead), offset * np.cos(lead), lead,
                             cfg.uav_speed0)
        for t in targets:
            dist_ = rng.uniform(cfg.target_distance_min, cfg.target_distance_max)
            bearing = lead + np.deg2rad(
                rng.uniform(-cfg.target_bearing_spread_deg, cfg.target_bearing_spread_deg))
            t_heading = wrap_angle(lead + np.deg2rad(
                rng.uniform(-cfg.target_heading_spread_deg, cfg.target_heading_spread_deg)))
            self.world_targets[t] = (dist_ * np.cos(bearing), dist_ * np.sin(bearing),
                                     t_heading, cfg.target_speed)

    def _draw_wind_and_noise(self, cfg: WorldConfig, rows: np.ndarray,
                             rng: np.random.Generator) -> None:
        """The world's wind, then each UAV's observation noise rows (zeroed where a
        randomized episode has none)."""
        if cfg.wind_speed > 0:
            w_dir = rng.uniform(-np.pi, np.pi)
            self.wind[rows] = cfg.wind_speed * np.array([np.cos(w_dir), np.sin(w_dir)])
        elif self.cfg.randomize:
            self.wind[rows] = 0.0
        for row in rows:
            if cfg.distance_noise > 0 or cfg.bearing_noise > 0:
                self.obs_noise[row] = rng.standard_normal((cfg.max_steps + 1, 2)) * (
                    cfg.distance_noise, cfg.bearing_noise)
            elif self.cfg.randomize:
                self.obs_noise[row] = 0.0

    def reset_worlds(self, worlds: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """:meth:`reset_world` for each team world in ``worlds`` (with ``rngs[i]``), sensing
        once."""
        for i in worlds:
            self.reset_world(int(i), rngs[i], sense=False)
        worlds = np.asarray(worlds, dtype=np.int64)
        self._sense((worlds[:, None] * self.m + np.arange(self.m)).ravel(), new_episode=True)
        self._team_flags()

    # ------------------------------------------------------------------- step
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """Advance every UAV of every world by one step with ``action`` (W * M, 2); a UAV that
        is out ignores its action and earns nothing."""
        was_out = self.out.copy()
        reward, terms, _, _ = super().step(action)
        self._team_flags()  # a UAV that came down in this step still counted for its target
        self.out |= self.collided
        team_lost = np.repeat(self.target_lost.any(axis=1), self.m)
        terminated = self.out | team_lost
        truncated = (self.steps >= self.cfg.max_steps) & ~terminated
        if was_out.any():
            reward = np.where(was_out, 0.0, reward)
            terms = {name: np.where(was_out, 0.0, term) for name, term in terms.items()}
        if self.k > 1 and self.cfg.assignment == "hungarian":
            self._reassign()
        return reward, terms, terminated, truncated

    def fly(self, accel: np.ndarray, yaw_rate: np.ndarray, wind: np.ndarray) -> np.ndarray:
        new = super().fly(accel, yaw_rate, wind)
        if self.out.any():  # a UAV that is out stays where it came down
            new[self.out] = self.uav[self.out]
        return new

    def _advance_targets(self) -> None:
        steps = np.repeat(self.steps[:: self.m], self.k)  # each target's world's step count
        self.world_targets = drive_targets(
            self.world_targets, self.target_seg_end, self.target_turn_rates,
            self.target_accel_rates if self.agile else None, steps, self.cfg)
        self.target = self.world_targets[self._assigned_rows()]

    def _assigned_rows(self) -> np.ndarray:
        """(W * M,) the row of ``world_targets`` each UAV follows."""
        return (np.arange(self.num_worlds)[:, None] * self.k + self.assigned).ravel()

    def range_and_collision(self, idx: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Beams that see the obstacles and the teammates; a collision with either."""
        cfg = self.cfg
        rows = self._rows[idx]
        uav = self.uav[rows]
        seen = self.obstacles[rows]
        uav_hit = np.zeros(len(rows), dtype=bool)
        if self.m > 1:
            mates = (rows // self.m)[:, None] * self.m + self._mates[rows % self.m]  # (R, M-1)
            present = ~self.out[mates]
            discs = np.empty((len(rows), self.m - 1, 3))
            discs[:, :, :2] = np.where(present[:, :, None], self.uav[mates, :2], _FAR)
            discs[:, :, 2] = np.where(present, cfg.separation / 2, 0.0)
            seen = np.concatenate([seen, discs], axis=1)
            gap = np.hypot(*(self.uav[mates, :2] - uav[:, None, :2]).transpose(2, 0, 1))
            uav_hit = (present & (gap < cfg.separation)).any(axis=1) & ~self.out[rows]
        self.uav_collided[rows] = uav_hit
        readings = range_readings(uav[:, :2], uav[:, HEADING], seen, self.angles,
                                  cfg.sensor_range)
        hit = collided(uav[:, :2], self.obstacles[rows], cfg.collision_margin)
        return readings, hit | uav_hit

    def _team_flags(self) -> None:
        """Each target tracked (some UAV in play within D_e) or lost (none within L_T)."""
        gap = self._uav_target_distances()
        gap = np.where(self.out.reshape(self.num_worlds, self.m)[:, :, None], np.inf, gap)
        nearest = gap.min(axis=1)
        self.target_tracked = nearest <= self.cfg.eligible_distance
        self.target_lost = nearest > self.cfg.detection_range

    def _uav_target_distances(self) -> np.ndarray:
        """(W, M, N) true distance of every UAV to every target of its world."""
        uav = self.uav[:, :2].reshape(self.num_worlds, self.m, 1, 2)
        target = self.world_targets[:, :2].reshape(self.num_worlds, 1, self.k, 2)
        return np.hypot(*(target - uav).transpose(3, 0, 1, 2))

    # ------------------------------------------------------------- assignment
    def _best_assignment(self, worlds: np.ndarray, own: np.ndarray,
                         cost: np.ndarray | None = None) -> np.ndarray:
        """(len(worlds), M): the assignment of least summed distance from the UAVs at ``own``
        (their rows' positions, (len(worlds) * M, 2)) to the team's picture of each target
        (``cost``: that distance, if computed); 'fixed': UAV m -> target m mod N."""
        if self.cfg.assignment == "fixed" or self.k == 1:
            return np.tile(np.arange(self.m) % self.k, (len(worlds), 1))
        if cost is None:
            cost = self._picture_cost(worlds, own)
        return optimal_assignment(cost, self._maps)

    def _picture_cost(self, worlds: np.ndarray, own: np.ndarray) -> np.ndarray:
        """(len(worlds), M, N) distance from the UAVs at ``own`` to the picture."""
        own = own.reshape(len(worlds), self.m, 1, 2)
        return np.hypot(*(self.picture[worlds][:, None] - own).transpose(3, 0, 1, 2))

    def _reassign(self) -> None:
        """Update the picture from the UAVs' fixes, then follow the best assignment where it
        saves more than ``reassign_margin``; a UAV given another target starts its estimate
        afresh."""
        alive = np.flatnonzero(~self.out)
        if alive.size == 0:
            return
        fix = (self.tracker.x[alive, :2] if self.tracker is not None
               else self._target_fix(alive)[0])
        # Each target's fix from the nearest UAV that follows it (with no more UAVs than
        # targets, each target has at most one).
        key = (alive // self.m) * self.k + self.assigned.ravel()[alive]
        if self.m > self.k:
            order = np.lexsort((self.measured[alive, 0], key))
            _, first = np.unique(key[order], return_index=True)
            key, fix = key[order[first]], fix[order[first]]
        self.picture.reshape(-1, 2)[key] = fix
        worlds = np.arange(self.num_worlds)
        cost = self._picture_cost(worlds, self.position)
        best = self._best_assignment(worlds, self.position, cost)
        saving = assignment_cost(cost, self.assigned) - assignment_cost(cost, best)
        switch = saving > self.cfg.reassign_margin
        if not switch.any():
            return
        changed = (self.assigned != best) & switch[:, None]
        self.assigned[switch] = best[switch]
        rows = np.flatnonzero(changed.ravel() & ~self.out)
        self.target[rows] = self.world_targets[self._assigned_rows()[rows]]
        if rows.size:
            self._sense(rows, new_episode=True)

    # ------------------------------------------------------------ observation
    def observe_teammates(self, out: np.ndarray) -> None:
        """Per UAV, its k nearest teammates in play: presence, relative position / L_s (the
        beams' range: beyond it clipped to +-1) and relative velocity / v_max in its body
        frame (absent: zeros); positions as observed."""
        cfg = self.cfg
        m, kn = self.m, cfg.neighbours
        heading, speed = self.uav[:, HEADING], self.uav[:, SPEED]
        cos_h, sin_h = np.cos(heading), np.sin(heading)
        own = np.empty((self.n, 4))  # observed position, velocity
        own[:, :2] = self.position
        own[:, 2], own[:, 3] = speed * cos_h, speed * sin_h
        mates = (self._rows // m)[:, None] * m + self._mates[self._rows % m]  # (n, M-1)
        rel = own[mates] - own[:, None, :]  # (n, M-1, 4)
        gap = rel[..., 0] ** 2 + rel[..., 1] ** 2
        gap[self.out[mates]] = np.inf
        # The k nearest, nearest first (a pair's one teammate needs no sorting).
        nearest = (np.argsort(gap, axis=1, kind="stable")[:, :kn] if m > 2
                   else np.zeros((self.n, 1), dtype=np.int64))
        pick = self._rows[:, None], nearest
        rel, present = rel[pick], np.isfinite(gap[pick])  # (n, k, 4), (n, k)
        block = out.reshape(self.n, kn, NEIGHBOUR_VALUES)
        c, s_ = cos_h[:, None], sin_h[:, None]
        block[..., 0] = present
        block[..., 1] = (c * rel[..., 0] + s_ * rel[..., 1]) / cfg.sensor_range
        block[..., 2] = (-s_ * rel[..., 0] + c * rel[..., 1]) / cfg.sensor_range
        block[..., 3] = (c * rel[..., 2] + s_ * rel[..., 3]) / cfg.v_max
        block[..., 4] = (-s_ * rel[..., 2] + c * rel[..., 3]) / cfg.v_max
        block[~present] = 0.0

    # ------------------------------------------------------------------- info
    def info(self) -> dict[str, np.ndarray]:
        """Per UAV row: the single world's keys toward its target, plus ``uav_collided``,
        ``out``, ``assigned_target``; ``cost`` also grows near a teammate."""
        info = super().info()
        info["cost"] = np.maximum(info["cost"], self._teammate_cost())
        info["uav_collided"] = self.uav_collided.copy()
        info["out"] = self.out.copy()
        info["assigned_target"] = self.assigned.ravel().copy()
        return info

    def team_info(self) -> dict[str, np.ndarray]:
        """Per world: the targets (W, N, 4) and which are tracked and lost (W, N)."""
        return {"targets": self.world_targets.reshape(self.num_worlds, self.k, 4).copy(),
                "target_tracked": self.target_tracked.copy(),
                "target_lost": self.target_lost.copy()}

    def _teammate_gap(self) -> np.ndarray:
        """(W * M,) distance from each UAV to the edge of its nearest teammate's disc
        (radius ``separation / 2``) in play; inf without one."""
        mates = (self._rows // self.m)[:, None] * self.m + self._mates[self._rows % self.m]
        centre = self.uav[mates, :2] - self.uav[:, None, :2]
        gap = np.hypot(centre[..., 0], centre[..., 1]) - self.cfg.separation / 2
        return np.where(self.out[mates], np.inf, gap).min(axis=1)

    def _teammate_cost(self) -> np.ndarray:
        """(W * M,) 1 on a UAV-UAV collision, else max(0, 1 - gap / cost_clearance) with gap
        the distance to the nearest teammate in play beyond ``separation``."""
        if self.m == 1:
            return np.zeros(self.n)
        gap = self._teammate_gap() - self.cfg.separation / 2
        near = np.clip(1.0 - gap / self.cfg.cost_clearance, 0.0, 1.0)
        return np.where(self.uav_collided, 1.0, np.where(self.out, 0.0, near))

    # ------------------------------------------------------------ checkpoints
    def state_arrays(self) -> dict[str, np.ndarray]:
        arrays = super().state_arrays()
        arrays.update({f"team.{n}": np.array(getattr(self, n)) for n in TEAM_ARRAYS})
        return arrays

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        super().load_state_arrays(arrays)
        for n in TEAM_ARRAYS:
            getattr(self, n)[...] = arrays[f"team.{n}"]


