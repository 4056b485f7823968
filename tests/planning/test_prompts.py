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
