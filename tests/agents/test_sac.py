"""SAC: config, the squashed Gaussian, SB3-equal updates, independence, state, resume, transfer."""

from __future__ import annotations

import copy
import math
import shutil

import gymnasium as gym
import numpy as np
import pytest
import safetensors.torch
import torch
from _loop import _fill, _train

import uavtrack
from uavtrack.agents import ALL_PARTS, PARTS, LearnerConfig, agent_state
from uavtrack.agents.learners import make_learner
from uavtrack.agents.sac import SAC, squash
from uavtrack.agents.state import learner_state, load_learner_state
from uavtrack.config import world_config
from uavtrack.errors import CheckpointError, ConfigError, CurriculumError
from uavtrack.onboard import NumpyActor
from uavtrack.policies.export import export_actor
from uavtrack.policies.load import load_policy
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.curriculum import parse_curriculum
from uavtrack.train.settings import TrainSettings
from uavtrack.train.spec import RunSpec
from uavtrack.train.trainer import Trainer, train

OBS, ACT = 12, 2


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cfg(**kw):
    return LearnerConfig(**{"algo": "sac", "batch_size": 64, "buffer_size": 5000,
                            "learning_starts": 64, **kw})


# --- config -----------------------------------------------------------------------------------
def test_defaults_are_sb3s():
    c = LearnerConfig(algo="sac")
    assert (c.lr, c.tau, c.gamma, c.ent_coef, c.learn_ent_coef, c.target_entropy) == (
        3e-4, 0.005, 0.99, 1.0, True, None)
    fixed = c.to_dict()  # what SACConfig does not hold, at the values it runs with
    assert (c.twin_critics, c.noise) == (True, "gaussian")
    assert (fixed["policy_delay"], fixed["gauss_sigma0_sq"], fixed["actor_lr"]) == (1, 1, 1e-4)
    td3 = LearnerConfig(algo="td3").to_dict()  # SAC's fields stay unset for the other learners
    assert [td3[n] for n in ("lr", "ent_coef", "learn_ent_coef", "target_entropy")] == [None] * 4
    assert SAC(OBS, ACT, c, [0]).target_entropy.item() == -2.0  # -|A|


@pytest.mark.parametrize(("field", "value", "algo"), [
    ("lr", 0.0, "sac"), ("ent_coef", -0.1, "sac"), ("learn_ent_coef", 1, "sac"),
    ("target_entropy", float("inf"), "sac"), ("noise", "ou", "sac"), ("twin_critics", False, "sac"),
    ("policy_delay", 2, "sac"), ("gauss_sigma0_sq", 0.5, "sac"), ("learn_ent_coef", True, "td3"),
    ("target_entropy", -2.0, "mn-ddpg"),
])
def test_config_errors_name_the_field(field, value, algo):
    with pytest.raises(ConfigError, match=rf"^LearnerConfig\.{field} must be .*, got"):
        LearnerConfig(algo=algo, **{field: value})


def test_sac_and_ddpg_agents_need_separate_learners():
    with pytest.raises(ConfigError, match="sac agents cannot train side by side"):
        make_learner(OBS, ACT, [LearnerConfig(algo="sac"), LearnerConfig(algo="td3")], [0, 1])
    assert isinstance(make_learner(OBS, ACT, LearnerConfig(algo="sac"), [0]), SAC)


# --- the squashed Gaussian --------------------------------------------------------------------
def test_squash_hand_values():
    # mean 0.3, log-std -0.5, eps 0.7 (dim 0); mean -1, raw log-std 5 -> clamped to 2, eps -0.2
    out = torch.tensor([[0.3, -1.0, -0.5, 5.0]])
    eps = torch.tensor([[0.7, -0.2]])
    a, logp = squash(out, eps)
    expect_logp = 0.0
    for m, ls, e in ((0.3, -0.5, 0.7), (-1.0, 2.0, -0.2)):
        u = m + math.exp(ls) * e
        # log N(u; m, exp(ls)) - log(1 - tanh(u)^2 + 1e-6): the change of variables a = tanh(u)
        expect_logp += (-0.5 * e * e - ls - 0.5 * math.log(2 * math.pi)
                        - math.log(1 - math.tanh(u) ** 2 + 1e-6))
    torch.testing.assert_close(a, torch.tensor([[math.tanh(0.3 + math.exp(-0.5) * 0.7),
                                                 math.tanh(-1.0 - 0.2 * math.exp(2.0))]]))
    assert logp.item() == pytest.approx(expect_logp, rel=1e-6)
    _, low = squash(torch.tensor([[0.0, -30.0]]), torch.tensor([[0.5]]))  # clamped at -20
    assert low.item() == pytest.approx(-0.125 + 20 - 0.5 * math.log(2 * math.pi), rel=1e-6)


def test_squashed_density_integrates_to_one():
    # p(a) = exp(log pi) for a = tanh(mean + std eps): its integral over (-1, 1) is 1, and its
    # mean is E[tanh(u)] (the 1e-6 of SB3's correction changes neither at this resolution).
    u = torch.linspace(-12, 12, 200_001, dtype=torch.float64)
    mean, log_std = 0.4, math.log(0.8)
    eps = (u - mean) / math.exp(log_std)
    out = torch.stack([torch.full_like(u, mean), torch.full_like(u, log_std)], -1)
    a, logp = squash(out, eps[:, None])
    p = logp[:, 0].exp()
    integral = torch.trapezoid(p, a[:, 0]).item()
    assert integral == pytest.approx(1.0, abs=2e-4)
    gauss = torch.exp(-0.5 * eps**2) / math.sqrt(2 * math.pi) / math.exp(log_std)
    expect_mean = torch.trapezoid(torch.tanh(u) * gauss, u).item()
    assert torch.trapezoid(p * a[:, 0], a[:, 0]).item() == pytest.approx(expect_mean, abs=2e-4)


# --- the update equals Stable-Baselines3's SAC.train on the same batch and noise ---------------
def _copy_into_sb3(ac: SAC, model) -> None:
    def put(lin, w, b):
        with torch.no_grad():
            lin.weight.copy_(w.T)
            lin.bias.copy_(b.reshape(-1))

    v = ac.actor.named_views()
    actor = model.actor
    put(actor.latent_pi[0], v["l0.weight"][0], v["l0.bias"][0])
    put(actor.latent_pi[2], v["l1.weight"][0], v["l1.bias"][0])
    put(actor.mu, v["l2.weight"][0][:, :ACT], v["l2.bias"][0][:, :ACT])
    put(actor.log_std, v["l2.weight"][0][:, ACT:], v["l2.bias"][0][:, ACT:])
    for net, sb3 in ((ac.critic, model.critic), (ac.critic_target, model.critic_target)):
        cv = net.named_views()
        for j in range(2):
            for i, layer in enumerate((0, 2, 4)):
                put(sb3.q_networks[j][layer], cv[f"q{j}.l{i}.weight"][0], cv[f"q{j}.l{i}.bias"][0])
    with torch.no_grad():
        model.log_ent_coef.copy_(ac.log_alpha[0])


def _flat(tensors) -> torch.Tensor:
    """nn.Linear (weight, bias) pairs in our flat layout: W^T row-major, then b, per layer."""
    return torch.cat([t.T.reshape(-1) if t.dim() == 2 else t.reshape(-1) for t in tensors])


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


GRAD_RTOL = 1e-5  # ||ours - SB3|| / ||SB3|| per network; measured 1e-7 to 4.1e-7 (alpha 1.5e-7)
LOSS_RTOL = 1e-5  # measured: critic 2.5e-7, actor 9.5e-8, entropy coefficient 9.9e-8, alpha 0


def test_update_equals_sb3_sac(monkeypatch):
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    uavtrack.register_envs()
    n = 32
    cfg = LearnerConfig(algo="sac", batch_size=n, learning_starts=0, tau=0.05, lr=1e-3)
    ac = SAC(OBS, ACT, cfg, [3])
    _fill(ac, 200)
    model = SB3SAC("MlpPolicy", gym.make("uavtrack/CV-v0"), policy_kwargs={"net_arch": [64, 64]},
                   batch_size=n, learning_rate=cfg.lr, tau=cfg.tau, device="cpu", seed=0)
    model.set_logger(configure(None, [""]))
    _copy_into_sb3(ac, model)
    # SB3 draws its reparameterised samples with Normal.rsample: first on s, then on s'.
    eps_queue: list[torch.Tensor] = []
    monkeypatch.setattr(torch.distributions.Normal, "rsample",
                        lambda self, sample_shape=(): self.loc + eps_queue.pop(0) * self.scale)
    grads: dict[str, list[torch.Tensor]] = {}  # each optimiser's gradients when it steps
    for name, opt in (("actor", model.actor.optimizer), ("critic", model.critic.optimizer),
                      ("ent", model.ent_coef_optimizer)):
        def step(*args, _name=name, _step=opt.step, _opt=opt, **kw):
            grads[_name] = [p.grad.clone() for g in _opt.param_groups for p in g["params"]]
            return _step(*args, **kw)
        monkeypatch.setattr(opt, "step", step)

    buf, pa = ac.buffer, ac.actor.num_params
    for _ in range(6):
        idx = copy.deepcopy(ac.replay_rngs[0]).integers(0, buf.size[0], size=n)
        eps = copy.deepcopy(ac.sampling_rngs[0]).standard_normal((2, n, ACT), dtype=np.float32)
        out = ac.update()

        def rows(x, idx=idx):
            return torch.from_numpy(np.ascontiguousarray(x[0, idx]))

        batch = ReplayBufferSamples(rows(buf.obs), rows(buf.action), rows(buf.next_obs),
                                    rows(buf.terminated), rows(buf.reward))
        monkeypatch.setattr(model.replay_buffer, "sample", lambda *a, batch=batch, **k: batch)
        eps_queue[:] = [torch.from_numpy(eps[0]), torch.from_numpy(eps[1])]
        model.train(gradient_steps=1, batch_size=n)
        logged = model.logger.name_to_value
        for ours, theirs in ((out.critic_loss, "critic_loss"), (out.actor_loss, "actor_loss"),
                             (out.ent_coef, "ent_coef"), (out.ent_coef_loss, "ent_coef_loss")):
            assert ours[0] == pytest.approx(logged[f"train/{theirs}"], rel=LOSS_RTOL, abs=1e-8)
        critic = grads["critic"]  # q0's (weight, bias) x 3, then q1's
        for j in range(2):
            assert _rel(ac.critic_optim.grad[j], _flat(critic[6 * j: 6 * j + 6])) < GRAD_RTOL
        a = grads["actor"]  # latent_pi (w, b) x 2, mu (w, b), log_std (w, b)
        ref = _flat([*a[:4], torch.cat([a[4], a[6]]), torch.cat([a[5], a[7]])])
        assert _rel(ac.actor_optim.grad[0, :pa], ref) < GRAD_RTOL
        assert ac.actor_optim.grad[0, pa].item() == pytest.approx(grads["ent"][0].item(),
                                                                  rel=GRAD_RTOL)
    # After six Adam steps the weights still agree (Adam divides out small gradient errors).
    got = torch.cat([ac.actor.flat[0], ac.log_alpha[0]])
    sb3_actor = [p for m in (model.actor.latent_pi[0], model.actor.latent_pi[2])
                 for p in (m.weight, m.bias)]
    mu, ls = model.actor.mu, model.actor.log_std
    ref = torch.cat([_flat([*sb3_actor, torch.cat([mu.weight, ls.weight]),
                            torch.cat([mu.bias, ls.bias])]), model.log_ent_coef.detach()])
    torch.testing.assert_close(got, ref.detach(), atol=2e-6, rtol=1e-5)
    for net, sb3 in ((ac.critic, model.critic), (ac.critic_target, model.critic_target)):
        for j in range(2):
            ref = _flat([p for p in sb3.q_networks[j].parameters()]).detach()
            torch.testing.assert_close(net.flat[j], ref, atol=2e-6, rtol=1e-5)


# --- independence, acting ---------------------------------------------------------------------
def test_agent_independent_of_batch_and_inactive_agents_frozen():
    steps = 600
    configs = [_cfg(lr=1e-3), _cfg(tau=0.01, target_entropy=-1.0),
               _cfg(learn_ent_coef=False, ent_coef=0.05)]
    batch = SAC(OBS, ACT, configs, [10, 11, 12])
    snap = _train(batch, steps, np.array([steps, steps, 300]), snapshot_at=300)
    for k in (1, 2):
        until = steps if k == 1 else 300
        alone = SAC(OBS, ACT, configs[k], [10 + k])
        _train(alone, until, np.array([until]))
        got, ref = agent_state(batch, k, ALL_PARTS), alone.state_dict(ALL_PARTS)
        assert got.keys() == ref.keys()
        for name in ref:
            assert torch.equal(got[name], ref[name]), (k, name)  # bit for bit
    final = batch.state_dict(ALL_PARTS)
    for name in final:  # agent 2 stopped at step 300: frozen bit for bit
        assert torch.equal(final[name][2], snap[name][2]), name
    assert not torch.equal(final["actor.l0.weight"][1], snap["actor.l0.weight"][1])
    log_alpha = final["log_ent_coef"][:, 0]
    assert log_alpha[2].item() == pytest.approx(math.log(0.05))  # fixed alpha never moves
    assert log_alpha[0].item() != 0.0 and log_alpha[1].item() != 0.0  # learned ones do


def test_act_samples_the_policy_and_deterministic_is_tanh_mean():
    ac = SAC(OBS, ACT, _cfg(), [0, 1])
    obs = np.random.default_rng(0).normal(size=(2, OBS)).astype(np.float32)
    out = ac.actor(torch.from_numpy(obs[:, None])).detach()[:, 0].double()
    mean, std = out[:, :ACT], out[:, ACT:].clamp(-20, 2).exp()
    det = ac.act(obs, explore=False)
    np.testing.assert_allclose(det, torch.tanh(mean).numpy(), atol=1e-6)
    np.testing.assert_array_equal(det, ac.policy_numpy(obs))
    rng = copy.deepcopy(ac.noise.rngs)  # the acting stream: eps ~ N(0, 1) per agent
    sampled = np.stack([ac.act(obs) for _ in range(3)])
    eps = np.stack([[r.standard_normal(ACT) for r in rng] for _ in range(3)])
    expect = np.tanh(mean.numpy() + std.numpy() * eps)
    np.testing.assert_allclose(sampled, expect, atol=1e-6)
    masked = ac.act(obs, active=np.array([False, True]))
    np.testing.assert_allclose(masked[0], det[0], atol=1e-6)  # an inactive agent draws nothing


# --- saved state, policy file, resume ---------------------------------------------------------
def test_state_round_trip_and_policy_file(tmp_path):
    ac = SAC(OBS, ACT, _cfg(learning_starts=0), [0, 1])
    _fill(ac, 100)
    for _ in range(3):
        ac.update()
    state = ac.state_dict(ALL_PARTS)
    assert state["actor.l2.weight"].shape == (2, 64, ACT)  # the mean head: a tanh actor
    assert state["actor_log_std.weight"].shape == (2, 64, ACT)
    assert state["log_ent_coef"].shape == (2, 1)
    assert state["actor_optim.exp_avg.l2.weight"].shape == (2, 64, 2 * ACT)
    assert state["actor_optim.step"].tolist() == [3, 3] == state["critic_optim.step"].tolist()
    assert not any(n.startswith("actor_target") for n in state)  # SAC has no target actor
    safetensors.torch.save_file(state, tmp_path / "s.safetensors")
    other = SAC(OBS, ACT, _cfg(learning_starts=0), [5, 6])
    other.load_state_dict(safetensors.torch.load_file(tmp_path / "s.safetensors"), ALL_PARTS)
    for name, t in other.state_dict(ALL_PARTS).items():
        assert torch.equal(t, state[name]), name
    obs = np.random.default_rng(1).normal(size=(2, 7, OBS)).astype(np.float32)
    np.testing.assert_array_equal(other.policy_numpy(obs), ac.policy_numpy(obs))

    # The policy file's actor.* is the deterministic tanh actor: load_policy flies tanh(mean).
    ckpt.save_checkpoint(tmp_path / "policy", ac.state_dict(PARTS),
                         {"kind": "policy", "obs_dim": OBS, "act_dim": ACT, "hidden": [64, 64],
                          "num_agents": 2})
    policy = load_policy(tmp_path / "policy")
    np.testing.assert_array_equal(policy(obs), ac.policy_numpy(obs))
    card = export_actor(policy, 1, tmp_path / "onboard")  # and the onboard NumPy actor flies it
    np.testing.assert_allclose(NumpyActor.load(card)(obs[1]), ac.policy_numpy(obs)[1], atol=1e-6)
    with pytest.raises(ValueError, match="missing tensor"):
        other.load_state_dict({n: t for n, t in state.items() if n != "log_ent_coef"})


def test_resume_from_learner_state_continues_exactly():
    a = SAC(OBS, ACT, [_cfg(), _cfg(lr=1e-3)], [1, 2])
    _train(a, 150, np.array([150, 150]))
    tensors, saved = a.state_dict(ALL_PARTS), learner_state(a)
    assert set(saved.generators) == {"replay", "sampling", "noise.gaussian"}
    b = SAC(OBS, ACT, [_cfg(), _cfg(lr=1e-3)], [7, 8])  # everything must come from the state
    b.load_state_dict(tensors, ALL_PARTS)
    load_learner_state(b, copy.deepcopy(saved))
    for learner in (a, b):
        _train(learner, 100, np.array([100, 100]))
    for name, t in a.state_dict(ALL_PARTS).items():
        assert torch.equal(t, b.state_dict(ALL_PARTS)[name]), name


TINY = dict(world=world_config("cv", max_steps=40),
            learner=LearnerConfig(algo="sac", learning_starts=50, buffer_size=3000, batch_size=16),
            settings=dict(seeds=(3, 4), eval_interval=150, eval_episodes=3, final_eval_episodes=3,
                          checkpoint_interval=100, progress=False))


def test_training_run_resumes_bit_for_bit(tmp_path):
    settings = TrainSettings(episodes=12, keep_checkpoints=20, **TINY["settings"])
    straight = tmp_path / "straight"
    train(straight, TINY["world"], TINY["learner"], settings)
    cut = tmp_path / "cut"
    shutil.copytree(straight, cut)
    manifests = sorted((cut / "checkpoints").glob("ckpt-*.json"))
    assert len(manifests) >= 3
    for old in manifests[-2:]:  # back to a checkpoint in the middle of the run
        for f in cut.glob(f"checkpoints/{old.stem}*"):
            f.unlink()
    for name in ("policy.json", "policy.safetensors", "final_eval.json"):
        (cut / name).unlink()
    train(cut, TINY["world"], TINY["learner"], settings, resume=True)
    for name in ("metrics.csv", "eval.csv"):
        def rows(run, name=name):
            return [r.split(",")[:-1] if name == "metrics.csv" else r.split(",")
                    for r in (run / name).read_text().splitlines()]  # wall_time dropped
        assert rows(cut) == rows(straight), name
    assert (cut / "policy.safetensors").read_bytes() == (straight / "policy.safetensors"
                                                          ).read_bytes()


# --- transfer ---------------------------------------------------------------------------------
def test_init_from_a_sac_policy_and_refusals(tmp_path):
    settings = TrainSettings(episodes=2, **TINY["settings"])
    run = tmp_path / "sac"
    train(run, TINY["world"], TINY["learner"], settings)
    policy = ckpt.load_checkpoint(run / "policy")
    trainer = Trainer(tmp_path / "next", RunSpec.of(TINY["world"], TINY["learner"], settings),
                      init=policy)
    for name, t in trainer.learner.state_dict(PARTS).items():
        assert torch.equal(t, policy.tensors[name]), name
    with pytest.raises(CheckpointError, match=r"holds a sac policy; a td3 run cannot start "
                                              r"from it: SAC transfers only to and from SAC"):
        Trainer(tmp_path / "td3", RunSpec.of(TINY["world"], LearnerConfig(algo="td3"), settings),
                init=policy)


def _curriculum(first: str, second: str) -> dict:
    return {"seeds": [0], "stage": [
        {"name": "N1", "task": "cv", "episodes": 1, "algo": first},
        {"name": "N2", "task": "maneuver", "episodes": 1, "algo": second, "init_from": "N1",
         "keep": ["optimizer"]}]}


def test_curriculum_stages_transfer_sac_to_sac_only():
    stages = parse_curriculum(_curriculum("sac", "sac")).stages
    assert stages[1].learner_config().algo == "sac" and stages[1].transfer == PARTS
    for first, second in (("mn-ddpg", "sac"), ("sac", "td3")):
        with pytest.raises(CurriculumError, match=r"stage 2 \(N2\): cannot start from 'N1': it "
                                                  rf"trains {first}, this stage {second}, and SAC"
                                                  " transfers only to and from SAC"):
            parse_curriculum(_curriculum(first, second))


# --- learning ---------------------------------------------------------------------------------
# Measured with the default SAC settings on CV-v0, 50 episodes (20,000 steps), 20 test
# episodes: seeds 0, 1, 2 reached returns 265, 151, 298, success 1.0 each, tracking 0.79, 0.57,
# 0.78. A uniformly random policy scores about -135 with success 0.22
# (tests/train/test_learning.py).
# The thresholds leave a wide margin under the learned values (mean of seeds 0 and 1: 208,
# tracking 0.68) and far above the random ones. Marked slow: on the loaded machine (load average
# 7-9 on 2 cores) it took 103 s, where the MN-DDPG test of tests/train/test_learning.py (about
# 30 s on one idle thread) took 117 s.
SAC_EPISODES = 50
MIN_EVAL_RETURN = 120.0
MIN_SUCCESS_GAIN = 0.4  # over the random policy's success rate
MIN_TRACKING = 0.4


@pytest.mark.slow
def test_sac_learns_to_track_a_straight_line_target(tmp_path) -> None:
    from uavtrack.evaluation import evaluate
    from uavtrack.evaluation import test_seeds as eval_seeds

    cfg = world_config("cv")
    settings = TrainSettings(episodes=SAC_EPISODES, seeds=(0, 1), eval_interval=10_000,
                             eval_episodes=5, final_eval_episodes=20, progress=False)
    learned = train(tmp_path / "run", cfg, LearnerConfig(algo="sac"), settings).final.agent_means()
    rng = np.random.default_rng(0)
    random = evaluate(lambda o: rng.uniform(-1, 1, (*o.shape[:-1], 2)), cfg, 1, eval_seeds(20))
    random_success = float(random.agent_means()["success"][0])
    assert learned["return"].mean() >= MIN_EVAL_RETURN, learned["return"]
    assert learned["success"].mean() >= random_success + MIN_SUCCESS_GAIN, learned["success"]
    assert learned["tracking_ratio"].mean() > MIN_TRACKING, learned["tracking_ratio"]
