"""MN-DDPG really learns sub-task 1 (uavtrack/CV-v0) within a CI budget.

Measured on a 2-core machine with the default learner (seeds 0-4, evaluation on 20 test
seeds): after 20,000 environment steps (about 70-80 episodes) every seed's deterministic
evaluation return lay between 227 and 314 with success 1.0, while a uniformly random policy
scores about -135 with success 0.22 (a zero action -124, 0.28). The thresholds below leave a
wide margin under the learned values and far above the random ones.

Marked ``slow`` (about 30 s on one thread): ``make test`` (CI) runs it like every other test;
``pytest -m "not slow"`` leaves it out of a quick local loop.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uavtrack.agents.config import LearnerConfig
from uavtrack.config import world_config
from uavtrack.evaluation import evaluate
from uavtrack.evaluation import test_seeds as eval_seeds
from uavtrack.train.settings import TrainSettings
from uavtrack.train.trainer import train

EPISODES = 80
MIN_EVAL_RETURN = 150.0
MIN_SUCCESS_GAIN = 0.4  # over the random policy's success rate


@pytest.mark.slow
def test_mn_ddpg_learns_to_track_a_straight_line_target(tmp_path) -> None:
    torch.set_num_threads(1)  # measured fastest for two agents; robust on a busy machine
    cfg = world_config("cv")
    settings = TrainSettings(episodes=EPISODES, seeds=(0, 1), eval_interval=10_000,
                             eval_episodes=5, final_eval_episodes=20, progress=False)
    result = train(tmp_path / "run", cfg, LearnerConfig(algo="mn-ddpg"), settings)
    learned = result.final.agent_means()

    rng = np.random.default_rng(0)
    random = evaluate(lambda o: rng.uniform(-1, 1, (*o.shape[:-1], 2)), cfg, 1, eval_seeds(20))
    random_success = float(random.agent_means()["success"][0])

    assert learned["return"].mean() >= MIN_EVAL_RETURN, learned["return"]
    assert learned["success"].mean() >= random_success + MIN_SUCCESS_GAIN, learned["success"]
    assert learned["tracking_ratio"].mean() > 0.5, learned["tracking_ratio"]
