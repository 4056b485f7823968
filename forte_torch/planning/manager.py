"""The plan manager: the planner, the validator, the semantic monitor and the revision policy,
as one stage of the loop.

    manager = PlanManager(planner, facts, checks=PlanChecks("full"), monitor=MonitorConfig())
    first = manager.start()                       # PlanAttempt: the first plan (or why not)
    result = manager.observe(metrics)             # phase switching and monitor events
    record, new_plan = manager.revise(result, metrics, eigenvalues=eig, recent=recent)

A due revision goes to the model while its budget lasts (accepted plans are validated), then
to the bounded rule edit (re-validated). Nothing here raises for a failed model call: it is
counted, logged in the returned record, and the plan in force stays.

Revisions are asynchronous. The model call runs in a worker with a wall-clock deadline
(:class:`~forte_torch.planning.calls.PendingCall`, a thread, or with ``isolation="process"``
a :class:`~forte_torch.planning.worker.PlannerWorker`, a process killed at the deadline:
the default for model planners named by a :class:`~forte_torch.planning.PlannerConfig`);
with ``latency_s = 0`` the manager
waits for it within the step that asked (the paper's synchronous loop, reproducible), with
``latency_s > 0`` the loop keeps executing the plan in force and the revision lands
``latency_s`` simulated seconds after it was asked for (``revise(..., now_s=...)``), as a
model call of that length would on a robot. A call still running at its landing time is
waited for until its deadline, then abandoned (a thread) or killed (a process) and counted as
a failure and a ``planner_timeout``: a hung planner never blocks the loop for longer than
``timeout_s`` (in a thread, unless it holds the GIL). :meth:`close` (the end of an episode)
shuts the manager's worker process down. While a model revision is in flight, a due
revision is made by the bounded rule edit instead (recorded with ``model_in_flight: true``):
the robot keeps its quick fixes while the model thinks.

Revision prompts show the plan in force *as the planner proposed it* (before the validator's
repairs), never the validated plan, whose bands derive from the declared stiffness; with
``reveal_validated_plan=True`` (an explicit opt-in) they show the validated plan instead.
"""

from __future__ import annotations

import atexit
import dataclasses
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from forte_torch.exceptions import ConfigError, ForteError
from forte_torch.planning.calls import DEFAULT_TIMEOUT_S, PendingCall, start_call
from forte_torch.planning.factory import PlannerConfig, make_planner
from forte_torch.planning.monitor import (
    Metrics,
    MonitorConfig,
    MonitorStepResult,
    RevisionDecision,
    RevisionMode,
    SemanticMonitor,
)
from forte_torch.planning.outcome import PlanAttempt
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.results import Planner
from forte_torch.planning.schema import Phase, PhasePlan
from forte_torch.planning.validators import PlanChecks, validate_plan
from forte_torch.planning.worker import PlannerWorker, ProcessCall, resolve_isolation
from forte_torch.types import SceneFacts

log = logging.getLogger(__name__)

__all__ = ["MAX_WARM_WORKERS", "PlanManager", "close_warm_workers", "warm_worker_count"]


class PlanManager:
    """Owns the plan in force and everything that may change it.

    Args:
        planner: any :class:`~forte_torch.planning.Planner` (where its calls run: ``isolation``), a
            :class:`~forte_torch.planning.PlannerConfig` (built where its calls run) or a
            :class:`~forte_torch.planning.worker.PlannerWorker` (shared: the caller closes it).
        facts: the scene's facts (the validator reads them; the prompt reads what it may).
        checks: what a plan is checked against after the schema (a
            :class:`~forte_torch.planning.validators.PlanChecks`: the validator's rule set,
            ``full``, ``paper`` or none, and whether an infeasible contact mode is rejected;
            or the shorthands True, False or a rule-set name).
        timeout_s: a planner call that takes longer is discarded and counted as a failure
            (None: the config's ``timeout_s``, else :data:`~forte_torch.planning.calls.DEFAULT_TIMEOUT_S`).
        n_phases: phases asked of the model.
        revision_mode: ``monitor`` (model, then rule edits), ``rule_only`` or ``off``.
        monitor: the monitor's thresholds, watchers and revision budget.
        latency_s: simulated seconds between asking for a model revision and its arrival
            (0: within the same step); needs ``now_s`` in :meth:`revise`.
        reveal_validated_plan: revision prompts show the validated plan (whose bands derive
            from k) instead of the planner's own proposal. Off by default.
        image_fn: called with no arguments for each planner call; its return value (a rendered
            scene, for vision-language planners) becomes ``PlanContext.image``.
        isolation: ``auto``, ``thread`` or ``process``
            (:func:`~forte_torch.planning.worker.resolve_isolation`: ``auto`` is a process for
            a config of a model or ``py:`` planner and for a planner object other than the
            built-ins that cannot hang, a thread for those). A process stops a call that
            hangs or holds the GIL at its deadline; a thread stops only Python code (a
            planner object that cannot be pickled gets one, with a WARNING).

    ``with PlanManager(...) as manager:`` calls :meth:`close` at the end.
    """

    def __init__(self, planner: Planner | PlannerConfig | PlannerWorker, facts: SceneFacts, *,
                 checks: PlanChecks | bool | str = True, timeout_s: float | None = None, n_phases: int = 3,
                 revision_mode: str = "monitor", monitor: MonitorConfig | None = None,
                 latency_s: float = 0.0,
                 reveal_validated_plan: bool = False,
                 image_fn: Callable[[], Any] | None = None, isolation: str = "auto") -> None:
        if revision_mode not in ("monitor", "rule_only", "off"):
            raise ConfigError(f"revision_mode must be monitor, rule_only or off, got {revision_mode!r}")
        if not (latency_s >= 0 and latency_s < float("inf")):
            raise ConfigError(f"latency_s must be a finite number >= 0 [s], got {latency_s!r}")
        if timeout_s is None:
            timeout_s = planner.timeout_s if isinstance(planner, PlannerConfig) else DEFAULT_TIMEOUT_S
        #: ``thread`` or ``process``: where the calls run
        self.isolation = resolve_isolation(planner, isolation)
        self.planner = planner
        #: the worker process that runs the calls (None: a thread per call)
        self.worker: PlannerWorker | None = None
        self._owns_worker = False
        self._leased: PlannerConfig | None = None
        if isinstance(planner, PlannerWorker):
            self.worker = planner
        elif self.isolation == "process" and isinstance(planner, PlannerConfig) \
                and planner.is_model and planner.keep_warm:
            self.worker, self._leased = _lease(planner), planner
        elif self.isolation == "process":
            self.worker, self._owns_worker = PlannerWorker(planner), True
        self._callee: Any = (_Leased(self.worker, planner) if self._leased is not None
                             else self.worker if self.worker is not None
                             else make_planner(planner) if isinstance(planner, PlannerConfig)
                             else planner)
        self.facts = facts
        self.checks = PlanChecks.of(checks)
        self.timeout_s = float(timeout_s)
        self.n_phases = n_phases
        self.revision_mode = revision_mode
        self.monitor_config = monitor or MonitorConfig()
        self.monitor: SemanticMonitor | None = None
        self.planner_calls = 0
        self.revisions_model = 0
        self.revisions_rule = 0
        self.failures = 0
        self.timeouts = 0
        self.planner_s = 0.0
        self.latency_s = float(latency_s)
        self.reveal_validated_plan = bool(reveal_validated_plan)
        self.image_fn = image_fn
        #: the plan in force as the planner wrote it (None for a rule-edited scripted plan)
        self.proposed_plan: PhasePlan | None = None
        self._pending: tuple[PendingCall | ProcessCall, float, dict[str, Any]] | None = None
        self.revision_delays_s: list[float] = []
        self.not_landed = 0
        #: a cache planner without a model behind it: revisions are never cached, so a due
        #: model revision is a miss that falls to the rule edit (counted as
        #: ``revision_cache_miss``), not a planner failure
        self.replays_only = _replays_only(planner)
        self.cache_misses = 0
        if self.replays_only:
            _check_coverage(self._callee, facts)

    # ---- state
    @property
    def plan(self) -> PhasePlan:
        return self._monitor.plan

    @property
    def phase_index(self) -> int:
        return self._monitor.state.phase_index

    @property
    def phase(self) -> Phase:
        return self._monitor.phase

    @property
    def _monitor(self) -> SemanticMonitor:
        if self.monitor is None:
            raise ConfigError("PlanManager has no plan yet: call start() first")
        return self.monitor

    def _context(self, **kw: Any) -> PlanContext:
        image = self.image_fn() if self.image_fn is not None else None
        return PlanContext(facts=self.facts, n_phases=self.n_phases, image=image, **kw)

    @property
    def needs_image(self) -> bool:
        """Whether the planner reads ``PlanContext.image`` (a vision-language model; for a
        worker, answered once its planner is built, which raises a build error here)."""
        return bool(getattr(self._callee, "needs_image", False))

    def _start(self, context: PlanContext) -> PendingCall | ProcessCall:
        self.planner_calls += 1
        return start_call(self._callee, context, checks=self.checks, timeout_s=self.timeout_s)

    def _finish(self, pending: PendingCall | ProcessCall) -> PlanAttempt:
        t0 = time.perf_counter()
        try:
            call = pending.result(wait=True)
        except BaseException:  # Ctrl-C while waiting: the call must not outlive the wait
            if isinstance(pending, ProcessCall):
                pending.cancel()  # its worker is shut down, never given back warm
            else:
                pending.abandon()
            raise
        assert call is not None
        self.planner_s += time.perf_counter() - t0
        if not call.ok:
            self.failures += 1
            if (call.failure or "").startswith("PlannerTimeoutError"):
                self.timeouts += 1
        return call

    # ---- the first plan
    def start(self) -> PlanAttempt:
        """Ask for the first plan (waited for, within the deadline); on success the monitor
        starts on it."""
        call = self._finish(self._start(self._context()))
        if call.ok:
            assert call.plan is not None
            self.monitor = SemanticMonitor(call.plan, self.monitor_config)
            self.proposed_plan = call.proposed
        return call

    @property
    def in_flight(self) -> bool:
        """Whether a model revision has been asked for and has not landed yet."""
        return self._pending is not None

    def close(self) -> None:
        """Drop a revision still in flight (the episode ended before it landed); counted as
        ``revision_not_landed``, not as a planner failure. Shuts down the worker process the
        manager started, or gives a model planner's warm worker back for the next episode
        (``PlannerConfig.keep_warm``; a shared :class:`PlannerWorker` stays up; a call of
        either still in flight is cancelled). Idempotent; a later call starts a fresh worker."""
        if self._pending is not None:
            pending = self._pending[0]
            self._pending = None
            self.not_landed += 1
            if isinstance(pending, ProcessCall) and not self._owns_worker:
                pending.cancel()
            elif isinstance(pending, PendingCall):
                pending.abandon()  # its thread is stopped where Python can stop it
        if self.worker is not None and self._owns_worker:
            self.worker.close()
        if self._leased is not None and self.worker is not None:
            _give_back(self._leased, self.worker)
            self.worker = None

    def __enter__(self) -> PlanManager:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # ---- every step
    def observe(self, metrics: Metrics) -> MonitorStepResult:
        """One monitor step: phase switching, events, and whether a revision is due."""
        return self._monitor.step(metrics)

    def hold(self, step: int) -> MonitorStepResult:
        """The monitor result of a step without a valid reading: nothing fires, no phase
        change, no revision (a NaN reading never reaches the monitor)."""
        mon = self._monitor
        return MonitorStepResult(step=step, phase_index=mon.state.phase_index,
                                 phase_name=mon.phase.name, advanced=False, events=(),
                                 in_band=False, revision=RevisionDecision(due=False))

    def revise(self, result: MonitorStepResult, metrics: Metrics, *,
               eigenvalues: Sequence[float] = (), recent: Sequence[Mapping[str, Any]] = (),
               now_s: float = 0.0) -> tuple[dict[str, Any] | None, PhasePlan | None]:
        """Make the revision ``result`` asks for, if any, and land one in flight whose time
        has come.

        Returns ``(record, accepted)``: the log record of the revision (None when none was
        due or landed) and the model's new plan when one was accepted (None otherwise; a
        rule edit changes the band of the plan in force). ``now_s``: the simulated time of
        this step [s] (only read when ``latency_s > 0``).
        """
        in_flight = self._pending is not None
        if in_flight:
            landed = self._land(now_s)
            if landed is not None:
                return landed
        if not result.revision.due or self.revision_mode == "off":
            return None, None
        mode = RevisionMode.RULE if self.revision_mode == "rule_only" else result.revision.mode
        if in_flight and mode is RevisionMode.MODEL:
            mode = RevisionMode.RULE  # the model is busy: the bounded rule edit acts meanwhile
        cache_miss = mode is RevisionMode.MODEL and self.replays_only
        if cache_miss:  # no cache holds a revision: the rule edit answers it
            mode = RevisionMode.RULE
            self.cache_misses += 1
            # the monitor counts it as a model call that gave no plan (after max_failures of
            # them its revisions are the rule edit's alone), as a failed call would be
            self._monitor.record_failure("cache miss: a plan cache holds no revision")
        record: dict[str, Any] = {"reasons": list(result.revision.reasons),
                                  "mode": mode.value if mode else None}
        if in_flight:
            record["model_in_flight"] = True
        if cache_miss:
            record["cache_miss"] = True
        mon = self._monitor
        if mode is RevisionMode.MODEL:
            ctx = self._context(current_plan=mon.plan, phase_index=mon.state.phase_index,
                                proposed_plan=None if self.reveal_validated_plan else self.proposed_plan,
                                reveal_validated_plan=self.reveal_validated_plan,
                                events=tuple(result.revision.reasons), recent_metrics=tuple(recent),
                                eigenvalues=tuple(float(e) for e in eigenvalues))
            self._pending = (self._start(ctx), float(now_s), record)
            if self.latency_s > 0:
                record.update(outcome="asked", lands_at_s=round(float(now_s) + self.latency_s, 6))
                return dict(record), None
            landed = self._land(now_s)
            assert landed is not None
            return landed
        elif mode is RevisionMode.RULE:
            before = (mon.plan, mon.state)
            try:
                repairs = mon.apply_rule_edit(result, metrics.force_n)
                if repairs and self.checks.validates:
                    mon.plan = validate_plan(mon.plan, self.facts, self.checks).plan
            except (ForteError, ValueError) as exc:  # a rule edit never ends the episode
                mon.plan, mon.state = before
                record.update(outcome="rule_edit_failed", failure=f"{type(exc).__name__}: {exc}")
                return record, None
            if repairs:
                self.revisions_rule += 1
            record.update(outcome="rule_edit" if repairs else "no_change",
                          repairs=[r.to_dict() for r in repairs])
        return record, None

    def _land(self, now_s: float) -> tuple[dict[str, Any], PhasePlan | None] | None:
        """Land the revision in flight if its simulated arrival time has come (waiting for
        the worker within its deadline): ``(record, accepted plan or None)``; None if it is
        not due yet."""
        assert self._pending is not None
        pending, asked_s, record = self._pending
        if self.latency_s > 0 and float(now_s) + 1e-9 < asked_s + self.latency_s:
            return None
        self._pending = None
        call = self._finish(pending)
        mon = self._monitor
        record = dict(record)
        if self.latency_s > 0:
            record["asked_at_s"] = round(asked_s, 6)
            self.revision_delays_s.append(float(now_s) - asked_s)
        if call.ok:
            assert call.plan is not None
            mon.accept_revision(call.plan, call.repairs)
            self.proposed_plan = call.proposed
            self.revisions_model += 1
            record.update(outcome="accepted", repairs=[r.to_dict() for r in call.repairs],
                          resume_phase=mon.phase.name)
            return record, call.plan
        mon.record_failure(call.failure or "failed")
        record.update(outcome="failed", failure=call.failure)
        return record, None

    def counts(self) -> Counter[str]:
        """Planner failures (of them, ``planner_timeout``: calls past their deadline) and
        revisions still in flight at the end, for the episode's event counts."""
        out: Counter[str] = Counter()
        if self.failures:
            out["planner_failure"] = self.failures
        if self.timeouts:
            out["planner_timeout"] = self.timeouts
        if self.not_landed:
            out["revision_not_landed"] = self.not_landed
        if self.cache_misses:
            out["revision_cache_miss"] = self.cache_misses
        return out


def _check_coverage(planner: Any, facts: SceneFacts) -> None:
    """Refuse, before anything runs, a cache planner with no entry of the scene at all (a
    one-line :class:`ConfigError` naming the scenes that have plans and how to make one)."""
    from forte_torch.planning.cache import CachedPlanner

    if not isinstance(planner, CachedPlanner):
        return
    have = planner.scenes()
    if facts.scene not in have:
        listed = ", ".join(f"{k} ({n})" for k, n in have.items()) or "none"
        raise ConfigError(
            f"the plan cache {str(planner.directory)!r} holds no plan for scene {facts.scene!r} that "
            f"this planner replays (model {planner.model_id or 'any'}, prompt style "
            f"{planner.prompt_style or 'any'}); scenes with plans: {listed}; make one with "
            f"`forte plan --task {facts.scene} --planner smollm2 --out {planner.directory}`")


def _replays_only(planner: Any) -> bool:
    """Whether ``planner`` replays a plan cache with no model behind it."""
    from forte_torch.planning.cache import CachedPlanner

    if isinstance(planner, PlannerConfig):
        return planner.name == "cache"
    return isinstance(planner, CachedPlanner) and planner.fallback is None


# --------------------------------------------------------------------------- warm workers

#: Idle planner workers of this process, by their planner's settings without the seed: a
#: model planner's worker (and the model it loaded) outlives its episode and is lent to the
#: next one (``PlannerConfig.keep_warm``).
_IDLE: dict[PlannerConfig, list[PlannerWorker]] = {}
#: the idle workers of :data:`_IDLE`, least recently given back first
_ORDER: list[PlannerWorker] = []
_IDLE_LOCK = threading.Lock()
#: Most idle warm workers a process keeps (each holds a loaded model: SmolLM2-135M is about
#: 0.5 GB); the least recently used one is closed first.
MAX_WARM_WORKERS = 2


def _warm_key(cfg: PlannerConfig) -> PlannerConfig:
    return dataclasses.replace(cfg, seed=None)


def _lease(cfg: PlannerConfig) -> PlannerWorker:
    """An idle warm worker for ``cfg``'s model, or a new one (started now)."""
    stale = []
    found = None
    with _IDLE_LOCK:
        idle = _IDLE.get(_warm_key(cfg), [])
        while idle and found is None:
            worker = idle.pop()
            if worker.alive and not worker.busy:
                found = worker
            else:
                stale.append(worker)
        if not idle:
            _IDLE.pop(_warm_key(cfg), None)
        _ORDER[:] = [w for w in _ORDER if w is not found and w not in stale]
    for worker in stale:
        worker.close()
    return found if found is not None else PlannerWorker(_warm_key(cfg))


def _give_back(cfg: PlannerConfig, worker: PlannerWorker) -> None:
    """Keep a leased worker for the next episode. One that died, or whose call is still in
    flight (an episode interrupted while it waited), is closed instead; past
    :data:`MAX_WARM_WORKERS` idle workers the least recently used ones are closed."""
    if not worker.alive or worker.busy:
        worker.close()
        return
    evicted = []
    with _IDLE_LOCK:
        _IDLE.setdefault(_warm_key(cfg), []).append(worker)
        _ORDER[:] = [w for w in _ORDER if w is not worker] + [worker]
        while len(_ORDER) > MAX_WARM_WORKERS:
            oldest = _ORDER.pop(0)
            for key, ws in list(_IDLE.items()):
                if oldest in ws:
                    ws.remove(oldest)
                    if not ws:
                        del _IDLE[key]
            evicted.append(oldest)
    for w in evicted:
        log.info("planner %r: closing the least recently used warm worker (%d kept at most)",
                 w.name, MAX_WARM_WORKERS)
        w.close()


def warm_worker_count() -> int:
    """How many idle warm planner workers this process keeps."""
    with _IDLE_LOCK:
        return sum(len(v) for v in _IDLE.values())


def close_warm_workers() -> None:
    """Shut down every idle warm planner worker of this process (also done at exit)."""
    with _IDLE_LOCK:
        workers = [w for v in _IDLE.values() for w in v]
        _IDLE.clear()
        _ORDER.clear()
    for w in workers:
        w.close()


atexit.register(close_warm_workers)


class _Leased:
    """A leased warm worker answering with one episode's planner settings (its seed)."""

    def __init__(self, worker: PlannerWorker, config: PlannerConfig) -> None:
        self.worker, self.config = worker, config

    @property
    def needs_image(self) -> bool:
        return self.worker.needs_image

    def start_call(self, context: PlanContext, *, checks: PlanChecks, timeout_s: float) -> ProcessCall:
        return self.worker.start_call(context, checks=checks, timeout_s=timeout_s,
                                      config=self.config)
