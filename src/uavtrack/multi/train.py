"""Parameter-shared off-policy learning for teams (docs/model.md §12.3).

Every UAV of a team flies its seed's one actor; each UAV's transition goes into that seed's
replay buffer, and each stored transition is followed by one gradient step, as in the
single-UAV trainer. The learner is the fused, seed-batched DDPG / MN-DDPG / TD3
(``uavtrack.agents.actor_critic``): K seeds train side by side, seed k flying the team
worlds ``k * worlds ... (k + 1) * worlds - 1``, with one exploration process per UAV.

A team run can start from a single-UAV policy (transfer by task decomposition, one more
stage): its actor takes the single UAV's weights for the own observation and zero weights for
the teammate block, so the team starts flying exactly as the single-UAV policy does; the
critic starts fresh and trains alone for ``critic_warmup`` updates.

With ``filters`` (multi/separation.py: the separation filter, the safety filter or both) the
team trains through them: every command goes through them before the worlds take it, the
buffers store the command the worlds received (as the single-UAV ``train --shield``), and
every validation flies through a fresh copy of them.

The run directory holds ``config.json``, ``eval.csv`` (validation after every
``eval_every`` team episodes of each seed) and ``policy`` (each seed's best validation
snapshot, a policy :func:`uavtrack.policy.load_policy` reads).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from uavtrack.agents.actor_critic import ActorCritic
from uavtrack.agents.config import OffPolicyConfig
from uavtrack.agents.learners import make_learner
from uavtrack.agents.noise import Noise, make_noise
from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError
from uavtrack.evaluation import validation_seeds
from uavtrack.multi.evaluation import TEAM_METRICS, evaluate_team
from uavtrack.multi.separation import TeamFilterSpec
from uavtrack.multi.vector_env import TeamVectorEnv
from uavtrack.storage.files import atomic_write_json, atomic_write_text
from uavtrack.storage.run_directory import write_marker
from uavtrack.train import checkpoint as ckpt

if TYPE_CHECKING:
    from uavtrack.policies.load import LoadedPolicy

OFF_POLICY = ("ddpg", "mn-ddpg", "td3")


@dataclass(frozen=True)
class TeamTrainSettings:
    """What a team run does besides the learner's hyperparameters."""

    episodes: int = 200
    """Team episodes per seed."""
    seeds: tuple[int, ...] = (0,)
    worlds: int = 1
    """Team worlds flown side by side per seed."""
    eval_every: int = 20
    """Validate after this many team episodes (and at the end)."""
    eval_episodes: int = 50
    """Validation episodes (seeds from 2,000,000 on: never the test seeds)."""
    learner: dict[str, Any] = field(default_factory=dict)
    """OffPolicyConfig fields; ``algo`` in ddpg, mn-ddpg, td3."""

    def __post_init__(self) -> None:
        for name in ("episodes", "worlds", "eval_every", "eval_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"team training: {name} must be a positive integer, got "
                                  f"{value!r}")
        if not self.seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0
                                 for s in self.seeds):
            raise ConfigError(f"team training: seeds must be non-negative integers, got "
                              f"{list(self.seeds)!r}")
        algo = self.learner.get("algo", "td3")
        if algo not in OFF_POLICY:
            raise ConfigError(f"team training: algo must be one of {list(OFF_POLICY)}, got "
                              f"{algo!r}")

    def learner_config(self) -> OffPolicyConfig:
        return OffPolicyConfig(**{"algo": "td3", **self.learner})


@dataclass
class TeamTrainResult:
    """Per seed: the best validation snapshot's layers and its metrics; every validation."""

    actors: list[dict[str, torch.Tensor]]
    """Per seed, its actor's tensors as a policy stores them (without the seed axis)."""
    best: list[dict[str, float]]
    history: list[dict[str, float]]
    seconds: float


def score(metrics: dict[str, float]) -> float:
    """Which validation snapshot a run keeps: team tracking less the collision rates."""
    return metrics["team_tracking_ratio"] - metrics["collided"] - metrics["uav_collided"]


def train_team(cfg: WorldConfig, settings: TeamTrainSettings,
               init: LoadedPolicy | None = None, out: Path | None = None,
               task: str = "multi", log: Any = None, filters: TeamFilterSpec | None = None
               ) -> TeamTrainResult:
    """Train one shared actor per seed on ``cfg``'s teams (through ``filters`` when given);
    write the run to ``out``."""
    if not cfg.is_team:
        raise ConfigError("team training needs a team world: num_uavs or num_targets > 1 "
                          "(--task multi)")
    lcfg = settings.learner_config()
    started = time.process_time()
    record = {"task": task, "world": cfg.to_dict(), "team_train": dataclasses.asdict(settings),
              "init": None if init is None else str(init.path),
              **({} if filters is None else filters.record())}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_marker(out, "run")  # uavtrack's: --force may replace what it writes there
        atomic_write_json(out / "config.json", {**record, "learner": lcfg.to_dict()})
    trainer = TeamTrainer(cfg, settings, lcfg, init, log, filters)
    result = trainer.run()
    result.seconds = time.process_time() - started
    if out is not None:
        _write_run(out, cfg, settings, lcfg, result, record)
    return result


class TeamTrainer:
    """K seeds x ``worlds`` team worlds of M UAVs, one fused learner."""

    def __init__(self, cfg: WorldConfig, settings: TeamTrainSettings, lcfg: OffPolicyConfig,
                 init: LoadedPolicy | None, log: Any, filters: TeamFilterSpec | None = None
                 ) -> None:
        self.cfg, self.settings, self.log, self.filters = cfg, settings, log, filters
        self.command_filter = None if filters is None else filters.build(cfg)
        seeds = list(settings.seeds)
        self.k, self.w, self.m = len(seeds), settings.worlds, cfg.num_uavs
        self.rows = self.w * self.m  # UAVs per seed
        learner = make_learner(cfg.obs_dim, 2, lcfg, seeds)
        assert isinstance(learner, ActorCritic)
        self.learner = learner
        if init is not None:
            _take_actor(learner, init, cfg)
        self.noise: Noise = make_noise(
            lcfg.noise, self.k * self.rows, 2,
            [np.random.default_rng([seed, 7, row]) for seed in seeds for row in range(self.rows)],
            ou_beta=lcfg.ou_beta, ou_sigma=lcfg.ou_sigma, ou_mean=lcfg.ou_mean,
            sigma0_sq=lcfg.gauss_sigma0_sq, delta=lcfg.gauss_delta)
        self.row_episodes = np.zeros(self.k * self.rows, dtype=np.int64)
        self.noise.set_episode(self.row_episodes)
        self.env = TeamVectorEnv(self.k * self.w, config=cfg)
        self.world_seeds = [seed * 1000 + i for seed in seeds for i in range(self.w)]
        self.episodes = np.zeros(self.k, dtype=np.int64)
        self.best_layers: list[dict[str, torch.Tensor] | None] = [None] * self.k
        self.best_metrics: list[dict[str, float] | None] = [None] * self.k
        self.history: list[dict[str, float]] = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(K, rows, 2): clip(mu(s) + each UAV's noise, -1, 1), through the filters if any."""
        mu = self.learner.policy_numpy(obs.reshape(self.k, self.rows, -1))
        noise = self.noise.sample().reshape(self.k, self.rows, 2)
        action = np.clip(mu + noise, -1.0, 1.0).astype(np.float32)
        if self.command_filter is None:
            return action
        sent = self.command_filter(obs.reshape(-1, obs.shape[-1]), action.reshape(-1, 2))
        return sent.reshape(action.shape).astype(np.float32)  # what the worlds take and learn

    def run(self) -> TeamTrainResult:
        k, rows = self.k, self.rows
        obs, _ = self.env.reset(seed=self.world_seeds)
        if self.command_filter is not None:
            self.command_filter.reset()
        next_eval = np.full(k, self.settings.eval_every)
        self._validate(np.ones(k, dtype=bool))  # the initial actor: a snapshot to keep
        while (self.episodes < self.settings.episodes).any():
            flat = obs.reshape(k, rows, -1)
            action = self.act(flat)
            next_obs, reward, terminated, _, info = self.env.step(action.reshape(
                k * self.w, self.m, 2))
            ended = info.get("_final_obs", np.zeros(k * self.w, dtype=bool))
            real = next_obs.copy()
            if ended.any():
                real[ended] = info["final_obs"][ended]
            real = real.reshape(k, rows, -1)
            reward, terminated = reward.reshape(k, rows), terminated.reshape(k, rows)
            training = (self.episodes < self.settings.episodes)[:, None]
            active = info["active"].reshape(k, rows) & training
            for j in range(rows):  # each UAV's transition, then one gradient step
                if active[:, j].any():
                    self.learner.observe(flat[:, j], action[:, j], reward[:, j], real[:, j],
                                         terminated[:, j], active[:, j])
                    self.learner.update(active[:, j])
            if ended.any():
                restarted = np.repeat(ended, self.m)
                if self.command_filter is not None:
                    self.command_filter.reset(np.flatnonzero(restarted))
                self.row_episodes[restarted] += 1
                self.noise.reset(restarted)
                self.noise.set_episode(self.row_episodes)
                done_per_seed = ended.reshape(k, self.w).sum(axis=1) * training[:, 0]
                self.episodes += done_per_seed
                due = (done_per_seed > 0) & ((self.episodes >= next_eval)
                                             | (self.episodes >= self.settings.episodes))
                if due.any():
                    self._validate(due)
                    next_eval[due] += self.settings.eval_every
            obs = next_obs
        layers = [b for b in self.best_layers if b is not None]
        metrics = [b for b in self.best_metrics if b is not None]
        return TeamTrainResult(layers, metrics, self.history, 0.0)

    def _validate(self, due: np.ndarray) -> None:
        cfg = self.cfg
        result = evaluate_team(self.learner.policy_numpy, cfg, self.k,
                               validation_seeds(self.settings.eval_episodes),
                               command_filter=None if self.filters is None
                               else self.filters.build(cfg))
        means = result.agent_means()
        actor = self.learner.state_dict(("actor",))
        for i in np.flatnonzero(due):
            metrics = {name: float(means[name][i]) for name in TEAM_METRICS}
            metrics.update(seed=float(self.settings.seeds[i]), episodes=float(self.episodes[i]))
            self.history.append(metrics)
            if self.log is not None:
                self.log(f"seed {self.settings.seeds[i]} episode {self.episodes[i]}: team "
                         f"tracking {metrics['team_tracking_ratio']:.3f}, collisions "
                         f"{metrics['collided']:.3f}, UAV-UAV {metrics['uav_collided']:.3f}")
            best = self.best_metrics[i]
            if best is None or score(metrics) > score(best):
                self.best_metrics[i] = metrics
                self.best_layers[i] = {n: t[i].clone() for n, t in actor.items()}


def _take_actor(learner: ActorCritic, init: LoadedPolicy, cfg: WorldConfig) -> None:
    """Seed k's actor (and its target) from the single-UAV policy's agent k mod its count:
    the teammate block's input weights start at zero."""
    own = cfg.observation_layout.own_size
    theirs = int(init.meta["obs_dim"])
    if theirs not in (own, cfg.obs_dim):
        raise ConfigError(f"{init.path} observes {theirs} values; this team's UAVs observe "
                          f"{own} (+ {cfg.obs_dim - own} of teammates)")
    if list(init.meta.get("hidden", [])) != list(learner.configs[0].hidden):
        raise ConfigError(f"{init.path} has hidden sizes {init.meta.get('hidden')}; train the "
                          f"team with the same ([learner] hidden)")
    state = ckpt.load_checkpoint(init.path)
    ours = learner.state_dict(("actor",))
    picks = [i % init.num_agents for i in range(learner.num_agents)]
    tensors = {}
    for name, mine in ours.items():
        source = state.tensors[name][picks]
        widened = torch.zeros_like(mine)
        widened[:, : source.shape[1]] = source
        tensors[name] = widened
    learner.load_state_dict(tensors, ("actor",))
    learner.actor_target.flat.copy_(learner.actor.flat)


def _write_run(out: Path, cfg: WorldConfig, settings: TeamTrainSettings, lcfg: OffPolicyConfig,
               result: TeamTrainResult, record: dict[str, Any]) -> None:
    """eval.csv and the policy; its meta's ``config`` is the run's ``record`` (its filters
    too, which evaluate's --separation and --shield then take)."""
    header = ["seed", "episodes", *TEAM_METRICS]
    lines = [",".join(header)] + [",".join(f"{row[h]:g}" for h in header)
                                  for row in result.history]
    atomic_write_text(out / "eval.csv", "\n".join(lines) + "\n")
    tensors = {name: torch.stack([a[name] for a in result.actors]).contiguous()
               for name in result.actors[0]}
    k = len(settings.seeds)
    meta = {"kind": "policy", "act_dim": 2, "obs_dim": cfg.obs_dim,
            "observation": cfg.observation, "hidden": list(lcfg.hidden), "num_agents": k,
            "algos": [lcfg.algo] * k, "seeds": list(settings.seeds), "parts": ["actor"],
            "twin_critics": bool(lcfg.twin_critics), "team": True,
            "config": record,
            "validation": result.best, "cpu_seconds": result.seconds}
    ckpt.save_checkpoint(out / "policy", tensors, meta)
