"""docs/results/e8/table.md from raw/*.json (written by run.sh): one row per policy and
condition, without and with the safety filter. python docs/results/e8/table.py"""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).parent
POLICIES = {"final": "pretrained:final", "field": "pretrained:field", "pursuit": "pursuit"}
CONDITIONS = ("clean", "field", "field_estimated", "target24", "target28",
              "target28_estimated", "target32", "wind8", "lag05", "occlusion2s", "obstacles6",
              "obstacles8")


def cell(summary: dict[str, dict[str, float]], metric: str) -> str:
    r = summary[metric]
    return f"{r['mean']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"


def main() -> None:
    lines = ["| policy | condition | filter | success | tracking | collisions | interventions |",
             "|---|---|---|---|---|---|---|"]
    for short, policy in POLICIES.items():
        for condition in CONDITIONS:
            for tag in ("", "-shield"):
                path = HERE / "raw" / f"{short}-{condition}{tag}.json"
                if not path.exists():
                    continue
                summary = {r["metric"]: r for r in json.loads(path.read_text())["summary"]}
                shield = "shield_interventions" in summary
                lines.append(f"| {policy} | {condition} | {'on' if shield else 'off'} | "
                             f"{cell(summary, 'success')} | {cell(summary, 'tracking_ratio')} | "
                             f"{cell(summary, 'collided')} | "
                             f"{cell(summary, 'shield_interventions') if shield else ''} |")
    (HERE / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
