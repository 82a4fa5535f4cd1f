"""The batched learner: config, replay, Adam, independence, learning (its updates against the
readable reference: tests/agents/test_reference_learners.py)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import safetensors.numpy
import safetensors.torch
import torch
from _loop import _fill, _linear_system, _train
from _nets import as_sequential

from uavtrack.agents import (
    ALGO_DEFAULTS,
    ALL_PARTS,
    PARTS,
    ActorCritic,
    BatchedAdam,
    LearnerConfig,
    LearnerState,
    ReplayBuffer,
    agent_state,
    learner_state,
    load_learner_state,
    stack_agent_states,
    td_target,
)

OBS, ACT = 12, 2


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# --- config -----------------------------------------------------------------------------------
def test_algo_defaults():
    ddpg, mn, td3 = (LearnerConfig(algo=a) for a in ("ddpg", "mn-ddpg", "td3"))
    assert (ddpg.noise, ddpg.twin_critics, ddpg.policy_delay, ddpg.target_policy_noise) == (
        "ou", False, 1, 0.0)
    assert (mn.noise, mn.gauss_sigma0_sq, mn.gauss_delta, mn.twin_critics) == (
        "mixed", 0.5, 0.001, False)
    assert (td3.noise, td3.twin_critics, td3.policy_delay) == ("gaussian", True, 2)
    assert (td3.target_policy_noise, td3.target_noise_clip, td3.gauss_sigma0_sq) == (0.2, 0.5, 0.01)
    assert (mn.actor_lr, mn.critic_lr, mn.gamma, mn.tau, mn.batch_size, mn.buffer_size,
            mn.learning_starts, mn.hidden, mn.ou_beta, mn.ou_sigma) == (
        1e-4, 1e-3, 0.99, 0.005, 128, 100_000, 2000, (64, 64), 0.1, 0.2)
    assert LearnerConfig(algo="td3", policy_delay=3, noise="mixed").policy_delay == 3
    assert set(ALGO_DEFAULTS) == {"ddpg", "mn-ddpg", "td3", "ppo", "sac"}


@pytest.mark.parametrize(("field", "value"), [
    ("algo", "a2c"), ("gamma", 1.5), ("gamma", 0.0), ("tau", 0.0), ("actor_lr", -1e-4),
    ("critic_lr", float("nan")), ("batch_size", 0), ("batch_size", 12.5), ("buffer_size", True),
    ("learning_starts", -1), ("noise", "pink"), ("ou_beta", 0.0), ("ou_sigma", -0.1),
    ("gauss_sigma0_sq", -1.0), ("gauss_delta", -0.1), ("policy_delay", 0),
    ("target_policy_noise", -0.2), ("target_noise_clip", float("inf")), ("hidden", ()),
    ("hidden", (64, 0)), ("twin_critics", 1), ("start_when_full", "yes"),
    ("critic_warmup", -1), ("critic_warmup", 2.5),
])
def test_config_errors_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"LearnerConfig\.{field} must be .*, got"):
        LearnerConfig(**{field: value})


def test_config_error_message():
    with pytest.raises(ValueError, match=r"^LearnerConfig\.gamma must be in \(0, 1\], got 1\.5$"):
        LearnerConfig(gamma=1.5)


def test_learner_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="twin_critics.*separate learners"):
        ActorCritic(OBS, ACT, [LearnerConfig(algo="ddpg"), LearnerConfig(algo="td3")], [0, 1])
    with pytest.raises(ValueError, match="hidden"):
        ActorCritic(OBS, ACT, [LearnerConfig(), LearnerConfig(hidden=(32, 32))], [0, 1])
    with pytest.raises(ValueError, match="2 configs for 3 seeds"):
        ActorCritic(OBS, ACT, [LearnerConfig()] * 2, [0, 1, 2])


# --- replay -----------------------------------------------------------------------------------
def _transition(k, t):
    obs = np.full((k, OBS), t, np.float32) + np.arange(k)[:, None] * 1000
    return obs, np.full((k, ACT), -t), np.full(k, 0.5 * t), obs + 1, np.full(k, t % 2)


def test_replay_per_agent_pointers_and_wrap():
    buf = ReplayBuffer(3, 4, OBS, ACT)
    for t in range(6):
        buf.add(*_transition(3, t), active_mask=np.array([True, t < 2, t % 2 == 0]))
    np.testing.assert_array_equal(buf.size, [4, 2, 3])
    np.testing.assert_array_equal(buf.pos, [2, 2, 3])
    np.testing.assert_array_equal(buf.obs[0, :, 0], [4, 5, 2, 3])  # wrapped: 4, 5 overwrote 0, 1
    np.testing.assert_array_equal(buf.obs[1, :2, 0], [1000, 1001])
    np.testing.assert_array_equal(buf.obs[2, :3, 0], [2000, 2002, 2004])
    np.testing.assert_array_equal(buf.next_obs[2, :3, 0], [2001, 2003, 2005])
    np.testing.assert_array_equal(buf.terminated[0, :, 0], [0, 1, 0, 1])
    np.testing.assert_array_equal(buf.reward[2, :3, 0], [0, 1, 2])
    np.testing.assert_array_equal(buf.action[0, :, 0], [-4, -5, -2, -3])
    np.testing.assert_array_equal(buf.full, [True, False, False])


def test_replay_sample_uniform_over_own_part_and_own_rng():
    buf = ReplayBuffer(2, 100, OBS, ACT)
    for t in range(30):
        buf.add(*_transition(2, t), active_mask=np.array([True, t < 10]))
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    ref = copy.deepcopy(rngs)
    b = buf.sample(5000, rngs)
    assert b.obs.shape == (2, 5000, OBS) and b.reward.shape == (2, 5000, 1)
    assert b.obs.dtype == torch.float32
    counts0 = np.bincount(b.obs[0, :, 0].numpy().astype(int), minlength=30)
    assert counts0.min() > 100 and counts0.max() < 240  # ~167 each of 30
    assert set(np.unique(b.obs[1, :, 0].numpy())) == set(range(1000, 1010))
    idx = ref[1].integers(0, 10, size=5000)
    np.testing.assert_array_equal(b.obs[1, :, 0].numpy(), 1000 + idx)
    # masked-out agents draw nothing
    state = rngs[0].bit_generator.state
    buf.sample(8, rngs, mask=np.array([False, True]))
    assert rngs[0].bit_generator.state == state


def test_replay_discount_is_gamma_times_not_terminated_and_rebuilt_on_load():
    buf = ReplayBuffer(2, 4, OBS, ACT, gamma=[0.9, 0.5])
    for t in range(3):
        buf.add(*_transition(2, t))  # terminated = t % 2
    b = buf.sample(64, [np.random.default_rng(0), np.random.default_rng(1)])
    term = b.terminated.numpy()
    np.testing.assert_array_equal(b.discount.numpy(),
                                  np.float32([0.9, 0.5])[:, None, None] * (1 - term))
    assert set(np.unique(term)) == {0.0, 1.0}  # both kinds were drawn
    state = buf.state_dict()
    assert "discount" not in state  # derived: rebuilt from terminated and gamma on load
    other = ReplayBuffer(2, 4, OBS, ACT, gamma=[0.9, 0.5])
    other.load_state_dict(state)
    np.testing.assert_array_equal(other.data[:, :3], buf.data[:, :3])  # the filled rows


def test_replay_state_dict_round_trip():
    buf = ReplayBuffer(2, 5, OBS, ACT)
    for t in range(7):
        buf.add(*_transition(2, t))
    other = ReplayBuffer(2, 5, OBS, ACT)
    other.load_state_dict(buf.state_dict())
    np.testing.assert_array_equal(other.data, buf.data)
    np.testing.assert_array_equal(other.pos, buf.pos)
    with pytest.raises(ValueError, match=r"'obs' has shape \(2, 5, 12\), expected \(2, 6, 12\)"):
        ReplayBuffer(2, 6, OBS, ACT).load_state_dict(buf.state_dict())


def test_replay_load_newest_keeps_each_agents_newest_transitions_in_order():
    buf = ReplayBuffer(2, 5, OBS, ACT, gamma=[0.9, 0.5])
    for t in range(7):  # agent 0 wraps (holds 2..6, ring at 2), agent 1 holds 0..2
        buf.add(*_transition(2, t), active_mask=np.array([True, t < 3]))
    small = ReplayBuffer(2, 3, OBS, ACT, gamma=[0.9, 0.5])
    small.load_newest(buf.state_dict())
    np.testing.assert_array_equal(small.obs[0, :, 0], [4, 5, 6])  # newest 3, oldest first
    np.testing.assert_array_equal(small.obs[1, :, 0], [1000, 1001, 1002])
    np.testing.assert_array_equal(small.next_obs[0, :, 0], [5, 6, 7])
    np.testing.assert_array_equal(small.action[0, :, 0], [-4, -5, -6])
    np.testing.assert_array_equal(small.terminated[0, :, 0], [0, 1, 0])
    np.testing.assert_array_equal(small.data[0, :, small.slices["discount"]][:, 0],
                                  np.float32([0.9, 0.0, 0.9]))
    np.testing.assert_array_equal(small.size, [3, 3])
    np.testing.assert_array_equal(small.pos, [0, 0])  # full: the next add overwrites the oldest
    big = ReplayBuffer(2, 8, OBS, ACT)
    big.load_newest(buf.state_dict())
    np.testing.assert_array_equal(big.obs[0, :5, 0], [2, 3, 4, 5, 6])
    np.testing.assert_array_equal(big.size, [5, 3])
    np.testing.assert_array_equal(big.pos, [5, 3])
    big.add(*_transition(2, 9))  # goes on after the newest
    np.testing.assert_array_equal([big.obs[0, 5, 0], big.obs[1, 3, 0]], [9, 1009])
    same = ReplayBuffer(2, 5, OBS, ACT, gamma=[0.9, 0.5])
    same.load_newest(buf.state_dict())  # the same capacity: loaded as it was
    np.testing.assert_array_equal(same.data[0], buf.data[0])
    np.testing.assert_array_equal(same.data[1, :3], buf.data[1, :3])  # the filled rows
    np.testing.assert_array_equal(same.pos, buf.pos)
    with pytest.raises(ValueError, match=r"'reward' has shape \(2, 5\), expected \(2, 5, 1\)"):
        small.load_newest({**buf.state_dict(), "reward": np.zeros((2, 5))})


# --- Adam -------------------------------------------------------------------------------------
def test_batched_adam_matches_torch_and_masks_exactly():
    g = torch.Generator().manual_seed(0)
    target = torch.randn(3, 50, generator=g)
    params = torch.randn(3, 50, generator=g)
    opt = BatchedAdam(params, np.array([1e-2, 3e-3, 1e-1]))
    refs = [params[k].clone().requires_grad_(True) for k in range(3)]
    ref_opts = [torch.optim.Adam([r], lr=lr) for r, lr in zip(refs, opt.lr, strict=True)]
    frozen = None
    for t in range(200):
        mask = np.array([True, True, t < 50])  # agent 2 finishes after 50 steps
        if t == 50:
            frozen = (params[2].clone(), opt.exp_avg[2].clone(), opt.exp_avg_sq[2].clone())
        grad = 2 * (params - target) * torch.linspace(0.1, 10, 50)
        opt.step(grad, mask)
        for k in np.flatnonzero(mask):
            ref_opts[k].zero_grad()
            ((refs[k] - target[k]) ** 2 * torch.linspace(0.1, 10, 50)).sum().backward()
            ref_opts[k].step()
    for k in range(3):
        torch.testing.assert_close(params[k], refs[k].detach(), atol=1e-6, rtol=1e-5)
    assert torch.equal(params[2], frozen[0]) and torch.equal(opt.exp_avg[2], frozen[1])
    assert torch.equal(opt.exp_avg_sq[2], frozen[2])
    np.testing.assert_array_equal(opt.steps, [200, 200, 50])


def test_batched_adam_flushes_subnormal_moments_and_no_weight_changes():
    # A gradient that stops (a dead unit): m decays by 0.9 per step, through the subnormal range
    # after ~770 steps. The reference runs the same float32 arithmetic without the flush.
    g = torch.Generator().manual_seed(1)
    params = torch.randn(2, 40, generator=g)
    opt = BatchedAdam(params, np.array([1e-3, 3e-3]))
    p_ref, m_ref, v_ref = params.clone(), torch.zeros_like(params), torch.zeros_like(params)
    first = torch.randn(2, 40, generator=g) * 1e-3
    tiny = torch.finfo(torch.float32).smallest_normal
    saw_subnormal = False
    for t in range(1000):
        grad = first if t < 5 else torch.zeros_like(params)
        opt.step(grad, np.ones(2, dtype=bool))
        w1, w2, eps, step = (torch.from_numpy(c) for c in opt._coef)
        m_ref.lerp_(grad, w1)
        v_ref.lerp_(grad * grad, w2)
        p_ref.addcmul_(m_ref / ((v_ref + 1e-32).sqrt() + eps), step)
        for moment in (opt.exp_avg, opt.exp_avg_sq):
            assert not ((moment != 0) & (moment.abs() < tiny)).any()
        normal = m_ref.abs() >= tiny
        saw_subnormal |= bool(((m_ref != 0) & ~normal).any())
        assert torch.equal(opt.exp_avg[normal], m_ref[normal])
        assert torch.equal(opt.exp_avg_sq, v_ref)
        assert torch.equal(params, p_ref)  # bit for bit, though m_ref went subnormal
    assert saw_subnormal
    assert torch.count_nonzero(opt.exp_avg) == 0  # flushed, where m_ref still holds subnormals


# --- TD target --------------------------------------------------------------------------------
def test_td_target_hand_batch():
    r = torch.tensor([[[1.0], [2.0], [-3.0]]])
    d = torch.tensor([[[1.0], [0.0], [0.0]]])
    nq = torch.tensor([[[100.0], [10.0], [-5.0]]])
    y = td_target(r, d, nq, 0.9)
    assert y[0, 0, 0].item() == 1.0  # terminated: no bootstrap, exactly r
    torch.testing.assert_close(y[0, 1:, 0], torch.tensor([2.0 + 9.0, -3.0 - 4.5]))
    gamma = torch.tensor([0.5, 1.0]).view(2, 1, 1)  # per-agent gamma broadcasts
    y2 = td_target(r.expand(2, 3, 1), d.expand(2, 3, 1), nq.expand(2, 3, 1), gamma)
    torch.testing.assert_close(y2[:, 2, 0], torch.tensor([-5.5, -8.0]))


@pytest.mark.parametrize("algo", ["mn-ddpg", "td3"])
def test_target_values_terminal_and_bootstrap(algo):
    cfg = LearnerConfig(algo=algo, batch_size=3, gamma=0.9)
    ac = ActorCritic(OBS, ACT, cfg, [4, 5])
    ac.target_policy_noise[:] = 0.0  # deterministic target for the hand check
    g = torch.Generator().manual_seed(0)
    nobs = torch.randn(2, 3, OBS, generator=g)
    r = torch.tensor([1.5, -2.0, 0.25]).expand(2, 3).reshape(2, 3, 1).clone()
    d = torch.tensor([1.0, 0.0, 0.0]).expand(2, 3).reshape(2, 3, 1).clone()
    y = ac.target_values(r, d, nobs)
    assert torch.equal(y[:, 0], r[:, 0])  # terminated: exactly r
    for k in range(2):
        a = as_sequential(ac.actor_target, k)(nobs[k])
        qs = [as_sequential(ac.critic_target, k * ac.copies + j)(torch.cat([nobs[k], a], -1))
              for j in range(ac.copies)]
        expect = r[k, 1:] + 0.9 * torch.min(torch.stack(qs), 0).values[1:]
        torch.testing.assert_close(y[k, 1:], expect, atol=1e-6, rtol=1e-6)


# --- updates: tests/agents/test_reference_learners.py checks them against agents/reference/td3.py


# --- independence -----------------------------------------------------------------------------
def _cfg(algo, **kw):
    return LearnerConfig(**{"algo": algo, "batch_size": 64, "buffer_size": 5000,
                            "learning_starts": 64, **kw})


def test_agent_independent_of_batch_and_inactive_agents_frozen():
    steps = 1000
    configs = [_cfg("ddpg", actor_lr=3e-4), _cfg("mn-ddpg"), _cfg("ddpg", critic_lr=3e-3, tau=0.01)]
    batch = ActorCritic(OBS, ACT, configs, [10, 11, 12])
    snap = _train(batch, steps, np.array([steps, steps, 400]), snapshot_at=400)
    alone = ActorCritic(OBS, ACT, configs[1], [11])
    _train(alone, steps, np.array([steps]))

    got, ref = agent_state(batch, 1, ALL_PARTS), alone.state_dict(ALL_PARTS)
    assert got.keys() == ref.keys()
    moved = False
    for name in ref:
        assert torch.equal(got[name], ref[name]), name  # bit for bit, as the learner claims
        moved |= name.startswith("actor.") and not torch.equal(ref[name], snap[name][1:2])
    assert moved  # agent 1 did learn
    # Agent 2 stopped at step 400: its weights, targets and Adam state are bit for bit frozen.
    final = batch.state_dict(ALL_PARTS)
    for name in final:
        assert torch.equal(final[name][2], snap[name][2]), name
    assert batch.n_updates[2] == 400 - 64 and batch.n_updates[1] == steps - 64


def test_td3_agent_independent_of_batch():
    steps = 300
    configs = [_cfg("td3", critic_lr=2e-3), _cfg("td3", actor_lr=1e-3, policy_delay=3)]
    batch = ActorCritic(OBS, ACT, configs, [20, 21])
    _train(batch, steps, np.array([steps, steps]))
    alone = ActorCritic(OBS, ACT, configs[1], [21])
    _train(alone, steps, np.array([steps]))
    got, ref = agent_state(batch, 1, ALL_PARTS), alone.state_dict(ALL_PARTS)
    for name in ref:
        assert torch.equal(got[name], ref[name]), name


# --- acting, readiness, checkpoints -----------------------------------------------------------
def test_learning_starts_and_start_when_full():
    ac = ActorCritic(OBS, ACT, [_cfg("ddpg"), _cfg("ddpg", start_when_full=True)], [0, 1])
    _fill(ac, 64)
    assert not ac.ready().any() and np.isnan(ac.update().critic_loss).all()
    _fill(ac, 1)  # SB3: updates once more than learning_starts transitions are stored
    np.testing.assert_array_equal(ac.ready(), [True, False])
    out = ac.update()
    assert np.isfinite(out.critic_loss[0]) and np.isnan(out.critic_loss[1])
    _fill(ac, 5000 - 65)
    assert ac.ready().all()


def test_critic_warmup_holds_the_actor_while_the_critic_and_its_target_learn():
    """Agent 0 holds its actor for 3 updates, agent 1 (no warm-up) follows a learner without
    any warm-up bit for bit; the first critic step is the same with and without."""
    held = ActorCritic(OBS, ACT, [_cfg("ddpg", critic_warmup=3), _cfg("ddpg")], [0, 1])
    free = ActorCritic(OBS, ACT, [_cfg("ddpg"), _cfg("ddpg")], [0, 1])
    for ac in (held, free):
        _fill(ac, 65)
    actor0, critic0 = held.actor.flat.clone(), held.critic.flat.clone()
    target0 = held.critic_target.flat.clone()
    for update in range(1, 6):
        out, ref = held.update(), free.update()
        for net in ("actor", "critic", "actor_target", "critic_target"):  # agent 1: untouched
            assert torch.equal(getattr(held, net).flat[1], getattr(free, net).flat[1]), net
        assert np.isfinite(out.critic_loss).all() and np.isfinite(ref.actor_loss).all()
        if update == 1:
            assert torch.equal(held.critic.flat[0], free.critic.flat[0])
            assert out.critic_loss[0] == ref.critic_loss[0]
        if update <= 3:  # warm-up: the actor and its target stay, the critic and target move
            assert np.isnan(out.actor_loss[0])
            assert torch.equal(held.actor.flat[0], actor0[0])
            assert torch.equal(held.actor_target.flat[0], actor0[0])
            assert not torch.equal(held.critic_target.flat[0], target0[0])
        else:
            assert np.isfinite(out.actor_loss[0])
            assert not torch.equal(held.actor.flat[0], actor0[0])
    assert not torch.equal(held.critic.flat[0], critic0[0])


def test_act_policy_and_noise():
    ac = ActorCritic(OBS, ACT, LearnerConfig(algo="mn-ddpg"), [0, 1, 2])
    obs = np.random.default_rng(0).normal(size=(3, OBS)).astype(np.float32)
    mu = ac.act(obs, explore=False)
    np.testing.assert_array_equal(mu, ac.policy_numpy(obs))
    assert mu.shape == (3, ACT) and np.all(np.abs(mu) < 1)
    ac.episode_start()
    noisy = np.stack([ac.act(obs) for _ in range(200)])
    assert noisy.dtype == np.float32 and np.all(np.abs(noisy) <= 1)
    assert noisy.std(0).min() > 0.2  # sigma2(0)^2 = 0.5 plus OU
    masked = ac.act(obs, active=np.array([True, False, True]))
    np.testing.assert_array_equal(masked[1], mu[1])
    many = np.repeat(obs[:, None], 5, axis=1)  # (K, E, obs) for evaluation
    np.testing.assert_allclose(ac.policy_numpy(many), np.repeat(mu[:, None], 5, 1), atol=1e-6)


def test_episode_start_sets_gaussian_schedule():
    ac = ActorCritic(OBS, ACT, LearnerConfig(algo="mn-ddpg"), [0, 1])
    ac.episode_start()
    ac.episode_start(np.array([True, False]))
    np.testing.assert_array_equal(ac.noise.gaussian.episode, [1, 0])
    ac.episode_start(episode_index=np.array([500, 700]))
    np.testing.assert_allclose(ac.noise.gaussian.variance(), 0.5 * np.exp(-0.001 * np.array(
        [500, 700])))


def test_state_dict_round_trip_and_agent_states(tmp_path):
    ac = ActorCritic(OBS, ACT, _cfg("td3"), [0, 1, 2])
    _fill(ac, 100)
    for _ in range(5):
        ac.update()
    state = ac.state_dict(ALL_PARTS)
    assert state["critic.q1.l0.weight"].shape == (3, 14, 64)
    assert state["actor_optim.step"].tolist() == [2, 2, 2]
    assert state["critic_optim.step"].tolist() == [5, 5, 5]
    assert state["counters.n_updates"].tolist() == [5, 5, 5]
    assert state["counters.n_observed"].tolist() == [100, 100, 100]
    # the default parts are the networks, the ones transfer learning carries (docs/model.md §4.3)
    assert PARTS == ("actor", "critic", "actor_target", "critic_target")
    assert set(ac.state_dict()) == {n for n in state if n.split(".")[0] in PARTS}
    safetensors.torch.save_file(state, tmp_path / "s.safetensors")  # no shared memory
    loaded = safetensors.torch.load_file(tmp_path / "s.safetensors")
    other = ActorCritic(OBS, ACT, _cfg("td3"), [7, 8, 9])
    other.load_state_dict(loaded, ALL_PARTS)
    for name, t in other.state_dict(ALL_PARTS).items():
        assert torch.equal(t, state[name]), name

    # agents as K=1 dicts, restacked in another order
    singles = [agent_state(ac, k) for k in (2, 0)]
    assert singles[0]["actor.l0.weight"].shape == (1, 12, 64)
    two = ActorCritic(OBS, ACT, _cfg("td3"), [0, 1])
    two.load_state_dict(stack_agent_states(singles))
    assert torch.equal(two.state_dict()["critic_target.q0.l2.bias"],
                       state["critic_target.q0.l2.bias"][[2, 0]])
    assert torch.equal(stack_agent_states(singles)["actor.l1.weight"],
                       state["actor.l1.weight"][[2, 0]])

    # only the requested parts are loaded; shape errors name the tensor and both shapes
    fresh = ActorCritic(OBS, ACT, _cfg("td3"), [7, 8, 9])
    before = fresh.state_dict(["critic"])
    fresh.load_state_dict(state, ["actor"])
    assert torch.equal(fresh.state_dict(["actor"])["actor.l0.weight"], state["actor.l0.weight"])
    assert torch.equal(fresh.state_dict(["critic"])["critic.q0.l0.weight"],
                       before["critic.q0.l0.weight"])
    with pytest.raises(ValueError, match=r"'actor\.l0\.weight' has shape \(1, 12, 64\), "
                                         r"expected \(3, 12, 64\)"):
        fresh.load_state_dict(singles[0], ["actor"])
    with pytest.raises(ValueError, match="missing"):
        fresh.load_state_dict({}, ["critic_target"])
    with pytest.raises(ValueError, match="unknown state part"):
        fresh.state_dict(["replay"])


def test_resume_from_checkpoint_continues_exactly(tmp_path):
    a_mat, b_mat = _linear_system()
    cfgs = [_cfg("mn-ddpg"), _cfg("ddpg", tau=0.01)]

    def run(ac, obs, steps):
        for t in range(steps):
            act = ac.act(obs)
            nxt = ((obs[:, None] * a_mat).sum(-1) + (act[:, None] * b_mat).sum(-1))
            ac.observe(obs, act, -(obs**2).sum(1), nxt.astype(np.float32), np.zeros(2))
            ac.update()
            obs = nxt.astype(np.float32)
            if t % 50 == 49:
                ac.episode_start()
        return obs

    a = ActorCritic(OBS, ACT, cfgs, [1, 2])
    a.episode_start()
    obs = run(a, np.tile(np.linspace(-1, 1, OBS, dtype=np.float32), (2, 1)), 120)
    tensors = a.state_dict(ALL_PARTS)
    saved = learner_state(a)
    safetensors.torch.save_file(tensors, tmp_path / "t.safetensors")
    safetensors.numpy.save_file(saved.arrays(), tmp_path / "a.safetensors")
    rngs = json.loads(json.dumps(saved.generators))

    b = ActorCritic(OBS, ACT, cfgs, [7, 8])  # other seeds: everything must come from the files
    b.load_state_dict(safetensors.torch.load_file(tmp_path / "t.safetensors"), ALL_PARTS)
    load_learner_state(b, LearnerState.from_arrays(
        safetensors.numpy.load_file(tmp_path / "a.safetensors"), rngs))
    run(a, obs, 80)
    run(b, obs, 80)
    for name, t in a.state_dict(ALL_PARTS).items():
        assert torch.equal(t, b.state_dict(ALL_PARTS)[name]), name
    with pytest.raises(ValueError, match="generator streams"):
        load_learner_state(b, LearnerState.from_arrays(saved.arrays(), {"replay": rngs["replay"]}))


# --- learning sanity --------------------------------------------------------------------------
def _final_distance(ac: ActorCritic) -> np.ndarray:
    s = np.tile(np.linspace(-1, 1, 9, dtype=np.float32), (ac.num_agents, 1))[..., None]
    for _ in range(20):
        s = np.clip(s + 0.2 * ac.policy_numpy(s), -2, 2)
    return np.abs(s).mean(axis=(1, 2))


def test_learns_to_drive_a_1d_state_to_zero():
    # s' = clip(s + 0.2 a, -2, 2), r = -s'^2, episodes of 50 steps from s0 ~ U(-1, 1).
    # Measured over 48 agent runs (3 algos x 16 seeds): after 3000 steps the policy leaves
    # |s| ~ 0.07 on average (max 0.22) from starts in [-1, 1], untrained 0.5-0.9; the critic
    # loss falls ~50x.
    k, steps = 4, 3000
    cfg = LearnerConfig(algo="mn-ddpg", hidden=(32, 32), batch_size=64, buffer_size=20_000,
                        learning_starts=500, actor_lr=1e-3, gamma=0.9, tau=0.01)
    ac = ActorCritic(1, 1, cfg, [0, 1, 2, 3])
    untrained = _final_distance(ac)
    rng = np.random.default_rng(123)
    s = rng.uniform(-1, 1, (k, 1))
    losses = []
    ac.episode_start()
    for t in range(1, steps + 1):
        a = ac.act(s)
        s2 = np.clip(s + 0.2 * a, -2, 2)
        ac.observe(s, a, -(s2[:, 0] ** 2), s2, np.zeros(k))
        losses.append(ac.update().critic_loss)
        s = s2
        if t % 50 == 0:
            s = rng.uniform(-1, 1, (k, 1))
            ac.episode_start()
    losses = np.array(losses)
    early, late = np.mean(losses[500:1000]), np.mean(losses[-500:])
    final = _final_distance(ac)
    assert untrained.mean() > 0.4
    assert final.max() < 0.3 and final.mean() < 0.15, final
    assert late < 0.1 * early, (early, late)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    cpu = ActorCritic(OBS, ACT, _cfg("td3"), [0, 1])
    gpu = ActorCritic(OBS, ACT, _cfg("td3"), [0, 1], device="cuda")
    _fill(cpu, 100)
    _fill(gpu, 100)
    for _ in range(20):
        cpu.update()
        gpu.update()
    for name, t in cpu.state_dict().items():
        torch.testing.assert_close(gpu.state_dict()[name], t, atol=1e-4, rtol=1e-3)
