import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from spd_testing import close, random_spd

from forte_torch.estimation import (
    EstimatorConfig,
    EstimatorKind,
    StepRule,
    StiffnessEstimator,
    diagonal_update,
    euclidean_clipped_update,
    fit_learning_rate,
    loss_gradient,
    normalized_eta,
    prequential_loss,
    prior_matrix,
    riemannian_update,
    unroll,
)
from forte_torch.exceptions import ConfigError, ForteError, NotSPDError, ShapeError
from forte_torch.spd import is_spd

UPDATES = {
    "riemannian": riemannian_update,
    "euclidean_clipped": euclidean_clipped_update,
    "diagonal": diagonal_update,
}
ETA = {"riemannian": 5e-3, "euclidean_clipped": 250.0, "diagonal": 5e-3}


def _excitation(n, k_true, generator, dtype=torch.float64, noise=0.0):
    """Persistently exciting presses: δ in random directions of ~2 cm, F = K δ (+ noise)."""
    d = 0.02 * torch.randn(n, 3, dtype=dtype, generator=generator)
    f = (k_true @ d.unsqueeze(-1)).squeeze(-1) + noise * torch.randn(n, 3, dtype=dtype, generator=generator)
    return f, d


spd_cond = st.floats(min_value=1.0, max_value=1e6)
vec = st.lists(st.floats(min_value=-1.0, max_value=1.0), min_size=3, max_size=3)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    cond=spd_cond,
    log_scale=st.floats(min_value=-1.0, max_value=4.0),
    force=vec,
    delta=vec,
    f_scale=st.floats(min_value=0.0, max_value=100.0),
    d_scale=st.floats(min_value=0.0, max_value=0.1),
    log_eta=st.floats(min_value=-6.0, max_value=3.0),
)
def test_riemannian_preserves_spd(seed, cond, log_scale, force, delta, f_scale, d_scale, log_eta):
    g = torch.Generator().manual_seed(seed)
    s = random_spd(cond=cond, scale=10.0**log_scale, generator=g)
    f = torch.tensor(force, dtype=torch.float64) * f_scale
    d = torch.tensor(delta, dtype=torch.float64) * d_scale
    res = riemannian_update(s, f, d, eta=10.0**log_eta)
    out = res.stiffness
    assert torch.isfinite(out).all()
    close(out, out.transpose(-1, -2))
    # Large η drives the condition number far past 1e16, where eigvalsh cannot resolve
    # the small eigenvalues; a Cholesky factorisation (backward stable) still decides.
    assert int(torch.linalg.cholesky_ex(out).info) == 0
    if torch.linalg.cond(out) < 1e10:
        assert is_spd(out)
    if bool(res.nonfinite):  # an unrepresentable step is rejected, never written
        close(res.stiffness, s)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), log_eta=st.floats(min_value=-3.0, max_value=3.0), kind=st.sampled_from(sorted(UPDATES)))
def test_floor_holds_in_float32(seed, log_eta, kind):
    g = torch.Generator().manual_seed(seed)
    s = random_spd(8, cond=1e3, scale=10.0, generator=g).to(torch.float32)  # λ >= 0.32
    f = (50 * torch.randn(8, 3, generator=g, dtype=torch.float64)).to(torch.float32)
    d = (0.05 * torch.randn(8, 3, generator=g, dtype=torch.float64)).to(torch.float32)
    for _ in range(5):
        s = UPDATES[kind](s, f, d, eta=10.0**log_eta, floor=0.1).stiffness
    lam = torch.linalg.eigvalsh(s.double())
    # the floor holds up to float32 rounding of the matrix scale
    slack = 8 * torch.finfo(torch.float32).eps * lam[..., -1]
    assert (lam[..., 0] >= 0.1 - slack).all(), lam.min()


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cond=st.floats(1.0, 1e4), kind=st.sampled_from(["riemannian", "euclidean_clipped"]))
def test_exact_prediction_leaves_estimate_unchanged(seed, cond, kind):
    g = torch.Generator().manual_seed(seed)
    s = random_spd(4, cond=cond, generator=g)
    d = 0.02 * torch.randn(4, 3, dtype=torch.float64, generator=g)
    f = (s @ d.unsqueeze(-1)).squeeze(-1)
    res = UPDATES[kind](s, f, d, eta=ETA[kind])
    close(res.stiffness, s, rtol=1e-9, atol=1e-8)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cond=st.floats(1.0, 16.0))
def test_persistent_excitation_converges(seed, cond):
    # The library's step (the normalised one) converges under persistent excitation. The
    # paper's fixed eta = 5e-3 does not for every seed at cond <= 16 in 1000 steps (11 of 100
    # hypothesis seeds missed rtol 1e-3): it is not claimed here (see estimator_ablation.py).
    g = torch.Generator().manual_seed(seed)
    k_true = random_spd(cond=cond, scale=200.0, generator=g)
    f, d = _excitation(1000, k_true, g)
    s = prior_matrix("MEDIUM", dtype=torch.float64)
    for t in range(f.shape[0]):
        s = riemannian_update(s, f[t], d[t], eta=normalized_eta(s, f[t], d[t], 0.5)).stiffness
    close(s, k_true, rtol=1e-6, atol=1e-6 * float(k_true.abs().max()))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cond=st.floats(1.0, 4.0))
def test_paper_fixed_eta_converges_where_it_is_stable(seed, cond):
    # eq. (2) with eta = 5e-3 moves log Sigma by eta Sigma^2 delta^2 (k/Sigma - 1): with
    # eigenvalues in [50, 200] N/m and 2 cm presses that gain stays below 0.1, and 1000
    # presses reach k (measured: worst 7.4e-4 of max|k| over 150 random seeds). Stiffer or
    # worse-conditioned K is where it fails (11 of 100 seeds at cond <= 16, scale 200).
    g = torch.Generator().manual_seed(seed)
    k_true = random_spd(cond=cond, scale=100.0, generator=g)
    f, d = _excitation(1000, k_true, g)
    s = prior_matrix("MEDIUM", dtype=torch.float64)
    for t in range(f.shape[0]):
        s = riemannian_update(s, f[t], d[t], eta=5e-3).stiffness
    close(s, k_true, rtol=0.0, atol=2e-3 * float(k_true.abs().max()))


@pytest.mark.parametrize("kind", sorted(UPDATES))
@pytest.mark.parametrize("shape", [(), (1,), (3, 4, 5)])
def test_batched_equals_loop(kind, shape):
    g = torch.Generator().manual_seed(7)
    s = random_spd(*shape, cond=20.0, generator=g)
    if kind == "diagonal":
        s = torch.diag_embed(torch.diagonal(s, dim1=-2, dim2=-1))
    f = 5 * torch.randn(*shape, 3, dtype=torch.float64, generator=g)
    d = 0.02 * torch.randn(*shape, 3, dtype=torch.float64, generator=g)
    mask = torch.rand(shape, generator=g, dtype=torch.float64) > 0.3
    out = UPDATES[kind](s, f, d, eta=ETA[kind], mask=mask).stiffness
    assert out.shape == s.shape
    flat_s, flat_f, flat_d, flat_m = s.reshape(-1, 3, 3), f.reshape(-1, 3), d.reshape(-1, 3), mask.reshape(-1)
    singles = torch.stack([
        UPDATES[kind](flat_s[i], flat_f[i], flat_d[i], eta=ETA[kind], mask=flat_m[i]).stiffness
        for i in range(flat_s.shape[0])
    ])
    close(out.reshape(-1, 3, 3), singles)
    close(out[~mask], s[~mask])  # masked-out elements hold


def test_autograd_gradient_matches_analytic():
    g = torch.Generator().manual_seed(3)
    s = random_spd(5, generator=g)
    f = torch.randn(5, 3, dtype=torch.float64, generator=g)
    d = torch.randn(5, 3, dtype=torch.float64, generator=g)
    e = f - (s @ d.unsqueeze(-1)).squeeze(-1)
    close(loss_gradient(s, f, d), -e.unsqueeze(-1) * d.unsqueeze(-2))


@pytest.mark.parametrize("kind", sorted(UPDATES))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_and_device_preserved(kind, dtype):
    s = prior_matrix("MEDIUM", dtype=dtype).expand(2, 3, 3)
    f = torch.ones(2, 3, dtype=dtype)
    d = torch.full((2, 3), 0.01, dtype=dtype)
    res = UPDATES[kind](s, f, d, eta=ETA[kind])
    assert res.stiffness.dtype == dtype and res.stiffness.device == s.device
    est = StiffnessEstimator(EstimatorConfig(kind=kind), batch_shape=(2,), dtype=dtype)
    est.update(f, d)
    assert est.stiffness.dtype == dtype
    est64 = est.to(torch.float64)
    assert est64.stiffness.dtype == torch.float64


@pytest.mark.parametrize("kind", sorted(UPDATES))
def test_nan_and_inf_are_skipped_and_counted(kind):
    est = StiffnessEstimator(EstimatorConfig(kind=kind), batch_shape=(4,), dtype=torch.float64)
    before = est.stiffness.clone()
    f = torch.tensor([[0, 0, 4.0], [float("nan"), 0, 1], [0, float("inf"), 1], [0, 0, 1.0]], dtype=torch.float64)
    d = torch.tensor([[0, 0, 0.02], [0, 0, 0.02], [0, 0, 0.02], [0, 0, float("-inf")]], dtype=torch.float64)
    step = est.update(f, d)
    assert step.nonfinite.tolist() == [False, True, True, True]
    assert est.n_nonfinite.tolist() == [0, 1, 1, 1]
    assert est.n_updates.tolist() == [0, 0, 0, 0] or est.n_updates[0] == 1
    assert torch.isfinite(est.stiffness).all()
    close(est.stiffness[1:], before[1:])
    # gradients stay finite too
    s = before.clone().requires_grad_(True)
    out = UPDATES[kind](s, f, d, eta=ETA[kind]).stiffness
    (grad,) = torch.autograd.grad(out.sum(), s)
    assert torch.isfinite(grad).all()


def test_exact_update_counts_and_zero_delta():
    est = StiffnessEstimator(batch_shape=(2,), dtype=torch.float64)
    f = torch.tensor([[0, 0, 4.0], [0, 0, 0.0]], dtype=torch.float64)
    d = torch.tensor([[0, 0, 0.02], [0, 0, 0.0]], dtype=torch.float64)
    step = est.update(f, d, mask=torch.tensor([True, False]))
    assert step.updated.tolist() == [True, False]
    assert est.n_updates.tolist() == [1, 0]


def test_wrong_shapes_raise_with_expected_shape():
    s = prior_matrix(dtype=torch.float64)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3\)"):
        riemannian_update(s, torch.zeros(2), torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ShapeError, match=r"\(\.\.\., 3, 3\)"):
        riemannian_update(torch.zeros(2, 2), torch.zeros(3), torch.zeros(3))
    with pytest.raises(ShapeError, match=r"\(4, 3\)"):
        riemannian_update(s.expand(4, 3, 3), torch.zeros(3, 3, dtype=torch.float64), torch.zeros(4, 3, dtype=torch.float64))
    est = StiffnessEstimator(batch_shape=(2,))
    with pytest.raises(ForteError, match="mask must have shape"):
        est.update(torch.zeros(2, 3), torch.zeros(2, 3), mask=torch.ones(3, dtype=torch.bool))


def test_bad_construction_raises():
    with pytest.raises(ConfigError, match="eta must be"):
        EstimatorConfig(eta=0.0)
    with pytest.raises(ConfigError, match="eta must be"):
        EstimatorConfig(eta=-1e-3)
    with pytest.raises(ConfigError, match="unknown estimator 'riemanian'; accepted: riemannian, euclidean_clipped, diagonal"):
        EstimatorConfig(kind="riemanian")
    with pytest.raises(NotSPDError, match="eigenvalue"):
        StiffnessEstimator(initial=-torch.eye(3))
    with pytest.raises(ConfigError, match="step_clip"):
        EstimatorConfig(kind="diagonal", step_clip=0.025)


def test_reset_prior_keeps_matrix_by_default():
    est = StiffnessEstimator(batch_shape=(), dtype=torch.float64)
    for _ in range(10):
        est.update(torch.tensor([0, 0, 1.0], dtype=torch.float64), torch.tensor([0, 0, 0.02], dtype=torch.float64))
    learned = est.stiffness.clone()
    assert learned[2, 2] < 150.0
    est.reset_prior(("LOW", "LOW", "HIGH"))
    close(est.stiffness, learned)
    close(est.prior_stiffness, torch.diag(torch.tensor([50.0, 50.0, 800.0], dtype=torch.float64)))
    est.reset_prior("HIGH", keep_matrix=False)
    close(est.stiffness, 800.0 * torch.eye(3, dtype=torch.float64))


def test_step_clip_limits_relative_change():
    s = prior_matrix(dtype=torch.float64)
    f = torch.tensor([0, 0, 0.1], dtype=torch.float64)  # k=5 against a prior of 200
    d = torch.tensor([0, 0, 0.02], dtype=torch.float64)
    free = riemannian_update(s, f, d, eta=5e-3).stiffness
    clipped = riemannian_update(s, f, d, eta=5e-3, step_clip=0.025).stiffness
    close(clipped[2, 2], torch.tensor(200.0 * 0.975, dtype=torch.float64))
    assert free[2, 2] < clipped[2, 2]


def test_unroll_is_differentiable_in_eta_and_initial():
    g = torch.Generator().manual_seed(5)
    k_true = torch.diag(torch.tensor([100.0, 300.0, 50.0], dtype=torch.float64))
    f, d = _excitation(6, k_true, g)
    s0 = prior_matrix(dtype=torch.float64).requires_grad_(True)
    eta = torch.tensor(5e-3, dtype=torch.float64, requires_grad=True)
    cfg = EstimatorConfig(step="paper")

    def loss(s0_, eta_):
        return prequential_loss(unroll(cfg, s0_, f, d, eta=eta_), f, d)

    assert torch.autograd.gradcheck(loss, (s0, eta))


def test_fit_learning_rate_improves_prediction():
    g = torch.Generator().manual_seed(11)
    k_true = torch.diag(torch.tensor([50.0, 50.0, 800.0], dtype=torch.float64))
    f, d = _excitation(30, k_true, g, noise=0.05)
    s0 = prior_matrix(dtype=torch.float64)
    fit = fit_learning_rate(f, d, s0, eta0=1e-4, steps=40, lr=0.2)
    assert fit.final_loss < 0.5 * fit.initial_loss
    assert fit.eta > 1e-4
    assert math.isfinite(fit.eta)


def test_estimator_kind_parse_accepts_strings():
    assert EstimatorKind.parse("DIAGONAL") is EstimatorKind.DIAGONAL


def test_normalized_step_is_scale_invariant_and_bounded():
    # one axis: log-step = η₀ r / max(1, |r|), r = k/Σ - 1, whatever k and δ
    for k, depth in ((50.0, 0.02), (150.0, 0.001), (1600.0, 0.005)):
        est = StiffnessEstimator(EstimatorConfig(step="normalized", eta0=0.5), dtype=torch.float64)
        f = torch.tensor([0, 0, -k * depth], dtype=torch.float64)
        d = torch.tensor([0, 0, -depth], dtype=torch.float64)
        est.update(f, d)
        r = k / 200.0 - 1.0
        expected = 200.0 * math.exp(0.5 * r / max(1.0, abs(r)))
        close(est.stiffness[2, 2], torch.tensor(expected, dtype=torch.float64))
    # a reading the linear model cannot explain (force across the penetration) moves
    # every eigenvalue by at most a factor e^η₀
    g = torch.Generator().manual_seed(4)
    s0 = random_spd(64, cond=100.0, generator=g)
    d = 0.02 * torch.randn(64, 3, dtype=torch.float64, generator=g)
    f = 50.0 * torch.randn(64, 3, dtype=torch.float64, generator=g)
    s1 = riemannian_update(s0, f, d, eta=normalized_eta(s0, f, d, 0.5)).stiffness
    chol = torch.linalg.cholesky(s0)
    whitened = torch.linalg.solve_triangular(chol, torch.linalg.solve_triangular(chol, s1, upper=False).mT, upper=False)
    w = torch.linalg.eigvalsh(whitened)  # generalised eigenvalues of (Σ₁, Σ₀)
    assert (w.log().abs() <= 0.5 + 1e-9).all()
    with pytest.raises(ConfigError, match="normalized"):
        EstimatorConfig(kind="diagonal", step="normalized")


def test_config_default_is_what_the_loop_runs_and_names_both_rates():
    from forte_torch.runner import EpisodeConfig

    cfg = EstimatorConfig()
    assert cfg.step is StepRule.NORMALIZED and cfg.rate == cfg.eta0 == 0.5
    assert cfg.eta == 5e-3  # the paper's fixed η, in force only under step="paper"
    assert EpisodeConfig().estimator == cfg
    paper = EstimatorConfig(step="paper")
    assert paper.rate == paper.eta == 5e-3 and not paper.normalized
    assert EstimatorConfig(kind="diagonal").step is StepRule.PAPER
    with pytest.raises(ConfigError, match="eta0 must be"):
        EstimatorConfig(eta0=0.0)
    with pytest.raises(ConfigError, match="unknown estimator step 'normalised'; accepted: normalized, paper"):
        EstimatorConfig(step="normalised")
