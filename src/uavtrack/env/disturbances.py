"""Random processes of an imperfect world, on batches of N worlds (docs/model.md §8).

Every process is driven by white noise drawn at reset from the world's generator, one row per
step, so ``TrackingWorld.step`` stays free of random draws and a batch of worlds equals single
worlds seeded alike. The functions here advance the processes by one step.
"""

from __future__ import annotations

import math

import numpy as np


def gauss_markov_factor(dt: float, correlation_time: float) -> float:
    """phi = exp(-dt / tau) of a first-order Gauss-Markov process x' = phi x + sigma s w."""
    return math.exp(-dt / correlation_time)


def gauss_markov_drive(phi: float, sigma: np.ndarray | float, white: np.ndarray) -> np.ndarray:
    """The driving term sigma sqrt(1 - phi^2) w that keeps the stationary std at ``sigma``."""
    return np.asarray(sigma) * math.sqrt(1.0 - phi * phi) * white


def gilbert_elliott_rates(miss_probability: float, mean_burst: float) -> tuple[float, float]:
    """(P(detecting -> missing), P(missing -> detecting)) of a two-state chain whose stationary
    share of missing steps is ``miss_probability`` and whose runs of misses last ``mean_burst``
    steps on average (geometric: P(leave) = 1 / mean_burst)."""
    leave = 1.0 / mean_burst
    if miss_probability <= 0.0:
        return 0.0, leave
    return miss_probability * leave / (1.0 - miss_probability), leave


def gilbert_elliott_step(missing: np.ndarray, u: np.ndarray, enter: np.ndarray,
                         leave: np.ndarray) -> np.ndarray:
    """Next state of the chains: a uniform draw ``u`` per world decides each transition."""
    return np.where(missing, u >= leave, u < enter)


def first_order_lag(actual: np.ndarray, command: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Exact step of x' = (command - x) / tau for a command held over the step:
    x <- x + alpha (command - x), alpha = 1 - exp(-dt / tau)."""
    return actual + alpha * (command - actual)


def lag_alpha(dt: float, time_constant: float) -> float:
    """alpha of :func:`first_order_lag`; 1 (no lag) for a time constant of 0."""
    return 1.0 if time_constant <= 0.0 else 1.0 - math.exp(-dt / time_constant)
