"""Validator machinery for phase plans (paper §II-C); the rules live in the task families.

A validator reads a schema-valid :class:`PhasePlan` and the scene's :class:`SceneFacts`
and returns a repaired plan plus every repair it made, as ``(field, old, new, reason)``.
Validators are pure and idempotent: validating a validated plan changes nothing.

This module holds what every family shares: :class:`PlanEditor` (edits a plan and records
each repair), :func:`common_rules` (the plan's family is the scene's; unique phase names;
the first phase is ``initial``; an inverted band is swapped; the contact face opposes the
press direction), :func:`clip_band`, the rule numbers (:class:`ValidatorConfig`) and the
two rule sets (``full``, ``paper``). Each family's own rules, and its force-budget
feasibility check, are in its module under :mod:`forte_torch.tasks`; :func:`validate_plan`
dispatches on the scene's family through the registry.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from forte_torch import _registry
from forte_torch.exceptions import ConfigError, PlanError
from forte_torch.planning.schema import PhasePlan
from forte_torch.types import SceneFacts

__all__ = [
    "GRAVITY",
    "VALIDATOR_RULES",
    "VALIDATOR_VERSION",
    "Feasibility",
    "InfeasibleTaskError",
    "PlanChecks",
    "PlanEditor",
    "PlanValidator",
    "Repair",
    "ValidationResult",
    "ValidatorConfig",
    "clip_band",
    "common_rules",
    "face_for",
    "get_validator",
    "judge_feasibility",
    "round6",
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
    """A validated plan, the repairs that made it, and the family's force-budget verdict on
    it (:class:`Feasibility`; None where the family cannot judge one)."""

    plan: PhasePlan
    repairs: tuple[Repair, ...]
    feasibility: Feasibility | None = None

    @property
    def repaired(self) -> bool:
        return bool(self.repairs)


@dataclass(frozen=True)
class Feasibility:
    """Force-budget check: the least force the task needs against what the robot has.

    Attributes:
        feasible: ``required_N <= budget_N``.
        required_N: the least force the chosen contact mode needs [N] (its magnitude;
            ``inf`` when no force suffices).
        budget_N: the force available along that direction [N] (the robot's capacity at
            the contact pose where a family computes one, else the nominal budget).
        message: both numbers and the verdict, in words.
        mode: the contact mode judged (``press``, ``squeeze``, ``edge_push``; None: the
            family's only mode).
        details: the numbers behind the verdict (components, the paper's rule), for logs.
    """

    feasible: bool
    required_N: float
    budget_N: float
    message: str
    mode: str | None = None
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def available_N(self) -> float:
        return self.budget_N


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
        q_lateral_floor: spring family, under ``contact_target``: least tracking weight on
            the world axes across the press direction (``|n_i| < 0.5``), the template's; a
            weaker pull lets the hand slide off the cap while it presses.
        check_feasibility: raise :class:`InfeasibleTaskError` for a plan whose contact mode
            the robot cannot supply (False: the forced runs that test the check).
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
    q_lateral_floor: float = 400.0
    check_feasibility: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.band_lo_frac < self.band_hi_frac:
            raise ConfigError(
                f"need 0 < band_lo_frac < band_hi_frac, got {self.band_lo_frac}, "
                f"{self.band_hi_frac}"
            )
        for name in ("press_trigger_N", "band_floor_N", "min_band_width_N", "rho_floor",
                     "gamma_floor", "lambda_E_floor", "proximity_distance_m", "q_floor",
                     "q_lateral_floor"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.press_prior_m <= 0.05:
            raise ConfigError(f"press_prior_m must be in [0, 0.05] m, got {self.press_prior_m}")


class PlanValidator(Protocol):
    family: str

    def __call__(self, plan: PhasePlan, facts: SceneFacts) -> ValidationResult: ...


# --------------------------------------------------------------------------- helpers


def face_for(press_axis: tuple[float, float, float]) -> tuple[str, str]:
    """Face (axis, sign) whose outward normal opposes the press direction."""
    i = max(range(3), key=lambda j: abs(press_axis[j]))
    return "xyz"[i], ("-" if press_axis[i] > 0 else "+")


def round6(x: float) -> float:
    return round(float(x), 6)


class PlanEditor:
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
        # an optional field the plan left out (dumped without it) reads as None
        old = node[int(last)] if last.isdigit() else node.get(last)
        if old == new:
            return
        if last.isdigit():
            node[int(last)] = new
        else:
            node[last] = new
        self.repairs.append(Repair(field=path, old=old, new=new, reason=reason))

    def result(self) -> ValidationResult:
        try:
            plan = PhasePlan.model_validate(self.data)
        except ValueError as exc:  # pydantic's ValidationError is a ValueError
            fields = ", ".join(r.field for r in self.repairs) or "none"
            raise PlanError(f"the validator's repairs left the plan outside the schema "
                            f"(repaired: {fields}): {exc}") from None
        return ValidationResult(plan=plan, repairs=tuple(self.repairs))


def common_rules(ed: PlanEditor, facts: SceneFacts) -> None:
    if ed.data["task_family"] != facts.task_family:
        ed.set("task_family", facts.task_family,
               f"scene {facts.scene!r} is of family {facts.task_family!r}")
    axis, sign = face_for(facts.press_axis)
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
        cs = ph["contact"].get("contact_set")
        for key in ("range_u", "range_v"):
            if cs is not None and cs[key][0] > cs[key][1]:
                ed.set(f"phases.{i}.contact.contact_set.{key}", [cs[key][1], cs[key][0]],
                       f"inverted contact-set range: {key}[0] > {key}[1]")
        ed.set(f"phases.{i}.contact.face_axis", axis,
               f"contact axis pinned to the press direction {facts.press_axis}")
        ed.set(f"phases.{i}.contact.sign", sign,
               f"contact face pinned to the face opposing the press direction {facts.press_axis}")


def clip_band(ed: PlanEditor, i: int, lo_b: float, hi_b: float, why: str) -> None:
    lo, hi = ed.data["phases"][i]["force_band"]
    inside = lo_b <= lo <= hi <= hi_b and (hi - lo) >= 0.5 * (hi_b - lo_b)
    if not inside:
        ed.set(f"phases.{i}.force_band", [lo_b, hi_b],
               f"band [{lo:g}, {hi:g}] N outside the achievable [{lo_b:g}, {hi_b:g}] N ({why})")


# --------------------------------------------------------------------------- validators


#: Bumped whenever a rule's output changes. Plan-cache entries record it (with the rule set),
#: and ``forte cache verify`` re-validates every entry to catch a rule change it missed.
VALIDATOR_VERSION = 6

#: Rule sets: ``full`` (ours, with the contact-target contract) and ``paper`` (the paper's
#: rules only, for ablations).
VALIDATOR_RULES: Mapping[str, ValidatorConfig] = {
    "full": ValidatorConfig(),
    "paper": ValidatorConfig(contact_target=False),
}


@dataclass(frozen=True)
class PlanChecks:
    """What a plan attempt checks after the schema, as one value (what every planning call
    takes as ``checks``).

    Attributes:
        rules: the validator's rule set, ``"full"`` or ``"paper"``; None: no validator (the
            schema alone: the "no validator" ablation).
        reject_infeasible: reject a plan whose contact mode the robot cannot supply (False:
            forced runs; the verdict is still carried on the attempt).
    """

    rules: str | None = "full"
    reject_infeasible: bool = True

    def __post_init__(self) -> None:
        if self.rules is not None and self.rules not in VALIDATOR_RULES:
            raise ConfigError(f"unknown validator rules {self.rules!r}; available: "
                              f"{', '.join(VALIDATOR_RULES)} (or None: no validator)")

    @classmethod
    def of(cls, value: PlanChecks | bool | str | None) -> PlanChecks:
        """The one reading of the shorthands: True the full validator, False or None the
        schema alone, a rule-set name that rule set; a :class:`PlanChecks` as it is."""
        if isinstance(value, PlanChecks):
            return value
        if value is True:
            return cls()
        if value is False or value is None:
            return cls(rules=None)
        if isinstance(value, str):
            return cls(rules=value)
        raise ConfigError(f"checks must be a PlanChecks, True, False or a rule-set name "
                          f"({', '.join(VALIDATOR_RULES)}); got {value!r}")

    @property
    def validates(self) -> bool:
        return self.rules is not None


def get_validator(family: str, checks: PlanChecks | str = "full",
                  ) -> Callable[[PhasePlan, SceneFacts], ValidationResult]:
    """The validator of a registered task family with the rule set of ``checks`` (a
    :class:`PlanChecks` or a rule-set name, ``full`` or ``paper``); under
    ``reject_infeasible=False`` an infeasible contact mode is not rejected."""
    ch = PlanChecks.of(checks)
    if ch.rules is None:
        raise ConfigError("get_validator needs a rule set (full or paper), got checks without one")
    config = VALIDATOR_RULES[ch.rules]
    if not ch.reject_infeasible:
        config = dataclasses.replace(config, check_feasibility=False)
    return _registry.get_family(family).validator(config)


def judge_feasibility(facts: SceneFacts, plan: PhasePlan | None = None) -> Feasibility:
    """The scene family's force-budget verdict (on ``plan``'s contact mode where the family
    reads one)."""
    return _registry.get_family(facts.task_family).feasibility(facts, plan)


def validate_plan(plan: PhasePlan, facts: SceneFacts, checks: PlanChecks | str = "full") -> ValidationResult:
    """Run the scene family's validator (the scene decides, not the plan); the result
    carries the family's verdict on the validated plan (:func:`judge_feasibility`, where
    the validator did not give one; None where the family cannot judge these facts)."""
    result = get_validator(facts.task_family, checks)(plan, facts)
    if result.feasibility is None:
        try:
            result = dataclasses.replace(result, feasibility=judge_feasibility(facts, result.plan))
        except (ConfigError, ValueError):
            pass
    return result
