"""Export a trained policy for an onboard computer: ``export_actor`` writes one agent's actor as
``torch.nn.Sequential``-layout weights (safetensors) or as an ONNX model, plus a JSON card with
the observation layout and scaling; a policy trained on normalised observations (PPO) is
exported with its normalisation as the network's first modules (``Linear``, ``Hardtanh``:
:data:`~uavtrack.onboard.NORMALIZED_LAYOUT`), so every form acts on the raw observation.
:class:`~uavtrack.onboard.NumpyActor` runs the safetensors form with NumPy alone: it lives in
:mod:`uavtrack.onboard`, which imports no torch, so the onboard side needs neither torch nor
this package's training code.
"""

from __future__ import annotations

import inspect
import json
import tempfile
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from uavtrack.config import WorldConfig
from uavtrack.errors import UsageError
from uavtrack.onboard import (
    CARD_FORMAT,
    NORMALIZED_LAYOUT,
    OBS_CLIP,
    SEQUENTIAL_LAYOUT,
    layer_names,
    normalizer_layer,
)
from uavtrack.policies.load import LoadedPolicy
from uavtrack.policies.saved import policy_task, tested_world_fields
from uavtrack.storage.files import atomic_write_bytes, atomic_write_json

if TYPE_CHECKING:
    from uavtrack.fallback import GuidanceFallback
    from uavtrack.safety import SafetyFilter

__all__ = ["EXPORT_FORMATS", "ONNX_OPSET", "ObsNormalizer", "actor_layers", "actor_sequential",
           "export_actor", "export_layers", "policy_module"]

EXPORT_FORMATS = ("safetensors", "onnx")
#: The ONNX opset of ``export_actor(..., format="onnx")``: fixed, so a file does not change with
#: the torch version that wrote it (Gemm, Relu, Tanh are in every opset since 7).
ONNX_OPSET = 17


def actor_layers(policy: LoadedPolicy, agent: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Agent ``agent``'s actor as (weight (out, in), bias (out,)) float32 arrays per layer."""
    if not 0 <= agent < policy.num_agents:
        raise UsageError(f"agent must be in 0..{policy.num_agents - 1}, got {agent}")
    # "l0.weight" (1, in, out), "l0.bias" (1, 1, out), ...
    state = policy.actor.agent(agent).state_dict()
    return [(np.ascontiguousarray(state[f"l{i}.weight"][0].numpy().T),
             np.ascontiguousarray(state[f"l{i}.bias"][0, 0].numpy()))
            for i in range(len(policy.actor.sizes) - 1)]


def export_layers(policy: LoadedPolicy, agent: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The linear layers of what agent ``agent`` computes from a raw observation:
    :func:`actor_layers`, after the normalisation layer of
    :func:`~uavtrack.onboard.normalizer_layer` for a policy with observation normalisation."""
    layers = actor_layers(policy, agent)
    if policy.obs_norm is None:
        return layers
    return [normalizer_layer(*(a[agent] for a in policy.obs_norm)), *layers]


class ObsNormalizer(torch.nn.Module):
    """``clip((obs - mean) / std, -10, 10)``: the observation normalisation of a PPO policy as
    one module (the exports hold it as ``Linear`` + ``Hardtanh``: :func:`actor_sequential`)."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, mean: np.ndarray, std: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("mean", torch.from_numpy(np.array(mean, dtype=np.float32)))
        self.register_buffer("std", torch.from_numpy(np.array(std, dtype=np.float32)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.clamp((obs - self.mean) / self.std, -OBS_CLIP, OBS_CLIP)


def policy_module(policy: LoadedPolicy, agent: int) -> torch.nn.Sequential:
    """What agent ``agent`` computes from a raw observation: :func:`actor_sequential` (which
    holds the observation normalisation of a policy that has one)."""
    return actor_sequential(policy, agent)


def actor_sequential(policy: LoadedPolicy, agent: int) -> torch.nn.Sequential:
    """Agent ``agent``'s actor as ``nn.Sequential(Linear, ReLU, ..., Linear, Tanh)`` (eval mode,
    no gradients): the module that the exported files describe. A policy with observation
    normalisation (PPO) gets it in front, as ``Linear(obs_dim, obs_dim)`` (weight
    ``diag(1 / std)``, bias ``-mean / std``) and ``Hardtanh(-10, 10)``: the module acts on the
    raw observation."""
    modules: list[torch.nn.Module] = []
    for w, b in export_layers(policy, agent):
        linear = torch.nn.Linear(w.shape[1], w.shape[0])
        with torch.no_grad():
            linear.weight.copy_(torch.from_numpy(w))
            linear.bias.copy_(torch.from_numpy(b))
        modules += [linear, torch.nn.ReLU()]
    if policy.obs_norm is not None:
        modules[1] = torch.nn.Hardtanh(-OBS_CLIP, OBS_CLIP)
    modules[-1] = torch.nn.Tanh()
    net = torch.nn.Sequential(*modules).eval()
    net.requires_grad_(False)
    return net


def _card(policy: LoadedPolicy, agent: int) -> dict[str, Any]:
    sizes = list(policy.actor.sizes)
    if policy.obs_norm is not None:  # the normalisation layer in front (NORMALIZED_LAYOUT)
        sizes.insert(0, sizes[0])
    world = policy.meta.get("config", {}).get("world", {})
    return {
        "format": CARD_FORMAT,
        "layers": len(sizes) - 1,
        "sizes": sizes,
        "activation": "relu",
        "output": "tanh",
        "observation": policy.meta.get("observation", "paper"),
        # the last k commands sent, newest first, after the mode's values (2k values)
        **({"observed_commands": world["observed_commands"]}
           if world.get("observed_commands") else {}),
        # the fields the scaling of the core values reads (uavtrack.observation_layout)
        "observation_scaling": {k: world.get(k) for k in
                                WorldConfig().observation_layout.scaling_fields()},
        "action_scaling": {"a_max": world.get("a_max"), "omega_max": world.get("omega_max")},
        # the task and test world of the policy: `uavtrack evaluate CARD` flies them
        **({"task": task} if (task := _recorded_task(policy)) else {}),
        "world": tested_world_fields(policy),
        "source": {"checkpoint": str(policy.path), "agent": agent,
                   "seed": policy.meta.get("seeds", [None] * policy.num_agents)[agent]},
        **({} if policy.obs_norm is None else {"observation_normalization": {
            "mean": policy.obs_norm[0][agent].tolist(), "std": policy.obs_norm[1][agent].tolist(),
            "clip": OBS_CLIP, "formula": "clip((obs - mean) / std, -clip, clip), float32",
            "in_network": "layer 0 (Linear: weight diag(1 / std), bias -mean / std), then "
                          "Hardtanh(-clip, clip)"}}),
    }


def _recorded_task(policy: LoadedPolicy) -> str | None:
    """The task of the run that trained ``policy``, None where it records none."""
    try:
        return policy_task(policy)
    except UsageError:
        return None


def export_actor(policy: LoadedPolicy, agent: int, out: str | Path,
                 format: str = "safetensors", shield: SafetyFilter | None = None,
                 fallback: GuidanceFallback | None = None) -> Path:
    """Write agent ``agent``'s actor for onboard use; returns the card ``<out>.json``.
    ``shield``: a safety filter whose parameters go into the card (``safety``), so that
    :class:`uavtrack.onboard.ShieldedActor` flies the actor through it with NumPy alone;
    ``fallback``: a guidance fallback whose parameters go into the card (``fallback``), which
    ``ShieldedActor`` and :meth:`GuidanceFallback.from_card` put in front of the actor.

    ``format="safetensors"`` writes ``<out>.safetensors``: the state dict of the
    ``nn.Sequential`` of :func:`actor_sequential` ("0.weight" (out, in), "0.bias", "2.weight",
    ...), which :class:`NumpyActor` and ``nn.Sequential.load_state_dict`` read as they are
    (layout :data:`~uavtrack.onboard.NORMALIZED_LAYOUT` for a policy with observation
    normalisation, else :data:`~uavtrack.onboard.SEQUENTIAL_LAYOUT`).
    ``format="onnx"`` writes ``<out>.onnx`` (opset :data:`ONNX_OPSET`, input "obs" of shape
    (batch, obs_dim) with a dynamic batch, output "action" (batch, act_dim); the card is also in
    its metadata as "uavtrack_card"); it needs the ``onnx`` extra.
    """
    if format not in EXPORT_FORMATS:
        raise UsageError(f"format must be one of {list(EXPORT_FORMATS)}, got {format!r}")
    out = Path(out)
    _check_export_target(policy, out, format)
    out.parent.mkdir(parents=True, exist_ok=True)  # --out deployment/actor: the folder too
    layers = export_layers(policy, agent)
    card = _card(policy, agent)
    if shield is not None:
        if shield.airframe.obs_dim != card["sizes"][0]:
            raise UsageError(f"the safety filter reads {shield.airframe.obs_dim} observation "
                             f"values but the actor takes {card['sizes'][0]}")
        card["safety"] = shield.to_card()
    if fallback is not None:
        card["fallback"] = fallback.to_card()
    if format == "onnx":
        onnx_path = out.with_name(out.name + ".onnx")
        card["onnx"] = {"file": onnx_path.name, "opset": ONNX_OPSET, "input": "obs",
                        "output": "action"}
        atomic_write_bytes(onnx_path, _onnx_bytes(policy_module(policy, agent), card))
    else:
        from safetensors.numpy import save

        tensors = {}
        for i, (w, b) in enumerate(layers):
            w_name, b_name = layer_names(i)
            tensors[w_name], tensors[b_name] = w, b
        weights_path = out.with_name(out.name + ".safetensors")
        atomic_write_bytes(weights_path, save(tensors))
        card["weights"] = weights_path.name
        card["layout"] = SEQUENTIAL_LAYOUT if policy.obs_norm is None else NORMALIZED_LAYOUT
    return atomic_write_json(out.with_name(out.name + ".json"), card)


def _check_export_target(policy: LoadedPolicy, out: Path, format: str) -> None:
    """Refuse, before writing anything, an export that would overwrite what it did not write:
    the policy's own files, a file that is no actor card, or the other format's card."""
    card_path = out.with_name(out.name + ".json")
    model = out.with_name(out.name + (".onnx" if format == "onnx" else ".safetensors"))
    own = {policy.path.resolve(), policy.path.with_suffix(".safetensors").resolve()}
    for target in (card_path, model):
        if target.resolve() in own:
            raise UsageError(f"--out {out} would overwrite {target}, which the policy is read "
                             "from; choose another stem")
    if card_path.exists():
        try:
            card = json.loads(card_path.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            card = None
        if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
            raise UsageError(f"{card_path} exists and is not an exported actor card; choose "
                             "another --out")
        other = "safetensors" if "weights" in card else "onnx"
        if ("onnx" in card) != (format == "onnx"):
            raise UsageError(f"{card_path} is the card of the {other} export of this stem; "
                             "give each format its own --out")
    elif model.exists():
        raise UsageError(f"{model} exists without its card {card_path.name}; choose another "
                         "--out")


def _onnx_bytes(net: torch.nn.Sequential, card: dict[str, Any]) -> bytes:
    try:
        import onnx
    except ImportError:
        raise UsageError("--format onnx needs the onnx package: pip install 'uavtrack[onnx]' "
                         "(or pip install onnx)") from None
    kwargs: dict[str, Any] = {}
    if "dynamo" in inspect.signature(torch.onnx.export).parameters:
        # The TorchScript exporter: exact for Linear/ReLU/Tanh, with no dependency past onnx
        # (the torch.export one needs onnxscript); torch >= 2.9 warns that it is deprecated.
        kwargs["dynamo"] = False
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        path = Path(tmp) / "actor.onnx"
        torch.onnx.export(net, (torch.zeros(1, int(card["sizes"][0])),), path,
                          input_names=["obs"], output_names=["action"],
                          opset_version=ONNX_OPSET,
                          dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}}, **kwargs)
        model = onnx.load(path)
    model.producer_name = "uavtrack"
    entry = model.metadata_props.add()
    entry.key, entry.value = "uavtrack_card", json.dumps(card, sort_keys=True)
    onnx.checker.check_model(model)
    return bytes(model.SerializeToString())
