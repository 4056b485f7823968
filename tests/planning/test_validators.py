"""Per-family validators: the paper's failure modes, each repair asserted; idempotence."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planning_helpers import scripted_plan_dict, spring_facts, wall_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import (
    InfeasibleTaskError,
    PlanChecks,
    get_validator,
    judge_feasibility,
    validate_plan,
)
from forte_torch.sim.scenes import scene_facts
from forte_torch.tasks.spring import spring_band


def _repairs_by_field(result):
    return {r.field: r for r in result.repairs}


@pytest.mark.parametrize("k,band", [(50, (0.7, 1.3)), (200, (2.8, 5.2)), (800, (11.2, 20.8))])
def test_spring_band_rule_reference_values(k, band):
    lo, hi = spring_band(k * 0.02)
    assert (lo, hi) == pytest.approx(band)


def test_proximity_trigger_to_a_box_face_in_the_spring_scene_is_replaced():
    data = scripted_plan_dict(spring_facts())
    data["phases"][1]["trigger"] = {"kind": "proximity", "distance_m": 0.05, "target": "box_face"}
    res = validate_plan(PhasePlan.model_validate(data), spring_facts())
    r = _repairs_by_field(res)["phases.1.trigger"]
    assert r.old["target"] == "box_face"
    assert r.new == {"kind": "force_threshold", "target_N": 0.5}
    assert "box_face" in r.reason and "not in the scene" in r.reason
    assert res.plan.phases[1].trigger.kind == "force_threshold"


@pytest.mark.parametrize("k", [50.0, 200.0, 800.0])
def test_force_band_outside_the_achievable_range_is_clipped(k):
    data = scripted_plan_dict(spring_facts(k))
    data["phases"][1]["force_band"] = [30.0, 60.0]
    res = validate_plan(PhasePlan.model_validate(data), spring_facts(k))
    r = _repairs_by_field(res)["phases.1.force_band"]
    assert r.old == [30.0, 60.0]
    assert r.new == list(spring_band(0.02 * k))
    assert res.plan.phases[1].force_band == list(spring_band(0.02 * k))


def test_wrong_contact_axis_is_pinned():
    data = scripted_plan_dict(spring_facts())
    data["phases"][1]["contact"]["face_axis"] = "x"
    data["phases"][1]["contact"]["sign"] = "-"
    res = validate_plan(PhasePlan.model_validate(data), spring_facts())
    rep = _repairs_by_field(res)
    assert (rep["phases.1.contact.face_axis"].old, rep["phases.1.contact.face_axis"].new) == ("x", "z")
    assert (rep["phases.1.contact.sign"].old, rep["phases.1.contact.sign"].new) == ("-", "+")


def test_spring_press_numbers_get_floors_and_a_push():
    data = scripted_plan_dict(spring_facts())
    ph = data["phases"][1]
    ph.update(rho=0.0, gamma=0.0, lambda_E=0.0, action_prior=[0.0, 0.0, 0.02])
    res = validate_plan(PhasePlan.model_validate(data), spring_facts())
    p = res.plan.phases[1]
    assert p.rho >= 10 and p.gamma >= 10 and p.lambda_E >= 1
    assert -p.action_prior[2] >= 0.004 - 1e-9
    assert _repairs_by_field(res)["phases.1.action_prior"].old == [0.0, 0.0, 0.02]


def test_box_wall_absent_object_and_axis():
    facts = wall_facts("force_hold")
    data = scripted_plan_dict(facts)
    data["phases"][1]["trigger"] = {"kind": "proximity", "distance_m": 0.03, "target": "button"}
    data["phases"][2]["contact"]["face_axis"] = "z"
    data["phases"][2]["force_band"] = [1.0, 20.0]
    res = validate_plan(PhasePlan.model_validate(data), facts)
    rep = _repairs_by_field(res)
    assert rep["phases.1.trigger.target"].new == "box"
    assert rep["phases.2.contact.face_axis"].new == "x"
    assert res.plan.phases[2].contact.sign == "-"
    # the task band, capped by the robot's capacity along +x at the contact pose (> 8 N)
    assert rep["phases.2.force_band"].new == [3.0, 8.0]


def test_wall_lift_infeasible_reports_the_numbers():
    """573 g at mu = 0.5 by a friction squeeze (mu_hand = 1): N >= m g / (1 - 0.5) = 11.24 N
    lifts at all (the band's floor), and a lift window of LIFT_MARGIN_N needs
    N = (m g + 0.35) / 0.5 with an upward push m g + 0.5 N + 0.35, 16.9 N in all, against the
    robot's capacity along that direction at the contact pose."""
    from forte_torch.tasks.wall_lift import LIFT_MARGIN_N as m

    facts = wall_facts("wall_lift", mass=0.573)
    feas = judge_feasibility(facts)
    assert not feas.feasible and feas.mode == "squeeze"
    w = 0.573 * 9.81
    assert feas.details["floor_n"] == pytest.approx(w / 0.5)
    assert feas.details["normal_n"] == pytest.approx((w + m) / 0.5)
    assert feas.details["up_n"] == pytest.approx(w + 0.5 * (w + m) / 0.5 + m)
    assert feas.required_N == pytest.approx(math.hypot((w + m) / 0.5, 2 * w + 2 * m))
    assert 7.5 < feas.budget_N < feas.required_N
    assert f"{feas.required_N:.2f}" in feas.message and f"{feas.budget_N:.2f}" in feas.message
    plan = PhasePlan.model_validate(scripted_plan_dict(wall_facts("wall_lift", mass=0.09)))
    with pytest.raises(InfeasibleTaskError) as info:
        validate_plan(plan, facts)
    assert info.value.feasibility.required_N == pytest.approx(feas.required_N)
    out = process_raw_text(plan.to_json(), facts)
    assert out.stage.value == "validate" and isinstance(out.error, InfeasibleTaskError)
    # the forced runs: the check off, the plan passes (and its band is still floored)
    forced = validate_plan(plan, facts, PlanChecks(reject_infeasible=False))
    assert forced.plan.phases[2].f_min >= w / 0.5 - 1e-6


def test_squeeze_is_impossible_when_the_hand_slips_first():
    facts = scene_facts("wall_lift", box_mass=0.09, mu=1.0, mu_hand=0.8)
    feas = judge_feasibility(facts)
    assert not feas.feasible and math.isinf(feas.required_N)
    assert "slips" in feas.message


def test_wall_lift_feasible_band_floor():
    facts = wall_facts("wall_lift", mass=0.09)
    assert judge_feasibility(facts).feasible
    data = scripted_plan_dict(facts)
    data["phases"][2]["force_band"] = [0.5, 3.0]
    res = validate_plan(PhasePlan.model_validate(data), facts)
    need = round(0.09 * 9.81 / 0.5, 6)
    assert res.plan.phases[2].force_band[0] == pytest.approx(need)


def test_duplicate_phase_names_are_made_unique():
    data = scripted_plan_dict(spring_facts())
    data["phases"][2]["name"] = data["phases"][1]["name"] = "press"
    res = validate_plan(PhasePlan.model_validate(data), spring_facts())
    assert [p.name for p in res.plan.phases] == ["approach", "press", "press_2"]
    assert _repairs_by_field(res)["phases.2.name"].old == "press"


def test_unknown_family_lists_valid_ones():
    with pytest.raises(ConfigError, match="spring, force_hold, wall_lift"):
        get_validator("juggling")


_levels = st.sampled_from(["LOW", "MEDIUM", "HIGH"])
_f = st.floats(0.0, 100.0, allow_nan=False)
_trig = st.one_of(
    st.just({"kind": "initial"}),
    st.builds(lambda t: {"kind": "force_threshold", "target_N": t}, _f),
    st.builds(lambda d, n: {"kind": "proximity", "distance_m": d, "target": n},
              st.floats(0.0, 0.5), st.sampled_from(["button", "box", "wall", "box_face", "lid"])),
)
_phase = st.builds(
    lambda name, q, lam, rho, gam, band, ax, sg, so, vo, prior, trig: {
        "name": name, "Q": q, "lambda_E": lam, "rho": rho, "gamma": gam, "force_band": band,
        "contact": {"face_axis": ax, "sign": sg, "standoff_m": so, "vertical_offset_m": vo,
                    "gripper": "open"},
        "action_prior": prior, "trigger": trig},
    st.from_regex(r"\A[a-z][a-z0-9_]{0,10}\Z"), st.lists(st.floats(0, 1000), min_size=3, max_size=3),
    st.floats(0, 1000), st.floats(0, 1000), st.floats(0, 1000), st.lists(_f, min_size=2, max_size=2),
    st.sampled_from("xyz"), st.sampled_from("+-"), st.floats(0, 0.2), st.floats(-0.2, 0.2),
    st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3), _trig,
)
_plan = st.builds(
    lambda fam, lv, phases: {"task_family": fam, "stiffness_prior": lv,
                             "task_frame": {"reference": "world", "yaw_deg": 0.0},
                             "phases": phases, "recovery_hints": []},
    st.sampled_from(["spring", "force_hold", "wall_lift"]),
    st.lists(_levels, min_size=3, max_size=3), st.lists(_phase, min_size=1, max_size=6))
_facts = st.sampled_from([spring_facts(50.0), spring_facts(200.0), spring_facts(800.0),
                          wall_facts("force_hold"), wall_facts("wall_lift", mass=0.09)])


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_plan, _facts)
def test_validators_are_idempotent_and_output_valid(data, facts):
    plan = PhasePlan.model_validate(data)
    first = validate_plan(plan, facts)
    second = validate_plan(first.plan, facts)
    assert second.repairs == ()
    assert second.plan == first.plan
    for i, ph in enumerate(first.plan.phases):
        assert ph.f_min <= ph.f_max
        assert (ph.trigger.kind == "initial") == (i == 0)
        if ph.trigger.kind == "proximity":
            assert ph.trigger.target in facts.objects
    names = [p.name for p in first.plan.phases]
    assert len(set(names)) == len(names)
    for r in first.repairs:
        assert r.old != r.new and r.reason
    json.dumps([r.to_dict() for r in first.repairs])


def test_contact_target_contract_repairs_a_hovering_approach():
    """A SmolLM2-style approach (tiny Q, goal 30 cm above the cap, a 0 N force cap, an
    energy weight and a sideways prior) never trips the press phase's force threshold;
    the full rules repair it, the paper's rules leave it."""
    from planning_helpers import scripted_plan_dict, spring_facts

    from forte_torch.planning.schema import PhasePlan
    from forte_torch.planning.validators import validate_plan

    facts = spring_facts(50.0)
    data = scripted_plan_dict(facts)
    a = data["phases"][0]
    a.update({"Q": [1.0, 2.0, 3.0], "lambda_E": 1.0, "rho": 5.0, "force_band": [0.0, 0.0],
              "action_prior": [0.05, 0.0, 0.0]})
    a["contact"].update({"standoff_m": 0.1, "vertical_offset_m": 0.2})
    plan = PhasePlan.model_validate(data)
    assert plan.phases[1].trigger.kind == "force_threshold"

    paper = validate_plan(plan, facts, "paper")
    full = validate_plan(plan, facts, "full")
    assert paper.plan.phases[0].contact.vertical_offset_m == 0.2  # still hovering
    f = full.plan.phases[0]
    depth = -f.contact.standoff_m - f.contact.vertical_offset_m  # past the surface along -z
    assert depth == pytest.approx(facts.target_depth)
    assert min(f.Q) >= 50.0
    assert list(f.action_prior) == [0.0, 0.0, 0.0]  # sideways push removed, none upward
    assert f.force_band[1] >= 2 * plan.phases[1].trigger.target_N
    assert f.lambda_E == 0.0 and f.rho == 0.0
    added = {r.field for r in full.repairs} - {r.field for r in paper.repairs}
    assert {"phases.0.contact.vertical_offset_m", "phases.0.Q", "phases.0.lambda_E",
            "phases.0.rho", "phases.0.force_band", "phases.0.action_prior"} <= added
    assert validate_plan(full.plan, facts, "full").repairs == ()  # idempotent
