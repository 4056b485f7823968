"""Differentiable unrolls of an estimator, and fitting η to a recorded sequence.

Every update is a differentiable function of η, Σ₀, F and δ, so an estimator run over a
recorded contact sequence can be optimised by gradient descent.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from forte_torch.estimation.estimator import EstimatorConfig, update_function
from forte_torch.exceptions import ConfigError, ShapeError

__all__ = ["FitResult", "fit_learning_rate", "prequential_loss", "unroll"]


def unroll(
    config: EstimatorConfig,
    stiffness0: torch.Tensor,
    forces: torch.Tensor,
    deltas: torch.Tensor,
    *,
    eta: torch.Tensor | float | None = None,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Run an estimator over a sequence, keeping the graph.

    Args:
        config: which estimator (its rate, η₀ or η, is used unless ``eta`` is given).
        stiffness0: (..., 3, 3) Σ₀.
        forces, deltas: (T, ..., 3) readings.
        eta: learning rate override (a tensor with ``requires_grad`` to differentiate).
        mask: (T, ...) bool contact mask; default all True.

    Returns:
        (T + 1, ..., 3, 3): Σ₀ followed by the estimate after each step.
    """
    if forces.shape != deltas.shape or forces.ndim < 2 or forces.shape[-1] != 3:
        raise ShapeError(f"forces and deltas must both be (T, ..., 3); got {tuple(forces.shape)} and {tuple(deltas.shape)}")
    fn = update_function(config)
    out = [stiffness0]
    s = stiffness0
    for t in range(forces.shape[0]):
        s = fn(s, forces[t], deltas[t], eta=eta, mask=None if mask is None else mask[t]).stiffness
        out.append(s)
    return torch.stack(out)


def prequential_loss(
    trajectory: torch.Tensor, forces: torch.Tensor, deltas: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean one-step-ahead force prediction error ``‖F_t - Σ_{t-1} δ_t‖²`` [N²].

    ``trajectory`` is the output of :func:`unroll` (T + 1 entries); each reading is
    predicted with the estimate from before it was seen.
    """
    if mask is not None:
        keep = mask.to(torch.bool)
        # zero the masked-out readings first (not err * mask): a masked NaN reading must make
        # neither the loss nor its gradient NaN
        forces = torch.where(keep[..., None], forces, 0.0)
        deltas = torch.where(keep[..., None], deltas, 0.0)
    pred = (trajectory[:-1] @ deltas.unsqueeze(-1)).squeeze(-1)
    err = ((forces - pred) ** 2).sum(-1)
    if mask is not None:
        return torch.where(keep, err, 0.0).sum() / keep.sum().clamp_min(1).to(err.dtype)
    return err.mean()


class FitResult(NamedTuple):
    """Result of :func:`fit_learning_rate`."""

    eta: float
    initial_loss: float
    final_loss: float
    losses: list[float]


def fit_learning_rate(
    forces: torch.Tensor,
    deltas: torch.Tensor,
    stiffness0: torch.Tensor,
    *,
    config: EstimatorConfig | None = None,
    eta0: float | None = None,
    steps: int = 60,
    lr: float = 0.1,
    mask: torch.Tensor | None = None,
) -> FitResult:
    """Fit η by gradient descent (Adam on log η) on the prequential loss of a sequence.

    Args:
        forces, deltas: (T, ..., 3) a recorded contact sequence.
        stiffness0: (..., 3, 3) the estimate at the start of the sequence.
        config: estimator kind and options (default riemannian).
        eta0: starting η (default: the config's).
        steps, lr: optimiser budget.
    """
    config = config or EstimatorConfig()
    if steps < 1:
        raise ConfigError(f"steps must be >= 1, got {steps}")
    start = float(config.rate if eta0 is None else eta0)
    if not start > 0:
        raise ConfigError(f"eta0 must be > 0, got {start}")
    log_eta = torch.tensor(math.log(start), dtype=stiffness0.dtype, requires_grad=True)
    opt = torch.optim.Adam([log_eta], lr=lr)
    losses: list[float] = []
    best = (math.inf, start)
    for _ in range(steps):
        opt.zero_grad()
        traj = unroll(config, stiffness0, forces, deltas, eta=log_eta.exp(), mask=mask)
        loss = prequential_loss(traj, forces, deltas, mask)
        loss.backward()
        val = float(loss.detach())
        losses.append(val)
        if val < best[0]:
            best = (val, float(log_eta.detach().exp()))
        opt.step()
    with torch.no_grad():
        final = float(prequential_loss(unroll(config, stiffness0, forces, deltas, eta=log_eta.exp(), mask=mask), forces, deltas, mask))
    if final < best[0]:
        best = (final, float(log_eta.detach().exp()))
    losses.append(final)
    return FitResult(eta=best[1], initial_loss=losses[0], final_loss=best[0], losses=losses)
