"""Hypothesis fuzzing of raw model outputs: 10,500 cases in all (3,000 + 2,500 + 3,000 +
2,000). Random text, truncated plans, wrongly typed or extreme values: each case ends in a
valid plan or a typed PlanError, and nothing else escapes."""

from __future__ import annotations

import json
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planning_helpers import scripted_plan_dict, spring_facts, wall_facts

from forte_torch.exceptions import PlanError
from forte_torch.planning.outcome import OutcomeStage, PlanAttempt, process_raw_text
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import validate_plan

pytestmark = pytest.mark.slow

FACTS = [spring_facts(50.0), spring_facts(200.0), spring_facts(800.0),
         wall_facts("force_hold"), wall_facts("wall_lift", mass=0.09),
         wall_facts("wall_lift", mass=0.57)]
VALID = [json.dumps(scripted_plan_dict(f)) for f in FACTS[:5]]
_facts = st.sampled_from(FACTS)
_SETTINGS = dict(deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


def _check(text: str, facts) -> PlanAttempt:
    for validate in (True, False):
        out = process_raw_text(text, facts, checks=validate)
        assert isinstance(out, PlanAttempt)
        if out.ok:
            assert isinstance(out.plan, PhasePlan) and out.error is None
            if validate:
                assert validate_plan(out.plan, facts).repairs == ()
        else:
            assert out.plan is None
            assert isinstance(out.error, PlanError)
            assert out.stage is not OutcomeStage.OK
    return out


@settings(max_examples=3000, **_SETTINGS)
@given(st.text(max_size=400), _facts)
def test_random_text(text, facts):
    _check(text, facts)


@settings(max_examples=2500, **_SETTINGS)
@given(st.sampled_from(VALID), st.floats(0.0, 1.0), _facts)
def test_truncated_plans(text, frac, facts):
    _check(text[: int(len(text) * frac)], facts)


_extreme = st.sampled_from([
    float("inf"), float("-inf"), float("nan"), -6e307, 1e300, 5e-324, -0.0, 10**40, -(10**20),
])
_json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True), _extreme,
              st.text(max_size=30)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


@settings(max_examples=3000, **_SETTINGS)
@given(st.integers(0, 4), st.integers(0, 10**6), _json_values, st.booleans(), _facts)
def test_wrongly_typed_and_extreme_values(which, pick, value, delete, facts):
    data = json.loads(VALID[which])
    paths = [p for p in _paths(data) if p]
    path = paths[pick % len(paths)]
    node = data
    for k in path[:-1]:
        node = node[k]
    if delete and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = value
    _check(json.dumps(data, allow_nan=True), facts)


_NUMBER_TEXTS = ["-6e+8818", "1e309", "NaN", "Infinity", "-Infinity", "1" * 5000, "0x10",
                 "1e-400", "--1", "1.2.3", "[", "{}", "null", "\"5\"", "1e2", "7"]


@settings(max_examples=2000, **_SETTINGS)
@given(st.integers(0, 4), st.integers(0, 10**6), st.sampled_from(_NUMBER_TEXTS), _facts)
def test_extreme_number_literals(which, seed, literal, facts):
    text = VALID[which]
    rng = random.Random(seed)
    digits = [i for i, c in enumerate(text) if c.isdigit() and not text[i - 1].isdigit()
              and text[i - 1] != "."]
    i = rng.choice(digits)
    j = i
    while j < len(text) and (text[j].isdigit() or text[j] in ".e-+"):
        j += 1
    _check(text[:i] + literal + text[j:], facts)


def test_deep_nesting_is_a_typed_error():
    for text in ["[" * 100000, "{\"a\":" * 50000 + "1" + "}" * 50000]:
        out = process_raw_text(text, FACTS[0])
        assert not out.ok and isinstance(out.error, PlanError)
