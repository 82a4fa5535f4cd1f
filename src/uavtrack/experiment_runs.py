"""The experiments' training runs: moved to :mod:`uavtrack.experiments.runs`; its names, as
before."""

from uavtrack.experiments.runs import (
    E2_EPISODES,
    E2_TEST_EPISODES,
    E4_EPISODES,
    FINAL_TEST_EPISODES,
    PAPER_EXPERIMENTS,
    ScratchRun,
    e4_scratch_runs,
    ensure_curriculum,
    scaled_curriculum,
    scratch_pair,
    scratch_single,
    train_scratch,
    trainings,
)

__all__ = ["E2_EPISODES", "E2_TEST_EPISODES", "E4_EPISODES", "FINAL_TEST_EPISODES",
           "PAPER_EXPERIMENTS", "ScratchRun", "e4_scratch_runs", "ensure_curriculum",
           "scaled_curriculum", "scratch_pair", "scratch_single", "train_scratch", "trainings"]
