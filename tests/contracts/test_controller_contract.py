"""Contract every planning controller meets: deterministic under a seed, finite, in bounds,
right in shape and dtype, for odd batch sizes."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ContactState, CostParams, EnergyAwareMPPI, MPPIConfig

CONTROLLERS = {
    "mppi": dict(num_samples=16, horizon=6),
    "mppi_two_iterations": dict(num_samples=16, horizon=6, iterations=2),
    "mppi_refined": dict(num_samples=16, horizon=6, refine_steps=2),
    "mppi_all_prior": dict(num_samples=16, horizon=6, warm_start_fraction=0.0),
}


def _inputs(b: int, dtype: torch.dtype):
    k = torch.linspace(50.0, 800.0, b, dtype=dtype).reshape(b, 1, 1)
    st = ContactState.create(
        x_ee=torch.tensor([0.0, 0.0, 0.005], dtype=dtype).expand(b, 3),
        x_contact=torch.zeros(b, 3, dtype=dtype), sigma_hat=k * torch.eye(3, dtype=dtype),
        k_c=450.0, alpha=0.26)
    p = CostParams.create(q=[100.0, 100.0, 0.0], lambda_e=1.0, rho=10.0, gamma=10.0, f_min=1.0,
                          f_max=5.0, normal=[0.0, 0.0, -1.0], goal=[0.0, 0.0, 0.0], dtype=dtype)
    return st, p, torch.tensor([0.0, 0.0, -0.01], dtype=dtype)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
@pytest.mark.parametrize("b", [1, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_controller_contract(name, b, dtype):
    cfg = MPPIConfig(seed=11, **CONTROLLERS[name])
    runs = []
    for _ in range(2):
        ctrl = EnergyAwareMPPI(cfg)
        st, p, prior = _inputs(b, dtype)
        out = [ctrl.step(st, p, prior) for _ in range(3)]
        runs.append(out)
    for ra, rb in zip(*runs, strict=True):
        assert_close(ra.plan, rb.plan, atol=0, rtol=0)
    r = runs[0][-1]
    assert r.action.shape == (b, 3) and r.action.dtype == dtype
    assert r.plan.shape == (b, cfg.horizon, 3)
    assert r.weights.shape == (b, cfg.num_samples)
    assert bool(torch.isfinite(r.plan).all())
    assert bool((r.plan.abs() <= 0.05 + 1e-6).all())
    assert_close(r.weights.sum(-1), torch.ones(b, dtype=dtype))


# ---- the same contract for every rollout model (forte_torch.control.models)
def _mlp_module():
    """A small learned-style step model: the contact step plus a (seeded) MLP correction."""
    from forte_torch.control import ContactStepModule

    class Residual(torch.nn.Module):
        def __init__(self):
            super().__init__()
            g = torch.Generator().manual_seed(3)
            self.base = ContactStepModule()
            self.w1 = torch.nn.Parameter(1e-2 * torch.randn(6, 8, generator=g, dtype=torch.float64))
            self.w2 = torch.nn.Parameter(1e-2 * torch.randn(8, 3, generator=g, dtype=torch.float64))

        def forward(self, e, u, state, normal):
            x = torch.cat([e, u], -1)
            return self.base(e, u, state, normal) + 1e-3 * torch.tanh(x @ self.w1.to(x.dtype)) @ self.w2.to(x.dtype)

    return Residual()


def _rollout_models():
    from forte_torch.control import (
        ContactRollout,
        ContactStepModule,
        ModuleRollout,
        MujocoRollout,
        MujocoRolloutConfig,
    )
    from forte_torch.control.models import MujocoBodyRollout

    return {
        "contact": ContactRollout,
        "mujoco": lambda: MujocoRollout(MujocoRolloutConfig(nthread=2)),
        "mujoco_body": lambda: MujocoBodyRollout(MujocoRolloutConfig(nthread=2)),  # no body: the plain scene
        "module_contact_step": lambda: ModuleRollout(ContactStepModule()),
        "module_mlp": lambda: ModuleRollout(_mlp_module()),
    }


ROLLOUTS = sorted(_rollout_models())


def _actions(b: int, n: int, h: int, dtype, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    a = 0.01 * torch.randn(b, n, h, 3, generator=g, dtype=torch.float64)
    a[:, : n // 2, :, 2] = -0.015          # half press into the surface
    a[:, n // 2:, :, 2] = 0.02             # these lift off: free space
    return a.clamp(-0.05, 0.05).to(dtype)


@pytest.mark.parametrize("kind", ROLLOUTS)
@pytest.mark.parametrize("b", [1, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rollout_model_contract(kind, b, dtype):
    from forte_torch.control import Rollout, RolloutModel

    model = _rollout_models()[kind]()
    assert isinstance(model, RolloutModel)
    st, p, _ = _inputs(b, dtype)
    acts = _actions(b, 8, 5, dtype)
    r1, r2 = model(st, p, acts), model(st, p, acts)
    assert isinstance(r1, Rollout)
    assert r1.positions.shape == (b, 8, 5, 3) and r1.force.shape == (b, 8, 5, 3)
    assert r1.positions.dtype == dtype and r1.force.dtype == dtype
    assert bool(torch.isfinite(r1.positions).all()) and bool(torch.isfinite(r1.force).all())
    assert_close(r1.positions, r2.positions, atol=0, rtol=0)          # deterministic
    # the lifting samples end in free space: no force; the pressing ones push along n
    assert_close(r1.force[:, 4:, -1], torch.zeros_like(r1.force[:, 4:, -1]))
    f_n = (r1.force[:, :4, -1] * p.normal.reshape(1, 1, 3)).sum(-1)
    assert bool((f_n > 0).all())
    # a batch equals a loop of single problems
    for i in range(b):
        ri = model(st.index(i), p, acts[i:i + 1])
        tol = dict(atol=1e-5, rtol=1e-5) if dtype == torch.float32 else {}
        assert_close(ri.positions, r1.positions[i:i + 1], **tol)
        assert_close(ri.force, r1.force[i:i + 1], **tol)


@pytest.mark.parametrize("kind", ROLLOUTS)
@pytest.mark.parametrize("b", [1, 3])
def test_controller_contract_per_rollout_model(kind, b):
    """The MPPI contract above, with each rollout model and a user cost term."""
    dtype = torch.float64
    cfg = MPPIConfig(seed=5, num_samples=16, horizon=6)

    def effort(rollout, actions, state, params):
        return 10.0 * actions.square().sum(-1)

    runs = []
    for _ in range(2):
        ctrl = EnergyAwareMPPI(cfg, rollout=_rollout_models()[kind](), terms={"effort": effort})
        st, p, prior = _inputs(b, dtype)
        runs.append([ctrl.step(st, p, prior) for _ in range(3)])
    for ra, rb in zip(*runs, strict=True):
        assert_close(ra.plan, rb.plan, atol=0, rtol=0)
    r = runs[0][-1]
    assert r.action.shape == (b, 3) and r.plan.shape == (b, cfg.horizon, 3)
    assert bool(torch.isfinite(r.plan).all()) and bool((r.plan.abs() <= 0.05 + 1e-9).all())
    assert_close(r.weights.sum(-1), torch.ones(b, dtype=dtype))
    named = r.cost_terms.named()
    assert set(named) == {"tracking", "energy", "force_upper", "contact", "push_cone", "effort"}
    assert_close(sum(named.values()), r.costs)
    assert_close(named["effort"], 10.0 * r.samples.square().sum((-1, -2)))


def test_contact_rollout_generic_cost_equals_fused_default():
    """The generic eq. (3) of the contact model's Rollout is the fused default cost."""
    from forte_torch.control import ContactRollout, rollout_cost_terms, sample_cost

    st, p, _ = _inputs(3, torch.float64)
    acts = _actions(3, 16, 6, torch.float64)
    fused = sample_cost(st, p, acts)
    generic = rollout_cost_terms(ContactRollout()(st, p, acts), acts, st, p)
    for a, g in zip(fused, generic, strict=True):
        assert_close(g, a)


def test_module_rollout_of_the_contact_step_is_the_contact_model():
    from forte_torch.control import ContactRollout, ContactStepModule, ModuleRollout

    st, p, _ = _inputs(3, torch.float64)
    acts = _actions(3, 16, 6, torch.float64)
    a, m = ContactRollout()(st, p, acts), ModuleRollout(ContactStepModule())(st, p, acts)
    assert_close(m.positions, a.positions)
    assert_close(m.force, a.force)


def test_default_mppi_path_unchanged_by_explicit_contact_rollout():
    """Passing the contact model explicitly keeps the fused default (bit-identical plans)."""
    from forte_torch.control import ContactRollout

    cfg = MPPIConfig(seed=2, num_samples=32, horizon=8)
    st, p, prior = _inputs(2, torch.float64)
    a = EnergyAwareMPPI(cfg).step(st, p, prior)
    b = EnergyAwareMPPI(cfg, rollout=ContactRollout()).step(st, p, prior)
    assert_close(a.plan, b.plan, atol=0, rtol=0)
    assert_close(a.costs, b.costs, atol=0, rtol=0)


def test_rollout_and_term_errors_name_what_is_accepted():
    from forte_torch.control import ModuleRollout, MujocoRollout
    from forte_torch.exceptions import ConfigError, ShapeError

    with pytest.raises(ConfigError, match="taken by eq"):
        EnergyAwareMPPI(MPPIConfig(), terms={"energy": lambda *a: 0})
    with pytest.raises(ConfigError, match="differentiable"):
        EnergyAwareMPPI(MPPIConfig(refine_steps=2), rollout=MujocoRollout())
    with pytest.raises(ConfigError, match=r"nn\.Module"):
        ModuleRollout(lambda e, u, s, n: e)
    st, p, _ = _inputs(1, torch.float64)
    with pytest.raises(ShapeError, match=r"\(B, N, H, 3\)"):
        MujocoRollout()(st, p, torch.zeros(1, 4, 3))
    bad = EnergyAwareMPPI(MPPIConfig(num_samples=4, horizon=3), terms={"bad": lambda r, a, s, q: a.sum(-1).sum(-1)})
    with pytest.raises(ShapeError, match="must return"):
        bad.step(st, p)
    with pytest.raises(ConfigError, match="rollout"):
        MPPIConfig(rollout="mjx")


def test_differentiable_rollout_models_give_finite_gradients():
    from forte_torch.control import ContactStepModule, ModuleRollout

    for rollout in (None, ModuleRollout(ContactStepModule())):
        st, p, prior = _inputs(2, torch.float64)
        lam = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
        p = CostParams.create(q=[100.0, 100.0, 0.0], lambda_e=lam, rho=10.0, gamma=10.0, f_min=1.0,
                              f_max=5.0, normal=[0.0, 0.0, -1.0], goal=[0.0, 0.0, 0.0], dtype=torch.float64)
        terms = {"effort": lambda r, a, s, q: a.square().sum(-1)} if rollout is not None else None
        r = EnergyAwareMPPI(MPPIConfig(num_samples=16, horizon=5), rollout=rollout, terms=terms).step(st, p, prior)
        (g,) = torch.autograd.grad(r.expected_cost.sum(), lam)
        assert bool(torch.isfinite(g))


@pytest.mark.parametrize("kind", ROLLOUTS)
def test_rollout_models_settle_at_the_quasi_static_push(kind):
    """Held long enough, a constant push u along n presses until the environment returns
    the controller's K_c u (the target is re-set to x + u every step): F_n -> n^T K_c u."""
    model = _rollout_models()[kind]()
    st, p, _ = _inputs(3, torch.float64)          # problem 2: Sigma_hat = 800 I, fast to settle
    u = torch.zeros(3, 1, 80, 3, dtype=torch.float64)
    u[..., 2] = -0.01
    f_n = (model(st, p, u).force[2, 0, -1] * p.normal[0]).sum()
    assert_close(f_n, torch.tensor(450.0 * 0.01, dtype=torch.float64), rtol=0.02, atol=0.0)
