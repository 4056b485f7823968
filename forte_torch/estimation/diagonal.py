"""Ablation: a diagonal stiffness ``Σ = diag(σ)``.

σ is kept positive by a log parametrisation, ``σ = exp(θ)``: the update is a gradient
step on θ, taken by autograd on eq. (1), ``θ ← θ - η ∂L/∂θ``. Analytically
``∂L/∂θ_i = -e_i δ_i σ_i``, so each axis moves multiplicatively; for a single axis this is
exactly eq. (2) restricted to diagonal matrices, so the same η is comparable. Off-diagonal
coupling (a tilted stiffness) cannot be represented; that is what the ablation shows.
The floor is applied as ``θ ≥ log(floor)``.
"""

from __future__ import annotations

import math

import torch

from forte_torch.estimation.base import UpdateResult, finish, prediction_loss, prepare
from forte_torch.estimation.config import DEFAULT_ETA_DIAGONAL

__all__ = ["DEFAULT_ETA_DIAGONAL", "diagonal_update"]



def diagonal_update(
    stiffness: torch.Tensor,
    force: torch.Tensor,
    delta: torch.Tensor,
    *,
    eta: torch.Tensor | float = DEFAULT_ETA_DIAGONAL,
    mask: torch.Tensor | None = None,
    floor: float = 0.1,
) -> UpdateResult:
    """One diagonal step for a batch of estimators. Only the diagonal of ``stiffness``
    is read; the result is diagonal. Shapes as in
    :func:`forte_torch.estimation.riemannian.riemannian_update`."""
    force, delta, active, nonfinite = prepare(stiffness, force, delta, mask)
    sigma = torch.diagonal(stiffness, dim1=-2, dim2=-1).clamp_min(floor)
    theta = torch.log(sigma)
    needs_graph = theta.requires_grad or force.requires_grad or delta.requires_grad
    with torch.enable_grad():
        leaf = theta if theta.requires_grad else theta.detach().requires_grad_(True)
        loss = prediction_loss(torch.diag_embed(torch.exp(leaf)), force, delta).sum()
        (g,) = torch.autograd.grad(loss, leaf, create_graph=needs_graph)
    eta_t = torch.as_tensor(eta, dtype=stiffness.dtype, device=stiffness.device)
    if eta_t.ndim:
        eta_t = eta_t.unsqueeze(-1)
    theta_new = (theta - eta_t * g).clamp_min(math.log(floor))
    return finish(torch.diag_embed(sigma), torch.diag_embed(torch.exp(theta_new)), active, nonfinite, floor)
