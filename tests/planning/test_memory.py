"""The plan memory: what it indexes, what it recalls, what the prompt shows, and the plan
cache's keys and verification for a prompt with a recalled example."""

from __future__ import annotations

import dataclasses
import json

import pytest
from planning_helpers import scripted_plan_dict, spring_facts, wall_facts

from forte_torch.control.config import OSCConfig
from forte_torch.exceptions import ConfigError
from forte_torch.planning.cache import CachedPlanner, verify_cache, write_cache_entry
from forte_torch.planning.compact import build_messages_for
from forte_torch.planning.memory import PlanMemory, example_meta, visible_facts, with_example
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages
from forte_torch.planning.results import PlannerOutput
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import validate_plan


def _validated(facts) -> PhasePlan:
    return validate_plan(PhasePlan.model_validate(scripted_plan_dict(facts)), facts).plan


def test_visible_facts_never_hold_the_declared_stiffness():
    a, b = visible_facts(spring_facts(50.0)), visible_facts(spring_facts(800.0))
    assert a == b  # the only difference between the two scenes is k
    assert "declared_stiffness" not in a and "50" not in json.dumps(a)


def test_recall_is_the_nearest_plan_of_the_same_family(tmp_path):
    mem = PlanMemory(tmp_path / "mem")
    assert mem.recall(spring_facts()) is None
    spring = mem.add(spring_facts(200.0), _validated(spring_facts(200.0)), source="spring/s0")
    light = mem.add(wall_facts("wall_lift", mass=0.09), _validated(wall_facts("wall_lift", mass=0.09)),
                    source="lift/s1")
    heavy = mem.add(wall_facts("wall_lift", mass=0.3), _validated(wall_facts("wall_lift", mass=0.3)),
                    source="lift/s2")
    assert mem.recall(spring_facts(800.0)).name == spring.name       # k is not in the index
    assert mem.recall(wall_facts("wall_lift", mass=0.1)).name == light.name
    assert mem.recall(wall_facts("wall_lift", mass=0.25)).name == heavy.name
    assert mem.recall(wall_facts("wall_lift", mass=0.1), exclude={"lift/s1"}).name == heavy.name
    assert mem.recall(wall_facts("force_hold")) is None              # another family
    again = mem.add(spring_facts(200.0), _validated(spring_facts(200.0)), source="spring/s9")
    assert again.name == spring.name and len(mem.records()) == 3     # never a second copy


def test_a_record_that_is_not_one_is_named_and_passed_over(tmp_path, caplog):
    (tmp_path / "junk.json").write_text('{"format": 1}', encoding="utf-8")
    mem = PlanMemory(tmp_path)
    assert mem.records() == []
    assert [name for name, _ in mem.skipped] == ["junk.json"]
    assert "junk.json is not a memory record" in mem.skipped[0][1]
    assert "format 1 is not 2" in mem.skipped[0][1]
    assert "passed over junk.json" in caplog.text
    (tmp_path / "file").write_text("x", encoding="utf-8")
    with pytest.raises(ConfigError, match="is a file"):
        PlanMemory(tmp_path / "file")


@pytest.mark.parametrize("style", ["full", "compact"])
def test_the_prompt_shows_the_recalled_plan_and_only_then(tmp_path, style):
    facts = spring_facts()
    plain = PlanContext(facts=facts)
    assert with_example(plain, None) == (plain, None)
    assert with_example(plain, tmp_path / "empty")[0] is plain
    PlanMemory(tmp_path / "mem").add(facts, _validated(facts), source="s0")
    ctx, rec = with_example(plain, tmp_path / "mem")
    assert ctx.example == rec.plan
    text = render_messages(build_messages_for(ctx, style))
    assert "A plan that succeeded on a similar scene" in text
    assert ("press" in text) and text != render_messages(build_messages_for(plain, style))
    assert "plan memory" not in render_messages(build_messages(plain))
    # a revision never carries an example
    rev = dataclasses.replace(plain, current_plan=rec.plan, phase_index=1)
    assert with_example(rev, tmp_path / "mem")[0] is rev


def test_an_entry_with_an_example_verifies_and_is_found_through_the_memory(tmp_path):
    facts = spring_facts()
    PlanMemory(tmp_path / "mem").add(facts, _validated(facts), source="s0")
    ctx, rec = with_example(PlanContext(facts=facts), tmp_path / "mem")
    messages = build_messages_for(ctx, "compact")
    meta = {"seed": 0, "do_sample": True, "temperature": 0.7, "top_p": 0.95,
            "max_new_tokens": 1024, "constrained": True, "n_phases": 3,
            "prompt_style": "compact", "decoder": "jump_forward", **example_meta(ctx, rec)}
    out = PlannerOutput("smollm2", "test-model", json.dumps(scripted_plan_dict(facts)),
                        render_messages(messages), prompt_hash(messages), 1.0, None, meta)
    write_cache_entry(tmp_path / "plans", out, facts)
    n, problems = verify_cache(tmp_path / "plans", osc=OSCConfig())
    assert n == 1 and problems == []
    assert CachedPlanner(tmp_path / "plans", seed=0, memory=tmp_path / "mem").lookup(
        PlanContext(facts=facts)) is not None
    assert CachedPlanner(tmp_path / "plans", seed=0).lookup(PlanContext(facts=facts)) is None
    # an example edited in the record no longer rebuilds the stored prompt
    path = next((tmp_path / "plans").glob("*-s0.json"))
    data = json.loads(path.read_text(encoding="utf-8"))
    data["meta"]["example"]["phases"][0]["Q"] = [1.0, 1.0, 1.0]
    path.write_text(json.dumps(data), encoding="utf-8")
    _, problems = verify_cache(tmp_path / "plans", osc=OSCConfig())
    assert any("prompt" in p.what for p in problems)


def test_a_planner_config_names_a_memory_folder():
    from forte_torch.planning.factory import PlannerConfig

    assert PlannerConfig(name="smollm2", memory="mem").memory == "mem"
    with pytest.raises(ConfigError, match=r"planner\.memory must be a plan-memory folder"):
        PlannerConfig(name="smollm2", memory="  ")
