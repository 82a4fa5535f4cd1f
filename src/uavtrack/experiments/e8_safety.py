"""Experiment E8, safety and generalisation (docs/results/e8): policies with and without the
safety filter (docs/model.md §10) over E5's grid and conditions past the training ranges.

Policies: the shipped ``pretrained:final`` and ``pretrained:field``, ``pretrained:field``
behind the guidance fallback (:mod:`uavtrack.fallback`), pursuit guidance on the raw measurement
and on the target estimate. Conditions: E5's grid
(:func:`uavtrack.experiments.e5_robustness.condition_grid`) plus :data:`PAST_RANGE`, which lie
past the robust policy's training ranges. Every policy flies the same test episodes (seeds
1,000,000+): ``episodes`` per agent (pursuit, one agent: five times as many), once without and
once through a fresh filter of ``shield``'s parameters. In 3D, when the flight extra is
installed, ``pretrained:flight`` flies zero-shot with and without the filter, told the
fixed-wing's response (:data:`AIRFRAME_3D`).

Each evaluation is written as it finishes to ``raw/POLICY--CONDITION--off|on.json`` in the
layout of ``uavtrack evaluate --json``; one already there is not flown again, so an interrupted
run continues. Then ``table.md`` / ``table.csv`` (mean and 95% bootstrap CI across agents),
``heatmap.png`` (policy and filter x condition: tracking ratio and collision rate) and
``e8.json`` (every summary, the conditions, the filter's parameters).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.config import TASKS, WorldConfig, world_config
from uavtrack.errors import UavtrackError
from uavtrack.evaluation import METRICS, EvalResult, Policy, evaluate, test_seeds
from uavtrack.experiments.common import ci_csv, format_ci
from uavtrack.experiments.e5_robustness import (
    FALLBACK_METRICS,
    SHIELD_METRICS,
    condition_grid,
    constant_policy,
)
from uavtrack.fallback import FallbackConfig, GuidanceFallback
from uavtrack.policies.load import load_policy
from uavtrack.policies.saved import tested_world_fields
from uavtrack.report import metrics_table
from uavtrack.safety import SafetyConfig, SafetyFilter
from uavtrack.storage.files import atomic_write_json, atomic_write_text, read_json

EPISODES = 200
"""Test episodes per agent (pursuit guidance, one agent: five times as many)."""

PAST_RANGE: dict[str, dict[str, Any]] = {
    "target 24 m/s": {"target_speed": 24.0},
    "target 28 m/s": {"target_speed": 28.0},
    "target 32 m/s": {"target_speed": 32.0},
    "wind 8 + gusts 3": {"wind_speed": 8.0, "gust_intensity": 3.0, "gust_time": 3.0},
    "lag 0.5 s": {"actuator_lag": 0.5},
    "occlusions 2 s": {"miss_probability": 0.2, "miss_burst": 20.0},
    "6 obstacles": {"num_obstacles": 6},
}
"""Conditions past the robust policy's training ranges ([world] fields on the final task)."""

AIRFRAME_3D: dict[str, Any] = {"actuator_delay": 0.2, "actuator_lag": 0.3, "brake_max": 1.5}
"""The 3D fixed-wing's response as the filter assumes it there (docs/model.md §9)."""

FILTER = {"off": False, "on": True}


def e8_grid() -> dict[str, dict[str, Any]]:
    """E8's conditions by name: E5's grid, then the rows past the training ranges."""
    return {**condition_grid(), **PAST_RANGE}


def slug(name: str) -> str:
    """A condition's or policy's name as a file-name part: 'noise 3 m/2°' -> 'noise-3-m-2deg'."""
    text = name.lower().replace("°", "deg").replace("%", "pct").replace("pretrained:", "")
    return re.sub(r"[^a-z0-9]+", "-", text).strip("-")


@dataclasses.dataclass(frozen=True)
class Subject:
    """One policy of the study: how to build it for a world, and that world's base fields."""

    label: str
    make: Callable[[WorldConfig], Policy]
    world: dict[str, Any]
    agents: int
    source: str


def subjects() -> list[Subject]:
    """The shipped 2D policies and pursuit guidance, on the raw measurement and the estimate."""
    out = []
    for name in ("final", "field"):
        policy = load_policy(f"pretrained:{name}")
        world = {**TASKS["obstacles"], **tested_world_fields(policy)}
        out.append(Subject(f"pretrained:{name}", constant_policy(policy), world, policy.num_agents,
                           str(policy.path)))
    field = load_policy("pretrained:field")

    def with_fallback(cfg: WorldConfig) -> Policy:
        return GuidanceFallback.for_policy(field, cfg, field.meta, FallbackConfig())

    out.append(Subject("pretrained:field + fallback", with_fallback,
                       {**TASKS["obstacles"], **tested_world_fields(field)}, field.num_agents,
                       f"{field.path} behind the guidance fallback"))
    for observation, label in (("paper", "pursuit (raw)"), ("estimated", "pursuit (estimate)")):
        out.append(Subject(label, PursuitGuidance, {**TASKS["obstacles"],
                                                     "observation": observation}, 1,
                           "pursuit guidance"))
    return out


def record(subject: Subject, cfg: WorldConfig, seeds: list[int], result: EvalResult,
           shield: SafetyFilter | None) -> dict[str, Any]:
    """An evaluation in the layout of ``uavtrack evaluate --json``."""
    per_agent = result.agent_means()
    shown = ((*METRICS, *SHIELD_METRICS) if shield else METRICS) + tuple(
        m for m in FALLBACK_METRICS if m in per_agent)
    return {"policy": subject.source, "task_config": cfg.to_dict(),
            "test_seeds": {"first": seeds[0], "count": len(seeds)},
            "agents": [subject.label] * subject.agents,
            "per_agent": {m: v.tolist() for m, v in per_agent.items()},
            "summary": metrics_table(per_agent, shown),
            **({"safety": dataclasses.asdict(shield.config)} if shield else {})}


def fly(out: Path, episodes: int = EPISODES, shield: SafetyConfig | None = None,
        grid: dict[str, dict[str, Any]] | None = None, chosen: list[Subject] | None = None,
        progress: bool = True) -> Iterator[Path]:
    """Every subject x condition x filter off/on not yet in ``out/raw``: yields each file."""
    shield = shield or SafetyConfig()
    raw = out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for subject in subjects() if chosen is None else chosen:
        n = episodes * (5 if subject.agents == 1 else 1)
        seeds = test_seeds(n)
        for name, fields in (e8_grid() if grid is None else grid).items():
            cfg = world_config(**{**subject.world, **fields})
            for tag, on in FILTER.items():
                path = raw / f"{slug(subject.label)}--{slug(name)}--{tag}.json"
                if path.exists():
                    continue
                guard = SafetyFilter.for_world(cfg, shield) if on else None
                result = evaluate(subject.make(cfg), cfg, subject.agents, seeds, shield=guard)
                yield atomic_write_json(path, record(subject, cfg, seeds, result, guard))
                if progress:
                    m = result.agent_means()
                    print(f"[e8] {subject.label:<22} {name:<18} filter {tag:<3} tracking "
                          f"{m['tracking_ratio'].mean():.3f} collisions "
                          f"{m['collided'].mean():.3f}")


def fly_3d(out: Path, episodes: int, shield: SafetyConfig | None = None) -> Iterator[Path]:
    """``pretrained:flight`` zero-shot in the 3D fixed-wing, without and with the filter told
    :data:`AIRFRAME_3D` (needs the flight extra; nothing when it is missing)."""
    try:
        from uavtrack.env.flight3d import require_flight
        from uavtrack.flight_evaluation import evaluate_flight

        require_flight()
    except (ImportError, UavtrackError):  # the flight extra is optional here
        return
    policy = load_policy("pretrained:flight")
    cfg = world_config(**{**TASKS["obstacles"], **tested_world_fields(policy)})
    seeds = test_seeds(episodes)
    subject = Subject("pretrained:flight (3D)", constant_policy(policy), {}, policy.num_agents,
                      str(policy.path))
    config = dataclasses.replace(shield or SafetyConfig(), **AIRFRAME_3D)
    (out / "raw").mkdir(parents=True, exist_ok=True)
    for tag, on in FILTER.items():
        path = out / "raw" / f"flight--3d--{tag}.json"
        if path.exists():
            continue
        guard = SafetyFilter.for_world(cfg, config) if on else None
        result = evaluate_flight(policy, cfg, policy.num_agents, seeds, shield=guard)
        yield atomic_write_json(path, {**record(subject, cfg, seeds, result, guard),
                                       "world": "flight3d"})


Results = dict[str, dict[str, dict[str, dict[str, dict[str, float]]]]]
"""policy -> condition -> "off"/"on" -> metric -> {"mean", "ci_low", "ci_high"}."""


def collect(out: Path, labels: list[str], grid: dict[str, dict[str, Any]]) -> Results:
    """The summaries in ``out/raw`` for these policies and conditions (missing ones left out)."""
    results: Results = {}
    for label in labels:
        for name in grid:
            for tag in FILTER:
                path = out / "raw" / f"{slug(label)}--{slug(name)}--{tag}.json"
                if path.exists():
                    rows = read_json(path)["summary"]
                    results.setdefault(label, {}).setdefault(name, {})[tag] = {
                        r["metric"]: {k: float(r[k]) for k in ("mean", "ci_low", "ci_high")}
                        for r in rows}
    return results


def write_tables(out: Path, results: Results) -> list[Path]:
    """table.csv (every metric) and table.md (success / tracking / collisions /
    interventions, off and on)."""
    metrics = (*METRICS, *SHIELD_METRICS, *FALLBACK_METRICS)
    csv = ["policy,condition,filter," + ",".join(f"{m},{m}_ci_low,{m}_ci_high" for m in metrics)]
    md = ["| policy | condition | filter | success | tracking | collisions | interventions | "
          "guidance share |", "|---|---|---|---|---|---|---|---|"]

    def cell(row: dict[str, dict[str, float]], m: str) -> str:
        return format_ci(row[m]) if m in row else ""

    for label, per in results.items():
        for name, tags in per.items():
            for tag, row in tags.items():
                csv.append(f'"{label}","{name}",{tag},' + ",".join(
                    ci_csv(row[m], ".4f") if m in row else ",," for m in metrics))
                md.append(f"| {label} | {name} | {tag} | " + " | ".join(
                    cell(row, m) for m in ("success", "tracking_ratio", "collided",
                                           "shield_interventions", "fallback_share")) + " |")
    return [atomic_write_text(out / "table.csv", "\n".join(csv) + "\n"),
            atomic_write_text(out / "table.md", (
                "# E8: safety and generalisation\n\nMean [95% bootstrap CI] across agents (pursuit "
                "guidance: one agent, so the point), final task under each condition, without "
                "(off) and through (on) the safety filter; guidance share: the share of the "
                "steps that pursuit guidance flew behind the guidance fallback.\n\n"
                + "\n".join(md) + "\n"))]


def heatmap(path: Path, results: Results) -> Path:
    """Policy and filter (rows) x condition (columns): tracking ratio and collision rate."""
    from matplotlib.figure import Figure

    from uavtrack.plots import save_figure

    rows = [(label, tag) for label in results for tag in FILTER
            if all(tag in results[label].get(c, {}) for c in results[label])]
    names = list(dict.fromkeys(c for label in results for c in results[label]))
    fig = Figure(figsize=(3.0 + 0.5 * len(names), 2 * (1.6 + 0.34 * len(rows))))
    for i, (metric, title, cmap) in enumerate((("tracking_ratio", "tracking ratio", "viridis"),
                                              ("collided", "collision rate", "magma_r"))):
        ax = fig.add_subplot(2, 1, i + 1)
        values = np.array([[results[p].get(c, {}).get(t, {}).get(metric, {}).get("mean", np.nan)
                            for c in names] for p, t in rows])
        vmax = 1.0 if metric == "tracking_ratio" else max(0.1, float(np.nanmax(values)))
        image = ax.imshow(values, cmap=cmap, aspect="auto", vmin=0.0, vmax=vmax)
        for (r, c), v in np.ndenumerate(values):
            if np.isfinite(v):  # white text on the colour map's dark half
                dark = v / vmax < 0.5 if metric == "tracking_ratio" else v / vmax > 0.5
                ax.text(c, r, f"{v:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if dark else "black")
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(rows)), [f"{p} {'+ filter' if t == 'on' else ''}"
                                         for p, t in rows], fontsize=7)
        ax.set_title(f"E8: {title} (mean across agents), without and with the safety filter",
                     fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.02, pad=0.01)
    fig.tight_layout()
    return save_figure(fig, path)


def e8(out: Path, episodes: int = EPISODES, shield: SafetyConfig | None = None,
       progress: bool = True, episodes_3d: int = 20) -> list[Path]:
    """Fly what is missing, then write the tables, the heatmap and ``e8.json``."""
    out = Path(out)
    chosen = subjects()
    written = list(fly(out, episodes, shield, e8_grid(), chosen, progress))
    written += fly_3d(out, episodes_3d, shield)
    return written + summarise(out, {s.label: s.source for s in chosen}, episodes, shield)


def summarise(out: Path, policies: dict[str, str], episodes: int = EPISODES,
              shield: SafetyConfig | None = None) -> list[Path]:
    """table.md / table.csv, heatmap.png and e8.json from what ``out/raw`` holds for
    ``policies`` (label -> source)."""
    grid = e8_grid()
    results = collect(out, list(policies), grid)
    flight = collect(out, ["flight"], {"3d": {}}).get("flight")
    shown = {**results, **({"pretrained:flight (3D, zero-shot)": flight} if flight else {})}
    written = write_tables(out, shown)
    written.append(heatmap(out / "heatmap.png", results))
    written.append(atomic_write_json(out / "e8.json", {
        "episodes_per_agent": episodes, "test_seeds": {"first": test_seeds(1)[0]},
        "conditions": grid, "safety": dataclasses.asdict(shield or SafetyConfig()),
        "airframe_3d": AIRFRAME_3D, "policies": policies, "results": results,
        **({"flight3d": flight} if flight else {})}))
    return written
