"""Contract every stiffness estimator meets: deterministic, finite, right shape and dtype, SPD."""

import pytest
import torch

from forte_torch.estimation import EstimatorConfig, EstimatorKind, StiffnessEstimator
from forte_torch.spd import is_spd

CONFIGS = {
    "riemannian": EstimatorConfig(kind="riemannian", step="paper"),
    "riemannian_normalized": EstimatorConfig(kind="riemannian", step="normalized"),
    "riemannian_clipped_step": EstimatorConfig(kind="riemannian", step="paper", step_clip=0.025),
    "euclidean_clipped": EstimatorConfig(kind="euclidean_clipped"),
    "diagonal": EstimatorConfig(kind="diagonal"),
}


def _readings(seed: int, dtype: torch.dtype, batch=(5,), steps=30):
    g = torch.Generator().manual_seed(seed)
    k = torch.diag(torch.tensor([80.0, 300.0, 900.0], dtype=torch.float64))
    d = 0.02 * torch.randn(steps, *batch, 3, dtype=torch.float64, generator=g)
    f = d @ k + 0.2 * torch.randn(steps, *batch, 3, dtype=torch.float64, generator=g)
    mask = torch.rand(steps, *batch, generator=g, dtype=torch.float64) > 0.2
    return f.to(dtype), d.to(dtype), mask


def _run(config, dtype, seed=0):
    est = StiffnessEstimator(config, batch_shape=(5,), dtype=dtype)
    f, d, mask = _readings(seed, dtype)
    for t in range(f.shape[0]):
        est.update(f[t], d[t], mask=mask[t])
    return est


def test_every_kind_is_covered():
    assert {c.kind for c in CONFIGS.values()} == set(EstimatorKind)


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_estimator_contract(name, dtype):
    a = _run(CONFIGS[name], dtype)
    b = _run(CONFIGS[name], dtype)
    torch.testing.assert_close(a.stiffness, b.stiffness, rtol=0, atol=0)  # deterministic
    s = a.stiffness
    assert s.shape == (5, 3, 3) and s.dtype == dtype
    assert torch.isfinite(s).all()
    assert is_spd(s).all()
    torch.testing.assert_close(s, s.transpose(-1, -2))
    assert (a.n_updates > 0).all() and (a.n_nonfinite == 0).all()
