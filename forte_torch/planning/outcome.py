"""Raw model text -> parse -> schema -> validator, as one typed plan attempt.

Every planner goes through :func:`process_raw_text`; ``checks=False`` stops after the
schema, which is how the "no validator" ablation (the paper's Table II) replays the same
cached raw text.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from pydantic import ValidationError

from forte_torch.exceptions import ForteError, PlanError, PlanParseError
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import (
    Feasibility,
    InfeasibleTaskError,
    PlanChecks,
    Repair,
    validate_plan,
)
from forte_torch.types import SceneFacts

__all__ = ["OutcomeStage", "PlanAttempt", "extract_json", "parse_plan_text", "process_raw_text"]


class OutcomeStage(str, Enum):
    """Where a plan attempt stopped: ``OK`` or the stage that failed (``CALL``: the planner
    raised, ran past its deadline or wrote no text)."""

    OK = "ok"
    CALL = "call"
    PARSE = "parse"
    SCHEMA = "schema"
    VALIDATE = "validate"


@dataclass(frozen=True)
class PlanAttempt:
    """One plan attempt, from the planner's call to the plan the loop may use, or why not:
    the one result type of :func:`process_raw_text`, :func:`~forte_torch.planning.propose`,
    :func:`~forte_torch.planning.call_planner` and a pending call's ``result()``.

    Attributes:
        stage: ``OK`` or the failing stage.
        plan: the final plan (validated, unless ``validated`` is False); None on failure.
        schema_plan: the plan as the planner wrote it (schema-checked, before any repair);
            revision prompts show this one, never the validated plan (whose bands derive
            from the declared stiffness).
        repairs: the validator's repairs (empty without the validator).
        error: the typed error on failure (None once the attempt crossed a process
            boundary: :meth:`portable`; ``failure`` keeps its text).
        validated: whether the validator ran.
        feasibility: the validator's force-budget verdict on the plan (a
            :class:`~forte_torch.planning.validators.Feasibility`; None where the family's
            validator does not judge one, or the validator did not run). An infeasible
            plan is a failed attempt at the ``VALIDATE`` stage that carries it.
        output: the planner's raw :class:`~forte_torch.planning.PlannerOutput` (None for
            :func:`process_raw_text` alone, and after :meth:`portable`).
        elapsed_s: wall time of the call [s] (0 outside a guarded call).
        model_id: who wrote the plan ("" when unknown).
        failure_text: the reason when the attempt failed outside the stages (a timeout, a
            planner that raised, a worker message), or the reason kept by :meth:`portable`.
    """

    stage: OutcomeStage
    plan: PhasePlan | None
    schema_plan: PhasePlan | None = None
    repairs: tuple[Repair, ...] = ()
    error: ForteError | None = None
    validated: bool = False
    feasibility: Feasibility | None = None
    output: Any = None
    elapsed_s: float = 0.0
    model_id: str = ""
    failure_text: str | None = None
    #: where the plan came from, as plain data that crosses a process boundary: the cache
    #: entry a cache planner replayed and how it matched (``cache_file``, ``cache_match``
    #: ``exact`` or ``nearest``, ``cache_distance``), a plan file, a sample's seed
    source: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def failed(cls, failure: str, *, elapsed_s: float = 0.0, model_id: str = "") -> PlanAttempt:
        """A call that produced no plan text: ``failure`` says why."""
        return cls(OutcomeStage.CALL, None, failure_text=failure, elapsed_s=elapsed_s, model_id=model_id)

    @property
    def ok(self) -> bool:
        return self.stage is OutcomeStage.OK

    @property
    def proposed(self) -> PhasePlan | None:
        """The plan as the planner wrote it (``schema_plan``)."""
        return self.schema_plan

    @property
    def failure(self) -> str | None:
        """Why the attempt failed, in words (None if ok)."""
        if self.failure_text is not None:
            return self.failure_text
        if self.error is None:
            return None
        if self.stage is OutcomeStage.CALL:
            return f"{type(self.error).__name__}: {self.error}"
        return f"{self.stage.value}: {self.error}"

    def portable(self) -> PlanAttempt:
        """The attempt without its exception and raw output (what crosses a process
        boundary): ``failure`` keeps the reason, ``feasibility`` the verdict."""
        return dataclasses.replace(self, error=None, output=None, failure_text=self.failure)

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


def process_raw_text(text: str, facts: SceneFacts, *, checks: PlanChecks | bool | str = True) -> PlanAttempt:
    """Raw text -> parse -> schema -> (validator). Never raises a :class:`PlanError`.

    ``checks`` (:class:`~forte_torch.planning.validators.PlanChecks`, or its shorthands:
    True the full validator, ``"paper"`` the paper's rules, False the schema alone). Under
    ``reject_infeasible=False`` a plan whose contact mode the robot cannot supply goes
    through (forced runs); its verdict is still carried.
    """
    ch = PlanChecks.of(checks)
    try:
        schema_plan = parse_plan_text(text)
    except PlanParseError as exc:
        return PlanAttempt(OutcomeStage.PARSE, None, error=exc, validated=ch.validates)
    except PlanError as exc:
        return PlanAttempt(OutcomeStage.SCHEMA, None, error=exc, validated=ch.validates)
    if not ch.validates:
        return PlanAttempt(OutcomeStage.OK, schema_plan, schema_plan)
    try:
        result = validate_plan(schema_plan, facts, ch)
    except InfeasibleTaskError as exc:
        return PlanAttempt(OutcomeStage.VALIDATE, None, schema_plan, error=exc, validated=True,
                           feasibility=exc.feasibility)
    except PlanError as exc:
        return PlanAttempt(OutcomeStage.VALIDATE, None, schema_plan, error=exc, validated=True)
    return PlanAttempt(OutcomeStage.OK, result.plan, schema_plan, result.repairs, validated=True,
                       feasibility=result.feasibility)
