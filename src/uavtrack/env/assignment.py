"""Which UAV follows which target: the least-total-distance assignment, batched over worlds.

A UAV team of M over N targets: the targets are tiled ceil(M / N) times, so that with more UAVs
than targets every target gets a UAV before any gets a second, and each UAV is given one
column of the tiled targets (a rectangular linear assignment problem). For the small teams of
a tracking mission the optimum is found exactly by enumerating every injective map of the M
UAVs onto the columns once (24 maps for 4 x 4 or 3 x 2) and taking, per world, the cheapest:
one vectorised reduction for every world instead of a solver call per world. Larger teams fall
back to :func:`scipy.optimize.linear_sum_assignment` world by world.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from uavtrack.errors import ConfigError

MAX_ENUMERATED = 5040
"""Most injective maps enumerated (7!): beyond, the Hungarian solver per world is faster."""


def tiled_columns(num_uavs: int, num_targets: int) -> int:
    """Columns of the tiled target list: every target ceil(M / N) times."""
    return num_targets * -(-num_uavs // num_targets)


def injective_maps(num_uavs: int, num_targets: int) -> np.ndarray | None:
    """(P, M) every injective map of the M UAVs onto the tiled columns, or None when there are
    more than MAX_ENUMERATED."""
    columns = tiled_columns(num_uavs, num_targets)
    if math.perm(columns, num_uavs) > MAX_ENUMERATED:
        return None
    return np.array(list(itertools.permutations(range(columns), num_uavs)), dtype=np.int64)


def hungarian_solver() -> Any:
    """scipy's linear_sum_assignment, or a one-line error saying how to install it."""
    try:
        from scipy.optimize import linear_sum_assignment
    except ImportError:
        raise ConfigError("a team this large is assigned by scipy's Hungarian solver: "
                          "pip install 'uavtrack[multi]'") from None
    return linear_sum_assignment


def optimal_assignment(cost: np.ndarray, maps: np.ndarray | None = None) -> np.ndarray:
    """(W, M) the target of each UAV minimising the summed ``cost`` (W, M, N) of every world.
    ``maps``: :func:`injective_maps` of the shape, computed once by the caller."""
    w, m, n = cost.shape
    columns = tiled_columns(m, n)
    if maps is None:
        maps = injective_maps(m, n)
    if maps is None:
        linear_sum_assignment = hungarian_solver()

        tiled = cost[:, :, np.arange(columns) % n]
        out = np.empty((w, m), dtype=np.int64)
        for i in range(w):
            _, chosen = linear_sum_assignment(tiled[i])
            out[i] = chosen % n
        return out
    targets = maps % n  # (P, M)
    totals = cost[:, np.arange(m)[None, :], targets].sum(axis=2)  # (W, P)
    return targets[np.argmin(totals, axis=1)]


def assignment_cost(cost: np.ndarray, assigned: np.ndarray) -> np.ndarray:
    """(W,) the summed ``cost`` (W, M, N) of the assignment ``assigned`` (W, M)."""
    return np.take_along_axis(cost, assigned[:, :, None], axis=2)[:, :, 0].sum(axis=1)
