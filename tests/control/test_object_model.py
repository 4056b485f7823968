"""The quasi-static object model (issue 22, item 1): the thresholds, the motion per step, the
window the validator reads, the body parameters and the motion term in the MPPI's cost."""

from __future__ import annotations

import math

import pytest
import torch

from forte_torch.control.contact_cost import sample_cost
from forte_torch.control.cost import BodyParams, CostParams
from forte_torch.control.models import ContactRollout, rollout_cost_terms
from forte_torch.control.object_model import (
    body_motion,
    lift_window,
    rollout_motion,
    slide_threshold,
    tip_threshold,
)
from forte_torch.control.rollout import ContactState
from forte_torch.exceptions import ConfigError, ShapeError

W = 0.09 * 9.81  # the 90 g box [N]
BOX = dict(weight=W, mu_wall=0.5, mu_hand=1.0, half_height=0.08, depth=0.16)


def _motion(f_n, f_t, lever=-0.6, **kw):
    args = {**BOX, "lever": lever, "k_t": 500.0, "alpha": 0.25, **kw}
    return body_motion(torch.as_tensor(f_n, dtype=torch.float64), torch.as_tensor(f_t, dtype=torch.float64),
                       **args)


def test_a_box_slides_once_the_push_beats_the_wall_and_the_pad_can_carry_it():
    f_n = 8.0
    r = W + 0.5 * f_n                            # 4.88 N: the wall's friction gives way above it
    ds, dphi = _motion([f_n] * 4, [r - 0.5, r + 1.0, r + 6.0, -3.0])
    assert ds[0] == 0 and ds[3] == 0             # below the resistance, and a push down: it stays
    torch.testing.assert_close(ds[1], torch.tensor(0.25 * 1.0 / 500.0, dtype=torch.float64))
    # a push past the pad's friction cone (10.9 N against mu_h F_n = 8 N) still carries the
    # box: the pad feels the box's resistance, 4.88 N, and the excess moves both faster
    torch.testing.assert_close(ds[2], torch.tensor(0.25 * 6.0 / 500.0, dtype=torch.float64))
    assert bool((dphi == 0).all())               # sliding, the wall balances the moment
    # where the pad cannot pass the resistance (mu_h F_n = 4 N < 4.88 N) it slips, and the box stays
    slip, _ = _motion([f_n], [r + 3.0], mu_hand=0.5)
    assert slip[0] == 0


def test_a_push_high_on_the_face_tips_the_box_instead():
    f_n, lever = 8.0, 0.8
    t_star = float(tip_threshold(f_n, W, lever, half_height=0.08, depth=0.16))
    assert t_star == pytest.approx((1 - lever) * 0.08 * f_n / 0.16 + W / 2)
    assert t_star < float(slide_threshold(f_n, W, 0.5))
    ds, dphi = _motion([f_n], [t_star + 1.0], lever=lever)
    assert ds[0] == 0                            # the wall's reaction leaves the face: no slide
    torch.testing.assert_close(dphi[0], torch.tensor(0.25 * 1.0 / (500.0 * 0.16), dtype=torch.float64))


def test_the_lift_window_is_the_model_s_thresholds():
    w = lift_window(8.0, lever=-0.6, **{k: BOX[k] for k in ("weight", "mu_wall", "mu_hand", "half_height", "depth")})
    # the tip threshold, not the hand's friction (8 N), closes it from above at v = -0.6
    assert w.ok and w.lo_n == pytest.approx(W + 4.0) and w.hi_n == pytest.approx(1.6 * 0.08 * 8.0 / 0.16 + W / 2)
    assert w.lo_deg == pytest.approx(math.degrees(math.atan2(W + 4.0, 8.0)))
    low = lift_window(8.0, lever=-1.0, **{k: BOX[k] for k in ("weight", "mu_wall", "mu_hand", "half_height", "depth")})
    assert low.hi_n == pytest.approx(8.0)        # at the lower edge the hand's friction binds
    slip = lift_window(8.0, weight=W, mu_wall=1.2, mu_hand=1.0, lever=-0.6, half_height=0.08, depth=0.16)
    assert not slip.ok and "slips" in slip.why
    high = lift_window(8.0, weight=W, mu_wall=0.5, mu_hand=1.0, lever=0.5, half_height=0.08, depth=0.16)
    assert not high.ok and "too high" in high.why


def test_the_motion_is_differentiable_in_the_push_and_the_friction():
    f_t = torch.tensor([6.0], dtype=torch.float64, requires_grad=True)
    mu = torch.tensor(0.5, dtype=torch.float64, requires_grad=True)
    ds, _ = body_motion(torch.tensor([8.0], dtype=torch.float64), f_t, weight=W, mu_wall=mu, mu_hand=1.0,
                        lever=-0.6, half_height=0.08, depth=0.16, k_t=500.0, alpha=0.25)
    ds.sum().backward()
    torch.testing.assert_close(f_t.grad, torch.tensor([0.25 / 500.0], dtype=torch.float64))
    torch.testing.assert_close(mu.grad, torch.tensor(-0.25 * 8.0 / 500.0, dtype=torch.float64))


def _body(b=1, **kw):
    vals = dict(up=(0.0, 0.0, 1.0), weight=W, mu_wall=0.5, mu_hand=1.0, lever=-0.6, half_height=0.08,
                depth=0.16, goal=0.1, goal_weight=2e4, tilt_now=0.0, tilt_max=math.radians(10), tilt_weight=1e3)
    vals.update(kw)
    return BodyParams.create(dtype=torch.float64, **vals)


def _params(body=None, b=1):
    return CostParams.create(q=[100.0, 1000.0, 0.0], lambda_e=1.0, rho=50.0, gamma=50.0, f_min=4.0, f_max=10.0,
                             normal=(1.0, 0.0, 0.0), goal=(0.0, 0.0, 0.0), face_axes=((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                             range_lo=(-0.02, -0.01), range_hi=(0.02, 0.01), face_stick=1.0, body=body,
                             dtype=torch.float64)


def test_body_params_refuse_bad_values_with_the_field_named():
    with pytest.raises(ConfigError, match="mu_wall"):
        _body(mu_wall=-0.1)
    with pytest.raises(ConfigError, match="up must be unit"):
        _body(up=(0.0, 0.0, 2.0))
    with pytest.raises(ConfigError, match="missing"):
        BodyParams.create(up=(0.0, 0.0, 1.0))
    with pytest.raises(ConfigError, match="contact-set"):
        CostParams.create(q=1.0, lambda_e=1.0, rho=1.0, gamma=1.0, f_min=1.0, f_max=2.0, normal=(1.0, 0.0, 0.0),
                          goal=(0.0, 0.0, 0.0), body=_body())
    with pytest.raises(ShapeError):
        BodyParams(**{**{n: getattr(_body(), n) for n in ("up", "weight", "mu_wall", "mu_hand", "lever",
                                                         "half_height", "depth", "goal", "goal_weight", "tilt_now",
                                                         "tilt_max", "rise")}, "tilt_weight": torch.zeros(2)})


def _state(b=1):
    return ContactState.create(x_ee=torch.tensor([[0.002, 0.0, 0.0]] * b, dtype=torch.float64),
                               x_contact=torch.zeros(b, 3, dtype=torch.float64),
                               sigma_hat=torch.eye(3, dtype=torch.float64) * 4000.0,
                               k_c=torch.eye(3, dtype=torch.float64) * 500.0, alpha=0.25)


def test_the_cost_rewards_a_push_that_lifts_and_leaves_the_rest_alone():
    gen = torch.Generator().manual_seed(0)
    acts = 0.02 * torch.randn(1, 64, 12, 3, generator=gen, dtype=torch.float64)
    acts[0, 0] = torch.tensor([0.016, 0.0, 0.0], dtype=torch.float64)       # straight in
    acts[0, 1] = torch.tensor([0.016, 0.0, 0.014], dtype=torch.float64)     # in and up, 41 degrees
    plain = sample_cost(_state(), _params(), acts)
    moving = sample_cost(_state(), _params(_body()), acts)
    assert plain.motion is None and moving.motion.shape == (1, 64)
    for name in ("tracking", "energy", "force_upper", "contact", "push_cone"):  # eq. (3) as it was
        torch.testing.assert_close(getattr(moving, name), getattr(plain, name))
    assert moving.motion[0, 1] < moving.motion[0, 0]
    # the straight push predicts no rise: the whole goal remains at every step
    torch.testing.assert_close(moving.motion[0, 0], torch.tensor(12 * 2e4 * 0.1 ** 2, dtype=torch.float64))
    # the same term from any rollout model's predicted force
    ro = ContactRollout()(_state(), _params(_body()), acts)
    generic = rollout_cost_terms(ro, acts, _state(), _params(_body()))
    torch.testing.assert_close(generic.motion, moving.motion)


def test_batched_rows_match_one_row_calls_and_inert_rows_cost_nothing():
    gen = torch.Generator().manual_seed(1)
    acts = 0.02 * torch.randn(3, 32, 8, 3, generator=gen, dtype=torch.float64)
    bodies = [_body(lever=-0.6), _body(lever=0.7, goal=0.05), None]
    stacked = CostParams.stack([_params(b) for b in bodies])
    assert stacked.body is not None and stacked.body.up.shape == (3, 3)
    many = sample_cost(_state(3), stacked, acts)
    for i, body in enumerate(bodies[:2]):
        one = sample_cost(_state(), _params(body), acts[i:i + 1])
        torch.testing.assert_close(many.motion[i:i + 1], one.motion)
    torch.testing.assert_close(many.motion[2], torch.zeros(32, dtype=torch.float64))
    torch.testing.assert_close(stacked.index(1).body.goal, torch.tensor([0.05], dtype=torch.float64))


def test_rollout_motion_reads_the_hand_force_the_contact_model_predicts():
    # one sample pressing 2 mm in with a 1 mm load along the face, held there
    rel = torch.tensor([0.002, 0.0, 0.001], dtype=torch.float64).expand(1, 5, 1, 3)
    sig = torch.eye(3, dtype=torch.float64).unsqueeze(0) * 4000.0
    rise, tilt, f_n = rollout_motion(rel, _body(), torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64), sig,
                                     torch.eye(3, dtype=torch.float64).unsqueeze(0) * 500.0,
                                     torch.tensor([0.25], dtype=torch.float64))
    torch.testing.assert_close(f_n, torch.full((1, 5, 1), 8.0, dtype=torch.float64))
    # f_t = 4 N < R = 4.88 N: the box stays
    torch.testing.assert_close(rise, torch.zeros(1, 5, 1, dtype=torch.float64))
    assert bool((tilt == 0).all())


def _pad_state():
    from forte_torch.control.rollout import osc_settling_fraction

    return ContactState.create(x_ee=torch.tensor([0.0005, 0.0, 0.0], dtype=torch.float64),
                               x_contact=torch.zeros(3, dtype=torch.float64),
                               sigma_hat=torch.eye(3, dtype=torch.float64) * 4000.0,
                               k_c=torch.eye(3, dtype=torch.float64) * 150.0,
                               alpha=osc_settling_fraction(0.05, kp=150.0), dtype=torch.float64)


def test_the_mujoco_rollout_with_the_box_slides_it_where_the_object_model_does():
    from forte_torch.control.models import MujocoBodyRollout

    model = MujocoBodyRollout()
    params = _params(_body(goal_weight=0.0, tilt_weight=0.0))
    pushes = []
    for deg, force in ((50.0, 6.0), (20.0, 10.0)):
        th = math.radians(deg)
        pushes.append(torch.tensor([math.cos(th), 0.0, math.sin(th)], dtype=torch.float64) * force / 150.0)
    acts = torch.stack(pushes).reshape(1, 2, 1, 3).expand(1, 2, 10, 3).contiguous()
    ro = model(_pad_state(), params, acts)
    assert ro.body_rise.shape == (1, 2, 10) and ro.body_tilt.shape == (1, 2, 10)
    # 50 degrees slides the box (the forced-push check's MuJoCo pad: 3.2 cm), 20 degrees does not
    assert 0.02 < float(ro.body_rise[0, 0, -1]) < 0.05
    assert abs(float(ro.body_rise[0, 1, -1])) < 0.002
    assert float(ro.body_tilt.max()) < math.radians(2.0)
    # the motion term scores the simulated rise: the sliding push costs less
    terms = rollout_cost_terms(ro, acts, _pad_state(), _params(_body()))
    assert terms.motion[0, 0] < terms.motion[0, 1]
    # without a motion goal it is the plain reduced scene (no body)
    plain = model(_pad_state(), _params(), acts)
    assert plain.body_rise is None and plain.force.shape == (1, 2, 10, 3)
