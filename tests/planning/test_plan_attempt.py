"""One plan-attempt result type, one reading of the checks, and the verdict carried as a value."""

from __future__ import annotations

import pickle

import pytest
from planning_helpers import spring_facts, wall_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning import PlanAttempt, PlanChecks, ScriptedPlanner, call_planner, propose
from forte_torch.planning.outcome import OutcomeStage, process_raw_text
from forte_torch.planning.prompts import PlanContext


def test_checks_shorthands_read_one_way() -> None:
    assert PlanChecks.of(True) == PlanChecks("full", True)
    assert PlanChecks.of(False) == PlanChecks(None) == PlanChecks.of(None)
    assert PlanChecks.of("paper") == PlanChecks("paper")
    keep = PlanChecks("paper", reject_infeasible=False)
    assert PlanChecks.of(keep) is keep
    with pytest.raises(ConfigError, match=r"unknown validator rules 'strict'.*full, paper"):
        PlanChecks.of("strict")
    with pytest.raises(ConfigError, match="PlanChecks, True, False or a rule-set name"):
        PlanChecks.of(3)  # type: ignore[arg-type]


def test_every_entry_point_returns_a_plan_attempt_with_the_verdict() -> None:
    facts = spring_facts(200.0)
    ctx = PlanContext(facts=facts)
    raw = ScriptedPlanner().generate(ctx).raw_text
    direct = process_raw_text(raw, facts)
    proposed = propose(ScriptedPlanner(), ctx)
    called = call_planner(ScriptedPlanner(), ctx, timeout_s=30.0)
    for a in (direct, proposed, called):
        assert isinstance(a, PlanAttempt) and a.ok and a.plan is not None and a.failure is None
        assert a.feasibility is not None and a.feasibility.feasible  # a value on success, not re-derived
    assert direct.plan == proposed.plan == called.plan
    assert proposed.output is not None and called.output is None  # the guarded call is portable
    assert pickle.loads(pickle.dumps(called)) == called
    schema_only = process_raw_text(raw, facts, checks=False)
    assert schema_only.ok and not schema_only.validated and schema_only.feasibility is None


def test_an_infeasible_plan_is_a_failed_attempt_that_carries_its_numbers() -> None:
    facts = wall_facts("wall_lift", mass=0.573)
    ctx = PlanContext(facts=facts)
    raw = ScriptedPlanner().generate(ctx).raw_text
    rejected = process_raw_text(raw, facts)
    assert rejected.stage is OutcomeStage.VALIDATE and not rejected.ok
    assert rejected.feasibility is not None and not rejected.feasibility.feasible
    assert rejected.feasibility.required_N > rejected.feasibility.budget_N
    assert "infeasible" in (rejected.failure or "")
    forced = process_raw_text(raw, facts, checks=PlanChecks(reject_infeasible=False))
    assert forced.ok and forced.feasibility is not None and not forced.feasibility.feasible
    # across a process boundary the reason stays in words and the verdict as a value
    portable = rejected.portable()
    assert portable.error is None and portable.failure == rejected.failure
    assert portable.feasibility == rejected.feasibility


def test_a_call_that_produced_nothing_says_why() -> None:
    a = PlanAttempt.failed("PlannerTimeoutError: late", elapsed_s=2.0, model_id="m")
    assert not a.ok and a.stage is OutcomeStage.CALL and a.failure == "PlannerTimeoutError: late"
    assert a.plan is None and a.proposed is None and a.elapsed_s == 2.0
