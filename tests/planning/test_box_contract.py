"""The box families' contact-target contract (rule set ``full``): an approach that reaches
the contact set, a push that can reach the band, a lift the object model says can lift."""

from __future__ import annotations

import copy

import pytest
from planning_helpers import scripted_plan_dict, wall_facts

from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import validate_plan
from forte_torch.tasks._box import (
    APPROACH_Q_MIN,
    CLOSE_PRIOR_M,
    LIFT_PRIOR_M,
    LIFT_Q_Z_MAX,
    LIFT_V,
    PUSH_PRIOR_M,
    PUSH_Q_MAX,
)


def _smol_style(facts) -> dict:
    """A plan as SmolLM2 writes them for the box tasks: an approach with Q = 0 and a prior
    that drifts up, every later phase on a proximity trigger with a standoff, tiny weights,
    a 1 degree push cone and a set at the face's upper half."""
    data = scripted_plan_dict(facts)
    for i, ph in enumerate(data["phases"]):
        ph["Q"] = [0.0, 0.0, 0.0] if i == 0 else [3.0, 6.0, 10.0]
        ph["lambda_E"], ph["rho"], ph["gamma"] = 10.0, 3.0, 2.0
        ph["action_prior"] = [0.001, 0.002, 0.003]
        ph["contact"]["standoff_m"] = 0.01
        ph["contact"]["vertical_offset_m"] = 0.02
        ph["contact"]["contact_set"].update(range_u=[0.0, 0.15], range_v=[0.0, 0.15], cone_deg=1.0,
                                            mode="press")
        ph["contact"]["contact_set"].pop("motion", None)
        if i > 0:
            ph["trigger"] = {"kind": "proximity", "distance_m": 0.02, "target": "box"}
    return data


@pytest.fixture(scope="module")
def foam():
    return wall_facts("force_hold")


@pytest.fixture(scope="module")
def lift90():
    return wall_facts("wall_lift", mass=0.09)


@pytest.mark.parametrize("family,mass", [("force_hold", 0.573), ("wall_lift", 0.09)])
def test_the_templates_already_keep_the_contract(family, mass):
    facts = wall_facts(family, mass=mass)
    res = validate_plan(PhasePlan.model_validate(scripted_plan_dict(facts)), facts)
    assert res.repairs == ()


def test_the_contract_repairs_a_smollm2_style_force_hold_plan(foam):
    res = validate_plan(PhasePlan.model_validate(_smol_style(foam)), foam)
    p = res.plan.phases
    assert min(p[0].Q) >= APPROACH_Q_MIN
    assert list(p[0].action_prior) == [0.001, 0.0, 0.0]          # towards the face only
    assert (p[0].lambda_E, p[0].rho) == (0.0, 0.0)
    assert p[1].trigger.kind == "proximity" and p[1].action_prior[0] >= CLOSE_PRIOR_M
    assert (p[1].lambda_E, p[1].gamma) == (0.0, 0.0) and p[1].Q[0] == 0.0
    assert p[2].trigger.kind == "force_threshold" and p[2].trigger.target_N == p[2].force_band[0]
    assert p[2].action_prior[0] >= PUSH_PRIOR_M and p[2].Q[0] <= PUSH_Q_MAX
    assert p[2].rho >= 10.0 and p[2].gamma >= 10.0
    for ph in p[1:]:
        assert ph.contact.standoff_m == 0.0 and min(ph.Q[1:]) >= 50.0
        assert ph.action_prior[1] == 0.0 and ph.action_prior[2] == 0.0
        assert ph.contact.contact_set.cone_deg == 0.0  # a 1 degree cone is switched off
    # every goal stays inside its set: the 2 cm offset is clamped to the set's height
    half_span = 0.5 * (0.15 - 0.0) * 0.08
    assert all(abs(ph.contact.vertical_offset_m) <= half_span + 1e-9 for ph in p)
    reasons = " ".join(r.reason for r in res.repairs)
    assert "bring the hand to the contact set" in reasons and "closes the gap" in reasons


def test_the_paper_rules_keep_the_model_s_approach(foam):
    plan = PhasePlan.model_validate(_smol_style(foam))
    res = process_raw_text(plan.model_dump_json(), foam, checks="paper")
    assert res.ok and list(res.plan.phases[0].Q) == [0.0, 0.0, 0.0]
    assert res.plan.phases[2].trigger.kind == "proximity"


def test_a_lift_plan_without_a_lifting_phase_gets_one(lift90):
    res = validate_plan(PhasePlan.model_validate(_smol_style(lift90)), lift90)
    p = res.plan.phases
    last = p[-1]
    assert last.contact.contact_set.mode == "squeeze"
    assert last.contact.contact_set.motion is not None
    assert last.contact.contact_set.motion.lift_m >= lift90.extra["lift_target"]
    assert last.Q[2] <= LIFT_Q_Z_MAX and last.action_prior[2] >= LIFT_PRIOR_M
    assert p[1].action_prior[2] == 0.0 and p[1].contact.contact_set.mode == "press"
    # the approach and the push go to the height the lift starts from
    assert all(list(ph.contact.contact_set.range_v) == list(last.contact.contact_set.range_v)
               for ph in p)
    assert res.feasibility is not None and res.feasibility.feasible


def test_a_lift_from_too_high_on_the_face_moves_to_the_template_height(lift90):
    data = _smol_style(lift90)
    for ph in data["phases"][1:]:
        ph["force_band"] = [10.0, 13.0]
        ph["contact"]["contact_set"]["range_v"] = [0.11, 0.11]
    res = validate_plan(PhasePlan.model_validate(data), lift90)
    last = res.plan.phases[-1]
    assert list(last.contact.contact_set.range_v) == list(LIFT_V)
    assert res.feasibility.feasible  # the plan that runs is one the object model says lifts
    again = validate_plan(res.plan, lift90)
    assert again.repairs == () and again.plan == res.plan


def test_the_contract_is_idempotent_on_smollm2_style_plans(foam, lift90):
    for facts in (foam, lift90):
        first = validate_plan(PhasePlan.model_validate(_smol_style(facts)), facts)
        second = validate_plan(first.plan, facts)
        assert second.repairs == () and second.plan == first.plan


def test_an_inverted_contact_set_range_is_put_in_order(foam):
    data = copy.deepcopy(scripted_plan_dict(foam))
    data["phases"][1]["contact"]["contact_set"]["range_u"] = [0.2, -0.2]
    res = process_raw_text(PhasePlan.model_validate(data).model_dump_json(), foam, checks="paper")
    assert list(res.plan.phases[1].contact.contact_set.range_u) == [-0.2, 0.2]
    assert any("inverted contact-set range" in r.reason for r in res.repairs)


def test_a_lift_the_robot_cannot_push_up_gets_a_band_and_prior_that_lift(lift90):
    """The cached SmolLM2 lift that never lifted through the CLI (0/10): a 10 N trigger its
    12 mm push never reached, a band of [10, 13] N at which the push up does not fit the
    robot's force, and a prior of 1 mm in and 10 mm up a step (0.8 N into the face)."""
    from forte_torch._registry import get_family
    from forte_torch.control.object_model import lift_window
    from forte_torch.planning.validators import GRAVITY
    from forte_torch.tasks._box import BOX_HALF, TRIGGER_MARGIN, robot_push_stiffness

    lift90 = get_family("wall_lift")._with_robot(lift90)
    data = scripted_plan_dict(lift90)
    for ph in data["phases"][1:]:
        ph["force_band"] = [10.0, 13.0]
    data["phases"][1]["action_prior"] = [0.012, 0.0, 0.0]
    data["phases"][2]["action_prior"] = [0.001, 0.0, 0.01]
    data["phases"][2]["trigger"] = {"kind": "force_threshold", "target_N": 10.0}
    res = validate_plan(PhasePlan.model_validate(data), lift90)
    rep = {r.field: r for r in res.repairs}
    k_n = robot_push_stiffness(lift90)
    lift = res.plan.phases[2]
    lo, hi = lift.force_band
    assert "phases.2.force_band" in rep and lo < 10.0 and hi == 13.0
    assert lift.trigger.target_N == pytest.approx(lo)
    # the lift's prior: a normal force in the band and a push up inside the lift window
    f_n, f_t = k_n * lift.action_prior[0], k_n * lift.action_prior[2]
    assert lo <= f_n <= hi
    cs = lift.contact.contact_set
    win = lift_window(f_n, weight=0.09 * GRAVITY, mu_wall=0.5, mu_hand=1.0,
                      lever=0.5 * (cs.range_v[0] + cs.range_v[1]), half_height=BOX_HALF, depth=2 * BOX_HALF)
    assert win.ok and win.lo_n < f_t <= max(win.hi_n, k_n * LIFT_PRIOR_M)
    # the push that closes the gap passes the lift's trigger
    assert k_n * res.plan.phases[1].action_prior[0] >= TRIGGER_MARGIN * lift.trigger.target_N - 1e-3
    again = validate_plan(res.plan, lift90)
    assert again.repairs == () and again.plan == res.plan
