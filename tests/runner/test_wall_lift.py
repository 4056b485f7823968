"""The wall lift (issue 22): the 90 g box at mu = 0.5 is carried 10 cm up the rigid wall
with the object model, with the declared friction and with the friction estimated online.

On 9f35cd3 (before the object model and the box scenes' rotational gain) every seed ended at
``budget``: Table III's 0/10, the best lift 0.54 cm; ``forte run wall_lift --set
scene_params.box_mass=0.09`` lifted 0.40 cm."""

from __future__ import annotations

import json
import math

import pytest

from forte_torch.planning.schema import ContactSet, plan_json_schema_text
from forte_torch.planning.validators import ValidatorConfig
from forte_torch.runner import run_episode
from forte_torch.tasks import family_of_scene, planner_facts
from forte_torch.tasks._box import set_trims
from forte_torch.types import StiffnessLevel


def _lift(seed: int, **control):
    return run_episode({"scene": "wall_lift", "seed": seed, "scene_params": {"box_mass": 0.09},
                        "threads": 1, "plots": False, "out_dir": None, "control": control})


def test_the_wall_lift_carries_the_box_ten_centimetres_without_tilting_it():
    s = _lift(0)
    assert s.status == "success" and s.success_step <= 200
    assert s.lift_m >= 0.10 and s.max_tilt_deg <= 10.0 and s.final_wall_gap_m <= 0.005
    assert s.friction == {"mode": "declared", "mu_wall": 0.5, "mu_hand": 1.0}


def test_the_wall_lift_with_friction_estimated_from_a_prior_half_the_true_one(tmp_path):
    s = run_episode({"scene": "wall_lift", "seed": 0, "scene_params": {"box_mass": 0.09}, "threads": 1,
                     "plots": False, "out_dir": str(tmp_path / "run"),
                     "control": {"friction": "estimated", "friction_prior": [0.25, 1.0]}})
    assert s.status == "success" and s.lift_m >= 0.10
    est = s.friction
    assert est["prior"] == [0.25, 1.0] and abs(est["mu_wall_est"] - 0.5) <= 0.1
    assert est["readings"]["wall_slip"] > 10
    steps = [json.loads(line) for line in (tmp_path / "run" / "steps.jsonl").read_text().splitlines()]
    logged = [r["friction"]["mu_wall"] for r in steps if "friction" in r]
    assert len(logged) == len(steps) and logged[0] == 0.25 and logged[-1] == pytest.approx(est["mu_wall_est"])


@pytest.mark.slow
def test_the_object_model_carries_the_lift_over_seeds():
    """Seeds 0-4: with the object model every run lifts; without it (the motion goal ignored,
    the same rotational gain) the runs succeed later, or not at all."""
    on = [_lift(seed) for seed in range(5)]
    assert all(s.status == "success" for s in on)
    off = [_lift(seed, object_model=False) for seed in range(5)]
    steps_on = sorted(s.success_step for s in on)
    steps_off = sorted(s.success_step if s.success_step is not None else 10**6 for s in off)
    assert steps_on[2] < steps_off[2]          # the median success comes earlier


def test_a_lifting_phase_without_a_goal_gets_the_scene_s():
    fam = family_of_scene("wall_lift")
    facts = planner_facts("wall_lift", {"box_mass": 0.09})
    d = fam.template(facts, StiffnessLevel.HIGH)
    assert d["phases"][2]["contact"]["contact_set"]["motion"] == {"lift_m": 0.11, "tilt_max_deg": 10.0}
    d["phases"][2]["contact"]["contact_set"].pop("motion")
    from forte_torch.planning.schema import PhasePlan

    res = fam.validator(ValidatorConfig())(PhasePlan.model_validate(d), facts)
    assert res.plan.phases[2].contact.contact_set.motion.lift_m == pytest.approx(0.11)
    assert res.repairs[-1].field == "phases.2.contact.contact_set.motion"
    short = fam.template(facts, StiffnessLevel.HIGH)
    short["phases"][2]["contact"]["contact_set"]["motion"]["lift_m"] = 0.03
    res = fam.validator(ValidatorConfig())(PhasePlan.model_validate(short), facts)
    assert res.plan.phases[2].contact.contact_set.motion.lift_m == pytest.approx(0.11)


def test_the_contact_height_rule_is_the_object_model_s_moment_balance():
    from forte_torch.control.object_model import lift_window

    facts = planner_facts("wall_lift", {"box_mass": 0.09})
    cs = {"body": "box", "range_u": [-0.2, 0.2], "range_v": [-0.5, 0.9], "cone_deg": 0.0, "mode": "squeeze"}
    trims = dict((k, v) for k, v, _ in set_trims(cs, facts=facts, band_lo=3.0, lifting=True))
    v_top = trims["range_v"][1]
    w = 0.09 * 9.81
    at_top = lift_window(3.0, weight=w, mu_wall=0.5, mu_hand=1.0, lever=v_top, half_height=0.08, depth=0.16)
    # at the trimmed top the push that starts the slide is the one that starts the tip
    assert at_top.hi_n == pytest.approx(at_top.lo_n, abs=1e-4)
    above = lift_window(3.0, weight=w, mu_wall=0.5, mu_hand=1.0, lever=v_top + 0.05, half_height=0.08, depth=0.16)
    assert not above.ok


def test_the_motion_goal_is_in_the_schema_only_where_asked():
    assert "motion" not in plan_json_schema_text(contact_set=True)
    assert '"motion"' in plan_json_schema_text(contact_set=True, motion=True)
    cs = ContactSet(body="box", range_u=[0, 0], range_v=[0, 0], cone_deg=0, mode="press")
    assert "motion" not in cs.model_dump()       # a set with no goal dumps as before
    assert math.isclose(ContactSet.model_validate({**cs.model_dump(), "motion": {"lift_m": 0.1, "tilt_max_deg": 5}})
                        .motion.tilt_max_deg, 5.0)


def test_the_lift_verdict_is_the_object_model_s():
    fam = family_of_scene("wall_lift")
    from forte_torch.tasks.wall_lift import LIFT_MARGIN_N as m

    w = 0.09 * 9.81
    light = fam.feasibility(planner_facts("wall_lift", {"box_mass": 0.09}), None)
    # the least force that lifts at all (the band's floor), and the force for a lift window
    # of m: the squeeze's (W + m) / (mu_h - mu_w) or, binding here, the upright one at the
    # template's v = -0.6, (W / 2 + m) / ((1 - v) a / d - mu_w)
    n = max((w + m) / 0.5, (w / 2 + m) / (1.6 * 0.5 - 0.5))
    assert light.feasible and light.details["floor_n"] == pytest.approx(w / 0.5)
    assert light.required_N == pytest.approx(math.hypot(n, w + 0.5 * n + m))
    # at mu_wall 0.8 the wall's friction turns the box about its upper edge before it slides,
    # whatever the force, with the template's contact at v = -0.6 (1 - 2 mu_wall <= v)
    sticky = fam.feasibility(planner_facts("wall_lift", {"box_mass": 0.05, "mu": 0.8}), None)
    assert not sticky.feasible and "tips" in sticky.message
    # 573 g at mu 0.5: the squeeze needs more than the arm has (the paper's verdict too)
    heavy = fam.feasibility(planner_facts("wall_lift", {}), None)
    assert not heavy.feasible and heavy.required_N == pytest.approx(16.89, abs=0.01)
    # where the tip binds, the verdict raises the normal force to what keeps the box upright
    d = fam.template(planner_facts("wall_lift", {"box_mass": 0.09, "mu": 0.2}), StiffnessLevel.HIGH)
    from forte_torch.planning.schema import PhasePlan

    for ph in d["phases"]:
        ph["contact"]["contact_set"]["range_v"] = [0.1, 0.3]
    high = fam.feasibility(planner_facts("wall_lift", {"box_mass": 0.09, "mu": 0.2}), PhasePlan.model_validate(d))
    assert high.details["floor_n"] == pytest.approx(w / (1 - 0.4 - 0.2))
    # with the window: (W / 2 + m) / ((1 - 0.2) 0.5 - 0.2) for the tip, (W + m) / 0.8 for the squeeze
    assert high.details["normal_n"] == pytest.approx(max((w / 2 + m) / 0.2, (w + m) / 0.8))


def test_the_lift_prompt_asks_for_the_motion_goal_in_both_styles():
    from forte_torch.planning.compact import (
        build_compact_messages,
        compact_json_schema,
        compact_plan,
        expand_compact,
    )
    from forte_torch.planning.prompts import PlanContext, build_messages
    from forte_torch.planning.schema import PhasePlan

    for scene, shown in (("wall_lift", True), ("foam_wall", False), ("tilted_spring", False)):
        ctx = PlanContext(facts=planner_facts(scene, {}), n_phases=3)
        assert ('"lift_m"' in build_messages(ctx)[0]["content"]) is shown
        assert ("lift_mm" in build_compact_messages(ctx)[0]["content"]) is shown
    cs = compact_json_schema(3, contact_set=True, motion=True)["$defs"]["ContactSet"]["properties"]
    assert cs["mot"] == {"$ref": "#/$defs/MotionGoal"}
    facts = planner_facts("wall_lift", {"box_mass": 0.09})
    d = family_of_scene("wall_lift").template(facts, StiffnessLevel.HIGH)
    for ph in d["phases"][1:]:  # on the compact grid (whole newtons)
        ph["force_band"] = [3.0, 13.0]
    d["phases"][2]["trigger"]["target_N"] = 3.0
    d["phases"][2]["action_prior"] = [0.006, 0.0, 0.005]
    plan = PhasePlan.model_validate(d)
    short = compact_plan(plan)
    assert short["ph"][2]["c"]["cs"]["mot"] == {"lift_mm": 110, "tilt": 10}
    assert PhasePlan.model_validate(expand_compact(short)) == plan


def test_the_friction_prior_comes_from_the_plan_unless_the_config_states_one(tmp_path):
    from forte_torch.planning.schema import PhasePlan

    facts = planner_facts("wall_lift", {"box_mass": 0.09})
    d = family_of_scene("wall_lift").template(facts, StiffnessLevel.HIGH)
    d["phases"][2]["contact"]["contact_set"]["motion"]["friction"] = [0.3, 0.9]
    plan = PhasePlan.model_validate(d)
    assert plan.phases[2].contact.contact_set.motion.friction == [0.3, 0.9]
    assert "friction" not in PhasePlan.model_validate(family_of_scene("wall_lift").template(
        facts, StiffnessLevel.HIGH)).phases[2].contact.contact_set.motion.model_dump()
    assert '"friction"' not in plan_json_schema_text(contact_set=True, motion=True)  # not the model's to write
    path = tmp_path / "plan.json"
    path.write_text(plan.model_dump_json(), encoding="utf-8")
    base = {"scene": "wall_lift", "seed": 0, "scene_params": {"box_mass": 0.09}, "threads": 1, "plots": False,
            "out_dir": None, "steps": 3, "planner": {"name": "file", "plan_file": str(path)}}
    s = run_episode({**base, "control": {"friction": "estimated"}})
    assert s.friction["prior"] == [0.3, 0.9]
    s = run_episode({**base, "control": {"friction": "estimated", "friction_prior": [0.25, 1.0]}})
    assert s.friction["prior"] == [0.25, 1.0]
