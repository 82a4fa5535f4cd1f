"""The paper's experiments E1-E4 (docs/model.md §6); their training runs: :mod:`.runs`.

| id | paper      | what                                                                  |
|----|------------|-----------------------------------------------------------------------|
| E1 | Fig. 6-8   | trajectory, distance and speed of the N1, N2 and final policies       |
| E2 | Fig. 9, 10 | DDPG vs MN-DDPG on sub-task 1: training return; 50 test episodes      |
| E3 | Fig. 11    | N1 on sub-task 2 without fine-tuning, against N2                      |
| E4 | Fig. 12    | final task: DDPG, MN-DDPG (optionally SAC, PPO) from scratch vs       |
|    |            | MN-DDPG/TD3 + transfer                                                |

Every experiment writes PNG figures and a markdown + CSV table into its folder. Runs are
resumable like the curriculum: a finished training run is not repeated, so ``reproduce all``
after ``reproduce e4`` only adds what is missing. E1, E3 and E4 share one curriculum run.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uavtrack.evaluation import evaluate, test_seeds
from uavtrack.experiments.common import (
    agent_rows,
    ci_summary,
    eval_curve,
    format_ci,
    per_label,
    summary_table,
)
from uavtrack.experiments.runs import (
    E2_EPISODES,
    E2_TEST_EPISODES,
    E4_EPISODES,
    FINAL_TEST_EPISODES,
    e4_scratch_runs,
    ensure_curriculum,
    scratch_pair,
    train_scratch,
)
from uavtrack.plots import plot_curves
from uavtrack.policies.load import load_policy
from uavtrack.report import curves_by_label, episode_figure
from uavtrack.stats import first_sustained_episode
from uavtrack.storage.files import atomic_write_text

__all__ = ["E4_THRESHOLD", "e1", "e2", "e3", "e4"]

# Evaluation return that counts as "solved" for E4's episodes-to-threshold column [R]: on the
# final task N2 scores about 140 before fine-tuning, the classical pursuit guidance about 280,
# and the fine-tuned policies level off near 290 (single evaluations dip when an episode ends
# in a collision), so 200 lies clearly between the start and the plateau.
E4_THRESHOLD = 200.0


# --------------------------------------------------------------------------------- E1-E4
def e1(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    curriculum, cdir = ensure_curriculum(out.parent, num_seeds, scale, progress)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stage in curriculum.stages:
        policy = load_policy(cdir / stage.name)
        path, _ = episode_figure(policy, stage.world_config(), policy.num_agents,
                                 out / f"fig6-8_{stage.name}.png",
                                 title=f"E1: {stage.name} policy on '{stage.task}'")
        written.append(path)
    return written


def e2(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    run_dir = train_scratch(out / "run", scratch_pair(
        "cv", max(1, round(E2_EPISODES * scale)), num_seeds, E2_TEST_EPISODES,
        progress=progress))
    curves = curves_by_label(run_dir / "metrics.csv", "return")
    fig = plot_curves(curves, out / "fig9_training_return.png",
                      title=f"E2: sub-task 1 (CV target), {num_seeds} seeds each")
    groups = per_label(agent_rows(run_dir))
    converged = {label: {"converged training return (last 10%)": _tail_mean(c)}
                 for label, c in curves.items()}
    md, csv = summary_table(groups, ("return", "success", "tracking_ratio", "lost"), converged)
    atomic_write_text(out / "table.csv", csv)
    table = atomic_write_text(out / "table.md", (
        f"# E2: DDPG vs MN-DDPG on sub-task 1\n\n{E2_TEST_EPISODES} deterministic test episodes "
        f"per seed; mean and 95% bootstrap CI across seeds.\n\n{md}\n"))
    return [fig, table]


def _tail_mean(curve: np.ndarray) -> str:
    n = max(1, curve.shape[1] // 10)
    per_seed = curve[:, -n:].mean(axis=1)
    return format_ci(ci_summary(per_seed), ".1f")


def e3(out: Path, num_seeds: int, scale: float, progress: bool) -> list[Path]:
    curriculum, cdir = ensure_curriculum(out.parent, num_seeds, scale, progress)
    out.mkdir(parents=True, exist_ok=True)
    n1, n2 = curriculum.stages[0], curriculum.stages[1]
    cfg = n2.world_config()
    seeds = test_seeds(FINAL_TEST_EPISODES)
    groups, results, written = {}, {}, []
    for stage, label in ((n1, "N1, no fine-tuning"), (n2, "N2 (fine-tuned)")):
        policy = load_policy(cdir / stage.name)
        results[stage.name] = evaluate(policy, cfg, policy.num_agents, seeds)
        groups[label] = results[stage.name].agent_means()
    # Draw the test episode on which N1 does worst: it shows what N1 misses.
    worst = int(np.argmin(results[n1.name].metrics["return"].mean(axis=0)))
    for stage, label in ((n1, "N1"), (n2, "N2")):
        policy = load_policy(cdir / stage.name)
        path, _ = episode_figure(policy, cfg, policy.num_agents, out / f"fig11_{label}.png",
                                 title=f"E3: {label} on sub-task 2", seed=seeds[worst])
        written.append(path)
    md, csv = summary_table(groups, ("return", "success", "tracking_ratio", "lost"))
    atomic_write_text(out / "table.csv", csv)
    written.append(atomic_write_text(out / "table.md", (
        f"# E3: N1 on sub-task 2 without fine-tuning\n\n{FINAL_TEST_EPISODES} test episodes of "
        f"sub-task 2 (random CV/CT target) per seed.\n\n{md}\n")))
    return written


def e4(out: Path, num_seeds: int, scale: float, progress: bool,
       transfer_algos: Sequence[str] = ("mn-ddpg", "td3"),
       scratch_algos: Sequence[str] = ()) -> list[Path]:
    episodes = max(1, round(E4_EPISODES * scale))
    runs = e4_scratch_runs(num_seeds, scale, scratch_algos, progress)
    keep_best = runs["scratch"].settings.keep_best
    scratch_runs = {name: train_scratch(out / name, run) for name, run in runs.items()}
    scratch = scratch_runs.pop("scratch")
    transfer_runs = {}
    pretrain = {}
    for algo in transfer_algos:
        curriculum, cdir = ensure_curriculum(out.parent, num_seeds, scale, progress, algo)
        final = curriculum.stages[-1]
        transfer_runs[f"{algo} + transfer"] = cdir / final.name
        pretrain[f"{algo} + transfer"] = sum(s.episodes for s in curriculum.stages[:-1])
    out.mkdir(parents=True, exist_ok=True)
    curves = curves_by_label(scratch / "metrics.csv", "return")
    groups = per_label(agent_rows(scratch))
    evals = {label: eval_curve(scratch / "eval.csv", label) for label in curves}
    for run_dir in scratch_runs.values():  # one learner each, labelled with its name
        for label, curve in curves_by_label(run_dir / "metrics.csv", "return").items():
            curves[label] = curve
            evals[label] = eval_curve(run_dir / "eval.csv", label)
        groups.update(per_label(agent_rows(run_dir)))
    offsets = {label: 0 for label in curves}
    for label, run_dir in transfer_runs.items():
        curves[label] = next(iter(curves_by_label(run_dir / "metrics.csv", "return").values()))
        groups[label] = next(iter(per_label(agent_rows(run_dir)).values()))
        evals[label] = eval_curve(run_dir / "eval.csv", None)
        offsets[label] = pretrain[label]
    fig = plot_curves(curves, out / "fig12_training_return.png",
                      title=f"E4: final task, {episodes} episodes ({num_seeds} seeds each; "
                            "transfer curves start after pre-training)")
    extra = {}
    for label, (episode_idx, returns) in evals.items():
        firsts = [first_sustained_episode(r, E4_THRESHOLD, episodes=e)
                  for e, r in zip(episode_idx, returns, strict=True)]
        reached = [f + offsets[label] for f in firsts if f is not None]
        extra[label] = {
            f"episodes to eval return >= {E4_THRESHOLD:g} (incl. pre-training)": (
                f"{np.median(reached):.0f} (median; {len(reached)}/{len(firsts)} seeds reached)"
                if reached else f"never (0/{len(firsts)})"),
            "pre-training episodes": str(offsets[label]),
        }
    md, csv = summary_table(groups, ("success", "tracking_ratio", "collided", "return"), extra)
    chosen = ("each seed's best snapshot on the validation episodes, as the curriculum's final "
              "stage keeps it" if keep_best else "the last weights")
    atomic_write_text(out / "table.csv", csv)
    table = atomic_write_text(out / "table.md", (
        f"# E4: the final task\n\nFinal policies ({chosen}) on {FINAL_TEST_EPISODES} test "
        f"episodes per seed; mean and 95% bootstrap CI across seeds. 'Episodes to threshold': "
        f"the first training episode from which the periodic evaluation return (20 test "
        f"episodes) stays >= {E4_THRESHOLD:g} to the end, counting the pre-training episodes of "
        f"the transfer runs.\n\n{md}\n"))
    return [fig, table]
