"""Killed runs resume exactly: SIGKILL mid-run, corrupted checkpoints, Ctrl-C."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from _runs import RESUME_TOML, cli_process, csv_rows, wait_for_checkpoints


def _train_args(out: Path, config: Path, episodes: int) -> list[str]:
    return ["train", "--task", "cv", "--algo", "mn-ddpg", "--episodes", str(episodes),
            "--seeds", "3,4", "--out", str(out), "--config", str(config), "--no-progress",
            "--threads", "1"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """An uninterrupted run of 30 episodes per agent."""
    root = tmp_path_factory.mktemp("resume")
    config = root / "tiny.toml"
    config.write_text(RESUME_TOML)
    out = root / "straight"
    proc = cli_process(*_train_args(out, config, 30))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    return out, config


def test_sigkill_and_resume_gives_the_same_metrics(reference, tmp_path: Path) -> None:
    straight, config = reference
    out = tmp_path / "killed"
    proc = cli_process(*_train_args(out, config, 30))
    wait_for_checkpoints(out, 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "policy.json").exists(), "the run finished before it was killed"

    resumed = cli_process("train", "--resume", str(out), "--no-progress", "--threads", "1")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert csv_rows(out / "metrics.csv") == csv_rows(straight / "metrics.csv")
    assert csv_rows(out / "eval.csv") == csv_rows(straight / "eval.csv")
    assert (out / "policy.safetensors").read_bytes() == (
        straight / "policy.safetensors").read_bytes()


def test_corrupted_newest_checkpoint_falls_back_to_the_previous_one(reference, tmp_path: Path
                                                                    ) -> None:
    straight, config = reference
    out = tmp_path / "corrupt"
    proc = cli_process(*_train_args(out, config, 30))
    wait_for_checkpoints(out, 2, proc)  # two are kept: the newest and one to fall back on
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    complete = sorted((out / "checkpoints").glob("ckpt-*.json"))
    assert len(complete) >= 2
    newest = complete[-1].with_name(complete[-1].stem + ".state.safetensors")
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    newest.write_bytes(bytes(data))

    resumed = cli_process("train", "--resume", str(out), "--no-progress", "--threads", "1")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert newest.name.removesuffix(".state.safetensors") in err  # the warning names the file
    assert csv_rows(out / "metrics.csv") == csv_rows(straight / "metrics.csv")


def test_ctrl_c_writes_a_checkpoint_and_exits_cleanly(reference, tmp_path: Path) -> None:
    _, config = reference
    out = tmp_path / "interrupted"
    proc = cli_process(*_train_args(out, config, 200))
    wait_for_checkpoints(out, 1, proc)
    # (name, write time): a Ctrl-C that lands in the step of a periodic checkpoint rewrites
    # that checkpoint under the same name (on a busy machine it does)
    def written() -> set[tuple[str, int]]:
        return {(p.name, p.stat().st_mtime_ns) for p in (out / "checkpoints").glob("ckpt-*.json")}

    before = written()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
    assert written() - before, "Ctrl-C did not write a fresh checkpoint"


def test_resume_of_a_directory_without_checkpoints_is_a_clear_error(tmp_path: Path) -> None:
    proc = cli_process("train", "--resume", str(tmp_path), "--no-progress")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "config.json" in err and "Traceback" not in err
