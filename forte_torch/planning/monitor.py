"""The semantic monitor (paper §II-C): metrics -> triggers -> phase, events -> revisions.

:func:`monitor_step` is pure: ``(state, plan, metrics, config) -> (state, result)``.
:class:`SemanticMonitor` holds the state, the plan and the revision counts.

Per 20 Hz step the runner passes :class:`Metrics` and gets a :class:`MonitorStepResult`:
the active phase (index and name), whether it advanced, the events fired this step, whether
the step counted as in band, and a :class:`RevisionDecision` (due or not, why, and whether
the model or the bounded rule edit should make it).

Triggers rotate phases forward only: the trigger of phase i+1 is checked while phase i is
active. Events fire on their rising edge (over-force once per run of ``k`` consecutive
steps), so a persistent condition does not re-query the model every step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, ClassVar

from forte_torch.exceptions import ConfigError
from forte_torch.planning.schema import (
    ForceThresholdTrigger,
    InitialTrigger,
    Phase,
    PhasePlan,
    ProximityTrigger,
)
from forte_torch.planning.validators import Repair

__all__ = [
    "Metrics",
    "MonitorConfig",
    "MonitorEvent",
    "MonitorState",
    "MonitorStepResult",
    "RevisionDecision",
    "RevisionMode",
    "SemanticMonitor",
    "initial_state",
    "monitor_step",
    "resume_index",
    "rule_edit",
    "trigger_fired",
]


class MonitorEvent(str, Enum):
    STALL = "stall"
    DROP = "drop"
    OVER_FORCE = "over_force"
    CONTACT_LOST = "contact_lost"
    OFF_FACE = "off_face"


class RevisionMode(str, Enum):
    """Who makes a due revision: the language model, or the bounded rule edit."""

    MODEL = "model"
    RULE = "rule"


@dataclass(frozen=True, kw_only=True)
class MonitorConfig:
    """Thresholds (REFERENCE.md defaults) and the revision policy.

    Attributes:
        in_band_min_force_N: least force for an in-band step [N] (0.25).
        drop_jump_N: a force drop is F < F_min after a fall of more than this [N] (1.0).
        contact_lost_frac: contact is lost when F < frac * F_min (0.5).
        over_force_factor: over-force is F > factor * F_max (1.2) ...
        over_force_steps: ... for this many consecutive steps (3).
        stall_tol_m: a stall is a height change below this [m] (1e-3) ...
        stall_steps: ... over this many steps (8) while F >= F_min.
        drop_height_m: a box drop is a fall of more than this below the phase's best
            height [m] (0.01).
        watchers: the events watched (``MonitorEvent`` values); None: every event. In an
            episode, None means the task family's watchers. Stall and the height part of
            drop also need ``Metrics.height_m``, which only families with an object to lift
            report.
        revision_period: a periodic revision every this many steps (20).
        max_model_revisions: accepted model revisions before rule edits take over (5).
        max_failures: failed model calls before rule edits take over (3).
        rule_edit_min_N, rule_edit_max_N: a rule edit moves the band by this much [N].
        rule_band_min_share: a rule edit never leaves a phase's band narrower than this share
            of its width in the last validated plan, in (0, 1] (0.5): raising F_min after
            drops no longer squeezes the band to a point ([8, 8] N on the foam wall).
        rule_restore_steps: after this many consecutive in-band steps with no drop, lost
            contact or stall, a lower edge that rule edits raised above the validated plan's
            comes back down by ``rule_edit_min_N`` (0: never; 10).
    """

    __pydantic_config__: ClassVar[dict[str, Any]] = {"extra": "forbid"}

    in_band_min_force_N: float = 0.25
    drop_jump_N: float = 1.0
    contact_lost_frac: float = 0.5
    over_force_factor: float = 1.2
    over_force_steps: int = 3
    stall_tol_m: float = 1e-3
    stall_steps: int = 8
    drop_height_m: float = 0.01
    watchers: tuple[str, ...] | None = None
    revision_period: int = 20
    max_model_revisions: int = 5
    max_failures: int = 3
    rule_edit_min_N: float = 0.5
    rule_edit_max_N: float = 1.0
    rule_band_min_share: float = 0.5
    rule_restore_steps: int = 10

    def __post_init__(self) -> None:
        for name in ("in_band_min_force_N", "drop_jump_N", "contact_lost_frac", "over_force_factor",
                     "stall_tol_m", "drop_height_m", "rule_edit_min_N", "rule_edit_max_N",
                     "rule_band_min_share"):
            v = getattr(self, name)  # NaN passes every comparison below and switches a check off
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v)):
                raise ConfigError(f"monitor.{name} must be a finite number, got {v!r}")
        for name in ("in_band_min_force_N", "drop_jump_N", "stall_tol_m", "drop_height_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"MonitorConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.contact_lost_frac <= 1:
            raise ConfigError(f"contact_lost_frac must be in (0, 1], got {self.contact_lost_frac}")
        if self.over_force_factor < 1:
            raise ConfigError(f"over_force_factor must be >= 1, got {self.over_force_factor}")
        for name, top in (("over_force_steps", 100), ("stall_steps", 1000), ("revision_period", 10000),
                          ("max_model_revisions", 100), ("max_failures", 100)):
            if isinstance(getattr(self, name), int) and getattr(self, name) > top:
                raise ConfigError(f"MonitorConfig.{name} must be <= {top}, got {getattr(self, name)!r}")
        for name in ("over_force_steps", "stall_steps", "revision_period"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ConfigError(f"MonitorConfig.{name} must be an int >= 1, got "
                                  f"{getattr(self, name)!r}")
        for name in ("max_model_revisions", "max_failures"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ConfigError(f"MonitorConfig.{name} must be an int >= 0")
        if not 0 < self.rule_band_min_share <= 1:
            raise ConfigError(f"monitor.rule_band_min_share must lie in (0, 1], got {self.rule_band_min_share!r}")
        if not isinstance(self.rule_restore_steps, int) or isinstance(self.rule_restore_steps, bool) \
                or not 0 <= self.rule_restore_steps <= 10000:
            raise ConfigError(f"monitor.rule_restore_steps must be an int in [0, 10000], got {self.rule_restore_steps!r}")
        if not 0 < self.rule_edit_min_N <= self.rule_edit_max_N:
            raise ConfigError(
                "need 0 < rule_edit_min_N <= rule_edit_max_N, got "
                f"{self.rule_edit_min_N}, {self.rule_edit_max_N}")
        if self.watchers is not None:
            known = [e.value for e in MonitorEvent]
            bad = [w for w in self.watchers if w not in known]
            if bad:
                raise ConfigError(f"monitor.watchers: unknown event(s) {', '.join(map(repr, bad))}; "
                                  f"accepted: {', '.join(known)}")
            object.__setattr__(self, "watchers", tuple(self.watchers))

    def watches(self, event: MonitorEvent) -> bool:
        """Whether ``event`` is watched."""
        return self.watchers is None or event.value in self.watchers


@dataclass(frozen=True, kw_only=True)
class Metrics:
    """One control step's measurements.

    Attributes:
        step: control-step index.
        ee_to_contact_m: end-effector distance to the active contact target [m].
        force_n: contact-normal force F_n [N], >= 0.
        in_contact: whether the hand touches the manipulated body.
        wall_gap_m: object-wall gap [m], box families only.
        height_m: object height [m], box families only.
        on_face: the hand is over the face it presses (False: it slid off; the families
            that declare a face radius judge it, the others always pass True).
        clear: the hand is clear of the surface, where the force is taken to be zero (the
            controller's force filter decides; False without it): a force trigger does not
            fire on such a reading, which is sensor noise.
    """

    step: int
    ee_to_contact_m: float
    force_n: float
    in_contact: bool
    wall_gap_m: float | None = None
    height_m: float | None = None
    on_face: bool = True
    clear: bool = False

    def __post_init__(self) -> None:
        if self.force_n < 0:
            raise ConfigError(f"Metrics.force_n must be >= 0 N, got {self.force_n}")
        if self.ee_to_contact_m < 0:
            raise ConfigError(f"Metrics.ee_to_contact_m must be >= 0 m, got {self.ee_to_contact_m}")

    def to_dict(self) -> dict[str, float | int | bool | None]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class RevisionDecision:
    due: bool
    reasons: tuple[str, ...] = ()
    mode: RevisionMode | None = None


@dataclass(frozen=True)
class MonitorStepResult:
    step: int
    phase_index: int
    phase_name: str
    advanced: bool
    events: tuple[MonitorEvent, ...]
    in_band: bool
    revision: RevisionDecision


@dataclass(frozen=True)
class MonitorState:
    """Everything the pure step carries between calls."""

    phase_index: int = 0
    last_revision_step: int = 0
    prev_force: float | None = None
    over_count: int = 0
    contact_established: bool = False
    contact_lost_active: bool = False
    off_face_active: bool = False
    stall_active: bool = False
    drop_active: bool = False
    heights: tuple[float, ...] = ()
    best_height: float | None = None
    model_revisions: int = 0
    failures: int = 0
    rule_edits: int = 0
    clear_steps: int = 0


def initial_state(start_step: int = 0) -> MonitorState:
    return MonitorState(last_revision_step=start_step)


def trigger_fired(phase: Phase, m: Metrics) -> bool:
    """Whether ``phase``'s trigger predicate holds for ``m``."""
    t = phase.trigger
    if isinstance(t, ForceThresholdTrigger):
        return m.force_n >= t.target_N and not m.clear
    if isinstance(t, ProximityTrigger):
        return m.ee_to_contact_m <= t.distance_m
    assert isinstance(t, InitialTrigger)
    return False


def _model_allowed(s: MonitorState, cfg: MonitorConfig) -> bool:
    return s.model_revisions < cfg.max_model_revisions and s.failures < cfg.max_failures


def monitor_step(state: MonitorState, plan: PhasePlan, m: Metrics,
                 cfg: MonitorConfig) -> tuple[MonitorState, MonitorStepResult]:
    """One pure monitor step. Returns the new state and the typed result."""
    idx = min(state.phase_index, len(plan.phases) - 1)
    advanced = False
    s = state
    if idx + 1 < len(plan.phases) and trigger_fired(plan.phases[idx + 1], m):
        idx += 1
        advanced = True
        # Phase-local watchers restart in the new phase.
        s = dataclasses.replace(s, over_count=0, contact_established=False,
                                contact_lost_active=False, off_face_active=False, stall_active=False,
                                drop_active=False, heights=(), best_height=None)
    ph = plan.phases[idx]
    f_lo, f_hi = sorted((ph.f_min, ph.f_max))
    F = m.force_n
    events: list[MonitorEvent] = []

    in_band = m.in_contact and f_lo <= F <= f_hi and F >= cfg.in_band_min_force_N
    force_phase = f_lo > 0

    # Contact: lost once F < frac * F_min after contact was established in this phase.
    established = s.contact_established or (force_phase and m.in_contact and F >= f_lo)
    lost_now = established and force_phase and (F < cfg.contact_lost_frac * f_lo
                                                or not m.in_contact)
    if lost_now and not s.contact_lost_active and cfg.watches(MonitorEvent.CONTACT_LOST):
        events.append(MonitorEvent.CONTACT_LOST)

    # Off the face: the hand left the face it presses, once contact was established here.
    off_now = established and force_phase and not m.on_face
    if off_now and not s.off_face_active and cfg.watches(MonitorEvent.OFF_FACE):
        events.append(MonitorEvent.OFF_FACE)

    # Force drop: below F_min after a fall of more than drop_jump_N in one step.
    drop_now = False
    if (force_phase and established and s.prev_force is not None and F < f_lo
            and s.prev_force - F > cfg.drop_jump_N):
        drop_now = True

    # Over-force: k consecutive steps above factor * F_max.
    over = force_phase and F > cfg.over_force_factor * f_hi
    over_count = s.over_count + 1 if over else 0
    if over and over_count == cfg.over_force_steps and cfg.watches(MonitorEvent.OVER_FORCE):
        events.append(MonitorEvent.OVER_FORCE)

    # Box height: stall and drop.
    heights = s.heights
    best = s.best_height
    stall_active = s.stall_active
    drop_active = s.drop_active
    if m.height_m is not None and (cfg.watches(MonitorEvent.STALL) or cfg.watches(MonitorEvent.DROP)):
        heights = (*heights, float(m.height_m))[-(cfg.stall_steps + 1):]
        best = m.height_m if best is None else max(best, m.height_m)
        stall = (len(heights) == cfg.stall_steps + 1 and F >= f_lo and force_phase
                 and max(heights) - min(heights) < cfg.stall_tol_m)
        if stall and not stall_active and cfg.watches(MonitorEvent.STALL):
            events.append(MonitorEvent.STALL)
        stall_active = stall
        fell = best - m.height_m > cfg.drop_height_m
        if fell and not drop_active:
            drop_now = True
        drop_active = fell
    if drop_now and cfg.watches(MonitorEvent.DROP):
        events.append(MonitorEvent.DROP)

    # Revision policy: periodic, plus on any event.
    reasons = [e.value for e in events]
    if m.step - s.last_revision_step >= cfg.revision_period:
        reasons.append("periodic")
    due = bool(reasons)
    mode = None
    if due:
        mode = RevisionMode.MODEL if _model_allowed(s, cfg) else RevisionMode.RULE
    low = {MonitorEvent.DROP, MonitorEvent.CONTACT_LOST, MonitorEvent.STALL}
    clear = 0 if advanced or not in_band or low & set(events) else s.clear_steps + 1
    new_state = dataclasses.replace(
        s, phase_index=idx, prev_force=F, over_count=over_count, clear_steps=clear,
        contact_established=established, contact_lost_active=lost_now, off_face_active=off_now,
        stall_active=stall_active, drop_active=drop_active, heights=heights, best_height=best,
        last_revision_step=m.step if due else s.last_revision_step,
    )
    result = MonitorStepResult(
        step=m.step, phase_index=idx, phase_name=ph.name, advanced=advanced,
        events=tuple(events), in_band=in_band,
        revision=RevisionDecision(due=due, reasons=tuple(reasons), mode=mode),
    )
    return new_state, result


def resume_index(new_plan: PhasePlan, phase_name: str, phase_index: int) -> int:
    """Where a revised plan resumes: the phase of the same name, else the same index
    (clipped to the new plan's length)."""
    found = new_plan.phase_index(phase_name)
    if found is not None:
        return found
    return min(phase_index, len(new_plan.phases) - 1)


def _with_band(plan: PhasePlan, phase_index: int, lo: float, hi: float) -> PhasePlan:
    """``plan`` with phase ``phase_index``'s band set to ``[lo, hi]`` (validated)."""
    phases = list(plan.phases)
    phases[phase_index] = phases[phase_index].model_copy(update={"force_band": [lo, hi]})
    return PhasePlan.model_validate(
        {**plan.model_dump(mode="json"), "phases": [p.model_dump(mode="json") for p in phases]})


def rule_edit(plan: PhasePlan, phase_index: int, events: Sequence[MonitorEvent | str],
              force_n: float, cfg: MonitorConfig, *, base: Phase | None = None,
              cap_n: float | None = None) -> tuple[PhasePlan, tuple[Repair, ...]]:
    """The bounded rule edit used once the model budget is spent.

    Over-force lowers the active F_max; drop, contact-lost and stall raise F_min. The move is
    the force error clipped to [rule_edit_min_N, rule_edit_max_N], and the band keeps at
    least ``rule_band_min_share`` of the width it had in ``base`` (the phase as last
    validated; the phase itself without one). A raised F_min also stays at least that width
    below ``cap_n``, the force the robot can exert (None: no cap), unless it already was
    above it. A periodic revision with no event changes nothing. The caller re-runs the
    validator on the result.
    """
    valid = {e.value for e in MonitorEvent}
    names = {str(getattr(e, "value", e)) for e in events} & valid
    ph = plan.phases[phase_index]
    lo, hi = sorted((ph.f_min, ph.f_max))
    b_lo, b_hi = sorted(((base or ph).f_min, (base or ph).f_max))
    width = cfg.rule_band_min_share * (b_hi - b_lo)
    if "over_force" in names:
        # Lower F_max towards the measured excess.
        shift = min(max(force_n - hi, cfg.rule_edit_min_N), cfg.rule_edit_max_N)
        new_lo, new_hi = lo, min(max(hi - shift, lo + width), hi)
    elif names & {"drop", "contact_lost", "stall"}:
        # Raise F_min by the shortfall.
        shift = min(max(lo - force_n, cfg.rule_edit_min_N), cfg.rule_edit_max_N)
        top = hi - width
        if cap_n is not None:
            top = min(top, cap_n - width)
        new_lo, new_hi = max(min(lo + shift, top), lo), hi
        shift = -(new_lo - lo)
    else:
        return plan, ()
    new_lo, new_hi = round(new_lo, 6), round(new_hi, 6)
    if [new_lo, new_hi] == [ph.f_min, ph.f_max]:
        return plan, ()
    new_plan = _with_band(plan, phase_index, new_lo, new_hi)
    why = ", ".join(sorted(names))
    return new_plan, (Repair(field=f"phases.{phase_index}.force_band", old=[ph.f_min, ph.f_max],
                             new=[new_lo, new_hi], reason=f"rule edit on {why}: "
                             f"{'F_max' if shift > 0 else 'F_min'} moved by {abs(shift):.2f} N"),)


def restore_band(plan: PhasePlan, phase_index: int, base: Phase | None,
                 cfg: MonitorConfig) -> tuple[PhasePlan, tuple[Repair, ...]]:
    """Lower a phase's F_min that rule edits raised above ``base`` (the phase as last
    validated) by ``rule_edit_min_N``, not below base's; unchanged when it is not raised."""
    ph = plan.phases[phase_index]
    if base is None or base.name != ph.name:
        return plan, ()
    lo, hi = sorted((ph.f_min, ph.f_max))
    b_lo = min(base.f_min, base.f_max)
    if lo <= b_lo + 1e-9:
        return plan, ()
    new_lo = round(max(lo - cfg.rule_edit_min_N, b_lo), 6)
    new_plan = _with_band(plan, phase_index, new_lo, hi)
    return new_plan, (Repair(field=f"phases.{phase_index}.force_band", old=[ph.f_min, ph.f_max],
                             new=[new_lo, hi], reason=f"band restore: the drop cleared for "
                             f"{cfg.rule_restore_steps} in-band steps; F_min moved back by {lo - new_lo:.2f} N"),)


@dataclass
class SemanticMonitor:
    """Stateful shell over :func:`monitor_step` holding the plan and the revision counts.

    Use: ``r = mon.step(metrics)``; if ``r.revision.due`` and ``r.revision.mode`` is
    ``MODEL``, call the planner and then :meth:`accept_revision` (success) or
    :meth:`record_failure`; if it is ``RULE``, call :meth:`apply_rule_edit`.
    """

    plan: PhasePlan
    config: MonitorConfig = field(default_factory=MonitorConfig)
    state: MonitorState = field(default_factory=MonitorState)
    log: list[dict] = field(default_factory=list)
    #: the force the robot can exert [N] (None: unknown): a rule edit never raises F_min past it
    force_cap_n: float | None = None
    #: the plan as last validated (the first plan, then each accepted model revision): what
    #: rule edits are bounded by and what a raised lower edge comes back down to
    validated: PhasePlan | None = None
    #: the band restores made (:func:`restore_band`)
    restores: int = 0

    def __post_init__(self) -> None:
        if self.validated is None:
            self.validated = self.plan

    def _base(self) -> Phase | None:
        """The active phase as last validated (by name; None when it is not there)."""
        assert self.validated is not None
        idx = self.validated.phase_index(self.phase.name)
        return None if idx is None else self.validated.phases[idx]

    def step(self, metrics: Metrics) -> MonitorStepResult:
        self.state, result = monitor_step(self.state, self.plan, metrics, self.config)
        n = self.config.rule_restore_steps
        if n > 0 and self.state.clear_steps >= n:
            new_plan, repairs = restore_band(self.plan, self.state.phase_index, self._base(), self.config)
            self.state = dataclasses.replace(self.state, clear_steps=0)
            if repairs:
                self.plan = new_plan
                self.restores += 1
                self.log.append({"kind": "band_restore", "step": metrics.step,
                                 "repairs": [r.to_dict() for r in repairs]})
        return result

    @property
    def phase(self) -> Phase:
        return self.plan.phases[self.state.phase_index]

    @property
    def model_allowed(self) -> bool:
        return _model_allowed(self.state, self.config)

    def accept_revision(self, new_plan: PhasePlan, repairs: Sequence[Repair] = ()) -> int:
        """Install a validated model revision; returns the phase index it resumes at."""
        idx = resume_index(new_plan, self.phase.name, self.state.phase_index)
        self.log.append({"kind": "model_revision", "from_phase": self.phase.name,
                         "to_index": idx, "repairs": [r.to_dict() for r in repairs]})
        self.plan = new_plan
        self.validated = new_plan
        self.state = dataclasses.replace(self.state, phase_index=idx,
                                         model_revisions=self.state.model_revisions + 1)
        return idx

    def record_failure(self, reason: str) -> None:
        """Count one failed model call; the plan in force stays."""
        self.log.append({"kind": "failure", "reason": reason})
        self.state = dataclasses.replace(self.state, failures=self.state.failures + 1)

    def apply_rule_edit(self, result: MonitorStepResult, force_n: float) -> tuple[Repair, ...]:
        """Apply the bounded rule edit for this step's events; returns its repairs."""
        new_plan, repairs = rule_edit(self.plan, self.state.phase_index, result.events,
                                      force_n, self.config, base=self._base(), cap_n=self.force_cap_n)
        if repairs:
            self.plan = new_plan
            self.state = dataclasses.replace(self.state, rule_edits=self.state.rule_edits + 1)
            self.log.append({"kind": "rule_edit", "repairs": [r.to_dict() for r in repairs]})
        return repairs
