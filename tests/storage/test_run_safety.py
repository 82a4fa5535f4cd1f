"""Issue 13: uavtrack removes only its own files, one writer per run directory, validation
before any work, and nothing given on the command line or left on disk is ignored silently."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _runs import TINY_CURRICULUM, run_main
from conftest import TINY_RUN_TOML

from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.env.sensors import place_obstacles
from uavtrack.errors import ConfigError, ObstaclePlacementError, UsageError
from uavtrack.storage.run_directory import foreign_paths, is_owned, run_lock

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN = TINY_RUN_TOML.replace("final_eval_episodes = 3", "final_eval_episodes = 2")

def _snapshot(root: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in root.rglob("*") if p.is_file() and p.name != ".lock"}


@pytest.fixture(scope="module")
def configs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cfg")
    (root / "train.toml").write_text(TRAIN)
    (root / "cur.toml").write_text(TINY_CURRICULUM)
    return {"train": root / "train.toml", "curriculum": root / "cur.toml"}


def _train(config: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--task", "cv", "--episodes", "3", "--seeds", "0", "--config", str(config),
            "--out", str(out), "--no-progress", *extra]


# ---------------------------------------------------------------------- 1. ownership
def test_force_never_removes_a_users_file(configs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "cur"
    args = ["curriculum", "--config", str(configs["curriculum"]), "--out", str(out),
            "--no-progress"]
    assert run_main(args)[0] == 0
    assert is_owned(out) and is_owned(out / "N1") and foreign_paths(out) == []
    places = [out / "notes.txt", out / "N1" / "notes.txt", out / "final" / "notes.txt",
              out / "N1" / "checkpoints" / "notes.txt", out / "final" / "tensorboard" / "n.txt",
              out / "final" / "tensorboard" / "agent" / "n.txt", out / "mine" / "paper.tex"]
    for place in places:
        place.parent.mkdir(parents=True, exist_ok=True)
        place.write_text("the user's\n")
        before = _snapshot(out)
        rc, _, err = run_main([*args, "--force"])
        assert rc == 2, err
        assert f"--force refused: {place} " in err and len(err.strip().splitlines()) == 1
        assert _snapshot(out) == before  # nothing removed, nothing rewritten
        place.unlink()
    rc, _, err = run_main([*args, "--force"])  # only uavtrack's files: redone
    assert rc == 0, err
    assert (out / "mine").is_dir()  # an empty folder of the user's is left alone


def test_force_on_a_folder_named_like_a_stage(configs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "x"
    (out / "final").mkdir(parents=True)
    (out / "final" / "paper.tex").write_text("hi\n")
    rc, _, err = run_main(["curriculum", "--config", str(configs["curriculum"]), "--out", str(out),
                        "--force", "--no-progress"])
    assert rc == 2 and f"{out / 'final' / 'paper.tex'}" in err
    assert (out / "final" / "paper.tex").read_text() == "hi\n"


def test_train_force_refuses_foreign_files(configs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert run_main(_train(configs["train"], out))[0] == 0
    for place in (out / "a.txt", out / "checkpoints" / "b.txt", out / "tensorboard" / "c.txt"):
        place.parent.mkdir(exist_ok=True)
        place.write_text("x")
        before = _snapshot(out)
        rc, _, err = run_main(_train(configs["train"], out, "--force"))
        assert rc == 2 and str(place) in err
        assert _snapshot(out) == before
        place.unlink()
    # A run made before the marker existed (config.json only) is uavtrack's too.
    (out / ".uavtrack-run").unlink()
    assert is_owned(out)
    assert run_main(_train(configs["train"], out, "--force"))[0] == 0


def test_a_directory_that_is_not_uavtracks_is_foreign_throughout(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "metrics.csv").write_text("mine")
    (tmp_path / "sub" / "policy.json").write_text("{}")
    assert foreign_paths(tmp_path) == [tmp_path / "metrics.csv", tmp_path / "sub" / "policy.json"]
    (tmp_path / "config.json").write_text("{oops")  # does not parse: still not uavtrack's
    assert not is_owned(tmp_path)


# -------------------------------------------------------------------------- 2. the lock
def _cli(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "uavtrack.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow  # ten rounds of two processes: about 1-2 minutes
def test_two_writers_started_together_one_is_refused(configs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["train", "--task", "cv", "--episodes", "60", "--seeds", "0", "--config",
            str(configs["train"]), "--out", str(out), "--no-progress", "--force"]
    for _ in range(10):
        procs = [_cli(*args, "--algo", algo) for algo in ("ddpg", "td3")]
        results = [(p, *p.communicate(timeout=300)) for p in procs]
        codes = sorted(p.returncode for p, _, _ in results)
        assert codes == [0, 2], [err for _, _, err in results]
        winner = next(p for p, _, _ in results if p.returncode == 0)
        loser_err = next(err for p, _, err in results if p.returncode == 2)
        assert f"locked by pid {winner.pid}" in loser_err
        assert len(loser_err.strip().splitlines()) == 1
        algo = json.loads((out / "config.json").read_text())["learners"][0]["algo"]
        assert algo == ("ddpg" if winner is procs[0] else "td3")


def test_the_lock_is_refused_in_process_and_reentrant(tmp_path: Path) -> None:
    with run_lock(tmp_path), run_lock(tmp_path):  # the same process may nest it
        proc = subprocess.run(
            [sys.executable, "-c", "from uavtrack.storage.run_directory import acquire; "
             f"acquire({str(tmp_path)!r})"], capture_output=True, text=True, timeout=60)
        assert proc.returncode != 0 and f"locked by pid {os.getpid()}" in proc.stderr
    proc = subprocess.run([sys.executable, "-c",
                           "from uavtrack.storage.run_directory import acquire; "
                           f"acquire({str(tmp_path)!r})"], capture_output=True, timeout=60)
    assert proc.returncode == 0


def test_a_refused_writer_waits_for_the_holders_pid(tmp_path: Path) -> None:
    # The holder has the flock but writes its pid 0.3 s later, over a killed holder's pid:
    # the refusal must name the live holder, never "?" or the dead pid.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=60)
    (tmp_path / ".lock").write_text(f"{dead.pid}\n")
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import fcntl, os, sys, time\n"
         f"fd = os.open({str(tmp_path / '.lock')!r}, os.O_RDWR)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\n"
         "print('held', flush=True)\n"
         "time.sleep(0.3)\n"
         "os.pwrite(fd, f'{os.getpid()}\\n'.encode(), 0)\n"
         "os.ftruncate(fd, len(f'{os.getpid()}\\n'))\n"
         "sys.stdin.read()\n"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        with (pytest.raises(UsageError, match=rf"is locked by pid {holder.pid} "),
              run_lock(tmp_path)):
            pass
    finally:
        holder.communicate(input="", timeout=60)


def test_a_killed_run_resumes_without_a_lock_complaint(configs: dict[str, Path],
                                                       tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _cli("train", "--task", "cv", "--episodes", "100", "--seeds", "0", "--config",
                str(configs["train"]), "--out", str(out), "--no-progress")
    deadline = time.monotonic() + 240
    while not list((out / "checkpoints").glob("ckpt-*.json")):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert (out / ".lock").is_file()  # left behind: it must not block the resume
    rc, _, err = run_main(["train", "--resume", str(out), "--no-progress", "--threads", "1"])
    assert rc == 0, err
    assert "locked" not in err


# ------------------------------------------------------------------- 3. validation first
def test_an_impossible_obstacle_placement_is_a_config_error() -> None:
    cfg = world_config("obstacles", num_obstacles=1000)
    with pytest.raises(ObstaclePlacementError, match=(
            r"cannot place 1000 obstacles of radius 10-25 m with gap 10 m in 100-600 m along "
            r"the target's path, \+-40 m sideways")) as info:
        place_obstacles(np.random.default_rng(0), cfg, np.zeros(2),
                        lambda s: np.array([s, 0.0, 0.0, 5.0]))
    assert isinstance(info.value, ConfigError) and isinstance(info.value, RuntimeError)


@pytest.mark.parametrize(("table", "line", "message"), [
    ("[[stage]]", "[stage.world]\nnum_obstacles = 1000",
     "stage 2 (final): cannot place 1000 obstacles of radius 10-25 m"),
    ("[train]", 'device = "banana"', "device 'banana' is not a torch device"),
    ("[train]", 'device = "meta"', "device 'meta'"),
])
def test_a_bad_late_stage_fails_before_anything_is_written(tmp_path: Path, table: str,
                                                           line: str, message: str) -> None:
    text = (TINY_CURRICULUM + "\n" + line + "\n" if table == "[[stage]]"
            else TINY_CURRICULUM.replace("[train]\n", f"[train]\n{line}\n"))
    (tmp_path / "c.toml").write_text(text)
    out = tmp_path / "out"
    start = time.perf_counter()
    rc, _, err = run_main(["curriculum", "--config", str(tmp_path / "c.toml"), "--out", str(out),
                        "--no-progress"])
    assert rc == 2 and message in err, err
    assert not out.exists() and time.perf_counter() - start < 20


def test_train_refuses_an_impossible_world_before_writing(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text("[world]\nnum_obstacles = 1000\n")
    rc, _, err = run_main(["train", "--task", "obstacles", "--config", str(tmp_path / "c.toml"),
                        "--out", str(tmp_path / "out"), "--no-progress"])
    assert rc == 2 and "cannot place 1000 obstacles" in err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------- 5. nothing ignored silently
@pytest.mark.parametrize("option", [
    ["--episodes", "50"], ["--seeds", "1"], ["--algo", "td3"], ["--task", "cv"],
    ["--init", "."], ["--eval-interval", "5"], ["--checkpoint-interval", "5"], ["--keep-best"],
    ["--device", "cpu"], ["--config", "field"], ["--force"]])
def test_resume_refuses_options_that_would_change_the_run(tmp_path: Path,
                                                         option: list[str]) -> None:
    (tmp_path / "config.json").write_text('{"world": {}, "learners": [], "train": {}}')
    rc, _, err = run_main(["train", "--resume", str(tmp_path), *option])
    assert rc == 2 and f"{option[0]} cannot be used with --resume" in err


def test_curriculum_resume_refuses_seeds(tmp_path: Path) -> None:
    (tmp_path / "curriculum.json").write_text('{"source": {}}')
    rc, _, err = run_main(["curriculum", "--resume", str(tmp_path), "--seeds", "3"])
    assert rc == 2 and "--seeds cannot be used with --resume" in err


def test_evaluate_config_with_unknown_train_keys(tmp_path: Path) -> None:
    (tmp_path / "c.toml").write_text("[train]\nbanana = 1\n")
    rc, _, err = run_main(["evaluate", "pursuit", "--config", str(tmp_path / "c.toml"),
                        "--episodes", "1"])
    assert rc == 2 and "[train] has unknown keys ['banana']" in err
    (tmp_path / "c.toml").write_text("[train]\nepisodes = 3\n")
    rc, _, err = run_main(["evaluate", "pursuit", "--config", str(tmp_path / "c.toml"),
                        "--episodes", "1", "--task", "cv"])
    assert rc == 0 and "its [train] table is not used" in err


def test_a_damaged_csv_is_refused_on_resume(configs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert run_main(_train(configs["train"], out, "--keep-best"))[0] == 0
    good = {n: (out / n).read_bytes() for n in ("metrics.csv", "eval.csv", "validation.csv")}
    for name, data in good.items():
        (out / name).write_bytes(data[: len(data) // 2])
        rc, _, err = run_main(["train", "--resume", str(out), "--no-progress"])
        assert rc == 2 and f"{out / name} was truncated since the checkpoint" in err
        (out / name).write_bytes(data.replace(b"0", b"1", 1))
        rc, _, err = run_main(["train", "--resume", str(out), "--no-progress"])
        assert rc == 2 and f"{out / name} was changed since the checkpoint" in err
        (out / name).write_bytes(data)
    rc, _, err = run_main(["train", "--resume", str(out), "--no-progress"])
    assert rc == 0, err


def test_an_old_checkpoint_without_the_record_still_resumes(configs: dict[str, Path],
                                                            tmp_path: Path) -> None:
    from uavtrack.train import checkpoint as ckpt

    out = tmp_path / "run"
    assert run_main(_train(configs["train"], out))[0] == 0
    for manifest in (out / "checkpoints").glob("ckpt-*.json"):
        state = ckpt.load_checkpoint(manifest)
        assert "csv_files" in state.meta
        meta = {k: v for k, v in state.meta.items() if k != "csv_files"}
        ckpt.save_checkpoint(ckpt.checkpoint_stem(manifest), state.tensors, meta, state.arrays)
    data = bytearray((out / "metrics.csv").read_bytes())
    data[-2] = ord("7") if data[-2] != ord("7") else ord("8")  # the last wall_time digit
    (out / "metrics.csv").write_bytes(bytes(data))
    rc, _, err = run_main(["train", "--resume", str(out), "--no-progress"])
    assert rc == 0, err  # no record: not checked (as before)


def test_library_start_does_not_overwrite_a_users_files(tmp_path: Path) -> None:
    from uavtrack.storage.run_directory import check_fresh_start

    (tmp_path / "policy.json").write_text("{}")
    with pytest.raises(UsageError, match="policy.json was not written by uavtrack"):
        check_fresh_start(tmp_path)


def test_a_lock_symlink_is_refused_and_its_target_untouched(tmp_path: Path) -> None:
    target = tmp_path / "precious.txt"
    target.write_text("mine\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").symlink_to(target)
    with pytest.raises(UsageError, match="cannot lock run directory"), run_lock(run):
        pass
    assert target.read_text() == "mine\n"


def test_export_never_overwrites_the_policy_or_a_foreign_file(tmp_path: Path) -> None:
    import shutil

    from uavtrack.policies.export import export_actor
    from uavtrack.policies.load import load_policy
    from uavtrack.policies.pretrained import folder

    run = tmp_path / "run"
    shutil.copytree(folder("final"), run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert main(["export", str(run), "--out", str(run / "policy")]) == 2
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # byte for byte
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": true}')
    assert main(["export", str(run), "--out", str(tmp_path / "notes")]) == 2
    assert notes.read_text() == '{"mine": true}'
    policy = load_policy(run)
    export_actor(policy, 0, tmp_path / "actor")
    export_actor(policy, 0, tmp_path / "actor")  # the same export again: allowed
    with pytest.raises(UsageError, match="safetensors export of this stem"):
        export_actor(policy, 0, tmp_path / "actor", format="onnx")
