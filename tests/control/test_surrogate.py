"""The differentiable surrogate episode: gradients against finite differences, batching,
determinism, and its hard metrics."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control.surrogate import (
    PARAM_NAMES,
    SurrogateConfig,
    SurrogateParams,
    surrogate_episode,
    surrogate_noise,
)
from forte_torch.exceptions import ConfigError, ShapeError

D = torch.float64
SMALL = SurrogateConfig(steps=12, num_samples=8, horizon=4, start_height=0.006, success_consecutive=3)


def _theta(**kw) -> torch.Tensor:
    return SurrogateParams.from_values(**kw).vector()


def test_gradients_match_finite_differences():
    k = torch.tensor([100.0, 400.0], dtype=D)
    noise = surrogate_noise(SMALL, 2, [0, 1])

    def loss(theta):
        return surrogate_episode(SurrogateParams.from_vector(theta), k, SMALL, noise=noise).loss

    theta = _theta(temperature=5.0).requires_grad_(True)
    out = surrogate_episode(SurrogateParams.from_vector(theta), k, SMALL, noise=noise)
    assert bool(out.in_band.any()), "the small episode must reach the band for the test to mean anything"
    (grad,) = torch.autograd.grad(out.loss, theta)
    eps = 1e-6
    fd = torch.zeros(6, dtype=D)
    with torch.no_grad():
        for i in range(6):
            step = torch.zeros(6, dtype=D)
            step[i] = eps
            fd[i] = (loss(theta + step) - loss(theta - step)) / (2 * eps)
    assert bool((grad.abs() > 0).sum() >= 4), f"most parameters must move the loss: {dict(zip(PARAM_NAMES, grad.tolist(), strict=True))}"
    assert_close(grad, fd, rtol=1e-4, atol=1e-7)


def test_batch_equals_single_episodes_and_is_deterministic():
    k = torch.tensor([50.0, 800.0], dtype=D)
    p = SurrogateParams.from_values()
    both = surrogate_episode(p, k, SMALL, seeds=[3, 4])
    again = surrogate_episode(p, k, SMALL, seeds=[3, 4])
    assert_close(both.per_episode, again.per_episode, atol=0, rtol=0)
    for i, s in enumerate((3, 4)):
        one = surrogate_episode(p, k[i:i + 1], SMALL, seeds=[s])
        assert_close(one.per_episode, both.per_episode[i:i + 1])
        assert_close(one.force, both.force[i:i + 1])


def test_parameter_vector_round_trip_and_errors():
    p = SurrogateParams.from_values(eta0=0.3, lambda_e=2.0, rho=30.0, gamma=70.0, band_margin=0.1, temperature=4.0)
    q = SurrogateParams.from_vector(p.vector())
    for a, b in zip(p, q, strict=True):
        assert_close(a, b)
    with pytest.raises(ConfigError, match="band_margin"):
        SurrogateParams.from_values(band_margin=0.6)
    with pytest.raises(ShapeError, match="theta"):
        SurrogateParams.from_vector(torch.zeros(5, dtype=D))
    with pytest.raises(ShapeError, match="k must be"):
        surrogate_episode(p, torch.tensor(200.0, dtype=D), SMALL)


def test_default_episode_reaches_the_band_with_many_effective_samples():
    cfg = SurrogateConfig(steps=50, num_samples=32, horizon=8)
    out = surrogate_episode(SurrogateParams.from_values(temperature=10.0), torch.tensor([200.0], dtype=D), cfg)
    assert int(out.success_step[0]) > 0
    assert float(out.ess.mean()) > 0.1 * cfg.num_samples
    assert_close(out.sigma_n, torch.tensor([200.0], dtype=D), rtol=0.1, atol=0.0)
