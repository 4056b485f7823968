"""Typed per-family validators for phase plans (paper §II-C).

A validator reads a schema-valid :class:`PhasePlan` and the scene's :class:`SceneFacts`
and returns a repaired plan plus every repair it made, as ``(field, old, new, reason)``.
Validators are pure and idempotent: validating a validated plan changes nothing.

Rules (see ``REFERENCE.md``):

- every family: the plan's ``task_family`` is the scene's; phase names are unique (a
  duplicate gets a ``_2`` suffix); the first phase is ``initial``
  and no later one is; an inverted force band is swapped; the contact face is the one whose
  outward normal opposes the press direction (for the button: ``z``, ``+``).
- spring: press phases (every phase after the first) get a force-threshold trigger (any
  other is replaced by 0.5 N); the band is clipped to ``[max(0.5, 0.7F*),
  max(lo + 0.5, 1.3F*)]``; the action prior pushes along the press axis; rho, gamma and
  lambda_E get floors. Beyond the paper (``rules="full"``, the default), the
  contact-target contract: goals past the surface, tracking-weight floors, and an action
  prior along the press axis (see :class:`ValidatorConfig`); ``rules="paper"`` leaves it out.
- force_hold and wall_lift: proximity triggers naming an object absent from the scene are
  replaced by a proximity to the manipulated object; bands are capped by the force budget
  (and the declared band where there is one). wall_lift checks N >= m g / mu against the
  budget and raises :class:`InfeasibleTaskError` with the numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from forte_torch.exceptions import ConfigError, PlanError
from forte_torch.planning.schema import PhasePlan
from forte_torch.types import SceneFacts

__all__ = [
    "GRAVITY",
    "VALIDATORS",
    "VALIDATOR_RULES",
    "BoxWallValidator",
    "Feasibility",
    "InfeasibleTaskError",
    "PlanValidator",
    "Repair",
    "SpringValidator",
    "ValidationResult",
    "ValidatorConfig",
    "check_feasibility",
    "get_validator",
    "spring_band",
    "validate_plan",
]

GRAVITY = 9.81


class InfeasibleTaskError(PlanError):
    """The task cannot be done within the force budget; ``feasibility`` has the numbers."""

    def __init__(self, message: str, *, feasibility: Feasibility):
        super().__init__(message)
        self.feasibility = feasibility


@dataclass(frozen=True)
class Repair:
    """One change a validator (or a rule edit) made: ``field`` is a dotted path."""

    field: str
    old: Any
    new: Any
    reason: str

    @property
    def kind(self) -> str:
        """The field with phase indices removed, e.g. ``phases.force_band``."""
        parts = [p for p in self.field.split(".") if not p.isdigit()]
        return ".".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "old": self.old, "new": self.new, "reason": self.reason}


@dataclass(frozen=True)
class ValidationResult:
    plan: PhasePlan
    repairs: tuple[Repair, ...]

    @property
    def repaired(self) -> bool:
        return bool(self.repairs)


@dataclass(frozen=True)
class Feasibility:
    """Force-budget check: ``required_N`` is the least normal force the task needs."""

    feasible: bool
    required_N: float
    budget_N: float
    message: str


@dataclass(frozen=True, kw_only=True)
class ValidatorConfig:
    """Numbers the validators use; defaults follow REFERENCE.md where it gives them.

    Attributes:
        press_trigger_N: force threshold that replaces invalid press-phase triggers [N].
        band_lo_frac, band_hi_frac: the spring band is [lo_frac F*, hi_frac F*].
        band_floor_N: least F_min [N]; min_band_width_N: least F_max - F_min [N].
        press_prior_m: least push per control step along the press axis in press phases [m].
        rho_floor, gamma_floor, lambda_E_floor: floors on the force and energy weights in
            press phases.
        proximity_distance_m: distance for a proximity trigger the validator writes [m].
        contact_target: spring family: also enforce the contact-target contract, which
            the paper's rules lack (its RQ3): every phase's goal must lie at least half the
            target depth past the contact surface (else it is set to d*, or 1 cm with no
            declared d*), since the press phases start on a force threshold that a hovering
            goal never trips; the approach (phase 0) must allow the next phase's trigger
            force (F_max) and carries no energy or force-upper weight; each tracking weight is at least ``q_floor``; the action prior
            has no component across the press axis and none pulling away from it.
            ``False`` gives the paper's rule set.
        q_floor: least tracking weight per axis under ``contact_target``.
    """

    press_trigger_N: float = 0.5
    band_lo_frac: float = 0.7
    band_hi_frac: float = 1.3
    band_floor_N: float = 0.5
    min_band_width_N: float = 0.5
    press_prior_m: float = 0.004
    rho_floor: float = 10.0
    gamma_floor: float = 10.0
    lambda_E_floor: float = 1.0
    proximity_distance_m: float = 0.02
    contact_target: bool = True
    q_floor: float = 50.0

    def __post_init__(self) -> None:
        if not 0 < self.band_lo_frac < self.band_hi_frac:
            raise ConfigError(
                f"need 0 < band_lo_frac < band_hi_frac, got {self.band_lo_frac}, "
                f"{self.band_hi_frac}"
            )
        for name in ("press_trigger_N", "band_floor_N", "min_band_width_N", "rho_floor",
                     "gamma_floor", "lambda_E_floor", "proximity_distance_m", "q_floor"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.press_prior_m <= 0.05:
            raise ConfigError(f"press_prior_m must be in [0, 0.05] m, got {self.press_prior_m}")


class PlanValidator(Protocol):
    family: str

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult: ...


# --------------------------------------------------------------------------- helpers


def _face_for(press_axis: tuple[float, float, float]) -> tuple[str, str]:
    """Face (axis, sign) whose outward normal opposes the press direction."""
    i = max(range(3), key=lambda j: abs(press_axis[j]))
    return "xyz"[i], ("-" if press_axis[i] > 0 else "+")


def _r(x: float) -> float:
    return round(float(x), 6)


def spring_band(target_force: float, cfg: ValidatorConfig | None = None) -> tuple[float, float]:
    """The spring band rule: [max(0.5, 0.7F*), max(lo + 0.5, 1.3F*)] [N]."""
    cfg = cfg or ValidatorConfig()
    lo = max(cfg.band_floor_N, cfg.band_lo_frac * target_force)
    hi = max(lo + cfg.min_band_width_N, cfg.band_hi_frac * target_force)
    return _r(lo), _r(hi)


def check_feasibility(facts: SceneFacts) -> Feasibility:
    """Force-budget feasibility. wall_lift needs a normal force N >= m g / mu."""
    if facts.task_family == "wall_lift":
        if facts.object_mass is None or not facts.friction:
            raise ConfigError(
                "wall_lift feasibility needs SceneFacts.object_mass and a friction > 0; "
                f"got mass={facts.object_mass}, friction={facts.friction}"
            )
        need = facts.object_mass * GRAVITY / facts.friction
        ok = need <= facts.force_budget
        msg = (
            f"wall_lift needs N >= m g / mu = {facts.object_mass:.3f} * {GRAVITY} / "
            f"{facts.friction:.2f} = {need:.2f} N; force budget {facts.force_budget:.2f} N: "
            + ("feasible" if ok else "infeasible")
        )
        return Feasibility(feasible=ok, required_N=need, budget_N=facts.force_budget, message=msg)
    need = 0.0
    if facts.task_family == "force_hold" and facts.force_band is not None:
        need = float(facts.force_band[0])
    elif facts.target_force is not None:
        need = spring_band(facts.target_force)[0]
    ok = need <= facts.force_budget
    msg = (
        f"{facts.task_family} needs at least {need:.2f} N; force budget "
        f"{facts.force_budget:.2f} N: " + ("feasible" if ok else "infeasible")
    )
    return Feasibility(feasible=ok, required_N=need, budget_N=facts.force_budget, message=msg)


class _Editor:
    """Collects repairs while editing a plain-dict copy of a plan."""

    def __init__(self, plan: PhasePlan):
        self.data = plan.model_dump(mode="json")
        self.repairs: list[Repair] = []

    def set(self, path: str, new: Any, reason: str) -> None:
        keys = path.split(".")
        node = self.data
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        old = node[int(last)] if last.isdigit() else node[last]
        if old == new:
            return
        if last.isdigit():
            node[int(last)] = new
        else:
            node[last] = new
        self.repairs.append(Repair(field=path, old=old, new=new, reason=reason))

    def result(self) -> ValidationResult:
        return ValidationResult(
            plan=PhasePlan.model_validate(self.data), repairs=tuple(self.repairs)
        )


def _common(ed: _Editor, facts: SceneFacts) -> None:
    if ed.data["task_family"] != facts.task_family:
        ed.set("task_family", facts.task_family,
               f"scene {facts.scene!r} is of family {facts.task_family!r}")
    axis, sign = _face_for(facts.press_axis)
    seen: set[str] = set()
    for i, ph in enumerate(ed.data["phases"]):
        if ph["name"] in seen:
            # Revisions resume at the phase of the same name, so names must be unique.
            j = 2
            while f"{ph['name'][:20]}_{j}" in seen or any(
                    p["name"] == f"{ph['name'][:20]}_{j}" for p in ed.data["phases"]):
                j += 1
            ed.set(f"phases.{i}.name", f"{ph['name'][:20]}_{j}",
                   f"duplicate phase name {ph['name']!r}")
        seen.add(ph["name"])
        if i == 0 and ph["trigger"]["kind"] != "initial":
            ed.set(f"phases.{i}.trigger", {"kind": "initial"},
                   "the first phase starts at once (initial trigger)")
        lo, hi = ph["force_band"]
        if lo > hi:
            ed.set(f"phases.{i}.force_band", [hi, lo], "inverted band: F_min > F_max")
        ed.set(f"phases.{i}.contact.face_axis", axis,
               f"contact axis pinned to the press direction {facts.press_axis}")
        ed.set(f"phases.{i}.contact.sign", sign,
               f"contact face pinned to the face opposing the press direction {facts.press_axis}")


def _clip_band(ed: _Editor, i: int, lo_b: float, hi_b: float, why: str) -> None:
    lo, hi = ed.data["phases"][i]["force_band"]
    inside = lo_b <= lo <= hi <= hi_b and (hi - lo) >= 0.5 * (hi_b - lo_b)
    if not inside:
        ed.set(f"phases.{i}.force_band", [lo_b, hi_b],
               f"band [{lo:g}, {hi:g}] N outside the achievable [{lo_b:g}, {hi_b:g}] N ({why})")


# --------------------------------------------------------------------------- validators


@dataclass(frozen=True, kw_only=True)
class SpringValidator:
    """Validator of the spring-button family."""

    config: ValidatorConfig = ValidatorConfig()
    family: str = "spring"

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        cfg = self.config
        ed = _Editor(plan)
        _common(ed, facts)
        band = None
        if facts.target_force is not None:
            band = spring_band(facts.target_force, cfg)
            why = f"F* = k d* = {facts.target_force:g} N from the declared stiffness"
        elif facts.force_band is not None:
            band = (_r(facts.force_band[0]), _r(facts.force_band[1]))
            why = "the scene's declared band"
        for i, ph in enumerate(ed.data["phases"]):
            if i == 0:
                continue
            # Every phase after the first is a press phase in this family.
            trig = ph["trigger"]
            hi_ok = band[1] if band is not None else facts.force_budget
            if trig["kind"] != "force_threshold":
                extra = ""
                if trig["kind"] == "proximity" and trig["target"] not in facts.objects:
                    extra = f"; {trig['target']!r} is not in the scene"
                ed.set(f"phases.{i}.trigger",
                       {"kind": "force_threshold", "target_N": cfg.press_trigger_N},
                       f"press phases start on a force threshold, not {trig['kind']}{extra}")
            elif not cfg.press_trigger_N <= trig["target_N"] <= hi_ok:
                ed.set(f"phases.{i}.trigger.target_N", cfg.press_trigger_N,
                       f"threshold {trig['target_N']:g} N outside [{cfg.press_trigger_N:g}, "
                       f"{hi_ok:g}] N")
            if band is not None:
                _clip_band(ed, i, band[0], band[1], why)
            _press_numbers(ed, i, facts, cfg)
        if cfg.contact_target:
            for i in range(len(ed.data["phases"])):
                _contact_target(ed, i, facts, cfg, band)
        return ed.result()


def _press_numbers(ed: _Editor, i: int, facts: SceneFacts, cfg: ValidatorConfig) -> None:
    ph = ed.data["phases"][i]
    prior = list(ph["action_prior"])
    along = sum(p * a for p, a in zip(prior, facts.press_axis, strict=True))
    if along < cfg.press_prior_m - 1e-6:
        # Add the missing push along the press axis; clip each component to the bound.
        add = cfg.press_prior_m - along
        new = [_r(max(-0.05, min(0.05, p + add * a))) for p, a in zip(prior, facts.press_axis, strict=True)]
        ed.set(f"phases.{i}.action_prior", new,
               f"press phases push along the press axis by >= {cfg.press_prior_m:g} m/step")
    for name, floor in (("rho", cfg.rho_floor), ("gamma", cfg.gamma_floor),
                        ("lambda_E", cfg.lambda_E_floor)):
        if ph[name] < floor:
            ed.set(f"phases.{i}.{name}", floor, f"press phases need {name} >= {floor:g}")


def _contact_target(ed: _Editor, i: int, facts: SceneFacts, cfg: ValidatorConfig,
                    band: tuple[float, float] | None) -> None:
    """The contact-target contract of the spring family (see ``ValidatorConfig``)."""
    phases = ed.data["phases"]
    ph = phases[i]
    nxt = phases[i + 1]["trigger"] if i + 1 < len(phases) else None
    if i == 0 and nxt is not None and nxt["kind"] == "force_threshold":
        # The approach (the one phase without the task band in this family) is followed by
        # a press phase that starts at F >= T: its force bound must let F reach T.
        lo, hi = ph["force_band"]
        need_hi = max(2.0 * nxt["target_N"], band[1] if band is not None else 0.0)
        if hi < 1.5 * nxt["target_N"]:
            ed.set(f"phases.{i}.force_band", [_r(min(lo, need_hi)), _r(need_hi)],
                   f"the next phase starts at F >= {nxt['target_N']:g} N, which F_max = {hi:g} N "
                   "forbids")
        for name in ("lambda_E", "rho"):
            if ph[name] > 0:
                ed.set(f"phases.{i}.{name}", 0.0,
                       f"the approach ends at the first contact force: {name} there only stops "
                       "it short of the trigger (the press phases regulate the force)")
    n = facts.press_axis
    c = ph["contact"]
    # goal = contact point - standoff n + vertical_offset e_z: its depth past the surface
    depth = -c["standoff_m"] + c["vertical_offset_m"] * n[2]
    need = facts.target_depth if facts.target_depth is not None else 0.01
    if depth < 0.5 * need - 1e-9 and abs(n[2]) > 0.2:
        # The schema keeps standoff >= 0, so the depth is set by the vertical offset.
        why = (f"goal {depth * 100:.1f} cm past the surface never trips a force-threshold "
               f"trigger; aim at the target depth {need * 100:g} cm")
        ed.set(f"phases.{i}.contact.standoff_m", 0.0, why)
        ed.set(f"phases.{i}.contact.vertical_offset_m", _r(max(-0.2, min(0.2, need / n[2]))), why)
    q = list(ph["Q"])
    if any(v < cfg.q_floor for v in q):
        ed.set(f"phases.{i}.Q", [_r(max(v, cfg.q_floor)) for v in q],
               f"tracking weights >= {cfg.q_floor:g} keep the end effector on the contact target")
    prior = list(ph["action_prior"])
    along = sum(p * a for p, a in zip(prior, n, strict=True))
    new = [_r(max(along, 0.0) * a) for a in n]
    if any(abs(p - q_) > 1e-6 for p, q_ in zip(prior, new, strict=True)):
        ed.set(f"phases.{i}.action_prior", new,
               "the action prior moves along the press axis only, towards the surface")


@dataclass(frozen=True, kw_only=True)
class BoxWallValidator:
    """Validator of the box-and-wall families (``force_hold`` and ``wall_lift``)."""

    family: str
    config: ValidatorConfig = ValidatorConfig()
    manipulated: str = "box"

    def __post_init__(self) -> None:
        if self.family not in ("force_hold", "wall_lift"):
            raise ConfigError(
                f"BoxWallValidator family must be force_hold or wall_lift, got {self.family!r}"
            )

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult:
        cfg = self.config
        feas = check_feasibility(facts)
        if not feas.feasible:
            raise InfeasibleTaskError(feas.message, feasibility=feas)
        ed = _Editor(plan)
        _common(ed, facts)
        hi_b = facts.force_budget
        lo_b = 0.0
        if facts.force_band is not None:
            lo_b, hi_b = float(facts.force_band[0]), min(float(facts.force_band[1]), hi_b)
        target_obj = self.manipulated if self.manipulated in facts.objects else (
            facts.objects[0] if facts.objects else self.manipulated)
        for i, ph in enumerate(ed.data["phases"]):
            trig = ph["trigger"]
            if i > 0 and trig["kind"] == "initial":
                ed.set(f"phases.{i}.trigger",
                       {"kind": "proximity", "distance_m": cfg.proximity_distance_m,
                        "target": target_obj},
                       "only the first phase may be initial")
            elif trig["kind"] == "proximity" and trig["target"] not in facts.objects:
                ed.set(f"phases.{i}.trigger.target", target_obj,
                       f"{trig['target']!r} is not in the scene (objects: "
                       f"{', '.join(facts.objects)})")
            elif trig["kind"] == "force_threshold" and trig["target_N"] > hi_b:
                ed.set(f"phases.{i}.trigger.target_N", _r(hi_b),
                       f"threshold {trig['target_N']:g} N above the force budget {hi_b:g} N")
            if i == 0:
                continue
            floor = max(lo_b, _r(feas.required_N)) if self.family == "wall_lift" else lo_b
            lo, hi = ed.data["phases"][i]["force_band"]
            new_lo, new_hi = _r(max(lo, floor)), _r(min(hi, hi_b))
            if new_lo > new_hi:
                new_lo, new_hi = _r(floor), _r(hi_b)
            if [new_lo, new_hi] != [lo, hi]:
                ed.set(f"phases.{i}.force_band", [new_lo, new_hi],
                       f"band [{lo:g}, {hi:g}] N outside the achievable [{floor:g}, {hi_b:g}] N")
        return ed.result()


#: Registry: task family -> validator.
VALIDATORS: Mapping[str, Callable[[PhasePlan, SceneFacts], ValidationResult]] = {
    "spring": SpringValidator(),
    "force_hold": BoxWallValidator(family="force_hold"),
    "wall_lift": BoxWallValidator(family="wall_lift"),
}


#: Rule sets: ``full`` (ours, with the contact-target contract) and ``paper`` (the paper's
#: rules only, for ablations).
VALIDATOR_RULES: Mapping[str, ValidatorConfig] = {
    "full": ValidatorConfig(),
    "paper": ValidatorConfig(contact_target=False),
}


def get_validator(family: str, rules: str = "full") -> Callable[[PhasePlan, SceneFacts], ValidationResult]:
    """The validator of a task family, with the rule set ``full`` or ``paper``."""
    if rules not in VALIDATOR_RULES:
        raise ConfigError(f"unknown validator rules {rules!r}; available: {', '.join(VALIDATOR_RULES)}")
    if family not in VALIDATORS:
        raise ConfigError(
            f"no validator for task family {family!r}; available: {', '.join(VALIDATORS)}"
        )
    if rules == "full":
        return VALIDATORS[family]
    cfg = VALIDATOR_RULES[rules]
    if family == "spring":
        return SpringValidator(config=cfg)
    return BoxWallValidator(family=family, config=cfg)


def validate_plan(plan: PhasePlan, facts: SceneFacts, rules: str = "full") -> ValidationResult:
    """Run the scene family's validator (the scene decides, not the plan)."""
    return get_validator(facts.task_family, rules)(plan, facts)

