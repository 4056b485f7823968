"""Helpers for the SPD and estimator tests: random SPD matrices and dtype-aware closeness."""

from __future__ import annotations

import torch

from forte_torch._tensor import tolerance


def random_spd(*batch: int, cond: float = 10.0, scale: float = 200.0, dtype=torch.float64, generator=None) -> torch.Tensor:
    """Random SPD matrices (*batch, 3, 3) with eigenvalues log-uniform in
    [scale / sqrt(cond), scale * sqrt(cond)]."""
    q, _ = torch.linalg.qr(torch.randn(*batch, 3, 3, dtype=dtype, generator=generator))
    logs = torch.empty(*batch, 3, dtype=dtype).uniform_(-0.5, 0.5, generator=generator) * torch.log(torch.tensor(cond, dtype=dtype))
    w = scale * torch.exp(logs)
    return (q * w.unsqueeze(-2)) @ q.transpose(-1, -2)


def close(actual, expected, dtype=None, **kw):
    atol, rtol = tolerance(dtype or actual.dtype)
    kw.setdefault("atol", atol)
    kw.setdefault("rtol", rtol)
    torch.testing.assert_close(actual, expected, **kw)
