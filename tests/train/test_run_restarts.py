"""Evaluating a curriculum directory (its final stage), and restarting a run or a stage that
stopped before its first checkpoint."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import shutil
from pathlib import Path

import pytest
from conftest import TINY_RUN_TOML

from uavtrack.cli import main

TINY = TINY_RUN_TOML


pytestmark = pytest.mark.usefixtures("cli_torch_state")


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


# ------------------------------------------------------------- evaluate RUN on a curriculum
@pytest.fixture(scope="module")
def curriculum_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cur")
    config = tmp / "c.toml"
    config.write_text('seeds = [0]\neval_episodes = 2\n[world]\nmax_steps = 15\n'
                      '[learner]\nbatch_size = 16\nbuffer_size = 100\nlearning_starts = 5\n'
                      '[train]\neval_interval = 100\neval_episodes = 1\n'
                      '[[stage]]\nname = "first"\ntask = "cv"\nepisodes = 1\n'
                      '[[stage]]\nname = "second"\ntask = "maneuver"\nepisodes = 1\n'
                      'init_from = "first"\n')
    out = tmp / "run"
    rc, _, err = _main(["curriculum", "--config", str(config), "--out", str(out),
                        "--no-progress"])
    assert rc == 0, err
    return out


def test_evaluate_a_curriculum_takes_its_final_stage(curriculum_run):
    argv = ["--episodes", "2", "--json"]
    rc, text, err = _main(["evaluate", str(curriculum_run), *argv])
    assert rc == 0, err
    got = json.loads(text)
    assert got["curriculum_stage"] == "second"
    assert got["policy"] == str(curriculum_run / "second" / "policy.json")
    assert got["task_config"]["target_motion"] == "random"  # the stage's own task
    rc, text, err = _main(["evaluate", str(curriculum_run / "second"), *argv])
    assert rc == 0, err
    direct = json.loads(text)
    assert "curriculum_stage" not in direct
    assert direct["per_agent"] == got["per_agent"]
    rc, text, err = _main(["evaluate", str(curriculum_run), "--episodes", "2"])
    assert rc == 0, err
    assert text.startswith(f"{curriculum_run} is a curriculum: evaluating its final stage "
                           "'second'\n")


def test_evaluate_a_curriculum_whose_final_stage_is_unfinished(curriculum_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(curriculum_run, run)
    (run / "second" / "policy.json").unlink()
    rc, _, err = _main(["evaluate", str(run), "--episodes", "2"])
    assert rc == 2
    assert "final stage 'second' is not finished" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------- train --resume of a run without any checkpoint
def _train(out: Path, toml: Path, *extra: str) -> None:
    rc, _, err = _main(["train", "--task", "cv", "--episodes", "2", "--seeds", "0,1",
                        "--config", str(toml), "--out", str(out), "--no-progress", *extra])
    assert rc == 0, err


def _metrics_without_wall_time(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        del row["wall_time"]
    return rows


def _killed_before_first_checkpoint(run: Path, to: Path) -> None:
    """What a run stopped early leaves: its config.json, partial metrics, no usable checkpoint."""
    to.mkdir()
    shutil.copy(run / "config.json", to / "config.json")
    with open(run / "metrics.csv") as f:
        (to / "metrics.csv").write_text("".join(f.readlines()[:2]))
    shutil.copy(run / "eval.csv", to / "eval.csv")
    (to / "checkpoints").mkdir()
    (to / "checkpoints" / "ckpt-000000010.json").write_text("{not json")  # a damaged one


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.mark.filterwarnings("ignore::uavtrack.train.checkpoint.CheckpointWarning")
def test_resume_without_a_checkpoint_starts_the_run_again(tiny_toml, tmp_path):
    ref = tmp_path / "ref"
    _train(ref, tiny_toml)
    run = tmp_path / "killed"
    _killed_before_first_checkpoint(ref, run)
    rc, text, err = _main(["train", "--resume", str(run), "--no-progress"])
    assert rc == 0, err
    assert text.startswith(f"{run}: no usable checkpoint (stopped before the first); starting "
                           "the run again from its config.json\n")
    assert _metrics_without_wall_time(run) == _metrics_without_wall_time(ref)
    assert (run / "policy.safetensors").read_bytes() == (ref / "policy.safetensors").read_bytes()
    assert (run / "eval.csv").read_text() == (ref / "eval.csv").read_text()
    assert json.loads((run / "config.json").read_text()) == json.loads(
        (ref / "config.json").read_text())

    # A run from --init starts again from the same init policy.
    ref2 = tmp_path / "ref2"
    _train(ref2, tiny_toml, "--init", str(ref))
    run2 = tmp_path / "killed2"
    _killed_before_first_checkpoint(ref2, run2)
    rc, _, err = _main(["train", "--resume", str(run2), "--no-progress"])
    assert rc == 0, err
    assert (run2 / "policy.safetensors").read_bytes() == (
        ref2 / "policy.safetensors").read_bytes()
    assert _metrics_without_wall_time(run2) == _metrics_without_wall_time(ref2)


def test_resume_of_a_curriculum_stage_without_a_checkpoint_is_refused(curriculum_run, tmp_path):
    run = tmp_path / "stage"
    run.mkdir()
    shutil.copy(curriculum_run / "second" / "config.json", run / "config.json")
    rc, _, err = _main(["train", "--resume", str(run), "--no-progress"])
    assert rc == 2
    assert "curriculum stage" in err and len(err.strip().splitlines()) == 1
    # nothing written but the run's advisory lock file (its holder is gone with the command)
    assert sorted(p.name for p in run.iterdir()) == [".lock", "config.json"]
