"""ASHA against the full grid of the same configurations (docs/sweeps.md, "Measured: ASHA
against the grid"): per configuration the env steps each sweep trained and its best
validation tracking ratio (the mean over its seeds at each validation check, the best
check); the totals, and whether ASHA found the grid's best within 0.01 with at most half of
its training steps.

    python benchmarks/asha_vs_grid.py GRID_DIR ASHA_DIR [--json OUT.json] [--md OUT.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _trial(directory: Path, name: str) -> dict[str, Any]:
    from uavtrack.sweep.results import validation_history

    run = directory / "runs" / name
    history = validation_history(run)
    record = json.loads((directory / "trials" / f"{name}.json").read_text())
    steps = history[-1][0] if history else 0
    return {"status": record["status"], "env_steps": steps,
            "episodes": record.get("episodes"),
            "checks": len(history),
            "best_validation_tracking": max(h["tracking_ratio"] for _, h in history),
            "last_validation_tracking": history[-1][1]["tracking_ratio"]}


def compare(grid: Path, asha: Path) -> dict[str, Any]:
    plan = json.loads((grid / "sweep.json").read_text())
    names = [c["name"] for c in plan["configurations"]]
    rows = []
    for c in plan["configurations"]:
        rows.append({"config": c["name"], **c["params"], "grid": _trial(grid, c["name"]),
                     "asha": _trial(asha, c["name"])})
    grid_steps = sum(r["grid"]["env_steps"] for r in rows)
    asha_steps = sum(r["asha"]["env_steps"] for r in rows)
    grid_best = max(r["grid"]["best_validation_tracking"] for r in rows)
    asha_best = max(r["asha"]["best_validation_tracking"] for r in rows)
    # Trained to the end under ASHA, a configuration must repeat the grid's run exactly.
    same = all(r["asha"]["best_validation_tracking"] == r["grid"]["best_validation_tracking"]
               and r["asha"]["env_steps"] == r["grid"]["env_steps"]
               for r in rows if r["asha"]["status"] == "done")
    return {"configurations": names, "rows": rows, "grid_env_steps": grid_steps,
            "asha_env_steps": asha_steps, "step_fraction": asha_steps / grid_steps,
            "grid_best": grid_best, "asha_best": asha_best, "gap": grid_best - asha_best,
            "finished_trials_repeat_the_grid": same,
            "target_met": grid_best - asha_best <= 0.01 and asha_steps <= 0.5 * grid_steps}


def simulate_asha(grid: Path, grace: int, factor: float, max_t: int) -> dict[str, Any]:
    """Tune's ASHA rule (ray.tune.schedulers.async_hyperband, one bracket) replayed on the
    grid's recorded validation checks, trials one at a time in grid order, as a sweep with
    --cpus 1 runs them: a trial trained under ASHA repeats the grid's run exactly, so this
    gives what that ASHA sweep would have done (checked against a real one)."""
    import math

    import numpy as np

    from uavtrack.sweep.results import validation_history

    plan = json.loads((grid / "sweep.json").read_text())
    count = int(math.log(max_t / grace) / math.log(factor) + 1)
    rungs: list[tuple[float, dict[str, float]]] = [
        (grace * factor ** k, {}) for k in reversed(range(count))]
    used, best = {}, {}
    for c in plan["configurations"]:
        history = validation_history(grid / "runs" / c["name"])[1:]  # reports: after step 0
        for iteration, (step, values) in enumerate(history, start=1):
            stop = False
            for milestone, recorded in rungs:
                if iteration < milestone or c["name"] in recorded:
                    continue
                if recorded and values["tracking_ratio"] < np.nanpercentile(
                        list(recorded.values()), (1 - 1 / factor) * 100):
                    stop = True
                recorded[c["name"]] = values["tracking_ratio"]
                break
            used[c["name"]] = step
            best[c["name"]] = max(best.get(c["name"], 0.0), values["tracking_ratio"])
            if stop:
                break
    total = sum(validation_history(grid / "runs" / c["name"])[-1][0]
                for c in plan["configurations"])
    grid_best = max(max(h["tracking_ratio"] for _, h in validation_history(grid / "runs" / n))
                    for n in used)
    return {"grace_period": grace, "reduction_factor": factor, "env_steps": used,
            "step_fraction": sum(used.values()) / total, "best": max(best.values()),
            "gap": grid_best - max(best.values())}


def markdown(result: dict[str, Any]) -> str:
    params = [k for k in result["rows"][0] if k not in ("config", "grid", "asha")]
    head = ["config", *params, "grid env steps", "grid best val. tracking", "ASHA status",
            "ASHA env steps", "ASHA best val. tracking"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result["rows"]:
        g, a = r["grid"], r["asha"]
        lines.append("| " + " | ".join([r["config"], *(f"{r[p]:g}" for p in params),
                                        f"{g['env_steps']:,}",
                                        f"{g['best_validation_tracking']:.3f}", a["status"],
                                        f"{a['env_steps']:,}",
                                        f"{a['best_validation_tracking']:.3f}"]) + " |")
    lines += ["", f"Total env steps: grid {result['grid_env_steps']:,}, ASHA "
              f"{result['asha_env_steps']:,} ({100 * result['step_fraction']:.1f}% of the "
              f"grid's). Best validation tracking: grid {result['grid_best']:.4f}, ASHA "
              f"{result['asha_best']:.4f} (gap {result['gap']:.4f}). Target (gap <= 0.01 with "
              f"<= 50% of the steps): {'met' if result['target_met'] else 'not met'}. Trials "
              "ASHA ran to the end repeat the grid's runs exactly: "
              f"{'yes' if result['finished_trials_repeat_the_grid'] else 'NO'}."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("grid", type=Path)
    p.add_argument("asha", type=Path)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--md", type=Path, default=None)
    p.add_argument("--simulate", nargs=3, action="append", default=[],
                   metavar=("GRACE", "FACTOR", "MAX_T"),
                   help="also replay ASHA with these settings on the grid's checks")
    args = p.parse_args(argv)
    for grace, factor, max_t in args.simulate:
        sim = simulate_asha(args.grid, int(grace), float(factor), int(max_t))
        sys.stdout.write(f"simulated ASHA grace {grace} factor {factor}: "
                         f"{100 * sim['step_fraction']:.1f}% of the steps, best "
                         f"{sim['best']:.4f} (gap {sim['gap']:.4f}), steps {sim['env_steps']}\n")
    result = compare(args.grid, args.asha)
    text = markdown(result)
    sys.stdout.write(text)
    from uavtrack.storage.files import atomic_write_json, atomic_write_text

    if args.json is not None:
        atomic_write_json(args.json, result)
    if args.md is not None:
        atomic_write_text(args.md, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
