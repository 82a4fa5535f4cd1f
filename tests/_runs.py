"""What several test folders share: a tiny training config, the CLI in a subprocess or in this
process, a run's CSV rows and file hashes, waiting for checkpoints, TensorBoard's scalars."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uavtrack.cli import main
from uavtrack.storage.files import read_csv

RESUME_TOML = """
[world]
max_steps = 40
[learner]
learning_starts = 50
buffer_size = 3000
batch_size = 16
[train]
eval_interval = 150
eval_episodes = 3
final_eval_episodes = 3
checkpoint_interval = 100
"""


def cli_process(*args: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "uavtrack.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def csv_rows(path: Path, drop: tuple[str, ...] = ("wall_time",)) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def wait_for_checkpoints(run_dir: Path, count: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        if len(list((run_dir / "checkpoints").glob("ckpt-*.json"))) >= count:
            return
        if proc.poll() is not None:
            pytest.fail(f"training ended before {count} checkpoints: {proc.stderr.read()}")
        time.sleep(0.05)
    pytest.fail("no checkpoint appeared in time")


def file_tree(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (the lock file too), by relative path."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


TINY_CURRICULUM = """\
seeds = [0]
eval_episodes = 2
[learner]
batch_size = 16
buffer_size = 200
learning_starts = 10
[world]
max_steps = 20
[train]
eval_interval = 40
eval_episodes = 2
checkpoint_interval = 30
[[stage]]
name = "N1"
task = "cv"
episodes = 2
[[stage]]
name = "final"
task = "obstacles"
episodes = 2
init_from = "N1"
"""


def run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def scalars(run_dir, name: str) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag of one agent's TensorBoard run: [(step, value)] in step order."""
    from tensorboard.backend.event_processing import event_accumulator

    acc = event_accumulator.EventAccumulator(str(run_dir / "tensorboard" / name),
                                             size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def csv_column(path, agent: int, column: str) -> list[tuple[int, float]]:
    """One agent's (env_step, value) of a metric CSV's ``column``."""
    header, rows = read_csv(path)
    a, s, c = header.index("agent"), header.index("env_step"), header.index(column)
    return [(int(r[s]), float(r[c])) for r in rows if int(r[a]) == agent]


def f32(pairs: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """TensorBoard keeps scalars as float32."""
    return [(s, float(np.float32(v))) for s, v in pairs]
