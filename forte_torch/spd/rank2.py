"""Closed-form affine-invariant exponential along a rank-2 tangent direction.

The gradient of the force-prediction loss (eq. 1) is rank one, so its symmetric part
``G = -½(e δᵀ + δ eᵀ)`` has rank at most two. For such directions the exponential map of
eq. (2) has an exact closed form that needs no square root, no eigendecomposition and no
Cholesky factor; it is what makes a batch of 4096 estimator updates cost a few hundred
microseconds on one CPU thread.

Derivation. Let ``Σ = L Lᵀ``, ``a = Lᵀx``, ``b = Lᵀy`` and ``M = t (a bᵀ + b aᵀ)``. The
update ``Σ⁺ = L expm(M) Lᵀ`` equals eq. (2) for ``x = e``, ``y = δ``, ``t = η/2`` (the
congruence invariance of the exponential map; see :mod:`forte_torch.spd.functional`).
``M`` has the eigenvalues ``0`` and ``λ± = m ± s`` with ``m = t aᵀb`` and
``s = |t| ‖a‖‖b‖ ≥ |m|``, so by Cayley-Hamilton ``M³ = p M² - q M`` (``p = 2m``,
``q = m² - s²``) and ``expm(M) = I + c₁ M + c₂ M²`` with the divided differences

    c₂ = (φ(λ₊) - φ(λ₋)) / (2s),   c₁ = φ(λ₊) - λ₊ c₂,   φ(x) = (eˣ - 1) / x.

Mapping back with ``L a = Σx = u`` and ``L b = Σy = v`` gives

    Σ⁺ = Σ + α (u vᵀ + v uᵀ) + β u uᵀ + γ v vᵀ,
    α = c₁ t + c₂ t² (xᵀΣy),  β = c₂ t² (yᵀΣy),  γ = c₂ t² (xᵀΣx).

For small ``s`` (where the division by ``2s`` loses precision and ``√(s²)`` has no
derivative) ``c₁`` and ``c₂`` come from their Taylor series in ``p`` and ``q`` instead, so
values and gradients stay finite and accurate, including at ``x = 0`` or ``y = 0``.

An optional spectral clip limits the eigenvalues of the congruence factor ``expm(M)`` to
``[1 - c, 1 + c]``: the update then satisfies ``(1 - c) Σ ⪯ Σ⁺ ⪯ (1 + c) Σ``.
"""

from __future__ import annotations

import math

import torch

__all__ = ["bmm", "matvec", "spd_exp_rank2"]

# Below this |x|, φ(x) = (eˣ - 1)/x is evaluated by its Taylor series.
_PHI_SERIES = {torch.float64: 1e-3, torch.float32: 1e-2}
# Below this s, c₁ and c₂ come from their Taylor series (the "small" branch).
_S_SERIES = {torch.float64: 1e-4, torch.float32: 3e-2}


def _phi(x: torch.Tensor, lo: float | None, hi: float | None) -> torch.Tensor:
    """``(f(x) - 1)/x`` for ``f = exp`` (optionally ``exp∘clamp(·, lo, hi)``), stable at 0."""
    x0 = _PHI_SERIES.get(x.dtype, 1e-2)
    small = x.abs() < x0
    xs = torch.where(small, x0, x)
    fx = torch.expm1(xs if lo is None else xs.clamp(lo, hi))
    series = 1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0)))
    return torch.where(small, series, fx / xs)


def bmm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` for (..., i, j) and (..., j, k) with equal batch dims.

    Goes straight to ``torch.bmm`` (batch flattened): for tiny matrices ``torch.matmul``'s
    broadcasting bookkeeping costs several times the product itself.
    """
    batch = a.shape[:-2]
    if b.shape[:-2] != batch:
        return a @ b
    out = torch.bmm(a.reshape(-1, *a.shape[-2:]), b.reshape(-1, *b.shape[-2:]))
    return out.reshape(*batch, a.shape[-2], b.shape[-1])


def matvec(m: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``m @ x`` for (..., n, n) and (..., n): (..., n)."""
    # Column combination: faster than a batched matmul for small n on CPU.
    out = m[..., :, 0] * x[..., 0:1]
    for j in range(1, x.shape[-1]):
        out = out + m[..., :, j] * x[..., j : j + 1]
    return out


def spd_exp_rank2(
    stiffness: torch.Tensor,
    x: torch.Tensor,
    y: torch.Tensor,
    t: torch.Tensor | float,
    *,
    spectral_clip: float | None = None,
) -> torch.Tensor:
    """``Exp_Σ(t Σ (x yᵀ + y xᵀ) Σ)`` for SPD ``Σ`` in closed form.

    Args:
        stiffness: (..., n, n) SPD Σ.
        x, y: (..., n) vectors spanning the tangent direction.
        t: scalar step (float, or tensor broadcastable to (...,)).
        spectral_clip: if set, ``c`` in (0, 1): clip the eigenvalues of the congruence
            factor to ``[1 - c, 1 + c]`` (a per-step relative change of at most ``c``).

    Returns:
        (..., n, n) SPD, exact up to floating point.
    """
    xy = torch.stack((x, y), dim=-1)  # (..., n, 2)
    uv = bmm(stiffness, xy)  # (..., n, 2): Σx, Σy
    gram = bmm(xy.transpose(-1, -2), uv)  # (..., 2, 2): [[xᵀΣx, xᵀΣy], [yᵀΣx, yᵀΣy]]
    u, v = uv[..., 0], uv[..., 1]
    aa, ab, bb = gram[..., 0, 0], gram[..., 0, 1], gram[..., 1, 1]
    m = t * ab
    # s² = t² aa bb ≥ m² in exact arithmetic; keep it so under rounding.
    s2 = torch.maximum((t * t) * aa * bb, m * m)
    q = m * m - s2  # λ₊ λ₋ ≤ 0
    p = 2.0 * m  # λ₊ + λ₋

    if spectral_clip is None:
        lo = hi = None
        s0 = _S_SERIES.get(stiffness.dtype, 3e-2)
    else:
        lo, hi = math.log1p(-spectral_clip), math.log1p(spectral_clip)
        s0 = min(_S_SERIES.get(stiffness.dtype, 3e-2), 0.25 * hi)

    small = s2 < s0 * s0
    # Each branch is evaluated only where some element needs it (one check each): a
    # batch usually lies entirely in one of them.
    if torch.compiler.is_compiling():  # branch-free graph: evaluate both
        any_small, all_small = True, False
    else:
        any_small = bool(small.any())
        all_small = any_small and bool(small.all())
    if not all_small:
        # Large branch: divided differences at λ± = m ± s (s clamped so √ stays smooth).
        s = (torch.where(small, s0 * s0, s2) if any_small else s2).sqrt()
        lam = torch.stack((m + s, m - s), dim=-1)  # (..., 2)
        phi = _phi(lam, lo, hi)
        phi_p = phi[..., 0]
        c2 = (phi_p - phi[..., 1]) / (2.0 * s)
        c1 = phi_p - lam[..., 0] * c2
    if any_small:
        # Small branch: Taylor series through M⁴; |λ| < 2 s0 bounds the truncation by
        # (2 s0)⁵ / 120: 3e-21 in float64, 7e-9 in float32.
        c2_small = 0.5 + p * (1.0 / 6.0 + p * (1.0 / 24.0)) - q * (1.0 / 24.0)
        c1_small = 1.0 - q * (1.0 / 6.0 + p * (1.0 / 24.0))
        if all_small:
            c1, c2 = c1_small, c2_small
        else:
            c1 = torch.where(small, c1_small, c1)
            c2 = torch.where(small, c2_small, c2)
    c2t2 = c2 * (t * t)

    # Σ⁺ = Σ + u (β u + α v)ᵀ + v (α u + γ v)ᵀ
    alpha = (c1 * t + c2t2 * ab).unsqueeze(-1)
    w1 = (c2t2 * bb).unsqueeze(-1) * u + alpha * v
    w2 = alpha * u + (c2t2 * aa).unsqueeze(-1) * v
    right = torch.stack((w1, w2), dim=-2)  # (..., 2, n)
    # u w₁ᵀ + v w₂ᵀ is symmetric in exact arithmetic only: symmetrise the increment.
    inc = bmm(uv, right)
    return stiffness + 0.5 * (inc + inc.transpose(-1, -2))
