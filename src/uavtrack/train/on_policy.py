"""Training K PPO agents, each in ``n_worlds`` worlds of one batched world (docs/model.md §4.4).

The run directory is the off-policy trainer's (train/trainer.py: config.json, metrics.csv with
one row per finished episode and the same columns, eval.csv, validation.csv with ``keep_best``,
resumable checkpoints, policy.json/.safetensors, final_eval.json); :class:`PPOTrainer` is the
run of train/run.py (its recorder, keep_best and checkpoints) with another loop,
:class:`OnPolicyLoop`. What differs:

- the K agents' worlds are one :class:`UAVTrackingVectorEnv` of K * W worlds (agent k owns
  worlds ``k W .. (k + 1) W - 1``); world w of agent k starts from the seed
  ``SeedSequence([s_k, w]).generate_state(1, uint64)``, and continues from its own generator;
- one iteration: ``n_steps`` batched env steps (every world acts once per step), then
  ``n_epochs`` passes of minibatch updates (agents/ppo.py);
- ``env_step`` (metrics.csv, eval.csv, ``eval_interval``, ``checkpoint_interval``) counts each
  agent's transitions, W per batched step, as for the off-policy learners (one per step);
  evaluations and checkpoints happen at the first iteration end past each interval;
- ``episodes`` is each agent's budget of finished episodes over all its worlds; the agent stops
  at the env step where it finishes the last one (its running episodes and that iteration's
  update are dropped). Episodes that end at the same step are counted in world order;
- a truncated episode (400 steps) is bootstrapped: its last reward gets ``gamma V(final obs)``
  added (SB3's trick); a terminated one is not.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from uavtrack.agents.config import PPOConfig, configs_of
from uavtrack.agents.losses import OnPolicyLosses
from uavtrack.agents.ppo import PPO_OPTIM_PARTS, PPO_PARTS, Acting, PPOLearner, Rollout
from uavtrack.agents.protocols import OnPolicyLearner
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.errors import ConfigError, TrainingError
from uavtrack.rollout import StepOutcome, step_env
from uavtrack.train.run import TrainingRun


def world_seeds(seed: int, worlds: int) -> list[int]:
    """The first-reset seeds of an agent's ``worlds`` training worlds (module docstring)."""
    return [int(np.random.SeedSequence([int(seed), w]).generate_state(1, np.uint64)[0])
            for w in range(worlds)]


class OnPolicyLoop:
    """PPO's loop of a run, in the off-policy trainer's run directory; see the module
    docstring."""

    parts: tuple[str, ...] = PPO_PARTS
    optim_parts: tuple[str, ...] = PPO_OPTIM_PARTS
    learner: OnPolicyLearner
    rollout: Rollout
    """The current rollout's steps (n_steps x every world)."""

    def __init__(self, run: TrainingRun) -> None:
        self.run = run

    def build(self) -> tuple[UAVTrackingVectorEnv, OnPolicyLearner]:
        run = self.run
        if run.flight is not None:
            raise ConfigError("PPO does not train in 3D: its many worlds per agent would each "
                              "be a flight simulation; use ddpg, mn-ddpg, td3 or sac")
        cfgs = configs_of(PPOConfig, run.cfgs, "PPO's loop")
        learner = PPOLearner(run.world_cfg.obs_dim, 2, cfgs, run.settings.seeds,
                             device=run.settings.device)
        env = UAVTrackingVectorEnv(run.k * learner.n_worlds, config=run.world_cfg,
                                   autoreset_mode="SameStep")
        self.rollout = Rollout.empty(learner.n_steps, env.num_envs, run.world_cfg.obs_dim, 2)
        self._gamma = np.repeat(learner.gamma, learner.n_worlds).astype(np.float32)
        self.learner = learner
        return env, learner

    def world_seeds(self) -> list[int | None]:
        w = self.learner.n_worlds
        return [s for seed in self.run.settings.seeds for s in world_seeds(seed, w)]

    def started(self) -> None:
        """The first observations enter the running statistics."""
        self.learner.record_obs_statistics(self.run.obs, self.run.active)

    # --------------------------------------------------------------------------- the loop
    def advance(self, bar: Any, t0: float) -> None:
        """One rollout in every world, then the update of the agents still active (the
        driver: TrainingRun.evaluations)."""
        run, learner = self.run, self.learner
        for t in range(learner.n_steps):
            self._rollout_step(t, bar, t0)
            if not run.active.any():
                return
        advantages, returns = learner.advantages(self.rollout, learner.normalized(run.obs))
        losses = learner.update(self.rollout, advantages, returns, run.active)
        self._check_losses(losses)
        run.recorder.update_losses(run.step, losses, run.active)

    def _rollout_step(self, t: int, bar: Any, t0: float) -> None:
        """Step ``t`` of the rollout: act, step every world, store the step in the rollout."""
        run = self.run
        acting = self._act()
        # Through the safety filter, PPO keeps its own sample and its probability: the
        # filter is part of the environment it acts in (docs/model.md §10).
        sent = acting.action if run.shield is None else run.shield(run.obs, acting.action)
        run.obs, out = step_env(run.env, sent)
        if run.shield is not None and out.done.any():
            run.shield.reset(np.flatnonzero(out.done))
        self.learner.record_obs_statistics(run.obs, run.active)  # first, as VecNormalize
        reward = self._reward(out)
        buf = self.rollout
        buf.obs[t], buf.actions[t], buf.values[t] = acting.obs, acting.sample, acting.value
        buf.log_probs[t], buf.rewards[t], buf.dones[t] = acting.log_prob, reward, out.done
        w = self.learner.n_worlds
        run.step += w
        run.wall = time.perf_counter() - t0
        live = np.repeat(run.active, w)
        run.stats.add(out, sent, live)
        if (out.done & live).any():
            self._record_worlds(out.done & live, bar)

    def _act(self) -> Acting:
        """The learner's actions on the current observations (TrainingError if not finite)."""
        acting = self.learner.act(self.run.obs)
        if not np.all(np.isfinite(acting.action)):
            w = self.learner.n_worlds
            bad = np.unique(np.flatnonzero(~np.isfinite(acting.action).all(axis=1)) // w)
            raise TrainingError(f"non-finite action at env step {self.run.step + w} for agents "
                                f"{bad.tolist()}")
        return acting

    def _reward(self, out: StepOutcome) -> np.ndarray:
        """The step's rewards (N,), bootstrapped through the time limit (SB3's trick)."""
        reward = out.reward.astype(np.float32)
        if out.truncated.any():
            learner = self.learner
            final = learner.values(learner.normalized(out.next_obs))
            cut = out.truncated
            reward[cut] += self._gamma[cut] * final[cut]
        return reward

    def _check_losses(self, losses: OnPolicyLosses) -> None:
        """Stop on the first non-finite loss of an agent that learned."""
        run = self.run
        for name, values in losses._asdict().items():
            bad = np.flatnonzero(run.active & ~np.isfinite(values))
            if bad.size:
                raise TrainingError(f"non-finite {name} at env step {run.step} for agents "
                                    f"{bad.tolist()}; {run._kept()}")

    def _record_worlds(self, finished: np.ndarray, bar: Any) -> None:
        """metrics.csv rows of the episodes that ended in the worlds of ``finished`` (N,),
        up to each agent's budget."""
        run = self.run
        metrics = run.stats.metrics()
        w, budget = self.learner.n_worlds, run.settings.episodes
        counted = 0
        for i in np.flatnonzero(finished):
            agent = int(i) // w
            if run.episodes[agent] < budget:
                run.recorder.episode(agent, int(i), int(run.episodes[agent]), run.step,
                                     run.wall, metrics)
                run.episodes[agent] += 1
                counted += 1
                if run.recorder.tb is not None:  # TensorBoardLog indexes its arrays by agent
                    row = {name: np.full(run.k, v[i]) for name, v in metrics.items()}
                    run.recorder.episodes_ended(run.step, [agent], row,
                                                self.learner.exploration_scale())
        run.stats.clear(finished)
        run.active &= run.episodes < budget
        run.recorder.progress(bar, counted, run.step, run.wall)


class PPOTrainer(TrainingRun):
    """A run of PPO's loop (what ``trainer_class`` gives for ppo agents)."""

    loop_class = OnPolicyLoop
