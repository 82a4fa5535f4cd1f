"""Experiment E5, robustness (docs/model.md §8): policies flown over a grid of conditions.

Policies: the clean curriculum's final policy (``presets/curriculum.toml``), the robust policy
(``presets/field.toml``: the target estimate, randomised disturbances), the same robust training
on the raw measurements (no estimator), pursuit guidance (§4.4) on the raw measurements and
on the estimate, and optionally (``scratch_algos``) E4's learners trained from scratch in the
clean world (its ``e4/scratch-ALGO`` runs, e.g. SAC and PPO). Conditions: the clean final task,
one disturbance at a time at two levels, and the "field" set (§8.3). Every policy flies the same
test episodes (seeds 1,000,000+) of every condition: ``num_seeds`` agents (pursuit: one) x
``FINAL_TEST_EPISODES``. :func:`fly_grid` flies any policy over the grid
(``uavtrack evaluate POLICY --grid``).

Writes ``table.csv`` / ``table.md`` (mean and 95% bootstrap CI across seeds, pursuit across
episodes), ``heatmap.png`` (policy x condition: tracking ratio and collision rate) and
``e5.json`` (every number, the conditions and the wall time).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import TASKS, WorldConfig, conditions, world_config
from uavtrack.evaluation import Policy, evaluate, test_seeds
from uavtrack.experiments.common import across_agents, ci_csv, ci_summary, format_ci
from uavtrack.experiments.runs import scaled_preset
from uavtrack.plots import save_figure
from uavtrack.safety import SafetyConfig, SafetyFilter
from uavtrack.storage.files import atomic_write_json, atomic_write_text

if TYPE_CHECKING:  # torch: E5's training only, so that `evaluate --grid` runs without it
    pass

FINAL_TEST_EPISODES = 200
METRICS = ("success", "tracking_ratio", "collided", "lost")
SHIELD_METRICS = ("shield_interventions", "shield_change")
FALLBACK_METRICS = ("fallback_share",)
"""Rows a grid flown through the safety filter adds."""

# name -> [world] fields on top of the final task; one disturbance at a time, two levels.
CONDITIONS: dict[str, dict[str, Any]] = {
    "clean": {},
    "wind 3": {"wind_speed": 3.0},
    "wind 6": {"wind_speed": 6.0},
    "gusts 1.5": {"gust_intensity": 1.5, "gust_time": 3.0},
    "gusts 3": {"gust_intensity": 3.0, "gust_time": 3.0},
    "GNSS 1.6 m": {"gnss_noise": 0.5, "gnss_bias": 1.5},
    "GNSS 3.2 m": {"gnss_noise": 1.0, "gnss_bias": 3.0},
    "noise 3 m/2°": {"distance_noise": 3.0, "bearing_noise": 0.035},
    "noise 6 m/4°": {"distance_noise": 6.0, "bearing_noise": 0.07},
    "misses 20%": {"miss_probability": 0.2, "miss_burst": 5.0},
    "misses 40%": {"miss_probability": 0.4, "miss_burst": 5.0},
    "beams 1 m/5%": {"beam_noise": 1.0, "beam_dropout": 0.05},
    "beams 2 m/15%": {"beam_noise": 2.0, "beam_dropout": 0.15},
    "lag 0.2 s": {"actuator_lag": 0.2},
    "lag 0.4 s": {"actuator_lag": 0.4},
    "5 obstacles": {"num_obstacles": 5},
    "8 obstacles": {"num_obstacles": 8},
    "agile 0.6": {"target_omega_max": 0.6, "target_accel_max": 1.0},
    "agile 1.0": {"target_omega_max": 1.0, "target_accel_max": 2.0},
    "field": {},  # filled from presets/conditions/field.toml
}


def condition_grid() -> dict[str, dict[str, Any]]:
    """E5's conditions by name: [world] fields on top of a policy's test world."""
    return {**CONDITIONS, "field": conditions("field")}


GridRow = dict[str, dict[str, float]]
"""One condition's result: metric -> {"mean", "ci_low", "ci_high"}."""


def fly_grid(make: Callable[[WorldConfig], Policy], world: Mapping[str, Any], k: int,
             seeds: list[int], grid: Mapping[str, Mapping[str, Any]] | None = None,
             shield: SafetyConfig | None = None
             ) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """The policy ``make(cfg)`` (``k`` agents) on the episodes ``seeds`` under every condition
    of ``grid`` (default: :func:`condition_grid`), the condition's fields on top of ``world``
    (WorldConfig fields): (condition, metric -> (k, episodes) values), one at a time; with
    ``shield``, through a safety filter of those parameters built for each condition's world."""
    for name, fields in (condition_grid() if grid is None else grid).items():
        cfg = world_config(**{**world, **fields})
        guard = None if shield is None else SafetyFilter.for_world(cfg, shield)
        yield name, evaluate(make(cfg), cfg, k, seeds, shield=guard).metrics


def grid_row(metrics: Mapping[str, np.ndarray], agents: np.ndarray | None = None) -> GridRow:
    """Mean and 95% bootstrap CI of each of METRICS across the agents (all, or the indices
    ``agents``), one value per agent; a single agent's across its episodes."""
    row = {}
    for m in (*METRICS, *SHIELD_METRICS, *FALLBACK_METRICS):
        if m not in metrics:
            continue
        row[m] = ci_summary(across_agents(metrics[m] if agents is None else metrics[m][agents]))
    return row


def _trained(out: Path, num_seeds: int, scale: float, progress: bool,
             scratch_algos: Sequence[str] = ()) -> dict[str, Path]:
    """The three curricula E5 compares and E4's runs from scratch of ``scratch_algos`` (each
    trained unless finished): policy directories by label."""
    from uavtrack.experiments.runs import e4_scratch_runs, train_scratch
    from uavtrack.train.curriculum import run_curriculum

    runs = {"clean curriculum": ("curriculum", "curriculum-mn-ddpg", None),
            "robust (estimate)": ("field", "curriculum-field", None),
            "robust (raw)": ("field", "curriculum-field-raw", {"observation": "paper"})}
    finals = {}
    for label, (preset, folder, world) in runs.items():
        curriculum = scaled_preset(preset, num_seeds, scale, world)
        directory = out.parent / folder
        run_curriculum(curriculum, directory, progress=progress)
        finals[label] = directory / curriculum.stages[-1].name
    for name, run in e4_scratch_runs(num_seeds, scale, scratch_algos, progress).items():
        if name != "scratch":  # the DDPG/MN-DDPG pair: the curriculum's row stands for them
            finals[f"{run.learners[0].algo.upper()} (clean, from scratch)"] = train_scratch(
                out.parent / "e4" / name, run)
    return finals


def _policies(finals: dict[str, Path]) -> dict[str, tuple[str, Callable[[Any], Policy], int]]:
    """label -> (observation mode, cfg -> policy, agents)."""
    from uavtrack.policies.load import load_policy

    out: dict[str, tuple[str, Callable[[Any], Policy], int]] = {}
    for label, stage_dir in finals.items():
        policy = load_policy(stage_dir)
        out[label] = (str(policy.meta["observation"]), constant_policy(policy), policy.num_agents)
    out["pursuit (raw)"] = ("paper", PursuitGuidance, 1)
    out["pursuit (estimate)"] = ("estimated", PursuitGuidance, 1)
    return out


def constant_policy(policy: Policy) -> Callable[[Any], Policy]:
    """``make(cfg)`` for a policy that is the same in every world (a learned one)."""
    def make(_cfg: Any) -> Policy:
        return policy

    return make


def e5(out: Path, num_seeds: int, scale: float, progress: bool,
       scratch_algos: Sequence[str] = ()) -> list[Path]:
    """Train what is missing, fly the grid, write the table, heatmap and JSON."""
    t0 = time.perf_counter()
    finals = _trained(out, num_seeds, scale, progress, scratch_algos)
    t_train = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    seeds = test_seeds(FINAL_TEST_EPISODES)
    grid = condition_grid()
    results: dict[str, dict[str, GridRow]] = {}
    for label, (observation, make, k) in _policies(finals).items():
        results[label] = {}
        world = {**TASKS["obstacles"], "observation": observation}
        for name, metrics in fly_grid(make, world, k, seeds, grid):
            r = results[label][name] = grid_row(metrics)
            if progress:
                print(f"[e5] {label:<20} {name:<14} tracking {r['tracking_ratio']['mean']:.3f}"
                      f" collisions {r['collided']['mean']:.3f}")
    wall = {"training_s": round(t_train, 1), "evaluation_s": round(time.perf_counter() - t0
                                                                    - t_train, 1)}
    record = {"test_seeds": {"first": seeds[0], "count": len(seeds)}, "num_seeds": num_seeds,
              "scale": scale, "conditions": grid, "policies": {k: str(v) for k, v in
                                                               finals.items()},
              "results": results, "wall_time": wall,
              "order": {"policies": list(results), "conditions": list(grid)}}
    written = [atomic_write_json(out / "e5.json", record)]
    written += _tables(out, results)
    written.append(_heatmap(out / "heatmap.png", results))
    return written


def _tables(out: Path, results: dict[str, dict[str, GridRow]]) -> list[Path]:
    rows = ["policy,condition," + ",".join(f"{m},{m}_ci_low,{m}_ci_high" for m in METRICS)]
    conditions_ = list(next(iter(results.values())))
    md = ["| policy | " + " | ".join(conditions_) + " |",
          "|---|" + "---|" * len(conditions_)]
    for label, per in results.items():
        cells = []
        for name, r in per.items():
            rows.append(f'"{label}","{name}",' + ",".join(ci_csv(r[m], ".4f") for m in METRICS))
            cells.append(f"{format_ci(r['tracking_ratio'])} / {format_ci(r['collided'])}")
        md.append(f"| {label} | " + " | ".join(cells) + " |")
    csv_path = atomic_write_text(out / "table.csv", "\n".join(rows) + "\n")
    md_path = atomic_write_text(out / "table.md", (
        "# E5: robustness\n\nTracking ratio / collision rate, mean [95% bootstrap CI] across "
        f"seeds (pursuit: across the {FINAL_TEST_EPISODES} episodes), final task "
        "under each condition.\n\n" + "\n".join(md) + "\n"))
    return [csv_path, md_path]


def _heatmap(path: Path, results: dict[str, dict[str, GridRow]]) -> Path:
    from matplotlib.figure import Figure

    labels = list(results)
    names = list(next(iter(results.values())))
    fig = Figure(figsize=(2.6 + 0.55 * len(names), 2 * (1.6 + 0.42 * len(labels))))
    for row, (metric, title, cmap) in enumerate((("tracking_ratio", "tracking ratio", "viridis"),
                                                ("collided", "collision rate", "magma_r"))):
        ax = fig.add_subplot(2, 1, row + 1)
        values = np.array([[results[p][c][metric]["mean"] for c in names] for p in labels])
        vmax = 1.0 if metric == "tracking_ratio" else max(0.1, float(values.max()))
        image = ax.imshow(values, cmap=cmap, aspect="auto", vmin=0.0, vmax=vmax)
        for (i, j), v in np.ndenumerate(values):  # white text on the colour map's dark half
            dark = v / vmax < 0.5 if metric == "tracking_ratio" else v / vmax > 0.5
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7,
                    color="white" if dark else "black")
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(labels)), labels, fontsize=8)
        ax.set_title(f"E5: {title} (mean across seeds)", fontsize=10)
        fig.colorbar(image, ax=ax, fraction=0.02, pad=0.01)
    fig.tight_layout()
    return save_figure(fig, path)
