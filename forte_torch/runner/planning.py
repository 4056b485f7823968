"""Planner construction and guarded planner calls for the runner.

A planner call in the loop never raises for a model failure: an exception inside the
planner, a call that ran past ``timeout_s``, garbage text or a schema violation all become a
:class:`PlanCall` with ``ok = False`` and a reason, and the caller keeps its plan. Only a
missing optional dependency (a broken install) propagates.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from forte_torch.exceptions import ConfigError, MissingDependencyError
from forte_torch.planning.planners import (
    CachedPlanner,
    Planner,
    PlannerOutput,
    ScriptedPlanner,
    TransformersPlanner,
    TransformersPlannerConfig,
    propose,
)
from forte_torch.planning.prompts import PlanContext, build_messages, prompt_hash, render_messages
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import Repair
from forte_torch.runner.config import PlannerOptions

__all__ = ["FilePlanner", "PlanCall", "build_planner", "call_planner"]


class FilePlanner:
    """Replays one stored plan at every call: a cache entry (its ``raw_text``), a plan JSON
    or a raw model-output text file.

    The raw text goes through the same parse -> schema -> (validator) path as a live model's,
    so ``use_validator=False`` replays the unrepaired plan.
    """

    name = "file"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ConfigError(f"plan file {str(self.path)!r} does not exist")
        text = self.path.read_text(encoding="utf-8")
        try:
            data = json.loads(text)
        except ValueError:
            data = None  # raw model text: replayed as is (and fails to parse if it is not a plan)
        if isinstance(data, dict) and "raw_text" in data and "format" in data:
            if data["raw_text"] is None:
                raise ConfigError(f"cache entry {self.path.name} holds no raw text (its call failed)")
            self.raw_text = str(data["raw_text"])
            self.model_id = str(data.get("model_id", "file"))
        else:
            self.raw_text = text
            self.model_id = "file"

    def generate(self, context: PlanContext) -> PlannerOutput:
        messages = build_messages(context)
        return PlannerOutput(planner=self.name, model_id=self.model_id, raw_text=self.raw_text,
                             prompt_text=render_messages(messages),
                             prompt_hash=prompt_hash(messages), elapsed_s=0.0,
                             meta={"plan_file": self.path.name})


def build_planner(opts: PlannerOptions) -> Planner:
    """The planner named by ``opts`` (the model, if any, loads lazily on the first call)."""
    if opts.name == "scripted":
        return ScriptedPlanner()
    if opts.name == "file":
        assert opts.plan_file is not None
        return FilePlanner(opts.plan_file)  # type: ignore[return-value]
    if opts.name == "cache":
        assert opts.cache_dir is not None
        return CachedPlanner(opts.cache_dir, model_id=opts.model_id, seed=opts.seed)
    model = TransformersPlanner(TransformersPlannerConfig(
        model="smollm2", seed=opts.seed or 0, timeout_s=opts.timeout_s,
        max_new_tokens=opts.max_new_tokens, temperature=opts.temperature,
        n_phases=opts.n_phases))
    if opts.cache_dir:
        return CachedPlanner(opts.cache_dir, model_id=model.model_id, seed=opts.seed or 0,
                             fallback=model)
    return model


@dataclass(frozen=True)
class PlanCall:
    """One guarded planner call.

    Attributes:
        ok: the plan may replace the current one.
        plan: the (validated, unless the validator is off) plan; None unless ok.
        repairs: the validator's repairs.
        failure: why the call failed (None if ok).
        elapsed_s: wall time of the call [s].
        model_id: who wrote the plan.
    """

    ok: bool
    plan: PhasePlan | None
    repairs: tuple[Repair, ...]
    failure: str | None
    elapsed_s: float
    model_id: str


def call_planner(planner: Planner, context: PlanContext, *, validate: bool | str,
                 timeout_s: float) -> PlanCall:
    """Call ``planner`` once through parse -> schema -> validator; never raises for a
    failed call (see the module docstring)."""
    t0 = time.perf_counter()
    try:
        proposal = propose(planner, context, validate=validate)
    except MissingDependencyError:
        raise
    except Exception as exc:  # a planner that raises is a recorded failure, never a crash
        return PlanCall(False, None, (), f"planner raised {type(exc).__name__}: {exc}",
                        time.perf_counter() - t0, getattr(planner, "name", "unknown"))
    elapsed = time.perf_counter() - t0
    model_id = proposal.output.model_id
    if elapsed > timeout_s:
        return PlanCall(False, None, (), f"PlannerTimeoutError: the call took {elapsed:.2f} s > "
                        f"timeout {timeout_s:g} s; its plan is discarded", elapsed, model_id)
    if not proposal.ok:
        return PlanCall(False, None, (), proposal.failure or "no plan", elapsed, model_id)
    return PlanCall(True, proposal.plan, proposal.repairs, None, elapsed, model_id)
