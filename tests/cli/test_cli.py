"""The command line, in process: train, evaluate, plot, export, and one-line errors (exit 2)."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_RUN_TOML

from uavtrack.cli import main
from uavtrack.evaluation import METRICS, TEST_SEED_OFFSET
from uavtrack.onboard import NumpyActor

PNG = b"\x89PNG\r\n\x1a\n"
TINY = TINY_RUN_TOML


pytestmark = pytest.mark.usefixtures("cli_torch_state")


@pytest.fixture(scope="module")
def tiny_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny.toml"
    path.write_text(TINY)
    return path


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory, tiny_toml):
    run_dir = tmp_path_factory.mktemp("cli") / "run"
    rc, out, err = _main(["train", "--task", "cv", "--episodes", "2", "--seeds", "0,1",
                          "--config", str(tiny_toml), "--out", str(run_dir), "--no-progress"])
    return run_dir, rc, out, err


def _train_args(toml, out, *extra: str) -> list[str]:
    return ["train", "--episodes", "1", "--config", str(toml), "--out", str(out),
            "--no-progress", *extra]


def _one_line_error(err: str, command: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"uavtrack {command}: error: ")
    return lines[0]


# ------------------------------------------------------------------------------- commands
def test_train_writes_a_run(cli_run):
    run_dir, rc, out, err = cli_run
    assert rc == 0, err
    assert f"training 2 x mn-ddpg on 'cv' for 2 episodes -> {run_dir}" in out
    assert f"run directory: {run_dir}" in out and "| return |" in out
    for name in ("config.json", "metrics.csv", "eval.csv", "policy.json", "policy.safetensors",
                 "final_eval.json"):
        assert (run_dir / name).is_file(), name
    config = json.loads((run_dir / "config.json").read_text())
    assert config["task"] == "cv" and config["init"] is None
    assert config["world"]["max_steps"] == 20 and config["world"]["target_motion"] == "cv"
    assert config["learners"][0]["buffer_size"] == 200
    assert config["train"]["eval_interval"] == 25 and config["train"]["seeds"] == [0, 1]
    assert len((run_dir / "metrics.csv").read_text().splitlines()) == 1 + 2 * 2


def test_evaluate_run_prints_json(cli_run, capsys):
    run_dir = cli_run[0]
    assert main(["evaluate", str(run_dir), "--episodes", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["per_agent"]) == set(METRICS)
    assert all(len(v) == 2 for v in result["per_agent"].values())
    assert [row["metric"] for row in result["summary"]] == list(METRICS)
    assert result["test_seeds"] == {"first": TEST_SEED_OFFSET, "count": 3}
    assert result["task_config"]["max_steps"] == 20  # the world the policy was trained in
    final = json.loads((run_dir / "final_eval.json").read_text())  # same 3 test seeds
    assert result["per_agent"]["return"] == pytest.approx([a["return"] for a in final["agents"]])
    # Other seeds: other episodes, for a test set of one's own.
    assert main(["evaluate", str(run_dir), "--episodes", "3", "--json",
                 "--first-seed", "5000000"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert other["test_seeds"] == {"first": 5_000_000, "count": 3}
    assert other["per_agent"]["return"] != result["per_agent"]["return"]


def test_evaluate_counts_contact_not_the_training_margin(tiny_toml, capsys, tmp_path):
    """A policy trained with a collision margin is tested on contact, unless --config asks."""
    margin = tmp_path / "margin.toml"
    margin.write_text(tiny_toml.read_text().replace("max_steps = 20", "max_steps = 60\n"
        "obstacle_along_min = 30.0\nobstacle_along_max = 80.0\ncollision_margin = 20.0"))
    run_dir = tmp_path / "run"
    rc, _, err = _main(_train_args(margin, run_dir, "--task", "obstacles", "--seeds", "0"))
    assert rc == 0, err
    assert json.loads((run_dir / "config.json").read_text())["world"]["collision_margin"] == 20.0
    results = []
    for extra in ([], ["--config", str(margin)]):
        assert main(["evaluate", str(run_dir), "--episodes", "8", "--json", *extra]) == 0
        results.append(json.loads(capsys.readouterr().out))
    contact, with_margin = results
    assert contact["task_config"]["collision_margin"] == 0.0
    assert with_margin["task_config"]["collision_margin"] == 20.0
    assert contact["per_agent"]["collided"][0] < with_margin["per_agent"]["collided"][0]


def test_the_airframe_condition_set_is_the_2d_world_of_the_fixed_wing(capsys):
    """--config airframe: drag braking and the roll-in lag of docs/model.md §9, nothing else."""
    from uavtrack.agents.guidance import PursuitGuidance
    from uavtrack.config import world_config
    from uavtrack.evaluation import evaluate, test_seeds

    assert main(["evaluate", "pursuit", "--task", "obstacles", "--config", "airframe",
                 "--episodes", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    world = world_config("obstacles", brake_max=1.5, actuator_lag=0.4)
    assert result["task_config"] == json.loads(json.dumps(world.to_dict()))
    again = evaluate(PursuitGuidance(world), world, 1, test_seeds(4)).agent_means()
    assert result["per_agent"]["return"] == pytest.approx(again["return"].tolist(), rel=1e-12)


def test_evaluate_pursuit_baseline(capsys, tmp_path):
    assert main(["evaluate", "pursuit", "--task", "cv", "--episodes", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["policy"] == "pursuit guidance"
    assert result["task_config"]["target_motion"] == "cv"
    assert result["per_agent"]["success"] == [1.0]
    assert result["per_agent"]["tracking_ratio"][0] > 0.8
    hard = tmp_path / "hard.toml"
    hard.write_text("[world]\nmax_steps = 30\nnum_obstacles = 5\n")
    assert main(["evaluate", "pursuit", "--config", str(hard), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("pursuit guidance: 1 agent(s) x 2 test episodes")
    assert "| length | 30.000 |" in out


def test_plot_writes_pngs(cli_run, capsys):
    run_dir = cli_run[0]
    assert main(["plot", str(run_dir), "--window", "2"]) == 0
    out = capsys.readouterr().out
    for name in ("learning_curve.png", "eval_curve.png", "episode.png"):
        assert f"wrote {run_dir / name}" in out
        assert (run_dir / name).read_bytes()[:8] == PNG


def test_export_writes_a_numpy_actor(cli_run, capsys, tmp_path):
    out = tmp_path / "deploy" / "a"  # a folder that does not exist yet
    assert main(["export", str(cli_run[0]), "--agent", "1", "--out", str(out)]) == 0
    assert "NumpyActor.load" in capsys.readouterr().out
    actor = NumpyActor.load(out.with_suffix(".json"))
    assert actor.card["source"]["seed"] == 1
    assert actor([[0.0] * 12]).shape == (1, 2)


def test_train_from_init_and_over_an_existing_run_with_force(cli_run, tiny_toml, tmp_path):
    out = tmp_path / "tl"
    rc, _, err = _main(_train_args(tiny_toml, out, "--task", "maneuver", "--seeds", "0,1",
                                   "--init", str(cli_run[0])))
    assert rc == 0, err
    assert json.loads((out / "config.json").read_text())["init"] == str(cli_run[0])
    rc, _, err = _main(_train_args(tiny_toml, out, "--seeds", "3", "--force"))
    assert rc == 0, err
    assert json.loads((out / "config.json").read_text())["train"]["seeds"] == [3]


def test_train_keep_replay_carries_the_init_runs_newest_transitions(cli_run, tmp_path):
    from uavtrack.train import checkpoint as ckpt
    from uavtrack.train.state import TrainingState

    source = TrainingState.load(ckpt.latest_good_checkpoint(cli_run[0] / "checkpoints"))
    assert source.progress.step == 40  # 2 episodes of 20 steps per agent, buffer of 200
    small = tmp_path / "small.toml"
    small.write_text("[world]\nmax_steps = 20\n\n[learner]\nbatch_size = 4\nbuffer_size = 16\n"
                     "learning_starts = 4\n\n[train]\neval_interval = 100\neval_episodes = 1\n"
                     "final_eval_episodes = 1\ncheckpoint_interval = 5\nkeep_checkpoints = 10\n")
    out = tmp_path / "ft"
    rc, _, err = _main(_train_args(small, out, "--seeds", "0,1", "--init", str(cli_run[0]),
                                   "--keep", "replay"))
    assert rc == 0, err
    assert json.loads((out / "config.json").read_text())["keep"] == ["replay"]
    first = TrainingState.load(ckpt.load_checkpoint(out / "checkpoints" / "ckpt-000000005"))
    replay, theirs = first.learner.replay, source.learner.replay
    np.testing.assert_array_equal(replay["pos"], [5, 5])  # 16 carried, then 5 of its own
    np.testing.assert_array_equal(replay["size"], [16, 16])
    for name in ("obs", "action", "reward", "next_obs", "terminated"):  # the newest 11 left
        np.testing.assert_array_equal(replay[name][:, 5:], theirs[name][:, 29:40])
    assert not np.array_equal(replay["obs"][:, :5], theirs["obs"][:, 24:29])  # overwritten
    for argv, says in ((["--keep", "replay"], "--keep replay needs --init RUN"),
                       (["--keep", "replay", "--init", "pretrained:final"], "is a shipped policy")):
        rc, _, err = _main(_train_args(small, tmp_path / "bad", "--seeds", "0,1", *argv))
        assert rc == 2 and says in _one_line_error(err, "train")


def test_train_transfer_actor_starts_a_fresh_critic_under_a_shipped_actor(tiny_toml, tmp_path):
    import torch

    from uavtrack.policies.saved import resolve_policy_path
    from uavtrack.train import checkpoint as ckpt

    warm = tmp_path / "warm.toml"
    warm.write_text(tiny_toml.read_text().replace("[learner]\n", "[learner]\ncritic_warmup = 50\n"))
    seeds = ["--seeds", "0-4"]
    out = tmp_path / "ft"
    rc, _, err = _main(_train_args(warm, out, "--task", "obstacles", *seeds, "--init",
                                   "pretrained:final", "--transfer", "actor"))
    assert rc == 0, err
    config = json.loads((out / "config.json").read_text())
    assert config["transfer"] == ["actor"] and config["learners"][0]["critic_warmup"] == 50
    shipped = ckpt.load_checkpoint(resolve_policy_path("pretrained:final")).tensors
    final = ckpt.load_checkpoint(resolve_policy_path(out)).tensors
    actor = [n for n in shipped if n.startswith("actor.")]
    for name in actor:  # one episode of 20 steps: all within the critic's warm-up
        assert torch.equal(final[name], shipped[name]), name
        assert torch.equal(final["actor_target." + name[6:]], shipped[name]), name
    for argv, says in (
            (["--init", "pretrained:final"], "--transfer actor"),
            (["--transfer", "actor"], "--transfer actor needs --init"),
            (["--init", "pretrained:final", "--transfer", "log_std"],
             "mn-ddpg learner's networks")):
        rc, _, err = _main(_train_args(warm, tmp_path / "bad", "--task", "obstacles", *seeds,
                                       *argv))
        assert rc == 2 and says in _one_line_error(err, "train")
    with pytest.raises(SystemExit) as caught:  # argparse's own exit
        _main(_train_args(warm, tmp_path / "bad", "--transfer", "actor,wings"))
    assert caught.value.code == 2


def test_keep_best_from_the_command_line(cli_run, tiny_toml, tmp_path):
    assert json.loads((cli_run[0] / "config.json").read_text())["train"]["keep_best"] is False
    out = tmp_path / "kb"
    rc, _, err = _main(_train_args(tiny_toml, out, "--keep-best"))
    assert rc == 0, err
    assert json.loads((out / "config.json").read_text())["train"]["keep_best"] is True
    assert json.loads((out / "final_eval.json").read_text())["policy"] == "best on validation"


def test_resume_finishes_a_run(cli_run, tmp_path):
    run_dir = tmp_path / "r"
    shutil.copytree(cli_run[0], run_dir)
    for name in ("policy.json", "policy.safetensors", "final_eval.json"):
        (run_dir / name).unlink()
    rc, out, err = _main(["train", "--resume", str(run_dir), "--no-progress"])
    assert rc == 0, err
    assert (run_dir / "policy.safetensors").read_bytes() == (
        cli_run[0] / "policy.safetensors").read_bytes()
    assert (run_dir / "metrics.csv").read_text() == (cli_run[0] / "metrics.csv").read_text()


def test_help_runs_as_a_module():
    proc = subprocess.run([sys.executable, "-m", "uavtrack.cli", "--help"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    for command in ("train", "evaluate", "plot", "curriculum", "reproduce", "export"):
        assert command in proc.stdout


# ---------------------------------------------------------------------------------- errors
@pytest.mark.parametrize(("argv", "message"), [
    (["train", "--episodes", "0"], "argument --episodes: expected a positive integer, got '0'"),
    (["train", "--seeds", "a,b"], "argument --seeds: expected non-negative seeds"),
    (["train", "--task", "nope"], "argument --task: invalid choice: 'nope'"),
    (["train", "--config", "no/such/file.toml"], "file 'no/such/file.toml' does not exist"),
    (["evaluate", "no/such/run"], "'no/such/run' does not exist"),
])
def test_bad_arguments_exit_2_without_traceback(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert message in err.strip().splitlines()[-1]


def test_unknown_keys_in_the_config_file(tiny_toml, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("[learner]\n", "[learner]\nbogus_rate = 3\n"))
    rc, _, err = _main(_train_args(bad, tmp_path / "o"))
    assert rc == 2
    line = _one_line_error(err, "train")
    assert "unknown keys ['bogus_rate'] for LearnerConfig" in line and str(bad) in line
    bad.write_text(TINY + "\n[trainer]\nx = 1\n")
    rc, _, err = _main(_train_args(bad, tmp_path / "o"))
    assert rc == 2 and "unknown tables ['trainer']" in _one_line_error(err, "train")
    bad.write_text(TINY.replace("[world]\n", "[world]\nmax_stepz = 3\n"))
    rc, _, err = _main(_train_args(bad, tmp_path / "o"))
    assert rc == 2 and "unknown keys ['max_stepz']" in _one_line_error(err, "train")
    bad.write_text(TINY.replace("eval_episodes = 2", "eval_episodes = 0"))
    rc, _, err = _main(_train_args(bad, tmp_path / "o"))
    assert rc == 2 and "TrainSettings.eval_episodes must be a positive" in _one_line_error(
        err, "train")
    assert not (tmp_path / "o").exists()  # nothing was started


def test_out_holding_a_run_needs_force(cli_run, tiny_toml):
    before = (cli_run[0] / "metrics.csv").read_bytes()
    rc, _, err = _main(_train_args(tiny_toml, cli_run[0]))
    assert rc == 2
    assert "already holds files" in _one_line_error(err, "train")
    assert (cli_run[0] / "metrics.csv").read_bytes() == before


def test_corrupted_init_checkpoint_names_the_file(cli_run, tiny_toml, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(cli_run[0], broken)
    weights = broken / "policy.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    rc, _, err = _main(_train_args(tiny_toml, tmp_path / "o", "--seeds", "0,1",
                                   "--init", str(broken)))
    assert rc == 2
    line = _one_line_error(err, "train")
    assert str(weights) in line and "truncated" in line


def test_init_from_a_shipped_policy_says_it_holds_the_actor_only(tiny_toml, tmp_path, capsys):
    rc, _, err = _main(_train_args(tiny_toml, tmp_path / "o", "--task", "obstacles", "--seeds",
                                   "0-4", "--init", "pretrained:final"))
    assert rc == 2
    line = _one_line_error(err, "train")
    assert "lacks ['actor_target', 'critic', 'critic_target']" in line
    assert "a shipped policy holds the actor only" in line
    with pytest.raises(SystemExit) as caught:  # argparse's own exit
        main(_train_args(tiny_toml, tmp_path / "p", "--init", "pursuit"))
    assert caught.value.code == 2
    assert "'pursuit' is a guidance law" in _one_line_error(capsys.readouterr().err, "train")


def test_resume_of_a_directory_that_is_no_run(tmp_path):
    rc, _, err = _main(["train", "--resume", str(tmp_path)])
    assert rc == 2 and "is not a run directory" in _one_line_error(err, "train")


def test_curriculum_force_redoes_finished_stages_and_resume_skips_them(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text('seeds = [0]\neval_episodes = 2\n[world]\nmax_steps = 15\n'
                      '[learner]\nbatch_size = 16\nbuffer_size = 100\nlearning_starts = 5\n'
                      '[train]\neval_interval = 100\neval_episodes = 1\n'
                      '[[stage]]\nname = "only"\ntask = "cv"\nepisodes = 1\n')
    out = tmp_path / "cur"
    argv = ["curriculum", "--config", str(config), "--out", str(out), "--no-progress"]
    rc, text, err = _main(argv)
    assert rc == 0, err
    assert text.startswith("[only] task cv, mn-ddpg, 1 episodes x 1 seeds\n")
    assert f"wrote {out / 'report.md'}" in text and (out / "only" / "policy.json").is_file()
    rc, _, err = _main(argv)
    assert rc == 2 and "already holds files" in _one_line_error(err, "curriculum")
    rc, text, err = _main(argv + ["--seeds", "4", "--force"])  # a new run, not the old stages
    assert rc == 0, err
    assert "finished earlier" not in text
    assert json.loads((out / "only" / "config.json").read_text())["train"]["seeds"] == [4]
    rc, text, err = _main(["curriculum", "--resume", str(out), "--no-progress"])
    assert rc == 0, err
    assert text.startswith("[only] finished earlier: skipped\n")


def test_bad_device_is_refused_before_any_work(tiny_toml, tmp_path):
    rc, _, err = _main(_train_args(tiny_toml, tmp_path / "o", "--device", "bogus"))
    assert rc == 2 and "device 'bogus' is not a torch device" in _one_line_error(err, "train")
    assert not (tmp_path / "o").exists()


def test_export_agent_out_of_range(cli_run, tmp_path):
    rc, _, err = _main(["export", str(cli_run[0]), "--agent", "2", "--out", str(tmp_path / "a")])
    assert rc == 2
    assert "--agent must be in 0..1" in _one_line_error(err, "export")
    assert not (tmp_path / "a.json").exists()
