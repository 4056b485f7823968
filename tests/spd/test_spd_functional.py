import geoopt
import pytest
import torch
from spd_testing import close, random_spd

from forte_torch.exceptions import NotSPDError, ShapeError
from forte_torch.spd import (
    check_spd,
    expm,
    invsqrtm,
    is_spd,
    logm,
    spd_dist,
    spd_exp,
    spd_exp_rank2,
    spd_log,
    sqrtm,
    sym,
)

SHAPES = [(), (1,), (3, 4, 5)]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_matrix_functions_axioms(shape, dtype):
    g = torch.Generator().manual_seed(0)
    s = random_spd(*shape, cond=100.0, scale=1.0, generator=g).to(dtype)
    r = sqrtm(s)
    assert r.shape == s.shape and r.dtype == dtype
    tol = dict(atol=1e-4, rtol=1e-4) if dtype == torch.float32 else {}
    close(r @ r, s, **tol)
    close(invsqrtm(s) @ r, torch.eye(3, dtype=dtype).expand_as(s), **tol)
    close(expm(logm(s)), s, **tol)
    a = sym(torch.randn(*shape, 3, 3, generator=g, dtype=torch.float64)).to(dtype)
    close(expm(a), torch.linalg.matrix_exp(a), **tol)


def test_affine_invariant_maps_match_geoopt():
    g = torch.Generator().manual_seed(1)
    man = geoopt.SymmetricPositiveDefinite()
    base = random_spd(16, cond=1e3, generator=g)
    v = sym(torch.randn(16, 3, 3, dtype=torch.float64, generator=g)) * 50
    x = spd_exp(base, v)
    close(x, man.expmap(base, v), rtol=1e-9, atol=1e-9)
    close(spd_log(base, x), v, rtol=1e-8, atol=1e-8)
    close(spd_dist(base, x), man.dist(base, x), rtol=1e-9, atol=1e-9)
    # invariance: d(A X Aᵀ, A Y Aᵀ) = d(X, Y)
    a = torch.randn(3, 3, dtype=torch.float64, generator=g) + 3 * torch.eye(3, dtype=torch.float64)
    close(spd_dist(a @ base @ a.T, a @ x @ a.T), spd_dist(base, x), rtol=1e-8, atol=1e-8)


def test_rank2_exp_matches_generic_exp():
    g = torch.Generator().manual_seed(2)
    base = random_spd(64, cond=1e4, generator=g)
    x = torch.randn(64, 3, dtype=torch.float64, generator=g) * 5
    y = torch.randn(64, 3, dtype=torch.float64, generator=g) * 0.05
    y[:10] = 0.01 * x[:10]  # parallel: one eigenvalue of the direction is zero
    y[10:14] = 0.0  # zero step
    x[14:18] = 1e-9 * y[14:18]  # tiny step
    for t in (1e-7, 1e-4, 5e-3):  # up to |λ| ~ 40: no overflow in either form
        tangent = t * base @ (x[..., :, None] * y[..., None, :] + y[..., :, None] * x[..., None, :]) @ base
        close(spd_exp_rank2(base, x, y, t), spd_exp(base, tangent), rtol=1e-9, atol=1e-8)


def test_gradcheck_spd_functions():
    g = torch.Generator().manual_seed(3)
    s = random_spd(2, cond=10.0, scale=1.0, generator=g).requires_grad_(True)
    for fn in (sqrtm, invsqrtm, logm, expm):
        assert torch.autograd.gradcheck(lambda m: fn(sym(m)), (s,))
    b = random_spd(2, scale=1.0, generator=g)
    v = sym(torch.randn(2, 3, 3, dtype=torch.float64, generator=g)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda vv: spd_exp(b, sym(vv)), (v,))
    assert torch.autograd.gradcheck(lambda m: spd_log(b, sym(m)), (s,))
    assert torch.autograd.gradcheck(lambda m: spd_dist(b, sym(m)), (s,))
    x = torch.randn(2, 3, dtype=torch.float64, generator=g).requires_grad_(True)
    y = (0.1 * torch.randn(2, 3, dtype=torch.float64, generator=g)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda m, a, c: spd_exp_rank2(sym(m), a, c, 0.05), (s, x, y))


@pytest.mark.parametrize(("fn", "c"), [(sqrtm, 500.0), (invsqrtm, 500.0), (logm, 500.0), (expm, 1.0)])
def test_finite_gradients_at_isotropic(fn, c):
    # eigh's own backward divides by eigenvalue gaps and gives NaN here.
    s = (c * torch.eye(3, dtype=torch.float64)).requires_grad_(True)
    (grad,) = torch.autograd.grad(fn(s).pow(2).sum(), s)
    assert torch.isfinite(grad).all()
    assert torch.autograd.gradcheck(lambda m: fn(sym(m)), (s,))


def test_finite_gradients_at_zero_step_and_distance_to_self():
    base = (500.0 * torch.eye(3, dtype=torch.float64)).requires_grad_(True)
    v = torch.zeros(3, 3, dtype=torch.float64, requires_grad=True)
    out = spd_exp(base, v)
    gb, gv = torch.autograd.grad(out.sum(), (base, v))
    assert torch.isfinite(gb).all() and torch.isfinite(gv).all()
    close(gb, torch.ones(3, 3, dtype=torch.float64))  # Exp_Σ(0) = Σ
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    y = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    out = spd_exp_rank2(base, x, y, 5e-3)
    grads = torch.autograd.grad(out.sum(), (base, x, y))
    assert all(torch.isfinite(gr).all() for gr in grads)
    (gd,) = torch.autograd.grad(spd_dist(base, base.detach().clone().requires_grad_(True)), base)
    assert torch.isfinite(gd).all()


def test_checks():
    good = random_spd(4)
    assert is_spd(good).all()
    bad = good.clone()
    bad[1] = -bad[1]
    bad[2, 0, 1] += 1.0
    bad[3, 0, 0] = float("nan")
    rep = check_spd(bad, explain=True)
    assert rep.ok.tolist() == [True, False, False, False]
    assert "not symmetric" in rep.reason and "NaN" in rep.reason and "eigenvalue" in rep.reason
    with pytest.raises(NotSPDError, match="not SPD"):
        check_spd(bad)
    with pytest.raises(ShapeError, match=r"\(\.\.\., n, n\)"):
        sqrtm(torch.ones(3, 2))
