"""Test helper: one ensemble member as a plain torch module, the reference for EnsembleMLP."""

from __future__ import annotations

import torch
from torch import nn

from uavtrack.agents.networks import EnsembleMLP


def as_sequential(net: EnsembleMLP, member: int) -> nn.Sequential:
    """A plain nn.Sequential holding one member's weights (nn.Linear stores W transposed)."""
    layers: list[nn.Module] = []
    w = net.weights
    for i in range(len(w) // 2):
        lin = nn.Linear(*w[2 * i].shape[1:])
        with torch.no_grad():
            lin.weight.copy_(w[2 * i][member].T)
            lin.bias.copy_(w[2 * i + 1][member, 0])
        layers += [lin, nn.ReLU()]
    layers[-1] = nn.Tanh() if net.output == "tanh" else nn.Identity()
    return nn.Sequential(*layers)
