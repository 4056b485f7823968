"""Prompts for the phase planner: scene description, schema, revision context.

The scene description is built from :class:`~forte_torch.types.SceneFacts` and never carries
the declared stiffness, the target force it implies (F* = k d*), or a band derived from it.
The authors' prompt leaked k; ours leaves it to the validator. The task sentence is the
family's (:attr:`forte_torch.tasks.TaskFamily.task_prompt`).

Revision prompts keep the same promise. The validated plan in force carries the validator's
k-derived press band, so a revision prompt shows the plan *as the planner proposed it*
(``PlanContext.proposed_plan``, before any repair), or only its phase names when there is no
proposal; ``reveal_validated_plan=True`` opts in to showing the validated plan. What a
revision prompt adds is measured: the monitor's reasons, recent force and depth readings,
and the eigenvalues of the online estimate Sigma_hat.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from forte_torch import _registry
from forte_torch.exceptions import ConfigError
from forte_torch.planning.schema import PhasePlan, plan_json_schema_text
from forte_torch.types import SceneFacts

__all__ = [
    "PROMPT_VERSION",
    "PlanContext",
    "build_messages",
    "describe_scene",
    "prompt_hash",
    "render_messages",
]

#: Bumped whenever the wording changes, so cached plans of older prompts stay apart.
PROMPT_VERSION = 1

_FIELDS = """Fields:
- task_family: one of {families}.
- stiffness_prior: expected stiffness per axis x, y, z: LOW, MEDIUM or HIGH.
- task_frame: reference (world or object) and yaw_deg about world z.
- phases: ordered phases. Each phase has
  - name: lower-case identifier, e.g. approach, press, hold.
  - Q: tracking weight per axis x, y, z (0 to 1000).
  - lambda_E: interaction-energy weight; rho: weight against exceeding F_max;
    gamma: weight against dropping below F_min (each 0 to 1000).
  - force_band: [F_min, F_max] in newtons.
  - contact: face_axis (x, y, z) and sign (+, -) of the object face to touch,
    standoff_m (approach distance), vertical_offset_m, gripper (open or closed).
  - action_prior: end-effector motion per control step in metres (x, y, z), each within 0.05.
  - trigger: when the phase starts: {"kind": "initial"} for the first phase,
    {"kind": "force_threshold", "target_N": F} once the contact force reaches F newtons, or
    {"kind": "proximity", "distance_m": d, "target": name} once the hand is within d metres
    of the named object.
- recovery_hints: short advice for recovering from failures."""

_SET_FIELD = """
- contact.contact_set: where on the face the hand may push. body: the object; range_u and
  range_v: intervals [lo, hi] along the face's two in-plane axes (the object's other axes
  in x, y, z order), as fractions of its half-size from -1 to 1 ([-1, -0.5] on z is the
  lower quarter of a vertical face; lo = hi is a single point); cone_deg: how far the push
  may lean from the face normal (0 to 80); mode: press (push along the normal), squeeze
  (press the object against a wall and carry it by the hand's friction) or edge_push
  (push the lower edge with an upward component)."""


_MOTION_FIELD = """
- contact.contact_set.motion: where the object should go in this phase (a phase that moves
  it): lift_m, how far its centre should rise above where it started, in metres, and
  tilt_max_deg, the most it may tilt, in degrees. In other phases, leave it out: give
  {"lift_m": 0, "tilt_max_deg": 0} only where the phase moves nothing."""


def schema_flags(facts: SceneFacts) -> tuple[bool, bool]:
    """(contact set, motion goal): which optional parts the plan schema of the facts'
    family shows (:meth:`TaskFamily.plans_contact_set`, and a motion goal in the sets of a
    family that moves a body, ``TaskFamily.lift``)."""
    family = _registry.get_family(facts.task_family)
    with_set = bool(family.plans_contact_set(facts))
    return with_set, with_set and bool(getattr(family, "lift", False))


@dataclass(frozen=True, kw_only=True)
class PlanContext:
    """Everything a planner may read for one call.

    Attributes:
        facts: the scene's facts. Prompts read only what :func:`describe_scene` allows.
        current_plan: the plan in force (revisions only; validated, so the prompt does not
            show it unless ``reveal_validated_plan``).
        proposed_plan: the plan in force as the planner proposed it, before the validator's
            repairs (revisions only); what the revision prompt shows.
        reveal_validated_plan: show ``current_plan`` (with its k-derived bands) in the
            revision prompt instead. An explicit opt-in; off by default.
        phase_index: the active phase (revisions only).
        events: monitor reasons for this revision, e.g. ``("over_force",)`` or
            ``("periodic",)``.
        recent_metrics: the last few metric records, plain mappings.
        eigenvalues: eigenvalues of the estimator's Sigma_hat [N/m], ascending.
        image: a rendered scene image (PIL image or HxWx3 uint8 array) for vision models.
        n_phases: phase count to ask for (fixed in the decoding schema).
        example: a plan that succeeded on a similar scene (first plans only; from a
            :class:`~forte_torch.planning.memory.PlanMemory`), shown in the prompt as an
            example. None: no example (the paper's prompt).
    """

    facts: SceneFacts
    current_plan: PhasePlan | None = None
    phase_index: int | None = None
    events: tuple[str, ...] = ()
    recent_metrics: tuple[Mapping[str, Any], ...] = ()
    eigenvalues: tuple[float, ...] | None = None
    image: Any = None
    n_phases: int = 3
    extra: Mapping[str, Any] = field(default_factory=dict)
    proposed_plan: PhasePlan | None = None
    reveal_validated_plan: bool = False
    example: PhasePlan | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.facts, SceneFacts):
            raise ConfigError(f"PlanContext.facts must be a SceneFacts, got {type(self.facts)}")
        self.facts.check_family()  # facts built by hand reach the planner here
        if self.current_plan is not None and self.phase_index is not None:
            if not 0 <= self.phase_index < len(self.current_plan.phases):
                raise ConfigError(
                    f"phase_index {self.phase_index} out of range for a plan of "
                    f"{len(self.current_plan.phases)} phases"
                )

    @property
    def is_revision(self) -> bool:
        return self.current_plan is not None


def _vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(f"{float(c):.3f}" for c in v) + ")"


def describe_scene(facts: SceneFacts) -> str:
    """Plain-text scene description: geometry, objects, force budget. No stiffness."""
    lines = [f"Scene: {facts.scene} (task family {facts.task_family})."]
    if facts.description:
        lines.append(facts.description.strip())
    lines.append(
        "Objects present: " + (", ".join(facts.objects) if facts.objects else "(none)") + "."
    )
    lines.append(f"Contact point at rest (world, m): {_vec(facts.contact_point)}.")
    lines.append(f"Press direction into the surface (world unit vector): {_vec(facts.press_axis)}.")
    if facts.target_depth is not None:
        lines.append(f"Target press depth: {facts.target_depth:.3f} m.")
    if facts.force_band is not None:
        # A declared band is the task's specification (a family never declares a k-derived one).
        lo, hi = facts.force_band
        lines.append(f"Required force band: [{lo:.2f}, {hi:.2f}] N.")
    lines.append(f"The controller can exert about {facts.force_budget:.1f} N per axis.")
    if facts.object_mass is not None:
        lines.append(f"Object mass: {facts.object_mass:.3f} kg.")
    if facts.friction is not None:
        lines.append(f"Object-wall friction coefficient: {facts.friction:.2f}.")
    lines.append("The stiffness of the contact is unknown; it is estimated online.")
    lines.append("Task: " + _registry.get_family(facts.task_family).task_prompt)
    return "\n".join(lines)


def _revision_text(ctx: PlanContext) -> str:
    assert ctx.current_plan is not None
    idx = ctx.phase_index if ctx.phase_index is not None else 0
    if ctx.reveal_validated_plan:
        lines = ["Revision request. The current plan is:", ctx.current_plan.model_dump_json()]
    elif ctx.proposed_plan is not None:
        lines = ["Revision request. The current plan, as you proposed it (a validator may have "
                 "adjusted some values before it ran):", ctx.proposed_plan.model_dump_json()]
    else:
        names = ", ".join(p.name for p in ctx.current_plan.phases)
        lines = [f"Revision request. The current plan has the phases: {names}."]
    lines += [
        f"Active phase: {idx} ({ctx.current_plan.phases[idx].name}).",
        "Monitor reasons: " + (", ".join(ctx.events) if ctx.events else "none") + ".",
    ]
    if ctx.recent_metrics:
        lines.append("Recent metrics (oldest first):")
        for m in ctx.recent_metrics:
            lines.append(
                "  "
                + ", ".join(
                    f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in m.items()
                )
            )
    if ctx.eigenvalues is not None:
        eig = ", ".join(f"{float(e):.1f}" for e in ctx.eigenvalues)
        lines.append(f"Estimated stiffness eigenvalues (N/m): {eig}.")
    lines.append("Return a complete new plan. Keep phase names that should continue.")
    return "\n".join(lines)


def build_messages(ctx: PlanContext) -> list[dict[str, str]]:
    """Chat messages (system + user) for one plan or revision request."""
    with_set, with_motion = schema_flags(ctx.facts)
    system = (
        "You are the phase planner of a robot arm with a force-aware controller. "
        "Reply with one JSON object that follows the schema below, and nothing else.\n"
        + _FIELDS.replace("{families}", ", ".join(_registry.family_names()))
        + (_SET_FIELD if with_set else "")
        + (_MOTION_FIELD if with_motion else "")
        + f"\nUse exactly {ctx.n_phases} phases.\nJSON schema:\n"
        + plan_json_schema_text(ctx.n_phases, contact_set=with_set, motion=with_motion)
    )
    user = describe_scene(ctx.facts)
    if ctx.is_revision:
        user += "\n\n" + _revision_text(ctx)
    else:
        if ctx.example is not None:
            user += "\n\n" + example_text(ctx.example.model_dump_json(exclude_none=True))
        user += "\n\nWrite the phase plan."
    return [{"role": "system", "content": system}, {"role": "user", "content": user}]


def example_text(plan_json: str) -> str:
    """The prompt's lines that show a remembered plan (``plan_json``, in the prompt's own
    style) as an example."""
    return ("A plan that succeeded on a similar scene (from the plan memory; adapt it to this "
            "scene):\n" + plan_json)


def render_messages(messages: Sequence[Mapping[str, str]]) -> str:
    """The messages as one canonical text (what is hashed and stored)."""
    return "\n\n".join(f"[{m['role']}]\n{m['content']}" for m in messages)


def prompt_hash(messages: Sequence[Mapping[str, str]]) -> str:
    """sha256 (hex) of the canonical prompt text."""
    payload = json.dumps(
        {"version": PROMPT_VERSION, "text": render_messages(messages)}, sort_keys=True
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()
