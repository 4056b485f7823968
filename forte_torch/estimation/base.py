"""The estimator protocol and the bookkeeping shared by every stiffness estimator.

Conventions (project-wide):
    stiffness: (..., 3, 3) SPD [N/m], task frame.
    force: (..., 3) [N], the force the end effector exerts ON the environment.
    delta: (..., 3) [m], penetration ``x_ee - x_contact`` in the task frame,
        so that ``force ≈ stiffness @ delta``.
    mask: (...,) bool, True where the element is in contact and may update.

Every update is a pure function ``update(stiffness, force, delta, *, mask, ...) ->
UpdateResult``. Elements that are masked out, or whose force or penetration is not finite,
keep their value; a NaN reading never reaches the estimate. An update whose result is not
finite (an overflow for absurd step sizes) is rejected the same way and counted.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import torch

from forte_torch._tensor import check_trailing_shape
from forte_torch.estimation.config import EstimatorKind
from forte_torch.exceptions import ShapeError
from forte_torch.spd.functional import sym_funcm

__all__ = [
    "EstimatorKind",
    "StiffnessUpdate",
    "UpdateResult",
    "apply_floor",
    "loss_gradient",
    "max_condition",
    "prediction_loss",
]


class UpdateResult(NamedTuple):
    """What one batched update returns.

    Attributes:
        stiffness: (..., 3, 3) the new estimate.
        updated: (...,) bool, True where the estimate moved.
        nonfinite: (...,) bool, True where the input (or the result) was NaN/inf and the
            element was held.
        floored: (...,) bool, True where the eigenvalue floor had to act.
    """

    stiffness: torch.Tensor
    updated: torch.Tensor
    nonfinite: torch.Tensor
    floored: torch.Tensor


class StiffnessUpdate(Protocol):
    """Signature every pure update function follows."""

    def __call__(
        self,
        stiffness: torch.Tensor,
        force: torch.Tensor,
        delta: torch.Tensor,
        *,
        eta: torch.Tensor | float,
        mask: torch.Tensor | None = None,
        floor: float = 0.1,
    ) -> UpdateResult: ...


def prediction_loss(stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Eq. (1): ``½ ‖F - Σ δ‖²`` per element: (...,)."""
    e = force - (stiffness @ delta.unsqueeze(-1)).squeeze(-1)
    return 0.5 * (e * e).sum(-1)


def loss_gradient(stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Euclidean gradient of eq. (1) w.r.t. Σ, taken by autograd: (..., 3, 3).

    Analytically this is ``-e δᵀ`` (not symmetric). When the inputs carry a graph the
    gradient keeps it (``create_graph``), so unrolled estimators stay differentiable.
    """
    needs_graph = stiffness.requires_grad or force.requires_grad or delta.requires_grad
    with torch.enable_grad():
        leaf = stiffness if stiffness.requires_grad else stiffness.detach().requires_grad_(True)
        loss = prediction_loss(leaf, force, delta).sum()
        (grad,) = torch.autograd.grad(loss, leaf, create_graph=needs_graph)
    return grad


def prepare(
    stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor, mask: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check shapes and sanitise inputs.

    Returns ``(force, delta, active, nonfinite)`` where inactive elements have zero force
    and penetration (so no NaN enters any computation, gradients included).
    """
    check_trailing_shape(stiffness, (3, 3), "stiffness")
    check_trailing_shape(force, (3,), "force")
    check_trailing_shape(delta, (3,), "delta")
    batch = stiffness.shape[:-2]
    if force.shape[:-1] != batch or delta.shape[:-1] != batch:
        raise ShapeError(
            f"force and delta must have shape {(*batch, 3)} to match stiffness {tuple(stiffness.shape)}; "
            f"got force {tuple(force.shape)} and delta {tuple(delta.shape)}"
        )
    finite = torch.isfinite(force + delta).all(-1)  # inf - inf and NaN both show up
    if mask is None:
        active, nonfinite = finite, ~finite
    else:
        if not isinstance(mask, torch.Tensor):
            mask = torch.as_tensor(mask, device=stiffness.device)
        if mask.shape != batch:
            raise ShapeError(f"mask must have shape {tuple(batch)}, got {tuple(mask.shape)}")
        mask = mask.to(torch.bool)
        active, nonfinite = mask & finite, mask & ~finite
    if not torch.compiler.is_compiling() and bool(active.all()):  # common: nothing to zero
        return force, delta, active, nonfinite
    keep = active.unsqueeze(-1)
    force = torch.where(keep, force, 0.0)
    delta = torch.where(keep, delta, 0.0)
    return force, delta, active, nonfinite


def _screen(x: torch.Tensor, floor: float, cond_limit: float) -> torch.Tensor:
    """True where ``x`` (..., 3, 3) is certainly SPD with ``λ_min > 10·floor`` and a
    condition number below ``cond_limit``: (...,) bool.

    Tests ``x - c I ≻ 0`` for ``c = max(10·floor, tr(x)/cond_limit)`` with an unrolled
    LDLᵀ factorisation (backward stable, a few elementwise ops, no decomposition):
    it then holds that ``λ_min > c``, hence ``λ_max/λ_min < tr(x)/c ≤ cond_limit``.
    NaN or inf entries fail every comparison, so they are never cleared.
    """
    a00, a11, a22 = x[..., 0, 0], x[..., 1, 1], x[..., 2, 2]
    a01, a02, a12 = x[..., 0, 1], x[..., 0, 2], x[..., 1, 2]
    c = torch.clamp_min((a00 + a11 + a22) / cond_limit, 10.0 * floor)
    d1 = a00 - c
    l10, l20 = a01 / d1, a02 / d1
    d2 = a11 - c - l10 * a01
    t = a12 - l20 * a01
    d3 = a22 - c - l20 * a02 - t * t / d2
    return (d1 > 0) & (d2 > 0) & (d3 > 0)


def max_condition(dtype: torch.dtype) -> float:
    """Largest condition number an estimate may reach in ``dtype``: min(1e12, 0.1/eps)."""
    return min(1e12, 0.1 / torch.finfo(dtype).eps)


def apply_floor(stiffness: torch.Tensor, floor: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Keep every eigenvalue at or above ``floor`` [N/m].

    A closed-form screen (an unrolled LDLᵀ test) clears the normal case, where the
    smallest eigenvalue is far above the floor and the matrix is well conditioned, with
    no decomposition. Only elements the screen cannot clear get an eigendecomposition,
    whose eigenvalues are clipped at the floor (with the gap-safe backward of
    :func:`forte_torch.spd.sym_funcm`).

    Returns ``(stiffness, floored, sound)``: ``sound`` is False where the matrix cannot be
    represented as SPD in this dtype (non-finite, or a condition number above
    :func:`max_condition` after the floor), so the caller can reject it.
    """
    max_cond = max_condition(stiffness.dtype)
    with torch.no_grad():
        cleared = _screen(stiffness.detach(), floor, 1e-3 * max_cond)
    floored = torch.zeros_like(cleared)
    sound = cleared.clone()
    if bool(cleared.all()):
        return stiffness, floored, sound
    batch = stiffness.shape[:-2]
    flat = stiffness.reshape(-1, 3, 3)
    idx = (~cleared).reshape(-1).nonzero().squeeze(-1)
    sub = flat[idx]
    with torch.no_grad():
        finite = torch.isfinite(sub.flatten(-2).sum(-1))
        sub_safe = torch.where(finite[..., None, None], sub, torch.eye(3, dtype=sub.dtype, device=sub.device))
        w = torch.linalg.eigvalsh(sub_safe.to(torch.float64))
        sub_floored = w[..., 0] < floor
        sub_sound = finite & torch.isfinite(w).all(-1) & (w[..., -1] < max_cond * w[..., 0].clamp_min(floor))
    clipped = sym_funcm(sub_safe, lambda v: v.clamp_min(floor), lambda v: (v > floor).to(v.dtype))
    clipped = 0.5 * (clipped + clipped.mT)  # V diag(w) V^T is symmetric only to rounding
    out = flat.index_copy(0, idx, torch.where(sub_floored[..., None, None], clipped, sub_safe)).reshape(stiffness.shape)
    floored = floored.reshape(-1).index_copy(0, idx, sub_floored).reshape(batch)
    sound = sound.reshape(-1).index_copy(0, idx, sub_sound).reshape(batch)
    return out, floored, sound


def finish(
    old: torch.Tensor, new: torch.Tensor, active: torch.Tensor, nonfinite: torch.Tensor, floor: float
) -> UpdateResult:
    """Apply the eigenvalue floor, then hold elements that are inactive or whose result is
    not a sound SPD matrix (counted in ``nonfinite``)."""
    floored_new, floored, sound = apply_floor(new, floor)
    bad_result = active & ~sound
    keep = active & sound
    if not torch.compiler.is_compiling() and bool(keep.all()):
        out = floored_new
    else:
        out = torch.where(keep[..., None, None], floored_new, old)
    return UpdateResult(
        stiffness=out, updated=keep, nonfinite=nonfinite | bad_result, floored=floored & keep
    )
