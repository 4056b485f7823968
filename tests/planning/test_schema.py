"""PhasePlan schema: round trip, bounds, strictness, the decoding schema."""

from __future__ import annotations

import json

import pytest
from planning_helpers import scripted_plan_dict, spring_facts, wall_facts

from forte_torch.exceptions import ConfigError, PlanError, PlanParseError
from forte_torch.planning.outcome import parse_plan_text
from forte_torch.planning.schema import PhasePlan, plan_json_schema
from forte_torch.types import StiffnessLevel


@pytest.mark.parametrize("facts", [spring_facts(), wall_facts("force_hold"),
                                   wall_facts("wall_lift", mass=0.09)])
def test_round_trip(facts):
    data = scripted_plan_dict(facts)
    plan = PhasePlan.model_validate(data)
    text = plan.to_json()
    again = parse_plan_text(text)
    assert again == plan
    assert again.model_dump(mode="json") == json.loads(text)
    assert again.stiffness_prior[0] is StiffnessLevel(data["stiffness_prior"][0])


def test_wrapped_json_is_extracted():
    plan = PhasePlan.model_validate(scripted_plan_dict(spring_facts()))
    assert parse_plan_text("Here it is:\n```json\n" + plan.to_json() + "\n```") == plan


@pytest.mark.parametrize("path,value", [
    (("phases", 0, "Q", 0), -6e8818),
    (("phases", 0, "rho"), 1e9),
    (("phases", 0, "action_prior", 2), 0.06),
    (("phases", 0, "name"), "Approach!"),
    (("phases", 0, "trigger"), {"kind": "proximity", "distance_m": 0.1}),
    (("phases", 0, "trigger"), {"kind": "teleport"}),
    (("recovery_hints",), ["line\nbreak"]),
    (("stiffness_prior",), ["LOW", "LOW"]),
    (("task_family",), "juggling"),
])
def test_out_of_contract_values_are_rejected(path, value):
    data = scripted_plan_dict(spring_facts())
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    text = json.dumps(data)
    with pytest.raises(PlanError):
        parse_plan_text(text)


def test_nan_inf_and_extra_keys_are_rejected():
    data = scripted_plan_dict(spring_facts())
    text = json.dumps(data).replace('"lambda_E": 0.0', '"lambda_E": NaN', 1)
    with pytest.raises(PlanParseError):
        parse_plan_text(text)
    data["phases"][0]["extra_key"] = 1
    with pytest.raises(PlanError):
        parse_plan_text(json.dumps(data))


def test_decoding_schema_fixes_phase_count_and_requires_everything():
    s = plan_json_schema(3)
    assert s["properties"]["phases"]["minItems"] == 3 == s["properties"]["phases"]["maxItems"]
    for name, d in s["$defs"].items():
        if "properties" in d:
            assert set(d["required"]) == set(d["properties"]), name
    text = json.dumps(s)
    assert "oneOf" not in text and '"title"' not in text
    with pytest.raises(ConfigError):
        plan_json_schema(0)


def test_cost_numbers():
    plan = PhasePlan.model_validate(scripted_plan_dict(spring_facts()))
    c = plan.to_cost_numbers(1)
    assert c["F_min"] <= c["F_max"]
    assert len(c["Q"]) == 3 and len(c["action_prior"]) == 3
    with pytest.raises(ConfigError):
        plan.to_cost_numbers(7)
