"""The scripted planner: each task family's template, with no model.

The template is the family's (:meth:`forte_torch.tasks.TaskFamily.template`); a revision
returns it again with the stiffness level chosen from the estimate.
"""

from __future__ import annotations

import json
import time

from forte_torch import _registry
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages
from forte_torch.planning.results import PlannerOutput, TextPlanner
from forte_torch.types import StiffnessLevel

__all__ = ["ScriptedPlanner", "level_from_eigs"]


def level_from_eigs(eigs: tuple[float, ...] | None) -> StiffnessLevel:
    if not eigs:
        return StiffnessLevel.MEDIUM
    k = max(float(e) for e in eigs)
    if k < 100.0:
        return StiffnessLevel.LOW
    if k < 400.0:
        return StiffnessLevel.MEDIUM
    return StiffnessLevel.HIGH


class ScriptedPlanner(TextPlanner):
    """Deterministic per-family templates; the default for tests and model-less runs.

    ``revise`` returns the template again with the stiffness prior chosen from the
    estimator's largest eigenvalue (LOW < 100 N/m <= MEDIUM < 400 N/m <= HIGH).
    """

    name = "scripted"

    def generate(self, context: PlanContext) -> PlannerOutput:
        t0 = time.perf_counter()
        messages = build_messages(context)
        level = level_from_eigs(context.eigenvalues)
        text = json.dumps(_registry.get_family(context.facts.task_family).template(context.facts, level))
        return PlannerOutput(
            planner=self.name, model_id="scripted", raw_text=text,
            prompt_text=render_messages(messages), prompt_hash=prompt_hash(messages),
            elapsed_s=time.perf_counter() - t0, meta={"level": level.value},
        )
