"""Hashes of the numbers short runs give: a before/after check that a change moves no result.

Runs, each in a fresh process with one thread, in a temporary directory:

- ``train`` of every learner (ddpg, mn-ddpg, td3, sac, ppo) on a tiny world, 2 seeds, and
  one TD3 run through the safety filter;
- a two-stage ``curriculum`` with transfer and keep-best;
- ``evaluate`` of a shipped policy (``--json``), with ``--shield`` and ``--fallback``, and
  ``evaluate --grid``;
- a team run (``--task multi``) and a team evaluation of pursuit guidance;
- a one-trial ``sweep`` (local Ray; left out without the sweep extra);
- the 3D env (``--flight PYTHON``: a Python with the flight extra, e.g. .venv-flight/bin/python):
  one ``train --flight3d`` run.

What is hashed: every file of each run directory with numbers in it (weights, CSV tables,
JSON records, the command's printed report), with what no seed decides taken out: CSV
columns and JSON keys of times, dates, versions, commits and paths. Output: one line per
output, ``name sha256``; ``--json FILE`` writes them; ``--compare FILE`` compares with a
file written before (on the same machine: float rounding differs between CPUs) and exits 1
naming every output that differs.

    python benchmarks/output_hashes.py --json before.json [--flight .venv-flight/bin/python]
    (change the code)
    python benchmarks/output_hashes.py --compare before.json [--flight ...]
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

# Keys and columns that hold no seeded number (times, versions, where files are).
VOLATILE = ("time", "seconds", "date", "version", "commit", "created", "path", "fps", "host",
            "cpu", "python", "torch", "platform", "elapsed", "started", "finished", "wall",
            "out", "dir", "init", "source", "config_file", "command", "sha256", "bytes")
NUMERIC_SUFFIXES = (".safetensors", ".csv", ".json", ".npz")

SMALL = """\
[world]
max_steps = 20
[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10
"""
"""The tiny world and learner every run here shares."""
TINY = SMALL + """\
[train]
eval_interval = 25
eval_episodes = 2
final_eval_episodes = 3
checkpoint_interval = 30
"""
TEAM = SMALL + """\
[team]
worlds = 2
eval_every = 1
eval_episodes = 2
"""
CURRICULUM = "seeds = [0, 1]\neval_episodes = 2\n" + SMALL + """\
[train]
eval_interval = 25
eval_episodes = 2
checkpoint_interval = 30
validation_episodes = 2
[[stage]]
name = "a"
task = "cv"
episodes = 3
[[stage]]
name = "b"
task = "obstacles"
episodes = 3
init_from = "a"
transfer = ["actor", "critic"]
keep_best = true
"""
SWEEP = """\
[sweep]
seeds = [0]
metrics = ["return"]
[base]
task = "cv"
config = "tiny.toml"
[base.train]
episodes = 3
[space]
"learner.critic_lr" = [1e-3]
"""


def _volatile(name: str) -> bool:
    name = name.lower()
    return any(v in name for v in VOLATILE)


def _clean_json(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean_json(v) for k, v in sorted(value.items()) if not _volatile(k)}
    if isinstance(value, list):
        return [_clean_json(v) for v in value]
    if isinstance(value, str) and (os.sep in value or value.startswith("sha256:")):
        return "<path or digest>"  # temporary paths, and digests that hash paths
    return value


def _clean_csv(text: str) -> str:
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return ""
    keep = [i for i, name in enumerate(rows[0]) if not _volatile(name)]
    return "\n".join(",".join(row[i] for i in keep if i < len(row)) for row in rows)


def _digest_file(path: Path) -> bytes:
    data = path.read_bytes()
    if path.suffix == ".json":
        try:
            return json.dumps(_clean_json(json.loads(data)), sort_keys=True).encode()
        except ValueError:
            return data
    if path.suffix == ".csv":
        return _clean_csv(data.decode()).encode()
    return data


def _digest_dir(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix in NUMERIC_SUFFIXES and not path.name.startswith("."):
            h.update(str(path.relative_to(root)).encode() + b"\0" + _digest_file(path) + b"\0")
    return h.hexdigest()


def _digest_text(text: str, tmp: Path) -> str:
    text = re.sub(r'[^\s"]*/src/uavtrack/', "<src>/uavtrack/", text.replace(str(tmp), "<tmp>"))
    lines = [line for line in text.splitlines()
             if " s CPU" not in line and "seconds" not in line and "took" not in line]
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def _run(python: str, tmp: Path, *args: str) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0", "TQDM_DISABLE": "1",
           "RAY_USAGE_STATS_ENABLED": "0", "COLUMNS": "100", "UAVTRACK_GROUP_SIZE": "off"}
    proc = subprocess.run([python, "-m", "uavtrack.cli", *args], cwd=tmp, env=env,
                          capture_output=True, text=True, timeout=1200)
    if proc.returncode != 0:
        raise SystemExit(f"uavtrack {' '.join(args)} failed ({proc.returncode}): "
                         f"{proc.stderr.strip().splitlines()[-1:] or ''}")
    return proc.stdout


def outputs(tmp: Path, flight: str | None) -> Iterator[tuple[str, str]]:
    """(name, sha256) of every output, in order."""
    py = sys.executable
    (tmp / "tiny.toml").write_text(TINY)
    (tmp / "team.toml").write_text(TEAM)
    (tmp / "curriculum.toml").write_text(CURRICULUM)
    (tmp / "sweep.toml").write_text(SWEEP)
    common = ("--config", "tiny.toml", "--seeds", "0,1", "--threads", "1", "--no-progress")
    for algo in ("ddpg", "mn-ddpg", "td3", "sac", "ppo"):
        episodes = "12" if algo == "ppo" else "4"
        _run(py, tmp, "train", "--task", "obstacles", "--algo", algo, "--episodes", episodes,
             "--out", f"train-{algo}", *common)
        yield f"train {algo}", _digest_dir(tmp / f"train-{algo}")
    _run(py, tmp, "train", "--task", "obstacles", "--algo", "td3", "--episodes", "4",
         "--shield", "--out", "train-td3-shield", *common)
    yield "train td3 --shield", _digest_dir(tmp / "train-td3-shield")
    _run(py, tmp, "curriculum", "--config", "curriculum.toml", "--out", "curriculum",
         "--threads", "1", "--no-progress")
    yield "curriculum", _digest_dir(tmp / "curriculum")
    for extra in ((), ("--shield",), ("--fallback",)):
        text = _run(py, tmp, "evaluate", "pretrained:field", "--config", "field", "--episodes",
                    "6", "--json", *extra)
        yield f"evaluate pretrained:field {' '.join(extra)}".strip(), _digest_text(text, tmp)
    text = _run(py, tmp, "evaluate", "pretrained:final", "--grid", "--episodes", "2", "--json")
    yield "evaluate --grid", _digest_text(text, tmp)
    _run(py, tmp, "train", "--task", "multi", "--config", "team.toml", "--episodes", "2",
         "--seeds", "0,1", "--out", "team", "--threads", "1", "--no-progress")
    yield "train --task multi", _digest_dir(tmp / "team")
    text = _run(py, tmp, "evaluate", "pursuit", "--task", "multi", "--episodes", "4", "--json")
    yield "evaluate pursuit --task multi", _digest_text(text, tmp)
    try:
        import ray  # noqa: F401
    except ImportError:
        print("(no sweep: the sweep extra is not installed)", file=sys.stderr)
    else:
        _run(py, tmp, "sweep", "sweep.toml", "--out", "sweep", "--cpus", "1")
        yield "sweep trial", _digest_dir(tmp / "sweep" / "runs")
    if flight is not None:
        _run(flight, tmp, "train", "--flight3d", "--task", "obstacles", "--episodes", "2",
             "--out", "flight", *common)
        yield "train --flight3d", _digest_dir(tmp / "flight")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the hashes here")
    parser.add_argument("--compare", type=Path, help="compare with hashes written before")
    parser.add_argument("--flight", help="a Python with the flight extra (3D run)")
    parser.add_argument("--keep", type=Path, help="run here and keep the outputs")
    args = parser.parse_args()
    before = json.loads(args.compare.read_text()) if args.compare else None
    hashes: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="uavtrack-hashes-") as scratch:
        tmp = args.keep or Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        flight = None if args.flight is None else str(Path(args.flight).absolute())
        for name, digest in outputs(tmp.resolve(), flight):
            hashes[name] = digest
            mark = "" if before is None else (
                "  same" if before.get(name) == digest else "  DIFFERS")
            print(f"{name:34s} {digest[:16]}{mark}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(hashes, indent=1) + "\n")
    if before is None:
        return 0
    differ = [n for n in before if hashes.get(n) != before[n]]
    print(f"{len(before) - len(differ)}/{len(before)} outputs the same"
          + (f"; differ: {differ}" if differ else ""))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
