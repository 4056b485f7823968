"""Tuning on the surrogate: the searches share a budget, the gradient search improves its
loss, the overrides reach the episode configuration, and ``forte tune`` runs."""

from __future__ import annotations

import pytest
import torch

from forte_torch.control.surrogate import SurrogateConfig
from forte_torch.exceptions import ConfigError
from forte_torch.runner import EpisodeConfig
from forte_torch.tuning import SEARCH_BOX, episode_overrides, gradient_tune, grid_search

SMALL = SurrogateConfig(steps=12, num_samples=8, horizon=4, start_height=0.006, success_consecutive=3)


def test_gradient_tune_keeps_the_best_measured_loss_and_stays_in_the_box():
    res = gradient_tune([100.0, 400.0], [0], SMALL, iterations=4, lr=0.2)
    assert res.episodes == 8 and len(res.history) == 4
    assert res.loss == pytest.approx(min(res.history), rel=1e-9)
    assert res.loss <= res.history[0]
    for name, (lo, hi) in SEARCH_BOX.items():
        assert lo * (1 - 1e-9) <= res.params[name] <= hi * (1 + 1e-9)
    assert 0 < res.ess_fraction <= 1


def test_grid_search_uses_the_budget_it_is_given():
    res = grid_search([100.0, 400.0], [0], SMALL, budget=10)
    assert res.episodes == 10 and len(res.history) == 5


def test_overrides_are_a_valid_episode_config():
    params = {"eta0": 0.4, "lambda_e": 2.0, "rho": 30.0, "gamma": 60.0, "band_margin": 0.2, "temperature": 5.0}
    cfg = EpisodeConfig(**episode_overrides(params))
    assert cfg.control.cost_weights == (2.0, 30.0, 60.0)
    assert cfg.estimator.eta0 == 0.4 and cfg.mppi.temperature == 5.0
    assert episode_overrides(None) == {}
    with pytest.raises(ConfigError, match="cost_weights"):
        EpisodeConfig(control={"cost_weights": [1.0, -2.0, 3.0]})


def test_cost_weights_replace_the_plan_weights_only_where_the_plan_regulates_force():
    from forte_torch.control import (
        ControllerConfig,
        CostParams,
        ForceController,
        MPPIConfig,
        OSCConfig,
    )
    from forte_torch.estimation import EstimatorConfig

    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(), osc=OSCConfig(),
                          control=ControllerConfig(cost_weights=(2.0, 30.0, 60.0)),
                          sigma0=200 * torch.eye(3, dtype=torch.float64))
    press = CostParams.create(q=1.0, lambda_e=1.0, rho=50.0, gamma=50.0, f_min=1.0, f_max=2.0,
                              normal=[0, 0, -1.0], goal=[0, 0, 0.0], dtype=torch.float64)
    approach = CostParams.create(q=1.0, lambda_e=0.0, rho=0.0, gamma=0.0, f_min=0.0, f_max=1.0,
                                 normal=[0, 0, -1.0], goal=[0, 0, 0.0], dtype=torch.float64)
    p = ctl.apply_weights(press)
    assert (float(p.lambda_e), float(p.rho), float(p.gamma)) == (2.0, 30.0, 60.0)
    assert ctl.apply_weights(approach) is approach


@pytest.mark.slow
def test_forte_tune_tiny(tmp_path, capsys):
    from forte_torch.cli import main

    assert main(["tune", "--tiny", "--holdout-k", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "tuned: eta0=" in text and "ESS" in text
    assert (tmp_path / "tuned.json").is_file()
    assert main(["tune", "--lr", "-1"]) == 1


def test_the_surrogate_band_is_the_spring_validators_rule() -> None:
    from forte_torch.control.surrogate import spring_band as band_t
    from forte_torch.planning.validators import ValidatorConfig
    from forte_torch.tasks.spring import spring_band

    for cfg in (ValidatorConfig(), ValidatorConfig(band_lo_frac=0.6, band_hi_frac=1.5, band_floor_N=1.0)):
        f_star = torch.tensor([0.1, 0.5, 1.0, 2.0, 5.0, 40.0, 75.0], dtype=torch.float64)
        lo, hi = band_t(f_star, cfg)
        ref = torch.tensor([spring_band(float(f), cfg) for f in f_star], dtype=torch.float64)
        torch.testing.assert_close(torch.stack([lo, hi], -1), ref, rtol=0, atol=1e-6)
