"""Tests of the task-space contact rollout model."""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control.rollout import (
    ContactState,
    osc_settling_fraction,
    predict_step,
    rollout_positions,
)
from forte_torch.exceptions import ConfigError, ShapeError

F64 = torch.float64
DOWN = torch.tensor([[0.0, 0.0, -1.0]], dtype=F64)


def _state(x_ee=(0.0, 0.0, 0.03), sigma=None, kc=450.0, alpha=0.3, b=None):
    sigma = 200 * torch.eye(3, dtype=F64) if sigma is None else sigma
    return ContactState.create(x_ee=torch.tensor(x_ee, dtype=F64), x_contact=torch.zeros(3, dtype=F64),
                               sigma_hat=sigma, k_c=kc, alpha=alpha)


def _reference(state: ContactState, normal, actions):
    """Plain loop with explicit equilibria (an independent implementation of the model)."""
    b, n, h, _ = actions.shape
    out = torch.zeros_like(actions)
    for i in range(b):
        s, k, a = state.sigma_hat[i], state.k_c[i], float(state.alpha[i])
        xc, nn = state.x_contact[i], normal[i]
        for j in range(n):
            x = state.x_ee[i].clone()
            for t in range(h):
                p = x + actions[i, j, t]
                if float(nn @ (p - xc)) > 0:
                    xstar = torch.linalg.solve(k + s, k @ p + s @ xc)
                else:
                    xstar = p
                x = x + a * (xstar - x)
                out[i, j, t] = x
    return out


def test_settling_fraction_value():
    kd = 2 * math.sqrt(150.0)
    assert osc_settling_fraction(0.05) == pytest.approx(1 - math.exp(-0.05 * 150.0 / kd))
    with pytest.raises(ConfigError):
        osc_settling_fraction(0.0)


def test_free_space_is_a_cumulative_sum():
    st = _state(x_ee=(0.0, 0.0, 0.5))
    g = torch.Generator().manual_seed(0)
    u = 0.01 * torch.randn(1, 4, 6, 3, generator=g, dtype=F64)
    pos = rollout_positions(st, DOWN, u)
    assert_close(pos, st.x_ee.reshape(1, 1, 1, 3) + 0.3 * u.cumsum(dim=2))


def test_matches_reference_loop_with_contact_switching():
    g = torch.Generator().manual_seed(3)
    a = torch.randn(2, 3, 3, generator=g, dtype=F64)
    sig = 100 * (a @ a.mT) + 50 * torch.eye(3, dtype=F64)
    st = ContactState.create(x_ee=torch.tensor([[0.0, 0.0, 0.01], [0.01, 0.0, -0.005]], dtype=F64),
                             x_contact=torch.zeros(2, 3, dtype=F64), sigma_hat=sig,
                             k_c=torch.diag(torch.tensor([300.0, 400.0, 500.0], dtype=F64)),
                             alpha=torch.tensor([0.3, 0.7], dtype=F64))
    normal = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.6, -0.8]], dtype=F64)
    u = 0.02 * torch.randn(2, 5, 8, 3, generator=g, dtype=F64) - torch.tensor([0, 0, 0.01], dtype=F64)
    pos = rollout_positions(st, normal, u)
    ref = _reference(st, normal, u)
    assert_close(pos, ref)
    # both branches occur in this draw
    depth = (pos * normal.reshape(2, 1, 1, 3)).sum(-1)
    assert bool((depth > 0).any()) and bool((depth < 0).any())


def test_steady_contact_force_equals_controller_push():
    """A constant action held in contact settles where Sigma_hat delta = K_c u."""
    sigma = torch.tensor([[300.0, 20.0, 0.0], [20.0, 200.0, 0.0], [0.0, 0.0, 800.0]], dtype=F64)
    kc = torch.diag(torch.tensor([400.0, 450.0, 500.0], dtype=F64))
    st = ContactState.create(x_ee=torch.zeros(3, dtype=F64), x_contact=torch.zeros(3, dtype=F64),
                             sigma_hat=sigma, k_c=kc, alpha=0.4)
    u = torch.tensor([0.001, 0.0, -0.02], dtype=F64)
    pos = rollout_positions(st, DOWN, u.expand(1, 1, 200, 3))
    x_inf = pos[0, 0, -1]
    assert_close(sigma @ x_inf, kc @ u)


def test_uses_sigma_hat():
    u = torch.tensor([0.0, 0.0, -0.02], dtype=F64).expand(1, 1, 60, 3)
    soft = rollout_positions(_state(sigma=50 * torch.eye(3, dtype=F64), x_ee=(0, 0, 0)), DOWN, u)
    stiff = rollout_positions(_state(sigma=800 * torch.eye(3, dtype=F64), x_ee=(0, 0, 0)), DOWN, u)
    assert float(soft[0, 0, -1, 2]) < float(stiff[0, 0, -1, 2]) < 0


def test_batched_equals_loop_and_predict_step():
    g = torch.Generator().manual_seed(4)
    sig = torch.stack([k * torch.eye(3, dtype=F64) for k in (50.0, 200.0, 800.0)])
    st = ContactState.create(x_ee=torch.tensor([0.0, 0.0, 0.005], dtype=F64), x_contact=torch.zeros(3, dtype=F64),
                             sigma_hat=sig, k_c=450.0, alpha=0.3)
    normal = DOWN.expand(3, 3)
    u = 0.01 * torch.randn(3, 4, 5, 3, generator=g, dtype=F64)
    pos = rollout_positions(st, normal, u)
    for i in range(3):
        assert_close(pos[i:i + 1], rollout_positions(st.index(i), normal[i:i + 1], u[i:i + 1]))
    assert_close(predict_step(st, normal, u[:, 0, 0]), pos[:, 0, 0])


def test_gradients_through_rollout():
    st0 = _state(x_ee=(0.0, 0.0, 0.0))
    u = torch.tensor([0.0, 0.0, -0.01], dtype=F64).expand(1, 2, 3, 3).clone().requires_grad_(True)
    sig = (250 * torch.eye(3, dtype=F64)).requires_grad_(True)

    def f(u, sig):
        st = ContactState(x_ee=st0.x_ee, x_contact=st0.x_contact, sigma_hat=sig.unsqueeze(0),
                          k_c=st0.k_c, alpha=st0.alpha)
        return rollout_positions(st, DOWN, u)

    assert torch.autograd.gradcheck(f, (u, sig))


def test_bad_inputs():
    with pytest.raises(ConfigError, match="alpha"):
        _state(alpha=1.5)
    with pytest.raises(ShapeError, match="sigma_hat"):
        ContactState.create(x_ee=[0, 0, 0], x_contact=[0, 0, 0], sigma_hat=torch.eye(2), k_c=1.0, alpha=0.5)
    with pytest.raises(ShapeError, match="actions"):
        rollout_positions(_state(), DOWN, torch.zeros(1, 2, 3, dtype=F64))


def test_inv3_matches_linalg_inv():
    from forte_torch.control.rollout import inv3

    g = torch.Generator().manual_seed(8)
    a = torch.randn(4, 2, 3, 3, generator=g, dtype=F64)
    m = a @ a.mT + 0.5 * torch.eye(3, dtype=F64)
    assert_close(inv3(m), torch.linalg.inv(m))
