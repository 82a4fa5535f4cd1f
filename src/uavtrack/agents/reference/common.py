"""What the reference learners share: the random streams, the networks, the soft update."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn


def seed_streams(seed: int, n: int = 5) -> list[np.random.SeedSequence]:
    """The agent's streams (docs/model.md §4.6). TD3, SAC (n = 5): 0 actor init, 1 critic init,
    2 exploration noise, 3 replay sampling, 4 TD3's target smoothing or the eps of SAC's
    update; PPO (n = 4): 0 actor init, 1 value init, 2 action sampling, 3 minibatches."""
    return np.random.SeedSequence(int(seed)).spawn(n)


def torch_generator(ss: np.random.SeedSequence) -> torch.Generator:
    return torch.Generator().manual_seed(int(ss.generate_state(1, np.uint64)[0]))


def mlp(sizes: tuple[int, ...], output: nn.Module, gen: torch.Generator) -> nn.Sequential:
    """Linear layers with ReLU between them and ``output`` last, in ``nn.Linear``'s default
    initialisation W, b ~ U(+-1/sqrt(fan_in)) drawn from ``gen``, layer by layer, W then b."""
    layers: list[nn.Module] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        lin = nn.Linear(n_in, n_out)
        nn.init.kaiming_uniform_(lin.weight, a=math.sqrt(5), generator=gen)
        nn.init.uniform_(lin.bias, -1 / math.sqrt(n_in), 1 / math.sqrt(n_in), generator=gen)
        layers += [lin, nn.ReLU()]
    return nn.Sequential(*layers[:-1], output)


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """theta' <- theta' + tau (theta - theta') = (1 - tau) theta' + tau theta."""
    with torch.no_grad():
        for pt, p in zip(target.parameters(), online.parameters(), strict=True):
            pt.lerp_(p, tau)
