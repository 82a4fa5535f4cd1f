"""What a learner's saved state holds, and how it goes in and out of a learner (``ActorCritic``,
``SAC``: each names its part's tensors in ``part_views``; SAC's are listed in agents/sac.py).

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

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from uavtrack.agents.networks import check_shapes

if TYPE_CHECKING:
    from uavtrack.agents.batched import BatchedLearner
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
def moment_views(part: str, opt: BatchedAdam,
                 named_views: Callable[[Tensor], dict[str, Tensor]]) -> dict[str, Tensor]:
    """``<part>.exp_avg.<name>`` and ``<part>.exp_avg_sq.<name>``: live views of an optimiser's
    moments, named as ``named_views`` names the parameter layout."""
    out = {}
    for moment, buf in (("exp_avg", opt.exp_avg), ("exp_avg_sq", opt.exp_avg_sq)):
        out.update({f"{part}.{moment}.{n}": v for n, v in named_views(buf).items()})
    return out


def state_dict(learner: BatchedLearner, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
    """Flat name -> tensor (see the module docstring), contiguous CPU copies."""
    state = {}
    for part in parts:
        for n, v in learner.part_views(part).items():
            state[n] = v.cpu().clone(memory_format=torch.contiguous_format)
        state.update({n: torch.from_numpy(a) for n, a in learner.part_integers(part).items()})
    return state


def load_state_dict(learner: BatchedLearner, state: Mapping[str, Tensor],
                    parts: Sequence[str] = PARTS) -> None:
    """Load the given parts from ``state`` (other names are ignored). Names and shapes are
    checked first; nothing is written unless every part fits."""
    plan = []
    for part in parts:
        target = learner.part_views(part)
        expected = {n: tuple(v.shape) for n, v in target.items()}
        expected.update({n: (learner.num_agents,) for n in learner.part_integers(part)})
        # A part's tensors are those named after it, and any other name it declares (SAC's
        # actor part also holds actor_log_std.* and log_ent_coef).
        given = {n: t for n, t in state.items() if n.startswith(part + ".") or n in expected}
        check_shapes(expected, given, f"{type(learner).__name__}.load_state_dict(part {part!r})")
        plan.append((part, target))
    for part, target in plan:
        for n, view in target.items():
            view.copy_(torch.as_tensor(state[n]).to(view.device, view.dtype))
        learner.load_part_integers(part, {
            n: np.asarray(torch.as_tensor(state[n]).cpu(), np.int64)
            for n in learner.part_integers(part)})


# --- replay, noise and generators -----------------------------------------------------------
def learner_state(learner: BatchedLearner) -> LearnerState:
    """Copies of the learner's replay buffers, noise state and generator states."""
    return LearnerState(
        counters={n: getattr(learner, n).copy() for n in COUNTERS},
        replay=learner.buffer.state_dict(),
        noise=learner.noise.state_arrays(),
        generators={name: [dict(g.bit_generator.state) for g in gens]
                    for name, gens in learner.generators().items()},
    )


def load_learner_state(learner: BatchedLearner, state: LearnerState) -> None:
    """Restore what :func:`learner_state` returned (ValueError naming what does not fit)."""
    what = f"{type(learner).__name__}.load_learner_state"
    learner.buffer.load_state_dict(state.replay)
    counters = {f"counters.{n}": a for n, a in state.counters.items()}
    check_shapes({n: (learner.num_agents,) for n in learner.part_integers("counters")}, counters,
                 what)
    load_state_dict(learner, {n: torch.as_tensor(np.asarray(a)) for n, a in counters.items()},
                    ["counters"])
    learner.noise.load_state_arrays(state.noise)
    restore_generators(learner.generators(), state.generators, learner.num_agents, what)


def restore_generators(gens: dict[str, list[np.random.Generator]],
                       saved: dict[str, list[dict[str, Any]]], num_agents: int,
                       what: str) -> None:
    """Set each named stream's per-agent generators to their saved states (ValueError naming
    what does not fit: other stream names, or not one state per agent)."""
    if set(saved) != set(gens):
        raise ValueError(f"{what}: generator streams {sorted(saved)}, expected {sorted(gens)}")
    for name, states in saved.items():
        if len(states) != num_agents:
            raise ValueError(f"{what}: {len(states)} {name!r} generator states for "
                             f"{num_agents} agents")
        for g, st in zip(gens[name], states, strict=True):
            g.bit_generator.state = dict(st)


# --- agents one by one ----------------------------------------------------------------------
def agent_state(learner: BatchedLearner, k: int, parts: Sequence[str] = PARTS) -> dict[str, Tensor]:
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
