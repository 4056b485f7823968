"""Tests of the eq. (3) cost terms and the penetration definition."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control.cost import CostParams, cost_terms, penetration, predicted_force
from forte_torch.exceptions import ConfigError, ShapeError

DOWN = [0.0, 0.0, -1.0]


def _params(**kw):
    base = dict(q=[10.0, 20.0, 30.0], lambda_e=0.5, rho=2.0, gamma=3.0, f_min=2.0, f_max=4.0,
                normal=DOWN, goal=[0.0, 0.0, -0.02], dtype=torch.float64)
    base.update(kw)
    return CostParams.create(**base)


def test_penetration_zero_out_of_contact_and_full_vector_in_contact():
    xc = torch.tensor([[0.1, 0.2, 0.3]], dtype=torch.float64)
    n = torch.tensor([DOWN], dtype=torch.float64)
    pos = torch.tensor([[[0.1, 0.2, 0.31],      # 1 cm above: out of contact
                         [0.1, 0.2, 0.30],      # exactly at the surface: out (d = 0)
                         [0.11, 0.19, 0.295]]],  # 5 mm past the surface, offset laterally
                       dtype=torch.float64)
    d = penetration(pos, xc, n)
    expected = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.01, -0.01, -0.005]]],
                            dtype=torch.float64)
    assert_close(d, expected)


def test_penetration_respects_normal_direction():
    xc = torch.zeros(1, 3, dtype=torch.float64)
    n = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)   # wall pushed along +x
    pos = torch.tensor([[[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]]], dtype=torch.float64)
    assert_close(penetration(pos, xc, n), torch.tensor([[[0.01, 0.0, 0.0], [0.0, 0.0, 0.0]]],
                                                          dtype=torch.float64))


def test_terms_match_hand_computation():
    sigma = torch.tensor([[[200.0, 10.0, 0.0], [10.0, 100.0, 5.0], [0.0, 5.0, 300.0]]],
                         dtype=torch.float64)
    p = _params()
    xc = torch.zeros(1, 3, dtype=torch.float64)
    x = torch.tensor([0.002, -0.001, -0.01], dtype=torch.float64)
    terms = cost_terms(x.reshape(1, 1, 1, 3), p, xc, sigma)
    delta = x                                                # in contact: n.x = 0.01 > 0
    sd = sigma[0] @ delta
    f = abs(float(-sd[2]))
    err = x - torch.tensor([0.0, 0.0, -0.02], dtype=torch.float64)
    assert_close(terms.tracking.reshape(()), (err * err * torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64)).sum())
    assert_close(terms.energy.reshape(()), 0.5 * delta @ sd)
    assert_close(terms.force_upper.reshape(()), torch.tensor(2.0 * max(f - 4.0, 0.0) ** 2, dtype=torch.float64))
    assert_close(terms.contact.reshape(()), torch.tensor(3.0 * max(2.0 - f, 0.0) ** 2, dtype=torch.float64))
    assert_close(terms.total, terms.tracking + terms.energy + terms.force_upper + terms.contact)
    assert_close(predicted_force(delta.reshape(1, 3), sigma, p.normal), torch.tensor([f], dtype=torch.float64))


def test_out_of_contact_terms():
    sigma = 500 * torch.eye(3, dtype=torch.float64)
    p = _params(f_min=1.5)
    x = torch.tensor([[[[0.0, 0.0, 0.05]]]], dtype=torch.float64)
    t = cost_terms(x, p, torch.zeros(3, dtype=torch.float64), sigma)
    assert_close(t.energy, torch.zeros_like(t.energy))
    assert_close(t.force_upper, torch.zeros_like(t.energy))
    assert_close(t.contact, torch.full_like(t.energy, 3.0 * 1.5**2))   # gamma F_min^2


def test_batched_shapes_and_per_problem_weights():
    g = torch.Generator().manual_seed(1)
    b, n, h = 3, 5, 4
    pos = 0.02 * torch.randn(b, n, h, 3, generator=g, dtype=torch.float64)
    sig = torch.stack([k * torch.eye(3, dtype=torch.float64) for k in (50.0, 200.0, 800.0)])
    p = _params(lambda_e=torch.tensor([0.1, 1.0, 2.0], dtype=torch.float64),
                gamma=torch.tensor([0.0, 1.0, 5.0], dtype=torch.float64))
    xc = torch.zeros(b, 3, dtype=torch.float64)
    terms = cost_terms(pos, p, xc, sig)
    assert terms.motion is None                   # no motion goal
    for t in terms[:5]:
        assert t.shape == (b, n, h)
    for i in range(b):
        single = cost_terms(pos[i:i + 1], p.index(i), xc[i], sig[i])
        for tb, ts in zip(terms[:5], single[:5], strict=True):
            assert_close(tb[i:i + 1], ts)


def test_gradients_in_every_weight_and_sigma():
    g = torch.Generator().manual_seed(2)
    pos = (0.01 * torch.randn(2, 4, 3, 3, generator=g, dtype=torch.float64)) - torch.tensor([0, 0, 0.01], dtype=torch.float64)
    xc = torch.zeros(2, 3, dtype=torch.float64)
    a = torch.randn(2, 3, 3, generator=g, dtype=torch.float64)
    sig0 = 100 * (a @ a.mT + torch.eye(3, dtype=torch.float64))

    def f(q, lam, rho, gam, fmin, fmax, sig):
        p = CostParams(q=q, lambda_e=lam, rho=rho, gamma=gam, f_min=fmin, f_max=fmax,
                       normal=torch.tensor([DOWN, DOWN], dtype=torch.float64),
                       goal=torch.zeros(2, 3, dtype=torch.float64))
        return cost_terms(pos, p, xc, sig).total.sum()

    args = (torch.tensor([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]], dtype=torch.float64),
            torch.tensor([0.5, 1.0], dtype=torch.float64), torch.tensor([1.0, 2.0], dtype=torch.float64),
            torch.tensor([2.0, 1.0], dtype=torch.float64), torch.tensor([0.5, 1.0], dtype=torch.float64),
            torch.tensor([1.0, 1.5], dtype=torch.float64), sig0)
    args = tuple(t.clone().requires_grad_(True) for t in args)
    assert torch.autograd.gradcheck(f, args)
    grads = torch.autograd.grad(f(*args), args)
    for gr in grads:
        assert float(gr.abs().sum()) > 0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(rho=-1.0), "rho"),
        (dict(f_min=5.0, f_max=4.0), "f_max >= f_min"),
        (dict(normal=[0.0, 0.0, -2.0]), "unit"),
        (dict(q=[1.0, -1.0, 0.0]), "q"),
        (dict(gamma=float("nan")), "gamma"),
    ],
)
def test_cost_params_validation(kw, match):
    with pytest.raises(ConfigError, match=match):
        _params(**kw)


def test_cost_params_shape_errors():
    with pytest.raises(ShapeError, match="goal"):
        _params(goal=[0.0, 0.0])
    with pytest.raises(ShapeError, match="batch"):
        _params(rho=torch.ones(2, dtype=torch.float64), gamma=torch.ones(3, dtype=torch.float64))
    with pytest.raises(ShapeError, match="sigma_hat"):
        cost_terms(torch.zeros(1, 1, 1, 3, dtype=torch.float64), _params(), torch.zeros(3, dtype=torch.float64),
                   torch.eye(2, dtype=torch.float64))


def test_scalar_q_broadcasts_and_stack():
    p = _params(q=5.0)
    assert_close(p.q, torch.full((1, 3), 5.0, dtype=torch.float64))
    both = CostParams.stack([p, _params()])
    assert both.batch_size == 2
    assert_close(both.index(1).q, _params().q)


def test_fused_horizon_cost_equals_reference():
    from forte_torch.control.cost import horizon_cost_terms

    g = torch.Generator().manual_seed(9)
    b, n, h = 2, 6, 5
    pos = 0.02 * torch.randn(b, n, h, 3, generator=g, dtype=torch.float64)
    xc = torch.tensor([[0.0, 0.0, 0.001], [0.01, 0.0, -0.002]], dtype=torch.float64)
    a = torch.randn(b, 3, 3, generator=g, dtype=torch.float64)
    sig = 100 * (a @ a.mT) + 50 * torch.eye(3, dtype=torch.float64)
    p = _params(goal=torch.tensor([[0.0, 0.01, -0.02], [0.0, 0.0, 0.0]], dtype=torch.float64),
                f_min=0.5, f_max=1.0)
    ref = cost_terms(pos, p, xc, sig).sum_horizon()
    rel = (pos - xc.reshape(b, 1, 1, 3)).transpose(1, 2)
    fused = horizon_cost_terms(rel, p, xc, sig)
    for tf, tr in zip(fused, ref, strict=True):
        assert_close(tf, tr)
