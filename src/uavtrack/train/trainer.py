"""Training K agents side by side on K worlds, with evaluation, metrics and checkpoints.

Agent k is trained on world k; both are seeded with ``seeds[k]`` (the learner derives its own
streams from it), so agent k's run is the same whether it trains alone or in a batch. Every
iteration steps all K worlds once and gives every agent one gradient step (SPEC 4.1). An agent
stops when it has finished its episode budget; the others go on.

Run directory::

    config.json          resolved world, learner and training settings, versions, seeds
    metrics.csv          one row per training episode and agent
    eval.csv             periodic deterministic evaluation on fixed test seeds
    validation.csv       with ``keep_best``: the same on the validation seeds, and which
                         snapshot became each agent's best so far
    checkpoints/         ckpt-<step>: everything needed to resume (weights, optimiser,
                         replay buffers, noise, every random generator, world state)
    policy.json/.safetensors   final actor, critic and targets of every agent (with
                         ``keep_best``: each agent's best snapshot on the validation seeds)
    final_eval.json      SPEC 5 metrics of that policy on the test seeds
"""

from __future__ import annotations

import dataclasses
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uavtrack.agents.actor_critic import OPTIM_PARTS, PARTS, ActorCritic, LearnerConfig
from uavtrack.config import WorldConfig
from uavtrack.env.vector_env import UAVTrackingVectorEnv, final_next_obs
from uavtrack.errors import TrainingError
from uavtrack.evaluation import METRICS, EvalResult, evaluate, test_seeds, validation_seeds
from uavtrack.io import AtomicCsvWriter, atomic_write_json
from uavtrack.train import checkpoint as ckpt

EPISODE_COLUMNS = ["agent", "seed", "algo", "episode", "env_step", "return", "length", "success",
                   "tracking_ratio", "mean_distance", "collided", "lost", "mean_abs_accel",
                   "wall_time"]
EVAL_COLUMNS = ["agent", "seed", "algo", "env_step", "episode"] + [f"eval_{m}" for m in METRICS]
VALIDATION_COLUMNS = (EVAL_COLUMNS[:5] + [f"validation_{m}" for m in METRICS]
                      + ["best_so_far"])


@dataclass(frozen=True)
class TrainSettings:
    """How long to train and how often to look. [R] values are ours."""

    episodes: int = 300
    """Episodes per agent."""
    seeds: tuple[int, ...] = (0,)
    """One agent per seed; seeds the agent's world and its learner."""
    eval_interval: int = 10_000
    """Environment steps between evaluations during training."""
    eval_episodes: int = 20
    """Test episodes per periodic evaluation."""
    final_eval_episodes: int = 100
    """Test episodes of the final evaluation."""
    keep_best: bool = False
    """The run's policy is, per agent, the best snapshot (actor, critic and targets) on the
    validation episodes, checked at every evaluation and after the last episode, as SB3's
    EvalCallback keeps a best model; off: the last weights. Best: the highest tracking ratio
    among the snapshots that collide in at most ``max_validation_collisions`` of the episodes
    (while none does: the fewest collisions). A policy trained at a constant learning rate
    swings between more tracking and more collisions from one evaluation to the next; this
    keeps the last swing from deciding the result."""
    validation_episodes: int = 300
    """Episodes per validation check (``keep_best``), on seeds disjoint from the test seeds.
    [R]"""
    max_validation_collisions: float = 0.015
    """Collision rate on the validation episodes above which a snapshot is not kept while one
    below it exists. [R] (tuned, see docs/results, "Tuning for the quality target")"""
    checkpoint_interval: int = 20_000
    """Environment steps between resumable checkpoints."""
    keep_checkpoints: int = 2
    """Resumable checkpoints kept (older ones are deleted)."""
    device: str = "cpu"
    progress: bool = True
    """Show a progress bar."""
    labels: tuple[str, ...] = field(default=())
    """Optional name per agent for the metrics (default: its algo)."""

    def __post_init__(self) -> None:
        seeds = self.seeds
        if isinstance(seeds, str | bytes) or not hasattr(seeds, "__iter__") or not all(
                isinstance(s, int) and not isinstance(s, bool) for s in seeds):
            raise ValueError(f"TrainSettings.seeds must be a list of integers, got {seeds!r}")
        object.__setattr__(self, "seeds", tuple(int(s) for s in seeds))
        if not isinstance(self.labels, tuple | list) or not all(
                isinstance(x, str) for x in self.labels):
            raise ValueError(f"TrainSettings.labels must be a list of names, got {self.labels!r}")
        object.__setattr__(self, "labels", tuple(self.labels))
        if not isinstance(self.device, str):
            raise ValueError(f"TrainSettings.device must be a string, got {self.device!r}")
        for name in ("progress", "keep_best"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TrainSettings.{name} must be true or false, got "
                                 f"{getattr(self, name)!r}")
        for name in ("episodes", "eval_interval", "eval_episodes", "final_eval_episodes",
                     "validation_episodes", "checkpoint_interval", "keep_checkpoints"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainSettings.{name} must be a positive integer, got {value!r}")
        if not self.seeds:
            raise ValueError("TrainSettings.seeds must hold at least one seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"TrainSettings.seeds must be distinct, got {list(self.seeds)}")
        c = self.max_validation_collisions
        if isinstance(c, bool) or not isinstance(c, int | float) or not 0 <= c <= 1:
            raise ValueError(f"TrainSettings.max_validation_collisions must be a fraction in "
                             f"[0, 1], got {c!r}")
        if self.labels and len(self.labels) != len(self.seeds):
            raise ValueError(f"TrainSettings.labels needs one label per seed, got {self.labels}")

    def validation_score(self, means: dict[str, np.ndarray]) -> np.ndarray:
        """keep_best's ranking of snapshots from their validation means, (K,): the tracking
        ratio (in [0, 1]) where the collision rate is acceptable, else -1 - collision rate."""
        ok = means["collided"] <= self.max_validation_collisions
        return np.where(ok, means["tracking_ratio"], -1.0 - means["collided"])


@dataclass
class TrainResult:
    run_dir: Path
    returns: np.ndarray
    """(K, episodes) training return of every episode."""
    final: EvalResult
    learner: ActorCritic


def resolved_config(world: WorldConfig, learners: Sequence[LearnerConfig],
                    settings: TrainSettings, extra: dict | None = None) -> dict[str, Any]:
    """Everything that determines a run, as written to ``config.json``."""
    return {
        "world": world.to_dict(),
        "learners": [dataclasses.asdict(c) for c in learners],
        "train": dataclasses.asdict(settings),
        **(extra or {}),
    }


class Trainer:
    """Owns the worlds, the learner, the metric files and the checkpoints of one run."""

    def __init__(
        self,
        run_dir: str | Path,
        world: WorldConfig,
        learners: LearnerConfig | Sequence[LearnerConfig],
        settings: TrainSettings,
        init: ckpt.Checkpoint | None = None,
        init_parts: Sequence[str] = PARTS,
        extra_config: dict | None = None,
    ) -> None:
        k = len(settings.seeds)
        self.cfgs = [learners] * k if isinstance(learners, LearnerConfig) else list(learners)
        if len(self.cfgs) != k:
            raise ValueError(f"got {len(self.cfgs)} learner configs for {k} seeds")
        self.run_dir = Path(run_dir)
        self.world_cfg = world
        self.settings = settings
        self.k = k
        self.labels = list(settings.labels) or [c.algo for c in self.cfgs]
        self.config = resolved_config(world, self.cfgs, settings, extra_config)
        self.env = UAVTrackingVectorEnv(k, config=world, autoreset_mode="SameStep")
        self.learner = ActorCritic(world.obs_dim, 2, self.cfgs, settings.seeds,
                                   device=settings.device)
        if init is not None:
            load_init(self.learner, init, init_parts, world)
        # Counters and per-episode accumulators (all part of the resumable state).
        self.step = 0
        self.episodes = np.zeros(k, dtype=np.int64)
        self.active = np.ones(k, dtype=bool)
        self.acc = {name: np.zeros(k) for name in ("return", "length", "tracked", "distance",
                                                    "accel")}
        self.wall = 0.0
        self.obs = np.zeros((k, world.obs_dim), dtype=np.float32)
        self.metrics = AtomicCsvWriter(self.run_dir / "metrics.csv", EPISODE_COLUMNS)
        self.evals = AtomicCsvWriter(self.run_dir / "eval.csv", EVAL_COLUMNS)
        self.validations = AtomicCsvWriter(self.run_dir / "validation.csv", VALIDATION_COLUMNS)
        self.returns = np.full((k, settings.episodes), np.nan)
        self._stop_requested = False
        self._flushed_at = 0.0
        self.noise_offset = 0  # Gaussian schedule index of episode 0 (a continued schedule)
        self._outcome: dict[str, np.ndarray] = {}
        # keep_best: each agent's best snapshot so far, its validation score, step and episode.
        self.best: dict[str, torch.Tensor] | None = None
        self.best_score = np.full(k, -np.inf)
        self.best_step = np.full(k, -1, dtype=np.int64)
        self.best_episode = np.full(k, -1, dtype=np.int64)

    # ------------------------------------------------------------------ public
    def start(self) -> None:
        """A fresh run: write the config, reset the worlds.

        Checkpoints, policy and final evaluation an earlier run left in ``run_dir`` are removed
        first: resuming or pruning would otherwise take the old checkpoints for this run's.
        """
        self.run_dir.mkdir(parents=True, exist_ok=True)
        stale = [*(self.run_dir / "checkpoints").glob("ckpt-*"),
                 *(self.run_dir / n for n in ("policy.json", "policy.safetensors",
                                              "final_eval.json", "validation.csv"))]
        for path in stale:
            path.unlink(missing_ok=True)
        atomic_write_json(self.run_dir / "config.json", self.config)
        self.obs, _ = self.env.reset(seed=list(self.settings.seeds))
        self.learner.episode_start(self.active, self.episodes + self.noise_offset)
        self._evaluate()

    def run(self) -> TrainResult:
        """Train until every agent has finished its episodes; then the final evaluation."""
        s = self.settings
        bar = _progress(s.episodes * self.k, self.episodes.sum(), s.progress)
        last_ckpt = self.step
        t0 = time.perf_counter() - self.wall
        previous = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, self._on_sigint)
        try:
            while self.active.any():
                finished = self._iteration()
                self.wall = time.perf_counter() - t0
                if finished.any():
                    self._record_episodes(finished, bar)
                if self.step % s.eval_interval == 0:
                    self._evaluate()
                if self.step - last_ckpt >= s.checkpoint_interval:
                    self.save_checkpoint()
                    last_ckpt = self.step
                if self._stop_requested:
                    self.save_checkpoint()
                    raise KeyboardInterrupt
        finally:
            signal.signal(signal.SIGINT, previous)
            bar.close()
        if s.keep_best and self.step % s.eval_interval != 0:
            self._validate()  # the last weights are a candidate too
        self.metrics.flush()
        self.evals.flush()
        self.save_checkpoint()
        return self.finish()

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
            last = evaluate(self.learner.policy_numpy, self.world_cfg, self.k, seeds)
            record["last_weights"] = self._agent_records(last.agent_means())
            self.learner.load_state_dict(self.best, PARTS)
            record["kept"] = [
                {"seed": seed, "env_step": int(self.best_step[i]),
                 "episode": int(self.best_episode[i]),
                 "validation_score": float(self.best_score[i])}
                for i, seed in enumerate(s.seeds)]
            record["validation_seeds"] = {"first": validation_seeds(1)[0],
                                          "count": s.validation_episodes}
        save_policy(self.run_dir / "policy", self.learner, self.config)
        final = evaluate(self.learner.policy_numpy, self.world_cfg, self.k, seeds)
        record["agents"] = self._agent_records(final.agent_means())
        atomic_write_json(self.run_dir / "final_eval.json", record)
        return TrainResult(self.run_dir, self.returns.copy(), final, self.learner)

    def _agent_records(self, per_agent: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        return [{"seed": seed, "label": self.labels[i],
                 **{m: float(per_agent[m][i]) for m in METRICS}}
                for i, seed in enumerate(self.settings.seeds)]

    # --------------------------------------------------------------- the loop
    def _iteration(self) -> np.ndarray:
        """One environment step and one gradient step for every active agent."""
        active = self.active
        action = self.learner.act(self.obs, explore=True, active=active)
        self._guard_action(action)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        done = terminated | truncated
        real_next = final_next_obs(next_obs, info, done)
        self.learner.observe(self.obs, action, reward, real_next, terminated, active)
        losses = self.learner.update(active)
        self.step += 1
        self._guard(losses, active & self.learner.ready())

        src = info["final_info"] if done.any() else info
        distance = np.where(done, src["distance"], info["distance"])
        a = self.acc
        a["return"] += np.where(active, reward, 0.0)
        a["length"] += active
        a["tracked"] += active & (distance <= self.world_cfg.eligible_distance)
        a["distance"] += np.where(active, distance, 0.0)
        a["accel"] += np.where(active, np.abs(action[:, 0]) * self.world_cfg.a_max, 0.0)
        if done.any():
            self._outcome = {"collided": src["collided"] & done, "lost": src["lost"] & done,
                             "truncated": truncated}
        self.obs = next_obs
        return done & active

    def _record_episodes(self, finished: np.ndarray, bar: Any) -> None:
        a, out = self.acc, self._outcome
        for i in np.flatnonzero(finished):
            length = a["length"][i]
            ep = int(self.episodes[i])
            self.returns[i, ep] = a["return"][i]
            self.metrics.append([
                i, self.settings.seeds[i], self.labels[i], ep, self.step, a["return"][i],
                int(length), int(out["truncated"][i]), a["tracked"][i] / length,
                a["distance"][i] / length, int(out["collided"][i]), int(out["lost"][i]),
                a["accel"][i] / length, round(self.wall, 3),
            ])
            for v in a.values():
                v[i] = 0.0
        self.episodes += finished
        self.active &= self.episodes < self.settings.episodes
        self.learner.episode_start(finished & self.active, self.episodes + self.noise_offset)
        if self.wall - self._flushed_at > 10.0:  # live metrics for watchers, cheaply
            self.metrics.flush()
            self._flushed_at = self.wall
        bar.update(int(finished.sum()))
        recent = self.metrics.tail(20 * self.k)
        ret, succ = (np.mean([float(r[EPISODE_COLUMNS.index(c)]) for r in recent])
                     for c in ("return", "success"))
        bar.set_postfix_str(f"return {ret:.1f} success {succ:.2f} "
                            f"{self.step * self.k / max(self.wall, 1e-9):.0f} agent-steps/s",
                            refresh=False)

    def _evaluate(self) -> None:
        s = self.settings
        result = evaluate(self.learner.policy_numpy, self.world_cfg, self.k,
                          test_seeds(s.eval_episodes))
        means = result.agent_means()
        for i in range(self.k):
            self.evals.append([i, s.seeds[i], self.labels[i], self.step, int(self.episodes[i])]
                              + [float(means[m][i]) for m in METRICS])
        self.evals.flush()
        if s.keep_best:
            self._validate()

    def _validate(self) -> None:
        """keep_best: snapshot every agent whose validation score beats its best so far."""
        result = evaluate(self.learner.policy_numpy, self.world_cfg, self.k,
                          validation_seeds(self.settings.validation_episodes))
        means = result.agent_means()
        score = self.settings.validation_score(means)
        better = score > self.best_score
        for i in range(self.k):
            self.validations.append(
                [i, self.settings.seeds[i], self.labels[i], self.step, int(self.episodes[i])]
                + [float(means[m][i]) for m in METRICS] + [int(better[i])])
        self.validations.flush()
        if not better.any():
            return
        state = self.learner.state_dict(PARTS)
        if self.best is None:
            self.best = state
        else:
            rows = torch.from_numpy(better)
            for name, t in state.items():
                self.best[name][rows] = t[rows]
        self.best_score[better] = score[better]
        self.best_step[better] = self.step
        self.best_episode[better] = self.episodes[better]

    def _guard_action(self, action: np.ndarray) -> None:
        """Stop on a non-finite action before the worlds see it (they would raise ValueError)."""
        if not np.all(np.isfinite(action)):
            bad = np.flatnonzero(~np.isfinite(action).all(axis=1))
            raise TrainingError(f"non-finite action at env step {self.step + 1} for agents "
                                f"{bad.tolist()}; the last good checkpoint is kept")

    def _guard(self, losses: dict[str, np.ndarray], learned: np.ndarray) -> None:
        """Stop on the first non-finite loss, naming the step and the quantity.

        ``learned`` (K,) marks the agents that took a gradient step: the learner reports NaN
        for a loss it did not compute, so NaN counts as a failure only where the step was taken
        (an actor step also needs the agent's policy delay to have come round).
        """
        taken = {"critic_loss": learned,
                 "actor_loss": learned & (self.learner.n_updates % self.learner.policy_delay == 0)}
        for name, values in losses.items():
            mask = taken.get(name, ~np.isnan(values))
            if not np.all(np.isfinite(values[mask])):
                bad = np.flatnonzero(mask & ~np.isfinite(values))
                raise TrainingError(f"non-finite {name} at env step {self.step} for agents "
                                    f"{bad.tolist()}; the last good checkpoint is kept")

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._stop_requested:  # second Ctrl-C: stop now
            raise KeyboardInterrupt
        self._stop_requested = True

    # ------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> Path:
        """Everything needed to continue this run exactly; written atomically."""
        learner = self.learner
        for name, t in learner.state_dict(PARTS).items():
            if not torch.isfinite(t).all():
                raise TrainingError(f"non-finite parameter {name} at env step {self.step}; "
                                    "the last good checkpoint is kept")
        tensors = learner.state_dict(PARTS + OPTIM_PARTS)
        if self.best is not None:
            tensors.update({f"best.{name}": t for name, t in self.best.items()})
        arrays, rng_states = learner.training_state()
        world = self.env.world
        for name in WORLD_ARRAYS:
            arrays[f"world.{name}"] = np.ascontiguousarray(getattr(world, name))
        arrays["trainer.obs"] = self.obs
        arrays["trainer.episodes"] = self.episodes
        arrays["trainer.active"] = self.active
        for name, v in self.acc.items():
            arrays[f"trainer.acc.{name}"] = v
        meta = {
            "kind": "training-state",
            "step": self.step,
            "wall": self.wall,
            "metrics_rows": len(self.metrics),
            "noise_offset": self.noise_offset,
            "eval_rows": len(self.evals),
            "validation_rows": len(self.validations),
            "best": {"score": self.best_score.tolist(), "env_step": self.best_step.tolist(),
                     "episode": self.best_episode.tolist()} if self.best is not None else None,
            "env_rngs": [ckpt.numpy_rng_state(g) for g in self.env.np_random_list],
            "learner_rngs": rng_states,
            **policy_meta(learner, self.config),
        }
        self.metrics.flush()
        self.evals.flush()
        directory = self.run_dir / "checkpoints"
        path = ckpt.save_checkpoint(directory / f"ckpt-{self.step:09d}", tensors, meta, arrays)
        self._prune(directory)
        return path

    def _prune(self, directory: Path) -> None:
        manifests = sorted(directory.glob("ckpt-*.json"))
        for old in manifests[: -self.settings.keep_checkpoints]:
            stem = ckpt.checkpoint_stem(old)
            for suffix in (".json", ".safetensors", ".state.safetensors"):
                stem.with_name(stem.name + suffix).unlink(missing_ok=True)

    def restore(self, state: ckpt.Checkpoint) -> None:
        """Continue from a training-state checkpoint written by :meth:`save_checkpoint`."""
        meta, arrays = state.meta, state.arrays or {}
        if meta.get("kind") != "training-state":
            raise ckpt.CheckpointError(f"{state.path} is not a resumable training checkpoint")
        self.learner.load_state_dict(state.tensors, PARTS + OPTIM_PARTS)
        if meta.get("best") is not None:
            self.best = {name.removeprefix("best."): t.clone() for name, t in state.tensors.items()
                         if name.startswith("best.")}
            self.best_score = np.array(meta["best"]["score"], dtype=np.float64)
            self.best_step = np.array(meta["best"]["env_step"], dtype=np.int64)
            self.best_episode = np.array(meta["best"]["episode"], dtype=np.int64)
        self.learner.load_training_state(
            {k: v for k, v in arrays.items() if not k.startswith(("world.", "trainer."))},
            meta["learner_rngs"])
        world = self.env.world
        for name in WORLD_ARRAYS:
            getattr(world, name)[...] = arrays[f"world.{name}"]
        self.env._rngs = [ckpt.restore_numpy_rng(s) for s in meta["env_rngs"]]
        self.obs = arrays["trainer.obs"].copy()
        self.episodes = arrays["trainer.episodes"].copy()
        self.active = arrays["trainer.active"].copy()
        for name in self.acc:
            self.acc[name] = arrays[f"trainer.acc.{name}"].copy()
        self.step = int(meta["step"])
        self.noise_offset = int(meta.get("noise_offset", 0))
        self.wall = float(meta["wall"])
        # Metric rows written after this checkpoint are dropped: they will be produced again.
        self.metrics = AtomicCsvWriter(self.run_dir / "metrics.csv", EPISODE_COLUMNS, resume=True)
        self.evals = AtomicCsvWriter(self.run_dir / "eval.csv", EVAL_COLUMNS, resume=True)
        self.metrics.truncate(int(meta["metrics_rows"]))
        self.evals.truncate(int(meta["eval_rows"]))
        if self.settings.keep_best:
            self.validations = AtomicCsvWriter(self.run_dir / "validation.csv",
                                               VALIDATION_COLUMNS, resume=True)
            self.validations.truncate(int(meta.get("validation_rows", 0)))
        col = {name: EPISODE_COLUMNS.index(name) for name in ("agent", "episode", "return")}
        for row in self.metrics.rows:
            agent, episode = int(row[col["agent"]]), int(row[col["episode"]])
            self.returns[agent, episode] = float(row[col["return"]])


WORLD_ARRAYS = ("uav", "target", "obstacles", "wind", "seg_end", "turn_rates", "obs_noise",
                "steps", "distance", "phi_rel", "readings", "collided", "lost")


def policy_meta(learner: ActorCritic, config: dict) -> dict[str, Any]:
    """What a loader needs to rebuild and check the networks."""
    return {
        "obs_dim": learner.obs_dim,
        "act_dim": learner.act_dim,
        "observation": config["world"]["observation"],
        "hidden": list(learner.configs[0].hidden),
        "twin_critics": bool(learner.configs[0].twin_critics),
        "num_agents": learner.num_agents,
        "seeds": list(learner.seeds),
        "algos": [c.algo for c in learner.configs],
        "config": config,
    }


def save_policy(path: str | Path, learner: ActorCritic, config: dict) -> Path:
    """Actor, critic and targets of every agent, as safetensors + JSON (no pickle)."""
    meta = {"kind": "policy", **policy_meta(learner, config)}
    return ckpt.save_checkpoint(path, learner.state_dict(PARTS), meta)


def load_init(learner: ActorCritic, init: ckpt.Checkpoint, parts: Sequence[str],
              world: WorldConfig) -> None:
    """Start ``learner`` from a saved policy: agent k from agent k, or all from a single one."""
    meta = init.meta
    ckpt.check_compatible(meta, {"obs_dim": world.obs_dim, "act_dim": 2,
                                 "observation": world.observation,
                                 "hidden": list(learner.configs[0].hidden),
                                 "twin_critics": bool(learner.configs[0].twin_critics)},
                          checkpoint=init.path)
    tensors = init.tensors
    n = int(meta.get("num_agents", 1))
    if n != learner.num_agents:
        if n != 1:
            raise ckpt.CheckpointError(
                f"checkpoint {init.path} holds {n} agents but this run trains "
                f"{learner.num_agents}: use as many seeds, or a single-agent checkpoint")
        tensors = {name: t.expand(learner.num_agents, *t.shape[1:]).contiguous()
                   for name, t in tensors.items()}
    learner.load_state_dict(tensors, parts)


def _progress(total: int, done: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=int(done), disable=not enabled, unit="ep",
                dynamic_ncols=True, mininterval=1.0)


def carry_over(trainer: Trainer, previous: ckpt.Checkpoint, keep: Sequence[str]) -> None:
    """Continue what ``keep`` names from a previous run's last training checkpoint:
    "optimizer" (Adam moments and steps), "replay" (the buffers), "noise_schedule" (the
    Gaussian episode index goes on from the previous run's episode count)."""
    if previous.meta.get("kind") != "training-state":
        raise ckpt.CheckpointError(f"{previous.path} is not a training checkpoint")
    if int(previous.meta.get("num_agents", -1)) != trainer.k:
        raise ckpt.CheckpointError(f"{previous.path} holds {previous.meta.get('num_agents')} "
                                   f"agents, this run has {trainer.k}")
    if "optimizer" in keep:
        trainer.learner.load_state_dict(previous.tensors, OPTIM_PARTS)
    if "replay" in keep:
        arrays = previous.arrays or {}
        trainer.learner.buffer.load_state_dict(
            {n.removeprefix("replay."): a for n, a in arrays.items() if n.startswith("replay.")})
    if "noise_schedule" in keep:
        episodes = (previous.arrays or {})["trainer.episodes"]
        trainer.noise_offset = int(previous.meta.get("noise_offset", 0)) + int(episodes.max())


def train(
    run_dir: str | Path,
    world: WorldConfig,
    learners: LearnerConfig | Sequence[LearnerConfig],
    settings: TrainSettings,
    init: ckpt.Checkpoint | None = None,
    init_parts: Sequence[str] = PARTS,
    resume: bool = False,
    extra_config: dict | None = None,
    carry: ckpt.Checkpoint | None = None,
    keep: Sequence[str] = (),
) -> TrainResult:
    """Train (or, with ``resume``, continue) a run in ``run_dir``.

    ``init``: a policy to start from (``init_parts`` of it); ``carry`` + ``keep``: see
    :func:`carry_over`.
    """
    trainer = Trainer(run_dir, world, learners, settings, init, init_parts, extra_config)
    if resume:
        state = ckpt.latest_good_checkpoint(Path(run_dir) / "checkpoints", "ckpt-*")
        if state is None:
            raise ckpt.CheckpointError(f"no usable checkpoint in {Path(run_dir) / 'checkpoints'}")
        trainer.restore(state)
    else:
        if carry is not None and keep:
            carry_over(trainer, carry, keep)
        trainer.start()
    return trainer.run()
