"""What a learner's saved state holds, and how it goes in and out of an :class:`ActorCritic`.

Tensors by name, each with the agent dimension K first (safetensors-ready CPU copies), by part:

- ``actor``: ``actor.l0.weight`` (K, in, out), ``actor.l0.bias``, ``actor.l1.weight``, ...;
- ``critic``: ``critic.q0.l0.weight``, ... (TD3's twin: ``critic.q1.*``);
- ``actor_target``, ``critic_target``: as their online networks;
- ``actor_optim``, ``critic_optim``: the Adam moments ``<part>.exp_avg.<layer>`` and
  ``<part>.exp_avg_sq.<layer>``, and the step counts ``<part>.step`` (K,);
- ``counters``: ``counters.n_observed``, ``counters.n_updates``, ``counters.episode`` (K,) int64.

``PARTS`` (the networks) is what a policy file and transfer learning carry; ``ALL_PARTS`` adds
what continuing a run needs of the optimiser and counters. A resumable run needs a
:class:`LearnerState` on top: replay buffers, noise state and every random generator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents.networks import check_shapes

if TYPE_CHECKING:
    from uavtrack.agents.actor_critic import ActorCritic
    from uavtrack.agents.optim import BatchedAdam

PARTS = ("actor", "critic", "actor_target", "critic_target")
OPTIM_PARTS = ("actor_optim", "critic_optim")
COUNTERS = ("n_observed", "n_updates", "episode")
ALL_PARTS = (*PARTS, *OPTIM_PARTS, "counters")

GeneratorStates = dict[str, list[dict[str, Any]]]
"""Bit-generator states (JSON-able) by stream name, one per agent."""


@dataclass
class LearnerState:
    """What :meth:`ActorCritic.state_dict` (``ALL_PARTS``) lacks to continue a run exactly."""

    counters: dict[str, np.ndarray]
    """``n_observed``, ``n_updates``, ``episode`` (K,) int64 (also a part of ``state_dict``)."""
    replay: dict[str, np.ndarray]
    """The replay buffers: fields (K, capacity, dim), ``pos`` and ``size`` (K,)."""
    noise: dict[str, np.ndarray]
    """The exploration noise's internal state (e.g. ``ou_state`` (K, act_dim))."""
    generators: GeneratorStates
    """Streams ``replay``, ``smoothing``, ``noise.ou``, ``noise.gaussian`` (as the noise has)."""

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays under their checkpoint names (``counters.*``, ``replay.*``, ``noise.*``)."""
        return {**{f"counters.{n}": a for n, a in self.counters.items()},
                **{f"replay.{n}": a for n, a in self.replay.items()},
                **{f"noise.{n}": a for n, a in self.noise.items()}}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray],
                    generators: Mapping[str, Sequence[Mapping[str, Any]]]) -> LearnerState:
        """The inverse of :meth:`arrays` (other names are ignored)."""
        def part(prefix: str) -> dict[str, np.ndarray]:
            return {n.removeprefix(prefix): a for n, a in arrays.items() if n.startswith(prefix)}

        return cls(part("counters."), part("replay."), part("noise."),
                   {name: [dict(s) for s in states] for name, states in generators.items()})


# --- networks, optimiser and counters -------------------------------------------------------
def _optimizer(learner: ActorCritic, part: str) -> tuple[BatchedAdam, int]:
    """The optimiser of a part and its rows per agent (twin critics share a step count)."""
    if part == "actor_optim":
        return learner.actor_optim, 1
    return learner.critic_optim, learner.copies


def _views(learner: ActorCritic, part: str) -> dict[str, Tensor]:
    """name -> live view (K leading) of one part's tensors."""
    nets = {"actor": learner.actor, "critic": learner.critic,
            "actor_target": learner.actor_target, "critic_target": learner.critic_target}
    if part in nets:
        return {f"{part}.{n}": v for n, v in nets[part].named_views().items()}
    if part in OPTIM_PARTS:
        net = learner.actor if part == "actor_optim" else learner.critic
        opt, _ = _optimizer(learner, part)
        out = {}
        for moment, buf in (("exp_avg", opt.exp_avg), ("exp_avg_sq", opt.exp_avg_sq)):
            out.update({f"{part}.{moment}.{n}": v for n, v in net.named_views(buf).items()})
        return out
    if part == "counters":
        return {}
    raise ValueError(f"unknown state part {part!r}; expected one of {ALL_PARTS}")


def _integers(learner: ActorCritic, part: str) -> dict[str, np.ndarray]:
    """name -> (K,) int64 copy of the part's counters."""
    if part == "counters":
        return {f"counters.{n}": getattr(learner, n).copy() for n in COUNTERS}
    if part in OPTIM_PARTS:
        opt, copies = _optimizer(learner, part)
        return {f"{part}.step": opt.steps[::copies].copy()}
    return {}


def state_dict(learner: ActorCritic, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
    """Flat name -> tensor (see the module docstring), contiguous CPU copies."""
    state = {}
    for part in parts:
        for n, v in _views(learner, part).items():
            state[n] = v.cpu().clone(memory_format=torch.contiguous_format)
        state.update({n: torch.from_numpy(a) for n, a in _integers(learner, part).items()})
    return state


def load_state_dict(learner: ActorCritic, state: Mapping[str, Tensor],
                    parts: Sequence[str] = PARTS) -> None:
    """Load the given parts from ``state`` (other names are ignored). Names and shapes are
    checked first; nothing is written unless every part fits."""
    plan = []
    for part in parts:
        target = _views(learner, part)
        expected = {n: tuple(v.shape) for n, v in target.items()}
        expected.update({n: (learner.num_agents,) for n in _integers(learner, part)})
        given = {n: t for n, t in state.items() if n.startswith(part + ".")}
        check_shapes(expected, given, f"ActorCritic.load_state_dict(part {part!r})")
        plan.append((part, target))
    for part, target in plan:
        for n, view in target.items():
            view.copy_(torch.as_tensor(state[n]).to(view.device, view.dtype))
        ints = {n: np.asarray(torch.as_tensor(state[n]).cpu(), np.int64)
                for n in _integers(learner, part)}
        if part == "counters":
            for n in COUNTERS:
                getattr(learner, n)[:] = ints[f"counters.{n}"]
            learner.noise.set_episode(np.maximum(learner.episode, 0))
        elif part in OPTIM_PARTS:
            opt, copies = _optimizer(learner, part)
            opt.steps[:] = np.repeat(ints[f"{part}.step"], copies)


# --- replay, noise and generators -----------------------------------------------------------
def _generators(learner: ActorCritic) -> dict[str, list[np.random.Generator]]:
    gens = {"replay": learner.replay_rngs, "smoothing": learner.smoothing_rngs}
    gens.update({f"noise.{n}": g for n, g in learner.noise.generators().items()})
    return gens


def learner_state(learner: ActorCritic) -> LearnerState:
    """Copies of the learner's replay buffers, noise state and generator states."""
    return LearnerState(
        counters={n: getattr(learner, n).copy() for n in COUNTERS},
        replay=learner.buffer.state_dict(),
        noise=learner.noise.state_arrays(),
        generators={name: [dict(g.bit_generator.state) for g in gens]
                    for name, gens in _generators(learner).items()},
    )


def load_learner_state(learner: ActorCritic, state: LearnerState) -> None:
    """Restore what :func:`learner_state` returned (ValueError naming what does not fit)."""
    what = "ActorCritic.load_learner_state"
    learner.buffer.load_state_dict(state.replay)
    counters = {f"counters.{n}": a for n, a in state.counters.items()}
    check_shapes({n: (learner.num_agents,) for n in _integers(learner, "counters")}, counters, what)
    load_state_dict(learner, {n: torch.as_tensor(np.asarray(a)) for n, a in counters.items()},
                    ["counters"])
    learner.noise.load_state_arrays(state.noise)
    gens = _generators(learner)
    if set(state.generators) != set(gens):
        raise ValueError(f"{what}: generator streams {sorted(state.generators)}, expected "
                         f"{sorted(gens)}")
    for name, states in state.generators.items():
        if len(states) != learner.num_agents:
            raise ValueError(f"{what}: {len(states)} {name!r} generator states for "
                             f"{learner.num_agents} agents")
        for g, st in zip(gens[name], states, strict=True):
            g.bit_generator.state = dict(st)


# --- agents one by one ----------------------------------------------------------------------
def agent_state(learner: ActorCritic, k: int, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
    """Agent k's state as a K=1 dict (same names, leading dimension 1)."""
    if not 0 <= k < learner.num_agents:
        raise IndexError(f"agent {k} out of range for {learner.num_agents} agents")
    return {n: t[k : k + 1].clone() for n, t in state_dict(learner, parts).items()}


def stack_agent_states(states: Sequence[Mapping[str, Tensor]]) -> dict[str, Tensor]:
    """Concatenate per-agent state dicts (each with leading dimension K_i) along agents."""
    if not states:
        raise ValueError("stack_agent_states needs at least one state dict")
    names = list(states[0])
    for i, s in enumerate(states):
        if set(s) != set(names):
            diff = sorted(set(s) ^ set(names))
            raise ValueError(f"state {i} and state 0 hold different tensors: {diff}")
    return {n: torch.cat([torch.as_tensor(s[n]) for s in states]) for n in names}
