"""Tests of the Energy-Aware MPPI: weights, seeds, batching, the gamma claim, gradients, bad input."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control.cost import CostParams, CostTerms, penetration, predicted_force
from forte_torch.control.mppi import EnergyAwareMPPI, MPPIConfig, mppi_step
from forte_torch.control.noise import noise_factor
from forte_torch.control.rollout import ContactState, osc_settling_fraction, predict_step
from forte_torch.exceptions import ConfigError

F64 = torch.float64
DOWN = [0.0, 0.0, -1.0]
PRIOR = torch.tensor([0.0, 0.0, -0.01])


def _state(k=200.0, z=0.01, dtype=torch.float32, b=1):
    sig = torch.as_tensor(k, dtype=dtype).reshape(-1, 1, 1) * torch.eye(3, dtype=dtype)
    return ContactState.create(x_ee=torch.tensor([0.0, 0.0, z], dtype=dtype).expand(b, 3),
                               x_contact=torch.zeros(3, dtype=dtype), sigma_hat=sig,
                               k_c=450.0, alpha=osc_settling_fraction(0.05))


def _params(gamma=10.0, band=(2.8, 5.2), dtype=torch.float32, **kw):
    base = dict(q=[100.0, 100.0, 0.0], lambda_e=1.0, rho=10.0, gamma=gamma, f_min=band[0],
                f_max=band[1], normal=DOWN, goal=[0.0, 0.0, 0.0], dtype=dtype)
    base.update(kw)
    return CostParams.create(**base)


def _closed_loop(k, gamma, band, steps=40, num_samples=128, seed=0):
    """Run the planner against its own model as the plant; returns predicted forces [N]."""
    st = _state(k=k)
    p = _params(gamma=gamma, band=band)
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=num_samples, seed=seed))
    forces = []
    for _ in range(steps):
        r = mppi.step(st, p, PRIOR)
        assert bool(torch.isfinite(r.action).all())
        x = predict_step(st, p.normal, r.action)
        st = ContactState(x_ee=x, x_contact=st.x_contact, sigma_hat=st.sigma_hat, k_c=st.k_c, alpha=st.alpha)
        forces.append(predicted_force(penetration(x.unsqueeze(1), st.x_contact, p.normal),
                                      st.sigma_hat, p.normal)[0, 0])
    return torch.stack(forces)


def test_defaults_match_paper():
    c = MPPIConfig()
    assert (c.num_samples, c.horizon, c.dt) == (128, 24, 0.05)
    assert c.num_warm == 64


def test_weights_sum_to_one_and_shapes():
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=16, horizon=5))
    r = mppi.step(_state(b=2), _params(), PRIOR)
    assert r.weights.shape == (2, 16) and r.costs.shape == (2, 16)
    assert r.plan.shape == (2, 5, 3) and r.action.shape == (2, 3)
    assert r.samples.shape == (2, 16, 5, 3)
    assert_close(r.weights.sum(-1), torch.ones(2))
    assert bool((r.weights >= 0).all())
    assert bool(r.valid.all())
    # weights are exp(-(S - min S)/lambda), normalised
    w = torch.exp(-(r.costs - r.costs.min(-1, keepdim=True).values) / 0.05)
    assert_close(r.weights, w / w.sum(-1, keepdim=True))
    assert_close(r.costs, r.cost_terms.total)
    assert_close(r.plan, torch.einsum("bn,bnhd->bhd", r.weights, r.samples))
    assert bool((r.samples.abs() <= 0.05 + 1e-7).all())


def test_warm_start_halves():
    cfg = MPPIConfig(num_samples=8, horizon=3, noise_std=1e-4)
    mppi = EnergyAwareMPPI(cfg)
    nominal = torch.full((1, 3, 3), 0.02)
    r = mppi.step(_state(z=0.5), _params(), PRIOR, nominal=nominal)
    assert_close(r.samples[0, 0], nominal[0])                       # noise-free nominal
    assert_close(r.samples[0, 4], PRIOR.expand(3, 3))               # noise-free prior
    assert_close(r.samples[0, :4], nominal.expand(4, 3, 3), atol=1e-3, rtol=0)
    assert_close(r.samples[0, 4:], PRIOR.expand(4, 3, 3), atol=1e-3, rtol=0)
    # the stored plan is shifted by one step at the next call, with the prior appended
    plan = r.plan.clone()
    r2 = mppi.step(_state(z=0.5), _params(), PRIOR)
    assert_close(r2.samples[0, 0], torch.cat([plan[0, 1:], PRIOR.reshape(1, 3)]))


def test_deterministic_under_seed():
    a = EnergyAwareMPPI(MPPIConfig(seed=7))
    b = EnergyAwareMPPI(MPPIConfig(seed=7))
    c = EnergyAwareMPPI(MPPIConfig(seed=8))
    for _ in range(3):
        ra, rb, rc = (m.step(_state(), _params(), PRIOR) for m in (a, b, c))
    assert torch.equal(ra.plan, rb.plan) and torch.equal(ra.weights, rb.weights)
    assert not torch.equal(ra.plan, rc.plan)
    a.reset()
    ra2 = a.step(_state(), _params(), PRIOR)
    b2 = EnergyAwareMPPI(MPPIConfig(seed=7))
    assert torch.equal(ra2.plan, b2.step(_state(), _params(), PRIOR).plan)


def test_batched_equals_loop_of_singles():
    b, n, h = 3, 32, 6
    g = torch.Generator().manual_seed(0)
    noise = torch.randn(b, n, h, 3, generator=g, dtype=F64)
    plan = 0.01 * torch.randn(b, h, 3, generator=g, dtype=F64)
    prior = torch.tensor([[0.0, 0.0, -0.01], [0.0, 0.0, -0.02], [0.005, 0.0, -0.01]], dtype=F64)
    st = _state(k=torch.tensor([50.0, 200.0, 800.0]), dtype=F64, b=3)
    p = _params(gamma=torch.tensor([0.0, 5.0, 10.0]), band=(2.0, 6.0), dtype=F64)
    kw = dict(noise_l=0.01 * torch.eye(3, dtype=F64), max_offset=torch.full((3,), 0.05, dtype=F64),
              num_samples=n, num_warm=n // 2, temperature=0.05)
    batched = mppi_step(plan, prior, st, p, noise=noise, **kw)
    for i in range(b):
        single = mppi_step(plan[i:i + 1], prior[i:i + 1], st.index(i), p.index(i), noise=noise[i:i + 1], **kw)
        assert_close(batched.plan[i:i + 1], single.plan)
        assert_close(batched.weights[i:i + 1], single.weights)
        assert_close(batched.costs[i:i + 1], single.costs)
        for tb, ts in zip(batched.cost_terms, single.cost_terms, strict=True):
            if tb is None:  # the motion term, absent without a motion goal
                assert ts is None
                continue
            assert_close(tb[i:i + 1], ts)


def test_gamma_zero_avoids_contact_gamma_positive_holds_band():
    band = (2.8, 5.2)
    f0 = _closed_loop(200.0, 0.0, band)[-10:]
    f1 = _closed_loop(200.0, 10.0, band)[-10:]
    assert float(f0.max()) < 0.05                    # gamma = 0: energy is minimised by not touching
    assert float(f1.min()) >= band[0] and float(f1.max()) <= band[1]


@pytest.mark.slow
@pytest.mark.parametrize(("k", "band"), [(50.0, (0.7, 1.3)), (800.0, (11.2, 20.8))])
def test_gamma_claim_other_stiffness(k, band):
    f0 = _closed_loop(k, 0.0, band)[-10:]
    f1 = _closed_loop(k, 10.0, band)[-10:]
    assert float(f0.max()) < 0.05
    assert float(f1.min()) >= band[0] and float(f1.max()) <= band[1]


def test_expected_cost_gradients_match_finite_differences():
    n, h = 12, 4
    g = torch.Generator().manual_seed(5)
    noise = torch.randn(1, n, h, 3, generator=g, dtype=F64)
    st = _state(k=300.0, z=-0.011, dtype=F64)
    st = ContactState(x_ee=st.x_ee, x_contact=st.x_contact,
                      sigma_hat=torch.tensor([[[300.0, 20.0, 5.0], [20.0, 250.0, 0.0], [5.0, 0.0, 400.0]]], dtype=F64),
                      k_c=st.k_c, alpha=st.alpha)
    prior = torch.tensor([[0.0, 0.0, -0.01]], dtype=F64)
    kw = dict(noise_l=0.003 * torch.eye(3, dtype=F64), max_offset=torch.full((3,), 0.05, dtype=F64),
              num_samples=n, num_warm=n // 2, temperature=2.0, include_nominal=False)

    def expected(lam, rho, gam, q, nominal):
        p = CostParams(q=q, lambda_e=lam, rho=rho, gamma=gam, f_min=torch.tensor([4.5], dtype=F64),
                       f_max=torch.tensor([4.7], dtype=F64), normal=torch.tensor([DOWN], dtype=F64),
                       goal=torch.tensor([[0.001, 0.0, -0.01]], dtype=F64))
        return mppi_step(nominal, prior, st, p, noise=noise, **kw).expected_cost

    args = (torch.tensor([2.0], dtype=F64), torch.tensor([3.0], dtype=F64), torch.tensor([4.0], dtype=F64),
            torch.tensor([[100.0, 50.0, 20.0]], dtype=F64),
            torch.tensor([0.0, 0.0, -0.012], dtype=F64).repeat(1, h, 1))
    args = tuple(a.clone().requires_grad_(True) for a in args)
    assert torch.autograd.gradcheck(expected, args, eps=1e-7, atol=1e-6, rtol=1e-4)
    grads = torch.autograd.grad(expected(*args).sum(), args)
    assert all(float(gr.abs().sum()) > 0 for gr in grads), "every input must matter"


def _nan_cost(state, params, actions):
    nan = torch.full(actions.shape[:2], float("nan"), dtype=actions.dtype)
    return CostTerms(nan, nan, nan, nan)


def test_all_nan_costs_fall_back_to_shifted_plan():
    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=8, horizon=4))
    mppi.step(_state(), _params(), PRIOR)
    previous = mppi.plan.clone()
    mppi._cost_fn = _nan_cost
    r = mppi.step(_state(), _params(), PRIOR)
    assert not bool(r.valid.any())
    expected = torch.cat([previous[:, 1:], PRIOR.reshape(1, 1, 3)], dim=1)
    assert_close(r.plan, expected)
    assert_close(r.action, expected[:, 0])
    assert_close(r.weights, torch.zeros_like(r.weights))
    assert bool(torch.isinf(r.costs).all())


def test_nan_sigma_never_gives_nan_action():
    st = _state()
    bad = ContactState(x_ee=st.x_ee, x_contact=st.x_contact, sigma_hat=torch.full((1, 3, 3), float("nan")),
                       k_c=st.k_c, alpha=st.alpha)
    r = EnergyAwareMPPI(MPPIConfig(num_samples=8, horizon=4)).step(bad, _params(), PRIOR)
    assert bool(torch.isfinite(r.action).all()) and bool(torch.isfinite(r.plan).all())


def test_partial_nan_costs_get_zero_weight():
    def some_nan(state, params, actions):
        from forte_torch.control.contact_cost import sample_cost
        t = sample_cost(state, params, actions)
        tr = t.tracking.clone()
        tr[:, ::2] = float("nan")
        return CostTerms(tr, t.energy, t.force_upper, t.contact)

    mppi = EnergyAwareMPPI(MPPIConfig(num_samples=8, horizon=4))
    mppi._cost_fn = some_nan
    r = mppi.step(_state(b=2), _params(), PRIOR)
    assert bool(r.valid.all())
    assert_close(r.weights[:, ::2], torch.zeros(2, 4))
    assert_close(r.weights.sum(-1), torch.ones(2))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(num_samples=1), "num_samples"),
        (dict(horizon=0), "horizon"),
        (dict(temperature=0.0), "temperature"),
        (dict(temperature=-1.0), "temperature"),
        (dict(noise_covariance=((1e-4, 0, 0), (0, -1e-4, 0), (0, 0, 1e-4))), "positive semi-definite"),
        (dict(noise_covariance=((1e-4, 1e-5, 0), (0, 1e-4, 0), (0, 0, 1e-4))), "symmetric"),
        (dict(noise_std=-0.1), "noise_std"),
        (dict(max_offset=0.0), "max_offset"),
        (dict(dt=0.0), "dt"),
        (dict(warm_start_fraction=1.5), "warm_start_fraction"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ConfigError, match=match):
        MPPIConfig(**kw)


def test_psd_singular_covariance_is_accepted():
    cfg = MPPIConfig(noise_covariance=((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 0.0)))
    L = noise_factor(cfg)
    assert_close(L @ L.T, torch.tensor(cfg.noise_covariance, dtype=F64))


def test_gradient_refinement_never_worse():
    cfg = dict(num_samples=32, horizon=8, seed=3)
    plain = EnergyAwareMPPI(MPPIConfig(**cfg))
    refined = EnergyAwareMPPI(MPPIConfig(refine_steps=5, **cfg))
    st, p = _state(z=0.003), _params()
    rp = plain.step(st, p, PRIOR)
    rr = refined.step(st, p, PRIOR)
    _, tp = plain.predict(st, p)
    _, tr = refined.predict(st, p)
    assert float(tr.total.sum()) <= float(tp.total.sum()) + 1e-6
    assert bool(torch.isfinite(rr.action).all()) and rp.action.shape == rr.action.shape


def test_float64_and_batch_follow_inputs():
    r = EnergyAwareMPPI(MPPIConfig(num_samples=4, horizon=2)).step(_state(dtype=F64, b=3), _params(dtype=F64))
    assert r.action.dtype == F64 and r.action.shape == (3, 3)
