"""Guarded planner calls: a call in the loop never raises for a model failure, and never
outlives its deadline.

An exception inside the planner, a call that ran past ``timeout_s``, garbage text or a
schema violation all become a :class:`~forte_torch.planning.outcome.PlanAttempt` with
``ok = False`` and a reason, and the
caller keeps its plan. Only a missing optional dependency (a broken install) propagates.

Every call runs in a worker, a thread or a process:

* a daemon thread (:class:`PendingCall`, what :func:`start_call` does with a planner
  object). The caller waits for it at most until the wall-clock deadline ``timeout_s``;
  past it the call is *abandoned*: its result, should one ever come, is discarded, and
  :class:`CallAbandoned` is raised inside the thread (``PyThreadState_SetAsyncExc``), which
  ends a call that runs Python code at its next bytecode. That is all a thread allows: a
  call blocked in a sleep or a system call ends when that returns, and a call inside one
  long C function that holds the GIL (a regular expression that backtracks, a tokenizer)
  runs to the end of it and keeps the caller from even noticing its deadline meanwhile. So
  the thread is the default only for the planners that cannot hang (scripted, cache, file;
  the transformers planner also stops its own generation at ``timeout_s``), and any other
  planner object runs in a worker process where it can be pickled
  (:func:`~forte_torch.planning.worker.resolve_isolation`).
* a worker process (:class:`~forte_torch.planning.worker.ProcessCall`, what
  :func:`start_call` does with a :class:`~forte_torch.planning.worker.PlannerWorker`): the
  call is killed at its deadline, whatever it does, and nothing of it keeps running. The
  default for model planners in an episode (``PlannerConfig.isolation``).
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import threading
import time
from typing import Any

from forte_torch.exceptions import MissingDependencyError
from forte_torch.planning.outcome import PlanAttempt
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.results import Planner, propose
from forte_torch.planning.validators import PlanChecks

__all__ = ["DEFAULT_TIMEOUT_S", "CallAbandoned", "PendingCall", "call_planner", "start_call"]

log = logging.getLogger(__name__)

#: Wall-clock limit of one planner call [s] (SmolLM2 took 65-105 s a plan on 2 CPU cores).
DEFAULT_TIMEOUT_S = 180.0


def _call_now(planner: Planner, context: PlanContext, *, checks: PlanChecks, timeout_s: float) -> PlanAttempt:
    """The call itself, in the calling thread: a portable :class:`PlanAttempt` (its reason
    in words, its verdict kept; no exception object or raw output, so it crosses a process
    boundary)."""
    t0 = time.perf_counter()
    name = str(getattr(planner, "name", "unknown"))
    try:
        attempt = propose(planner, context, checks=checks)
    except MissingDependencyError:
        raise
    except Exception as exc:  # a planner that raises is a recorded failure, never a crash
        return PlanAttempt.failed(f"planner raised {type(exc).__name__}: {exc}",
                                  elapsed_s=time.perf_counter() - t0, model_id=name)
    elapsed = time.perf_counter() - t0
    model_id = attempt.model_id or name
    if elapsed > timeout_s:
        return PlanAttempt.failed(f"PlannerTimeoutError: the call took {elapsed:.2f} s > timeout {timeout_s:g} s; "
                                  "its plan is discarded", elapsed_s=elapsed, model_id=model_id)
    return dataclasses.replace(attempt.portable(), elapsed_s=elapsed, model_id=model_id)


class CallAbandoned(BaseException):
    """Raised inside the thread of a planner call that was abandoned (its deadline passed, or
    its episode ended), to stop it; a :class:`BaseException`, so that a planner's ``except
    Exception`` does not swallow it."""


def _raise_in(thread: threading.Thread) -> bool:
    """Ask ``thread`` to raise :class:`CallAbandoned` at its next bytecode; whether it was
    asked (False: it has ended)."""
    ident = thread.ident
    if ident is None or not thread.is_alive():
        return False
    set_exc = ctypes.pythonapi.PyThreadState_SetAsyncExc
    n = set_exc(ctypes.c_ulong(ident), ctypes.py_object(CallAbandoned))
    if n > 1:  # pragma: no cover - never more than one thread has one ident
        set_exc(ctypes.c_ulong(ident), None)
        return False
    return n == 1


class PendingCall:
    """One planner call running in a daemon worker thread, with a wall-clock deadline.

    ``done()`` polls; ``result(wait=True)`` waits for the answer, at most until the deadline
    (``timeout_s`` after the call started), and returns a failed :class:`PlanAttempt` when the
    deadline passed first: the worker is abandoned and whatever it returns later is dropped.
    A :class:`MissingDependencyError` raised in the worker is re-raised by ``result``.
    """

    def __init__(self, planner: Planner, context: PlanContext, *, checks: PlanChecks,
                 timeout_s: float) -> None:
        self.context = context
        self.timeout_s = float(timeout_s)
        self.started = time.perf_counter()
        self._model_id = str(getattr(planner, "name", "unknown"))
        self._answer: PlanAttempt | None = None
        self._raised: BaseException | None = None
        self._finished = threading.Event()
        self._abandoned: PlanAttempt | None = None

        def work() -> None:
            try:
                try:
                    self._answer = _call_now(planner, context, checks=checks, timeout_s=timeout_s)
                except CallAbandoned:
                    pass  # stopped: nobody waits for this answer any more
                except BaseException as exc:  # MissingDependencyError: re-raised in the caller
                    self._raised = exc
                finally:
                    self._finished.set()
            except CallAbandoned:  # it landed in the finally clause: the call had ended anyway
                pass

        self._thread = threading.Thread(target=work, name="forte-planner-call", daemon=True)
        self._thread.start()

    def done(self) -> bool:
        """Whether an answer (or the deadline) is in: ``result(wait=False)`` is final."""
        return self._finished.is_set() or self._abandoned is not None or \
            time.perf_counter() - self.started >= self.timeout_s

    def result(self, *, wait: bool = True) -> PlanAttempt | None:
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
        self._abandoned = PlanAttempt.failed(
            f"PlannerTimeoutError: no answer within the {self.timeout_s:g} s deadline ({elapsed:.2f} s); "
            "the call was abandoned and its thread told to stop", elapsed_s=elapsed,
            model_id=self._model_id)
        self._stop()
        return self._abandoned

    def abandon(self) -> None:
        """Give the call up now (its episode ended, or the caller was interrupted): a later
        :meth:`result` reads as a failure, and the thread is told to stop."""
        if self._finished.is_set() or self._abandoned is not None:
            return
        elapsed = time.perf_counter() - self.started
        self._abandoned = PlanAttempt.failed("PlannerError: the call was abandoned before it "
                                             "answered", elapsed_s=elapsed, model_id=self._model_id)
        self._stop()

    def _stop(self) -> None:
        if not self._finished.is_set() and _raise_in(self._thread):
            log.warning("planner %r: abandoned its call in a thread; told the thread to stop (a "
                        "call inside one long C function runs to its end first)", self._model_id)


def start_call(planner: Any, context: PlanContext, *, checks: PlanChecks | bool | str = True,
               timeout_s: float) -> Any:
    """Start one guarded call in a worker; poll or wait on the returned :class:`PendingCall`
    (a thread; a :class:`~forte_torch.planning.worker.ProcessCall` when ``planner`` is a
    :class:`~forte_torch.planning.worker.PlannerWorker`, whose process holds the planner:
    any planner object that starts its own calls, through a ``start_call`` method).
    ``checks``: :class:`~forte_torch.planning.validators.PlanChecks` or its shorthands."""
    ch = PlanChecks.of(checks)
    own = getattr(planner, "start_call", None)
    if callable(own):
        return own(context, checks=ch, timeout_s=timeout_s)
    return PendingCall(planner, context, checks=ch, timeout_s=timeout_s)


def call_planner(planner: Any, context: PlanContext, *, checks: PlanChecks | bool | str = True,
                 timeout_s: float) -> PlanAttempt:
    """Call ``planner`` once through parse -> schema -> validator and wait for the answer,
    at most ``timeout_s`` of wall time; never raises for a failed or hung call (see the
    module docstring)."""
    pending = start_call(planner, context, checks=checks, timeout_s=timeout_s)
    out = pending.result(wait=True)
    assert out is not None
    return out
