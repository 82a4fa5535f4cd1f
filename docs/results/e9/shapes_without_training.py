"""E9's subjects that need no training, on every team shape: assignment + pursuit and the
single-UAV pretrained:final on every UAV, 200 test episodes (seeds 1,000,000+).

    OMP_NUM_THREADS=1 python docs/results/e9/shapes_without_training.py
"""

from __future__ import annotations

import numpy as np

from uavtrack.config import NEIGHBOUR_VALUES, world_config
from uavtrack.evaluation import test_seeds
from uavtrack.experiments.e9_teams import SHAPES, SHOWN
from uavtrack.multi.evaluation import evaluate_team
from uavtrack.multi.guidance import TeamPursuit
from uavtrack.policies.load import load_policy
from uavtrack.stats import summarize


def main() -> None:
    single = load_policy("pretrained:final")
    seeds = test_seeds(200)
    print("| shape | policy | " + " | ".join(SHOWN) + " |")
    print("|---|---|" + "---|" * len(SHOWN))
    for m, n in SHAPES:
        cfg = world_config("multi", num_uavs=m, num_targets=n)
        own = cfg.obs_dim - NEIGHBOUR_VALUES * cfg.neighbours

        def zero_shot(obs: np.ndarray, own: int = own) -> np.ndarray:
            return single(obs[..., :own])

        for label, policy, k in (("assignment + pursuit", TeamPursuit(cfg), 1),
                                 ("pretrained:final zero-shot", zero_shot, single.num_agents)):
            means = evaluate_team(policy, cfg, k, seeds).agent_means()
            cells = []
            for name in SHOWN:
                s = summarize(means[name])
                cells.append(f"{s['mean']:.3f}" if k == 1 else
                             f"{s['mean']:.3f} [{s['ci_low']:.3f}, {s['ci_high']:.3f}]")
            print(f"| {m} x {n} | {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
