"""The table of README.md: the team trained through the filters (the evaluations here) beside
the untrained policies of ../separation (the same 200 test episodes per agent)."""

import json
from pathlib import Path

HERE = Path(__file__).parent
METRICS = ("team_tracking_ratio", "success", "collided", "uav_collided", "lost",
           "shield_interventions")
ROWS = (  # (policy label, file)
    ("pursuit guidance", HERE.parent / "separation" / "pursuit.json"),
    ("pursuit guidance", HERE.parent / "separation" / "pursuit-separation-shield.json"),
    ("pretrained:final", HERE.parent / "separation" / "pretrained-final.json"),
    ("pretrained:final", HERE.parent / "separation" / "pretrained-final-separation.json"),
    ("pretrained:final", HERE.parent / "separation" / "pretrained-final-separation-shield.json"),
    *(("A: trained through both filters", path)
      for path in sorted(HERE.glob("trained-both*.json"), key=lambda p: len(p.stem))),
    *(("B: trained through the separation filter", path)
      for path in sorted(HERE.glob("trained-sep*.json"), key=lambda p: len(p.stem))),
)


def cell(row: dict) -> str:
    if row["n"] > 1:
        return f"{row['mean']:.3f} [{row['ci_low']:.3f}, {row['ci_high']:.3f}]"
    return f"{row['mean']:.3f}"


print("| policy | filters at test | " + " | ".join(METRICS) + " |")
print("|---|---|" + "---|" * len(METRICS))
for name, path in ROWS:
    if not path.is_file():
        continue
    rows = {r["metric"]: r for r in json.loads(path.read_text())["summary"]}
    filters = [f for f in ("separation", "shield") if f in path.stem.split("-")]
    shown = " + ".join(f"--{f}" for f in filters) or "none"
    print(f"| {name} | {shown} | " + " | ".join(cell(rows[m]) if m in rows else ""
                                                 for m in METRICS) + " |")
