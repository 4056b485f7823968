"""Issue 21, item 5: the normalised step's gain falls with the updates since the estimate
was set, so per-reading noise no longer stays on the estimate."""

from __future__ import annotations

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ControllerConfig, ForceController, MPPIConfig, OSCConfig
from forte_torch.control.controller import ContactReading
from forte_torch.estimation import EstimatorConfig, StiffnessEstimator
from forte_torch.exceptions import ConfigError

D = torch.float64


def test_the_schedule_resolves_per_step_rule_and_falls_to_its_floor() -> None:
    cfg = EstimatorConfig()
    assert cfg.gain_decay == 20.0 and cfg.gain(0) == 0.5
    assert cfg.gain(20) == pytest.approx(0.25) and cfg.gain(10_000) == 0.05
    assert EstimatorConfig(step="paper").gain_decay == 0.0
    assert EstimatorConfig(kind="diagonal").gain(50) == EstimatorConfig(kind="diagonal").rate
    assert EstimatorConfig(gain_decay=0).gain(50) == 0.5, "0: the constant rate (before issue 21)"


@pytest.mark.parametrize(("kw", "match"), [
    ({"gain_decay": -1}, r"gain_decay must be a number of updates in \[0, 1e6\]"),
    ({"step": "paper", "gain_decay": 5}, r"gain_decay applies to step 'normalized' only"),
    ({"eta0_min": 0.6}, r"eta0_min must lie in \(0, eta0=0.5\]"),
])
def test_bad_schedules_name_what_is_accepted(kw, match) -> None:
    with pytest.raises(ConfigError, match=match):
        EstimatorConfig(**kw)


def _readings(n: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """k = 25 along z with the spread of F/delta a damped cap gives (about +-20 %)."""
    g = torch.Generator().manual_seed(1)
    out = []
    for _ in range(n):
        d = torch.tensor([0.0, 0.0, 0.02 + 0.01 * float(torch.rand((), generator=g, dtype=D))], dtype=D)
        f = 25.0 * d * (1.0 + 0.2 * float(torch.randn((), generator=g, dtype=D)))
        out.append((f, d))
    return out


def test_the_module_and_the_loop_follow_the_same_schedule() -> None:
    cfg = EstimatorConfig(prior="MEDIUM")
    est = StiffnessEstimator(cfg, dtype=D)
    ctl = ForceController(estimator=cfg, mppi=MPPIConfig(num_samples=8, horizon=2), control=ControllerConfig(),
                          osc=OSCConfig(), sigma0=est.stiffness.clone())
    for f, d in _readings(40):
        est.update(f, d)
        ctl.estimate(f, d, ContactReading(depth=float(d[2]), f_n=float(f[2]), in_contact=True, gate=True))
    assert int(est.n_since_set) == 40
    assert_close(ctl.sigma[0], est.stiffness, rtol=1e-12, atol=1e-9)
    est.reset_prior("MEDIUM", keep_matrix=False)
    assert int(est.n_since_set) == 0 and int(est.n_updates) == 40


def test_noisy_readings_leave_less_noise_on_the_estimate() -> None:
    """The last 20 of 80 noisy readings: the estimate's spread along z under the schedule is
    under half of the constant gain's."""
    def spread(cfg: EstimatorConfig) -> float:
        est = StiffnessEstimator(cfg, dtype=D)
        trail = []
        for f, d in _readings(80):
            est.update(f, d)
            trail.append(float(est.stiffness[2, 2]))
        return float(torch.tensor(trail[-20:], dtype=D).std()) / 25.0

    assert spread(EstimatorConfig(prior="LOW")) < 0.5 * spread(EstimatorConfig(prior="LOW", gain_decay=0))
