"""Issue 21, rigid contact: the face that holds the hand along its plane, the per-row noise
factor of the MPPI, and the exploration noise sized to the band on stiff contact."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from forte_torch.control import ControllerConfig, CostParams, ForceController, MPPIConfig, OSCConfig
from forte_torch.control.contact_cost import face_state
from forte_torch.control.models import ContactRollout
from forte_torch.control.mppi import mppi_step
from forte_torch.control.rollout import ContactState
from forte_torch.estimation import EstimatorConfig
from forte_torch.exceptions import ConfigError

D = torch.float64
#: K_c at the box scenes' contact pose (coupled: an offset along +x pushes 39 degrees down).
KC = torch.tensor([[826.0, -26.0, -668.0], [-26.0, 335.0, 24.0], [-668.0, 24.0, 809.0]], dtype=D)
N = torch.tensor([1.0, 0.0, 0.0], dtype=D)
#: K_c at the spring button's pressing pose, and its press axis.
KC_SPRING = torch.tensor([[236.7, -15.4, -304.3], [-15.4, 254.1, 41.6], [-304.3, 41.6, 1176.1]], dtype=D)
N_SPRING = torch.tensor([0.0, 0.0, -1.0], dtype=D)


def _params(stick: float) -> CostParams:
    return CostParams.create(q=0.0, lambda_e=1.0, rho=50.0, gamma=50.0, f_min=4.25, f_max=6.75, normal=N,
                             goal=torch.zeros(3, dtype=D), face_axes=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                             range_lo=[-0.05, -0.05], range_hi=[0.05, 0.05], face_stick=stick, dtype=D)


def _state(k: float) -> ContactState:
    return ContactState.create(x_ee=torch.tensor([0.001, 0.0, 0.0], dtype=D), x_contact=torch.zeros(3, dtype=D),
                               sigma_hat=k * torch.eye(3, dtype=D), k_c=KC, alpha=0.264, dtype=D)


def test_a_sticking_face_resists_along_its_plane_as_along_its_normal() -> None:
    st = face_state(_state(9000.0), _params(1.0))
    assert_close(st.sigma_hat[0], 9000.0 * torch.eye(3, dtype=D))
    st = face_state(_state(9000.0), _params(0.0))
    assert_close(st.sigma_hat[0], 9000.0 * torch.outer(N, N))
    st = face_state(_state(9000.0), _params(0.5))
    assert_close(st.sigma_hat[0], 9000.0 * (torch.outer(N, N) + 0.5 * (torch.eye(3, dtype=D) - torch.outer(N, N))))


def _normal_force(stick: float, push: torch.Tensor) -> float:
    """Predicted normal force after 10 steps of the push ``v`` (offset ``u = k_n K_c^-1 v``)."""
    k_n = float(N @ KC @ N)
    u = k_n * torch.linalg.solve(KC, push)
    acts = u.reshape(1, 1, 1, 3).expand(1, 1, 10, 3).clone()
    out = ContactRollout()(_state(9000.0), _params(stick), acts)
    return float(out.force[0, 0, -1] @ N)


def test_on_a_sticking_face_a_push_along_the_face_leaves_the_normal_force() -> None:
    """Under the coupled K_c a frictionless face turns a downward push into a change of the
    predicted normal force (the hand would slide, and K_c's coupling would press or lift
    it); a stuck hand shows none: the normal force is k_n v_n whatever the push along the
    face, as the plant's OSC force at rest is ``K_c u = k_n v``."""
    along_n = torch.tensor([0.008, 0.0, 0.0], dtype=D)
    leaned = torch.tensor([0.008, 0.0, -0.008], dtype=D)
    stuck = _normal_force(1.0, leaned) - _normal_force(1.0, along_n)
    slid = _normal_force(0.0, leaned) - _normal_force(0.0, along_n)
    assert abs(stuck) < 0.1 * abs(slid), (stuck, slid)
    assert abs(slid) > 1.0, slid


def test_face_stick_outside_zero_one_is_refused() -> None:
    with pytest.raises(ConfigError, match="face_stick"):
        _params(1.5)
    with pytest.raises(ConfigError, match="face_stick"):
        ControllerConfig(face_stick=-0.1)
    with pytest.raises(ConfigError, match="noise_band_share"):
        ControllerConfig(noise_band_share=-1.0)


def test_a_noise_factor_per_problem_is_each_problems_own() -> None:
    """mppi_step with a (B, 3, 3) factor gives each problem what a (3, 3) call with its own
    factor gives it."""
    b, n, h = 2, 16, 5
    gen = torch.Generator().manual_seed(0)
    eps = torch.randn(b, n, h, 3, generator=gen, dtype=D)
    state = ContactState.create(x_ee=torch.zeros(b, 3, dtype=D), x_contact=torch.zeros(b, 3, dtype=D),
                                sigma_hat=200.0 * torch.eye(3, dtype=D), k_c=KC, alpha=0.264, dtype=D)
    params = CostParams.create(q=10.0, lambda_e=1.0, rho=50.0, gamma=50.0, f_min=1.0, f_max=2.0, normal=N,
                               goal=torch.tensor([0.01, 0.0, 0.0], dtype=D), dtype=D)
    params = CostParams.stack([params, params])
    factors = torch.stack([0.01 * torch.eye(3, dtype=D), 0.002 * torch.eye(3, dtype=D)])
    common = dict(max_offset=torch.full((3,), 0.05, dtype=D), num_samples=n, num_warm=n // 2, temperature=1.0)
    plan = torch.zeros(b, h, 3, dtype=D)
    prior = torch.zeros(b, 3, dtype=D)
    both = mppi_step(plan, prior, state, params, noise_l=factors, noise=eps, **common)
    for i in range(b):
        one = mppi_step(plan[i:i + 1], prior[i:i + 1], state.index(i), params.index(i), noise_l=factors[i],
                        noise=eps[i:i + 1], **common)
        assert_close(both.samples[i], one.samples[0])
        assert_close(both.action[i], one.action[0])


def _controller(k: float, share: float = 0.25, kc: torch.Tensor = KC) -> ForceController:
    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(num_samples=16, horizon=4, dtype="float64"),
                          control=ControllerConfig(noise_band_share=share), osc=OSCConfig(),
                          sigma0=k * torch.eye(3, dtype=D), seeds=[0])
    ctl.hold_stiffness(kc.unsqueeze(0))
    return ctl


def _scale(ctl: ForceController, band: tuple[float, float], normal: torch.Tensor = N) -> float | None:
    ctl.guard([0], [0.5 * sum(band)], [0.002], [band])
    out = ctl._noise_scale([0], normal.reshape(1, 3), np.array([True]))
    return None if out is None else float(out[0])


@pytest.mark.parametrize("k", [25.0, 200.0, 800.0, 1600.0])
def test_the_spring_buttons_keep_their_exploration_noise(k: float) -> None:
    """The spring family's band is 0.6 k d* wide (d* = 0.02 m): the one-step force noise of
    the 10 mm offset noise stays under a quarter of it at every k the scene serves."""
    ctl = _controller(k, kc=KC_SPRING)
    assert _scale(ctl, (0.7 * k * 0.02, 1.3 * k * 0.02), N_SPRING) is None
    # a band a third as wide is served with less noise
    narrow = _scale(_controller(k, kc=KC_SPRING), (0.9 * k * 0.02, 1.1 * k * 0.02), N_SPRING)
    assert narrow is not None and narrow < 1.0


def test_rigid_contact_scales_the_noise_to_the_band() -> None:
    """Against the pad on a rigid wall (Sigma_hat ~ 9000 N/m) the 10 mm noise moves the force
    by about 9 N a sample in one step; against the foam wall's 5 N band the factor brings
    that to a quarter of the band."""
    ctl = _controller(9000.0)
    scale = _scale(ctl, (3.0, 8.0))
    assert scale is not None and 0.05 < scale < 0.3, scale
    k_n = float(N @ KC @ N)
    k_s = 9000.0 * k_n / (9000.0 + k_n)
    settle = 1.0 - (1.0 - ctl.alpha) ** (1.0 + 9000.0 / k_n)
    one_step = settle * k_s / k_n * float(torch.linalg.norm(0.01 * (KC @ N)))
    assert_close(scale * one_step, 0.25 * 5.0)
    assert _scale(_controller(9000.0, share=0.0), (3.0, 8.0)) is None


def test_a_row_out_of_contact_keeps_its_noise() -> None:
    ctl = _controller(9000.0)
    ctl.guard([0], [0.0], [-0.05], [(3.0, 8.0)])
    assert ctl._noise_scale([0], N.reshape(1, 3), np.array([False])) is None


def _cone_params(mean: float) -> CostParams:
    return CostParams.create(q=0.0, lambda_e=1.0, rho=50.0, gamma=50.0, f_min=4.0, f_max=8.0, normal=N,
                             goal=torch.zeros(3, dtype=D), face_axes=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                             cone_tan=0.27, cone_weight=50.0, cone_mean=mean, dtype=D)


def test_the_push_cone_judges_the_push_held_over_the_horizon() -> None:
    """A push along n with exploration noise across it (zero mean over the horizon) leaves
    the cone step by step but not on average; a sustained lean costs the same both ways."""
    from forte_torch.control.cost import push_cone_cost

    h = 24
    eye = torch.eye(3, dtype=D)
    gen = torch.Generator().manual_seed(0)
    noise = torch.randn(h, 2, generator=gen, dtype=D)
    noise = noise - noise.mean(0)
    steady = torch.tensor([0.008, 0.0, 0.0], dtype=D).expand(h, 3)
    noisy = steady + 0.006 * torch.cat([torch.zeros(h, 1, dtype=D), noise], -1)
    lean = torch.tensor([0.008, 0.0, 0.006], dtype=D).expand(h, 3)
    acts = torch.stack([noisy, lean]).unsqueeze(0)                                   # (1, 2, H, 3)
    rel = torch.full((1, h, 2, 3), 0.001, dtype=D)                                   # in contact
    step = push_cone_cost(acts, rel, _cone_params(0.0), 1000.0 * eye.unsqueeze(0))[0]
    held = push_cone_cost(acts, rel, _cone_params(1.0), 1000.0 * eye.unsqueeze(0))[0]
    assert float(step[0]) > 1000.0 and float(held[0]) < 1e-9, (step, held)
    assert_close(held[1], step[1])
    # the held lean: 24 steps of (6 N - 0.27 x 8 N)^2 at weight 50
    assert_close(held[1], torch.tensor(50.0 * h * (6.0 - 0.27 * 8.0) ** 2, dtype=D))
    # a batch with a row of each kind gives each row its own
    both = CostParams.stack([_cone_params(0.0), _cone_params(1.0)])
    mixed = push_cone_cost(torch.cat([acts, acts]), torch.cat([rel, rel]), both,
                           1000.0 * eye.expand(2, 3, 3))
    assert_close(mixed[0], step)
    assert_close(mixed[1], held)


def test_push_cone_outside_its_options_is_refused() -> None:
    with pytest.raises(ConfigError, match="push_cone"):
        ControllerConfig(push_cone="sometimes")
