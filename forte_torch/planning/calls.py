"""Guarded planner calls: a call in the loop never raises for a model failure.

An exception inside the planner, a call that ran past ``timeout_s``, garbage text or a
schema violation all become a :class:`PlanCall` with ``ok = False`` and a reason, and the
caller keeps its plan. Only a missing optional dependency (a broken install) propagates.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from forte_torch.exceptions import MissingDependencyError
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.results import Planner, propose
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import Feasibility, InfeasibleTaskError, Repair

__all__ = ["DEFAULT_TIMEOUT_S", "PlanCall", "call_planner"]

#: Wall-clock limit of one planner call [s] (SmolLM2 took 65-105 s a plan on 2 CPU cores).
DEFAULT_TIMEOUT_S = 180.0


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
        feasibility: the verdict when the validator rejected the plan as infeasible.
    """

    ok: bool
    plan: PhasePlan | None
    repairs: tuple[Repair, ...]
    failure: str | None
    elapsed_s: float
    model_id: str
    feasibility: Feasibility | None = None


def call_planner(planner: Planner, context: PlanContext, *, validate: bool | str,
                 timeout_s: float, check_feasibility: bool = True) -> PlanCall:
    """Call ``planner`` once through parse -> schema -> validator; never raises for a
    failed call (see the module docstring)."""
    t0 = time.perf_counter()
    try:
        proposal = propose(planner, context, validate=validate, check_feasibility=check_feasibility)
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
        err = proposal.outcome.error if proposal.outcome is not None else None
        feas = err.feasibility if isinstance(err, InfeasibleTaskError) else None
        return PlanCall(False, None, (), proposal.failure or "no plan", elapsed, model_id, feas)
    return PlanCall(True, proposal.plan, proposal.repairs, None, elapsed, model_id)
