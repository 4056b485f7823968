"""The contact set in the cost and the geometry: a zero-size set is the point target, the
rectangle's inside costs nothing, the push cone, the set follows the body's pose, the
validator trims the set and records it, and the push map."""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from forte_torch.control.config import MPPIConfig
from forte_torch.control.contact_cost import sample_cost
from forte_torch.control.cost import CostParams, cost_terms, outside_rectangle, push_cone_cost
from forte_torch.control.mppi import EnergyAwareMPPI
from forte_torch.control.rollout import ContactState

D = torch.float64
N = torch.tensor([1.0, 0.0, 0.0], dtype=D)
AXES = torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], dtype=D)


def _params(**set_fields) -> CostParams:
    return CostParams.create(q=[100.0, 800.0, 600.0], lambda_e=1.0, rho=20.0, gamma=30.0,
                             f_min=2.0, f_max=6.0, normal=N, goal=[0.6, 0.01, 0.05], dtype=D,
                             **set_fields)


def _state(b: int = 1) -> ContactState:
    sigma = torch.tensor([[300.0, 20.0, -40.0], [20.0, 150.0, 5.0], [-40.0, 5.0, 200.0]], dtype=D)
    kc = torch.tensor([[826.0, -26.0, -668.0], [-26.0, 335.0, 24.0], [-668.0, 24.0, 809.0]], dtype=D)
    return ContactState.create(x_ee=torch.tensor([0.595, 0.0, 0.05], dtype=D),
                               x_contact=torch.tensor([0.6, 0.0, 0.05], dtype=D),
                               sigma_hat=sigma, k_c=kc, alpha=0.26, dtype=D)


def _actions(n: int = 64, h: int = 12, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return 0.02 * torch.randn(1, n, h, 3, generator=g, dtype=D)


def test_zero_size_set_is_exactly_the_point_target():
    point = _params()
    zero = _params(face_axes=AXES, range_lo=[0.0, 0.0], range_hi=[0.0, 0.0], cone_tan=0.0,
                   cone_weight=0.0)
    state, acts = _state(), _actions()
    a, b = sample_cost(state, point, acts), sample_cost(state, zero, acts)
    for name in ("tracking", "energy", "force_upper", "contact", "push_cone"):
        assert_close(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12)
    pos = 0.6 + 0.05 * torch.randn(1, 5, 4, 3, dtype=D)
    ta, tb = cost_terms(pos, point, state.x_contact, state.sigma_hat), cost_terms(
        pos, zero, state.x_contact, state.sigma_hat)
    assert_close(tb.total, ta.total, rtol=1e-12, atol=1e-12)
    # and the MPPI makes the same step
    m1, m2 = EnergyAwareMPPI(MPPIConfig(seed=3, horizon=12)), EnergyAwareMPPI(MPPIConfig(seed=3, horizon=12))
    r1, r2 = m1.step(state, point), m2.step(state, zero)
    assert_close(r2.action, r1.action, rtol=1e-12, atol=1e-12)


def test_inside_the_rectangle_costs_nothing_outside_costs_q_distance_squared():
    lo, hi = torch.tensor([-0.02, -0.03], dtype=D), torch.tensor([0.02, 0.01], dtype=D)
    p = _params(face_axes=AXES, range_lo=lo, range_hi=hi)
    goal = p.goal[0]
    inside = torch.stack([goal + torch.tensor([0.0, u, v], dtype=D)
                          for u in (-0.02, 0.0, 0.015) for v in (-0.03, -0.01, 0.01)])
    terms = cost_terms(inside.reshape(1, -1, 1, 3), p, torch.zeros(3, dtype=D), 200 * torch.eye(3, dtype=D))
    assert_close(terms.tracking, torch.zeros_like(terms.tracking))
    # outside by (dx, du, dv) = (0.01, 0.03 past +u, 0.02 past -v)
    x = goal + torch.tensor([0.01, 0.05, -0.05], dtype=D)
    err = outside_rectangle((x - goal).reshape(1, 1, 3), p)
    assert_close(err.reshape(3), torch.tensor([0.01, 0.03, -0.02], dtype=D))
    t = cost_terms(x.reshape(1, 1, 1, 3), p, torch.zeros(3, dtype=D), 200 * torch.eye(3, dtype=D)).tracking
    assert_close(t.reshape(()), torch.tensor(100 * 0.01**2 + 800 * 0.03**2 + 600 * 0.02**2, dtype=D))


def test_push_cone_free_along_the_normal_costly_outside():
    kc = torch.eye(3, dtype=D).unsqueeze(0) * 500.0
    p = _params(face_axes=AXES, range_lo=[-0.02, -0.02], range_hi=[0.02, 0.02],
                cone_tan=math.tan(math.radians(30.0)), cone_weight=20.0)
    rel = torch.full((1, 1, 2, 3), 0.001, dtype=D)            # in contact (n . e > 0), H=1, N=2
    acts = torch.tensor([[[[0.01, 0.0, 0.0]], [[0.01, 0.0, 0.01]]]], dtype=D)  # (1, 2, 1, 3)
    cost = push_cone_cost(acts, rel, p, kc)
    assert float(cost[0, 0]) == 0.0
    # 45 deg lean: f_t = f_n = 5 N, allowed f_t = tan 30 * 5 N
    expected = 20.0 * (5.0 - math.tan(math.radians(30.0)) * 5.0) ** 2
    assert float(cost[0, 1]) == pytest.approx(expected)
    # out of contact the cone costs nothing
    assert float(push_cone_cost(acts, -rel, p, kc).abs().sum()) == 0.0


def test_set_moves_with_the_body():
    from forte_torch.planning.schema import PhasePlan
    from forte_torch.sim.scenes import scene_facts
    from forte_torch.tasks import family_of_scene
    from forte_torch.tasks.geometry import FaceGeometry
    from forte_torch.types import StiffnessLevel

    facts = scene_facts("wall_lift", box_mass=0.09)
    plan = PhasePlan.model_validate(family_of_scene("wall_lift").template(facts, StiffnessLevel.MEDIUM))
    phase = plan.phases[2]
    start = torch.tensor(facts.extra["box_start"], dtype=D)
    geo = FaceGeometry(facts, start, torch.eye(3, dtype=D), contact_set=True, tool_offset=0.009, label="box")
    f0 = geo.of(phase)
    shift = torch.tensor([0.05, 0.01, 0.07], dtype=D)
    geo.update(start + shift, torch.eye(3, dtype=D))
    f1 = geo.of(phase)
    assert_close(f1.goal - f0.goal, shift)
    assert_close(f1.surface - f0.surface, shift)
    assert_close(f1.point, f0.point)   # the declared reaction surface stays put
    # a tilt of 10 degrees about y rotates the normal and the face's axes with the body
    c, s = math.cos(math.radians(10)), math.sin(math.radians(10))
    rot = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=D)
    geo.update(start, rot)
    f2 = geo.of(phase)
    assert_close(f2.normal, rot @ torch.tensor([1.0, 0.0, 0.0], dtype=D))
    assert_close(f2.axes, torch.stack([rot[:, 1], rot[:, 2]]))
    # the point-target arm keeps the start pose and never moves
    pt = FaceGeometry(facts, start, torch.eye(3, dtype=D), contact_set=False, tool_offset=0.009, label="box")
    p0 = pt.of(phase)
    pt.update(start + shift, rot)
    assert_close(pt.of(phase).goal, p0.goal)
    assert not p0.is_set


def test_validator_trims_the_set_and_records_it():
    from forte_torch.planning.schema import PhasePlan
    from forte_torch.planning.validators import validate_plan
    from forte_torch.sim.scenes import scene_facts
    from forte_torch.tasks import family_of_scene
    from forte_torch.types import StiffnessLevel

    facts = scene_facts("wall_lift", box_mass=0.09)
    data = family_of_scene("wall_lift").template(facts, StiffnessLevel.MEDIUM)
    data["phases"][2]["contact"]["contact_set"].update(
        range_u=[0.9, -1.0], range_v=[-1.0, 0.6], cone_deg=70.0, body="wall")
    # the paper's rule set: the set trims alone (the full rules' contract then also switches
    # a squeeze's push cone off and moves the other phases to the lift's height)
    res = validate_plan(PhasePlan.model_validate(data), facts, "paper")
    rep = {r.field: r for r in res.repairs}
    cs = res.plan.phases[2].contact.contact_set
    assert rep["phases.2.contact.contact_set.body"].new == "box"
    assert rep["phases.2.contact.contact_set.cone_deg"].new == pytest.approx(45.0)   # atan(mu_hand = 1)
    u_max = 1 - 0.0345 / 0.08
    assert cs.range_u == pytest.approx([-u_max, u_max])
    assert cs.range_v[0] == pytest.approx((0.02 - 0.08) / 0.08)     # fingertips 2 cm above the floor
    band_lo = res.plan.phases[2].f_min
    assert cs.range_v[1] == pytest.approx(1 - (0.09 * 9.81 / band_lo + 2 * 0.5), abs=1e-6)
    assert all(r.reason for r in res.repairs)
    again = validate_plan(res.plan, facts, "paper")
    assert again.repairs == ()
    full = validate_plan(PhasePlan.model_validate(data), facts)
    assert full.plan.phases[2].contact.contact_set.cone_deg == 0.0
    assert validate_plan(full.plan, facts).repairs == ()


def test_push_map_commands_the_named_force():
    from forte_torch.control.config import ControllerConfig, OSCConfig
    from forte_torch.control.controller import ForceController
    from forte_torch.estimation.config import EstimatorConfig

    ctl = ForceController(estimator=EstimatorConfig(), mppi=MPPIConfig(), control=ControllerConfig(),
                          osc=OSCConfig(), sigma0=200 * torch.eye(3, dtype=D))
    kc = _state().k_c[0]
    ctl.hold_stiffness(kc)
    m = ctl.push_map(N)[0]
    v = torch.tensor([0.006, 0.0, 0.0054], dtype=D)
    assert_close(kc @ (m @ v), 826.0 * v)
