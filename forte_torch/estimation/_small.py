"""A small-batch fast path for eq. (2): the same closed form, in Python floats.

At B = 1 a batched torch update is dispatch-bound: about a hundred tiny tensor ops (the
closed form of :func:`forte_torch.spd.spd_exp_rank2`, the NaN guard, the eigenvalue-floor
screen of :func:`~forte_torch.estimation.base.apply_floor`) cost a few microseconds each
while the arithmetic is a few hundred flops. For a handful of elements, no autograd and a
CPU tensor, :func:`small_riemannian_update` does the same arithmetic in float64 Python
scalars and builds the result tensors once. It follows the tensor path step by step:

* prepare: an element whose force or penetration is not finite, or that the mask leaves
  out, keeps its value (counted in ``nonfinite`` when the mask had it in);
* the closed form: divided differences at ``λ± = m ± s``, or their Taylor series for small
  ``s`` (the float64 threshold), ``φ(x) = expm1(x)/x`` by its series near 0;
* finish: the LDLᵀ screen with the dtype's condition limit. An element the screen cannot
  clear (an eigenvalue near the floor, a huge condition number) is not handled here:
  the caller falls back to the tensor path for the whole call, which applies the floor.

``step_clip`` is not handled here (the caller uses the tensor path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from forte_torch.estimation.base import UpdateResult, max_condition

__all__ = ["SMALL_BATCH", "small_eligible", "small_riemannian_update"]

#: Largest number of estimators the Python-float path takes (beyond it tensors win).
SMALL_BATCH = 8

_S0 = 1e-4        # below this s the Taylor branch (the float64 threshold of spd_exp_rank2)
_PHI0 = 1e-3      # below this |x| the series of phi


def small_eligible(stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor,
                   eta: object, mask: object) -> bool:
    """Whether :func:`small_riemannian_update` may take this call (shapes are checked
    later by the caller's own path if not)."""
    if not (isinstance(stiffness, torch.Tensor) and isinstance(force, torch.Tensor)
            and isinstance(delta, torch.Tensor)):
        return False
    if stiffness.device.type != "cpu" or torch.compiler.is_compiling():
        return False
    if stiffness.ndim < 2 or stiffness.shape[-2:] != (3, 3) or stiffness.numel() > 9 * SMALL_BATCH:
        return False
    batch = stiffness.shape[:-2]
    if force.shape != (*batch, 3) or delta.shape != (*batch, 3):
        return False
    if stiffness.requires_grad or force.requires_grad or delta.requires_grad:
        return False
    if isinstance(eta, torch.Tensor) and (eta.requires_grad or tuple(eta.shape) not in ((), (1,), tuple(batch))):
        return False
    if mask is not None and not (isinstance(mask, torch.Tensor) and mask.shape == batch):
        return False
    return stiffness.dtype in (torch.float32, torch.float64)


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def _reading_finite(f: Sequence[float], d: Sequence[float]) -> bool:
    """As the tensor path's ``isfinite(force + delta)``: NaN, inf and an overflowing sum."""
    return all(math.isfinite(a + b) for a, b in zip(f, d, strict=True))


def _mv(s: Sequence[Sequence[float]], x: Sequence[float]) -> tuple[float, float, float]:
    return (s[0][0] * x[0] + s[0][1] * x[1] + s[0][2] * x[2],
            s[1][0] * x[0] + s[1][1] * x[1] + s[1][2] * x[2],
            s[2][0] * x[0] + s[2][1] * x[1] + s[2][2] * x[2])


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _phi(x: float) -> float:
    if abs(x) < _PHI0:
        return 1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0)))
    return math.expm1(x) / x


def normalized_eta_scalar(s: Sequence[Sequence[float]], f: Sequence[float], d: Sequence[float],
                          eta0: float) -> float:
    """:func:`~forte_torch.estimation.riemannian.normalized_eta` for one element."""
    if not _reading_finite(f, d):
        return 0.0
    sd = _mv(s, d)
    e = (f[0] - sd[0], f[1] - sd[1], f[2] - sd[2])
    se = _mv(s, e)
    pred2 = _dot(sd, sd)
    prod = max(_dot(e, se), 0.0) * max(_dot(d, sd), 0.0)
    cross = math.sqrt(prod) if prod > 0 else 0.0
    denom = max(pred2, cross)
    return eta0 / denom if denom > 0 else 0.0


def _exp_rank2(s: Sequence[Sequence[float]], x: Sequence[float], y: Sequence[float],
               t: float) -> list[list[float]]:
    """``Exp_Σ(t Σ (x yᵀ + y xᵀ) Σ)`` for one 3x3 SPD ``Σ`` (see spd_exp_rank2)."""
    u, v = _mv(s, x), _mv(s, y)
    aa, ab, bb = _dot(x, u), _dot(x, v), _dot(y, v)
    m = t * ab
    s2 = max((t * t) * aa * bb, m * m)
    q = m * m - s2
    p = 2.0 * m
    if s2 < _S0 * _S0:
        c2 = 0.5 + p * (1.0 / 6.0 + p * (1.0 / 24.0)) - q * (1.0 / 24.0)
        c1 = 1.0 - q * (1.0 / 6.0 + p * (1.0 / 24.0))
    else:
        sq = math.sqrt(s2)
        lp, lm = m + sq, m - sq
        phi_p = _phi(lp)
        c2 = (phi_p - _phi(lm)) / (2.0 * sq)
        c1 = phi_p - lp * c2
    c2t2 = c2 * (t * t)
    alpha = c1 * t + c2t2 * ab
    beta, gamma = c2t2 * bb, c2t2 * aa
    w1 = [beta * u[i] + alpha * v[i] for i in range(3)]
    w2 = [alpha * u[i] + gamma * v[i] for i in range(3)]
    inc = [[u[i] * w1[j] + v[i] * w2[j] for j in range(3)] for i in range(3)]
    return [[s[i][j] + 0.5 * (inc[i][j] + inc[j][i]) for j in range(3)] for i in range(3)]


def _screen(x: Sequence[Sequence[float]], floor: float, cond_limit: float) -> bool:
    """The LDLᵀ screen of :func:`~forte_torch.estimation.base.apply_floor` for one matrix."""
    a00, a11, a22 = x[0][0], x[1][1], x[2][2]
    a01, a02, a12 = x[0][1], x[0][2], x[1][2]
    c = max((a00 + a11 + a22) / cond_limit, 10.0 * floor)
    d1 = a00 - c
    if not d1 > 0:
        return False
    l10, l20 = a01 / d1, a02 / d1
    d2 = a11 - c - l10 * a01
    if not d2 > 0:
        return False
    tt = a12 - l20 * a01
    d3 = a22 - c - l20 * a02 - tt * tt / d2
    return d3 > 0


def small_riemannian_update(stiffness: torch.Tensor, force: torch.Tensor, delta: torch.Tensor, *,
                            eta: torch.Tensor | float | None, eta0: float | None = None,
                            mask: torch.Tensor | None, floor: float) -> UpdateResult | None:
    """Eq. (2) (fixed ``eta``, or the normalised step with ``eta0``) for a few elements in
    Python floats; None when an element needs the eigenvalue floor (use the tensor path)."""
    batch = stiffness.shape[:-2]
    n = math.prod(batch)
    s_all = stiffness.detach().reshape(n, 3, 3).tolist()
    f_all = force.detach().reshape(n, 3).tolist()
    d_all = delta.detach().reshape(n, 3).tolist()
    m_all = [True] * n if mask is None else mask.reshape(n).tolist()
    if eta0 is None:
        if isinstance(eta, torch.Tensor):
            ev = eta.detach().reshape(-1).tolist()
            etas = ev * n if len(ev) == 1 else ev
        else:
            etas = [float(eta)] * n  # type: ignore[arg-type]
    cond_limit = 1e-3 * max_condition(stiffness.dtype)
    out, updated, nonfinite = [], [], []
    for i in range(n):
        s, f, d = s_all[i], f_all[i], d_all[i]
        finite = _reading_finite(f, d)
        active = bool(m_all[i]) and finite
        nonfinite.append(bool(m_all[i]) and not finite)
        if not active:
            out.append(s)
            updated.append(False)
            continue
        try:
            rate = normalized_eta_scalar(s, f, d, eta0) if eta0 is not None else etas[i]
            sd = _mv(s, d)
            e = (f[0] - sd[0], f[1] - sd[1], f[2] - sd[2])
            new = _exp_rank2(s, e, d, 0.5 * rate)
        except (OverflowError, ZeroDivisionError):  # an absurd step: the tensor path rejects it
            return None
        if not (_finite(*new[0], *new[1], *new[2]) and _screen(new, floor, cond_limit)):
            return None
        out.append(new)
        updated.append(True)
    dev = stiffness.device
    flags = torch.tensor([updated, nonfinite], dtype=torch.bool, device=dev).reshape(2, *batch)
    return UpdateResult(
        stiffness=torch.tensor(out, dtype=stiffness.dtype, device=dev).reshape(stiffness.shape),
        updated=flags[0], nonfinite=flags[1], floored=torch.zeros(batch, dtype=torch.bool, device=dev))
