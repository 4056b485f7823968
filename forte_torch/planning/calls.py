"""Guarded planner calls: a call in the loop never raises for a model failure, and never
outlives its deadline.

An exception inside the planner, a call that ran past ``timeout_s``, garbage text or a
schema violation all become a :class:`PlanCall` with ``ok = False`` and a reason, and the
caller keeps its plan. Only a missing optional dependency (a broken install) propagates.

Every call runs in a worker, a thread or a process:

* a daemon thread (:class:`PendingCall`, what :func:`start_call` does with a planner
  object). The caller waits for it at most until the wall-clock deadline ``timeout_s``;
  past it the call is *abandoned*: its result, should one ever come, is discarded. Python
  cannot kill a thread: an abandoned call keeps running (and competing for the CPU), and a
  planner that holds the GIL keeps the caller from even noticing its deadline. Fit for
  planners that cannot hang (scripted, cache, file); the transformers planner also stops its
  own generation at ``timeout_s``.
* a worker process (:class:`~forte_torch.planning.worker.ProcessCall`, what
  :func:`start_call` does with a :class:`~forte_torch.planning.worker.PlannerWorker`): the
  call is killed at its deadline, whatever it does, and nothing of it keeps running. The
  default for model planners in an episode (``PlannerConfig.isolation``).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from forte_torch.exceptions import MissingDependencyError
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.results import Planner, propose
from forte_torch.planning.schema import PhasePlan
from forte_torch.planning.validators import Feasibility, InfeasibleTaskError, Repair

__all__ = ["DEFAULT_TIMEOUT_S", "PendingCall", "PlanCall", "call_planner", "start_call"]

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
        proposed: the plan as the planner wrote it (schema-checked, before any repair);
            revision prompts show this one, never the validated plan (whose bands derive
            from the declared stiffness).
    """

    ok: bool
    plan: PhasePlan | None
    repairs: tuple[Repair, ...]
    failure: str | None
    elapsed_s: float
    model_id: str
    feasibility: Feasibility | None = None
    proposed: PhasePlan | None = None


def _call_now(planner: Planner, context: PlanContext, *, validate: bool | str,
              timeout_s: float, check_feasibility: bool = True) -> PlanCall:
    """The call itself, in the calling thread."""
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
    proposed = proposal.outcome.schema_plan if proposal.outcome is not None else None
    if not proposal.ok:
        err = proposal.outcome.error if proposal.outcome is not None else None
        feas = err.feasibility if isinstance(err, InfeasibleTaskError) else None
        return PlanCall(False, None, (), proposal.failure or "no plan", elapsed, model_id, feas,
                        proposed)
    return PlanCall(True, proposal.plan, proposal.repairs, None, elapsed, model_id, None, proposed)


class PendingCall:
    """One planner call running in a daemon worker thread, with a wall-clock deadline.

    ``done()`` polls; ``result(wait=True)`` waits for the answer, at most until the deadline
    (``timeout_s`` after the call started), and returns a failed :class:`PlanCall` when the
    deadline passed first: the worker is abandoned and whatever it returns later is dropped.
    A :class:`MissingDependencyError` raised in the worker is re-raised by ``result``.
    """

    def __init__(self, planner: Planner, context: PlanContext, *, validate: bool | str,
                 timeout_s: float, check_feasibility: bool = True) -> None:
        self.context = context
        self.timeout_s = float(timeout_s)
        self.started = time.perf_counter()
        self._model_id = str(getattr(planner, "name", "unknown"))
        self._answer: PlanCall | None = None
        self._raised: BaseException | None = None
        self._finished = threading.Event()
        self._abandoned: PlanCall | None = None

        def work() -> None:
            try:
                self._answer = _call_now(planner, context, validate=validate, timeout_s=timeout_s,
                                         check_feasibility=check_feasibility)
            except BaseException as exc:  # MissingDependencyError: re-raised in the caller
                self._raised = exc
            finally:
                self._finished.set()

        self._thread = threading.Thread(target=work, name="forte-planner-call", daemon=True)
        self._thread.start()

    def done(self) -> bool:
        """Whether an answer (or the deadline) is in: ``result(wait=False)`` is final."""
        return self._finished.is_set() or self._abandoned is not None or \
            time.perf_counter() - self.started >= self.timeout_s

    def result(self, *, wait: bool = True) -> PlanCall | None:
        """The call's outcome; None when ``wait=False`` and it is still running in time."""
        if self._abandoned is not None:
            return self._abandoned
        remaining = self.timeout_s - (time.perf_counter() - self.started)
        if not self._finished.is_set() and wait and remaining > 0:
            self._finished.wait(remaining)
        if self._finished.is_set():
            if self._raised is not None:
                raise self._raised
            assert self._answer is not None
            return self._answer
        if time.perf_counter() - self.started < self.timeout_s:
            return None
        elapsed = time.perf_counter() - self.started
        self._abandoned = PlanCall(
            False, None, (), f"PlannerTimeoutError: no answer within the {self.timeout_s:g} s "
            f"deadline ({elapsed:.2f} s); the call was abandoned", elapsed, self._model_id)
        return self._abandoned


def start_call(planner: Any, context: PlanContext, *, validate: bool | str,
               timeout_s: float, check_feasibility: bool = True) -> Any:
    """Start one guarded call in a worker; poll or wait on the returned :class:`PendingCall`
    (a thread; a :class:`~forte_torch.planning.worker.ProcessCall` when ``planner`` is a
    :class:`~forte_torch.planning.worker.PlannerWorker`, whose process holds the planner:
    any planner object that starts its own calls, through a ``start_call`` method)."""
    own = getattr(planner, "start_call", None)
    if callable(own):
        return own(context, validate=validate, timeout_s=timeout_s,
                                  check_feasibility=check_feasibility)
    return PendingCall(planner, context, validate=validate, timeout_s=timeout_s,
                       check_feasibility=check_feasibility)


def call_planner(planner: Any, context: PlanContext, *, validate: bool | str,
                 timeout_s: float, check_feasibility: bool = True) -> PlanCall:
    """Call ``planner`` once through parse -> schema -> validator and wait for the answer,
    at most ``timeout_s`` of wall time; never raises for a failed or hung call (see the
    module docstring)."""
    pending = start_call(planner, context, validate=validate, timeout_s=timeout_s,
                         check_feasibility=check_feasibility)
    out = pending.result(wait=True)
    assert out is not None
    return out
