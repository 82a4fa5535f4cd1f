"""Exploration noise (model §4.2): OU and Gaussian laws against closed forms, batching, streams."""

from __future__ import annotations

import numpy as np
import pytest

from uavtrack.agents.noise import (
    GaussianDecayNoise,
    MixedNoise,
    NoNoise,
    OrnsteinUhlenbeckNoise,
    make_noise,
    make_rngs,
)


def _run(noise, steps: int) -> np.ndarray:
    return np.stack([noise.sample() for _ in range(steps)])  # (T, K, A)


@pytest.mark.parametrize(("beta", "sigma", "mean"), [(0.1, 0.2, 0.0), (0.3, 0.5, 0.25)])
def test_ou_stationary_law(beta, sigma, mean):
    # 100 chains x 2 dims in parallel; the chains are independent, so they pool.
    k, burn, steps = 100, 150, 1500
    ou = OrnsteinUhlenbeckNoise(k, 2, beta=beta, sigma=sigma, mean=mean, rngs=make_rngs(range(k)))
    x = _run(ou, burn + steps)[burn:]
    var = sigma**2 / (1.0 - (1.0 - beta) ** 2)
    assert var == pytest.approx(sigma**2 / (beta * (2.0 - beta)))
    # Effective sample size ~ N (1 - rho) / (1 + rho): 300k draws, rho = 0.9 -> ~16k.
    assert x.mean() == pytest.approx(mean, abs=4 * np.sqrt(var / 15_000))
    assert x.var() == pytest.approx(var, rel=0.05)
    c = x - x.mean()
    rho = (c[1:] * c[:-1]).mean() / c.var()
    assert rho == pytest.approx(1.0 - beta, abs=0.01)


def test_ou_reset_zeroes_only_masked_agents():
    ou = OrnsteinUhlenbeckNoise(4, 2, rngs=make_rngs(range(4)))
    _run(ou, 20)
    before = ou.state.copy()
    assert np.all(before != 0)
    ou.reset(np.array([True, False, True, False]))
    assert np.all(ou.state[[0, 2]] == 0)
    np.testing.assert_array_equal(ou.state[[1, 3]], before[[1, 3]])
    ou.reset()
    assert np.all(ou.state == 0)


def test_ou_mask_freezes_other_agents():
    ou = OrnsteinUhlenbeckNoise(2, 2, rngs=make_rngs([5, 6]))
    alone = OrnsteinUhlenbeckNoise(1, 2, rngs=make_rngs([6]))
    for t in range(30):
        mask = np.array([t % 3 == 0, True])
        out = ou.sample(mask)
        if not mask[0]:
            assert np.all(out[0] == 0)
        np.testing.assert_array_equal(out[1], alone.sample()[0])


def test_ou_per_agent_parameters_and_mean_shapes():
    ou = OrnsteinUhlenbeckNoise(
        3, 2, beta=[0.1, 0.5, 1.0], sigma=[0.0, 0.0, 0.0], mean=[1.0, -1.0, 2.0],
        rngs=make_rngs(range(3)),
    )
    x = ou.sample()
    np.testing.assert_allclose(x[:, 0], [0.1, -0.5, 2.0])
    ou2 = OrnsteinUhlenbeckNoise(2, 2, sigma=0.0, mean=np.array([[1.0, 2.0], [3.0, 4.0]]),
                                 rngs=make_rngs(range(2)), beta=1.0)
    np.testing.assert_allclose(ou2.sample(), [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match="beta"):
        OrnsteinUhlenbeckNoise(1, 2, beta=0.0, rngs=make_rngs([0]))
    with pytest.raises(ValueError, match="mean"):
        OrnsteinUhlenbeckNoise(2, 2, mean=np.zeros(5), rngs=make_rngs(range(2)))
    with pytest.raises(ValueError, match="one Generator per agent"):
        OrnsteinUhlenbeckNoise(2, 2, rngs=make_rngs([0]))


def test_gaussian_schedule_matches_closed_form():
    g = GaussianDecayNoise(4, 2, sigma0_sq=0.5, delta=0.001, rngs=make_rngs(range(4)))
    episodes = np.array([0, 100, 700, 3000])
    g.set_episode(episodes)
    np.testing.assert_allclose(g.variance(), 0.5 * np.exp(-0.001 * episodes), rtol=1e-12)
    x = _run(g, 20_000)  # independent draws: relative SE of a variance ~ sqrt(2 / 40k) = 0.7 %
    np.testing.assert_allclose(x.var(axis=(0, 2)), g.variance(), rtol=0.04)
    np.testing.assert_allclose(x.mean(axis=(0, 2)), 0.0, atol=4 * np.sqrt(0.5 / 40_000))
    assert abs(np.corrcoef(x[1:, 0, 0], x[:-1, 0, 0])[0, 1]) < 0.03  # white noise


def test_gaussian_constant_when_delta_zero():
    g = GaussianDecayNoise(1, 2, sigma0_sq=0.01, delta=0.0, rngs=make_rngs([0]))
    g.set_episode(np.array([10_000]))
    assert g.variance()[0] == pytest.approx(0.01)


def test_mixed_is_sum_of_parts_and_parts_have_own_streams():
    kw = dict(ou_beta=0.1, ou_sigma=0.2, sigma0_sq=0.5, delta=0.001)
    mixed = make_noise("mixed", 3, 2, make_rngs([1, 2, 3]), **kw)
    ou = make_noise("ou", 3, 2, make_rngs([1, 2, 3]), **kw)
    gauss = make_noise("gaussian", 3, 2, make_rngs([1, 2, 3]), **kw)
    assert isinstance(mixed, MixedNoise)
    for e in range(5):
        episode = np.full(3, 10 * e)
        for n in (mixed, ou, gauss):
            n.reset()
            n.set_episode(episode)
        for _ in range(10):
            np.testing.assert_array_equal(mixed.sample(), ou.sample() + gauss.sample())
    # Changing the Gaussian's parameters does not shift the OU draws.
    other = make_noise("mixed", 3, 2, make_rngs([1, 2, 3]), sigma0_sq=0.0)
    ou2 = make_noise("ou", 3, 2, make_rngs([1, 2, 3]))
    np.testing.assert_array_equal(_run(other, 50), _run(ou2, 50))


def test_agent_stream_independent_of_batch():
    for kind in ("ou", "gaussian", "mixed"):
        batch = make_noise(kind, 3, 2, make_rngs([7, 8, 9]))
        alone = make_noise(kind, 1, 2, make_rngs([8]))
        np.testing.assert_array_equal(_run(batch, 100)[:, 1], _run(alone, 100)[:, 0])
    with pytest.raises(AssertionError):  # different seeds do give different streams
        np.testing.assert_array_equal(
            _run(make_noise("ou", 1, 2, make_rngs([7])), 5),
            _run(make_noise("ou", 1, 2, make_rngs([8])), 5),
        )


def test_none_and_bad_kind():
    n = make_noise("none", 2, 2, make_rngs([0, 1]))
    assert isinstance(n, NoNoise)
    assert np.all(n.sample() == 0) and n.sample().shape == (2, 2)
    with pytest.raises(ValueError, match="noise kind"):
        make_noise("pink", 2, 2, make_rngs([0, 1]))
