"""Live metrics for TensorBoard: event files read back with TensorBoard's own reader."""

from __future__ import annotations

import builtins
import contextlib
import io
import json
import os

import numpy as np
import pytest
import torch
from _runs import csv_column, f32, scalars

from uavtrack.agents import LearnerConfig
from uavtrack.agents.noise import make_noise, make_rngs
from uavtrack.cli import main
from uavtrack.config import world_config
from uavtrack.errors import ConfigError
from uavtrack.rollout import METRICS
from uavtrack.storage.files import read_csv
from uavtrack.train.off_policy import OffPolicyLoop
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.tensorboard import noise_scale, run_names
from uavtrack.train.trainer import Trainer, train

event_accumulator = pytest.importorskip(
    "tensorboard.backend.event_processing.event_accumulator")
event_multiplexer = pytest.importorskip("tensorboard.backend.event_processing.event_multiplexer")

SMALL = dict(batch_size=16, buffer_size=400, learning_starts=20)
WORLD = world_config("cv", max_steps=25)
LEARNER = LearnerConfig(algo="mn-ddpg", **SMALL)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def settings(**kw) -> TrainSettings:
    base = dict(episodes=3, seeds=(0, 1), eval_interval=30, eval_episodes=2,
                final_eval_episodes=5, checkpoint_interval=10_000, progress=False)
    return TrainSettings(**{**base, **kw})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same K=2 run with and without TensorBoard logging."""
    d = tmp_path_factory.mktemp("tb")
    return (train(d / "on", WORLD, LEARNER, settings(tensorboard=True)),
            train(d / "off", WORLD, LEARNER, settings()))


def test_event_files_hold_the_runs_metrics(runs):
    on = runs[0].run_dir
    names = run_names(["mn-ddpg", "mn-ddpg"], [0, 1])
    assert sorted(p.name for p in (on / "tensorboard").iterdir()) == sorted(names)
    for agent, name in enumerate(names):
        tags = scalars(on, name)
        expected = ({f"train/{m}" for m in METRICS} | {"train/noise_scale", "loss/critic",
                                                        "loss/actor"}
                    | {f"eval/{m}" for m in METRICS} | {f"final_eval/{m}" for m in METRICS})
        assert expected <= set(tags), expected - set(tags)
        assert not any(t.startswith("validation/") for t in tags)  # keep_best is off
        # one point per finished episode, at its env step, the value of metrics.csv
        metrics = on / "metrics.csv"
        for m in ("return", "success", "tracking_ratio", "collided", "length"):
            assert tags[f"train/{m}"] == f32(csv_column(metrics, agent, m)), m
        assert [v for _, v in tags["train/return"]] == [
            float(np.float32(r)) for r in runs[0].returns[agent]]
        evals = on / "eval.csv"
        assert tags["eval/return"] == f32(csv_column(evals, agent, "eval_return"))
        assert tags["eval/tracking_ratio"] == f32(csv_column(evals, agent, "eval_tracking_ratio"))
        final = json.loads((on / "final_eval.json").read_text())["agents"][agent]
        assert tags["final_eval/return"][0][1] == pytest.approx(final["return"], rel=1e-6)
        # losses: finite means of the gradient steps; MN-DDPG's Gaussian std decays per episode
        assert all(np.isfinite(v) for _, v in tags["loss/critic"] + tags["loss/actor"])
        noise = [v for _, v in tags["train/noise_scale"]]
        assert noise[0] == pytest.approx(np.sqrt(LEARNER.gauss_sigma0_sq), rel=1e-6)
        assert noise == sorted(noise, reverse=True) and noise[-1] < noise[0]


def test_logging_changes_no_result(runs):
    on, off = (r.run_dir for r in runs)
    assert not (off / "tensorboard").exists()
    np.testing.assert_array_equal(runs[0].returns, runs[1].returns)
    for f in ("eval.csv", "policy.safetensors"):
        assert (on / f).read_bytes() == (off / f).read_bytes(), f
    header, rows_on = read_csv(on / "metrics.csv")
    _, rows_off = read_csv(off / "metrics.csv")
    wall = header.index("wall_time")
    assert [r[:wall] for r in rows_on] == [r[:wall] for r in rows_off]
    config_on, config_off = (json.loads((d / "config.json").read_text()) for d in (on, off))
    assert config_off["train"]["tensorboard"] is False
    config_on["train"]["tensorboard"] = False
    assert config_on == config_off


def test_keep_best_logs_validation_scores(tmp_path):
    d = tmp_path / "best"
    train(d, WORLD, LEARNER, settings(seeds=(0,), keep_best=True, validation_episodes=3,
                                      tensorboard=True))
    tags = scalars(d, run_names(["mn-ddpg"], [0])[0])
    assert tags["validation/tracking_ratio"] == f32(
        csv_column(d / "validation.csv", 0, "validation_tracking_ratio"))
    assert len(tags["validation/score"]) == len(tags["validation/return"]) > 0


def test_resumed_run_shows_each_episode_once(runs, monkeypatch, tmp_path):
    original = OffPolicyLoop._iteration

    def crash_at_60(self):
        if self.run.step == 59:  # killed: the episodes after the checkpoint at 37 are done again
            raise RuntimeError("killed")
        return original(self)

    s = settings(tensorboard=True, checkpoint_interval=37)
    monkeypatch.setattr(OffPolicyLoop, "_iteration", crash_at_60)
    with pytest.raises(RuntimeError):
        train(tmp_path / "r", WORLD, LEARNER, s)
    monkeypatch.setattr(OffPolicyLoop, "_iteration", original)
    logged = scalars(tmp_path / "r", run_names(["mn-ddpg"], [0])[0])["train/return"]
    assert max(step for step, _ in logged) > 37  # there is something to hide
    resumed = train(tmp_path / "r", WORLD, LEARNER, s, resume=True)
    np.testing.assert_array_equal(resumed.returns, runs[0].returns)
    for name in run_names(["mn-ddpg", "mn-ddpg"], [0, 1]):
        again, first = scalars(tmp_path / "r", name), scalars(runs[0].run_dir, name)
        for tag in ("train/return", "eval/return", "final_eval/return", "rollout/ep_rew_mean",
                    "rollout/ep_len_mean"):  # the SB3 window refilled from metrics.csv
            assert again[tag] == first[tag], tag


def test_fresh_run_removes_an_earlier_runs_events(runs, tmp_path):
    d = tmp_path / "r"
    train(d, WORLD, LEARNER, settings(seeds=(5,), episodes=1, tensorboard=True))
    train(d, WORLD, LEARNER, settings(seeds=(0, 1)))
    assert not (d / "tensorboard").exists()


def test_sb3_names_fps_config_text_and_hparams(monkeypatch, tmp_path):
    from tensorboard.plugins.hparams import plugin_data_pb2

    from uavtrack.train import tensorboard as tb

    monkeypatch.setattr(tb, "SB3_WINDOW", 2)  # SB3's 100, shortened to be seen in 4 episodes
    d = tmp_path / "r"
    train(d, WORLD, LEARNER, settings(episodes=4, seeds=(3, 4), tensorboard=True))
    config = json.loads((d / "config.json").read_text())
    final = json.loads((d / "final_eval.json").read_text())["agents"]
    for agent, name in enumerate(run_names(["mn-ddpg", "mn-ddpg"], [3, 4])):
        tags = scalars(d, name)
        for tag, column in (("rollout/ep_rew_mean", "return"), ("rollout/ep_len_mean", "length")):
            rows = csv_column(d / "metrics.csv", agent, column)
            assert len(rows) == 4
            expected = [(step, float(np.mean([v for _, v in rows[max(0, j - 1):j + 1]])))
                        for j, (step, _) in enumerate(rows)]
            assert tags[tag] == f32(expected), tag
        (step, fps), = tags["time/fps"]  # a run shorter than LOSS_INTERVAL: at its end only
        header, rows = read_csv(d / "metrics.csv")
        last = rows[-1]  # the loop ended with the last episode
        assert step == int(last[header.index("env_step")])
        assert fps == pytest.approx(step / float(last[header.index("wall_time")]), rel=0.05)

        acc = event_accumulator.EventAccumulator(str(d / "tensorboard" / name))
        acc.Reload()
        (text,) = acc.Tensors("config/text_summary")
        shown = text.tensor_proto.string_val[0].decode()
        assert text.step == 0 and json.loads(shown) == config  # four-space indented JSON

        content = acc.PluginTagToContent("hparams")
        parsed = {tag: plugin_data_pb2.HParamsPluginData.FromString(c)
                  for tag, c in content.items()}
        experiment = parsed["_hparams_/experiment"].experiment
        assert {m.name.tag for m in experiment.metric_infos} == {f"final_eval/{m}"
                                                                   for m in METRICS}
        hp = parsed["_hparams_/session_start_info"].session_start_info.hparams
        assert hp["seed"].number_value == [3, 4][agent]
        assert hp["learner/algo"].string_value == "mn-ddpg"
        assert hp["learner/hidden"].string_value == "[64, 64]"
        assert hp["train/episodes"].number_value == 4
        assert hp["learner/gamma"].number_value == pytest.approx(LEARNER.gamma)
        assert tags["final_eval/return"][-1][1] == pytest.approx(final[agent]["return"],
                                                                 rel=1e-6)


def test_noise_scale_is_the_gaussian_std_else_the_ou_sigma():
    rngs = make_rngs([0, 1])
    mixed = make_noise("mixed", 2, 2, rngs, ou_sigma=0.3, sigma0_sq=np.array([0.25, 0.0]),
                       delta=0.0)
    np.testing.assert_allclose(noise_scale(mixed), [0.5, 0.3])
    np.testing.assert_allclose(noise_scale(make_noise("ou", 2, 2, rngs, ou_sigma=0.2)), 0.2)
    np.testing.assert_allclose(noise_scale(make_noise("gaussian", 2, 2, rngs, sigma0_sq=0.04)),
                               0.2)
    np.testing.assert_array_equal(noise_scale(make_noise("none", 2, 2, rngs)), 0.0)


@pytest.fixture
def no_tensorboard(monkeypatch):
    """As if the tensorboard package were not installed."""
    real_import = builtins.__import__

    def without(name, *args, **kwargs):
        if name.startswith(("torch.utils.tensorboard", "tensorboard")):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without)


@pytest.mark.usefixtures("no_tensorboard")
def test_without_tensorboard_installed_a_one_line_error(tmp_path):
    with pytest.raises(ConfigError, match="pip install tensorboard") as e:
        Trainer(tmp_path / "r", RunSpec.of(WORLD, LEARNER, settings(tensorboard=True)))
    assert "\n" not in str(e.value)
    assert not (tmp_path / "r").exists()  # nothing was started


# ---------------------------------------------------------------------------- command line
TINY = """\
[world]
max_steps = 15
[learner]
batch_size = 16
buffer_size = 100
learning_starts = 5
[train]
eval_interval = 20
eval_episodes = 1
"""


@pytest.fixture
def cli():
    """``uavtrack`` in process; it switches oneDNN off and flushes denormals: put both back."""
    mkldnn = torch.backends.mkldnn.enabled

    def run(*argv: str) -> tuple[int, str]:
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            rc = main(list(argv))
        return rc, err.getvalue()

    yield run
    torch.backends.mkldnn.enabled = mkldnn
    torch.set_flush_denormal(False)


def test_train_flag_and_train_key(cli, tmp_path):
    toml = tmp_path / "t.toml"
    toml.write_text(TINY + "final_eval_episodes = 2\n")
    rc, err = cli("train", "--episodes", "2", "--config", str(toml), "--out",
                  str(tmp_path / "a"), "--no-progress", "--tensorboard")
    assert rc == 0, err
    assert json.loads((tmp_path / "a" / "config.json").read_text())["train"]["tensorboard"]
    assert len(scalars(tmp_path / "a", "mn-ddpg-seed0")["train/return"]) == 2
    toml.write_text(toml.read_text() + "tensorboard = true\n")
    rc, err = cli("train", "--episodes", "1", "--config", str(toml), "--out",
                  str(tmp_path / "b"), "--no-progress")
    assert rc == 0, err
    assert len(scalars(tmp_path / "b", "mn-ddpg-seed0")["train/return"]) == 1


def test_curriculum_logs_one_run_per_stage(cli, tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("seeds = [0]\neval_episodes = 2\n" + TINY
                      + '[[stage]]\nname = "s1"\ntask = "cv"\nepisodes = 1\n'
                      '[[stage]]\nname = "s2"\ntask = "maneuver"\nepisodes = 1\n'
                      'init_from = "s1"\n')
    out = tmp_path / "cur"
    rc, err = cli("curriculum", "--config", str(config), "--out", str(out), "--no-progress",
                  "--tensorboard")
    assert rc == 0, err
    runs = event_multiplexer.EventMultiplexer().AddRunsFromDirectory(str(out))
    runs.Reload()
    assert sorted(runs.Runs()) == [os.path.join(s, "tensorboard", "mn-ddpg-seed0")
                                   for s in ("s1", "s2")]
    for run in runs.Runs():
        assert len(runs.Scalars(run, "train/return")) == 1
    saved = json.loads((out / "curriculum.json").read_text())
    assert saved["source"]["train"]["tensorboard"] is True  # --resume logs on


@pytest.mark.usefixtures("no_tensorboard")
def test_flag_without_tensorboard_installed_is_refused_before_any_work(cli, tmp_path):
    rc, err = cli("curriculum", "--preset", "quick", "--out", str(tmp_path / "c"),
                  "--no-progress", "--tensorboard")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "pip install tensorboard" in err
    assert not (tmp_path / "c").exists()
    rc, err = cli("train", "--episodes", "1", "--out", str(tmp_path / "t"), "--no-progress",
                  "--tensorboard")
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "pip install tensorboard" in err
    assert not (tmp_path / "t").exists()
