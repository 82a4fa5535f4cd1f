"""PPO (agents/ppo.py, train/on_policy.py) against Stable-Baselines3 and by hand.

Tolerances: GAE is the same float32 arithmetic in the same order as SB3's, so advantages and
returns are equal exactly. The losses and gradients are float32 sums over the same minibatch in
another order (our minibatch is a permutation of SB3's), so they agree to float32 rounding:
rtol 1e-5 on the losses and on the clipped gradients. The running statistics are float64 and
agree to 1e-12.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

import uavtrack
from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.ppo import PPO_PARTS, PPOLearner, Rollout, RunningMeanStd, gae
from uavtrack.config import world_config
from uavtrack.env.vector_env import UAVTrackingVectorEnv
from uavtrack.errors import CheckpointError, ConfigError, CurriculumError
from uavtrack.policies.export import export_actor
from uavtrack.policies.load import load_policy
from uavtrack.storage.files import read_csv
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.curriculum import parse_curriculum
from uavtrack.train.on_policy import PPOTrainer, world_seeds
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.trainer import train, trainer_class

pytestmark = pytest.mark.usefixtures("one_torch_thread")

T, N = 6, 4  # rollout steps, worlds
OBS = 12


def _random_rollout(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    rewards = rng.normal(size=(T, N)).astype(np.float32)
    values = rng.normal(size=(T, N)).astype(np.float32)
    dones = rng.random((T, N)) < 0.25
    last_values = rng.normal(size=N).astype(np.float32)
    return rewards, values, dones, last_values


def _sb3_buffer(gamma: float, lam: float):
    from stable_baselines3.common.buffers import RolloutBuffer

    space = gym.spaces.Box(-np.inf, np.inf, (OBS,), np.float32)
    return RolloutBuffer(T, space, gym.spaces.Box(-1, 1, (2,), np.float32), device="cpu",
                         gae_lambda=lam, gamma=gamma, n_envs=N)


@pytest.mark.parametrize("gamma, lam", [(0.99, 0.95), (0.9, 1.0), (0.95, 0.0)])
def test_advantages_and_returns_equal_sb3s(gamma, lam):
    pytest.importorskip("stable_baselines3")
    rewards, values, dones, last_values = _random_rollout(np.random.default_rng(1))
    buf = _sb3_buffer(gamma, lam)
    buf.rewards[:], buf.values[:] = rewards, values
    buf.episode_starts[1:] = dones[:-1]  # SB3 marks the step after an end
    buf.compute_returns_and_advantage(torch.from_numpy(last_values), dones[-1])
    ours = gae(rewards, values, dones, last_values, np.full(N, gamma), np.full(N, lam))
    np.testing.assert_array_equal(ours[0], buf.advantages)
    np.testing.assert_array_equal(ours[1], buf.returns)


def test_gae_by_hand_one_world():
    """Two steps, then the episode ends, then one more: A_t by the textbook recursion."""
    r = np.array([[1.0], [2.0], [3.0]], np.float32)
    v = np.array([[0.5], [0.25], [1.0]], np.float32)
    d = np.array([[False], [True], [False]])
    g, lam, last = 0.9, 0.8, 2.0
    adv, ret = gae(r, v, d, np.array([last], np.float32), np.array([g]), np.array([lam]))
    a2 = 3.0 + g * last - 1.0
    a1 = 2.0 - 0.25  # the episode ended: no bootstrap, no carry
    a0 = (1.0 + g * 0.25 - 0.5) + g * lam * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(ret[:, 0], adv[:, 0] + v[:, 0], rtol=1e-6)


def test_running_mean_std_equals_sb3s():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RMS

    rng = np.random.default_rng(2)
    ours, theirs = RunningMeanStd(2, 3), [SB3RMS(shape=(3,)) for _ in range(2)]
    for step in range(5):
        x = (rng.normal(size=(2, 7, 3)) * [1.0, 5.0, 0.1] + [0.0, 3.0, -1.0]).astype(np.float32)
        mask = np.array([True, step % 2 == 0])  # agent 1 skips some updates
        ours.update(x, mask)
        for k in np.flatnonzero(mask):
            theirs[k].update(x[k])
    for k in range(2):
        np.testing.assert_allclose(ours.mean[k], theirs[k].mean, rtol=1e-12)
        np.testing.assert_allclose(ours.var[k], theirs[k].var, rtol=1e-12)
        assert ours.count[k] == pytest.approx(theirs[k].count, rel=1e-15)


# ------------------------------------------------------------------ losses and gradients vs SB3
PPO_TEST = dict(n_worlds=N, n_steps=T, n_epochs=1, minibatch_size=T * N, clip_range_vf=0.2,
                ent_coef=0.01)


def _copy_into_sb3(learner: PPOLearner, policy) -> None:
    """Our agent 0's networks into an SB3 ActorCriticPolicy (ReLU, pi/vf [64, 64]); its action
    net becomes Linear + Tanh, our mean's squashing."""
    state = learner.state_dict()

    def linear(name: str, layer: nn.Linear) -> None:
        layer.weight.data.copy_(state[f"{name}.weight"][0].T)
        layer.bias.data.copy_(state[f"{name}.bias"][0, 0])

    ext = policy.mlp_extractor
    for net, modules in (("actor", ext.policy_net), ("critic", ext.value_net)):
        linear(f"{net}.l0", modules[0])
        linear(f"{net}.l1", modules[2])
    linear("actor.l2", policy.action_net)
    linear("critic.l2", policy.value_net)
    policy.action_net = nn.Sequential(policy.action_net, nn.Tanh())
    policy.log_std.data.copy_(state["log_std"][0])


def _sb3_grads(policy) -> torch.Tensor:
    """SB3's gradients in our flat layout: actor layers, value layers, log-std."""
    ext = policy.mlp_extractor
    layers = [ext.policy_net[0], ext.policy_net[2], policy.action_net[0],
              ext.value_net[0], ext.value_net[2], policy.value_net]
    parts = []
    for layer in layers:
        parts += [layer.weight.grad.T.reshape(-1), layer.bias.grad]
    return torch.cat(parts + [policy.log_std.grad])


def test_losses_and_gradients_equal_sb3s():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    uavtrack.register_envs()
    cfg = LearnerConfig(algo="ppo", **PPO_TEST)
    learner = PPOLearner(OBS, 2, cfg, [0])
    rng = np.random.default_rng(3)
    roll = Rollout.empty(T, N, OBS, 2)
    for t in range(T):  # a rollout on normalised-looking observations
        obs = rng.normal(size=(N, OBS)).astype(np.float32)
        acting = learner.act(obs)
        roll.obs[t], roll.actions[t] = acting.obs, acting.sample
        roll.log_probs[t], roll.values[t] = acting.log_prob, acting.value
    roll.rewards[:] = rng.normal(size=(T, N))
    roll.dones[:] = rng.random((T, N)) < 0.2
    last_obs = rng.normal(size=(N, OBS)).astype(np.float32)
    with torch.no_grad():  # the policy moved since the rollout: ratios, clipping, value clipping
        learner.flat.add_(torch.from_numpy(rng.normal(scale=0.05, size=learner.flat.shape)))

    model = PPO("MlpPolicy", make_vec_env("uavtrack/CV-v0", n_envs=N, seed=0), n_steps=T,
                batch_size=T * N, n_epochs=1, clip_range=0.2, clip_range_vf=0.2, ent_coef=0.01,
                vf_coef=0.5, max_grad_norm=0.5, gamma=0.99, gae_lambda=0.95, device="cpu",
                seed=0, policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
                                           activation_fn=nn.ReLU, ortho_init=False))
    model.set_logger(configure(None, []))
    _copy_into_sb3(learner, model.policy)
    buf = model.rollout_buffer
    buf.observations[:], buf.actions[:] = roll.obs, roll.actions
    buf.rewards[:], buf.values[:], buf.log_probs[:] = roll.rewards, roll.values, roll.log_probs
    buf.episode_starts[1:] = roll.dones[:-1]
    last_values = learner.values(last_obs)
    buf.compute_returns_and_advantage(torch.from_numpy(last_values), roll.dones[-1])
    buf.full, buf.pos = True, T
    sb3_advantages = buf.advantages.copy()  # train() flattens the buffer in place
    model.train()
    logged = model.logger.name_to_value

    adv, ret = learner.advantages(roll, last_obs)
    np.testing.assert_array_equal(adv, sb3_advantages)
    ours = learner.update(roll, adv, ret, np.array([True]))
    for name, key in (("policy_loss", "policy_gradient_loss"), ("value_loss", "value_loss"),
                      ("entropy_loss", "entropy_loss"), ("approx_kl", "approx_kl"),
                      ("clip_fraction", "clip_fraction"), ("loss", "loss")):
        expected = pytest.approx(logged[f"train/{key}"], rel=1e-5, abs=1e-7)
        assert getattr(ours, name)[0] == expected, name
    assert 0 < ours.clip_fraction[0] < 1  # the clipped branch was really taken
    assert learner.optim.grad is not None
    torch.testing.assert_close(learner.optim.grad[0], _sb3_grads(model.policy), rtol=1e-5,
                               atol=1e-7)


# ------------------------------------------------------------------ the loop
WORLD = world_config("cv", max_steps=10)
SMALL = dict(n_worlds=4, n_steps=8, n_epochs=2, minibatch_size=16)


def settings(**kw) -> TrainSettings:
    base = dict(episodes=12, seeds=(0, 1), eval_interval=64, eval_episodes=2,
                final_eval_episodes=3, checkpoint_interval=32, keep_checkpoints=100,
                progress=False)
    return TrainSettings(**{**base, **kw})


def test_truncation_is_bootstrapped_from_the_final_observation(tmp_path):
    """Replay one rollout in a twin env: rewards gain gamma V(final obs) exactly where an
    episode hit the time limit, and nothing where it terminated or went on."""
    cfg = LearnerConfig(algo="ppo", normalize_obs=False, **{**SMALL, "n_steps": 16})
    trainer = PPOTrainer(tmp_path / "run", RunSpec.of(WORLD, cfg, settings(seeds=(5,))))
    trainer.start()
    twin = UAVTrackingVectorEnv(4, config=WORLD, autoreset_mode="SameStep")
    twin.reset(seed=world_seeds(5, 4))
    acting = copy.deepcopy(trainer.learner)  # the weights of the rollout (it ends in an update)
    trainer.loop.advance(_NoBar(), 0.0)
    buf, gamma = trainer.loop.rollout, np.float32(0.99)
    truncated = 0
    for t in range(16):
        _, reward, term, trunc, info = twin.step(np.clip(buf.actions[t], -1, 1))
        expected = reward.astype(np.float32)
        if trunc.any():
            last = [o if o is not None else np.zeros(OBS) for o in info["final_obs"]]
            final = acting.values(np.stack(last).astype(np.float32))
            expected[trunc] += gamma * final[trunc]
        np.testing.assert_array_equal(buf.rewards[t], expected)
        np.testing.assert_array_equal(buf.dones[t], term | trunc)
        truncated += trunc.sum()
    assert truncated >= 4  # every world hit the 10-step limit at least once


class _NoBar:
    def update(self, n: int) -> None: ...
    def set_postfix_str(self, s: str, refresh: bool = False) -> None: ...


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished K=2 PPO run with keep_best, every checkpoint kept."""
    cfg = LearnerConfig(algo="ppo", **SMALL)
    out = tmp_path_factory.mktemp("ppo") / "run"
    return train(out, WORLD, cfg, settings(keep_best=True, validation_episodes=3))


@pytest.fixture(scope="module")
def last_run(tmp_path_factory):
    """A finished K=2 PPO run whose policy is its last weights (trained statistics; a kept
    step-0 snapshot of ``run`` would hold the initial ones)."""
    out = tmp_path_factory.mktemp("ppo") / "last"
    return train(out, WORLD, LearnerConfig(algo="ppo", **SMALL), settings())


def _rows(path: Path) -> list[list[str]]:
    header, rows = read_csv(path)
    keep = [i for i, n in enumerate(header) if n != "wall_time"]
    return [[r[i] for i in keep] for r in rows]


def test_run_directory_holds_the_usual_files(run):
    d = run.run_dir
    config = json.loads((d / "config.json").read_text())
    assert [c["algo"] for c in config["learners"]] == ["ppo", "ppo"]
    header, rows = read_csv(d / "metrics.csv")
    col = {n: header.index(n) for n in header}
    pairs = sorted((int(r[col["agent"]]), int(r[col["episode"]])) for r in rows)
    assert pairs == [(k, e) for k in range(2) for e in range(12)]
    steps = [int(r[col["env_step"]]) for r in rows]
    assert all(s % 4 == 0 for s in steps)  # 4 transitions per agent per batched step
    assert all(1 <= int(r[col["length"]]) <= 10 for r in rows)
    final = json.loads((d / "final_eval.json").read_text())
    assert final["policy"] == "best on validation" and len(final["agents"]) == 2
    assert read_csv(d / "validation.csv")[1] and read_csv(d / "eval.csv")[1]
    assert np.isfinite(run.returns).all()


def test_same_seed_same_numbers_and_resume_continues_bit_for_bit(run, tmp_path):
    cfg = LearnerConfig(algo="ppo", **SMALL)
    again = train(tmp_path / "again", WORLD, cfg, settings(keep_best=True, validation_episodes=3))
    assert _rows(again.run_dir / "metrics.csv") == _rows(run.run_dir / "metrics.csv")
    # Resume from a middle checkpoint of a copy of the run: the same rows and policy bytes.
    copy = tmp_path / "copy"
    shutil.copytree(run.run_dir, copy)
    manifests = sorted((copy / "checkpoints").glob("ckpt-*.json"))
    assert len(manifests) >= 3
    for late in manifests[len(manifests) // 2:]:
        stem = ckpt.checkpoint_stem(late)
        for suffix in (".json", ".safetensors", ".state.safetensors"):
            stem.with_name(stem.name + suffix).unlink()
    for name in ("policy.json", "policy.safetensors", "final_eval.json"):
        (copy / name).unlink()
    train(copy, WORLD, cfg, settings(keep_best=True, validation_episodes=3), resume=True)
    for name in ("metrics.csv", "eval.csv", "validation.csv"):
        assert _rows(copy / name) == _rows(run.run_dir / name), name
    assert (copy / "policy.safetensors").read_bytes() == (
        run.run_dir / "policy.safetensors").read_bytes()


def test_an_agent_in_a_batch_follows_its_solo_run(run, tmp_path):
    """Agent 1 of the K=2 run, trained alone: the same episodes, bit for bit (its worlds,
    streams, statistics and gradients are its own; EnsembleMLP keeps the arithmetic of a lone
    member that of a member in a batch)."""
    cfg = LearnerConfig(algo="ppo", **SMALL)
    solo = train(tmp_path / "solo", WORLD, cfg,
                 settings(seeds=(1,), keep_best=True, validation_episodes=3))

    def agent_rows(path: Path, seed: int) -> list[list[str]]:
        header, rows = read_csv(path)
        keep = [i for i, n in enumerate(header) if n not in ("agent", "wall_time")]
        return [[r[i] for i in keep] for r in rows if int(r[header.index("seed")]) == seed]

    assert agent_rows(solo.run_dir / "metrics.csv", 1) == agent_rows(
        run.run_dir / "metrics.csv", 1)
    torch.testing.assert_close(solo.learner.state_dict()["actor.l0.weight"][0],
                               run.learner.state_dict()["actor.l0.weight"][1], rtol=0, atol=0)


def test_policy_file_carries_the_normaliser_and_loads_as_a_policy(run, last_run):
    obs = np.random.default_rng(4).normal(size=(2, 5, OBS)).astype(np.float32)
    for result in (run, last_run):  # run's learner holds the kept snapshots after finish()
        policy = load_policy(result.run_dir)
        np.testing.assert_array_equal(policy(obs), result.learner.policy_numpy(obs))
        assert policy.obs_norm is not None
        np.testing.assert_array_equal(policy.obs_norm[1], result.learner.obs_rms.frozen()[1])
    assert np.abs(policy.obs_norm[1] - 1).max() > 0.1  # last_run's statistics were trained
    state = ckpt.load_checkpoint(run.run_dir / "policy")
    assert {"log_std", "obs_norm.mean", "obs_norm.var", "obs_norm.count"} <= set(state.tensors)


def test_exports_apply_the_normaliser(last_run, tmp_path):
    from uavtrack.onboard import NumpyActor

    policy = load_policy(last_run.run_dir)
    obs = np.random.default_rng(5).normal(scale=3.0, size=(2, 7, OBS)).astype(np.float32)
    expected = policy(obs)[1]
    card = json.loads(export_actor(policy, 1, tmp_path / "a").read_text())
    assert len(card["observation_normalization"]["mean"]) == OBS
    actor = NumpyActor.load(tmp_path / "a")
    np.testing.assert_allclose(actor(obs[1]), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(actor(obs[1][0]), expected[0], rtol=1e-5, atol=1e-6)
    # without the normaliser (the weights' first layer and clip) the actions differ (the output
    # layer starts at gain 0.01, so the actions of this short run are small): it is really applied
    raw = NumpyActor(actor.layers[1:], {})(obs[1])
    assert not np.allclose(raw, expected, rtol=1e-2, atol=1e-7)
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    export_actor(policy, 1, tmp_path / "b", format="onnx")
    session = ort.InferenceSession(str(tmp_path / "b.onnx"))
    got = session.run(["action"], {"obs": obs[1]})[0]
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


def test_transfer_between_ppo_runs_and_refusals(run, tmp_path):
    init = ckpt.load_checkpoint(run.run_dir / "policy")
    cfg = LearnerConfig(algo="ppo", **SMALL)
    trainer = PPOTrainer(tmp_path / "t", RunSpec.of(WORLD, cfg, settings()), init=init)
    for name in ("actor.l0.weight", "log_std", "obs_norm.var"):
        torch.testing.assert_close(trainer.learner.state_dict()[name], init.tensors[name])
    with pytest.raises(CheckpointError, match="PPO transfers only"):
        train(tmp_path / "d", WORLD, LearnerConfig(algo="ddpg"), settings(episodes=1),
              init=init)
    stages = [{"name": "a", "task": "cv", "episodes": 1, "algo": "mn-ddpg"},
              {"name": "b", "task": "cv", "episodes": 1, "algo": "ppo", "init_from": "a"}]
    with pytest.raises(CurriculumError, match="PPO transfers only"):
        parse_curriculum({"stage": stages})
    stages[0]["algo"] = "ppo"
    c = parse_curriculum({"stage": stages})
    assert c.stages[1].transfer == ("actor", "critic", "log_std", "obs_norm")
    with pytest.raises(CurriculumError, match="keep"):
        parse_curriculum({"stage": [stages[0], {**stages[1], "keep": ["replay"]}]})
    # E4's curriculum of another learner (reproduce e4 --transfer-algos ppo) carries PPO's parts.
    from uavtrack.experiments.runs import scaled_curriculum

    e4 = scaled_curriculum(1, 0.01, "ppo")
    assert [s.transfer for s in e4.stages] == [(), PPO_PARTS, PPO_PARTS]
    assert all(s.algo == "ppo" for s in e4.stages)


def test_bad_values_are_one_line_errors_naming_the_field():
    for field, value in (("n_worlds", 0), ("clip_range", -0.1), ("gae_lambda", 1.5),
                         ("minibatch_size", 7), ("normalize_obs", 1)):
        with pytest.raises(ConfigError, match=f"LearnerConfig.{field}") as e:
            LearnerConfig(algo="ppo", **{field: value})
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="LearnerConfig.n_steps"):
        LearnerConfig(algo="td3", n_steps=8)
    with pytest.raises(ConfigError, match="side by side"):
        trainer_class([LearnerConfig(algo="ppo"), LearnerConfig(algo="ddpg")])


def test_ppo_defaults_leave_the_off_policy_configs_as_they_were():
    ddpg = LearnerConfig(algo="mn-ddpg").to_dict()
    assert all(ddpg[name] is None for name in ("n_worlds", "clip_range", "normalize_obs"))


# ------------------------------------------------------------------ learning
LEARN_EPISODES = 250
MIN_EVAL_RETURN = 180.0  # mean over the 3 seeds
MIN_SUCCESS_GAIN = 0.4  # over the random policy's success rate (0.22, tests/train/test_learning.py)


@pytest.mark.slow
def test_ppo_learns_to_track_a_straight_line_target(tmp_path) -> None:
    """PPO with its defaults (64 worlds per agent) learns CV-v0 within a CI budget.

    Measured (seeds 0, 1, 2 side by side, 250 episodes each, 98k transitions per agent,
    20 test episodes; 2-core machine shared with other trainings, load average 8): test return
    328.1, 307.4, 304.1 (mean 313), success 1.0 each, tracking ratio 0.85, 0.82, 0.80, in 13-22 s
    wall on one thread. At 150 episodes the same seeds were at 222, -67, -41 (success 1.0, 1.0,
    0.35): 250 leaves the slowest seed well past its jump. The thresholds sit well under the
    learned values and far above a random policy (-135, success 0.22).
    """
    cfg = world_config("cv")
    settings = TrainSettings(episodes=LEARN_EPISODES, seeds=(0, 1, 2), eval_interval=10**9,
                             eval_episodes=5, final_eval_episodes=20, progress=False)
    learned = train(tmp_path / "run", cfg, LearnerConfig(algo="ppo"), settings).final.agent_means()
    from uavtrack.evaluation import evaluate
    from uavtrack.evaluation import test_seeds as eval_seeds

    rng = np.random.default_rng(0)
    random = evaluate(lambda o: rng.uniform(-1, 1, (*o.shape[:-1], 2)), cfg, 1, eval_seeds(20))
    random_success = float(random.agent_means()["success"][0])
    assert learned["return"].mean() >= MIN_EVAL_RETURN, learned["return"]
    assert learned["success"].mean() >= random_success + MIN_SUCCESS_GAIN, learned["success"]
    assert learned["tracking_ratio"].mean() > 0.5, learned["tracking_ratio"]


PPO_TINY = """
[world]
max_steps = 40
[learner]
n_worlds = 4
n_steps = 16
n_epochs = 2
minibatch_size = 32
[train]
eval_interval = 200
eval_episodes = 3
final_eval_episodes = 3
checkpoint_interval = 64
keep_checkpoints = 3
"""


def test_cli_sigkill_and_resume_gives_the_same_run(tmp_path):
    """``uavtrack train --algo ppo`` killed with SIGKILL mid-run, then ``--resume``: the same
    metrics, evaluations and policy bytes as the run left alone."""
    import signal

    from _runs import cli_process as _cli
    from _runs import wait_for_checkpoints as _wait_for_checkpoints

    config = tmp_path / "tiny.toml"
    config.write_text(PPO_TINY)

    def args(out: Path) -> list[str]:
        return ["train", "--task", "cv", "--algo", "ppo", "--episodes", "60", "--seeds", "3,4",
                "--out", str(out), "--config", str(config), "--no-progress", "--threads", "1"]

    straight = _cli(*args(tmp_path / "straight"))
    _, err = straight.communicate(timeout=300)
    assert straight.returncode == 0, err
    killed = tmp_path / "killed"
    proc = _cli(*args(killed))
    _wait_for_checkpoints(killed, 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (killed / "policy.json").exists(), "the run finished before it was killed"
    resumed = _cli("train", "--resume", str(killed), "--no-progress", "--threads", "1")
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    for name in ("metrics.csv", "eval.csv"):
        assert _rows(killed / name) == _rows(tmp_path / "straight" / name), name
    assert (killed / "policy.safetensors").read_bytes() == (
        tmp_path / "straight" / "policy.safetensors").read_bytes()


def test_tensorboard_logs_the_episodes_losses_and_evaluations(tmp_path):
    pytest.importorskip("tensorboard")
    from _runs import csv_column, f32, scalars

    cfg = LearnerConfig(algo="ppo", **SMALL)
    result = train(tmp_path / "tb", WORLD, cfg, settings(tensorboard=True))
    for agent, seed in enumerate((0, 1)):
        logged = scalars(result.run_dir, f"ppo-seed{seed}")
        assert logged["train/return"] == f32(csv_column(result.run_dir / "metrics.csv", agent,
                                                        "return"))
        assert {"loss/policy_loss", "loss/value_loss", "eval/return",
                "final_eval/return", "time/fps"} <= set(logged)
        returns = [v for _, v in csv_column(result.run_dir / "metrics.csv", agent, "return")]
        assert [v for _, v in logged["rollout/ep_rew_mean"]] == pytest.approx(
            [np.mean(returns[:j + 1]) for j in range(len(returns))], rel=1e-6)
        assert all(v == pytest.approx(1.0, abs=0.05) for _, v in logged["train/noise_scale"])
