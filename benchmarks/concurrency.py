"""Trainings side by side: one ``uavtrack train`` alone vs three at once, per thread setting.

Each run is the README's kind of first experiment, ``uavtrack train --task cv --episodes E
--seeds S`` (default 40 episodes, one seed), started as its own process. A run's rate is its
agent-steps (env steps x agents, from its metrics.csv) over its wall time; "three at once" is
the three runs' agent-steps over the time until the last one finishes.

Baseline, measured in the same run: torch's default threads (one per core here), the CLI's
behaviour before the thread default. Targets for the CLI's default: three at once give
together at least 70% of one alone's agent-steps/s, and one alone loses at most 10% against
the baseline alone.

    python benchmarks/concurrency.py [--episodes 40] [--seeds 0] [--settings default,1,2]
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

UAVTRACK = [sys.executable, "-m", "uavtrack.cli"]


def agent_steps(run_dir: Path) -> int:
    """Env steps times agents of a finished run (the last env step of each agent)."""
    with (run_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    last: dict[str, int] = {}
    for r in rows:
        last[r["agent"]] = max(last.get(r["agent"], 0), int(r["env_step"]))
    return sum(last.values())


def run_batch(n: int, setting: str, episodes: int, seeds: str, root: Path) -> float:
    """Start ``n`` trainings at once with a thread setting; total agent-steps/s."""
    extra = [] if setting == "default" else ["--threads", setting]
    if setting == "torch":  # the old default: torch's own thread count
        extra = ["--threads", str(os.cpu_count() or 1)]
    dirs = [root / f"{setting}-{n}-{i}" for i in range(n)]
    t0 = time.perf_counter()
    procs = [subprocess.Popen([*UAVTRACK, "train", "--task", "cv", "--episodes", str(episodes),
                               "--seeds", seeds, "--out", str(d), "--no-progress", *extra],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for d in dirs]
    for p in procs:
        _, err = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"a training failed: {err.decode().strip()}")
    wall = time.perf_counter() - t0
    return sum(agent_steps(d) for d in dirs) / wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--settings", default="default,torch",
                        help="comma list: 'default' (the CLI's), 'torch' (torch's default "
                             "threads, the baseline) or a thread count")
    args = parser.parse_args(argv)
    settings = args.settings.split(",")
    if "torch" not in settings:
        settings.append("torch")
    print(f"# uavtrack train --task cv --episodes {args.episodes} --seeds {args.seeds}; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} before the run")
    rates: dict[tuple[str, int], float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for setting in settings:
            for n in (1, 3):
                rates[setting, n] = run_batch(n, setting, args.episodes, args.seeds, Path(tmp))
    base = rates["torch", 1]
    print("| threads | one alone agent-steps/s | three at once, total | together / alone | "
          "alone / baseline alone |")
    print("|---|---|---|---|---|")
    for setting in settings:
        one, three = rates[setting, 1], rates[setting, 3]
        name = "torch default (baseline)" if setting == "torch" else setting
        print(f"| {name} | {one:,.0f} | {three:,.0f} | {three / one:.2f} | {one / base:.2f} |")
    ok = True
    if "default" in settings:
        one, three = rates["default", 1], rates["default", 3]
        for what, value, target in (("three at once / one alone", three / one, 0.70),
                                    ("one alone / baseline alone", one / base, 0.90)):
            passed = value >= target
            ok &= passed
            print(f"{'PASS' if passed else 'FAIL'}: CLI default, {what} = {value:.2f} "
                  f"(target >= {target:.2f})")
    print(f"# load average {os.getloadavg()[0]:.2f} after the run")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
