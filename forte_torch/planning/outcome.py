"""Raw model text -> parse -> schema -> validator, as one typed outcome.

Every planner goes through :func:`process_raw_text`; ``validate=False`` stops after the
schema, which is how the "no validator" ablation (the paper's Table II) replays the same
cached raw text.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import Enum
from typing import Any

from pydantic import ValidationError

from forte_torch.exceptions import PlanError, PlanParseError
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import Repair, validate_plan
from forte_torch.types import SceneFacts

__all__ = ["OutcomeStage", "PlanOutcome", "extract_json", "parse_plan_text", "process_raw_text"]


class OutcomeStage(str, Enum):
    """Where processing stopped: ``OK`` or the stage that failed."""

    OK = "ok"
    PARSE = "parse"
    SCHEMA = "schema"
    VALIDATE = "validate"


@dataclass(frozen=True)
class PlanOutcome:
    """Result of processing one raw model text.

    Attributes:
        stage: ``OK`` or the failing stage.
        plan: the final plan (validated, unless ``validated`` is False); None on failure.
        schema_plan: the plan as the schema accepted it, before any repair.
        repairs: the validator's repairs (empty without the validator).
        error: the typed error on failure.
        validated: whether the validator ran.
    """

    stage: OutcomeStage
    plan: PhasePlan | None
    schema_plan: PhasePlan | None
    repairs: tuple[Repair, ...]
    error: PlanError | None
    validated: bool

    @property
    def ok(self) -> bool:
        return self.stage is OutcomeStage.OK

    def summary(self) -> dict[str, Any]:
        return {
            "stage": self.stage.value,
            "validated": self.validated,
            "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}",
            "repairs": [r.to_dict() for r in self.repairs],
        }


def extract_json(text: str) -> str:
    """The outermost ``{...}`` of ``text`` (models sometimes wrap JSON in prose or fences)."""
    if not isinstance(text, str):
        raise PlanParseError(f"model output must be text, got {type(text).__name__}")
    start = text.find("{")
    end = text.rfind("}")
    if start < 0 or end < start:
        raise PlanParseError(f"no JSON object in model output ({len(text)} chars)")
    return text[start : end + 1]


def _reject_constant(name: str) -> Any:
    raise PlanParseError(f"non-finite number {name} in model output")


def parse_plan_text(text: str) -> PhasePlan:
    """Parse and schema-check; raises :class:`PlanParseError` or :class:`PlanError`."""
    body = extract_json(text)
    try:
        data = json.loads(body, parse_constant=_reject_constant)
    except PlanParseError:
        raise
    except (ValueError, RecursionError) as exc:
        # ValueError covers JSONDecodeError and over-long integer literals.
        raise PlanParseError(f"model output is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise PlanParseError(f"model output is JSON {type(data).__name__}, not an object")
    try:
        return PhasePlan.model_validate(data)
    except ValidationError as exc:
        raise PlanError(f"plan fails the schema ({exc.error_count()} errors): {exc}") from exc
    except RecursionError as exc:
        raise PlanError("plan nests too deeply for the schema") from exc


def process_raw_text(text: str, facts: SceneFacts, *, validate: bool | str = True,
                     check_feasibility: bool = True) -> PlanOutcome:
    """Raw text -> parse -> schema -> (validator). Never raises a :class:`PlanError`.

    ``validate``: True (or ``"full"``) runs the full validator, ``"paper"`` the paper's
    rules only, False stops after the schema. ``check_feasibility=False`` lets a plan whose
    contact mode the robot cannot supply through (forced runs).
    """
    rules = "full" if validate is True else validate
    try:
        schema_plan = parse_plan_text(text)
    except PlanParseError as exc:
        return PlanOutcome(OutcomeStage.PARSE, None, None, (), exc, validate)
    except PlanError as exc:
        return PlanOutcome(OutcomeStage.SCHEMA, None, None, (), exc, validate)
    if not validate:
        return PlanOutcome(OutcomeStage.OK, schema_plan, schema_plan, (), None, False)
    try:
        result = validate_plan(schema_plan, facts, rules, check_feasibility=check_feasibility)
    except PlanError as exc:
        return PlanOutcome(OutcomeStage.VALIDATE, None, schema_plan, (), exc, True)
    return PlanOutcome(OutcomeStage.OK, result.plan, schema_plan, result.repairs, None, True)
