"""Pictures and summaries of finished runs: what ``uavtrack plot`` and the curriculum report use."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.config import WorldConfig
from uavtrack.errors import ConfigError, DataError, UsageError
from uavtrack.evaluation import METRICS, EvalResult, evaluate, test_seeds
from uavtrack.plots import plot_curves, plot_episode
from uavtrack.stats import iqm, summarize
from uavtrack.storage.files import read_csv, read_json


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """The parsed config.json of a run; ``UsageError`` if there is none, ``ConfigError`` if it
    is damaged."""
    path = run_dir / "config.json"
    if not path.exists():
        raise UsageError(f"{run_dir} is not a uavtrack run directory (no config.json)")
    config = read_json(path, ConfigError)
    if not isinstance(config, dict):
        raise ConfigError(f"{path}: not a run config (a JSON object)")
    return config


def csv_columns(path: Path, header: Sequence[str], names: Sequence[str]) -> dict[str, int]:
    """{name: index} of the columns ``names`` in ``header``; DataError naming missing ones."""
    missing = [n for n in names if n not in header]
    if missing:
        raise DataError(f"{path} lacks the columns {missing}")
    return {n: list(header).index(n) for n in names}


def bad_csv_row(path: Path, line: int, row: Sequence[str]) -> DataError:
    """The error for a row of ``path`` (line ``line``, header = line 1) that does not parse."""
    return DataError(f"{path}, line {line}: cannot read the row {list(row)}")


def curves_by_label(path: Path, value: str, x: str = "episode") -> dict[str, np.ndarray]:
    """{label: (agents, points)} from a metrics or eval CSV, agents in file order."""
    header, rows = read_csv(path)
    col = csv_columns(path, header, ("agent", "algo", x, value))
    per_agent: dict[tuple[str, int], list[tuple[float, float]]] = defaultdict(list)
    for line, row in enumerate(rows, start=2):
        try:
            key = (row[col["algo"]], int(row[col["agent"]]))
            point = (float(row[col[x]]), float(row[col[value]]))
        except (IndexError, ValueError):
            raise bad_csv_row(path, line, row) from None
        per_agent[key].append(point)
    grouped: dict[str, list[np.ndarray]] = defaultdict(list)
    for (label, _), points in sorted(per_agent.items(), key=lambda kv: kv[0][1]):
        points.sort()
        grouped[label].append(np.array([v for _, v in points]))
    out = {}
    for label, series in grouped.items():
        n = min(len(s) for s in series)
        out[label] = np.stack([s[:n] for s in series])
    return out


def episode_figure(policy: Any, cfg: WorldConfig, num_agents: int, path: Path, title: str,
                   seed: int | None = None) -> tuple[Path, EvalResult]:
    """Fly one test episode with every agent; draw the agent with the median return."""
    seeds = [seed if seed is not None else test_seeds(1)[0]]
    result = evaluate(policy, cfg, num_agents, seeds, record=True)
    returns = result.metrics["return"][:, 0]
    k = int(np.argsort(returns)[len(returns) // 2])
    traj = result.trajectories
    assert traj is not None  # evaluate(record=True) records them
    n = int(traj["length"][k, 0]) + 1
    plot_episode(traj["uav"][k, 0, :n], traj["target"][k, 0, :n], traj["obstacles"][k, 0], cfg,
                 path, title=f"{title} (agent {k}, return {returns[k]:.1f}, seed {seeds[0]})")
    return path, result


def plot_run(run_dir: str | Path, window: int = 20) -> list[Path]:
    """Learning curves, evaluation curves and a test episode of the final policy of a run."""
    from uavtrack.storage.run_directory import recording

    run_dir = Path(run_dir)
    with recording(run_dir):  # the figures go into the run's manifest of written files
        return _plot_run(run_dir, window)


def _plot_run(run_dir: Path, window: int) -> list[Path]:
    config = read_run_config(run_dir)
    written = []
    if (run_dir / "metrics.csv").exists():
        written.append(plot_curves(
            curves_by_label(run_dir / "metrics.csv", "return"), run_dir / "learning_curve.png",
            title=f"training: {run_dir.name}", window=window))
    if (run_dir / "eval.csv").exists():
        evals = run_dir / "eval.csv"
        # Every agent is evaluated at the same env steps: the first agent's are the x axis.
        steps = {label: s[0] for label, s in curves_by_label(evals, "env_step", "env_step").items()}
        written.append(plot_curves(
            curves_by_label(evals, "eval_return", x="env_step"),
            run_dir / "eval_curve.png", ylabel="evaluation return", xlabel="environment step",
            title=f"deterministic evaluation: {run_dir.name}", window=1, x=steps))
    if (run_dir / "policy.json").exists():
        # torch: here only, so evaluate's tables need none
        from uavtrack.policies.load import load_policy

        policy = load_policy(run_dir)
        cfg = _run_world(config, run_dir / "config.json")
        path, _ = episode_figure(policy, cfg, policy.num_agents, run_dir / "episode.png",
                                 title=f"final policy: {run_dir.name}")
        written.append(path)
    if not written:
        raise UsageError(f"{run_dir} holds no metrics.csv, eval.csv or policy to plot")
    return written


def _run_world(config: dict[str, Any], path: Path) -> WorldConfig:
    """The WorldConfig of a run's config.json; ConfigError naming ``path`` if it is damaged."""
    world = config.get("world")
    if not isinstance(world, dict):
        raise ConfigError(f"{path}: no [world] table")
    try:
        return WorldConfig(**world)
    except (TypeError, ValueError) as e:  # ConfigError, or unknown keys (TypeError)
        raise ConfigError(f"{path}: {e}") from None


def metrics_table(per_agent: dict[str, np.ndarray], metrics: tuple[str, ...] = METRICS
                  ) -> list[dict[str, Any]]:
    """One row per metric: mean, 95% bootstrap CI and IQM across agents (seeds)."""
    rows = []
    for m in metrics:
        s = summarize(per_agent[m])
        rows.append({"metric": m, **s, "iqm": float(iqm(per_agent[m]))})
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = ["| metric | mean | 95% CI | IQM | n |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['metric']} | {r['mean']:.3f} | [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
                     f" | {r['iqm']:.3f} | {r['n']} |")
    return "\n".join(lines)
