"""Where the time of `uavtrack reproduce e1` (the shipped curriculum) goes: measured unit costs
times the counts the curriculum implies.

Unit costs, measured here on this machine with one torch thread: one training iteration of K
agents (every world steps, every agent takes a gradient step; after learning_starts), one
world-step of a batched evaluation at the width of a periodic evaluation, of a validation
check and of a final evaluation, and one checkpoint. Counts, from presets/curriculum.toml and
TrainSettings: iterations = episodes x max_steps per stage (an upper bound: a trained policy
flies most episodes to the time limit), an evaluation at the start and every eval_interval
iterations, with keep_best a validation check at each and after the last episode, the final
evaluation (twice with keep_best: last weights and kept snapshots), a checkpoint every
checkpoint_interval iterations. Prints the estimated split and the total.

    python benchmarks/reproduce_profile.py [--seeds 5] [--iterations 600]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch

from uavtrack.agents.config import LearnerConfig
from uavtrack.evaluation import evaluate, test_seeds, validation_seeds
from uavtrack.experiments.runs import scaled_curriculum
from uavtrack.train.curriculum import stage_settings
from uavtrack.train.spec import RunSpec
from uavtrack.train.trainer import Trainer


def unit_costs(seeds: int, iterations: int, eval_widths: dict[str, int]) -> dict[str, float]:
    """Seconds per training iteration, per evaluation world-step (by kind), per checkpoint."""
    curriculum = scaled_curriculum(seeds, 1.0)
    stage = curriculum.stages[-1]
    cfg = stage.world_config()
    settings = stage_settings(curriculum, stage, progress=False)
    trainer = Trainer(tempfile.mkdtemp(), RunSpec.of(cfg, LearnerConfig(algo=stage.algo), settings))
    trainer.obs, _ = trainer.env.reset(seed=list(settings.seeds))
    trainer.learner.episode_start(trainer.active, trainer.episodes)
    while not trainer.learner.ready().all():  # past learning_starts: every step learns
        trainer._iteration()
    t0 = time.perf_counter()
    for _ in range(iterations):
        trainer._iteration()
    costs = {"iteration": (time.perf_counter() - t0) / iterations}
    policy = trainer.learner.policy_numpy
    for kind, episodes in eval_widths.items():
        seeds_ = validation_seeds(episodes) if kind == "validation" else test_seeds(episodes)
        t0 = time.perf_counter()
        result = evaluate(policy, cfg, seeds, seeds_)
        costs[kind] = (time.perf_counter() - t0) / float(result.metrics["length"].sum())
    t0 = time.perf_counter()
    trainer.save_checkpoint()
    costs["checkpoint"] = time.perf_counter() - t0
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=600)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.backends.mkldnn.enabled = False  # as the CLI trains
    curriculum = scaled_curriculum(args.seeds, 1.0)
    first = stage_settings(curriculum, curriculum.stages[0], progress=False)
    widths = {"periodic evaluation": first.eval_episodes,
              "validation": first.validation_episodes,
              "final evaluation": curriculum.eval_episodes}
    cost = unit_costs(args.seeds, args.iterations, widths)
    k = args.seeds
    seconds = dict.fromkeys(("training steps", "periodic evaluation", "validation",
                             "final evaluation", "checkpoints"), 0.0)
    for stage in curriculum.stages:
        s = stage_settings(curriculum, stage, progress=False)
        steps = stage.world_config().max_steps
        iterations = stage.episodes * steps
        evals = 1 + iterations // s.eval_interval
        seconds["training steps"] += iterations * cost["iteration"]
        seconds["periodic evaluation"] += (evals * s.eval_episodes * k * steps
                                           * cost["periodic evaluation"])
        if s.keep_best:
            seconds["validation"] += ((evals + 1) * s.validation_episodes * k * steps
                                      * cost["validation"])
        seconds["final evaluation"] += ((2 if s.keep_best else 1) * curriculum.eval_episodes
                                        * k * steps * cost["final evaluation"])
        seconds["checkpoints"] += (iterations // s.checkpoint_interval + 1) * cost["checkpoint"]
    total = sum(seconds.values())
    print(f"unit costs ({k} agents): iteration {cost['iteration'] * 1e3:.2f} ms; evaluation "
          + ", ".join(f"{kind} {cost[kind] * 1e6:.2f} us/world-step" for kind in widths)
          + f"; checkpoint {cost['checkpoint']:.2f} s")
    print(f"reproduce e1 --seeds {k}, training of the curriculum (upper bound, report and "
          "figures not counted):")
    for what, s_ in seconds.items():
        print(f"  {what:20s} {s_ / 60:6.1f} min  {s_ / total:6.1%}")
    print(f"  {'total':20s} {total / 60:6.1f} min")


if __name__ == "__main__":
    main()
