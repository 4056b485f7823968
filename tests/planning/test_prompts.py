"""Prompts never see the declared stiffness; revision context carries what the paper lists."""

from __future__ import annotations

import re

from planning_helpers import spring_facts, wall_facts

from forte_torch.planning import ScriptedPlanner
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages


def test_prompt_has_no_stiffness():
    texts = {k: render_messages(build_messages(PlanContext(facts=spring_facts(k))))
             for k in (50.0, 200.0, 800.0)}
    # The prompt does not depend on k at all ...
    assert texts[50.0] == texts[200.0] == texts[800.0]
    # ... and names none of k, F* = k d* or the k-derived band.
    for k, text in texts.items():
        numbers = set(re.findall(r"\d+(?:\.\d+)?", text.split("JSON schema:")[0]))
        for bad in (k, k * 0.02, 0.7 * k * 0.02, 1.3 * k * 0.02):
            assert f"{bad:g}" not in numbers and f"{bad:.1f}" not in numbers
        assert "N/m" not in text.split("JSON schema:")[0]


def test_box_prompt_has_task_band_and_budget():
    text = render_messages(build_messages(PlanContext(facts=wall_facts("force_hold"))))
    assert "[3.00, 8.00] N" in text and "7.5 N" in text
    assert "box, wall" in text


def test_revision_context():
    facts = spring_facts()
    plan = ScriptedPlanner().plan(PlanContext(facts=facts))
    ctx = PlanContext(facts=facts, current_plan=plan, phase_index=1,
                      events=("over_force", "periodic"),
                      recent_metrics=({"step": 40, "force_n": 6.5},),
                      eigenvalues=(150.0, 180.0, 230.0))
    msgs = build_messages(ctx)
    user = msgs[1]["content"]
    assert plan.model_dump_json() in user
    assert "Active phase: 1 (press)" in user
    assert "over_force, periodic" in user
    assert "force_n=6.5" in user
    assert "150.0, 180.0, 230.0" in user
    assert prompt_hash(msgs) != prompt_hash(build_messages(PlanContext(facts=facts)))


def test_contact_set_only_in_the_prompts_of_families_that_plan_sets():
    """Box scenes (and the tilted cap) describe the contact set and require it in the
    decoding schema; the upright spring button's prompt carries no trace of it, so its
    cached SmolLM2 plans stay valid; no box prompt carries the foam's k_eff."""
    import json as _json

    from forte_torch.planning.prompts import PlanContext, build_messages
    from forte_torch.planning.schema import plan_json_schema
    from forte_torch.sim.scenes import scene_facts

    spring = build_messages(PlanContext(facts=scene_facts("spring_button", k=200)))
    assert "contact_set" not in spring[0]["content"] + spring[1]["content"]
    assert "ContactSet" not in _json.dumps(plan_json_schema(3))
    for scene, params in (("foam_wall", {"k_eff": 321.0}), ("wall_lift", {"box_mass": 0.09}),
                          ("tilted_spring", {"tilt_deg": 30.0})):
        msgs = build_messages(PlanContext(facts=scene_facts(scene, **params)))
        system = msgs[0]["content"]
        assert "contact.contact_set" in system and '"contact_set"' in system, scene
        assert "321" not in msgs[0]["content"] + msgs[1]["content"]
    schema = plan_json_schema(3, contact_set=True)
    contact = schema["$defs"]["ContactStrategy"]
    assert "contact_set" in contact["required"]
    assert set(schema["$defs"]["ContactSet"]["required"]) == {"body", "range_u", "range_v", "cone_deg", "mode"}
