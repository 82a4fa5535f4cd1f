"""Across-seed statistics (docs/model.md §5): percentile bootstrap CI, interquartile mean as in
rliable, a summary record, and "episodes until the return first stays above a threshold"."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["bootstrap_ci", "first_sustained_episode", "iqm", "summarize"]

# Resample in chunks of about this many values, so a large sample never needs a huge matrix.
_CHUNK_VALUES = 1_000_000


def _finite_1d(values: ArrayLike, what: str = "values") -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"{what} must be 1-D, got shape {array.shape}")
    if array.size == 0:
        raise ValueError(f"{what} is empty")
    if not np.isfinite(array).all():
        raise ValueError(f"{what} contains NaN or infinite entries")
    return array


def iqm(values: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the 25%-trimmed mean, defined as ``scipy.stats.trim_mean(x, 0.25)``
    (what rliable uses): sort, drop ``int(0.25 * n)`` values at each end, average the rest.

    ``axis=None`` flattens the input (rliable's convention); an int reduces along that axis.
    For ``[1, ..., 8]`` it is ``mean(3, 4, 5, 6) = 4.5``. Raises ``ValueError`` when empty.
    """
    array = np.asarray(values, dtype=float)
    if axis is None:
        array, axis = array.ravel(), 0
    n = array.shape[axis]
    if n == 0:
        raise ValueError("iqm of an empty sample")
    cut = int(0.25 * n)
    middle = np.sort(array, axis=axis).take(np.arange(cut, n - cut), axis=axis)
    result = middle.mean(axis=axis)
    return float(result) if np.ndim(result) == 0 else result


def _bootstrap_stats(
    values: np.ndarray, stat: Callable[..., Any], n_boot: int, rng: np.random.Generator
) -> np.ndarray:
    n = values.size
    rows = max(1, _CHUNK_VALUES // n)
    out = np.empty(n_boot)
    vectorised = True
    for start in range(0, n_boot, rows):
        stop = min(start + rows, n_boot)
        samples = values[rng.integers(0, n, size=(stop - start, n))]
        if vectorised:
            try:
                chunk = np.asarray(stat(samples, axis=1), dtype=float)
                vectorised = chunk.shape == (stop - start,)
            except TypeError:  # stat has no axis argument
                vectorised = False
        if not vectorised:
            chunk = np.array([float(stat(sample)) for sample in samples])
        out[start:stop] = chunk
    return out


def bootstrap_ci(
    values: ArrayLike,
    stat: Callable[..., Any] = np.mean,
    confidence: float = 0.95,
    n_boot: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval ``(low, high)`` of ``stat`` over ``values``.

    Resamples ``values`` with replacement ``n_boot`` times (generator seeded with ``seed``, so
    the result is reproducible) and returns the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` quantiles of the resampled statistic. ``stat`` is called as
    ``stat(samples, axis=1)`` when it accepts that, else once per resample. A single value
    gives ``(v, v)``. Raises ``ValueError`` for empty, non-1-D or non-finite values.
    """
    array = _finite_1d(values)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_boot < 1:
        raise ValueError(f"n_boot must be at least 1, got {n_boot}")
    if array.size == 1:
        v = float(array[0])
        return v, v
    boot = _bootstrap_stats(array, stat, n_boot, np.random.default_rng(seed))
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(low), float(high)


def bootstrap_diff_ci(
    a: ArrayLike, b: ArrayLike, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap CI ``(low, high)`` of ``mean(a) - mean(b)`` for two independent
    samples (e.g. the seeds of two learners), each resampled with replacement on its own side
    ``n_boot`` times from one generator seeded with ``seed``."""
    x, y = _finite_1d(a, "a"), _finite_1d(b, "b")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    rng = np.random.default_rng(seed)
    diff = (x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
            - y[rng.integers(0, y.size, (n_boot, y.size))].mean(axis=1))
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(diff, [alpha, 1.0 - alpha])
    return float(low), float(high)


def summarize(
    values: ArrayLike, confidence: float = 0.95, n_boot: int = 10_000, seed: int = 0
) -> dict[str, float | int]:
    """``n``, ``mean``, ``std`` (sample, ddof=1; 0.0 for one value), bootstrap CI of the mean
    (``ci_low``, ``ci_high``) and ``iqm`` of a 1-D sample of finite values (e.g. one number
    per training seed). All entries are plain Python numbers, ready for JSON."""
    array = _finite_1d(values)
    low, high = bootstrap_ci(array, np.mean, confidence, n_boot, seed)
    return {
        "n": int(array.size),
        "mean": float(array.mean()),
        "std": float(array.std(ddof=1)) if array.size > 1 else 0.0,
        "ci_low": low,
        "ci_high": high,
        "iqm": float(iqm(array)),
    }


def first_sustained_episode(
    curve: ArrayLike,
    threshold: float,
    window: int | None = None,
    episodes: Sequence[int] | np.ndarray | None = None,
) -> int | None:
    """The first point from which ``curve`` stays ``>= threshold``, or None if it never does.

    With ``window=None`` the curve must stay at or above the threshold for the rest of the
    curve (so the last point must be above it). With ``window=k`` it must stay there for ``k``
    consecutive points; a run cut short by the end of the curve does not count.
    The result is a position in ``curve``, or ``episodes[position]`` when ``episodes`` gives the
    training episode of each point (e.g. evaluations every 10 episodes).
    Raises ``ValueError`` for a non-1-D or non-finite curve or a window below 1.
    """
    array = np.asarray(curve, dtype=float)
    if array.ndim != 1:
        raise ValueError(f"curve must be 1-D, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError("curve contains NaN or infinite entries")
    if episodes is not None and len(episodes) != array.size:
        raise ValueError(f"episodes has {len(episodes)} entries, curve has {array.size}")
    if window is not None and window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    position = _sustained_from(array >= threshold, window)
    if position is None:
        return None
    return int(episodes[position]) if episodes is not None else position


def _sustained_from(above: np.ndarray, window: int | None) -> int | None:
    """The first position of ``above`` (a boolean curve) true to its end (``window=None``)
    or for ``window`` consecutive points, or None."""
    if window is None:
        below = np.flatnonzero(~above)
        if below.size == 0:
            return 0 if above.size else None
        if below[-1] < above.size - 1:
            return int(below[-1]) + 1
        return None
    run = 0
    for i, ok in enumerate(above):
        run = run + 1 if ok else 0
        if run == window:
            return i - window + 1
    return None
