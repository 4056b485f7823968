"""The small-batch Python-float path of eq. (2) equals the batched tensor path."""

from __future__ import annotations

import math

import pytest
import torch

from forte_torch.estimation import EstimatorConfig, riemannian_update
from forte_torch.estimation._small import SMALL_BATCH, small_eligible, small_riemannian_update
from forte_torch.estimation.estimator import update_function
from forte_torch.estimation.riemannian import normalized_eta


def _problem(n: int, dtype: torch.dtype, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, 3, 3, dtype=torch.float64, generator=g))
    w = 200.0 * torch.exp(torch.empty(n, 3, dtype=torch.float64).uniform_(-1.5, 1.5, generator=g))
    s = (q * w.unsqueeze(-2)) @ q.mT
    d = 0.02 * torch.randn(n, 3, dtype=torch.float64, generator=g)
    f = 1.5 * (s @ d.unsqueeze(-1)).squeeze(-1) + 0.5 * torch.randn(n, 3, dtype=torch.float64, generator=g)
    if n > 2:
        d[1] = 0.0                  # no penetration: the Taylor branch, eta 0
        f[2, 0] = math.nan          # a NaN reading: held, counted
    return s.to(dtype), f.to(dtype), d.to(dtype)


def _tensor_path(fn, s, f, d, reps: int, **kw):
    """The same call on ``reps`` copies of the batch (beyond SMALL_BATCH: tensor path)."""
    big = [x.repeat(reps, *([1] * (x.ndim - 1))) for x in (s, f, d)]
    extra = {k: (v.repeat(reps) if isinstance(v, torch.Tensor) and v.ndim == 1 else v) for k, v in kw.items()}
    assert not small_eligible(big[0], big[1], big[2], extra.get("eta"), extra.get("mask"))
    res = fn(*big, **extra)
    n = s.shape[0]
    return type(res)(*(t[:n] for t in res))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("eta", [5e-3, 0.5])
def test_small_path_equals_tensor_path(dtype, eta):
    n = 6
    s, f, d = _problem(n, dtype)
    mask = torch.tensor([True, True, True, False, True, True])
    small = riemannian_update(s, f, d, eta=eta, mask=mask)
    ref = _tensor_path(riemannian_update, s, f, d, reps=SMALL_BATCH, eta=eta, mask=mask)
    tol = 1e-12 if dtype == torch.float64 else 2e-6
    torch.testing.assert_close(small.stiffness, ref.stiffness, rtol=tol, atol=0.0)
    for a, b in zip(small[1:], ref[1:], strict=True):
        torch.testing.assert_close(a, b)
    if eta == 5e-3:  # (a rate of 0.5 throws a float32 element past the condition limit:
        # both paths reject it and count it as non-finite)
        assert small.updated.tolist() == [True, True, False, False, True, True]
        assert small.nonfinite.tolist() == [False, False, True, False, False, False]
    assert small.stiffness.dtype == dtype


def test_normalized_step_small_path_equals_tensor_path():
    s, f, d = _problem(5, torch.float64, seed=2)
    fn = update_function(EstimatorConfig())
    small = fn(s, f, d)
    eta = normalized_eta(s, f, d, EstimatorConfig().rate)
    ref = _tensor_path(riemannian_update, s, f, d, reps=SMALL_BATCH, eta=eta)
    torch.testing.assert_close(small.stiffness, ref.stiffness, rtol=1e-12, atol=0.0)
    torch.testing.assert_close(small.updated, ref.updated)


@pytest.mark.parametrize("shape", [(), (1,), (2, 3)])
def test_small_path_keeps_batch_shapes(shape):
    s, f, d = _problem(max(1, math.prod(shape)), torch.float64, seed=3)
    s, f, d = s.reshape(*shape, 3, 3), f.reshape(*shape, 3), d.reshape(*shape, 3)
    res = riemannian_update(s, f, d, eta=0.01)
    assert res.stiffness.shape == (*shape, 3, 3) and res.updated.shape == shape


def test_small_path_declines_what_it_does_not_handle():
    s, f, d = _problem(2, torch.float64)
    assert small_eligible(s, f, d, 0.1, None)
    assert not small_eligible(s.requires_grad_(True), f, d, 0.1, None)
    assert not small_eligible(s.detach(), f, d, torch.tensor(0.1, requires_grad=True), None)
    assert not small_eligible(s.detach(), f, d, torch.ones(5), None)
    # an element at the eigenvalue floor needs the eigendecomposition: no small result
    tiny = torch.diag(torch.tensor([0.1, 200.0, 200.0], dtype=torch.float64)).unsqueeze(0)
    out = small_riemannian_update(tiny, torch.tensor([[-1.0, 0.0, 0.0]], dtype=torch.float64),
                                  torch.tensor([[0.01, 0.0, 0.0]], dtype=torch.float64),
                                  eta=1.0, mask=None, floor=0.1)
    assert out is None
    # ... and riemannian_update still gives the floored tensor-path answer
    res = riemannian_update(tiny, torch.tensor([[-1.0, 0.0, 0.0]], dtype=torch.float64),
                            torch.tensor([[0.01, 0.0, 0.0]], dtype=torch.float64), eta=1.0)
    assert float(torch.linalg.eigvalsh(res.stiffness).min()) >= 0.1 - 1e-12
