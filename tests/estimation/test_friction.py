"""The online friction estimator (issue 22, item 5): slip readings measure, stick readings
bound from below, bad readings change nothing."""

from __future__ import annotations

import math

import pytest

from forte_torch.estimation.friction import FrictionConfig, FrictionEstimator
from forte_torch.exceptions import ConfigError

W = 0.09 * 9.81
DT = 0.05


def _run(est, steps, *, f_n, f_t, v_body, v_hand=None):
    z_b = z_h = 0.0
    v_hand = v_body if v_hand is None else v_hand
    out = None
    for _ in range(steps):
        out = est.update(f_n=f_n, f_t=f_t, body_rise=z_b, hand_rise=z_h, weight=W, dt=DT)
        z_b += v_body * DT
        z_h += v_hand * DT
    return out


def test_a_sliding_box_measures_the_wall_friction_from_a_low_prior():
    est = FrictionEstimator(0.25, 1.0)
    true_mu = 0.5
    f_n = 8.0
    out = _run(est, 40, f_n=f_n, f_t=W + true_mu * f_n, v_body=0.02)
    assert out.wall == "slip" and out.hand == "stick"
    assert est.mu_wall == pytest.approx(true_mu, rel=1e-3)
    assert est.counts()["wall_slip"] == 39      # the first step has no rate yet
    # sticking under a load of 4.88 N at 8 N bounds the hand's friction below by 0.61
    assert est.mu_hand == pytest.approx(1.0)


def test_a_stuck_box_raises_a_low_estimate_to_the_median_bound():
    est = FrictionEstimator(0.25, 1.0, FrictionConfig(window=5))
    _run(est, 3, f_n=8.0, f_t=W + 0.4 * 8.0, v_body=0.0)
    assert est.mu_wall == 0.25                   # fewer bounds than the window: no change yet
    _run(est, 10, f_n=8.0, f_t=W + 0.4 * 8.0, v_body=0.0)
    assert est.mu_wall == pytest.approx(0.4)
    # a stick reading never lowers an estimate above it
    _run(est, 10, f_n=8.0, f_t=W + 0.1 * 8.0, v_body=0.0)
    assert est.mu_wall == pytest.approx(0.4)


def test_a_hand_slipping_up_the_face_measures_the_hand_friction():
    est = FrictionEstimator(0.5, 1.5)
    _run(est, 30, f_n=6.0, f_t=0.7 * 6.0, v_body=0.0, v_hand=0.03)
    assert est.mu_hand == pytest.approx(0.7, rel=1e-2)   # 29 readings at rate 0.2 from 1.5


def test_bad_readings_change_nothing_and_are_counted():
    est = FrictionEstimator(0.3, 1.0)
    for bad in (math.nan, math.inf):
        est.update(f_n=bad, f_t=3.0, body_rise=0.0, hand_rise=0.0, weight=W, dt=DT)
    est.update(f_n=0.2, f_t=3.0, body_rise=0.0, hand_rise=0.0, weight=W, dt=DT)   # no contact
    est.update(f_n=0.2, f_t=3.0, body_rise=0.01, hand_rise=0.01, weight=W, dt=DT)
    assert (est.mu_wall, est.mu_hand) == (0.3, 1.0)
    assert est.counts()["skipped"] == 2


def test_bad_settings_are_refused_with_the_field_named():
    with pytest.raises(ConfigError, match="rate"):
        FrictionConfig(rate=0.0)
    with pytest.raises(ConfigError, match="window"):
        FrictionConfig(window=0)
    with pytest.raises(ConfigError, match="prior mu_wall"):
        FrictionEstimator(-0.1, 1.0)


def test_a_hand_creeping_with_the_sliding_box_is_no_slip():
    """The wall lift's hand creeps up the box at 6-10 mm/s while the box rises at 27-74
    mm/s; those steps bound mu_hand from below instead of measuring it."""
    est = FrictionEstimator(0.5, 1.0)
    out = _run(est, 20, f_n=8.0, f_t=W + 0.5 * 8.0, v_body=0.05, v_hand=0.058)
    assert out.hand == "stick" and est.mu_hand == pytest.approx(1.0)
    assert est.counts()["hand_slip"] == 0
    # a hand that moves on the box faster than half the box's speed is slipping
    est = FrictionEstimator(0.5, 1.0)
    out = _run(est, 20, f_n=8.0, f_t=0.8 * 8.0, v_body=0.01, v_hand=0.03)
    assert out.hand == "slip" and est.mu_hand < 1.0


def _close(a: float, b: float, rel: float = 1e-9) -> None:
    import torch

    torch.testing.assert_close(torch.tensor(float(a), dtype=torch.float64), torch.tensor(float(b), dtype=torch.float64),
                               rtol=rel, atol=1e-12)


def test_a_high_prior_is_planned_with_the_least_the_readings_allow_until_a_slip():
    """Under a too-high mu_wall the object model says no push lifts the box, so the plan
    takes the least wall friction the stick readings allow (0 before any) until a slip."""
    est = FrictionEstimator(1.0, 1.0)
    _close(est.plan_mu_wall, 0.0)
    _close(est.mu_wall, 1.0)
    _run(est, 4, f_n=8.0, f_t=W + 0.3 * 8.0, v_body=0.0)   # 3 stick readings at a ratio of 0.3
    _close(est.plan_mu_wall, 0.3)
    _close(est.mu_wall, 1.0)                               # the estimate itself only rises
    # the first slip drops the prior: the estimate is the measurement, and the plan follows it
    est.update(f_n=8.0, f_t=W + 0.5 * 8.0, body_rise=0.02, hand_rise=0.02, weight=W, dt=DT)
    assert est.counts()["wall_slip"] == 1
    _close(est.mu_wall, 0.5)
    _close(est.plan_mu_wall, 0.5)


def test_the_pessimistic_estimator_keeps_the_prior_and_the_constant_rate():
    est = FrictionEstimator(1.0, 1.0, FrictionConfig(optimistic=False))
    _run(est, 4, f_n=8.0, f_t=W + 0.3 * 8.0, v_body=0.0)
    _close(est.plan_mu_wall, 1.0)
    est.update(f_n=8.0, f_t=W + 0.5 * 8.0, body_rise=0.02, hand_rise=0.02, weight=W, dt=DT)
    _close(est.mu_wall, 1.0 + 0.2 * (0.5 - 1.0))
    with pytest.raises(ConfigError, match="optimistic"):
        FrictionConfig(optimistic=1)  # type: ignore[arg-type]


def test_a_low_prior_is_planned_no_higher_than_itself():
    est = FrictionEstimator(0.25, 1.0)
    _run(est, 4, f_n=8.0, f_t=W + 0.4 * 8.0, v_body=0.0)
    _close(est.plan_mu_wall, 0.25)                         # never above the estimate
