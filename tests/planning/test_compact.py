"""The compact prompt style: key and unit mapping, schema, prompt; no model needed."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planning_helpers import wall_facts

from forte_torch.exceptions import ConfigError
from forte_torch.planning import ScriptedPlanner
from forte_torch.planning.compact import (
    COMPACT_KEYS,
    FULL_KEYS,
    UNITS,
    build_compact_messages,
    check_prompt_style,
    compact_json_schema,
    compact_plan,
    expand_compact,
    expand_compact_text,
)
from forte_torch.planning.outcome import OutcomeStage, process_raw_text
from forte_torch.planning.prompts import PlanContext, build_messages, render_messages
from forte_torch.planning.schema import PhasePlan, plan_json_schema


def _keys(node, out):
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "properties":
                out.update(v)
            _keys(v, out)
    elif isinstance(node, list):
        for v in node:
            _keys(v, out)
    return out


def _numbers(node, path=()):
    """(path, schema) of every integer/number leaf."""
    if isinstance(node, dict):
        if node.get("type") in ("integer", "number"):
            yield path, node
        for k, v in node.items():
            yield from _numbers(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, (*path, i))


def test_key_table_is_a_bijection_over_every_plan_key():
    keys = set(_keys(plan_json_schema(3, contact_set=True, motion=True), {}))
    assert keys == set(COMPACT_KEYS)
    assert len(set(COMPACT_KEYS.values())) == len(COMPACT_KEYS)
    assert {FULL_KEYS[v] for v in COMPACT_KEYS.values()} == keys
    assert set(UNITS) <= keys


def test_compact_schema_has_integer_numbers_within_the_full_bounds():
    schema = compact_json_schema(3, contact_set=True)
    leaves = list(_numbers(schema))
    assert leaves and all(node["type"] == "integer" for _, node in leaves)
    props = schema["$defs"]
    assert props["Phase"]["properties"]["ap_mm"]["items"] == {
        "type": "integer", "minimum": -50, "maximum": 50}
    assert props["ContactStrategy"]["properties"]["dz_mm"] == {
        "type": "integer", "minimum": -200, "maximum": 200}
    assert props["ContactSet"]["properties"]["u_pct"]["items"] == {
        "type": "integer", "minimum": -100, "maximum": 100}
    assert props["Phase"]["properties"]["F"]["items"] == {
        "type": "integer", "minimum": 0, "maximum": 100}
    assert schema["properties"]["ph"]["minItems"] == schema["properties"]["ph"]["maxItems"] == 3
    assert schema["properties"]["hints"]["maxItems"] == 2
    assert set(schema["required"]) == {"fam", "stiff", "frame", "ph", "hints"}
    # without a contact set the compact schema has none either
    assert "ContactSet" not in compact_json_schema(3)["$defs"]


_w = st.integers(0, 1000)
_trig = st.one_of(
    st.just({"k": "initial"}),
    st.fixed_dictionaries({"k": st.just("force_threshold"), "fN": st.integers(0, 100)}),
    st.fixed_dictionaries({"k": st.just("proximity"), "d_mm": st.integers(0, 500),
                           "to": st.sampled_from(["button", "box", "wall"])}),
)
_cset = st.fixed_dictionaries({
    "body": st.sampled_from(["box", "button"]),
    "u_pct": st.lists(st.integers(-100, 100), min_size=2, max_size=2),
    "v_pct": st.lists(st.integers(-100, 100), min_size=2, max_size=2),
    "cone": st.integers(0, 80), "mode": st.sampled_from(["press", "squeeze", "edge_push"])})


@st.composite
def _compact_phase(draw, with_set: bool):
    contact = {"ax": draw(st.sampled_from("xyz")), "sg": draw(st.sampled_from("+-")),
               "so_mm": draw(st.integers(0, 200)), "dz_mm": draw(st.integers(-200, 200)),
               "grip": draw(st.sampled_from(["open", "closed"]))}
    if with_set:
        contact["cs"] = draw(_cset)
    return {"n": draw(st.from_regex(r"\A[a-z][a-z0-9_]{0,11}\Z")),
            "Q": draw(st.lists(_w, min_size=3, max_size=3)), "lE": draw(_w), "rho": draw(_w),
            "gam": draw(_w), "F": draw(st.lists(st.integers(0, 100), min_size=2, max_size=2)),
            "c": contact, "ap_mm": draw(st.lists(st.integers(-50, 50), min_size=3, max_size=3)),
            "tr": draw(_trig)}


@st.composite
def _compact_plan(draw):
    with_set = draw(st.booleans())
    return {"fam": draw(st.sampled_from(["spring", "force_hold", "wall_lift"])),
            "stiff": draw(st.lists(st.sampled_from(["LOW", "MEDIUM", "HIGH"]), min_size=3,
                                   max_size=3)),
            "frame": {"ref": draw(st.sampled_from(["world", "object"])),
                      "yaw": draw(st.integers(-180, 180))},
            "ph": draw(st.lists(_compact_phase(with_set), min_size=1, max_size=3)),
            "hints": draw(st.lists(st.from_regex(r"\A[a-z ,.]{0,60}\Z"), max_size=2))}


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(_compact_plan())
def test_every_compact_plan_expands_to_a_full_plan_and_back(data):
    full = expand_compact(data)
    plan = PhasePlan.model_validate(full)
    assert compact_plan(plan) == data
    # the numbers are the compact integers over their unit, exactly
    p0, c0 = plan.phases[0], data["ph"][0]
    assert p0.action_prior == [v / 1000 for v in c0["ap_mm"]]
    assert p0.contact.standoff_m == c0["c"]["so_mm"] / 1000
    assert p0.force_band == [float(v) for v in c0["F"]]
    # and the text path is the one every planner takes
    text = json.dumps(data, separators=(",", ":"))
    assert PhasePlan.model_validate_json(expand_compact_text(text)) == plan


def test_expanded_text_goes_through_the_validator(spring200):
    facts = spring200
    scripted = ScriptedPlanner().plan(PlanContext(facts=facts))
    grid = scripted.model_copy(update={"phases": [
        p.model_copy(update={"trigger": p.trigger.model_copy(update={"target_N": 1.0})})
        if p.trigger.kind == "force_threshold" else p for p in scripted.phases]})
    text = json.dumps(compact_plan(grid))
    out = process_raw_text(expand_compact_text(text), facts)
    assert out.ok and out.schema_plan == grid


def test_compact_plan_refuses_values_off_the_grid(spring200):
    plan = ScriptedPlanner().plan(PlanContext(facts=spring200))  # a 0.5 N trigger
    with pytest.raises(ConfigError, match=r"target_N=0\.5 is not on the compact grid"):
        compact_plan(plan)
    with pytest.raises(ConfigError, match="needs a PhasePlan"):
        compact_plan({"phases": []})


def test_bad_compact_output_is_a_typed_failure(spring200):
    assert expand_compact_text("no json here") is None
    assert expand_compact_text('["a list"]') is None
    assert expand_compact_text('{"fam": "spring", "ph": [') is None
    # an unknown key survives expansion and the schema names it
    text = expand_compact_text('{"fam":"spring","zz":1}')
    assert json.loads(text) == {"task_family": "spring", "zz": 1}
    out = process_raw_text(text, spring200)
    assert out.stage is OutcomeStage.SCHEMA and "zz" in str(out.error)


def test_compact_prompt_is_short_and_default_prompt_unchanged(spring200):
    ctx = PlanContext(facts=spring200)
    default, compact = build_messages(ctx), build_compact_messages(ctx)
    assert "JSON schema:" in default[0]["content"]
    assert "JSON schema" not in compact[0]["content"] and '"$defs"' not in compact[0]["content"]
    assert compact[1] == default[1]  # the same scene description and request
    assert len(render_messages(compact)) < 0.45 * len(render_messages(default))
    with_set = build_compact_messages(PlanContext(facts=wall_facts()))[0]["content"]
    assert "c.cs: contact set" in with_set and "c.cs" not in compact[0]["content"]


def test_compact_revision_shows_the_plan_in_compact_keys(spring200):
    plan = ScriptedPlanner().plan(PlanContext(facts=spring200))
    for kw in ({"proposed_plan": plan}, {"reveal_validated_plan": True}):
        ctx = PlanContext(facts=spring200, current_plan=plan, phase_index=1,
                          events=("over_force",), **kw)
        user = build_compact_messages(ctx)[1]["content"]
        assert plan.model_dump_json() not in user
        assert '"ph":[{"n":"approach"' in user and '"fN":0.5' in user
        assert "Monitor reasons: over_force." in user
        full_user = build_messages(ctx)[1]["content"]
        assert plan.model_dump_json() in full_user
        assert full_user.replace(plan.model_dump_json(), "") == user.replace(
            json.dumps(_view_of(user), separators=(",", ":")), "")
    # no proposal to show (a rule-edited scripted plan): phase names only, in both styles
    ctx = PlanContext(facts=spring200, current_plan=plan, phase_index=1, events=("over_force",))
    assert build_compact_messages(ctx)[1] == build_messages(ctx)[1]
    assert '"ph"' not in build_compact_messages(ctx)[1]["content"]


def _view_of(user: str):
    line = next(ln for ln in user.splitlines() if ln.startswith('{"fam"'))
    return json.loads(line)


def test_unknown_prompt_style_names_the_accepted_ones():
    assert check_prompt_style("compact") == "compact"
    with pytest.raises(ConfigError, match="unknown prompt_style 'tiny'; accepted: compact, full"):
        check_prompt_style("tiny")
