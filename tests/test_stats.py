import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from uavtrack.stats import (
    bootstrap_ci,
    bootstrap_diff_ci,
    first_sustained_episode,
    iqm,
    summarize,
)


def _trim_mean_by_hand(values, proportion=0.25):
    """scipy.stats.trim_mean's definition, written out."""
    ordered = sorted(values)
    cut = int(proportion * len(ordered))
    kept = ordered[cut : len(ordered) - cut]
    return sum(kept) / len(kept)


def test_iqm_of_one_to_eight():
    assert iqm(np.arange(1, 9)) == 4.5  # mean of 3, 4, 5, 6
    assert iqm([8, 1, 7, 2, 6, 3, 5, 4]) == 4.5


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 10, 13])
def test_iqm_matches_trim_mean_definition(n):
    values = np.random.default_rng(n).normal(size=n)
    assert iqm(values) == pytest.approx(_trim_mean_by_hand(values.tolist()), rel=1e-12)


def test_iqm_axis_and_flatten():
    data = np.arange(16.0).reshape(2, 8)
    np.testing.assert_allclose(iqm(data, axis=1), [3.5, 11.5])
    assert iqm(data) == pytest.approx(_trim_mean_by_hand(data.ravel().tolist()))
    with pytest.raises(ValueError):
        iqm([])


def test_bootstrap_ci_of_known_sample_matches_normal_approximation():
    sample = np.random.default_rng(42).normal(10.0, 3.0, size=50)
    low, high = bootstrap_ci(sample)
    assert low < sample.mean() < high
    normal_half_width = 1.959964 * sample.std(ddof=1) / math.sqrt(sample.size)
    assert (high - low) / 2 == pytest.approx(normal_half_width, rel=0.1)
    assert (low + high) / 2 == pytest.approx(sample.mean(), abs=0.1 * normal_half_width)


def test_bootstrap_diff_ci_matches_normal_approximation_of_two_samples():
    rng = np.random.default_rng(7)
    a, b = rng.normal(5.0, 2.0, size=60), rng.normal(3.0, 1.0, size=40)
    low, high = bootstrap_diff_ci(a, b)
    diff = a.mean() - b.mean()
    se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    assert (high - low) / 2 == pytest.approx(1.959964 * se, rel=0.1)
    assert (low + high) / 2 == pytest.approx(diff, abs=0.1 * se)
    assert bootstrap_diff_ci(a, b, seed=1) == bootstrap_diff_ci(a, b, seed=1)
    assert bootstrap_diff_ci([2.0, 2.0], [0.5]) == (1.5, 1.5)  # nothing to resample
    with pytest.raises(ValueError, match="b is empty"):
        bootstrap_diff_ci(a, [])


def test_bootstrap_ci_is_reproducible_and_confidence_widens():
    sample = np.random.default_rng(0).normal(size=20)
    assert bootstrap_ci(sample, seed=3) == bootstrap_ci(sample, seed=3)
    low90, high90 = bootstrap_ci(sample, confidence=0.9)
    low99, high99 = bootstrap_ci(sample, confidence=0.99)
    assert low99 < low90 < high90 < high99


def test_bootstrap_ci_with_non_vectorised_stat_matches_vectorised():
    sample = np.random.default_rng(1).normal(size=9)
    looped = bootstrap_ci(sample, stat=lambda x: float(np.median(x)), n_boot=500)
    assert looped == bootstrap_ci(sample, stat=np.median, n_boot=500)
    low, high = bootstrap_ci(sample, stat=iqm, n_boot=500)
    assert low <= iqm(sample) <= high


def test_bootstrap_ci_edge_cases():
    assert bootstrap_ci([3.5]) == (3.5, 3.5)
    assert bootstrap_ci([2.0, 2.0, 2.0]) == pytest.approx((2.0, 2.0))
    for bad in ([], [1.0, float("nan")], [1.0, float("inf")], [[1.0, 2.0]]):
        with pytest.raises(ValueError):
            bootstrap_ci(bad)
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci([1.0, 2.0], confidence=1.0)


def test_summarize():
    summary = summarize([1.0, 2.0, 3.0, 4.0, 10.0], n_boot=2000)
    assert summary["n"] == 5
    assert summary["mean"] == 4.0
    assert summary["std"] == pytest.approx(np.std([1, 2, 3, 4, 10], ddof=1))
    assert summary["iqm"] == pytest.approx(3.0)
    assert summary["ci_low"] <= 4.0 <= summary["ci_high"]
    assert all(type(v) in (int, float) for v in summary.values())
    assert summarize([5.0])["std"] == 0.0
    assert summarize([5.0])["ci_low"] == summarize([5.0])["ci_high"] == 5.0


finite_samples = hnp.arrays(
    np.float64,
    st.integers(1, 30),
    elements=st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False),
)


@settings(max_examples=60, deadline=None)
@given(finite_samples, st.sampled_from([0.5, 0.9, 0.95]))
def test_bootstrap_ci_lies_within_the_sample_range(values, confidence):
    # Every resampled mean is a convex combination of the values, so the interval is inside
    # [min, max] (up to rounding in the mean's sum); the percentile bootstrap does NOT promise
    # that it contains the sample mean.
    low, high = bootstrap_ci(values, confidence=confidence, n_boot=500)
    tol = 1e-9 * (1.0 + np.abs(values).max())
    assert values.min() - tol <= low <= high <= values.max() + tol


@settings(max_examples=60, deadline=None)
@given(finite_samples)
def test_iqm_lies_between_quartile_values(values):
    ordered = np.sort(values)
    cut = int(0.25 * values.size)
    tol = 1e-9 * (1.0 + np.abs(values).max())
    assert ordered[cut] - tol <= iqm(values) <= ordered[values.size - cut - 1] + tol


def test_first_sustained_episode_rest_of_curve():
    curve = [0, 5, 12, 3, 11, 15, 20]
    assert first_sustained_episode(curve, 10) == 4
    assert first_sustained_episode(curve, 0) == 0
    assert first_sustained_episode(curve, 12) == 5  # equality counts as "above"
    assert first_sustained_episode([0, 20, 5], 10) is None  # drops at the end
    assert first_sustained_episode([1, 2, 3], 10) is None
    assert first_sustained_episode([], 10) is None


def test_first_sustained_episode_window():
    curve = [0, 12, 12, 3, 11, 15, 20, 1]
    assert first_sustained_episode(curve, 10, window=2) == 1
    assert first_sustained_episode(curve, 10, window=3) == 4
    assert first_sustained_episode(curve, 10, window=4) is None
    assert first_sustained_episode([0, 11, 12], 10, window=3) is None  # run cut by the end
    assert first_sustained_episode(curve, 10, window=1) == 1


def test_first_sustained_episode_maps_to_episode_numbers():
    evals = [0.0, 50.0, 300.0, 310.0, 305.0]
    episodes = [0, 10, 20, 30, 40]
    assert first_sustained_episode(evals, 290.0, episodes=episodes) == 20
    with pytest.raises(ValueError, match="episodes"):
        first_sustained_episode(evals, 290.0, episodes=episodes[:-1])
    with pytest.raises(ValueError):
        first_sustained_episode([1.0, float("nan")], 0.0)
    with pytest.raises(ValueError, match="window"):
        first_sustained_episode(evals, 0.0, window=0)
