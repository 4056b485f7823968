"""Ablation: a Euclidean gradient step on eq. (1) followed by an eigenvalue clip.

    Σ ← clip_eig(sym(Σ - η' ∇_Σ L), [λ_min, λ_max]),   ∇_Σ L by autograd (= -e δᵀ).

The step leaves the SPD cone for large η' and is pulled back by clipping; the clip is
discontinuous in the eigenvalues, which is the chatter the paper's eq. (2) avoids.
"""

from __future__ import annotations

import torch

from forte_torch.estimation.base import UpdateResult, finish, loss_gradient, prepare
from forte_torch.estimation.config import DEFAULT_ETA_EUCLIDEAN
from forte_torch.spd.functional import sym, sym_funcm

__all__ = ["DEFAULT_ETA_EUCLIDEAN", "euclidean_clipped_update"]



def euclidean_clipped_update(
    stiffness: torch.Tensor,
    force: torch.Tensor,
    delta: torch.Tensor,
    *,
    eta: torch.Tensor | float = DEFAULT_ETA_EUCLIDEAN,
    mask: torch.Tensor | None = None,
    floor: float = 0.1,
    eig_max: float = 1e5,
) -> UpdateResult:
    """One Euclidean-clipped step for a batch of estimators (shapes as in
    :func:`forte_torch.estimation.riemannian.riemannian_update`). The eigenvalues are
    clipped to ``[floor, eig_max]``."""
    force, delta, active, nonfinite = prepare(stiffness, force, delta, mask)
    grad = loss_gradient(stiffness, force, delta)
    eta_t = torch.as_tensor(eta, dtype=stiffness.dtype, device=stiffness.device)
    if eta_t.ndim:  # per-element learning rates, (...,)
        eta_t = eta_t[..., None, None]
    step = sym(stiffness - eta_t * grad)
    # An element whose step overflowed (a huge delta) is rejected alone: its eigendecomposition
    # would fail for the whole batch. It is held and counted as non-finite by ``finish``.
    ok = torch.isfinite(step).flatten(-2).all(-1) & (step.abs().flatten(-2).amax(-1) < 1e30)
    safe = torch.where(ok[..., None, None], step, stiffness.detach())
    new = sym_funcm(
        safe,
        lambda w: w.clamp(floor, eig_max),
        lambda w: ((w > floor) & (w < eig_max)).to(w.dtype),
    )
    new = torch.where(ok[..., None, None], new, torch.full_like(new, float("nan")))
    return finish(stiffness, new, active, nonfinite, floor)
