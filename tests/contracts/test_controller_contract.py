"""Contract every planning controller meets: deterministic under a seed, finite, in bounds,
right in shape and dtype, for odd batch sizes."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ContactState, CostParams, EnergyAwareMPPI, MPPIConfig

CONTROLLERS = {
    "mppi": dict(num_samples=16, horizon=6),
    "mppi_two_iterations": dict(num_samples=16, horizon=6, iterations=2),
    "mppi_refined": dict(num_samples=16, horizon=6, refine_steps=2),
    "mppi_all_prior": dict(num_samples=16, horizon=6, warm_start_fraction=0.0),
}


def _inputs(b: int, dtype: torch.dtype):
    k = torch.linspace(50.0, 800.0, b, dtype=dtype).reshape(b, 1, 1)
    st = ContactState.create(
        x_ee=torch.tensor([0.0, 0.0, 0.005], dtype=dtype).expand(b, 3),
        x_contact=torch.zeros(b, 3, dtype=dtype), sigma_hat=k * torch.eye(3, dtype=dtype),
        k_c=450.0, alpha=0.26)
    p = CostParams.create(q=[100.0, 100.0, 0.0], lambda_e=1.0, rho=10.0, gamma=10.0, f_min=1.0,
                          f_max=5.0, normal=[0.0, 0.0, -1.0], goal=[0.0, 0.0, 0.0], dtype=dtype)
    return st, p, torch.tensor([0.0, 0.0, -0.01], dtype=dtype)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
@pytest.mark.parametrize("b", [1, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_controller_contract(name, b, dtype):
    cfg = MPPIConfig(seed=11, **CONTROLLERS[name])
    runs = []
    for _ in range(2):
        ctrl = EnergyAwareMPPI(cfg)
        st, p, prior = _inputs(b, dtype)
        out = [ctrl.step(st, p, prior) for _ in range(3)]
        runs.append(out)
    for ra, rb in zip(*runs, strict=True):
        assert_close(ra.plan, rb.plan, atol=0, rtol=0)
    r = runs[0][-1]
    assert r.action.shape == (b, 3) and r.action.dtype == dtype
    assert r.plan.shape == (b, cfg.horizon, 3)
    assert r.weights.shape == (b, cfg.num_samples)
    assert bool(torch.isfinite(r.plan).all())
    assert bool((r.plan.abs() <= 0.05 + 1e-6).all())
    assert_close(r.weights.sum(-1), torch.ones(b, dtype=dtype))
