"""Issue 21: the force filter. The sensor's noise is measured on the free hand's readings;
a noiseless sensor passes through unchanged; a noisy one is tracked by a Kalman filter whose
prediction is ``n^T Sigma_hat n`` times the change in penetration."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ControllerConfig, ForceController, MPPIConfig, OSCConfig
from forte_torch.estimation import EstimatorConfig
from forte_torch.exceptions import ConfigError

D = torch.float64
N = torch.tensor([0.0, 0.0, -1.0], dtype=D)
K = 200.0


def _controller(**control) -> ForceController:
    return ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=16, horizon=4, dtype="float64"),
                           control=ControllerConfig(**control), osc=OSCConfig(),
                           sigma0=K * torch.eye(3, dtype=D), seeds=[0])


def _force(f_n: float) -> torch.Tensor:
    return torch.tensor([0.0, 0.0, -f_n], dtype=D)


def _delta(depth: float) -> torch.Tensor:
    return torch.tensor([0.0, 0.0, -depth], dtype=D)


def _free_then_press(ctl: ForceController, rng: np.random.Generator, std: float, *, free: int = 30,
                     press: int = 120, depth: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """``free`` readings 5 cm clear of the surface, then a press at ``depth`` on a k = 200
    spring; the readings and what the loop reads (f_n) in contact."""
    for _ in range(free):
        ctl.sense(N, _delta(-0.05), _force(std * rng.standard_normal()))
    raw, read = [], []
    for _ in range(press):
        f = K * depth + std * rng.standard_normal()
        r = ctl.sense(N, _delta(depth), _force(f))
        raw.append(r.f_sensed)
        read.append(r.f_n)
    return np.asarray(raw), np.asarray(read)


def test_a_noiseless_sensor_passes_through_unchanged() -> None:
    ctl = _controller()
    raw, read = _free_then_press(ctl, np.random.default_rng(0), 0.0)
    assert_close(torch.from_numpy(read), torch.from_numpy(raw), rtol=0, atol=0)
    r = ctl.sense(N, _delta(0.021), _force(4.2))
    assert r.f_raw is None and r.f_n == 4.2 and r.f_sensed == 4.2


def test_noise_variance_is_unbiased_and_drops_a_step() -> None:
    from forte_torch.control.controller import noise_variance

    rng = np.random.default_rng(0)
    x = 0.5 * rng.standard_normal(2000)
    assert abs(math.sqrt(noise_variance(x)) - 0.5) <= 0.025
    x[1000:] += 4.0  # a touch: one difference of 8 sigma
    assert abs(math.sqrt(noise_variance(x)) - 0.5) <= 0.025
    assert noise_variance(np.full(10, 0.6)) == 0.0
    assert noise_variance(np.zeros(1)) == 0.0


def test_the_noise_is_measured_on_the_free_hand_and_filtered_in_contact() -> None:
    """0.5 N of noise: from 30 free readings the measured std is within 40 % of it (the
    2-98 % range over seeds is 0.32-0.67 N), and in contact the reading the loop uses
    scatters about the true 4 N with under a third of the raw spread."""
    ctl = _controller()
    raw, read = _free_then_press(ctl, np.random.default_rng(1), 0.5)
    noise_std = math.sqrt(float(ctl._noise_var[0]))
    assert abs(noise_std - 0.5) <= 0.2, noise_std
    settled = read[20:]
    assert float(np.std(raw[20:] - 4.0)) > 0.4
    assert float(np.std(settled - 4.0)) <= 0.5 / 3, float(np.std(settled - 4.0))
    assert abs(float(np.mean(settled)) - 4.0) <= 0.1


def test_the_prediction_follows_a_press_without_lag() -> None:
    """The depth ramps 0 -> 2 cm over 40 steps on the k = 200 spring the estimate knows: the
    filtered force follows the ramp (mean error under 0.15 N, no lag of the size a plain
    low-pass of the same smoothing would have, about 0.6 N here)."""
    ctl = _controller()
    rng = np.random.default_rng(2)
    for _ in range(30):
        ctl.sense(N, _delta(-0.05), _force(0.5 * rng.standard_normal()))
    errors = []
    for i in range(1, 41):
        depth = 0.02 * i / 40
        r = ctl.sense(N, _delta(depth), _force(K * depth + 0.5 * rng.standard_normal()))
        errors.append(r.f_n - K * depth)
    assert abs(float(np.mean(errors[10:]))) <= 0.15, errors


def test_a_nan_reading_leaves_the_filter_alone() -> None:
    ctl = _controller()
    rng = np.random.default_rng(3)
    _free_then_press(ctl, rng, 0.5, press=20)
    before = (float(ctl._f_hat[0]), float(ctl._f_var[0]))
    r = ctl.sense(N, _delta(0.02), torch.full((3,), float("nan"), dtype=D))
    assert r.f_n != r.f_n and r.f_raw is None
    assert (float(ctl._f_hat[0]), float(ctl._f_var[0])) == before


def test_clear_readings_and_a_carried_body() -> None:
    """Clear of the surface by more than ``noise_clearance_m`` a reading is marked clear and
    measures the noise; with ``free=False`` (a hand that carries a box to the wall) it does
    neither; with the filter off nothing is marked or filtered."""
    ctl = _controller()
    assert ctl.sense(N, _delta(-0.006), _force(0.3)).clear
    assert not ctl.sense(N, _delta(-0.004), _force(0.3)).clear
    carried = _controller()
    rng = np.random.default_rng(4)
    for _ in range(30):
        r = carried.sense(N, _delta(-0.05), _force(0.6 + 0.5 * rng.standard_normal()), free=False)
        assert not r.clear
    assert float(carried._noise_var[0]) == 0.0
    off = _controller(force_filter=False)
    raw, read = _free_then_press(off, np.random.default_rng(1), 0.5, press=10)
    assert_close(torch.from_numpy(read), torch.from_numpy(raw), rtol=0, atol=0)
    assert not off.sense(N, _delta(-0.05), _force(0.0)).clear


@pytest.mark.parametrize("field, value", [("force_filter_q", 0.0), ("force_filter_q", float("nan")),
                                          ("force_filter_rel", -1.0), ("noise_clearance_m", 0.5),
                                          ("force_filter", 1)])
def test_bad_filter_settings_are_refused(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        ControllerConfig(**{field: value})
