"""Tensor helpers shared across forte_torch: shape checks and the tolerance table.

Letter legend used in every docstring and shape comment:
    B batch of independent problems, N MPPI samples, H horizon, D action dim,
    ``...`` any leading batch dims.
"""

from __future__ import annotations

import torch

from forte_torch.exceptions import ShapeError

__all__ = ["TOLERANCES", "check_trailing_shape", "tolerance"]

#: Per-dtype tolerances (atol, rtol) used by checks and tests.
TOLERANCES: dict[torch.dtype, tuple[float, float]] = {
    torch.float16: (1e-2, 1e-2),
    torch.bfloat16: (1e-2, 1e-2),
    torch.float32: (1e-5, 1e-4),
    torch.float64: (1e-10, 1e-9),
}


def tolerance(dtype: torch.dtype) -> tuple[float, float]:
    """(atol, rtol) for ``dtype``."""
    return TOLERANCES.get(dtype, TOLERANCES[torch.float32])


def check_trailing_shape(x: torch.Tensor, trailing: tuple[int, ...], name: str) -> None:
    """Raise :class:`ShapeError` unless ``x.shape`` ends with ``trailing``."""
    if not isinstance(x, torch.Tensor):
        raise ShapeError(f"{name} must be a torch.Tensor of shape (..., {', '.join(map(str, trailing))}), got {type(x).__name__}")
    if x.ndim < len(trailing) or tuple(x.shape[x.ndim - len(trailing):]) != trailing:
        want = "(..., " + ", ".join(map(str, trailing)) + ")"
        raise ShapeError(f"{name} must have shape {want}, got {tuple(x.shape)}")
