"""One run of K agents side by side on K worlds (:class:`Trainer`): its worlds, its learner, its
metric files, evaluations and checkpoints, and the off-policy loop (PPO's loop, on the same run
directory: on_policy.py). Agent k is trained on world k; both are seeded with ``seeds[k]`` (the
learner derives its own streams from it), so agent k's run is the same whether it trains alone
or in a batch. Every iteration steps all K worlds once and gives every agent one gradient step
(model §4.1). An agent stops when it has finished its episode budget; the others go on. The run
directory: :mod:`uavtrack.train.trainer`.
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uavtrack import rundir
from uavtrack.agents.actor_critic import Losses
from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.grouped import GroupedLearner
from uavtrack.agents.learners import Learner, make_learner
from uavtrack.agents.sac import SACLosses
from uavtrack.agents.state import (
    OPTIM_PARTS,
    PARTS,
    LearnerState,
    learner_state,
    load_learner_state,
)
from uavtrack.config import WorldConfig, conditions
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError, TrainingError
from uavtrack.evaluation import EvalResult, evaluate, test_seeds, validation_seeds
from uavtrack.io import AtomicCsvWriter, atomic_write_json, check_csv_record
from uavtrack.rollout import METRICS, EpisodeStats, learning_step
from uavtrack.safety import SafetyConfig, SafetyFilter, safety_config
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.grouping import run_group_size
from uavtrack.train.identity import check_same, identity
from uavtrack.train.run_layout import EPISODE_COLUMNS, EVAL_COLUMNS, VALIDATION_COLUMNS
from uavtrack.train.settings import TrainSettings
from uavtrack.train.state import (
    BestSnapshots,
    Progress,
    TrainingState,
    policy_meta,
    save_policy,
)
from uavtrack.train.tensorboard import (
    LOSS_INTERVAL,
    TensorBoardLog,
    noise_scale,
    remove_events,
    require_tensorboard,
)
from uavtrack.train.transfer import load_init


@dataclass
class TrainResult:
    run_dir: Path
    returns: np.ndarray
    """(K, episodes) training return of every episode."""
    final: EvalResult
    learner: Learner


def resolved_config(world: WorldConfig, learners: Sequence[LearnerConfig],
                    settings: TrainSettings, extra: dict[str, Any] | None = None
                    ) -> dict[str, Any]:
    """Everything that determines a run, as written to ``config.json``."""
    return {
        "world": world.to_dict(),
        "learners": [dataclasses.asdict(c) for c in learners],
        "train": dataclasses.asdict(settings),
        **(extra or {}),
    }


SHIELD_PREFIX = "shield."
"""The safety filter's state among a checkpoint's world arrays (the world ignores them)."""

class Trainer:
    """Owns the worlds, the learner, the metric files and the checkpoints of one run."""

    parts: tuple[str, ...] = PARTS
    """The learner's networks (policy file, kept snapshots, transfer)."""
    optim_parts: tuple[str, ...] = OPTIM_PARTS
    """What a training checkpoint adds to them."""
    group_size: int | None = None
    """The agents of one batched learner when the run trains as groups (train/grouping.py:
    speed only), else None: one learner of all the agents."""

    def __init__(
        self,
        run_dir: str | Path,
        world: WorldConfig,
        learners: LearnerConfig | Sequence[LearnerConfig],
        settings: TrainSettings,
        init: ckpt.Checkpoint | None = None,
        init_parts: Sequence[str] | None = None,
        extra_config: dict[str, Any] | None = None,
    ) -> None:
        k = len(settings.seeds)
        self.cfgs = [learners] * k if isinstance(learners, LearnerConfig) else list(learners)
        if len(self.cfgs) != k:
            raise ConfigError(f"got {len(self.cfgs)} learner configs for {k} seeds")
        self.run_dir = Path(run_dir)
        self.world_cfg = world
        # keep_best's world: the run's own, or the given conditions (a shipped set's name or a
        # table of world fields), where a snapshot is judged by what it touches (a collision
        # margin is a device to train with)
        chosen = settings.validation_conditions
        self.validation_cfg = world if chosen is None else dataclasses.replace(
            world, randomize={}, collision_margin=0.0,
            **(conditions(chosen) if isinstance(chosen, str) else chosen))
        self.settings = settings
        self.k = k
        self.labels = list(settings.labels) or [c.algo for c in self.cfgs]
        self.config = resolved_config(world, self.cfgs, settings, extra_config)
        self.flight = _flight(self.config)
        self.safety = _safety(self.config)
        self.env, self.learner = self._build()
        self.shield = None if self.safety is None else SafetyFilter.for_world(world, self.safety)
        if init is not None:
            load_init(self.learner, init, self.parts if init_parts is None else init_parts,
                      world)
        # The loop's state (all of it in the resumable checkpoint, see train/state.py).
        self.step = 0
        self.wall = 0.0
        self.noise_offset = 0  # Gaussian schedule index of episode 0 (a continued schedule)
        self.episodes = np.zeros(k, dtype=np.int64)
        self.active = np.ones(k, dtype=bool)
        self.obs = np.zeros((self.env.num_envs, world.obs_dim), dtype=np.float32)
        self.stats = EpisodeStats(self.env.num_envs, world)
        self.best: BestSnapshots | None = None  # keep_best: each agent's best snapshot so far
        self._evaluated_at = -1  # the env step of the last evaluation
        self.metrics = AtomicCsvWriter(self.run_dir / "metrics.csv", EPISODE_COLUMNS)
        self.evals = AtomicCsvWriter(self.run_dir / "eval.csv", EVAL_COLUMNS)
        self.validations = AtomicCsvWriter(self.run_dir / "validation.csv", VALIDATION_COLUMNS)
        self.returns = np.full((k, settings.episodes), np.nan)
        self._stop_requested = False
        self._flushed_at = 0.0
        self.tb: TensorBoardLog | None = None  # settings.tensorboard: opened by start/restore
        if settings.tensorboard:
            require_tensorboard()  # before any work: a one-line error naming what to install

    def _build(self) -> tuple[UAVTrackingVectorEnv, Any]:
        """The training worlds (one per agent) and the learner: one batched learner, or, for
        a run of more agents than one learner should hold on this machine, a GroupedLearner
        of the same agents (train/grouping.py; the same numbers and files)."""
        env = UAVTrackingVectorEnv(self.k, config=self.world_cfg, autoreset_mode="SameStep",
                                   make_world=self._make_world())
        obs_dim, seeds, device = self.world_cfg.obs_dim, self.settings.seeds, self.settings.device
        c0 = self.cfgs[0]
        size = run_group_size([c.algo for c in self.cfgs], [str(c.noise) for c in self.cfgs],
                              c0.hidden, c0.batch_size, obs_dim, device)
        self.group_size = size
        if size is None:
            return env, make_learner(obs_dim, 2, self.cfgs, seeds, device=device)
        return env, GroupedLearner(obs_dim, 2, self.cfgs, seeds, size, device=device)

    def _world_seeds(self) -> list[int | None]:
        """The seed of each training world's first reset: world k, agent k's seed."""
        return list(self.settings.seeds)

    def _make_world(self) -> Callable[[WorldConfig, int], TrackingWorld] | None:
        """The worlds' builder: None (the 2D world), or the 3D worlds of ``flight3d``."""
        if self.flight is None:
            return None
        from uavtrack.env.flight3d import FlightWorld

        flight = self.flight
        return lambda cfg, n: FlightWorld(cfg, n, flight)

    def _fly(self, seeds: list[int], world: WorldConfig | None = None) -> EvalResult:
        """The current policy on these test or validation seeds, in ``world`` (default: the
        run's world)."""
        world = self.world_cfg if world is None else world
        # A policy trained through the safety filter is judged through it (a fresh one).
        shield = None if self.safety is None else SafetyFilter.for_world(world, self.safety)
        if self.flight is None:
            return evaluate(self.learner.policy_numpy, world, self.k, seeds, shield=shield)
        from uavtrack.flight_evaluation import evaluate_flight

        return evaluate_flight(self.learner.policy_numpy, world, self.k, seeds, self.flight,
                               shield=shield)

    # ------------------------------------------------------------------ public
    def start(self) -> None:
        """A fresh run: write the config, reset the worlds.

        Checkpoints, policy and final evaluation an earlier run left in ``run_dir`` are removed
        first: resuming or pruning would otherwise take the old checkpoints for this run's.
        """
        self.run_dir.mkdir(parents=True, exist_ok=True)
        rundir.check_fresh_start(self.run_dir)  # never remove or overwrite a user's file
        rundir.write_marker(self.run_dir, "run", identity(self.config))
        stale = [*(self.run_dir / "checkpoints").glob("ckpt-*"),
                 *(self.run_dir / n for n in ("policy.json", "policy.safetensors",
                                              "final_eval.json", "validation.csv"))]
        for path in stale:
            path.unlink(missing_ok=True)
        atomic_write_json(self.run_dir / "config.json", self.config)
        remove_events(self.run_dir)
        if self.settings.tensorboard:
            self.tb = TensorBoardLog(self.run_dir, self.labels, self.settings.seeds)
            self.tb.config_text(self.config)
        self.obs, _ = self.env.reset(seed=self._world_seeds())
        if self.shield is not None:
            self.shield.reset(n=self.env.num_envs)
        self.learner.episode_start(self.active, self.episodes + self.noise_offset)
        self._evaluate()

    def run(self) -> TrainResult:
        """Train until every agent has finished its episodes; then the final evaluation."""
        for _ in self.evaluations():
            pass
        return self.finish()

    def evaluations(self) -> Iterator[int]:
        """The training loop of :meth:`run` without its final evaluation, pausing after each
        periodic evaluation (it yields the env step): a caller that reports every evaluation
        (a sweep trial under a Tune scheduler) drives it, and closing it between two stops
        the run there (its last checkpoint stays)."""
        s = self.settings
        bar = _progress(s.episodes * self.k, int(self.episodes.sum()), s.progress)
        last_ckpt = self.step
        t0 = time.perf_counter() - self.wall
        previous = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, self._on_sigint)
        try:
            while self.active.any():
                before = self.step
                self._advance(bar, t0)
                if self.tb is not None and self.step // LOSS_INTERVAL > before // LOSS_INTERVAL:
                    self.tb.fps(self.step, self._fps())
                if self.step // s.eval_interval > before // s.eval_interval:
                    self._evaluate()
                    yield self.step
                if self.step - last_ckpt >= s.checkpoint_interval:
                    self.save_checkpoint()
                    last_ckpt = self.step
                if self._stop_requested:
                    self.save_checkpoint()
                    raise KeyboardInterrupt
        finally:
            signal.signal(signal.SIGINT, previous)
            bar.close()
            if self.tb is not None:
                self.tb.flush()
        if self.tb is not None:
            self.tb.flush_losses(self.step)  # the last, shorter loss window
            self.tb.fps(self.step, self._fps())
        if s.keep_best and self._evaluated_at != self.step:
            self._validate()  # the last weights are a candidate too
        self.metrics.flush()
        self.evals.flush()
        self.save_checkpoint()

    def _fps(self) -> float:
        """Environment steps of each agent per second of the run's wall time so far."""
        return self.step / self.wall if self.wall > 0 else 0.0

    def _advance(self, bar: Any, t0: float) -> None:
        """One step of the loop: an environment step and a gradient step for every active
        agent (PPO: a rollout and its update, train/on_policy.py)."""
        finished = self._iteration()
        self.wall = time.perf_counter() - t0
        if finished.any():
            self._record_episodes(finished, bar)

    def finish(self) -> TrainResult:
        """Save the run's policy and evaluate it on the test seeds.

        With ``keep_best`` the learner is left holding the kept snapshots; the last weights
        stay in the last training checkpoint, and their test metrics are recorded too.
        """
        s = self.settings
        seeds = test_seeds(s.final_eval_episodes)
        record: dict[str, Any] = {
            "test_seeds": {"first": seeds[0], "count": s.final_eval_episodes},
            "policy": "best on validation" if s.keep_best else "last weights",
        }
        if s.keep_best and self.best is not None:
            last = self._fly(seeds)
            record["last_weights"] = self._agent_records(last.agent_means())
            self.learner.load_state_dict(self.best.networks, self.parts)
            record["kept"] = [
                {"seed": seed, "env_step": int(self.best.env_step[i]),
                 "episode": int(self.best.episode[i]),
                 "validation_score": float(self.best.score[i])}
                for i, seed in enumerate(s.seeds)]
            record["validation_seeds"] = {"first": validation_seeds(1)[0],
                                          "count": s.validation_episodes}
        save_policy(self.run_dir / "policy", self.learner, self.config, self.parts)
        final = self._fly(seeds)
        record["agents"] = self._agent_records(final.agent_means())
        atomic_write_json(self.run_dir / "final_eval.json", record)
        if self.tb is not None:
            self.tb.evaluation("final_eval", self.step, final.agent_means())
            self.tb.hparams(self.step, self.config, final.agent_means())
            self.tb.close()
        return TrainResult(self.run_dir, self.returns.copy(), final, self.learner)

    def _agent_records(self, per_agent: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        return [{"seed": seed, "label": self.labels[i],
                 **{m: float(per_agent[m][i]) for m in METRICS}}
                for i, seed in enumerate(self.settings.seeds)]

    # --------------------------------------------------------------- the loop
    def _iteration(self) -> np.ndarray:
        """One environment step and one gradient step for every active agent; returns the
        agents whose episode just ended."""
        active = self.active
        it = learning_step(self.learner, self.env, self.obs, active, self.step + 1,
                           self.shield)
        self.step += 1
        self._guard(it.losses, active & self.learner.ready())
        if self.tb is not None:
            self.tb.losses(self.step, it.losses)
        self.stats.add(it.outcome, it.action, active)
        self.obs = it.obs
        return it.outcome.done & active

    def _record_episodes(self, finished: np.ndarray, bar: Any) -> None:
        metrics = self.stats.metrics()
        for i in np.flatnonzero(finished):
            self._append_episode(int(i), int(i), metrics)
        if self.tb is not None:  # before episode_start: the noise scale of this episode
            self.tb.episode(self.step, np.flatnonzero(finished), metrics, self._noise_scale())
        self.stats.clear(finished)
        self.episodes += finished
        self.active &= self.episodes < self.settings.episodes
        self.learner.episode_start(finished & self.active, self.episodes + self.noise_offset)
        self._report_progress(bar, int(finished.sum()))

    def _report_progress(self, bar: Any, episodes: int) -> None:
        """After ``episodes`` finished episodes: live metrics and the progress bar."""
        if self.wall - self._flushed_at > 10.0:  # live metrics for watchers, cheaply
            self.metrics.flush()
            self._flushed_at = self.wall
        bar.update(episodes)
        recent = self.metrics.tail(20 * self.k)
        ret, succ = (np.mean([float(r[EPISODE_COLUMNS.index(c)]) for r in recent])
                     for c in ("return", "success"))
        bar.set_postfix_str(f"return {ret:.1f} success {succ:.2f} "
                            f"{self.step * self.k / max(self.wall, 1e-9):.0f} agent-steps/s",
                            refresh=False)

    def _noise_scale(self) -> np.ndarray:
        """Each agent's exploration scale (K,), for TensorBoard."""
        groups = getattr(self.learner, "groups", [self.learner])
        return np.concatenate([noise_scale(g.noise) for g in groups])

    def _append_episode(self, agent: int, world: int, metrics: dict[str, np.ndarray]) -> None:
        """The metrics.csv row of the episode that ``world`` of ``agent`` just finished."""
        ep = int(self.episodes[agent])
        m = {name: v[world] for name, v in metrics.items()}
        self.returns[agent, ep] = m["return"]
        self.metrics.append([
            agent, self.settings.seeds[agent], self.labels[agent], ep, self.step, m["return"],
            int(m["length"]), int(m["success"]), m["tracking_ratio"], m["mean_distance"],
            int(m["collided"]), int(m["lost"]), m["mean_abs_accel"], round(self.wall, 3),
        ])

    def _evaluate(self) -> None:
        s = self.settings
        self._evaluated_at = self.step
        result = self._fly(test_seeds(s.eval_episodes))
        means = result.agent_means()
        for i in range(self.k):
            self.evals.append([i, s.seeds[i], self.labels[i], self.step, int(self.episodes[i])]
                              + [float(means[m][i]) for m in METRICS])
        self.evals.flush()
        if self.tb is not None:
            self.tb.evaluation("eval", self.step, means)
        if s.keep_best:
            self._validate()

    def _validate(self) -> None:
        """keep_best: snapshot every agent whose validation score beats its best so far."""
        result = self._fly(validation_seeds(self.settings.validation_episodes),
                           self.validation_cfg)
        means = result.agent_means()
        score = self.settings.validation_score(means)
        best = self.best
        better = score > (best.score if best is not None else -np.inf)
        for i in range(self.k):
            self.validations.append(
                [i, self.settings.seeds[i], self.labels[i], self.step, int(self.episodes[i])]
                + [float(means[m][i]) for m in METRICS] + [int(better[i])])
        self.validations.flush()
        if self.tb is not None:
            self.tb.evaluation("validation", self.step, {**means, "score": score})
        if not better.any():
            return
        state = self.learner.state_dict(self.parts)
        if best is None:
            best = self.best = BestSnapshots(state, np.full(self.k, -np.inf),
                                             np.full(self.k, -1, dtype=np.int64),
                                             np.full(self.k, -1, dtype=np.int64))
        else:
            rows = torch.from_numpy(better)
            for name, t in state.items():
                best.networks[name][rows] = t[rows]
        best.score[better] = score[better]
        best.env_step[better] = self.step
        best.episode[better] = self.episodes[better]

    def _guard(self, losses: Losses | SACLosses, learned: np.ndarray) -> None:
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

    def _kept(self) -> str:
        """What a stopped run leaves to resume from: its last good checkpoint, or none yet."""
        latest = ckpt.latest_good_checkpoint(self.run_dir / "checkpoints", "ckpt-*")
        if latest is None:
            return "no checkpoint exists yet (--resume starts the run again)"
        return f"the last good checkpoint {latest.path} is kept"

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._stop_requested:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self._stop_requested = True

    # ------------------------------------------------------------ checkpoints
    def state(self) -> TrainingState:
        """Everything needed to continue this run exactly (copies)."""
        return TrainingState(
            networks=self.learner.state_dict(self.parts + self.optim_parts),
            learner=self._learner_state(),
            world={**self.env.world.state_arrays(),
                   **({} if self.shield is None else {
                       f"{SHIELD_PREFIX}{n}": a for n, a in self.shield.state_arrays().items()})},
            env_rngs=[ckpt.numpy_rng_state(g) for g in self.env.np_random_list],
            progress=Progress(
                step=self.step, wall=self.wall, noise_offset=self.noise_offset,
                episodes=self.episodes.copy(), active=self.active.copy(), obs=self.obs.copy(),
                stats=self.stats.state(), metrics_rows=len(self.metrics),
                eval_rows=len(self.evals), validation_rows=len(self.validations),
                csv_files=self._csv_records()),
            best=self.best,
            policy=policy_meta(self.learner, self.config),
        )

    def _learner_state(self) -> LearnerState:
        if isinstance(self.learner, GroupedLearner):
            return self.learner.learner_state()
        return learner_state(self.learner)

    def _load_learner_state(self, state: LearnerState) -> None:
        if isinstance(self.learner, GroupedLearner):
            self.learner.load_learner_state(state)
        else:
            load_learner_state(self.learner, state)

    def _csv_records(self) -> dict[str, dict[str, Any]]:
        """Size and sha256 of the rows of each CSV a checkpoint covers (checked on resume)."""
        writers = [self.metrics, self.evals] + ([self.validations] if self.settings.keep_best
                                                else [])
        return {w.path.name: w.record() for w in writers}

    def save_checkpoint(self) -> Path:
        """Save :meth:`state` atomically as ``checkpoints/ckpt-<step>``; prune old ones."""
        for name, t in self.learner.state_dict(self.parts).items():
            if not torch.isfinite(t).all():
                raise TrainingError(f"non-finite parameter {name} at env step {self.step}; "
                                    f"{self._kept()}")
        state = self.state()  # flushes the CSVs it records
        directory = self.run_dir / "checkpoints"
        path = state.save(directory / f"ckpt-{self.step:09d}")
        self._prune(directory)
        return path

    def _prune(self, directory: Path) -> None:
        manifests = sorted(directory.glob("ckpt-*.json"))
        for old in manifests[: -self.settings.keep_checkpoints]:
            stem = ckpt.checkpoint_stem(old)
            for suffix in (".json", ".safetensors", ".state.safetensors"):
                stem.with_name(stem.name + suffix).unlink(missing_ok=True)

    def restore(self, state: TrainingState, source: str | Path = "its checkpoint") -> None:
        """Continue from a state written by :meth:`save_checkpoint` (of ``source``); refused
        in one line naming the first differing field if it belongs to another run
        (train/identity.py; a checkpoint written before the identity resumes unchecked)."""
        check_same(state.policy.get("identity"), identity(self.config), f"checkpoint {source}",
                   f"the run in {self.run_dir}", "resume it with the settings it started "
                   "with, or start a new run in another directory")
        self.learner.load_state_dict(state.networks, self.parts + self.optim_parts)
        self._load_learner_state(state.learner)
        self.best = state.best
        self.env.world.load_state_arrays(state.world)
        if self.shield is not None:
            self.shield.load_state_arrays({n.removeprefix(SHIELD_PREFIX): a
                                           for n, a in state.world.items()
                                           if n.startswith(SHIELD_PREFIX)})
        self.env.np_random_list[:] = [ckpt.restore_numpy_rng(s) for s in state.env_rngs]
        p = state.progress
        self.obs, self.episodes, self.active = p.obs.copy(), p.episodes.copy(), p.active.copy()
        self.stats.load_state(p.stats)
        if self.flight is not None:  # the flight's state was not saved: new episodes
            self.obs, _ = self.env.reset()
            if self.shield is not None:
                self.shield.reset()
            self.stats = EpisodeStats(self.env.num_envs, self.world_cfg)
            self.learner.episode_start(self.active, self.episodes + self.noise_offset)
        self.step, self.wall, self.noise_offset = p.step, p.wall, p.noise_offset
        for name, record in (p.csv_files or {}).items():  # a damaged CSV: an error, not a gap
            check_csv_record(self.run_dir / name, record)
        # Metric rows written after this checkpoint are dropped: they will be produced again.
        self.metrics = AtomicCsvWriter(self.run_dir / "metrics.csv", EPISODE_COLUMNS, resume=True)
        self.evals = AtomicCsvWriter(self.run_dir / "eval.csv", EVAL_COLUMNS, resume=True)
        self.metrics.truncate(p.metrics_rows)
        self.evals.truncate(p.eval_rows)
        col_step = EVAL_COLUMNS.index("env_step")
        self._evaluated_at = max((int(r[col_step]) for r in self.evals.rows), default=-1)
        if self.settings.keep_best:
            self.validations = AtomicCsvWriter(self.run_dir / "validation.csv",
                                               VALIDATION_COLUMNS, resume=True)
            self.validations.truncate(p.validation_rows)
        col = {name: EPISODE_COLUMNS.index(name) for name in ("agent", "episode", "return")}
        for row in self.metrics.rows:
            agent, episode = int(row[col["agent"]]), int(row[col["episode"]])
            self.returns[agent, episode] = float(row[col["return"]])
        if self.settings.tensorboard:  # what was logged after the checkpoint is hidden
            self.tb = TensorBoardLog(self.run_dir, self.labels, self.settings.seeds,
                                     purge_step=self.step + 1)
            length = EPISODE_COLUMNS.index("length")
            for row in self.metrics.rows:  # the SB3 windows as they were at the checkpoint
                self.tb.remember(int(row[col["agent"]]), float(row[col["return"]]),
                                 float(row[length]))


def _safety(config: dict[str, Any]) -> SafetyConfig | None:
    """The run's safety filter (``safety`` in its config: SafetyConfig fields), or None."""
    data = config.get("safety")
    if data is None:
        return None
    return safety_config(data, "the run's safety table")


def _flight(config: dict[str, Any]) -> Any:
    """The run's 3D flight settings (``flight3d`` in its config: a FlightConfig as a dict), or
    None: the 2D world."""
    data = config.get("flight3d")
    if data is None:
        return None
    from uavtrack.env.flight3d import FlightConfig, require_flight

    require_flight("training in 3D")
    if not isinstance(data, dict):
        raise ConfigError(f"flight3d must be a table of FlightConfig fields, got {data!r}")
    return FlightConfig.from_dict(data)


def _progress(total: int, done: int, enabled: bool) -> Any:
    """The episode bar: off when not ``enabled`` (--no-progress), else tqdm's own choice
    (:func:`uavtrack.progress.progress_bar`)."""
    from uavtrack.progress import progress_bar

    return progress_bar(total, enabled, initial=done, unit="ep", mininterval=1.0)
