"""Experiment E6 (docs/results/e6): where do mixed noise and transfer pay off?

Three learners — DDPG from scratch, MN-DDPG from scratch, MN-DDPG through the curriculum
(transfer by task decomposition) — over conditions of target agility (turn rates up to 0.3 or
1.0 rad/s), clutter (3 or 6 obstacles) and a faster target (30 m/s), 10 seeds per cell, each
final policy on 200 test episodes. The training runs are the shipped sweeps
``presets/sweeps/e6-*.toml`` on the sweep engine (Ray); this module runs (or resumes) them one
after another and assembles one table over all cells: every metric with its 95% bootstrap CI
across seeds, the episodes until the evaluation return stays above the threshold with and
without the pre-training, and the differences that test the paper's two claims (MN-DDPG over
DDPG; the curriculum over learning from scratch) with bootstrap CIs of the difference.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import UsageError
from uavtrack.experiments.common import agent_rows, ci_csv, ci_summary, eval_curve, format_ci
from uavtrack.plots import save_figure
from uavtrack.stats import bootstrap_diff_ci, first_sustained_episode, summarize
from uavtrack.storage.files import atomic_write_json, atomic_write_text, read_json, read_toml
from uavtrack.sweep.command import sweep_file
from uavtrack.sweep.plan_record import PLAN
from uavtrack.sweep.spec import SweepPlan, parse_sweep
from uavtrack.sweep.trial import read_record

SWEEPS = ("e6-scratch", "e6-curriculum", "e6-fast-scratch", "e6-fast-curriculum")
METRICS = ("success", "tracking_ratio", "collided", "lost", "return")
DEFAULT_SPEED = 20.0
ALGO_NAMES = {"ddpg": "DDPG", "mn-ddpg": "MN-DDPG", "td3": "TD3", "sac": "SAC", "ppo": "PPO"}


@dataclass
class Cell:
    """One learner under one condition: per-seed test metrics and learning speed."""

    method: str
    condition: str
    world: dict[str, Any]
    metrics: dict[str, np.ndarray]
    episodes_to_threshold: list[int | None]
    pretraining: int = 0
    runs: list[str] = field(default_factory=list)

    def reached(self) -> list[int]:
        return [e for e in self.episodes_to_threshold if e is not None]

    def median_episodes(self, with_pretraining: bool) -> float:
        reached = self.reached()
        if not reached:
            return math.nan
        return float(np.median(reached)) + (self.pretraining if with_pretraining else 0)


def sweep_data(name: str, num_seeds: int | None, scale: float) -> dict[str, Any]:
    """The shipped sweep file ``name``, with ``num_seeds`` seeds (None: the file's) and its
    episode budgets scaled."""
    data = read_toml(sweep_file(name))
    if num_seeds is not None:
        data["sweep"]["seeds"] = list(range(num_seeds))
    if scale != 1.0:
        base = data["base"]
        stages = base["curriculum"]["stage"] if "curriculum" in base else [base["train"]]
        for stage in stages:
            stage["episodes"] = max(1, round(stage["episodes"] * scale))
    return data


def e6_plan(name: str, out: Path, num_seeds: int | None, scale: float) -> tuple[SweepPlan, bool]:
    """The sweep's plan, its directory locked and created; whether it resumes an earlier start
    (refused when that start had other seeds or budgets)."""
    from uavtrack.storage import run_directory as rundir
    from uavtrack.sweep.command import create

    data = sweep_data(name, num_seeds, scale)
    plan = parse_sweep(data, f"{name}.toml", sweep_file(name).parent)
    saved = out / PLAN
    if not saved.is_file():
        create(out, plan, data)
        return plan, False
    if read_json(saved)["file"] != data:
        raise UsageError(f"{out} holds E6's sweep {name} with other seeds or budgets; use "
                         "another --out, or the --seeds and --scale it started with")
    rundir.acquire(out)
    return plan, True


def e6(out: Path, num_seeds: int | None, scale: float, progress: bool,
       cpus: int | None = None, address: str | None = None) -> list[Path]:
    """Run (or resume) E6's sweeps into ``out/NAME``, then write the table, heatmap and JSON."""
    from uavtrack.storage import run_directory as rundir
    from uavtrack.sweep.driver import run_sweep
    from uavtrack.sweep.results import write_results

    log = print if progress else (lambda _: None)
    out = Path(out)
    written: list[Path] = []
    plans = {}
    t0 = time.perf_counter()
    for name in SWEEPS:
        directory = out / name
        plan, resume = e6_plan(name, directory, num_seeds, scale)
        try:
            outcome = run_sweep(plan, directory, address=address, cpus=cpus, resume=resume,
                                log=log)
            written += write_results(plan, directory, outcome.records)
        finally:
            rundir.release(directory)
        plans[name] = plan
    cells = collect(plans, out)
    comps = comparisons(cells)
    record: dict[str, Any] = {
        "sweeps": {n: str(sweep_file(n)) for n in SWEEPS}, "num_seeds": num_seeds,
        "scale": scale, "cells": [_cell_record(c) for c in cells], "comparisons": comps,
        "wall_time_s": {"this_call": round(time.perf_counter() - t0, 1),
                        "trials": _trial_seconds(plans, out)}}
    written.append(atomic_write_json(out / "e6.json", record))
    written += write_tables(out, cells, comps)
    written.append(heatmap(out / "heatmap.png", cells))
    return written


# ------------------------------------------------------------------------------ the cells
def condition_name(world: dict[str, Any]) -> str:
    name = f"turns <= {world['target_omega_max']:g} rad/s, {world['num_obstacles']} obstacles"
    if world["target_speed"] != DEFAULT_SPEED:
        name += f", target {world['target_speed']:g} m/s"
    return name


def collect(plans: dict[str, SweepPlan], out: Path) -> list[Cell]:
    """Every finished (configuration, final stage) of the sweeps as a cell."""
    from uavtrack.sweep.results import result_runs

    cells = []
    for name, plan in plans.items():
        directory = out / name
        for group in plan.groups:
            record = read_record(directory, group.name) or {}
            if record.get("status") != "done":
                continue
            for config, label in zip(group.configs, group.labels, strict=True):
                pretrain = plan.pretrain_episodes.get(config, {})
                for stage, run in result_runs(plan, directory, group.to_dict()).items():
                    cells.append(_cell(plan, run, label, pretrain.get(stage or "", 0)))
    order = {m: i for i, m in enumerate(_methods(cells))}
    return sorted(cells, key=lambda c: (c.world["target_speed"], c.world["target_omega_max"],
                                        c.world["num_obstacles"], order[c.method]))


def _cell(plan: SweepPlan, run: Path, label: str | None, pretraining: int) -> Cell:
    config = read_json(run / "config.json")
    world = {k: config["world"][k] for k in ("target_omega_max", "num_obstacles",
                                             "target_speed")}
    labels = config["train"]["labels"]
    algo = config["learners"][labels.index(label) if label is not None else 0]["algo"]
    method = f"{ALGO_NAMES.get(algo, algo)} " + (
        "+ curriculum" if plan.kind == "curriculum" else "from scratch")
    agents = [r for r in agent_rows(run) if label is None or r.get("label") == label]
    metrics = {m: np.array([float(a[m]) for a in agents]) for m in METRICS}
    episodes, returns = eval_curve(run / "eval.csv", label)
    firsts = [first_sustained_episode(r, plan.threshold, episodes=e)
              for e, r in zip(episodes, returns, strict=True)]
    return Cell(method, condition_name(world), world, metrics, firsts, pretraining,
                [str(run)])


def _methods(cells: list[Cell]) -> list[str]:
    return sorted({c.method for c in cells}, key=lambda m: ("curriculum" in m, "MN" in m, m))


def _conditions(cells: list[Cell]) -> list[str]:
    return list(dict.fromkeys(c.condition for c in cells))  # in the cells' order


def _cell_record(c: Cell) -> dict[str, Any]:
    return {"method": c.method, "condition": c.condition, "world": c.world,
            "seeds": len(c.metrics["return"]), "runs": c.runs,
            "metrics": {m: summarize(v) for m, v in c.metrics.items()},
            "per_seed": {m: v.tolist() for m, v in c.metrics.items()},
            "episodes_to_threshold": c.episodes_to_threshold,
            "pretraining_episodes": c.pretraining,
            "median_episodes_to_threshold": _finite(c.median_episodes(False)),
            "median_episodes_to_threshold_incl_pretraining": _finite(c.median_episodes(True))}


def _finite(x: float) -> float | None:
    return None if math.isnan(x) else x


# -------------------------------------------------------------------- the paper's claims
CLAIMS = (("MN-DDPG vs DDPG (both from scratch)", "MN-DDPG from scratch", "DDPG from scratch"),
          ("curriculum vs scratch (MN-DDPG)", "MN-DDPG + curriculum", "MN-DDPG from scratch"))


def comparisons(cells: list[Cell]) -> list[dict[str, Any]]:
    """Per condition and claim: the difference of the means (first minus second) with its
    95% bootstrap CI, per metric, and both sides' median episodes to threshold."""
    by = {(c.method, c.condition): c for c in cells}
    rows = []
    for condition in _conditions(cells):
        for claim, a_name, b_name in CLAIMS:
            a, b = by.get((a_name, condition)), by.get((b_name, condition))
            if a is None or b is None:
                continue
            diffs = {}
            for m in METRICS:
                low, high = bootstrap_diff_ci(a.metrics[m], b.metrics[m])
                diffs[m] = {"diff": float(a.metrics[m].mean() - b.metrics[m].mean()),
                            "ci_low": low, "ci_high": high}
            rows.append({"condition": condition, "claim": claim, "first": a_name,
                         "second": b_name, "differences": diffs,
                         "episodes": {
                             "first": _finite(a.median_episodes(False)),
                             "first_incl_pretraining": _finite(a.median_episodes(True)),
                             "second": _finite(b.median_episodes(False)),
                             "reached": [f"{len(a.reached())}/{len(a.episodes_to_threshold)}",
                                         f"{len(b.reached())}/{len(b.episodes_to_threshold)}"]}})
    return rows


# ------------------------------------------------------------------------ tables, figure
def _episodes(c: Cell) -> str:
    reached = f"{len(c.reached())}/{len(c.episodes_to_threshold)}"
    if not c.reached():
        return f"never ({reached})"
    if c.pretraining:
        return f"{c.median_episodes(False):.0f} [{c.median_episodes(True):.0f}] ({reached})"
    return f"{c.median_episodes(False):.0f} ({reached})"


def write_tables(out: Path, cells: list[Cell], comps: list[dict[str, Any]]) -> list[Path]:
    head = ["condition", "learner", "seeds", "success", "tracking ratio", "collisions",
            "lost", "test return", "episodes to eval return >= threshold [incl. pre-training]"]
    md = ["# E6: where do mixed noise and transfer pay off?", "",
          "Final policies on 200 test episodes per seed; mean [95% bootstrap CI] across seeds. "
          "Episodes to threshold: median over the seeds that reached it of the first training "
          "episode from which the periodic evaluation return (20 test episodes) stays at or "
          "above it; for the curriculum counted in its final stage and, in brackets, with the "
          "pre-training stages' episodes added.", "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    csv = ["condition,learner,seeds," + ",".join(
        f"{m}_mean,{m}_ci_low,{m}_ci_high" for m in METRICS)
        + ",seeds_reached,episodes_to_threshold,episodes_to_threshold_incl_pretraining"]
    for c in cells:
        s = {m: ci_summary(v) for m, v in c.metrics.items()}
        md.append("| " + " | ".join([c.condition, c.method, str(len(c.metrics["return"]))]
                                    + [format_ci(s[m]) for m in METRICS[:-1]]
                                    + [f"{s['return']['mean']:.1f}", _episodes(c)]) + " |")
        csv.append(f'"{c.condition}","{c.method}",{len(c.metrics["return"])},'
                   + ",".join(ci_csv(s[m], ".6g") for m in METRICS)
                   + f",{len(c.reached())},{_csv_num(c.median_episodes(False))},"
                     f"{_csv_num(c.median_episodes(True))}")
    md += ["", "## The paper's claims, cell by cell", "",
           "Difference of the means (first minus second) with its 95% bootstrap CI (seeds "
           "resampled on each side); a CI that excludes 0 is a difference these seeds resolve.",
           "", "| condition | comparison | tracking ratio | collisions | success | episodes to "
               "threshold (first [incl. pre-training] vs second) |", "|---|---|---|---|---|---|"]
    for r in comps:
        d = r["differences"]
        e = r["episodes"]
        md.append(f"| {r['condition']} | {r['claim']} | "
                  + " | ".join(format_ci(d[m], "+.3f", "diff")
                               for m in ("tracking_ratio", "collided", "success"))
                  + f" | {_num(e['first'])} [{_num(e['first_incl_pretraining'])}] vs "
                    f"{_num(e['second'])} (seeds reaching: {e['reached'][0]} vs "
                    f"{e['reached'][1]}) |")
    return [atomic_write_text(out / "table.md", "\n".join(md) + "\n"),
            atomic_write_text(out / "table.csv", "\n".join(csv) + "\n")]


def _num(x: float | None) -> str:
    return "never" if x is None else f"{x:.0f}"


def _csv_num(x: float) -> str:
    return "" if math.isnan(x) else f"{x:g}"


def heatmap(path: Path, cells: list[Cell]) -> Path:
    """Learner x condition: tracking ratio, collision rate, episodes to threshold (with the
    pre-training)."""
    from matplotlib.figure import Figure

    methods, conditions = _methods(cells), _conditions(cells)
    by = {(c.method, c.condition): c for c in cells}

    def grid(value: Any) -> np.ndarray:
        return np.array([[value(by[m, k]) if (m, k) in by else math.nan for k in conditions]
                         for m in methods])

    panels = (("tracking ratio", grid(lambda c: c.metrics["tracking_ratio"].mean()),
               "viridis", "{:.3f}"),
              ("collision rate", grid(lambda c: c.metrics["collided"].mean()), "magma_r",
               "{:.3f}"),
              ("episodes to threshold (incl. pre-training; blank: never)",
               grid(lambda c: c.median_episodes(True)), "cividis_r", "{:.0f}"))
    fig = Figure(figsize=(3.5 + 1.5 * len(conditions), 1.2 + 3 * (0.6 + 0.4 * len(methods))))
    for row, (title, values, cmap, fmt) in enumerate(panels):
        ax = fig.add_subplot(len(panels), 1, row + 1)
        image = ax.imshow(values, cmap=cmap, aspect="auto")
        for (i, j), v in np.ndenumerate(values):
            if not math.isnan(v):
                r, g, b, _ = image.cmap(image.norm(v))
                ax.text(j, i, fmt.format(v), ha="center", va="center", fontsize=8,
                        color="black" if 0.3 * r + 0.6 * g + 0.1 * b > 0.5 else "white")
        ax.set_xticks(range(len(conditions)), [k.replace(", ", "\n") for k in conditions],
                      fontsize=7)
        ax.set_yticks(range(len(methods)), methods, fontsize=8)
        ax.set_title(f"E6: {title}", fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.02, pad=0.01)
    fig.tight_layout()
    return save_figure(fig, path)


def _trial_seconds(plans: dict[str, SweepPlan], out: Path) -> dict[str, float]:
    """Training wall time of every trial, over all its attempts."""
    seconds = {}
    for name, plan in plans.items():
        for g in plan.groups:
            record = read_record(out / name, g.name) or {}
            seconds[f"{name}/{g.name}"] = round(sum(a.get("wall_s", 0.0)
                                                    for a in record.get("attempts", [])), 1)
    return seconds
