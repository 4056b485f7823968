"""Typed planner results and the planner protocol.

Model output is never trusted. Every planner produces raw text; :func:`propose` sends it
through :func:`~forte_torch.planning.outcome.process_raw_text` (parse -> schema ->
validator) and returns a typed :class:`Proposal`. A failure (garbage text, a schema
violation, a model that raised or ran past its timeout) is a recorded failure, never an
exception in the loop; the caller keeps its previous plan.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from forte_torch.exceptions import ConfigError, PlannerError
from forte_torch.planning.outcome import PlanOutcome, process_raw_text
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import Repair

__all__ = ["Planner", "PlannerOutput", "Proposal", "TextPlanner", "propose"]


@dataclass(frozen=True)
class PlannerOutput:
    """What one planner call produced, before any validation.

    Attributes:
        planner: planner name (``scripted``, ``transformers``, ``cache``, ``file``).
        model_id: the model that wrote the text (``scripted`` for templates).
        raw_text: the model's text; None when the call failed before producing any.
        prompt_text: the canonical prompt text; prompt_hash its sha256.
        elapsed_s: wall time of the call [s] (for a model: generation only; the load time of
            a first call is ``meta["load_s"]``).
        error: a :class:`PlannerError` (or :class:`PlannerTimeoutError`) when the call failed.
        meta: seed, sampling settings, token counts, load time.
    """

    planner: str
    model_id: str
    raw_text: str | None
    prompt_text: str
    prompt_hash: str
    elapsed_s: float
    error: PlannerError | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Proposal:
    """A planner call after parse -> schema -> (validator).

    ``ok`` means ``plan`` may replace the current plan; otherwise ``failure`` says why and
    the caller keeps its previous plan and counts one failure.
    """

    output: PlannerOutput
    outcome: PlanOutcome | None

    @property
    def ok(self) -> bool:
        return self.outcome is not None and self.outcome.ok

    @property
    def plan(self) -> PhasePlan | None:
        return self.outcome.plan if self.outcome is not None else None

    @property
    def repairs(self) -> tuple[Repair, ...]:
        return self.outcome.repairs if self.outcome is not None else ()

    @property
    def failure(self) -> str | None:
        if self.output.error is not None:
            return f"{type(self.output.error).__name__}: {self.output.error}"
        if self.outcome is not None and self.outcome.error is not None:
            return f"{self.outcome.stage.value}: {self.outcome.error}"
        return None


@runtime_checkable
class Planner(Protocol):
    """``plan`` writes a first plan, ``revise`` a whole new one from a revision context.

    Both return a schema-valid plan or raise a :class:`ForteError`; ``generate`` returns
    the raw, unvalidated output and never raises for a model failure.
    """

    name: str

    def generate(self, context: PlanContext) -> PlannerOutput: ...

    def plan(self, context: PlanContext) -> PhasePlan: ...

    def revise(self, context: PlanContext) -> PhasePlan: ...


class TextPlanner:
    """Base of planners that write raw text: ``plan`` and ``revise`` on top of ``generate``."""

    name = "base"

    def generate(self, context: PlanContext) -> PlannerOutput:  # pragma: no cover - abstract
        raise NotImplementedError

    def _checked(self, context: PlanContext) -> PhasePlan:
        out = self.generate(context)
        if out.error is not None:
            raise out.error
        outcome = process_raw_text(out.raw_text or "", context.facts, validate=False)
        if outcome.error is not None:
            raise outcome.error
        assert outcome.plan is not None
        return outcome.plan

    def plan(self, context: PlanContext) -> PhasePlan:
        return self._checked(context)

    def revise(self, context: PlanContext) -> PhasePlan:
        if context.current_plan is None:
            raise ConfigError("revise() needs a context with current_plan set")
        return self._checked(context)


def propose(planner: Planner, context: PlanContext, *, validate: bool | str = True,
            check_feasibility: bool = True) -> Proposal:
    """One planner call, parsed, schema-checked and (unless ``validate=False``) validated;
    ``validate="paper"`` applies the paper's rule set only."""
    out = planner.generate(context)
    if out.error is not None or out.raw_text is None:
        return Proposal(output=out, outcome=None)
    return Proposal(output=out, outcome=process_raw_text(out.raw_text, context.facts,
                                                          validate=validate,
                                                          check_feasibility=check_feasibility))
