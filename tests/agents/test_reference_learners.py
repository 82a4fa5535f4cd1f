"""The fused batched learners equal the readable reference learners (agents/reference/).

Agent k of a fused learner (K agents, stacked weights, hand-derived gradients, ``BatchedAdam``)
and the reference built with agent k's seed and config (one agent, autograd, ``torch.optim``)
start from the same weights bit for bit (the same init from the same streams), draw the same
exploration noise, replay indices, smoothing / sampling noise and minibatches, and are fed the
same transitions; after every update their losses, and at the end all their weights, agree to
float32 rounding. The differences are rounding only: the fused backward sums in another order,
and ``BatchedAdam`` folds Adam's bias corrections into two scalars.

Tolerances, relative, measured on this machine (one torch thread) at the end of each run; the
bounds below leave 10x-100x room:
- weights: ||fused - reference|| / ||reference|| per network, max over networks and agents;
- losses: |fused - reference| / max(|reference|, 1), max over updates and agents (relative
  for the large ones, absolute for those near 0, as the actor's -Q on a fresh critic);
- actions: the same, max over steps, agents and action dimensions.
``pytest -s`` prints the errors of each run.
"""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from _nets import as_sequential

from uavtrack.agents import ActorCritic, LearnerConfig
from uavtrack.agents.networks import EnsembleMLP
from uavtrack.agents.ppo import PPOLearner, Rollout
from uavtrack.agents.reference.ppo import PPO
from uavtrack.agents.reference.sac import SAC as RefSAC
from uavtrack.agents.reference.td3 import TD3
from uavtrack.agents.sac import SAC

OBS, ACT = 12, 2
RTOL = {  # measured maxima in the comments (CPU, torch 2.13, one thread)
    "td3": {"weights": 1e-5,  # 1.9e-7 (ddpg, mn-ddpg), 1.7e-7 (td3)
            "losses": 1e-5,  # 3.1e-7, 3.0e-7
            "actions": 1e-5},  # 5.9e-7, 1.8e-7
    "sac": {"weights": 1e-5,  # 2.1e-7
            "losses": 1e-4,  # 3.4e-6
            "actions": 1e-5},  # 2.7e-7
    "ppo": {"weights": 1e-5,  # 1.6e-7
            "losses": 1e-5,  # 2.3e-7
            "actions": 1e-5,  # 4.8e-7 (sample, log-probability, value, normalised obs)
            "advantages": 1e-5},  # 2.4e-7 (and returns)
}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _vector(params) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in params])


def _fused_net(net: EnsembleMLP, member: int) -> torch.Tensor:
    """A member's weights in nn.Linear order (W as (out, in), then b), flattened."""
    return _vector(as_sequential(net, member).parameters())


def _rel(got: torch.Tensor, ref: torch.Tensor) -> float:
    return float((got - ref).norm() / ref.norm())


def _err(got: float | np.ndarray, ref: float | np.ndarray) -> float:
    """max |got - ref| / max(|ref|, 1); NaN (no such step) must meet NaN."""
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    ok = ~np.isnan(ref)
    return float(np.max(np.abs(got - ref)[ok] / np.maximum(np.abs(ref[ok]), 1.0), initial=0.0))


# --- off-policy: DDPG, MN-DDPG, TD3 (one ActorCritic), SAC ---------------------------------------
def _off_policy_pairs(fused, refs) -> dict[str, float]:
    """Relative weight error per network kind, max over agents."""
    err: dict[str, float] = {}

    def put(name: str, value: float) -> None:
        err[name] = max(err.get(name, 0.0), value)

    copies = fused.copies if isinstance(fused, ActorCritic) else 2  # SAC: twin critics
    for k, ref in enumerate(refs):
        if isinstance(ref, TD3):
            put("actor", _rel(_fused_net(fused.actor, k), _vector(ref.actor.parameters())))
            put("actor_target", _rel(_fused_net(fused.actor_target, k),
                                     _vector(ref.actor_target.parameters())))
        else:
            got = torch.cat([_fused_net(fused.actor, k), fused.log_alpha[k]])
            put("actor", _rel(got, _vector([*ref.actor.parameters(), ref.log_alpha])))
        for j in range(copies):
            put("critic", _rel(_fused_net(fused.critic, k * copies + j),
                               _vector(ref.critics[j].parameters())))
            put("critic_target", _rel(_fused_net(fused.critic_target, k * copies + j),
                                      _vector(ref.critic_targets[j].parameters())))
    return err


def _run_off_policy(fused, refs, steps: int, seed: int = 0) -> dict[str, float]:
    """Drive both on the same random transitions (the fused learner's actions stored in both);
    returns the largest relative errors of the weights, losses and actions."""
    rng = np.random.default_rng(seed)
    k = fused.num_agents
    for err in _off_policy_pairs(fused, refs).values():
        assert err == 0.0  # the same initial weights, bit for bit
    loss_err = act_err = 0.0
    for t in range(steps):
        if t % 50 == 0:
            fused.episode_start()
            for ref in refs:
                ref.episode_start()
        obs = rng.normal(size=(k, OBS)).astype(np.float32)
        action = fused.act(obs)
        greedy = fused.policy_numpy(obs)
        for i, ref in enumerate(refs):  # the same noise, on weights equal to rounding
            act_err = max(act_err, _err(action[i], ref.act(obs[i])),
                          _err(greedy[i], ref.act(obs[i], explore=False)))
        reward, next_obs = rng.normal(size=k), rng.normal(size=(k, OBS)).astype(np.float32)
        terminated = rng.random(k) < 0.1
        fused.observe(obs, action, reward, next_obs, terminated)
        out = fused.update()
        for i, ref in enumerate(refs):
            ref.observe(obs[i], action[i], reward[i], next_obs[i], terminated[i])
            ref_out = ref.update()
            if ref_out is None:
                assert np.isnan(out.critic_loss[i])
                continue
            for name, value in ref_out._asdict().items():
                loss_err = max(loss_err, _err(getattr(out, name)[i], value))
    weights = max(_off_policy_pairs(fused, refs).values())
    return {"weights": weights, "losses": loss_err, "actions": act_err}


BASE = dict(batch_size=32, buffer_size=150, learning_starts=40)
TD3_FAMILY = {
    # one learner of DDPG and MN-DDPG agents (they share shapes), per-agent hyperparameters
    "ddpg, mn-ddpg": [LearnerConfig(algo="ddpg", **BASE),
                      LearnerConfig(algo="mn-ddpg", actor_lr=1e-3, tau=0.05, **BASE),
                      LearnerConfig(algo="mn-ddpg", gamma=0.9, critic_warmup=20, **BASE)],
    "td3": [LearnerConfig(algo="td3", **BASE),
            LearnerConfig(algo="td3", actor_lr=1e-3, critic_lr=3e-4, tau=0.02, policy_delay=3,
                          **BASE),
            LearnerConfig(algo="td3", target_policy_noise=0.5, target_noise_clip=0.3,
                          start_when_full=True, **BASE)],
}


@pytest.mark.parametrize("family", TD3_FAMILY)
def test_actor_critic_equals_reference_td3_per_agent(family):
    configs = TD3_FAMILY[family]
    seeds = [3, 4, 5]
    fused = ActorCritic(OBS, ACT, configs, seeds)
    refs = [TD3(OBS, ACT, c, s) for c, s in zip(configs, seeds, strict=True)]
    err = _run_off_policy(fused, refs, steps=240)
    print(family, err)
    assert err["weights"] < RTOL["td3"]["weights"], err
    assert err["losses"] < RTOL["td3"]["losses"], err
    assert err["actions"] < RTOL["td3"]["actions"], err


def test_sac_equals_reference_sac_per_agent():
    configs = [LearnerConfig(algo="sac", **BASE),
               LearnerConfig(algo="sac", lr=1e-3, tau=0.02, target_entropy=-1.0, **BASE),
               LearnerConfig(algo="sac", learn_ent_coef=False, ent_coef=0.05, gamma=0.9, **BASE)]
    seeds = [7, 8, 9]
    fused = SAC(OBS, ACT, configs, seeds)
    refs = [RefSAC(OBS, ACT, c, s) for c, s in zip(configs, seeds, strict=True)]
    err = _run_off_policy(fused, refs, steps=240)
    print("sac", err)
    assert err["weights"] < RTOL["sac"]["weights"], err
    assert err["losses"] < RTOL["sac"]["losses"], err
    assert err["actions"] < RTOL["sac"]["actions"], err


# --- PPO ---------------------------------------------------------------------------------------
W, STEPS = 4, 16  # worlds per agent, steps per rollout
PPO_BASE = dict(n_worlds=W, n_steps=STEPS, minibatch_size=16)  # n_epochs: 10, the default
PPO_CONFIGS = [
    LearnerConfig(algo="ppo", **PPO_BASE),
    LearnerConfig(algo="ppo", lr=1e-3, clip_range=0.1, clip_range_vf=0.2, ent_coef=0.01,
                  vf_coef=1.0, gae_lambda=0.9, gamma=0.95, max_grad_norm=0.1,
                  log_std_init=-0.5, **PPO_BASE),
]


def _ppo_weights(fused: PPOLearner, refs: list[PPO]) -> float:
    err = 0.0
    for k, ref in enumerate(refs):
        err = max(err, _rel(_fused_net(fused.actor, k), _vector(ref.actor.parameters())),
                  _rel(_fused_net(fused.critic, k), _vector(ref.value.parameters())),
                  _rel(fused.log_std()[k], ref.log_std.detach()))
    return err


def _run_ppo(fused: PPOLearner, refs: list[PPO], iterations: int, seed: int = 0
             ) -> tuple[dict[str, float], np.ndarray]:
    """Rollouts of random observations (scaled and shifted, so the normaliser matters) and
    rewards, with the fused learner's samples stored; each agent's slice goes to its reference."""
    assert _ppo_weights(fused, refs) == 0.0  # the same initial weights, bit for bit
    rng = np.random.default_rng(seed)
    k = fused.num_agents
    active = np.ones(k, dtype=bool)
    part = [slice(i * W, (i + 1) * W) for i in range(k)]

    def new_obs() -> np.ndarray:
        return (3.0 * rng.normal(size=(k * W, OBS)) + 1.0).astype(np.float32)

    obs = new_obs()
    fused.record_obs_statistics(obs, active)
    for i, ref in enumerate(refs):
        ref.observe(obs[part[i]])
    err = {"actions": 0.0, "losses": 0.0, "advantages": 0.0}
    clipped = np.zeros(k, dtype=bool)
    for _ in range(iterations):
        roll = Rollout.empty(STEPS, k * W, OBS, ACT)
        for t in range(STEPS):
            acting = fused.act(obs)
            for i, ref in enumerate(refs):
                mine = ref.act(obs[part[i]])
                for name in ("sample", "log_prob", "value", "obs"):
                    err["actions"] = max(err["actions"], _err(getattr(acting, name)[part[i]],
                                                              getattr(mine, name)))
            obs = new_obs()
            fused.record_obs_statistics(obs, active)
            for i, ref in enumerate(refs):
                ref.observe(obs[part[i]])
            roll.obs[t], roll.actions[t], roll.values[t] = acting.obs, acting.sample, acting.value
            roll.log_probs[t] = acting.log_prob
            roll.rewards[t] = rng.normal(size=k * W)
            roll.dones[t] = rng.random(k * W) < 0.1
        adv, ret = fused.advantages(roll, fused.normalized(obs))
        losses = fused.update(roll, adv, ret, active)
        clipped |= losses.clip_fraction > 0
        for i, ref in enumerate(refs):
            p = part[i]
            ref_adv, ref_ret = ref.advantages(roll.rewards[:, p], roll.values[:, p],
                                              roll.dones[:, p], obs[p])
            err["advantages"] = max(err["advantages"], _err(adv[:, p], ref_adv),
                                    _err(ret[:, p], ref_ret))
            mine = ref.update(roll.obs[:, p], roll.actions[:, p], roll.log_probs[:, p],
                              roll.values[:, p], adv[:, p], ret[:, p])
            assert mine.keys() == losses._asdict().keys()
            for name, value in mine.items():
                err["losses"] = max(err["losses"], _err(getattr(losses, name)[i], value))
    return {"weights": _ppo_weights(fused, refs), **err}, clipped


def test_ppo_learner_equals_reference_ppo_per_agent():
    seeds = [0, 1]
    fused = PPOLearner(OBS, ACT, PPO_CONFIGS, seeds)
    refs = [PPO(OBS, ACT, c, s) for c, s in zip(PPO_CONFIGS, seeds, strict=True)]
    err, clipped = _run_ppo(fused, refs, iterations=3)
    print("ppo", err)
    assert clipped.all()  # the clipped surrogate's branch was taken, by both agents
    assert err.keys() == RTOL["ppo"].keys()
    for name, value in err.items():
        assert value < RTOL["ppo"][name], (name, err)


# --- the comparison can fail ---------------------------------------------------------------------
def _changed(cfg: LearnerConfig, **change) -> LearnerConfig:
    return dataclasses.replace(cfg, **change)


@pytest.mark.parametrize("learner", ["td3", "sac", "ppo"])
def test_a_changed_hyperparameter_breaks_the_equality(learner):
    """A reference whose agent 1 differs in one hyperparameter, by a few percent, is told apart:
    its weights or losses differ by far more than the tolerance."""
    if learner == "ppo":
        configs = PPO_CONFIGS
        fused = PPOLearner(OBS, ACT, configs, [0, 1])
        refs = [PPO(OBS, ACT, configs[0], 0),
                PPO(OBS, ACT, _changed(configs[1], clip_range=0.09), 1)]
        err, _ = _run_ppo(fused, refs, iterations=2)
    else:
        configs = TD3_FAMILY["td3"][:2] if learner == "td3" else [
            LearnerConfig(algo="sac", **BASE), LearnerConfig(algo="sac", **BASE)]
        change = dict(critic_lr=3.3e-4) if learner == "td3" else dict(gamma=0.98)
        seeds = [3, 4]
        fused = (ActorCritic if learner == "td3" else SAC)(OBS, ACT, configs, seeds)
        ref_cls = TD3 if learner == "td3" else RefSAC
        refs = [ref_cls(OBS, ACT, configs[0], 3),
                ref_cls(OBS, ACT, _changed(configs[1], **change), 4)]
        err = _run_off_policy(fused, refs, steps=120)
    print(learner, err)
    assert max(err[name] / RTOL[learner][name] for name in err) > 100, err


# --- what the reference may import ---------------------------------------------------------------
REFERENCE = Path(__file__).resolve().parents[2] / "src" / "uavtrack" / "agents" / "reference"
ALLOWED = ("uavtrack.agents.config", "uavtrack.agents.noise", "uavtrack.agents.reference",
           "uavtrack.agents.obs_normalization")
"""The only uavtrack modules the reference imports: never the fused learners it is checked
against (their networks, optimiser, replay), nor train, cli, experiments."""


def test_reference_imports_only_config_noise_and_itself():
    files = sorted(REFERENCE.glob("*.py"))
    assert {p.stem for p in files} >= {"td3", "sac", "ppo"}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                if name.startswith("uavtrack"):
                    assert name.startswith(ALLOWED), f"{path.name} imports {name}"


def test_importing_uavtrack_does_not_import_the_reference():
    code = ("import sys, uavtrack, uavtrack.agents; "
            "print([m for m in sys.modules if m.startswith('uavtrack.agents.reference')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
