"""The off-policy loop (:class:`OffPolicyLoop`, the loop of a :class:`Trainer`): K agents side
by side on K worlds, on the run of train/run.py (its recorder, keep_best and checkpoints).
Agent k is trained on world k; both are seeded with ``seeds[k]`` (the learner derives its own
streams from it), so agent k's run is the same whether it trains alone or in a batch. Every
iteration steps all K worlds once and gives every agent one gradient step (model §4.1,
``rollout.learning_step``). An agent stops when it has finished its episode budget; the others
go on. PPO's loop: on_policy.py; the run directory: :mod:`uavtrack.train.trainer`.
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
from uavtrack.agents.state import OPTIM_PARTS, PARTS
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.errors import TrainingError
from uavtrack.rollout import learning_step
from uavtrack.train.grouping import run_group_size
from uavtrack.train.run import TrainingRun

__all__ = ["OffPolicyLoop", "Trainer"]


class OffPolicyLoop:
    """The off-policy loop of a run: one environment step and one gradient step per
    iteration."""

    parts: tuple[str, ...] = PARTS
    optim_parts: tuple[str, ...] = OPTIM_PARTS
    learner: OffPolicyLearner
    group_size: int | None = None
    """The agents of one batched learner when the run trains as groups (train/grouping.py:
    speed only), else None: one learner of all the agents."""

    def __init__(self, run: TrainingRun) -> None:
        self.run = run

    def build(self) -> tuple[UAVTrackingVectorEnv, OffPolicyLearner]:
        """The training worlds (one per agent) and the learner: one batched learner, or, for
        a run of more agents than one learner should hold on this machine, a GroupedLearner
        of the same agents (train/grouping.py; the same numbers and files)."""
        run = self.run
        env = UAVTrackingVectorEnv(run.k, config=run.world_cfg, autoreset_mode="SameStep",
                                   make_world=run._make_world())
        obs_dim, seeds, device = run.world_cfg.obs_dim, run.settings.seeds, run.settings.device
        cfgs = configs_of(ReplayConfig, run.cfgs, "the off-policy loop")
        size = run_group_size([c.algo for c in cfgs], [c.noise for c in cfgs],
                              cfgs[0].hidden, cfgs[0].batch_size, obs_dim, device)
        self.group_size = size
        self.learner = (make_learner(obs_dim, 2, cfgs, seeds, device=device) if size is None
                        else GroupedLearner(obs_dim, 2, cfgs, seeds, size, device=device))
        return env, self.learner

    def world_seeds(self) -> list[int | None]:
        """World k's first reset: agent k's seed."""
        return list(self.run.settings.seeds)

    def started(self) -> None:
        """Nothing to add to the run's start."""

    def advance(self, bar: Any, t0: float) -> None:
        """One step of the loop: an environment step and a gradient step for every active
        agent."""
        finished = self._iteration()
        self.run.wall = time.perf_counter() - t0
        if finished.any():
            self._record_episodes(finished, bar)

    def _iteration(self) -> np.ndarray:
        """One environment step and one gradient step for every active agent; returns the
        agents whose episode just ended."""
        run = self.run
        active = run.active
        it = learning_step(self.learner, run.env, run.obs, active, run.step + 1, run.shield)
        run.step += 1
        self._guard(it.losses, active & self.learner.ready())
        run.recorder.step_losses(run.step, it.losses)
        run.stats.add(it.outcome, it.action, active)
        run.obs = it.obs
        return it.outcome.done & active

    def _record_episodes(self, finished: np.ndarray, bar: Any) -> None:
        run = self.run
        metrics = run.stats.metrics()
        for i in np.flatnonzero(finished):
            run.recorder.episode(int(i), int(i), int(run.episodes[i]), run.step, run.wall,
                                 metrics)
        if run.recorder.tb is not None:  # before episode_start: this episode's noise scale
            run.recorder.episodes_ended(run.step, np.flatnonzero(finished), metrics,
                                        self.learner.exploration_scale())
        run.stats.clear(finished)
        run.episodes += finished
        run.active &= run.episodes < run.settings.episodes
        self.learner.episode_start(finished & run.active, run.episodes + run.noise_offset)
        run.recorder.progress(bar, int(finished.sum()), run.step, run.wall)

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
                raise TrainingError(f"non-finite {name} at env step {self.run.step} for agents "
                                    f"{bad.tolist()}; {self.run._kept()}")


class Trainer(TrainingRun):
    """A run of the off-policy loop (what ``trainer_class`` gives for ddpg, mn-ddpg, td3 and
    sac agents)."""

    loop_class = OffPolicyLoop
