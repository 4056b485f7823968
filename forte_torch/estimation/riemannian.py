"""The Riemannian stiffness estimator of the paper, eq. (2).

    e = F - Σ δ,   G = sym(-e δᵀ),   Σ ← Σ^½ expm(-η Σ^½ G Σ^½) Σ^½.

The result is SPD for every η > 0. It is evaluated in closed form (see
:func:`forte_torch.spd.spd_exp_rank2`): because ``G`` has rank two, eq. (2) equals
``Exp_Σ(η/2 · Σ(e δᵀ + δ eᵀ)Σ)`` and reduces to a few vector products, exactly.
"""

from __future__ import annotations

import torch

from forte_torch.estimation._small import small_eligible, small_riemannian_update
from forte_torch.estimation.base import UpdateResult, finish, prepare
from forte_torch.estimation.config import DEFAULT_ETA_RIEMANNIAN
from forte_torch.spd.rank2 import bmm, spd_exp_rank2

__all__ = ["DEFAULT_ETA_RIEMANNIAN", "normalized_eta", "riemannian_update"]



def riemannian_update(
    stiffness: torch.Tensor,
    force: torch.Tensor,
    delta: torch.Tensor,
    *,
    eta: torch.Tensor | float = DEFAULT_ETA_RIEMANNIAN,
    mask: torch.Tensor | None = None,
    floor: float = 0.1,
    step_clip: float | None = None,
) -> UpdateResult:
    """One step of eq. (2) for a batch of estimators.

    Args:
        stiffness: (..., 3, 3) SPD Σ [N/m].
        force: (..., 3) measured force on the environment [N].
        delta: (..., 3) penetration [m].
        eta: learning rate η > 0 (float or tensor broadcastable to (...,); differentiable).
        mask: (...,) bool, which elements are in contact. Default: all.
        floor: eigenvalue floor [N/m], for floating point only (the update is SPD anyway).
        step_clip: optional ``c`` in (0, 1): limit each step to ``(1±c)Σ`` in the Loewner
            order. The authors' code used 0.025; off by default.

    Up to :data:`~forte_torch.estimation._small.SMALL_BATCH` elements on the CPU without
    autograd take a Python-float path with the same arithmetic (no tensor dispatch per op).
    """
    if step_clip is None and small_eligible(stiffness, force, delta, eta, mask):
        small = small_riemannian_update(stiffness, force, delta, eta=eta, mask=mask, floor=floor)
        if small is not None:  # else an element needs the eigenvalue floor: tensor path
            return small
    force, delta, active, nonfinite = prepare(stiffness, force, delta, mask)
    e = force - bmm(stiffness, delta.unsqueeze(-1)).squeeze(-1)  # (..., 3) prediction error
    new = spd_exp_rank2(stiffness, e, delta, 0.5 * eta, spectral_clip=step_clip)
    return finish(stiffness, new, active, nonfinite, floor)


def normalized_eta(
    stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor, eta0: float = 0.5
) -> torch.Tensor:
    """A per-element learning rate that makes eq. (2) scale-invariant and bounded: (...,).

    For one axis, eq. (2) moves ``log Σ`` by ``η Σ² δ² (k/Σ - 1)``: the step depends on
    the current stiffness and the penetration, not only on the ratio ``k/Σ``. This returns

        η = η₀ / max(‖Σδ‖², ‖Σ^½ e‖ ‖Σ^½ δ‖),   e = F - Σδ,

    so that for one axis the log-step is ``η₀ r / max(1, |r|)`` with ``r = k/Σ - 1``:
    proportional to the relative error near the solution, whatever ``k``, ``Σ`` and
    ``δ`` are (the scale invariance the paper attributes to eq. (2)), and never larger than
    ``η₀``. In three dimensions the second term bounds every eigenvalue of the congruence
    exponent by ``η₀``, so a reading that the linear model cannot explain (friction, a
    slipping contact) moves the estimate by at most a factor ``e^η₀`` per step instead of
    feeding back through the condition number. ``‖Σδ‖`` is the predicted force: this is a
    normalised (NLMS-style) step with a trust region. Zero penetration gives ``η = 0``.
    """
    finite = torch.isfinite(force + delta).all(-1, keepdim=True)  # a NaN reading gets η = 0
    force = torch.where(finite, force, 0.0)
    delta = torch.where(finite, delta, 0.0)
    sd = (stiffness @ delta.unsqueeze(-1)).squeeze(-1)  # Σδ
    e = force - sd
    se = (stiffness @ e.unsqueeze(-1)).squeeze(-1)  # Σe
    pred2 = (sd * sd).sum(-1)  # ‖Σδ‖²
    prod = (e * se).sum(-1).clamp_min(0.0) * (delta * sd).sum(-1).clamp_min(0.0)
    # sqrt has an infinite derivative at 0 (no penetration, or an exact prediction): take it
    # only where the product is positive, so gradients stay finite there.
    cross = torch.where(prod > 0, torch.where(prod > 0, prod, 1.0).sqrt(), 0.0)
    denom = torch.maximum(pred2, cross)
    pos = denom > 0
    return torch.where(pos, eta0 / torch.where(pos, denom, 1.0), 0.0)
