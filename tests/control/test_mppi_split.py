"""The MPPI's split for batched callers: prepare + mppi_step + commit equals step, and the
batched adaptive temperature equals the per-row one."""

from __future__ import annotations

import math

import pytest
import torch

from forte_torch.control import ContactState, CostParams, EnergyAwareMPPI, MPPIConfig
from forte_torch.control.mppi import adaptive_temperature, adaptive_temperatures, mppi_step


def _costs():
    g = torch.Generator().manual_seed(3)
    c = 1e3 * torch.rand(7, 64, generator=g, dtype=torch.float64)
    c[1, 5] = math.inf          # one non-finite sample
    c[2] = 4.0                  # all equal: the floor
    c[3, :63] = math.nan        # fewer than two finite: the floor
    c[4] = 1e-3 * c[4]          # a tiny spread
    return c


@pytest.mark.parametrize("target", [0.1, 0.5])
def test_adaptive_temperatures_equal_the_per_row_bisection(target):
    c = _costs()
    want = torch.tensor([adaptive_temperature(c[i], target, 0.05) for i in range(c.shape[0])],
                        dtype=torch.float64)
    got = torch.tensor(adaptive_temperatures(c, target, 0.05), dtype=torch.float64)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=0.0)
    assert got[2] == 0.05 and got[3] == 0.05
    # a target of at most one sample gives the floor
    assert adaptive_temperatures(c[:1], 1.0 / 64, 0.2) == [0.2]


def _problem():
    state = ContactState.create(x_ee=torch.tensor([0.55, 0.0, 0.14], dtype=torch.float64),
                                x_contact=torch.tensor([0.55, 0.0, 0.12], dtype=torch.float64),
                                sigma_hat=200.0 * torch.eye(3, dtype=torch.float64), k_c=600.0,
                                alpha=0.6, dtype=torch.float64)
    params = CostParams.create(q=[50.0, 50.0, 5.0], lambda_e=0.5, rho=1.0, gamma=2.0, f_min=2.8,
                               f_max=5.2, normal=[0.0, 0.0, -1.0], goal=[0.55, 0.0, 0.10],
                               dtype=torch.float64)
    return state, params


def test_prepare_step_commit_equals_step():
    state, params = _problem()
    prior = torch.tensor([0.0, 0.0, -0.01], dtype=torch.float64)
    cfg = MPPIConfig(num_samples=32, horizon=6, seed=4)
    a, b = EnergyAwareMPPI(cfg), EnergyAwareMPPI(cfg)
    for _ in range(3):
        want = a.step(state, params, prior)
        inp = b.prepare(state, params, prior)
        noise = torch.randn((1, cfg.num_samples, cfg.horizon, 3), generator=inp.generator,
                            dtype=torch.float64)
        res = mppi_step(inp.plan, inp.prior, state, params, noise_l=b.noise_factor,
                        max_offset=inp.bound, num_samples=cfg.num_samples, num_warm=cfg.num_warm,
                        temperature=inp.temperature, include_nominal=cfg.include_nominal, noise=noise)
        got = b.commit(res, state, params, inp.bound,
                       next_temperature=adaptive_temperatures(res.costs, cfg.target_ess, cfg.temperature))
        torch.testing.assert_close(got.plan, want.plan, rtol=0.0, atol=0.0)
        torch.testing.assert_close(got.weights, want.weights, rtol=0.0, atol=0.0)
        assert b.next_temperature == a.next_temperature
