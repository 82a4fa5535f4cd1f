"""The off-policy loop (:class:`Trainer`): K agents side by side on K worlds, on the run of
train/run.py (its recorder, keep_best and checkpoints). Agent k is trained on world k; both are
seeded with ``seeds[k]`` (the learner derives its own streams from it), so agent k's run is the
same whether it trains alone or in a batch. Every iteration steps all K worlds once and gives
every agent one gradient step (model §4.1, ``rollout.learning_step``). An agent stops when it
has finished its episode budget; the others go on. PPO's loop: on_policy.py; the run
directory: :mod:`uavtrack.train.trainer`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uavtrack.agents.config import ReplayConfig, configs_of
from uavtrack.agents.grouped import GroupedLearner
from uavtrack.agents.learners import make_learner
from uavtrack.agents.losses import OffPolicyLosses
from uavtrack.agents.protocols import OffPolicyLearner
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.errors import TrainingError
from uavtrack.rollout import learning_step
from uavtrack.train.grouping import run_group_size
from uavtrack.train.run import TrainingRun

__all__ = ["Trainer"]


class Trainer(TrainingRun):
    """The off-policy loop: one environment step and one gradient step per iteration."""

    learner: OffPolicyLearner
    group_size: int | None = None
    """The agents of one batched learner when the run trains as groups (train/grouping.py:
    speed only), else None: one learner of all the agents."""

    def _build(self) -> tuple[UAVTrackingVectorEnv, OffPolicyLearner]:
        """The training worlds (one per agent) and the learner: one batched learner, or, for
        a run of more agents than one learner should hold on this machine, a GroupedLearner
        of the same agents (train/grouping.py; the same numbers and files)."""
        env = UAVTrackingVectorEnv(self.k, config=self.world_cfg, autoreset_mode="SameStep",
                                   make_world=self._make_world())
        obs_dim, seeds, device = self.world_cfg.obs_dim, self.settings.seeds, self.settings.device
        cfgs = configs_of(ReplayConfig, self.cfgs, "the off-policy loop")
        size = run_group_size([c.algo for c in cfgs], [c.noise for c in cfgs],
                              cfgs[0].hidden, cfgs[0].batch_size, obs_dim, device)
        self.group_size = size
        if size is None:
            return env, make_learner(obs_dim, 2, cfgs, seeds, device=device)
        return env, GroupedLearner(obs_dim, 2, cfgs, seeds, size, device=device)

    def _advance(self, bar: Any, t0: float) -> None:
        """One step of the loop: an environment step and a gradient step for every active
        agent."""
        finished = self._iteration()
        self.wall = time.perf_counter() - t0
        if finished.any():
            self._record_episodes(finished, bar)

    def _iteration(self) -> np.ndarray:
        """One environment step and one gradient step for every active agent; returns the
        agents whose episode just ended."""
        active = self.active
        it = learning_step(self.learner, self.env, self.obs, active, self.step + 1,
                           self.shield)
        self.step += 1
        self._guard(it.losses, active & self.learner.ready())
        self.recorder.step_losses(self.step, it.losses)
        self.stats.add(it.outcome, it.action, active)
        self.obs = it.obs
        return it.outcome.done & active

    def _record_episodes(self, finished: np.ndarray, bar: Any) -> None:
        metrics = self.stats.metrics()
        for i in np.flatnonzero(finished):
            self.recorder.episode(int(i), int(i), int(self.episodes[i]), self.step, self.wall,
                                  metrics)
        if self.recorder.tb is not None:  # before episode_start: this episode's noise scale
            self.recorder.episodes_ended(self.step, np.flatnonzero(finished), metrics,
                                         self.learner.exploration_scale())
        self.stats.clear(finished)
        self.episodes += finished
        self.active &= self.episodes < self.settings.episodes
        self.learner.episode_start(finished & self.active, self.episodes + self.noise_offset)
        self.recorder.progress(bar, int(finished.sum()), self.step, self.wall)

    def _guard(self, losses: OffPolicyLosses, learned: np.ndarray) -> None:
        """Stop on the first non-finite loss, naming the step and the quantity.

        ``learned`` (K,) marks the agents that took a gradient step: the learner reports NaN
        for a loss it did not compute, so NaN counts as a failure only where the step was taken
        (an actor step also needs the agent's policy delay to have come round and its critic
        warm-up to be over).
        """
        taken = {"critic_loss": learned, "actor_loss": learned & self.learner.actor_step_due()}
        for name, mask in taken.items():  # SAC's entropy terms are finite where these are
            values = getattr(losses, name)
            if not np.all(np.isfinite(values[mask])):
                bad = np.flatnonzero(mask & ~np.isfinite(values))
                raise TrainingError(f"non-finite {name} at env step {self.step} for agents "
                                    f"{bad.tolist()}; {self._kept()}")
