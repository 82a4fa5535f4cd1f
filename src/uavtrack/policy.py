"""Trained policies outside training: load for evaluation, export for an onboard computer.

``load_policy`` reads a ``policy`` checkpoint of a run (all its agents) as a callable
obs (K, E, obs_dim) -> actions (K, E, 2). ``export_actor`` writes one agent's actor as plain
``nn.Linear``-layout weights (safetensors) plus a JSON card with the observation layout and
scaling; :class:`NumpyActor` runs it with NumPy alone, so the onboard side needs neither torch
nor this package's training code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uavtrack.agents.networks import EnsembleMLP, actor_sizes
from uavtrack.io import atomic_write_bytes, atomic_write_json, read_json
from uavtrack.train import checkpoint as ckpt


def resolve_policy_path(path: str | Path) -> Path:
    """A run directory means its ``policy`` checkpoint; anything else is a checkpoint path."""
    path = Path(path)
    if path.is_dir() and (path / "policy.json").exists():
        return path / "policy"
    if path.is_dir():
        raise ckpt.CheckpointError(f"{path} is a directory without policy.json: not a finished run")
    return path


@dataclass
class LoadedPolicy:
    """The deterministic actors of every agent of a checkpoint."""

    actor: EnsembleMLP
    meta: dict[str, Any]
    path: Path

    @property
    def num_agents(self) -> int:
        return self.actor.num_agents

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        k = self.num_agents
        x = torch.from_numpy(obs.reshape(k, -1, obs.shape[-1]))
        return self.actor(x).numpy().reshape(*obs.shape[:-1], -1)


def load_policy(path: str | Path, expect: dict[str, Any] | None = None) -> LoadedPolicy:
    """Load a saved policy; ``expect`` (e.g. obs_dim, observation) is checked against it."""
    state = ckpt.load_checkpoint(resolve_policy_path(path))
    meta = state.meta
    if expect:
        ckpt.check_compatible(meta, expect, checkpoint=str(state.path))
    try:
        sizes = actor_sizes(int(meta["obs_dim"]), int(meta["act_dim"]), meta["hidden"])
        k = int(meta["num_agents"])
    except (KeyError, TypeError, ValueError):
        raise ckpt.CheckpointError(f"{state.path} lacks the policy metadata (obs_dim, act_dim, "
                                   "hidden, num_agents): not a uavtrack policy") from None
    actor = EnsembleMLP(sizes, k, output="tanh")
    weights = {n.removeprefix("actor."): t for n, t in state.tensors.items()
               if n.startswith("actor.")}
    actor.load_state_dict(weights, what=f"actor of {state.path}")
    return LoadedPolicy(actor, meta, state.path)


def export_actor(policy: LoadedPolicy, agent: int, out: str | Path) -> Path:
    """Write agent ``agent``'s actor as ``<out>.safetensors`` + ``<out>.json``; returns the JSON."""
    from safetensors.numpy import save

    if not 0 <= agent < policy.num_agents:
        raise ValueError(f"agent must be in 0..{policy.num_agents - 1}, got {agent}")
    out = Path(out)
    single = policy.actor.agent(agent)
    tensors = {}
    for name, t in single.state_dict().items():
        layer, kind = name.split(".")
        array = t[0].numpy()
        # nn.Linear layout: weight (out, in), bias (out,).
        tensors[f"{layer}.{kind}"] = np.ascontiguousarray(array.T if kind == "weight" else array[0])
    weights_path = out.with_name(out.name + ".safetensors")
    atomic_write_bytes(weights_path, save(tensors))
    world = policy.meta.get("config", {}).get("world", {})
    card = {
        "format": "uavtrack-actor",
        "layers": len(single.sizes) - 1,
        "sizes": list(single.sizes),
        "activation": "relu",
        "output": "tanh",
        "weights": weights_path.name,
        "observation": policy.meta.get("observation", "paper"),
        "observation_scaling": {k: world.get(k) for k in (
            "position_scale", "v_min", "v_max", "detection_range", "sensor_range",
            "sensor_angles_deg")},
        "action_scaling": {"a_max": world.get("a_max"), "omega_max": world.get("omega_max")},
        "source": {"checkpoint": str(policy.path), "agent": agent,
                   "seed": policy.meta.get("seeds", [None] * policy.num_agents)[agent]},
    }
    return atomic_write_json(out.with_name(out.name + ".json"), card)


class NumpyActor:
    """An exported actor, run with NumPy only: ``NumpyActor.load(path)(obs) -> action``."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], card: dict[str, Any]):
        self.layers = layers
        self.card = card

    @classmethod
    def load(cls, path: str | Path) -> NumpyActor:
        from safetensors.numpy import load_file

        path = Path(path)
        card_path = path if path.suffix == ".json" else path.with_name(path.name + ".json")
        card = read_json(card_path, ckpt.CheckpointError)
        if not isinstance(card, dict) or card.get("format") != "uavtrack-actor":
            raise ckpt.CheckpointError(f"{card_path} is not an exported uavtrack actor")
        tensors = load_file(card_path.with_name(card["weights"]))
        layers = [(tensors[f"l{i}.weight"], tensors[f"l{i}.bias"]) for i in range(card["layers"])]
        return cls(layers, card)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w.T + b
            x = np.maximum(x, 0.0) if i < len(self.layers) - 1 else np.tanh(x)
        return x
