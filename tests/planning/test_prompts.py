"""Prompts never see the declared stiffness; revision context carries what the paper lists."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from planning_helpers import spring_facts, wall_facts

from forte_torch.planning import ScriptedPlanner
from forte_torch.planning.outcome import process_raw_text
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
    ctx = PlanContext(facts=facts, current_plan=plan, proposed_plan=plan, phase_index=1,
                      events=("over_force", "periodic"),
                      recent_metrics=({"step": 40, "force_n": 6.5},),
                      eigenvalues=(150.0, 180.0, 230.0))
    msgs = build_messages(ctx)
    user = msgs[1]["content"]
    assert plan.model_dump_json() in user
    assert "as you proposed it" in user
    assert "Active phase: 1 (press)" in user
    assert "over_force, periodic" in user
    assert "force_n=6.5" in user
    assert "150.0, 180.0, 230.0" in user
    assert prompt_hash(msgs) != prompt_hash(build_messages(PlanContext(facts=facts)))


# ---- revision prompts never carry k (issue 11): built from validated plans at several k

_PLANS = Path(__file__).resolve().parents[2] / "experiments" / "plans"
_KS = (50.0, 120.0, 200.0, 450.0, 800.0)


def _model_raw_text() -> str:
    raws = sorted(_PLANS.glob("spring-button-*-s0.raw.txt"))
    assert raws, "the shipped SmolLM2 plans are missing"
    return raws[0].read_text(encoding="utf-8")


def _validated(k: float):
    out = process_raw_text(_model_raw_text(), spring_facts(k), checks="full")
    assert out.ok, out.error
    return out


def _k_numbers(plan) -> set[str]:
    """The validated plan's k-derived numbers (press/hold bands and force triggers)."""
    nums: set[str] = set()
    for ph in plan.phases:
        for v in ph.force_band:
            nums.add(json.dumps(float(v)))
    return nums


def _revision_prompt(k: float, *, reveal: bool = False, proposed: bool = True,
                     style: str = "full") -> str:
    out = _validated(k)
    ctx = PlanContext(facts=spring_facts(k), current_plan=out.plan,
                      proposed_plan=out.schema_plan if proposed else None,
                      reveal_validated_plan=reveal, phase_index=1,
                      events=("under_force", "periodic"),
                      recent_metrics=({"step": 40, "phase": "press", "force_n": 2.25,
                                       "in_contact": True, "depth_m": 0.011},),
                      eigenvalues=(95.0, 140.0, 310.0))
    if style == "compact":
        from forte_torch.planning.compact import build_compact_messages

        return render_messages(build_compact_messages(ctx))
    return render_messages(build_messages(ctx))


@pytest.mark.parametrize("style", ["full", "compact"])
def test_validated_plans_differ_across_k_but_revision_prompts_do_not(style):
    plans = {k: _validated(k).plan for k in _KS}
    # the validator's bands depend on k (otherwise this test would prove nothing) ...
    assert len({json.dumps([list(p.force_band) for p in plan.phases]) for plan in plans.values()}) == len(_KS)
    # ... the revision prompts built from those validated plans do not
    texts = {k: _revision_prompt(k, style=style) for k in _KS}
    assert len(set(texts.values())) == 1, "the revision prompt text changes with k"
    for k in _KS:
        text = texts[k]
        assert "N/m" not in text.split("Estimated stiffness")[0]
        model_bands = {json.dumps(float(v)) for ph in _validated(k).schema_plan.phases
                       for v in ph.force_band}
        leaked = (_k_numbers(plans[k]) - model_bands) & set(re.findall(r"-?\d+\.\d+", text))
        assert not leaked, f"k = {k:g}: the revision prompt carries validator bands {sorted(leaked)}"


def test_revision_prompt_without_a_proposal_names_phases_only():
    texts = {k: _revision_prompt(k, proposed=False) for k in _KS}
    assert len(set(texts.values())) == 1
    text = texts[200.0]
    names = ", ".join(p.name for p in _validated(200.0).plan.phases)
    assert f"The current plan has the phases: {names}." in text


def test_reveal_validated_plan_is_an_explicit_opt_in():
    texts = {k: _revision_prompt(k, reveal=True) for k in _KS}
    assert len(set(texts.values())) == len(_KS)  # the validated bands show, so k leaks
    assert _validated(800.0).plan.model_dump_json() in texts[800.0]


def test_plan_manager_revision_prompts_identical_across_k():
    """Through the loop's own path: the manager asks for revisions with the model's first
    proposal, whatever the validator made of it at each k."""
    from forte_torch.planning import PlanManager
    from forte_torch.planning.monitor import (
        Metrics,
        MonitorStepResult,
        RevisionDecision,
        RevisionMode,
    )
    from forte_torch.planning.results import PlannerOutput

    raw = _model_raw_text()

    class Recorder:
        name = "recorder"

        def __init__(self):
            self.prompts: list[str] = []

        def generate(self, context):
            msgs = build_messages(context)
            self.prompts.append(render_messages(msgs))
            return PlannerOutput("recorder", "recorder", raw, self.prompts[-1], prompt_hash(msgs), 0.0)

    seen = {}
    for k in _KS:
        rec = Recorder()
        mgr = PlanManager(rec, spring_facts(k), checks="full")
        assert mgr.start().ok
        due = MonitorStepResult(step=20, phase_index=0, phase_name=mgr.phase.name, advanced=False,
                                events=(), in_band=False,
                                revision=RevisionDecision(due=True, mode=RevisionMode.MODEL,
                                                          reasons=("periodic",)))
        record, plan = mgr.revise(due, Metrics(step=20, ee_to_contact_m=0.05, force_n=0.0, in_contact=False),
                                  eigenvalues=(300.0, 300.0, 300.0),
                                  recent=({"step": 19, "force_n": 0.0},))
        assert record is not None and record["outcome"] == "accepted" and plan is not None
        seen[k] = rec.prompts
    assert len({tuple(p) for p in seen.values()}) == 1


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
