"""The model share of a plan (one documented definition) and plan verification by the
surrogate episode (issue 11). Verification is the runner's (:mod:`forte_torch.runner.verify`),
so the file lives with the runner's tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from forte_torch.planning import ScriptedPlanner
from forte_torch.planning.outcome import process_raw_text
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.share import cost_relevant_values, model_share
from forte_torch.runner.verify import VerifyConfig, score_plans, select_plan, surrogate_start
from forte_torch.types import SceneFacts

PLANS = Path(__file__).resolve().parents[2] / "experiments" / "plans"


def spring_facts(k: float = 200.0) -> SceneFacts:
    """The spring button's declared facts as the planning tests write them
    (``tests/planning/planning_helpers.py``, which is on the path of those tests only)."""
    return SceneFacts(
        scene="spring_button", task_family="spring", objects=("button",),
        press_axis=(0.0, 0.0, -1.0), contact_point=(0.55, 0.0, 0.12),
        declared_stiffness=k, target_depth=0.02,
        description="A spring-loaded push button stands on the floor in front of the robot.",
    )


def _template(k: float = 200.0):
    facts = spring_facts(k)
    return process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text, facts).plan


def _edit(plan, phase: int, **changes):
    phases = list(plan.phases)
    phases[phase] = phases[phase].model_copy(update=changes)
    return plan.model_copy(update={"phases": phases})


def test_cost_relevant_values_count_17_per_phase():
    plan = _template()
    vals = cost_relevant_values(plan)
    assert len(vals) == 17 * len(plan.phases) == 51
    assert "phases.1.force_band.0" in vals and "phases.2.trigger.threshold" in vals
    assert not any("gripper" in p or "name" in p for p in vals)


def test_model_share_counts_kept_values():
    proposal = _template()
    final = _edit(proposal, 1, rho=123.0, lambda_E=7.0)
    r = model_share(proposal, final)
    assert (r.n_values, r.model_values) == (51, 49)
    assert r.share == pytest.approx(49 / 51)
    assert set(r.rewritten) == {"phases.1.rho", "phases.1.lambda_E"}
    # what the model kept that a template would have anyway is not beyond the template
    assert model_share(proposal, final, template=proposal).beyond_template == 2 - 2
    # no model at all (the template arm): nothing is the model's
    assert model_share(None, final).share == 0.0
    # unrepaired (the no-validator arm): everything is
    assert model_share(final, final).share == 1.0


def test_a_changed_trigger_kind_rewrites_its_threshold_too():
    from forte_torch.planning.schema import ForceThresholdTrigger, InitialTrigger

    proposal = _edit(_template(), 0, trigger=ForceThresholdTrigger(target_N=0.05))
    final = _edit(proposal, 0, trigger=InitialTrigger())
    r = model_share(proposal, final)
    assert {"phases.0.trigger.kind", "phases.0.trigger.threshold"} <= set(r.rewritten)


def test_validator_rules_order_the_share_on_a_real_plan():
    raw = sorted(PLANS.glob("spring-button-*-s0.raw.txt"))[0].read_text()
    facts = spring_facts(200.0)
    share = {}
    for rules in ("full", "paper", False):
        out = process_raw_text(raw, facts, checks=rules)
        share[rules] = model_share(out.schema_plan, out.plan).share
    assert share[False] == 1.0
    assert share["full"] < share["paper"] < 1.0


@pytest.fixture(scope="module")
def start():
    return surrogate_start({"scene": "spring_button", "scene_params": {"k": 200}})


def test_scores_do_not_depend_on_the_batch(start):
    cfg = VerifyConfig(steps=60, num_samples=32, horizon=8)
    good = _template()
    bad = _edit(good, 1, force_band=[40.0, 45.0])
    together = score_plans([good, bad], start, cfg)
    alone = [score_plans([p], start, cfg)[0] for p in (good, bad)]
    assert together == alone


def test_select_plan_prefers_the_plan_that_reaches_its_band(start):
    cfg = VerifyConfig(steps=80, num_samples=32, horizon=8)
    good = _template()
    never = _edit(good, 1, force_band=[40.0, 45.0])
    never = _edit(never, 2, force_band=[40.0, 45.0])
    best, scores = select_plan([None, never, good], start, cfg)
    assert best == 2 and scores[0] is None
    assert scores[2].steps_in_band > scores[1].steps_in_band == 0
    assert scores[2].first_contact_step is not None


def _box_template():
    from forte_torch.tasks import planner_facts

    facts = planner_facts("foam_wall")
    return process_raw_text(ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text, facts).plan


@pytest.fixture(scope="module")
def box_start():
    return surrogate_start({"scene": "foam_wall"})


def test_the_pushed_box_slides_to_its_reaction_surface_and_no_further(box_start):
    import copy

    import torch

    from forte_torch.runner.verify import push_body

    plan = _box_template()
    phase = plan.phases[1]  # push: a contact set on the box's near face
    g = copy.deepcopy(box_start.geometry)
    face = g.of(phase)
    n = face.normal
    room = float((face.point - face.surface) @ n)
    assert room > 0.1 and box_start.push  # the box starts short of the wall; the family pushes
    start_pos = g.now_pos.clone()
    # a hand short of the face moves nothing
    assert push_body(g, phase, face.surface - 0.01 * n).surface.tolist() == face.surface.tolist()
    # a hand 3 cm past the face carries it (and the box) 3 cm
    moved = push_body(g, phase, face.surface + 0.03 * n)
    torch.testing.assert_close(moved.surface, face.surface + 0.03 * n)
    torch.testing.assert_close(g.now_pos, start_pos + 0.03 * n)
    # far past the reaction surface: the face stops there, the penetration is measured from it
    stopped = push_body(g, phase, face.point + 0.05 * n)
    torch.testing.assert_close(stopped.surface, face.point)
    torch.testing.assert_close(stopped.point, face.point)
    # the original geometry (every candidate's start) is untouched
    torch.testing.assert_close(box_start.geometry.now_pos, start_pos)


def test_the_surrogate_ranks_box_plans(box_start):
    cfg = VerifyConfig(steps=160, num_samples=32, horizon=8)
    good = _box_template()
    never = _edit(_edit(good, 1, force_band=[40.0, 45.0]), 2, force_band=[40.0, 45.0])
    best, scores = select_plan([never, good], box_start, cfg)
    assert best == 1
    # the template pushes the box to the wall and holds its band (MuJoCo: 9/10, Table III)
    assert scores[1].success and scores[1].final_phase == 2
    assert scores[1].first_contact_step is not None and scores[1].steps_in_band >= 20
    assert not scores[0].success and scores[0].steps_in_band == 0
