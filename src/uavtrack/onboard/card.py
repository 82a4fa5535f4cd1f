"""The exported actor card's format (``uavtrack export``): its format name, the weight layouts
and layer names, and what the card says of the layers and the observation normalisation."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uavtrack.errors import CheckpointError

__all__ = ["CARD_FORMAT", "NORMALIZED_LAYOUT", "SEQUENTIAL_LAYOUT", "card_input_clip",
           "card_layers", "card_normalization", "card_path_of", "layer_names",
           "normalizer_layer"]

CARD_FORMAT = "uavtrack-actor"
SEQUENTIAL_LAYOUT = "torch.nn.Sequential"
NORMALIZED_LAYOUT = "torch.nn.Sequential+Hardtanh"
"""``Sequential(Linear, Hardtanh, Linear, ReLU, ..., Linear, Tanh)``: the observation
normalisation as its first two modules (the module docstring); linear layer ``i`` is still
``f"{2 * i}.weight"``. A name of its own, so that a reader that knows only
:data:`SEQUENTIAL_LAYOUT` refuses it instead of putting a ReLU where the clip is."""


def normalizer_layer(mean: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(obs - mean) / std`` as a linear layer: weight ``diag(1 / std)``, bias ``-mean / std``
    (float32), the first layer of :data:`NORMALIZED_LAYOUT`."""
    scale = np.float32(1.0) / np.asarray(std, dtype=np.float32)
    return np.diag(scale), -(np.asarray(mean, dtype=np.float32) * scale)


def layer_names(i: int, layout: str | None = SEQUENTIAL_LAYOUT) -> tuple[str, str]:
    """Weight and bias names of linear layer ``i``: ("2i.weight", "2i.bias") in the
    ``nn.Sequential`` layouts, ("li.weight", "li.bias") in the older cards (``layout`` None)."""
    prefix = str(2 * i) if layout in (SEQUENTIAL_LAYOUT, NORMALIZED_LAYOUT) else f"l{i}"
    return f"{prefix}.weight", f"{prefix}.bias"


def card_path_of(path: str | Path) -> Path:
    """``STEM``, ``STEM.json`` -> ``STEM.json``."""
    path = Path(path)
    return path if path.suffix == ".json" else path.with_name(path.name + ".json")


def card_layers(tensors: Mapping[str, np.ndarray], card: Mapping[str, Any],
                 where: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    layout = card.get("layout")
    if layout not in (None, SEQUENTIAL_LAYOUT, NORMALIZED_LAYOUT):
        raise CheckpointError(f"{where}: unknown weight layout {layout!r}")
    try:
        sizes = [int(s) for s in card["sizes"]]
        n = int(card["layers"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{where}: the card lacks its layer sizes") from None
    if len(sizes) != n + 1 or n < 1:
        raise CheckpointError(f"{where}: {n} layers do not fit sizes {sizes}")
    layers = []
    for i in range(n):
        w_name, b_name = layer_names(i, layout)
        if w_name not in tensors or b_name not in tensors:
            raise CheckpointError(f"{where}: no tensors {w_name!r}/{b_name!r} "
                                  f"(holds {sorted(tensors)})")
        w, b = tensors[w_name], tensors[b_name]
        if w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
            raise CheckpointError(f"{where}: layer {i} has weight {w.shape} and bias {b.shape}; "
                                  f"the card's sizes {sizes} need {(sizes[i + 1], sizes[i])} "
                                  f"and {(sizes[i + 1],)}")
        layers.append((np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)))
    return layers


def card_input_clip(card: Mapping[str, Any]) -> np.float32 | None:
    """The clip of the Hardtanh after layer 0 in :data:`NORMALIZED_LAYOUT`, else None."""
    if card.get("layout") != NORMALIZED_LAYOUT:
        return None
    spec = card.get("observation_normalization")
    try:
        clip = np.float32(spec["clip"])  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"a {NORMALIZED_LAYOUT} card needs observation_normalization's "
                              "'clip'") from None
    if not clip > 0:
        raise CheckpointError(f"observation_normalization's clip must be positive, got {clip}")
    return clip


def card_normalization(card: Mapping[str, Any], obs_dim: int
                   ) -> tuple[np.ndarray, np.ndarray, np.float32] | None:
    """The card's observation normalisation as float32 (mean, std, clip) when the weights do
    not hold it (cards of the older layouts), or None."""
    spec = card.get("observation_normalization")
    if spec is None or card.get("layout") == NORMALIZED_LAYOUT:
        return None
    try:
        mean, std = (np.array(spec[k], dtype=np.float32) for k in ("mean", "std"))
        clip = np.float32(spec["clip"])
    except (KeyError, TypeError, ValueError):
        raise CheckpointError("the card's observation_normalization needs 'mean', 'std' and "
                              "'clip'") from None
    if mean.shape != (obs_dim,) or std.shape != (obs_dim,) or not np.all(std > 0):
        raise CheckpointError(f"the card's observation_normalization needs {obs_dim} means and "
                              f"{obs_dim} positive stds")
    return mean, std, clip
