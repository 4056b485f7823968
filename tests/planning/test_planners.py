"""Scripted and cached planners, propose(), the registry, and failure recording."""

from __future__ import annotations

import json

import pytest
from planning_helpers import spring_facts, wall_facts

from forte_torch.exceptions import ConfigError, PlannerError
from forte_torch.planning import (
    CachedPlanner,
    Planner,
    PlannerOutput,
    ScriptedPlanner,
    facts_hash,
    load_cache_entries,
    make_planner,
    propose,
    write_cache_entry,
)
from forte_torch.planning.monitor import MonitorConfig, SemanticMonitor
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan


@pytest.mark.parametrize("facts", [spring_facts(50.0), spring_facts(800.0),
                                   wall_facts("force_hold"), wall_facts("wall_lift", mass=0.09)])
def test_scripted_plans_validate(facts):
    prop = propose(ScriptedPlanner(), PlanContext(facts=facts))
    assert prop.ok, prop.failure
    assert prop.plan.task_family == facts.task_family
    # Deterministic.
    assert ScriptedPlanner().generate(PlanContext(facts=facts)).raw_text == prop.output.raw_text


def test_scripted_revise_reads_eigenvalues():
    facts = spring_facts(800.0)
    p0 = ScriptedPlanner().plan(PlanContext(facts=facts))
    ctx = PlanContext(facts=facts, current_plan=p0, phase_index=1, events=("over_force",),
                      eigenvalues=(700.0, 750.0, 820.0))
    p1 = ScriptedPlanner().revise(ctx)
    assert p1.stiffness_prior[2].value == "HIGH"
    with pytest.raises(ConfigError):
        ScriptedPlanner().revise(PlanContext(facts=facts))


def test_registry_lists_valid_names():
    assert isinstance(make_planner("scripted"), Planner)
    with pytest.raises(ConfigError, match="scripted, smollm2, transformers, cache, file"):
        make_planner("gpt-4o")


def test_cache_round_trip_and_replay(tmp_path, spring200):
    ctx = PlanContext(facts=spring200)
    out = ScriptedPlanner().generate(ctx)
    path = write_cache_entry(tmp_path, out, spring200)
    data = json.loads(path.read_text())
    for key in ("model_id", "prompt_text", "prompt_hash", "raw_text", "parsed_plan",
                "validation", "facts_hash"):
        assert data[key] is not None, key
    assert data["facts_hash"] == facts_hash(spring200)
    (entry,) = load_cache_entries(tmp_path)
    assert entry.model_id == "scripted"
    replay = CachedPlanner(tmp_path, model_id="scripted")
    prop = propose(replay, ctx)
    assert prop.ok and prop.output.raw_text == out.raw_text
    assert prop.repairs == propose(ScriptedPlanner(), ctx).repairs
    # No validator: the same cached text, schema only.
    raw = propose(replay, ctx, checks=False)
    assert raw.repairs == () and raw.plan == PhasePlan.model_validate_json(out.raw_text)
    # Other facts of the scene replay the nearest entry, validated for them (issue 39) ...
    near = propose(replay, PlanContext(facts=spring_facts(50.0)))
    assert near.ok and near.output.meta["cache_match"] == "nearest"
    assert near.output.meta["cache_distance"] > 0 and near.source["cache_file"] == entry.path.name
    # ... and a scene with no entry misses with a message that says how to fill it.
    from forte_torch.tasks import planner_facts

    miss = propose(replay, PlanContext(facts=planner_facts("foam_wall", {})))
    assert not miss.ok and "CacheMissError" in miss.failure and "forte plan" in miss.failure


def test_cache_miss_falls_back_and_stores(tmp_path, spring200):
    cp = CachedPlanner(tmp_path, fallback=ScriptedPlanner())
    assert propose(cp, PlanContext(facts=spring200)).ok
    assert len(load_cache_entries(tmp_path)) == 1
    assert propose(CachedPlanner(tmp_path), PlanContext(facts=spring200)).ok


class _Garbage:
    name = "garbage"

    def __init__(self, texts):
        self.texts = list(texts)

    def generate(self, context):
        text = self.texts.pop(0)
        err = PlannerError("model raised RuntimeError: boom") if text is None else None
        return PlannerOutput(self.name, "garbage", text, "", "0" * 64, 0.0, err)

    def plan(self, context):
        raise NotImplementedError

    revise = plan


def test_failures_are_counted_and_previous_plan_kept(spring200):
    plan0 = ScriptedPlanner().plan(PlanContext(facts=spring200))
    mon = SemanticMonitor(plan0, MonitorConfig())
    good = ScriptedPlanner().generate(PlanContext(facts=spring200)).raw_text
    planner = _Garbage(['{"task_family": "spring", "phases": [', None, "not json", good])
    accepted = 0
    while mon.model_allowed and planner.texts:
        prop = propose(planner, PlanContext(facts=spring200, current_plan=mon.plan,
                                            phase_index=0))
        if prop.ok:
            mon.accept_revision(prop.plan, prop.repairs)
            accepted += 1
        else:
            mon.record_failure(prop.failure)
    assert mon.state.failures == 3 and accepted == 0
    assert mon.plan is plan0  # previous plan kept
    assert not mon.model_allowed
    kinds = [e["reason"].split(":")[0] for e in mon.log]
    assert kinds == ["parse", "PlannerError", "parse"]


def test_make_planner_cache_replays_the_shipped_plans():
    from pathlib import Path

    from forte_torch.planning import CachedPlanner, PlannerConfig, propose
    from forte_torch.sim.scenes import scene_facts

    plans = Path(__file__).resolve().parents[2] / "experiments" / "plans"
    by_name = make_planner("cache", directory=plans, seed=0)
    by_config = make_planner(PlannerConfig(name="cache", cache_dir=str(plans), seed=0))
    assert isinstance(by_name, CachedPlanner) and isinstance(by_config, CachedPlanner)
    assert by_name.name == "cache"
    ctx = PlanContext(facts=scene_facts("spring_button", k=50.0))
    a, b = propose(by_name, ctx), propose(by_config, ctx)
    assert a.ok and a.output.meta["cache_file"].endswith("-s0.json")
    assert a.plan == b.plan
    with pytest.raises(ConfigError, match="needs directory"):
        make_planner("cache")
    with pytest.raises(ConfigError, match=r"planner\.cache_dir"):
        PlannerConfig(name="cache")
