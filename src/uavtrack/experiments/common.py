"""What the experiments share: a run's per-agent test rows and evaluation curves, the one
summary of a sample (mean and 95% bootstrap CI, :func:`uavtrack.stats.summarize`), and how
summaries are written into tables."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import DataError
from uavtrack.evaluation import METRICS
from uavtrack.report import bad_csv_row, csv_columns
from uavtrack.stats import summarize
from uavtrack.storage.files import read_csv, read_json

__all__ = ["across_agents", "agent_rows", "ci_csv", "ci_summary", "eval_curve", "format_ci",
           "per_label", "summary_table"]

CI_KEYS = ("mean", "ci_low", "ci_high")


# ------------------------------------------------------------------------- rows, curves
def agent_rows(run_dir: Path, key: str = "agents") -> list[dict[str, Any]]:
    """Per-agent test metrics from a run's final_eval.json ("last_weights": those of the
    last weights where the run kept its best snapshot; [] otherwise)."""
    path = run_dir / "final_eval.json"
    results = read_json(path)
    rows = results.get(key, []) if isinstance(results, dict) else None
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise DataError(f"{path}: {key!r} is not a list of per-agent results")
    return rows


def per_label(rows: list[dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    """Per-agent rows grouped by their label: metric -> one value per agent."""
    out: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        d = out.setdefault(row["label"], {m: [] for m in METRICS})
        for m in METRICS:
            d[m].append(row[m])
    return {label: {m: np.array(v) for m, v in d.items()} for label, d in out.items()}


def eval_curve(path: Path, label: str | None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per agent of an eval.csv (those of ``label``; None: all): (episode index at each
    evaluation, evaluation return)."""
    header, rows = read_csv(path)
    col = csv_columns(path, header, ("agent", "algo", "episode", "eval_return"))
    agents: dict[int, list[tuple[float, float]]] = {}
    for line, row in enumerate(rows, start=2):
        try:
            if label is None or row[col["algo"]] == label:
                agents.setdefault(int(row[col["agent"]]), []).append(
                    (float(row[col["episode"]]), float(row[col["eval_return"]])))
        except (IndexError, ValueError):
            raise bad_csv_row(path, line, row) from None
    episodes = [np.array([e for e, _ in v]) for v in agents.values()]
    returns = [np.array([r for _, r in v]) for v in agents.values()]
    return episodes, returns


# ---------------------------------------------------------------------------- summaries
def ci_summary(values: np.ndarray, count: bool = False) -> dict[str, float]:
    """Mean and 95% bootstrap CI of ``values`` ("mean", "ci_low", "ci_high"), with ``count``
    also their number ("n")."""
    s = summarize(values)
    return {**{k: float(s[k]) for k in CI_KEYS}, **({"n": int(s["n"])} if count else {})}


def across_agents(values: np.ndarray) -> np.ndarray:
    """What a (agents, episodes) metric is summarised over: one mean per agent (seed), or
    a single agent's (pursuit guidance's) episodes."""
    return values.mean(axis=1) if values.shape[0] > 1 else values[0]


def format_ci(s: Mapping[str, float], spec: str = ".3f", key: str = "mean") -> str:
    """A summary as ``mean [ci_low, ci_high]`` (``key``: the point's entry)."""
    return f"{s[key]:{spec}} [{s['ci_low']:{spec}}, {s['ci_high']:{spec}}]"


def ci_csv(s: Mapping[str, float], spec: str) -> str:
    """A summary's mean, ci_low and ci_high as CSV cells."""
    return ",".join(f"{s[k]:{spec}}" for k in CI_KEYS)


# ------------------------------------------------------------------------------- tables
def summary_table(groups: dict[str, dict[str, np.ndarray]], metrics: Sequence[str],
                  extra: dict[str, dict[str, str]] | None = None) -> tuple[str, str]:
    """Markdown and CSV tables: one row per group (learner), mean [95% CI] per metric, then
    the ``extra`` columns (group -> column -> text)."""
    extra = extra or {}
    extra_cols = sorted({c for v in extra.values() for c in v})
    head = ["learner", "seeds"] + list(metrics) + extra_cols
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    csv = [",".join(["learner", "seeds"] + [f"{m}_{s}" for m in metrics for s in CI_KEYS]
                    + extra_cols)]
    for label, per_agent in groups.items():
        cells = [label, str(len(per_agent["return"]))]
        csv_cells = list(cells)
        for m in metrics:
            s = ci_summary(per_agent[m])
            cells.append(format_ci(s))
            csv_cells.append(ci_csv(s, ".6g"))
        for c in extra_cols:
            cells.append(extra.get(label, {}).get(c, ""))
            csv_cells.append(extra.get(label, {}).get(c, ""))
        md.append("| " + " | ".join(cells) + " |")
        csv.append(",".join(csv_cells))
    return "\n".join(md), "\n".join(csv) + "\n"
