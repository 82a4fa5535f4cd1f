"""The separation filter's table (README.md) from the evaluations in this folder."""

import json
from pathlib import Path

HERE = Path(__file__).parent
METRICS = ("team_tracking_ratio", "success", "collided", "uav_collided", "lost",
           "shield_interventions")
print("| policy | filters | " + " | ".join(METRICS) + " |")
print("|---|---|" + "---|" * len(METRICS))
for policy, name in (("pursuit", "pursuit guidance"), ("pretrained-final", "pretrained:final")):
    for filters in ("", "-separation", "-shield", "-separation-shield"):
        record = json.loads((HERE / f"{policy}{filters}.json").read_text())
        rows = {r["metric"]: r for r in record["summary"]}
        cells = []
        for m in METRICS:
            if m not in rows:
                cells.append("")
            elif rows[m]["n"] > 1:
                cells.append(f"{rows[m]['mean']:.3f} [{rows[m]['ci_low']:.3f}, "
                             f"{rows[m]['ci_high']:.3f}]")
            else:
                cells.append(f"{rows[m]['mean']:.3f}")
        names = " + ".join(f"--{f}" for f in filters.split("-") if f) or "none"
        print(f"| {name} | {names} | " + " | ".join(cells) + " |")
