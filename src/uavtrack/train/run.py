"""One run of K agents (:class:`TrainingRun`): its worlds, its learner and the parts both loops
share, composed: the files it writes as it trains (:class:`~uavtrack.train.recorder.RunRecorder`),
``keep_best`` (:class:`~uavtrack.train.keep_best.KeepBest`, called after every evaluation) and
its checkpoints (:class:`~uavtrack.train.checkpointing.Checkpointer`); and the driver that runs
a loop's iterations between evaluations and checkpoints (:meth:`TrainingRun.evaluations`). The
run holds its loop (a :class:`TrainingLoop`: the off-policy one in off_policy.py, PPO's in
on_policy.py), which supplies the worlds and the learner, their first seeds and one iteration
on the run's state. The run directory: :mod:`uavtrack.train.trainer`.
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from uavtrack.agents.protocols import LearnerProtocol
from uavtrack.config import WorldConfig, conditions
from uavtrack.env.flight_config import FlightConfig
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.env.world import TrackingWorld
from uavtrack.errors import ConfigError
from uavtrack.evaluation import EvalResult, evaluate, test_seeds
from uavtrack.rollout import METRICS, EpisodeStats
from uavtrack.safety import SafetyFilter
from uavtrack.storage import run_directory as rundir
from uavtrack.storage.files import atomic_write_json
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.checkpointing import Checkpointer
from uavtrack.train.identity import check_same, identity
from uavtrack.train.keep_best import KeepBest
from uavtrack.train.recorder import RunRecorder
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.state import BestSnapshots, Progress, TrainingState, policy_meta, save_policy
from uavtrack.train.tensorboard import remove_events, require_tensorboard
from uavtrack.train.transfer import load_init


@dataclass
class TrainResult:
    run_dir: Path
    returns: np.ndarray
    """(K, episodes) training return of every episode."""
    final: EvalResult
    learner: LearnerProtocol


SHIELD_PREFIX = "shield."
"""The safety filter's state among a checkpoint's world arrays (the world ignores them)."""


class TrainingLoop(Protocol):
    """What a run's loop supplies, built with the run whose state (step, worlds, episodes,
    recorder, ...) its iterations advance."""

    parts: tuple[str, ...]
    """The learner's networks (policy file, kept snapshots, transfer)."""
    optim_parts: tuple[str, ...]
    """What a training checkpoint adds to them."""

    def __init__(self, run: TrainingRun) -> None: ...

    def build(self) -> tuple[UAVTrackingVectorEnv, LearnerProtocol]:
        """The training worlds and the learner."""
        ...

    def world_seeds(self) -> list[int | None]:
        """The seed of each training world's first reset."""
        ...

    def started(self) -> None:
        """After a fresh run's start (its worlds reset, its first evaluation)."""
        ...

    def advance(self, bar: Any, t0: float) -> None:
        """One iteration of the loop (``t0``: the perf_counter the run's wall time counts
        from)."""
        ...


class TrainingRun:
    """Owns the worlds, the learner, the metric files and the checkpoints of one run; its
    ``loop_class`` (set by Trainer, PPOTrainer) the loop that trains it."""

    loop_class: ClassVar[type[TrainingLoop]]
    learner: LearnerProtocol

    def __init__(
        self,
        run_dir: str | Path,
        spec: RunSpec,
        init: ckpt.Checkpoint | None = None,
        init_parts: Sequence[str] | None = None,
    ) -> None:
        world, settings = spec.world, spec.settings
        k = len(settings.seeds)
        self.cfgs = list(spec.learners)
        if len(self.cfgs) != k:
            raise ConfigError(f"got {len(self.cfgs)} learner configs for {k} seeds")
        self.spec = spec
        self.run_dir = Path(run_dir)
        self.world_cfg = world
        self.settings = settings
        self.k = k
        self.labels = list(settings.labels) or [c.algo for c in self.cfgs]
        self.config = spec.config()
        self.flight = _flight(spec)
        self.safety = spec.safety
        self.loop = self.loop_class(self)
        self.env, self.learner = self.loop.build()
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
        self.recorder = RunRecorder(self.run_dir, self.labels, settings.seeds, settings.episodes,
                                    settings.keep_best)
        self.keep_best = KeepBest(settings, _validation_world(world, settings), self.parts)
        self.checkpoints = Checkpointer(self.run_dir, settings.keep_checkpoints)
        self._evaluated_at = -1  # the env step of the last evaluation
        self._stop_requested = False
        if settings.tensorboard:
            require_tensorboard()  # before any work: a one-line error naming what to install

    @property
    def parts(self) -> tuple[str, ...]:
        """The learner's networks (policy file, kept snapshots, transfer): the loop's."""
        return self.loop.parts

    @property
    def optim_parts(self) -> tuple[str, ...]:
        """What a training checkpoint adds to them."""
        return self.loop.optim_parts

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

    @property
    def best(self) -> BestSnapshots | None:
        """keep_best: each agent's best snapshot so far (None before the first)."""
        return self.keep_best.best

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
            self.recorder.open_tensorboard(self.config)
        self.obs, _ = self.env.reset(seed=self.loop.world_seeds())
        if self.shield is not None:
            self.shield.reset(n=self.env.num_envs)
        self.learner.episode_start(self.active, self.episodes + self.noise_offset)
        self._evaluate()
        self.loop.started()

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
                self.loop.advance(bar, t0)
                self.recorder.fps(before, self.step, self._fps())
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
            self.recorder.flush_tensorboard()
        self._end_loop()

    def _end_loop(self) -> None:
        """After the last iteration: the last loss window, the last weights as a keep_best
        candidate, the files flushed and the last checkpoint."""
        self.recorder.loop_ended(self.step, self._fps())
        if self.settings.keep_best and self._evaluated_at != self.step:
            self._validate()  # the last weights are a candidate too
        self.recorder.flush()
        self.save_checkpoint()

    def _fps(self) -> float:
        """Environment steps of each agent per second of the run's wall time so far."""
        return self.step / self.wall if self.wall > 0 else 0.0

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
        if s.keep_best and self.keep_best.best is not None:
            last = self._fly(seeds)
            record["last_weights"] = self._agent_records(last.agent_means())
            record.update(self.keep_best.deliver(self.learner, s.seeds))
        save_policy(self.run_dir / "policy", self.learner, self.config, self.parts)
        final = self._fly(seeds)
        record["agents"] = self._agent_records(final.agent_means())
        atomic_write_json(self.run_dir / "final_eval.json", record)
        self.recorder.final(self.step, self.config, final.agent_means())
        return TrainResult(self.run_dir, self.recorder.returns.copy(), final, self.learner)

    def _agent_records(self, per_agent: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        return [{"seed": seed, "label": self.labels[i],
                 **{m: float(per_agent[m][i]) for m in METRICS}}
                for i, seed in enumerate(self.settings.seeds)]

    # ------------------------------------------------------------ evaluations
    def _evaluate(self) -> None:
        self._evaluated_at = self.step
        result = self._fly(test_seeds(self.settings.eval_episodes))
        self.recorder.evaluation(self.step, self.episodes, result.agent_means())
        if self.settings.keep_best:
            self._validate()

    def _validate(self) -> None:
        """keep_best: snapshot every agent whose validation score beats its best so far."""
        self.keep_best.on_evaluation(self._fly, self.learner, self.recorder, self.step,
                                     self.episodes)

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._stop_requested:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self._stop_requested = True

    # ------------------------------------------------------------ checkpoints
    def _kept(self) -> str:
        """What a stopped run leaves to resume from: its last good checkpoint, or none yet."""
        return self.checkpoints.kept()

    def state(self) -> TrainingState:
        """Everything needed to continue this run exactly (copies)."""
        return TrainingState(
            networks=self.learner.state_dict(self.parts + self.optim_parts),
            learner=self.learner.learner_state(),
            world={**self.env.world.state_arrays(),
                   **({} if self.shield is None else {
                       f"{SHIELD_PREFIX}{n}": a for n, a in self.shield.state_arrays().items()})},
            env_rngs=[ckpt.numpy_rng_state(g) for g in self.env.np_random_list],
            progress=Progress(
                step=self.step, wall=self.wall, noise_offset=self.noise_offset,
                episodes=self.episodes.copy(), active=self.active.copy(), obs=self.obs.copy(),
                stats=self.stats.state(), **self.recorder.rows(),
                csv_files=self.recorder.csv_records()),
            best=self.keep_best.best,
            policy=policy_meta(self.learner, self.config),
        )

    def save_checkpoint(self) -> Path:
        """Save :meth:`state` atomically as ``checkpoints/ckpt-<step>``; prune old ones."""
        self.checkpoints.check_finite(self.learner.state_dict(self.parts), self.step)
        return self.checkpoints.save(self.state())  # state() flushes the CSVs it records

    def restore(self, state: TrainingState, source: str | Path = "its checkpoint") -> None:
        """Continue from a state written by :meth:`save_checkpoint` (of ``source``); refused
        in one line naming the first differing field if it belongs to another run
        (train/identity.py; a checkpoint written before the identity resumes unchecked)."""
        check_same(state.policy.get("identity"), identity(self.config), f"checkpoint {source}",
                   f"the run in {self.run_dir}", "resume it with the settings it started "
                   "with, or start a new run in another directory")
        self.learner.load_state_dict(state.networks, self.parts + self.optim_parts)
        self.learner.load_learner_state(state.learner)
        self.keep_best.best = state.best
        self._restore_worlds(state)
        p = state.progress
        self.step, self.wall, self.noise_offset = p.step, p.wall, p.noise_offset
        self._evaluated_at = self.recorder.restore(p, self.settings.tensorboard)

    def _restore_worlds(self, state: TrainingState) -> None:
        """The worlds, the safety filter, the env generators and the episodes in progress."""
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


def _validation_world(world: WorldConfig, settings: TrainSettings) -> WorldConfig:
    """keep_best's world: the run's own, or the given conditions (a shipped set's name or a
    table of world fields), where a snapshot is judged by what it touches (a collision margin
    is a device to train with)."""
    chosen = settings.validation_conditions
    return world if chosen is None else dataclasses.replace(
        world, randomize={}, collision_margin=0.0,
        **(conditions(chosen) if isinstance(chosen, str) else chosen))


def _flight(spec: RunSpec) -> FlightConfig | None:
    """The run's 3D flight settings, or None: the 2D world; training in 3D needs the
    simulator installed."""
    if spec.simulator is not None:
        from uavtrack.env.flight3d import require_flight

        require_flight("training in 3D")
    return spec.simulator


def _progress(total: int, done: int, enabled: bool) -> Any:
    """The episode bar: off when not ``enabled`` (--no-progress), else tqdm's own choice
    (:func:`uavtrack.progress.progress_bar`)."""
    from uavtrack.progress import progress_bar

    return progress_bar(total, enabled, initial=done, unit="ep", mininterval=1.0)
