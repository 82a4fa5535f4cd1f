"""One step of N worlds, and the statistics of their episodes (docs/model.md §5).

The single definition of what a step yields and of every episode metric, shared by training
(``train/off_policy.py``), evaluation (``evaluation.py``) and the benchmarks:

- :func:`step_world` steps a :class:`TrackingWorld` without resets (evaluation: each world
  flies one episode); :func:`step_env` steps a SameStep-autoreset vector env (training: an
  ended episode's world starts its next episode in the same step);
- both return a :class:`StepOutcome` of the episodes that took the step;
- :func:`learning_step` is the training iteration: act with exploration, step, store the
  transition, one gradient step;
- :class:`EpisodeStats` sums the outcomes of each world's current episode into the metrics.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.env.vector_env import UAVTrackingVectorEnv, final_next_obs
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import TrainingError

if TYPE_CHECKING:
    from uavtrack.agents.losses import OffPolicyLosses
    from uavtrack.agents.protocols import OffPolicyLearner
    from uavtrack.safety import SafetyFilter

METRICS = ("return", "success", "tracking_ratio", "mean_distance", "collided", "lost",
           "mean_abs_accel", "length")
"""Per-episode metrics (docs/model.md §5): return (sum of rewards); success (reached the time
limit without collision or loss); tracking_ratio (share of steps with D <= D_e); mean_distance
(mean D after each step); collided; lost; mean_abs_accel (mean |a| in m/s^2 of the commanded,
clipped acceleration); length (steps)."""


class StepOutcome(NamedTuple):
    """What one step did to the episodes that took it, each (N,) unless noted, taken before any
    automatic reset: where an episode ended these are its last values."""

    next_obs: np.ndarray
    """(N, obs_dim) float32: the observation the step led to (the transition's s')."""
    reward: np.ndarray
    terminated: np.ndarray
    """Collision or target lost: no bootstrap through it."""
    truncated: np.ndarray
    """Time limit reached without termination."""
    distance: np.ndarray
    """D after the step [m]."""
    collided: np.ndarray
    lost: np.ndarray

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


def step_world(world: TrackingWorld, action: np.ndarray) -> StepOutcome:
    """Advance every world of ``world`` by ``action`` (N, 2); no resets."""
    reward, _, terminated, truncated = world.step(action)
    return StepOutcome(world.observation(), reward, terminated, truncated, world.distance.copy(),
                       world.collided.copy(), world.lost.copy())


def step_env(env: UAVTrackingVectorEnv, action: np.ndarray) -> tuple[np.ndarray, StepOutcome]:
    """Step a SameStep-autoreset vector env: (observation to act on next, outcome of the step).

    Where an episode ended, the observation to act on already starts the next episode, while
    the outcome holds the ended episode's last observation and values (``info["final_*"]``).
    """
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated | truncated
    # The final info holds every world's values before the resets (the rest did not reset).
    last = info["final_info"] if done.any() else info
    return obs, StepOutcome(final_next_obs(obs, info, done), reward, terminated, truncated,
                            last["distance"], last["collided"], last["lost"])


class LearningStep(NamedTuple):
    """One training iteration of K agents on K worlds."""

    action: np.ndarray
    """(K, 2) float32, with exploration noise, in [-1, 1]."""
    outcome: StepOutcome
    obs: np.ndarray
    """(K, obs_dim): what to act on next (a new episode's first observation where one ended)."""
    losses: OffPolicyLosses


def learning_step(learner: OffPolicyLearner, env: UAVTrackingVectorEnv, obs: np.ndarray,
                  active: np.ndarray, env_step: int,
                  shield: SafetyFilter | None = None) -> LearningStep:
    """Act with exploration, step the worlds, store each active agent's transition, and give it
    one gradient step (docs/model.md §4.1). ``env_step`` (the step about to be taken, from 1)
    only names the step in a :class:`TrainingError` on a non-finite action. With ``shield``,
    the command goes through that safety filter and the transition stores the command the
    world received (its worlds start afresh where an episode ended)."""
    action = learner.act(obs, explore=True, active=active)
    if not np.all(np.isfinite(action)):
        bad = np.flatnonzero(~np.isfinite(action).all(axis=1))
        raise TrainingError(f"non-finite action at env step {env_step} for agents "
                            f"{bad.tolist()}")
    if shield is not None:
        action = shield(obs, action).astype(action.dtype)
    next_obs, out = step_env(env, action)
    if shield is not None and out.done.any():
        shield.reset(np.flatnonzero(out.done))
    learner.observe(obs, action, out.reward, out.next_obs, out.terminated, active)
    losses = learner.update(active)
    return LearningStep(action, out, next_obs, losses)


class EpisodeStats:
    """Running sums of each of N worlds' current episode; :meth:`metrics` turns them into the
    per-episode :data:`METRICS`, :meth:`clear` starts new episodes."""

    SUMS = ("return", "length", "tracked", "distance", "accel")
    FLAGS = ("collided", "lost", "truncated")

    def __init__(self, num_worlds: int, cfg: WorldConfig) -> None:
        self.eligible_distance = cfg.eligible_distance
        self.a_max = cfg.a_max
        self.sums = {name: np.zeros(num_worlds) for name in self.SUMS}
        self.flags = {name: np.zeros(num_worlds, dtype=bool) for name in self.FLAGS}

    def add(self, out: StepOutcome, action: np.ndarray, live: np.ndarray) -> None:
        """Count one step of the worlds in ``live`` (N,) bool; ``action`` (N, 2) as commanded
        (its acceleration is clipped to [-1, 1] before it counts, as the world clips it)."""
        s, f = self.sums, self.flags
        accel = np.abs(np.minimum(np.maximum(action[:, 0], -1.0), 1.0)) * self.a_max
        tracked = out.distance <= self.eligible_distance
        if live.all():  # the common case, without masking (the same values)
            s["return"] += out.reward
            s["length"] += 1.0
            s["tracked"] += tracked
            s["distance"] += out.distance
            s["accel"] += accel
            f["collided"] |= out.collided
            f["lost"] |= out.lost
            f["truncated"] |= out.truncated
            return
        s["return"] += np.where(live, out.reward, 0.0)
        s["length"] += live
        s["tracked"] += live & tracked
        s["distance"] += np.where(live, out.distance, 0.0)
        s["accel"] += np.where(live, accel, 0.0)
        f["collided"] |= live & out.collided
        f["lost"] |= live & out.lost
        f["truncated"] |= live & out.truncated

    def metrics(self) -> dict[str, np.ndarray]:
        """The :data:`METRICS` of every world's episode so far, (N,) float64 each."""
        s, f = self.sums, self.flags
        steps = np.maximum(s["length"], 1.0)
        return {
            "return": s["return"].copy(),
            "success": (f["truncated"] & ~f["collided"] & ~f["lost"]).astype(float),
            "tracking_ratio": s["tracked"] / steps,
            "mean_distance": s["distance"] / steps,
            "collided": f["collided"].astype(float),
            "lost": f["lost"].astype(float),
            "mean_abs_accel": s["accel"] / steps,
            "length": s["length"].copy(),
        }

    def clear(self, mask: np.ndarray) -> None:
        """New episodes start in the worlds of ``mask``."""
        for v in (*self.sums.values(), *self.flags.values()):
            v[mask] = 0

    def state(self) -> dict[str, np.ndarray]:
        """Copies of the running sums and flags (for checkpoints)."""
        return {n: v.copy() for n, v in {**self.sums, **self.flags}.items()}

    def load_state(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`state`; missing flags (older checkpoints, saved between episodes'
        steps where no flag is set) stay False."""
        for name, v in self.sums.items():
            v[...] = arrays[name]
        for name, v in self.flags.items():
            v[...] = arrays.get(name, False)
