"""SPD(n) geometry as pure, batched torch functions (mostly used with n = 3).

Every function takes tensors of shape ``(..., n, n)`` (any leading batch dims) and keeps
their dtype and device. Matrix functions of symmetric matrices go through
:func:`sym_funcm`, an eigendecomposition with a custom backward pass (the Daleckii-Krein
formula with divided differences evaluated stably): its gradients stay finite at repeated
eigenvalues, where ``torch.linalg.eigh``'s own backward divides by ``λ_i - λ_j`` and gives
NaN (for example at isotropic matrices such as ``500·I``).

The affine-invariant maps (Pennec, Fillard and Ayache 2006) use a Cholesky congruence:
for ``Σ = L Lᵀ`` and any ``V``, ``Σ^½ f(Σ^-½ V Σ^-½) Σ^½ = L f(L⁻¹ V L⁻ᵀ) Lᵀ`` for every
analytic ``f``, because ``Σ^½ = L R`` for an orthogonal ``R`` and ``f`` commutes with
orthogonal similarity. The Cholesky factor is cheaper than a square root and its backward
pass has no eigenvalue gaps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch

from forte_torch._tensor import tolerance
from forte_torch.exceptions import NotSPDError, ShapeError

__all__ = [
    "SPDCheck",
    "check_spd",
    "expm",
    "invsqrtm",
    "is_spd",
    "logm",
    "spd_dist",
    "spd_exp",
    "spd_log",
    "sqrtm",
    "sym",
    "sym_funcm",
]


def _check_square(x: torch.Tensor, name: str) -> None:
    if not isinstance(x, torch.Tensor) or x.ndim < 2 or x.shape[-1] != x.shape[-2]:
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ShapeError(f"{name} must be a square matrix of shape (..., n, n), got {shape}")


def sym(x: torch.Tensor) -> torch.Tensor:
    """Symmetric part ``(X + Xᵀ) / 2`` of ``x``: (..., n, n)."""
    _check_square(x, "x")
    return 0.5 * (x + x.transpose(-1, -2))


# --------------------------------------------------------------------------------------
# Matrix functions of symmetric matrices with a gap-safe backward
# --------------------------------------------------------------------------------------


def _divided_differences(
    w: torch.Tensor, fw: torch.Tensor, dfw: torch.Tensor, gap: float
) -> torch.Tensor:
    """First divided differences ``K_ij = (f(λ_i) - f(λ_j)) / (λ_i - λ_j)``: (..., n, n).

    Where two eigenvalues are closer than ``gap`` (relative), the limit ``f'`` at their
    mean is used instead, so ``K`` is finite for repeated eigenvalues.
    """
    diff = w.unsqueeze(-1) - w.unsqueeze(-2)
    scale = w.abs().amax(dim=-1, keepdim=True).unsqueeze(-1).clamp_min(1.0)
    close = diff.abs() <= gap * scale
    safe = torch.where(close, torch.ones_like(diff), diff)
    k = (fw.unsqueeze(-1) - fw.unsqueeze(-2)) / safe
    mean_df = 0.5 * (dfw.unsqueeze(-1) + dfw.unsqueeze(-2))
    return torch.where(close, mean_df, k)


class _SymFuncm(torch.autograd.Function):
    """``U f(Λ) Uᵀ`` for symmetric input, with the Daleckii-Krein backward pass."""

    @staticmethod
    def forward(ctx, x, f, df):  # type: ignore[override]
        w, u = torch.linalg.eigh(x)
        fw = f(w)
        ctx.save_for_backward(w, u, fw)
        ctx.df = df
        return (u * fw.unsqueeze(-2)) @ u.transpose(-1, -2)

    @staticmethod
    def backward(ctx, grad):  # type: ignore[override]
        w, u, fw = ctx.saved_tensors
        gap = 1e3 * torch.finfo(w.dtype).eps
        k = _divided_differences(w, fw, ctx.df(w), gap)
        ut = u.transpose(-1, -2)
        inner = ut @ sym(grad) @ u
        return u @ (k * inner) @ ut, None, None


def sym_funcm(
    x: torch.Tensor,
    f: Callable[[torch.Tensor], torch.Tensor],
    df: Callable[[torch.Tensor], torch.Tensor],
) -> torch.Tensor:
    """Matrix function ``f(X) = U f(Λ) Uᵀ`` of a symmetric ``x``: (..., n, n).

    Args:
        x: (..., n, n) symmetric (only its symmetric part is used).
        f: elementwise function of the eigenvalues.
        df: its derivative, used by the backward pass where eigenvalues coincide.
    """
    _check_square(x, "x")
    return _SymFuncm.apply(sym(x), f, df)


def sqrtm(x: torch.Tensor) -> torch.Tensor:
    """Principal square root ``X^½`` of an SPD matrix: (..., n, n)."""
    return sym_funcm(x, torch.sqrt, lambda w: 0.5 / torch.sqrt(w))


def invsqrtm(x: torch.Tensor) -> torch.Tensor:
    """Inverse square root ``X^-½`` of an SPD matrix: (..., n, n)."""
    return sym_funcm(x, torch.rsqrt, lambda w: -0.5 * w.pow(-1.5))


def expm(x: torch.Tensor) -> torch.Tensor:
    """Matrix exponential of a symmetric matrix: (..., n, n), SPD."""
    return sym_funcm(x, torch.exp, torch.exp)


def logm(x: torch.Tensor) -> torch.Tensor:
    """Principal matrix logarithm of an SPD matrix: (..., n, n), symmetric."""
    return sym_funcm(x, torch.log, torch.reciprocal)


# --------------------------------------------------------------------------------------
# Affine-invariant geometry
# --------------------------------------------------------------------------------------


def _whiten(base: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cholesky ``L`` of ``base`` and ``L⁻¹ v L⁻ᵀ``."""
    chol, info = torch.linalg.cholesky_ex(base)
    if not torch.compiler.is_compiling() and bool((info > 0).any()):
        raise NotSPDError("base point is not positive definite (Cholesky failed)")
    a = torch.linalg.solve_triangular(chol, v, upper=False)
    a = torch.linalg.solve_triangular(chol, a.transpose(-1, -2), upper=False)
    return chol, sym(a)


def spd_exp(base: torch.Tensor, tangent: torch.Tensor) -> torch.Tensor:
    """Affine-invariant exponential map ``Exp_Σ(V) = Σ^½ expm(Σ^-½ V Σ^-½) Σ^½``.

    Args:
        base: (..., n, n) SPD base point Σ.
        tangent: (..., n, n) symmetric tangent vector V at Σ.

    Returns:
        (..., n, n) SPD. Computed as ``L expm(L⁻¹ V L⁻ᵀ) Lᵀ`` with ``torch.matrix_exp``,
        whose backward pass is finite for every input, including ``V = 0``.
    """
    _check_square(base, "base")
    _check_square(tangent, "tangent")
    chol, a = _whiten(base, tangent)
    return sym(chol @ torch.linalg.matrix_exp(a) @ chol.transpose(-1, -2))


def spd_log(base: torch.Tensor, point: torch.Tensor) -> torch.Tensor:
    """Affine-invariant logarithm ``Log_Σ(X) = Σ^½ logm(Σ^-½ X Σ^-½) Σ^½``: (..., n, n)."""
    _check_square(base, "base")
    _check_square(point, "point")
    chol, a = _whiten(base, point)
    return sym(chol @ logm(a) @ chol.transpose(-1, -2))


def spd_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Affine-invariant distance ``‖logm(A^-½ B A^-½)‖_F``: (...,).

    Equal to ``sqrt(Σ_i log² λ_i)`` with ``λ_i`` the generalised eigenvalues of (B, A).
    Its gradient is finite (zero) at ``a == b``.
    """
    _check_square(a, "a")
    _check_square(b, "b")
    _, w = _whiten(a, b)
    lw = logm(w)
    sq = (lw * lw).sum(dim=(-1, -2))
    pos = sq > 0
    return torch.where(pos, torch.where(pos, sq, torch.ones_like(sq)).sqrt(), torch.zeros_like(sq))


# --------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------


class SPDCheck(NamedTuple):
    """Result of :func:`check_spd` with ``explain=True``."""

    ok: torch.Tensor  # (...,) bool
    symmetric: torch.Tensor  # (...,) bool
    finite: torch.Tensor  # (...,) bool
    min_eigenvalue: torch.Tensor  # (...,)
    reason: str


def is_spd(x: torch.Tensor, *, min_eigenvalue: float = 0.0) -> torch.Tensor:
    """Elementwise SPD test: (...,) bool. Finite, symmetric (dtype tolerance) and
    with every eigenvalue ``> min_eigenvalue``."""
    return check_spd(x, min_eigenvalue=min_eigenvalue, explain=True).ok


def check_spd(
    x: torch.Tensor, *, min_eigenvalue: float = 0.0, explain: bool = False, name: str = "matrix"
) -> SPDCheck | None:
    """Check that ``x`` (..., n, n) is SPD.

    With ``explain=False`` raise :class:`NotSPDError` (saying why and for how many batch
    elements) unless every element is SPD, and return ``None``. With ``explain=True``
    return an :class:`SPDCheck` instead of raising.
    """
    _check_square(x, name)
    atol, rtol = tolerance(x.dtype)
    with torch.no_grad():
        finite = torch.isfinite(x).all(dim=-1).all(dim=-1)
        xs = torch.where(finite[..., None, None], x, torch.zeros_like(x))
        scale = xs.abs().amax(dim=(-1, -2)).clamp_min(1.0)
        asym = (xs - xs.transpose(-1, -2)).abs().amax(dim=(-1, -2))
        symmetric = asym <= atol + rtol * scale
        w = torch.linalg.eigvalsh(sym(xs))
        wmin = torch.where(finite, w[..., 0], torch.full_like(w[..., 0], float("nan")))
        ok = finite & symmetric & (w[..., 0] > min_eigenvalue)
    reasons = []
    if not bool(finite.all()):
        reasons.append(f"{int((~finite).sum())} element(s) contain NaN or inf")
    if not bool(symmetric.all()):
        reasons.append(f"{int((~symmetric).sum())} element(s) are not symmetric (max |X - Xᵀ| = {asym.max().item():.3g})")
    bad_eig = finite & ~(w[..., 0] > min_eigenvalue)
    if bool(bad_eig.any()):
        reasons.append(
            f"{int(bad_eig.sum())} element(s) have an eigenvalue <= {min_eigenvalue:g} "
            f"(smallest {w[..., 0][bad_eig].min().item():.3g})"
        )
    reason = "; ".join(reasons) if reasons else "ok"
    if explain:
        return SPDCheck(ok=ok, symmetric=symmetric, finite=finite, min_eigenvalue=wmin, reason=reason)
    if reasons:
        raise NotSPDError(f"{name} is not SPD: {reason}")
    return None
