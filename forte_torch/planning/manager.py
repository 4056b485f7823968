"""The plan manager: the planner, the validator, the semantic monitor and the revision policy,
as one stage of the loop.

    manager = PlanManager(planner, facts, validate="full", monitor=MonitorConfig())
    first = manager.start()                       # PlanCall: the first plan (or why not)
    result = manager.observe(metrics)             # phase switching and monitor events
    record, new_plan = manager.revise(result, metrics, eigenvalues=eig, recent=recent)

A due revision goes to the model while its budget lasts (accepted plans are validated), then
to the bounded rule edit (re-validated). Nothing here raises for a failed model call: it is
counted, logged in the returned record, and the plan in force stays.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from forte_torch.exceptions import ConfigError, ForteError
from forte_torch.planning.calls import DEFAULT_TIMEOUT_S, PlanCall, call_planner
from forte_torch.planning.monitor import (
    Metrics,
    MonitorConfig,
    MonitorStepResult,
    RevisionDecision,
    RevisionMode,
    SemanticMonitor,
)
from forte_torch.planning.prompts import PlanContext
from forte_torch.planning.results import Planner
from forte_torch.planning.schema import Phase, PhasePlan
from forte_torch.planning.validators import validate_plan
from forte_torch.types import SceneFacts

__all__ = ["PlanManager"]


class PlanManager:
    """Owns the plan in force and everything that may change it.

    Args:
        planner: any :class:`~forte_torch.planning.Planner`.
        facts: the scene's facts (the validator reads them; the prompt reads what it may).
        validate: ``"full"`` or ``"paper"`` (the validator's rule set) or False (no validator).
        timeout_s: a planner call that takes longer is discarded and counted as a failure.
        n_phases: phases asked of the model.
        revision_mode: ``monitor`` (model, then rule edits), ``rule_only`` or ``off``.
        monitor: the monitor's thresholds, watchers and revision budget.
        check_feasibility: reject plans whose contact mode the robot cannot supply (False:
            forced runs).
        image_fn: called for each planner call's ``PlanContext.image`` (the rendered scene,
            for vision-language planners); None: no image.
    """

    def __init__(self, planner: Planner, facts: SceneFacts, *, validate: bool | str = "full",
                 timeout_s: float = DEFAULT_TIMEOUT_S, n_phases: int = 3, revision_mode: str = "monitor",
                 monitor: MonitorConfig | None = None, check_feasibility: bool = True,
                 image_fn: Callable[[], Any] | None = None) -> None:
        if revision_mode not in ("monitor", "rule_only", "off"):
            raise ConfigError(f"revision_mode must be monitor, rule_only or off, got {revision_mode!r}")
        self.planner = planner
        self.facts = facts
        self.validate = validate
        self.check_feasibility = check_feasibility
        self.image_fn = image_fn
        self.timeout_s = timeout_s
        self.n_phases = n_phases
        self.revision_mode = revision_mode
        self.monitor_config = monitor or MonitorConfig()
        self.monitor: SemanticMonitor | None = None
        self.planner_calls = 0
        self.revisions_model = 0
        self.revisions_rule = 0
        self.failures = 0
        self.planner_s = 0.0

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

    def _call(self, context: PlanContext) -> PlanCall:
        t0 = time.perf_counter()
        call = call_planner(self.planner, context, validate=self.validate, timeout_s=self.timeout_s,
                            check_feasibility=self.check_feasibility)
        self.planner_s += time.perf_counter() - t0
        self.planner_calls += 1
        if not call.ok:
            self.failures += 1
        return call

    # ---- the first plan
    def start(self) -> PlanCall:
        """Ask for the first plan; on success the monitor starts on it."""
        call = self._call(PlanContext(facts=self.facts, n_phases=self.n_phases,
                                      image=self.image_fn() if self.image_fn else None))
        if call.ok:
            assert call.plan is not None
            self.monitor = SemanticMonitor(call.plan, self.monitor_config)
        return call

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
               ) -> tuple[dict[str, Any] | None, PhasePlan | None]:
        """Make the revision ``result`` asks for, if any.

        Returns ``(record, accepted)``: the log record of the revision (None when none was
        due) and the model's new plan when one was accepted (None otherwise; a rule edit
        changes the band of the plan in force).
        """
        if not result.revision.due or self.revision_mode == "off":
            return None, None
        mode = RevisionMode.RULE if self.revision_mode == "rule_only" else result.revision.mode
        record: dict[str, Any] = {"reasons": list(result.revision.reasons),
                                  "mode": mode.value if mode else None}
        mon = self._monitor
        if mode is RevisionMode.MODEL:
            ctx = PlanContext(facts=self.facts, current_plan=mon.plan, phase_index=mon.state.phase_index,
                              events=tuple(result.revision.reasons), recent_metrics=tuple(recent),
                              eigenvalues=tuple(float(e) for e in eigenvalues), n_phases=self.n_phases,
                              image=self.image_fn() if self.image_fn else None)
            call = self._call(ctx)
            if call.ok:
                assert call.plan is not None
                mon.accept_revision(call.plan, call.repairs)
                self.revisions_model += 1
                record.update(outcome="accepted", repairs=[r.to_dict() for r in call.repairs],
                              resume_phase=mon.phase.name)
                return record, call.plan
            mon.record_failure(call.failure or "failed")
            record.update(outcome="failed", failure=call.failure)
        elif mode is RevisionMode.RULE:
            before = (mon.plan, mon.state)
            try:
                repairs = mon.apply_rule_edit(result, metrics.force_n)
                if repairs and self.validate:
                    rules = "full" if self.validate is True else str(self.validate)
                    mon.plan = validate_plan(mon.plan, self.facts, rules,
                                             check_feasibility=self.check_feasibility).plan
            except (ForteError, ValueError) as exc:  # a rule edit never ends the episode
                mon.plan, mon.state = before
                record.update(outcome="rule_edit_failed", failure=f"{type(exc).__name__}: {exc}")
                return record, None
            if repairs:
                self.revisions_rule += 1
            record.update(outcome="rule_edit" if repairs else "no_change",
                          repairs=[r.to_dict() for r in repairs])
        return record, None

    def counts(self) -> Counter[str]:
        """Planner failures, for the episode's event counts."""
        return Counter({"planner_failure": self.failures}) if self.failures else Counter()
