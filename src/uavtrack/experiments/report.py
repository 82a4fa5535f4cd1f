"""The report of a curriculum run (``report.md``): per stage its learning curve, a flight of its
final policy and its test metrics; the final policy against the pursuit guidance and the
project's quality targets."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import WorldConfig
from uavtrack.evaluation import METRICS, evaluate, test_seeds
from uavtrack.experiments.common import agent_rows, per_label
from uavtrack.plots import plot_curves
from uavtrack.policies.load import load_policy
from uavtrack.report import curves_by_label, episode_figure, format_table, metrics_table
from uavtrack.storage.files import atomic_write_text
from uavtrack.train.curriculum import Curriculum, load_curriculum, preset_path, stage_settings

__all__ = ["curriculum_report"]


def curriculum_report(curriculum: Curriculum, out: str | Path) -> Path:
    """report.md with a learning curve per stage, the final policy's flight and metrics."""
    out = Path(out)
    last = curriculum.stages[-1]
    def means(rows: list[dict[str, Any]]) -> dict[str, float]:
        return {m: float(np.mean([r[m] for r in rows])) for m in METRICS}

    final_means = means(agent_rows(out / last.name))
    last_rows = agent_rows(out / last.name, "last_weights")
    cfg = last.world_config()
    baseline = evaluate(PursuitGuidance(cfg), cfg, 1,
                        test_seeds(curriculum.eval_episodes)).agent_means()
    lines = ["# Curriculum report", "",
             f"Seeds: {list(curriculum.seeds)}. Stages: "
             + " -> ".join(f"{s.name} ({s.task}, {s.algo}, {s.episodes} episodes)"
                           for s in curriculum.stages), "",
             f"## Final policy on task `{last.task}`", "",
             f"Mean over {len(curriculum.seeds)} seeds x {curriculum.eval_episodes} test episodes"
             " (deterministic policy, test seeds disjoint from training), next to the classical "
             "pursuit guidance on the same episodes and the project's quality targets:", ""]
    if last_rows:
        kept = stage_settings(curriculum, last, progress=False)
        lines += [f"The final policy is each seed's best snapshot on {kept.validation_episodes} "
                  "validation episodes (seeds disjoint from the test seeds), checked at every "
                  "evaluation: the one that tracks best among those that collide in at most "
                  f"{kept.max_validation_collisions:.1%} of them. 'Last weights' are the "
                  "networks at the end of training.", ""]
    columns = ["final policy", *(["last weights"] if last_rows else []), "pursuit guidance",
               "target"]
    lines += ["| metric | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    targets = {"success": ">= 0.95", "tracking_ratio": ">= 0.85", "collided": "<= 0.02"}
    last_means = means(last_rows) if last_rows else {}
    for m in ("return", "success", "tracking_ratio", "collided", "lost", "mean_distance"):
        cells = [final_means[m], *([last_means[m]] if last_rows else []), float(baseline[m][0])]
        lines.append(f"| {m} | " + " | ".join(f"{c:.3f}" for c in cells)
                     + f" | {targets.get(m, '')} |")
    lines += ["", *targets_note(curriculum),
              "Learning curves: the mean across seeds of each seed's moving average over 20 "
              "episodes; the band is mean ± 1.96 sd/√n, a normal-approximation 95% interval "
              "of that mean, which with few seeds is wide and only a rough guide.", ""]
    offset = 0
    for stage in curriculum.stages:
        stage_dir = out / stage.name
        curves = curves_by_label(stage_dir / "metrics.csv", "return")
        png = plot_curves(
            {f"{stage.name}: {k}": v for k, v in curves.items()}, out / f"curve_{stage.name}.png",
            title=f"stage {stage.name}: task '{stage.task}' (episodes {offset}..."
                  f"{offset + stage.episodes - 1} of the curriculum)")
        offset += stage.episodes
        policy = load_policy(stage_dir)
        cfg = stage.world_config()
        fig, _ = episode_figure(policy, cfg, policy.num_agents, out / f"episode_{stage.name}.png",
                                title=f"{stage.name} policy on '{stage.task}'")
        groups = per_label(agent_rows(stage_dir))
        table = "\n".join(format_table(metrics_table(g)) for g in groups.values())
        lines += [f"## Stage {stage.name}: task `{stage.task}`", "",
                  f"![learning curve]({png.name})", "", f"![episode]({fig.name})", "",
                  *(_animation_lines(policy, cfg, out / f"episode_{stage.name}.gif",
                                     stage.algo) if stage is last else []),
                  f"Final policy of the stage on {curriculum.eval_episodes} test episodes, "
                  "across seeds (mean, 95% bootstrap CI, IQM):", "", table, ""]
    return atomic_write_text(out / "report.md", "\n".join(lines))


def _animation_lines(policy: Any, cfg: WorldConfig, path: Path, label: str) -> list[str]:
    """Markdown of an animation (GIF) of agent 0 on the first test episode, written to
    ``path``; without imageio (the ``anim`` extra) a line saying how to get one instead."""
    from uavtrack.animate import animate_episode, check_output
    from uavtrack.errors import UsageError

    try:
        check_output(path)
    except UsageError as e:
        return [f"(No animation: {e}.)", ""]
    seed = test_seeds(1)[0]
    animate_episode(policy, cfg, seed, path, agent=0, every=4,
                    num_agents=policy.num_agents, label=label)
    return [f"![animation of agent 0 on test episode {seed}]({path.name})", "",
            f"Agent 0 on the first test episode (seed {seed}), a frame every 4 steps: the "
            "world as above, beside the UAV-target distance and D_e.", ""]


def targets_note(curriculum: Curriculum) -> list[str]:
    """A paragraph for a curriculum shorter than the full one: not what the targets measure."""
    full = load_curriculum(preset_path("curriculum"))
    if sum(s.episodes for s in curriculum.stages) >= sum(s.episodes for s in full.stages):
        return []
    return [f"The targets are what the full curriculum (`presets/curriculum.toml`: "
            f"{len(full.seeds)} seeds, "
            + " + ".join(str(s.episodes) for s in full.stages) + " episodes) is meant to reach. "
            "This one trains " + " + ".join(str(s.episodes) for s in curriculum.stages)
            + f" episodes with {len(curriculum.seeds)} seed(s): a first look (as `--preset "
            "quick`), not the measurement the targets are for.", ""]
