"""The training runs of the experiments (E1-E4: :mod:`.paper`, E5: :mod:`.e5_robustness`, E7:
:mod:`.e7_sim_to_sim`): the shipped curriculum scaled, the runs from scratch, and training
each unless it is finished (a killed run resumes from its checkpoint)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.ppo import PPO_PARTS
from uavtrack.config import world_config
from uavtrack.experiments.report import curriculum_report
from uavtrack.train.curriculum import (
    Curriculum,
    load_curriculum,
    preset_path,
    run_curriculum,
    stage_settings,
)
from uavtrack.train.entry import run_or_resume
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec

__all__ = ["E2_EPISODES", "E2_TEST_EPISODES", "E4_EPISODES", "FINAL_TEST_EPISODES",
           "PAPER_EXPERIMENTS", "ScratchRun", "e4_scratch_runs", "ensure_curriculum",
           "scaled_curriculum", "scaled_preset", "scratch_pair", "scratch_single", "train_scratch",
           "trainings"]

E2_TEST_EPISODES = 50  # [P]
E2_EPISODES = 300  # training episodes of E2's runs and of E4's runs from scratch [R]
E4_EPISODES = 800
FINAL_TEST_EPISODES = 200
PAPER_EXPERIMENTS = ["e1", "e2", "e3", "e4"]  # "all": the paper's; E5, E7 (ours) on their own


def scaled_preset(name: str, num_seeds: int, scale: float,
                  world: dict[str, Any] | None = None, algo: str | None = None) -> Curriculum:
    """A shipped curriculum with ``num_seeds`` seeds, its stages' episodes scaled, ``world``
    fields set in every stage and, with ``algo``, every stage that learner's; for PPO the
    transfer stages carry its parts (its networks, log-std and observation statistics)."""
    base = load_curriculum(preset_path(name), list(range(num_seeds)))
    stages = []
    for s in base.stages:
        s = dataclasses.replace(s, episodes=max(1, round(s.episodes * scale)),
                                world={**s.world, **(world or {})})
        if algo is not None:
            s = dataclasses.replace(s, algo=algo, transfer=PPO_PARTS if algo == "ppo"
                                    and s.transfer else s.transfer)
        stages.append(s)
    return dataclasses.replace(base, stages=tuple(stages))


def scaled_curriculum(num_seeds: int, scale: float, algo: str = "mn-ddpg") -> Curriculum:
    """The shipped curriculum (:func:`scaled_preset` of "curriculum") for ``algo``."""
    return scaled_preset("curriculum", num_seeds, scale, algo=algo)


def ensure_curriculum(out: Path, num_seeds: int, scale: float, progress: bool,
                      algo: str = "mn-ddpg") -> tuple[Curriculum, Path]:
    """The scaled curriculum of ``algo``, trained into ``out`` unless finished, with its
    report; its directory."""
    curriculum = scaled_curriculum(num_seeds, scale, algo)
    directory = out / f"curriculum-{algo}"
    run_curriculum(curriculum, directory, progress=progress)
    curriculum_report(curriculum, directory)
    return curriculum, directory


SCRATCH_EXTRA = {"experiment": "ddpg-vs-mn-ddpg"}


class ScratchRun(NamedTuple):
    """A training run from scratch of the experiments: its task, learners and settings, and
    what its config.json records besides."""

    task: str
    learners: list[LearnerConfig]
    settings: TrainSettings
    extra: dict[str, str]


def scratch_pair(task: str, episodes: int, num_seeds: int, final_eval: int,
                 keep_best: bool = False, progress: bool = False) -> ScratchRun:
    """DDPG and MN-DDPG from scratch side by side in one batch (shapes agree)."""
    seeds = list(range(num_seeds))
    configs = [LearnerConfig(algo="ddpg")] * num_seeds + [LearnerConfig(algo="mn-ddpg")] * num_seeds
    # Agent seeds must be distinct; DDPG agent i and MN-DDPG agent i use seeds i and 1000 + i.
    settings = TrainSettings(episodes=episodes, seeds=tuple(seeds + [1000 + s for s in seeds]),
                             labels=("ddpg",) * num_seeds + ("mn-ddpg",) * num_seeds,
                             final_eval_episodes=final_eval, keep_best=keep_best,
                             progress=progress)
    return ScratchRun(task, configs, settings, SCRATCH_EXTRA)


def scratch_single(algo: str, task: str, episodes: int, num_seeds: int, final_eval: int,
                   keep_best: bool, progress: bool = False) -> ScratchRun:
    """One more learner from scratch (E4's SAC and PPO rows), agents 0..num_seeds-1, in a
    run of its own: its networks or its loop differ from the DDPG pair's."""
    settings = TrainSettings(episodes=episodes, seeds=tuple(range(num_seeds)),
                             labels=(algo,) * num_seeds, final_eval_episodes=final_eval,
                             keep_best=keep_best, progress=progress)
    return ScratchRun(task, [LearnerConfig(algo=algo)] * num_seeds, settings,
                      {"experiment": f"e4-{algo}-from-scratch"})


def train_scratch(run_dir: Path, run: ScratchRun) -> Path:
    """Train ``run`` into ``run_dir`` unless it is finished (resumed from its checkpoint)."""
    spec = RunSpec.from_extra(world_config(run.task), run.learners, run.settings,
                              {"task": run.task, **run.extra})
    run_or_resume(spec, run_dir)
    return run_dir


def e4_scratch_runs(num_seeds: int, scale: float, scratch_algos: Sequence[str],
                    progress: bool = False) -> dict[str, ScratchRun]:
    """E4's runs from scratch by directory name: the DDPG/MN-DDPG pair, then one run per
    learner of ``scratch_algos``; they choose their policies as the curriculum's final stage
    does, with the same episode budget."""
    episodes = max(1, round(E4_EPISODES * scale))
    base = scaled_curriculum(num_seeds, scale)
    keep_best = stage_settings(base, base.stages[-1], False).keep_best
    runs = {"scratch": scratch_pair("obstacles", episodes, num_seeds, FINAL_TEST_EPISODES,
                                    keep_best, progress)}
    for algo in scratch_algos:
        runs[f"scratch-{algo}"] = scratch_single(algo, "obstacles", episodes, num_seeds,
                                                 FINAL_TEST_EPISODES, keep_best, progress)
    return runs


def trainings(which: str, out: str | Path, num_seeds: int, scale: float,
              transfer_algos: Sequence[str] = ("mn-ddpg", "td3"),
              scratch_algos: Sequence[str] = ()) -> dict[Path, Curriculum | ScratchRun]:
    """Every training run of the experiments ``which`` ("e1" ... "e4", "all"), by directory:
    a Curriculum or a ScratchRun. They are independent of each other, so they may run side
    by side (``uavtrack reproduce --ray``: the sweep engine); the experiments then find them
    finished and only evaluate and draw."""
    out = Path(out)
    names = PAPER_EXPERIMENTS if which == "all" else [which]
    runs: dict[Path, Curriculum | ScratchRun] = {}
    if {"e1", "e3", "e4"} & set(names):
        runs[out / "curriculum-mn-ddpg"] = scaled_curriculum(num_seeds, scale)
    if "e2" in names:
        runs[out / "e2" / "run"] = scratch_pair(
            "cv", max(1, round(E2_EPISODES * scale)), num_seeds, E2_TEST_EPISODES)
    if "e4" in names:
        for name, run in e4_scratch_runs(num_seeds, scale, scratch_algos).items():
            runs[out / "e4" / name] = run
        for algo in transfer_algos:
            runs[out / f"curriculum-{algo}"] = scaled_curriculum(num_seeds, scale, algo)
    if "e5" in names:  # E5's rows for E4's extra learners (its curricula train in E5 itself)
        for name, run in e4_scratch_runs(num_seeds, scale, scratch_algos).items():
            if name != "scratch":
                runs[out / "e4" / name] = run
    return runs
