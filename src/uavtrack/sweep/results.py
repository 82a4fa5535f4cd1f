"""A sweep's results: per configuration, every metric across seeds (mean, 95% bootstrap CI,
IQM) from its run's final_eval.json, and the training episodes until the periodic evaluation
return stays above the sweep's threshold; as CSV and markdown, and PNG figures (each metric
against a swept parameter with its CI band; a heatmap over two parameters)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from uavtrack.errors import UavtrackError
from uavtrack.experiments.common import agent_rows, eval_curve
from uavtrack.plots import save_figure
from uavtrack.stats import first_sustained_episode, summarize
from uavtrack.storage.files import AtomicCsvWriter, atomic_write_text
from uavtrack.sweep.spec import SweepPlan
from uavtrack.sweep.trial import run_dir

STATS = ("mean", "ci_low", "ci_high", "iqm")


def result_runs(plan: SweepPlan, out: Path, group: dict[str, Any]
                ) -> dict[str | None, Path]:
    """The runs whose policies are the group's results: the run (key None), or a curriculum's
    final stages by name (one, or the ends of its branches)."""
    directory = run_dir(out, group)
    if plan.kind == "curriculum":
        from uavtrack.sweep.spec import build_curriculum

        return {s.name: directory / s.name
                for s in build_curriculum(group["payload"]).final_stages()}
    return {None: directory}


def branching(plan: SweepPlan) -> bool:
    """A curriculum with several final stages: its table gets a row per final stage."""
    return any(len(stages) > 1 for stages in plan.pretrain_episodes.values())


def row_params(plan: SweepPlan) -> tuple[str, ...]:
    """The columns that tell the rows apart: the swept parameters (and the final stage)."""
    return (*plan.params, "stage") if branching(plan) else plan.params


def validation_history(directory: Path) -> list[tuple[int, dict[str, float]]]:
    """A run's validation checks (validation.csv): per env step, each validation metric and
    keep_best's score averaged over the run's agents, in order; [] without the file."""
    from uavtrack.rollout import METRICS
    from uavtrack.storage.files import read_csv, read_json
    from uavtrack.train.settings import TrainSettings

    path = directory / "validation.csv"
    if not path.is_file():
        return []
    header, lines = read_csv(path)
    limit = read_json(directory / "config.json")["train"]["max_validation_collisions"]
    settings = TrainSettings(max_validation_collisions=limit)
    col = {name: i for i, name in enumerate(header)}
    by_step: dict[int, list[list[str]]] = {}
    for line in lines:
        by_step.setdefault(int(line[col["env_step"]]), []).append(line)
    history = []
    for step, rows in sorted(by_step.items()):
        means = {m: np.array([float(r[col[f"validation_{m}"]]) for r in rows]) for m in METRICS}
        values = {m: float(v.mean()) for m, v in means.items()}
        values["score"] = float(settings.validation_score(means).mean())
        history.append((step, values))
    return history


def _adaptive_cells(plan: SweepPlan, directory: Path, record: dict[str, Any]
                    ) -> dict[str, Any]:
    """A scheduled or searched trial's training budget and its objective: the env steps and
    training episodes (all its agents) it used, the objective at its last and at its best
    validation check (what the scheduler compared)."""
    a = plan.adaptive
    assert a is not None
    metric = a.objective.removeprefix("validation_")
    cells: dict[str, Any] = {"env_steps": record.get("env_steps", ""),
                             "episodes": record.get("episodes", "")}
    try:
        values = [h[metric] for _, h in validation_history(directory)]
    except (UavtrackError, OSError, KeyError, ValueError, TypeError):
        values = []  # a trial that failed before its first check
    cells[a.objective] = values[-1] if values else math.nan
    cells[f"{a.objective}_best"] = (max if a.mode == "max" else min)(values) if values \
        else math.nan
    return cells


def collect(plan: SweepPlan, out: Path, records: dict[str, dict[str, Any]]
            ) -> list[dict[str, Any]]:
    """One row per configuration (and final stage): its parameters, status, seeds and
    statistics (under a scheduler or searcher also its budget and objective)."""
    if plan.adaptive is not None and plan.adaptive.sampled:
        return _sampled_rows(plan, out, records)
    rows = []
    for group in plan.groups:
        record = records.get(group.name, {})
        runs = result_runs(plan, out, group.to_dict())
        for config_name, label in zip(group.configs, group.labels, strict=True):
            c = next(c for c in plan.configurations if c.name == config_name)
            pretrain = plan.pretrain_episodes.get(c.name, {})
            for stage, directory in runs.items():
                row: dict[str, Any] = {"config": c.name, **c.params, "group": group.name,
                                       "status": record.get("status", "missing"),
                                       "error": record.get("error") or ""}
                if branching(plan):
                    row["stage"] = stage
                if plan.adaptive is not None:
                    row.update(_adaptive_cells(plan, directory, record))
                if row["status"] == "done":
                    try:
                        row.update(_statistics(plan, directory, label,
                                               pretrain.get(stage or "", 0)))
                    except (UavtrackError, OSError, KeyError, ValueError) as e:
                        row.update(status="unreadable", error=str(e).splitlines()[0])
                rows.append(row)
    return rows


def _sampled_rows(plan: SweepPlan, out: Path, records: dict[str, dict[str, Any]]
                  ) -> list[dict[str, Any]]:
    """A searcher's trials, one row each in the order Tune created them."""
    rows = []
    for name, record in sorted(records.items()):
        params = record.get("params") or {}
        directory = out / "runs" / name
        row: dict[str, Any] = {"config": name, **{p: params.get(p, "") for p in plan.params},
                               "group": name, "status": record.get("status", "missing"),
                               "error": record.get("error") or ""}
        row.update(_adaptive_cells(plan, directory, record))
        if row["status"] == "done":
            try:
                row.update(_statistics(plan, directory, None, 0))
            except (UavtrackError, OSError, KeyError, ValueError) as e:
                row.update(status="unreadable", error=str(e).splitlines()[0])
        rows.append(row)
    return rows


def _statistics(plan: SweepPlan, directory: Path, label: str | None,
                pretrain: int) -> dict[str, Any]:
    agents = [r for r in agent_rows(directory) if label is None or r.get("label") == label]
    row: dict[str, Any] = {"seeds": len(agents)}
    for m in plan.metrics:
        s = summarize([float(r[m]) for r in agents])
        row.update({f"{m}_{k}": s[k] for k in STATS})
    episodes, returns = eval_curve(directory / "eval.csv", label)
    firsts = [first_sustained_episode(r, plan.threshold, episodes=e)
              for e, r in zip(episodes, returns, strict=True)]
    reached = [f for f in firsts if f is not None]
    row["threshold_reached"] = f"{len(reached)}/{len(firsts)}"
    row["episodes_to_threshold"] = float(np.median(reached)) if reached else math.nan
    if plan.kind == "curriculum":  # counted with the pre-training stages too
        row["episodes_to_threshold_incl_pretraining"] = (
            row["episodes_to_threshold"] + pretrain)
    return row


def result_columns(plan: SweepPlan, rows: list[dict[str, Any]]) -> list[str]:
    cols = ["config", *row_params(plan), "group", "status", "seeds"]
    if plan.adaptive is not None:  # only then: a grid's table stays as it always was
        a = plan.adaptive.objective
        cols[cols.index("status") + 1:cols.index("status") + 1] = [
            "env_steps", "episodes", a, f"{a}_best"]
    cols += [f"{m}_{k}" for m in plan.metrics for k in STATS]
    cols += ["threshold_reached", "episodes_to_threshold"]
    if plan.kind == "curriculum":
        cols.append("episodes_to_threshold_incl_pretraining")
    return [*cols, "error"]


def write_results(plan: SweepPlan, out: str | Path,
                  records: dict[str, dict[str, Any]]) -> list[Path]:
    """results.csv, results.md and the figures; the paths written."""
    out = Path(out)
    rows = collect(plan, out, records)
    cols = result_columns(plan, rows)
    with AtomicCsvWriter(out / "results.csv", cols) as w:
        for row in rows:
            w.append([_cell(row.get(c, "")) for c in cols])
    written = [out / "results.csv", _markdown(plan, out, rows)]
    done = [r for r in rows if r["status"] == "done"]
    if row_params(plan) and done:
        written += [_figure(plan, out, done, m) for m in plan.metrics]
    return written


def _cell(value: Any) -> Any:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def _markdown(plan: SweepPlan, out: Path, rows: list[dict[str, Any]]) -> Path:
    head = ["config", *row_params(plan), "seeds", *plan.metrics,
            f"episodes to eval return >= {plan.threshold:g}"]
    searched = plan.adaptive is not None and plan.adaptive.sampled
    configs, trials = ((len(rows), len(rows)) if searched
                       else (len(plan.configurations), len(plan.groups)))
    lines = [f"# Sweep {plan.name}", "",
             f"{configs} configurations x {len(plan.seeds)} seeds in "
             f"{trials} trials. Per configuration, across seeds: mean [95% bootstrap "
             "CI] (IQM) of the final policy's test metrics; episodes to threshold: the median "
             "over the seeds that reached it of the first training episode from which the "
             "periodic evaluation return stays at or above it"
             + (" (after the pre-training stages; with them in brackets)"
                if plan.kind == "curriculum" else "") + ".", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    a = plan.adaptive
    if a is not None:  # the trial's status and budget, and what the scheduler compared
        lines[2] += (f" Trials report every validation check to Tune ({a.objective}, "
                     f"{a.mode}; scheduler {a.scheduler or 'none'}, search {a.search}): status "
                     "done (trained to the end), early-stopped (stopped by the scheduler: no "
                     "test metrics) or failed; env steps and training episodes (all seeds) "
                     "each used.")
        head[1 + len(row_params(plan)):1 + len(row_params(plan))] = [
            "status", "env steps", "episodes", f"{a.objective} (last, best)"]
        lines[4] = "| " + " | ".join(head) + " |"
        lines[5] = "|" + "---|" * len(head)
    for r in rows:
        params = [_short(r.get(p)) for p in row_params(plan)]
        budget = [] if a is None else [
            r["status"], str(r.get("env_steps", "")), str(r.get("episodes", "")),
            _objective_cell(r, a.objective)]
        if r["status"] != "done":
            cells = [r["config"], *params, *budget, "-", f"{r['status']}: {r['error']}"
                     if a is None or r["error"] else ""] + [""] * (len(plan.metrics))
        else:
            cells = [r["config"], *params, *budget, str(r["seeds"])]
            cells += [f"{r[m + '_mean']:.3f} [{r[m + '_ci_low']:.3f}, {r[m + '_ci_high']:.3f}] "
                      f"({r[m + '_iqm']:.3f})" for m in plan.metrics]
            cells.append(_threshold_cell(r))
        lines.append("| " + " | ".join(cells) + " |")
    return atomic_write_text(out / "results.md", "\n".join(lines) + "\n")


def _objective_cell(r: dict[str, Any], objective: str) -> str:
    last, best = r.get(objective, math.nan), r.get(f"{objective}_best", math.nan)
    if not isinstance(last, float) or math.isnan(last):
        return "-"
    return f"{last:.3f}, {best:.3f}"


def _threshold_cell(r: dict[str, Any]) -> str:
    value = r["episodes_to_threshold"]
    if math.isnan(value):
        return f"never ({r['threshold_reached']})"
    incl = r.get("episodes_to_threshold_incl_pretraining")
    return f"{value:.0f}" + (f" [{incl:.0f}]" if incl is not None else "") + (
        f" ({r['threshold_reached']} seeds)")


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _figure(plan: SweepPlan, out: Path, rows: list[dict[str, Any]], metric: str) -> Path:
    """One parameter: the metric against it, mean with its CI band (one line per value of a
    second parameter, if any). Two or more: a heatmap of the mean over the first two (averaged
    over the others), beside the line plot."""
    p = row_params(plan)
    heat = len(p) >= 2
    fig = Figure(figsize=(11 if heat else 6, 4.2), dpi=100)
    axes = fig.subplots(1, 2 if heat else 1, squeeze=False)[0]
    line_ax = axes[0]
    values = [r[p[0]] for r in rows]
    numeric = _numeric(values)
    categories = sorted(set(values), key=_sort_key)
    # One line per value of a second parameter while there are few (a grid), else one.
    split = len(p) >= 2 and len({repr(r.get(p[1])) for r in rows}) <= 6
    series = sorted({r.get(p[1]) for r in rows}, key=_sort_key) if split else [None]
    for key in series:
        sub = [r for r in rows if not split or r.get(p[1]) == key]
        x = np.array([float(r[p[0]]) if numeric else categories.index(r[p[0]]) for r in sub])
        order = np.argsort(x, kind="stable")
        stat = {k: np.array([sub[i][f"{metric}_{k}"] for i in order])
                for k in ("mean", "ci_low", "ci_high")}
        line_ax.plot(x[order], stat["mean"], marker="o",
                     label=f"{p[1]} = {_short(key)}" if split else None)
        line_ax.fill_between(x[order], stat["ci_low"], stat["ci_high"], alpha=0.2)
    if not numeric:
        line_ax.set_xticks(range(len(categories)), [_short(c) for c in categories])
    elif len(categories) <= 10:  # a grid: its values as ticks (default ticks of 1e-4 collide)
        line_ax.set_xticks([float(c) for c in categories], [_short(c) for c in categories])
    line_ax.set_xlabel(p[0])
    line_ax.set_ylabel(f"{metric} (mean, 95% bootstrap CI)")
    if split:
        line_ax.legend(fontsize=8)
        draw_heatmap(axes[1], rows, p, metric)
    fig.suptitle(f"{plan.name}: {metric}, {len(plan.seeds)} seeds per configuration")
    fig.tight_layout()
    return save_figure(fig, out / f"fig_{metric}.png")


def draw_heatmap(ax: Any, rows: list[dict[str, Any]], p: tuple[str, ...], metric: str) -> None:
    xs = sorted({r[p[0]] for r in rows}, key=_sort_key)
    ys = sorted({r[p[1]] for r in rows}, key=_sort_key)
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            cell = [r[f"{metric}_mean"] for r in rows if r[p[0]] == x and r[p[1]] == y]
            if cell:  # averaged over any further parameters
                grid[j, i] = float(np.mean(cell))
    image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(len(xs)), [_short(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_short(v) for v in ys])
    ax.set_xlabel(p[0])
    ax.set_ylabel(p[1])
    for j in range(len(ys)):
        for i in range(len(xs)):
            if not math.isnan(grid[j, i]):  # black on viridis' light (upper) half
                light = float(image.norm(grid[j, i])) > 0.5
                ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=8,
                        color="black" if light else "white")
    ax.figure.colorbar(image, ax=ax, label=f"{metric} (mean)")
    ax.set_title("mean" + (" (averaged over the other parameters)" if len(p) > 2 else ""))


def _sort_key(value: Any) -> tuple[int, Any]:
    return (0, value) if isinstance(value, int | float) else (1, repr(value))
