"""Issue 14's smaller defects: --version, evaluating a curriculum, restarting a run stopped before
its first checkpoint, gym.make's max_episode_steps, the matplotlib backend, packaging."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY_RUN_TOML

import uavtrack
from uavtrack import ENV_IDS, UAVTrackingEnv
from uavtrack.agents.guidance import PursuitGuidance
from uavtrack.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = TINY_RUN_TOML


pytestmark = pytest.mark.usefixtures("cli_torch_state")


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _python(code: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, env=env)


# ------------------------------------------------------------------------------ --version
def test_version_prints_the_package_version():
    proc = subprocess.run([sys.executable, "-m", "uavtrack.cli", "--version"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"uavtrack {uavtrack.__version__}"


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


# ------------------------------------------------------------- gym.make(max_episode_steps)
def _fly(env: gym.Env, steps: int) -> tuple[list[np.ndarray], int, bool]:
    """Pursuit guidance for at most ``steps`` steps: (observations, steps flown, truncated)."""
    cfg = env.unwrapped.config
    policy = PursuitGuidance(cfg)
    obs, _ = env.reset(seed=3)
    seen = [obs]
    for t in range(1, steps + 1):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        seen.append(obs)
        if terminated or truncated:
            return seen, t, bool(truncated)
    return seen, steps, False


@pytest.mark.parametrize("task", ["cv", "maneuver"])
def test_gym_make_max_episode_steps_reaches_the_world(task):
    env_id = ENV_IDS[task]
    env = gym.make(env_id, max_episode_steps=450)
    assert env.unwrapped.config.max_steps == 450 and env.spec.max_episode_steps == 450
    seen, flown, truncated = _fly(env, 500)
    assert (flown, truncated) == (450, True)
    # The same world as a plain env with max_steps = 450 and as world 0 of make_vec.
    plain, _, _ = _fly(UAVTrackingEnv(task=task, max_steps=450), 500)
    np.testing.assert_array_equal(np.array(seen), np.array(plain))
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=450)
    assert vec.config.max_steps == 450
    obs, _ = vec.reset(seed=3)
    np.testing.assert_array_equal(obs[0], seen[0])
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", max_episode_steps=450)
    assert [e.unwrapped.config.max_steps for e in sync.envs] == [450, 450]


def test_gym_make_keeps_400_without_max_episode_steps():
    assert gym.make("uavtrack/CV-v0").unwrapped.config.max_steps == 400
    assert gym.make("uavtrack/CV-v0", max_episode_steps=-1).unwrapped.config.max_steps == 400
    env = gym.make("uavtrack/CV-v0", max_episode_steps=30)
    assert env.unwrapped.config.max_steps == 30
    assert _fly(env, 100)[1:] == (30, True)
    # An explicit max_steps wins, as in the vector env.
    env = gym.make("uavtrack/CV-v0", max_episode_steps=30, max_steps=25)
    assert env.unwrapped.config.max_steps == 25


# ------------------------------------------------------------------ the matplotlib backend
@pytest.mark.parametrize("backend", [None, "svg"])
def test_import_and_rgb_render_keep_the_users_backend(backend):
    use = f"matplotlib.use({backend!r})\n" if backend else ""
    proc = _python(
        "import sys\nimport matplotlib\n" + use +
        "before = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "import gymnasium as gym\nimport uavtrack, uavtrack.plots, uavtrack.report\n"
        "env = gym.make('uavtrack/ManeuverObstacles-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\nframe = env.render()\n"
        "assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype.name == 'uint8'\n"
        "assert frame.std() > 0\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "after = dict.__getitem__(matplotlib.rcParams, 'backend')\n"
        "assert after == before, (before, after)\n"
        "print(matplotlib.get_backend())\n")
    assert proc.returncode == 0, proc.stderr
    if backend:
        assert proc.stdout.strip() == backend


# ------------------------------------------------------------------------------ packaging
def test_build_requirements_match_the_license_field():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert isinstance(project["project"]["license"], str)  # an SPDX string: PEP 639
    requires = project["build-system"]["requires"]
    assert "setuptools>=77" in requires, requires  # the first setuptools that reads it
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["uavtrack"]
    assert (ROOT / "src" / "uavtrack" / "py.typed").is_file()
    assert "MIT License" in (ROOT / "LICENSE").read_text()


def test_the_all_extra_is_every_extra_that_installs_beside_the_others():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    features = {name: set(reqs) for name, reqs in extras.items()
                if name not in ("all", "dev", "flight")}
    assert set(features) == {"anim", "onnx", "sb3", "tensorboard", "sweep", "multi", "tune"}
    assert sorted(extras["all"]) == sorted(set().union(*features.values()))
    # flight pins numpy < 2 (PyFlyt 0.29): left out, as it cannot share the main venv
    assert not set(extras["flight"]) & set(extras["all"])
    assert not any(c.startswith("License ::") for c in project["classifiers"])  # PEP 639
    python = [c.rsplit(" ", 1)[-1] for c in project["classifiers"]
              if c.startswith("Programming Language :: Python :: 3.")]
    assert python and all(tuple(map(int, v.split("."))) >= (3, 11) for v in python)
    assert project["requires-python"] == ">=3.11" and project["keywords"]


# ------------------------------------------------------------------------------- pictures
def test_every_mark_of_the_world_picture_has_a_legend_entry():
    from uavtrack.env.render import draw_world, new_figure

    env = UAVTrackingEnv(task="obstacles")
    env.reset(seed=0)
    track = np.array([env.world.uav[0], env.world.uav[0]])
    target = np.array([env.world.target[0], env.world.target[0]])
    _, ax = new_figure()
    draw_world(ax, track, target, env.world.obstacles[0], eligible_distance=20.0)
    _, labels = ax.get_legend_handles_labels()
    assert labels == ["obstacle", "target", "UAV", "start", "target at the end", "D_e = 20 m"]


def test_the_quick_report_says_it_is_not_what_the_targets_measure():
    from uavtrack.experiments.report import _targets_note
    from uavtrack.train.curriculum import load_curriculum, preset_path

    note = _targets_note(load_curriculum(preset_path("quick")))
    assert "not the measurement the targets are for" in note[0]
    assert "40 + 40 + 200 episodes with 2 seed(s)" in note[0]
    assert _targets_note(load_curriculum(preset_path("curriculum"))) == []


def test_sweep_heatmap_numbers_are_black_on_light_cells_and_white_on_dark() -> None:
    from matplotlib.figure import Figure

    from uavtrack.sweep.results import _heatmap

    rows = [{"a": a, "b": b, "return_mean": float(v)}
            for (a, b), v in {(1, 1): 0.0, (2, 1): 1.0, (1, 2): 9.0, (2, 2): 10.0}.items()]
    ax = Figure().subplots()
    _heatmap(ax, rows, ("a", "b"), "return")
    colours = {t.get_text(): t.get_color() for t in ax.texts}
    assert colours == {"0": "white", "1": "white", "9": "black", "10": "black"}
