"""Typed planner results and the planner protocol.

Model output is never trusted. Every planner produces raw text; :func:`propose` sends it
through :func:`~forte_torch.planning.outcome.process_raw_text` (parse -> schema ->
validator) and returns a typed :class:`~forte_torch.planning.outcome.PlanAttempt`. A failure (garbage text, a schema
violation, a model that raised or ran past its timeout) is a recorded failure, never an
exception in the loop; the caller keeps its previous plan.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from forte_torch.exceptions import ConfigError, PlannerError
from forte_torch.planning.outcome import OutcomeStage, PlanAttempt, process_raw_text
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import PlanChecks

__all__ = ["Planner", "PlannerOutput", "TextPlanner", "propose"]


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
        outcome = process_raw_text(out.raw_text or "", context.facts, checks=False)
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


def propose(planner: Planner, context: PlanContext, *, checks: PlanChecks | bool | str = True) -> PlanAttempt:
    """One planner call, parsed, schema-checked and validated as ``checks`` says
    (:class:`~forte_torch.planning.validators.PlanChecks`: True the full validator,
    ``"paper"`` the paper's rules, False the schema alone); the :class:`PlanAttempt` carries
    the planner's raw output."""
    out = planner.generate(context)
    if out.error is not None or out.raw_text is None:
        return PlanAttempt(OutcomeStage.CALL, None, error=out.error, output=out, elapsed_s=out.elapsed_s,
                           model_id=out.model_id,
                           failure_text=None if out.error is not None else "the planner wrote no text")
    attempt = process_raw_text(out.raw_text, context.facts, checks=checks)
    source = {k: out.meta[k] for k in SOURCE_KEYS if k in out.meta}
    return dataclasses.replace(attempt, output=out, model_id=out.model_id, source=source)


#: The planner-output ``meta`` keys a :class:`~forte_torch.planning.outcome.PlanAttempt`
#: keeps as its ``source`` (where the plan came from).
SOURCE_KEYS = ("cache_file", "cache_match", "cache_distance", "plan_file", "seed", "memory_record")
