"""Transfer learning (docs/model.md §4.3): what a run takes over from an earlier one.

Two kinds of carry-over, both used by ``uavtrack train --init`` and by curriculum stages:

- :func:`load_init`: the networks of a saved policy (any of ``PARTS``: actor, critic, their
  targets; a target not taken over starts as its online network), agent k from agent k or
  every agent from a single one;
- :func:`carry_over`: from the earlier run's last training checkpoint, what ``keep`` names:
  ``optimizer`` (Adam moments and steps), ``replay`` (the buffers; into a smaller or larger
  buffer, each agent's newest transitions), ``noise_schedule`` (the
  Gaussian episode index goes on from the earlier run's episode count).

What is not taken over starts fresh.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from uavtrack.agents.config import LearnerConfig
from uavtrack.agents.protocols import LearnerProtocol, OffPolicyLearner
from uavtrack.agents.state import OPTIM_PARTS
from uavtrack.config import WorldConfig
from uavtrack.errors import CheckpointError
from uavtrack.train import checkpoint as ckpt
from uavtrack.train.state import TrainingState

KEEPABLE = ("optimizer", "replay", "noise_schedule")


def load_init(learner: LearnerProtocol, init: ckpt.Checkpoint, parts: Sequence[str],
              world: WorldConfig) -> None:
    """Start ``learner`` from a saved policy: agent k from agent k, or all from a single one."""
    config = learner.configs[0]
    check_init(init, config, learner.num_agents, world)
    meta = init.meta
    tensors = init.tensors
    missing = sorted({n.split(".")[0] for n in learner.state_dict(parts)}
                     - {n.split(".")[0] for n in tensors})
    if missing:
        raise CheckpointError(
            f"{init.path} lacks {missing}: start from a training run's directory, or take "
            "the actor alone under a fresh critic (train --transfer actor; a stage's transfer "
            "= [\"actor\"]): a shipped policy holds the actor only")
    n = int(meta.get("num_agents", 1))
    if n != learner.num_agents:  # n == 1 (check_init)
        tensors = {name: t.expand(learner.num_agents, *t.shape[1:]).contiguous()
                   for name, t in tensors.items()}
    learner.load_state_dict(tensors, parts)
    # A target network not carried over starts as its online network, as at initialisation.
    for one in getattr(learner, "groups", [learner]):  # a GroupedLearner's groups
        for net in ("actor", "critic"):
            target = getattr(one, f"{net}_target", None)
            if net in parts and f"{net}_target" not in parts and target is not None:
                target.flat.copy_(getattr(one, net).flat)


def check_init(init: ckpt.Checkpoint, config: LearnerConfig, num_agents: int,
               world: WorldConfig) -> None:
    """CheckpointError unless a run of ``num_agents`` agents of ``config`` in ``world`` can
    start from ``init``: the same family of learner, networks that fit, as many agents or one.
    ``load_init`` checks this too; a command checks it before it touches its run directory."""
    meta = init.meta
    theirs = list(dict.fromkeys(str(a) for a in meta.get("algos") or []))  # each name once
    ours = config.algo
    if ("ppo" in theirs) != (ours == "ppo"):
        # PPO's networks (a value function of obs only, a log-std, observation statistics)
        # are not the off-policy learners' (critics of obs and action, targets).
        raise CheckpointError(f"{init.path} holds a {'/'.join(theirs) or 'unknown'} policy; a "
                              f"{ours} run cannot start from it: PPO transfers only to and from "
                              "PPO")
    if ("sac" in theirs) != (ours == "sac"):
        # SAC's actor has a log-std head and its alpha, and no target; its critics are soft.
        raise CheckpointError(f"{init.path} holds a {'/'.join(theirs) or 'unknown'} policy; a "
                              f"{ours} run cannot start from it: SAC transfers only to and from "
                              "SAC")
    ckpt.check_compatible(meta, {"obs_dim": world.obs_dim, "act_dim": 2,
                                 "observation": world.observation,
                                 "hidden": list(config.hidden),
                                 "twin_critics": bool(config.twin_critics)},
                          checkpoint=str(init.path))
    n = int(meta.get("num_agents", 1))
    if n not in (1, num_agents):
        raise CheckpointError(
            f"checkpoint {init.path} holds {n} agents but this run trains {num_agents}: use "
            "as many seeds, or a single-agent checkpoint")


def carry_over(learner: OffPolicyLearner, previous: ckpt.Checkpoint, keep: Sequence[str]) -> int:
    """Load what ``keep`` names from a previous run's training checkpoint into ``learner``;
    returns the Gaussian schedule offset the new run starts from (0 unless
    ``noise_schedule``)."""
    state = TrainingState.load(previous)
    k = int(state.policy.get("num_agents", -1))
    if k != learner.num_agents:
        raise CheckpointError(f"{previous.path} holds {k} agents, this run has "
                              f"{learner.num_agents}")
    if "optimizer" in keep:
        learner.load_state_dict(state.networks, OPTIM_PARTS)
    if "replay" in keep:  # a buffer of another capacity keeps the newest transitions
        learner.buffer.load_newest(state.learner.replay)
    if "noise_schedule" in keep:
        p = state.progress
        return p.noise_offset + int(p.episodes.max())
    return 0


def stage_sources(source_dir: Path, keep: Sequence[str]
                  ) -> tuple[ckpt.Checkpoint, ckpt.Checkpoint | None]:
    """The policy a stage starts from and, if ``keep`` asks for more, the training checkpoint
    of the same run to carry it from."""
    init = ckpt.load_checkpoint(source_dir / "policy")
    if not keep:
        return init, None
    carry = ckpt.latest_good_checkpoint(source_dir / "checkpoints")
    if carry is None:
        raise CheckpointError(f"keep = {list(keep)} needs a training checkpoint in "
                              f"{source_dir / 'checkpoints'}")
    return init, carry

