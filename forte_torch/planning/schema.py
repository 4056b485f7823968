"""The phase plan a language model emits (paper §II-C), as pydantic v2 models.

Every number is bounded, NaN and infinities are refused, unknown keys are refused and every
name is a pattern or a Literal. The bounds matter twice: they reject nonsense at parse time,
and, exported as JSON schema, they stop constrained decoding from emitting numbers such as
``-6e+8818`` (which JSON parses as -inf).

Units: forces [N], distances [m], the action prior is a per-control-step end-effector target
offset [m] (world frame), each component within +/-0.05 m (the OSC's per-action limit).
Per-axis triples are ordered x, y, z in the task frame.
"""

from __future__ import annotations

import copy
import json
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_serializer

from forte_torch import _registry
from forte_torch.exceptions import ConfigError
from forte_torch.types import StiffnessLevel

__all__ = [
    "ACTION_PRIOR_LIMIT_M",
    "MAX_FORCE_N",
    "MAX_PHASES",
    "NAME_PATTERN",
    "TEXT_PATTERN",
    "ContactSet",
    "ContactStrategy",
    "ForceThresholdTrigger",
    "InitialTrigger",
    "MotionGoal",
    "Phase",
    "PhasePlan",
    "ProximityTrigger",
    "TaskFrame",
    "Trigger",
    "plan_json_schema",
    "plan_json_schema_text",
]

#: Bound on each action-prior component [m per control step].
ACTION_PRIOR_LIMIT_M = 0.05
#: Largest force [N] a plan may name (bands and thresholds).
MAX_FORCE_N = 100.0
#: Most phases a plan may hold.
MAX_PHASES = 6
#: Phase names and trigger targets: lower-case identifiers.
NAME_PATTERN = r"^[a-z][a-z0-9_]{0,23}$"
#: Free text (recovery hints): printable characters only, no quotes, backslashes or control
#: characters (xgrammar 0.2.9 lets raw control characters into unconstrained strings).
TEXT_PATTERN = r"^[A-Za-z0-9 ,.;:()_+=<>/-]{0,120}$"

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

Name = Annotated[str, Field(pattern=NAME_PATTERN)]
Weight = Annotated[float, Field(ge=0.0, le=1000.0)]
Force = Annotated[float, Field(ge=0.0, le=MAX_FORCE_N)]
PriorStep = Annotated[float, Field(ge=-ACTION_PRIOR_LIMIT_M, le=ACTION_PRIOR_LIMIT_M)]
Axis = Literal["x", "y", "z"]
Sign = Literal["+", "-"]


class InitialTrigger(BaseModel):
    """The first phase is active from the start."""

    model_config = _STRICT
    kind: Literal["initial"] = "initial"


class ForceThresholdTrigger(BaseModel):
    """Enter the phase once the contact-normal force reaches ``target_N`` [N]."""

    model_config = _STRICT
    kind: Literal["force_threshold"] = "force_threshold"
    target_N: Annotated[float, Field(ge=0.0, le=MAX_FORCE_N)]


class ProximityTrigger(BaseModel):
    """Enter the phase once the end effector is within ``distance_m`` [m] of ``target``.

    ``target`` names what the distance is measured to: an object of the scene (``button``,
    ``box``, ``wall``) or a face of one (``box_face``). The validator rejects targets that
    are not in the scene.
    """

    model_config = _STRICT
    kind: Literal["proximity"] = "proximity"
    distance_m: Annotated[float, Field(ge=0.0, le=0.5)]
    target: Name


Trigger = Annotated[
    InitialTrigger | ForceThresholdTrigger | ProximityTrigger, Field(discriminator="kind")
]


Fraction = Annotated[float, Field(ge=-1.0, le=1.0)]
#: Contact modes a contact set may declare (what the force-budget check assumes).
CONTACT_MODES = ("press", "squeeze", "edge_push")


def _without_none(out: dict[str, Any], key: str) -> dict[str, Any]:
    """A dump without the optional ``key`` where it is None: a model without it dumps as it
    did before the field existed (cached plans and their digests stay the same)."""
    if key in out and out[key] is None:
        out.pop(key)
    return out


class MotionGoal(BaseModel):
    """Where the manipulated body should go in a phase (beyond the paper): ``lift_m`` [m],
    the rise of its centre above where it started, and ``tilt_max_deg``, the most it may
    tilt. The MPPI's object model predicts the body's slide and tilt and the cost
    penalises both against this goal (:mod:`forte_torch.control.object_model`).

    ``friction`` (optional; None: the scene's declared values) is the plan's prior
    ``[mu_wall, mu_hand]`` for the friction estimator (``control.friction=estimated``). The
    model's schema does not show it (it would lengthen every plan; the 573 g wall-lift plan
    already reaches the 1024-token limit); a plan file or a template may state it.
    """

    model_config = _STRICT
    lift_m: Annotated[float, Field(ge=0.0, le=0.5)]
    tilt_max_deg: Annotated[float, Field(ge=0.0, le=90.0)]
    friction: Annotated[list[Annotated[float, Field(ge=0.0, le=5.0)]], Field(min_length=2, max_length=2)] | None = None

    @model_serializer(mode="wrap")
    def _drop_no_friction(self, handler: Any) -> dict[str, Any]:
        return _without_none(handler(self), "friction")


class ContactSet(BaseModel):
    """Where on the face the hand may push, and in which directions (beyond the paper).

    The face is the contact strategy's (``face_axis``, ``sign``) of the body ``body``. Its two
    in-plane axes are the body's other two axes in x, y, z order (for an x face: y then z);
    ``range_u`` and ``range_v`` are intervals along them as fractions of the body's
    half-extents, from -1 to 1 (``[-1, -0.5]`` on the z axis is the lower quarter of a
    vertical face). A zero-size range (``lo == hi``) is a point target. The set moves with
    the body's sensed pose.

    ``cone_deg`` is the half-angle of the cone around the inward normal that the push
    (the force the controller commands) should stay in; 0 means no cone term.
    ``mode`` is how the push moves the body: ``press`` (push along the normal), ``squeeze``
    (press it against a wall and carry it by the hand's friction) or ``edge_push`` (push the
    lower edge with an upward component inside the cone). The force-budget check of the
    family reads it. ``motion`` (optional; None: no motion goal) is where the body should
    go (:class:`MotionGoal`); only the schema of the families that move a body shows it.
    """

    model_config = _STRICT
    body: Name
    range_u: Annotated[list[Fraction], Field(min_length=2, max_length=2)]
    range_v: Annotated[list[Fraction], Field(min_length=2, max_length=2)]
    cone_deg: Annotated[float, Field(ge=0.0, le=80.0)]
    mode: Literal["press", "squeeze", "edge_push"]
    motion: MotionGoal | None = None

    @model_serializer(mode="wrap")
    def _drop_no_motion(self, handler: Any) -> dict[str, Any]:
        return _without_none(handler(self), "motion")

    @property
    def is_point(self) -> bool:
        """Both ranges have zero size."""
        return self.range_u[0] == self.range_u[1] and self.range_v[0] == self.range_v[1]


class ContactStrategy(BaseModel):
    """Where and how the hand meets the manipulated body.

    ``face_axis`` and ``sign`` name the body face whose outward normal is ``sign * axis``
    (``z``, ``+`` is the top face). ``standoff_m`` is the approach distance off that face,
    ``vertical_offset_m`` shifts the contact point along world z. ``contact_set`` (optional;
    None: the paper's point target) is the permissible region of that face.
    """

    model_config = _STRICT
    face_axis: Axis
    sign: Sign
    standoff_m: Annotated[float, Field(ge=0.0, le=0.2)]
    vertical_offset_m: Annotated[float, Field(ge=-0.2, le=0.2)]
    gripper: Literal["open", "closed"]
    contact_set: ContactSet | None = None


class Phase(BaseModel):
    """One phase: the MPPI cost numbers of eq. (3) plus its contact strategy and trigger.

    Attributes:
        name: identifier; revisions resume at the phase of the same name.
        Q: task-tracking weight per axis (3,).
        lambda_E: interaction-energy weight.
        rho: force-upper-bound weight.
        gamma: contact-maintenance weight.
        force_band: [F_min, F_max] [N]. The schema does not order the pair; the validator
            repairs an inverted band.
        contact: the contact strategy.
        action_prior: per-control-step EE target offset [m] (3,), each within +/-0.05.
        trigger: the predicate that makes this phase active.
    """

    model_config = _STRICT
    name: Name
    Q: Annotated[list[Weight], Field(min_length=3, max_length=3)]
    lambda_E: Weight
    rho: Weight
    gamma: Weight
    force_band: Annotated[list[Force], Field(min_length=2, max_length=2)]
    contact: ContactStrategy
    action_prior: Annotated[list[PriorStep], Field(min_length=3, max_length=3)]
    trigger: Trigger

    @property
    def f_min(self) -> float:
        return float(self.force_band[0])

    @property
    def f_max(self) -> float:
        return float(self.force_band[1])


class TaskFrame(BaseModel):
    """Orientation of the task frame: a yaw [deg] about world z of the reference frame."""

    model_config = _STRICT
    reference: Literal["world", "object"]
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)]


class PhasePlan(BaseModel):
    """A whole plan: family, per-axis stiffness prior, task frame, phases, recovery hints."""

    model_config = _STRICT
    task_family: Name
    stiffness_prior: Annotated[list[StiffnessLevel], Field(min_length=3, max_length=3)]
    task_frame: TaskFrame
    phases: Annotated[list[Phase], Field(min_length=1, max_length=MAX_PHASES)]
    recovery_hints: Annotated[
        list[Annotated[str, Field(pattern=TEXT_PATTERN)]], Field(max_length=4)
    ] = Field(default_factory=list)

    @field_validator("task_family")
    @classmethod
    def _registered_family(cls, v: str) -> str:
        names = _registry.family_names()
        if v not in names:
            raise ValueError(f"unknown task_family {v!r}; registered: {', '.join(names)}")
        return v

    def phase_index(self, name: str) -> int | None:
        """Index of the phase called ``name``, or None."""
        for i, phase in enumerate(self.phases):
            if phase.name == name:
                return i
        return None

    def to_json(self) -> str:
        return self.model_dump_json()

    def to_cost_numbers(self, phase_index: int) -> dict[str, Any]:
        """The numbers the MPPI cost reads for one phase, as plain floats and strings."""
        if not 0 <= phase_index < len(self.phases):
            raise ConfigError(
                f"phase_index {phase_index} out of range; this plan has {len(self.phases)} phases"
            )
        p = self.phases[phase_index]
        return {
            "Q": [float(v) for v in p.Q],
            "lambda_E": float(p.lambda_E),
            "rho": float(p.rho),
            "gamma": float(p.gamma),
            "F_min": p.f_min,
            "F_max": p.f_max,
            "face_axis": p.contact.face_axis,
            "sign": p.contact.sign,
            "standoff_m": float(p.contact.standoff_m),
            "vertical_offset_m": float(p.contact.vertical_offset_m),
            "gripper": p.contact.gripper,
            "contact_set": (p.contact.contact_set.model_dump()
                            if p.contact.contact_set is not None else None),
            "action_prior": [float(v) for v in p.action_prior],
            "stiffness_prior": [lvl.value for lvl in self.stiffness_prior],
        }


def plan_json_schema(n_phases: int | None = None, *, contact_set: bool = False,
                     motion: bool = False) -> dict[str, Any]:
    """JSON schema of :class:`PhasePlan`, as constrained decoding uses it.

    Args:
        n_phases: if given, fix the number of phases (min = max = n). Left free, small models
            tend to stop after one phase.
        contact_set: whether the phases' contact carries a :class:`ContactSet` (required
            then); without it the schema has no such field, so the prompts of families that
            use point targets are the ones they always were.
        motion: whether the contact set carries a :class:`MotionGoal` (required then; only
            with ``contact_set``); without it the schema has no such field.
    """
    schema = copy.deepcopy(PhasePlan.model_json_schema())
    defs = schema.get("$defs", {})
    props = defs["ContactStrategy"]["properties"]
    if contact_set:
        props["contact_set"] = {"$ref": "#/$defs/ContactSet"}
        if motion:
            defs["ContactSet"]["properties"]["motion"] = {"$ref": "#/$defs/MotionGoal"}
            defs["MotionGoal"]["properties"].pop("friction", None)  # a prior the model does not write
        else:
            defs["ContactSet"]["properties"].pop("motion", None)
            defs.pop("MotionGoal", None)
    else:
        props.pop("contact_set", None)
        defs.pop("ContactSet", None)
        defs.pop("MotionGoal", None)
    # The family is one of the registered ones (registration order), for decoding too.
    schema["properties"]["task_family"] = {"enum": list(_registry.family_names()), "type": "string"}
    if n_phases is not None:
        if not isinstance(n_phases, int) or not 1 <= n_phases <= MAX_PHASES:
            raise ConfigError(f"n_phases must be an int in [1, {MAX_PHASES}], got {n_phases!r}")
        schema["properties"]["phases"]["minItems"] = n_phases
        schema["properties"]["phases"]["maxItems"] = n_phases
    _tighten(schema)
    return schema


def _tighten(node: Any) -> None:
    """Make every object key required (decoding must emit the trigger ``kind`` and the
    hints) and drop titles and descriptions, which only lengthen the prompt."""
    if isinstance(node, dict):
        node.pop("title", None)
        node.pop("description", None)
        node.pop("default", None)
        if "oneOf" in node and "discriminator" in node:
            # The branches are disjoint by their ``kind`` const, so anyOf is exact; xgrammar
            # cannot prove oneOf disjoint and warns.
            node.pop("discriminator")
            node["anyOf"] = node.pop("oneOf")
        props = node.get("properties")
        if isinstance(props, dict):
            node["required"] = list(props)
            for value in props.values():
                _tighten(value)
        for key, value in node.items():
            if key != "properties":
                _tighten(value)
    elif isinstance(node, list):
        for item in node:
            _tighten(item)


def plan_json_schema_text(n_phases: int | None = None, *, contact_set: bool = False,
                          motion: bool = False) -> str:
    """:func:`plan_json_schema` as compact JSON text."""
    return json.dumps(plan_json_schema(n_phases, contact_set=contact_set, motion=motion),
                      separators=(",", ":"))
