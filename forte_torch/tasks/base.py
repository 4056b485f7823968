"""The task-family protocol: everything one kind of task owns, in one object.

A family (mink's ``Task`` is the model) owns its scenes and :class:`SceneFacts`, its prompt
section and scripted template, its validator rules and force-budget feasibility check, the
metrics it reads from an observation, its evaluation band and success predicate, its monitor
watchers and its contact geometry. The runner, the planners, the prompts and the monitor
ask the family; nothing outside :mod:`forte_torch.tasks` switches on a family name.

Subclass :class:`TaskFamily`, set ``name``, ``scenes`` and ``task_prompt``, implement
:meth:`~TaskFamily.validator` and :meth:`~TaskFamily.template`, and register an instance
with :func:`forte_torch.tasks.register_family`. The defaults of the other methods suit a
family that presses one face of one object.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from forte_torch.planning.monitor import Metrics, MonitorEvent
from forte_torch.planning.validators import Feasibility, PlanValidator, ValidatorConfig
from forte_torch.sim.scenes import SceneSpec
from forte_torch.types import SceneFacts, StiffnessLevel

if TYPE_CHECKING:  # torch-using types; imported lazily so the registry loads without torch
    import torch

    from forte_torch.planning.schema import PhasePlan
    from forte_torch.sim.plant import Observation
    from forte_torch.tasks.geometry import Face, FaceGeometry

__all__ = ["StepReading", "TaskFamily", "TaskMetrics", "plan_dict", "plan_phase"]


@dataclass(frozen=True, kw_only=True)
class StepReading:
    """What the loop measured this step, as a family's metrics and band predicates read it.

    Attributes:
        step: control-step index.
        x_ee: (3,) end-effector position [m].
        f_n: sensed normal force along the face normal [N] (raw: may be negative or NaN).
        depth: penetration along the face normal [m].
        in_contact: past the contact gate (depth and force).
        eval_force: the force the task is judged by when it is not ``f_n`` (the box
            families: the ground-truth wall-normal force) [N]; None: ``f_n``.
        task: the family's ground-truth metrics of the step (:meth:`TaskFamily.ground_truth_metrics`).
        on_face: the EE site is over the face (:meth:`FaceGeometry.on_face`).
        clear: the hand is clear of the surface (``ContactReading.clear``).
    """

    step: int
    x_ee: Any
    f_n: float
    depth: float
    in_contact: bool
    eval_force: float | None = None
    task: Mapping[str, float] = field(default_factory=dict)
    on_face: bool = True
    clear: bool = False


@dataclass(frozen=True)
class TaskMetrics:
    """A family's metrics of one step: the monitor's :class:`Metrics` and extra log values."""

    monitor: Metrics
    extra: Mapping[str, float] = field(default_factory=dict)


class TaskFamily:
    """Base class of a task family; see the module docstring.

    Class attributes:
        name: the family name (``PhasePlan.task_family``), a lower-case identifier.
        scenes: scene name -> :class:`~forte_torch.sim.scenes.SceneSpec`.
        task_prompt: the task sentence of the planner prompt. It must not carry scene
            parameters the prompt may not see (a stiffness, a force derived from one).
        watchers: the monitor events this family watches (``MonitorEvent`` values).
        manipulated: label of the object whose sensed pose places the contact faces; None:
            the first of ``facts.objects``.
    """

    name: ClassVar[str] = ""
    scenes: ClassVar[Mapping[str, SceneSpec]] = {}
    task_prompt: ClassVar[str] = ""
    watchers: ClassVar[tuple[str, ...]] = (
        MonitorEvent.OVER_FORCE.value, MonitorEvent.CONTACT_LOST.value, MonitorEvent.DROP.value,
        MonitorEvent.OFF_FACE.value)
    manipulated: ClassVar[str | None] = None

    # ---- planning
    def validator(self, config: ValidatorConfig) -> PlanValidator:
        """The family's validator with the rule numbers ``config`` (full or paper set)."""
        raise NotImplementedError(f"task family {self.name!r} defines no validator")

    def feasibility(self, facts: SceneFacts, plan: PhasePlan | None = None) -> Feasibility:
        """Force-budget check: by default the task needs the lower edge of its evaluation
        band, which must fit the budget (``plan``: the plan whose contact modes are judged,
        for families that read them). A family whose capacity depends on the plant's gains
        reads it from the facts :meth:`robot_facts` completed."""
        band = self.evaluation_band(facts)
        need = float(band[0]) if band is not None else 0.0
        ok = need <= facts.force_budget
        msg = (f"{facts.task_family} needs at least {need:.2f} N; force budget "
               f"{facts.force_budget:.2f} N: " + ("feasible" if ok else "infeasible"))
        return Feasibility(feasible=ok, required_N=need, budget_N=facts.force_budget, message=msg)

    def template(self, facts: SceneFacts, level: StiffnessLevel) -> dict[str, Any]:
        """The scripted plan (JSON-ready) for ``facts`` with the stiffness level ``level``
        chosen from the estimate (the scripted planner's revisions)."""
        raise NotImplementedError(f"task family {self.name!r} defines no scripted template")

    def check_plant(self, facts: SceneFacts, plant: Any) -> None:
        """Raise :class:`~forte_torch.exceptions.ConfigError` when the scene cannot be simulated
        stably with this :class:`~forte_torch.sim.config.PlantConfig` (a scene parameter
        whose bound depends on the plant's timestep); nothing by default."""

    def robot_facts(self, facts: SceneFacts, osc: Any) -> SceneFacts:
        """``facts`` completed with what the robot model says (e.g. the force it can exert
        at the contact pose); ``osc`` is the plant's :class:`~forte_torch.control.OSCConfig`.
        By default the facts as declared (the nominal budget)."""
        return facts

    def plans_contact_set(self, facts: SceneFacts) -> bool:
        """Whether plans for this scene carry a contact set (the prompt and the decoding
        schema then describe it); by default a point target."""
        return False

    # ---- evaluation
    def evaluation_band(self, facts: SceneFacts) -> tuple[float, float] | None:
        """The band [N] the task is judged against: the scene's declared band, else None
        (the active phase's band is used)."""
        if facts.force_band is not None:
            return (float(facts.force_band[0]), float(facts.force_band[1]))
        return None

    def in_band(self, reading: StepReading, phase_index: int, band: tuple[float, float],
                min_force: float) -> bool:
        """The paper's in-band step: in a phase after the first, in contact, F_n inside
        ``band`` and at least ``min_force``."""
        return bool(phase_index > 0 and reading.in_contact and band[0] <= reading.f_n <= band[1]
                    and reading.f_n >= min_force)

    def success(self, consecutive_in_band: int, need: int, reading: StepReading | None = None,
                facts: SceneFacts | None = None) -> bool:
        """Success: ``need`` consecutive in-band steps (the paper's 20); ``reading`` and
        ``facts`` are for families judged otherwise (a lift height)."""
        return consecutive_in_band >= need

    def ground_truth_metrics(self, gt: Any, facts: SceneFacts) -> dict[str, float]:
        """The family's simulator-truth metrics of a step (logged under ``gt.task``, never fed
        back); none by default."""
        return {}

    def evaluation_force(self, task: Mapping[str, float], f_n: float) -> float | None:
        """The force the task is judged by this step (None: the sensed ``f_n``)."""
        return None

    def summary_fields(self, steps: list[Mapping[str, float]], facts: SceneFacts) -> dict[str, Any]:
        """Family fields of ``summary.json`` from the per-step ground-truth metrics."""
        return {}

    # ---- sensing and geometry
    def manipulated_label(self, facts: SceneFacts) -> str | None:
        if self.manipulated is not None and self.manipulated in facts.objects:
            return self.manipulated
        return facts.objects[0] if facts.objects else None

    def contact_geometry(self, facts: SceneFacts, obs: Observation, *, contact_set: bool,
                         tool_offset: float = 0.0) -> FaceGeometry:
        """The faces the cost uses, placed by the manipulated object's pose at the start
        (contact sets follow it: :meth:`sense_pose`)."""
        from forte_torch.tasks.geometry import FaceGeometry

        label = self.manipulated_label(facts)
        pos, rot = self.sensed_pose(facts, obs)
        return FaceGeometry(facts, pos, rot, contact_set=contact_set, tool_offset=tool_offset,
                            label=label, face_radius=self.face_radius(facts))

    def body_params(self, facts: SceneFacts, phase: Any, geometry: FaceGeometry, x_ee: Any, *,
                    friction: tuple[float, float] | None, control: Any, dtype: Any) -> Any:
        """The manipulated body for the object model in ``phase``
        (:class:`~forte_torch.control.cost.BodyParams`), or None (the default: the family
        moves no body, or the phase states no motion goal). ``friction``: (mu_wall, mu_hand)
        in force, None for the declared ones."""
        return None

    def face_radius(self, facts: SceneFacts) -> float | None:
        """How far [m] the EE site may be from the pressed face's centre line and still be
        over the face (:meth:`FaceGeometry.on_face`); None (the default): not judged."""
        return None

    def sensed_pose(self, facts: SceneFacts, obs: Observation) -> tuple[Any, Any]:
        """The manipulated object's sensed position (3,) and rotation (3, 3), or Nones."""
        from forte_torch.tasks.geometry import quat_to_rot

        label = self.manipulated_label(facts)
        pos = obs.object_pos.get(label) if label else None
        rot = quat_to_rot(obs.object_quat[label]) if label and label in obs.object_quat else None
        return pos, rot

    #: Whether the family moves a body to a goal (the wall lift): its friction is reported,
    #: and estimated with ``control.friction=estimated``.
    lift: ClassVar[bool] = False
    #: Whether the goal and the surface are moved back by the hand's support along the
    #: press axis (the hand's leading point, not the fingertip site, meets the face).
    uses_hand_support: ClassVar[bool] = False
    #: Whether, in contact on a contact set, the plan's action prior is read as the push it
    #: names (:meth:`~forte_torch.control.ForceController.push_prior`) rather than as a raw
    #: target offset.
    push_prior: ClassVar[bool] = False

    def metrics(self, reading: StepReading, obs: Observation, geometry: FaceGeometry, face: Face,
                plan: PhasePlan, phase_index: int) -> TaskMetrics:
        """The monitor's metrics of one step (EE distance to the contact target, F_n >= 0,
        contact); families with an object to lift or a wall add theirs."""
        force = reading.f_n if reading.f_n == reading.f_n else 0.0  # NaN reads as no force
        return TaskMetrics(Metrics(
            step=reading.step,
            ee_to_contact_m=geometry.proximity_distance(plan, phase_index, reading.x_ee, face),
            force_n=max(force, 0.0), in_contact=reading.in_contact, on_face=reading.on_face,
            clear=reading.clear))

    def true_normal_force(self, contact_forces: Mapping[str, Any], normal: torch.Tensor) -> float:
        """The ground-truth hand-on-object force along ``normal`` [N] (logged, never fed back)."""
        import numpy as np

        n = normal.numpy()
        return max((float(np.dot(n, np.asarray(v))) for k, v in contact_forces.items()
                    if k.startswith("hand->")), default=0.0)

    def __repr__(self) -> str:
        return f"<task family {self.name!r}: scenes {', '.join(sorted(self.scenes))}>"


def plan_phase(name: str, q: list[float], lam: float, rho: float, gamma: float,
               band: list[float], axis: str, sign: str, standoff: float, prior: list[float],
               trigger: dict[str, Any], offset: float = 0.0,
               contact_set: dict[str, Any] | None = None) -> dict[str, Any]:
    """One phase of a scripted plan, as the JSON a model would write."""
    contact = {"face_axis": axis, "sign": sign, "standoff_m": standoff,
               "vertical_offset_m": offset, "gripper": "open"}
    if contact_set is not None:
        contact["contact_set"] = contact_set
    return {
        "name": name, "Q": q, "lambda_E": lam, "rho": rho, "gamma": gamma,
        "force_band": band, "contact": contact, "action_prior": prior, "trigger": trigger,
    }


def plan_dict(family: str, prior: list[StiffnessLevel], phases: list[dict[str, Any]],
              hints: list[str]) -> dict[str, Any]:
    """A whole scripted plan (world task frame), as the JSON a model would write."""
    return {
        "task_family": family,
        "stiffness_prior": [p.value for p in prior],
        "task_frame": {"reference": "world", "yaw_deg": 0.0},
        "phases": phases,
        "recovery_hints": hints,
    }
